//! Property tests of the spline's acceptance: finite is not safe. Over knots with extreme
//! (finite) values and time steps, every accepted trajectory, sampled at every cycle of a
//! 1 kHz loop as the RT thread samples it, is finite and within the limits it was checked
//! against; every rejected one is refused with a message naming the point.

use proptest::prelude::*;
use tdcim_control::MAX_JOINTS;
use tdcim_control::spline::{FillOptions, Interpolation, JointSpline, Knot, Limits, Start};
use tdcim_control::trajectory::ReferenceSample;

const N_JOINTS: usize = 2;
const NAMES: [&str; N_JOINTS] = ["shoulder", "elbow"];

/// A number of any magnitude: sign, mantissa in [1, 10), decimal exponent.
fn magnitude(exponents: core::ops::RangeInclusive<i32>) -> impl Strategy<Value = f64> {
    (any::<bool>(), 1.0..10.0_f64, exponents).prop_map(|(negative, mantissa, exponent)| {
        let value = mantissa * 10f64.powi(exponent);
        if negative { -value } else { value }
    })
}

fn joint_values(
    exponents: core::ops::RangeInclusive<i32>,
) -> impl Strategy<Value = [f64; N_JOINTS]> {
    prop_oneof![
        Just([0.0; N_JOINTS]),
        [magnitude(exponents.clone()), magnitude(exponents)],
    ]
}

/// One raw knot: time step, positions, optional velocities, optional accelerations.
type RawKnot = (
    f64,
    [f64; N_JOINTS],
    Option<[f64; N_JOINTS]>,
    Option<[f64; N_JOINTS]>,
);

fn knot() -> impl Strategy<Value = RawKnot> {
    (
        // Time step: from denormal to a day.
        prop_oneof![
            magnitude(-323..=5).prop_map(f64::abs),
            Just(1e-3),
            Just(0.5)
        ],
        prop_oneof![[-3.5..3.5_f64, -3.5..3.5_f64], joint_values(-20..=308)],
        proptest::option::of(joint_values(-6..=308)),
        proptest::option::of(joint_values(-6..=308)),
    )
}

fn knots() -> impl Strategy<Value = (f64, Vec<Knot>)> {
    (
        prop_oneof![Just(0.0), magnitude(-3..=16)],
        proptest::collection::vec(knot(), 1..6),
    )
        .prop_map(|(t0_s, raw)| {
            let mut t_s = t0_s;
            let knots = raw
                .into_iter()
                .enumerate()
                .map(|(idx, (step_s, q, qd, qdd))| {
                    if idx > 0 {
                        t_s += step_s;
                    }
                    let mut knot = Knot::new(t_s, [0.0; MAX_JOINTS]);
                    knot.q_rad[..N_JOINTS].copy_from_slice(&q);
                    knot.qd_rad_s = qd.map(|values| {
                        let mut out = [0.0; MAX_JOINTS];
                        out[..N_JOINTS].copy_from_slice(&values);
                        out
                    });
                    knot.qdd_rad_s2 = qdd.map(|values| {
                        let mut out = [0.0; MAX_JOINTS];
                        out[..N_JOINTS].copy_from_slice(&values);
                        out
                    });
                    knot
                })
                .collect();
            (t0_s, knots)
        })
}

fn limits(acceleration_rad_s2: f64) -> Limits {
    let mut limits = Limits::UNLIMITED;
    limits.q_min_rad[..N_JOINTS].copy_from_slice(&[-3.0, -2.5]);
    limits.q_max_rad[..N_JOINTS].copy_from_slice(&[3.0, 2.5]);
    limits.qd_max_rad_s[..N_JOINTS].copy_from_slice(&[2.0, 3.0]);
    limits.qdd_max_rad_s2[..N_JOINTS].copy_from_slice(&[acceleration_rad_s2; N_JOINTS]);
    limits.start_tolerance_rad = 0.01;
    limits
}

/// What the RT loop sees: the spline sampled at each cycle from its start (at most 20 000
/// cycles), and at 2 000 instants spread over the whole duration.
fn check_samples(spline: &JointSpline, limits: &Limits) -> Result<(), TestCaseError> {
    let (start_s, end_s) = (spline.start_t_s(), spline.end_t_s());
    let duration_s = end_s - start_s;
    let cycles = ((duration_s * 1000.0).ceil() as u64).min(20_000) + 2;
    let mut out = ReferenceSample::ZERO;
    let times = (0..cycles)
        .map(|cycle| start_s + cycle as f64 * 1e-3)
        .chain((0..=2000).map(|idx| start_s + duration_s * idx as f64 / 2000.0));
    for t_s in times {
        spline.sample(t_s, &mut out);
        for joint in 0..N_JOINTS {
            let (q, qd, qdd) = (out.q_rad[joint], out.qd_rad_s[joint], out.qdd_rad_s2[joint]);
            let at = format!("t = {t_s} s, joint {joint}: q {q}, qd {qd}, qdd {qdd}");
            prop_assert!(q.is_finite() && qd.is_finite() && qdd.is_finite(), "{at}");
            prop_assert!(q >= limits.q_min_rad[joint] - 1e-9, "{at}");
            prop_assert!(q <= limits.q_max_rad[joint] + 1e-9, "{at}");
            prop_assert!(
                qd.abs() <= limits.qd_max_rad_s[joint] * (1.0 + 1e-9) + 1e-9,
                "{at}"
            );
            prop_assert!(
                qdd.abs() <= limits.qdd_max_rad_s2[joint] * (1.0 + 1e-9) + 1e-9,
                "{at}"
            );
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 3000, ..ProptestConfig::default() })]

    #[test]
    fn accepted_curves_are_finite_and_within_limits_at_every_cycle(
        (_t0_s, knots) in knots(),
        interpolation in prop_oneof![
            Just(Interpolation::CubicNatural),
            Just(Interpolation::CubicAtRest),
            Just(Interpolation::Quintic),
        ],
        acceleration_rad_s2 in prop_oneof![Just(f64::INFINITY), Just(50.0)],
        at_rest in any::<bool>(),
    ) {
        let limits = limits(acceleration_rad_s2);
        let mut spline = JointSpline::with_capacity(8, N_JOINTS);
        let options = FillOptions { interpolation, knot_joints: N_JOINTS };
        let start = if at_rest {
            Start::AtRest { q_rad: knots[0].q_rad }
        } else {
            Start::Unchecked
        };
        match spline.fill(&knots, &limits, &options, &start) {
            Ok(()) => check_samples(&spline, &limits)?,
            Err(reject) => {
                prop_assert!(spline.is_empty());
                let text = reject.named(&NAMES).to_string();
                prop_assert!(reject.point().is_some(), "{text}");
                prop_assert!(text.starts_with("point "), "{text}");
            }
        }
    }
}
