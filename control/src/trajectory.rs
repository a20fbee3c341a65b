//! Reference trajectories evaluated per cycle without allocation: hold, joint sine, quintic
//! point-to-point, and the paper's SCARA Cartesian circle through inverse kinematics.
//!
//! A [`TrajectorySpec`] is the serialisable description (scenario files, the daemon's
//! `--trajectory`); [`Trajectory::new`] validates it once and [`Trajectory::sample`] evaluates
//! it at a time in seconds from the start. After its end a trajectory holds its last point.

use core::f64::consts::PI;
use core::fmt;

use serde::{Deserialize, Serialize};

use crate::{JointArray, MAX_JOINTS};

/// Desired position, velocity and acceleration of every joint at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReferenceSample {
    /// Desired positions (rad).
    pub q_rad: JointArray,
    /// Desired velocities (rad/s).
    pub qd_rad_s: JointArray,
    /// Desired accelerations (rad/s^2).
    pub qdd_rad_s2: JointArray,
}

impl ReferenceSample {
    /// All zero.
    pub const ZERO: ReferenceSample = ReferenceSample {
        q_rad: [0.0; MAX_JOINTS],
        qd_rad_s: [0.0; MAX_JOINTS],
        qdd_rad_s2: [0.0; MAX_JOINTS],
    };
}

/// Which of the two inverse-kinematics solutions a SCARA circle uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Elbow {
    /// Positive elbow angle.
    #[default]
    Left,
    /// Negative elbow angle.
    Right,
}

/// The serialisable description of a trajectory (`kind = "..."` in TOML).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum TrajectorySpec {
    /// Hold fixed positions.
    Hold {
        /// Positions to hold (rad), one per joint.
        q_rad: Vec<f64>,
    },
    /// `q = offset + amplitude sin(2 pi f t)` per joint.
    Sine {
        /// Centre of the motion (rad).
        offset_rad: Vec<f64>,
        /// Amplitude (rad).
        amplitude_rad: Vec<f64>,
        /// Frequency (Hz).
        frequency_hz: Vec<f64>,
        /// Length of the motion (s).
        duration_s: f64,
    },
    /// Quintic point-to-point: rest to rest in `duration_s`.
    P2p {
        /// Start positions (rad).
        from_rad: Vec<f64>,
        /// End positions (rad).
        to_rad: Vec<f64>,
        /// Time of the move (s).
        duration_s: f64,
    },
    /// One lap of a Cartesian circle for a 2-link planar arm, with a quintic time scaling of
    /// the phase (rest to rest: velocity and acceleration zero at both ends).
    ScaraCircle {
        /// Length of link 1 (m).
        link1_m: f64,
        /// Length of link 2 (m).
        link2_m: f64,
        /// Circle centre `[x, y]` in the base frame (m).
        center_m: [f64; 2],
        /// Radius (m).
        radius_m: f64,
        /// Time of one lap (s).
        period_s: f64,
        /// Angle on the circle where the lap starts (rad, from the +x axis).
        #[serde(default)]
        start_angle_rad: f64,
        /// Inverse-kinematics branch.
        #[serde(default)]
        elbow: Elbow,
    },
}

/// Why a trajectory description was refused.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TrajectoryError {
    /// A list has the wrong number of entries.
    JointCount {
        /// Field name.
        field: &'static str,
        /// Entries found.
        found: usize,
        /// Entries expected.
        expected: usize,
    },
    /// A value is not finite or out of its range.
    Value {
        /// Field name.
        field: &'static str,
        /// The refused value.
        value: f64,
    },
    /// A circle point is out of the arm's reach or too close to the singular stretch.
    Unreachable {
        /// Distance from the base (m).
        distance_m: f64,
    },
}

impl fmt::Display for TrajectoryError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TrajectoryError::JointCount {
                field,
                found,
                expected,
            } => {
                write!(
                    f,
                    "{field} has {found} entries, expected {expected} (one per joint)"
                )
            }
            TrajectoryError::Value { field, value } => {
                write!(f, "{field} = {value} is out of range")
            }
            TrajectoryError::Unreachable { distance_m } => write!(
                f,
                "circle point at {distance_m:.4} m from the base is outside the arm's \
                 well-conditioned reach"
            ),
        }
    }
}

impl core::error::Error for TrajectoryError {}

/// Quintic rest-to-rest scaling `s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5` on `[0, 1]`;
/// returns `(s, ds/dt, d2s/dt2)` for `t` in seconds over a duration.
pub fn quintic_scaling(t_s: f64, duration_s: f64) -> (f64, f64, f64) {
    if t_s <= 0.0 {
        return (0.0, 0.0, 0.0);
    }
    if t_s >= duration_s {
        return (1.0, 0.0, 0.0);
    }
    let tau = t_s / duration_s;
    let tau2 = tau * tau;
    let tau3 = tau2 * tau;
    let s = tau3 * (10.0 - 15.0 * tau + 6.0 * tau2);
    let ds = 30.0 * tau2 * (1.0 - 2.0 * tau + tau2) / duration_s;
    let dds = 60.0 * tau * (1.0 - 3.0 * tau + 2.0 * tau2) / (duration_s * duration_s);
    (s, ds, dds)
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Shape {
    Hold,
    Sine {
        offset_rad: JointArray,
        amplitude_rad: JointArray,
        omega_rad_s: JointArray,
    },
    P2p {
        from_rad: JointArray,
        to_rad: JointArray,
    },
    ScaraCircle {
        link1_m: f64,
        link2_m: f64,
        center_m: [f64; 2],
        radius_m: f64,
        start_angle_rad: f64,
        elbow_sign: f64,
    },
}

/// A validated trajectory, evaluated without allocation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Trajectory {
    n_joints: usize,
    duration_s: f64,
    shape: Shape,
    hold: ReferenceSample,
}

fn to_array(
    field: &'static str,
    values: &[f64],
    n_joints: usize,
) -> Result<JointArray, TrajectoryError> {
    if values.len() != n_joints {
        return Err(TrajectoryError::JointCount {
            field,
            found: values.len(),
            expected: n_joints,
        });
    }
    let mut array = [0.0; MAX_JOINTS];
    for (slot, value) in array.iter_mut().zip(values) {
        if !value.is_finite() {
            return Err(TrajectoryError::Value {
                field,
                value: *value,
            });
        }
        *slot = *value;
    }
    Ok(array)
}

fn positive(field: &'static str, value: f64) -> Result<f64, TrajectoryError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(TrajectoryError::Value { field, value })
    }
}

impl Trajectory {
    /// Validates a description for an arm with `n_joints` joints.
    pub fn new(spec: &TrajectorySpec, n_joints: usize) -> Result<Trajectory, TrajectoryError> {
        if n_joints == 0 || n_joints > MAX_JOINTS {
            return Err(TrajectoryError::JointCount {
                field: "joints",
                found: n_joints,
                expected: MAX_JOINTS,
            });
        }
        let (duration_s, shape) = match spec {
            TrajectorySpec::Hold { q_rad } => {
                let q_rad = to_array("q_rad", q_rad, n_joints)?;
                let mut hold = ReferenceSample::ZERO;
                hold.q_rad = q_rad;
                return Ok(Trajectory {
                    n_joints,
                    duration_s: 0.0,
                    shape: Shape::Hold,
                    hold,
                });
            }
            TrajectorySpec::Sine {
                offset_rad,
                amplitude_rad,
                frequency_hz,
                duration_s,
            } => {
                let frequency_hz = to_array("frequency_hz", frequency_hz, n_joints)?;
                let mut omega_rad_s = [0.0; MAX_JOINTS];
                for (omega, f_hz) in omega_rad_s.iter_mut().zip(&frequency_hz) {
                    *omega = 2.0 * PI * f_hz;
                }
                let shape = Shape::Sine {
                    offset_rad: to_array("offset_rad", offset_rad, n_joints)?,
                    amplitude_rad: to_array("amplitude_rad", amplitude_rad, n_joints)?,
                    omega_rad_s,
                };
                (positive("duration_s", *duration_s)?, shape)
            }
            TrajectorySpec::P2p {
                from_rad,
                to_rad,
                duration_s,
            } => {
                let shape = Shape::P2p {
                    from_rad: to_array("from_rad", from_rad, n_joints)?,
                    to_rad: to_array("to_rad", to_rad, n_joints)?,
                };
                (positive("duration_s", *duration_s)?, shape)
            }
            TrajectorySpec::ScaraCircle {
                link1_m,
                link2_m,
                center_m,
                radius_m,
                period_s,
                start_angle_rad,
                elbow,
            } => {
                if n_joints != 2 {
                    return Err(TrajectoryError::JointCount {
                        field: "joints",
                        found: n_joints,
                        expected: 2,
                    });
                }
                let link1_m = positive("link1_m", *link1_m)?;
                let link2_m = positive("link2_m", *link2_m)?;
                let radius_m = positive("radius_m", *radius_m)?;
                if !(center_m[0].is_finite() && center_m[1].is_finite()) {
                    return Err(TrajectoryError::Value {
                        field: "center_m",
                        value: f64::NAN,
                    });
                }
                if !start_angle_rad.is_finite() {
                    return Err(TrajectoryError::Value {
                        field: "start_angle_rad",
                        value: *start_angle_rad,
                    });
                }
                // Keep every point at least 1 % of the reach away from both singular rings.
                let centre_distance_m = center_m[0].hypot(center_m[1]);
                let reach_max_m = (link1_m + link2_m) * 0.99;
                let reach_min_m = (link1_m - link2_m).abs() * 1.01 + 1e-6;
                for distance_m in [centre_distance_m - radius_m, centre_distance_m + radius_m] {
                    if distance_m > reach_max_m || distance_m < reach_min_m {
                        return Err(TrajectoryError::Unreachable { distance_m });
                    }
                }
                let shape = Shape::ScaraCircle {
                    link1_m,
                    link2_m,
                    center_m: *center_m,
                    radius_m,
                    start_angle_rad: *start_angle_rad,
                    elbow_sign: if *elbow == Elbow::Left { 1.0 } else { -1.0 },
                };
                (positive("period_s", *period_s)?, shape)
            }
        };
        let mut trajectory = Trajectory {
            n_joints,
            duration_s,
            shape,
            hold: ReferenceSample::ZERO,
        };
        let mut end = ReferenceSample::ZERO;
        trajectory.evaluate(duration_s, &mut end);
        end.qd_rad_s = [0.0; MAX_JOINTS];
        end.qdd_rad_s2 = [0.0; MAX_JOINTS];
        trajectory.hold = end;
        Ok(trajectory)
    }

    /// Number of joints.
    pub fn n_joints(&self) -> usize {
        self.n_joints
    }

    /// Length of the motion (s); 0 for a hold.
    pub fn duration_s(&self) -> f64 {
        self.duration_s
    }

    /// The desired state `t_s` seconds after the start; after the end, the final position held.
    pub fn sample(&self, t_s: f64, out: &mut ReferenceSample) {
        if matches!(self.shape, Shape::Hold) || t_s >= self.duration_s || t_s.is_nan() {
            *out = self.hold;
        } else {
            self.evaluate(t_s.max(0.0), out);
        }
    }

    fn evaluate(&self, t_s: f64, out: &mut ReferenceSample) {
        *out = ReferenceSample::ZERO;
        match self.shape {
            Shape::Hold => *out = self.hold,
            Shape::Sine {
                offset_rad,
                amplitude_rad,
                omega_rad_s,
            } => {
                for joint_idx in 0..self.n_joints {
                    let phase = omega_rad_s[joint_idx] * t_s;
                    let amplitude = amplitude_rad[joint_idx];
                    let omega = omega_rad_s[joint_idx];
                    out.q_rad[joint_idx] = offset_rad[joint_idx] + amplitude * phase.sin();
                    out.qd_rad_s[joint_idx] = amplitude * omega * phase.cos();
                    out.qdd_rad_s2[joint_idx] = -amplitude * omega * omega * phase.sin();
                }
            }
            Shape::P2p { from_rad, to_rad } => {
                let (s, ds, dds) = quintic_scaling(t_s, self.duration_s);
                for joint_idx in 0..self.n_joints {
                    let span = to_rad[joint_idx] - from_rad[joint_idx];
                    out.q_rad[joint_idx] = from_rad[joint_idx] + span * s;
                    out.qd_rad_s[joint_idx] = span * ds;
                    out.qdd_rad_s2[joint_idx] = span * dds;
                }
            }
            Shape::ScaraCircle {
                link1_m,
                link2_m,
                center_m,
                radius_m,
                start_angle_rad,
                elbow_sign,
            } => {
                let (s, ds, dds) = quintic_scaling(t_s, self.duration_s);
                let phase = start_angle_rad + 2.0 * PI * s;
                let phase_rate = 2.0 * PI * ds;
                let phase_accel = 2.0 * PI * dds;
                let (sin_phase, cos_phase) = phase.sin_cos();
                let x_m = [
                    center_m[0] + radius_m * cos_phase,
                    center_m[1] + radius_m * sin_phase,
                ];
                let xd_m_s = [
                    -radius_m * phase_rate * sin_phase,
                    radius_m * phase_rate * cos_phase,
                ];
                let xdd_m_s2 = [
                    -radius_m * (phase_accel * sin_phase + phase_rate * phase_rate * cos_phase),
                    radius_m * (phase_accel * cos_phase - phase_rate * phase_rate * sin_phase),
                ];
                let arm = PlanarArm2 { link1_m, link2_m };
                let (q_rad, qd_rad_s, qdd_rad_s2) =
                    arm.inverse_kinematics(x_m, xd_m_s, xdd_m_s2, elbow_sign);
                out.q_rad[..2].copy_from_slice(&q_rad);
                out.qd_rad_s[..2].copy_from_slice(&qd_rad_s);
                out.qdd_rad_s2[..2].copy_from_slice(&qdd_rad_s2);
            }
        }
    }
}

/// Kinematics of a 2-link planar arm (a SCARA's two horizontal joints).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanarArm2 {
    /// Length of link 1 (m).
    pub link1_m: f64,
    /// Length of link 2 (m).
    pub link2_m: f64,
}

impl PlanarArm2 {
    /// Tip position `[x, y]` (m) for joint angles `q` (rad).
    pub fn forward(&self, q_rad: [f64; 2]) -> [f64; 2] {
        let q12 = q_rad[0] + q_rad[1];
        [
            self.link1_m * q_rad[0].cos() + self.link2_m * q12.cos(),
            self.link1_m * q_rad[0].sin() + self.link2_m * q12.sin(),
        ]
    }

    /// Joint position, velocity and acceleration for a tip position, velocity and
    /// acceleration; `elbow_sign` (+1 or -1) picks the branch. The point must be reachable.
    pub fn inverse_kinematics(
        &self,
        x_m: [f64; 2],
        xd_m_s: [f64; 2],
        xdd_m_s2: [f64; 2],
        elbow_sign: f64,
    ) -> ([f64; 2], [f64; 2], [f64; 2]) {
        let (l1, l2) = (self.link1_m, self.link2_m);
        let cos_q2 = ((x_m[0] * x_m[0] + x_m[1] * x_m[1] - l1 * l1 - l2 * l2) / (2.0 * l1 * l2))
            .clamp(-1.0, 1.0);
        let sin_q2 = elbow_sign * (1.0 - cos_q2 * cos_q2).max(0.0).sqrt();
        let q2 = sin_q2.atan2(cos_q2);
        let q1 = x_m[1].atan2(x_m[0]) - (l2 * sin_q2).atan2(l1 + l2 * cos_q2);
        let (s1, c1) = q1.sin_cos();
        let (s12, c12) = (q1 + q2).sin_cos();
        // Jacobian J = [[a, b], [c, d]].
        let (a, b) = (-l1 * s1 - l2 * s12, -l2 * s12);
        let (c, d) = (l1 * c1 + l2 * c12, l2 * c12);
        let det = a * d - b * c;
        let solve = |r0: f64, r1: f64| [(d * r0 - b * r1) / det, (-c * r0 + a * r1) / det];
        let qd = solve(xd_m_s[0], xd_m_s[1]);
        let w1 = qd[0];
        let w12 = qd[0] + qd[1];
        // xdd = J qdd + Jdot qd  =>  qdd = J^-1 (xdd - Jdot qd).
        let jdot_qd = [
            -l1 * c1 * w1 * qd[0] - l2 * c12 * w12 * w12,
            -l1 * s1 * w1 * qd[0] - l2 * s12 * w12 * w12,
        ];
        let qdd = solve(xdd_m_s2[0] - jdot_qd[0], xdd_m_s2[1] - jdot_qd[1]);
        ([q1, q2], qd, qdd)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper_circle() -> Trajectory {
        let spec = TrajectorySpec::ScaraCircle {
            link1_m: 0.35,
            link2_m: 0.2,
            center_m: [0.35, 0.2],
            radius_m: 0.01,
            period_s: 4.0,
            start_angle_rad: 0.0,
            elbow: Elbow::Left,
        };
        match Trajectory::new(&spec, 2) {
            Ok(trajectory) => trajectory,
            Err(error) => panic!("paper circle refused: {error}"),
        }
    }

    #[test]
    fn circle_tip_stays_on_the_circle() {
        let trajectory = paper_circle();
        let arm = PlanarArm2 {
            link1_m: 0.35,
            link2_m: 0.2,
        };
        let mut sample = ReferenceSample::ZERO;
        for step_idx in 0..=400 {
            trajectory.sample(step_idx as f64 * 0.01, &mut sample);
            let tip = arm.forward([sample.q_rad[0], sample.q_rad[1]]);
            let radius_m = (tip[0] - 0.35).hypot(tip[1] - 0.2);
            assert!(
                (radius_m - 0.01).abs() < 1e-12,
                "radius {radius_m} at step {step_idx}"
            );
        }
    }

    #[test]
    fn circle_starts_and_ends_at_rest() {
        let trajectory = paper_circle();
        let mut start = ReferenceSample::ZERO;
        let mut end = ReferenceSample::ZERO;
        trajectory.sample(0.0, &mut start);
        trajectory.sample(4.0, &mut end);
        for joint_idx in 0..2 {
            assert_eq!(start.qd_rad_s[joint_idx], 0.0);
            assert_eq!(start.qdd_rad_s2[joint_idx], 0.0);
            assert!((start.q_rad[joint_idx] - end.q_rad[joint_idx]).abs() < 1e-12);
        }
    }

    #[test]
    fn circle_derivatives_match_finite_differences() {
        let trajectory = paper_circle();
        let h_s = 1e-5;
        let (mut before, mut at, mut after) = (
            ReferenceSample::ZERO,
            ReferenceSample::ZERO,
            ReferenceSample::ZERO,
        );
        for t_s in [0.3, 1.1, 2.0, 2.9, 3.7] {
            trajectory.sample(t_s - h_s, &mut before);
            trajectory.sample(t_s, &mut at);
            trajectory.sample(t_s + h_s, &mut after);
            for joint_idx in 0..2 {
                let qd = (after.q_rad[joint_idx] - before.q_rad[joint_idx]) / (2.0 * h_s);
                let qdd = (after.qd_rad_s[joint_idx] - before.qd_rad_s[joint_idx]) / (2.0 * h_s);
                assert!((qd - at.qd_rad_s[joint_idx]).abs() < 1e-7, "qd at {t_s}");
                assert!(
                    (qdd - at.qdd_rad_s2[joint_idx]).abs() < 1e-6,
                    "qdd at {t_s}"
                );
            }
        }
    }

    #[test]
    fn p2p_is_rest_to_rest() {
        let spec = TrajectorySpec::P2p {
            from_rad: vec![0.0],
            to_rad: vec![1.0],
            duration_s: 2.0,
        };
        let trajectory = Trajectory::new(&spec, 1).expect("valid spec");
        let mut mid = ReferenceSample::ZERO;
        trajectory.sample(1.0, &mut mid);
        assert!((mid.q_rad[0] - 0.5).abs() < 1e-12);
        assert!(
            (mid.qd_rad_s[0] - 0.9375).abs() < 1e-12,
            "peak velocity 15/8 / T"
        );
        let mut end = ReferenceSample::ZERO;
        trajectory.sample(5.0, &mut end);
        assert_eq!((end.q_rad[0], end.qd_rad_s[0]), (1.0, 0.0));
    }

    #[test]
    fn wrong_lengths_and_bad_values_are_named() {
        let spec = TrajectorySpec::Hold { q_rad: vec![0.0] };
        let error = Trajectory::new(&spec, 2).expect_err("one value for two joints");
        assert_eq!(
            error.to_string(),
            "q_rad has 1 entries, expected 2 (one per joint)"
        );
        let spec = TrajectorySpec::P2p {
            from_rad: vec![0.0],
            to_rad: vec![1.0],
            duration_s: 0.0,
        };
        let error = Trajectory::new(&spec, 1).expect_err("zero duration");
        assert_eq!(error.to_string(), "duration_s = 0 is out of range");
    }

    #[test]
    fn unreachable_circle_is_refused() {
        let spec = TrajectorySpec::ScaraCircle {
            link1_m: 0.35,
            link2_m: 0.2,
            center_m: [0.55, 0.0],
            radius_m: 0.01,
            period_s: 4.0,
            start_angle_rad: 0.0,
            elbow: Elbow::Left,
        };
        assert!(matches!(
            Trajectory::new(&spec, 2),
            Err(TrajectoryError::Unreachable { .. })
        ));
    }
}
