//! Scenario files: one TOML file names the plant, its friction, the sensor, the trajectory and
//! the paper's gains. Loading validates everything; every error names the file and the key.

use std::fmt;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use tdcim_control::trajectory::{Trajectory, TrajectorySpec};
use tdcim_control::{
    ControllerConfig, ControllerKind, ControllerSpec, MAX_JOINTS, Nanos, check_per_joint,
};

use crate::drive::DriveSpec;
use crate::dynamics::RigidBodySpec;
use crate::friction::FrictionSpec;
use crate::plant::Plant;
use crate::sensor::{Sensor, SensorSpec};

/// A scenario file that could not be used.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioError {
    /// The file.
    pub path: PathBuf,
    /// The key at fault (dotted path), when known.
    pub key: Option<String>,
    /// What is wrong and what is allowed.
    pub message: String,
}

impl fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.key {
            Some(key) => write!(f, "{}: key `{key}`: {}", self.path.display(), self.message),
            None => write!(f, "{}: {}", self.path.display(), self.message),
        }
    }
}

impl std::error::Error for ScenarioError {}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct ScenarioFile {
    name: String,
    #[serde(default)]
    description: String,
    joints: Vec<String>,
    run: RunSection,
    plant: RigidBodySpec,
    friction: Vec<FrictionSpec>,
    #[serde(default = "default_sensor")]
    sensor: SensorSpec,
    #[serde(default)]
    initial: InitialSection,
    trajectory: TrajectorySpec,
    controller: ControllerSpec,
    #[serde(default)]
    drive: Option<DriveSpec>,
}

fn default_sensor() -> SensorSpec {
    SensorSpec {
        counts_per_rev: None,
        noise_std_rad: 0.0,
        seed: 1,
        velocity: crate::sensor::VelocityMode::Ideal,
    }
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct RunSection {
    period_s: f64,
    duration_s: f64,
    #[serde(default = "default_substeps")]
    substeps: u32,
}

fn default_substeps() -> u32 {
    20
}

#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct InitialSection {
    /// Plant start = reference at t = 0 plus this offset (rad).
    #[serde(default)]
    offset_rad: Vec<f64>,
}

/// A loaded, validated scenario.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// Where it came from.
    pub path: PathBuf,
    /// Its name.
    pub name: String,
    /// One line on what it shows.
    pub description: String,
    /// Joint names.
    pub joint_names: Vec<String>,
    /// Control period `L`.
    pub period: Nanos,
    /// Length of a run.
    pub duration: Nanos,
    /// Plant sub-steps per control period.
    pub substeps: u32,
    /// Rigid-body model.
    pub plant: RigidBodySpec,
    /// Friction per joint.
    pub friction: Vec<FrictionSpec>,
    /// Sensor model.
    pub sensor: SensorSpec,
    /// Initial offset of the plant from the reference (rad).
    pub initial_offset_rad: Vec<f64>,
    /// The reference.
    pub trajectory_spec: TrajectorySpec,
    /// Validated reference.
    pub trajectory: Trajectory,
    /// The drive chain between controller and plant (`[drive]`); `None`: the controller's
    /// torque reaches the plant at once and the `[sensor]` alone measures.
    pub drive: Option<DriveSpec>,
    controller: ControllerSpec,
}

impl Scenario {
    /// Reads and validates a scenario file.
    pub fn load(path: &Path) -> Result<Scenario, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|error| ScenarioError {
            path: path.to_path_buf(),
            key: None,
            message: format!("cannot read the file: {error}"),
        })?;
        Scenario::parse(path, &text)
    }

    /// Validates a scenario given as text; `path` is only used in messages.
    pub fn parse(path: &Path, text: &str) -> Result<Scenario, ScenarioError> {
        let fail = |key: &str, message: String| ScenarioError {
            path: path.to_path_buf(),
            key: Some(key.to_string()),
            message,
        };
        let file: ScenarioFile = toml::from_str(text).map_err(|error| ScenarioError {
            path: path.to_path_buf(),
            key: None,
            message: error.to_string().trim_end().replace('\n', "\n  "),
        })?;
        let n_joints = file.joints.len();
        if n_joints == 0 || n_joints > MAX_JOINTS {
            return Err(fail(
                "joints",
                format!("{n_joints} joints, expected 1..={MAX_JOINTS}"),
            ));
        }
        file.controller
            .check(n_joints)
            .map_err(|error| fail(error.key, error.message))?;
        check_per_joint(
            "initial.offset_rad",
            &file.initial.offset_rad,
            n_joints,
            true,
        )
        .map_err(|error| fail(error.key, error.message))?;
        if file.friction.len() != n_joints {
            return Err(fail(
                "friction",
                format!(
                    "{} entries, expected {n_joints} (one [[friction]] per joint)",
                    file.friction.len()
                ),
            ));
        }
        let period =
            duration_within(file.run.period_s, MIN_PERIOD_S, MAX_PERIOD_S).ok_or_else(|| {
                fail(
                    "run.period_s",
                    format!(
                        "{} is out of range, expected {MIN_PERIOD_S} to {MAX_PERIOD_S} s",
                        file.run.period_s
                    ),
                )
            })?;
        let duration = duration_within(file.run.duration_s, file.run.period_s, MAX_DURATION_S)
            .ok_or_else(|| {
                fail(
                    "run.duration_s",
                    format!(
                        "{} is out of range, expected one period to {MAX_DURATION_S} s",
                        file.run.duration_s
                    ),
                )
            })?;
        if !(MIN_SUBSTEPS..=MAX_SUBSTEPS).contains(&file.run.substeps) {
            return Err(fail(
                "run.substeps",
                format!(
                    "{} is out of range, expected {MIN_SUBSTEPS} to {MAX_SUBSTEPS} per control period",
                    file.run.substeps
                ),
            ));
        }
        let trajectory = Trajectory::new(&file.trajectory, n_joints)
            .map_err(|error| fail("trajectory", error.to_string()))?;
        let scenario = Scenario {
            path: path.to_path_buf(),
            name: file.name,
            description: file.description,
            joint_names: file.joints,
            period,
            duration,
            substeps: file.run.substeps,
            plant: file.plant,
            friction: file.friction,
            sensor: file.sensor,
            initial_offset_rad: file.initial.offset_rad,
            trajectory_spec: file.trajectory,
            trajectory,
            drive: file.drive,
            controller: file.controller,
        };
        // Build every part once so that a bad value fails here, naming its section.
        scenario
            .build_plant()
            .map_err(|error| fail("plant", error.to_string()))?;
        Sensor::new(&scenario.sensor, n_joints)
            .map_err(|error| fail("sensor", error.to_string()))?;
        if let Some(drive) = &scenario.drive {
            drive.validate().map_err(|error| fail("drive", error))?;
        }
        for kind in [
            ControllerKind::Tdc,
            ControllerKind::Tdcim,
            ControllerKind::Pd,
        ] {
            scenario
                .controller_config(kind, None)
                .validate()
                .map_err(|error| fail("controller", error.to_string()))?;
        }
        Ok(scenario)
    }

    /// Number of joints.
    pub fn n_joints(&self) -> usize {
        self.joint_names.len()
    }

    /// The scenario's `Mbar` for a controller kind (PD falls back to TDC's).
    pub fn mbar(&self, kind: ControllerKind) -> &[f64] {
        self.controller.mbar(kind)
    }

    /// The controller configuration for a kind, optionally with another `Mbar`.
    pub fn controller_config(
        &self,
        kind: ControllerKind,
        mbar: Option<&[f64]>,
    ) -> ControllerConfig {
        self.controller
            .config(kind, mbar, self.period, self.n_joints())
    }

    /// A plant in its initial state (reference at t = 0 plus the initial offset).
    pub fn build_plant(&self) -> Result<Plant, crate::plant::PlantError> {
        let max_substep = Nanos((self.period.0 / u64::from(self.substeps)).max(1));
        let mut plant = Plant::new(&self.plant, &self.friction, max_substep)?;
        let mut start = tdcim_control::trajectory::ReferenceSample::ZERO;
        self.trajectory.sample(0.0, &mut start);
        let mut q_rad = start.q_rad;
        for (q, offset) in q_rad.iter_mut().zip(&self.initial_offset_rad) {
            *q += offset;
        }
        plant.set_state(&q_rad, &start.qd_rad_s);
        Ok(plant)
    }

    /// The sensor model.
    pub fn build_sensor(&self) -> Result<Sensor, crate::plant::PlantError> {
        Sensor::new(&self.sensor, self.n_joints())
    }

    /// Number of control cycles in a run.
    pub fn n_cycles(&self) -> u64 {
        self.duration.0 / self.period.0
    }
}

/// Shortest control period a scenario may use (s).
const MIN_PERIOD_S: f64 = 1e-5;
/// Longest control period (s).
const MAX_PERIOD_S: f64 = 1.0;
/// Longest run (s): an hour of simulated time.
const MAX_DURATION_S: f64 = 3600.0;
/// Fewest plant sub-steps per control period.
const MIN_SUBSTEPS: u32 = 10;
/// Most plant sub-steps per control period.
const MAX_SUBSTEPS: u32 = 10_000;

fn duration_within(seconds: f64, min_s: f64, max_s: f64) -> Option<Nanos> {
    (seconds.is_finite() && seconds >= min_s && seconds <= max_s)
        .then(|| Nanos::from_secs_f64(seconds))
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = r#"
name = "minimal"
joints = ["j1"]
[run]
period_s = 0.001
duration_s = 1.0
[plant]
model = "arm1dof"
mass_kg = 1.0
length_m = 1.0
[[friction]]
kind = "none"
[trajectory]
kind = "hold"
q_rad = [0.0]
[controller]
kd = [20.0]
kp = [100.0]
[controller.mbar]
tdc = [1.0]
tdcim = [0.5]
"#;

    fn parse(text: &str) -> Result<Scenario, ScenarioError> {
        Scenario::parse(Path::new("test.toml"), text)
    }

    #[test]
    fn minimal_scenario_loads() {
        let scenario = parse(MINIMAL).expect("valid");
        assert_eq!(scenario.n_cycles(), 1000);
        assert_eq!(scenario.mbar(ControllerKind::Pd), &[1.0]);
    }

    #[test]
    fn unknown_key_names_key_and_file() {
        let text = MINIMAL.replace("duration_s = 1.0", "duration_s = 1.0\nspeed = 3");
        let message = parse(&text).expect_err("unknown key").to_string();
        assert!(message.starts_with("test.toml: "), "{message}");
        assert!(message.contains("unknown field `speed`"), "{message}");
    }

    #[test]
    fn bad_values_name_the_key() {
        let text = MINIMAL.replace("kd = [20.0]", "kd = [20.0, 3.0]");
        assert_eq!(
            parse(&text).expect_err("two gains").to_string(),
            "test.toml: key `controller.kd`: 2 values, expected 1 (one per joint)"
        );
        let text = MINIMAL.replace("period_s = 0.001", "period_s = -0.001");
        assert_eq!(
            parse(&text).expect_err("negative period").to_string(),
            "test.toml: key `run.period_s`: -0.001 is out of range, expected 0.00001 to 1 s"
        );
        let text = MINIMAL.replace("tdcim = [0.5]", "tdcim = [0.0]");
        assert_eq!(
            parse(&text).expect_err("zero mbar").to_string(),
            "test.toml: key `controller`: joint 0: mbar = 0 is invalid, expected a finite number > 0"
        );
    }
}
