//! The RT loop's sensor intake: waits (bounded) for this cycle's fresh frame from the plant,
//! keeps the newest one, and says whether it is valid (header, joint count, finite q and
//! qd). No allocation; the only time it reads is the loop's [`Clock`].

use std::sync::atomic::{AtomicBool, Ordering};

use tdcim_shm_types::SensorFrame;

use crate::backend::PlantIo;
use crate::clock::Clock;

/// Step between sensor polls while the frame has not arrived (real time; lockstep after
/// [`LOCKSTEP_SPIN_NS`]), ns.
pub const SENSOR_POLL_STEP_NS: u64 = 20_000;
/// Lockstep: how long the loop spins (yielding) for the plant's answer before it sleeps
/// [`SENSOR_POLL_STEP_NS`] between polls, ns. A plant at a lower priority on the same core
/// (emulated CAN drives under TCG) gets no CPU from a SCHED_FIFO thread that only yields.
pub const LOCKSTEP_SPIN_NS: u64 = 200_000;

/// How long one cycle waits for its frame.
#[derive(Clone, Copy, Debug)]
pub struct Wait {
    /// Lockstep: wait for the answer to the last command, spinning and yielding.
    pub lockstep: bool,
    /// The cycle's start (its wake-up), ns.
    pub cycle_start_ns: u64,
    /// Give up at this monotonic time, ns.
    pub deadline_ns: u64,
    /// The last command's sequence number (lockstep: the frame must answer it).
    pub command_seq: u64,
}

/// The newest sensor frame and the misses before it.
pub struct SensorIntake {
    /// The newest frame (the previous one when this cycle's did not come).
    pub frame: SensorFrame,
    scratch: SensorFrame,
    last_seq: u64,
    last_monotonic_ns: u64,
    /// Cycles in a row without a fresh frame.
    pub consecutive_misses: u32,
}

impl SensorIntake {
    /// Nothing received yet.
    pub const fn new() -> SensorIntake {
        SensorIntake {
            frame: SensorFrame::zeroed(),
            scratch: SensorFrame::zeroed(),
            last_seq: 0,
            last_monotonic_ns: 0,
            consecutive_misses: 0,
        }
    }

    /// Waits for this cycle's frame; returns whether a fresh one arrived. In lockstep a
    /// set `shutdown` gives up after 20 ms (the plant may be gone).
    pub fn wait(
        &mut self,
        plant: &mut impl PlantIo,
        clock: &mut impl Clock,
        wait: &Wait,
        shutdown: &AtomicBool,
    ) -> bool {
        let mut n_spins: u32 = 0;
        loop {
            if plant.poll_sensor(&mut self.scratch) {
                let frame = &self.scratch;
                let new =
                    frame.seq != self.last_seq || frame.monotonic_ns != self.last_monotonic_ns;
                let answers = !wait.lockstep
                    || wait.command_seq == 0
                    || frame.applied_command_seq >= wait.command_seq
                    || frame.applied_command_seq == 0;
                if new && answers {
                    self.frame = *frame;
                    self.last_seq = frame.seq;
                    self.last_monotonic_ns = frame.monotonic_ns;
                    self.consecutive_misses = 0;
                    return true;
                }
            }
            let now_ns = clock.now_ns();
            let given_up = wait.lockstep
                && shutdown.load(Ordering::Relaxed)
                && now_ns >= wait.cycle_start_ns + 20_000_000;
            if now_ns >= wait.deadline_ns || given_up {
                self.consecutive_misses = self.consecutive_misses.saturating_add(1);
                return false;
            }
            n_spins = n_spins.wrapping_add(1);
            if wait.lockstep && now_ns >= wait.cycle_start_ns + LOCKSTEP_SPIN_NS {
                clock.sleep_until_ns(now_ns + SENSOR_POLL_STEP_NS);
            } else if wait.lockstep {
                if n_spins.is_multiple_of(32) {
                    clock.yield_now();
                } else {
                    clock.spin();
                }
            } else if now_ns + 2 * SENSOR_POLL_STEP_NS < wait.deadline_ns {
                // Sleep between polls rather than spin: at SCHED_FIFO a spinning RT thread
                // would starve the very process that is about to answer (on few cores).
                clock.sleep_until_ns(now_ns + SENSOR_POLL_STEP_NS);
            } else {
                clock.spin();
            }
        }
    }

    /// The newest frame's header matches `n_joints` and every used q and qd is finite.
    pub fn valid(&self, n_joints: usize) -> bool {
        let frame = &self.frame;
        let n = n_joints;
        frame.validate().is_ok()
            && frame.header.n_joints as usize == n
            && frame.q_rad[..n].iter().all(|value| value.is_finite())
            && frame.qd_rad_s[..n].iter().all(|value| value.is_finite())
    }
}

impl Default for SensorIntake {
    fn default() -> Self {
        SensorIntake::new()
    }
}
