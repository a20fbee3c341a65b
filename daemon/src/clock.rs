//! The RT loop's time: the monotonic clock, absolute sleeps and yielding while it waits.
//! [`SystemClock`] is the production one (`CLOCK_MONOTONIC` through [`crate::sys`]); tests
//! drive the loop with a fake clock that advances only when the loop reads or sleeps.

/// What the loop needs of time; none of it allocates.
pub trait Clock {
    /// The monotonic time, ns.
    fn now_ns(&mut self) -> u64;
    /// Sleeps until the absolute monotonic time `deadline_ns`.
    fn sleep_until_ns(&mut self, deadline_ns: u64);
    /// Gives the CPU away once while waiting (lockstep: the plant or the gateway must run).
    fn yield_now(&mut self);
    /// One turn of a busy wait (a spin-loop hint; a fake clock advances).
    fn spin(&mut self);
}

/// `CLOCK_MONOTONIC` and `clock_nanosleep(TIMER_ABSTIME)`.
#[derive(Clone, Copy, Debug, Default)]
pub struct SystemClock;

impl Clock for SystemClock {
    #[inline]
    fn now_ns(&mut self) -> u64 {
        crate::sys::monotonic_ns()
    }

    #[inline]
    fn sleep_until_ns(&mut self, deadline_ns: u64) {
        crate::sys::sleep_until_ns(deadline_ns);
    }

    #[inline]
    fn yield_now(&mut self) {
        std::thread::yield_now();
    }

    #[inline]
    fn spin(&mut self) {
        std::hint::spin_loop();
    }
}
