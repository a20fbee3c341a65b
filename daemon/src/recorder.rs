//! The flight recorder: a ring, preallocated at start, of the last `recorder.window_s` seconds
//! (plus the post-trigger time) of per-cycle telemetry records, timing included, kept by the
//! gateway thread from the records it already drains (the RT thread does nothing extra). On
//! every entry into Fault and on a client `Dump`, the window before the trigger plus
//! `recorder.post_s` after it is copied out and written as CSV by a writer thread of its own
//! (normal priority), to `<dir>/<prefix>-cycle<N>-<fault|dump>.csv` (written to `.tmp`, then
//! renamed, so a file that exists is complete).
//!
//! Columns: exactly the `--telemetry-csv` columns (the offline simulator's columns first,
//! then cycle, state, fault code, flags, timing and counters), then `monotonic_ns`,
//! `saturated_mask`, `trajectory_id`, `trajectory_time_s`, per joint `qd_des`/`qdd_des`, and the
//! TDC health indicators of [`crate::health`].
//!
//! The file name is a pure function of the trigger ([`RecorderSettings::fault_path`]), so the
//! supervisor thread names it in the fault's log line without asking the gateway.

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use tdcim_shm_types::{STATE_FAULT, fault_name};
use tracing::{info, warn};

use crate::gateway::{write_csv_header, write_csv_row};
use crate::health::HealthSnapshot;
use crate::ring::TelemetryRecord;

/// Where and how much to record.
#[derive(Clone, Debug, PartialEq)]
pub struct RecorderSettings {
    /// Directory of the files.
    pub dir: PathBuf,
    /// File name prefix (unique per daemon run: start time and pid).
    pub prefix: String,
    /// Cycles kept before a trigger.
    pub window_cycles: usize,
    /// Cycles recorded after a trigger.
    pub post_cycles: usize,
    /// Longest wait for the post-trigger cycles (they stop coming when the plant is gone).
    pub post_wall: Duration,
    /// Joint names (CSV columns).
    pub joint_names: Vec<String>,
}

impl RecorderSettings {
    /// From the `[recorder]` section at `rate_hz`.
    pub fn new(
        section: &crate::safety_config::RecorderSection,
        rate_hz: u32,
        joint_names: Vec<String>,
        prefix: String,
    ) -> RecorderSettings {
        let rate = f64::from(rate_hz.max(1));
        RecorderSettings {
            dir: section.dir.clone(),
            prefix,
            window_cycles: ((section.window_s * rate).ceil() as usize).max(1),
            post_cycles: (section.post_s * rate).ceil() as usize,
            post_wall: Duration::from_secs_f64(section.post_s),
            joint_names,
        }
    }

    /// A prefix unique to this daemon run: `tdcimd-<unix seconds>-<pid>`.
    pub fn run_prefix() -> String {
        let unix_s = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|elapsed| elapsed.as_secs())
            .unwrap_or(0);
        format!("tdcimd-{unix_s}-{}", std::process::id())
    }

    /// The file of a fault entered at `cycle` with `fault_code`.
    pub fn fault_path(&self, cycle: u64, fault_code: u32) -> PathBuf {
        self.dir.join(format!(
            "{}-cycle{cycle}-{}.csv",
            self.prefix,
            fault_name(fault_code)
        ))
    }

    /// The file of a dump requested at `cycle`.
    pub fn dump_path(&self, cycle: u64) -> PathBuf {
        self.dir
            .join(format!("{}-cycle{cycle}-dump.csv", self.prefix))
    }
}

#[derive(Clone, Copy)]
struct Row {
    record: TelemetryRecord,
    health: HealthSnapshot,
}

struct Pending {
    path: PathBuf,
    trigger_cycle: u64,
    records_after: usize,
    since: Instant,
}

struct Job {
    path: PathBuf,
    rows: Vec<Row>,
    trigger_cycle: u64,
}

/// Maximum number of captures waiting for their post-trigger cycles at once.
const MAX_PENDING: usize = 8;

/// The recorder (gateway thread side).
pub struct FlightRecorder {
    settings: RecorderSettings,
    ring: Vec<Row>,
    head: usize,
    len: usize,
    pending: Vec<Pending>,
    previous_state: u32,
    last_cycle: u64,
    last_path: String,
    jobs: Option<mpsc::Sender<Job>>,
    writer: Option<JoinHandle<()>>,
}

impl FlightRecorder {
    /// Preallocates the ring (writing every slot once, so its pages exist) and starts the
    /// writer thread.
    pub fn new(settings: RecorderSettings) -> std::io::Result<FlightRecorder> {
        let capacity = settings.window_cycles + settings.post_cycles + 1;
        let empty = Row {
            record: TelemetryRecord::ZERO,
            health: HealthSnapshot::default(),
        };
        let ring = vec![empty; capacity];
        let (jobs, receiver) = mpsc::channel::<Job>();
        let joint_names = settings.joint_names.clone();
        let writer = std::thread::Builder::new()
            .name("tdcimd-recorder".into())
            .spawn(move || {
                while let Ok(job) = receiver.recv() {
                    match write_file(&job, &joint_names) {
                        Ok(()) => info!(
                            "flight recorder: {} cycles around cycle {} written to {}",
                            job.rows.len(),
                            job.trigger_cycle,
                            job.path.display()
                        ),
                        Err(error) => warn!(
                            "flight recorder: cannot write {}: {error}",
                            job.path.display()
                        ),
                    }
                }
            })?;
        Ok(FlightRecorder {
            settings,
            ring,
            head: 0,
            len: 0,
            pending: Vec::with_capacity(MAX_PENDING),
            previous_state: 0,
            last_cycle: 0,
            last_path: String::new(),
            jobs: Some(jobs),
            writer: Some(writer),
        })
    }

    /// The settings.
    pub fn settings(&self) -> &RecorderSettings {
        &self.settings
    }

    /// Path of the last trigger's file (empty before the first).
    pub fn last_path(&self) -> &str {
        &self.last_path
    }

    /// Takes one record; an entry into Fault triggers a capture.
    pub fn push(&mut self, record: &TelemetryRecord, health: HealthSnapshot) {
        let capacity = self.ring.len();
        self.ring[self.head] = Row {
            record: *record,
            health,
        };
        self.head = (self.head + 1) % capacity;
        self.len = (self.len + 1).min(capacity);
        let frame = &record.frame;
        self.last_cycle = frame.cycle;
        if frame.state == STATE_FAULT && self.previous_state != STATE_FAULT {
            let path = self.settings.fault_path(frame.cycle, frame.fault_code);
            self.start(path, frame.cycle);
        }
        self.previous_state = frame.state;
        for pending in &mut self.pending {
            if pending.trigger_cycle < frame.cycle {
                pending.records_after += 1;
            }
        }
        self.poll();
    }

    /// A client asked for a dump: returns the path it will have.
    pub fn dump(&mut self) -> PathBuf {
        let cycle = self.last_cycle;
        let path = self.settings.dump_path(cycle);
        self.start(path.clone(), cycle);
        path
    }

    fn start(&mut self, path: PathBuf, trigger_cycle: u64) {
        self.last_path = path.display().to_string();
        if self.pending.len() >= MAX_PENDING {
            warn!(
                "flight recorder: {MAX_PENDING} captures pending, {} is skipped",
                path.display()
            );
            return;
        }
        self.pending.push(Pending {
            path,
            trigger_cycle,
            records_after: 0,
            since: Instant::now(),
        });
    }

    /// Hands complete captures (enough cycles after the trigger, or the wall-time limit
    /// passed) to the writer thread.
    pub fn poll(&mut self) {
        let mut idx = 0;
        while idx < self.pending.len() {
            let pending = &self.pending[idx];
            if pending.records_after >= self.settings.post_cycles
                || pending.since.elapsed() >= self.settings.post_wall
            {
                let pending = self.pending.swap_remove(idx);
                self.flush(pending);
            } else {
                idx += 1;
            }
        }
    }

    fn flush(&mut self, pending: Pending) {
        let capacity = self.ring.len();
        let first_cycle = pending
            .trigger_cycle
            .saturating_sub(self.settings.window_cycles as u64);
        let mut rows = Vec::with_capacity(self.len);
        for offset in 0..self.len {
            let row = self.ring[(self.head + capacity - self.len + offset) % capacity];
            if row.record.frame.cycle >= first_cycle {
                rows.push(row);
            }
        }
        if let Some(jobs) = &self.jobs {
            let _ = jobs.send(Job {
                path: pending.path,
                rows,
                trigger_cycle: pending.trigger_cycle,
            });
        }
    }

    /// Writes every pending capture with what it has and waits for the writer.
    pub fn finish(mut self) {
        while let Some(pending) = self.pending.pop() {
            self.flush(pending);
        }
        drop(self.jobs.take());
        if let Some(writer) = self.writer.take() {
            let _ = writer.join();
        }
    }
}

fn write_file(job: &Job, joint_names: &[String]) -> std::io::Result<()> {
    if let Some(dir) = job.path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let tmp = job.path.with_extension("csv.tmp");
    {
        let file = std::fs::File::create(&tmp)?;
        let mut out = BufWriter::with_capacity(1 << 20, file);
        write_header(&mut out, joint_names)?;
        let mut line = Vec::with_capacity(4096);
        for row in &job.rows {
            line.clear();
            write_row(&mut line, row, joint_names.len())?;
            out.write_all(&line)?;
        }
        out.flush()?;
    }
    std::fs::rename(&tmp, &job.path)
}

fn without_newline(mut bytes: Vec<u8>) -> Vec<u8> {
    while bytes
        .last()
        .is_some_and(|byte| *byte == b'\n' || *byte == b'\r')
    {
        bytes.pop();
    }
    bytes
}

/// The recorder's CSV header (see the module documentation).
pub fn write_header(out: &mut dyn Write, joint_names: &[String]) -> std::io::Result<()> {
    let mut base = Vec::new();
    write_csv_header(&mut base, joint_names)?;
    out.write_all(&without_newline(base))?;
    write!(
        out,
        ",monotonic_ns,saturated_mask,trajectory_id,trajectory_time_s"
    )?;
    for name in joint_names {
        write!(out, ",qd_des_rad_s_{name},qdd_des_rad_s2_{name}")?;
    }
    writeln!(out, ",tde_error_rms_nm,saturation_ratio,chatter_rms_nm")
}

fn write_row(out: &mut Vec<u8>, row: &Row, n_joints: usize) -> std::io::Result<()> {
    let mut base = Vec::with_capacity(2048);
    write_csv_row(&mut base, &row.record, n_joints)?;
    out.extend_from_slice(&without_newline(base));
    let frame = &row.record.frame;
    write!(
        out,
        ",{},{},{},{}",
        frame.monotonic_ns, frame.saturated_mask, frame.trajectory_id, frame.trajectory_time_s
    )?;
    for joint_idx in 0..n_joints {
        write!(
            out,
            ",{},{}",
            frame.qd_des_rad_s[joint_idx], frame.qdd_des_rad_s2[joint_idx]
        )?;
    }
    writeln!(
        out,
        ",{},{},{}",
        row.health.tde_error_rms_nm, row.health.saturation_ratio, row.health.chatter_rms_nm
    )
}

/// Whether `path` is inside `dir` (for messages and tests).
pub fn is_in(path: &Path, dir: &Path) -> bool {
    path.starts_with(dir)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use tdcim_shm_types::{FAULT_ESTOP, STATE_RUNNING, TelemetryFrame};

    #[test]
    fn a_fault_writes_the_window_before_and_the_cycles_after() {
        let dir = std::env::temp_dir().join(format!("tdcimd-recorder-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let settings = RecorderSettings {
            dir: dir.clone(),
            prefix: "t".into(),
            window_cycles: 10,
            post_cycles: 5,
            post_wall: Duration::from_secs(60),
            joint_names: vec!["a".into()],
        };
        let mut recorder = FlightRecorder::new(settings.clone()).unwrap();
        let mut record = TelemetryRecord::ZERO;
        record.frame = TelemetryFrame::new(1);
        for cycle in 1..=100u64 {
            record.frame.cycle = cycle;
            (record.frame.state, record.frame.fault_code) = if cycle >= 50 {
                (STATE_FAULT, FAULT_ESTOP)
            } else {
                (STATE_RUNNING, 0)
            };
            recorder.push(&record, HealthSnapshot::default());
        }
        let expected = settings.fault_path(50, FAULT_ESTOP);
        assert_eq!(recorder.last_path(), expected.display().to_string());
        recorder.finish();
        let text = std::fs::read_to_string(&expected).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert!(lines[0].starts_with("t_s,q_rad_a,"), "{}", lines[0]);
        // Cycles 40..=55: the window before, the trigger, the 5 after.
        assert_eq!(lines.len(), 1 + 16);
        let cycle_col = lines[0].split(',').position(|c| c == "cycle").unwrap();
        let cycles: Vec<u64> = lines[1..]
            .iter()
            .map(|line| line.split(',').nth(cycle_col).unwrap().parse().unwrap())
            .collect();
        assert_eq!(cycles.first(), Some(&40));
        assert_eq!(cycles.last(), Some(&55));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
