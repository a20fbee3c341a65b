//! tdcimd's sd_notify protocol through the real processes, with this test as "systemd" (a
//! datagram socket in `NOTIFY_SOCKET`, `WATCHDOG_USEC` set): READY=1 comes only once a client
//! command is answered, and a faulted daemon keeps feeding the watchdog (a Fault is latched until
//! an operator's reset; a watchdog restart would bring the daemon back in Ready, holding with
//! torque on, with nobody asking). Every wait is for a message or an answer; the timeouts only
//! turn a missing one into a failure.

#![allow(clippy::unwrap_used)] // Tests may unwrap: a panic is the failure report.

use std::os::unix::net::UnixDatagram;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use tdcim_tests::{ChildGuard, TempDir, bin_dir, instance, workspace_root};

const SCENARIO: &str = "scenarios/paper-scara-circle.toml";

/// Runs `tdcim-client --instance <instance> --json ARGS…`; (exit code, stdout + stderr).
fn client(instance: &str, args: &[&str]) -> (i32, String) {
    let output = Command::new(bin_dir().join("tdcim-client"))
        .args(["--instance", instance, "--json", "--timeout-ms", "10000"])
        .args(args)
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    (output.status.code().unwrap_or(-1), text)
}

/// The next notification, if one comes before `deadline`.
fn next_message(socket: &UnixDatagram, deadline: Instant) -> Option<String> {
    let mut buffer = [0_u8; 4096];
    while Instant::now() < deadline {
        if let Ok(n) = socket.recv(&mut buffer) {
            return Some(String::from_utf8_lossy(&buffer[..n]).into_owned());
        }
    }
    None
}

/// Whether `status --json` says `state`.
fn state_is(text: &str, state: &str) -> bool {
    let compact: String = text.chars().filter(|c| !c.is_whitespace()).collect();
    compact.contains(&format!("\"state\":\"{state}\""))
}

#[test]
fn ready_means_served_and_a_fault_keeps_the_watchdog_fed() {
    let dir = TempDir::new("sdnotify");
    let socket_path = dir.path().join("notify.sock");
    let socket = UnixDatagram::bind(&socket_path).unwrap();
    socket
        .set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let instance = instance("sdnotify");
    let bin = bin_dir();
    let text = std::fs::read_to_string(workspace_root().join("daemon/config/paper-scara.toml"))
        .unwrap()
        .replace("sensor_timeout_cycles = 10", "sensor_timeout_cycles = 100");
    let config = dir.path().join("tdcimd.toml");
    std::fs::write(&config, text).unwrap();
    let _plant = ChildGuard::spawn(
        "plant",
        &bin.join("tdcim-plant-sim"),
        &["serve", SCENARIO, "--instance", &instance],
        dir.path(),
    );
    // As systemd starts it: NOTIFY_SOCKET, WATCHDOG_USEC and WATCHDOG_PID = the daemon's own
    // pid (the shell execs tdcimd, so `$$` is it). Watchdog 1 s: a notification every 0.5 s
    // while the loop runs.
    let script = format!(
        "export NOTIFY_SOCKET='{}' WATCHDOG_USEC=1000000 WATCHDOG_PID=$$; exec \"$0\" \"$@\"",
        socket_path.display()
    );
    let tdcimd = bin.join("tdcimd").display().to_string();
    let config = config.display().to_string();
    let mut daemon = ChildGuard::spawn(
        "daemon",
        Path::new("sh"),
        &[
            "-c",
            &script,
            &tdcimd,
            "--config",
            &config,
            "--instance",
            &instance,
        ],
        dir.path(),
    );

    // READY=1, and a client started at that instant is served.
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let message = next_message(&socket, deadline)
            .unwrap_or_else(|| panic!("no READY=1 from tdcimd:\n{}", daemon.stderr()));
        if message.lines().any(|line| line == "READY=1") {
            break;
        }
    }
    let (code, answer) = client(&instance, &["status"]);
    assert_eq!(
        code,
        0,
        "status right after READY=1: {answer}\n{}",
        daemon.stderr()
    );

    // E-stop: Fault, torque off. The daemon must stay up and keep notifying WATCHDOG=1.
    let (code, answer) = client(&instance, &["estop"]);
    assert_eq!(code, 0, "estop: {answer}");
    let (code, answer) = client(&instance, &["status"]);
    assert!(
        code == 0 && state_is(&answer, "fault"),
        "after the E-stop: {answer}"
    );
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut pets_in_fault = 0;
    while pets_in_fault < 3 {
        let message = next_message(&socket, deadline).unwrap_or_else(|| {
            panic!(
                "{pets_in_fault} WATCHDOG=1 in Fault, then none: systemd would kill a latched \
                 fault and restart it holding\n{}",
                daemon.stderr()
            )
        });
        if message.lines().any(|line| line == "WATCHDOG=1") {
            pets_in_fault += 1;
        }
    }
    let (code, answer) = client(&instance, &["status"]);
    assert!(
        code == 0 && state_is(&answer, "fault"),
        "the fault did not stay latched: {answer}"
    );
    assert!(daemon.is_running(), "tdcimd exited:\n{}", daemon.stderr());
}
