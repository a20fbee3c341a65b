//! The simulated plant: a [`RigidBody`] with one [`Friction`] per joint, integrated under a
//! zero-order-hold torque in fixed sub-steps with Karnopp-style stick-slip for coupled joints.
//!
//! # Integration scheme
//!
//! [`Plant::advance`] splits `dt` into `ceil(dt / max_substep)` equal sub-steps of length `h`.
//! Each sub-step is semi-implicit (symplectic) Euler: with `M`, `V + G` evaluated at the
//! start of the sub-step, solve for `q''`, then `q' += h q''`, `q += h q'` (new velocity).
//! Semi-implicit Euler is first order like explicit Euler but does not pump energy into the
//! oscillatory modes (energy error stays bounded instead of growing), costs one dynamics
//! evaluation, and — unlike a multi-stage scheme — lets the stick / slip decision be made once
//! per sub-step on a consistent state. Sub-steps of 10–50 µs (as the reference notes advise
//! for a band of 1e-4–1e-3 rad/s) make its first-order error small.
//!
//! # Stick-slip
//!
//! A joint is a *candidate* for sticking when its model can hold it (Karnopp, Stribeck,
//! Coulomb; see [`Friction::holding_limit_nm`]) and its velocity is inside the band
//! (`|v| < alpha`, or exactly `v = 0` for Coulomb, which has no band). Every other joint slips
//! with `F = sliding_torque(v)`. Each candidate takes one of three modes: *stuck* (`q'' = 0`,
//! friction = whatever holds it, valid if `|F| <= T_static`), *breakaway +* (`F = +T_static`,
//! valid if `q'' > 0`) or *breakaway −* (`F = −T_static`, valid if `q'' < 0`). The free
//! joints' accelerations come from the constrained dynamics (the stuck joints' rows removed),
//! and the holding friction of a stuck joint is `tau − V − G − M_row q''` with the other joints'
//! accelerations. All `3^k` mode combinations (k <= 2 candidates) are tried, stuck first; the
//! consistent one is the unique solution of the (strictly convex, `M` positive definite)
//! maximum-dissipation problem, so exactly one exists up to rounding; on a rounding tie the
//! least-violating combination is taken. A stuck joint's velocity is set to exactly 0 and its
//! position is left bit-identical.
//!
//! # Zero crossing
//!
//! A slipping joint whose model can hold it and whose velocity changes sign within a sub-step
//! ends that sub-step at exactly `v = 0` with its position unchanged (the position error is
//! below `h |q'(start)| <= h^2 |q''|`, ~1e-9 rad at h = 10 µs and 10 rad/s^2).
//! The next sub-step sees it as a candidate: it sticks when the net torque is within the
//! holding level (`T_slip` for plain Coulomb, `T_max` for Karnopp) or breaks away in the
//! direction of the net torque. This keeps Coulomb friction from chattering around zero and
//! stops a Karnopp joint whose velocity would jump over a narrow band.

use tdcim_control::{JointArray, MAX_JOINTS, Nanos};

use crate::dynamics::{RigidBody, RigidBodySpec};
use crate::friction::{Friction, FrictionSpec};

/// Errors of building a plant, a friction model, a rigid body or a sensor (start-up only).
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum PlantError {
    /// A configuration value is out of range; `field` names it.
    #[error("{field}: {reason}")]
    Invalid {
        /// The offending field, e.g. `friction[1].static_nm`.
        field: String,
        /// Why it is rejected.
        reason: String,
    },
}

impl PlantError {
    /// Shorthand for [`PlantError::Invalid`].
    pub fn invalid(field: impl Into<String>, reason: impl Into<String>) -> PlantError {
        PlantError::Invalid {
            field: field.into(),
            reason: reason.into(),
        }
    }

    fn prefixed(self, prefix: &str) -> PlantError {
        match self {
            PlantError::Invalid { field, reason } => PlantError::Invalid {
                field: format!("{prefix}{field}"),
                reason,
            },
        }
    }
}

/// The plant's state after the last [`Plant::advance`] (or [`Plant::set_state`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlantState {
    /// Simulated time.
    pub t: Nanos,
    /// Joint positions (rad).
    pub q_rad: JointArray,
    /// Joint velocities (rad/s).
    pub qd_rad_s: JointArray,
    /// Joint accelerations averaged over the last advance, `(q'(end) − q'(start)) / dt`
    /// (rad/s^2).
    pub qdd_rad_s2: JointArray,
    /// Friction torque of the last sub-step (Nm), positive opposing positive motion
    /// (`M q'' + V + G + F = tau`).
    pub friction_nm: JointArray,
    /// Bit `i` set when joint `i` was stuck in the last sub-step (after `set_state`: inside
    /// its band and able to stick; the next advance decides).
    pub stuck_mask: u32,
}

/// Mode of one joint within a sub-step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Mode {
    /// Outside the band: `F = sliding_torque(v)`.
    Slip,
    /// Held: `q'' = 0`.
    Stuck,
    /// Breaking away positive: `F = +T_static`.
    BreakPos,
    /// Breaking away negative: `F = −T_static`.
    BreakNeg,
}

const CANDIDATE_MODES: [Mode; 3] = [Mode::Stuck, Mode::BreakPos, Mode::BreakNeg];

/// A rigid body with per-joint friction, integrated in fixed sub-steps.
#[derive(Clone, Debug)]
pub struct Plant {
    body: RigidBody,
    n: usize,
    friction: [Friction; 2],
    max_substep: Nanos,
    state: PlantState,
    saw_nonfinite: bool,
    last_substeps: u64,
}

impl Plant {
    /// Builds a plant: one [`FrictionSpec`] per joint (the count must match the body's joint
    /// count) and `max_substep > 0`. Errors name the field (`friction[i].<field>`).
    pub fn new(
        body: &RigidBodySpec,
        friction: &[FrictionSpec],
        max_substep: Nanos,
    ) -> Result<Plant, PlantError> {
        let body = RigidBody::new(body)?;
        let n = body.n_joints();
        if friction.len() != n {
            return Err(PlantError::invalid(
                "friction",
                format!(
                    "expected one friction spec per joint ({n}), got {}",
                    friction.len()
                ),
            ));
        }
        if max_substep.0 == 0 {
            return Err(PlantError::invalid("max_substep", "must be > 0 ns"));
        }
        let mut models = [Friction::new(&FrictionSpec::None)?; 2];
        for (i, spec) in friction.iter().enumerate() {
            models[i] = Friction::new(spec).map_err(|e| e.prefixed(&format!("friction[{i}].")))?;
        }
        let zero = [0.0; MAX_JOINTS];
        let mut plant = Plant {
            body,
            n,
            friction: models,
            max_substep,
            state: PlantState {
                t: Nanos(0),
                q_rad: zero,
                qd_rad_s: zero,
                qdd_rad_s2: zero,
                friction_nm: zero,
                stuck_mask: 0,
            },
            saw_nonfinite: false,
            last_substeps: 0,
        };
        plant.set_state(&zero, &zero);
        Ok(plant)
    }

    /// Number of joints (1 or 2).
    pub fn n_joints(&self) -> usize {
        self.n
    }

    /// The rigid-body model.
    pub fn body(&self) -> &RigidBody {
        &self.body
    }

    /// The friction model of joint `i` (`None` beyond `n_joints`).
    pub fn friction(&self, joint: usize) -> Option<&Friction> {
        self.friction.get(joint).filter(|_| joint < self.n)
    }

    /// The largest sub-step.
    pub fn max_substep(&self) -> Nanos {
        self.max_substep
    }

    /// Sets positions and velocities (entries beyond `n_joints` are stored as 0), clears
    /// acceleration and friction, and sets the stuck flags of the joints inside their band
    /// that can stick. Time is kept.
    pub fn set_state(&mut self, q_rad: &JointArray, qd_rad_s: &JointArray) {
        let mut q = [0.0; MAX_JOINTS];
        let mut qd = [0.0; MAX_JOINTS];
        q[..self.n].copy_from_slice(&q_rad[..self.n]);
        qd[..self.n].copy_from_slice(&qd_rad_s[..self.n]);
        self.state.q_rad = q;
        self.state.qd_rad_s = qd;
        self.state.qdd_rad_s2 = [0.0; MAX_JOINTS];
        self.state.friction_nm = [0.0; MAX_JOINTS];
        let mut mask = 0;
        for i in 0..self.n {
            if self.is_candidate(i, qd[i]) {
                mask |= 1 << i;
            }
        }
        self.state.stuck_mask = mask;
    }

    /// Sets the simulated time (e.g. to align with a scenario's start).
    pub fn set_time(&mut self, t: Nanos) {
        self.state.t = t;
    }

    /// The current state.
    pub fn state(&self) -> &PlantState {
        &self.state
    }

    /// Whether any torque passed to [`Plant::advance`] was non-finite (it was applied as 0).
    /// Sticky until [`Plant::clear_nonfinite_torque`].
    pub fn saw_nonfinite_torque(&self) -> bool {
        self.saw_nonfinite
    }

    /// Clears the flag of [`Plant::saw_nonfinite_torque`].
    pub fn clear_nonfinite_torque(&mut self) {
        self.saw_nonfinite = false;
    }

    /// Number of sub-steps the last [`Plant::advance`] took.
    pub fn last_substeps(&self) -> u64 {
        self.last_substeps
    }

    /// Advances by `dt` with `tau_nm` held constant (zero-order hold) in
    /// `ceil(dt / max_substep)` equal sub-steps; see the module docs for the scheme. Entries
    /// beyond `n_joints` are ignored; a non-finite entry is applied as 0 and sets
    /// [`Plant::saw_nonfinite_torque`]. `dt = 0` changes nothing. Does not allocate.
    pub fn advance(&mut self, tau_nm: &JointArray, dt: Nanos) {
        if dt.0 == 0 {
            self.last_substeps = 0;
            return;
        }
        let mut tau = [0.0; 2];
        for (i, t) in tau.iter_mut().enumerate().take(self.n) {
            if tau_nm[i].is_finite() {
                *t = tau_nm[i];
            } else {
                self.saw_nonfinite = true;
            }
        }
        let steps = dt.0.div_ceil(self.max_substep.0);
        let dt_s = dt.as_secs_f64();
        let h_s = dt_s / steps as f64;
        let v_start = self.state.qd_rad_s;
        for _ in 0..steps {
            self.substep(&tau, h_s);
        }
        for i in 0..self.n {
            self.state.qdd_rad_s2[i] = (self.state.qd_rad_s[i] - v_start[i]) / dt_s;
        }
        self.state.t = Nanos(self.state.t.0.saturating_add(dt.0));
        self.last_substeps = steps;
    }

    /// Whether joint `i` at velocity `v` may stick this sub-step.
    fn is_candidate(&self, i: usize, v_rad_s: f64) -> bool {
        let f = &self.friction[i];
        f.holding_limit_nm().is_some() && (v_rad_s == 0.0 || v_rad_s.abs() < f.zero_band_rad_s())
    }

    /// One semi-implicit Euler sub-step of length `h_s` with the stick-slip mode selection.
    fn substep(&mut self, tau: &[f64; 2], h_s: f64) {
        let n = self.n;
        let q = self.state.q_rad;
        let v = self.state.qd_rad_s;
        let m = self.body.mass_matrix_2x2(&q);
        let bias = self.body.bias_torque(&q, &v);
        // Net non-friction torque per joint.
        let mut rhs = [0.0; 2];
        let mut hold = [0.0; 2];
        let mut candidate = [false; 2];
        let mut slip_f = [0.0; 2];
        for i in 0..n {
            rhs[i] = tau[i] - bias[i];
            candidate[i] = self.is_candidate(i, v[i]);
            hold[i] = self.friction[i].holding_limit_nm().unwrap_or(0.0);
            slip_f[i] = self.friction[i].sliding_torque(v[i]);
        }

        // Enumerate modes: candidates take Stuck / BreakPos / BreakNeg, others Slip.
        let options = |i: usize| -> &'static [Mode] {
            if i < n && candidate[i] {
                &CANDIDATE_MODES
            } else {
                &[Mode::Slip]
            }
        };
        // Initial "best" is infinitely violating; the first combination always replaces it.
        let mut best = ModeSolution {
            modes: [Mode::Slip; 2],
            acc_rad_s2: [0.0; 2],
            friction_nm: [0.0; 2],
            violation_nm: f64::INFINITY,
        };
        'search: for &m0 in options(0) {
            for &m1 in options(1) {
                let trial = solve_modes(n, &m, &rhs, &hold, &slip_f, [m0, m1]);
                if trial.violation_nm < best.violation_nm || best.violation_nm.is_infinite() {
                    best = trial;
                }
                if best.violation_nm <= 0.0 {
                    break 'search;
                }
            }
        }
        let ModeSolution {
            modes,
            acc_rad_s2: acc,
            friction_nm: fric,
            ..
        } = best;

        let mut stuck_mask = 0u32;
        for i in 0..n {
            if modes[i] == Mode::Stuck {
                self.state.qd_rad_s[i] = 0.0;
                stuck_mask |= 1 << i;
            } else {
                let v_new = v[i] + h_s * acc[i];
                // Zero crossing of a slipping joint that can hold: stop at exactly 0.
                let crossed = modes[i] == Mode::Slip
                    && self.friction[i].holding_limit_nm().is_some()
                    && v[i] * v_new < 0.0;
                let v_new = if crossed { 0.0 } else { v_new };
                self.state.qd_rad_s[i] = v_new;
                self.state.q_rad[i] = q[i] + h_s * v_new;
            }
            self.state.friction_nm[i] = fric[i];
        }
        self.state.stuck_mask = stuck_mask;
    }
}

/// The solution of `M q'' + F = rhs` for one mode combination.
#[derive(Clone, Copy, Debug)]
struct ModeSolution {
    modes: [Mode; 2],
    acc_rad_s2: [f64; 2],
    friction_nm: [f64; 2],
    /// How far the combination is from consistent (Nm); <= 0 when consistent.
    violation_nm: f64,
}

/// Solves `M q'' + F = rhs` for one mode combination.
fn solve_modes(
    n: usize,
    m: &[[f64; 2]; 2],
    rhs: &[f64; 2],
    hold: &[f64; 2],
    slip_f: &[f64; 2],
    modes: [Mode; 2],
) -> ModeSolution {
    let mut fric = [0.0; 2];
    let mut free = [false; 2];
    for i in 0..n {
        match modes[i] {
            Mode::Slip => {
                fric[i] = slip_f[i];
                free[i] = true;
            }
            Mode::BreakPos => {
                fric[i] = hold[i];
                free[i] = true;
            }
            Mode::BreakNeg => {
                fric[i] = -hold[i];
                free[i] = true;
            }
            Mode::Stuck => {}
        }
    }
    let mut acc = [0.0; 2];
    let r = [rhs[0] - fric[0], rhs[1] - fric[1]];
    match (n, free[0], free[1]) {
        (2, true, true) => {
            let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
            acc[0] = (m[1][1] * r[0] - m[0][1] * r[1]) / det;
            acc[1] = (m[0][0] * r[1] - m[1][0] * r[0]) / det;
        }
        (_, true, false) => acc[0] = r[0] / m[0][0],
        (2, false, true) => acc[1] = r[1] / m[1][1],
        _ => {}
    }
    let mut violation: f64 = 0.0;
    for i in 0..n {
        match modes[i] {
            Mode::Stuck => {
                // Holding friction from the constrained dynamics (other joints' accelerations).
                let coupling = if n == 2 {
                    m[i][1 - i] * acc[1 - i]
                } else {
                    0.0
                };
                fric[i] = rhs[i] - coupling;
                violation = violation.max(fric[i].abs() - hold[i]);
            }
            Mode::BreakPos => violation = violation.max(-acc[i] * m[i][i]),
            Mode::BreakNeg => violation = violation.max(acc[i] * m[i][i]),
            Mode::Slip => {}
        }
    }
    // A breakaway with a = 0 exactly is the stuck solution: prefer stuck (tried first).
    for i in 0..n {
        if matches!(modes[i], Mode::BreakPos | Mode::BreakNeg) && acc[i] == 0.0 {
            violation = violation.max(f64::MIN_POSITIVE);
        }
    }
    ModeSolution {
        modes,
        acc_rad_s2: acc,
        friction_nm: fric,
        violation_nm: violation,
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::dynamics::{Arm1DofParams, ScaraParams};

    const MS: Nanos = Nanos(1_000_000);
    const SUB: Nanos = Nanos(10_000);

    fn arm(gravity_m_s2: f64) -> RigidBodySpec {
        RigidBodySpec::Arm1dof(Arm1DofParams {
            mass_kg: 1.0,
            length_m: 1.0,
            gravity_m_s2,
            rotor_inertia_kg_m2: 0.0,
        })
    }

    fn karnopp() -> FrictionSpec {
        FrictionSpec::Karnopp {
            static_nm: 10.0,
            slip_nm: 5.0,
            zero_band_rad_s: 1e-3,
            viscous_nm_s_rad: 0.0,
        }
    }

    fn scara() -> RigidBodySpec {
        RigidBodySpec::Scara(ScaraParams {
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
        })
    }

    fn joints(values: &[f64]) -> JointArray {
        let mut a = [0.0; MAX_JOINTS];
        a[..values.len()].copy_from_slice(values);
        a
    }

    fn run(plant: &mut Plant, tau: &JointArray, ms: usize) {
        for _ in 0..ms {
            plant.advance(tau, MS);
        }
    }

    #[test]
    fn karnopp_arm_holds_below_static_level_and_breaks_away_above() {
        let mgl = 9.81;
        for (extra, sign) in [(9.0, 1.0), (-9.0, -1.0)] {
            let mut plant = Plant::new(&arm(9.81), &[karnopp()], SUB).unwrap();
            assert_eq!(plant.state().stuck_mask, 1);
            run(&mut plant, &joints(&[mgl + extra]), 1000);
            let s = plant.state();
            assert_eq!(s.q_rad[0], 0.0, "sign {sign}");
            assert_eq!(s.qd_rad_s[0], 0.0);
            assert_eq!(s.qdd_rad_s2[0], 0.0);
            assert_eq!(s.stuck_mask, 1);
            // Holding friction equals the net torque.
            assert!((s.friction_nm[0] - extra).abs() < 1e-12);
            assert_eq!(s.t, Nanos(1_000_000_000));
        }
        for sign in [1.0, -1.0] {
            let mut plant = Plant::new(&arm(9.81), &[karnopp()], SUB).unwrap();
            let tau = joints(&[mgl + sign * 11.0]);
            plant.advance(&tau, MS);
            // Inside the band the friction stays at T_max, so a = 11 - 10 = 1 until
            // |v| reaches alpha = 1e-3 rad/s: that takes the whole first millisecond.
            let s = *plant.state();
            assert_eq!(s.stuck_mask, 0);
            assert!(s.qd_rad_s[0] * sign > 0.0);
            assert!(
                (s.qdd_rad_s2[0] * sign - 1.0).abs() < 0.06,
                "{}",
                s.qdd_rad_s2[0]
            );
            assert!(
                (s.friction_nm[0] - sign * 10.0).abs() < 1e-12
                    || (s.friction_nm[0] - sign * 5.0).abs() < 1e-12
            );
            run(&mut plant, &tau, 9);
            let s = *plant.state();
            // a = 6 while cos(q) ~ 1 (q < 1e-3 rad here): within 1 %.
            assert!(
                (s.qdd_rad_s2[0] - sign * 6.0).abs() < 0.06,
                "{}",
                s.qdd_rad_s2[0]
            );
            assert!((s.friction_nm[0] - sign * 5.0).abs() < 1e-12);
            assert!(s.q_rad[0] * sign > 0.0);
        }
    }

    #[test]
    fn karnopp_sliding_joint_decelerates_to_a_stop_and_sticks() {
        let mut plant = Plant::new(&arm(0.0), &[karnopp()], SUB).unwrap();
        plant.set_state(&joints(&[0.0]), &joints(&[0.1]));
        assert_eq!(plant.state().stuck_mask, 0);
        let tau = joints(&[4.9]);
        // Net deceleration (5 - 4.9) / 1 = 0.1 rad/s^2: stops after ~1 s at q = 0.05 rad.
        let mut stop_ms = None;
        for k in 1..=1500 {
            plant.advance(&tau, MS);
            if stop_ms.is_none() && plant.state().stuck_mask == 1 {
                stop_ms = Some(k);
            }
        }
        let stop_ms = stop_ms.expect("joint never stuck");
        // Enters the 1e-3 rad/s band 10 ms before v would reach 0 (t = 0.99 s).
        assert!((990..=992).contains(&stop_ms), "stopped at {stop_ms} ms");
        let s = *plant.state();
        assert_eq!(s.qd_rad_s[0], 0.0);
        // q = (v0^2 - alpha^2) / (2 a) = 0.049995 rad.
        assert!((s.q_rad[0] - 0.049995).abs() < 1e-5, "q {}", s.q_rad[0]);
        assert!((s.friction_nm[0] - 4.9).abs() < 1e-12);
        // Stays put.
        run(&mut plant, &tau, 1000);
        assert_eq!(plant.state().q_rad[0], s.q_rad[0]);
    }

    #[test]
    fn karnopp_joint_cannot_jump_over_a_narrow_band() {
        // Band 1e-6 rad/s, deceleration 5 rad/s^2: 5e-5 rad/s per 10 us sub-step, 50x the band.
        let narrow = FrictionSpec::Karnopp {
            static_nm: 10.0,
            slip_nm: 5.0,
            zero_band_rad_s: 1e-6,
            viscous_nm_s_rad: 0.0,
        };
        let mut plant = Plant::new(&arm(0.0), &[narrow], SUB).unwrap();
        // Not a whole number of velocity decrements, so no sub-step lands inside the band.
        let v0 = 0.1 + 1.7e-5;
        plant.set_state(&joints(&[0.0]), &joints(&[v0]));
        run(&mut plant, &joints(&[0.0]), 30);
        let s = *plant.state();
        assert_eq!(s.stuck_mask, 1);
        assert_eq!(s.qd_rad_s[0], 0.0);
        // q = v0^2 / (2 a) ~ 1e-3 rad, within one sub-step of travel.
        let q_stop = v0 * v0 / 10.0;
        assert!((s.q_rad[0] - q_stop).abs() < 1e-6, "q {}", s.q_rad[0]);
    }

    #[test]
    fn coulomb_stops_at_zero_crossing_and_breaks_away_in_the_torque_direction() {
        let coulomb = FrictionSpec::Coulomb {
            slip_nm: 5.0,
            viscous_nm_s_rad: 0.0,
        };
        let mut plant = Plant::new(&arm(0.0), std::slice::from_ref(&coulomb), SUB).unwrap();
        plant.set_state(&joints(&[0.0]), &joints(&[0.1]));
        run(&mut plant, &joints(&[4.9]), 1100);
        let s = *plant.state();
        assert_eq!(s.qd_rad_s[0], 0.0);
        assert_eq!(s.stuck_mask, 1);
        assert!((s.q_rad[0] - 0.05).abs() < 1e-4);
        run(&mut plant, &joints(&[4.9]), 100);
        assert_eq!(plant.state().q_rad[0], s.q_rad[0]);

        // Reversal: moving at -0.1 with +6 Nm: a = 11 until v = 0 (9.1 ms), then a = 1.
        let mut plant = Plant::new(&arm(0.0), &[coulomb], SUB).unwrap();
        plant.set_state(&joints(&[0.0]), &joints(&[-0.1]));
        run(&mut plant, &joints(&[6.0]), 100);
        let s = *plant.state();
        let expected = (0.1 - 0.1 / 11.0) * 1.0;
        assert!(
            (s.qd_rad_s[0] - expected).abs() < 1e-4,
            "v {}",
            s.qd_rad_s[0]
        );
        assert_eq!(s.stuck_mask, 0);
    }

    #[test]
    fn scara_joint2_stays_stuck_while_joint1_breaks_away_and_accelerates() {
        let f1 = FrictionSpec::Karnopp {
            static_nm: 0.2,
            slip_nm: 0.1,
            zero_band_rad_s: 1e-3,
            viscous_nm_s_rad: 0.0,
        };
        let f2 = FrictionSpec::Karnopp {
            static_nm: 0.1,
            slip_nm: 0.05,
            zero_band_rad_s: 1e-3,
            viscous_nm_s_rad: 0.0,
        };
        let mut plant = Plant::new(&scara(), &[f1.clone(), f2], SUB).unwrap();
        let q0 = joints(&[0.2, 0.5]);
        plant.set_state(&q0, &joints(&[0.0, 0.0]));
        let tau = joints(&[0.5, 0.0]);
        let m = plant.body().mass_matrix_2x2(&q0);
        let mut max_hold_nm: f64 = 0.0;
        for _ in 0..200 {
            plant.advance(&tau, MS);
            let s = plant.state();
            assert_eq!(s.q_rad[1], 0.5);
            assert_eq!(s.qd_rad_s[1], 0.0);
            assert_eq!(s.stuck_mask, 0b10);
            max_hold_nm = max_hold_nm.max(s.friction_nm[1].abs());
        }
        let s = *plant.state();
        // Constrained dynamics: joint 1 sees M11 only (locked elbow), a1 = (0.5 - 0.1) / M11,
        // ~25 % faster than the free 2-DOF response would give.
        let a1 = (0.5 - 0.1) / m[0][0];
        assert!(
            (s.qdd_rad_s2[0] - a1).abs() < 1e-9 * a1.abs().max(1.0),
            "{}",
            s.qdd_rad_s2[0]
        );
        // Holding friction of joint 2 = -M21 a1 - c sin(q2) v1^2, under its 0.1 Nm level.
        let bias = plant.body().bias_torque(&s.q_rad, &s.qd_rad_s);
        let expected_hold = -m[1][0] * a1 - bias[1];
        // Bias from the end-of-step velocity vs. the last sub-step's start: measured 7.5e-8 Nm.
        assert!(
            (s.friction_nm[1] - expected_hold).abs() < 1e-6,
            "{} vs {expected_hold}",
            s.friction_nm[1]
        );
        assert!(max_hold_nm > 0.04 && max_hold_nm <= 0.1, "{max_hold_nm}");

        // Same push with a weaker elbow (static 0.03 Nm < coupling ~0.04 Nm): it breaks away.
        let weak = FrictionSpec::Karnopp {
            static_nm: 0.03,
            slip_nm: 0.02,
            zero_band_rad_s: 1e-3,
            viscous_nm_s_rad: 0.0,
        };
        let mut plant = Plant::new(&scara(), &[f1, weak], SUB).unwrap();
        plant.set_state(&q0, &joints(&[0.0, 0.0]));
        run(&mut plant, &tau, 50);
        let s = plant.state();
        assert_eq!(s.stuck_mask, 0);
        assert!(
            s.qd_rad_s[1] < -1e-3,
            "elbow should swing back, v2 {}",
            s.qd_rad_s[1]
        );
    }

    #[test]
    fn scara_both_joints_stuck_under_small_torque() {
        let f = FrictionSpec::Stribeck {
            static_nm: 0.5,
            coulomb_nm: 0.3,
            stribeck_velocity_rad_s: 0.01,
            exponent: 2.0,
            zero_band_rad_s: 1e-4,
            viscous_nm_s_rad: 0.1,
        };
        let mut plant = Plant::new(&scara(), &[f.clone(), f], SUB).unwrap();
        let q0 = joints(&[0.1, -0.4]);
        plant.set_state(&q0, &joints(&[0.0, 0.0]));
        run(&mut plant, &joints(&[0.45, -0.45]), 100);
        let s = plant.state();
        assert_eq!(s.stuck_mask, 0b11);
        assert_eq!(&s.q_rad[..2], &q0[..2]);
        assert!((s.friction_nm[0] - 0.45).abs() < 1e-12);
        assert!((s.friction_nm[1] + 0.45).abs() < 1e-12);
    }

    #[test]
    fn frictionless_scara_conserves_kinetic_energy() {
        let mut plant =
            Plant::new(&scara(), &[FrictionSpec::None, FrictionSpec::None], SUB).unwrap();
        let q0 = joints(&[0.0, 0.3]);
        let qd0 = joints(&[1.0, -2.0]);
        plant.set_state(&q0, &qd0);
        let e0 = plant.body().kinetic_energy_j(&q0, &qd0);
        let mut worst: f64 = 0.0;
        for _ in 0..2000 {
            plant.advance(&[0.0; MAX_JOINTS], MS);
            let s = plant.state();
            let e = plant.body().kinetic_energy_j(&s.q_rad, &s.qd_rad_s);
            worst = worst.max((e - e0).abs() / e0);
        }
        // 2 s, 10 us sub-steps, the elbow turning by ~4 rad: measured 1.7e-6, bound 1e-5.
        assert!(worst < 1e-5, "relative energy error {worst}");
        assert!(plant.state().q_rad[1] != 0.3);
    }

    #[test]
    fn frictionless_pendulum_conserves_energy() {
        let mut plant = Plant::new(&arm(9.81), &[FrictionSpec::None], SUB).unwrap();
        plant.set_state(&joints(&[0.5]), &joints(&[0.0]));
        let body = plant.body().clone();
        let energy = |s: &PlantState| {
            body.kinetic_energy_j(&s.q_rad, &s.qd_rad_s) + body.potential_energy_j(&s.q_rad)
        };
        let e0 = energy(plant.state());
        let mut worst: f64 = 0.0;
        for _ in 0..3000 {
            plant.advance(&[0.0; MAX_JOINTS], MS);
            worst = worst.max((energy(plant.state()) - e0).abs());
        }
        // Swing amplitude ~2 rad, energy scale m g l = 9.81 J: measured 1.9e-4 J, bound 5e-4 J.
        assert!(worst < 5e-4, "energy error {worst} J");
    }

    fn trajectory_bits(plant: &mut Plant) -> Vec<u64> {
        let mut bits = Vec::new();
        for k in 0..500 {
            let t = k as f64 * 1e-3;
            let tau = joints(&[0.6 * (7.0 * t).sin(), 0.5 * (11.0 * t).cos()]);
            plant.advance(&tau, Nanos(1_000_000 + (k % 7) as u64 * 1000));
            let s = plant.state();
            for i in 0..2 {
                bits.extend(
                    [s.q_rad[i], s.qd_rad_s[i], s.qdd_rad_s2[i], s.friction_nm[i]]
                        .map(f64::to_bits),
                );
            }
            bits.push(u64::from(s.stuck_mask));
        }
        bits
    }

    #[test]
    fn identical_runs_are_bit_identical() {
        let make = || {
            let f = FrictionSpec::Karnopp {
                static_nm: 0.3,
                slip_nm: 0.2,
                zero_band_rad_s: 1e-3,
                viscous_nm_s_rad: 0.05,
            };
            Plant::new(&scara(), &[f.clone(), f], Nanos(25_000)).unwrap()
        };
        let a = trajectory_bits(&mut make());
        let b = trajectory_bits(&mut make());
        assert_eq!(a, b);
        // The run exercises sticking and slipping of each joint: masks 0, 1 and 2 occur.
        let mut seen = [false; 4];
        for c in a.chunks(9) {
            seen[(c[8] & 3) as usize] = true;
        }
        assert!(seen[0] && seen[1] && seen[2], "stuck masks seen {seen:?}");
    }

    #[test]
    fn substeps_and_time() {
        let mut plant = Plant::new(&arm(0.0), &[FrictionSpec::None], Nanos(30_000)).unwrap();
        plant.advance(&[1.0; MAX_JOINTS], MS);
        assert_eq!(plant.last_substeps(), 34);
        plant.advance(&[1.0; MAX_JOINTS], Nanos(60_000));
        assert_eq!(plant.last_substeps(), 2);
        assert_eq!(plant.state().t, Nanos(1_060_000));
        // Constant torque 1 Nm on 1 kg m^2: v = t, averaged qdd = 1.
        assert!((plant.state().qd_rad_s[0] - 1.06e-3).abs() < 1e-15);
        assert!((plant.state().qdd_rad_s2[0] - 1.0).abs() < 1e-9);
        plant.advance(&[1.0; MAX_JOINTS], Nanos(0));
        assert_eq!(plant.state().t, Nanos(1_060_000));
    }

    #[test]
    fn nonfinite_torque_is_applied_as_zero_and_flagged() {
        let mut plant = Plant::new(&arm(0.0), &[FrictionSpec::None], SUB).unwrap();
        let mut tau = [0.0; MAX_JOINTS];
        tau[5] = f64::NAN; // beyond n_joints: ignored
        plant.advance(&tau, MS);
        assert!(!plant.saw_nonfinite_torque());
        tau[0] = f64::INFINITY;
        plant.advance(&tau, MS);
        assert!(plant.saw_nonfinite_torque());
        assert_eq!(plant.state().qd_rad_s[0], 0.0);
        assert!(plant.state().q_rad.iter().all(|q| q.is_finite()));
        plant.clear_nonfinite_torque();
        assert!(!plant.saw_nonfinite_torque());
    }

    #[test]
    fn construction_errors_name_the_field() {
        let err = Plant::new(&arm(9.81), &[], SUB).unwrap_err();
        assert!(err.to_string().starts_with("friction:"), "{err}");
        let err = Plant::new(&arm(9.81), &[FrictionSpec::None], Nanos(0)).unwrap_err();
        assert!(err.to_string().starts_with("max_substep:"), "{err}");
        let bad = FrictionSpec::Karnopp {
            static_nm: 1.0,
            slip_nm: 2.0,
            zero_band_rad_s: 1e-3,
            viscous_nm_s_rad: 0.0,
        };
        let err = Plant::new(&scara(), &[FrictionSpec::None, bad], SUB).unwrap_err();
        assert!(
            err.to_string().starts_with("friction[1].static_nm:"),
            "{err}"
        );
    }
}
