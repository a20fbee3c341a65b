//! Hostile motion through the real processes (lockstep `tdcim-plant-sim serve` and `tdcimd`
//! over iceoryx2, so cycles are exact): a trajectory whose every number is finite but whose
//! reference is not must never run. Running never carries a non-finite reference in any
//! cycle; the loop faults `bad-reference` (15) with a controlled stop, never reports the
//! trajectory done, and re-arms without a jump.

#![allow(clippy::unwrap_used)] // Tests may unwrap: a panic is the failure report.

use std::path::PathBuf;
use std::time::Duration;

use tdcim_shm_types::*;
use tdcim_tests::*;

const SCENARIO: &str = "scenarios/paper-scara-circle.toml";

/// The paper scenario with its `[trajectory]` replaced by `trajectory` (a TOML table body).
fn scenario_with(dir: &TempDir, trajectory: &str) -> PathBuf {
    let text = std::fs::read_to_string(workspace_root().join(SCENARIO)).unwrap();
    let start = text.find("[trajectory]").unwrap();
    let end = start + text[start..].find("\n[controller]").unwrap();
    let text = format!(
        "{}[trajectory]\n{trajectory}\n{}",
        &text[..start],
        &text[end..]
    );
    let path = dir.path().join("hostile.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn config(dir: &TempDir) -> PathBuf {
    let text =
        std::fs::read_to_string(workspace_root().join("daemon/config/paper-scara.toml")).unwrap();
    let text = format!(
        "{text}\n[recorder]\ndir = \"{}\"\nwindow_s = 1.0\npost_s = 0.1\n",
        dir.path().join("recordings").display()
    );
    let path = dir.path().join("tdcimd.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// A sine whose frequency is finite (1e308 Hz) but whose phase `2 pi f t` is not: every
/// number of the file is finite and `Trajectory::new` accepts it; its reference is NaN.
/// On main the run went to Running with a NaN reference (the controller repeats its last
/// finite torque, 0: both joints limp), then to Ready "trajectory done" holding NaN.
#[test]
fn a_finite_trajectory_with_a_non_finite_reference_faults_and_never_runs() {
    let dir = TempDir::new("hostile-nan-reference");
    let instance = instance("hnan");
    // The sine is centred where the plant starts (the paper circle's first point).
    let arm = tdcim_control::trajectory::PlanarArm2 {
        link1_m: 0.35,
        link2_m: 0.2,
    };
    let (q0, _, _) = arm.inverse_kinematics([0.36, 0.2], [0.0; 2], [0.0; 2], 1.0);
    let scenario = scenario_with(
        &dir,
        &format!(
            "kind = \"sine\"\noffset_rad = [{:?}, {:?}]\namplitude_rad = [0.1, 0.1]\n\
             frequency_hz = [1e308, 1e308]\nduration_s = 2.0\n",
            q0[0], q0[1]
        ),
    );
    let scenario = scenario.display().to_string();
    let plant_scenario = workspace_root().join(SCENARIO).display().to_string();
    let config = config(&dir).display().to_string();
    let csv = dir.path().join("daemon.csv");
    let csv_text = csv.display().to_string();
    let _plant = ChildGuard::spawn(
        "plant",
        &bin_dir().join("tdcim-plant-sim"),
        &[
            "serve",
            &plant_scenario,
            "--lockstep",
            "--instance",
            &instance,
        ],
        dir.path(),
    );
    let daemon = ChildGuard::spawn(
        "daemon",
        &bin_dir().join("tdcimd"),
        &[
            "--config",
            &config,
            "--lockstep",
            "--trajectory",
            &scenario,
            "--instance",
            &instance,
            "--telemetry-csv",
            &csv_text,
        ],
        dir.path(),
    );
    let mut client = TestChannel::connect(&instance, &daemon);
    let mut last = client.status();
    let settled = wait_until(Duration::from_secs(30), || {
        last = client.status();
        last.state == STATE_FAULT || (last.state == STATE_READY && last.cycle > 3000)
    });
    assert!(settled, "state {}:\n{}", last.state, daemon.stderr());
    assert_eq!(
        (last.state, last.fault_code),
        (STATE_FAULT, FAULT_BAD_REFERENCE),
        "{}",
        daemon.stderr()
    );
    // The fault reaction is a controlled stop: let it finish (at rest, torque off).
    let csv_rows = || Csv::read(&csv);
    let rows_now = csv_rows().rows.len();
    wait_until(Duration::from_secs(10), || {
        csv_rows().rows.len() > rows_now + 200
    });
    let table = csv_rows();
    let state = table.column("state");
    let fault = table.column("fault_code");
    let mut running_rows = 0;
    let complete = |row: &&Vec<String>| row.len() == table.header.len();
    for (row_idx, row) in table.rows.iter().filter(complete).enumerate() {
        let state_code: u32 = row[state].parse().unwrap();
        for joint in ["shoulder", "elbow"] {
            let q_des: f64 = row[table.column(&format!("q_des_rad_{joint}"))]
                .parse()
                .unwrap_or(f64::NAN);
            let tau: f64 = row[table.column(&format!("tau_nm_{joint}"))]
                .parse()
                .unwrap_or(f64::NAN);
            assert!(
                q_des.is_finite() && tau.is_finite(),
                "row {row_idx} (state {state_code}): {joint} q_des {q_des}, tau {tau}"
            );
        }
        if state_code == STATE_RUNNING {
            running_rows += 1;
        }
        assert_ne!(
            state_code, STATE_READY,
            "row {row_idx}: Ready after the start (trajectory 'done')"
        );
        if state_code == STATE_FAULT {
            assert_eq!(row[fault], FAULT_BAD_REFERENCE.to_string());
        }
    }
    assert_eq!(running_rows, 0, "Running rows with a bad reference");
    // The supervisor thread logs the transition from the event ring, after the status says
    // Fault: wait for the line, do not race it.
    let logged = |log: &str| {
        log.contains("fault bad-reference")
            && log.contains("reference position NaN rad is not finite")
    };
    wait_until(Duration::from_secs(30), || logged(&daemon.stderr()));
    let log = daemon.stderr();
    assert!(logged(&log), "{log}");
    assert!(
        !log.contains("TrajectoryDone") && !log.contains("trajectory done"),
        "{log}"
    );
    // Re-arming holds the measured position: no jump.
    let response = client.request(RequestKind::ResetFault);
    assert!(response.is_accepted(), "{}", response.message());
    let ready = wait_until(Duration::from_secs(10), || {
        client.status().state == STATE_READY
    });
    assert!(ready, "{}", daemon.stderr());
    let rows_now = csv_rows().rows.len();
    wait_until(Duration::from_secs(10), || {
        csv_rows().rows.len() > rows_now + 20
    });
    let table = csv_rows();
    let row = table
        .rows
        .iter()
        .rev()
        .find(|row| row.len() == table.header.len())
        .unwrap();
    for joint in ["shoulder", "elbow"] {
        let q = &row[table.column(&format!("q_rad_{joint}"))];
        let q_des = &row[table.column(&format!("q_des_rad_{joint}"))];
        let q: f64 = q.parse().unwrap();
        let q_des: f64 = q_des.parse().unwrap();
        assert!((q - q_des).abs() < 1e-3, "{joint}: q {q}, q_des {q_des}");
    }
}

/// Runs `tdcim-client --instance INSTANCE ARGS...`: (exit code, stdout, stderr).
fn client_cli(instance: &str, args: &[&str]) -> (i32, String, String) {
    let output = std::process::Command::new(bin_dir().join("tdcim-client"))
        .arg("--instance")
        .arg(instance)
        .args(args)
        .output()
        .unwrap();
    (
        output.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&output.stdout).into_owned(),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}

/// `set-params` with an Mbar beyond twice the joint's smallest configured inertia
/// (`inertia_kg_m2`) is refused before anything reaches the RT thread: exit 2 with the joint,
/// the number, the norm and the bound; the running motion goes on with its parameters (no
/// "parameters applied", still Running, no fault), and a valid Mbar is then applied. A
/// `--trajectory` scenario whose Mbar breaks the range does not start. On main both were
/// accepted (0.07 kg m^2 on an elbow of 0.031: bang-bang torque).
#[test]
fn set_params_beyond_the_inertia_range_is_refused_and_the_motion_runs_on() {
    let dir = TempDir::new("hostile-inertia");
    let instance = instance("hinertia");
    let arm = tdcim_control::trajectory::PlanarArm2 {
        link1_m: 0.35,
        link2_m: 0.2,
    };
    let (q0, _, _) = arm.inverse_kinematics([0.36, 0.2], [0.0; 2], [0.0; 2], 1.0);
    // A slow sine from where the plant starts, long enough never to end during the test.
    let scenario = scenario_with(
        &dir,
        &format!(
            "kind = \"sine\"\noffset_rad = [{:?}, {:?}]\namplitude_rad = [0.02, 0.02]\n\
             frequency_hz = [0.5, 0.5]\nduration_s = 100000.0\n",
            q0[0], q0[1]
        ),
    );
    let config = config(&dir).display().to_string();
    // A scenario with an elbow Mbar beyond the range: the daemon refuses to start.
    let heavy = dir.path().join("heavy.toml");
    let text = std::fs::read_to_string(&scenario).unwrap();
    assert!(text.contains("tdcim = [0.03, 0.0058]"));
    std::fs::write(
        &heavy,
        text.replace("tdcim = [0.03, 0.0058]", "tdcim = [0.03, 0.07]"),
    )
    .unwrap();
    let output = std::process::Command::new(bin_dir().join("tdcimd"))
        .args(["--config", &config, "--lockstep", "--instance", &instance])
        .arg("--trajectory")
        .arg(&heavy)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "tdcimd: error: {}: controller: joint elbow: mbar 0.07 with inertia_kg_m2 [0.031, \
             0.031]: || I - M^-1 Mbar ||_2 = 1.2581 is not below 1",
            heavy.display()
        )),
        "{stderr}"
    );

    let scenario = scenario.display().to_string();
    let plant_scenario = workspace_root().join(SCENARIO).display().to_string();
    let _plant = ChildGuard::spawn(
        "plant",
        &bin_dir().join("tdcim-plant-sim"),
        &[
            "serve",
            &plant_scenario,
            "--lockstep",
            "--instance",
            &instance,
        ],
        dir.path(),
    );
    let daemon = ChildGuard::spawn(
        "daemon",
        &bin_dir().join("tdcimd"),
        &[
            "--config",
            &config,
            "--lockstep",
            "--trajectory",
            &scenario,
            "--instance",
            &instance,
        ],
        dir.path(),
    );
    let mut client = TestChannel::connect(&instance, &daemon);
    let running = wait_until(Duration::from_secs(30), || {
        client.status().state == STATE_RUNNING
    });
    assert!(running, "{}", daemon.stderr());
    let (code, stdout, stderr) = client_cli(&instance, &["set-params", "--mbar", "0.03,0.07"]);
    assert_eq!(code, 2, "stdout: {stdout}\nstderr: {stderr}");
    assert!(
        stderr.contains(
            "joint elbow: mbar 0.07 with inertia_kg_m2 [0.031, 0.031]: || I - M^-1 Mbar ||_2 = \
             1.2581 is not below 1 (the time-delay estimate is not stable for every inertia in \
             the range; bound 0 < mbar < 0.062 = 2 x the smallest inertia)"
        ),
        "{stderr}"
    );
    // The shoulder too, with the other joint fine.
    let (code, _, stderr) = client_cli(&instance, &["set-params", "--mbar", "0.6,0.0058"]);
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains("joint shoulder: mbar 0.6 with inertia_kg_m2 [0.2616, 0.3878]"),
        "{stderr}"
    );
    let status = client.status();
    assert_eq!(
        (status.state, status.fault_code),
        (STATE_RUNNING, 0),
        "{}",
        daemon.stderr()
    );
    assert!(
        !daemon.stderr().contains("controller parameters applied"),
        "{}",
        daemon.stderr()
    );
    // A valid Mbar goes through the same path and is applied.
    let (code, stdout, stderr) = client_cli(&instance, &["set-params", "--mbar", "0.03,0.006"]);
    assert_eq!(code, 0, "stdout: {stdout}\nstderr: {stderr}");
    let applied = wait_until(Duration::from_secs(10), || {
        daemon.stderr().contains("controller parameters applied")
    });
    assert!(applied, "{}", daemon.stderr());
    assert_eq!(client.status().state, STATE_RUNNING, "{}", daemon.stderr());
}
