//! `TelemetryFrame`: one record per control cycle (timing, state, per-joint signals), written
//! by the daemon, read by clients and recorders.

use iceoryx2::prelude::ZeroCopySend;

use crate::{FrameHeader, HeaderError, MAX_JOINTS, TELEMETRY_MAGIC};

/// Daemon state (`TelemetryFrame::state`, `StatusReport::state`): starting up, not yet ready.
pub const STATE_INIT: u32 = 0;
/// Daemon state: ready, holding the current position.
pub const STATE_READY: u32 = 1;
/// Daemon state: following a trajectory or streamed setpoints.
pub const STATE_RUNNING: u32 = 2;
/// Daemon state: ramping down to a stop.
pub const STATE_STOPPING: u32 = 3;
/// Daemon state: faulted; torque off until a fault reset.
pub const STATE_FAULT: u32 = 4;

/// Fault code (`fault_code` fields): no fault.
pub const FAULT_NONE: u32 = 0;
/// Fault code: no fresh sensor frame for too many cycles.
pub const FAULT_SENSOR_STALE: u32 = 1;
/// Fault code: a soft position limit was exceeded (velocity: [`FAULT_VELOCITY_LIMIT`]).
pub const FAULT_LIMIT_EXCEEDED: u32 = 2;
/// Fault code: the controller produced a non-finite torque (it was not sent).
pub const FAULT_NON_FINITE: u32 = 3;
/// Fault code: too many consecutive cycle overruns.
pub const FAULT_OVERRUN: u32 = 4;
/// Fault code: emergency stop requested.
pub const FAULT_ESTOP: u32 = 5;
/// Fault code: the plant process disappeared (dead iceoryx2 node).
pub const FAULT_PLANT_LOST: u32 = 6;
/// Fault code: a peer frame failed header validation (wrong magic, ABI version or joint count).
pub const FAULT_ABI_MISMATCH: u32 = 7;
/// Fault code: the plant reported a fault (`PLANT_FAULT`).
pub const FAULT_PLANT: u32 = 8;
/// Fault code: a joint's following error `|q_des - q|` exceeded its limit.
pub const FAULT_FOLLOWING_ERROR: u32 = 9;
/// Fault code: a joint's torque stayed saturated longer than allowed.
pub const FAULT_TORQUE_SATURATED: u32 = 10;
/// Fault code: the encoder is frozen (positions and velocities repeat bit for bit while the
/// reported velocity says the joint moves).
pub const FAULT_ENCODER_FROZEN: u32 = 11;
/// Fault code: the drive backend reported a fault (CAN EMCY, heartbeat lost, bus-off).
pub const FAULT_BACKEND: u32 = 12;
/// Fault code: a joint's velocity exceeded its limit.
pub const FAULT_VELOCITY_LIMIT: u32 = 13;
/// Fault code: a controlled stop did not come to rest in time (torque off).
pub const FAULT_STOP_TIMEOUT: u32 = 14;
/// Fault code: the reference the loop computed is non-finite or outside the soft limits
/// (position, velocity); it was not followed.
pub const FAULT_BAD_REFERENCE: u32 = 15;

/// `TelemetryFrame::flags` / `StatusReport::flags` bit: the trajectory is held (paused).
pub const TELEMETRY_FLAG_HOLDING: u32 = 1 << 0;
/// Flag bit: the loop runs in lockstep with the plant.
pub const TELEMETRY_FLAG_LOCKSTEP: u32 = 1 << 1;
/// Flag bit: setpoints come from `StreamSetpoint` requests rather than an uploaded trajectory.
pub const TELEMETRY_FLAG_STREAMING: u32 = 1 << 2;
/// Flag bit: no fresh sensor frame arrived this cycle (the previous one was reused).
pub const TELEMETRY_FLAG_SENSOR_MISS: u32 = 1 << 3;
/// Flag bit: this cycle overran its period.
pub const TELEMETRY_FLAG_OVERRUN: u32 = 1 << 4;
/// Flag bit: the controller's step was its warm-up (the first sample after a start or a
/// re-arm seeds its history; the torque is held), `StepStatus::Warmup`.
pub const TELEMETRY_FLAG_WARMUP: u32 = 1 << 5;
/// Flag bit: the measured period exceeded the controller's `max_dt`, so the delay estimate
/// was held for this step, `StepStatus::GapHeld`.
pub const TELEMETRY_FLAG_GAP_HELD: u32 = 1 << 6;

/// One control cycle as seen by the daemon.
///
/// Filled by tdcimd's RT thread into an in-process ring, published by its gateway thread; read
/// by tdcim-client and recorders. Counters are totals since the daemon started.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("tdcim::TelemetryFrame/v3")]
pub struct TelemetryFrame {
    /// Magic [`TELEMETRY_MAGIC`], ABI version, number of joints in use.
    pub header: FrameHeader,
    /// Cycle number; the first cycle is 1.
    pub cycle: u64,
    /// `CLOCK_MONOTONIC` deadline (planned wake-up) of this cycle, ns; in lockstep
    /// ([`TELEMETRY_FLAG_LOCKSTEP`]) the plant's simulated time of the measurement used
    /// (`SensorFrame::sim_time_ns`), so that recordings carry the simulated clock.
    pub monotonic_ns: u64,
    /// `SensorFrame::seq` used in this cycle.
    pub sensor_seq: u64,
    /// Actual wake-up minus planned wake-up, ns.
    pub wakeup_latency_ns: u64,
    /// Time spent waiting for (polling) the sensor frame, ns.
    pub sensor_wait_ns: u64,
    /// Time from the sensor frame to the command being sent (safety checks, reference, control
    /// step, limits), ns.
    pub compute_ns: u64,
    /// Total number of cycles that overran their period.
    pub overrun_count: u64,
    /// Total number of cycles without a fresh sensor frame.
    pub sensor_misses: u64,
    /// Total number of telemetry records dropped because the ring or a subscriber was full.
    pub telemetry_drops: u64,
    /// Daemon state (`STATE_*`).
    pub state: u32,
    /// Active fault (`FAULT_*`; daemon-specific codes may follow), [`FAULT_NONE`] if none.
    pub fault_code: u32,
    /// `TELEMETRY_FLAG_*` bits.
    pub flags: u32,
    /// Bit `i` set: joint `i`'s torque was saturated by the torque limit this cycle.
    pub saturated_mask: u32,
    /// Client-chosen id of the trajectory being followed (0: none).
    pub trajectory_id: u32,
    // Explicit padding, always 0: the layout has no implicit holes.
    pub(crate) _reserved0: u32,
    /// Time along the active trajectory, s (0 without one).
    pub trajectory_time_s: f64,
    /// Measured joint positions, rad.
    pub q_rad: [f64; MAX_JOINTS],
    /// Measured joint velocities, rad/s.
    pub qd_rad_s: [f64; MAX_JOINTS],
    /// Desired joint positions, rad.
    pub q_des_rad: [f64; MAX_JOINTS],
    /// Desired joint velocities, rad/s.
    pub qd_des_rad_s: [f64; MAX_JOINTS],
    /// Desired joint accelerations, rad/s².
    pub qdd_des_rad_s2: [f64; MAX_JOINTS],
    /// Tracking error `e = q_des - q`, rad.
    pub e_rad: [f64; MAX_JOINTS],
    /// Commanded torque after limits (the value sent in the `CommandFrame`), Nm.
    pub tau_nm: [f64; MAX_JOINTS],
    /// Time-delay estimate `Hhat` of the unknown dynamics, Nm.
    pub hhat_nm: [f64; MAX_JOINTS],
    /// TDCIM correction `eps` (internal-model error feedback), rad/s²; 0 for TDC and PD.
    pub eps: [f64; MAX_JOINTS],
}

impl TelemetryFrame {
    /// A frame with all bytes zero, including the header (which then fails validation).
    pub const fn zeroed() -> Self {
        Self {
            header: FrameHeader::zeroed(),
            cycle: 0,
            monotonic_ns: 0,
            sensor_seq: 0,
            wakeup_latency_ns: 0,
            sensor_wait_ns: 0,
            compute_ns: 0,
            overrun_count: 0,
            sensor_misses: 0,
            telemetry_drops: 0,
            state: STATE_INIT,
            fault_code: FAULT_NONE,
            flags: 0,
            saturated_mask: 0,
            trajectory_id: 0,
            _reserved0: 0,
            trajectory_time_s: 0.0,
            q_rad: [0.0; MAX_JOINTS],
            qd_rad_s: [0.0; MAX_JOINTS],
            q_des_rad: [0.0; MAX_JOINTS],
            qd_des_rad_s: [0.0; MAX_JOINTS],
            qdd_des_rad_s2: [0.0; MAX_JOINTS],
            e_rad: [0.0; MAX_JOINTS],
            tau_nm: [0.0; MAX_JOINTS],
            hhat_nm: [0.0; MAX_JOINTS],
            eps: [0.0; MAX_JOINTS],
        }
    }

    /// A zeroed frame with a valid header for `n_joints` joints.
    pub const fn new(n_joints: u16) -> Self {
        let mut frame = Self::zeroed();
        frame.header = FrameHeader::new(TELEMETRY_MAGIC, n_joints);
        frame
    }

    /// Checks the header (magic, version, 1..=[`MAX_JOINTS`] joints).
    pub const fn validate(&self) -> Result<(), HeaderError> {
        self.header.validate(TELEMETRY_MAGIC)
    }
}

/// The name of a `STATE_*` value, or `"unknown"`.
pub const fn state_name(state: u32) -> &'static str {
    match state {
        STATE_INIT => "init",
        STATE_READY => "ready",
        STATE_RUNNING => "running",
        STATE_STOPPING => "stopping",
        STATE_FAULT => "fault",
        _ => "unknown",
    }
}

/// The name of a `FAULT_*` value, or `"unknown"` (daemon-specific codes).
pub const fn fault_name(fault_code: u32) -> &'static str {
    match fault_code {
        FAULT_NONE => "none",
        FAULT_SENSOR_STALE => "sensor-stale",
        FAULT_LIMIT_EXCEEDED => "limit-exceeded",
        FAULT_NON_FINITE => "non-finite",
        FAULT_OVERRUN => "overrun",
        FAULT_ESTOP => "estop",
        FAULT_PLANT_LOST => "plant-lost",
        FAULT_ABI_MISMATCH => "abi-mismatch",
        FAULT_PLANT => "plant-fault",
        FAULT_FOLLOWING_ERROR => "following-error",
        FAULT_TORQUE_SATURATED => "torque-saturated",
        FAULT_ENCODER_FROZEN => "encoder-frozen",
        FAULT_BACKEND => "backend",
        FAULT_VELOCITY_LIMIT => "velocity-limit",
        FAULT_STOP_TIMEOUT => "stop-timeout",
        FAULT_BAD_REFERENCE => "bad-reference",
        _ => "unknown",
    }
}
