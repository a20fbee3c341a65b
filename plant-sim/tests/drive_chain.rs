//! The drive chain's elements switched on one at a time (offline, `offline::run`): which one
//! makes TDCIM diverge over CAN, and that pairing the estimate with the actuation delay fixes
//! it. Prints the table of docs/can.md ("Why TDCIM oscillated over CAN").

#![allow(clippy::unwrap_used)] // Tests may unwrap: a panic is the failure report.

use std::path::Path;

use tdcim_control::ControllerKind;
use tdcim_plant_sim::offline;
use tdcim_plant_sim::scenario::Scenario;

const CONTROLLER_DELAY_LINE: &str = "actuation_delay_cycles = 1\n\n# Table II";

/// `file` with its `[drive]` section replaced by `drive` (none: no chain) and the
/// controller's `actuation_delay_cycles` set to `controller_delay`.
fn variant(file: &str, drive: Option<&str>, controller_delay: u8) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../scenarios")
        .join(file);
    let text = std::fs::read_to_string(&path).unwrap();
    let cut = text.find("\n[drive]").unwrap();
    let mut text = text[..cut].to_string();
    assert_eq!(text.matches(CONTROLLER_DELAY_LINE).count(), 1, "{file}");
    text = text.replace(
        CONTROLLER_DELAY_LINE,
        &format!("actuation_delay_cycles = {controller_delay}\n\n# Table II"),
    );
    if let Some(drive) = drive {
        text.push_str(
            "\n[drive]\ncounts_per_motor_rev = 4096\ngear_ratio = 10.0\nrated_torque_mnm = 3000\n",
        );
        text.push_str(drive);
    }
    Scenario::parse(&path, &text).unwrap()
}

/// No element: positions and torques exact, no delay (the `[drive]` keys that switch each
/// element off).
const NOTHING: &str =
    "quantise_position = false\nquantise_torque = false\nactuation_delay_cycles = 0\n";

struct Row {
    name: &'static str,
    drive: Option<String>,
    controller_delay: u8,
}

fn rows() -> Vec<Row> {
    // NOTHING with one key set (replaced if NOTHING has it, else added).
    let alone = |line: &str| {
        let key = line.split(" = ").next().unwrap();
        let kept: String = NOTHING
            .lines()
            .filter(|kept| !kept.starts_with(&format!("{key} = ")))
            .map(|kept| format!("{kept}\n"))
            .collect();
        Some(format!("{kept}{line}"))
    };
    vec![
        Row {
            name: "no drive chain",
            drive: None,
            controller_delay: 0,
        },
        Row {
            name: "encoder counts (12 bit x gear 10)",
            drive: alone("quantise_position = true\n"),
            controller_delay: 0,
        },
        Row {
            name: "velocity: the drive's count difference",
            drive: alone("velocity = { mode = \"difference\" }\n"),
            controller_delay: 0,
        },
        Row {
            name: "torque in whole per mille (30 mNm)",
            drive: alone("quantise_torque = true\n"),
            controller_delay: 0,
        },
        Row {
            name: "actuation at the next SYNC",
            drive: alone("actuation_delay_cycles = 1\n"),
            controller_delay: 0,
        },
        Row {
            name: "current loop, 0.3 ms",
            drive: alone("current_loop_time_constant_s = 0.0003\n"),
            controller_delay: 0,
        },
        Row {
            name: "torque ripple, 2 per mille at 6 per motor rev",
            drive: alone(
                "torque_ripple = { amplitude_permille = 2.0, periods_per_motor_rev = 6.0 }\n",
            ),
            controller_delay: 0,
        },
        Row {
            name: "the whole chain (shipped [drive])",
            drive: Some(String::new()),
            controller_delay: 0,
        },
        Row {
            name: "the whole chain, controller pairs the delay (d = 1)",
            drive: Some(String::new()),
            controller_delay: 1,
        },
    ]
}

/// Max |e| (deg) of both joints for TDC and TDCIM; `None` for a diverged run.
fn errors_deg(scenario: &Scenario) -> [[Option<f64>; 2]; 2] {
    [ControllerKind::Tdc, ControllerKind::Tdcim].map(|kind| {
        let summary = offline::run(scenario, kind, None, &mut |_| {}).unwrap();
        [0, 1].map(|joint_idx| {
            (!summary.diverged).then(|| summary.joints[joint_idx].max_error_rad.to_degrees())
        })
    })
}

fn cell(value: Option<f64>) -> String {
    match value {
        Some(deg) if deg < 1.0 => format!("{deg:.4}"),
        Some(deg) => format!("**{deg:.1}**"),
        None => "**diverged**".into(),
    }
}

#[test]
fn the_actuation_delay_unpaired_is_what_makes_tdcim_diverge() {
    println!(
        "| element switched on alone | rigid joints: TDC | TDCIM | SCARA + friction: TDC | TDCIM |"
    );
    println!("|---|---|---|---|---|");
    let mut results = Vec::new();
    for row in rows() {
        let rigid = errors_deg(&variant(
            "rigid-circle-can.toml",
            row.drive.as_deref(),
            row.controller_delay,
        ));
        let scara = errors_deg(&variant(
            "paper-scara-can.toml",
            row.drive.as_deref(),
            row.controller_delay,
        ));
        let pair = |errors: [Option<f64>; 2]| format!("{} / {}", cell(errors[0]), cell(errors[1]));
        println!(
            "| {} | {} | {} | {} | {} |",
            row.name,
            pair(rigid[0]),
            pair(rigid[1]),
            pair(scara[0]),
            pair(scara[1])
        );
        results.push((row.name, rigid, scara));
    }
    let worst = |errors: [Option<f64>; 2]| {
        errors
            .iter()
            .map(|value| value.unwrap_or(f64::INFINITY))
            .fold(0.0, f64::max)
    };
    for (name, rigid, scara) in &results {
        let tdcim_rigid_deg = worst(rigid[1]);
        if name.starts_with("actuation at the next SYNC")
            || *name == "the whole chain (shipped [drive])"
        {
            // The cause: TDCIM's estimate pairs the acceleration with the torque of one cycle
            // later than the one that produced it, and nothing else damps the rigid joints.
            assert!(
                tdcim_rigid_deg > 1.0,
                "{name}: TDCIM on rigid joints {tdcim_rigid_deg:.4} deg"
            );
        } else {
            assert!(
                tdcim_rigid_deg < 0.05,
                "{name}: TDCIM on rigid joints {tdcim_rigid_deg:.4} deg"
            );
        }
        // TDC and TDCIM on the SCARA with friction stay bounded whatever the chain: friction
        // damps what the unpaired delay excites on this plant.
        assert!(
            worst(scara[0]) < 1.0 && worst(scara[1]) < 1.0,
            "{name}: SCARA {scara:?}"
        );
    }
    // The fix: pairing (d = 1) brings the rigid joints back to the error without any chain,
    // and keeps TDCIM at most half of TDC's error on the SCARA.
    let (_, rigid_fixed, scara_fixed) = results.last().unwrap();
    let (_, rigid_ideal, _) = &results[0];
    assert!(worst(rigid_fixed[1]) < 2.0 * worst(rigid_ideal[1]) + 0.01);
    for joint_idx in 0..2 {
        let (tdc, tdcim) = (
            scara_fixed[0][joint_idx].unwrap(),
            scara_fixed[1][joint_idx].unwrap(),
        );
        assert!(
            tdcim <= 0.5 * tdc,
            "joint {joint_idx}: TDCIM {tdcim:.4} deg, TDC {tdc:.4} deg"
        );
    }
}

/// The shipped scenario (whole chain, controller paired, d = 1) with `controller_extra`
/// added to `[controller]` and the drive's velocity set to `drive_velocity`.
fn estimator_variant(controller_extra: &str, drive_velocity: &str) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper-scara-can.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let from_controller = "accel_source = \"velocity\"\n";
    let from_drive = "velocity = { mode = \"ideal\" }\nactuation_delay_cycles = 1\ncurrent";
    assert_eq!(text.matches(from_controller).count(), 1);
    assert_eq!(text.matches(from_drive).count(), 1);
    let text = text.replace(from_controller, controller_extra).replace(
        from_drive,
        &format!("velocity = {drive_velocity}\nactuation_delay_cycles = 1\ncurrent"),
    );
    Scenario::parse(&path, &text).unwrap()
}

#[test]
fn estimators_side_by_side_on_the_shipped_chain() {
    let velocities = [
        ("ideal", "{ mode = \"ideal\" }"),
        ("difference", "{ mode = \"difference\" }"),
        (
            "filtered 200 Hz",
            "{ mode = \"filtered_difference\", cutoff_hz = 200.0 }",
        ),
    ];
    let estimators = [
        ("q'' from q' (shipped)", "accel_source = \"velocity\"\n"),
        (
            "q'' from q (2nd difference)",
            "accel_source = \"position\"\n",
        ),
        (
            "q'' low-pass 200 Hz",
            "accel_source = \"velocity\"\naccel_cutoff_hz = 200.0\n",
        ),
        (
            "q'' low-pass 50 Hz",
            "accel_source = \"velocity\"\naccel_cutoff_hz = 50.0\n",
        ),
        (
            "Hhat low-pass 200 Hz",
            "accel_source = \"velocity\"\ntde_cutoff_hz = 200.0\n",
        ),
        (
            "Hhat low-pass 50 Hz",
            "accel_source = \"velocity\"\ntde_cutoff_hz = 50.0\n",
        ),
    ];
    print!("| estimator |");
    for (name, _) in velocities {
        print!(" drive velocity {name}: TDC | TDCIM |");
    }
    println!();
    println!("|---|---|---|---|---|---|---|");
    let mut shipped = [[None; 2]; 2];
    let mut difference_hhat_200 = [[None; 2]; 2];
    let mut best_tdcim_deg = [f64::INFINITY; 2];
    for (estimator, extra) in estimators {
        print!("| {estimator} |");
        for (velocity_idx, (_, velocity)) in velocities.iter().enumerate() {
            let errors = errors_deg(&estimator_variant(extra, velocity));
            print!(
                " {} / {} | {} / {} |",
                cell(errors[0][0]),
                cell(errors[0][1]),
                cell(errors[1][0]),
                cell(errors[1][1])
            );
            if velocity_idx == 1 && estimator == "Hhat low-pass 200 Hz" {
                difference_hhat_200 = errors;
            }
            if velocity_idx == 0 {
                if estimator.ends_with("(shipped)") {
                    shipped = errors;
                }
                for joint_idx in 0..2 {
                    best_tdcim_deg[joint_idx] = best_tdcim_deg[joint_idx]
                        .min(errors[1][joint_idx].unwrap_or(f64::INFINITY));
                }
            }
        }
        println!();
    }
    // The shipped estimator with the drive's own velocity (TPDO2) is within 1.5x of the best
    // one on TDCIM, and TDCIM keeps at most half of TDC's error.
    for joint_idx in 0..2 {
        let tdcim_deg = shipped[1][joint_idx].unwrap();
        assert!(
            tdcim_deg <= 1.5 * best_tdcim_deg[joint_idx],
            "joint {joint_idx}: {tdcim_deg}"
        );
        assert!(tdcim_deg <= 0.5 * shipped[0][joint_idx].unwrap());
        // A drive whose velocity is its count difference per SYNC (0.15 rad/s steps) needs
        // the estimate filtered: `tde_cutoff_hz = 200` keeps TDCIM at half TDC's error.
        let (tdc_deg, tdcim_deg) = (
            difference_hhat_200[0][joint_idx].unwrap(),
            difference_hhat_200[1][joint_idx].unwrap(),
        );
        assert!(
            tdcim_deg <= 0.5 * tdc_deg,
            "joint {joint_idx}: {tdcim_deg} / {tdc_deg}"
        );
    }
}
