//! `tdcim-plant-sim serve`'s scheduling: SCHED_FIFO 79 (one below tdcimd's default 80) by
//! itself in real time, said on its first line; `--priority`, `--no-rt`, lockstep at normal
//! priority; and the one warning when the user may not. Checked on the process's own
//! `/proc/<pid>/stat` after the line (an event the test waits for, not a sleep).

#![allow(clippy::unwrap_used)] // Tests may unwrap: a panic is the failure report.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, ChildStderr, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};

const PLANT_SIM: &str = env!("CARGO_BIN_EXE_tdcim-plant-sim");

/// `serve` on the paper circle with `args`, its stderr as lines.
fn serve(args: &[&str], wrapper: &[&str]) -> (Serving, std::io::Lines<BufReader<ChildStderr>>) {
    let scenario =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper-scara-circle.toml");
    // One instance per call: the tests run in parallel in this one process, and two plants on
    // one instance collide (the second cannot create the sensor publisher).
    static CALLS: AtomicU32 = AtomicU32::new(0);
    let instance = format!(
        "prio{}n{}",
        std::process::id(),
        CALLS.fetch_add(1, Ordering::Relaxed)
    );
    let mut command = match wrapper.split_first() {
        Some((program, rest)) => {
            // Another user may not reach this checkout (a clone under a 0700 directory): it
            // runs copies in a directory anyone can read.
            let (plant_sim, scenario) = world_readable_copies(&scenario);
            let mut command = Command::new(program);
            command.args(rest).arg(plant_sim).arg("serve").arg(scenario);
            command
        }
        None => {
            let mut command = Command::new(PLANT_SIM);
            command.arg("serve").arg(&scenario);
            command
        }
    };
    let mut child = command
        .args(["--instance", &instance])
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let lines = BufReader::new(child.stderr.take().unwrap()).lines();
    (Serving(child), lines)
}

/// A running `serve`, killed when dropped: a failed assertion leaves no plant behind.
struct Serving(Child);

impl Serving {
    fn id(&self) -> u32 {
        self.0.id()
    }
}

impl Drop for Serving {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

/// The plant binary and `scenario`, copied into a fresh 0755 directory under the system's
/// temporary directory (sticky, world-writable), so that any user may run them.
fn world_readable_copies(scenario: &Path) -> (std::path::PathBuf, std::path::PathBuf) {
    use std::os::unix::fs::PermissionsExt;
    let dir = std::env::temp_dir().join(format!("tdcim-serve-priority-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o755)).unwrap();
    let plant_sim = dir.join("tdcim-plant-sim");
    std::fs::copy(PLANT_SIM, &plant_sim).unwrap();
    let scenario_copy = dir.join("scenario.toml");
    std::fs::copy(scenario, &scenario_copy).unwrap();
    std::fs::set_permissions(&scenario_copy, std::fs::Permissions::from_mode(0o644)).unwrap();
    (plant_sim, scenario_copy)
}

/// (policy, rt_priority) of the process's main thread: fields 41 and 40 of its stat line.
fn scheduling(pid: u32) -> (u32, u32) {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
    let after_comm = &stat[stat.rfind(')').unwrap() + 2..];
    // after_comm starts at field 3.
    let fields: Vec<&str> = after_comm.split(' ').collect();
    (
        fields[41 - 3].parse().unwrap(),
        fields[40 - 3].parse().unwrap(),
    )
}

const SCHED_OTHER: u32 = 0;
const SCHED_FIFO: u32 = 1;

/// Reads lines until the `serve:` start line; returns all of them.
fn until_started(lines: &mut impl Iterator<Item = std::io::Result<String>>) -> Vec<String> {
    let mut seen = Vec::new();
    for line in lines {
        let line = line.unwrap();
        let started = line.contains("mode, instance");
        seen.push(line);
        if started {
            return seen;
        }
    }
    panic!("serve ended before its start line: {seen:?}");
}

fn stop(mut serving: Serving) {
    let child = &mut serving.0;
    let _ = nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(child.id() as i32),
        nix::sys::signal::Signal::SIGTERM,
    );
    child.wait().unwrap();
}

fn is_root() -> bool {
    nix::unistd::geteuid().is_root()
}

#[test]
fn real_time_serve_takes_sched_fifo_79_and_says_so() {
    if !is_root() {
        eprintln!("skipped: needs root (or CAP_SYS_NICE) to take SCHED_FIFO");
        return;
    }
    let (child, mut lines) = serve(&[], &[]);
    let seen = until_started(&mut lines);
    assert_eq!(
        seen[0],
        "tdcim-plant-sim serve: SCHED_FIFO 79 (tdcimd's default is 80; --no-rt for normal scheduling)"
    );
    assert_eq!(scheduling(child.id()), (SCHED_FIFO, 79));
    stop(child);

    let (child, mut lines) = serve(&["--priority", "42"], &[]);
    let seen = until_started(&mut lines);
    assert!(
        seen[0].starts_with("tdcim-plant-sim serve: SCHED_FIFO 42 "),
        "{seen:?}"
    );
    assert_eq!(scheduling(child.id()), (SCHED_FIFO, 42));
    stop(child);
}

#[test]
fn no_rt_and_lockstep_serve_at_normal_priority_without_a_word() {
    for args in [&["--no-rt"][..], &["--lockstep"][..]] {
        let (child, mut lines) = serve(args, &[]);
        let seen = until_started(&mut lines);
        assert_eq!(seen.len(), 1, "{args:?}: {seen:?}");
        assert_eq!(scheduling(child.id()), (SCHED_OTHER, 0), "{args:?}");
        stop(child);
    }
}

#[test]
fn a_user_without_real_time_rights_gets_one_warning_and_normal_priority() {
    if !is_root() {
        eprintln!("skipped: needs root to become an unprivileged user (setpriv)");
        return;
    }
    // nobody, no capabilities, no rtprio limit.
    let (child, mut lines) = serve(
        &[],
        &[
            "setpriv",
            "--reuid=65534",
            "--regid=65534",
            "--clear-groups",
        ],
    );
    // The plant's own lines: iceoryx2 may log too (as nobody it cannot remove the stale
    // resources a killed root process left in the domain).
    let seen: Vec<String> = until_started(&mut lines)
        .into_iter()
        .filter(|line| line.starts_with("tdcim-plant-sim"))
        .collect();
    assert_eq!(
        seen[0],
        "tdcim-plant-sim serve: warning: SCHED_FIFO 79 not permitted (Operation not permitted \
         (os error 1)): the plant runs at normal priority and may miss its deadlines on a loaded \
         machine; run it as root, with CAP_SYS_NICE or an rtprio limit (ulimit -r), or pass \
         --no-rt"
    );
    assert_eq!(seen.len(), 2, "one warning, then the start line: {seen:?}");
    assert_eq!(scheduling(child.id()), (SCHED_OTHER, 0));
    stop(child);
    let copies = std::env::temp_dir().join(format!("tdcim-serve-priority-{}", std::process::id()));
    std::fs::remove_dir_all(copies).unwrap();
}

#[test]
fn a_priority_out_of_range_is_refused() {
    let output = Command::new(PLANT_SIM)
        .args(["serve", "x.toml", "--priority", "100"])
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("invalid value '100' for '--priority <PRIORITY>': 100 is not in 1..=99"),
        "{stderr}"
    );
}
