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

/// Applies the real-time settings to the calling thread; with `require_rt` the first failure
/// is an error, otherwise failures become warnings.
pub fn setup_realtime(rt: &crate::config::RtSection) -> Result<RtSetupReport, String> {
    let mut report = RtSetupReport::default();
    let problem = |message: String, report: &mut RtSetupReport| -> Result<(), String> {
        if rt.require_rt {
            Err(message)
        } else {
            report.warnings.push(message);
            Ok(())
        }
    };
    if rt.lock_memory
        && let Err(error) = sys::lock_all_memory()
    {
        problem(error.to_string(), &mut report)?;
    }
    sys::prefault_stack(rt.stack_prefault_bytes);
    if let Some(cpu) = rt.cpu {
        let pinned = core_affinity::get_core_ids()
            .and_then(|ids| ids.into_iter().find(|id| id.id == cpu))
            .map(core_affinity::set_for_current)
            .unwrap_or(false);
        if !pinned {
            problem(
                format!("could not pin the RT thread to CPU {cpu}"),
                &mut report,
            )?;
        }
    }
    if let Err(error) = sys::set_fifo_priority(rt.priority) {
        problem(error.to_string(), &mut report)?;
    }
    if rt.cpu_dma_latency {
        match sys::CpuDmaLatency::hold_zero() {
            Ok(guard) => report.dma_latency = Some(guard),
            Err(error) => problem(error.to_string(), &mut report)?,
        }
    }
    Ok(report)
}
