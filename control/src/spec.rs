//! The scenario file's `[controller]` section, one schema for every reader (the offline
//! simulator and the daemon's `--trajectory`): what the keys are, how their lengths are
//! checked and how a [`ControllerConfig`] is built from them.

use core::fmt;

use serde::Deserialize;

use crate::{AccelSource, ControllerConfig, ControllerKind, JointGains, Nanos, TdcimForm};

/// `[controller]` of a scenario file. Unknown keys are refused.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSpec {
    /// Derivative gain per joint (1/s).
    pub kd: Vec<f64>,
    /// Proportional gain per joint (1/s²).
    pub kp: Vec<f64>,
    /// Torque limit per joint (N·m); empty: unlimited.
    #[serde(default)]
    pub torque_limit_nm: Vec<f64>,
    /// How the acceleration is estimated.
    #[serde(default)]
    pub accel_source: AccelSource,
    /// TDCIM's correction form.
    #[serde(default)]
    pub tdcim_form: TdcimForm,
    /// Low-pass cut-off of the whole delay estimate (Hz), if any.
    #[serde(default)]
    pub tde_cutoff_hz: Option<f64>,
    /// Low-pass cut-off of the acceleration estimate alone (Hz), if any.
    #[serde(default)]
    pub accel_cutoff_hz: Option<f64>,
    /// Actuation delay in periods, if the scenario sets one (0 otherwise).
    #[serde(default)]
    pub actuation_delay_cycles: Option<u8>,
    /// `[controller.mbar]`.
    pub mbar: MbarSpec,
}

/// `[controller.mbar]`: the constant inertia estimate per controller kind.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MbarSpec {
    /// For TDC (kg·m²).
    pub tdc: Vec<f64>,
    /// For TDCIM (kg·m²).
    pub tdcim: Vec<f64>,
    /// For PD; empty: TDC's.
    #[serde(default)]
    pub pd: Vec<f64>,
}

/// A `[controller]` value that does not fit the scenario's joints.
#[derive(Debug, Clone, PartialEq)]
pub struct SpecError {
    /// The dotted key at fault, from the file's root (`controller.kd`).
    pub key: &'static str,
    /// What is wrong and what is expected.
    pub message: String,
}

impl fmt::Display for SpecError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "key `{}`: {}", self.key, self.message)
    }
}

impl std::error::Error for SpecError {}

impl ControllerSpec {
    /// Checks that every per-joint list has one finite value per joint (the optional ones may
    /// be empty).
    pub fn check(&self, n_joints: usize) -> Result<(), SpecError> {
        for (key, values, allow_empty) in [
            ("controller.kd", &self.kd, false),
            ("controller.kp", &self.kp, false),
            ("controller.torque_limit_nm", &self.torque_limit_nm, true),
            ("controller.mbar.tdc", &self.mbar.tdc, false),
            ("controller.mbar.tdcim", &self.mbar.tdcim, false),
            ("controller.mbar.pd", &self.mbar.pd, true),
        ] {
            check_per_joint(key, values, n_joints, allow_empty)?;
        }
        Ok(())
    }

    /// The `Mbar` for a controller kind (PD falls back to TDC's).
    pub fn mbar(&self, kind: ControllerKind) -> &[f64] {
        match kind {
            ControllerKind::Tdc => &self.mbar.tdc,
            ControllerKind::Tdcim => &self.mbar.tdcim,
            ControllerKind::Pd if self.mbar.pd.is_empty() => &self.mbar.tdc,
            ControllerKind::Pd => &self.mbar.pd,
        }
    }

    /// The controller for `kind` at `period` over `n_joints` joints, with `mbar` in place of
    /// the scenario's when given: gains, limits, acceleration source, cut-offs, actuation delay
    /// and a gap threshold of 50 periods. Call [`Self::check`] first: a missing value becomes
    /// NaN and fails [`ControllerConfig::validate`].
    pub fn config(
        &self,
        kind: ControllerKind,
        mbar: Option<&[f64]>,
        period: Nanos,
        n_joints: usize,
    ) -> ControllerConfig {
        let mbar = mbar.unwrap_or(self.mbar(kind));
        let mut config = ControllerConfig::new(kind, mbar);
        config.tdcim_form = self.tdcim_form;
        config.accel_source = self.accel_source;
        config.tde_cutoff_hz = self.tde_cutoff_hz;
        config.accel_cutoff_hz = self.accel_cutoff_hz;
        config.actuation_delay_cycles = self.actuation_delay_cycles.unwrap_or(0);
        config.nominal_period = period;
        config.max_dt = Nanos(period.0.saturating_mul(50));
        let value = |values: &[f64], joint_idx: usize, absent: f64| {
            values.get(joint_idx).copied().unwrap_or(absent)
        };
        for (joint_idx, gains) in config.joints.iter_mut().enumerate().take(n_joints) {
            *gains = JointGains {
                mbar: value(mbar, joint_idx, f64::NAN),
                kd: value(&self.kd, joint_idx, f64::NAN),
                kp: value(&self.kp, joint_idx, f64::NAN),
                torque_limit_nm: value(&self.torque_limit_nm, joint_idx, f64::INFINITY),
            };
        }
        config
    }
}

/// Checks that `values` has one finite value per joint (or none, if `allow_empty`).
pub fn check_per_joint(
    key: &'static str,
    values: &[f64],
    n_joints: usize,
    allow_empty: bool,
) -> Result<(), SpecError> {
    if !((allow_empty && values.is_empty()) || values.len() == n_joints) {
        return Err(SpecError {
            key,
            message: format!(
                "{} values, expected {n_joints} (one per joint)",
                values.len()
            ),
        });
    }
    if let Some(value) = values.iter().find(|value| !value.is_finite()) {
        return Err(SpecError {
            key,
            message: format!("{value} is not a finite number"),
        });
    }
    Ok(())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn unknown_key_is_refused_by_name() {
        let text = "kd = [1.0]\nkp = [1.0]\nkdd = 3\n[mbar]\ntdc = [1.0]\ntdcim = [1.0]\n";
        let message = toml::from_str::<ControllerSpec>(text)
            .unwrap_err()
            .to_string();
        assert!(message.contains("unknown field `kdd`"), "{message}");
        let text = "kd = [1.0]\nkp = [1.0]\n[mbar]\ntdc = [1.0]\ntdcim = [1.0]\ntdcm = [1.0]\n";
        let message = toml::from_str::<ControllerSpec>(text)
            .unwrap_err()
            .to_string();
        assert!(message.contains("unknown field `tdcm`"), "{message}");
    }

    #[test]
    fn lengths_and_finiteness_name_the_key() {
        let spec = ControllerSpec {
            kd: vec![20.0],
            kp: vec![100.0],
            torque_limit_nm: vec![],
            accel_source: AccelSource::default(),
            tdcim_form: TdcimForm::default(),
            tde_cutoff_hz: None,
            accel_cutoff_hz: None,
            actuation_delay_cycles: None,
            mbar: MbarSpec {
                tdc: vec![1.0],
                tdcim: vec![0.5],
                pd: vec![],
            },
        };
        spec.check(1).unwrap();
        assert_eq!(
            spec.check(2).unwrap_err().to_string(),
            "key `controller.kd`: 1 values, expected 2 (one per joint)"
        );
        let mut bad = spec.clone();
        bad.mbar.tdcim = vec![f64::NAN];
        assert_eq!(
            bad.check(1).unwrap_err().to_string(),
            "key `controller.mbar.tdcim`: NaN is not a finite number"
        );
        assert_eq!(spec.mbar(ControllerKind::Pd), &[1.0]);
        let config = spec.config(ControllerKind::Tdcim, None, Nanos(1_000_000), 1);
        assert_eq!(config.joints[0].mbar, 0.5);
        assert_eq!(config.joints[0].torque_limit_nm, f64::INFINITY);
        assert_eq!(config.max_dt, Nanos(50_000_000));
        config.validate().unwrap();
    }
}
