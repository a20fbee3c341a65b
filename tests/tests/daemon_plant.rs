//! tdcimd and `tdcim-plant-sim serve` as separate processes over iceoryx2 shared memory:
//! lockstep bit-identity with the offline simulator, 5 s of real time at 1 kHz, and the
//! lifecycle (SIGTERM exits 0; SIGKILLed daemon → the plant's drive watchdog removes torque).
//! Each test uses its own instance name, so they run in parallel.
//!
//! In real time the plant runs under `SCHED_FIFO` below the daemon's RT thread when the machine
//! permits it (as `tdcim-client demo` does), and the test prints how both were scheduled.

#![allow(clippy::unwrap_used)] // Tests may unwrap: a panic is the failure report.

use std::path::PathBuf;
use std::time::Duration;

use nix::sys::signal::Signal;
use tdcim_shm_types::{TELEMETRY_FLAG_OVERRUN, TELEMETRY_FLAG_SENSOR_MISS};
use tdcim_tests::*;

const SCENARIO: &str = "scenarios/paper-scara-circle.toml";
const JOINTS: [&str; 2] = ["shoulder", "elbow"];
const N_OFFLINE_CYCLES: usize = 4500;
/// `TelemetryFrame::flags` bit of a cycle without a fresh sensor frame.
const FLAG_SENSOR_MISS: u64 = TELEMETRY_FLAG_SENSOR_MISS as u64;
/// `TelemetryFrame::flags` bit of a cycle that ended late (whole periods skipped after it).
const FLAG_OVERRUN: u64 = TELEMETRY_FLAG_OVERRUN as u64;
const STATE_RUNNING: &str = "2";
/// The real-time bound: per joint, max |e| over the lap against the offline run's.
const BOUND_X_OFFLINE: f64 = 3.0;
/// Real-time laps run at most. A lap over the bound is run again only when the machine
/// disturbed its timing while it ran (an overrun skipped periods or a sensor frame was late)
/// and the excess came in the wake of that: TDCIM reads the delay of its loop, so cycles that
/// saw a stall are not what the bound is about. Over the bound in a lap without such losses, or
/// in the settled stretches of a lap with some ([`SETTLE_S`]), fails at once.
const REAL_TIME_LAPS: usize = 3;
/// How long after a timing loss the loop counts as settled again, s. The error dynamics are
/// `e'' + KD e' + KP e = 0` with the scenario's KP = 100, KD = 20: critically damped at
/// wn = 10 rad/s, so a kick decays as `(1 + wn t) exp(-wn t)`, to 4 % after 5 / wn = 0.5 s.
const SETTLE_S: f64 = 0.5;
/// The plant's `SCHED_FIFO` priority is this much below the daemon's RT thread (`[rt]
/// priority`): a drive never waits for the scheduler, but the loop must preempt it.
const PLANT_BELOW_DAEMON: u8 = 10;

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

/// `[rt] priority` of a daemon configuration: the RT thread's `SCHED_FIFO` priority.
fn daemon_rt_priority(config_text: &str) -> Option<u8> {
    let mut in_rt = false;
    for line in config_text.lines().map(str::trim) {
        if line.starts_with('[') {
            in_rt = line == "[rt]";
        } else if in_rt
            && let Some((key, value)) = line.split_once('=')
            && key.trim() == "priority"
        {
            return value.split('#').next()?.trim().parse().ok();
        }
    }
    None
}

struct Pair {
    plant: ChildGuard,
    daemon: ChildGuard,
    csv: PathBuf,
    /// Real time: how the plant was started (`Err`: not under `SCHED_FIFO`, and why).
    plant_fifo: Result<u8, String>,
}

fn start_pair(dir: &TempDir, test: &str, lockstep: bool) -> Pair {
    let bin = bin_dir();
    let instance = instance(test);
    let csv = dir.path().join("daemon.csv");
    let csv_text = csv.display().to_string();
    let config = noisy_machine_config(dir);
    let config_text = std::fs::read_to_string(&config).expect("read config");
    let daemon_priority = daemon_rt_priority(&config_text).expect("[rt] priority in the config");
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
    let plant_bin = bin.join("tdcim-plant-sim");
    // In real time the plant stands for drives, which do not wait for the scheduler: give it
    // SCHED_FIFO below the daemon's RT thread when allowed (root or CAP_SYS_NICE), else run it
    // plain. In lockstep both spin: under SCHED_FIFO they would starve the machine's 2 cores.
    let (plant, plant_fifo) = if lockstep {
        let plant = ChildGuard::spawn("plant", &plant_bin, &plant_args, dir.path());
        (
            plant,
            Err("lockstep: both spin, so the plant runs plain".to_string()),
        )
    } else {
        let priority = daemon_priority
            .checked_sub(PLANT_BELOW_DAEMON)
            .filter(|priority| *priority >= 1)
            .expect("the daemon's RT priority leaves room for the plant below it");
        // chrt's priority, kept by serve (which would take 79 by itself).
        let priority_text = priority.to_string();
        plant_args.extend(["--priority", priority_text.as_str()]);
        let (plant, fifo) =
            ChildGuard::spawn_fifo("plant", &plant_bin, &plant_args, dir.path(), priority);
        (plant, fifo.map(|()| priority))
    };
    let daemon = ChildGuard::spawn("daemon", &bin.join("tdcimd"), &daemon_args, dir.path());
    Pair {
        plant,
        daemon,
        csv,
        plant_fifo,
    }
}

/// Prints how the kernel schedules the plant and the daemon's RT thread (read while both run),
/// and checks that, both being under `SCHED_FIFO`, the loop preempts the plant.
fn report_scheduling(pair: &Pair) {
    let plant = thread_scheduling(pair.plant.pid()).first().map(|(_, s)| *s);
    let daemon_rt = thread_scheduling(pair.daemon.pid())
        .into_iter()
        .find(|(name, _)| name == "tdcimd-rt")
        .map(|(_, s)| s);
    let show = |s: Option<Scheduling>| s.map_or("gone".to_string(), |s| s.to_string());
    match &pair.plant_fifo {
        Ok(priority) => println!(
            "plant: {} (asked SCHED_FIFO {priority}), daemon RT thread: {}",
            show(plant),
            show(daemon_rt)
        ),
        Err(why) => println!(
            "plant: {} ({why}: its sensor frames may come late on a loaded machine), daemon RT \
             thread: {}",
            show(plant),
            show(daemon_rt)
        ),
    }
    if let (Some(plant), Some(daemon)) = (
        plant.and_then(|s| s.fifo_priority()),
        daemon_rt.and_then(|s| s.fifo_priority()),
    ) {
        assert!(
            plant < daemon,
            "the plant (SCHED_FIFO {plant}) must run below the daemon's RT thread ({daemon})"
        );
    }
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
    // `watch` labels the joints with the daemon's names (from its status answer), not j0/j1.
    let watch = std::process::Command::new(bin_dir().join("tdcim-client"))
        .args([
            "--instance",
            &instance("lockstep"),
            // A loaded machine may take seconds to answer: the default 2 s is for operators.
            "--timeout-ms",
            "30000",
            "watch",
            "--count",
            "1",
            "--json",
        ])
        .output()
        .expect("run watch");
    let watch_out = String::from_utf8_lossy(&watch.stdout);
    assert!(
        watch.status.success(),
        "{watch_out}{}",
        String::from_utf8_lossy(&watch.stderr)
    );
    let named = watch_out
        .lines()
        .find(|line| line.contains("\"joints\":[{"));
    let named = named.unwrap_or_else(|| panic!("no snapshot with joints:\n{watch_out}"));
    assert!(
        named.contains("\"name\":\"shoulder\"") && named.contains("\"name\":\"elbow\""),
        "{named}"
    );
    // A lockstep recording carries the simulated time: consecutive cycles are one 1 ms period
    // apart, however fast the pair runs on the wall clock.
    let recorded = dir.path().join("recorded.csv");
    let record = std::process::Command::new(bin_dir().join("tdcim-client"))
        .args([
            "--instance",
            &instance("lockstep"),
            "--timeout-ms",
            "30000",
            "record",
            "--cycles",
            "200",
            "--out",
        ])
        .arg(&recorded)
        .output()
        .expect("run record");
    assert!(
        record.status.success(),
        "{}",
        String::from_utf8_lossy(&record.stderr)
    );
    let recorded = Csv::read(&recorded);
    let (t_s, cycles) = (recorded.floats("t_s"), recorded.floats("cycle"));
    assert_eq!(t_s.len(), 200);
    for idx in 1..t_s.len() {
        let periods = cycles[idx] - cycles[idx - 1];
        assert!(
            (t_s[idx] - t_s[idx - 1] - 1e-3 * periods).abs() < 1e-9,
            "rows {} and {idx}: t_s {} then {} over {periods} cycles",
            idx - 1,
            t_s[idx - 1],
            t_s[idx]
        );
    }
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

/// max |x| of a column (NaN → infinite, so that it fails a bound).
fn max_abs(values: impl IntoIterator<Item = f64>) -> f64 {
    values
        .into_iter()
        .map(|value| {
            if value.is_nan() {
                f64::INFINITY
            } else {
                value.abs()
            }
        })
        .fold(0.0_f64, f64::max)
}

/// A daemon log without its per-cycle "sensor frame missed its deadline" lines.
fn without_deadline_misses(log: &str) -> String {
    log.lines()
        .filter(|line| !line.contains("missed its deadline"))
        .collect::<Vec<_>>()
        .join("\n")
}

/// One real-time lap of the circle, from the daemon's telemetry.
struct Lap {
    /// Per joint (as [`JOINTS`]): max |e| over the cycles running the trajectory, rad.
    realtime_max: Vec<f64>,
    /// Per joint: max |e| over the running cycles at least [`SETTLE_S`] after the last timing
    /// loss (all of them in a lap without losses), rad; 0 if there is no such cycle.
    settled_max: Vec<f64>,
    n_running: usize,
    /// Running cycles at least [`SETTLE_S`] after the last timing loss.
    n_settled: usize,
    /// Running cycles that overran (whole periods skipped after them).
    running_overruns: usize,
    /// Running cycles without a fresh sensor frame.
    running_misses: usize,
}

impl Lap {
    fn timing(&self) -> String {
        format!(
            "{} overrun(s) and {} sensor miss(es) in its {} running cycles",
            self.running_overruns, self.running_misses, self.n_running
        )
    }
}

/// Runs the pair in real time for one lap (4 s) plus the hold and start-up, and reads it.
fn real_time_lap(test: &str) -> Lap {
    let dir = TempDir::new(test);
    let mut pair = start_pair(&dir, test, false);
    // 4 s lap + 0.5 s hold of the scenario, and some start-up: about 5 s at 1 kHz.
    let mut rows = LineCounter::new(&pair.csv);
    let started = wait_until(Duration::from_secs(30), || {
        rows.count() > 100 || !pair.daemon.is_running()
    });
    assert!(started, "the loop did not start:\n{}", pair.daemon.stderr());
    report_scheduling(&pair);
    let enough = wait_until(Duration::from_secs(30), || {
        rows.count() > 5_000 || !pair.daemon.is_running()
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
    let flags = daemon.column("flags");
    let running: Vec<&Vec<String>> = daemon
        .rows
        .iter()
        .filter(|row| row[state] == STATE_RUNNING)
        .collect();
    let n_running = running.len();
    // The lap takes 4 s of measured time; overruns skip periods, so allow for a lossy machine.
    assert!(
        n_running >= 2_000,
        "only {n_running} cycles running the trajectory; the daemon said (deadline misses \
         left out):\n{}",
        without_deadline_misses(&pair.daemon.stderr())
    );
    let running_flags: Vec<u64> = running
        .iter()
        .map(|row| row[flags].parse::<u64>().unwrap_or(0))
        .collect();
    let running_overruns = running_flags
        .iter()
        .filter(|flags| *flags & FLAG_OVERRUN != 0)
        .count();
    let running_misses = running_flags
        .iter()
        .filter(|flags| *flags & FLAG_SENSOR_MISS != 0)
        .count();
    // Settled: no timing loss yet, or the last one at least SETTLE_S (sensor time) ago.
    let t_s = daemon.column("t_s");
    let mut last_loss_s: Option<f64> = None;
    let settled: Vec<bool> = running
        .iter()
        .zip(&running_flags)
        .map(|(row, flags)| {
            let t = row[t_s].parse::<f64>().unwrap_or(f64::NAN);
            if flags & (FLAG_OVERRUN | FLAG_SENSOR_MISS) != 0 {
                last_loss_s = Some(t);
            }
            last_loss_s.is_none_or(|loss| t - loss >= SETTLE_S)
        })
        .collect();
    let n_settled = settled.iter().filter(|settled| **settled).count();
    // A starved plant may still trip the sensor-loss fault on a loaded, non-RT machine; that
    // is the supervisor working, so it is reported, not failed.
    let fault = daemon.column("fault_code");
    let n_fault = daemon.rows.iter().filter(|row| row[fault] != "0").count();
    let mut realtime_max = Vec::new();
    let mut settled_max = Vec::new();
    for joint in JOINTS {
        let e_idx = daemon.column(&format!("e_rad_{joint}"));
        let e: Vec<f64> = running
            .iter()
            .map(|row| row[e_idx].parse::<f64>().unwrap_or(f64::NAN))
            .collect();
        realtime_max.push(max_abs(e.iter().copied()));
        settled_max.push(max_abs(
            e.iter()
                .zip(&settled)
                .filter(|(_, settled)| **settled)
                .map(|(e, _)| *e),
        ));
    }
    // Overruns and misses are reported (counted); their size is the kernel's business.
    let overruns = daemon.floats("overrun_count");
    let misses = daemon.floats("sensor_misses");
    let mut latency = daemon.floats("wakeup_latency_ns");
    latency.sort_by(f64::total_cmp);
    println!(
        "cycles {} ({n_running} running, {running_overruns} of them overran, \
         {running_misses} without a fresh sensor frame), in all overruns {}, sensor misses {}, \
         cycles in fault (sensor loss) {n_fault}, wake-up latency p50 {} us, p99 {} us, max {} us",
        daemon.rows.len(),
        overruns.last().copied().unwrap_or(0.0),
        misses.last().copied().unwrap_or(0.0),
        latency[latency.len() / 2] / 1e3,
        latency[latency.len() * 99 / 100] / 1e3,
        latency[latency.len() - 1] / 1e3
    );
    assert!(
        pair.daemon.stderr().contains("overruns"),
        "no timing report"
    );
    Lap {
        realtime_max,
        settled_max,
        n_running,
        n_settled,
        running_overruns,
        running_misses,
    }
}

/// The SCARA circle in real time at 1 kHz: per joint, max |e| within 3x the offline run's.
/// That bound holds in every lap for the cycles at least [`SETTLE_S`] clear of an overrun or a
/// sensor miss (a lap without either: all of it), or the test fails at once. A lap over it only
/// in the wake of such timing losses is run again, up to [`REAL_TIME_LAPS`]; if none stays
/// within it, the test fails and names the losses.
#[test]
fn real_time_1khz_for_5_s_tracks_within_3x_offline() {
    let _serial = serial();
    let dir = TempDir::new("realtime");
    let offline = offline_csv(&dir);
    let offline_max: Vec<f64> = JOINTS
        .iter()
        .map(|joint| max_abs(offline.floats(&format!("e_rad_{joint}"))))
        .collect();
    assert!(
        offline_max.iter().all(|max| max.is_finite() && *max > 0.0),
        "offline max |e| {offline_max:?}: no reference to bound the real-time error by"
    );
    let mut disturbed_laps = Vec::new();
    for attempt in 1..=REAL_TIME_LAPS {
        println!("real-time lap {attempt} of at most {REAL_TIME_LAPS}:");
        let lap = real_time_lap(&format!("realtime-{attempt}"));
        let mut over = Vec::new();
        for (joint_idx, joint) in JOINTS.iter().enumerate() {
            let offline = offline_max[joint_idx];
            let (realtime, settled) = (lap.realtime_max[joint_idx], lap.settled_max[joint_idx]);
            println!(
                "{joint}: max |e| real time {:.5} deg, offline {:.5} deg (ratio {:.2}); in the \
                 {} cycles {SETTLE_S} s clear of timing losses {:.5} deg (ratio {:.2})",
                realtime.to_degrees(),
                offline.to_degrees(),
                realtime / offline,
                lap.n_settled,
                settled.to_degrees(),
                settled / offline
            );
            // `max_abs` turns NaN into infinity, so a NaN error fails these.
            assert!(
                settled <= BOUND_X_OFFLINE * offline,
                "lap {attempt}, {joint}: {settled} rad > {BOUND_X_OFFLINE} x offline {offline} \
                 rad (ratio {:.2}) in the {} of its {} running cycles at least {SETTLE_S} s \
                 after any overrun or sensor miss ({}): the loop kept its period there, so the \
                 tracking is wrong",
                settled / offline,
                lap.n_settled,
                lap.n_running,
                lap.timing()
            );
            if realtime > BOUND_X_OFFLINE * offline {
                over.push(format!(
                    "{joint}: {realtime} rad > {BOUND_X_OFFLINE} x offline {offline} rad \
                     (ratio {:.2})",
                    realtime / offline
                ));
            }
        }
        if over.is_empty() {
            return;
        }
        // Over the bound, but not in the settled cycles: within SETTLE_S of a timing loss.
        let over = over.join(", ");
        println!(
            "lap {attempt}: {over}, within {SETTLE_S} s after a timing loss ({}): the machine \
             delayed the loop, another lap",
            lap.timing()
        );
        disturbed_laps.push(format!("lap {attempt}: {over}, after {}", lap.timing()));
    }
    panic!(
        "every real-time lap exceeded {BOUND_X_OFFLINE} x offline, each within {SETTLE_S} s \
         after sensor misses or overruns (the machine did not give the loop its period: TDCIM \
         then sees a longer delay): {}",
        disturbed_laps.join("; ")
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
