//! Behaviour of the control laws on recorded and synthetic samples: the two TDCIM forms agree,
//! a reset is bumpless, saturation feeds back the applied torque, bad input never reaches the
//! output, a known actuation delay is paired right. Closed-loop physics (error dynamics, friction effects) is tested in plant-sim.

use tdcim_control::{
    AccelSource, Controller, ControllerConfig, ControllerKind, MAX_JOINTS, Nanos, StepInput,
    StepOutput, StepStatus, TdcimForm,
};

const PERIOD: Nanos = Nanos(1_000_000);

/// One recorded cycle: what the controller saw and the torque the joint then carried.
#[derive(Clone, Copy)]
struct Recorded {
    input: StepInput,
    tau_applied_nm: f64,
}

/// A 1-DOF inertia (0.3 kg m^2) with Coulomb friction (0.5 Nm) and a cosine load, integrated
/// with 20 sub-steps per period under a controller; returns one record per cycle, as a
/// flight recorder would keep it.
fn record_closed_loop(config: ControllerConfig, n_steps: usize) -> Vec<Recorded> {
    let mut controller = Controller::new(config).expect("valid config");
    let (inertia_kg_m2, coulomb_nm) = (0.3, 0.5);
    let (mut q_rad, mut qd_rad_s) = (0.0f64, 0.0f64);
    let mut recorded = Vec::with_capacity(n_steps);
    let mut output = StepOutput::ZERO;
    for step_idx in 0..n_steps {
        let t_s = step_idx as f64 * 1e-3;
        // Jittered measured period, as a real loop sees it.
        let dt = Nanos(PERIOD.0 + (step_idx as u64 % 7) * 20_000);
        let mut input = StepInput::ZERO;
        input.now = Nanos(step_idx as u64 * PERIOD.0);
        input.dt = dt;
        input.q_rad[0] = q_rad;
        input.qd_rad_s[0] = qd_rad_s;
        input.q_des_rad[0] = 0.2 * (2.0 * t_s).sin();
        input.qd_des_rad_s[0] = 0.4 * (2.0 * t_s).cos();
        input.qdd_des_rad_s2[0] = -0.8 * (2.0 * t_s).sin();
        let _ = controller.step(&input, &mut output);
        let tau_nm = output.tau_nm[0];
        recorded.push(Recorded {
            input,
            tau_applied_nm: tau_nm,
        });
        let h_s = dt.as_secs_f64() / 20.0;
        for _ in 0..20 {
            let load_nm = 0.8 * q_rad.cos();
            let friction_nm = coulomb_nm * qd_rad_s.signum();
            qd_rad_s += (tau_nm - load_nm - friction_nm) / inertia_kg_m2 * h_s;
            q_rad += qd_rad_s * h_s;
        }
    }
    recorded
}

/// Runs a controller over recorded cycles, telling it before each step the torque that was
/// applied after the previous one (what `set_applied_torque` is for), and returns its torques.
fn replay(config: ControllerConfig, records: &[Recorded]) -> Vec<f64> {
    let mut controller = Controller::new(config).expect("valid config");
    let mut output = StepOutput::ZERO;
    let mut tau_applied_nm = [0.0; MAX_JOINTS];
    records
        .iter()
        .map(|record| {
            controller.set_applied_torque(&tau_applied_nm);
            let _ = controller.step(&record.input, &mut output);
            tau_applied_nm[0] = record.tau_applied_nm;
            output.tau_nm[0]
        })
        .collect()
}

fn tdcim(form: TdcimForm) -> ControllerConfig {
    let mut config = ControllerConfig::new(ControllerKind::Tdcim, &[0.1]);
    config.tdcim_form = form;
    config
}

#[test]
fn direct_and_internal_model_forms_give_equal_torques_on_recorded_samples() {
    for (accel_source, cutoff_hz, limit_nm) in [
        (AccelSource::Velocity, None, f64::INFINITY),
        (AccelSource::Position, Some(150.0), f64::INFINITY),
        (AccelSource::Velocity, None, 1.2),
    ] {
        let mut direct = tdcim(TdcimForm::Direct);
        direct.accel_source = accel_source;
        direct.tde_cutoff_hz = cutoff_hz;
        direct.joints[0].torque_limit_nm = limit_nm;
        let mut internal_model = direct;
        internal_model.tdcim_form = TdcimForm::InternalModel;
        let records = record_closed_loop(direct, 3000);
        let tau_direct = replay(direct, &records);
        let tau_model = replay(internal_model, &records);
        let worst_nm = tau_direct
            .iter()
            .zip(&tau_model)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        let peak_nm = tau_direct.iter().map(|tau| tau.abs()).fold(0.0, f64::max);
        assert!(
            peak_nm > 0.5,
            "the recording must exercise the law (peak {peak_nm} Nm)"
        );
        assert!(
            worst_nm <= 1e-12,
            "forms differ by {worst_nm:e} Nm ({accel_source:?}, {cutoff_hz:?}, {limit_nm})"
        );
    }
}

#[test]
fn replay_is_bit_identical() {
    let config = tdcim(TdcimForm::Direct);
    let records = record_closed_loop(config, 1000);
    let first = replay(config, &records);
    assert!(
        first
            .iter()
            .zip(&records)
            .all(|(a, b)| a.to_bits() == b.tau_applied_nm.to_bits()),
        "replaying the recorded inputs reproduces the recorded torques bit for bit"
    );
}

#[test]
fn tdcim_correction_is_the_previous_tde_error() {
    // eps(t-L) = u(t-L) - q''(t-L): with q'' measured as 0 and no saturation, TDCIM's eps on
    // step 2 equals the whole u of step 1.
    let mut controller = Controller::new(tdcim(TdcimForm::Direct)).expect("valid");
    let mut input = StepInput::ZERO;
    input.dt = PERIOD;
    input.q_des_rad[0] = 0.01;
    let mut output = StepOutput::ZERO;
    assert_eq!(controller.step(&input, &mut output), StepStatus::Warmup);
    assert_eq!(controller.step(&input, &mut output), StepStatus::Ok);
    let u_first = 100.0 * 0.01; // KP e
    assert!(
        (output.diag.eps_rad_s2[0] - 0.0).abs() < 1e-15,
        "no u before the first law step"
    );
    assert!((output.tau_nm[0] - 0.1 * u_first).abs() < 1e-15);
    let _ = controller.step(&input, &mut output);
    assert!(
        (output.diag.eps_rad_s2[0] - u_first).abs() < 1e-12,
        "eps {}",
        output.diag.eps_rad_s2[0]
    );
    // tau = Hhat + Mbar (u_tdc + eps) = tau_prev + Mbar (u_tdc + eps).
    assert!((output.tau_nm[0] - (0.1 * u_first + 0.1 * (u_first + u_first))).abs() < 1e-12);
}

#[test]
fn reset_from_a_measured_state_is_bumpless() {
    for kind in [
        ControllerKind::Tdc,
        ControllerKind::Tdcim,
        ControllerKind::Pd,
    ] {
        let mut config = ControllerConfig::new(kind, &[0.1, 0.025]);
        config.accel_source = AccelSource::Position;
        let mut controller = Controller::new(config).expect("valid");
        let mut tau_hold_nm = [0.0; MAX_JOINTS];
        tau_hold_nm[0] = 2.5; // e.g. a drive holding against a load
        tau_hold_nm[1] = -0.7;
        controller.reset(&tau_hold_nm);
        let mut input = StepInput::ZERO;
        input.dt = PERIOD;
        input.q_rad[..2].copy_from_slice(&[0.4, 1.2]);
        input.q_des_rad = input.q_rad; // the reference is seeded from the measurement
        let mut output = StepOutput::ZERO;
        assert_eq!(controller.step(&input, &mut output), StepStatus::Warmup);
        assert_eq!(
            &output.tau_nm[..2],
            &tau_hold_nm[..2],
            "{kind:?}: first torque is the held one"
        );
        if kind != ControllerKind::Pd {
            for _ in 0..5 {
                let _ = controller.step(&input, &mut output);
                for joint_idx in 0..2 {
                    let jump_nm = (output.tau_nm[joint_idx] - tau_hold_nm[joint_idx]).abs();
                    assert!(
                        jump_nm < 1e-12,
                        "{kind:?} joint {joint_idx} jumped {jump_nm} Nm"
                    );
                }
            }
        }
    }
}

#[test]
fn saturated_torque_is_what_gets_fed_back() {
    let mut config = ControllerConfig::new(ControllerKind::Tdc, &[0.5]);
    config.joints[0].torque_limit_nm = 2.0;
    let mut controller = Controller::new(config).expect("valid");
    let mut input = StepInput::ZERO;
    input.dt = PERIOD;
    input.q_des_rad[0] = 1.0; // KP e = 100 rad/s^2, Mbar u = 50 Nm >> 2 Nm
    let mut output = StepOutput::ZERO;
    let _ = controller.step(&input, &mut output); // warm-up: seeds the history
    let _ = controller.step(&input, &mut output); // first law step: Hhat = 0, tau = min(50, 2)
    for _ in 0..100 {
        let _ = controller.step(&input, &mut output);
        assert_eq!(output.tau_nm[0], 2.0);
        assert_eq!(output.diag.saturated_mask, 1);
        // Hhat = tau_applied(t-L) - Mbar q'': the stored torque is the applied 2 Nm, not the
        // growing commanded one, so the estimate stays put.
        assert_eq!(output.diag.hhat_nm[0], 2.0);
        assert_eq!(output.diag.tau_unsat_nm[0], 2.0 + 50.0);
    }
}

#[test]
fn non_finite_input_repeats_the_previous_torque() {
    let mut controller =
        Controller::new(ControllerConfig::new(ControllerKind::Tdcim, &[0.1])).expect("valid");
    let mut input = StepInput::ZERO;
    input.dt = PERIOD;
    input.q_des_rad[0] = 0.05;
    let mut output = StepOutput::ZERO;
    let _ = controller.step(&input, &mut output);
    let _ = controller.step(&input, &mut output);
    let before_nm = output.tau_nm[0];
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let mut broken = input;
        broken.qd_rad_s[0] = bad;
        assert_eq!(
            controller.step(&broken, &mut output),
            StepStatus::NonFiniteInput
        );
        assert_eq!(output.tau_nm[0], before_nm);
    }
    input.dt = Nanos(0);
    assert_eq!(controller.step(&input, &mut output), StepStatus::ZeroDt);
    assert_eq!(output.tau_nm[0], before_nm);
}

#[test]
fn a_long_gap_holds_the_delay_estimate() {
    let mut controller =
        Controller::new(ControllerConfig::new(ControllerKind::Tdc, &[0.1])).expect("valid");
    let mut input = StepInput::ZERO;
    input.dt = PERIOD;
    let mut output = StepOutput::ZERO;
    let _ = controller.step(&input, &mut output);
    let _ = controller.step(&input, &mut output);
    let hhat_before_nm = output.diag.hhat_nm[0];
    input.dt = Nanos(80_000_000); // above max_dt = 50 ms
    input.qd_rad_s[0] = 5.0; // a velocity jump that would otherwise read as a huge q''
    assert_eq!(controller.step(&input, &mut output), StepStatus::GapHeld);
    assert_eq!(output.diag.hhat_nm[0], hhat_before_nm);
}

#[test]
fn invalid_configuration_names_the_field() {
    let mut config = ControllerConfig::new(ControllerKind::Tdc, &[0.1, -0.2]);
    let error = Controller::new(config).expect_err("negative Mbar");
    assert_eq!(
        error.to_string(),
        "joint 1: mbar = -0.2 is invalid, expected a finite number > 0"
    );
    config.joints[1].mbar = 0.2;
    config.n_joints = 17;
    let error = Controller::new(config).expect_err("too many joints");
    assert_eq!(error.to_string(), "joint count 17 is outside 1..=16");
}

#[test]
fn invalid_delay_and_accel_cutoff_name_the_field() {
    let mut config = ControllerConfig::new(ControllerKind::Tdcim, &[0.1]);
    config.actuation_delay_cycles = 5;
    let error = Controller::new(config).expect_err("delay above the history");
    assert_eq!(
        error.to_string(),
        "actuation_delay_cycles = 5 is invalid, expected 0..=4"
    );
    config.actuation_delay_cycles = 1;
    config.accel_cutoff_hz = Some(-3.0);
    let error = Controller::new(config).expect_err("negative cut-off");
    assert_eq!(
        error.to_string(),
        "accel_cutoff_hz = -3 is invalid, expected a finite number > 0"
    );
}

/// Max |e| over 3 s of a sine on a pure inertia (0.1 kg m^2) whose torque arrives
/// `plant_delay` periods after the zero-order hold (synchronous RPDOs: 1), under TDCIM with
/// `Mbar` = 0.03 told `actuation_delay_cycles`.
fn tdcim_on_delayed_inertia(
    plant_delay: usize,
    actuation_delay_cycles: u8,
    form: TdcimForm,
) -> f64 {
    let mut config = ControllerConfig::new(ControllerKind::Tdcim, &[0.03]);
    config.tdcim_form = form;
    config.actuation_delay_cycles = actuation_delay_cycles;
    let mut controller = Controller::new(config).expect("valid config");
    let (mut q_rad, mut qd_rad_s) = (0.0f64, 0.0f64);
    let mut pending_nm = vec![0.0; plant_delay];
    let mut output = StepOutput::ZERO;
    let mut max_error_rad: f64 = 0.0;
    for step_idx in 0..3000 {
        let t_s = step_idx as f64 * 1e-3;
        let mut input = StepInput::ZERO;
        input.now = Nanos(step_idx as u64 * PERIOD.0);
        input.dt = PERIOD;
        input.q_rad[0] = q_rad;
        input.qd_rad_s[0] = qd_rad_s;
        input.q_des_rad[0] = 0.2 * (2.0 * t_s).sin();
        input.qd_des_rad_s[0] = 0.4 * (2.0 * t_s).cos();
        input.qdd_des_rad_s2[0] = -0.8 * (2.0 * t_s).sin();
        let _ = controller.step(&input, &mut output);
        if step_idx > 0 {
            max_error_rad = max_error_rad.max(output.diag.e_rad[0].abs());
        }
        pending_nm.push(output.tau_nm[0]);
        let tau_nm = pending_nm.remove(0);
        qd_rad_s += tau_nm / 0.1 * 1e-3;
        q_rad += qd_rad_s * 1e-3;
    }
    max_error_rad
}

#[test]
fn tdcim_pairs_the_estimate_with_the_delayed_torque() {
    let no_delay = tdcim_on_delayed_inertia(0, 0, TdcimForm::Direct);
    // One period of actuation delay the controller does not know of: TDCIM diverges.
    let unknown = tdcim_on_delayed_inertia(1, 0, TdcimForm::Direct);
    assert!(
        unknown > 1.0 || unknown.is_nan(),
        "unknown delay: {unknown}"
    );
    // Told of it, it tracks as well as without the delay (within 2x), in both forms.
    for form in [TdcimForm::Direct, TdcimForm::InternalModel] {
        let known = tdcim_on_delayed_inertia(1, 1, form);
        assert!(
            known < 2.0 * no_delay + 1e-9,
            "{form:?}: known delay {known} against {no_delay} without delay"
        );
    }
    // Two periods, told.
    let two = tdcim_on_delayed_inertia(2, 2, TdcimForm::Direct);
    assert!(two < 3.0 * no_delay + 1e-9, "two periods: {two}");
}
