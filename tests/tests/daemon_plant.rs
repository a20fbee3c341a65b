//! tdcimd and `tdcim-plant-sim serve` as separate processes over iceoryx2 shared memory:
//! lockstep bit-identity with the offline simulator, 5 s of real time at 1 kHz, and the
//! lifecycle (SIGTERM exits 0; SIGKILLed daemon → the plant's drive watchdog removes torque).
//! Each test uses its own instance name, so they run in parallel.

#![allow(clippy::unwrap_used)] // Tests may unwrap: a panic is the failure report.

use std::path::{Path, PathBuf};
use std::time::Duration;

use nix::sys::signal::Signal;
use tdcim_tests::*;

const SCENARIO: &str = "scenarios/paper-scara-circle.toml";
const N_OFFLINE_CYCLES: usize = 4500;
/// `TelemetryFrame::flags` bit of a cycle without a fresh sensor frame.
const FLAG_SENSOR_MISS: u64 = 1 << 3;
const STATE_RUNNING: &str = "2";

/// The process tests share two cores with each other (and the builds of others): a lockstep
/// pair spins on both, which would starve a real-time pair. Run them one at a time.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

fn config() -> String {
    workspace_root()
        .join("daemon/config/paper-scara.toml")
        .display()
        .to_string()
}

/// The paper config with a sensor-loss limit for a noisy, non-RT test machine (100 misses in a
/// row instead of 10 before the fault).
fn noisy_machine_config(dir: &TempDir) -> String {
    let text = std::fs::read_to_string(config()).expect("read config");
    let text = text.replace("sensor_timeout_cycles = 10", "sensor_timeout_cycles = 100");
    let path = dir.path().join("tdcimd.toml");
    std::fs::write(&path, text).expect("write config");
    path.display().to_string()
}

fn offline_csv(dir: &TempDir) -> Csv {
    let out = dir.path().join("offline.csv");
    let status = std::process::Command::new(bin_dir().join("tdcim-plant-sim"))
        .current_dir(workspace_root())
        .args(["offline", SCENARIO, "--controller", "tdcim", "--out"])
        .arg(&out)
        .stdout(std::process::Stdio::null())
        .status()
        .expect("run offline");
    assert!(status.success(), "offline run failed");
    Csv::read(&out)
}

fn fifo_allowed() -> bool {
    std::process::Command::new("chrt")
        .args(["-f", "60", "true"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .is_ok_and(|status| status.success())
}

struct Pair {
    plant: ChildGuard,
    daemon: ChildGuard,
    csv: PathBuf,
}

fn start_pair(dir: &TempDir, test: &str, lockstep: bool) -> Pair {
    let bin = bin_dir();
    let instance = instance(test);
    let csv = dir.path().join("daemon.csv");
    let csv_text = csv.display().to_string();
    let config = noisy_machine_config(dir);
    let mut plant_args = vec!["serve", SCENARIO, "--instance", &instance];
    let mut daemon_args = vec![
        "--config",
        &config,
        "--trajectory",
        SCENARIO,
        "--controller",
        "tdcim",
        "--instance",
        &instance,
        "--telemetry-csv",
        &csv_text,
    ];
    if lockstep {
        plant_args.push("--lockstep");
        daemon_args.push("--lockstep");
    }
    let plant_bin = bin.join("tdcim-plant-sim").display().to_string();
    // In real time the plant stands for drives, which do not wait for the scheduler: give it
    // SCHED_FIFO below the daemon's when allowed (root or CAP_SYS_NICE), else run it plain.
    let plant = if !lockstep && fifo_allowed() {
        let mut args = vec!["-f", "60", plant_bin.as_str()];
        args.extend_from_slice(&plant_args);
        ChildGuard::spawn("plant", Path::new("chrt"), &args, dir.path())
    } else {
        ChildGuard::spawn("plant", Path::new(&plant_bin), &plant_args, dir.path())
    };
    let daemon = ChildGuard::spawn("daemon", &bin.join("tdcimd"), &daemon_args, dir.path());
    Pair { plant, daemon, csv }
}

fn stop(guard: &mut ChildGuard) {
    guard.signal(Signal::SIGTERM);
    let status = guard.wait_timeout(Duration::from_secs(10));
    let stderr = guard.stderr();
    let status =
        status.unwrap_or_else(|| panic!("{} did not exit on SIGTERM:\n{stderr}", guard.name()));
    assert!(
        status.success(),
        "{} exited with {status}:\n{stderr}",
        guard.name()
    );
}

/// Rows of the daemon's CSV that used a fresh sensor frame.
fn fresh_rows(csv: &Csv) -> Vec<Vec<String>> {
    let flags = csv.column("flags");
    csv.rows
        .iter()
        .filter(|row| row[flags].parse::<u64>().unwrap_or(0) & FLAG_SENSOR_MISS == 0)
        .cloned()
        .collect()
}

#[test]
fn lockstep_scara_circle_is_bit_identical_to_offline() {
    let _serial = serial();
    let dir = TempDir::new("lockstep");
    let offline = offline_csv(&dir);
    assert_eq!(offline.rows.len(), N_OFFLINE_CYCLES);
    let mut pair = start_pair(&dir, "lockstep", true);
    let enough = wait_until(Duration::from_secs(40), || {
        count_lines(&pair.csv) > N_OFFLINE_CYCLES + 50 || !pair.daemon.is_running()
    });
    assert!(
        enough,
        "the daemon wrote too few rows:\n{}",
        pair.daemon.stderr()
    );
    stop(&mut pair.daemon);
    stop(&mut pair.plant);

    let daemon = Csv::read(&pair.csv);
    // The daemon's file starts with the offline columns, in the same order.
    assert_eq!(daemon.header[..offline.header.len()], offline.header[..]);
    let rows = fresh_rows(&daemon);
    assert!(rows.len() >= N_OFFLINE_CYCLES, "{} fresh rows", rows.len());
    let mut n_compared = 0;
    for (cycle_idx, (offline_row, daemon_row)) in offline.rows.iter().zip(&rows).enumerate() {
        for (column_idx, name) in offline.header.iter().enumerate() {
            let expected: f64 = offline_row[column_idx].parse().expect("offline float");
            let got: f64 = daemon_row[column_idx].parse().expect("daemon float");
            assert_eq!(
                expected.to_bits(),
                got.to_bits(),
                "cycle {cycle_idx}, column {name}: offline {expected:e}, daemon {got:e}"
            );
            n_compared += 1;
        }
    }
    assert_eq!(n_compared, N_OFFLINE_CYCLES * offline.header.len());
    // No telemetry was lost on the way.
    let drops = daemon.floats("telemetry_drops");
    assert_eq!(drops.last().copied(), Some(0.0));
}

#[test]
fn real_time_1khz_for_5_s_tracks_within_3x_offline() {
    let _serial = serial();
    let dir = TempDir::new("realtime");
    let offline = offline_csv(&dir);
    let mut pair = start_pair(&dir, "realtime", false);
    // 4 s lap + 0.5 s hold of the scenario, and some start-up: about 5 s at 1 kHz.
    let enough = wait_until(Duration::from_secs(30), || {
        count_lines(&pair.csv) > 5_000 || !pair.daemon.is_running()
    });
    assert!(
        enough,
        "the daemon wrote too few rows:\n{}",
        pair.daemon.stderr()
    );
    assert!(
        pair.daemon.is_running(),
        "the daemon died:\n{}",
        pair.daemon.stderr()
    );
    assert!(
        pair.plant.is_running(),
        "the plant died:\n{}",
        pair.plant.stderr()
    );
    stop(&mut pair.daemon);
    stop(&mut pair.plant);

    let daemon = Csv::read(&pair.csv);
    assert!(daemon.rows.len() >= 5_000, "{} cycles", daemon.rows.len());
    let state = daemon.column("state");
    let n_running = daemon
        .rows
        .iter()
        .filter(|row| row[state] == STATE_RUNNING)
        .count();
    // The lap takes 4 s of measured time; overruns skip periods, so allow for a lossy machine.
    assert!(
        n_running >= 2_000,
        "only {n_running} cycles running the trajectory"
    );
    // A starved plant may still trip the sensor-loss fault on a loaded, non-RT machine; that
    // is the supervisor working, so it is reported, not failed.
    let fault = daemon.column("fault_code");
    let n_fault = daemon.rows.iter().filter(|row| row[fault] != "0").count();
    println!("cycles in fault (sensor loss on a loaded machine): {n_fault}");
    for joint in ["shoulder", "elbow"] {
        let column = format!("e_rad_{joint}");
        let offline_max = offline
            .floats(&column)
            .iter()
            .fold(0.0_f64, |max, e| max.max(e.abs()));
        let e_idx = daemon.column(&column);
        let realtime_max = daemon
            .rows
            .iter()
            .filter(|row| row[state] == STATE_RUNNING)
            .map(|row| row[e_idx].parse::<f64>().unwrap_or(f64::INFINITY).abs())
            .fold(0.0_f64, f64::max);
        println!(
            "{joint}: max |e| real time {:.5} deg, offline {:.5} deg (ratio {:.2})",
            realtime_max.to_degrees(),
            offline_max.to_degrees(),
            realtime_max / offline_max
        );
        assert!(
            realtime_max <= 3.0 * offline_max,
            "{joint}: {realtime_max} rad > 3 x offline {offline_max} rad"
        );
    }
    // Overruns and misses are reported (counted); their size is the kernel's business.
    let overruns = daemon.floats("overrun_count");
    let misses = daemon.floats("sensor_misses");
    let latency = daemon.floats("wakeup_latency_ns");
    let mut sorted = latency.clone();
    sorted.sort_by(f64::total_cmp);
    println!(
        "cycles {} ({n_running} running), overruns {}, sensor misses {}, wake-up latency p50 {} us, p99 {} us, max {} us",
        daemon.rows.len(),
        overruns.last().copied().unwrap_or(0.0),
        misses.last().copied().unwrap_or(0.0),
        sorted[sorted.len() / 2] / 1e3,
        sorted[sorted.len() * 99 / 100] / 1e3,
        sorted[sorted.len() - 1] / 1e3
    );
    assert!(
        pair.daemon.stderr().contains("overruns"),
        "no timing report"
    );
}

#[test]
fn sigkilled_daemon_lets_the_plant_watchdog_remove_torque_and_sigterm_ends_the_plant() {
    let _serial = serial();
    let dir = TempDir::new("watchdog");
    let mut pair = start_pair(&dir, "watchdog", false);
    let running = wait_until(Duration::from_secs(20), || count_lines(&pair.csv) > 300);
    assert!(running, "the loop did not run:\n{}", pair.daemon.stderr());
    pair.daemon.signal(Signal::SIGKILL);
    assert!(pair.daemon.wait_timeout(Duration::from_secs(5)).is_some());
    let tripped = wait_until(Duration::from_secs(5), || {
        pair.plant.stderr().contains("drive watchdog: no command")
    });
    assert!(
        tripped,
        "the plant kept torque on:\n{}",
        pair.plant.stderr()
    );
    // The plant survives the daemon and a new daemon can take over (stale ports cleaned).
    assert!(pair.plant.is_running());
    let bin = bin_dir();
    let instance = instance("watchdog");
    let config = config();
    let mut second = ChildGuard::spawn(
        "daemon2",
        &bin.join("tdcimd"),
        &["--config", &config, "--instance", &instance],
        dir.path(),
    );
    let ready = wait_until(Duration::from_secs(20), || {
        second.stderr().contains("ready:")
    });
    assert!(
        ready,
        "the second daemon did not get ready:\n{}",
        second.stderr()
    );
    stop(&mut second);
    stop(&mut pair.plant);
}
