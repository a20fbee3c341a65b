//! The daemon's CSV output of telemetry records (`--telemetry-csv`): buffered, written off the
//! RT thread by the gateway, failures logged (rate-limited), counted and never fatal. The
//! columns are [`tdcim_shm_types::telemetry_csv`]'s; the flight recorder writes the same rows
//! with columns of its own after them.

use std::fs::File;
use std::io::{Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use tdcim_control::Nanos;
use tdcim_shm_types::telemetry_csv::{self, Tail};

use crate::ring::{SharedStatus, TelemetryRecord};

/// At most one log line per output per this period about its write failures (the first one
/// is logged at once; the next line says how many more came in between).
pub const FAILURE_LOG_PERIOD: Duration = Duration::from_secs(5);

/// Rate limit of the log lines about one output's failures.
#[derive(Debug, Default)]
pub struct LogLimit {
    last: Option<Instant>,
    suppressed: u64,
}

impl LogLimit {
    /// Whether to log this failure now; `Some(n)`: yes, and `n` failures since the last line
    /// were not logged.
    pub fn allow(&mut self) -> Option<u64> {
        let now = Instant::now();
        if self
            .last
            .is_some_and(|last| now.duration_since(last) < FAILURE_LOG_PERIOD)
        {
            self.suppressed += 1;
            return None;
        }
        self.last = Some(now);
        Some(std::mem::take(&mut self.suppressed))
    }
}

/// Rows are written to the file once this many bytes are buffered...
const CSV_FLUSH_BYTES: usize = 256 * 1024;
/// ...or this long after the previous write.
const CSV_FLUSH_PERIOD: Duration = Duration::from_millis(250);

/// The `--telemetry-csv` output. Created, and its header written, at start (before any
/// motion), so a path that cannot be written is refused with the OS error. Later write
/// failures (a full disk) are logged when they happen (rate-limited, [`FAILURE_LOG_PERIOD`]),
/// counted in [`SharedStatus::csv_rows_lost`] and never end the gateway: the command channel
/// keeps serving. Rows are buffered here; a write that fails part-way is cut back to the last
/// complete row it wrote, so the file always ends at a row boundary and every row in it is
/// whole.
pub struct CsvOutput {
    path: PathBuf,
    file: File,
    buffer: Vec<u8>,
    rows_in_buffer: u64,
    /// Bytes of complete rows in the file.
    written_len: u64,
    last_write: Instant,
    rows_lost: u64,
    first_error: Option<String>,
    log: LogLimit,
}

/// Why the `--telemetry-csv` output failed.
#[derive(Debug, thiserror::Error)]
pub enum CsvOutputError {
    /// The file cannot be created.
    #[error("--telemetry-csv {}: cannot create: {error}", path.display())]
    Create {
        /// The file.
        path: PathBuf,
        /// Why.
        error: std::io::Error,
    },
    /// The header cannot be written.
    #[error("--telemetry-csv {}: cannot write the header: {error}", path.display())]
    Header {
        /// The file.
        path: PathBuf,
        /// Why.
        error: std::io::Error,
    },
    /// Rows were lost while the daemon ran.
    #[error("telemetry CSV {}: {rows_lost} rows lost (first error: {first_error})", path.display())]
    RowsLost {
        /// The file.
        path: PathBuf,
        /// How many.
        rows_lost: u64,
        /// The first write error.
        first_error: String,
    },
}

impl CsvOutput {
    /// Creates (truncates) `path` and writes the header.
    pub fn create(path: &Path, joint_names: &[String]) -> Result<CsvOutput, CsvOutputError> {
        let mut file = File::create(path).map_err(|error| CsvOutputError::Create {
            path: path.to_path_buf(),
            error,
        })?;
        let mut header = Vec::new();
        // Writing into a Vec cannot fail.
        let _ = write_csv_header(&mut header, joint_names);
        file.write_all(&header)
            .map_err(|error| CsvOutputError::Header {
                path: path.to_path_buf(),
                error,
            })?;
        Ok(CsvOutput {
            path: path.to_path_buf(),
            file,
            buffer: Vec::with_capacity(CSV_FLUSH_BYTES + 8192),
            rows_in_buffer: 0,
            written_len: header.len() as u64,
            last_write: Instant::now(),
            rows_lost: 0,
            first_error: None,
            log: LogLimit::default(),
        })
    }

    /// Its path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Rows lost so far.
    pub fn rows_lost(&self) -> u64 {
        self.rows_lost
    }

    /// Buffers one row; writes the buffer when it is full.
    pub fn push(&mut self, record: &TelemetryRecord, n_joints: usize, status: &SharedStatus) {
        // Writing into a Vec cannot fail.
        let _ = write_csv_row(&mut self.buffer, record, n_joints);
        self.rows_in_buffer += 1;
        if self.buffer.len() >= CSV_FLUSH_BYTES {
            self.write_out(status);
        }
    }

    /// Writes the buffer if rows have waited [`CSV_FLUSH_PERIOD`].
    pub fn poll(&mut self, status: &SharedStatus) {
        if self.rows_in_buffer > 0 && self.last_write.elapsed() >= CSV_FLUSH_PERIOD {
            self.write_out(status);
        }
    }

    /// Writes the buffered rows; on failure cuts the file back to its last complete row and
    /// counts the rows as lost.
    pub fn write_out(&mut self, status: &SharedStatus) {
        self.last_write = Instant::now();
        if self.buffer.is_empty() {
            return;
        }
        let mut written = 0;
        let result = loop {
            if written == self.buffer.len() {
                break Ok(());
            }
            match self.file.write(&self.buffer[written..]) {
                Ok(0) => break Err(std::io::Error::from(std::io::ErrorKind::WriteZero)),
                Ok(n) => written += n,
                Err(error) if error.kind() == std::io::ErrorKind::Interrupted => {}
                Err(error) => break Err(error),
            }
        };
        match result {
            Ok(()) => self.written_len += self.buffer.len() as u64,
            Err(error) => {
                // Keep the complete rows that made it; cut off the part of a row after them.
                let kept = self.buffer[..written]
                    .iter()
                    .rposition(|byte| *byte == b'\n')
                    .map_or(0, |idx| idx + 1);
                let kept_rows = self.buffer[..kept]
                    .iter()
                    .filter(|byte| **byte == b'\n')
                    .count() as u64;
                self.written_len += kept as u64;
                let cut = self
                    .file
                    .set_len(self.written_len)
                    .and_then(|()| self.file.seek(SeekFrom::Start(self.written_len)));
                let lost = self.rows_in_buffer.saturating_sub(kept_rows);
                self.rows_lost += lost;
                status.csv_rows_lost.fetch_add(lost, Ordering::Relaxed);
                let message = match cut {
                    Ok(_) => error.to_string(),
                    Err(cut_error) => {
                        format!(
                            "{error}; cutting back to the last complete row failed: {cut_error}"
                        )
                    }
                };
                if let Some(suppressed) = self.log.allow() {
                    tracing::error!(
                        "telemetry CSV {}: write failed ({message}): {} rows lost so far{}; \
                         the command channel keeps serving",
                        self.path.display(),
                        self.rows_lost,
                        if suppressed > 0 {
                            format!(" ({suppressed} failed writes not logged)")
                        } else {
                            String::new()
                        }
                    );
                }
                self.first_error.get_or_insert(message);
            }
        }
        self.buffer.clear();
        self.rows_in_buffer = 0;
    }

    /// Writes what is left; an error if any row was lost.
    pub fn finish(mut self, status: &SharedStatus) -> Result<(), CsvOutputError> {
        self.write_out(status);
        match self.first_error {
            None => Ok(()),
            Some(first_error) => Err(CsvOutputError::RowsLost {
                path: self.path,
                rows_lost: self.rows_lost,
                first_error,
            }),
        }
    }
}

/// Writes the `--telemetry-csv` header and its line end: the columns of `tdcim-plant-sim
/// offline --out` first, then the daemon's own ([`telemetry_csv::Tail::Daemon`]).
pub fn write_csv_header(out: &mut dyn Write, joint_names: &[String]) -> std::io::Result<()> {
    telemetry_csv::write_header(out, joint_names, Tail::Daemon)?;
    writeln!(out)
}

/// Writes one record as a `--telemetry-csv` row and its line end.
pub fn write_csv_row(
    out: &mut dyn Write,
    record: &TelemetryRecord,
    n_joints: usize,
) -> std::io::Result<()> {
    let t_s = Nanos(record.measurement_time_ns).as_secs_f64();
    telemetry_csv::write_row(out, t_s, &record.frame, n_joints, Tail::Daemon)?;
    writeln!(out)
}
