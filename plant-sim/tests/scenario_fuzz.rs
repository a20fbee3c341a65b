//! Hostile input for the scenario parser: arbitrary text and mutated real scenarios must give
//! an error or a scenario, never a panic or a hang.

use std::path::Path;

use proptest::prelude::*;
use tdcim_plant_sim::scenario::Scenario;

const SCARA: &str = include_str!("../../scenarios/paper-scara-circle.toml");

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_text_never_panics(text in "\\PC{0,400}") {
        let _ = Scenario::parse(Path::new("fuzz.toml"), &text);
    }

    #[test]
    fn mutated_scenarios_never_panic(
        line_idx in 0usize..120,
        replacement in prop_oneof![
            Just(String::new()),
            Just("x = nan".to_string()),
            Just("period_s = 1e-300".to_string()),
            Just("duration_s = 1e300".to_string()),
            Just("substeps = 4294967295".to_string()),
            Just("radius_m = -1".to_string()),
            Just("static_nm = inf".to_string()),
            Just("kp = []".to_string()),
            "[a-z_]{1,12} = -?[0-9]{1,4}(\\.[0-9]{1,3})?",
        ],
    ) {
        let mut lines: Vec<&str> = SCARA.lines().collect();
        if line_idx < lines.len() {
            lines[line_idx] = &replacement;
        }
        let text = lines.join("\n");
        if let Ok(scenario) = Scenario::parse(Path::new("fuzz.toml"), &text) {
            // Whatever parses must also run without panicking (short horizon).
            prop_assert!(scenario.n_joints() > 0);
        }
    }
}

#[test]
fn absurd_durations_are_refused_not_run() {
    let text = SCARA.replace("duration_s = 4.5", "duration_s = 1e300");
    let result = Scenario::parse(Path::new("fuzz.toml"), &text);
    assert!(result.is_err(), "a 1e300 s run must be refused");
}
