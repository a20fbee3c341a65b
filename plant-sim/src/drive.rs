//! The drive chain between the controller and the plant as a CiA 402 drive in cyclic
//! synchronous torque mode puts it there: encoder counts (motor counts × gear), the velocity
//! the drive reports (its own, in counts/s as in the TPDO), torque quantised to ‰ of rated
//! torque, sampling at SYNC and actuation at a later SYNC, an optional current-loop lag and
//! torque ripple. One model, used by the offline loop (`offline::run` with a `[drive]`
//! section) and by the emulated drives on a bus (`can_drives`), so that both see the same
//! numbers.

use serde::Deserialize;
use tdcim_can::scaling::AxisScaling;
use tdcim_control::MAX_ACTUATION_DELAY_CYCLES;

/// The velocity a drive reports in `0x606C`.
#[derive(Clone, Copy, Debug, PartialEq, Default, Deserialize)]
#[serde(tag = "mode", rename_all = "snake_case", deny_unknown_fields)]
pub enum DriveVelocity {
    /// The true velocity at the SYNC, rounded to counts/s (a drive estimating it at a far
    /// higher internal rate).
    #[default]
    Ideal,
    /// The difference of the encoder counts between two SYNCs, in counts/s.
    Difference,
    /// That difference through a first-order low-pass of `cutoff_hz`.
    FilteredDifference {
        /// Cut-off (Hz), > 0.
        cutoff_hz: f64,
    },
}

/// Position-dependent torque ripple: `amplitude_permille` of rated torque at
/// `periods_per_motor_rev` periods per motor revolution (cogging, commutation).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TorqueRipple {
    /// Amplitude, ‰ of rated motor torque, >= 0.
    pub amplitude_permille: f64,
    /// Ripple periods per motor revolution, > 0.
    pub periods_per_motor_rev: f64,
}

/// The scenario's `[drive]` section (the same numbers for every joint).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriveSpec {
    /// Encoder increments per motor revolution (4096 = 12 bit).
    pub counts_per_motor_rev: u32,
    /// Motor revolutions per joint revolution.
    pub gear_ratio: f64,
    /// Rated motor torque `0x6076` (mNm): one ‰ of it is the torque resolution.
    pub rated_torque_mnm: u32,
    /// The velocity the drive reports.
    #[serde(default)]
    pub velocity: DriveVelocity,
    /// SYNCs from the one whose sample a torque answers to the one that latches it, beyond
    /// the zero-order hold: 1 for synchronous RPDOs (what a bus imposes), 0 for none.
    #[serde(default = "default_actuation_delay_cycles")]
    pub actuation_delay_cycles: u8,
    /// Time constant of the drive's current loop (s); 0 for none.
    #[serde(default)]
    pub current_loop_time_constant_s: f64,
    /// Torque ripple; omit for none.
    #[serde(default)]
    pub torque_ripple: Option<TorqueRipple>,
    /// Round positions to encoder counts (false only for experiments: a bus always does).
    #[serde(default = "yes")]
    pub quantise_position: bool,
    /// Round torques to ‰ of rated torque (false only for experiments).
    #[serde(default = "yes")]
    pub quantise_torque: bool,
}

fn default_actuation_delay_cycles() -> u8 {
    1
}

fn yes() -> bool {
    true
}

impl DriveSpec {
    /// The unit scaling of the drives; fails naming the field.
    pub fn scaling(&self) -> Result<AxisScaling, String> {
        AxisScaling::new(
            self.counts_per_motor_rev,
            self.gear_ratio,
            self.rated_torque_mnm,
        )
        .map_err(|error| error.to_string())
    }

    /// Checks every value; the message names the key.
    pub fn validate(&self) -> Result<(), String> {
        self.scaling()?;
        if let DriveVelocity::FilteredDifference { cutoff_hz } = self.velocity
            && !(cutoff_hz.is_finite() && cutoff_hz > 0.0)
        {
            return Err(format!(
                "velocity.cutoff_hz = {cutoff_hz} is invalid, expected a finite number > 0"
            ));
        }
        if self.actuation_delay_cycles > MAX_ACTUATION_DELAY_CYCLES {
            return Err(format!(
                "actuation_delay_cycles = {} is invalid, expected 0..={MAX_ACTUATION_DELAY_CYCLES}",
                self.actuation_delay_cycles
            ));
        }
        if !(self.current_loop_time_constant_s.is_finite()
            && self.current_loop_time_constant_s >= 0.0)
        {
            return Err(format!(
                "current_loop_time_constant_s = {} is invalid, expected a finite number >= 0",
                self.current_loop_time_constant_s
            ));
        }
        if let Some(ripple) = self.torque_ripple {
            if !(ripple.amplitude_permille.is_finite() && ripple.amplitude_permille >= 0.0) {
                return Err(format!(
                    "torque_ripple.amplitude_permille = {} is invalid, expected a finite number >= 0",
                    ripple.amplitude_permille
                ));
            }
            if !(ripple.periods_per_motor_rev.is_finite() && ripple.periods_per_motor_rev > 0.0) {
                return Err(format!(
                    "torque_ripple.periods_per_motor_rev = {} is invalid, expected a finite number > 0",
                    ripple.periods_per_motor_rev
                ));
            }
        }
        Ok(())
    }
}

const PENDING: usize = MAX_ACTUATION_DELAY_CYCLES as usize + 1;

/// The chain state of one axis.
#[derive(Clone, Copy, Debug)]
struct AxisChain {
    prev_counts: Option<i64>,
    velocity_counts_per_s: f64,
    /// Torques commanded but not yet latched, oldest first.
    pending_nm: [f64; PENDING],
    lag_state_nm: f64,
}

/// The drive chain of every joint.
#[derive(Clone, Debug)]
pub struct DriveChain {
    spec: DriveSpec,
    scaling: AxisScaling,
    axes: Vec<AxisChain>,
}

impl DriveChain {
    /// A chain per joint, at rest with no torque.
    pub fn new(spec: &DriveSpec, n_joints: usize) -> Result<DriveChain, String> {
        spec.validate()?;
        Ok(DriveChain {
            spec: *spec,
            scaling: spec.scaling()?,
            axes: vec![
                AxisChain {
                    prev_counts: None,
                    velocity_counts_per_s: 0.0,
                    pending_nm: [0.0; PENDING],
                    lag_state_nm: 0.0,
                };
                n_joints
            ],
        })
    }

    /// The specification.
    pub fn spec(&self) -> &DriveSpec {
        &self.spec
    }

    /// The unit scaling.
    pub fn scaling(&self) -> AxisScaling {
        self.scaling
    }

    fn counts_per_joint_rad(&self) -> f64 {
        f64::from(self.spec.counts_per_motor_rev) * self.spec.gear_ratio / core::f64::consts::TAU
    }

    /// What drive `joint` reports at a SYNC for the true state: the position decoded from its
    /// counts and its velocity decoded from counts/s (rad, rad/s), `dt_s` after the previous
    /// SYNC. A non-finite state is passed through (the drive's encoder then refuses it).
    pub fn sample(
        &mut self,
        joint: usize,
        q_true_rad: f64,
        qd_true_rad_s: f64,
        dt_s: f64,
    ) -> (f64, f64) {
        let per_rad = self.counts_per_joint_rad();
        let Some(axis) = self.axes.get_mut(joint) else {
            return (f64::NAN, f64::NAN);
        };
        if !(q_true_rad.is_finite() && qd_true_rad_s.is_finite()) {
            return (q_true_rad, qd_true_rad_s);
        }
        let counts = (q_true_rad * per_rad).round() as i64;
        let difference_counts_per_s = match axis.prev_counts {
            Some(prev) if dt_s > 0.0 => (counts - prev) as f64 / dt_s,
            _ => qd_true_rad_s * per_rad,
        };
        axis.prev_counts = Some(counts);
        let velocity_counts_per_s = match self.spec.velocity {
            DriveVelocity::Ideal => qd_true_rad_s * per_rad,
            DriveVelocity::Difference => difference_counts_per_s,
            DriveVelocity::FilteredDifference { cutoff_hz } => {
                let time_constant_s = 1.0 / (core::f64::consts::TAU * cutoff_hz);
                let gain = if dt_s > 0.0 {
                    dt_s / (dt_s + time_constant_s)
                } else {
                    1.0
                };
                axis.velocity_counts_per_s +=
                    gain * (difference_counts_per_s - axis.velocity_counts_per_s);
                axis.velocity_counts_per_s
            }
        };
        // The TPDO carries whole counts and counts/s (unless an experiment switches the
        // position's quantisation off: the velocity still comes from the encoder).
        let q_rad = if self.spec.quantise_position {
            counts as f64 / per_rad
        } else {
            q_true_rad
        };
        let qd_rad_s = match self.spec.velocity {
            DriveVelocity::Ideal if !self.spec.quantise_position => qd_true_rad_s,
            _ => velocity_counts_per_s.round() / per_rad,
        };
        (q_rad, qd_rad_s)
    }

    /// The joint torque the drive applies for a command of `tau_nm`: the master's encoding to
    /// ‰ of rated torque decoded again (what the RPDO carries). Non-finite gives 0.
    pub fn quantise_torque(&self, tau_nm: f64) -> f64 {
        if !self.spec.quantise_torque {
            return if tau_nm.is_finite() { tau_nm } else { 0.0 };
        }
        match self.scaling.joint_torque_permille(tau_nm) {
            Ok(permille) => self.scaling.joint_torque_nm(permille),
            Err(_) => 0.0,
        }
    }

    /// Offline: takes the torque commanded after this SYNC's sample and returns the one the
    /// drive latches at this SYNC (commanded `actuation_delay_cycles` SYNCs ago).
    pub fn latch(&mut self, joint: usize, tau_commanded_nm: f64) -> f64 {
        let delay = usize::from(self.spec.actuation_delay_cycles);
        let Some(axis) = self.axes.get_mut(joint) else {
            return 0.0;
        };
        if delay == 0 {
            return tau_commanded_nm;
        }
        let latched = axis.pending_nm[0];
        axis.pending_nm.copy_within(1..delay, 0);
        axis.pending_nm[delay - 1] = tau_commanded_nm;
        latched
    }

    /// The torque on the plant over the next `dt_s` for the latched `tau_latched_nm`: the
    /// current loop's mean response over the period, plus the ripple at the true position.
    pub fn actuate(
        &mut self,
        joint: usize,
        tau_latched_nm: f64,
        q_true_rad: f64,
        dt_s: f64,
    ) -> f64 {
        let time_constant_s = self.spec.current_loop_time_constant_s;
        let ripple_nm = match self.spec.torque_ripple {
            Some(ripple) if q_true_rad.is_finite() => {
                let amplitude_nm = ripple.amplitude_permille
                    * f64::from(self.spec.rated_torque_mnm)
                    * 1e-6
                    * self.spec.gear_ratio;
                let motor_angle_rad = q_true_rad * self.spec.gear_ratio;
                amplitude_nm * (ripple.periods_per_motor_rev * motor_angle_rad).sin()
            }
            _ => 0.0,
        };
        let Some(axis) = self.axes.get_mut(joint) else {
            return 0.0;
        };
        let mean_nm = if time_constant_s > 0.0 && dt_s > 0.0 {
            let decay = (-dt_s / time_constant_s).exp();
            let start_nm = axis.lag_state_nm;
            axis.lag_state_nm = tau_latched_nm + (start_nm - tau_latched_nm) * decay;
            tau_latched_nm + (start_nm - tau_latched_nm) * time_constant_s / dt_s * (1.0 - decay)
        } else {
            axis.lag_state_nm = tau_latched_nm;
            tau_latched_nm
        };
        mean_nm + ripple_nm
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn spec() -> DriveSpec {
        toml::from_str("counts_per_motor_rev = 4096\ngear_ratio = 10.0\nrated_torque_mnm = 3000\n")
            .unwrap()
    }

    #[test]
    fn positions_are_whole_counts_and_torques_whole_permille() {
        let mut chain = DriveChain::new(&spec(), 1).unwrap();
        let count_rad = core::f64::consts::TAU / 40960.0;
        let (q_rad, _) = chain.sample(0, 2.4 * count_rad, 0.0, 1e-3);
        assert!((q_rad - 2.0 * count_rad).abs() < 1e-15);
        // 1 ‰ of 3000 mNm behind gear 10 is 30 mNm at the joint.
        assert!((chain.quantise_torque(0.044) - 0.03).abs() < 1e-12);
        assert_eq!(chain.quantise_torque(f64::NAN), 0.0);
    }

    #[test]
    fn difference_velocity_is_counts_per_period() {
        let mut spec = spec();
        spec.velocity = DriveVelocity::Difference;
        let mut chain = DriveChain::new(&spec, 1).unwrap();
        let count_rad = core::f64::consts::TAU / 40960.0;
        chain.sample(0, 0.0, 0.05, 1e-3);
        // 0.05 rad/s for 1 ms is 0.33 counts: the difference says 0, then a whole count.
        let (_, qd0) = chain.sample(0, 0.05e-3, 0.05, 1e-3);
        assert_eq!(qd0, 0.0);
        let (_, qd1) = chain.sample(0, 3.0 * 0.05e-3 + 0.2 * count_rad, 0.05, 1e-3);
        assert!((qd1 - count_rad / 1e-3).abs() < 1e-9, "{qd1}");
    }

    #[test]
    fn synchronous_actuation_latches_the_previous_command() {
        let mut chain = DriveChain::new(&spec(), 1).unwrap();
        assert_eq!(chain.latch(0, 1.0), 0.0);
        assert_eq!(chain.latch(0, 2.0), 1.0);
        let mut spec = spec();
        spec.actuation_delay_cycles = 0;
        let mut chain = DriveChain::new(&spec, 1).unwrap();
        assert_eq!(chain.latch(0, 1.0), 1.0);
    }

    #[test]
    fn current_loop_lag_averages_the_exponential() {
        let mut spec = spec();
        spec.current_loop_time_constant_s = 1e-3;
        let mut chain = DriveChain::new(&spec, 1).unwrap();
        let mean = chain.actuate(0, 1.0, 0.0, 1e-3);
        assert!(
            (mean - (1.0 - (1.0 - (-1.0f64).exp()))).abs() < 1e-12,
            "{mean}"
        );
    }

    #[test]
    fn bad_values_name_the_key() {
        let mut spec = spec();
        spec.velocity = DriveVelocity::FilteredDifference { cutoff_hz: 0.0 };
        assert_eq!(
            DriveChain::new(&spec, 1).unwrap_err(),
            "velocity.cutoff_hz = 0 is invalid, expected a finite number > 0"
        );
        let mut spec = self::tests::spec();
        spec.actuation_delay_cycles = 9;
        assert_eq!(
            spec.validate().unwrap_err(),
            "actuation_delay_cycles = 9 is invalid, expected 0..=4"
        );
        spec.actuation_delay_cycles = 1;
        spec.gear_ratio = 0.0;
        assert_eq!(
            spec.validate().unwrap_err(),
            "gear ratio must be finite and > 0"
        );
    }
}
