//! Property test of the gateway's setpoint-stream check (`stream::check_setpoints`) against
//! the RT thread's play-out (`stream::StreamBuffer`), in process: over arbitrary streams (time
//! steps from 1e-320 s to seconds, positions and velocities in, at and far beyond the limits,
//! values up to 1e308, with and without velocities, one or several setpoints per request), a
//! rejected request names its setpoint (and queues nothing), and the reference played from the
//! accepted setpoints is finite and within the position, velocity and acceleration limits at
//! every 1 kHz sample and at 16 instants inside every segment, in every state the RT thread
//! can be in (the newest setpoint's curve before the next arrives, and after).

#![allow(clippy::unwrap_used)] // Tests may unwrap: a panic is the failure report.

use proptest::prelude::*;
use tdcim_control::MAX_JOINTS;
use tdcim_control::spline::Limits;
use tdcim_control::trajectory::ReferenceSample;
use tdcim_shm_types::{POINT_FLAG_HAS_VELOCITY, TrajPoint};
use tdcimd::stream::{StreamBuffer, StreamCheck, check_setpoints, stream_point};

const NAMES: [&str; 2] = ["shoulder", "elbow"];
const HELD: [f64; 2] = [0.1, -0.2];

fn limits(acceleration_rad_s2: f64) -> Limits {
    let mut limits = Limits::UNLIMITED;
    for joint in 0..2 {
        limits.q_min_rad[joint] = -2.5;
        limits.q_max_rad[joint] = 2.5;
        limits.qd_max_rad_s[joint] = 2.0;
        limits.qdd_max_rad_s2[joint] = acceleration_rad_s2;
    }
    limits.start_tolerance_rad = 0.01;
    limits
}

/// A time step: mostly ordinary, sometimes extreme (down to subnormal, or zero/negative).
fn step_s() -> impl Strategy<Value = f64> {
    prop_oneof![
        12 => 0.001f64..0.05,
        2 => (-320i32..1).prop_map(|exponent| 10f64.powi(exponent)),
        1 => Just(0.0),
        1 => -1.0f64..0.0,
        1 => 0.05f64..3.0,
    ]
}

/// A position change from the previous setpoint.
fn delta_rad() -> impl Strategy<Value = f64> {
    prop_oneof![
        16 => -0.01f64..0.01,
        2 => -3.0f64..3.0,
        1 => Just(0.0),
        1 => prop_oneof![Just(1e308), Just(-1e308), Just(f64::NAN), Just(2.5 - HELD[0])],
    ]
}

fn velocity_rad_s() -> impl Strategy<Value = Option<f64>> {
    prop_oneof![
        4 => Just(None),
        4 => (-2.0f64..2.0).prop_map(Some),
        1 => (-3.0f64..3.0).prop_map(Some),
        1 => prop_oneof![Just(1e308), Just(f64::INFINITY), Just(2.0), Just(-2.0)].prop_map(Some),
    ]
}

#[derive(Clone, Debug)]
struct Setpoint {
    step_s: f64,
    delta_rad: [f64; 2],
    velocity_rad_s: [Option<f64>; 2],
}

fn setpoint() -> impl Strategy<Value = Setpoint> {
    (
        step_s(),
        [delta_rad(), delta_rad()],
        [velocity_rad_s(), velocity_rad_s()],
    )
        .prop_map(|(step_s, delta_rad, velocity_rad_s)| Setpoint {
            step_s,
            delta_rad,
            velocity_rad_s,
        })
}

/// The setpoints as the client would send them: times and positions walk on from the held
/// position; an outlier (a time step not > 0 or tiny, a jump beyond 0.5 rad or a non-finite
/// value) applies to its own setpoint only, so the stream goes on after a refused one. One
/// velocity flag per point (both joints or none).
fn traj_points(setpoints: &[Setpoint]) -> Vec<TrajPoint> {
    let mut t_s = 3.0;
    let mut q_rad = HELD;
    setpoints
        .iter()
        .enumerate()
        .map(|(idx, setpoint)| {
            let mut point = TrajPoint::zeroed();
            let ordinary_step = setpoint.step_s >= 1e-4;
            point.t_s = if idx == 0 { t_s } else { t_s + setpoint.step_s };
            if idx > 0 && ordinary_step {
                t_s = point.t_s;
            }
            for joint in 0..2 {
                let delta = match setpoint.delta_rad[joint] {
                    _ if idx == 0 => 0.0,
                    // An ordinary move: a speed up to 1.6 rad/s (the limit is 2) over the step;
                    // the curve between can still overshoot (tangents, given velocities).
                    small if small.abs() <= 0.01 && ordinary_step => {
                        small * 160.0 * setpoint.step_s
                    }
                    other => other,
                };
                point.q_rad[joint] = q_rad[joint] + delta;
                if ordinary_step && delta.abs() <= 0.5 {
                    q_rad[joint] = point.q_rad[joint];
                }
            }
            if let (true, [Some(v0), Some(v1)]) = (idx > 0, setpoint.velocity_rad_s) {
                point.qd_rad_s[0] = v0;
                point.qd_rad_s[1] = v1;
                point.flags |= POINT_FLAG_HAS_VELOCITY;
            }
            point
        })
        .collect()
}

/// Every sample of `buffer` (a clone, played from `from_s` to `to_s`) finite and within
/// `limits`, up to rounding of the evaluation.
fn assert_played_within(
    buffer: &StreamBuffer,
    from_s: f64,
    to_s: f64,
    segment_times: &[f64],
    limits: &Limits,
) -> Result<(), TestCaseError> {
    let mut instants: Vec<f64> = Vec::new();
    // The loop's 1 kHz grid over the window (capped), and 16 instants inside each segment.
    let first_tick = (from_s * 1000.0).ceil() as i64;
    let last_tick = (to_s * 1000.0).floor() as i64;
    let n_ticks = (last_tick - first_tick + 1).clamp(0, 20_000);
    instants.extend((0..n_ticks).map(|tick| (first_tick + tick) as f64 / 1000.0));
    for pair in segment_times.windows(2) {
        instants.extend((0..=16).map(|k| pair[0] + (pair[1] - pair[0]) * f64::from(k) / 16.0));
    }
    instants.retain(|t| *t >= from_s && *t <= to_s);
    instants.sort_by(f64::total_cmp);
    let mut played = buffer.clone();
    let mut sample = ReferenceSample::ZERO;
    for t_s in instants {
        played.sample(t_s, &mut sample);
        for joint in 0..2 {
            let (q, qd, qdd) = (
                sample.q_rad[joint],
                sample.qd_rad_s[joint],
                sample.qdd_rad_s2[joint],
            );
            prop_assert!(
                q.is_finite() && qd.is_finite() && qdd.is_finite(),
                "t {t_s}: joint {joint}: q {q}, qd {qd}, qdd {qdd}"
            );
            let step = segment_times
                .windows(2)
                .map(|pair| pair[1] - pair[0])
                .fold(f64::INFINITY, f64::min);
            // Rounding of the evaluation (the check sums a polynomial, the play-out the
            // Hermite basis): a few ulps of the positions, divided by the step per order.
            let slack = |order: i32| 1e-13 * 8.0 / step.powi(order);
            prop_assert!(
                q >= limits.q_min_rad[joint] - slack(0) && q <= limits.q_max_rad[joint] + slack(0),
                "t {t_s}: joint {joint}: position {q}"
            );
            prop_assert!(
                qd.abs() <= limits.qd_max_rad_s[joint] * (1.0 + 1e-9) + slack(1),
                "t {t_s}: joint {joint}: velocity {qd}"
            );
            if limits.qdd_max_rad_s2[joint].is_finite() {
                prop_assert!(
                    qdd.abs() <= limits.qdd_max_rad_s2[joint] * (1.0 + 1e-9) + slack(2),
                    "t {t_s}: joint {joint}: acceleration {qdd}"
                );
            }
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 3000, ..ProptestConfig::default() })]

    #[test]
    fn accepted_streams_play_within_limits_and_rejections_name_the_setpoint(
        setpoints in prop::collection::vec(setpoint(), 1..24),
        chunk in 1usize..4,
        acceleration_limited in any::<bool>(),
    ) {
        let limits = limits(if acceleration_limited { 50.0 } else { f64::INFINITY });
        let points = traj_points(&setpoints);
        let mut held = [0.0; MAX_JOINTS];
        held[..2].copy_from_slice(&HELD);
        let mut check = StreamCheck::new();
        // The RT side, with no play-out delay and the client's clock (see `accepted`).
        let mut buffer = StreamBuffer::new(2, 0.0, 0.1);
        let mut accepted: Vec<f64> = Vec::new();
        // The first setpoint alone (a refused first request would leave the stream unstarted
        // and every later one far from the held position), then requests of `chunk`.
        let requests = std::iter::once(&points[..1]).chain(points[1..].chunks(chunk));
        for request in requests {
            let before = check;
            match check_setpoints(request, &mut check, &limits, &NAMES, 2, &held) {
                Err(message) => {
                    prop_assert!(
                        (0..request.len()).any(|idx| message.starts_with(&format!("setpoint {idx}"))),
                        "{message}"
                    );
                    prop_assert!(
                        NAMES.iter().any(|name| message.contains(&format!("joint {name}")))
                            || message.contains("stream point")
                            || message.contains("time"),
                        "{message}"
                    );
                    prop_assert_eq!(before.n_points(), check.n_points(), "{}", message);
                }
                Ok(()) => {
                    for point in request {
                        let t_s = point.t_s;
                        // Loop time = client time: the played curve is exactly the checked one.
                        prop_assert!(buffer.push(&stream_point(point), t_s));
                        accepted.push(t_s);
                        let n = accepted.len();
                        let window = &accepted[n.saturating_sub(3)..];
                        // The RT thread has played up to the window's start: pop to there.
                        let mut sample = ReferenceSample::ZERO;
                        buffer.sample(window[0], &mut sample);
                        assert_played_within(&buffer, window[0], t_s, window, &limits)?;
                    }
                }
            }
        }
        prop_assert_eq!(check.n_points(), accepted.len());
    }
}

/// The class found: setpoints each within every per-point check (positions, velocities and
/// the mean speed between them) whose interpolated play-out is not: on main they were queued
/// and the RT thread's guard faulted `bad-reference` later.
#[test]
fn a_stream_whose_curve_leaves_the_limits_is_refused_naming_the_point() {
    let limits = limits(f64::INFINITY);
    let mut held = [0.0; MAX_JOINTS];
    held[..2].copy_from_slice(&HELD);
    let point = |t_s: f64, q_rad: [f64; 2], qd_rad_s: Option<[f64; 2]>| {
        let mut point = TrajPoint::zeroed();
        point.t_s = t_s;
        point.q_rad[..2].copy_from_slice(&q_rad);
        if let Some(qd_rad_s) = qd_rad_s {
            point.qd_rad_s[..2].copy_from_slice(&qd_rad_s);
            point.flags |= POINT_FLAG_HAS_VELOCITY;
        }
        point
    };
    // Velocities at the limit, opposite to the motion: the Hermite curve between them
    // reaches 1.78 x the limit (32/9 rad/s) at 4/9 of the segment.
    let points = [
        point(0.0, HELD, None),
        point(0.01, [HELD[0], HELD[1] + 0.02], Some([0.0, -2.0])),
        point(0.02, [HELD[0], HELD[1] + 0.04], Some([0.0, -2.0])),
    ];
    let mut check = StreamCheck::new();
    check_setpoints(&points[..2], &mut check, &limits, &NAMES, 2, &held).map_or_else(
        |message| {
            assert_eq!(
                message,
                "setpoint 1: stream point 0, joint elbow: velocity 3.5556 rad/s exceeds limit \
                 2.0 rad/s at t = 0.0044444 s, between points 0 and 1 (interpolated play-out)"
            );
        },
        |()| panic!("accepted"),
    );
    assert_eq!(check.n_points(), 0);
    // One request of all three: nothing is accepted.
    let message = check_setpoints(&points, &mut check, &limits, &NAMES, 2, &held).unwrap_err();
    assert!(message.starts_with("setpoint 1: "), "{message}");
    assert_eq!(check.n_points(), 0);
    // A time step of 1e-300 s with every number finite: the curve's acceleration is not.
    let tiny = [
        point(0.0, HELD, None),
        point(1e-300, [HELD[0], HELD[1] + 1e-301], None),
    ];
    let message = check_setpoints(&tiny, &mut check, &limits, &NAMES, 2, &held).unwrap_err();
    assert_eq!(
        message,
        "setpoint 1: stream point 1: 1e-300 s after the previous setpoint, at least 1e-6 s \
         expected"
    );
    // A clean ramp passes.
    let ramp: Vec<TrajPoint> = (0..20)
        .map(|idx| {
            point(
                f64::from(idx) * 0.01,
                [HELD[0], HELD[1] + 0.005 * f64::from(idx)],
                None,
            )
        })
        .collect();
    check_setpoints(&ramp, &mut check, &limits, &NAMES, 2, &held).unwrap();
    assert_eq!(check.n_points(), 20);
}
