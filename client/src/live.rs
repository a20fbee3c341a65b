//! Live telemetry commands: `record` (every cycle to MCAP or CSV, gaps detected and reported)
//! and `watch` (a terminal view refreshed at 10 Hz). Both stop cleanly on Ctrl-C / SIGTERM
//! through iceoryx2's signal handling (`Node::wait`).

use std::io::IsTerminal;
use std::path::Path;
use std::time::{Duration, Instant};

use serde::Serialize;
use tdcim_control::trajectory::PlanarArm2;
use tdcim_shm_types::*;

use crate::channel::client_node;
use crate::exit::fail_unreachable;
use crate::telemetry::{GapCounter, NsStats, TelemetrySource, open_sink};

/// When a recording ends.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RecordStop {
    /// Span of daemon time to record (frame deadlines), if any.
    pub duration: Option<Duration>,
    /// Number of cycles (frames) to record, if any.
    pub cycles: Option<u64>,
    /// End once the daemon went from running back to ready/fault (a finished motion), then
    /// `tail_cycles` more cycles.
    pub until_idle: bool,
    /// Cycles recorded after the motion ended (with `until_idle`).
    pub tail_cycles: u64,
    /// Give up when no frame arrives for this long.
    pub silence_timeout: Duration,
    /// Give up waiting for the motion to start (with `until_idle`) after this long.
    pub start_timeout: Duration,
}

/// What a recording saw.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct RecordSummary {
    /// Output file.
    pub out: String,
    /// Frames written.
    pub frames: u64,
    /// First and last cycle numbers.
    pub first_cycle: Option<u64>,
    /// Last cycle.
    pub last_cycle: Option<u64>,
    /// Cycles missing between the first and the last (drops seen by this recorder).
    pub missing_cycles: u64,
    /// Separate gaps.
    pub gaps: u64,
    /// Daemon's telemetry drop counter: increase over the recording.
    pub daemon_drops: u64,
    /// Daemon's overrun counter: increase over the recording.
    pub overruns: u64,
    /// Daemon's sensor-miss counter: increase over the recording.
    pub sensor_misses: u64,
    /// Frames with an invalid header (skipped).
    pub invalid_frames: u64,
    /// Largest |e| per joint over frames in state running (rad).
    pub max_abs_error_rad: Vec<f64>,
    /// Why it ended: "duration", "cycles", "idle", "signal", "silence".
    pub ended_by: String,
}

/// Records the telemetry of `instance` into `out`. `subscribed` runs once the subscriber
/// exists (every frame published after it returns is recorded): the place to start a motion.
pub fn record(
    instance: &str,
    out: &Path,
    joint_names: &[String],
    arm: Option<PlanarArm2>,
    stop: RecordStop,
    subscribed: impl FnOnce() -> anyhow::Result<()>,
) -> anyhow::Result<RecordSummary> {
    let node = client_node("tdcim-client-record", true)?;
    let source = TelemetrySource::open(&node, instance)?;
    subscribed()?;
    let mut sink = open_sink(out, joint_names, arm)?;
    let mut gaps = GapCounter::default();
    let mut summary = RecordSummary {
        out: out.display().to_string(),
        max_abs_error_rad: vec![0.0; joint_names.len()],
        ..RecordSummary::default()
    };
    let started = Instant::now();
    let mut last_frame_at = Instant::now();
    let mut first: Option<TelemetryFrame> = None;
    let mut last: Option<TelemetryFrame> = None;
    let mut seen_running = false;
    let mut idle_since_cycle: Option<u64> = None;
    let mut invalid = 0;
    let n_joints = joint_names.len();
    let ended_by = 'outer: loop {
        let mut done: Option<&'static str> = None;
        let n = source.drain(&mut invalid, |frame| {
            if done.is_some() {
                return Ok(());
            }
            let origin = first.get_or_insert(*frame);
            if let Some(duration) = stop.duration
                && frame.monotonic_ns.saturating_sub(origin.monotonic_ns)
                    >= duration.as_nanos() as u64
            {
                done = Some("duration");
                return Ok(());
            }
            if stop.until_idle {
                if frame.state == STATE_RUNNING || frame.state == STATE_STOPPING {
                    seen_running = true;
                    idle_since_cycle = None;
                } else if seen_running && idle_since_cycle.is_none() {
                    idle_since_cycle = Some(frame.cycle);
                }
                if let Some(idle) = idle_since_cycle
                    && frame.cycle >= idle + stop.tail_cycles
                {
                    done = Some("idle");
                }
            }
            if stop.cycles.is_some_and(|cycles| gaps.n_frames >= cycles) {
                done = Some("cycles");
                return Ok(());
            }
            let missing = gaps.see(frame.cycle);
            if missing > 0 {
                tdcim_client::warnln!(
                    "record: {missing} cycles missing before cycle {} (telemetry drop)",
                    frame.cycle
                );
            }
            if frame.state == STATE_RUNNING {
                for joint in 0..n_joints {
                    let e = frame.e_rad[joint].abs();
                    if e > summary.max_abs_error_rad[joint] {
                        summary.max_abs_error_rad[joint] = e;
                    }
                }
            }
            sink.write(frame)?;
            last = Some(*frame);
            Ok(())
        })?;
        if let Some(reason) = done {
            break 'outer reason;
        }
        if n > 0 {
            last_frame_at = Instant::now();
        } else if last_frame_at.elapsed() > stop.silence_timeout {
            break 'outer "silence";
        }
        if stop.until_idle && !seen_running && started.elapsed() > stop.start_timeout {
            break 'outer "silence";
        }
        // Sleep only when the buffer was empty: a lockstep daemon runs far faster than 1 kHz.
        let pause = if n > 0 {
            Duration::ZERO
        } else {
            Duration::from_micros(500)
        };
        if node.wait(pause).is_err() {
            break 'outer "signal";
        }
    };
    summary.invalid_frames = invalid;
    summary.frames = gaps.n_frames;
    summary.first_cycle = gaps.first_cycle;
    summary.last_cycle = gaps.last_cycle;
    summary.missing_cycles = gaps.n_missing;
    summary.gaps = gaps.n_gaps;
    if let (Some(first), Some(last)) = (first, last) {
        summary.daemon_drops = last.telemetry_drops.saturating_sub(first.telemetry_drops);
        summary.overruns = last.overrun_count.saturating_sub(first.overrun_count);
        summary.sensor_misses = last.sensor_misses.saturating_sub(first.sensor_misses);
    }
    summary.ended_by = ended_by.to_string();
    sink.finish(&gaps)?;
    if ended_by == "silence" && gaps.n_frames == 0 {
        return Err(fail_unreachable(format!(
            "no telemetry arrived within {:.1} s; is tdcimd running (and past its start)?",
            stop.silence_timeout.as_secs_f64()
        )));
    }
    Ok(summary)
}

/// One refresh of the watch view.
#[derive(Clone, Debug, Default, Serialize)]
pub struct WatchSnapshot {
    /// Latest cycle.
    pub cycle: u64,
    /// State name.
    pub state: String,
    /// Fault name.
    pub fault: String,
    /// Per joint: q, q_des, e (rad), tau (Nm).
    pub joints: Vec<WatchJoint>,
    /// Wake-up latency over the last refresh, µs: min, mean, max.
    pub wakeup_latency_us: (f64, f64, f64),
    /// Compute time over the last refresh, µs: min, mean, max.
    pub compute_us: (f64, f64, f64),
    /// Frames received in the last refresh.
    pub frames: u64,
    /// Daemon counters.
    pub overruns: u64,
    /// Daemon counter.
    pub sensor_misses: u64,
    /// Daemon's telemetry drops.
    pub daemon_drops: u64,
    /// Cycles this viewer missed since it started.
    pub viewer_missed: u64,
}

/// Per-joint line of the watch view.
#[derive(Clone, Debug, Default, Serialize)]
pub struct WatchJoint {
    /// Name.
    pub name: String,
    /// Measured position (rad).
    pub q_rad: f64,
    /// Desired position (rad).
    pub q_des_rad: f64,
    /// Error (rad).
    pub e_rad: f64,
    /// Torque (Nm).
    pub tau_nm: f64,
}

/// When `watch` ends (default: never, until Ctrl-C).
#[derive(Clone, Copy, Debug, Default)]
pub struct WatchStop {
    /// After this long (wall time).
    pub duration: Option<Duration>,
    /// After this many snapshots that show a frame.
    pub snapshots: Option<u64>,
}

/// Shows the telemetry of `instance`, refreshed every 100 ms, until `stop`.
pub fn watch(
    instance: &str,
    joint_names: &[String],
    stop: WatchStop,
    json: bool,
) -> anyhow::Result<()> {
    let node = client_node("tdcim-client-watch", true)?;
    let source = TelemetrySource::open(&node, instance)?;
    let refresh = Duration::from_millis(100);
    let started = Instant::now();
    let mut gaps = GapCounter::default();
    let mut invalid = 0;
    let mut latest: Option<TelemetryFrame> = None;
    let mut wakeup = NsStats::default();
    let mut compute = NsStats::default();
    let mut n_frames = 0u64;
    let mut next_draw = Instant::now() + refresh;
    let mut n_shown = 0u64;
    // Only a terminal is redrawn in place (cursor home, clear screen).
    let redraw = std::io::stdout().is_terminal();
    loop {
        source.drain(&mut invalid, |frame| {
            gaps.see(frame.cycle);
            wakeup.add(frame.wakeup_latency_ns);
            compute.add(frame.compute_ns);
            n_frames += 1;
            latest = Some(*frame);
            Ok(())
        })?;
        if Instant::now() >= next_draw {
            next_draw += refresh;
            let snapshot = snapshot(
                latest.as_ref(),
                joint_names,
                &wakeup,
                &compute,
                n_frames,
                &gaps,
            );
            if json {
                tdcim_client::outln!("{}", serde_json::to_string(&snapshot)?);
            } else if redraw {
                tdcim_client::out!("\x1b[H\x1b[2J{}", render(&snapshot, latest.is_some()));
            } else {
                // A pipe or a file gets the snapshots one after the other, no escape codes.
                tdcim_client::outln!("{}", render(&snapshot, latest.is_some()));
            }
            wakeup = NsStats::default();
            compute = NsStats::default();
            n_frames = 0;
            n_shown += u64::from(latest.is_some());
            if stop.snapshots.is_some_and(|count| n_shown >= count) {
                break;
            }
        }
        if stop
            .duration
            .is_some_and(|duration| started.elapsed() >= duration)
        {
            break;
        }
        if node.wait(Duration::from_millis(2)).is_err() {
            break;
        }
    }
    Ok(())
}

fn snapshot(
    frame: Option<&TelemetryFrame>,
    joint_names: &[String],
    wakeup: &NsStats,
    compute: &NsStats,
    n_frames: u64,
    gaps: &GapCounter,
) -> WatchSnapshot {
    let Some(frame) = frame else {
        return WatchSnapshot {
            state: "no telemetry yet".into(),
            ..WatchSnapshot::default()
        };
    };
    let n_joints = (frame.header.n_joints as usize).min(MAX_JOINTS);
    let joints = (0..n_joints)
        .map(|joint| WatchJoint {
            name: joint_names
                .get(joint)
                .cloned()
                .unwrap_or_else(|| format!("j{joint}")),
            q_rad: frame.q_rad[joint],
            q_des_rad: frame.q_des_rad[joint],
            e_rad: frame.e_rad[joint],
            tau_nm: frame.tau_nm[joint],
        })
        .collect();
    WatchSnapshot {
        cycle: frame.cycle,
        state: state_name(frame.state).into(),
        fault: fault_name(frame.fault_code).into(),
        joints,
        wakeup_latency_us: wakeup.summary_us(),
        compute_us: compute.summary_us(),
        frames: n_frames,
        overruns: frame.overrun_count,
        sensor_misses: frame.sensor_misses,
        daemon_drops: frame.telemetry_drops,
        viewer_missed: gaps.n_missing,
    }
}

fn render(snapshot: &WatchSnapshot, have_frame: bool) -> String {
    if !have_frame {
        return "tdcim watch: waiting for telemetry (is tdcimd running?)  Ctrl-C to quit\n".into();
    }
    let mut text = format!(
        "tdcim watch   cycle {}   state {}   fault {}      (Ctrl-C to quit)\n\n",
        snapshot.cycle, snapshot.state, snapshot.fault
    );
    text.push_str(&format!(
        "{:<12} {:>12} {:>12} {:>12} {:>10}\n",
        "joint", "q (rad)", "q_des (rad)", "e (mrad)", "tau (Nm)"
    ));
    for joint in &snapshot.joints {
        text.push_str(&format!(
            "{:<12} {:>12.6} {:>12.6} {:>12.5} {:>10.4}\n",
            joint.name,
            joint.q_rad,
            joint.q_des_rad,
            joint.e_rad * 1e3,
            joint.tau_nm
        ));
    }
    let (w_min, w_mean, w_max) = snapshot.wakeup_latency_us;
    let (c_min, c_mean, c_max) = snapshot.compute_us;
    text.push_str(&format!(
        "\nloop (last 100 ms, {} frames): wake-up latency min/mean/max {w_min:.1}/{w_mean:.1}/{w_max:.1} us, \
         compute {c_min:.1}/{c_mean:.1}/{c_max:.1} us\n",
        snapshot.frames
    ));
    text.push_str(&format!(
        "counters: overruns {}, sensor misses {}, telemetry drops (daemon) {}, missed by this viewer {}\n",
        snapshot.overruns, snapshot.sensor_misses, snapshot.daemon_drops, snapshot.viewer_missed
    ));
    text
}
