//! The rate bounds of `stability::check_rate_bounds` are tight: in a closed loop of the real
//! controller (TDC, exact inertia estimate) on a 1-DOF inertia integrated semi-implicitly at
//! the sample period, gains just inside the bounds converge and gains just outside diverge,
//! and the check accepts exactly the first.

#![allow(clippy::unwrap_used)] // Tests may unwrap: a panic is the failure report.

use tdcim_control::stability::check_rate_bounds;
use tdcim_control::{Controller, ControllerConfig, ControllerKind, Nanos, StepInput, StepOutput};

const PERIOD: Nanos = Nanos(1_000_000);
const INERTIA_KG_M2: f64 = 0.05;

fn config(kd: f64, kp: f64) -> ControllerConfig {
    let mut config = ControllerConfig::new(ControllerKind::Tdc, &[INERTIA_KG_M2]);
    config.nominal_period = PERIOD;
    config.joints[0].kd = kd;
    config.joints[0].kp = kp;
    config
}

/// Largest |error| over the last 200 of 3000 cycles after a 0.01 rad step of the setpoint.
fn final_error_rad(kd: f64, kp: f64) -> f64 {
    let mut controller = Controller::new(config(kd, kp)).unwrap();
    let dt_s = PERIOD.0 as f64 * 1e-9;
    let (mut q, mut qd, mut tau) = (0.0_f64, 0.0_f64, 0.0_f64);
    let mut input = StepInput::ZERO;
    let mut output = StepOutput::ZERO;
    let mut worst: f64 = 0.0;
    for step in 0..3000u64 {
        // The plant: torque held over the period, semi-implicit Euler.
        let qdd = tau / INERTIA_KG_M2;
        qd += qdd * dt_s;
        q += qd * dt_s;
        input.now = Nanos(step * PERIOD.0);
        input.dt = PERIOD;
        input.q_rad[0] = q;
        input.qd_rad_s[0] = qd;
        input.q_des_rad[0] = 0.01;
        let _ = controller.step(&input, &mut output);
        tau = output.tau_nm[0];
        if step >= 2800 {
            worst = worst.max((0.01 - q).abs());
        }
        if !q.is_finite() || worst > 1e6 {
            return f64::INFINITY;
        }
    }
    worst
}

#[test]
fn kd_bound_is_tight() {
    // kd dt = 1.95 (inside) and 2.05 (outside), kp dt^2 = 0.05 (below 4 - 2 kd dt = 0.1).
    let (inside, outside) = (1950.0, 2050.0);
    assert!(check_rate_bounds(&config(inside, 5e4)).is_ok());
    let error = check_rate_bounds(&config(outside, 5e4)).unwrap_err();
    assert_eq!(
        error.to_string(),
        "kd 2050 with 1000 Hz: kd*dt = 2.05 exceeds 2.0 (the sampled error dynamics is \
         unstable; bound kd < 2000)"
    );
    assert!(
        final_error_rad(inside, 5e4) < 1e-4,
        "{}",
        final_error_rad(inside, 5e4)
    );
    assert!(
        final_error_rad(outside, 5e4) > 0.01,
        "{}",
        final_error_rad(outside, 5e4)
    );
}

#[test]
fn kp_bound_is_tight() {
    // kd dt = 1.0: kp dt^2 must stay below 2.0; 1.95 inside, 2.05 outside.
    let kd = 1000.0;
    let (inside, outside) = (1.95e6, 2.05e6);
    assert!(check_rate_bounds(&config(kd, inside)).is_ok());
    let error = check_rate_bounds(&config(kd, outside)).unwrap_err();
    assert!(
        error
            .to_string()
            .starts_with("kp 2050000 with 1000 Hz and kd 1000: kp*dt^2 = 2.05"),
        "{error}"
    );
    assert!(
        final_error_rad(kd, inside) < 1e-4,
        "{}",
        final_error_rad(kd, inside)
    );
    assert!(
        final_error_rad(kd, outside) > 0.01,
        "{}",
        final_error_rad(kd, outside)
    );
}

#[test]
fn no_damping_is_refused() {
    let error = check_rate_bounds(&config(0.0, 100.0)).unwrap_err();
    assert!(
        error.to_string().contains("kd*dt = 0 must be > 0"),
        "{error}"
    );
    assert!(check_rate_bounds(&config(f64::NAN, 100.0)).is_err());
}
