//! Streaming mode: a small preallocated ring of timestamped setpoints that the RT thread plays
//! out with a fixed delay, interpolating between them with cubic Hermite segments.
//!
//! The client stamps each setpoint with its own time `t_s`; the first setpoint of a stream
//! anchors that clock to the loop's measurement clock, so later setpoints keep the client's
//! spacing (no arrival jitter). The play-out instant is `now - delay`: with a delay of two
//! setpoint intervals the next setpoint has normally arrived before it is needed. Tangents are
//! the setpoints' velocities when given, else central differences (one-sided at the newest
//! point, zero at the first point of a stream, which starts at rest).
//!
//! When the play-out instant passes the newest setpoint, the reference continues at that
//! setpoint's velocity (a hiccup is bridged); once it is more than `timeout` past it the stream
//! is starved and the loop decelerates to hold. Nothing here allocates: [`StreamBuffer::push`]
//! and [`StreamBuffer::sample`] are for the RT thread.
//!
//! The gateway checks every setpoint before it is queued ([`check_setpoints`],
//! [`StreamCheck`]): the numbers and the limits at the setpoint, then the very curve the RT
//! thread will play into it (same [`tangent`] rule), as an upload's segments are checked.

use tdcim_control::spline::{
    CubicHermite, Limits, MAX_KNOT_TIME_S, TrajectoryReject, check_cubic_hermite,
};
use tdcim_control::trajectory::ReferenceSample;
use tdcim_control::{JointArray, MAX_JOINTS};
use tdcim_shm_types::{POINT_FLAG_HAS_VELOCITY, TrajPoint};

/// Setpoints the buffer holds (the client may run this many setpoints ahead).
pub const STREAM_CAPACITY: usize = 64;

/// One streamed setpoint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StreamPoint {
    /// Client time, s (strictly increasing along a stream).
    pub t_s: f64,
    /// Positions, rad.
    pub q_rad: JointArray,
    /// Velocities, rad/s (valid if `has_velocity`).
    pub qd_rad_s: JointArray,
    /// Whether `qd_rad_s` is given.
    pub has_velocity: bool,
}

impl StreamPoint {
    /// All zero.
    pub const ZERO: StreamPoint = StreamPoint {
        t_s: 0.0,
        q_rad: [0.0; MAX_JOINTS],
        qd_rad_s: [0.0; MAX_JOINTS],
        has_velocity: false,
    };
}

/// What [`StreamBuffer::sample`] found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum StreamStatus {
    /// No setpoint yet.
    Empty,
    /// Interpolating between setpoints (or holding the first one before it is due).
    Playing,
    /// Past the newest setpoint by this much (s), within the timeout: extrapolating.
    Bridging(f64),
    /// Past the newest setpoint by this much (s), beyond the timeout.
    Starved(f64),
}

/// The tangent (rad/s) of the play-out curve at `point` of joint `joint`, given the stream's
/// point `before` it and the one `after` it (if they exist yet): the point's velocity when
/// given, else the central difference, one-sided at the newest point, zero at the first
/// point of a stream (it starts at rest). The RT thread's [`StreamBuffer`] and the gateway's
/// [`StreamCheck`] both use this, so the curve checked is the curve played.
pub fn tangent(
    point: &StreamPoint,
    before: Option<&StreamPoint>,
    after: Option<&StreamPoint>,
    joint: usize,
) -> f64 {
    if point.has_velocity {
        return point.qd_rad_s[joint];
    }
    match (before, after) {
        (Some(before), Some(after)) => {
            (after.q_rad[joint] - before.q_rad[joint]) / (after.t_s - before.t_s)
        }
        (Some(before), None) => {
            (point.q_rad[joint] - before.q_rad[joint]) / (point.t_s - before.t_s)
        }
        // The first point of a stream: the arm starts at rest.
        (None, _) => 0.0,
    }
}

/// The play-out curve of joint `joint` from `from` to `to`, with the tangents given.
fn segment(from: &StreamPoint, to: &StreamPoint, m0: f64, m1: f64, joint: usize) -> CubicHermite {
    CubicHermite {
        t0_s: from.t_s,
        h_s: to.t_s - from.t_s,
        q0_rad: from.q_rad[joint],
        qd0_rad_s: m0,
        q1_rad: to.q_rad[joint],
        qd1_rad_s: m1,
    }
}

/// Smallest time step between two setpoints of a stream, s. The RT thread moves the client's
/// times onto its own clock (`loop t0 + (t - client t0)`); far below a microsecond that sum
/// would round the step itself, and the curve played would not be the one checked.
pub const MIN_SETPOINT_STEP_S: f64 = 1e-6;

/// Why a setpoint was refused by [`StreamCheck::check`]; `Display` names the stream point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum StreamReject {
    /// The setpoint's time is outside `±MAX_KNOT_TIME_S`.
    TimeOutOfRange {
        /// Index of the setpoint in the stream (0: its first).
        point: usize,
        /// Its time (s).
        t_s: f64,
    },
    /// The step from the previous setpoint is below [`MIN_SETPOINT_STEP_S`].
    StepTooShort {
        /// Index of the setpoint in the stream.
        point: usize,
        /// The step (s).
        step_s: f64,
    },
    /// The interpolated curve ending at, or (its tangent) changed by, this setpoint breaks a
    /// check; the reject's points are stream indices.
    Curve(TrajectoryReject),
}

impl StreamReject {
    /// The message, joints named by `names`.
    pub fn message<S: AsRef<str>>(&self, names: &[S]) -> String {
        match self {
            StreamReject::TimeOutOfRange { point, t_s } => format!(
                "stream point {point}: time {t_s:e} s is outside -{MAX_KNOT_TIME_S:e} ..= \
                 {MAX_KNOT_TIME_S:e} s (a 1 kHz clock cannot resolve it)"
            ),
            StreamReject::StepTooShort { point, step_s } => format!(
                "stream point {point}: {step_s:e} s after the previous setpoint, at least \
                 {MIN_SETPOINT_STEP_S:e} s expected"
            ),
            StreamReject::Curve(reject) => {
                format!("stream {} (interpolated play-out)", reject.named(names))
            }
        }
    }
}

/// The gateway's check of a setpoint stream, point by point, before anything reaches the RT
/// thread: the cubic Hermite curve [`StreamBuffer`] will play between setpoints is checked as
/// an uploaded trajectory's segments are (`spline::check_cubic_hermite`: finite everywhere,
/// position, velocity, acceleration and jerk limits at its extremes). A new setpoint fixes the
/// curve into it (its tangent one-sided, as played while it is the newest) and changes the
/// previous segment's end tangent to the central difference (as played once it has a
/// successor): both curves are checked. Not checked: the extrapolation past the newest
/// setpoint while the next one is late (at most `trajectory.stream_timeout_s`, then the stop);
/// the RT thread's reference guard covers it.
#[derive(Clone, Copy, Debug)]
pub struct StreamCheck {
    /// The stream's last three accepted points, oldest first (`recent[..len]`): enough for
    /// both curves a new point touches. While fewer, `recent[0]` is the stream's first point
    /// (no point before it: tangent 0, as played).
    recent: [StreamPoint; 3],
    len: usize,
    /// Points accepted in this stream.
    n_points: usize,
}

impl Default for StreamCheck {
    fn default() -> Self {
        StreamCheck::new()
    }
}

impl StreamCheck {
    /// A check with no stream yet.
    pub const fn new() -> StreamCheck {
        StreamCheck {
            recent: [StreamPoint::ZERO; 3],
            len: 0,
            n_points: 0,
        }
    }

    /// Forgets the stream: the next setpoint is the first of a new one.
    pub fn reset(&mut self) {
        *self = StreamCheck::new();
    }

    /// Points accepted in the current stream.
    pub fn n_points(&self) -> usize {
        self.n_points
    }

    /// The newest accepted point, if any.
    pub fn last(&self) -> Option<&StreamPoint> {
        self.len.checked_sub(1).map(|idx| &self.recent[idx])
    }

    /// Checks `point` (its numbers finite and its time after the newest point's already, as
    /// the gateway's per-point checks ensure) for the first `n_joints` joints; on success it
    /// becomes the newest point of the stream.
    pub fn check(
        &mut self,
        point: &StreamPoint,
        limits: &Limits,
        n_joints: usize,
    ) -> Result<(), StreamReject> {
        let index = self.n_points;
        if point.t_s.is_nan() || point.t_s.abs() > MAX_KNOT_TIME_S {
            return Err(StreamReject::TimeOutOfRange {
                point: index,
                t_s: point.t_s,
            });
        }
        if let Some(last) = self.last() {
            let step_s = point.t_s - last.t_s;
            if step_s.is_nan() || step_s < MIN_SETPOINT_STEP_S {
                return Err(StreamReject::StepTooShort {
                    point: index,
                    step_s,
                });
            }
        }
        let n = self.len;
        let n_joints = n_joints.min(MAX_JOINTS);
        // `before(i)`: the point before `recent[i]`, if the check still holds it.
        let before = |check: &StreamCheck, idx: usize| -> Option<StreamPoint> {
            if idx > 0 {
                Some(check.recent[idx - 1])
            } else {
                None
            }
        };
        for joint in 0..n_joints {
            if n >= 1 {
                // The curve into the new point, as played while it is the newest.
                let from = &self.recent[n - 1];
                let m0 = tangent(from, before(self, n - 1).as_ref(), Some(point), joint);
                let m1 = tangent(point, Some(from), None, joint);
                check_cubic_hermite(
                    &segment(from, point, m0, m1, joint),
                    index - 1,
                    joint,
                    limits,
                )
                .map_err(StreamReject::Curve)?;
            }
            if n >= 2 {
                // The curve before it, whose end tangent the new point turns central.
                let (from, to) = (&self.recent[n - 2], &self.recent[n - 1]);
                let m0 = tangent(from, before(self, n - 2).as_ref(), Some(to), joint);
                let m1 = tangent(to, Some(from), Some(point), joint);
                check_cubic_hermite(&segment(from, to, m0, m1, joint), index - 2, joint, limits)
                    .map_err(StreamReject::Curve)?;
            }
        }
        if n == self.recent.len() {
            self.recent.copy_within(1.., 0);
            self.recent[n - 1] = *point;
        } else {
            self.recent[n] = *point;
            self.len += 1;
        }
        self.n_points += 1;
        Ok(())
    }
}

/// The [`StreamPoint`] of a streamed [`TrajPoint`] (velocity only if flagged).
pub fn stream_point(point: &TrajPoint) -> StreamPoint {
    let has_velocity = point.flags & POINT_FLAG_HAS_VELOCITY != 0;
    StreamPoint {
        t_s: point.t_s,
        q_rad: point.q_rad,
        qd_rad_s: if has_velocity {
            point.qd_rad_s
        } else {
            [0.0; MAX_JOINTS]
        },
        has_velocity,
    }
}

/// The gateway's whole check of one `StreamSetpoint` request's `points` (setpoint `i` is
/// `points[i]`), continuing the stream `check` holds (reset it for a new stream, which must
/// start within `limits.start_tolerance_rad` of `held_q_rad`): each number finite, positions
/// within limits, given velocities within limits, time increasing, the mean speed from the
/// previous setpoint within the velocity limit, then the interpolated curve
/// ([`StreamCheck::check`]). All or nothing: on a rejection `check` is unchanged and the
/// message names the setpoint, the joint and the value against its limit; on success every
/// point is in `check`.
pub fn check_setpoints<S: AsRef<str>>(
    points: &[TrajPoint],
    check: &mut StreamCheck,
    limits: &Limits,
    names: &[S],
    n_joints: usize,
    held_q_rad: &JointArray,
) -> Result<(), String> {
    let mut trial = *check;
    let n_joints = n_joints.min(MAX_JOINTS);
    for (point_idx, point) in points.iter().enumerate() {
        let has_velocity = point.flags & POINT_FLAG_HAS_VELOCITY != 0;
        let previous = trial.last().copied();
        for joint in 0..n_joints {
            let name = names.get(joint).map(AsRef::as_ref).unwrap_or("?");
            let q = point.q_rad[joint];
            let qd = point.qd_rad_s[joint];
            if !point.t_s.is_finite() || !q.is_finite() || (has_velocity && !qd.is_finite()) {
                return Err(format!(
                    "setpoint {point_idx}, joint {name}: not a finite number"
                ));
            }
            let (lower, upper) = (limits.q_min_rad[joint], limits.q_max_rad[joint]);
            if q < lower || q > upper {
                return Err(format!(
                    "setpoint {point_idx}, joint {name}: position {q} rad outside [{lower}, {upper}] rad"
                ));
            }
            let qd_max = limits.qd_max_rad_s[joint];
            if has_velocity && qd.abs() > qd_max {
                return Err(format!(
                    "setpoint {point_idx}, joint {name}: velocity {qd} rad/s exceeds limit {qd_max} rad/s"
                ));
            }
            match previous {
                Some(before) => {
                    let dt = point.t_s - before.t_s;
                    if dt.is_nan() || dt <= 0.0 {
                        return Err(format!(
                            "setpoint {point_idx}: time {} s is not after the previous setpoint's {} s",
                            point.t_s, before.t_s
                        ));
                    }
                    let speed = (q - before.q_rad[joint]).abs() / dt;
                    if speed > qd_max {
                        return Err(format!(
                            "setpoint {point_idx}, joint {name}: moving {speed} rad/s from the previous setpoint exceeds limit {qd_max} rad/s"
                        ));
                    }
                }
                None => {
                    let distance = (q - held_q_rad[joint]).abs();
                    if distance.is_nan() || distance > limits.start_tolerance_rad {
                        return Err(format!(
                            "setpoint {point_idx}, joint {name}: the first setpoint of a stream is {distance} rad from the held position, at most {} rad allowed",
                            limits.start_tolerance_rad
                        ));
                    }
                }
            }
        }
        trial
            .check(&stream_point(point), limits, n_joints)
            .map_err(|reject| format!("setpoint {point_idx}: {}", reject.message(names)))?;
    }
    *check = trial;
    Ok(())
}

/// The preallocated setpoint ring (see the module documentation).
#[derive(Clone, Debug)]
pub struct StreamBuffer {
    n_joints: usize,
    delay_s: f64,
    timeout_s: f64,
    /// Ring storage; `t_s` is rewritten to loop time on push.
    points: [StreamPoint; STREAM_CAPACITY],
    head: usize,
    len: usize,
    /// The last point popped (for the central difference at the oldest kept point).
    previous: Option<StreamPoint>,
    /// `(client t0, loop t0)`.
    anchor: Option<(f64, f64)>,
}

impl StreamBuffer {
    /// An empty buffer for `n_joints` joints, play-out `delay_s` behind, starving after
    /// `timeout_s` without a setpoint to play.
    pub fn new(n_joints: usize, delay_s: f64, timeout_s: f64) -> StreamBuffer {
        StreamBuffer {
            n_joints: n_joints.min(MAX_JOINTS),
            delay_s,
            timeout_s,
            points: [StreamPoint::ZERO; STREAM_CAPACITY],
            head: 0,
            len: 0,
            previous: None,
            anchor: None,
        }
    }

    /// Forgets the stream (the next setpoint anchors a new one).
    pub fn clear(&mut self) {
        self.head = 0;
        self.len = 0;
        self.previous = None;
        self.anchor = None;
    }

    /// Setpoints buffered.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether no setpoint is buffered.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    fn at(&self, idx: usize) -> &StreamPoint {
        &self.points[(self.head + idx) % STREAM_CAPACITY]
    }

    /// Adds a setpoint received at loop time `now_s`. Returns `false` (dropping it) if the
    /// buffer is full or its time does not follow the newest setpoint's.
    pub fn push(&mut self, point: &StreamPoint, now_s: f64) -> bool {
        let (client_t0, loop_t0) = *self.anchor.get_or_insert((point.t_s, now_s));
        let t_s = loop_t0 + (point.t_s - client_t0);
        if self.len == STREAM_CAPACITY
            || !t_s.is_finite()
            || (self.len > 0 && t_s <= self.at(self.len - 1).t_s)
        {
            return false;
        }
        let mut stored = *point;
        stored.t_s = t_s;
        self.points[(self.head + self.len) % STREAM_CAPACITY] = stored;
        self.len += 1;
        true
    }

    fn pop_front(&mut self) {
        if self.len > 0 {
            self.previous = Some(self.points[self.head]);
            self.head = (self.head + 1) % STREAM_CAPACITY;
            self.len -= 1;
        }
    }

    /// Tangent at buffered point `idx`, rad/s.
    fn tangent(&self, idx: usize, joint: usize) -> f64 {
        let before = if idx > 0 {
            Some(self.at(idx - 1))
        } else {
            self.previous.as_ref()
        };
        let after = (idx + 1 < self.len).then(|| self.at(idx + 1));
        tangent(self.at(idx), before, after, joint)
    }

    /// The reference at loop time `now_s` (play-out at `now_s - delay`), without allocation.
    pub fn sample(&mut self, now_s: f64, out: &mut ReferenceSample) -> StreamStatus {
        *out = ReferenceSample::ZERO;
        if self.len == 0 {
            return StreamStatus::Empty;
        }
        let n = self.n_joints;
        let play_s = now_s - self.delay_s;
        while self.len >= 2 && self.at(1).t_s <= play_s {
            self.pop_front();
        }
        let first = *self.at(0);
        if play_s < first.t_s && self.previous.is_none() {
            out.q_rad[..n].copy_from_slice(&first.q_rad[..n]);
            return StreamStatus::Playing;
        }
        if self.len >= 2 {
            let second = *self.at(1);
            let h = second.t_s - first.t_s;
            let s = ((play_s - first.t_s) / h).clamp(0.0, 1.0);
            let (s2, s3) = (s * s, s * s * s);
            for joint in 0..n {
                let (p0, p1) = (first.q_rad[joint], second.q_rad[joint]);
                let (m0, m1) = (self.tangent(0, joint) * h, self.tangent(1, joint) * h);
                // Cubic Hermite basis and its first two derivatives in s.
                let q = (2.0 * s3 - 3.0 * s2 + 1.0) * p0
                    + (s3 - 2.0 * s2 + s) * m0
                    + (-2.0 * s3 + 3.0 * s2) * p1
                    + (s3 - s2) * m1;
                let dq = (6.0 * s2 - 6.0 * s) * p0
                    + (3.0 * s2 - 4.0 * s + 1.0) * m0
                    + (-6.0 * s2 + 6.0 * s) * p1
                    + (3.0 * s2 - 2.0 * s) * m1;
                let ddq = (12.0 * s - 6.0) * p0
                    + (6.0 * s - 4.0) * m0
                    + (-12.0 * s + 6.0) * p1
                    + (6.0 * s - 2.0) * m1;
                out.q_rad[joint] = q;
                out.qd_rad_s[joint] = dq / h;
                out.qdd_rad_s2[joint] = ddq / (h * h);
            }
            return StreamStatus::Playing;
        }
        // Past the newest setpoint: continue at its velocity.
        let past_s = (play_s - first.t_s).max(0.0);
        for joint in 0..n {
            let velocity = self.tangent(0, joint);
            out.q_rad[joint] = first.q_rad[joint] + velocity * past_s;
            out.qd_rad_s[joint] = velocity;
        }
        if past_s > self.timeout_s {
            StreamStatus::Starved(past_s)
        } else {
            StreamStatus::Bridging(past_s)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(t_s: f64, q: f64) -> StreamPoint {
        let mut point = StreamPoint::ZERO;
        point.t_s = t_s;
        point.q_rad[0] = q;
        point
    }

    #[test]
    fn a_ramp_plays_out_with_its_slope_after_the_delay() {
        let mut buffer = StreamBuffer::new(1, 0.02, 0.1);
        // Client clock starts at 5 s, loop clock at 100 s; 100 Hz ramp of 1 rad/s.
        for idx in 0..40 {
            let t_s = 5.0 + idx as f64 * 0.01;
            assert!(buffer.push(&point(t_s, idx as f64 * 0.01), 100.0 + idx as f64 * 0.01));
        }
        let mut out = ReferenceSample::ZERO;
        assert_eq!(buffer.sample(100.0, &mut out), StreamStatus::Playing);
        assert_eq!(out.q_rad[0], 0.0);
        assert_eq!(buffer.sample(100.2, &mut out), StreamStatus::Playing);
        assert!((out.q_rad[0] - 0.18).abs() < 1e-9, "{}", out.q_rad[0]);
        assert!((out.qd_rad_s[0] - 1.0).abs() < 1e-9);
        // Past the newest point (0.39 rad at loop 100.39 + delay): bridging, then starved.
        assert!(matches!(
            buffer.sample(100.45, &mut out),
            StreamStatus::Bridging(_)
        ));
        assert!((out.qd_rad_s[0] - 1.0).abs() < 1e-9);
        assert!(matches!(
            buffer.sample(100.6, &mut out),
            StreamStatus::Starved(_)
        ));
    }

    #[test]
    fn a_full_buffer_and_a_time_going_back_drop_the_setpoint() {
        let mut buffer = StreamBuffer::new(1, 0.02, 0.1);
        for idx in 0..STREAM_CAPACITY {
            assert!(buffer.push(&point(idx as f64, 0.0), 0.0));
        }
        assert!(!buffer.push(&point(1000.0, 0.0), 0.0));
        buffer.clear();
        assert!(buffer.push(&point(1.0, 0.0), 0.0));
        assert!(!buffer.push(&point(1.0, 0.0), 0.0));
        assert_eq!(buffer.len(), 1);
    }
}
