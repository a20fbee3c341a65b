//! Real-time setup of the calling thread (memory lock, stack prefault, CPU pinning,
//! SCHED_FIFO, `/dev/cpu_dma_latency`), applied by the RT thread once before its loop.

use crate::sys;

/// What real-time setup achieved; warnings name the missing capability or rlimit.
#[derive(Debug, Default)]
pub struct RtSetupReport {
    /// Settings that could not be applied (best effort continues).
    pub warnings: Vec<String>,
    /// Held open while the loop runs.
    pub dma_latency: Option<sys::CpuDmaLatency>,
}

/// A real-time setting that could not be applied (with `rt.require_rt`, the first one ends
/// the setup; otherwise its text becomes a warning).
#[derive(Debug, thiserror::Error)]
pub enum RtSetupError {
    /// `mlockall` was refused.
    #[error("{0}")]
    LockMemory(sys::SysError),
    /// The RT thread could not be pinned to `rt.cpu`.
    #[error("could not pin the RT thread to CPU {cpu}")]
    Pin {
        /// The configured CPU.
        cpu: usize,
    },
    /// SCHED_FIFO at `rt.priority` was refused.
    #[error("{0}")]
    FifoPriority(sys::SysError),
    /// `/dev/cpu_dma_latency` could not be held at 0 µs.
    #[error("{0}")]
    CpuDmaLatency(sys::SysError),
}

/// Applies the real-time settings to the calling thread; with `require_rt` the first failure
/// is an error, otherwise failures become warnings.
pub fn setup_realtime(rt: &crate::config::RtSection) -> Result<RtSetupReport, RtSetupError> {
    let mut report = RtSetupReport::default();
    let problem = |error: RtSetupError, report: &mut RtSetupReport| -> Result<(), RtSetupError> {
        if rt.require_rt {
            Err(error)
        } else {
            report.warnings.push(error.to_string());
            Ok(())
        }
    };
    if rt.lock_memory
        && let Err(error) = sys::lock_all_memory()
    {
        problem(RtSetupError::LockMemory(error), &mut report)?;
    }
    sys::prefault_stack(rt.stack_prefault_bytes);
    if let Some(cpu) = rt.cpu {
        let pinned = core_affinity::get_core_ids()
            .and_then(|ids| ids.into_iter().find(|id| id.id == cpu))
            .map(core_affinity::set_for_current)
            .unwrap_or(false);
        if !pinned {
            problem(RtSetupError::Pin { cpu }, &mut report)?;
        }
    }
    if let Err(error) = sys::set_fifo_priority(rt.priority) {
        problem(RtSetupError::FifoPriority(error), &mut report)?;
    }
    if rt.cpu_dma_latency {
        match sys::CpuDmaLatency::hold_zero() {
            Ok(guard) => report.dma_latency = Some(guard),
            Err(error) => problem(RtSetupError::CpuDmaLatency(error), &mut report)?,
        }
    }
    Ok(report)
}
