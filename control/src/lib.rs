//! Pure TDC / TDCIM / PD control core: the control laws, the acceleration estimate, saturation
//! with anti-windup, reference trajectories and the stability check.
//!
//! This crate does no I/O, reads no clock, starts no thread, logs nothing and never allocates
//! in [`Controller::step`]: time and the measured sample period arrive as arguments
//! ([`StepInput::now`], [`StepInput::dt`]). Everything that talks to the world (the daemon, the
//! plant simulator) is an adapter around it.
//!
//! Joint count is a run-time value up to the compile-time maximum [`MAX_JOINTS`]; every
//! per-joint quantity lives in a fixed `[f64; MAX_JOINTS]` array ([`JointArray`]).
#![forbid(unsafe_code)]
#![deny(missing_docs)]

mod config;
mod controller;
mod filter;
mod spec;
pub mod spline;
pub mod stability;
pub mod trajectory;

pub use config::{
    AccelSource, Compact, ConfigError, ControllerConfig, ControllerKind, JointGains,
    MAX_ACTUATION_DELAY_CYCLES, TdcimForm,
};
pub use controller::{Controller, Diagnostics, StepInput, StepOutput, StepStatus};
pub use filter::LowPass;
pub use spec::{ControllerOptions, ControllerSpec, MbarSpec, SpecError, TableKey, check_per_joint};

/// The largest number of joints one controller drives. The shared-memory ABI uses the same bound.
pub const MAX_JOINTS: usize = 16;

/// One value per joint; entries at and above the configured joint count are unused (kept 0).
pub type JointArray = [f64; MAX_JOINTS];

/// A point in time or a duration, in nanoseconds of a monotonic clock chosen by the caller.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Nanos(pub u64);

impl Nanos {
    /// Nanoseconds in one second.
    pub const PER_SECOND: u64 = 1_000_000_000;

    /// The value in seconds.
    pub fn as_secs_f64(self) -> f64 {
        self.0 as f64 * 1e-9
    }

    /// A duration from seconds, rounded to the nearest nanosecond (negative values give 0).
    pub fn from_secs_f64(seconds: f64) -> Nanos {
        if seconds.is_finite() && seconds > 0.0 {
            Nanos((seconds * 1e9).round() as u64)
        } else {
            Nanos(0)
        }
    }
}
