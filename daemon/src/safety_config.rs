//! The `[safety]`, `[recorder]` and `[health]` sections of the daemon configuration: monitor
//! thresholds and fault reactions, the flight recorder, and the TDC health warnings. Each
//! section validates itself; errors name the dotted key and say what is allowed.

use std::path::PathBuf;

use serde::Deserialize;
use tdcim_control::MAX_JOINTS;

/// Default directory of flight-recorder files.
pub const DEFAULT_RECORDER_DIR: &str = "/var/lib/tdcim/recordings";

type Invalid = (String, String);

fn fail<T>(key: &str, message: String) -> Result<T, Invalid> {
    Err((key.to_string(), message))
}

fn check_finite_positive(key: &str, value: f64) -> Result<(), Invalid> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        fail(
            key,
            format!("{value} is invalid, expected a finite number > 0"),
        )
    }
}

fn check_finite_non_negative(key: &str, value: f64) -> Result<(), Invalid> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        fail(
            key,
            format!("{value} is invalid, expected a finite number >= 0 (0: off)"),
        )
    }
}

/// A per-joint threshold: one number for every joint, or one per joint.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum PerJoint {
    /// The same value for every joint.
    All(f64),
    /// One value per joint, in `[[joints]]` order.
    Each(Vec<f64>),
}

impl PerJoint {
    /// The value of joint `joint_idx` (the last given one if the list is short).
    pub fn get(&self, joint_idx: usize) -> f64 {
        match self {
            PerJoint::All(value) => *value,
            PerJoint::Each(values) => values
                .get(joint_idx)
                .or(values.last())
                .copied()
                .unwrap_or(f64::NAN),
        }
    }

    /// As a joint array (unused entries infinite).
    pub fn to_array(&self, n_joints: usize) -> [f64; MAX_JOINTS] {
        let mut out = [f64::INFINITY; MAX_JOINTS];
        for (joint_idx, slot) in out.iter_mut().enumerate().take(n_joints) {
            *slot = self.get(joint_idx);
        }
        out
    }

    fn validate(&self, key: &str, n_joints: usize) -> Result<(), Invalid> {
        if let PerJoint::Each(values) = self
            && values.len() != n_joints
        {
            return fail(
                key,
                format!(
                    "{} values, expected one number or {n_joints} (one per joint)",
                    values.len()
                ),
            );
        }
        for joint_idx in 0..n_joints {
            check_finite_positive(key, self.get(joint_idx))?;
        }
        Ok(())
    }
}

/// `[safety]`: monitor thresholds and reactions.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetySection {
    /// Real time: largest age of a fresh sensor frame (its timestamp to the cycle), µs; 0: off.
    /// Not checked in lockstep (the plant's clock is the time base there).
    #[serde(default = "default_sensor_max_age_us")]
    pub sensor_max_age_us: u32,
    /// Fresh frames in a row whose positions and velocities repeat bit for bit while a velocity
    /// of at least `encoder_frozen_min_velocity_rad_s` is reported; 0: off.
    #[serde(default = "default_encoder_frozen_cycles")]
    pub encoder_frozen_cycles: u32,
    /// See `encoder_frozen_cycles`, rad/s.
    #[serde(default = "default_encoder_frozen_min_velocity")]
    pub encoder_frozen_min_velocity_rad_s: f64,
    /// Allowed excursion beyond `joints[].position_limit_rad` (the soft limits), rad.
    #[serde(default)]
    pub position_tolerance_rad: f64,
    /// The velocity monitor trips at `joints[].velocity_limit_rad_s` times this (>= 1).
    #[serde(default = "default_velocity_limit_factor")]
    pub velocity_limit_factor: f64,
    /// Largest following error `|q_des - q|` per joint, rad (one number or one per joint).
    #[serde(default = "default_following_error")]
    pub following_error_rad: PerJoint,
    /// Longest time a joint's torque may stay saturated, s; 0: off.
    #[serde(default = "default_torque_saturation_s")]
    pub torque_saturation_s: f64,
    /// Missed deadlines (overruns) among the last `deadline_window_cycles` that make a fault
    /// (M of K); 0: off.
    #[serde(default = "default_deadline_misses")]
    pub deadline_misses: u32,
    /// The window K of `deadline_misses`, cycles (1..=1024).
    #[serde(default = "default_deadline_window")]
    pub deadline_window_cycles: u32,
    /// Acceleration bound of the controlled stop, rad/s² (one number or one per joint).
    #[serde(default = "default_stop_accel")]
    pub stop_accel_rad_s2: PerJoint,
    /// Jerk bound of the controlled stop, rad/s³ (one number or one per joint).
    #[serde(default = "default_stop_jerk")]
    pub stop_jerk_rad_s3: PerJoint,
    /// After the controlled stop of a fault with valid sensing: torque off (`true`) or hold
    /// the stop position with torque on until ResetFault (`false`, for arms under gravity).
    #[serde(default = "default_true")]
    pub torque_off_after_stop: bool,
    /// A controlled stop is at rest once its plan has ended and every joint's measured |qd|
    /// has stayed below this for `rest_cycles` fresh frames, rad/s.
    #[serde(default = "default_rest_velocity")]
    pub rest_velocity_rad_s: f64,
    /// Fresh frames in a row below `rest_velocity_rad_s` that make "at rest" (>= 1).
    #[serde(default = "default_rest_cycles")]
    pub rest_cycles: u32,
    /// A controlled stop not at rest this long after its plan ended: torque off, s.
    #[serde(default = "default_stop_timeout")]
    pub stop_timeout_s: f64,
}

fn default_sensor_max_age_us() -> u32 {
    20_000
}
fn default_encoder_frozen_cycles() -> u32 {
    2
}
fn default_encoder_frozen_min_velocity() -> f64 {
    0.01
}
fn default_velocity_limit_factor() -> f64 {
    1.25
}
fn default_following_error() -> PerJoint {
    PerJoint::All(0.1)
}
fn default_torque_saturation_s() -> f64 {
    0.25
}
fn default_deadline_misses() -> u32 {
    50
}
fn default_deadline_window() -> u32 {
    100
}
fn default_stop_accel() -> PerJoint {
    PerJoint::All(20.0)
}
fn default_stop_jerk() -> PerJoint {
    PerJoint::All(400.0)
}
fn default_true() -> bool {
    true
}
fn default_rest_velocity() -> f64 {
    0.01
}
fn default_rest_cycles() -> u32 {
    5
}
fn default_stop_timeout() -> f64 {
    1.0
}

impl Default for SafetySection {
    fn default() -> Self {
        SafetySection {
            sensor_max_age_us: default_sensor_max_age_us(),
            encoder_frozen_cycles: default_encoder_frozen_cycles(),
            encoder_frozen_min_velocity_rad_s: default_encoder_frozen_min_velocity(),
            position_tolerance_rad: 0.0,
            velocity_limit_factor: default_velocity_limit_factor(),
            following_error_rad: default_following_error(),
            torque_saturation_s: default_torque_saturation_s(),
            deadline_misses: default_deadline_misses(),
            deadline_window_cycles: default_deadline_window(),
            stop_accel_rad_s2: default_stop_accel(),
            stop_jerk_rad_s3: default_stop_jerk(),
            torque_off_after_stop: true,
            rest_velocity_rad_s: default_rest_velocity(),
            rest_cycles: default_rest_cycles(),
            stop_timeout_s: default_stop_timeout(),
        }
    }
}

impl SafetySection {
    /// Checks every key; `Err((key, message))`.
    pub fn validate(&self, n_joints: usize) -> Result<(), Invalid> {
        check_finite_positive(
            "safety.encoder_frozen_min_velocity_rad_s",
            self.encoder_frozen_min_velocity_rad_s,
        )?;
        check_finite_non_negative("safety.position_tolerance_rad", self.position_tolerance_rad)?;
        if !(self.velocity_limit_factor.is_finite() && self.velocity_limit_factor >= 1.0) {
            return fail(
                "safety.velocity_limit_factor",
                format!(
                    "{} is invalid, expected a finite number >= 1",
                    self.velocity_limit_factor
                ),
            );
        }
        self.following_error_rad
            .validate("safety.following_error_rad", n_joints)?;
        check_finite_non_negative("safety.torque_saturation_s", self.torque_saturation_s)?;
        if !(1..=1024).contains(&self.deadline_window_cycles) {
            return fail(
                "safety.deadline_window_cycles",
                format!(
                    "{} is invalid, expected 1..=1024",
                    self.deadline_window_cycles
                ),
            );
        }
        if self.deadline_misses > self.deadline_window_cycles {
            return fail(
                "safety.deadline_misses",
                format!(
                    "{} is invalid, expected 0..={} (deadline_window_cycles; 0: off)",
                    self.deadline_misses, self.deadline_window_cycles
                ),
            );
        }
        self.stop_accel_rad_s2
            .validate("safety.stop_accel_rad_s2", n_joints)?;
        self.stop_jerk_rad_s3
            .validate("safety.stop_jerk_rad_s3", n_joints)?;
        check_finite_positive("safety.rest_velocity_rad_s", self.rest_velocity_rad_s)?;
        if self.rest_cycles == 0 {
            return fail(
                "safety.rest_cycles",
                "0 is invalid, expected at least 1".to_string(),
            );
        }
        check_finite_positive("safety.stop_timeout_s", self.stop_timeout_s)?;
        Ok(())
    }
}

/// `[recorder]`: the flight recorder (kept by the gateway from the telemetry it drains).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecorderSection {
    /// Record at all.
    #[serde(default = "default_true")]
    pub enabled: bool,
    /// Directory of the files (created when needed). Absent: [`DEFAULT_RECORDER_DIR`] when
    /// this user may write there, else the user's state directory
    /// (`$XDG_STATE_HOME/tdcim/recordings`, by default `~/.local/state/tdcim/recordings`);
    /// a directory given here is used or refused, never replaced.
    #[serde(default)]
    pub dir: Option<PathBuf>,
    /// Seconds of telemetry kept before a trigger (0.01..=60).
    #[serde(default = "default_window_s")]
    pub window_s: f64,
    /// Seconds recorded after a trigger (0..=10): the file is written when this many seconds
    /// of cycles have arrived, or this much wall time has passed (a dead plant stops cycles in
    /// lockstep), whichever comes first.
    #[serde(default = "default_post_s")]
    pub post_s: f64,
}

fn default_window_s() -> f64 {
    5.0
}
fn default_post_s() -> f64 {
    1.0
}

impl Default for RecorderSection {
    fn default() -> Self {
        RecorderSection {
            enabled: true,
            dir: None,
            window_s: default_window_s(),
            post_s: default_post_s(),
        }
    }
}

impl RecorderSection {
    /// Checks every key; `Err((key, message))`.
    pub fn validate(&self) -> Result<(), Invalid> {
        if !(self.window_s.is_finite() && (0.01..=60.0).contains(&self.window_s)) {
            return fail(
                "recorder.window_s",
                format!("{} is invalid, expected 0.01..=60", self.window_s),
            );
        }
        if !(self.post_s.is_finite() && (0.0..=10.0).contains(&self.post_s)) {
            return fail(
                "recorder.post_s",
                format!("{} is invalid, expected 0..=10", self.post_s),
            );
        }
        if self
            .dir
            .as_ref()
            .is_some_and(|dir| dir.as_os_str().is_empty())
        {
            return fail("recorder.dir", "empty, expected a directory".into());
        }
        Ok(())
    }
}

/// `[health]`: TDC health indicators (computed by the gateway from the telemetry stream) and
/// their warning thresholds (a warning is logged, never a fault; 0 turns a warning off).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HealthSection {
    /// Averaging window of the indicators, s.
    #[serde(default = "default_health_window")]
    pub window_s: f64,
    /// Cut-off of the first-order high-pass on the torque (chattering indicator), Hz.
    #[serde(default = "default_highpass_hz")]
    pub highpass_hz: f64,
    /// Warn above this RMS time-delay-estimation error, Nm.
    #[serde(default = "default_tde_warn")]
    pub tde_error_warn_nm: f64,
    /// Warn above this fraction of cycles with a saturated joint (0..=1).
    #[serde(default = "default_saturation_warn")]
    pub saturation_ratio_warn: f64,
    /// Warn above this RMS of the high-passed torque, Nm.
    #[serde(default = "default_chatter_warn")]
    pub chatter_rms_warn_nm: f64,
}

fn default_health_window() -> f64 {
    0.2
}
fn default_highpass_hz() -> f64 {
    100.0
}
fn default_tde_warn() -> f64 {
    2.0
}
fn default_saturation_warn() -> f64 {
    0.2
}
fn default_chatter_warn() -> f64 {
    1.0
}

impl Default for HealthSection {
    fn default() -> Self {
        HealthSection {
            window_s: default_health_window(),
            highpass_hz: default_highpass_hz(),
            tde_error_warn_nm: default_tde_warn(),
            saturation_ratio_warn: default_saturation_warn(),
            chatter_rms_warn_nm: default_chatter_warn(),
        }
    }
}

impl HealthSection {
    /// Checks every key; `Err((key, message))`.
    pub fn validate(&self) -> Result<(), Invalid> {
        check_finite_positive("health.window_s", self.window_s)?;
        check_finite_positive("health.highpass_hz", self.highpass_hz)?;
        check_finite_non_negative("health.tde_error_warn_nm", self.tde_error_warn_nm)?;
        if !(self.saturation_ratio_warn.is_finite()
            && (0.0..=1.0).contains(&self.saturation_ratio_warn))
        {
            return fail(
                "health.saturation_ratio_warn",
                format!(
                    "{} is invalid, expected 0..=1 (0: off)",
                    self.saturation_ratio_warn
                ),
            );
        }
        check_finite_non_negative("health.chatter_rms_warn_nm", self.chatter_rms_warn_nm)?;
        Ok(())
    }
}
