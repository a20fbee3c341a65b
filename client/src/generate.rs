//! Trajectory generators: the SCARA Cartesian circle (inverse kinematics through
//! tdcim-control's `TrajectorySpec::ScaraCircle`), joint sines, quintic point-to-point and
//! hold, sampled into knots with positions and velocities.

use anyhow::{Context, bail};
use tdcim_control::trajectory::{Elbow, ReferenceSample, Trajectory, TrajectorySpec};

use crate::trajfile::{FilePoint, TrajFile};

/// Most points a generator writes: the largest capacity a daemon can be configured with
/// (`trajectory.max_points` <= 1 000 000).
pub const MAX_GENERATED_POINTS: usize = 1_000_000;

/// Samples a validated trajectory description every `1 / rate_hz` seconds from 0 to its end
/// (the end included), with positions and velocities.
pub fn sample_spec(
    spec: &TrajectorySpec,
    joints: &[String],
    rate_hz: f64,
    duration_s: f64,
) -> anyhow::Result<TrajFile> {
    if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= 100_000.0) {
        bail!("--rate {rate_hz} Hz is out of range, expected 0 < rate <= 100000");
    }
    if !(duration_s.is_finite() && duration_s > 0.0) {
        bail!("the duration {duration_s} s must be > 0");
    }
    // Bounded before anything is allocated: `--duration 1e9` is refused, not attempted.
    let n_steps_f = (duration_s * rate_hz).round().max(1.0);
    if n_steps_f >= MAX_GENERATED_POINTS as f64 {
        bail!(
            "{duration_s} s at {rate_hz} Hz gives {} points, at most {MAX_GENERATED_POINTS} \
             (the largest trajectory.max_points a daemon takes); shorten --duration or lower \
             --rate",
            n_steps_f + 1.0
        );
    }
    let trajectory =
        Trajectory::new(spec, joints.len()).map_err(|error| anyhow::anyhow!("{error}"))?;
    let n_steps = n_steps_f as usize;
    let mut points = Vec::with_capacity(n_steps + 1);
    let mut sample = ReferenceSample::ZERO;
    let n_joints = joints.len();
    for step in 0..=n_steps {
        let t_s = duration_s * step as f64 / n_steps as f64;
        trajectory.sample(t_s, &mut sample);
        points.push(FilePoint {
            t: t_s,
            q: sample.q_rad[..n_joints].to_vec(),
            qd: Some(sample.qd_rad_s[..n_joints].to_vec()),
        });
    }
    Ok(TrajFile {
        joints: joints.to_vec(),
        points,
    })
}

/// Parameters of the SCARA circle.
#[derive(Clone, Debug, PartialEq)]
pub struct CircleParams {
    /// Link lengths (m).
    pub links_m: [f64; 2],
    /// Centre (m).
    pub center_m: [f64; 2],
    /// Radius (m).
    pub radius_m: f64,
    /// Time of one lap (s).
    pub period_s: f64,
    /// Angle where the lap starts (rad).
    pub start_angle_rad: f64,
    /// Elbow branch.
    pub elbow: Elbow,
}

impl CircleParams {
    /// The paper's circle (Fig. 12): links 0.35/0.2 m, centre (0.35, 0.2) m, 10 mm, 4 s.
    #[cfg(test)]
    pub const PAPER: CircleParams = CircleParams {
        links_m: [0.35, 0.2],
        center_m: [0.35, 0.2],
        radius_m: 0.01,
        period_s: 4.0,
        start_angle_rad: 0.0,
        elbow: Elbow::Left,
    };

    /// The description for tdcim-control.
    pub fn spec(&self) -> TrajectorySpec {
        TrajectorySpec::ScaraCircle {
            link1_m: self.links_m[0],
            link2_m: self.links_m[1],
            center_m: self.center_m,
            radius_m: self.radius_m,
            period_s: self.period_s,
            start_angle_rad: self.start_angle_rad,
            elbow: self.elbow,
        }
    }
}

/// One lap of the circle, rest to rest.
pub fn circle(params: &CircleParams, joints: &[String], rate_hz: f64) -> anyhow::Result<TrajFile> {
    if joints.len() != 2 {
        bail!("the circle is for a 2-joint SCARA; give exactly two --joints names");
    }
    sample_spec(&params.spec(), joints, rate_hz, params.period_s).context("circle")
}

/// Parses `a,b,c` into numbers, one per joint (a single value is repeated for every joint).
pub fn per_joint(name: &str, values: &[f64], n_joints: usize) -> anyhow::Result<Vec<f64>> {
    match values.len() {
        1 => Ok(vec![values[0]; n_joints]),
        n if n == n_joints => Ok(values.to_vec()),
        n => bail!("--{name} has {n} values for {n_joints} joints; give one, or one per joint"),
    }
}

/// Default joint names `j0, j1, ...`.
pub fn default_joint_names(n_joints: usize) -> Vec<String> {
    (0..n_joints).map(|idx| format!("j{idx}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use tdcim_control::trajectory::PlanarArm2;

    #[test]
    fn circle_knots_lie_on_the_circle_and_start_at_rest() {
        let joints = vec!["shoulder".to_string(), "elbow".to_string()];
        let file = circle(&CircleParams::PAPER, &joints, 100.0).expect("paper circle");
        assert_eq!(file.points.len(), 401);
        assert_eq!(file.points[400].t, 4.0);
        let arm = PlanarArm2 {
            link1_m: 0.35,
            link2_m: 0.2,
        };
        for point in &file.points {
            let tip = arm.forward([point.q[0], point.q[1]]);
            let radius_m = (tip[0] - 0.35).hypot(tip[1] - 0.2);
            assert!((radius_m - 0.01).abs() < 1e-12);
        }
        assert_eq!(file.points[0].qd, Some(vec![0.0, 0.0]));
    }

    #[test]
    fn p2p_ends_where_asked() {
        let spec = TrajectorySpec::P2p {
            from_rad: vec![0.0, 1.0],
            to_rad: vec![0.5, -1.0],
            duration_s: 2.0,
        };
        let file = sample_spec(&spec, &default_joint_names(2), 50.0, 2.0).expect("valid");
        assert_eq!(file.points.len(), 101);
        let last = &file.points[100];
        assert_eq!((last.t, last.q.clone()), (2.0, vec![0.5, -1.0]));
        assert_eq!(file.joints, ["j0", "j1"]);
    }

    #[test]
    fn a_huge_duration_is_refused_before_allocating() {
        let spec = TrajectorySpec::Hold { q_rad: vec![0.0] };
        let error = sample_spec(&spec, &default_joint_names(1), 100.0, 1e9)
            .expect_err("far too many points");
        assert_eq!(
            error.to_string(),
            "1000000000 s at 100 Hz gives 100000000001 points, at most 1000000 (the largest \
             trajectory.max_points a daemon takes); shorten --duration or lower --rate"
        );
        let fits = sample_spec(&spec, &default_joint_names(1), 100.0, 9999.99).expect("fits");
        assert_eq!(fits.points.len(), 1_000_000);
    }

    #[test]
    fn per_joint_values_repeat_or_match() {
        assert_eq!(per_joint("kd", &[20.0], 2).expect("one"), [20.0, 20.0]);
        assert_eq!(
            per_joint("kd", &[1.0, 2.0, 3.0], 2)
                .expect_err("three for two")
                .to_string(),
            "--kd has 3 values for 2 joints; give one, or one per joint"
        );
    }
}
