//! The `tdcim-client` binary end to end: local rejections with exact messages and exit code 2,
//! parse errors with line numbers, exit code 3 without a daemon, chunked upload against an
//! in-test command server, `record` to MCAP read back with the mcap crate (every cycle, gaps
//! reported), `plot` writing a PNG, and — with the real `tdcimd` and plant simulator — a 10 s
//! recording at 1 kHz that holds exactly the cycles run.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use tdcim_shm_types::*;
use tdcim_tests::{ChildGuard, TempDir, bin_dir, workspace_root};

fn client() -> Command {
    Command::new(env!("CARGO_BIN_EXE_tdcim-client"))
}

fn run(args: &[&str]) -> Output {
    client().args(args).output().expect("run tdcim-client")
}

fn stderr(output: &Output) -> String {
    String::from_utf8_lossy(&output.stderr).into_owned()
}

fn write(dir: &Path, name: &str, text: &str) -> String {
    let path = dir.join(name);
    std::fs::write(&path, text).expect("write file");
    path.display().to_string()
}

fn unique_instance(test: &str) -> String {
    format!("clt{}-{test}", std::process::id())
}

/// Waits until the daemon of `instance` answers `status` (its own readiness, not a time):
/// first its log's "Init -> Ready", then one `status` per 100 ms while it says "no tdcimd
/// serves" (exit 3). A daemon that exits, or 60 s without an answer, fails the test.
fn wait_for_status(instance: &str, daemon: &mut ChildGuard) {
    let logged = tdcim_tests::wait_until(Duration::from_secs(60), || {
        daemon.stderr().contains("Init -> Ready") || !daemon.is_running()
    });
    assert!(
        logged && daemon.is_running(),
        "daemon not ready: {}",
        daemon.stderr()
    );
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let output = run(&["status", "--instance", instance, "--json"]);
        match output.status.code() {
            Some(0) => return,
            Some(3) if Instant::now() < deadline && daemon.is_running() => {
                std::thread::sleep(Duration::from_millis(100));
            }
            _ => panic!(
                "daemon does not answer status: {}\ndaemon: {}",
                stderr(&output),
                daemon.stderr()
            ),
        }
    }
}

#[test]
fn local_reject_matrix_exits_2_with_the_precise_message() {
    let dir = TempDir::new("client-reject");
    let cases = [
        (
            "t,shoulder,elbow\n0,0,0\n0.5,0.1,0.1\n0.5,0.2,0.2\n",
            &[][..],
            "traj.csv (line 4): point 2: time 0.5 s is not after the previous point's 0.5 s \
             (time must increase strictly); fix the file and retry",
        ),
        (
            // Rest to rest 0 -> 1 rad in 1 s: the at-rest cubic peaks at 1.5 rad/s mid-way.
            "t,shoulder,elbow\n0,0,0\n1,1,0\n",
            &["--max-velocity", "1.2"][..],
            "traj.csv (line 2): point 0, joint shoulder: velocity 1.5 rad/s exceeds limit \
             1.2 rad/s at t = 0.5 s, between points 0 and 1; fix the file and retry",
        ),
        (
            "t,shoulder,elbow\n0,0,0\n1,0,1\n",
            &["--max-acceleration", "5"][..],
            "traj.csv (line 2): point 0, joint elbow: acceleration 6.0 rad/s^2 exceeds limit \
             5.0 rad/s^2; fix the file and retry",
        ),
    ];
    for (text, extra, want) in cases {
        let file = write(dir.path(), "traj.csv", text);
        let mut args = vec!["check", file.as_str(), "--joints", "shoulder,elbow"];
        args.extend_from_slice(extra);
        let output = run(&args);
        assert_eq!(output.status.code(), Some(2), "{}", stderr(&output));
        let message = stderr(&output);
        let message = message.trim().trim_start_matches("tdcim-client: ");
        assert_eq!(message, format!("{}/{want}", dir.path().display()));
    }
}

#[test]
fn parse_errors_name_line_and_column() {
    let dir = TempDir::new("client-parse");
    let csv = write(dir.path(), "bad.csv", "t,a,b\n0,1,2\n0.5,1,oops\n");
    let output = run(&["check", &csv, "--joints", "a,b"]);
    assert_eq!(output.status.code(), Some(2));
    assert!(
        stderr(&output).contains("bad.csv: line 3, column 7: `oops` is not a number"),
        "{}",
        stderr(&output)
    );
    let json = write(
        dir.path(),
        "bad.json",
        "{\"joints\": [\"a\"],\n \"points\": [\n  {\"t\": 0, \"q\": [1, 2]}\n ]}\n",
    );
    let output = run(&["check", &json, "--json", "--joints", "a"]);
    assert_eq!(output.status.code(), Some(2));
    let answer: serde_json::Value =
        serde_json::from_slice(&output.stdout).expect("JSON error object");
    assert_eq!(answer["exit_code"], 2);
    assert_eq!(
        answer["error"],
        format!("{json}: line 3, column 23: point 0: `q` has 2 values, expected 1 (one per joint)")
    );
}

#[test]
fn no_daemon_exits_3_and_says_what_to_do() {
    let output = run(&[
        "status",
        "--instance",
        &unique_instance("none"),
        "--timeout-ms",
        "300",
    ]);
    assert_eq!(output.status.code(), Some(3), "{}", stderr(&output));
    assert!(stderr(&output).contains("start it"), "{}", stderr(&output));
}

#[test]
fn generated_circle_checks_and_round_trips_as_json() {
    let dir = TempDir::new("client-gen");
    let out = dir.path().join("circle.json");
    let out_text = out.display().to_string();
    let output = run(&["gen", "circle", "--out", &out_text, "--json"]);
    assert!(output.status.success(), "{}", stderr(&output));
    let answer: serde_json::Value = serde_json::from_slice(&output.stdout).expect("json");
    assert_eq!(answer["points"], 401);
    let joints = ["--joints", "shoulder,elbow"];
    let output = run(&[&["check", &out_text, "--max-velocity", "0.2"][..], &joints].concat());
    assert!(output.status.success(), "{}", stderr(&output));
    // The elbow peaks near 0.1 rad/s: a 0.05 rad/s limit refuses it between knots.
    let output = run(&[&["check", &out_text, "--max-velocity", "0.05"][..], &joints].concat());
    assert_eq!(output.status.code(), Some(2));
    assert!(stderr(&output).contains("velocity"), "{}", stderr(&output));
}

/// The status an in-test server reports: joints `shoulder`, `elbow`, no limits, 8192 points.
fn test_status() -> StatusReport {
    let mut status = StatusReport::zeroed();
    assert!(status.set_joint_name(0, "shoulder"));
    assert!(status.set_joint_name(1, "elbow"));
    status.max_trajectory_points = 8192;
    status.position_min_rad = [f64::NEG_INFINITY; MAX_JOINTS];
    status.position_max_rad = [f64::INFINITY; MAX_JOINTS];
    status.velocity_limit_rad_s = [f64::INFINITY; MAX_JOINTS];
    status.acceleration_limit_rad_s2 = [f64::INFINITY; MAX_JOINTS];
    status.jerk_limit_rad_s3 = [f64::INFINITY; MAX_JOINTS];
    status
}

/// An in-test command server: accepts everything, counts upload requests, answers rejects for
/// `Start`.
fn serve_commands(instance: &str, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<Vec<u32>> {
    let instance = instance.to_string();
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let handle = std::thread::spawn(move || {
        let node = NodeBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .expect("node");
        let name = service_name(&instance, CONTROL_SERVICE).expect("name");
        let service = node
            .service_builder(&name.as_str().try_into().expect("service name"))
            .request_response::<ClientRequest, ClientResponse>()
            .max_servers(1)
            .max_clients(4)
            .max_active_requests_per_client(1)
            .enable_fire_and_forget_requests(false)
            .create()
            .expect("service");
        let server = service.server_builder().create().expect("server");
        ready_tx.send(()).expect("ready");
        let mut kinds = Vec::new();
        let mut points_seen = 0u32;
        while !stop.load(Ordering::Relaxed) {
            while let Some(active) = server.receive().expect("receive") {
                let request = *active.payload();
                kinds.push(request.kind);
                let response = match request.validate() {
                    Ok(RequestKind::Start) => ClientResponse::rejected(
                        &request,
                        2,
                        REJECT_INVALID_STATE,
                        "start is not allowed in state fault",
                    ),
                    Ok(RequestKind::UploadChunk) => {
                        points_seen += request.n_points;
                        ClientResponse::accepted(&request, 2)
                    }
                    Ok(RequestKind::UploadCommit) if request.total_points != points_seen => {
                        ClientResponse::rejected(&request, 2, REJECT_UPLOAD_SEQUENCE, "count")
                    }
                    Ok(_) => ClientResponse::accepted(&request, 2),
                    Err(error) => ClientResponse::rejected(
                        &request,
                        2,
                        REJECT_BAD_REQUEST,
                        &error.to_string(),
                    ),
                };
                let mut response = response;
                response.status = test_status();
                active.send_copy(response).expect("answer");
            }
            std::thread::sleep(Duration::from_micros(200));
        }
        kinds
    });
    ready_rx
        .recv_timeout(Duration::from_secs(5))
        .expect("server up");
    handle
}

#[test]
fn upload_is_chunked_and_a_start_refused_in_the_daemons_state_exits_1() {
    let dir = TempDir::new("client-upload");
    let instance = unique_instance("upload");
    let stop = Arc::new(AtomicBool::new(false));
    let server = serve_commands(&instance, stop.clone());
    let file = dir.path().join("circle.csv").display().to_string();
    assert!(run(&["gen", "circle", "--out", &file]).status.success());
    let output = run(&[
        "upload",
        &file,
        "--instance",
        &instance,
        "--id",
        "7",
        "--json",
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    let answer: serde_json::Value = serde_json::from_slice(&output.stdout).expect("json");
    assert_eq!(answer["trajectory_id"], 7);
    // Refused in the daemon's state (invalid-state), not a wrong input: exit 1, not 2.
    let output = run(&["start", "--instance", &instance, "--id", "7"]);
    assert_eq!(output.status.code(), Some(1));
    assert!(
        stderr(&output)
            .contains("start rejected (invalid-state): start is not allowed in state fault"),
        "{}",
        stderr(&output)
    );
    stop.store(true, Ordering::Relaxed);
    let kinds = server.join().expect("server thread");
    // The status (joint names, limits, capacity), then 401 points: begin, ceil(401 / 64) = 7
    // chunks, commit; then the start.
    let mut want = vec![
        RequestKind::Status.as_u32(),
        RequestKind::UploadBegin.as_u32(),
    ];
    want.extend([RequestKind::UploadChunk.as_u32(); 7]);
    want.push(RequestKind::UploadCommit.as_u32());
    want.push(RequestKind::Start.as_u32());
    assert_eq!(kinds, want);
}

/// Publishes `n_cycles` telemetry frames (1 ms apart in daemon time) on `instance`, skipping
/// the cycles in `skip`, paced so that the recorder keeps up.
fn publish_telemetry(instance: &str, n_cycles: u64, skip: &[u64]) {
    let node = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .expect("node");
    let name = service_name(instance, TELEMETRY_SERVICE).expect("name");
    let service = node
        .service_builder(&name.as_str().try_into().expect("service name"))
        .publish_subscribe::<TelemetryFrame>()
        .max_publishers(1)
        .max_subscribers(4)
        .history_size(0)
        .subscriber_max_buffer_size(4096)
        .enable_safe_overflow(true)
        .create()
        .expect("telemetry service");
    let publisher = service.publisher_builder().create().expect("publisher");
    // Wait for the recorder's subscriber.
    let deadline = Instant::now() + Duration::from_secs(10);
    while service.dynamic_config().number_of_subscribers() == 0 {
        assert!(Instant::now() < deadline, "no subscriber came");
        std::thread::sleep(Duration::from_millis(5));
    }
    let mut frame = TelemetryFrame::new(2);
    for cycle in 1..=n_cycles {
        if skip.contains(&cycle) {
            continue;
        }
        frame.cycle = cycle;
        frame.monotonic_ns = 5_000_000_000 + cycle * 1_000_000;
        frame.state = STATE_RUNNING;
        frame.e_rad[1] = cycle as f64 * 1e-6;
        frame.tau_nm[0] = -(cycle as f64);
        publisher.send_copy(frame).expect("send");
        if cycle % 256 == 0 {
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

#[test]
fn record_to_mcap_reads_back_every_cycle_and_reports_gaps() {
    let dir = TempDir::new("client-mcap");
    let instance = unique_instance("mcap");
    let out = dir.path().join("run.mcap");
    let out_text = out.display().to_string();
    let instance_for_publisher = instance.clone();
    // Cycles 1..=3000, with 1500 and 1501 missing; the recording spans 2.5 s of daemon time,
    // so it holds cycles 1..=2500 minus the two.
    let publisher = std::thread::spawn(move || {
        // Let the recorder open the service only after it exists.
        publish_telemetry(&instance_for_publisher, 3000, &[1500, 1501]);
    });
    // The service must exist before the recorder opens it: retry briefly.
    let mut output = None;
    for _ in 0..100 {
        let attempt = run(&[
            "record",
            "--out",
            &out_text,
            "--duration",
            "2.5s",
            "--joints",
            "shoulder,elbow",
            "--instance",
            &instance,
            "--json",
        ]);
        if attempt.status.code() != Some(3) {
            output = Some(attempt);
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let output = output.expect("record ran");
    publisher.join().expect("publisher");
    // Lost cycles make the recording a failure that says how many (the file keeps the rest).
    assert_eq!(output.status.code(), Some(1), "{}", stderr(&output));
    assert!(
        stderr(&output).contains(&format!(
            "record: 2 cycles were lost in 1 gaps before reaching this recorder; {out_text} is \
             incomplete (2498 frames)"
        )),
        "{}",
        stderr(&output)
    );
    // The summary, then the error object.
    let stdout = String::from_utf8_lossy(&output.stdout).into_owned();
    let mut lines = stdout.lines();
    let summary: serde_json::Value =
        serde_json::from_str(lines.next().unwrap_or_default()).expect("json");
    let error: serde_json::Value =
        serde_json::from_str(lines.next().unwrap_or_default()).expect("json error");
    assert_eq!(error["exit_code"], 1);
    assert_eq!(summary["frames"], 2498);
    assert_eq!(summary["missing_cycles"], 2);
    assert_eq!(summary["gaps"], 1);
    assert_eq!(summary["ended_by"], "duration");
    assert!(
        stderr(&output).contains("2 cycles missing before cycle 1502"),
        "{}",
        stderr(&output)
    );

    let bytes = std::fs::read(&out).expect("read mcap");
    let mut cycles = Vec::new();
    let mut n_tool = 0;
    for message in mcap::MessageStream::new(&bytes).expect("mcap stream") {
        let message = message.expect("message");
        // The tool path (forward kinematics) comes with every frame; tests/tests/foxglove.rs
        // checks its values.
        if message.channel.topic == "/tdcim/tool" {
            n_tool += 1;
            continue;
        }
        assert_eq!(message.channel.topic, "/tdcim/telemetry");
        assert_eq!(message.channel.message_encoding, "json");
        let schema = message.channel.schema.as_ref().expect("schema");
        assert_eq!(schema.encoding, "jsonschema");
        assert_eq!(schema.name, "tdcim.Telemetry");
        let value: serde_json::Value = serde_json::from_slice(&message.data).expect("json");
        let cycle = value["cycle"].as_u64().expect("cycle");
        assert_eq!(message.log_time, 5_000_000_000 + cycle * 1_000_000);
        let e_rad = value["joints"]["elbow"]["e_rad"].as_f64().expect("e_rad");
        assert!(
            (e_rad - cycle as f64 * 1e-6).abs() <= 1e-15 * e_rad.abs(),
            "{e_rad}"
        );
        assert_eq!(value["joints"]["shoulder"]["tau_nm"], -(cycle as f64));
        cycles.push(cycle);
    }
    let want: Vec<u64> = (1..=2500).filter(|c| *c != 1500 && *c != 1501).collect();
    assert_eq!(cycles, want);
    assert_eq!(n_tool, want.len(), "one tool-path message per frame");
    let summary = mcap::Summary::read(&bytes)
        .expect("summary")
        .expect("present");
    let telemetry_schema = summary
        .schemas
        .values()
        .find(|schema| schema.name == "tdcim.Telemetry")
        .expect("the telemetry schema");
    let schema_json: serde_json::Value =
        serde_json::from_slice(&telemetry_schema.data).expect("schema is JSON");
    assert_eq!(
        schema_json["properties"]["joints"]["properties"]["elbow"]["properties"]["e_rad"]["type"],
        "number"
    );
}

fn synthetic_run_csv(dir: &Path) -> PathBuf {
    let mut text = String::from("t_s");
    for joint in ["shoulder", "elbow"] {
        for column in tdcim_shm_types::telemetry_csv::JOINT_COLUMNS {
            text.push_str(&format!(",{column}_{joint}"));
        }
    }
    text.push('\n');
    for step in 0..2000 {
        let t = step as f64 * 1e-3;
        let phase = std::f64::consts::TAU * t / 2.0;
        let q = [0.5 + 0.02 * phase.sin(), 1.5 + 0.03 * phase.cos()];
        let e = [1e-4 * (3.0 * phase).sin(), -2e-4 * phase.sin()];
        text.push_str(&format!("{t}"));
        for joint in 0..2 {
            text.push_str(&format!(
                ",{},0,{},{},{},0,0",
                q[joint] - e[joint],
                q[joint],
                e[joint],
                2.0 * phase.cos()
            ));
        }
        text.push('\n');
    }
    let path = dir.join("run.csv");
    std::fs::write(&path, text).expect("write csv");
    path
}

#[test]
fn plot_writes_a_png() {
    let dir = TempDir::new("client-plot");
    let csv = synthetic_run_csv(dir.path());
    let png = dir.path().join("fig.png");
    let output = client()
        .arg("plot")
        .arg(&csv)
        .arg("--out")
        .arg(&png)
        .arg("--json")
        .output()
        .expect("plot");
    assert!(output.status.success(), "{}", stderr(&output));
    let bytes = std::fs::read(&png).expect("png written");
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    // IHDR: width and height, big-endian, at bytes 16..24.
    assert_eq!(
        u32::from_be_bytes([bytes[16], bytes[17], bytes[18], bytes[19]]),
        1600
    );
    assert_eq!(
        u32::from_be_bytes([bytes[20], bytes[21], bytes[22], bytes[23]]),
        1000
    );
    let answer: serde_json::Value = serde_json::from_slice(&output.stdout).expect("json");
    let max = answer["runs"][0]["max_abs_error_deg"][1]
        .as_f64()
        .expect("max");
    assert!((max - 2e-4f64.to_degrees()).abs() < 1e-6, "{max}");
}

/// With the real daemon and plant (built by the harness): 10 s of telemetry at 1 kHz in real
/// time (`--cycles 10000`) hold exactly the cycles run — consecutive cycle numbers, 10 000
/// frames, 0 drops; and the deadlines span 10 s minus the periods the daemon skipped after late
/// wake-ups (it never catches up in a burst, so a skipped period has no cycle to record).
#[test]
fn ten_second_recording_of_the_real_daemon_holds_every_cycle() {
    let dir = TempDir::new("client-record10");
    let bin = bin_dir();
    let instance = unique_instance("rec10");
    let scenario = workspace_root().join("scenarios/paper-scara-circle.toml");
    let config = workspace_root().join("daemon/config/paper-scara.toml");
    let config_text = std::fs::read_to_string(&config)
        .expect("config")
        .replace("sensor_timeout_cycles = 10", "sensor_timeout_cycles = 100");
    let config = dir.path().join("tdcimd.toml");
    std::fs::write(&config, config_text).expect("write config");
    let scenario = scenario.display().to_string();
    let config = config.display().to_string();
    let _plant = ChildGuard::spawn(
        "plant",
        &bin.join("tdcim-plant-sim"),
        &["serve", &scenario, "--instance", &instance],
        dir.path(),
    );
    std::thread::sleep(Duration::from_millis(300));
    let mut daemon = ChildGuard::spawn(
        "daemon",
        &bin.join("tdcimd"),
        &["--config", &config, "--instance", &instance],
        dir.path(),
    );
    wait_for_status(&instance, &mut daemon);
    let out = dir.path().join("run.csv");
    let out_text = out.display().to_string();
    let output = run(&[
        "record",
        "--out",
        &out_text,
        "--cycles",
        "10000",
        "--joints",
        "shoulder,elbow",
        "--instance",
        &instance,
        "--json",
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    let summary: serde_json::Value = serde_json::from_slice(&output.stdout).expect("json");
    assert_eq!(summary["ended_by"], "cycles", "{summary}");
    assert_eq!(summary["frames"], 10_000, "{summary}");
    assert_eq!(summary["missing_cycles"], 0, "{summary}");
    assert_eq!(summary["daemon_drops"], 0, "{summary}");
    let first = summary["first_cycle"].as_u64().expect("first");
    assert_eq!(summary["last_cycle"].as_u64(), Some(first + 9_999));
    let text = std::fs::read_to_string(&out).expect("csv");
    assert_eq!(text.lines().count(), 10_001);
    assert!(text.starts_with("t_s,q_rad_shoulder,qd_rad_s_shoulder,q_des_rad_shoulder"));
    daemon.signal(nix::sys::signal::Signal::SIGTERM);
    assert!(daemon.wait_timeout(Duration::from_secs(10)).is_some());
}

/// `upload --splice` and `upload --queue` send the daemon's commit flags, and their answer is
/// what the RT thread did. Lockstep, and the plant pauses itself (`--inject pause-at`) before
/// frames 300 (Ready: the first circle is uploaded and started) and 500 (0.2 s into it). At the
/// second pause the RT thread waits for its next frame and cannot take a hand-over, so both
/// commits come back busy, naming the flag, and nothing changes: the first circle runs to its
/// end. (A splice and a queue that the RT thread takes: `tests/tests/uploads.rs` and the RT
/// loop's table tests.)
#[test]
fn upload_splice_and_queue_send_the_commit_flags_to_the_real_daemon() {
    let dir = TempDir::new("client-flags");
    let bin = bin_dir();
    let instance = unique_instance("flags");
    let scenario = workspace_root()
        .join("scenarios/paper-scara-circle.toml")
        .display()
        .to_string();
    let config_text =
        std::fs::read_to_string(workspace_root().join("daemon/config/paper-scara.toml"))
            .expect("config")
            .replace(
                "sensor_timeout_cycles = 10",
                "sensor_timeout_cycles = 100\nlockstep_timeout_ms = 600000",
            );
    let config = dir.path().join("tdcimd.toml");
    std::fs::write(&config, config_text).expect("write config");
    let config = config.display().to_string();
    let plant = ChildGuard::spawn(
        "plant",
        &bin.join("tdcim-plant-sim"),
        &[
            "serve",
            &scenario,
            "--instance",
            &instance,
            "--lockstep",
            "--watchdog-ms",
            "600000",
            "--inject",
            "pause-at=300",
            "--inject",
            "pause-at=500",
        ],
        dir.path(),
    );
    let mut daemon = ChildGuard::spawn(
        "daemon",
        &bin.join("tdcimd"),
        &["--config", &config, "--instance", &instance, "--lockstep"],
        dir.path(),
    );
    // Ready means the daemon answers a status request (its log's "Init -> Ready" may come
    // before its control service exists). Later progress is read from the daemon's log: every
    // client process is a new control-channel client.
    wait_for_status(&instance, &mut daemon);
    let circle = dir.path().join("circle.csv").display().to_string();
    assert!(run(&["gen", "circle", "--out", &circle]).status.success());
    // `upload` with a commit flag: its exit status and its JSON lines (answer or error).
    let upload = |id: &str, flag: &str| -> (Option<i32>, String) {
        let mut args = vec![
            "upload",
            &circle,
            "--id",
            id,
            "--instance",
            &instance,
            "--json",
        ];
        if !flag.is_empty() {
            args.push(flag);
        }
        let output = run(&args);
        let text = String::from_utf8_lossy(&output.stdout).into_owned() + &stderr(&output);
        (output.status.code(), text)
    };
    let wait_paused = |what: &str| {
        let paused = tdcim_tests::wait_until(Duration::from_secs(60), || plant.is_stopped());
        assert!(paused, "the plant never paused {what}: {}", plant.stderr());
    };
    let resume = || plant.signal(nix::sys::signal::Signal::SIGCONT);

    wait_paused("in Ready");
    let (code, first) = upload("11", "--start");
    assert_eq!(code, Some(0), "{first}");
    assert!(first.contains("\"started\":true"), "{first}");
    resume();
    // 0.2 s into trajectory 11 the plant is paused: the RT thread waits for its next frame and
    // cannot take a hand-over. The daemon's answers name the flags the client sent, and say
    // that nothing changed (never "accepted" for a hand-over the RT thread then drops).
    wait_paused("0.2 s into trajectory 11");
    for (id, flag, what) in [
        ("12", "--splice", "trajectory 12 not spliced onto 11"),
        ("13", "--queue", "trajectory 13 not queued after 11"),
    ] {
        let (code, answer) = upload(id, flag);
        assert_eq!(code, Some(tdcim_client::exit::EXIT_FAILURE), "{answer}");
        assert!(
            answer.contains(&format!(
                "{what}: the RT thread did not take it within 100 ms; nothing changed, retry"
            )),
            "{answer}"
        );
    }
    resume();
    // Trajectory 11 runs on untouched and ends; the daemon then holds its end.
    let ran = tdcim_tests::wait_until(Duration::from_secs(60), || {
        daemon.stderr().contains("Running -> Ready")
    });
    assert!(ran, "trajectory 11 did not end: {}", daemon.stderr());
    let log = daemon.stderr();
    assert!(
        !log.contains("spliced in") && !log.contains("took over"),
        "{log}"
    );
    let output = run(&["status", "--instance", &instance, "--json"]);
    let status: serde_json::Value = serde_json::from_slice(&output.stdout).expect("json");
    assert_eq!(status["trajectory_id"], 11, "{status}");
    assert_eq!(status["state"], "ready", "{status}");
    daemon.signal(nix::sys::signal::Signal::SIGTERM);
    assert!(daemon.wait_timeout(Duration::from_secs(10)).is_some());
}

#[test]
fn unbounded_and_meaningless_inputs_are_refused_with_the_bound() {
    let output = run(&["gen", "hold", "--q", "0", "--duration", "1e9"]);
    assert_eq!(output.status.code(), Some(2), "{}", stderr(&output));
    assert!(
        stderr(&output).contains("gives 100000000001 points, at most 1000000"),
        "{}",
        stderr(&output)
    );
    for (option, value) in [
        ("--max-velocity", "nan"),
        ("--max-velocity", "inf"),
        ("--max-acceleration", "-1"),
    ] {
        let output = run(&[
            "check",
            "x.csv",
            "--joints",
            "a",
            &format!("{option}={value}"),
        ]);
        assert_eq!(output.status.code(), Some(2), "{option} {value}");
        assert!(stderr(&output).contains(option), "{}", stderr(&output));
    }
    let dir = TempDir::new("client-bounds");
    // A BOM is stripped; binary is refused with its position; a huge token is cut.
    let bom = write(dir.path(), "bom.csv", "\u{FEFF}t,a\n0,0\n1,0.1\n");
    let output = run(&["check", &bom, "--joints", "a"]);
    assert!(output.status.success(), "{}", stderr(&output));
    let binary = dir.path().join("bin.csv");
    std::fs::write(&binary, b"t,a\n0,0\n\x7fELF\x00\x01").expect("write");
    let output = client()
        .args(["check", "--joints", "a"])
        .arg(&binary)
        .output()
        .expect("check");
    assert_eq!(output.status.code(), Some(2));
    assert!(
        stderr(&output).contains("bin.csv: line 3, column 1: control character U+007F"),
        "{}",
        stderr(&output)
    );
    let token = "9".repeat(1_000_000) + "x";
    let long = write(dir.path(), "long.csv", &format!("t,a\n0,{token}\n1,0\n"));
    let output = run(&["check", &long, "--joints", "a"]);
    assert_eq!(output.status.code(), Some(2));
    assert!(stderr(&output).len() < 300, "{}", stderr(&output));
    assert!(
        stderr(&output).contains(&format!("`{}…` is not a number", "9".repeat(40))),
        "{}",
        stderr(&output)
    );
    // One row, or more than the capacity: what upload refuses, check refuses.
    let one = write(dir.path(), "one.csv", "t,a\n0,0\n");
    let output = run(&["check", &one, "--joints", "a"]);
    assert_eq!(output.status.code(), Some(2));
    assert!(stderr(&output).contains("1 point; a trajectory needs at least 2"));
    let output = run(&["check", "/dev/zero", "--joints", "a", "--max-points", "10"]);
    assert_eq!(output.status.code(), Some(2), "{}", stderr(&output));
    assert!(
        stderr(&output).contains("/dev/zero: larger than 86016 bytes, the bound for 10 points"),
        "{}",
        stderr(&output)
    );
    // Without --joints and without a daemon, check says what it needs.
    let output = run(&["check", &bom, "--instance", &unique_instance("nocheck")]);
    assert_eq!(output.status.code(), Some(2));
    assert!(
        stderr(&output).contains("give them with --joints a,b (offline), or start tdcimd"),
        "{}",
        stderr(&output)
    );
}

#[test]
fn upload_maps_columns_by_the_daemons_names_and_refuses_unknown_ones() {
    let dir = TempDir::new("client-names");
    let instance = unique_instance("names");
    let stop = Arc::new(AtomicBool::new(false));
    let server = serve_commands(&instance, stop.clone());
    let swapped = write(
        dir.path(),
        "swapped.csv",
        "t,elbow,shoulder\n0,0.1,0.2\n1,0.3,0.4\n",
    );
    let output = run(&["upload", &swapped, "--instance", &instance, "--id", "5"]);
    assert!(output.status.success(), "{}", stderr(&output));
    let foo = write(dir.path(), "foo.csv", "t,foo,bar\n0,0,0\n1,0,0\n");
    let output = run(&["upload", &foo, "--instance", &instance]);
    assert_eq!(output.status.code(), Some(2));
    assert!(
        stderr(&output).contains(
            "foo.csv: line 1: unknown joints `foo`, `bar`, missing joints `shoulder`, `elbow`; \
             the daemon drives shoulder, elbow"
        ),
        "{}",
        stderr(&output)
    );
    // check asks the running daemon for the names.
    let output = run(&["check", &swapped, "--instance", &instance]);
    assert!(output.status.success(), "{}", stderr(&output));
    // A closed stdout: the status was fetched, the report cannot be written; no panic (134).
    let (read_end, write_end) = nix::unistd::pipe().expect("pipe");
    drop(read_end);
    let output = client()
        .args(["status", "--instance", &instance])
        .stdout(std::process::Stdio::from(write_end))
        .stderr(std::process::Stdio::piped())
        .output()
        .expect("status");
    assert_eq!(output.status.code(), Some(0), "{}", stderr(&output));
    assert_eq!(stderr(&output), "");
    stop.store(true, Ordering::Relaxed);
    let kinds = server.join().expect("server thread");
    // The first upload: status, begin, one chunk, commit; the refused one only asked status.
    assert_eq!(
        kinds[..4],
        [
            RequestKind::Status.as_u32(),
            RequestKind::UploadBegin.as_u32(),
            RequestKind::UploadChunk.as_u32(),
            RequestKind::UploadCommit.as_u32()
        ]
    );
    assert_eq!(kinds[4], RequestKind::Status.as_u32());
}

#[test]
fn a_daemon_with_no_free_client_slot_is_busy_not_absent() {
    let instance = unique_instance("busy");
    let node = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .expect("node");
    let name = service_name(&instance, CONTROL_SERVICE).expect("name");
    let service = node
        .service_builder(&name.as_str().try_into().expect("service name"))
        .request_response::<ClientRequest, ClientResponse>()
        .max_servers(1)
        .max_clients(1)
        .create()
        .expect("service");
    let _server = service.server_builder().create().expect("server");
    let _taken = service
        .client_builder()
        .create()
        .expect("the only client slot");
    let output = run(&["status", "--instance", &instance]);
    assert_eq!(output.status.code(), Some(1), "{}", stderr(&output));
    assert!(
        stderr(&output).contains("is busy: all 1 client slots are taken"),
        "{}",
        stderr(&output)
    );
}

/// `status --wait` retries until a daemon answers, then says none serves the instance (exit 3);
/// the instance comes from `$TDCIM_INSTANCE` when `--instance` is not given.
#[test]
fn status_wait_gives_up_on_an_instance_nobody_serves() {
    let instance = unique_instance("nobody");
    let output = client()
        .env("TDCIM_INSTANCE", &instance)
        .args(["status", "--wait", "300ms"])
        .output()
        .expect("run tdcim-client");
    assert_eq!(output.status.code(), Some(3), "{}", stderr(&output));
    assert!(
        stderr(&output).contains(&format!("no tdcimd serves `{instance}/tdcim/control`")),
        "{}",
        stderr(&output)
    );
}
