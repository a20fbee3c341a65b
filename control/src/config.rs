//! Controller configuration: per-joint gains and limits, controller kind, acceleration source,
//! and its validation (the only place a configuration can fail).

use core::fmt;

use serde::{Deserialize, Serialize};

use crate::{JointArray, MAX_JOINTS, Nanos};

/// The largest actuation delay, in periods, the controller's history can pair
/// ([`ControllerConfig::actuation_delay_cycles`]).
pub const MAX_ACTUATION_DELAY_CYCLES: u8 = 4;

/// Which control law runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ControllerKind {
    /// Independent-joint PD with acceleration feed-forward through `Mbar`, no delay estimate.
    Pd,
    /// Time delay control, eq. (5)-(7).
    Tdc,
    /// Time delay control with internal model, eq. (18)-(23).
    Tdcim,
}

impl ControllerKind {
    /// The lowercase name used on command lines and in files.
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::Pd => "pd",
            ControllerKind::Tdc => "tdc",
            ControllerKind::Tdcim => "tdcim",
        }
    }
}

impl core::str::FromStr for ControllerKind {
    type Err = ConfigError;
    fn from_str(text: &str) -> Result<Self, Self::Err> {
        match text {
            "pd" => Ok(ControllerKind::Pd),
            "tdc" => Ok(ControllerKind::Tdc),
            "tdcim" => Ok(ControllerKind::Tdcim),
            _ => Err(ConfigError::UnknownControllerKind),
        }
    }
}

/// How TDCIM computes its correction `eps(t - L)`. Both give the same torques.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TdcimForm {
    /// `eps(t - L) = u(t - L) - q''(t - L)`, eq. (22).
    #[default]
    Direct,
    /// An internal model `Gm(s) = 1 / (s^2 + KD s + KP)` integrated alongside the loop; the
    /// feedback `(q_m'' - q'') + KD (q_m' - q') + KP (q_m - q)` is the correction.
    InternalModel,
}

/// Where the delayed acceleration `q''(t - L)` comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AccelSource {
    /// `(q'(t) - q'(t - L)) / dt`: exact for a zero-order-hold input on a pure inertia.
    #[default]
    Velocity,
    /// Second difference of positions with the measured periods.
    Position,
}

/// Gains and limits of one joint.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointGains {
    /// Constant inertia estimate `Mbar` (kg m^2 for a revolute joint), > 0.
    pub mbar: f64,
    /// Derivative gain of the desired error dynamics (1/s), >= 0.
    pub kd: f64,
    /// Proportional gain of the desired error dynamics (1/s^2), >= 0.
    pub kp: f64,
    /// Symmetric torque limit (Nm), > 0; `f64::INFINITY` means none.
    #[serde(default = "unlimited_torque")]
    pub torque_limit_nm: f64,
}

fn unlimited_torque() -> f64 {
    f64::INFINITY
}

impl JointGains {
    /// The paper's error dynamics (`KD = 20`, `KP = 100`) with the given `Mbar`, no torque limit.
    pub fn paper(mbar: f64) -> JointGains {
        JointGains {
            mbar,
            kd: 20.0,
            kp: 100.0,
            torque_limit_nm: f64::INFINITY,
        }
    }
}

/// Everything a [`crate::Controller`] needs; validated by [`ControllerConfig::validate`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControllerConfig {
    /// Number of joints in use, 1..=[`MAX_JOINTS`].
    pub n_joints: usize,
    /// The control law.
    pub kind: ControllerKind,
    /// Which TDCIM form runs (ignored by TDC and PD).
    pub tdcim_form: TdcimForm,
    /// Source of the acceleration estimate.
    pub accel_source: AccelSource,
    /// Cut-off of the first-order low-pass applied to the whole delay estimate
    /// (`Hhat` and `eps`), in Hz; `None` disables it.
    pub tde_cutoff_hz: Option<f64>,
    /// Whole periods between the step that computes a torque and the sample instant from
    /// which the plant carries it, beyond the one period of a zero-order hold: 0 when the
    /// torque acts at once (shared memory), 1 for CiA 402 drives with synchronous RPDOs (the
    /// torque computed from SYNC k is latched at SYNC k+1). The delay estimate then pairs the
    /// measured acceleration with the torque that produced it, `tau(t - (d + 1) L)`, and TDCIM's
    /// `u` with the same cycle. At most [`MAX_ACTUATION_DELAY_CYCLES`].
    pub actuation_delay_cycles: u8,
    /// Cut-off of a first-order low-pass on the acceleration estimate only (the delay
    /// estimate's `tau` term stays unfiltered), in Hz; `None` disables it.
    pub accel_cutoff_hz: Option<f64>,
    /// Nominal sample period; only used to bound the measured one (see [`Self::max_dt`]).
    pub nominal_period: Nanos,
    /// A measured period above this is treated as a gap: the delay estimate is held one cycle.
    pub max_dt: Nanos,
    /// Per-joint gains; entries at and above `n_joints` are ignored.
    pub joints: [JointGains; MAX_JOINTS],
}

impl ControllerConfig {
    /// A configuration with the paper's gains on every joint, 1 kHz, velocity-based acceleration.
    pub fn new(kind: ControllerKind, mbar: &[f64]) -> ControllerConfig {
        let mut joints = [JointGains::paper(1.0); MAX_JOINTS];
        for (joint, value) in joints.iter_mut().zip(mbar) {
            joint.mbar = *value;
        }
        ControllerConfig {
            n_joints: mbar.len(),
            kind,
            tdcim_form: TdcimForm::Direct,
            accel_source: AccelSource::Velocity,
            tde_cutoff_hz: None,
            actuation_delay_cycles: 0,
            accel_cutoff_hz: None,
            nominal_period: Nanos(1_000_000),
            max_dt: Nanos(50_000_000),
            joints,
        }
    }

    /// Checks every value; the error names the joint and the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.n_joints == 0 || self.n_joints > MAX_JOINTS {
            return Err(ConfigError::JointCount {
                n_joints: self.n_joints,
            });
        }
        for (joint_idx, joint) in self.joints[..self.n_joints].iter().enumerate() {
            if !(joint.mbar.is_finite() && joint.mbar > 0.0) {
                return Err(ConfigError::Gain {
                    joint_idx,
                    field: "mbar",
                    value: joint.mbar,
                });
            }
            if !(joint.kd.is_finite() && joint.kd >= 0.0) {
                return Err(ConfigError::Gain {
                    joint_idx,
                    field: "kd",
                    value: joint.kd,
                });
            }
            if !(joint.kp.is_finite() && joint.kp >= 0.0) {
                return Err(ConfigError::Gain {
                    joint_idx,
                    field: "kp",
                    value: joint.kp,
                });
            }
            if joint.torque_limit_nm.is_nan() || joint.torque_limit_nm <= 0.0 {
                return Err(ConfigError::Gain {
                    joint_idx,
                    field: "torque_limit_nm",
                    value: joint.torque_limit_nm,
                });
            }
        }
        if let Some(cutoff_hz) = self.tde_cutoff_hz
            && !(cutoff_hz.is_finite() && cutoff_hz > 0.0)
        {
            return Err(ConfigError::Cutoff { cutoff_hz });
        }
        if let Some(cutoff_hz) = self.accel_cutoff_hz
            && !(cutoff_hz.is_finite() && cutoff_hz > 0.0)
        {
            return Err(ConfigError::AccelCutoff { cutoff_hz });
        }
        if self.actuation_delay_cycles > MAX_ACTUATION_DELAY_CYCLES {
            return Err(ConfigError::ActuationDelay {
                cycles: self.actuation_delay_cycles,
            });
        }
        if self.nominal_period.0 == 0 || self.max_dt < self.nominal_period {
            return Err(ConfigError::Period);
        }
        Ok(())
    }

    /// `Mbar` of every joint as an array (unused entries 0).
    pub fn mbar(&self) -> JointArray {
        let mut mbar = [0.0; MAX_JOINTS];
        for (slot, joint) in mbar.iter_mut().zip(&self.joints[..self.n_joints]) {
            *slot = joint.mbar;
        }
        mbar
    }
}

/// A number for a message: as `{}` prints it (`2500`, `0.03`, `NaN`, `inf`), but in exponent
/// form beyond 1e16 or below 1e-4 in magnitude (`1e308`, not 309 digits).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Compact(pub f64);

impl fmt::Display for Compact {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let magnitude = self.0.abs();
        if magnitude.is_finite() && magnitude != 0.0 && !(1e-4..1e16).contains(&magnitude) {
            write!(f, "{:e}", self.0)
        } else {
            write!(f, "{}", self.0)
        }
    }
}

/// Why a configuration was refused.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ConfigError {
    /// The joint count is outside 1..=[`MAX_JOINTS`].
    JointCount {
        /// The refused count.
        n_joints: usize,
    },
    /// A gain or limit is out of range.
    Gain {
        /// Index of the joint.
        joint_idx: usize,
        /// The field name.
        field: &'static str,
        /// The refused value.
        value: f64,
    },
    /// The low-pass cut-off is not a positive finite number.
    Cutoff {
        /// The refused value.
        cutoff_hz: f64,
    },
    /// The acceleration low-pass cut-off is not a positive finite number.
    AccelCutoff {
        /// The refused value.
        cutoff_hz: f64,
    },
    /// The actuation delay exceeds [`MAX_ACTUATION_DELAY_CYCLES`].
    ActuationDelay {
        /// The refused value.
        cycles: u8,
    },
    /// The nominal period is zero or larger than the gap threshold.
    Period,
    /// A controller name other than `pd`, `tdc` or `tdcim`.
    UnknownControllerKind,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ConfigError::JointCount { n_joints } => {
                write!(f, "joint count {n_joints} is outside 1..={MAX_JOINTS}")
            }
            ConfigError::Gain {
                joint_idx,
                field,
                value,
            } => {
                let allowed = match *field {
                    "mbar" => "a finite number > 0",
                    "torque_limit_nm" => "a number > 0 (inf for none)",
                    _ => "a finite number >= 0",
                };
                write!(
                    f,
                    "joint {joint_idx}: {field} = {} is invalid, expected {allowed}",
                    Compact(*value)
                )
            }
            ConfigError::Cutoff { cutoff_hz } => {
                write!(
                    f,
                    "tde_cutoff_hz = {} is invalid, expected a finite number > 0",
                    Compact(*cutoff_hz)
                )
            }
            ConfigError::AccelCutoff { cutoff_hz } => {
                write!(
                    f,
                    "accel_cutoff_hz = {} is invalid, expected a finite number > 0",
                    Compact(*cutoff_hz)
                )
            }
            ConfigError::ActuationDelay { cycles } => {
                write!(
                    f,
                    "actuation_delay_cycles = {cycles} is invalid, expected 0..={MAX_ACTUATION_DELAY_CYCLES}"
                )
            }
            ConfigError::Period => {
                write!(
                    f,
                    "the nominal period must be > 0 and not above the gap threshold max_dt"
                )
            }
            ConfigError::UnknownControllerKind => {
                write!(f, "unknown controller, expected one of: pd, tdc, tdcim")
            }
        }
    }
}

impl core::error::Error for ConfigError {}
