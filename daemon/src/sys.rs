//! Every system call the daemon makes for real-time operation, and the only module with
//! `unsafe`: memory locking, stack prefault, SCHED_FIFO, absolute sleeps on `CLOCK_MONOTONIC`,
//! `/dev/cpu_dma_latency`, per-thread resource usage and the rlimits that explain a refusal.
//!
//! Each function is a thin, documented wrapper; callers never see a raw pointer. The RT loop
//! calls only [`monotonic_ns`] and [`sleep_until_ns`] per cycle.

use std::fs::File;
use std::io::Write;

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
    fn last(what: impl Into<String>) -> SysError {
        SysError {
            what: what.into(),
            source: std::io::Error::last_os_error(),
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
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable `timespec` owned by this frame; CLOCK_MONOTONIC always
    // exists on Linux, so the call cannot fail and only writes `ts`.
    unsafe {
        libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts);
    }
    (ts.tv_sec as u64)
        .saturating_mul(1_000_000_000)
        .saturating_add(ts.tv_nsec as u64)
}

/// Sleeps until `CLOCK_MONOTONIC` reaches `deadline_ns` (absolute, `TIMER_ABSTIME`), resuming
/// after signal interruptions. Returns at once if the deadline has passed.
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid `timespec` that outlives the call; with TIMER_ABSTIME the
        // remainder pointer is unused and may be null.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                core::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            return;
        }
    }
}

/// `mlockall(MCL_CURRENT | MCL_FUTURE)`: every current and future page stays resident.
pub fn lock_all_memory() -> Result<(), SysError> {
    // SAFETY: mlockall takes only flags and touches no memory of ours.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if rc == 0 {
        Ok(())
    } else {
        let (soft, _) = rlimit(libc::RLIMIT_MEMLOCK);
        Err(SysError::last(format!(
            "mlockall(MCL_CURRENT | MCL_FUTURE) refused: needs CAP_IPC_LOCK or a larger \
             RLIMIT_MEMLOCK (now {})",
            limit_text(soft)
        )))
    }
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
    // SAFETY: `pthread_self()` is the calling thread, always valid; `param` is a valid
    // `sched_param` that outlives the call, which only reads it.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    if rc == 0 {
        Ok(())
    } else {
        let (soft, _) = rlimit(libc::RLIMIT_RTPRIO);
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
    // SAFETY: `rusage` is plain old data; all-zero is a valid value.
    let mut usage: libc::rusage = unsafe { core::mem::zeroed() };
    // SAFETY: `usage` is a valid, writable `rusage` owned by this frame; the call only writes it.
    let rc = unsafe { libc::getrusage(libc::RUSAGE_THREAD, &mut usage) };
    if rc != 0 {
        return (0, 0);
    }
    (usage.ru_minflt as u64, usage.ru_majflt as u64)
}

/// The soft and hard value of an rlimit (`RLIM_INFINITY` is `u64::MAX`).
pub fn rlimit(resource: libc::__rlimit_resource_t) -> (u64, u64) {
    let mut limit = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: `limit` is a valid, writable `rlimit`; the call only writes it.
    let rc = unsafe { libc::getrlimit(resource, &mut limit) };
    if rc != 0 {
        return (0, 0);
    }
    (limit.rlim_cur, limit.rlim_max)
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
