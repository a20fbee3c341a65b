//! Support harness for the process-level integration tests: locates (and builds, once per
//! test binary) the real `tdcimd`, `tdcim-plant-sim` and `tdcim-client` binaries, gives each
//! test a temporary directory and a private iceoryx2 instance name, and wraps children in guards
//! that kill them on drop, with bounded waits so that no test hangs. For the real-time tests it
//! starts a child under `SCHED_FIFO` when the machine permits it ([`ChildGuard::spawn_fifo`])
//! and reads back how the kernel schedules each thread of a process ([`thread_scheduling`]).
//!
//! Binaries: `env!("CARGO_BIN_EXE_…")` only exists for a crate's own binaries, so the harness
//! runs `cargo build -p tdcimd -p tdcim-plant-sim -p tdcim-client` (same profile as the test)
//! the first time a test asks for a binary, then uses `<target dir>/<profile>/`. The target directory is
//! `CARGO_TARGET_DIR` if set, else derived from the test executable's own path
//! (`target/<profile>/deps/<test>`); the build is told to write there (`--target-dir`). Set
//! `TDCIM_TESTS_NO_BUILD=1` to skip the build step.

pub mod channel;
pub use channel::TestChannel;

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use tdcim_shm_types::telemetry_csv::CsvTable;

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

/// The workspace root (parent of this crate's folder).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."))
}

fn profile_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap_or_default();
    // target/<profile>/deps/<test-binary>
    let from_exe = exe
        .parent()
        .and_then(Path::parent)
        .map(Path::to_path_buf)
        .unwrap_or_else(|| workspace_root().join("target/debug"));
    match std::env::var_os("CARGO_TARGET_DIR") {
        Some(dir) => {
            let profile = from_exe
                .file_name()
                .map(|name| name.to_os_string())
                .unwrap_or_else(|| "debug".into());
            PathBuf::from(dir).join(profile)
        }
        None => from_exe,
    }
}

static BUILT: OnceLock<Result<PathBuf, String>> = OnceLock::new();

/// The directory holding `tdcimd`, `tdcim-plant-sim` and `tdcim-client`, built first if needed.
pub fn bin_dir() -> PathBuf {
    let result = BUILT.get_or_init(|| {
        let dir = profile_dir();
        if std::env::var_os("TDCIM_TESTS_NO_BUILD").is_none() {
            let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
            let mut command = Command::new(cargo);
            // The whole workspace, as the README's build command: `-p` for the three would
            // resolve other features (no test-support crate in the build) and rebuild them.
            command
                .current_dir(workspace_root())
                .args(["build", "--workspace"]);
            if dir.file_name().is_some_and(|name| name == "release") {
                command.arg("--release");
            }
            // Build where the binaries are read from: a test executable built with another
            // target directory (a shared `CARGO_TARGET_DIR`, or a second clone using this
            // one's) would otherwise build into one place and run stale binaries from another.
            if let Some(target_dir) = dir.parent() {
                command.arg("--target-dir").arg(target_dir);
            }
            let status = command
                .status()
                .map_err(|error| format!("cannot run cargo build: {error}"))?;
            if !status.success() {
                return Err(format!("cargo build failed: {status}"));
            }
        }
        for name in ["tdcimd", "tdcim-plant-sim", "tdcim-client"] {
            if !dir.join(name).exists() {
                return Err(format!("{} is missing", dir.join(name).display()));
            }
        }
        Ok(dir)
    });
    match result {
        Ok(dir) => dir.clone(),
        Err(message) => panic!("test binaries: {message}"),
    }
}

/// A temporary directory removed on drop.
pub struct TempDir {
    path: PathBuf,
}

impl TempDir {
    /// A fresh directory named after the test.
    pub fn new(test: &str) -> TempDir {
        let path = std::env::temp_dir().join(format!("tdcim-tests-{}-{test}", std::process::id()));
        let _ = std::fs::remove_dir_all(&path);
        std::fs::create_dir_all(&path).unwrap_or_else(|error| panic!("temp dir: {error}"));
        TempDir { path }
    }

    /// Its path.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        if std::env::var_os("TDCIM_TESTS_KEEP").is_none() {
            let _ = std::fs::remove_dir_all(&self.path);
        }
    }
}

/// A private iceoryx2 instance name for one test.
pub fn instance(test: &str) -> String {
    format!("t{}-{test}", std::process::id())
}

/// Whether this machine lets a program run under `SCHED_FIFO` at `priority` (root,
/// `CAP_SYS_NICE` or `RLIMIT_RTPRIO >= priority`), probed by running `chrt -f <priority> true`;
/// `Err` says why not.
pub fn fifo_permitted(priority: u8) -> Result<(), String> {
    let output = Command::new("chrt")
        .args(["-f", &priority.to_string(), "true"])
        .stdin(Stdio::null())
        .output()
        .map_err(|error| format!("cannot run chrt: {error}"))?;
    if output.status.success() {
        Ok(())
    } else {
        let stderr = String::from_utf8_lossy(&output.stderr);
        Err(format!("chrt -f {priority} refused: {}", stderr.trim()))
    }
}

/// A thread's scheduling policy and real-time priority, as `/proc/<pid>/task/<tid>/stat`
/// reports them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Scheduling {
    /// `SCHED_OTHER` 0, `SCHED_FIFO` 1, `SCHED_RR` 2, `SCHED_BATCH` 3, `SCHED_IDLE` 5, ...
    pub policy: u32,
    /// 1..=99 under `SCHED_FIFO` / `SCHED_RR`, else 0.
    pub rt_priority: u32,
}

impl Scheduling {
    /// `SCHED_FIFO`.
    pub const FIFO: u32 = 1;

    /// The `SCHED_FIFO` priority, if that is the policy.
    pub fn fifo_priority(&self) -> Option<u32> {
        (self.policy == Self::FIFO).then_some(self.rt_priority)
    }
}

impl std::fmt::Display for Scheduling {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.policy {
            0 => write!(f, "SCHED_OTHER"),
            1 => write!(f, "SCHED_FIFO {}", self.rt_priority),
            2 => write!(f, "SCHED_RR {}", self.rt_priority),
            3 => write!(f, "SCHED_BATCH"),
            5 => write!(f, "SCHED_IDLE"),
            6 => write!(f, "SCHED_DEADLINE"),
            other => write!(f, "policy {other}"),
        }
    }
}

/// Parses a `stat` line: the fields after the `(comm)` (which may hold spaces and
/// parentheses) start at field 3; `rt_priority` is field 40, `policy` field 41.
fn parse_scheduling(stat: &str) -> Option<Scheduling> {
    let after_comm = &stat[stat.rfind(')')? + 1..];
    let fields: Vec<&str> = after_comm.split_whitespace().collect();
    Some(Scheduling {
        rt_priority: fields.get(40 - 3)?.parse().ok()?,
        policy: fields.get(41 - 3)?.parse().ok()?,
    })
}

/// The threads of process `pid`: name (`comm`) and scheduling, in `/proc` order (the main
/// thread first). Empty if the process is gone.
pub fn thread_scheduling(pid: Pid) -> Vec<(String, Scheduling)> {
    let task_dir = PathBuf::from(format!("/proc/{pid}/task"));
    let Ok(entries) = std::fs::read_dir(&task_dir) else {
        return Vec::new();
    };
    let mut tids: Vec<u32> = entries
        .flatten()
        .filter_map(|entry| entry.file_name().to_str()?.parse().ok())
        .collect();
    tids.sort_unstable();
    tids.into_iter()
        .filter_map(|tid| {
            let dir = task_dir.join(tid.to_string());
            let comm = std::fs::read_to_string(dir.join("comm")).ok()?;
            let stat = std::fs::read_to_string(dir.join("stat")).ok()?;
            Some((comm.trim_end().to_string(), parse_scheduling(&stat)?))
        })
        .collect()
}

/// A child process killed (SIGKILL) and reaped on drop unless it was waited for.
pub struct ChildGuard {
    name: String,
    child: Option<Child>,
    stderr_path: PathBuf,
}

impl ChildGuard {
    /// Starts `program args…` with stdout and stderr in `dir/<name>.{out,err}`.
    pub fn spawn(name: &str, program: &Path, args: &[&str], dir: &Path) -> ChildGuard {
        ChildGuard::spawn_env(name, program, args, dir, &[])
    }

    /// Like [`ChildGuard::spawn`], with these variables added to the environment.
    pub fn spawn_env(
        name: &str,
        program: &Path,
        args: &[&str],
        dir: &Path,
        env: &[(&str, &str)],
    ) -> ChildGuard {
        let stdout =
            File::create(dir.join(format!("{name}.out"))).unwrap_or_else(|e| panic!("{e}"));
        let stderr_path = dir.join(format!("{name}.err"));
        let stderr = File::create(&stderr_path).unwrap_or_else(|e| panic!("{e}"));
        let child = Command::new(program)
            .args(args)
            .current_dir(workspace_root())
            .env("RUST_LOG", "info")
            .envs(env.iter().copied())
            .stdin(Stdio::null())
            .stdout(stdout)
            .stderr(stderr)
            .spawn()
            .unwrap_or_else(|error| panic!("spawn {}: {error}", program.display()));
        ChildGuard {
            name: name.to_string(),
            child: Some(child),
            stderr_path,
        }
    }

    /// Starts `program args…` like [`ChildGuard::spawn`], under `SCHED_FIFO` at `priority`
    /// (through `chrt -f`, which execs it: same pid) when [`fifo_permitted`]; otherwise
    /// plainly, and the `Err` says why.
    pub fn spawn_fifo(
        name: &str,
        program: &Path,
        args: &[&str],
        dir: &Path,
        priority: u8,
    ) -> (ChildGuard, Result<(), String>) {
        match fifo_permitted(priority) {
            Ok(()) => {
                let priority = priority.to_string();
                let program = program.display().to_string();
                let mut chrt_args = vec!["-f", priority.as_str(), program.as_str()];
                chrt_args.extend_from_slice(args);
                let guard = ChildGuard::spawn(name, Path::new("chrt"), &chrt_args, dir);
                (guard, Ok(()))
            }
            Err(why) => (ChildGuard::spawn(name, program, args, dir), Err(why)),
        }
    }

    /// The process id.
    pub fn pid(&self) -> Pid {
        Pid::from_raw(
            self.child
                .as_ref()
                .map(|child| child.id() as i32)
                .unwrap_or(0),
        )
    }

    /// Sends a signal.
    pub fn signal(&self, signal: Signal) {
        let _ = kill(self.pid(), signal);
    }

    /// Whether it is still running.
    pub fn is_running(&mut self) -> bool {
        match self.child.as_mut() {
            Some(child) => matches!(child.try_wait(), Ok(None)),
            None => false,
        }
    }

    /// Whether it is stopped by a signal (state `T` in `/proc/<pid>/stat`), as a plant that
    /// paused itself (`--inject pause-at=N`) is.
    pub fn is_stopped(&self) -> bool {
        let stat =
            std::fs::read_to_string(format!("/proc/{}/stat", self.pid())).unwrap_or_default();
        // The state follows the command name in parentheses, which may contain spaces.
        stat.rsplit_once(')')
            .is_some_and(|(_, rest)| rest.trim_start().starts_with('T'))
    }

    /// Waits up to `timeout` for the exit; `None` if still running.
    pub fn wait_timeout(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let started = Instant::now();
        loop {
            let child = self.child.as_mut()?;
            if let Ok(Some(status)) = child.try_wait() {
                self.child = None;
                return Some(status);
            }
            if started.elapsed() > timeout {
                return None;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Its stderr so far.
    pub fn stderr(&self) -> String {
        std::fs::read_to_string(&self.stderr_path).unwrap_or_default()
    }

    /// Its name.
    pub fn name(&self) -> &str {
        &self.name
    }
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        if let Some(mut child) = self.child.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// Polls `condition` every 10 ms until it holds or `timeout` passes; returns whether it held.
pub fn wait_until(timeout: Duration, mut condition: impl FnMut() -> bool) -> bool {
    let started = Instant::now();
    while started.elapsed() < timeout {
        if condition() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    condition()
}

/// Number of complete lines of a file (0 if missing).
pub fn count_lines(path: &Path) -> usize {
    std::fs::read(path)
        .map(|bytes| bytes.iter().filter(|byte| **byte == b'\n').count())
        .unwrap_or(0)
}

/// Counts the complete lines of a growing file, reading only what was appended since the
/// last call (polling a multi-megabyte telemetry CSV every 10 ms by reading it whole would
/// load the machine the real-time test runs on).
pub struct LineCounter {
    path: PathBuf,
    offset: u64,
    lines: usize,
    buffer: Vec<u8>,
}

impl LineCounter {
    /// A counter for `path` (which need not exist yet).
    pub fn new(path: &Path) -> LineCounter {
        LineCounter {
            path: path.to_path_buf(),
            offset: 0,
            lines: 0,
            buffer: Vec::new(),
        }
    }

    /// The number of complete lines so far (0 while the file is missing).
    pub fn count(&mut self) -> usize {
        use std::io::{Read, Seek, SeekFrom};
        let Ok(mut file) = File::open(&self.path) else {
            return self.lines;
        };
        if file.seek(SeekFrom::Start(self.offset)).is_err() {
            return self.lines;
        }
        self.buffer.clear();
        // On an error the bytes read so far are in the buffer: count them, go on from there.
        let _ = file.read_to_end(&mut self.buffer);
        self.offset += self.buffer.len() as u64;
        self.lines += self.buffer.iter().filter(|byte| **byte == b'\n').count();
        self.lines
    }
}

/// A telemetry CSV file read with the shared reader ([`CsvTable`]: `header`, `rows`); a
/// missing column panics with its name.
pub struct Csv(CsvTable);

impl std::ops::Deref for Csv {
    type Target = CsvTable;
    fn deref(&self) -> &CsvTable {
        &self.0
    }
}

impl Csv {
    /// Reads `path`.
    pub fn read(path: &Path) -> Csv {
        let text =
            std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        Csv(CsvTable::parse(&text))
    }

    /// Index of a column.
    pub fn column(&self, name: &str) -> usize {
        self.0
            .column(name)
            .unwrap_or_else(|| panic!("no column {name} in {:?}", self.header))
    }

    /// A column parsed as `f64` (NaN where a cell is not a number).
    pub fn floats(&self, name: &str) -> Vec<f64> {
        let idx = self.column(name);
        self.rows
            .iter()
            .map(|row| {
                row.get(idx)
                    .and_then(|cell| cell.trim().parse::<f64>().ok())
                    .unwrap_or(f64::NAN)
            })
            .collect()
    }
}
