//! The flight recorder: a ring, preallocated at start, of the last `recorder.window_s` seconds
//! (plus the post-trigger time) of per-cycle telemetry records, timing included, kept by the
//! gateway thread from the records it already drains (the RT thread does nothing extra). On
//! every entry into Fault and on a client `Dump`, the window before the trigger plus
//! `recorder.post_s` after it is copied out and written as CSV by a writer thread of its own
//! (normal priority), to `<dir>/<prefix>-cycle<N>-<fault|dump>.csv` (written to `.tmp`, then
//! renamed, so a file that exists is complete).
//!
//! Failures are never success: the directory is probed at start ([`RecorderSettings::probe`],
//! the daemon refuses to start without it); the `.tmp` file is created at the trigger, so a
//! `Dump` into a directory that became unwritable is rejected with the OS error; a write that
//! fails later (a full disk) removes the `.tmp` file, is logged when it happens (rate-limited)
//! and counted in `SharedStatus::recorder_failures`. [`FlightRecorder::last_path`] names only
//! a file that was written completely.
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
use std::sync::atomic::Ordering;
use std::sync::{Arc, mpsc};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use tdcim_control::Nanos;
use tdcim_shm_types::telemetry_csv::{self, Tail};
use tdcim_shm_types::{STATE_FAULT, fault_name};
use tracing::{error, info};

use crate::csv_output::LogLimit;
use crate::health::HealthSnapshot;
use crate::ring::{SharedStatus, TelemetryRecord};

/// What [`RecorderSettings::probe`] tried in the directory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DirStep {
    /// Creating the directory (and its parents).
    Create,
    /// Writing the probe file.
    Write,
    /// Removing the probe file.
    Remove,
}

impl core::fmt::Display for DirStep {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            DirStep::Create => "cannot create it",
            DirStep::Write => "cannot write a file in it",
            DirStep::Remove => "cannot remove a file in it",
        })
    }
}

/// The recorder's directory cannot hold its files.
#[derive(Debug, thiserror::Error)]
#[error(
    "recorder.dir {}: {step}: {os_error} (make it writable for tdcimd, or set \
     recorder.enabled = false)",
    dir.display()
)]
pub struct RecorderDirError {
    /// The directory.
    pub dir: PathBuf,
    /// What failed in it.
    pub step: DirStep,
    /// The OS error.
    pub os_error: std::io::Error,
}

/// Why [`RecorderSettings::choose_dir`] found no directory.
#[derive(Debug, thiserror::Error)]
pub enum ChooseDirError {
    /// The configured directory is refused (it is never replaced).
    #[error("{0}")]
    Refused(RecorderDirError),
    /// The default directory is refused and there is no user state directory.
    #[error(
        "{0}; no user state directory to fall back to (set XDG_STATE_HOME or HOME, or \
         recorder.dir)"
    )]
    NoFallback(RecorderDirError),
    /// The default directory and the user's state directory are both refused.
    #[error("{system}; and {fallback}")]
    FallbackRefused {
        /// Why the default directory was refused.
        system: RecorderDirError,
        /// Why the user's state directory was refused.
        fallback: RecorderDirError,
    },
}

/// Why a capture could not start.
#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    /// [`MAX_PENDING`] captures are being written already.
    #[error("flight recorder: {} not captured: {MAX_PENDING} captures are pending already", path.display())]
    Busy {
        /// The capture's file.
        path: PathBuf,
    },
    /// The capture's `.tmp` file could not be created.
    #[error("flight recorder: cannot create {}: {os_error}", tmp.display())]
    Create {
        /// The `.tmp` file.
        tmp: PathBuf,
        /// The OS error.
        os_error: std::io::Error,
    },
}

impl CaptureError {
    /// The reason alone, as the failure log line gives it.
    fn reason(&self) -> String {
        match self {
            CaptureError::Busy { .. } => format!("{MAX_PENDING} captures are pending already"),
            CaptureError::Create { tmp, os_error } => {
                format!("cannot create {}: {os_error}", tmp.display())
            }
        }
    }
}

/// Where and how much to record.
#[derive(Clone, Debug, PartialEq)]
pub struct RecorderSettings {
    /// Directory of the files.
    pub dir: PathBuf,
    /// `dir` was configured (`recorder.dir`): used or refused, never replaced by
    /// [`RecorderSettings::choose_dir`].
    pub dir_configured: bool,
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

/// The user's recordings directory: `$XDG_STATE_HOME/tdcim/recordings` (an absolute path),
/// else `$HOME/.local/state/tdcim/recordings`, as the XDG base directory rules say.
pub fn user_state_dir(xdg_state_home: Option<&str>, home: Option<&str>) -> Option<PathBuf> {
    let base = match (xdg_state_home, home) {
        (Some(state), _) if state.starts_with('/') => PathBuf::from(state),
        (_, Some(home)) if home.starts_with('/') => Path::new(home).join(".local/state"),
        _ => return None,
    };
    Some(base.join("tdcim/recordings"))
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
            dir: section
                .dir
                .clone()
                .unwrap_or_else(|| PathBuf::from(crate::safety_config::DEFAULT_RECORDER_DIR)),
            dir_configured: section.dir.is_some(),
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

    /// Checks at start that files can be created in the directory (creating it if needed):
    /// writes and removes a probe file. The error names the directory and the OS error.
    pub fn probe(&self) -> Result<(), RecorderDirError> {
        let refuse = |step: DirStep, os_error: std::io::Error| RecorderDirError {
            dir: self.dir.clone(),
            step,
            os_error,
        };
        std::fs::create_dir_all(&self.dir).map_err(|error| refuse(DirStep::Create, error))?;
        let probe = self.dir.join(format!(".{}.probe", self.prefix));
        let written = std::fs::File::create(&probe).and_then(|mut file| {
            file.write_all(b"tdcimd probe\n")
                .and_then(|()| file.sync_all())
        });
        let removed = std::fs::remove_file(&probe);
        written.map_err(|error| refuse(DirStep::Write, error))?;
        removed.map_err(|error| refuse(DirStep::Remove, error))
    }

    /// Settles the directory before any thread starts: `dir` if this user may write there;
    /// else, when `dir` was not configured, the user's state directory `state_dir` (see
    /// [`user_state_dir`]). Returns the line the daemon logs at start, naming where.
    pub fn choose_dir(&mut self, state_dir: Option<PathBuf>) -> Result<String, ChooseDirError> {
        let refused = match self.probe() {
            Ok(()) => return Ok(format!("flight recorder: {}", self.dir.display())),
            Err(error) if self.dir_configured => return Err(ChooseDirError::Refused(error)),
            Err(error) => error,
        };
        let Some(state_dir) = state_dir else {
            return Err(ChooseDirError::NoFallback(refused));
        };
        let system_dir = std::mem::replace(&mut self.dir, state_dir);
        match self.probe() {
            Ok(()) => Ok(format!(
                "flight recorder: {} ({} is not writable for this user)",
                self.dir.display(),
                system_dir.display()
            )),
            Err(fallback) => Err(ChooseDirError::FallbackRefused {
                system: refused,
                fallback,
            }),
        }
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
    /// The `.tmp` file, created at the trigger.
    tmp: PathBuf,
    file: std::fs::File,
    trigger_cycle: u64,
    records_after: usize,
    since: Instant,
}

struct Job {
    path: PathBuf,
    tmp: PathBuf,
    file: std::fs::File,
    rows: Vec<Row>,
    trigger_cycle: u64,
}

/// The `.tmp` file a capture is written to before it is renamed to `path`.
fn tmp_path(path: &Path) -> PathBuf {
    path.with_extension("csv.tmp")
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
    /// The last file written completely.
    last_path: String,
    jobs: Option<mpsc::Sender<Job>>,
    /// Files the writer thread has written.
    written: mpsc::Receiver<PathBuf>,
    writer: Option<JoinHandle<()>>,
    status: Arc<SharedStatus>,
    log: LogLimit,
}

/// Counts and logs (rate-limited) one capture that was not written.
fn failed(status: &SharedStatus, log: &mut LogLimit, path: &Path, message: &str) {
    let n_failures = status.recorder_failures.fetch_add(1, Ordering::Relaxed) + 1;
    if let Some(suppressed) = log.allow() {
        error!(
            "flight recorder: {} not written: {message} ({n_failures} failures so far{})",
            path.display(),
            if suppressed > 0 {
                format!(", {suppressed} not logged")
            } else {
                String::new()
            }
        );
    }
}

impl FlightRecorder {
    /// Preallocates the ring (writing every slot once, so its pages exist) and starts the
    /// writer thread; failures are counted in `status.recorder_failures`.
    pub fn new(
        settings: RecorderSettings,
        status: Arc<SharedStatus>,
    ) -> std::io::Result<FlightRecorder> {
        let capacity = settings.window_cycles + settings.post_cycles + 1;
        let empty = Row {
            record: TelemetryRecord::ZERO,
            health: HealthSnapshot::default(),
        };
        let ring = vec![empty; capacity];
        let (jobs, receiver) = mpsc::channel::<Job>();
        let (written_tx, written) = mpsc::channel::<PathBuf>();
        let joint_names = settings.joint_names.clone();
        let writer_status = Arc::clone(&status);
        let writer = std::thread::Builder::new()
            .name("tdcimd-recorder".into())
            .spawn(move || {
                let mut log = LogLimit::default();
                while let Ok(job) = receiver.recv() {
                    let (n_rows, trigger_cycle) = (job.rows.len(), job.trigger_cycle);
                    let (path, tmp) = (job.path.clone(), job.tmp.clone());
                    match write_file(job, &joint_names) {
                        Ok(()) => {
                            info!(
                                "flight recorder: {n_rows} cycles around cycle {trigger_cycle} \
                                 written to {}",
                                path.display()
                            );
                            let _ = written_tx.send(path);
                        }
                        Err(error) => {
                            let removed = match std::fs::remove_file(&tmp) {
                                Ok(()) => String::new(),
                                Err(remove) if remove.kind() == std::io::ErrorKind::NotFound => {
                                    String::new()
                                }
                                Err(remove) => {
                                    format!("; removing {} failed: {remove}", tmp.display())
                                }
                            };
                            failed(
                                &writer_status,
                                &mut log,
                                &path,
                                &format!("{error}{removed}"),
                            );
                        }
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
            written,
            writer: Some(writer),
            status,
            log: LogLimit::default(),
        })
    }

    /// The settings.
    pub fn settings(&self) -> &RecorderSettings {
        &self.settings
    }

    /// Path of the last file written completely (empty before the first).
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
            // A failure is counted and logged there.
            let _ = self.start(path, frame.cycle);
        }
        self.previous_state = frame.state;
        for pending in &mut self.pending {
            if pending.trigger_cycle < frame.cycle {
                pending.records_after += 1;
            }
        }
        self.poll();
    }

    /// A client asked for a dump: returns the path it will have once written, or why it
    /// cannot be captured.
    pub fn dump(&mut self) -> Result<PathBuf, CaptureError> {
        let cycle = self.last_cycle;
        let path = self.settings.dump_path(cycle);
        self.start(path.clone(), cycle)?;
        Ok(path)
    }

    /// Creates the capture's `.tmp` file and waits for the post-trigger cycles; a failure is
    /// counted, logged and returned.
    fn start(&mut self, path: PathBuf, trigger_cycle: u64) -> Result<(), CaptureError> {
        if self.pending.len() >= MAX_PENDING {
            let message = format!("{MAX_PENDING} captures are pending already");
            failed(&self.status, &mut self.log, &path, &message);
            return Err(CaptureError::Busy { path });
        }
        if self.pending.iter().any(|pending| pending.path == path) {
            // A second trigger in the same cycle is the same capture.
            return Ok(());
        }
        let tmp = tmp_path(&path);
        let file = match std::fs::File::create(&tmp) {
            Ok(file) => file,
            Err(os_error) => {
                let error = CaptureError::Create { tmp, os_error };
                failed(&self.status, &mut self.log, &path, &error.reason());
                return Err(error);
            }
        };
        self.pending.push(Pending {
            path,
            tmp,
            file,
            trigger_cycle,
            records_after: 0,
            since: Instant::now(),
        });
        Ok(())
    }

    /// Hands complete captures (enough cycles after the trigger, or the wall-time limit
    /// passed) to the writer thread.
    pub fn poll(&mut self) {
        while let Ok(path) = self.written.try_recv() {
            self.last_path = path.display().to_string();
        }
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
            let job = Job {
                path: pending.path,
                tmp: pending.tmp,
                file: pending.file,
                rows,
                trigger_cycle: pending.trigger_cycle,
            };
            if let Err(mpsc::SendError(job)) = jobs.send(job) {
                let _ = std::fs::remove_file(&job.tmp);
                failed(
                    &self.status,
                    &mut self.log,
                    &job.path,
                    "the recorder's writer thread has ended",
                );
            }
        }
    }

    /// Writes every pending capture with what it has and waits for the writer.
    pub fn finish(&mut self) {
        while let Some(pending) = self.pending.pop() {
            self.flush(pending);
        }
        drop(self.jobs.take());
        if let Some(writer) = self.writer.take() {
            let _ = writer.join();
        }
        while let Ok(path) = self.written.try_recv() {
            self.last_path = path.display().to_string();
        }
    }
}

/// Writes the capture to its `.tmp` file, syncs it and renames it into place (the caller
/// removes the `.tmp` file on failure).
fn write_file(job: Job, joint_names: &[String]) -> std::io::Result<()> {
    let mut out = BufWriter::with_capacity(1 << 20, job.file);
    write_header(&mut out, joint_names)?;
    let mut line = Vec::with_capacity(4096);
    for row in &job.rows {
        line.clear();
        write_row(&mut line, row, joint_names.len())?;
        out.write_all(&line)?;
    }
    out.flush()?;
    let file = out.into_inner().map_err(|error| error.into_error())?;
    file.sync_all()?;
    std::fs::rename(&job.tmp, &job.path)
}

/// The recorder's CSV header (see the module documentation).
pub fn write_header(out: &mut dyn Write, joint_names: &[String]) -> std::io::Result<()> {
    telemetry_csv::write_header(out, joint_names, Tail::Daemon)?;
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
    let frame = &row.record.frame;
    let t_s = Nanos(row.record.measurement_time_ns).as_secs_f64();
    telemetry_csv::write_row(out, t_s, frame, n_joints, Tail::Daemon)?;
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
            dir_configured: true,
            prefix: "t".into(),
            window_cycles: 10,
            post_cycles: 5,
            post_wall: Duration::from_secs(60),
            joint_names: vec!["a".into()],
        };
        settings.probe().unwrap();
        let status = Arc::new(SharedStatus::new());
        let mut recorder = FlightRecorder::new(settings.clone(), Arc::clone(&status)).unwrap();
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
        // Named only once written.
        assert_eq!(recorder.last_path(), "");
        recorder.finish();
        assert_eq!(recorder.last_path(), expected.display().to_string());
        assert_eq!(status.recorder_failures.load(Ordering::Relaxed), 0);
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

    #[test]
    fn a_capture_that_cannot_be_created_is_refused_counted_and_not_named() {
        let dir = std::env::temp_dir().join(format!("tdcimd-recorder-gone-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let settings = RecorderSettings {
            dir: dir.clone(),
            dir_configured: true,
            prefix: "t".into(),
            window_cycles: 10,
            post_cycles: 0,
            post_wall: Duration::from_secs(60),
            joint_names: vec!["a".into()],
        };
        settings.probe().unwrap();
        let status = Arc::new(SharedStatus::new());
        let mut recorder = FlightRecorder::new(settings.clone(), Arc::clone(&status)).unwrap();
        let mut record = TelemetryRecord::ZERO;
        record.frame = TelemetryFrame::new(1);
        record.frame.cycle = 7;
        recorder.push(&record, HealthSnapshot::default());
        // The directory disappears after the start-up probe.
        std::fs::remove_dir_all(&dir).unwrap();
        let error = recorder.dump().unwrap_err().to_string();
        let tmp = tmp_path(&settings.dump_path(7));
        assert_eq!(
            error,
            format!(
                "flight recorder: cannot create {}: No such file or directory (os error 2)",
                tmp.display()
            )
        );
        recorder.finish();
        assert_eq!(recorder.last_path(), "");
        assert_eq!(status.recorder_failures.load(Ordering::Relaxed), 1);
        assert!(!dir.exists());
    }

    #[test]
    fn the_probe_names_the_directory_and_the_os_error() {
        let settings = RecorderSettings {
            dir: PathBuf::from("/proc/tdcimd-recordings"),
            dir_configured: true,
            prefix: "t".into(),
            window_cycles: 1,
            post_cycles: 0,
            post_wall: Duration::from_secs(1),
            joint_names: vec!["a".into()],
        };
        let error = settings.probe().unwrap_err().to_string();
        assert!(
            error.starts_with("recorder.dir /proc/tdcimd-recordings: cannot create it: "),
            "{error}"
        );
    }

    #[test]
    fn an_unwritable_default_directory_falls_back_to_the_users_state_directory() {
        assert_eq!(
            user_state_dir(Some("/xdg/state"), Some("/home/u")),
            Some(PathBuf::from("/xdg/state/tdcim/recordings"))
        );
        // A relative XDG_STATE_HOME is ignored, as the XDG rules say.
        assert_eq!(
            user_state_dir(Some("state"), Some("/home/u")),
            Some(PathBuf::from("/home/u/.local/state/tdcim/recordings"))
        );
        assert_eq!(user_state_dir(None, None), None);
        let base = std::env::temp_dir().join(format!("tdcim-rec-fallback-{}", std::process::id()));
        let fallback = base.join("state/tdcim/recordings");
        let section = crate::safety_config::RecorderSection::default();
        let mut settings = RecorderSettings::new(&section, 1000, vec!["a".into()], "t".into());
        assert!(!settings.dir_configured);
        // As a user who may not write the system directory (here: under /proc).
        settings.dir = PathBuf::from("/proc/tdcimd-recordings");
        let line = settings.choose_dir(Some(fallback.clone())).unwrap();
        assert_eq!(
            line,
            format!(
                "flight recorder: {} (/proc/tdcimd-recordings is not writable for this user)",
                fallback.display()
            )
        );
        assert_eq!(settings.dir, fallback);
        assert!(fallback.is_dir());
        // Nowhere to go: both reasons.
        settings.dir = PathBuf::from("/proc/tdcimd-recordings");
        let error = settings
            .choose_dir(Some(PathBuf::from("/proc/tdcimd-state")))
            .unwrap_err()
            .to_string();
        assert!(
            error.starts_with("recorder.dir /proc/tdcimd-recordings: cannot create it: ")
                && error.contains("; and recorder.dir /proc/tdcimd-state: cannot create it: "),
            "{error}"
        );
        // A configured directory is used or refused, never replaced.
        let mut configured = settings.clone();
        configured.dir = PathBuf::from("/proc/tdcimd-recordings");
        configured.dir_configured = true;
        let error = configured
            .choose_dir(Some(fallback.clone()))
            .unwrap_err()
            .to_string();
        assert!(
            error.starts_with("recorder.dir /proc/tdcimd-recordings: "),
            "{error}"
        );
        assert_eq!(configured.dir, PathBuf::from("/proc/tdcimd-recordings"));
        std::fs::remove_dir_all(&base).unwrap();
    }
}
