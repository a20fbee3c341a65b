//! `SensorFrame`: one sample of the plant's joint state, written by the plant, read by the
//! daemon's RT thread.

use iceoryx2::prelude::ZeroCopySend;

use crate::{FrameHeader, HeaderError, MAX_JOINTS, SENSOR_MAGIC};

/// `SensorFrame::plant_status` bit: the plant applies commanded torques (drives enabled).
pub const PLANT_TORQUE_ENABLED: u32 = 1 << 0;
/// `SensorFrame::plant_status` bit: the plant's command watchdog tripped (no fresh command in
/// time); it has disabled torque until it sees commands again.
pub const PLANT_WATCHDOG_TRIPPED: u32 = 1 << 1;
/// `SensorFrame::plant_status` bit: the plant runs in lockstep mode (each command advances its
/// simulated clock by `CommandFrame::period_ns`).
pub const PLANT_LOCKSTEP: u32 = 1 << 2;
/// `SensorFrame::plant_status` bit: the plant reports a fault of its own (see `joint_status`).
pub const PLANT_FAULT: u32 = 1 << 3;

/// `SensorFrame::joint_status` bit: this joint's measurements are valid.
pub const JOINT_STATUS_VALID: u32 = 1 << 0;
/// `SensorFrame::joint_status` bit: this joint's drive applies torque.
pub const JOINT_STATUS_TORQUE_ENABLED: u32 = 1 << 1;
/// `SensorFrame::joint_status` bit: this joint is at or beyond a position limit.
pub const JOINT_STATUS_POSITION_LIMIT: u32 = 1 << 2;
/// `SensorFrame::joint_status` bit: this joint's drive limited the commanded torque.
pub const JOINT_STATUS_TORQUE_SATURATED: u32 = 1 << 3;
/// `SensorFrame::joint_status` bit: this joint's drive reports a fault.
pub const JOINT_STATUS_FAULT: u32 = 1 << 4;

/// One sample of the plant: joint positions, velocities and measured torques.
///
/// Written by the plant (plant-sim `serve`, or a hardware bridge); read by tdcimd's RT thread.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("tdcim::SensorFrame/v3")]
pub struct SensorFrame {
    /// Magic [`SENSOR_MAGIC`], ABI version, number of joints in use.
    pub header: FrameHeader,
    /// Sample sequence number; starts at 1 and increases by one per published sample.
    pub seq: u64,
    /// `CLOCK_MONOTONIC` time at which the sample was taken, in ns.
    pub monotonic_ns: u64,
    /// The plant's simulated time of this sample, in ns (lockstep time base; equal to the
    /// integrated wall time in real-time mode; 0 for hardware).
    pub sim_time_ns: u64,
    /// `CommandFrame::seq` of the last command the plant applied before this sample; 0 if none.
    pub applied_command_seq: u64,
    /// Plant status bits (`PLANT_*`).
    pub plant_status: u32,
    // Explicit padding, always 0: the layout has no implicit holes.
    pub(crate) _reserved0: u32,
    /// Per-joint status bits (`JOINT_STATUS_*`).
    pub joint_status: [u32; MAX_JOINTS],
    /// Joint positions, rad.
    pub q_rad: [f64; MAX_JOINTS],
    /// Joint velocities, rad/s.
    pub qd_rad_s: [f64; MAX_JOINTS],
    /// Measured joint torques, Nm (0 where the plant has no torque sensing).
    pub tau_measured_nm: [f64; MAX_JOINTS],
}

impl SensorFrame {
    /// A frame with all bytes zero, including the header (which then fails validation).
    pub const fn zeroed() -> Self {
        Self {
            header: FrameHeader::zeroed(),
            seq: 0,
            monotonic_ns: 0,
            sim_time_ns: 0,
            applied_command_seq: 0,
            plant_status: 0,
            _reserved0: 0,
            joint_status: [0; MAX_JOINTS],
            q_rad: [0.0; MAX_JOINTS],
            qd_rad_s: [0.0; MAX_JOINTS],
            tau_measured_nm: [0.0; MAX_JOINTS],
        }
    }

    /// A zeroed frame with a valid header for `n_joints` joints.
    pub const fn new(n_joints: u16) -> Self {
        let mut frame = Self::zeroed();
        frame.header = FrameHeader::new(SENSOR_MAGIC, n_joints);
        frame
    }

    /// Checks the header (magic, version, 1..=[`MAX_JOINTS`] joints).
    pub const fn validate(&self) -> Result<(), HeaderError> {
        self.header.validate(SENSOR_MAGIC)
    }
}
