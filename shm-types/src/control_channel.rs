//! The client command channel (request-response on `CONTROL_SERVICE`): `ClientRequest` from
//! tdcim-client to the daemon's gateway thread, `ClientResponse` (with a `StatusReport`) back.
//!
//! Both are fixed-size so that the service needs no slices. A trajectory is uploaded as
//! `UploadBegin` (id, total point count), then `UploadChunk`s of up to [`MAX_POINTS_PER_CHUNK`]
//! points each with consecutive `chunk_index` from 0, then `UploadCommit`; `Start` runs the
//! committed trajectory. Every request gets exactly one response.

use core::fmt;

use iceoryx2::prelude::ZeroCopySend;

use crate::{
    FAULT_NONE, FrameHeader, HeaderError, MAX_JOINTS, REQUEST_MAGIC, RESPONSE_MAGIC, STATE_INIT,
    decode_str, encode_str_truncated,
};

/// Maximum number of trajectory points in one `UploadChunk` request.
pub const MAX_POINTS_PER_CHUNK: usize = 64;
/// Capacity of `ClientResponse::message`, bytes of UTF-8.
pub const MESSAGE_CAPACITY: usize = 256;
/// Capacity of `StatusReport::recorder_path`, bytes of UTF-8.
pub const RECORDER_PATH_CAPACITY: usize = 128;
/// Size of one `StatusReport::joint_names` slot, bytes: a name of up to
/// [`JOINT_NAME_MAX_BYTES`] bytes of UTF-8, NUL padded (at least one NUL).
pub const JOINT_NAME_SLOT: usize = 32;
/// Longest joint name a `StatusReport` carries, bytes of UTF-8 (the daemon refuses longer
/// names in its configuration).
pub const JOINT_NAME_MAX_BYTES: usize = JOINT_NAME_SLOT - 1;

/// What a [`ClientRequest`] asks for. The wire field `ClientRequest::kind` is a `u32`; convert
/// with [`RequestKind::from_u32`] and [`RequestKind::as_u32`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum RequestKind {
    /// Report the daemon's status (no payload).
    Status = 1,
    /// Start an upload: `trajectory_id`, `total_points`, `header.n_joints`.
    UploadBegin = 2,
    /// Upload `n_points` points (`points[..n_points]`) as chunk `chunk_index`.
    UploadChunk = 3,
    /// Finish the upload of `trajectory_id`; `total_points` must match what was uploaded. The
    /// daemon validates the whole trajectory here.
    UploadCommit = 4,
    /// Run the committed trajectory `trajectory_id` from the current state.
    Start = 5,
    /// Stop following: ramp down and hold.
    Stop = 6,
    /// Pause the trajectory clock and hold the current setpoint.
    Hold = 7,
    /// Resume after `Hold`.
    Resume = 8,
    /// Emergency stop: torque off immediately, enter `STATE_FAULT` with `FAULT_ESTOP`.
    EStop = 9,
    /// Leave `STATE_FAULT` for `STATE_READY`, if the cause is gone.
    ResetFault = 10,
    /// Change controller parameters: the fields of `params` selected by `param_mask`.
    SetParams = 11,
    /// Streamed setpoint: `points[0]` becomes the reference (`n_points == 1`).
    StreamSetpoint = 12,
    /// Dump the flight recorder to a file; its path comes back in `StatusReport::recorder_path`.
    Dump = 13,
}

impl RequestKind {
    /// Every kind, in wire-value order.
    pub const ALL: [RequestKind; 13] = [
        RequestKind::Status,
        RequestKind::UploadBegin,
        RequestKind::UploadChunk,
        RequestKind::UploadCommit,
        RequestKind::Start,
        RequestKind::Stop,
        RequestKind::Hold,
        RequestKind::Resume,
        RequestKind::EStop,
        RequestKind::ResetFault,
        RequestKind::SetParams,
        RequestKind::StreamSetpoint,
        RequestKind::Dump,
    ];

    /// The wire value.
    pub const fn as_u32(self) -> u32 {
        self as u32
    }

    /// The kind with wire value `value`, if any.
    pub const fn from_u32(value: u32) -> Option<Self> {
        if value >= 1 && value as usize <= Self::ALL.len() {
            Some(Self::ALL[value as usize - 1])
        } else {
            None
        }
    }

    /// The lowercase name, as used on the client's command line.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Status => "status",
            Self::UploadBegin => "upload-begin",
            Self::UploadChunk => "upload-chunk",
            Self::UploadCommit => "upload-commit",
            Self::Start => "start",
            Self::Stop => "stop",
            Self::Hold => "hold",
            Self::Resume => "resume",
            Self::EStop => "estop",
            Self::ResetFault => "reset-fault",
            Self::SetParams => "set-params",
            Self::StreamSetpoint => "stream-setpoint",
            Self::Dump => "dump",
        }
    }
}

/// `TrajPoint::flags` bit: `qd_rad_s` holds velocities; otherwise the daemon derives them.
pub const POINT_FLAG_HAS_VELOCITY: u32 = 1 << 0;

/// One trajectory knot: time, positions and (optionally) velocities of every joint.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("tdcim::TrajPoint/v3")]
pub struct TrajPoint {
    /// Time from the trajectory's start, s; strictly increasing along a trajectory.
    pub t_s: f64,
    /// Joint positions, rad.
    pub q_rad: [f64; MAX_JOINTS],
    /// Joint velocities, rad/s (valid if `POINT_FLAG_HAS_VELOCITY`).
    pub qd_rad_s: [f64; MAX_JOINTS],
    /// `POINT_FLAG_*` bits.
    pub flags: u32,
    // Explicit padding, always 0: the layout has no implicit holes.
    pub(crate) _reserved0: u32,
}

impl TrajPoint {
    /// A point with all bytes zero.
    pub const fn zeroed() -> Self {
        Self {
            t_s: 0.0,
            q_rad: [0.0; MAX_JOINTS],
            qd_rad_s: [0.0; MAX_JOINTS],
            flags: 0,
            _reserved0: 0,
        }
    }
}

/// `ControlParams::controller`: independent-joint PD with `Mbar` feed-forward.
pub const CONTROLLER_PD: u32 = 0;
/// `ControlParams::controller`: time delay control (TDC).
pub const CONTROLLER_TDC: u32 = 1;
/// `ControlParams::controller`: TDC with internal model (TDCIM).
pub const CONTROLLER_TDCIM: u32 = 2;

/// `ClientRequest::param_mask` bit: apply `ControlParams::mbar`.
pub const PARAM_MBAR: u32 = 1 << 0;
/// `param_mask` bit: apply `ControlParams::kd_per_s`.
pub const PARAM_KD: u32 = 1 << 1;
/// `param_mask` bit: apply `ControlParams::kp_per_s2`.
pub const PARAM_KP: u32 = 1 << 2;
/// `param_mask` bit: apply `ControlParams::torque_limit_nm`.
pub const PARAM_TORQUE_LIMIT: u32 = 1 << 3;
/// `param_mask` bit: apply `ControlParams::tde_cutoff_hz`.
pub const PARAM_TDE_CUTOFF: u32 = 1 << 4;
/// `param_mask` bit: apply `ControlParams::controller`.
pub const PARAM_CONTROLLER: u32 = 1 << 5;

/// Controller parameters carried by a `SetParams` request (mirrors tdcim-control's
/// `JointGains`/`ControllerConfig`; the daemon converts and validates).
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("tdcim::ControlParams/v3")]
pub struct ControlParams {
    /// Constant inertia estimate `Mbar` per joint (kg m² for a revolute joint), > 0.
    pub mbar: [f64; MAX_JOINTS],
    /// Derivative gain of the desired error dynamics per joint, 1/s.
    pub kd_per_s: [f64; MAX_JOINTS],
    /// Proportional gain of the desired error dynamics per joint, 1/s².
    pub kp_per_s2: [f64; MAX_JOINTS],
    /// Symmetric torque limit per joint, Nm; `f64::INFINITY` means none.
    pub torque_limit_nm: [f64; MAX_JOINTS],
    /// Cut-off of the delay-estimate low-pass, Hz; 0 disables it.
    pub tde_cutoff_hz: f64,
    /// `CONTROLLER_*`.
    pub controller: u32,
    // Explicit padding, always 0: the layout has no implicit holes.
    pub(crate) _reserved0: u32,
}

impl ControlParams {
    /// Parameters with all bytes zero.
    pub const fn zeroed() -> Self {
        Self {
            mbar: [0.0; MAX_JOINTS],
            kd_per_s: [0.0; MAX_JOINTS],
            kp_per_s2: [0.0; MAX_JOINTS],
            torque_limit_nm: [0.0; MAX_JOINTS],
            tde_cutoff_hz: 0.0,
            controller: CONTROLLER_PD,
            _reserved0: 0,
        }
    }
}

/// [`ClientRequest::flags`] of `UploadCommit`: while a trajectory runs, queue this one to start
/// when it ends (its first point must match the running trajectory's last one); in Ready, start
/// at once.
pub const UPLOAD_FLAG_QUEUE: u32 = 1 << 0;
/// [`ClientRequest::flags`] of `UploadCommit`: while a trajectory runs, splice this one onto it
/// C2-continuously `trajectory.splice_lead_s` ahead of its clock (its first point must be
/// within tolerance of the running trajectory's position there); in Ready, start at once. Not
/// together with [`UPLOAD_FLAG_QUEUE`].
pub const UPLOAD_FLAG_SPLICE: u32 = 1 << 1;

/// A command from a client to the daemon. Fields a kind does not use are ignored (keep them
/// zero).
///
/// Written by tdcim-client; read by tdcimd's gateway thread.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("tdcim::ClientRequest/v3")]
pub struct ClientRequest {
    /// Magic [`REQUEST_MAGIC`], ABI version, joint count of the points/params (0 if none).
    pub header: FrameHeader,
    /// [`RequestKind`] wire value.
    pub kind: u32,
    /// Client-chosen id, echoed in the response.
    pub request_id: u32,
    /// Client-chosen trajectory id (upload and `Start`), nonzero.
    pub trajectory_id: u32,
    /// Index of this chunk within the upload, from 0 (`UploadChunk`).
    pub chunk_index: u32,
    /// Number of valid entries in `points`, at most [`MAX_POINTS_PER_CHUNK`].
    pub n_points: u32,
    /// Total number of points of the trajectory (`UploadBegin`, `UploadCommit`).
    pub total_points: u32,
    /// Kind-specific flags: `UploadCommit` takes [`UPLOAD_FLAG_QUEUE`] or
    /// [`UPLOAD_FLAG_SPLICE`]; other kinds none (keep 0).
    pub flags: u32,
    /// `PARAM_*` bits: which fields of `params` a `SetParams` applies.
    pub param_mask: u32,
    /// Parameters (`SetParams`).
    pub params: ControlParams,
    /// Trajectory points (`UploadChunk`, `StreamSetpoint`); `points[..n_points]` are valid.
    pub points: [TrajPoint; MAX_POINTS_PER_CHUNK],
}

impl ClientRequest {
    /// A request with all bytes zero, including the header (which then fails validation).
    pub const fn zeroed() -> Self {
        Self {
            header: FrameHeader::zeroed(),
            kind: 0,
            request_id: 0,
            trajectory_id: 0,
            chunk_index: 0,
            n_points: 0,
            total_points: 0,
            flags: 0,
            param_mask: 0,
            params: ControlParams::zeroed(),
            points: [TrajPoint::zeroed(); MAX_POINTS_PER_CHUNK],
        }
    }

    /// A zeroed request of `kind` with a valid header (`n_joints` 0 if the kind has no joint
    /// data).
    pub const fn new(kind: RequestKind, request_id: u32, n_joints: u16) -> Self {
        let mut request = Self::zeroed();
        request.header = FrameHeader::new(REQUEST_MAGIC, n_joints);
        request.kind = kind.as_u32();
        request.request_id = request_id;
        request
    }

    /// Checks the header, the kind and `n_points`; returns the kind.
    pub const fn validate(&self) -> Result<RequestKind, RequestError> {
        if let Err(error) = self.header.validate_allow_no_joints(REQUEST_MAGIC) {
            return Err(RequestError::Header(error));
        }
        let Some(kind) = RequestKind::from_u32(self.kind) else {
            return Err(RequestError::UnknownKind { found: self.kind });
        };
        if self.n_points as usize > MAX_POINTS_PER_CHUNK {
            return Err(RequestError::TooManyPoints {
                found: self.n_points,
            });
        }
        Ok(kind)
    }

    /// The valid points, `points[..n_points]` (clamped to the capacity).
    pub fn valid_points(&self) -> &[TrajPoint] {
        let n = (self.n_points as usize).min(MAX_POINTS_PER_CHUNK);
        &self.points[..n]
    }
}

/// Why a [`ClientRequest`] was refused by [`ClientRequest::validate`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RequestError {
    /// The header is wrong.
    Header(HeaderError),
    /// `kind` is not a [`RequestKind`].
    UnknownKind {
        /// The refused wire value.
        found: u32,
    },
    /// `n_points` exceeds [`MAX_POINTS_PER_CHUNK`].
    TooManyPoints {
        /// The refused count.
        found: u32,
    },
}

impl fmt::Display for RequestError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::Header(error) => write!(f, "bad request header: {error}"),
            Self::UnknownKind { found } => write!(f, "unknown request kind {found}"),
            Self::TooManyPoints { found } => write!(
                f,
                "{found} points in one request, at most {MAX_POINTS_PER_CHUNK} allowed"
            ),
        }
    }
}

impl core::error::Error for RequestError {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            Self::Header(error) => Some(error),
            _ => None,
        }
    }
}

/// The daemon's status, carried in every [`ClientResponse`].
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("tdcim::StatusReport/v3")]
pub struct StatusReport {
    /// Daemon state (`STATE_*`).
    pub state: u32,
    /// Active fault (`FAULT_*`), [`FAULT_NONE`] if none.
    pub fault_code: u32,
    /// Last completed cycle number.
    pub cycle: u64,
    /// Total cycle overruns.
    pub overrun_count: u64,
    /// Total cycles without a fresh sensor frame.
    pub sensor_misses: u64,
    /// Total telemetry records dropped.
    pub telemetry_drops: u64,
    /// Id of the committed (or running) trajectory, 0 if none.
    pub trajectory_id: u32,
    /// Number of points of that trajectory.
    pub trajectory_points: u32,
    /// `TELEMETRY_FLAG_*` bits of the last cycle.
    pub flags: u32,
    /// Number of valid bytes in `recorder_path`.
    pub recorder_path_len: u32,
    /// UTF-8 path of the last flight-recorder file written completely (empty if none; in the
    /// answer to a `Dump`, the file that dump is being written to); use
    /// [`Self::recorder_path`] / [`Self::set_recorder_path`].
    pub recorder_path: [u8; RECORDER_PATH_CAPACITY],
    /// The daemon's joint names in joint order (entries at and above the response header's
    /// `n_joints` are empty): UTF-8, NUL padded; use [`Self::joint_name`] /
    /// [`Self::set_joint_name`].
    pub joint_names: [[u8; JOINT_NAME_SLOT]; MAX_JOINTS],
    /// Most points an uploaded trajectory may have (`trajectory.max_points`; at least 2).
    pub max_trajectory_points: u32,
    // Explicit padding, always 0: the layout has no implicit holes.
    pub(crate) _reserved0: u32,
    /// Per joint, the lowest position an uploaded trajectory may reach, rad (`-inf`: none).
    pub position_min_rad: [f64; MAX_JOINTS],
    /// Per joint, the highest position an uploaded trajectory may reach, rad (`inf`: none).
    pub position_max_rad: [f64; MAX_JOINTS],
    /// Per joint, the largest speed of an uploaded trajectory, rad/s (`inf`: none).
    pub velocity_limit_rad_s: [f64; MAX_JOINTS],
    /// Per joint, the largest acceleration of an uploaded trajectory, rad/s² (`inf`: none).
    pub acceleration_limit_rad_s2: [f64; MAX_JOINTS],
    /// Telemetry CSV rows the daemon could not write (`--telemetry-csv` on a full disk, ...).
    pub csv_rows_lost: u64,
    /// Flight-recorder captures the daemon could not write.
    pub recorder_failures: u64,
    /// Per joint, the largest jerk of an uploaded trajectory, rad/s³ (`inf`: none).
    pub jerk_limit_rad_s3: [f64; MAX_JOINTS],
}

impl StatusReport {
    /// A report with all bytes zero (`STATE_INIT`, no fault).
    pub const fn zeroed() -> Self {
        Self {
            state: STATE_INIT,
            fault_code: FAULT_NONE,
            cycle: 0,
            overrun_count: 0,
            sensor_misses: 0,
            telemetry_drops: 0,
            trajectory_id: 0,
            trajectory_points: 0,
            flags: 0,
            recorder_path_len: 0,
            recorder_path: [0; RECORDER_PATH_CAPACITY],
            joint_names: [[0; JOINT_NAME_SLOT]; MAX_JOINTS],
            max_trajectory_points: 0,
            _reserved0: 0,
            position_min_rad: [0.0; MAX_JOINTS],
            position_max_rad: [0.0; MAX_JOINTS],
            velocity_limit_rad_s: [0.0; MAX_JOINTS],
            acceleration_limit_rad_s2: [0.0; MAX_JOINTS],
            csv_rows_lost: 0,
            recorder_failures: 0,
            jerk_limit_rad_s3: [0.0; MAX_JOINTS],
        }
    }

    /// Stores `path`, truncated at a char boundary to [`RECORDER_PATH_CAPACITY`] bytes; returns
    /// `true` if it had to be truncated.
    pub fn set_recorder_path(&mut self, path: &str) -> bool {
        let len = encode_str_truncated(&mut self.recorder_path, path);
        self.recorder_path_len = len as u32;
        len < path.len()
    }

    /// The stored path (the valid UTF-8 prefix, whatever the peer wrote).
    pub fn recorder_path(&self) -> &str {
        decode_str(&self.recorder_path, self.recorder_path_len)
    }

    /// Stores the name of joint `joint_idx`, NUL padded. Returns `false` (and stores nothing)
    /// if `joint_idx` is not below [`MAX_JOINTS`], or if `name` is longer than
    /// [`JOINT_NAME_MAX_BYTES`] or contains a NUL: a joint name is never truncated.
    pub fn set_joint_name(&mut self, joint_idx: usize, name: &str) -> bool {
        let Some(slot) = self.joint_names.get_mut(joint_idx) else {
            return false;
        };
        if name.len() > JOINT_NAME_MAX_BYTES || name.as_bytes().contains(&0) {
            return false;
        }
        encode_str_truncated(slot, name);
        true
    }

    /// The name of joint `joint_idx`: the bytes up to the first NUL (the valid UTF-8 prefix,
    /// whatever the peer wrote); empty if `joint_idx` is not below [`MAX_JOINTS`].
    pub fn joint_name(&self, joint_idx: usize) -> &str {
        let Some(slot) = self.joint_names.get(joint_idx) else {
            return "";
        };
        let len = slot
            .iter()
            .position(|&byte| byte == 0)
            .unwrap_or(slot.len());
        decode_str(slot, len as u32)
    }
}

/// `ClientResponse::outcome`: the request was refused (see `reject_code` and the message).
pub const RESPONSE_REJECTED: u32 = 0;
/// `ClientResponse::outcome`: the request was accepted.
pub const RESPONSE_ACCEPTED: u32 = 1;

/// `ClientResponse::reject_code`: none (accepted).
pub const REJECT_NONE: u32 = 0;
/// Reject code: the request failed [`ClientRequest::validate`] (header, kind, point count).
pub const REJECT_BAD_REQUEST: u32 = 1;
/// Reject code: not allowed in the current state (e.g. `Start` while in fault).
pub const REJECT_INVALID_STATE: u32 = 2;
/// Reject code: an argument is out of range (joint count, non-finite value, bad parameter).
pub const REJECT_INVALID_ARGUMENT: u32 = 3;
/// Reject code: upload out of order (no `UploadBegin`, wrong `chunk_index`, id mismatch).
pub const REJECT_UPLOAD_SEQUENCE: u32 = 4;
/// Reject code: the trajectory does not fit the daemon's preallocated capacity.
pub const REJECT_CAPACITY: u32 = 5;
/// Reject code: the trajectory is invalid (time not increasing, limits exceeded, far from the
/// current position).
pub const REJECT_INVALID_TRAJECTORY: u32 = 6;
/// Reject code: the daemon is busy (the RT thread did not take the hand-over in time).
pub const REJECT_BUSY: u32 = 7;
/// Reject code: an internal error (e.g. the flight-recorder dump failed); see the message.
pub const REJECT_INTERNAL: u32 = 8;

/// The daemon's answer to one [`ClientRequest`].
///
/// Written by tdcimd's gateway thread; read by tdcim-client.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("tdcim::ClientResponse/v3")]
pub struct ClientResponse {
    /// Magic [`RESPONSE_MAGIC`], ABI version, the daemon's joint count.
    pub header: FrameHeader,
    /// `ClientRequest::request_id` of the request answered.
    pub request_id: u32,
    /// `ClientRequest::kind` of the request answered (echoed as received).
    pub kind: u32,
    /// [`RESPONSE_ACCEPTED`] or [`RESPONSE_REJECTED`].
    pub outcome: u32,
    /// `REJECT_*` code, [`REJECT_NONE`] if accepted.
    pub reject_code: u32,
    /// Number of valid bytes in `message`.
    pub message_len: u32,
    // Explicit padding, always 0: the layout has no implicit holes.
    pub(crate) _reserved0: u32,
    /// Human-readable UTF-8 detail (why rejected, or what was done); use [`Self::message`] /
    /// [`Self::set_message`].
    pub message: [u8; MESSAGE_CAPACITY],
    /// The daemon's status after handling the request.
    pub status: StatusReport,
}

impl ClientResponse {
    /// A response with all bytes zero, including the header (which then fails validation).
    pub const fn zeroed() -> Self {
        Self {
            header: FrameHeader::zeroed(),
            request_id: 0,
            kind: 0,
            outcome: RESPONSE_REJECTED,
            reject_code: REJECT_NONE,
            message_len: 0,
            _reserved0: 0,
            message: [0; MESSAGE_CAPACITY],
            status: StatusReport::zeroed(),
        }
    }

    /// An accepted response to `request` with an empty message and a zeroed status.
    pub const fn accepted(request: &ClientRequest, n_joints: u16) -> Self {
        let mut response = Self::zeroed();
        response.header = FrameHeader::new(RESPONSE_MAGIC, n_joints);
        response.request_id = request.request_id;
        response.kind = request.kind;
        response.outcome = RESPONSE_ACCEPTED;
        response
    }

    /// A rejected response to `request` with `reject_code` and `message` (truncated to
    /// [`MESSAGE_CAPACITY`] bytes at a char boundary).
    pub fn rejected(
        request: &ClientRequest,
        n_joints: u16,
        reject_code: u32,
        message: &str,
    ) -> Self {
        let mut response = Self::accepted(request, n_joints);
        response.outcome = RESPONSE_REJECTED;
        response.reject_code = reject_code;
        response.set_message(message);
        response
    }

    /// Checks the header (`n_joints` 0 allowed).
    pub const fn validate(&self) -> Result<(), HeaderError> {
        self.header.validate_allow_no_joints(RESPONSE_MAGIC)
    }

    /// Whether the request was accepted.
    pub const fn is_accepted(&self) -> bool {
        self.outcome == RESPONSE_ACCEPTED
    }

    /// Stores `message`, truncated at a char boundary to [`MESSAGE_CAPACITY`] bytes; returns
    /// `true` if it had to be truncated.
    pub fn set_message(&mut self, message: &str) -> bool {
        let len = encode_str_truncated(&mut self.message, message);
        self.message_len = len as u32;
        len < message.len()
    }

    /// The stored message (the valid UTF-8 prefix, whatever the peer wrote).
    pub fn message(&self) -> &str {
        decode_str(&self.message, self.message_len)
    }
}
