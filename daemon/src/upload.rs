//! The gateway's trajectory upload: `UploadBegin` → `UploadChunk`s (consecutive
//! `chunk_index` from 0) → `UploadCommit`, assembled in a staging buffer preallocated at start.
//! Nothing reaches the RT thread before a successful commit; a new `UploadBegin` (or a client
//! that vanishes mid-upload) simply discards the staging buffer.

use tdcim_shm_types::{
    ClientRequest, MAX_POINTS_PER_CHUNK, REJECT_CAPACITY, REJECT_INTERNAL, REJECT_INVALID_ARGUMENT,
    REJECT_INVALID_TRAJECTORY, REJECT_UPLOAD_SEQUENCE, TrajPoint,
};

use crate::ring::ReferenceSlot;

/// Result of one upload step: an accept message, or a reject code and message.
pub type UploadResult = Result<String, (u32, String)>;

/// Per-joint limits an upload is checked against.
#[derive(Clone, Debug)]
pub struct UploadLimits {
    /// Joint names (for messages).
    pub joint_names: Vec<String>,
    /// `[min, max]` position per joint, rad.
    pub position_rad: Vec<[f64; 2]>,
    /// Velocity limit per joint, rad/s.
    pub velocity_rad_s: Vec<f64>,
    /// Allowed distance of the first point from the measured position, rad.
    pub start_tolerance_rad: f64,
}

/// Staging state of uploads.
pub struct Upload {
    limits: UploadLimits,
    staging: Vec<TrajPoint>,
    capacity: usize,
    in_progress: Option<InProgress>,
    committed: Option<(u32, u32)>,
}

#[derive(Clone, Copy)]
struct InProgress {
    trajectory_id: u32,
    total_points: u32,
    next_chunk: u32,
}

impl Upload {
    /// Preallocates room for `max_points` points.
    pub fn new(limits: UploadLimits, max_points: usize) -> Upload {
        Upload {
            limits,
            staging: Vec::with_capacity(max_points),
            capacity: max_points,
            in_progress: None,
            committed: None,
        }
    }

    /// The committed trajectory's id and point count, if any.
    pub fn committed(&self) -> Option<(u32, u32)> {
        self.committed
    }

    /// The slot of the committed trajectory `trajectory_id`, if it is the committed one.
    pub fn take_committed_slot(&mut self, _trajectory_id: u32) -> Option<Box<ReferenceSlot>> {
        None
    }

    /// `UploadBegin`.
    pub fn begin(&mut self, request: &ClientRequest, n_joints: usize) -> UploadResult {
        self.in_progress = None;
        self.staging.clear();
        if request.trajectory_id == 0 {
            return Err((
                REJECT_INVALID_ARGUMENT,
                "trajectory_id must be nonzero".into(),
            ));
        }
        if request.header.n_joints as usize != n_joints {
            return Err((
                REJECT_INVALID_ARGUMENT,
                format!(
                    "the upload has {} joints, the daemon drives {n_joints} ({})",
                    request.header.n_joints,
                    self.limits.joint_names.join(", ")
                ),
            ));
        }
        let total = request.total_points as usize;
        if total < 2 || total > self.capacity {
            return Err((
                REJECT_CAPACITY,
                format!(
                    "{total} points, expected 2..={} (trajectory.max_points)",
                    self.capacity
                ),
            ));
        }
        self.in_progress = Some(InProgress {
            trajectory_id: request.trajectory_id,
            total_points: request.total_points,
            next_chunk: 0,
        });
        Ok(format!(
            "upload {} of {total} points begun; send chunks of up to {MAX_POINTS_PER_CHUNK} points",
            request.trajectory_id
        ))
    }

    /// `UploadChunk`.
    pub fn chunk(&mut self, request: &ClientRequest, n_joints: usize) -> UploadResult {
        let Some(mut progress) = self.in_progress else {
            return Err((
                REJECT_UPLOAD_SEQUENCE,
                "no UploadBegin before this chunk".into(),
            ));
        };
        if request.trajectory_id != progress.trajectory_id {
            return Err((
                REJECT_UPLOAD_SEQUENCE,
                format!(
                    "chunk for trajectory {}, but trajectory {} is being uploaded",
                    request.trajectory_id, progress.trajectory_id
                ),
            ));
        }
        if request.chunk_index != progress.next_chunk {
            return Err((
                REJECT_UPLOAD_SEQUENCE,
                format!(
                    "chunk {} out of order, expected chunk {}",
                    request.chunk_index, progress.next_chunk
                ),
            ));
        }
        if request.header.n_joints as usize != n_joints {
            return Err((
                REJECT_INVALID_ARGUMENT,
                "joint count differs from UploadBegin".into(),
            ));
        }
        let points = request.valid_points();
        if self.staging.len() + points.len() > progress.total_points as usize {
            return Err((
                REJECT_UPLOAD_SEQUENCE,
                format!("more points than the {} announced", progress.total_points),
            ));
        }
        self.staging.extend_from_slice(points);
        progress.next_chunk += 1;
        self.in_progress = Some(progress);
        Ok(format!(
            "{} of {} points staged",
            self.staging.len(),
            progress.total_points
        ))
    }

    /// `UploadCommit`: validates the whole staged trajectory and, if good, prepares a slot.
    pub fn commit(
        &mut self,
        request: &ClientRequest,
        measured_q_rad: &[f64],
        _ready: bool,
        _idle_slots: &mut Vec<Box<ReferenceSlot>>,
    ) -> UploadResult {
        let Some(progress) = self.in_progress.take() else {
            return Err((REJECT_UPLOAD_SEQUENCE, "no upload in progress".into()));
        };
        if request.trajectory_id != progress.trajectory_id
            || request.total_points != progress.total_points
            || self.staging.len() != progress.total_points as usize
        {
            self.staging.clear();
            return Err((
                REJECT_UPLOAD_SEQUENCE,
                format!(
                    "commit of trajectory {} with {} points, but {} points of trajectory {} were staged",
                    request.trajectory_id,
                    request.total_points,
                    self.staging.len(),
                    progress.trajectory_id
                ),
            ));
        }
        let result = self.validate(measured_q_rad);
        self.staging.clear();
        result?;
        Err((
            REJECT_INTERNAL,
            "trajectory valid, but running uploaded trajectories needs tdcim-control's spline \
             (not wired yet); use --trajectory"
                .into(),
        ))
    }

    fn validate(&self, measured_q_rad: &[f64]) -> Result<(), (u32, String)> {
        let limits = &self.limits;
        let n_joints = limits.joint_names.len();
        let mut previous_t_s = f64::NEG_INFINITY;
        for (point_idx, point) in self.staging.iter().enumerate() {
            if !(point.t_s.is_finite() && point.t_s > previous_t_s) {
                return Err((
                    REJECT_INVALID_TRAJECTORY,
                    format!(
                        "point {point_idx}: time {} s is not after the previous point",
                        point.t_s
                    ),
                ));
            }
            previous_t_s = point.t_s;
            for joint_idx in 0..n_joints {
                let name = &limits.joint_names[joint_idx];
                let q = point.q_rad[joint_idx];
                let [lower, upper] = limits.position_rad[joint_idx];
                if !q.is_finite() || q < lower || q > upper {
                    return Err((
                        REJECT_INVALID_TRAJECTORY,
                        format!(
                            "point {point_idx}, joint {name}: position {q} rad outside [{lower}, {upper}] rad"
                        ),
                    ));
                }
            }
        }
        if let Some(first) = self.staging.first() {
            for joint_idx in 0..n_joints {
                let distance = (first.q_rad[joint_idx] - measured_q_rad[joint_idx]).abs();
                if distance.is_nan() || distance > limits.start_tolerance_rad {
                    return Err((
                        REJECT_INVALID_TRAJECTORY,
                        format!(
                            "point 0, joint {}: {distance} rad from the measured position, at most {} rad allowed",
                            limits.joint_names[joint_idx], limits.start_tolerance_rad
                        ),
                    ));
                }
            }
        }
        Ok(())
    }
}
