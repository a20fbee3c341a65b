//! Rigid-body models of the simulated robots: the paper's 1-DOF arm and a horizontal 2-link
//! SCARA, giving the mass matrix `M(q)` and the bias torque `V(q, q') + G(q)` of
//! `M(q) q'' + V(q, q') + G(q) + F = tau`.

use serde::{Deserialize, Serialize};
use tdcim_control::stability::InertiaModel;
use tdcim_control::{JointArray, MAX_JOINTS};

use crate::plant::PlantError;

fn default_gravity_m_s2() -> f64 {
    9.81
}

/// The paper's 1-DOF arm (Fig. 6): a point mass on a massless link, rotating in a vertical
/// plane. `q = 0` is horizontal, so `M = m l^2 + J_r` and `G = m g l cos(q)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Arm1DofParams {
    /// Point mass at the link tip (kg), > 0.
    pub mass_kg: f64,
    /// Link length (m), > 0.
    pub length_m: f64,
    /// Gravity (m/s^2), >= 0; 0 turns gravity off. Default 9.81.
    #[serde(default = "default_gravity_m_s2")]
    pub gravity_m_s2: f64,
    /// Reflected rotor inertia `J_m N^2` added to `M` (kg m^2), >= 0. Default 0.
    #[serde(default)]
    pub rotor_inertia_kg_m2: f64,
}

/// A horizontal planar 2-link SCARA (no gravity): link 1 with its COM and inertia, a point
/// mass at the elbow (the elbow actuator), link 2 with its COM and inertia, a point payload at
/// the tip and the reflected rotor inertia of each joint on the diagonal of `M`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScaraParams {
    /// Length of link 1, shoulder to elbow (m), > 0.
    pub link1_m: f64,
    /// Length of link 2, elbow to tip (m), > 0.
    pub link2_m: f64,
    /// Mass of link 1 (kg), >= 0.
    pub link1_mass_kg: f64,
    /// Distance from the shoulder to the COM of link 1 (m), >= 0.
    pub link1_com_m: f64,
    /// Inertia of link 1 about its COM (kg m^2), >= 0.
    pub link1_inertia_kg_m2: f64,
    /// Point mass at the elbow, e.g. the elbow actuator (kg), >= 0.
    pub elbow_mass_kg: f64,
    /// Mass of link 2 (kg), >= 0.
    pub link2_mass_kg: f64,
    /// Distance from the elbow to the COM of link 2 (m), >= 0.
    pub link2_com_m: f64,
    /// Inertia of link 2 about its COM (kg m^2), >= 0.
    pub link2_inertia_kg_m2: f64,
    /// Point mass at the tip (kg), >= 0.
    pub payload_kg: f64,
    /// Reflected rotor inertia `J_m N^2` of joints 1 and 2 (kg m^2), >= 0, on the diagonal.
    pub rotor_inertia_kg_m2: [f64; 2],
}

/// Which rigid-body model to simulate, tagged by `model = "arm1dof" | "scara"`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "snake_case")]
pub enum RigidBodySpec {
    /// The paper's 1-DOF arm.
    Arm1dof(Arm1DofParams),
    /// A horizontal 2-link SCARA.
    Scara(ScaraParams),
}

/// Precomputed constants of a validated model.
#[derive(Clone, Debug, PartialEq)]
enum Model {
    /// `M = inertia`, `G = gravity_moment cos(q)`.
    Arm {
        inertia_kg_m2: f64,
        gravity_moment_nm: f64,
    },
    /// `M11 = a + 2 c cos q2`, `M12 = b + c cos q2`, `M22 = b + d`;
    /// Coriolis with `c sin q2`.
    Scara {
        /// Constant part of `M11` (rotor 1 included).
        a_kg_m2: f64,
        /// Constant part of `M12` (link 2 and payload about the elbow).
        b_kg_m2: f64,
        /// Coupling coefficient `l1 (m2 lc2 + mp l2)`.
        c_kg_m2: f64,
        /// Rotor inertia of joint 2 (only on `M22`).
        jr2_kg_m2: f64,
    },
}

/// A validated rigid-body model (built from a [`RigidBodySpec`] by [`RigidBody::new`]).
#[derive(Clone, Debug, PartialEq)]
pub struct RigidBody {
    model: Model,
}

fn check(field: &str, value: f64, positive: bool) -> Result<f64, PlantError> {
    if !value.is_finite() {
        return Err(PlantError::invalid(
            field,
            format!("must be finite, got {value}"),
        ));
    }
    if positive && value <= 0.0 {
        return Err(PlantError::invalid(
            field,
            format!("must be > 0, got {value}"),
        ));
    }
    if value < 0.0 {
        return Err(PlantError::invalid(
            field,
            format!("must be >= 0, got {value}"),
        ));
    }
    Ok(value)
}

impl RigidBody {
    /// Validates the parameters (all finite; masses, inertias and distances >= 0; lengths
    /// and the 1-DOF mass > 0; the SCARA inertia positive definite). The error names the field.
    pub fn new(spec: &RigidBodySpec) -> Result<RigidBody, PlantError> {
        let model = match spec {
            RigidBodySpec::Arm1dof(p) => {
                let m = check("mass_kg", p.mass_kg, true)?;
                let l = check("length_m", p.length_m, true)?;
                let g = check("gravity_m_s2", p.gravity_m_s2, false)?;
                let jr = check("rotor_inertia_kg_m2", p.rotor_inertia_kg_m2, false)?;
                Model::Arm {
                    inertia_kg_m2: m * l * l + jr,
                    gravity_moment_nm: m * g * l,
                }
            }
            RigidBodySpec::Scara(p) => {
                let l1 = check("link1_m", p.link1_m, true)?;
                let l2 = check("link2_m", p.link2_m, true)?;
                let m1 = check("link1_mass_kg", p.link1_mass_kg, false)?;
                let lc1 = check("link1_com_m", p.link1_com_m, false)?;
                let i1 = check("link1_inertia_kg_m2", p.link1_inertia_kg_m2, false)?;
                let me = check("elbow_mass_kg", p.elbow_mass_kg, false)?;
                let m2 = check("link2_mass_kg", p.link2_mass_kg, false)?;
                let lc2 = check("link2_com_m", p.link2_com_m, false)?;
                let i2 = check("link2_inertia_kg_m2", p.link2_inertia_kg_m2, false)?;
                let mp = check("payload_kg", p.payload_kg, false)?;
                let jr1 = check("rotor_inertia_kg_m2[0]", p.rotor_inertia_kg_m2[0], false)?;
                let jr2 = check("rotor_inertia_kg_m2[1]", p.rotor_inertia_kg_m2[1], false)?;
                // Link 2 + payload about the elbow.
                let b = i2 + m2 * lc2 * lc2 + mp * l2 * l2;
                // Everything about the shoulder with q2 = 90 deg.
                let a = i1 + m1 * lc1 * lc1 + (me + m2 + mp) * l1 * l1 + b + jr1;
                let c = l1 * (m2 * lc2 + mp * l2);
                let model = Model::Scara {
                    a_kg_m2: a,
                    b_kg_m2: b,
                    c_kg_m2: c,
                    jr2_kg_m2: jr2,
                };
                // Positive definiteness over all q2: worst case of det and of M11.
                let body = RigidBody { model };
                for cos_q2 in [-1.0, 0.0, 1.0] {
                    let q2 = f64::acos(cos_q2);
                    let mut q = [0.0; MAX_JOINTS];
                    q[1] = q2;
                    let mm = body.mass_matrix_2x2(&q);
                    let det = mm[0][0] * mm[1][1] - mm[0][1] * mm[1][0];
                    if mm[0][0] <= 0.0 || mm[1][1] <= 0.0 || det <= 1e-18 {
                        return Err(PlantError::invalid(
                            "scara",
                            format!(
                                "mass matrix is not positive definite at q2 = {q2} rad \
                                 (M11 {}, M22 {}, det {det}): give link 2 an inertia, a \
                                 payload or a rotor inertia",
                                mm[0][0], mm[1][1]
                            ),
                        ));
                    }
                }
                return Ok(body);
            }
        };
        Ok(RigidBody { model })
    }

    /// Number of joints: 1 (arm) or 2 (SCARA).
    pub fn n_joints(&self) -> usize {
        match self.model {
            Model::Arm { .. } => 1,
            Model::Scara { .. } => 2,
        }
    }

    /// `M(q)` (kg m^2) in a fixed 2x2; entries beyond `n_joints` are 0.
    pub fn mass_matrix_2x2(&self, q_rad: &JointArray) -> [[f64; 2]; 2] {
        match self.model {
            Model::Arm { inertia_kg_m2, .. } => [[inertia_kg_m2, 0.0], [0.0, 0.0]],
            Model::Scara {
                a_kg_m2,
                b_kg_m2,
                c_kg_m2,
                jr2_kg_m2,
            } => {
                let c2 = q_rad[1].cos();
                let m12 = b_kg_m2 + c_kg_m2 * c2;
                [
                    [a_kg_m2 + 2.0 * c_kg_m2 * c2, m12],
                    [m12, b_kg_m2 + jr2_kg_m2],
                ]
            }
        }
    }

    /// Bias torque `V(q, q') + G(q)` (Nm): Coriolis/centrifugal plus gravity. Entries beyond
    /// `n_joints` are 0.
    pub fn bias_torque(&self, q_rad: &JointArray, qd_rad_s: &JointArray) -> JointArray {
        let mut bias_nm = [0.0; MAX_JOINTS];
        match self.model {
            Model::Arm {
                gravity_moment_nm, ..
            } => {
                bias_nm[0] = gravity_moment_nm * q_rad[0].cos();
            }
            Model::Scara { c_kg_m2, .. } => {
                let h = c_kg_m2 * q_rad[1].sin();
                let (w1, w2) = (qd_rad_s[0], qd_rad_s[1]);
                bias_nm[0] = -h * (2.0 * w1 * w2 + w2 * w2);
                bias_nm[1] = h * w1 * w1;
            }
        }
        bias_nm
    }

    /// Kinetic energy `0.5 q'^T M(q) q'` (J).
    pub fn kinetic_energy_j(&self, q_rad: &JointArray, qd_rad_s: &JointArray) -> f64 {
        let m = self.mass_matrix_2x2(q_rad);
        let (w1, w2) = (qd_rad_s[0], qd_rad_s[1]);
        0.5 * (m[0][0] * w1 * w1 + 2.0 * m[0][1] * w1 * w2 + m[1][1] * w2 * w2)
    }

    /// Potential energy (J) relative to `q = 0` for the 1-DOF arm (`m g l sin q`); 0 for the
    /// horizontal SCARA.
    pub fn potential_energy_j(&self, q_rad: &JointArray) -> f64 {
        match self.model {
            Model::Arm {
                gravity_moment_nm, ..
            } => gravity_moment_nm * q_rad[0].sin(),
            Model::Scara { .. } => 0.0,
        }
    }
}

impl InertiaModel for RigidBody {
    fn n_joints(&self) -> usize {
        RigidBody::n_joints(self)
    }

    /// Writes `n x n` entries row-major; a short `q_rad` reads missing joints as 0 and a
    /// short `mass_out` receives only the entries that fit (no panic).
    fn mass_matrix(&self, q_rad: &[f64], mass_out: &mut [f64]) {
        let n = RigidBody::n_joints(self);
        let mut q = [0.0; MAX_JOINTS];
        for (dst, src) in q.iter_mut().zip(q_rad.iter()).take(n) {
            *dst = *src;
        }
        let m = self.mass_matrix_2x2(&q);
        for (k, out) in mass_out.iter_mut().take(n * n).enumerate() {
            *out = m[k / n][k % n];
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    /// The inertial set of the reference notes, section 2.1.
    pub(crate) fn reference_scara() -> ScaraParams {
        ScaraParams {
            link1_m: 0.35,
            link2_m: 0.2,
            link1_mass_kg: 1.5,
            link1_com_m: 0.175,
            link1_inertia_kg_m2: 0.0153,
            elbow_mass_kg: 1.0,
            link2_mass_kg: 0.6,
            link2_com_m: 0.10,
            link2_inertia_kg_m2: 0.0020,
            payload_kg: 0.2,
            rotor_inertia_kg_m2: [0.02, 0.015],
        }
    }

    fn q2(q2_rad: f64) -> JointArray {
        let mut q = [0.0; MAX_JOINTS];
        q[0] = 0.7;
        q[1] = q2_rad;
        q
    }

    #[test]
    fn scara_mass_matrix_matches_reference_notes() {
        let body = RigidBody::new(&RigidBodySpec::Scara(reference_scara())).unwrap();
        assert_eq!(body.n_joints(), 2);
        let stretched = body.mass_matrix_2x2(&q2(0.0));
        let folded = body.mass_matrix_2x2(&q2(std::f64::consts::PI));
        let tol = 0.002;
        assert!((stretched[0][0] - 0.388).abs() < tol, "{stretched:?}");
        assert!((folded[0][0] - 0.248).abs() < tol, "{folded:?}");
        assert!((stretched[1][1] - 0.031).abs() < tol);
        assert!((folded[1][1] - 0.031).abs() < tol);
        assert!((stretched[0][1] - 0.051).abs() < tol);
        assert!((folded[0][1] + 0.019).abs() < tol);
        assert_eq!(stretched[0][1], stretched[1][0]);
        // M11 is monotone in cos(q2) between the two extremes.
        let mid = body.mass_matrix_2x2(&q2(std::f64::consts::FRAC_PI_2));
        assert!(mid[0][0] > folded[0][0] && mid[0][0] < stretched[0][0]);
    }

    #[test]
    fn inertia_model_trait_writes_row_major() {
        let body = RigidBody::new(&RigidBodySpec::Scara(reference_scara())).unwrap();
        let mut out = [f64::NAN; 4];
        InertiaModel::mass_matrix(&body, &[0.3, 1.1], &mut out);
        let m = body.mass_matrix_2x2(&q2(1.1));
        assert_eq!(out, [m[0][0], m[0][1], m[1][0], m[1][1]]);
        // Short output: no panic, only what fits is written.
        let mut short = [f64::NAN; 3];
        InertiaModel::mass_matrix(&body, &[0.3, 1.1], &mut short);
        assert_eq!(short, [m[0][0], m[0][1], m[1][0]]);
    }

    #[test]
    fn arm_mass_and_gravity() {
        let spec = RigidBodySpec::Arm1dof(Arm1DofParams {
            mass_kg: 2.0,
            length_m: 0.5,
            gravity_m_s2: 9.81,
            rotor_inertia_kg_m2: 0.1,
        });
        let body = RigidBody::new(&spec).unwrap();
        assert_eq!(body.n_joints(), 1);
        let mut q = [0.0; MAX_JOINTS];
        let qd = [3.0; MAX_JOINTS];
        let m = body.mass_matrix_2x2(&q);
        assert!((m[0][0] - (2.0 * 0.25 + 0.1)).abs() < 1e-15);
        assert_eq!((m[0][1], m[1][0], m[1][1]), (0.0, 0.0, 0.0));
        // Horizontal: full moment m g l; velocity does not enter.
        assert!((body.bias_torque(&q, &qd)[0] - 2.0 * 9.81 * 0.5).abs() < 1e-12);
        q[0] = std::f64::consts::FRAC_PI_3;
        assert!((body.bias_torque(&q, &qd)[0] - 2.0 * 9.81 * 0.5 * 0.5).abs() < 1e-12);
        q[0] = std::f64::consts::FRAC_PI_2;
        assert!(body.bias_torque(&q, &qd)[0].abs() < 1e-12);
        assert!(body.bias_torque(&q, &qd)[1..].iter().all(|&b| b == 0.0));
    }

    #[test]
    fn scara_coriolis_is_consistent_with_mass_matrix_derivative() {
        // Property of Lagrangian dynamics: q'^T (dM/dt / 2 - C) q' = 0, i.e.
        // q'^T V = 0.5 q'^T (dM/dt) q'. Checks the sign and the factors of V.
        let body = RigidBody::new(&RigidBodySpec::Scara(reference_scara())).unwrap();
        let q = q2(0.9);
        let mut qd = [0.0; MAX_JOINTS];
        qd[0] = 1.3;
        qd[1] = -0.7;
        let v = body.bias_torque(&q, &qd);
        let power = qd[0] * v[0] + qd[1] * v[1];
        let h = 1e-6;
        let mut qp = q;
        qp[1] += h * qd[1];
        let mut qm = q;
        qm[1] -= h * qd[1];
        let dke = (body.kinetic_energy_j(&qp, &qd) - body.kinetic_energy_j(&qm, &qd)) / (2.0 * h);
        // dKE/dt at constant qd = 0.5 q'^T dM/dt q'.
        assert!((power - dke).abs() < 1e-8, "power {power}, dke {dke}");
    }

    #[test]
    fn validation_names_the_field() {
        let mut p = reference_scara();
        p.link2_com_m = f64::NAN;
        let err = RigidBody::new(&RigidBodySpec::Scara(p)).unwrap_err();
        assert!(err.to_string().starts_with("link2_com_m:"), "{err}");
        let mut p = reference_scara();
        p.rotor_inertia_kg_m2[1] = -1.0;
        let err = RigidBody::new(&RigidBodySpec::Scara(p)).unwrap_err();
        assert!(
            err.to_string().starts_with("rotor_inertia_kg_m2[1]:"),
            "{err}"
        );
        let err = RigidBody::new(&RigidBodySpec::Arm1dof(Arm1DofParams {
            mass_kg: 0.0,
            length_m: 1.0,
            gravity_m_s2: 9.81,
            rotor_inertia_kg_m2: 0.0,
        }))
        .unwrap_err();
        assert!(err.to_string().starts_with("mass_kg:"), "{err}");
    }

    #[test]
    fn spec_deserialises_from_toml_with_defaults() {
        let spec: RigidBodySpec =
            toml::from_str("model = \"arm1dof\"\nmass_kg = 1.0\nlength_m = 1.0\n").unwrap();
        assert_eq!(
            spec,
            RigidBodySpec::Arm1dof(Arm1DofParams {
                mass_kg: 1.0,
                length_m: 1.0,
                gravity_m_s2: 9.81,
                rotor_inertia_kg_m2: 0.0,
            })
        );
        let bad = toml::from_str::<RigidBodySpec>(
            "model = \"arm1dof\"\nmass_kg = 1.0\nlength_m = 1.0\nlenght = 2.0\n",
        );
        assert!(bad.is_err());
        let scara = RigidBodySpec::Scara(reference_scara());
        let text = toml::to_string(&scara).unwrap();
        assert_eq!(toml::from_str::<RigidBodySpec>(&text).unwrap(), scara);
    }
}
