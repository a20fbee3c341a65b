//! Closed-loop physics of the controllers on the simulated plants: the error dynamics of TDC,
//! the paper's friction effects (Coulomb, stick-slip), anti-windup under torque saturation,
//! the SCARA circle of Table III, and byte-identical CSV output.

use std::path::Path;

use tdcim_control::ControllerKind;
use tdcim_plant_sim::offline::{self, CycleRecord};
use tdcim_plant_sim::scenario::Scenario;

fn scenario_file(name: &str) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../scenarios")
        .join(name);
    Scenario::load(&path).unwrap_or_else(|error| panic!("{error}"))
}

fn scenario_text(text: &str) -> Scenario {
    Scenario::parse(Path::new("inline.toml"), text).unwrap_or_else(|error| panic!("{error}"))
}

fn record(scenario: &Scenario, kind: ControllerKind) -> Vec<CycleRecord> {
    let mut records = Vec::new();
    let summary = offline::run(scenario, kind, None, &mut |record| records.push(*record))
        .unwrap_or_else(|error| panic!("{error}"));
    assert!(!summary.diverged, "{} diverged", kind.name());
    records
}

/// A 1-DOF arm template: `{gravity}`, `{friction}`, `{trajectory}`, `{extra}` are filled in.
fn arm_1dof(
    gravity: f64,
    friction: &str,
    trajectory: &str,
    controller_extra: &str,
    run: &str,
) -> Scenario {
    scenario_text(&format!(
        r#"
name = "inline"
joints = ["joint"]
[run]
period_s = 0.001
{run}
substeps = 20
[plant]
model = "arm1dof"
mass_kg = 1.0
length_m = 1.0
gravity_m_s2 = {gravity}
[[friction]]
{friction}
{trajectory}
[controller]
kd = [20.0]
kp = [100.0]
{controller_extra}
[controller.mbar]
tdc = [1.0]
tdcim = [0.5]
"#
    ))
}

#[test]
fn tdc_with_exact_inertia_follows_the_desired_error_dynamics() {
    // Frictionless, gravity-free 1-DOF arm, M = m l^2 = 1 = Mbar; hold q = 0 from an initial
    // error e0 = 0.1 rad with e'(0) = 0. The ideal e'' + 20 e' + 100 e = 0 gives the critically
    // damped e(t) = e0 (1 + 10 t) exp(-10 t).
    let scenario = arm_1dof(
        0.0,
        r#"kind = "none""#,
        "[initial]\noffset_rad = [-0.1]\n[trajectory]\nkind = \"hold\"\nq_rad = [0.0]",
        "",
        "duration_s = 1.5",
    );
    let records = record(&scenario, ControllerKind::Tdc);
    let mut worst_deviation_rad: f64 = 0.0;
    for record in &records {
        let t_s = record.input.now.as_secs_f64();
        let ideal_rad = 0.1 * (1.0 + 10.0 * t_s) * (-10.0 * t_s).exp();
        worst_deviation_rad =
            worst_deviation_rad.max((record.output.diag.e_rad[0] - ideal_rad).abs());
    }
    // One sample of delay (the warm-up cycle holds 0 torque) and zero-order hold: the
    // discrete loop lags the continuous one by about L, i.e. a deviation of order
    // e0 * 10 * L = 1e-3 rad. Measured: 6.5e-4 rad.
    assert!(
        worst_deviation_rad < 1.5e-3,
        "deviation {worst_deviation_rad} rad"
    );
    let last = records
        .last()
        .map(|record| record.output.diag.e_rad[0].abs())
        .unwrap_or(1.0);
    assert!(last < 1e-4, "settled error {last} rad");
}

#[test]
fn tdcim_halves_tdc_error_under_coulomb_friction() {
    let scenario = scenario_file("paper-1dof-coulomb.toml");
    let (comparison, tdc, tdcim) =
        offline::compare(&scenario).unwrap_or_else(|error| panic!("{error}"));
    assert!(!tdc.diverged && !tdcim.diverged);
    let row = &comparison.joints[0];
    // Measured: TDC 0.030 deg, TDCIM 0.0041 deg (ratio 0.135).
    assert!(row.tdcim_max_deg < 0.5 * row.tdc_max_deg, "{row:?}");
    assert!(
        row.tdc_max_deg > 0.01,
        "Coulomb jumps must disturb TDC visibly: {row:?}"
    );
}

/// Amplitude (half peak-to-peak, rad) and frequency (breakaways per second) of the stick-slip
/// limit cycle, measured from the second breakaway on (the first one still carries the
/// initial error).
fn limit_cycle(records: &[CycleRecord]) -> (f64, f64) {
    let moving = |record: &CycleRecord| record.input.qd_rad_s[0] != 0.0;
    let Some(first_slip) = records.iter().position(moving) else {
        return (0.0, 0.0);
    };
    let Some(first_stick) = records[first_slip..]
        .iter()
        .position(|record| !moving(record))
    else {
        return (0.0, 0.0);
    };
    let Some(second_slip) = records[first_slip + first_stick..].iter().position(moving) else {
        return (0.0, 0.0);
    };
    let window = &records[first_slip + first_stick + second_slip..];
    let (mut low, mut high) = (f64::INFINITY, f64::NEG_INFINITY);
    let mut n_breakaways = 0;
    let mut was_moving = true;
    for record in window {
        let error_rad = record.output.diag.e_rad[0];
        low = low.min(error_rad);
        high = high.max(error_rad);
        let is_moving = moving(record);
        if is_moving && !was_moving {
            n_breakaways += 1;
        }
        was_moving = is_moving;
    }
    let window_s = window.len() as f64 * 1e-3;
    (0.5 * (high - low), n_breakaways as f64 / window_s)
}

#[test]
fn tdcim_stick_slip_cycle_is_smaller_and_faster_than_tdc() {
    let scenario = scenario_file("paper-1dof-stickslip.toml");
    let (tdc_amplitude_rad, tdc_frequency_hz) =
        limit_cycle(&record(&scenario, ControllerKind::Tdc));
    let (tdcim_amplitude_rad, tdcim_frequency_hz) =
        limit_cycle(&record(&scenario, ControllerKind::Tdcim));
    eprintln!(
        "stick-slip: TDC {:.5} deg at {tdc_frequency_hz:.2} Hz, TDCIM {:.5} deg at {tdcim_frequency_hz:.2} Hz",
        tdc_amplitude_rad.to_degrees(),
        tdcim_amplitude_rad.to_degrees()
    );
    assert!(
        tdc_frequency_hz > 0.0,
        "TDC must hunt (a limit cycle, not a fixed point)"
    );
    assert!(
        tdcim_amplitude_rad < tdc_amplitude_rad,
        "amplitude: TDCIM must be smaller"
    );
    assert!(
        tdcim_frequency_hz > tdc_frequency_hz,
        "frequency: TDCIM must be higher"
    );
}

#[test]
fn saturation_does_not_wind_up() {
    // A 1 rad quintic move in 0.2 s needs 144 Nm at its peak on a 1 kg m^2 joint; the limit is
    // 10 Nm, so the joint falls far behind, then catches up once the reference stops.
    for kind in [ControllerKind::Tdc, ControllerKind::Tdcim] {
        let scenario = arm_1dof(
            0.0,
            "kind = \"viscous\"\nviscous_nm_s_rad = 0.5",
            "[trajectory]\nkind = \"p2p\"\nfrom_rad = [0.0]\nto_rad = [1.0]\nduration_s = 0.2",
            "torque_limit_nm = [10.0]",
            "duration_s = 3.0",
        );
        let records = record(&scenario, kind);
        let n_saturated = records
            .iter()
            .filter(|record| record.output.diag.saturated_mask != 0)
            .count();
        assert!(
            n_saturated > 100,
            "{}: the limit must bind ({n_saturated} cycles)",
            kind.name()
        );
        let overshoot_rad = records
            .iter()
            .map(|record| record.q_true_rad[0] - 1.0)
            .fold(0.0, f64::max);
        let final_error_rad = records
            .last()
            .map(|record| record.output.diag.e_rad[0].abs())
            .unwrap_or(1.0);
        eprintln!(
            "{}: overshoot {overshoot_rad:.4} rad, final error {final_error_rad:e} rad",
            kind.name()
        );
        // The bound: overshoot below 10 % of the move (a wound-up integrator overshoots by
        // more than the move itself), and settled within 1e-4 rad 2.5 s after the move.
        assert!(
            overshoot_rad < 0.1,
            "{}: overshoot {overshoot_rad} rad",
            kind.name()
        );
        assert!(
            final_error_rad < 1e-4,
            "{}: final error {final_error_rad} rad",
            kind.name()
        );
    }
}

#[test]
fn paper_scara_circle_reproduces_table_iii_within_the_acceptance_bound() {
    let scenario = scenario_file("paper-scara-circle.toml");
    let (comparison, _, _) = offline::compare(&scenario).unwrap_or_else(|error| panic!("{error}"));
    for row in &comparison.joints {
        assert!(row.ratio <= 0.15, "{row:?}");
        // Same order as the paper's TDC errors (0.126 and 0.188 deg).
        assert!(row.tdc_max_deg > 0.03 && row.tdc_max_deg < 0.5, "{row:?}");
    }
}

#[test]
fn two_runs_write_byte_identical_csv() {
    let scenario = scenario_file("paper-scara-circle.toml");
    let write = || {
        let mut bytes = Vec::new();
        offline::write_csv_header(&mut bytes, &scenario.joint_names).expect("write to memory");
        offline::run(&scenario, ControllerKind::Tdcim, None, &mut |record| {
            offline::write_csv_row(&mut bytes, record, 2).expect("write to memory");
        })
        .expect("run");
        bytes
    };
    let first = write();
    let second = write();
    assert!(
        first.len() > 100_000,
        "4500 rows expected, got {} bytes",
        first.len()
    );
    assert!(first == second, "two runs differ");
}
