//! Reads the parts of a plant-sim scenario file the daemon needs for `--trajectory`: the joint
//! names, the period, the `[controller]` gains and the `[trajectory]`. The daemon does not
//! depend on tdcim-plant-sim; it reads the TOML as a table, so the numbers it feeds its
//! controller are exactly those `tdcim-plant-sim offline` uses.

use std::path::Path;

use serde::Deserialize;
use tdcim_control::trajectory::{Trajectory, TrajectorySpec};
use tdcim_control::{AccelSource, ControllerConfig, ControllerKind, JointGains, Nanos, TdcimForm};

/// What `--trajectory <scenario.toml>` provides.
#[derive(Debug, Clone)]
pub struct ScenarioTrajectory {
    /// Joint names of the scenario.
    pub joint_names: Vec<String>,
    /// The scenario's control period.
    pub period: Nanos,
    /// The validated reference.
    pub trajectory: Trajectory,
    /// Controller gains of the scenario for each kind are built by [`Self::controller_config`].
    controller: ControllerPart,
}

#[derive(Debug, Clone, Deserialize)]
struct ControllerPart {
    kd: Vec<f64>,
    kp: Vec<f64>,
    #[serde(default)]
    torque_limit_nm: Vec<f64>,
    #[serde(default)]
    accel_source: AccelSource,
    #[serde(default)]
    tdcim_form: TdcimForm,
    #[serde(default)]
    tde_cutoff_hz: Option<f64>,
    #[serde(default)]
    accel_cutoff_hz: Option<f64>,
    #[serde(default)]
    actuation_delay_cycles: Option<u8>,
    mbar: MbarPart,
}

#[derive(Debug, Clone, Deserialize)]
struct MbarPart {
    tdc: Vec<f64>,
    tdcim: Vec<f64>,
    #[serde(default)]
    pd: Vec<f64>,
}

fn key_error(path: &Path, key: &str, message: impl std::fmt::Display) -> anyhow::Error {
    anyhow::anyhow!("{}: key `{key}`: {message}", path.display())
}

impl ScenarioTrajectory {
    /// Reads `path`.
    pub fn load(path: &Path) -> anyhow::Result<ScenarioTrajectory> {
        let text = std::fs::read_to_string(path)
            .map_err(|error| anyhow::anyhow!("{}: cannot read: {error}", path.display()))?;
        let table: toml::Table = toml::from_str(&text)
            .map_err(|error| anyhow::anyhow!("{}: {error}", path.display()))?;
        let joint_names: Vec<String> = table
            .get("joints")
            .cloned()
            .ok_or_else(|| key_error(path, "joints", "missing"))?
            .try_into()
            .map_err(|error| key_error(path, "joints", error))?;
        let period_s = table
            .get("run")
            .and_then(|run| run.get("period_s"))
            .and_then(|value| value.as_float())
            .ok_or_else(|| key_error(path, "run.period_s", "missing, expected seconds"))?;
        if !(period_s.is_finite() && period_s > 0.0) {
            return Err(key_error(path, "run.period_s", "expected a number > 0"));
        }
        let period = Nanos::from_secs_f64(period_s);
        let spec: TrajectorySpec = table
            .get("trajectory")
            .cloned()
            .ok_or_else(|| key_error(path, "trajectory", "missing"))?
            .try_into()
            .map_err(|error| key_error(path, "trajectory", error))?;
        let trajectory = Trajectory::new(&spec, joint_names.len())
            .map_err(|error| key_error(path, "trajectory", error))?;
        let controller: ControllerPart = table
            .get("controller")
            .cloned()
            .ok_or_else(|| key_error(path, "controller", "missing"))?
            .try_into()
            .map_err(|error| key_error(path, "controller", error))?;
        let n_joints = joint_names.len();
        for (key, values, allow_empty) in [
            ("controller.kd", &controller.kd, false),
            ("controller.kp", &controller.kp, false),
            (
                "controller.torque_limit_nm",
                &controller.torque_limit_nm,
                true,
            ),
            ("controller.mbar.tdc", &controller.mbar.tdc, false),
            ("controller.mbar.tdcim", &controller.mbar.tdcim, false),
            ("controller.mbar.pd", &controller.mbar.pd, true),
        ] {
            if !(values.len() == n_joints || (allow_empty && values.is_empty())) {
                return Err(key_error(
                    path,
                    key,
                    format!(
                        "{} values, expected {n_joints} (one per joint)",
                        values.len()
                    ),
                ));
            }
        }
        Ok(ScenarioTrajectory {
            joint_names,
            period,
            trajectory,
            controller,
        })
    }

    /// The scenario's `controller.actuation_delay_cycles`, if it sets one (the daemon keeps
    /// its backend's otherwise).
    pub fn actuation_delay_cycles(&self) -> Option<u8> {
        self.controller.actuation_delay_cycles
    }

    /// The scenario's controller for `kind`, built exactly as plant-sim's offline run builds it
    /// (same `Mbar` choice, gains, limits, acceleration source, cut-off, gap threshold 50 L).
    pub fn controller_config(&self, kind: ControllerKind) -> ControllerConfig {
        let part = &self.controller;
        let mbar: &[f64] = match kind {
            ControllerKind::Tdc => &part.mbar.tdc,
            ControllerKind::Tdcim => &part.mbar.tdcim,
            ControllerKind::Pd if part.mbar.pd.is_empty() => &part.mbar.tdc,
            ControllerKind::Pd => &part.mbar.pd,
        };
        let mut config = ControllerConfig::new(kind, mbar);
        config.tdcim_form = part.tdcim_form;
        config.accel_source = part.accel_source;
        config.tde_cutoff_hz = part.tde_cutoff_hz;
        config.accel_cutoff_hz = part.accel_cutoff_hz;
        config.actuation_delay_cycles = part.actuation_delay_cycles.unwrap_or(0);
        config.nominal_period = self.period;
        config.max_dt = Nanos(self.period.0.saturating_mul(50));
        for joint_idx in 0..self.joint_names.len() {
            config.joints[joint_idx] = JointGains {
                mbar: mbar.get(joint_idx).copied().unwrap_or(f64::NAN),
                kd: part.kd[joint_idx],
                kp: part.kp[joint_idx],
                torque_limit_nm: part
                    .torque_limit_nm
                    .get(joint_idx)
                    .copied()
                    .unwrap_or(f64::INFINITY),
            };
        }
        config
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn paper_scenario_gives_table_ii_gains() {
        let path =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper-scara-circle.toml");
        let scenario = ScenarioTrajectory::load(&path).unwrap();
        assert_eq!(scenario.joint_names, ["shoulder", "elbow"]);
        assert_eq!(scenario.period, Nanos(1_000_000));
        let config = scenario.controller_config(ControllerKind::Tdcim);
        assert_eq!(config.joints[0].mbar, 0.03);
        assert_eq!(config.joints[1].torque_limit_nm, 10.0);
        assert_eq!(config.max_dt, Nanos(50_000_000));
        config.validate().unwrap();
    }
}
