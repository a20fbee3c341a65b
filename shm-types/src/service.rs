//! iceoryx2 service names of tdcim, and a fixed-capacity helper that prefixes them with an
//! instance name so that several private instances (for example parallel tests) can run at once.

use core::fmt;

/// Sensor frames, plant → daemon (publish-subscribe of [`SensorFrame`](crate::SensorFrame)).
pub const SENSOR_SERVICE: &str = "tdcim/sensor";
/// Torque commands, daemon → plant (publish-subscribe of [`CommandFrame`](crate::CommandFrame)).
pub const COMMAND_SERVICE: &str = "tdcim/command";
/// Per-cycle telemetry, daemon → clients (publish-subscribe of
/// [`TelemetryFrame`](crate::TelemetryFrame)).
pub const TELEMETRY_SERVICE: &str = "tdcim/telemetry";
/// Client commands (request-response: [`ClientRequest`](crate::ClientRequest) →
/// [`ClientResponse`](crate::ClientResponse)).
pub const CONTROL_SERVICE: &str = "tdcim/control";

/// Service attribute of the plant's sensor and command services: how the plant is paced,
/// [`PLANT_MODE_LOCKSTEP`] or [`PLANT_MODE_REAL_TIME`]. Defined by the plant when it creates
/// them; tdcimd refuses a plant whose mode or joint count is not its own.
pub const PLANT_ATTRIBUTE_MODE: &str = "tdcim.plant.mode";
/// Service attribute of the plant's services: its joint count, in decimal.
pub const PLANT_ATTRIBUTE_JOINTS: &str = "tdcim.plant.joints";
/// [`PLANT_ATTRIBUTE_MODE`] of a plant whose simulated clock advances one period per command.
pub const PLANT_MODE_LOCKSTEP: &str = "lockstep";
/// [`PLANT_ATTRIBUTE_MODE`] of a plant that integrates wall-clock time.
pub const PLANT_MODE_REAL_TIME: &str = "real-time";

/// Capacity of a [`ServiceNameBuf`]; iceoryx2's own limit for a service name.
pub const SERVICE_NAME_CAPACITY: usize = 255;
/// Longest accepted instance name, bytes.
pub const INSTANCE_NAME_MAX_LEN: usize = 64;

/// Why [`ServiceNameBuf::new`] refused its input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ServiceNameError {
    /// The instance name is longer than [`INSTANCE_NAME_MAX_LEN`].
    InstanceTooLong {
        /// Its length in bytes.
        len: usize,
    },
    /// The instance name has a byte other than ASCII letters, digits, `-`, `_` and `.`.
    InvalidInstanceByte {
        /// Byte index of the first offending byte.
        index: usize,
    },
    /// The base name is empty.
    EmptyBase,
    /// `instance/base` is longer than [`SERVICE_NAME_CAPACITY`].
    TooLong {
        /// The length it would have, bytes.
        len: usize,
    },
}

impl fmt::Display for ServiceNameError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::InstanceTooLong { len } => write!(
                f,
                "instance name is {len} bytes long, at most {INSTANCE_NAME_MAX_LEN} allowed"
            ),
            Self::InvalidInstanceByte { index } => write!(
                f,
                "instance name byte {index} is not an ASCII letter, digit, '-', '_' or '.'"
            ),
            Self::EmptyBase => f.write_str("empty service base name"),
            Self::TooLong { len } => write!(
                f,
                "service name would be {len} bytes long, at most {SERVICE_NAME_CAPACITY} allowed"
            ),
        }
    }
}

impl core::error::Error for ServiceNameError {}

/// A service name built without allocation: `base` alone, or `instance/base`.
///
/// Pass [`Self::as_str`] to iceoryx2, e.g. `node.service_builder(&name.as_str().try_into()?)`.
#[derive(Clone, Copy)]
pub struct ServiceNameBuf {
    len: usize,
    bytes: [u8; SERVICE_NAME_CAPACITY],
}

impl ServiceNameBuf {
    /// `base` prefixed with `instance` and a `/`; an empty `instance` gives `base` unchanged.
    pub fn new(instance: &str, base: &str) -> Result<Self, ServiceNameError> {
        if instance.len() > INSTANCE_NAME_MAX_LEN {
            return Err(ServiceNameError::InstanceTooLong {
                len: instance.len(),
            });
        }
        if let Some(index) = instance
            .bytes()
            .position(|b| !(b.is_ascii_alphanumeric() || b == b'-' || b == b'_' || b == b'.'))
        {
            return Err(ServiceNameError::InvalidInstanceByte { index });
        }
        if base.is_empty() {
            return Err(ServiceNameError::EmptyBase);
        }
        let separator = if instance.is_empty() { 0 } else { 1 };
        let len = instance.len() + separator + base.len();
        if len > SERVICE_NAME_CAPACITY {
            return Err(ServiceNameError::TooLong { len });
        }
        let mut bytes = [0; SERVICE_NAME_CAPACITY];
        bytes[..instance.len()].copy_from_slice(instance.as_bytes());
        if separator == 1 {
            bytes[instance.len()] = b'/';
        }
        bytes[instance.len() + separator..len].copy_from_slice(base.as_bytes());
        Ok(Self { len, bytes })
    }

    /// The name.
    pub fn as_str(&self) -> &str {
        // Built only from two `&str`s and an ASCII `/`, so it is valid UTF-8 and the fallback is
        // never taken.
        core::str::from_utf8(&self.bytes[..self.len]).unwrap_or("")
    }
}

impl fmt::Display for ServiceNameBuf {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl fmt::Debug for ServiceNameBuf {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_tuple("ServiceNameBuf")
            .field(&self.as_str())
            .finish()
    }
}

impl PartialEq for ServiceNameBuf {
    fn eq(&self, other: &Self) -> bool {
        self.as_str() == other.as_str()
    }
}

impl Eq for ServiceNameBuf {}

/// Shorthand for [`ServiceNameBuf::new`].
pub fn service_name(instance: &str, base: &str) -> Result<ServiceNameBuf, ServiceNameError> {
    ServiceNameBuf::new(instance, base)
}
