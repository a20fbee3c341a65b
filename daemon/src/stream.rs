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

use tdcim_control::trajectory::ReferenceSample;
use tdcim_control::{JointArray, MAX_JOINTS};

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
        let point = self.at(idx);
        if point.has_velocity {
            return point.qd_rad_s[joint];
        }
        let before = if idx > 0 {
            Some(*self.at(idx - 1))
        } else {
            self.previous
        };
        let after = (idx + 1 < self.len).then(|| *self.at(idx + 1));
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
