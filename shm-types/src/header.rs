//! The header every shared-memory frame starts with, and its validation.

use core::fmt;

use iceoryx2::prelude::ZeroCopySend;

use crate::{ABI_VERSION, MAX_JOINTS};

/// Magic of a [`SensorFrame`](crate::SensorFrame): `b"TDSF"` read as a native-endian `u32`.
pub const SENSOR_MAGIC: u32 = u32::from_ne_bytes(*b"TDSF");
/// Magic of a [`CommandFrame`](crate::CommandFrame): `b"TDCF"`.
pub const COMMAND_MAGIC: u32 = u32::from_ne_bytes(*b"TDCF");
/// Magic of a [`TelemetryFrame`](crate::TelemetryFrame): `b"TDTF"`.
pub const TELEMETRY_MAGIC: u32 = u32::from_ne_bytes(*b"TDTF");
/// Magic of a [`ClientRequest`](crate::ClientRequest): `b"TDRQ"`.
pub const REQUEST_MAGIC: u32 = u32::from_ne_bytes(*b"TDRQ");
/// Magic of a [`ClientResponse`](crate::ClientResponse): `b"TDRS"`.
pub const RESPONSE_MAGIC: u32 = u32::from_ne_bytes(*b"TDRS");

/// First field of every frame: what it is, which ABI it follows and how many joints it uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("tdcim::FrameHeader/v3")]
pub struct FrameHeader {
    /// One of the `*_MAGIC` constants; tells the frame type apart from garbage or zeroed memory.
    pub magic: u32,
    /// [`ABI_VERSION`] of the writer.
    pub abi_version: u16,
    /// Number of joints in use, 1..=[`MAX_JOINTS`] (0 is allowed only in client-channel messages
    /// that do not refer to joints).
    pub n_joints: u16,
}

impl FrameHeader {
    /// A header for the current [`ABI_VERSION`].
    pub const fn new(magic: u32, n_joints: u16) -> Self {
        Self {
            magic,
            abi_version: ABI_VERSION,
            n_joints,
        }
    }

    /// An all-zero header; it fails every validation.
    pub const fn zeroed() -> Self {
        Self {
            magic: 0,
            abi_version: 0,
            n_joints: 0,
        }
    }

    /// Checks magic, ABI version and that `n_joints` is in 1..=[`MAX_JOINTS`].
    pub const fn validate(&self, expected_magic: u32) -> Result<(), HeaderError> {
        self.check(expected_magic, false)
    }

    /// Like [`Self::validate`], but also accepts `n_joints == 0` ("not joint-specific").
    pub const fn validate_allow_no_joints(&self, expected_magic: u32) -> Result<(), HeaderError> {
        self.check(expected_magic, true)
    }

    /// The joint count as an index bound, if it is in range (0 counts as in range).
    pub const fn joint_count(&self) -> Option<usize> {
        let n = self.n_joints as usize;
        if n <= MAX_JOINTS { Some(n) } else { None }
    }

    const fn check(&self, expected_magic: u32, allow_zero_joints: bool) -> Result<(), HeaderError> {
        if self.magic != expected_magic {
            return Err(HeaderError::BadMagic {
                found: self.magic,
                expected: expected_magic,
            });
        }
        if self.abi_version != ABI_VERSION {
            return Err(HeaderError::VersionMismatch {
                found: self.abi_version,
                expected: ABI_VERSION,
            });
        }
        let n = self.n_joints as usize;
        if n > MAX_JOINTS || (n == 0 && !allow_zero_joints) {
            return Err(HeaderError::JointCountOutOfRange {
                found: self.n_joints,
            });
        }
        Ok(())
    }
}

/// Why a [`FrameHeader`] was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HeaderError {
    /// The magic is not the one of the expected frame type.
    BadMagic {
        /// The magic in the frame.
        found: u32,
        /// The magic the reader expected.
        expected: u32,
    },
    /// The writer uses another ABI version.
    VersionMismatch {
        /// The writer's version.
        found: u16,
        /// This crate's [`ABI_VERSION`].
        expected: u16,
    },
    /// `n_joints` is 0 (where not allowed) or above [`MAX_JOINTS`].
    JointCountOutOfRange {
        /// The refused count.
        found: u16,
    },
}

impl fmt::Display for HeaderError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::BadMagic { found, expected } => {
                write!(
                    f,
                    "bad frame magic {found:#010x}, expected {expected:#010x}"
                )
            }
            Self::VersionMismatch { found, expected } => {
                write!(f, "shm ABI version {found}, expected {expected}")
            }
            Self::JointCountOutOfRange { found } => {
                write!(f, "joint count {found} outside 1..={MAX_JOINTS}")
            }
        }
    }
}

impl core::error::Error for HeaderError {}
