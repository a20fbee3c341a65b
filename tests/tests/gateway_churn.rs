//! Client churn against the real daemon: hundreds of short-lived `tdcim-client status`
//! processes in a row, some of them SIGKILLed mid-request, must not take the daemon down.
//!
//! iceoryx2 0.9.3's request-response server never frees the connection of a client that went
//! away when the service has fire-and-forget requests disabled (`Receiver::
//! prepare_connection_removal` in `port/details/receiver.rs` does nothing without an expired
//! connection buffer), so the 137th distinct client (8 clients + the expired connection buffer
//! of 128) hit `fatal_panic!("… Internal connection storage capacity exceeded.")` in
//! `Receiver::create`, which aborts the daemon (its panic hook aborts). The daemon here runs in real
//! time (no lockstep: the clients need the CPU), with the plant; its state does not matter,
//! only that it lives and answers. No wall-clock assertion: the counts are the check.
//!
//! Concurrency: 30 client processes at once (uploads, status, stop) against one daemon. Every
//! one is served or told "busy"; none gets "no tdcimd serves"; every upload that succeeds was
//! validated on exactly its own points (the commit's points checksum), so uploads running side
//! by side never see each other's chunks.

#![allow(clippy::unwrap_used)] // Tests may unwrap: a panic is the failure report.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use tdcim_shm_types::*;

use tdcim_tests::*;

const SCENARIO: &str = "scenarios/paper-scara-circle.toml";
/// Clients that run to completion; more than twice the 136 connections that crashed 0.9.3.
const N_CLIENTS: usize = 320;
/// Every this many clients, one more is SIGKILLed while it connects or waits for its answer.
const KILL_EVERY: usize = 8;

/// Runs one `tdcim-client status`; `kill_after`: SIGKILL it after that long instead.
fn client_status(bin: &Path, instance: &str, kill_after: Option<Duration>) -> Option<i32> {
    let mut child = Command::new(bin.join("tdcim-client"))
        .args(["status", "--instance", instance, "--timeout-ms", "5000"])
        .current_dir(workspace_root())
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    if let Some(delay) = kill_after {
        std::thread::sleep(delay);
        let _ = child.kill();
        let _ = child.wait();
        return None;
    }
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status.code();
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            return Some(-1);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

#[test]
fn hundreds_of_short_lived_and_sigkilled_clients_leave_the_daemon_serving() {
    let bin = bin_dir();
    let dir = TempDir::new("gateway-churn");
    let instance = instance("gateway-churn");
    // The paper config with the flight recorder in the test's directory (on this non-RT
    // machine the daemon may well fault on sensor loss meanwhile; that does not matter here).
    let text =
        std::fs::read_to_string(workspace_root().join("daemon/config/paper-scara.toml")).unwrap();
    let config_path = dir.path().join("tdcimd.toml");
    std::fs::write(
        &config_path,
        format!("{text}\n[recorder]\ndir = \"{}\"\n", dir.path().display()),
    )
    .unwrap();
    let config = config_path.display().to_string();
    let _plant = ChildGuard::spawn(
        "plant",
        &bin.join("tdcim-plant-sim"),
        &["serve", SCENARIO, "--instance", &instance],
        dir.path(),
    );
    let mut daemon = ChildGuard::spawn(
        "daemon",
        &bin.join("tdcimd"),
        &["--config", &config, "--instance", &instance],
        dir.path(),
    );
    assert!(
        wait_until(Duration::from_secs(30), || client_status(
            &bin, &instance, None
        ) == Some(0)),
        "the daemon never answered:\n{}",
        daemon.stderr()
    );

    let mut n_ok = 0;
    let mut n_failed = 0;
    let mut n_killed = 0;
    for client_idx in 0..N_CLIENTS {
        if client_idx % KILL_EVERY == 0 {
            // 0–9 ms: before, during and after its request, depending on the machine.
            let delay = Duration::from_millis((client_idx / KILL_EVERY % 10) as u64);
            client_status(&bin, &instance, Some(delay));
            n_killed += 1;
        }
        match client_status(&bin, &instance, None) {
            Some(0) => n_ok += 1,
            _ => n_failed += 1,
        }
        assert!(
            daemon.is_running(),
            "the daemon died after {n_ok} answered, {n_failed} failed and {n_killed} killed \
             clients:\n{}",
            daemon.stderr()
        );
    }
    println!("{n_ok} clients answered, {n_failed} failed, {n_killed} SIGKILLed");
    // Still alive and answering after all of them.
    assert_eq!(
        client_status(&bin, &instance, None),
        Some(0),
        "no status after the churn:\n{}",
        daemon.stderr()
    );
    assert!(daemon.is_running(), "{}", daemon.stderr());
    // A SIGKILLed client may take a client slot until its node is cleaned up; a status in a
    // cycle with all slots taken fails and the next one works. More is a leak.
    assert!(
        n_failed <= n_killed,
        "{n_failed} of {N_CLIENTS} status requests failed ({n_killed} clients SIGKILLed)"
    );
    let stderr = daemon.stderr();
    assert!(!stderr.contains("panicked"), "{stderr}");
}

/// The position the daemon holds (`q_des` of its newest telemetry frame, in Ready).
fn held_position(instance: &str) -> [f64; 2] {
    set_log_level(LogLevel::Error);
    let node = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .unwrap();
    let name = service_name(instance, TELEMETRY_SERVICE).unwrap();
    let name: ServiceName = name.as_str().try_into().unwrap();
    let mut service = None;
    wait_until(Duration::from_secs(30), || {
        service = node
            .service_builder(&name)
            .publish_subscribe::<TelemetryFrame>()
            .open()
            .ok();
        service.is_some()
    });
    let subscriber = service
        .expect("no telemetry service")
        .subscriber_builder()
        .create()
        .unwrap();
    let mut newest = None;
    wait_until(Duration::from_secs(30), || {
        while let Ok(Some(sample)) = subscriber.receive() {
            newest = Some(*sample.payload());
        }
        newest.is_some_and(|frame: TelemetryFrame| frame.state == STATE_READY)
    });
    let frame = newest.expect("no telemetry");
    assert_eq!(frame.state, STATE_READY, "not holding");
    [frame.q_des_rad[0], frame.q_des_rad[1]]
}

/// Upload `idx`: a rest-to-rest move of its own size and point count from `from` and back
/// (written in shortest round-trip form, so the client reads back these exact numbers).
fn upload_points(idx: usize, from: [f64; 2]) -> Vec<TrajPoint> {
    let n = 40 + idx;
    let amplitude_rad = 0.002 * (idx + 1) as f64;
    (0..=n)
        .map(|k| {
            let s = k as f64 / n as f64;
            let bump = (std::f64::consts::PI * s).sin().powi(2);
            let mut point = TrajPoint::zeroed();
            point.t_s = s * 2.0;
            point.q_rad[0] = from[0] + amplitude_rad * bump;
            point.q_rad[1] = from[1] - amplitude_rad * bump;
            point
        })
        .collect()
}

enum Role {
    Upload {
        id: u32,
        checksum: u64,
        n_points: usize,
    },
    Status,
    Stop,
}

#[test]
fn thirty_concurrent_clients_are_served_and_uploads_never_disturb_each_other() {
    let bin = bin_dir();
    let dir = TempDir::new("gateway-concurrent");
    let instance = instance("gateway-concurrent");
    let text =
        std::fs::read_to_string(workspace_root().join("daemon/config/paper-scara.toml")).unwrap();
    let config_path = dir.path().join("tdcimd.toml");
    std::fs::write(
        &config_path,
        format!("{text}\n[recorder]\ndir = \"{}\"\n", dir.path().display()),
    )
    .unwrap();
    let config = config_path.display().to_string();
    // Lockstep: the loop holds still in Ready whatever the load (no sensor deadlines).
    let _plant = ChildGuard::spawn(
        "plant",
        &bin.join("tdcim-plant-sim"),
        &["serve", SCENARIO, "--lockstep", "--instance", &instance],
        dir.path(),
    );
    let mut daemon = ChildGuard::spawn(
        "daemon",
        &bin.join("tdcimd"),
        &["--config", &config, "--lockstep", "--instance", &instance],
        dir.path(),
    );
    let held = held_position(&instance);

    let mut roles = Vec::new();
    for idx in 0..30 {
        roles.push(match idx % 2 {
            0 => {
                let points = upload_points(idx, held);
                let mut csv = String::from("t,shoulder,elbow\n");
                for point in &points {
                    csv += &format!("{},{},{}\n", point.t_s, point.q_rad[0], point.q_rad[1]);
                }
                std::fs::write(dir.path().join(format!("upload-{idx}.csv")), csv).unwrap();
                Role::Upload {
                    id: 1000 + idx as u32,
                    checksum: tdcimd::upload::points_checksum(&points, 2),
                    n_points: points.len(),
                }
            }
            1 if idx % 3 == 0 => Role::Stop,
            _ => Role::Status,
        });
    }
    let children: Vec<_> = roles
        .iter()
        .enumerate()
        .map(|(idx, role)| {
            let file = dir.path().join(format!("upload-{idx}.csv"));
            let file = file.display().to_string();
            let id_text;
            let mut args = vec!["--instance", &instance, "--timeout-ms", "20000"];
            match role {
                Role::Upload { id, .. } => {
                    id_text = id.to_string();
                    // JSON: the commit's own message (with its points checksum) is a field.
                    args.extend(["--json", "upload", file.as_str(), "--id", id_text.as_str()]);
                }
                Role::Status => args.push("status"),
                Role::Stop => args.push("stop"),
            }
            Command::new(bin.join("tdcim-client"))
                .args(&args)
                .current_dir(workspace_root())
                .stdin(Stdio::null())
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    let mut uploaded = Vec::new();
    let (mut n_busy, mut n_served) = (0, 0);
    for (child, role) in children.into_iter().zip(&roles) {
        let output = child.wait_with_output().unwrap();
        let stdout = String::from_utf8_lossy(&output.stdout);
        let stderr = String::from_utf8_lossy(&output.stderr);
        let what = format!(
            "exit {:?}\nstdout: {stdout}\nstderr: {stderr}",
            output.status.code()
        );
        assert!(!stderr.contains("no tdcimd serves"), "{what}");
        assert_ne!(output.status.code(), Some(3), "unreachable: {what}");
        if !output.status.success() {
            // The only acceptable refusal: a limit, said as such.
            assert!(stderr.contains("busy"), "{what}");
            n_busy += 1;
            continue;
        }
        n_served += 1;
        if let Role::Upload {
            id,
            checksum,
            n_points,
        } = role
        {
            let compact: String = stdout.chars().filter(|c| !c.is_whitespace()).collect();
            assert!(
                compact.contains(&format!("\"trajectory_id\":{id}"))
                    && compact.contains(&format!("\"points\":{n_points}")),
                "{what}"
            );
            assert!(
                stdout.contains(&format!("(points checksum {checksum:016x})")),
                "trajectory {id} was validated on other points: {what}"
            );
            uploaded.push(*id);
        }
    }
    println!(
        "{n_served} clients served, {n_busy} told busy, {} of 15 uploads committed",
        uploaded.len()
    );
    assert!(!uploaded.is_empty(), "no upload succeeded");
    assert!(daemon.is_running(), "{}", daemon.stderr());
    // The last commit is the committed trajectory, and it is one of them.
    let output = Command::new(bin.join("tdcim-client"))
        .args(["--instance", &instance, "status", "--json"])
        .current_dir(workspace_root())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "{stdout}");
    assert!(
        uploaded
            .iter()
            .any(|id| stdout.contains(&format!("\"trajectory_id\":{id}"))),
        "{stdout}"
    );
    let stderr = daemon.stderr();
    assert!(!stderr.contains("panicked"), "{stderr}");
}
