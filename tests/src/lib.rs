//! Support harness for the process-level integration tests: locates (and builds, once per
//! test binary) the real `tdcimd`, `tdcim-plant-sim` and `tdcim-client` binaries, gives each
//! test a temporary directory and a private iceoryx2 instance name, and wraps children in guards
//! that kill them on drop, with bounded waits so that no test hangs.
//!
//! Binaries: `env!("CARGO_BIN_EXE_…")` only exists for a crate's own binaries, so the harness
//! runs `cargo build -p tdcimd -p tdcim-plant-sim -p tdcim-client` (same profile as the test)
//! the first time a test asks for a binary, then uses `<target dir>/<profile>/`. The target directory is
//! `CARGO_TARGET_DIR` if set, else derived from the test executable's own path
//! (`target/<profile>/deps/<test>`). Set `TDCIM_TESTS_NO_BUILD=1` to skip the build step.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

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
            command.current_dir(workspace_root()).args([
                "build",
                "-p",
                "tdcimd",
                "-p",
                "tdcim-plant-sim",
                "-p",
                "tdcim-client",
            ]);
            if dir.file_name().is_some_and(|name| name == "release") {
                command.arg("--release");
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

/// A child process killed (SIGKILL) and reaped on drop unless it was waited for.
pub struct ChildGuard {
    name: String,
    child: Option<Child>,
    stderr_path: PathBuf,
}

impl ChildGuard {
    /// Starts `program args…` with stdout and stderr in `dir/<name>.{out,err}`.
    pub fn spawn(name: &str, program: &Path, args: &[&str], dir: &Path) -> ChildGuard {
        let stdout =
            File::create(dir.join(format!("{name}.out"))).unwrap_or_else(|e| panic!("{e}"));
        let stderr_path = dir.join(format!("{name}.err"));
        let stderr = File::create(&stderr_path).unwrap_or_else(|e| panic!("{e}"));
        let child = Command::new(program)
            .args(args)
            .current_dir(workspace_root())
            .env("RUST_LOG", "info")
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

/// A CSV file with a header, as columns of text.
pub struct Csv {
    /// Column names.
    pub header: Vec<String>,
    /// Rows (complete lines only).
    pub rows: Vec<Vec<String>>,
}

impl Csv {
    /// Reads `path`.
    pub fn read(path: &Path) -> Csv {
        let text =
            std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let mut lines = text.lines();
        let header = lines
            .next()
            .unwrap_or_default()
            .split(',')
            .map(str::to_string)
            .collect();
        let rows = lines
            .map(|line| line.split(',').map(str::to_string).collect())
            .collect();
        Csv { header, rows }
    }

    /// Index of a column.
    pub fn column(&self, name: &str) -> usize {
        self.header
            .iter()
            .position(|column| column == name)
            .unwrap_or_else(|| panic!("no column {name} in {:?}", self.header))
    }

    /// A column parsed as `f64`.
    pub fn floats(&self, name: &str) -> Vec<f64> {
        let idx = self.column(name);
        self.rows
            .iter()
            .map(|row| row[idx].parse::<f64>().unwrap_or(f64::NAN))
            .collect()
    }
}
