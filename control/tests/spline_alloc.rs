//! Proves the joint spline allocates only in `JointSpline::with_capacity`: `fill`, `splice`,
//! `fill_stop` and 100 000 `sample` calls make zero calls into the global allocator (a counting
//! allocator wraps the system one).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use tdcim_control::MAX_JOINTS;
use tdcim_control::spline::{
    FillOptions, Interpolation, JointSpline, Knot, Limits, SpliceTiming, Start,
};
use tdcim_control::trajectory::ReferenceSample;

struct CountingAllocator;

static N_ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    /// Set on the measuring thread only: the test harness's own threads allocate whenever they
    /// like (1 run in 10 counted 4 of theirs, as in `zero_alloc.rs`).
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

fn count() {
    if COUNTING.try_with(Cell::get).unwrap_or(false) {
        N_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    }
}

// SAFETY: forwards every call unchanged to the system allocator; only counts.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

const N_JOINTS: usize = 6;
const N_POINTS: usize = 500;

fn knot(point: usize) -> Knot {
    let t_s = point as f64 * 0.02;
    let mut q_rad = [0.0; MAX_JOINTS];
    for (joint, q) in q_rad[..N_JOINTS].iter_mut().enumerate() {
        *q = 0.2 * (t_s * (1.0 + joint as f64 * 0.3)).sin();
    }
    Knot::new(t_s, q_rad)
}

#[test]
fn fill_splice_stop_and_sample_do_not_allocate() {
    // Everything that may allocate happens before the counter is read.
    let knots: Vec<Knot> = (0..N_POINTS).map(knot).collect();
    let mut limits = Limits::UNLIMITED;
    limits.qd_max_rad_s[..N_JOINTS].fill(10.0);
    // Generous: the quintic starts the sines at rest (estimated end velocities are zero).
    limits.qdd_max_rad_s2[..N_JOINTS].fill(1000.0);
    let mut current = JointSpline::with_capacity(N_POINTS, N_JOINTS);
    let mut next = JointSpline::with_capacity(N_POINTS, N_JOINTS);
    let mut stop = JointSpline::with_capacity(2, N_JOINTS);
    let mut sample = ReferenceSample::ZERO;
    let mut checksum = 0.0;

    let before = N_ALLOCATIONS.load(Ordering::Relaxed);
    COUNTING.with(|counting| counting.set(true));
    for interpolation in [
        Interpolation::CubicNatural,
        Interpolation::CubicAtRest,
        Interpolation::Quintic,
    ] {
        let options = FillOptions {
            interpolation,
            knot_joints: N_JOINTS,
        };
        let filled = current.fill(&knots, &limits, &options, &Start::Unchecked);
        assert_eq!(filled, Ok(()));
        for step in 0..100_000u32 {
            current.sample(f64::from(step) * 1e-4 - 0.5, &mut sample);
            checksum += sample.q_rad[N_JOINTS - 1];
        }
        let timing = SpliceTiming {
            now_t_s: 3.0,
            at_t_s: 3.01,
            cycle_s: 0.001,
        };
        current.sample(timing.at_t_s, &mut sample);
        let mut spliced = [knot(0), knot(1), knot(2)];
        for (offset, spliced_knot) in spliced.iter_mut().enumerate() {
            spliced_knot.t_s = offset as f64 * 0.5;
            spliced_knot.q_rad = sample.q_rad;
        }
        assert!(
            next.splice(&current, timing, &spliced, &limits, &options)
                .is_ok()
        );
        assert!(stop.fill_stop(&sample, &limits, 0.001).is_ok());
        // A rejection does not allocate either.
        assert!(
            current
                .fill(&knots[..0], &limits, &options, &Start::Unchecked)
                .is_err()
        );
    }
    COUNTING.with(|counting| counting.set(false));
    let n_allocations = N_ALLOCATIONS.load(Ordering::Relaxed) - before;
    std::hint::black_box(checksum);
    assert_eq!(
        n_allocations, 0,
        "the spline allocated {n_allocations} times"
    );
}
