//! Reads the parts of a plant-sim scenario file the daemon needs for `--trajectory`: the joint
//! names, the period, the `[controller]` gains and the `[trajectory]`. The daemon does not
//! depend on tdcim-plant-sim; it reads the TOML as a table, so the numbers it feeds its
//! controller are exactly those `tdcim-plant-sim offline` uses.

use std::path::{Path, PathBuf};

use tdcim_control::trajectory::{Trajectory, TrajectorySpec};
use tdcim_control::{ControllerConfig, ControllerKind, ControllerSpec, Nanos};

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
    controller: ControllerSpec,
}

/// A scenario file `--trajectory` cannot use; the message names the file and, where one is at
/// fault, the key.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file cannot be read.
    #[error("{}: cannot read: {error}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        error: std::io::Error,
    },
    /// The file is not TOML.
    #[error("{}: {message}", path.display())]
    Syntax {
        /// The file.
        path: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// A key is missing or its value is wrong.
    #[error("{}: key `{key}`: {message}", path.display())]
    Key {
        /// The file.
        path: PathBuf,
        /// The dotted key.
        key: String,
        /// What is wrong and what is expected.
        message: String,
    },
}

fn key_error(path: &Path, key: &str, message: impl std::fmt::Display) -> ScenarioError {
    ScenarioError::Key {
        path: path.to_path_buf(),
        key: key.to_string(),
        message: message.to_string(),
    }
}

impl ScenarioTrajectory {
    /// Reads `path`.
    pub fn load(path: &Path) -> Result<ScenarioTrajectory, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|error| ScenarioError::Read {
            path: path.to_path_buf(),
            error,
        })?;
        Self::parse(path, &text)
    }

    /// Reads a scenario given as text; `path` is only used in messages.
    pub fn parse(path: &Path, text: &str) -> Result<ScenarioTrajectory, ScenarioError> {
        let table: toml::Table = toml::from_str(text).map_err(|error| ScenarioError::Syntax {
            path: path.to_path_buf(),
            message: error.to_string(),
        })?;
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
        let controller: ControllerSpec = table
            .get("controller")
            .cloned()
            .ok_or_else(|| key_error(path, "controller", "missing"))?
            .try_into()
            .map_err(|error| key_error(path, "controller", error))?;
        controller
            .check(joint_names.len())
            .map_err(|error| key_error(path, error.key, error.message))?;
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
        self.controller.options.actuation_delay_cycles
    }

    /// The scenario's controller for `kind`, built exactly as plant-sim's offline run builds it
    /// (one [`ControllerSpec`] for both).
    pub fn controller_config(&self, kind: ControllerKind) -> ControllerConfig {
        self.controller
            .config(kind, None, self.period, self.joint_names.len())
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

    #[test]
    fn typo_in_controller_is_refused_naming_the_key() {
        let path =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper-scara-circle.toml");
        let text = std::fs::read_to_string(&path).unwrap();
        // A key plant-sim refuses must not be accepted here either.
        let text = text.replacen("\nkd = ", "\nkdd = 1.0\nkd = ", 1);
        let message = ScenarioTrajectory::parse(Path::new("typo.toml"), &text)
            .unwrap_err()
            .to_string();
        assert!(
            message.starts_with("typo.toml: key `controller`: unknown field `kdd`"),
            "{message}"
        );
        let text = std::fs::read_to_string(&path).unwrap().replacen(
            "\ntdcim = ",
            "\ntdcm = [1.0, 1.0]\ntdcim = ",
            1,
        );
        let message = ScenarioTrajectory::parse(Path::new("typo.toml"), &text)
            .unwrap_err()
            .to_string();
        assert!(
            message.starts_with("typo.toml: key `controller`: unknown field `tdcm`"),
            "{message}"
        );
    }
}
