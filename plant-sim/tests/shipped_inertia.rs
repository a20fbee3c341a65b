//! The inertia ranges in the shipped tdcimd configurations (`daemon/config/*.toml`,
//! `joints[].inertia_kg_m2`) are what `tdcim-plant-sim inertia` computes from the scenario
//! each drives (`paper-scara-circle`; the CAN file `paper-scara-can`), over each file's
//! position limits, and the scenario's Mbar passes them (both the daemon's decoupled check
//! and the coupled `|| I - M^-1 Mbar ||` over the same box).

#![allow(clippy::unwrap_used)] // Tests may unwrap: a panic is the failure report.

use std::path::Path;

use tdcim_plant_sim::offline;
use tdcim_plant_sim::scenario::Scenario;

fn workspace() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap()
}

#[test]
fn shipped_configs_carry_the_scenario_plants_inertia_ranges() {
    for (name, scenario) in [
        ("paper-scara.toml", "paper-scara-circle.toml"),
        ("paper-scara-can.toml", "paper-scara-can.toml"),
        ("full-example.toml", "paper-scara-circle.toml"),
    ] {
        let scenario = Scenario::load(&workspace().join("scenarios").join(scenario)).unwrap();
        let text = std::fs::read_to_string(workspace().join("daemon/config").join(name)).unwrap();
        let config: toml::Value = toml::from_str(&text).unwrap();
        let joints = config["joints"].as_array().unwrap();
        assert_eq!(joints.len(), scenario.n_joints(), "{name}");
        let pair = |value: &toml::Value| -> [f64; 2] {
            let array = value.as_array().unwrap();
            [array[0].as_float().unwrap(), array[1].as_float().unwrap()]
        };
        let limits = pair(&joints[0]["position_limit_rad"]);
        for joint in joints {
            assert_eq!(
                pair(&joint["position_limit_rad"]),
                limits,
                "{name}: one box"
            );
        }
        let report = offline::inertia(&scenario, Some(limits), 101).unwrap();
        for (joint_idx, joint) in joints.iter().enumerate() {
            let configured = pair(&joint["inertia_kg_m2"]);
            assert_eq!(
                configured, report.config_inertia_kg_m2[joint_idx],
                "{name}: joint {joint_idx} (computed {:?})",
                report.inertia_kg_m2[joint_idx]
            );
            // Rounded outward: the configured range contains the computed one.
            let [min, max] = report.inertia_kg_m2[joint_idx];
            assert!(configured[0] <= min && configured[1] >= max, "{name}");
            let mbar = joint["mbar"].as_float().unwrap();
            assert!(mbar < 2.0 * configured[0], "{name}: mbar {mbar}");
        }
        for check in &report.mbar_checks {
            assert!(
                check.diagonal_norm.iter().all(|norm| *norm < 1.0) && check.coupled_norm < 1.0,
                "{name}: {check:?}"
            );
        }
    }
    // The 1-DOF arm: a constant inertia m l^2 + J_r.
    let arm = Scenario::load(&workspace().join("scenarios/paper-1dof-coulomb.toml")).unwrap();
    let report = offline::inertia(&arm, None, 11).unwrap();
    assert_eq!(report.inertia_kg_m2, [[1.0, 1.0]]);
}
