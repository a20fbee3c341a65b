//! Uploaded trajectories and streaming through the real processes (`tdcim-plant-sim serve` and
//! `tdcimd`, talking iceoryx2; this test is the client): upload → start → complete with the
//! offline errors, a rejected upload leaving the running motion untouched, a splice that is
//! continuous in the telemetry, and a starving setpoint stream that decelerates smoothly to
//! hold. Bounds are stated at each assertion; nothing here asserts wall-clock durations.

#![allow(clippy::unwrap_used)] // Tests may unwrap: a panic is the failure report.

use std::time::Duration;

use nix::sys::signal::Signal;
use tdcim_control::trajectory::ReferenceSample;
use tdcim_shm_types::*;
use tdcim_tests::{
    ChildGuard, Csv, TempDir, TestChannel, bin_dir, instance, wait_until, workspace_root,
};
use tdcimd::scenario::ScenarioTrajectory;

const SCENARIO: &str = "scenarios/paper-scara-circle.toml";

static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

fn point(t_s: f64, q: [f64; 2], qd: [f64; 2]) -> TrajPoint {
    let mut point = TrajPoint::zeroed();
    point.t_s = t_s;
    point.q_rad[..2].copy_from_slice(&q);
    point.qd_rad_s[..2].copy_from_slice(&qd);
    point.flags = POINT_FLAG_HAS_VELOCITY;
    point
}

/// The scenario's circle sampled at `rate_hz` with velocities (what `tdcim-client` uploads).
fn circle_points(rate_hz: f64) -> Vec<TrajPoint> {
    let scenario = ScenarioTrajectory::load(&workspace_root().join(SCENARIO)).unwrap();
    let duration_s = scenario.trajectory.duration_s();
    let n = (duration_s * rate_hz).round() as usize;
    (0..=n)
        .map(|idx| {
            let t_s = (idx as f64 / rate_hz).min(duration_s);
            let mut sample = ReferenceSample::ZERO;
            scenario.trajectory.sample(t_s, &mut sample);
            point(
                t_s,
                [sample.q_rad[0], sample.q_rad[1]],
                [sample.qd_rad_s[0], sample.qd_rad_s[1]],
            )
        })
        .collect()
}

/// Rest-to-rest quintic from `from` to `to` over `duration_s`, `rate_hz` knots.
fn p2p_points(from: [f64; 2], to: [f64; 2], duration_s: f64, rate_hz: f64) -> Vec<TrajPoint> {
    let n = (duration_s * rate_hz).round() as usize;
    (0..=n)
        .map(|idx| {
            let s = idx as f64 / n as f64;
            let shape = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
            let rate = 30.0 * s * s * (1.0 - s) * (1.0 - s) / duration_s;
            let q = [0, 1].map(|j| from[j] + (to[j] - from[j]) * shape);
            let qd = [0, 1].map(|j| (to[j] - from[j]) * rate);
            point(s * duration_s, q, qd)
        })
        .collect()
}

struct Pair {
    plant: ChildGuard,
    daemon: ChildGuard,
    channel: TestChannel,
    csv: std::path::PathBuf,
}

/// Plant and daemon (paper SCARA config, no --trajectory), ready; `extra` is appended to the
/// config's `[trajectory]` table.
fn start_pair(dir: &TempDir, test: &str, lockstep: bool, extra: &str) -> Pair {
    start_pair_paused(dir, test, lockstep, extra, &[])
}

/// Like [`start_pair`]; with `pause_at` (lockstep) the plant stops itself before each of those
/// frames (`--inject pause-at`) until the test sends `SIGCONT`, and neither the daemon's
/// lockstep wait nor the plant's drive watchdog counts the pause.
fn start_pair_paused(
    dir: &TempDir,
    test: &str,
    lockstep: bool,
    extra: &str,
    pause_at: &[u64],
) -> Pair {
    let bin = bin_dir();
    let instance = instance(test);
    let loop_extra = if !pause_at.is_empty() {
        "sensor_timeout_cycles = 100\nlockstep_timeout_ms = 600000"
    } else {
        "sensor_timeout_cycles = 100"
    };
    let text = std::fs::read_to_string(workspace_root().join("daemon/config/paper-scara.toml"))
        .unwrap()
        .replace("sensor_timeout_cycles = 10", loop_extra);
    let config = dir.path().join("tdcimd.toml");
    std::fs::write(&config, format!("{text}\n[trajectory]\n{extra}\n")).unwrap();
    let csv = dir.path().join("daemon.csv");
    let (config_text, csv_text) = (config.display().to_string(), csv.display().to_string());
    let mut plant_args = vec!["serve", SCENARIO, "--instance", &instance];
    let mut daemon_args = vec![
        "--config",
        &config_text,
        "--instance",
        &instance,
        "--telemetry-csv",
        &csv_text,
    ];
    if lockstep {
        plant_args.push("--lockstep");
        daemon_args.push("--lockstep");
    }
    let pauses: Vec<String> = pause_at
        .iter()
        .map(|frame| format!("pause-at={frame}"))
        .collect();
    for pause in &pauses {
        plant_args.extend(["--inject", pause]);
    }
    if !pauses.is_empty() {
        plant_args.extend(["--watchdog-ms", "600000"]);
    }
    // In real time the plant is a drive: SCHED_FIFO 70, below the daemon's 80, as the demo runs
    // it (plain, on a loaded machine it starved, sensor frames went missing and the run faulted
    // under the test's feet). Lockstep: both spin, so it runs plain.
    let plant = if lockstep {
        ChildGuard::spawn(
            "plant",
            &bin.join("tdcim-plant-sim"),
            &plant_args,
            dir.path(),
        )
    } else {
        // chrt's priority, kept by serve (which would take 79 by itself).
        plant_args.extend(["--priority", "70"]);
        ChildGuard::spawn_fifo(
            "plant",
            &bin.join("tdcim-plant-sim"),
            &plant_args,
            dir.path(),
            70,
        )
        .0
    };
    let daemon = ChildGuard::spawn("daemon", &bin.join("tdcimd"), &daemon_args, dir.path());
    let mut channel = TestChannel::connect(&instance, &daemon);
    assert!(
        channel.reaches_state(STATE_READY, Duration::from_secs(30)),
        "daemon not ready:\n{}",
        daemon.stderr()
    );
    Pair {
        plant,
        daemon,
        channel,
        csv,
    }
}

fn finish(mut pair: Pair) -> (Csv, String) {
    for guard in [&mut pair.daemon, &mut pair.plant] {
        guard.signal(Signal::SIGTERM);
        let status = guard.wait_timeout(Duration::from_secs(10));
        assert!(
            status.is_some_and(|status| status.success()),
            "{} did not exit cleanly:\n{}",
            guard.name(),
            guard.stderr()
        );
    }
    (Csv::read(&pair.csv), pair.daemon.stderr())
}

/// Indices of the rows in one of `states` that used a fresh sensor frame (a cycle without
/// one runs no control step: its row repeats the previous measurement).
fn rows_in(csv: &Csv, states: &[u32]) -> Vec<usize> {
    let (state, flags) = (csv.column("state"), csv.column("flags"));
    (0..csv.rows.len())
        .filter(|&row| {
            let fresh =
                csv.rows[row][flags].parse::<u32>().unwrap_or(0) & TELEMETRY_FLAG_SENSOR_MISS == 0;
            fresh && states.contains(&csv.rows[row][state].parse::<u32>().unwrap_or(0))
        })
        .collect()
}

fn running_rows(csv: &Csv) -> Vec<usize> {
    rows_in(csv, &[STATE_RUNNING])
}

/// The motion's last running row holds `goal` (to 1e-9 rad): `what` is the trajectory whose
/// goal it is, for the failure message.
fn assert_ends_at(csv: &Csv, goal: [f64; 2], what: &str) {
    let running = running_rows(csv);
    let last = *running.last().expect("no running row");
    for (joint_idx, joint) in ["shoulder", "elbow"].iter().enumerate() {
        let end = csv.floats(&format!("q_des_rad_{joint}"))[last];
        assert!(
            (end - goal[joint_idx]).abs() < 1e-9,
            "{joint} ends at {end}, not {what} {}",
            goal[joint_idx]
        );
    }
}

fn max_abs(values: impl Iterator<Item = f64>) -> f64 {
    values.fold(0.0, |max, value| max.max(value.abs()))
}

/// Largest |second difference| of `q` over consecutive `rows`, divided by dt² (rad/s²): a
/// position jump of d shows as d / dt², a velocity jump of v as v / dt.
fn max_fd_acceleration(t: &[f64], q: &[f64], rows: &[usize]) -> f64 {
    let mut worst: f64 = 0.0;
    for window in rows.windows(3) {
        let (a, k, b) = (window[0], window[1], window[2]);
        let (dt0, dt1) = (t[k] - t[a], t[b] - t[k]);
        if dt0 <= 0.0 || dt1 <= 0.0 {
            continue;
        }
        let v0 = (q[k] - q[a]) / dt0;
        let v1 = (q[b] - q[k]) / dt1;
        worst = worst.max(((v1 - v0) / (0.5 * (dt0 + dt1))).abs());
    }
    worst
}

fn offline_errors(dir: &TempDir) -> [f64; 2] {
    let out = dir.path().join("offline.csv");
    let status = std::process::Command::new(bin_dir().join("tdcim-plant-sim"))
        .current_dir(workspace_root())
        .args(["offline", SCENARIO, "--controller", "tdcim", "--out"])
        .arg(&out)
        .stdout(std::process::Stdio::null())
        .status()
        .unwrap();
    assert!(status.success());
    let csv = Csv::read(&out);
    ["shoulder", "elbow"].map(|joint| max_abs(csv.floats(&format!("e_rad_{joint}")).into_iter()))
}

/// The lockstep plant pauses itself in Ready (frame 300), where the circle is uploaded and
/// started, and 0.5 s into it (frame 800), where the bad uploads come: the gateway refuses them
/// itself, so the stalled RT thread does not matter, and "while it runs" holds whatever the
/// machine's speed (before, the 4.5 s circle could end in lockstep before the first status).
#[test]
fn upload_start_completes_with_offline_errors_and_a_rejected_upload_changes_nothing() {
    let _serial = serial();
    let dir = TempDir::new("upload-start");
    let mut pair = start_pair_paused(&dir, "upload", true, "", &[300, 800]);
    let paused = wait_until(Duration::from_secs(60), || pair.plant.is_stopped());
    assert!(paused, "the plant never paused:\n{}", pair.plant.stderr());
    let circle = circle_points(100.0);
    let response = pair.channel.upload(7, &circle, 0);
    assert!(response.is_accepted(), "commit: {}", response.message());
    let response = pair.channel.start(7);
    assert!(response.is_accepted(), "start: {}", response.message());
    pair.plant.signal(Signal::SIGCONT);
    let paused = wait_until(Duration::from_secs(60), || pair.plant.is_stopped());
    assert!(
        paused,
        "the plant never paused again:\n{}",
        pair.plant.stderr()
    );
    let status = pair.channel.status();
    assert_eq!(status.state, STATE_RUNNING, "{}", pair.daemon.stderr());
    // While it runs: an invalid trajectory (a 10 rad/s step at point 3) with each flag; it is
    // refused for whichever check fails first against that flag's start state (the start
    // position, or the velocity limit), naming point and joint.
    let mut bad = circle.clone();
    for p in &mut bad[3..] {
        p.q_rad[1] += 0.1;
    }
    for flags in [0, UPLOAD_FLAG_QUEUE, UPLOAD_FLAG_SPLICE] {
        let response = pair.channel.upload(8, &bad, flags);
        assert!(!response.is_accepted(), "the bad trajectory was accepted");
        assert_eq!(response.reject_code, REJECT_INVALID_TRAJECTORY);
        assert!(
            response.message().contains("point ") && response.message().contains("joint "),
            "message names point and joint: {}",
            response.message()
        );
    }
    pair.plant.signal(Signal::SIGCONT);
    assert!(
        pair.channel
            .reaches_state(STATE_READY, Duration::from_secs(60))
    );
    let (csv, stderr) = finish(pair);
    assert!(!stderr.contains("dropped"), "{stderr}");
    let running = running_rows(&csv);
    // The whole 4 s circle ran at 1 kHz, once, without interruption.
    assert!(
        (3_999..=4_002).contains(&running.len()),
        "{} running cycles",
        running.len()
    );
    assert_eq!(running.last().unwrap() - running[0] + 1, running.len());
    // Errors match the offline run of the analytic circle within 25 % (+1e-5 rad): the upload
    // is the circle sampled at 100 Hz, and the controller held the start beforehand.
    let offline = offline_errors(&dir);
    for (joint_idx, joint) in ["shoulder", "elbow"].iter().enumerate() {
        let e = csv.floats(&format!("e_rad_{joint}"));
        let daemon = max_abs(running.iter().map(|&row| e[row]));
        println!(
            "{joint}: max |e| {daemon:.3e} rad uploaded, {:.3e} offline",
            offline[joint_idx]
        );
        assert!(
            (daemon - offline[joint_idx]).abs() <= 0.25 * offline[joint_idx] + 1e-5,
            "{joint}: {daemon} vs offline {}",
            offline[joint_idx]
        );
    }
}

#[test]
fn splice_is_continuous_in_position_and_velocity() {
    let _serial = serial();
    let dir = TempDir::new("splice");
    let mut pair = start_pair(&dir, "splice", true, "splice_lead_s = 1.0");
    let circle = circle_points(100.0);
    let q0 = [circle[0].q_rad[0], circle[0].q_rad[1]];
    // Base: an 8 mrad move over 600 s; wherever the junction falls, the new trajectory's
    // first point (4 mrad along) is within the 10 mrad start tolerance of it. The splice is
    // committed while the motion is held (the junction cannot pass first; before, a 6 s base
    // could end before the commit on a loaded machine: a wall-clock race). Its velocity is so
    // small that the hold's stand-still shows as well under 0.1 rad/s².
    let base = p2p_points(q0, [q0[0] + 0.008, q0[1] - 0.008], 600.0, 5.0);
    assert!(pair.channel.upload(1, &base, 0).is_accepted());
    assert!(pair.channel.start(1).is_accepted());
    assert!(
        pair.channel
            .reaches_state(STATE_RUNNING, Duration::from_secs(10))
    );
    let hold = pair.channel.request(RequestKind::Hold);
    assert!(hold.is_accepted(), "hold: {}", hold.message());
    // Knots 0.5 s apart: the junction replaces the first one by the base's state there (up
    // to 4 mrad away), and the first segment absorbs that difference smoothly.
    let via = [q0[0] + 0.004, q0[1] - 0.004];
    let next = p2p_points(via, [q0[0] - 0.1, q0[1] + 0.1], 2.0, 2.0);
    let response = pair.channel.upload(2, &next, UPLOAD_FLAG_SPLICE);
    assert!(response.is_accepted(), "splice: {}", response.message());
    let resume = pair.channel.request(RequestKind::Resume);
    assert!(resume.is_accepted(), "resume: {}", resume.message());
    assert!(
        pair.channel
            .reaches_state(STATE_READY, Duration::from_secs(60))
    );
    // The telemetry shows the splice: the motion ends at the spliced trajectory's goal, not
    // the base's (the log's "spliced in" line may be lost under load: the RT thread drops an
    // event when its ring is full, never a telemetry row in lockstep).
    let (csv, _stderr) = finish(pair);
    let running = running_rows(&csv);
    let t = csv.floats("t_s");
    for (joint_idx, joint) in ["shoulder", "elbow"].iter().enumerate() {
        let q_des = csv.floats(&format!("q_des_rad_{joint}"));
        let end = q_des[*running.last().unwrap()];
        let goal = [q0[0] - 0.1, q0[1] + 0.1][joint_idx];
        assert!(
            (end - goal).abs() < 1e-9,
            "{joint} ends at {end}, not {goal}"
        );
        // Both trajectories need at most ~0.15 rad/s²; a position jump of 1e-5 rad or a
        // velocity jump of 5e-3 rad/s at the junction would show as >= 5 rad/s².
        let worst = max_fd_acceleration(&t, &q_des, &running);
        println!("{joint}: largest finite-difference |qdd_des| {worst:.3} rad/s^2");
        assert!(worst < 1.0, "{joint}: discontinuity, |qdd| {worst} rad/s^2");
    }
}

/// Queue and splice, each answered with what becomes of the others: a splice drops the queue
/// entry that followed the motion it replaces and says so; a queue committed while a splice is
/// pending follows the spliced trajectory (before, it followed the replaced one and was dropped
/// at the junction after the client had been told "queued"). The commits come while the motion
/// is held: the trajectory clock stands, so the junction cannot pass before the queue is
/// committed (the RT thread takes hand-overs while held). The base lasts 1200 s of simulated
/// time, far more than the hold request's round trip.
#[test]
fn a_queue_follows_a_pending_splice_and_a_splice_names_the_queue_it_drops() {
    let _serial = serial();
    let dir = TempDir::new("splicequeue");
    let mut pair = start_pair(&dir, "splicequeue", true, "splice_lead_s = 1.0");
    let circle = circle_points(100.0);
    let q0 = [circle[0].q_rad[0], circle[0].q_rad[1]];
    let base_goal = [q0[0] + 0.008, q0[1] - 0.008];
    let base = p2p_points(q0, base_goal, 1200.0, 5.0);
    assert!(pair.channel.upload(1, &base, 0).is_accepted());
    assert!(pair.channel.start(1).is_accepted());
    assert!(
        pair.channel
            .reaches_state(STATE_RUNNING, Duration::from_secs(10))
    );
    let hold = pair.channel.request(RequestKind::Hold);
    assert!(hold.is_accepted(), "hold: {}", hold.message());
    let after_base = p2p_points(base_goal, q0, 1.0, 10.0);
    let response = pair.channel.upload(4, &after_base, UPLOAD_FLAG_QUEUE);
    assert!(
        response
            .message()
            .starts_with("trajectory 4 queued: starts when 1 ends at its t = 1200.000 s ("),
        "{}",
        response.message()
    );
    let spliced_goal = [q0[0] - 0.05, q0[1] + 0.05];
    let spliced = p2p_points([q0[0] + 0.0001, q0[1] - 0.0001], spliced_goal, 20.0, 1.0);
    let response = pair.channel.upload(2, &spliced, UPLOAD_FLAG_SPLICE);
    assert!(response.is_accepted(), "splice: {}", response.message());
    assert!(
        response
            .message()
            .starts_with("trajectory 2 spliced onto 1 at its t = ")
            && response
                .message()
                .contains(" s; queued 4 dropped (it followed the replaced end) ("),
        "{}",
        response.message()
    );
    let goal = [q0[0] - 0.06, q0[1] + 0.06];
    let after_splice = p2p_points(spliced_goal, goal, 1.0, 10.0);
    let response = pair.channel.upload(3, &after_splice, UPLOAD_FLAG_QUEUE);
    assert!(
        response
            .message()
            .starts_with("trajectory 3 queued: starts when 2 ends at its t = 20.000 s ("),
        "{}",
        response.message()
    );
    // Still held on the base: the queue was committed while the splice was pending.
    assert_eq!(pair.channel.status().trajectory_id, 1);
    let resume = pair.channel.request(RequestKind::Resume);
    assert!(resume.is_accepted(), "resume: {}", resume.message());
    assert!(
        pair.channel
            .reaches_state(STATE_READY, Duration::from_secs(60)),
        "{}",
        pair.daemon.stderr()
    );
    // The end at trajectory 3's goal shows that it ran after 2 (the log lines may be lost
    // under load; a telemetry row in lockstep never is).
    let (csv, _stderr) = finish(pair);
    assert_ends_at(&csv, goal, "the queued trajectory's goal");
}

/// A splice is answered with what the RT thread did, never "accepted" and then dropped. The
/// lockstep plant pauses itself twice: in Ready (frame 300), while the test uploads and starts
/// a 6 s base, and 1.7 s into it (frame 2000). There the RT thread has sent its command and
/// waits for the next frame, so it cannot look at a hand-over: the splice must come back
/// "busy" once the gateway gave up waiting, and the base must run on, unspliced.
#[test]
fn a_splice_the_rt_thread_cannot_take_is_refused_and_changes_nothing() {
    const READY_PAUSE_AT: u64 = 300;
    const RUNNING_PAUSE_AT: u64 = 2_000;
    let _serial = serial();
    let dir = TempDir::new("splicebusy");
    let mut pair = start_pair_paused(
        &dir,
        "splicebusy",
        true,
        "splice_lead_s = 1.0",
        &[READY_PAUSE_AT, RUNNING_PAUSE_AT],
    );
    let paused = wait_until(Duration::from_secs(60), || pair.plant.is_stopped());
    assert!(paused, "the plant never paused:\n{}", pair.plant.stderr());
    let circle = circle_points(100.0);
    let q0 = [circle[0].q_rad[0], circle[0].q_rad[1]];
    let goal = [q0[0] + 0.008, q0[1] - 0.008];
    let base = p2p_points(q0, goal, 6.0, 50.0);
    assert!(pair.channel.upload(1, &base, 0).is_accepted());
    assert!(pair.channel.start(1).is_accepted());
    pair.plant.signal(Signal::SIGCONT);
    assert!(
        pair.channel
            .reaches_state(STATE_RUNNING, Duration::from_secs(60)),
        "{}",
        pair.daemon.stderr()
    );
    let paused = wait_until(Duration::from_secs(60), || pair.plant.is_stopped());
    assert!(
        paused,
        "the plant never paused again:\n{}",
        pair.plant.stderr()
    );
    let before = pair.channel.status();
    assert_eq!(before.state, STATE_RUNNING);
    let via = [q0[0] + 0.004, q0[1] - 0.004];
    let next = p2p_points(via, [q0[0] - 0.1, q0[1] + 0.1], 2.0, 2.0);
    let response = pair.channel.upload(2, &next, UPLOAD_FLAG_SPLICE);
    assert!(
        !response.is_accepted(),
        "a splice the RT thread never saw was accepted"
    );
    assert_eq!(response.reject_code, REJECT_BUSY, "{}", response.message());
    assert!(
        response.message().contains(
            "trajectory 2 not spliced onto 1: the RT thread did not take it within 100 ms; \
             nothing changed, retry"
        ),
        "{}",
        response.message()
    );
    let after = pair.channel.status();
    assert_eq!(after.cycle, before.cycle, "the loop ran during the pause");
    assert_eq!(after.trajectory_id, 1);
    pair.plant.signal(Signal::SIGCONT);
    assert!(
        pair.channel
            .reaches_state(STATE_READY, Duration::from_secs(60)),
        "{}",
        pair.daemon.stderr()
    );
    let (csv, stderr) = finish(pair);
    assert!(
        !stderr.contains("spliced"),
        "a withdrawn splice ran:\n{stderr}"
    );
    assert!(!stderr.contains("dropped"), "{stderr}");
    assert_ends_at(&csv, goal, "the base's goal");
}

/// A stop's answer names the accepted queue and splice it discards (the motion they follow
/// ends there). Held, so neither takes over before the stop.
#[test]
fn a_stop_names_the_queue_and_splice_it_discards() {
    let _serial = serial();
    let dir = TempDir::new("stopdiscards");
    let mut pair = start_pair(&dir, "stopdiscards", true, "splice_lead_s = 1.0");
    let circle = circle_points(100.0);
    let q0 = [circle[0].q_rad[0], circle[0].q_rad[1]];
    let base = p2p_points(q0, [q0[0] + 0.008, q0[1] - 0.008], 1200.0, 5.0);
    assert!(pair.channel.upload(1, &base, 0).is_accepted());
    assert!(pair.channel.start(1).is_accepted());
    assert!(
        pair.channel
            .reaches_state(STATE_RUNNING, Duration::from_secs(10))
    );
    let hold = pair.channel.request(RequestKind::Hold);
    assert!(hold.is_accepted(), "hold: {}", hold.message());
    let spliced_goal = [q0[0] - 0.05, q0[1] + 0.05];
    let spliced = p2p_points([q0[0] + 0.0001, q0[1] - 0.0001], spliced_goal, 20.0, 1.0);
    let response = pair.channel.upload(2, &spliced, UPLOAD_FLAG_SPLICE);
    assert!(response.is_accepted(), "splice: {}", response.message());
    let after_splice = p2p_points(spliced_goal, q0, 1.0, 10.0);
    let response = pair.channel.upload(3, &after_splice, UPLOAD_FLAG_QUEUE);
    assert!(response.is_accepted(), "queue: {}", response.message());
    let stop = pair.channel.request(RequestKind::Stop);
    assert_eq!(
        stop.message(),
        "decelerating to hold; pending splice 2 discarded; queued 3 discarded"
    );
    assert!(
        pair.channel
            .reaches_state(STATE_READY, Duration::from_secs(60)),
        "{}",
        pair.daemon.stderr()
    );
    // Neither discarded trajectory ran: the stop ends by the base's start, not 50 mrad away
    // at the spliced goal.
    let (csv, _stderr) = finish(pair);
    let last = csv.floats("q_des_rad_shoulder").len() - 1;
    for (joint_idx, joint) in ["shoulder", "elbow"].iter().enumerate() {
        let end = csv.floats(&format!("q_des_rad_{joint}"))[last];
        assert!(
            (end - q0[joint_idx]).abs() < 0.01,
            "{joint} ends at {end}, away from the base ({}): a discarded trajectory ran",
            q0[joint_idx]
        );
    }
}

/// A splice whose junction (now + `splice_lead_s`) is not before the running trajectory's end
/// is refused with both times: the base would end first and the splice never play. The plant
/// pauses itself while the 2 s base runs (cycle 1500), so "now" is the paused cycle's.
#[test]
fn a_splice_past_the_end_of_the_running_trajectory_is_refused() {
    let _serial = serial();
    let dir = TempDir::new("splicelate");
    let mut pair = start_pair_paused(
        &dir,
        "splicelate",
        true,
        "splice_lead_s = 1.0",
        &[300, 1500],
    );
    let paused = wait_until(Duration::from_secs(60), || pair.plant.is_stopped());
    assert!(paused, "the plant never paused:\n{}", pair.plant.stderr());
    let circle = circle_points(100.0);
    let q0 = [circle[0].q_rad[0], circle[0].q_rad[1]];
    let goal = [q0[0] + 0.008, q0[1] - 0.008];
    let base = p2p_points(q0, goal, 2.0, 50.0);
    assert!(pair.channel.upload(1, &base, 0).is_accepted());
    assert!(pair.channel.start(1).is_accepted());
    pair.plant.signal(Signal::SIGCONT);
    let paused = wait_until(Duration::from_secs(60), || pair.plant.is_stopped());
    assert!(
        paused,
        "the plant never paused again:\n{}",
        pair.plant.stderr()
    );
    assert_eq!(pair.channel.status().state, STATE_RUNNING);
    let next = p2p_points(goal, q0, 2.0, 2.0);
    let response = pair.channel.upload(2, &next, UPLOAD_FLAG_SPLICE);
    assert_eq!(
        response.reject_code,
        REJECT_INVALID_STATE,
        "{}",
        response.message()
    );
    let message = response.message();
    assert!(
        message.starts_with("trajectory 2 not spliced onto 1: the junction at its t = ")
            && message.ends_with(
                " s + trajectory.splice_lead_s) is not before its end at t = 2.000 s; nothing \
                 changed, upload it again (with --queue if it begins where 1 ends)"
            ),
        "{message}"
    );
    pair.plant.signal(Signal::SIGCONT);
    assert!(
        pair.channel
            .reaches_state(STATE_READY, Duration::from_secs(60)),
        "{}",
        pair.daemon.stderr()
    );
    let (csv, _stderr) = finish(pair);
    assert_ends_at(&csv, goal, "the base's goal");
}

/// A stream that stops coming decelerates smoothly to hold. Lockstep, so every cycle is the
/// simulated clock's: the plant pauses itself in Ready (frame `STREAM_PAUSE_AT`), the test
/// sends 0.6 s of setpoints in one request (the RT thread buffers up to 64) and resumes the
/// plant; the loop plays them out, bridges at the last velocity for `stream_timeout_s`, then
/// starves and stops. Nothing depends on how fast the test or the machine is (before, in real
/// time, a test thread descheduled for 0.1 s between two setpoints starved the stream early).
#[test]
fn starving_stream_decelerates_smoothly_to_hold() {
    const STREAM_PAUSE_AT: u64 = 300;
    let _serial = serial();
    let dir = TempDir::new("stream");
    let mut pair = start_pair_paused(
        &dir,
        "stream",
        true,
        "stream_timeout_s = 0.1",
        &[STREAM_PAUSE_AT],
    );
    let paused = wait_until(Duration::from_secs(60), || pair.plant.is_stopped());
    assert!(paused, "the plant never paused:\n{}", pair.plant.stderr());
    let status = pair.channel.status();
    assert_eq!(status.state, STATE_READY);
    let paused_cycle = status.cycle;
    // The daemon holds the plant's initial position, the circle's start (the first setpoint
    // may be up to trajectory.start_tolerance_rad from the held position).
    let start = circle_points(100.0)[0];
    let q0 = [start.q_rad[0], start.q_rad[1]];
    // 100 Hz setpoints for 0.6 s: accelerate over 0.3 s to 0.1 rad/s on the shoulder, then
    // keep going; then the stream falls silent while moving.
    let rate_hz = 100.0;
    let n_points = 60;
    let mut setpoints = ClientRequest::new(RequestKind::StreamSetpoint, 0, 2);
    setpoints.n_points = n_points as u32;
    for idx in 0..n_points {
        let t_s = idx as f64 / rate_hz;
        let ramp_s = 0.3;
        let travel = if t_s < ramp_s {
            0.1 * t_s * t_s / (2.0 * ramp_s)
        } else {
            0.1 * (t_s - ramp_s / 2.0)
        };
        setpoints.points[idx].t_s = t_s;
        setpoints.points[idx].q_rad[0] = q0[0] + travel;
        setpoints.points[idx].q_rad[1] = q0[1];
    }
    let response = pair.channel.call(setpoints);
    assert!(response.is_accepted(), "{}", response.message());
    assert_eq!(
        pair.channel.status().cycle,
        paused_cycle,
        "the loop ran during the pause"
    );
    pair.plant.signal(Signal::SIGCONT);
    // Events, not time: the stream starves, the stop ends in Ready, then 200 cycles of hold.
    let stopped = wait_until(Duration::from_secs(60), || {
        let log = pair.daemon.stderr();
        log.contains("stream starved") && log.contains("Stopping -> Ready")
    });
    assert!(stopped, "no starved stop:\n{}", pair.daemon.stderr());
    let stop_cycle = pair.channel.status().cycle;
    assert!(
        wait_until(Duration::from_secs(60), || pair.channel.status().cycle
            > stop_cycle + 200),
        "the loop stopped after the stop"
    );
    let (csv, stderr) = finish(pair);
    assert!(stderr.contains("stream starved"), "{stderr}");
    let t = csv.floats("t_s");
    let q_des = csv.floats("q_des_rad_shoulder");
    assert!(
        !rows_in(&csv, &[STATE_STOPPING]).is_empty(),
        "no controlled stop"
    );
    // Every Running row streamed (the streaming flag; the last one, where it starved, has
    // left streaming), and the stream ran its 0.6 s.
    let flags = csv.column("flags");
    let running = running_rows(&csv);
    let (_, streamed) = running.split_last().unwrap();
    let unflagged: Vec<usize> = streamed
        .iter()
        .copied()
        .filter(|&row| csv.rows[row][flags].parse::<u32>().unwrap() & TELEMETRY_FLAG_STREAMING == 0)
        .collect();
    assert!(
        unflagged.is_empty(),
        "Running rows not streaming: {unflagged:?}"
    );
    assert!(running.len() >= 600, "{} Running rows", running.len());
    // From the first streamed cycle (the step from the held position to the first setpoint,
    // within the start tolerance, is before it) through the stop and the hold after it.
    let first_stream = running[0];
    let rows: Vec<usize> = rows_in(&csv, &[STATE_RUNNING, STATE_STOPPING, STATE_READY])
        .into_iter()
        .filter(|&row| row >= first_stream)
        .collect();
    let last = *rows.last().unwrap();
    // Smooth throughout: the stream needs 0.33 rad/s², the stop from 0.1 rad/s over >= 0.5 s
    // about 0.3 rad/s²; a velocity jump of 5e-3 rad/s in one cycle would show as >= 5 rad/s².
    let worst = max_fd_acceleration(&t, &q_des, &rows);
    println!("largest finite-difference |qdd_des| {worst:.3} rad/s^2 over the stream and stop");
    assert!(worst < 2.0, "velocity jump: |qdd| {worst} rad/s^2");
    // At rest after the stop: the held reference does not move.
    let last_stop = *rows_in(&csv, &[STATE_STOPPING]).last().unwrap();
    let held: Vec<usize> = rows
        .iter()
        .copied()
        .filter(|&row| row > last_stop)
        .collect();
    assert!(held.len() > 10, "too few cycles after the stop");
    let spread = held.iter().fold(0.0_f64, |acc, &row| {
        acc.max((q_des[row] - q_des[last]).abs())
    });
    assert!(spread < 1e-9, "still moving after the stop: {spread} rad");
    // ... and the stop ended at rest: the velocity of its last cycle is below 1e-3 rad/s.
    let before = rows_in(&csv, &[STATE_STOPPING]);
    let (a, b) = (before[before.len() - 2], before[before.len() - 1]);
    let end_speed = ((q_des[b] - q_des[a]) / (t[b] - t[a])).abs();
    assert!(end_speed < 1e-3, "the stop ended at {end_speed} rad/s");
}

/// Start of the `--trajectory` reference is refused while the arm is away from its start (the
/// reference would jump there), naming joint, distance and tolerance; after a move back to the
/// start it runs.
#[test]
fn start_of_the_cli_trajectory_away_from_its_start_is_refused() {
    let _serial = serial();
    let dir = TempDir::new("start-away");
    let bin = bin_dir();
    let instance = instance("startaway");
    let text = std::fs::read_to_string(workspace_root().join("daemon/config/paper-scara.toml"))
        .unwrap()
        .replace("sensor_timeout_cycles = 10", "sensor_timeout_cycles = 100");
    let config = dir.path().join("tdcimd.toml");
    std::fs::write(&config, text).unwrap();
    let config_text = config.display().to_string();
    let _plant = ChildGuard::spawn(
        "plant",
        &bin.join("tdcim-plant-sim"),
        &["serve", SCENARIO, "--instance", &instance, "--lockstep"],
        dir.path(),
    );
    let daemon = ChildGuard::spawn(
        "daemon",
        &bin.join("tdcimd"),
        &[
            "--config",
            &config_text,
            "--instance",
            &instance,
            "--lockstep",
            "--trajectory",
            SCENARIO,
            "--no-autostart",
        ],
        dir.path(),
    );
    let mut channel = TestChannel::connect(&instance, &daemon);
    assert!(
        channel.reaches_state(STATE_READY, Duration::from_secs(30)),
        "daemon not ready:\n{}",
        daemon.stderr()
    );
    let circle = circle_points(100.0);
    let start = [circle[0].q_rad[0], circle[0].q_rad[1]];
    let away = [start[0], start[1] + 0.05];
    // Move the elbow 0.05 rad off the circle's start, to rest.
    let response = channel.upload(2, &p2p_points(start, away, 0.5, 100.0), UPLOAD_FLAG_QUEUE);
    assert!(response.is_accepted(), "move away: {}", response.message());
    let moved = wait_until(Duration::from_secs(30), || {
        let status = channel.status();
        status.state == STATE_READY && status.trajectory_id == 2
    });
    assert!(moved, "the move away did not end:\n{}", daemon.stderr());
    let before = channel.status().cycle;
    for id in [1, 0] {
        let response = channel.start(id);
        assert!(!response.is_accepted(), "Start {id} accepted 0.05 rad away");
        assert_eq!(response.reject_code, REJECT_INVALID_STATE);
        let message = response.message();
        // The arm comes to rest about 0.05 rad away (the measured stop is within a few
        // encoder counts of it): read the distance the message names.
        let distance_rad: f64 = message
            .split(" starts ")
            .nth(1)
            .and_then(|rest| rest.split(" rad").next())
            .and_then(|number| number.parse().ok())
            .unwrap_or(f64::NAN);
        assert!(
            message.contains("joint elbow")
                && (distance_rad - 0.05).abs() < 0.002
                && message.contains("tolerance 0.01 rad"),
            "message names joint, distance and tolerance: {message}"
        );
    }
    // Still holding: nothing started.
    let after = wait_until(Duration::from_secs(10), || {
        channel.status().cycle > before + 200
    });
    assert!(after);
    assert_eq!(channel.status().state, STATE_READY);
    assert_eq!(channel.status().trajectory_id, 2);
    // Back to the start; then the circle runs.
    let response = channel.upload(3, &p2p_points(away, start, 0.5, 100.0), UPLOAD_FLAG_QUEUE);
    assert!(response.is_accepted(), "move back: {}", response.message());
    let back = wait_until(Duration::from_secs(30), || {
        let status = channel.status();
        status.state == STATE_READY && status.trajectory_id == 3
    });
    assert!(back, "the move back did not end:\n{}", daemon.stderr());
    let response = channel.start(1);
    assert!(response.is_accepted(), "start: {}", response.message());
    let ran = wait_until(Duration::from_secs(30), || {
        channel.status().trajectory_id == 1
    });
    assert!(ran, "the circle did not start:\n{}", daemon.stderr());
}
