//! The per-cycle controller: TDC, TDCIM (direct and internal-model forms) and a PD baseline,
//! with the acceleration estimate, the low-pass on the delay estimate, torque saturation and
//! anti-windup. `step()` touches only fixed arrays owned by the [`Controller`].
//!
//! Notation (see `docs/paper-tdcim.md`): `u_tdc = qdd_des + KD e' + KP e`,
//! `Hhat = tau(t-L) - Mbar q''(t-L)`, TDC `tau = Hhat + Mbar u_tdc`, TDCIM
//! `tau = Hhat + Mbar (u_tdc + eps(t-L))` with `eps(t-L) = u(t-L) - q''(t-L)`.
//!
//! Anti-windup: `tau(t-L)` is always the torque actually applied (after the limit, or what the
//! caller reports through [`Controller::set_applied_torque`]), and the `u(t-L)` that TDCIM feeds
//! back is the one that torque realised, `u_eff(t-L) = (tau_applied(t-L) - Hhat(t-L)) / Mbar`.
//! Without saturation `u_eff` equals the commanded `u`; with it, neither integrator (the
//! torque accumulation of TDC, the `eps` accumulation of TDCIM) runs away.
//!
//! Actuation delay: with `actuation_delay_cycles = d` the torque computed at step `k` reaches
//! the plant `d` periods later than a zero-order hold would (synchronous RPDOs: d = 1), so the
//! acceleration measured at step `k` was produced by the torque of step `k - 1 - d`. `Hhat` and
//! TDCIM's `u_eff` are then taken from that step (a fixed history of
//! [`MAX_ACTUATION_DELAY_CYCLES`] + 1 entries per joint); with `d = 0` this is the paper's law.

use crate::config::{
    AccelSource, ConfigError, ControllerConfig, ControllerKind, MAX_ACTUATION_DELAY_CYCLES,
    TdcimForm,
};
use crate::filter::LowPass;
use crate::{JointArray, MAX_JOINTS, Nanos};

/// One cycle's measurement and reference, all per joint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepInput {
    /// Time of the measurement (monotonic, caller's clock). Carried into the diagnostics.
    pub now: Nanos,
    /// Measured time since the previous measurement; this, not the nominal period, is used.
    pub dt: Nanos,
    /// Measured joint positions (rad).
    pub q_rad: JointArray,
    /// Measured joint velocities (rad/s).
    pub qd_rad_s: JointArray,
    /// Desired positions (rad).
    pub q_des_rad: JointArray,
    /// Desired velocities (rad/s).
    pub qd_des_rad_s: JointArray,
    /// Desired accelerations (rad/s^2).
    pub qdd_des_rad_s2: JointArray,
}

impl StepInput {
    /// An input with every value zero.
    pub const ZERO: StepInput = StepInput {
        now: Nanos(0),
        dt: Nanos(0),
        q_rad: [0.0; MAX_JOINTS],
        qd_rad_s: [0.0; MAX_JOINTS],
        q_des_rad: [0.0; MAX_JOINTS],
        qd_des_rad_s: [0.0; MAX_JOINTS],
        qdd_des_rad_s2: [0.0; MAX_JOINTS],
    };
}

/// Per-step quantities worth watching; written in place, never allocated.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Diagnostics {
    /// Time of the step's measurement.
    pub now: Nanos,
    /// Tracking error `q_des - q` (rad).
    pub e_rad: JointArray,
    /// The estimate of `H`, `tau(t-L) - Mbar q''(t-L)` after the low-pass (Nm).
    pub hhat_nm: JointArray,
    /// TDCIM's correction `eps(t-L)` (rad/s^2); 0 for TDC and PD.
    pub eps_rad_s2: JointArray,
    /// The acceleration estimate `q''(t-L)` after the optional acceleration low-pass (rad/s^2).
    pub qdd_est_rad_s2: JointArray,
    /// The torque before the limit (Nm).
    pub tau_unsat_nm: JointArray,
    /// Bit `j` set when joint `j`'s torque hit its limit this step.
    pub saturated_mask: u32,
}

impl Diagnostics {
    const ZERO: Diagnostics = Diagnostics {
        now: Nanos(0),
        e_rad: [0.0; MAX_JOINTS],
        hhat_nm: [0.0; MAX_JOINTS],
        eps_rad_s2: [0.0; MAX_JOINTS],
        qdd_est_rad_s2: [0.0; MAX_JOINTS],
        tau_unsat_nm: [0.0; MAX_JOINTS],
        saturated_mask: 0,
    };
}

/// What one step produced.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepOutput {
    /// Torque to apply (Nm): always finite and within the limits.
    pub tau_nm: JointArray,
    /// The step's diagnostics.
    pub diag: Diagnostics,
}

impl StepOutput {
    /// An output with every value zero.
    pub const ZERO: StepOutput = StepOutput {
        tau_nm: [0.0; MAX_JOINTS],
        diag: Diagnostics::ZERO,
    };
}

/// How a step went. Anything but `Ok` and `Warmup` is for the safety supervisor to judge.
#[must_use = "a step that did not run the law (warm-up, gap, non-finite input) says so here"]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StepStatus {
    /// The control law ran.
    Ok,
    /// First sample after [`Controller::reset`] or construction: history seeded, torque held.
    Warmup,
    /// The measured period exceeded `max_dt`: the delay estimate was held for this cycle.
    GapHeld,
    /// The measured period was 0: nothing changed, the previous torque is repeated.
    ZeroDt,
    /// A measurement or reference was NaN or infinite: nothing changed, previous torque repeated.
    NonFiniteInput,
    /// The law produced a non-finite torque: state kept, previous torque repeated.
    NonFiniteTorque,
}

/// Entries of the per-joint torque history: the delayed step and every step after it.
const TORQUE_HISTORY: usize = MAX_ACTUATION_DELAY_CYCLES as usize + 1;

/// Per-joint memory of the controller.
#[derive(Clone, Copy, Debug)]
struct JointMemory {
    q_prev_rad: f64,
    q_prev2_rad: f64,
    qd_prev_rad_s: f64,
    dt_prev_s: f64,
    /// Past samples held (0, 1 or 2).
    n_history: u8,
    /// Applied torque of the previous steps, newest first (`[0]` is the last step's).
    tau_applied_hist_nm: [f64; TORQUE_HISTORY],
    /// `Hhat` of the previous steps, newest first, paired with `tau_applied_hist_nm`.
    hhat_hist_nm: [f64; TORQUE_HISTORY],
    eps_prev_rad_s2: f64,
    hhat_filter: LowPass,
    eps_filter: LowPass,
    accel_filter: LowPass,
    q_model_rad: f64,
    qd_model_rad_s: f64,
}

impl JointMemory {
    fn new(config: &ControllerConfig) -> JointMemory {
        JointMemory {
            q_prev_rad: 0.0,
            q_prev2_rad: 0.0,
            qd_prev_rad_s: 0.0,
            dt_prev_s: 0.0,
            n_history: 0,
            tau_applied_hist_nm: [0.0; TORQUE_HISTORY],
            hhat_hist_nm: [0.0; TORQUE_HISTORY],
            eps_prev_rad_s2: 0.0,
            hhat_filter: LowPass::new(config.tde_cutoff_hz),
            eps_filter: LowPass::new(config.tde_cutoff_hz),
            accel_filter: LowPass::new(config.accel_cutoff_hz),
            q_model_rad: 0.0,
            qd_model_rad_s: 0.0,
        }
    }

    /// The torque applied in the last step.
    fn tau_applied_prev_nm(&self) -> f64 {
        self.tau_applied_hist_nm[0]
    }

    /// The applied torque and `Hhat` of the step whose torque produced the acceleration
    /// measured now (`delay` periods before the last one).
    fn delayed(&self, delay: u8) -> (f64, f64) {
        let idx = usize::from(delay).min(TORQUE_HISTORY - 1);
        (self.tau_applied_hist_nm[idx], self.hhat_hist_nm[idx])
    }

    /// TDCIM's `u` that the delayed step's applied torque realised (anti-windup).
    fn u_eff_delayed(&self, delay: u8, mbar: f64) -> f64 {
        let (tau_nm, hhat_nm) = self.delayed(delay);
        (tau_nm - hhat_nm) / mbar
    }

    /// Seeds the history from one measured sample with `tau_nm` applied (bumpless start).
    fn seed(&mut self, q_rad: f64, qd_rad_s: f64, tau_nm: f64) {
        self.q_prev_rad = q_rad;
        self.q_prev2_rad = q_rad;
        self.qd_prev_rad_s = qd_rad_s;
        self.dt_prev_s = 0.0;
        self.n_history = 1;
        self.tau_applied_hist_nm = [tau_nm; TORQUE_HISTORY];
        self.hhat_hist_nm = [tau_nm; TORQUE_HISTORY];
        self.eps_prev_rad_s2 = 0.0;
        self.hhat_filter.reset(tau_nm);
        self.eps_filter.reset(0.0);
        self.accel_filter.reset(0.0);
        self.q_model_rad = q_rad;
        self.qd_model_rad_s = qd_rad_s;
    }
}

/// A TDC / TDCIM / PD controller for up to [`MAX_JOINTS`] joints.
#[derive(Clone, Debug)]
pub struct Controller {
    config: ControllerConfig,
    joints: [JointMemory; MAX_JOINTS],
}

impl Controller {
    /// Builds a controller; fails if the configuration is invalid.
    pub fn new(config: ControllerConfig) -> Result<Controller, ConfigError> {
        config.validate()?;
        Ok(Controller {
            config,
            joints: [JointMemory::new(&config); MAX_JOINTS],
        })
    }

    /// The configuration in force.
    pub fn config(&self) -> &ControllerConfig {
        &self.config
    }

    /// Forgets the history; the next step seeds it from its measurement and repeats
    /// `tau_applied_nm` (the torque the joints carry now), so nothing jumps.
    pub fn reset(&mut self, tau_applied_nm: &JointArray) {
        for (memory, tau_nm) in self.joints.iter_mut().zip(tau_applied_nm) {
            *memory = JointMemory::new(&self.config);
            memory.tau_applied_hist_nm[0] = *tau_nm;
        }
    }

    /// Seeds the history from a measured state with `tau_applied_nm` applied: the next step
    /// already runs the law, with its delayed terms taken from this sample.
    pub fn reset_from_measurement(
        &mut self,
        q_rad: &JointArray,
        qd_rad_s: &JointArray,
        tau_applied_nm: &JointArray,
    ) {
        for joint_idx in 0..MAX_JOINTS {
            let memory = &mut self.joints[joint_idx];
            *memory = JointMemory::new(&self.config);
            memory.seed(
                q_rad[joint_idx],
                qd_rad_s[joint_idx],
                tau_applied_nm[joint_idx],
            );
        }
    }

    /// Changes gains, kind or form while running, keeping the applied torque and the delay
    /// estimate, so the switch is bumpless. The joint count must not change.
    pub fn reconfigure(&mut self, config: ControllerConfig) -> Result<(), ConfigError> {
        config.validate()?;
        if config.n_joints != self.config.n_joints {
            return Err(ConfigError::JointCount {
                n_joints: config.n_joints,
            });
        }
        let cutoff_changed = config.tde_cutoff_hz != self.config.tde_cutoff_hz;
        let accel_cutoff_changed = config.accel_cutoff_hz != self.config.accel_cutoff_hz;
        let switched_to_tdcim =
            config.kind == ControllerKind::Tdcim && self.config.kind != ControllerKind::Tdcim;
        for memory in &mut self.joints {
            if cutoff_changed {
                let (hhat_nm, eps_rad_s2) = (memory.hhat_filter.value(), memory.eps_filter.value());
                memory.hhat_filter = LowPass::new(config.tde_cutoff_hz);
                memory.hhat_filter.reset(hhat_nm);
                memory.eps_filter = LowPass::new(config.tde_cutoff_hz);
                memory.eps_filter.reset(eps_rad_s2);
            }
            if accel_cutoff_changed {
                let qdd_rad_s2 = memory.accel_filter.value();
                memory.accel_filter = LowPass::new(config.accel_cutoff_hz);
                memory.accel_filter.reset(qdd_rad_s2);
            }
            if switched_to_tdcim {
                // The model starts where the joint is; the direct form needs nothing more.
                memory.q_model_rad = memory.q_prev_rad;
                memory.qd_model_rad_s = memory.qd_prev_rad_s;
            }
        }
        self.config = config;
        Ok(())
    }

    /// Reports the torque really applied last step when it differs from what `step()` returned
    /// (a safety ramp, a drive limit): the delay estimate then uses the true input.
    pub fn set_applied_torque(&mut self, tau_applied_nm: &JointArray) {
        for (memory, tau_nm) in self.joints[..self.config.n_joints]
            .iter_mut()
            .zip(tau_applied_nm)
        {
            if tau_nm.is_finite() {
                memory.tau_applied_hist_nm[0] = *tau_nm;
            }
        }
    }

    /// The torque applied in the last step (or given at reset).
    pub fn applied_torque(&self) -> JointArray {
        let mut tau_nm = [0.0; MAX_JOINTS];
        for (slot, memory) in tau_nm.iter_mut().zip(&self.joints[..self.config.n_joints]) {
            *slot = memory.tau_applied_prev_nm();
        }
        tau_nm
    }

    /// Runs one cycle. Never allocates, never panics on any input.
    pub fn step(&mut self, input: &StepInput, out: &mut StepOutput) -> StepStatus {
        let n_joints = self.config.n_joints;
        out.diag.now = input.now;
        out.diag.saturated_mask = 0;
        if !inputs_finite(input, n_joints) {
            self.repeat_previous(out);
            return StepStatus::NonFiniteInput;
        }
        if self.joints[..n_joints]
            .iter()
            .any(|memory| memory.n_history == 0)
        {
            for joint_idx in 0..n_joints {
                let memory = &mut self.joints[joint_idx];
                let tau_nm = memory.tau_applied_prev_nm();
                memory.seed(input.q_rad[joint_idx], input.qd_rad_s[joint_idx], tau_nm);
                out.diag.e_rad[joint_idx] = input.q_des_rad[joint_idx] - input.q_rad[joint_idx];
            }
            self.repeat_previous(out);
            return StepStatus::Warmup;
        }
        if input.dt.0 == 0 {
            self.repeat_previous(out);
            return StepStatus::ZeroDt;
        }
        let gap = input.dt > self.config.max_dt;
        let dt_s = input.dt.as_secs_f64();
        let delay = self.config.actuation_delay_cycles;

        // Compute into the output first; commit the memory only when every torque is finite.
        for joint_idx in 0..n_joints {
            let gains = &self.config.joints[joint_idx];
            let memory = &self.joints[joint_idx];
            let q_rad = input.q_rad[joint_idx];
            let qd_rad_s = input.qd_rad_s[joint_idx];
            let e_rad = input.q_des_rad[joint_idx] - q_rad;
            let ed_rad_s = input.qd_des_rad_s[joint_idx] - qd_rad_s;
            let u_tdc = input.qdd_des_rad_s2[joint_idx] + gains.kd * ed_rad_s + gains.kp * e_rad;

            let qdd_raw = match self.config.accel_source {
                AccelSource::Position if memory.n_history >= 2 && memory.dt_prev_s > 0.0 => {
                    let v_now = (q_rad - memory.q_prev_rad) / dt_s;
                    let v_before = (memory.q_prev_rad - memory.q_prev2_rad) / memory.dt_prev_s;
                    2.0 * (v_now - v_before) / (dt_s + memory.dt_prev_s)
                }
                _ => (qd_rad_s - memory.qd_prev_rad_s) / dt_s,
            };
            let qdd_est = if gap {
                qdd_raw
            } else {
                let mut accel_filter = memory.accel_filter;
                accel_filter.apply(qdd_raw, dt_s)
            };

            let (hhat_nm, eps_rad_s2) = match self.config.kind {
                ControllerKind::Pd => (0.0, 0.0),
                ControllerKind::Tdc | ControllerKind::Tdcim => {
                    let mut hhat_filter = memory.hhat_filter;
                    let hhat_nm = if gap {
                        memory.hhat_hist_nm[0]
                    } else {
                        let (tau_delayed_nm, _) = memory.delayed(delay);
                        hhat_filter.apply(tau_delayed_nm - gains.mbar * qdd_est, dt_s)
                    };
                    let eps_rad_s2 = if self.config.kind == ControllerKind::Tdc {
                        0.0
                    } else if gap {
                        memory.eps_prev_rad_s2
                    } else {
                        let mut eps_filter = memory.eps_filter;
                        eps_filter.apply(self.eps_raw(joint_idx, qdd_est), dt_s)
                    };
                    (hhat_nm, eps_rad_s2)
                }
            };
            let tau_unsat_nm = hhat_nm + gains.mbar * (u_tdc + eps_rad_s2);
            let limit_nm = gains.torque_limit_nm;
            let tau_nm = tau_unsat_nm.clamp(-limit_nm, limit_nm);
            if tau_nm != tau_unsat_nm {
                out.diag.saturated_mask |= 1 << joint_idx;
            }
            out.tau_nm[joint_idx] = tau_nm;
            out.diag.e_rad[joint_idx] = e_rad;
            out.diag.hhat_nm[joint_idx] = hhat_nm;
            out.diag.eps_rad_s2[joint_idx] = eps_rad_s2;
            out.diag.qdd_est_rad_s2[joint_idx] = qdd_est;
            out.diag.tau_unsat_nm[joint_idx] = tau_unsat_nm;
        }
        if !out.tau_nm[..n_joints]
            .iter()
            .all(|tau_nm| tau_nm.is_finite())
        {
            self.repeat_previous(out);
            return StepStatus::NonFiniteTorque;
        }

        for joint_idx in 0..n_joints {
            self.commit(joint_idx, input, out, dt_s, gap);
        }
        if gap {
            StepStatus::GapHeld
        } else {
            StepStatus::Ok
        }
    }

    /// TDCIM's unfiltered correction for one joint, in the configured form.
    fn eps_raw(&self, joint_idx: usize, qdd_est: f64) -> f64 {
        let gains = &self.config.joints[joint_idx];
        let memory = &self.joints[joint_idx];
        // The u that the applied torque realised in the cycle that produced the measured
        // acceleration (anti-windup and actuation delay, see module docs).
        let u_eff_prev = memory.u_eff_delayed(self.config.actuation_delay_cycles, gains.mbar);
        match self.config.tdcim_form {
            TdcimForm::Direct => u_eff_prev - qdd_est,
            TdcimForm::InternalModel => {
                // The model is driven by the same total input as the plant saw, w = u_eff +
                // KD q' + KP q (eq. 13-15); its output compared through Q(s) gives eps.
                let qdd_model = model_acceleration(gains, memory, u_eff_prev);
                let model_minus_plant = gains.kd * (memory.qd_model_rad_s - memory.qd_prev_rad_s)
                    + gains.kp * (memory.q_model_rad - memory.q_prev_rad);
                (qdd_model - qdd_est) + model_minus_plant
            }
        }
    }

    /// Stores this step's results as next step's delayed terms.
    fn commit(
        &mut self,
        joint_idx: usize,
        input: &StepInput,
        out: &StepOutput,
        dt_s: f64,
        gap: bool,
    ) {
        let gains = self.config.joints[joint_idx];
        let tdcim_form = self.config.tdcim_form;
        let kind = self.config.kind;
        let delay = self.config.actuation_delay_cycles;
        let memory = &mut self.joints[joint_idx];
        if !gap {
            memory
                .accel_filter
                .reset(out.diag.qdd_est_rad_s2[joint_idx]);
        }
        if kind != ControllerKind::Pd && !gap {
            // Advance the filters exactly as step() did on its copies.
            memory.hhat_filter.reset(out.diag.hhat_nm[joint_idx]);
            if kind == ControllerKind::Tdcim {
                memory.eps_filter.reset(out.diag.eps_rad_s2[joint_idx]);
            }
        }
        if kind == ControllerKind::Tdcim && tdcim_form == TdcimForm::InternalModel {
            let u_eff_prev = memory.u_eff_delayed(delay, gains.mbar);
            let qdd_model = model_acceleration(&gains, memory, u_eff_prev);
            // Semi-implicit Euler over the measured period.
            memory.qd_model_rad_s += qdd_model * dt_s;
            memory.q_model_rad += memory.qd_model_rad_s * dt_s;
        }
        memory.q_prev2_rad = memory.q_prev_rad;
        memory.q_prev_rad = input.q_rad[joint_idx];
        memory.qd_prev_rad_s = input.qd_rad_s[joint_idx];
        memory.dt_prev_s = dt_s;
        memory.n_history = 2;
        memory
            .tau_applied_hist_nm
            .copy_within(..TORQUE_HISTORY - 1, 1);
        memory.tau_applied_hist_nm[0] = out.tau_nm[joint_idx];
        memory.hhat_hist_nm.copy_within(..TORQUE_HISTORY - 1, 1);
        memory.hhat_hist_nm[0] = out.diag.hhat_nm[joint_idx];
        memory.eps_prev_rad_s2 = out.diag.eps_rad_s2[joint_idx];
    }

    fn repeat_previous(&self, out: &mut StepOutput) {
        for (slot, memory) in out
            .tau_nm
            .iter_mut()
            .zip(&self.joints[..self.config.n_joints])
        {
            *slot = memory.tau_applied_prev_nm();
        }
    }
}

/// The internal model's acceleration `q_m'' = w - KD q_m' - KP q_m` for the input
/// `w = u_eff + KD q' + KP q` the plant saw. Evaluated as `u_eff + KD (q' - q_m') + KP (q - q_m)`:
/// the same value, but summed from small differences instead of large `KP q` terms, so that
/// rounding does not accumulate in the loop's integrators.
fn model_acceleration(gains: &crate::JointGains, memory: &JointMemory, u_eff_prev: f64) -> f64 {
    u_eff_prev
        + gains.kd * (memory.qd_prev_rad_s - memory.qd_model_rad_s)
        + gains.kp * (memory.q_prev_rad - memory.q_model_rad)
}

fn inputs_finite(input: &StepInput, n_joints: usize) -> bool {
    [
        &input.q_rad,
        &input.qd_rad_s,
        &input.q_des_rad,
        &input.qd_des_rad_s,
        &input.qdd_des_rad_s2,
    ]
    .iter()
    .all(|values| values[..n_joints].iter().all(|value| value.is_finite()))
}
