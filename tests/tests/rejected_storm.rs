//! The running motion is untouched by any rejected request (issue 12): a lockstep pair
//! (`tdcim-plant-sim serve` and `tdcimd`, real processes over iceoryx2) runs the paper's SCARA
//! circle twice with `--telemetry-csv`, once undisturbed and once under a storm of
//! `tdcim-client` processes (and raw requests a client binary would never send) that must all
//! be refused: bad trajectory files, unstable or meaningless parameters, setpoints out of
//! limits, start and reset while running, unknown commands. Every refusal has its exit code (2:
//! the input is wrong; 1: refused in this state) and a message naming the cause, and the
//! Running rows of the two runs are bit-identical.
//!
//! Nothing here races the clock. The plant pauses itself (`--inject pause-at=N`, lockstep: it
//! stops before publishing frame N, so the loop waits in Running at a known cycle with the
//! simulated clock frozen) while the state-dependent part of the storm runs, so "start while
//! running" is refused in Running whatever the machine's speed; the rest of the storm is refused
//! in any state and runs again, concurrently, while the loop moves after `SIGCONT`. Timeouts
//! are failure bounds only.

#![allow(clippy::unwrap_used)] // Tests may unwrap: a panic is the failure report.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use iceoryx2::prelude::*;
use nix::sys::signal::Signal;
use tdcim_shm_types::*;
use tdcim_tests::*;

const SCENARIO: &str = "scenarios/paper-scara-circle.toml";
/// The plant pauses before this frame: 1.5 s into the 4 s circle (Running starts at the first
/// frame, `--trajectory` autostarts).
const PAUSE_AT_FRAME: u64 = 1500;

/// The daemon's configuration: the paper's, with its recorder in `dir` and a lockstep timeout
/// far beyond any pause of the plant (the RT thread waits for the paused plant's next frame
/// instead of counting it missed).
fn config(dir: &TempDir) -> PathBuf {
    let text =
        std::fs::read_to_string(workspace_root().join("daemon/config/paper-scara.toml")).unwrap();
    let text = text.replace(
        "sensor_timeout_cycles = 10",
        "sensor_timeout_cycles = 100\nlockstep_timeout_ms = 600000",
    );
    let text = format!(
        "{text}\n[recorder]\ndir = \"{}\"\nwindow_s = 1.0\npost_s = 0.1\n",
        dir.path().join("recordings").display()
    );
    let path = dir.path().join("tdcimd.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// One run of the pair: plant (paused before `pause_at` if given) and daemon running the
/// circle, CSV at `dir/daemon.csv`.
struct Pair {
    plant: ChildGuard,
    daemon: ChildGuard,
    csv: PathBuf,
    instance: String,
}

fn start_pair(dir: &TempDir, test: &str, pause_at: Option<u64>) -> Pair {
    let instance = instance(test);
    let config = config(dir).display().to_string();
    let csv = dir.path().join("daemon.csv");
    let csv_text = csv.display().to_string();
    let pause = pause_at.map(|frame| format!("pause-at={frame}"));
    // The drive watchdog is not under test: a loaded machine may deschedule the daemon longer
    // than its default 50 ms, and a lockstep plant that cuts the torque then perturbs the run.
    let mut plant_args = vec![
        "serve",
        SCENARIO,
        "--lockstep",
        "--instance",
        &instance,
        "--watchdog-ms",
        "600000",
    ];
    if let Some(pause) = &pause {
        plant_args.extend(["--inject", pause]);
    }
    let plant = ChildGuard::spawn(
        "plant",
        &bin_dir().join("tdcim-plant-sim"),
        &plant_args,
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
            SCENARIO,
            "--instance",
            &instance,
            "--telemetry-csv",
            &csv_text,
        ],
        dir.path(),
    );
    Pair {
        plant,
        daemon,
        csv,
        instance,
    }
}

/// Waits for the circle to end ("Running -> Ready" in the daemon's log), stops both processes
/// cleanly and returns the CSV and the daemon's log.
fn finish(mut pair: Pair) -> (Csv, String) {
    let done = wait_until(Duration::from_secs(120), || {
        pair.daemon.stderr().contains("Running -> Ready")
    });
    assert!(done, "the circle did not end:\n{}", pair.daemon.stderr());
    for guard in [&mut pair.daemon, &mut pair.plant] {
        guard.signal(Signal::SIGTERM);
        let status = guard.wait_timeout(Duration::from_secs(20));
        assert!(
            status.is_some_and(|status| status.success()),
            "{} did not exit cleanly:\n{}",
            guard.name(),
            guard.stderr()
        );
    }
    (Csv::read(&pair.csv), pair.daemon.stderr())
}

/// The Running rows of a run: (cycle, then per joint q, qd, q_des, tau, then state), as text:
/// the CSV writes the shortest representation that reads back to the same bits, so equal text
/// is equal bits.
fn running_rows(csv: &Csv) -> Vec<Vec<String>> {
    let mut columns = vec![csv.column("cycle"), csv.column("t_s")];
    for joint in ["shoulder", "elbow"] {
        for prefix in ["q_rad", "qd_rad_s", "q_des_rad", "tau_nm"] {
            columns.push(csv.column(&format!("{prefix}_{joint}")));
        }
    }
    let state = csv.column("state");
    columns.push(state);
    csv.rows
        .iter()
        .filter(|row| row.len() == csv.header.len())
        .filter(|row| row[state] == STATE_RUNNING.to_string())
        .map(|row| columns.iter().map(|&column| row[column].clone()).collect())
        .collect()
}

/// One `tdcim-client` invocation of the storm and what it must answer.
struct Expect {
    args: Vec<String>,
    code: i32,
    /// Every one of these must be in its stderr.
    message: Vec<String>,
}

fn expect(args: &[&str], code: i32, message: &[&str]) -> Expect {
    Expect {
        args: args.iter().map(|arg| arg.to_string()).collect(),
        code,
        message: message.iter().map(|part| part.to_string()).collect(),
    }
}

/// Starts every client of `storm` at once (a storm, not a sequence), then checks each one's
/// exit code and message.
fn fire(storm: &[Expect], instance: &str) {
    let children: Vec<Child> = storm
        .iter()
        .map(|case| {
            Command::new(bin_dir().join("tdcim-client"))
                .args(&case.args)
                .args(["--instance", instance, "--timeout-ms", "60000"])
                .current_dir(workspace_root())
                .stdin(Stdio::null())
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    let mut failures = Vec::new();
    for (case, child) in storm.iter().zip(children) {
        let output = child.wait_with_output().unwrap();
        let stderr = String::from_utf8_lossy(&output.stderr);
        let stdout = String::from_utf8_lossy(&output.stdout);
        let code = output.status.code();
        let missing: Vec<&String> = case
            .message
            .iter()
            .filter(|part| !stderr.contains(part.as_str()))
            .collect();
        if code != Some(case.code) || !missing.is_empty() {
            failures.push(format!(
                "tdcim-client {}: exit {code:?} (want {}), stderr {stderr:?}, stdout {stdout:?}, \
                 missing {missing:?}",
                case.args.join(" "),
                case.code
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// The trajectory files of the storm, in `dir`. `q0` is where the arm is (the circle's start).
fn files(dir: &Path, q0: [f64; 2]) -> Vec<(&'static str, PathBuf)> {
    let (s, e) = (q0[0], q0[1]);
    let texts: Vec<(&str, Vec<u8>)> =
        vec![
        (
            "nonfinite.csv",
            format!("t,shoulder,elbow\n0,{s},{e}\n1,nan,{e}\n").into_bytes(),
        ),
        (
            "outside.csv",
            format!("t,shoulder,elbow\n0,{s},{e}\n1,3.0,{e}\n").into_bytes(),
        ),
        (
            "unknown.csv",
            format!("t,foo,bar\n0,{s},{e}\n1,{s},{e}\n").into_bytes(),
        ),
        (
            "missing.csv",
            format!("t,shoulder\n0,{s}\n1,{s}\n").into_bytes(),
        ),
        ("binary.csv", b"t,shoulder,elbow\n0,\x00\x01\x02\xff\n".to_vec()),
        (
            // Every number finite, the curve not: a time step of 1e-300 s.
            "overflow.csv",
            format!("t,shoulder,elbow\n0,{s},{e}\n1e-300,{},{e}\n1,{s},{e}\n", s + 0.001)
                .into_bytes(),
        ),
        (
            "nonfinite.json",
            format!(
                "{{\"joints\": [\"shoulder\", \"elbow\"], \"points\": [{{\"t\": 0, \"q\": [{s}, \
                 {e}]}}, {{\"t\": 1, \"q\": [1e999, {e}]}}]}}"
            )
            .into_bytes(),
        ),
        (
            "stream-outside.csv",
            format!("t,shoulder,elbow\n0,2.6,{e}\n").into_bytes(),
        ),
        // A valid file: refused only by the state (a `--trajectory` runs).
        (
            "valid.csv",
            format!("t,shoulder,elbow\n0,{s},{e}\n1,{s},{e}\n").into_bytes(),
        ),
        (
            "stream-valid.csv",
            format!("t,shoulder,elbow\n0,{s},{e}\n").into_bytes(),
        ),
    ];
    texts
        .into_iter()
        .map(|(name, bytes)| {
            let path = dir.join(name);
            std::fs::write(&path, bytes).unwrap();
            (name, path)
        })
        .collect()
}

/// Requests refused whatever the state: the input itself is wrong (exit 2).
fn stateless_storm(files: &[(&str, PathBuf)]) -> Vec<Expect> {
    let file = |name: &str| {
        files
            .iter()
            .find(|(file_name, _)| *file_name == name)
            .unwrap()
            .1
            .display()
            .to_string()
    };
    let (nonfinite, outside, unknown, missing, binary, overflow, json, stream_outside) = (
        file("nonfinite.csv"),
        file("outside.csv"),
        file("unknown.csv"),
        file("missing.csv"),
        file("binary.csv"),
        file("overflow.csv"),
        file("nonfinite.json"),
        file("stream-outside.csv"),
    );
    vec![
        // Trajectory files (refused by the client against the daemon's names and limits).
        expect(
            &["upload", &nonfinite],
            2,
            &["nonfinite.csv: line 3, column 3: `nan` is not a finite number"],
        ),
        expect(
            &["upload", &outside, "--start"],
            2,
            &["(line 3): point 1, joint shoulder: position 3.0 rad exceeds limit 2.5 rad"],
        ),
        expect(&["upload", &unknown], 2, &["foo", "bar", "shoulder"]),
        expect(&["upload", &missing, "--queue"], 2, &["elbow"]),
        expect(&["upload", &binary, "--splice"], 2, &["binary"]),
        expect(&["upload", &overflow], 2, &["not a finite number"]),
        expect(
            &["upload", &json],
            2,
            &["nonfinite.json: line 1, column 124: number out of range"],
        ),
        // Not a rejected input but a failed read (exit 1, other failure), naming the path.
        expect(
            &["upload", "/nonexistent/traj.csv"],
            1,
            &["cannot read /nonexistent/traj.csv: No such file or directory"],
        ),
        // Setpoints out of limits.
        expect(
            &["stream", &stream_outside],
            2,
            &["stream-outside.csv", "line 2", "joint shoulder", "2.6"],
        ),
        // Parameters the daemon refuses (the rate bound, the joint count) ...
        expect(
            &["set-params", "--kd", "2500,20"],
            2,
            &[
                "set-params rejected (invalid-argument): joint shoulder: kd 2500 with 1000 Hz: \
                 kd*dt = 2.5 exceeds 2.0",
                "bound kd < 2000",
            ],
        ),
        expect(
            &["set-params", "--kd", "20,0"],
            2,
            &["joint elbow: kd 0 with 1000 Hz: kd*dt = 0 must be > 0"],
        ),
        expect(
            &["set-params", "--kp", "100,4000000"],
            2,
            &["joint elbow: kp 4000000 with 1000 Hz and kd 20: kp*dt^2 = 4 exceeds 4 - 2*kd*dt"],
        ),
        expect(
            &["set-params", "--kd", "1e308,20", "--kp", "100,100"],
            2,
            &["joint shoulder: kd 1e308 with 1000 Hz: kd*dt = 1e305 exceeds 2.0"],
        ),
        expect(
            &["set-params", "--kd", "20"],
            2,
            &["the request carries 1 joints, the daemon drives 2"],
        ),
        expect(
            &["set-params", "--mbar", "0.03,0.0058,0.01"],
            2,
            &["the request carries 3 joints, the daemon drives 2"],
        ),
        // ... and the ones the client refuses before sending (NaN, <= 0, inf, unknown).
        expect(
            &["set-params", "--kp", "nan,100"],
            2,
            &["--kp", "`nan` is not a finite number"],
        ),
        expect(
            &["set-params", "--mbar=-0.03,0.0058"],
            2,
            &["--mbar", "-0.03 is invalid, expected a finite number > 0"],
        ),
        expect(
            &["set-params", "--mbar", "0,0.0058"],
            2,
            &["--mbar", "0 is invalid, expected a finite number > 0"],
        ),
        expect(
            &["set-params", "--mbar", "inf,0.0058"],
            2,
            &["--mbar", "`inf` is not a finite number"],
        ),
        expect(
            &["set-params", "--torque-limit", "0,10"],
            2,
            &["--torque-limit", "expected a number > 0 or inf"],
        ),
        expect(
            &["set-params", "--tde-cutoff", "nan"],
            2,
            &["--tde-cutoff", "`nan` is not a finite number"],
        ),
        expect(
            &["set-params", "--controller", "bangbang"],
            2,
            &["--controller bangbang: expected tdc, tdcim or pd"],
        ),
        expect(&["set-params"], 2, &["nothing to set"]),
        // Unknown things.
        expect(&["frobnicate"], 2, &["frobnicate"]),
        expect(&["status", "--bogus"], 2, &["--bogus"]),
        expect(
            &["start", "--id", "abc"],
            2,
            &["invalid value 'abc' for '--id <ID>'"],
        ),
    ]
}

/// Requests refused because a trajectory runs (exit 1: valid, but not now).
fn running_storm(files: &[(&str, PathBuf)]) -> Vec<Expect> {
    let file = |name: &str| {
        files
            .iter()
            .find(|(file_name, _)| *file_name == name)
            .unwrap()
            .1
            .display()
            .to_string()
    };
    let (valid, stream_valid) = (file("valid.csv"), file("stream-valid.csv"));
    vec![
        expect(
            &["start"],
            1,
            &["start rejected (invalid-state): start is not allowed in state running"],
        ),
        expect(
            &["start", "--id", "4242"],
            1,
            &["start rejected (invalid-state): start is not allowed in state running"],
        ),
        expect(
            &["reset"],
            1,
            &["reset-fault rejected (invalid-state): reset-fault is not allowed in state running"],
        ),
        expect(
            &["upload", &valid],
            1,
            &[
                "upload-commit rejected (invalid-state)",
                "runs but was not uploaded",
            ],
        ),
        expect(
            &["stream", &stream_valid],
            1,
            &[
                "stream-setpoint rejected (invalid-state): stream setpoints are not allowed in \
                 state running (a trajectory runs; stop it first)",
            ],
        ),
    ]
}

/// A control-channel client for requests `tdcim-client` would never send.
struct Raw {
    _node: Node<ipc::Service>,
    client: iceoryx2::port::client::Client<ipc::Service, ClientRequest, (), ClientResponse, ()>,
    next_id: u32,
}

impl Raw {
    fn connect(instance: &str) -> Raw {
        set_log_level(LogLevel::Error);
        let node = NodeBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .unwrap();
        let name = service_name(instance, CONTROL_SERVICE).unwrap();
        let name: ServiceName = name.as_str().try_into().unwrap();
        let mut service = None;
        let found = wait_until(Duration::from_secs(60), || {
            service = node
                .service_builder(&name)
                .request_response::<ClientRequest, ClientResponse>()
                .open()
                .ok();
            service.is_some()
        });
        assert!(found, "no control service on {instance}");
        let client = service.unwrap().client_builder().create().unwrap();
        Raw {
            _node: node,
            client,
            next_id: 1,
        }
    }

    fn call(&mut self, mut request: ClientRequest) -> ClientResponse {
        self.next_id += 1;
        request.request_id = self.next_id;
        let pending = self.client.send_copy(request).unwrap();
        let mut response = None;
        let answered = wait_until(Duration::from_secs(60), || {
            if let Ok(Some(sample)) = pending.receive() {
                response = Some(*sample.payload());
            }
            response.is_some()
        });
        assert!(answered, "no answer to request kind {}", request.kind);
        response.unwrap()
    }

    fn status(&mut self) -> StatusReport {
        self.call(ClientRequest::new(RequestKind::Status, 0, 0))
            .status
    }
}

/// Raw requests: each must be refused with this code and message.
fn raw_storm(raw: &mut Raw) {
    let set_params = |mask: u32| {
        let mut request = ClientRequest::new(RequestKind::SetParams, 0, 2);
        request.param_mask = mask;
        request.params.mbar[..2].copy_from_slice(&[0.03, 0.0058]);
        request.params.kd_per_s[..2].copy_from_slice(&[20.0, 20.0]);
        request.params.kp_per_s2[..2].copy_from_slice(&[100.0, 100.0]);
        request.params.torque_limit_nm[..2].copy_from_slice(&[20.0, 10.0]);
        request
    };
    let mut cases: Vec<(&str, ClientRequest, u32, &str)> = Vec::new();
    let mut unknown_kind = ClientRequest::new(RequestKind::Status, 0, 0);
    unknown_kind.kind = 999;
    cases.push((
        "unknown kind",
        unknown_kind,
        REJECT_BAD_REQUEST,
        "unknown request kind 999",
    ));
    let mut bad_magic = ClientRequest::new(RequestKind::Start, 0, 0);
    bad_magic.header.magic ^= 1;
    cases.push((
        "bad magic",
        bad_magic,
        REJECT_BAD_REQUEST,
        "bad request header",
    ));
    let mut nan_mbar = set_params(PARAM_MBAR);
    nan_mbar.params.mbar[1] = f64::NAN;
    cases.push((
        "NaN mbar",
        nan_mbar,
        REJECT_INVALID_ARGUMENT,
        "joint elbow: mbar = NaN is invalid, expected a finite number > 0",
    ));
    let mut negative_mbar = set_params(PARAM_MBAR);
    negative_mbar.params.mbar[0] = -0.03;
    cases.push((
        "negative mbar",
        negative_mbar,
        REJECT_INVALID_ARGUMENT,
        "joint shoulder: mbar = -0.03 is invalid, expected a finite number > 0",
    ));
    let mut inf_kp = set_params(PARAM_KP);
    inf_kp.params.kp_per_s2[0] = f64::INFINITY;
    cases.push((
        "infinite kp",
        inf_kp,
        REJECT_INVALID_ARGUMENT,
        "joint shoulder: kp = inf is invalid, expected a finite number >= 0",
    ));
    let mut nan_torque = set_params(PARAM_TORQUE_LIMIT);
    nan_torque.params.torque_limit_nm[1] = f64::NAN;
    cases.push((
        "NaN torque limit",
        nan_torque,
        REJECT_INVALID_ARGUMENT,
        "joint elbow: torque_limit_nm = NaN is invalid",
    ));
    let mut negative_cutoff = set_params(PARAM_TDE_CUTOFF);
    negative_cutoff.params.tde_cutoff_hz = -5.0;
    cases.push((
        "negative cut-off",
        negative_cutoff,
        REJECT_INVALID_ARGUMENT,
        "tde_cutoff_hz = -5 is invalid, expected a finite number > 0",
    ));
    let mut controller = set_params(PARAM_CONTROLLER);
    controller.params.controller = 7;
    cases.push((
        "unknown controller",
        controller,
        REJECT_INVALID_ARGUMENT,
        "controller 7 is unknown",
    ));
    cases.push((
        "unknown param bit",
        set_params(PARAM_KD | (1 << 20)),
        REJECT_INVALID_ARGUMENT,
        "param_mask 0x100002 has unknown bits 0x100000",
    ));
    cases.push((
        "empty param mask",
        set_params(0),
        REJECT_INVALID_ARGUMENT,
        "param_mask is 0: nothing to change",
    ));
    let mut too_many = ClientRequest::new(RequestKind::StreamSetpoint, 0, 2);
    too_many.n_points = MAX_POINTS_PER_CHUNK as u32 + 1;
    cases.push((
        "too many points",
        too_many,
        REJECT_BAD_REQUEST,
        "points in one request, at most",
    ));
    let mut chunk = ClientRequest::new(RequestKind::UploadChunk, 0, 2);
    chunk.trajectory_id = 77;
    chunk.n_points = 1;
    cases.push(("chunk without begin", chunk, REJECT_UPLOAD_SEQUENCE, "77"));
    let mut failures = Vec::new();
    for (what, request, code, message) in cases {
        let response = raw.call(request);
        if response.is_accepted()
            || response.reject_code != code
            || !response.message().contains(message)
        {
            failures.push(format!(
                "{what}: accepted {}, code {} (want {code}), message {:?} (want {message:?})",
                response.is_accepted(),
                response.reject_code,
                response.message()
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn a_storm_of_rejected_requests_leaves_the_running_motion_bit_identical() {
    let arm = tdcim_control::trajectory::PlanarArm2 {
        link1_m: 0.35,
        link2_m: 0.2,
    };
    // The circle's start (centre 0.35, 0.2, radius 0.01, start angle 0): where the arm is.
    let (q0, _, _) = arm.inverse_kinematics([0.36, 0.2], [0.0; 2], [0.0; 2], 1.0);

    // Undisturbed.
    let quiet_dir = TempDir::new("storm-quiet");
    let quiet = start_pair(&quiet_dir, "stormq", None);
    let (quiet_csv, quiet_log) = finish(quiet);
    let quiet_rows = running_rows(&quiet_csv);
    assert!(
        quiet_rows.len() > 3900,
        "{} Running rows:\n{quiet_log}",
        quiet_rows.len()
    );

    // Under the storm.
    let dir = TempDir::new("storm");
    let files = files(dir.path(), q0);
    let pair = start_pair(&dir, "storms", Some(PAUSE_AT_FRAME));
    let paused = wait_until(Duration::from_secs(120), || pair.plant.is_stopped());
    assert!(
        paused,
        "the plant never paused:\n{}\n{}",
        pair.plant.stderr(),
        pair.daemon.stderr()
    );
    let mut raw = Raw::connect(&pair.instance);
    let status = raw.status();
    assert_eq!(
        status.state,
        STATE_RUNNING,
        "not running at the pause:\n{}",
        pair.daemon.stderr()
    );
    let cycle_at_pause = status.cycle;
    // While the loop waits in Running: everything, the state-dependent part included.
    let mut storm = running_storm(&files);
    storm.extend(stateless_storm(&files));
    fire(&storm, &pair.instance);
    raw_storm(&mut raw);
    let status = raw.status();
    assert_eq!(
        (status.state, status.cycle),
        (STATE_RUNNING, cycle_at_pause),
        "the paused loop moved"
    );
    // Again while the loop moves (refused in any state, so the timing does not matter).
    pair.plant.signal(Signal::SIGCONT);
    fire(&stateless_storm(&files), &pair.instance);
    raw_storm(&mut raw);
    drop(raw);
    let (storm_csv, storm_log) = finish(pair);
    let storm_rows = running_rows(&storm_csv);

    assert!(
        !storm_log.contains("controller parameters applied"),
        "a set-params reached the loop:\n{storm_log}"
    );
    assert!(
        !storm_log.contains("ignored in state"),
        "a request reached the loop:\n{storm_log}"
    );
    assert_eq!(
        storm_rows.len(),
        quiet_rows.len(),
        "Running rows: {} under the storm, {} undisturbed",
        storm_rows.len(),
        quiet_rows.len()
    );
    let first_difference = quiet_rows
        .iter()
        .zip(&storm_rows)
        .position(|(quiet, storm)| quiet != storm);
    assert_eq!(
        first_difference,
        None,
        "Running rows differ (cycle, t, per joint q, qd, q_des, tau, state): undisturbed {:?}, \
         under the storm {:?}",
        first_difference.map(|row| &quiet_rows[row]),
        first_difference.map(|row| &storm_rows[row])
    );
    // No row of the storm run left Running for a fault or missed a frame.
    let (state, flags) = (storm_csv.column("state"), storm_csv.column("flags"));
    for row in storm_csv
        .rows
        .iter()
        .filter(|row| row.len() == storm_csv.header.len())
    {
        assert_ne!(row[state], STATE_FAULT.to_string(), "a fault: {row:?}");
        // The motion under test: a Ready row at the end may miss its frame when the daemon
        // stops (on SIGTERM a lockstep cycle waits only 20 ms for the plant's answer).
        if row[state] != STATE_RUNNING.to_string() {
            continue;
        }
        let row_flags: u32 = row[flags].parse().unwrap();
        assert_eq!(
            row_flags & TELEMETRY_FLAG_SENSOR_MISS,
            0,
            "a missed frame: {row:?}"
        );
    }
}
