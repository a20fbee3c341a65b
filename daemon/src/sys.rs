//! Every system call the daemon makes for real-time operation, and the only module with
//! `unsafe`: memory locking, stack prefault, SCHED_FIFO, absolute sleeps on `CLOCK_MONOTONIC`,
//! `/dev/cpu_dma_latency`, per-thread resource usage and the rlimits that explain a refusal.
//!
//! Each function is a thin, documented wrapper; callers never see a raw pointer. Calls go
//! through `nix` where nix 0.29 has them (`clock_gettime`, `clock_nanosleep`, `mlockall`,
//! `getrusage`, `getrlimit`), so an error number is read from the call's own result; raw
//! `libc` remains only for `pthread_setschedparam`, which returns its error number. The RT
//! loop calls only [`monotonic_ns`] and [`sleep_until_ns`] per cycle.

use std::fs::File;
use std::io::Write;

use nix::errno::Errno;
use nix::sys::mman::{MlockAllFlags, mlockall};
use nix::sys::resource::{Resource, UsageWho, getrlimit, getrusage};
use nix::sys::time::TimeSpec;
use nix::time::{ClockId, ClockNanosleepFlags, clock_gettime, clock_nanosleep};

/// A system call that failed, with what it was for and the OS error.
#[derive(Debug, thiserror::Error)]
#[error("{what}: {source}")]
pub struct SysError {
    /// What was attempted, and what is missing if it was a permission problem.
    pub what: String,
    /// The OS error.
    #[source]
    pub source: std::io::Error,
}

impl SysError {
    /// The error of a call that failed with `errno`, read by the caller right after that
    /// call (nix returns it in its `Result`).
    fn from_errno(what: impl Into<String>, errno: Errno) -> SysError {
        SysError {
            what: what.into(),
            source: std::io::Error::from(errno),
        }
    }

    /// Whether the call failed for lack of privilege (`EPERM` / `EACCES`).
    pub fn is_permission(&self) -> bool {
        matches!(
            self.source.raw_os_error(),
            Some(libc::EPERM) | Some(libc::EACCES)
        )
    }
}

/// `CLOCK_MONOTONIC` now, in ns. No allocation; a vDSO call on Linux.
pub fn monotonic_ns() -> u64 {
    // CLOCK_MONOTONIC always exists on Linux, so the call cannot fail; 0 is never reached.
    match clock_gettime(ClockId::CLOCK_MONOTONIC) {
        Ok(now) => (now.tv_sec() as u64)
            .saturating_mul(1_000_000_000)
            .saturating_add(now.tv_nsec() as u64),
        Err(_) => 0,
    }
}

/// Sleeps until `CLOCK_MONOTONIC` reaches `deadline_ns` (absolute, `TIMER_ABSTIME`), resuming
/// after signal interruptions. Returns at once if the deadline has passed.
pub fn sleep_until_ns(deadline_ns: u64) {
    let deadline = TimeSpec::new(
        (deadline_ns / 1_000_000_000) as libc::time_t,
        (deadline_ns % 1_000_000_000) as libc::c_long,
    );
    // With TIMER_ABSTIME an interrupted sleep is resumed with the same deadline.
    while let Err(Errno::EINTR) = clock_nanosleep(
        ClockId::CLOCK_MONOTONIC,
        ClockNanosleepFlags::TIMER_ABSTIME,
        &deadline,
    ) {}
}

/// `mlockall(MCL_CURRENT | MCL_FUTURE)`: every current and future page stays resident.
pub fn lock_all_memory() -> Result<(), SysError> {
    // The errno comes back in the `Result` of this call, before the rlimit is read.
    mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE).map_err(|errno| {
        let (soft, _) = rlimit(Resource::RLIMIT_MEMLOCK);
        SysError::from_errno(
            format!(
                "mlockall(MCL_CURRENT | MCL_FUTURE) refused: needs CAP_IPC_LOCK or a larger \
                 RLIMIT_MEMLOCK (now {})",
                limit_text(soft)
            ),
            errno,
        )
    })
}

/// Touches `bytes` of stack below the caller so that the pages exist before the loop runs.
#[inline(never)]
pub fn prefault_stack(bytes: usize) {
    const CHUNK: usize = 16 * 1024;
    let buffer = [0u8; CHUNK];
    std::hint::black_box(&buffer);
    if bytes > CHUNK {
        prefault_stack(bytes - CHUNK);
    }
}

/// Puts the calling thread under `SCHED_FIFO` at `priority` (1..=99).
pub fn set_fifo_priority(priority: i32) -> Result<(), SysError> {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // nix 0.29 has no `sched_setscheduler`/`sched_param`; pthread_setschedparam returns its
    // error number instead of setting errno, so nothing that runs later can overwrite it.
    // SAFETY: `pthread_self()` is the calling thread, always valid; `param` is a valid
    // `sched_param` that outlives the call, which only reads it.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    if rc == 0 {
        Ok(())
    } else {
        let (soft, _) = rlimit(Resource::RLIMIT_RTPRIO);
        Err(SysError {
            what: format!(
                "SCHED_FIFO priority {priority} refused: needs CAP_SYS_NICE or RLIMIT_RTPRIO >= \
                 {priority} (now {})",
                limit_text(soft)
            ),
            source: std::io::Error::from_raw_os_error(rc),
        })
    }
}

/// Holds `/dev/cpu_dma_latency` open at 0 µs (deep C-states off) while alive.
#[derive(Debug)]
pub struct CpuDmaLatency {
    _file: File,
}

impl CpuDmaLatency {
    /// Opens the file and writes a 0 µs request; the request lasts as long as the value.
    pub fn hold_zero() -> Result<CpuDmaLatency, SysError> {
        let mut file = std::fs::OpenOptions::new()
            .write(true)
            .open("/dev/cpu_dma_latency")
            .map_err(|source| SysError {
                what: "open /dev/cpu_dma_latency (needs root or write access to the file)"
                    .to_string(),
                source,
            })?;
        file.write_all(&0i32.to_ne_bytes())
            .map_err(|source| SysError {
                what: "write 0 to /dev/cpu_dma_latency".to_string(),
                source,
            })?;
        Ok(CpuDmaLatency { _file: file })
    }
}

/// Minor and major page faults of the calling thread so far (`getrusage(RUSAGE_THREAD)`).
pub fn thread_page_faults() -> (u64, u64) {
    match getrusage(UsageWho::RUSAGE_THREAD) {
        Ok(usage) => (
            usage.minor_page_faults() as u64,
            usage.major_page_faults() as u64,
        ),
        Err(_) => (0, 0),
    }
}

/// The soft and hard value of an rlimit (`RLIM_INFINITY` is `u64::MAX`); `(0, 0)` if it
/// cannot be read.
pub fn rlimit(resource: Resource) -> (u64, u64) {
    getrlimit(resource).unwrap_or((0, 0))
}

fn limit_text(value: u64) -> String {
    if value == libc::RLIM_INFINITY {
        "unlimited".to_string()
    } else {
        value.to_string()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn absolute_sleep_reaches_its_deadline() {
        let start_ns = monotonic_ns();
        sleep_until_ns(start_ns + 2_000_000);
        assert!(monotonic_ns() >= start_ns + 2_000_000);
        // A deadline in the past returns at once.
        sleep_until_ns(start_ns);
    }

    #[test]
    fn page_fault_counters_read() {
        let (minor, _) = thread_page_faults();
        prefault_stack(64 * 1024);
        assert!(thread_page_faults().0 >= minor);
    }
}
