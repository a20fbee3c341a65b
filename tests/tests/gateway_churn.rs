//! Client churn against the real daemon: hundreds of short-lived `tdcim-client status`
//! processes in a row, some of them SIGKILLed mid-request, must not take the daemon down.
//!
//! iceoryx2 0.9.3's request-response server never frees the connection of a client that went
//! away when the service has fire-and-forget requests disabled (`Receiver::
//! prepare_connection_removal` in `port/details/receiver.rs` does nothing without an expired
//! connection buffer), so the 137th distinct client (8 clients + the expired connection buffer
//! of 128) hit `fatal_panic!("… Internal connection storage capacity exceeded.")` in
//! `Receiver::create`, which aborts the daemon (`panic = "abort"`). The daemon here runs in real
//! time (no lockstep: the clients need the CPU), with the plant; its state does not matter,
//! only that it lives and answers. No wall-clock assertion: the counts are the check.

#![allow(clippy::unwrap_used)] // Tests may unwrap: a panic is the failure report.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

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
