//! Proves the joint spline allocates only in `JointSpline::with_capacity`: `fill`, `splice`,
//! `fill_stop` and 100 000 `sample` calls make zero calls into the global allocator (a counting
//! allocator wraps the system one).

use tdcim_alloc_count::{CountingAllocator, Counts, measure};
use tdcim_control::MAX_JOINTS;
use tdcim_control::spline::{
    FillOptions, Interpolation, JointSpline, Knot, Limits, SpliceTiming, Start,
};
use tdcim_control::trajectory::ReferenceSample;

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

    // Only this thread is counted: the test harness's own threads allocate whenever they like.
    let ((), counts) = measure(|| {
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
    });
    std::hint::black_box(checksum);
    assert_eq!(counts, Counts::ZERO, "the spline called the allocator");
}
