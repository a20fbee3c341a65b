//! Fault injection with real processes over iceoryx2 (lockstep, so that cycles are exact):
//! plant-sim SIGKILLed and SIGSTOPped, a NaN and a frozen encoder injected by the plant
//! (`serve --inject`), a disturbance beyond the following-error limit, and a client E-stop.
//! For each: the fault code appears within 3 telemetry cycles of the onset (counted in the
//! `--telemetry-csv` rows, not in wall time), the daemon stays alive, its flight-recorder file
//! holds the onset; after ResetFault the daemon is Ready without a jump (q_des = q, zero
//! torque on the re-arming cycle), its `--trajectory` is refused while the arm is away from its
//! start, and after an uploaded move back to the start it runs again.
//!
//! The command path and the outputs: outputs that cannot be written are refused at start
//! (exit 1, the path and the OS error, no motion); a telemetry CSV on a filesystem that fills
//! up is logged when it fails and counted, and status, E-stop and reset keep working; a panic
//! of the gateway (injected, `TDCIMD_TEST_PANIC`) stops the motion and aborts loudly; a second
//! daemon on a taken instance is refused with the holder's pid; a client started at the
//! daemon's `ready` line is served.

#![allow(clippy::unwrap_used)] // Tests may unwrap: a panic is the failure report.

use std::path::{Path, PathBuf};
use std::time::Duration;

use iceoryx2::prelude::*;
use nix::sys::signal::Signal;
use tdcim_shm_types::*;
use tdcim_tests::*;

const SCENARIO: &str = "scenarios/paper-scara-circle.toml";
/// Telemetry flag of a cycle without a fresh sensor frame.
const FLAG_SENSOR_MISS: u64 = 1 << 3;
/// The following-error limit of the test configuration, rad.
const FOLLOWING_ERROR_RAD: f64 = 0.1;
/// The detection bound of the issue, telemetry cycles after the onset.
const MAX_DETECTION_CYCLES: u64 = 3;

static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// The paper config with a 3-cycle sensor-loss limit, a short lockstep wait, a tight
/// following-error limit and the recorder in the test's directory.
fn test_config(dir: &TempDir) -> PathBuf {
    let text = std::fs::read_to_string(workspace_root().join("daemon/config/paper-scara.toml"))
        .expect("read config");
    let text = text.replace(
        "sensor_timeout_cycles = 10",
        "sensor_timeout_cycles = 3\nlockstep_timeout_ms = 500",
    );
    let text = format!(
        "{text}\n[safety]\nfollowing_error_rad = {FOLLOWING_ERROR_RAD}\n\n[recorder]\ndir = \"{}\"\nwindow_s = 2.0\npost_s = 0.2\n",
        dir.path().join("recordings").display()
    );
    let path = dir.path().join("tdcimd.toml");
    std::fs::write(&path, text).expect("write config");
    path
}

struct Rig {
    dir: TempDir,
    instance: String,
    plant: ChildGuard,
    daemon: ChildGuard,
    csv: PathBuf,
    client: TestChannel,
}

fn spawn_plant(dir: &TempDir, instance: &str, inject: &[&str], name: &str) -> ChildGuard {
    let mut args = vec!["serve", SCENARIO, "--lockstep", "--instance", instance];
    for injection in inject {
        args.push("--inject");
        args.push(injection);
    }
    ChildGuard::spawn(name, &bin_dir().join("tdcim-plant-sim"), &args, dir.path())
}

fn start(test: &str, inject: &[&str]) -> Rig {
    let dir = TempDir::new(&format!("faults-{test}"));
    let instance = instance(&format!("f{test}"));
    let config = test_config(&dir).display().to_string();
    let csv = dir.path().join("daemon.csv");
    let csv_text = csv.display().to_string();
    let plant = spawn_plant(&dir, &instance, inject, "plant");
    let daemon = ChildGuard::spawn(
        "daemon",
        &bin_dir().join("tdcimd"),
        &[
            "--config",
            &config,
            "--lockstep",
            "--trajectory",
            SCENARIO,
            "--instance",
            &instance,
            "--telemetry-csv",
            &csv_text,
        ],
        dir.path(),
    );
    let client = TestChannel::connect(&instance, &daemon);
    Rig {
        dir,
        instance,
        plant,
        daemon,
        csv,
        client,
    }
}

/// The recorder file named in the status (the gateway sees the fault a few records after the
/// RT thread), once it is written (renamed from `.tmp`).
fn recorder_file(client: &mut TestChannel, status: &StatusReport, dir: &Path) -> PathBuf {
    let mut path = PathBuf::from(status.recorder_path());
    wait_until(Duration::from_secs(10), || {
        if path.as_os_str().is_empty() {
            path = PathBuf::from(client.status().recorder_path());
        }
        !path.as_os_str().is_empty()
    });
    assert!(
        path.starts_with(dir.join("recordings")),
        "recorder path {path:?}"
    );
    assert!(
        wait_until(Duration::from_secs(10), || path.exists()),
        "{} was not written",
        path.display()
    );
    path
}

struct Outcome {
    fault_cycle: u64,
    onset_cycle: u64,
}

/// Ends both processes (SIGTERM; the plant may be gone) and reads the daemon's CSV.
fn finish(rig: &mut Rig) -> Csv {
    rig.daemon.signal(Signal::SIGTERM);
    let status = rig.daemon.wait_timeout(Duration::from_secs(10));
    assert!(
        status.is_some_and(|status| status.success()),
        "the daemon did not exit cleanly: {status:?}\n{}",
        rig.daemon.stderr()
    );
    rig.plant.signal(Signal::SIGTERM);
    let _ = rig.plant.wait_timeout(Duration::from_secs(5));
    Csv::read(&rig.csv)
}

fn column_u64(csv: &Csv, row: &[String], name: &str) -> u64 {
    row[csv.column(name)].parse::<f64>().unwrap_or(f64::NAN) as u64
}

/// The fault row (first row in Fault) and the onset row chosen by `onset`.
fn outcome(csv: &Csv, fault_code: u32, onset: impl Fn(&Csv, &[String]) -> bool) -> Outcome {
    let state = csv.column("state");
    let fault_idx = csv
        .rows
        .iter()
        .position(|row| row[state] == "4")
        .expect("no fault row");
    let fault_row = &csv.rows[fault_idx];
    assert_eq!(
        column_u64(csv, fault_row, "fault_code"),
        u64::from(fault_code),
        "fault code"
    );
    let onset_row = csv.rows[..=fault_idx]
        .iter()
        .find(|row| onset(csv, row))
        .expect("no onset row before the fault");
    Outcome {
        fault_cycle: column_u64(csv, fault_row, "cycle"),
        onset_cycle: column_u64(csv, onset_row, "cycle"),
    }
}

/// The re-arming cycle is bumpless, and the trajectory ran again after it.
fn check_rearm_and_rerun(csv: &Csv) {
    let state = csv.column("state");
    let fault_idx = csv.rows.iter().position(|row| row[state] == "4").unwrap();
    let reset_idx = fault_idx
        + csv.rows[fault_idx..]
            .iter()
            .position(|row| row[state] == "1")
            .expect("never Ready after the fault");
    let reset_row = &csv.rows[reset_idx];
    for joint in ["shoulder", "elbow"] {
        let q: f64 = reset_row[csv.column(&format!("q_rad_{joint}"))]
            .parse()
            .unwrap();
        let q_des: f64 = reset_row[csv.column(&format!("q_des_rad_{joint}"))]
            .parse()
            .unwrap();
        let tau: f64 = reset_row[csv.column(&format!("tau_nm_{joint}"))]
            .parse()
            .unwrap();
        assert_eq!(q_des.to_bits(), q.to_bits(), "{joint}: reference jumped");
        assert_eq!(tau, 0.0, "{joint}: torque jumped on re-arming");
    }
    let n_running = csv.rows[reset_idx..]
        .iter()
        .filter(|row| row[state] == "2")
        .count();
    assert!(
        n_running > 100,
        "only {n_running} running cycles after reset"
    );
    assert!(
        !csv.rows[reset_idx..].iter().any(|row| row[state] == "4"),
        "faulted again after reset"
    );
}

/// The recorder file holds the onset cycle.
fn check_recording(path: &Path, onset_cycle: u64) {
    let recording = Csv::read(path);
    assert!(recording.header[0] == "t_s" && recording.header.contains(&"chatter_rms_nm".into()));
    let cycle = recording.column("cycle");
    assert!(
        recording
            .rows
            .iter()
            .any(|row| row[cycle].parse::<u64>().ok() == Some(onset_cycle)),
        "{} does not hold the onset cycle {onset_cycle}",
        path.display()
    );
}

fn reset_and_restart(rig: &mut Rig) {
    // The RT thread takes ResetFault only in a cycle with a valid fresh frame: retry.
    let reset = wait_until(Duration::from_secs(15), || {
        if rig.client.status().state == STATE_READY {
            return true;
        }
        let _ = rig.client.request(RequestKind::ResetFault);
        wait_until(Duration::from_millis(500), || {
            rig.client.status().state == STATE_READY
        })
    });
    assert!(reset, "ResetFault refused:\n{}", rig.daemon.stderr());
    // The arm holds where the fault left it, away from the circle's start: Start of the
    // `--trajectory` is refused until a move brings it back (the reference never jumps).
    let held = held_position(&rig.instance);
    let circle_start = trajectory_start();
    let response = rig.client.start(1);
    let distance = (0..2)
        .map(|joint| (held[joint] - circle_start[joint]).abs())
        .fold(0.0, f64::max);
    if distance > START_TOLERANCE_RAD {
        assert!(
            !response.is_accepted(),
            "Start {distance} rad away accepted"
        );
        assert!(response.message().contains("move there first"));
        let duration_s = (4.0 * distance).max(1.0);
        let response = rig
            .client
            .upload(2, &p2p_points(held, circle_start, duration_s, 100.0), 0);
        assert!(response.is_accepted(), "move back: {}", response.message());
        let response = rig.client.start(2);
        assert!(response.is_accepted(), "move back: {}", response.message());
        let back = wait_until(Duration::from_secs(30), || {
            let status = rig.client.status();
            status.state == STATE_READY && status.trajectory_id == 2 || status.state == STATE_FAULT
        });
        assert!(
            back && rig.client.status().state == STATE_READY,
            "the move back did not end:\n{}",
            rig.daemon.stderr()
        );
    } else {
        // Close enough already (the SIGKILL/SIGSTOP cases hold the start): it was accepted.
        assert!(response.is_accepted(), "Start: {}", response.message());
    }
    let response = if distance > START_TOLERANCE_RAD {
        rig.client.start(1)
    } else {
        response
    };
    assert!(response.is_accepted(), "Start: {}", response.message());
    let start_cycle = response.status.cycle;
    let mut last = StatusReport::zeroed();
    let ran = wait_until(Duration::from_secs(15), || {
        last = rig.client.status();
        last.state == STATE_RUNNING
            || last.state == STATE_READY && last.cycle > start_cycle + 4_000
            || last.state == STATE_FAULT
    });
    assert!(
        ran && last.state != STATE_FAULT,
        "after Start: state {} fault {}:\n{}",
        state_name(last.state),
        fault_name(last.fault_code),
        rig.daemon.stderr()
    );
    // Let a part of the lap run (counted in cycles: a loaded machine slows lockstep down).
    wait_until(Duration::from_secs(15), || {
        rig.client.status().cycle > start_cycle + 500
    });
}

/// `trajectory.start_tolerance_rad` (the default).
const START_TOLERANCE_RAD: f64 = 0.01;

/// Where the scenario's circle starts.
fn trajectory_start() -> [f64; 2] {
    let scenario =
        tdcimd::scenario::ScenarioTrajectory::load(&workspace_root().join(SCENARIO)).unwrap();
    let mut first = tdcim_control::trajectory::ReferenceSample::ZERO;
    scenario.trajectory.sample(0.0, &mut first);
    [first.q_rad[0], first.q_rad[1]]
}

/// The position the daemon holds (`q_des` of its newest telemetry frame).
fn held_position(instance: &str) -> [f64; 2] {
    let node = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .unwrap();
    let name = service_name(instance, TELEMETRY_SERVICE).unwrap();
    let name: ServiceName = name.as_str().try_into().unwrap();
    let service = node
        .service_builder(&name)
        .publish_subscribe::<TelemetryFrame>()
        .open()
        .unwrap();
    let subscriber = service.subscriber_builder().create().unwrap();
    let mut newest = None;
    let mut n_frames = 0;
    wait_until(Duration::from_secs(10), || {
        while let Ok(Some(sample)) = subscriber.receive() {
            newest = Some(*sample.payload());
            n_frames += 1;
        }
        n_frames > 10
    });
    let frame = newest.expect("no telemetry");
    assert_eq!(frame.state, STATE_READY, "not holding");
    [frame.q_des_rad[0], frame.q_des_rad[1]]
}

/// Rest-to-rest quintic from `from` to `to` over `duration_s`, `rate_hz` knots.
fn p2p_points(from: [f64; 2], to: [f64; 2], duration_s: f64, rate_hz: f64) -> Vec<TrajPoint> {
    let n = (duration_s * rate_hz).round() as usize;
    (0..=n)
        .map(|idx| {
            let s = idx as f64 / n as f64;
            let shape = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
            let rate = 30.0 * s * s * (1.0 - s) * (1.0 - s) / duration_s;
            let mut point = TrajPoint::zeroed();
            point.t_s = s * duration_s;
            for joint in 0..2 {
                point.q_rad[joint] = from[joint] + (to[joint] - from[joint]) * shape;
                point.qd_rad_s[joint] = (to[joint] - from[joint]) * rate;
            }
            point.flags = POINT_FLAG_HAS_VELOCITY;
            point
        })
        .collect()
}

fn report(what: &str, outcome: &Outcome) {
    let cycles = outcome.fault_cycle - outcome.onset_cycle;
    println!(
        "{what}: onset cycle {}, fault cycle {} ({cycles} cycles)",
        outcome.onset_cycle, outcome.fault_cycle
    );
    assert!(
        cycles <= MAX_DETECTION_CYCLES,
        "{what}: detected {cycles} cycles after the onset"
    );
}

/// The sensor-loss onset: the first cycle of the streak of misses that ends in the fault.
fn miss_streak_outcome(csv: &Csv) -> Outcome {
    let state = csv.column("state");
    let fault_idx = csv.rows.iter().position(|row| row[state] == "4").unwrap();
    assert_eq!(
        column_u64(csv, &csv.rows[fault_idx], "fault_code"),
        u64::from(FAULT_SENSOR_STALE)
    );
    let mut onset_idx = fault_idx;
    while onset_idx > 0
        && column_u64(csv, &csv.rows[onset_idx - 1], "flags") & FLAG_SENSOR_MISS != 0
    {
        onset_idx -= 1;
    }
    Outcome {
        fault_cycle: column_u64(csv, &csv.rows[fault_idx], "cycle"),
        onset_cycle: column_u64(csv, &csv.rows[onset_idx], "cycle"),
    }
}

#[test]
fn plant_injects_nan() {
    let _serial = serial();
    let mut rig = start("nan", &["nan-at-cycle=1200"]);
    let status = rig
        .client
        .wait_state(STATE_FAULT, Some(FAULT_NON_FINITE), "NaN");
    let recording = recorder_file(&mut rig.client, &status, rig.dir.path());
    assert!(rig.daemon.is_running());
    reset_and_restart(&mut rig);
    let csv = finish(&mut rig);
    let outcome = outcome(&csv, FAULT_NON_FINITE, |csv, row| {
        column_u64(csv, row, "sensor_seq") >= 1200
    });
    report("NaN sensing", &outcome);
    check_recording(&recording, outcome.onset_cycle);
    check_rearm_and_rerun(&csv);
    // Torque off at once: the fault cycle sends zero torque.
    let state = csv.column("state");
    let fault_row = csv.rows.iter().find(|row| row[state] == "4").unwrap();
    assert_eq!(fault_row[csv.column("tau_nm_shoulder")], "0");
}

#[test]
fn plant_freezes_the_encoder() {
    let _serial = serial();
    let mut rig = start("freeze", &["freeze-encoder-at=1500+100"]);
    let status = rig
        .client
        .wait_state(STATE_FAULT, Some(FAULT_ENCODER_FROZEN), "frozen encoder");
    let recording = recorder_file(&mut rig.client, &status, rig.dir.path());
    assert!(rig.daemon.is_running());
    reset_and_restart(&mut rig);
    let csv = finish(&mut rig);
    let outcome = outcome(&csv, FAULT_ENCODER_FROZEN, |csv, row| {
        column_u64(csv, row, "sensor_seq") >= 1500
    });
    report("frozen encoder", &outcome);
    check_recording(&recording, outcome.onset_cycle);
    check_rearm_and_rerun(&csv);
}

#[test]
fn disturbance_beyond_the_following_error_limit() {
    let _serial = serial();
    let mut rig = start("disturbance", &["disturbance-nm=0:28@1500+150"]);
    let status = rig
        .client
        .wait_state(STATE_FAULT, Some(FAULT_FOLLOWING_ERROR), "following error");
    let recording = recorder_file(&mut rig.client, &status, rig.dir.path());
    assert!(rig.daemon.is_running());
    // The controlled stop runs, then torque off (the default).
    let stopped = wait_until(Duration::from_secs(10), || {
        rig.daemon.stderr().contains("fault reaction: stop at rest")
    });
    assert!(stopped, "no end of the stop:\n{}", rig.daemon.stderr());
    // The push (150 cycles; a longer one carries the torque-off arm past its soft limits)
    // left the arm away from the circle's start: reset and move back before the circle runs
    // again.
    reset_and_restart(&mut rig);
    let csv = finish(&mut rig);
    // Onset: the first cycle whose following error exceeds the limit.
    let outcome = outcome(&csv, FAULT_FOLLOWING_ERROR, |csv, row| {
        let e: f64 = row[csv.column("e_rad_shoulder")].parse().unwrap_or(0.0);
        e.abs() > FOLLOWING_ERROR_RAD
    });
    let disturbance = outcome_cycle_of_seq(&csv, 1500);
    println!(
        "disturbance: pushed from cycle {disturbance}, error beyond the limit {} cycles later",
        outcome.onset_cycle - disturbance
    );
    report("following error", &outcome);
    check_recording(&recording, outcome.onset_cycle);
    check_rearm_and_rerun(&csv);
    // While the stop ran (sensing valid), torque stayed on: the fault cycle's torque is not 0.
    let state = csv.column("state");
    let in_fault: Vec<&Vec<String>> = csv.rows.iter().filter(|row| row[state] == "4").collect();
    assert!(
        in_fault[1][csv.column("tau_nm_shoulder")] != "0",
        "no controlled stop"
    );
}

/// The cycle numbers of the daemon's log lines that contain `what` (ANSI colours removed).
fn logged_cycles(stderr: &str, what: &str) -> Vec<u64> {
    stderr
        .lines()
        .filter(|line| line.contains(what))
        .filter_map(|line| {
            let mut plain = String::new();
            let mut in_escape = false;
            for c in line.chars() {
                match (in_escape, c) {
                    (false, '\u{1b}') => in_escape = true,
                    (true, 'm') => in_escape = false,
                    (true, _) => {}
                    (false, c) => plain.push(c),
                }
            }
            let (_, after) = plain.rsplit_once("cycle=")?;
            after
                .split(|c: char| !c.is_ascii_digit())
                .next()?
                .parse()
                .ok()
        })
        .collect()
}

/// A colleague's report: a 28 Nm push (torque limit 20 Nm) held for 500 cycles carried the
/// shoulder past its ±2.5 rad soft limit, and the fault's stop said "stop at rest" when its
/// plan ended, with the arm still at 7 rad/s. A stop is at rest only when the measured
/// velocities are; a soft limit crossed during the stop cuts the torque.
#[test]
fn a_long_push_is_never_declared_at_rest_while_the_arm_moves() {
    let _serial = serial();
    let mut rig = start("long-push", &["disturbance-nm=0:28@1500+500"]);
    rig.client
        .wait_state(STATE_FAULT, Some(FAULT_FOLLOWING_ERROR), "following error");
    // The reaction ends: at rest, or torque off (escalated: soft limit or stop timeout).
    let ended = wait_until(Duration::from_secs(15), || {
        let stderr = rig.daemon.stderr();
        stderr.contains("fault reaction: stop at rest")
            || stderr.contains("during the fault reaction")
    });
    assert!(
        ended,
        "the fault stop never ended:\n{}",
        rig.daemon.stderr()
    );
    // Let the push end and the arm settle or coast, then stop the processes.
    let cycle_now = rig.client.status().cycle;
    wait_until(Duration::from_secs(10), || {
        rig.client.status().cycle > cycle_now + 1_000
    });
    assert!(rig.daemon.is_running(), "{}", rig.daemon.stderr());
    let stderr = rig.daemon.stderr();
    let csv = finish(&mut rig);
    let (cycle, state) = (csv.column("cycle"), csv.column("state"));
    let (qd0, qd1) = (
        csv.column("qd_rad_s_shoulder"),
        csv.column("qd_rad_s_elbow"),
    );
    let (q0, tau0) = (csv.column("q_rad_shoulder"), csv.column("tau_nm_shoulder"));
    let value = |row: &Vec<String>, column: usize| row[column].parse::<f64>().unwrap();
    let row_of = |at: u64| {
        csv.rows
            .iter()
            .find(|row| row[cycle].parse::<u64>().ok() == Some(at))
            .unwrap_or_else(|| panic!("no row of cycle {at}"))
    };
    let fault_row = csv.rows.iter().position(|row| row[state] == "4").unwrap();
    let peak_q = csv.rows[fault_row..]
        .iter()
        .map(|row| value(row, q0).abs())
        .fold(0.0, f64::max);
    let at_rest = logged_cycles(&stderr, "stop at rest");
    let escalated = logged_cycles(&stderr, "during the fault reaction");
    println!(
        "long push: fault at cycle {}, peak |q_shoulder| {peak_q:.3} rad in Fault, \
         at rest at {at_rest:?}, escalated at {escalated:?}",
        csv.rows[fault_row][cycle]
    );
    for &rest_cycle in &at_rest {
        let row = row_of(rest_cycle);
        let (v0, v1) = (value(row, qd0), value(row, qd1));
        assert!(
            v0.abs() < 0.01 && v1.abs() < 0.01,
            "\"stop at rest\" at cycle {rest_cycle} with qd = [{v0}, {v1}] rad/s"
        );
    }
    // Not at rest (the push outlasts the stop plan, the torque limit is below the push): the
    // reaction ends in torque off, a soft limit or the stop timeout named, zero torque from
    // that cycle on. (Measured: the shoulder peaks at 2.494 rad, just inside the limit, then
    // is still at 0.31 rad/s 1 s after the plan ended: stop timeout.)
    if at_rest.is_empty() {
        let off_cycle = *escalated
            .first()
            .unwrap_or_else(|| panic!("neither at rest nor torque off:\n{stderr}"));
        assert!(
            stderr.contains("outside its soft limits") || stderr.contains("not at rest"),
            "{stderr}"
        );
        let off_row = csv
            .rows
            .iter()
            .position(|row| row[cycle].parse::<u64>().ok() == Some(off_cycle))
            .unwrap();
        assert!(
            csv.rows[off_row..]
                .iter()
                .all(|row| row[state] == "4" && value(row, tau0) == 0.0),
            "torque after the escalation at cycle {off_cycle}"
        );
    }
}

fn outcome_cycle_of_seq(csv: &Csv, seq: u64) -> u64 {
    let row = csv
        .rows
        .iter()
        .find(|row| column_u64(csv, row, "sensor_seq") >= seq)
        .unwrap();
    column_u64(csv, row, "cycle")
}

#[test]
fn client_estop() {
    let _serial = serial();
    let mut rig = start("estop", &[]);
    rig.client.wait_armed();
    let response = rig.client.request(RequestKind::EStop);
    assert!(response.is_accepted());
    let requested_at = response.status.cycle;
    let status = rig
        .client
        .wait_state(STATE_FAULT, Some(FAULT_ESTOP), "E-stop");
    let recording = recorder_file(&mut rig.client, &status, rig.dir.path());
    reset_and_restart(&mut rig);
    let csv = finish(&mut rig);
    let outcome = outcome(&csv, FAULT_ESTOP, |csv, row| {
        column_u64(csv, row, "cycle") >= requested_at
    });
    report("client E-stop", &outcome);
    check_recording(&recording, outcome.onset_cycle);
    check_rearm_and_rerun(&csv);
}

#[test]
fn plant_stopped_with_sigstop() {
    let _serial = serial();
    let mut rig = start("sigstop", &[]);
    rig.client.wait_armed();
    rig.plant.signal(Signal::SIGSTOP);
    let status = rig
        .client
        .wait_state(STATE_FAULT, Some(FAULT_SENSOR_STALE), "SIGSTOP");
    let recording = recorder_file(&mut rig.client, &status, rig.dir.path());
    assert!(rig.daemon.is_running());
    rig.plant.signal(Signal::SIGCONT);
    reset_and_restart(&mut rig);
    let csv = finish(&mut rig);
    let outcome = miss_streak_outcome(&csv);
    report("plant SIGSTOP", &outcome);
    check_recording(&recording, outcome.onset_cycle);
    check_rearm_and_rerun(&csv);
}

#[test]
fn plant_killed_with_sigkill() {
    let _serial = serial();
    let mut rig = start("sigkill", &[]);
    rig.client.wait_armed();
    rig.plant.signal(Signal::SIGKILL);
    assert!(rig.plant.wait_timeout(Duration::from_secs(5)).is_some());
    let status = rig
        .client
        .wait_state(STATE_FAULT, Some(FAULT_SENSOR_STALE), "SIGKILL");
    let recording = recorder_file(&mut rig.client, &status, rig.dir.path());
    assert!(rig.daemon.is_running());
    // A new plant takes over; reset and run again.
    rig.plant = spawn_plant(&rig.dir, &rig.instance, &[], "plant2");
    reset_and_restart(&mut rig);
    let csv = finish(&mut rig);
    let outcome = miss_streak_outcome(&csv);
    report("plant SIGKILL", &outcome);
    check_recording(&recording, outcome.onset_cycle);
    check_rearm_and_rerun(&csv);
}

#[test]
fn dump_request_writes_the_window() {
    let _serial = serial();
    let mut rig = start("dump", &[]);
    rig.client.wait_armed();
    let response = rig.client.request(RequestKind::Dump);
    assert!(response.is_accepted(), "{}", response.message());
    let path = recorder_file(&mut rig.client, &response.status, rig.dir.path());
    assert!(response.message().contains(path.to_str().unwrap()));
    let recording = Csv::read(&path);
    assert!(recording.rows.len() > 100, "{} rows", recording.rows.len());
    let _ = finish(&mut rig);
}

/// A ResetFault sent while no sensor frame arrives (plant stopped) is kept until the next
/// fresh frame instead of being dropped: one request, then the plant resumes, and the daemon
/// re-arms without a second request.
#[test]
fn reset_fault_waits_for_the_next_fresh_frame() {
    let _serial = serial();
    let mut rig = start("resetwait", &[]);
    rig.client.wait_armed();
    rig.plant.signal(Signal::SIGSTOP);
    rig.client
        .wait_state(STATE_FAULT, Some(FAULT_SENSOR_STALE), "SIGSTOP");
    let response = rig.client.request(RequestKind::ResetFault);
    assert!(response.is_accepted(), "{}", response.message());
    let at = response.status.cycle;
    // A couple of cycles without frames pass (lockstep waits 0.5 s for each), well within the
    // bound of 100.
    wait_until(Duration::from_secs(5), || {
        rig.client.status().cycle >= at + 2
    });
    assert_eq!(rig.client.status().state, STATE_FAULT);
    rig.plant.signal(Signal::SIGCONT);
    let status = rig
        .client
        .wait_state(STATE_READY, None, "the reset kept until a fresh frame");
    assert_eq!(status.fault_code, FAULT_NONE);
    let stderr = rig.daemon.stderr();
    assert!(
        stderr.matches("request ResetFault").count() == 0,
        "the reset was dropped:\n{stderr}"
    );
    let _ = finish(&mut rig);
}

/// Starts a lockstep daemon running the scenario (`--no-autostart`: it waits in Ready) with
/// `extra` arguments and `env`.
fn spawn_daemon(
    dir: &TempDir,
    instance: &str,
    config: &Path,
    extra: &[&str],
    env: &[(&str, &str)],
    name: &str,
) -> ChildGuard {
    let config = config.display().to_string();
    let mut args = vec![
        "--config",
        &config,
        "--lockstep",
        "--trajectory",
        SCENARIO,
        "--instance",
        instance,
    ];
    args.extend_from_slice(extra);
    ChildGuard::spawn_env(name, &bin_dir().join("tdcimd"), &args, dir.path(), env)
}

/// Waits (bounded) until the daemon exits; its exit status.
fn exit_of(daemon: &mut ChildGuard) -> std::process::ExitStatus {
    daemon
        .wait_timeout(Duration::from_secs(30))
        .unwrap_or_else(|| panic!("{} still runs:\n{}", daemon.name(), daemon.stderr()))
}

#[test]
fn outputs_that_cannot_be_written_are_refused_before_any_motion() {
    let _serial = serial();
    let dir = TempDir::new("faults-outputs");
    let instance = instance("foutputs");
    let config = test_config(&dir);
    let _plant = spawn_plant(&dir, &instance, &[], "plant");

    // A telemetry CSV in a directory that does not exist.
    let csv = dir.path().join("missing").join("daemon.csv");
    let csv_text = csv.display().to_string();
    let mut daemon = spawn_daemon(
        &dir,
        &instance,
        &config,
        &["--telemetry-csv", &csv_text],
        &[],
        "daemon-csv",
    );
    let status = exit_of(&mut daemon);
    let stderr = daemon.stderr();
    assert_eq!(status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "tdcimd: error: --telemetry-csv {csv_text}: cannot create: No such file or directory \
             (os error 2)"
        )),
        "{stderr}"
    );
    assert!(!stderr.contains("Init -> Ready"), "it ran:\n{stderr}");
    assert!(
        !stderr.contains("running trajectory"),
        "it moved:\n{stderr}"
    );

    // A recorder directory that cannot be created (its parent is a file).
    let blocker = dir.path().join("a-file");
    std::fs::write(&blocker, "not a directory\n").unwrap();
    let recordings = blocker.join("recordings");
    let text = std::fs::read_to_string(&config).unwrap().replace(
        &dir.path().join("recordings").display().to_string(),
        &recordings.display().to_string(),
    );
    let blocked_config = dir.path().join("blocked.toml");
    std::fs::write(&blocked_config, text).unwrap();
    let mut daemon = spawn_daemon(&dir, &instance, &blocked_config, &[], &[], "daemon-rec");
    let status = exit_of(&mut daemon);
    let stderr = daemon.stderr();
    assert_eq!(status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "tdcimd: error: recorder.dir {}: cannot create it: Not a directory (os error 20)",
            recordings.display()
        )),
        "{stderr}"
    );
    assert!(!stderr.contains("Init -> Ready"), "it ran:\n{stderr}");
}

/// A tmpfs of `size` mounted at `path` (needs root), unmounted on drop.
struct Tmpfs {
    path: PathBuf,
}

impl Tmpfs {
    fn mount(path: &Path, size: &str) -> Option<Tmpfs> {
        if !nix::unistd::Uid::effective().is_root() {
            return None;
        }
        std::fs::create_dir_all(path).unwrap();
        let status = std::process::Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(path)
            .status()
            .unwrap();
        status.success().then(|| Tmpfs {
            path: path.to_path_buf(),
        })
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount")
            .arg("-l")
            .arg(&self.path)
            .status();
    }
}

#[test]
fn a_full_disk_under_the_telemetry_csv_is_logged_and_the_command_path_stays() {
    let _serial = serial();
    let dir = TempDir::new("faults-fullcsv");
    let Some(small) = Tmpfs::mount(&dir.path().join("small"), "64k") else {
        println!("skipped: mounting a tmpfs needs root");
        return;
    };
    let instance = instance("ffullcsv");
    let config = test_config(&dir);
    let mut plant = spawn_plant(&dir, &instance, &[], "plant");
    let csv = small.path.join("daemon.csv");
    let csv_text = csv.display().to_string();
    let mut daemon = spawn_daemon(
        &dir,
        &instance,
        &config,
        &["--telemetry-csv", &csv_text],
        &[],
        "daemon",
    );
    let mut client = TestChannel::connect(&instance, &daemon);
    client.wait_armed();
    // Lockstep writes a few thousand rows a second: 64 KiB fill within a second.
    let failure =
        format!("telemetry CSV {csv_text}: write failed (No space left on device (os error 28))");
    assert!(
        wait_until(Duration::from_secs(30), || daemon
            .stderr()
            .contains(&failure)),
        "no failure logged while it runs:\n{}",
        daemon.stderr()
    );
    // The command path is intact: status (which counts the loss), E-stop, reset.
    let status = client.status();
    assert!(
        status.state == STATE_READY || status.state == STATE_RUNNING,
        "state {}",
        state_name(status.state)
    );
    assert!(
        status.csv_rows_lost > 0,
        "the loss is not counted in status"
    );
    assert_eq!(status.recorder_failures, 0);
    let response = client.request(RequestKind::EStop);
    assert!(response.is_accepted(), "{}", response.message());
    client.wait_state(STATE_FAULT, Some(FAULT_ESTOP), "E-stop");
    let response = client.request(RequestKind::ResetFault);
    assert!(response.is_accepted(), "{}", response.message());
    client.wait_state(STATE_READY, None, "reset");
    assert!(daemon.is_running());
    // The rows lost make the exit non-zero, with the count.
    daemon.signal(Signal::SIGTERM);
    let exit = exit_of(&mut daemon);
    let stderr = daemon.stderr();
    assert_eq!(exit.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "tdcimd: error: gateway: telemetry CSV {csv_text}: "
        )),
        "{stderr}"
    );
    assert!(
        stderr.contains(" rows lost (first error: No space left on device"),
        "{stderr}"
    );
    // The file ends at a row boundary and every row is whole.
    let bytes = std::fs::read(&csv).unwrap();
    assert_eq!(bytes.last(), Some(&b'\n'), "the file ends mid-row");
    let text = String::from_utf8(bytes).unwrap();
    let mut lines = text.lines();
    let n_columns = lines.next().unwrap().split(',').count();
    let mut n_rows = 0;
    for line in lines {
        assert_eq!(line.split(',').count(), n_columns, "a cut row: {line}");
        n_rows += 1;
    }
    assert!(n_rows > 10, "{n_rows} rows");
    plant.signal(Signal::SIGTERM);
    let _ = plant.wait_timeout(Duration::from_secs(5));
}

#[test]
fn a_gateway_panic_stops_the_motion_and_ends_the_daemon_loudly() {
    let _serial = serial();
    let dir = TempDir::new("faults-panic");
    let instance = instance("fpanic");
    let config = test_config(&dir);
    let _plant = spawn_plant(&dir, &instance, &[], "plant");
    let mut daemon = spawn_daemon(
        &dir,
        &instance,
        &config,
        &["--no-autostart"],
        &[("TDCIMD_TEST_PANIC", "dump")],
        "daemon",
    );
    let mut client = TestChannel::connect(&instance, &daemon);
    client.wait_state(STATE_READY, None, "armed");
    let response = client.start(1);
    assert!(response.is_accepted(), "{}", response.message());
    // The gateway panics on this request: no answer comes.
    let request = ClientRequest::new(RequestKind::Dump, 999, 0);
    let _pending = client.0.send(request).unwrap();
    let exit = exit_of(&mut daemon);
    let stderr = daemon.stderr();
    assert!(!exit.success(), "{exit:?}\n{stderr}");
    assert_eq!(
        std::os::unix::process::ExitStatusExt::signal(&exit),
        Some(Signal::SIGABRT as i32),
        "{stderr}"
    );
    let panicked = stderr
        .find("thread tdcimd-gateway panicked (")
        .unwrap_or_else(|| panic!("the thread and cause are not logged:\n{stderr}"));
    assert!(
        stderr[panicked..].contains(
            "TDCIMD_TEST_PANIC: injected panic on a dump request): controlled stop, then torque \
             off, then abort"
        ),
        "{stderr}"
    );
    let ended = stderr
        .find("loop ended: torque off")
        .unwrap_or_else(|| panic!("the loop did not end with torque off:\n{stderr}"));
    let stopped = stderr
        .find("thread tdcimd-gateway panicked: the loop has stopped, torque off; aborting")
        .unwrap_or_else(|| panic!("no confirmation before the abort:\n{stderr}"));
    // (The supervisor logs the loop's end; the hook sees it on its own: either line first.)
    assert!(panicked < ended && panicked < stopped, "{stderr}");
}

#[test]
fn a_second_daemon_on_a_taken_instance_is_refused_with_the_holders_pid() {
    let _serial = serial();
    let dir = TempDir::new("faults-twice");
    let instance = instance("ftwice");
    let config = test_config(&dir);
    let _plant = spawn_plant(&dir, &instance, &[], "plant");
    let csv = dir.path().join("daemon.csv");
    let csv_text = csv.display().to_string();
    let mut first = spawn_daemon(
        &dir,
        &instance,
        &config,
        &["--telemetry-csv", &csv_text],
        &[],
        "first",
    );
    let mut client = TestChannel::connect(&instance, &first);
    client.wait_armed();
    let mut counter = LineCounter::new(&csv);
    assert!(wait_until(Duration::from_secs(10), || counter.count() > 1));
    let rows_before = count_lines(&csv);
    let mut second = spawn_daemon(
        &dir,
        &instance,
        &config,
        &["--telemetry-csv", &csv_text],
        &[],
        "second",
    );
    let exit = exit_of(&mut second);
    let stderr = second.stderr();
    assert_eq!(exit.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "tdcimd: error: instance `{instance}` is taken by pid {} (it holds ",
            first.pid()
        )),
        "{stderr}"
    );
    // The first one serves on, its CSV untouched (not truncated by the second).
    assert!(first.is_running(), "{}", first.stderr());
    let status = client.status();
    assert!(status.state == STATE_READY || status.state == STATE_RUNNING);
    assert!(
        count_lines(&csv) >= rows_before,
        "the second daemon truncated the CSV"
    );
}

#[test]
fn a_client_started_at_the_ready_line_is_served() {
    let _serial = serial();
    let dir = TempDir::new("faults-ready");
    let instance = instance("fready");
    let config = test_config(&dir);
    let _plant = spawn_plant(&dir, &instance, &[], "plant");
    let daemon = spawn_daemon(&dir, &instance, &config, &["--no-autostart"], &[], "daemon");
    assert!(
        wait_until(Duration::from_secs(30), || daemon
            .stderr()
            .contains("ready: ")),
        "no ready line:\n{}",
        daemon.stderr()
    );
    let output = std::process::Command::new(bin_dir().join("tdcim-client"))
        .args(["status", "--instance", &instance, "--timeout-ms", "30000"])
        .current_dir(workspace_root())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "{:?}: {stdout}{}",
        output.status,
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(stdout.starts_with("state ready"), "{stdout}");
    let stderr = daemon.stderr();
    let serving = stderr.find("serving `").expect("no serving line");
    let ready = stderr.find("ready: ").unwrap();
    assert!(serving < ready, "{stderr}");
}

/// Runs a daemon (`lockstep` or real time, no trajectory) against a plant serving `scenario`
/// (`plant_lockstep` or real time) and returns the daemon's exit code and stderr.
fn mismatched(
    test: &str,
    scenario: &str,
    plant_lockstep: bool,
    lockstep: bool,
) -> (Option<i32>, String, String) {
    let dir = TempDir::new(&format!("faults-{test}"));
    let instance = instance(test);
    let config = test_config(&dir).display().to_string();
    let mut plant_args = vec!["serve", scenario, "--instance", &instance];
    if plant_lockstep {
        plant_args.push("--lockstep");
    }
    let _plant = ChildGuard::spawn(
        "plant",
        &bin_dir().join("tdcim-plant-sim"),
        &plant_args,
        dir.path(),
    );
    let mut args = vec!["--config", &config, "--instance", &instance];
    if lockstep {
        args.push("--lockstep");
    }
    let mut daemon = ChildGuard::spawn("daemon", &bin_dir().join("tdcimd"), &args, dir.path());
    let exit = exit_of(&mut daemon);
    let stderr = daemon.stderr();
    assert!(!stderr.contains("Init -> Ready"), "it ran:\n{stderr}");
    (exit.code(), stderr, instance)
}

#[test]
fn a_plant_of_another_mode_or_joint_count_is_refused() {
    let _serial = serial();
    let (code, stderr, instance) = mismatched("fmode1", SCENARIO, false, true);
    assert_eq!(code, Some(1), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "tdcimd: error: the plant on instance `{instance}` runs real-time, this tdcimd \
             lockstep (started with --lockstep): start both with --lockstep or neither; the \
             plant was started without it"
        )),
        "{stderr}"
    );
    let (code, stderr, instance) = mismatched("fmode2", SCENARIO, true, false);
    assert_eq!(code, Some(1), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "tdcimd: error: the plant on instance `{instance}` runs lockstep, this tdcimd \
             real-time (started without --lockstep): start both with --lockstep or neither; the \
             plant was started with it"
        )),
        "{stderr}"
    );
    let (code, stderr, instance) =
        mismatched("fjoints", "scenarios/paper-1dof-coulomb.toml", true, true);
    assert_eq!(code, Some(1), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "tdcimd: error: the plant on instance `{instance}` has 1 joints, the configuration \
             2 (shoulder, elbow): refusing to run against it"
        )),
        "{stderr}"
    );
}

#[test]
fn a_dump_that_cannot_be_written_is_an_error_and_leaves_nothing() {
    let _serial = serial();
    let dir = TempDir::new("faults-fulldump");
    // Room for the start-up probe, not for a 2 s window of rows.
    let Some(small) = Tmpfs::mount(&dir.path().join("small"), "16k") else {
        println!("skipped: mounting a tmpfs needs root");
        return;
    };
    let instance = instance("ffulldump");
    let recordings = small.path.join("recordings");
    let text = std::fs::read_to_string(test_config(&dir)).unwrap().replace(
        &dir.path().join("recordings").display().to_string(),
        &recordings.display().to_string(),
    );
    let config = dir.path().join("full.toml");
    std::fs::write(&config, text).unwrap();
    let _plant = spawn_plant(&dir, &instance, &[], "plant");
    let daemon = spawn_daemon(&dir, &instance, &config, &[], &[], "daemon");
    let mut client = TestChannel::connect(&instance, &daemon);
    client.wait_armed();
    // Let the window fill (lockstep: thousands of cycles a second).
    let at = client.status().cycle;
    assert!(wait_until(Duration::from_secs(30), || client
        .status()
        .cycle
        > at + 3000));
    let output = std::process::Command::new(bin_dir().join("tdcim-client"))
        .args(["dump", "--instance", &instance, "--timeout-ms", "10000"])
        .current_dir(workspace_root())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(1), "{stdout}{stderr}");
    assert!(!stdout.contains("written"), "{stdout}");
    assert!(
        stderr.contains(" was not written (the daemon's log says why; 1 recorder failures"),
        "{stderr}"
    );
    let status = client.status();
    assert_eq!(status.recorder_failures, 1);
    assert_eq!(
        status.recorder_path(),
        "",
        "status names a file that does not exist"
    );
    let left: Vec<_> = std::fs::read_dir(&recordings)
        .unwrap()
        .map(|entry| entry.unwrap().file_name())
        .collect();
    assert!(left.is_empty(), "left behind: {left:?}");
    // The recorder thread logs the failure: wait for the line rather than race its write.
    let logged = |log: &str| {
        log.contains("flight recorder: ")
            && log.contains("No space left on device")
            && log.contains("(1 failures so far)")
    };
    wait_until(Duration::from_secs(30), || logged(&daemon.stderr()));
    let log = daemon.stderr();
    assert!(logged(&log), "{log}");
}
