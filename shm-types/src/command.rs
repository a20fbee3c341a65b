//! `CommandFrame`: the torques the daemon's RT thread commands in answer to one sensor frame,
//! read by the plant.

use iceoryx2::prelude::ZeroCopySend;

use crate::{COMMAND_MAGIC, FrameHeader, HeaderError, MAX_JOINTS};

/// `CommandFrame::mode`: torque off; the plant ignores `torque_nm` and lets the joints go free
/// (or brakes them, as the drive defines).
pub const MODE_DISABLED: u32 = 0;
/// `CommandFrame::mode`: apply `torque_nm` to every joint enabled in `joint_enable_mask`.
pub const MODE_TORQUE: u32 = 1;

/// `CommandFrame::flags` bit: lockstep; the plant advances its simulated clock by exactly
/// `period_ns` with this command, then publishes the next sensor frame.
pub const COMMAND_FLAG_LOCKSTEP: u32 = 1 << 0;

/// A torque command answering one [`SensorFrame`](crate::SensorFrame).
///
/// Written by tdcimd's RT thread; read by the plant.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("tdcim::CommandFrame/v3")]
pub struct CommandFrame {
    /// Magic [`COMMAND_MAGIC`], ABI version, number of joints in use.
    pub header: FrameHeader,
    /// Command sequence number; starts at 1 and increases by one per published command.
    pub seq: u64,
    /// `SensorFrame::seq` of the sensor frame this command was computed from (0: none yet).
    pub answers_seq: u64,
    /// The daemon's control period, ns; in lockstep the plant advances by this much.
    pub period_ns: u64,
    /// `CLOCK_MONOTONIC` time just before the command was published, ns.
    pub sent_monotonic_ns: u64,
    /// `MODE_DISABLED` or `MODE_TORQUE`; any other value must be treated as disabled.
    pub mode: u32,
    /// `COMMAND_FLAG_*` bits.
    pub flags: u32,
    /// Bit `i` set: joint `i` is enabled (its torque is applied in `MODE_TORQUE`).
    pub joint_enable_mask: u32,
    // Explicit padding, always 0: the layout has no implicit holes.
    pub(crate) _reserved0: u32,
    /// Commanded joint torques, Nm; always finite (the daemon never sends a non-finite torque).
    pub torque_nm: [f64; MAX_JOINTS],
}

impl CommandFrame {
    /// A frame with all bytes zero, including the header (which then fails validation).
    pub const fn zeroed() -> Self {
        Self {
            header: FrameHeader::zeroed(),
            seq: 0,
            answers_seq: 0,
            period_ns: 0,
            sent_monotonic_ns: 0,
            mode: MODE_DISABLED,
            flags: 0,
            joint_enable_mask: 0,
            _reserved0: 0,
            torque_nm: [0.0; MAX_JOINTS],
        }
    }

    /// A zeroed, disabled command with a valid header for `n_joints` joints.
    pub const fn new(n_joints: u16) -> Self {
        let mut frame = Self::zeroed();
        frame.header = FrameHeader::new(COMMAND_MAGIC, n_joints);
        frame
    }

    /// Checks the header (magic, version, 1..=[`MAX_JOINTS`] joints).
    pub const fn validate(&self) -> Result<(), HeaderError> {
        self.header.validate(COMMAND_MAGIC)
    }

    /// Whether the plant should apply torque to joint `joint_idx`.
    pub const fn is_joint_enabled(&self, joint_idx: usize) -> bool {
        self.mode == MODE_TORQUE
            && joint_idx < MAX_JOINTS
            && self.joint_enable_mask & (1 << joint_idx) != 0
    }
}
