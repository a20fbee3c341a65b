//! The RT loop's measurements of itself: per-cycle timings, their preallocated histograms
//! and the run's totals (for the final report).

use hdrhistogram::Histogram;

/// One cycle's timings, ns.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CycleTiming {
    /// The planned wake-up (deadline) of this cycle, real time (lockstep does not sleep).
    pub deadline_ns: u64,
    /// The wake-up.
    pub wake_ns: u64,
    /// Actual minus planned wake-up.
    pub wakeup_latency_ns: u64,
    /// Sensor poll time.
    pub sensor_wait_ns: u64,
    /// Frame to command.
    pub compute_ns: u64,
    /// Publishing the command.
    pub send_ns: u64,
}

/// Timing histograms of the loop, ns (preallocated; recording never allocates).
pub struct LoopHistograms {
    /// Actual minus planned wake-up.
    pub wakeup_latency_ns: Histogram<u64>,
    /// Sensor poll time.
    pub sensor_wait_ns: Histogram<u64>,
    /// Frame to command (supervisor, reference, step).
    pub compute_ns: Histogram<u64>,
    /// Publishing the command.
    pub send_ns: Histogram<u64>,
}

impl LoopHistograms {
    /// Histograms from 1 ns to 10 s at 3 significant digits.
    pub fn new() -> Result<LoopHistograms, hdrhistogram::CreationError> {
        let make = || Histogram::<u64>::new_with_bounds(1, 10_000_000_000, 3);
        Ok(LoopHistograms {
            wakeup_latency_ns: make()?,
            sensor_wait_ns: make()?,
            compute_ns: make()?,
            send_ns: make()?,
        })
    }

    /// Records one cycle (never allocates: the bounds are fixed).
    pub fn record(&mut self, timing: &CycleTiming) {
        let histograms = self;
        histograms
            .wakeup_latency_ns
            .saturating_record(timing.wakeup_latency_ns.max(1));
        histograms
            .sensor_wait_ns
            .saturating_record(timing.sensor_wait_ns.max(1));
        histograms
            .compute_ns
            .saturating_record(timing.compute_ns.max(1));
        histograms.send_ns.saturating_record(timing.send_ns.max(1));
    }
}

/// Totals of a run, for the final report.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LoopTotals {
    /// Cycles run.
    pub cycles: u64,
    /// Cycles that overran their period.
    pub overruns: u64,
    /// Whole periods skipped after overruns.
    pub skipped_periods: u64,
    /// Cycles without a fresh sensor frame.
    pub sensor_misses: u64,
    /// Telemetry records dropped (ring full).
    pub telemetry_drops: u64,
}
