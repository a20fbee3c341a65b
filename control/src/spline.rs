//! Joint-space spline trajectories from knots `(t, q, optional qd, optional qdd)`: fixed
//! capacity, validated whole before use, evaluated per cycle without allocation; C2 splicing
//! onto a running trajectory and a jerk-limited stop to hold.
//!
//! # Model
//!
//! Every interpolation ends up in one representation: each knot `i` carries, per joint, a
//! position, velocity and acceleration, and each segment `[t_i, t_i+1]` is the unique quintic
//! (Hermite) polynomial matching both ends' three values. Hence every curve is C2 at the knots.
//! [`Interpolation`] only decides where the knot velocities and accelerations come from:
//!
//! - [`Interpolation::CubicNatural`] / [`Interpolation::CubicAtRest`]: the C2 cubic spline
//!   through the positions (natural ends, or clamped at zero velocity). The quintic of a segment
//!   then *is* that cubic (a cubic matches its own end values), except for the first segment of
//!   a splice, which also matches the junction acceleration.
//! - [`Interpolation::Quintic`]: the velocities and accelerations given in the knots; where a
//!   knot gives none they are estimated (three-point differences inside, zero at both ends).
//!
//! # Capacity and the real-time path
//!
//! [`JointSpline::with_capacity`] allocates once. [`JointSpline::fill`],
//! [`JointSpline::splice`] and [`JointSpline::fill_stop`] rebuild in place without allocating
//! (meant for the daemon's non-RT thread, on an idle slot); [`JointSpline::sample`] allocates
//! nothing and is meant for the RT loop.
//!
//! # Validation
//!
//! `fill` checks, in this order, and stops at the first problem: length (1 ..= capacity), joint
//! count, finite numbers, strictly increasing time, the first point against the start state
//! ([`Start`]), then position, velocity, acceleration and jerk limits **densely on the
//! interpolated curve**: per segment and joint, the extremes of each quantity are found at the
//! segment ends and at the roots of its derivative, bracketed on a grid at least 1 kHz fine
//! (and at least 64 cells per segment) and refined by bisection. An overshoot between knots is
//! therefore found, not only values at the knots. On a rejection the spline is left empty
//! ([`JointSpline::is_empty`]); a rejected trajectory is never half-applied.
//!
//! Points are numbered from 0 (the first knot is point 0); joints by index, or by the caller's
//! names through [`TrajectoryReject::named`].
//!
//! # Time
//!
//! A spline's time runs from its first knot's `t_s` to its last knot's. Before the start,
//! [`JointSpline::sample`] holds the first point, after the end the last point, both with zero
//! velocity and acceleration.

use core::fmt;

use crate::trajectory::ReferenceSample;
use crate::{JointArray, MAX_JOINTS};

/// Default tolerance between the first point of a trajectory and the current position (rad).
pub const DEFAULT_START_TOLERANCE_RAD: f64 = 1e-3;

/// Finest grid the dense limit check brackets extremes on, cells per second (1 kHz).
pub const DENSE_CHECK_RATE_HZ: f64 = 1000.0;

/// Fewest grid cells per segment of the dense limit check.
pub const DENSE_CHECK_MIN_CELLS: usize = 64;

/// Most grid cells per segment of the dense limit check (a segment longer than 1000 s is
/// checked at a coarser grid; with at most 4 extremes per quintic that still brackets them).
pub const DENSE_CHECK_MAX_CELLS: usize = 1_000_000;

/// Largest knot time magnitude (s). Beyond it a 1 kHz clock cannot resolve the trajectory's
/// time (at 1e6 s one ulp is 1.2e-10 s; at 1e15 s it is 0.125 s and the reference would step).
pub const MAX_KNOT_TIME_S: f64 = 1e6;

/// One knot of a joint-space trajectory.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Knot {
    /// Time from the trajectory's start (s); strictly increasing along a trajectory.
    pub t_s: f64,
    /// Joint positions (rad); entries at and above the joint count are ignored.
    pub q_rad: JointArray,
    /// Joint velocities (rad/s), if given (used by [`Interpolation::Quintic`]).
    pub qd_rad_s: Option<JointArray>,
    /// Joint accelerations (rad/s²), if given (used by [`Interpolation::Quintic`]).
    pub qdd_rad_s2: Option<JointArray>,
}

impl Knot {
    /// A knot with positions only.
    pub const fn new(t_s: f64, q_rad: JointArray) -> Knot {
        Knot {
            t_s,
            q_rad,
            qd_rad_s: None,
            qdd_rad_s2: None,
        }
    }

    /// A knot with positions and velocities.
    pub const fn with_velocity(t_s: f64, q_rad: JointArray, qd_rad_s: JointArray) -> Knot {
        Knot {
            t_s,
            q_rad,
            qd_rad_s: Some(qd_rad_s),
            qdd_rad_s2: None,
        }
    }
}

/// Per-joint limits the interpolated curve must respect. A limit of `f64::INFINITY` (or
/// `NEG_INFINITY` for `q_min_rad`) means none.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limits {
    /// Lowest allowed position (rad).
    pub q_min_rad: JointArray,
    /// Highest allowed position (rad).
    pub q_max_rad: JointArray,
    /// Largest allowed speed `|qd|` (rad/s).
    pub qd_max_rad_s: JointArray,
    /// Largest allowed `|qdd|` (rad/s²).
    pub qdd_max_rad_s2: JointArray,
    /// Largest allowed `|qddd|` (rad/s³); also sets the duration of [`JointSpline::fill_stop`].
    pub jerk_max_rad_s3: JointArray,
    /// Largest allowed distance of the first point from the start position (rad), per joint.
    pub start_tolerance_rad: f64,
}

impl Limits {
    /// No limits at all, and [`DEFAULT_START_TOLERANCE_RAD`].
    pub const UNLIMITED: Limits = Limits {
        q_min_rad: [f64::NEG_INFINITY; MAX_JOINTS],
        q_max_rad: [f64::INFINITY; MAX_JOINTS],
        qd_max_rad_s: [f64::INFINITY; MAX_JOINTS],
        qdd_max_rad_s2: [f64::INFINITY; MAX_JOINTS],
        jerk_max_rad_s3: [f64::INFINITY; MAX_JOINTS],
        start_tolerance_rad: DEFAULT_START_TOLERANCE_RAD,
    };
}

/// Where knot velocities and accelerations come from (see the module documentation).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Interpolation {
    /// C2 cubic spline, second derivative zero at free ends; knot `qd`/`qdd` are ignored.
    CubicNatural,
    /// C2 cubic spline, velocity zero at both ends (rest to rest); knot `qd`/`qdd` are ignored.
    CubicAtRest,
    /// Quintic Hermite segments through the knots' `qd`/`qdd`, estimated where not given.
    Quintic,
}

/// How the first point of a new trajectory relates to the arm's state.
// `State` is much larger than `Unchecked`; boxing it would allocate, and a `Start` only ever
// lives briefly on the stack of the thread that fills a spline.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Start {
    /// No check: the first point is taken as it is (tests, offline use).
    Unchecked,
    /// The arm rests at `q_rad`: the first point must be within
    /// [`Limits::start_tolerance_rad`] of it, and is replaced by exactly `q_rad` with zero
    /// velocity and acceleration (bumpless).
    AtRest {
        /// Current positions (rad).
        q_rad: JointArray,
    },
    /// The arm follows a reference with this state (a splice junction): the first point must
    /// be within tolerance of its position, and is replaced by its position, velocity and
    /// acceleration, so the junction is C2.
    State(ReferenceSample),
}

/// Options of [`JointSpline::fill`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FillOptions {
    /// Interpolation method.
    pub interpolation: Interpolation,
    /// Number of joints the knots were written for (e.g. the upload's header); must equal the
    /// spline's joint count.
    pub knot_joints: usize,
}

/// When a splice takes effect, in the running trajectory's time (s).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpliceTiming {
    /// The running trajectory's time now (s).
    pub now_t_s: f64,
    /// The instant of the junction (s); must be at least one cycle after `now_t_s`.
    pub at_t_s: f64,
    /// Control period (s).
    pub cycle_s: f64,
}

/// The quantity a rejection is about.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Quantity {
    /// Time (s).
    Time,
    /// Position (rad).
    Position,
    /// Velocity (rad/s).
    Velocity,
    /// Acceleration (rad/s²).
    Acceleration,
    /// Jerk (rad/s³).
    Jerk,
}

impl Quantity {
    /// Lowercase name.
    pub const fn name(self) -> &'static str {
        match self {
            Quantity::Time => "time",
            Quantity::Position => "position",
            Quantity::Velocity => "velocity",
            Quantity::Acceleration => "acceleration",
            Quantity::Jerk => "jerk",
        }
    }

    /// Unit symbol.
    pub const fn unit(self) -> &'static str {
        match self {
            Quantity::Time => "s",
            Quantity::Position => "rad",
            Quantity::Velocity => "rad/s",
            Quantity::Acceleration => "rad/s^2",
            Quantity::Jerk => "rad/s^3",
        }
    }
}

/// Where on the curve a limit was exceeded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Location {
    /// At the knot itself.
    AtPoint,
    /// Inside the segment from the reported point to the next one, at this time (s).
    AfterPoint {
        /// Time of the worst value (s).
        t_s: f64,
    },
}

/// Why a trajectory was refused. Small and `Copy`; [`fmt::Display`] names joints by index,
/// [`TrajectoryReject::named`] by the caller's names.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TrajectoryReject {
    /// No points.
    Empty,
    /// More points than the preallocated capacity.
    TooManyPoints {
        /// Points given.
        n_points: usize,
        /// Capacity.
        capacity: usize,
    },
    /// The knots were written for another joint count.
    JointCount {
        /// Joint count of the knots.
        found: usize,
        /// Joint count of the spline.
        expected: usize,
    },
    /// A number is NaN or infinite.
    NotFinite {
        /// Point index.
        point: usize,
        /// Joint index (`None` for time).
        joint: Option<usize>,
        /// Which number.
        quantity: Quantity,
    },
    /// A knot time outside `±MAX_KNOT_TIME_S`.
    TimeOutOfRange {
        /// Point index.
        point: usize,
        /// Its time (s).
        t_s: f64,
        /// The bound (s).
        limit_s: f64,
    },
    /// The interpolated curve (its polynomial coefficients, or a value of the quantity between
    /// or at the knots) is not finite although every input number is: an overflow from
    /// extreme values or time steps.
    CurveNotFinite {
        /// Point index (start of the segment).
        point: usize,
        /// Joint index.
        joint: usize,
        /// The quantity that is not finite.
        quantity: Quantity,
        /// Where.
        location: Location,
    },
    /// Time does not increase strictly.
    TimeNotIncreasing {
        /// Point index.
        point: usize,
        /// Its time (s).
        t_s: f64,
        /// The previous point's time (s).
        previous_t_s: f64,
    },
    /// A position is below its lower limit.
    BelowLimit {
        /// Point index (start of the segment if between points).
        point: usize,
        /// Joint index.
        joint: usize,
        /// The quantity (position).
        quantity: Quantity,
        /// Worst value found.
        value: f64,
        /// The limit.
        limit: f64,
        /// Where.
        location: Location,
    },
    /// A position is above its upper limit, or a velocity, acceleration or jerk magnitude
    /// exceeds its limit.
    AboveLimit {
        /// Point index (start of the segment if between points).
        point: usize,
        /// Joint index.
        joint: usize,
        /// The quantity.
        quantity: Quantity,
        /// Worst value found (signed).
        value: f64,
        /// The limit.
        limit: f64,
        /// Where.
        location: Location,
    },
    /// The first point is too far from the start position.
    StartTooFar {
        /// Joint index.
        joint: usize,
        /// The first point's position (rad).
        q_first_rad: f64,
        /// The current position (rad).
        q_current_rad: f64,
        /// The tolerance (rad).
        tolerance_rad: f64,
    },
    /// The splice instant is less than one cycle ahead (or not finite).
    SpliceTooSoon {
        /// Requested junction time (s).
        at_t_s: f64,
        /// Earliest allowed junction time (s).
        earliest_t_s: f64,
    },
}

impl TrajectoryReject {
    /// The same rejection, displayed with joint names (`names[joint]`; index if missing).
    pub fn named<'a, S: AsRef<str>>(&'a self, names: &'a [S]) -> NamedReject<'a, S> {
        NamedReject {
            reject: self,
            names,
        }
    }

    /// The point the rejection is about, if any.
    pub fn point(&self) -> Option<usize> {
        match *self {
            TrajectoryReject::NotFinite { point, .. }
            | TrajectoryReject::TimeOutOfRange { point, .. }
            | TrajectoryReject::CurveNotFinite { point, .. }
            | TrajectoryReject::TimeNotIncreasing { point, .. }
            | TrajectoryReject::BelowLimit { point, .. }
            | TrajectoryReject::AboveLimit { point, .. } => Some(point),
            TrajectoryReject::StartTooFar { .. } => Some(0),
            _ => None,
        }
    }

    fn write<'n>(
        &self,
        f: &mut fmt::Formatter<'_>,
        joint_name: &dyn Fn(usize) -> JointName<'n>,
    ) -> fmt::Result {
        match *self {
            TrajectoryReject::Empty => f.write_str("the trajectory has no points"),
            TrajectoryReject::TooManyPoints { n_points, capacity } => write!(
                f,
                "the trajectory has {n_points} points, at most {capacity} fit (split it, or raise \
                 the configured maximum)"
            ),
            TrajectoryReject::JointCount { found, expected } => write!(
                f,
                "the trajectory has {found} joints, the arm has {expected}"
            ),
            TrajectoryReject::NotFinite {
                point,
                joint,
                quantity,
            } => match joint {
                Some(joint) => write!(
                    f,
                    "point {point}, joint {}: {} is not a finite number",
                    joint_name(joint),
                    quantity.name()
                ),
                None => write!(
                    f,
                    "point {point}: {} is not a finite number",
                    quantity.name()
                ),
            },
            TrajectoryReject::TimeOutOfRange {
                point,
                t_s,
                limit_s,
            } => write!(
                f,
                "point {point}: time {t_s:e} s is outside -{limit_s:e} ..= {limit_s:e} s (a \
                 1 kHz clock cannot resolve it)"
            ),
            TrajectoryReject::CurveNotFinite {
                point,
                joint,
                quantity,
                location,
            } => {
                write!(
                    f,
                    "point {point}, joint {}: the interpolated {} is not a finite number",
                    joint_name(joint),
                    quantity.name()
                )?;
                write_location(f, point, location)?;
                f.write_str(" (values or time steps too extreme)")
            }
            TrajectoryReject::TimeNotIncreasing {
                point,
                t_s,
                previous_t_s,
            } => write!(
                f,
                "point {point}: time {} s is not after the previous point's {} s (time must \
                 increase strictly)",
                Num(t_s),
                Num(previous_t_s)
            ),
            TrajectoryReject::BelowLimit {
                point,
                joint,
                quantity,
                value,
                limit,
                location,
            } => {
                let unit = quantity.unit();
                write!(
                    f,
                    "point {point}, joint {}: {} {} {unit} is below limit {} {unit}",
                    joint_name(joint),
                    quantity.name(),
                    Num(value),
                    Num(limit)
                )?;
                write_location(f, point, location)
            }
            TrajectoryReject::AboveLimit {
                point,
                joint,
                quantity,
                value,
                limit,
                location,
            } => {
                let unit = quantity.unit();
                write!(
                    f,
                    "point {point}, joint {}: {} {} {unit} exceeds limit {} {unit}",
                    joint_name(joint),
                    quantity.name(),
                    Num(value),
                    Num(limit)
                )?;
                write_location(f, point, location)
            }
            TrajectoryReject::StartTooFar {
                joint,
                q_first_rad,
                q_current_rad,
                tolerance_rad,
            } => write!(
                f,
                "point 0, joint {}: position {} rad is {} rad from the current position {} rad, \
                 tolerance {} rad (start the trajectory at the current position)",
                joint_name(joint),
                Num(q_first_rad),
                Num((q_first_rad - q_current_rad).abs()),
                Num(q_current_rad),
                Num(tolerance_rad)
            ),
            TrajectoryReject::SpliceTooSoon {
                at_t_s,
                earliest_t_s,
            } => write!(
                f,
                "splice at t = {} s is too soon, the earliest is t = {} s (one cycle ahead)",
                Num(at_t_s),
                Num(earliest_t_s)
            ),
        }
    }
}

fn write_location(f: &mut fmt::Formatter<'_>, point: usize, location: Location) -> fmt::Result {
    match location {
        Location::AtPoint => Ok(()),
        Location::AfterPoint { t_s } => write!(
            f,
            " at t = {} s, between points {point} and {}",
            Num(t_s),
            point + 1
        ),
    }
}

/// A joint shown by name or, without one, by index.
enum JointName<'a> {
    Index(usize),
    Name(&'a str),
}

impl fmt::Display for JointName<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            JointName::Index(joint) => write!(f, "{joint}"),
            JointName::Name(name) => f.write_str(name),
        }
    }
}

impl fmt::Display for TrajectoryReject {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.write(f, &JointName::Index)
    }
}

impl core::error::Error for TrajectoryReject {}

/// A [`TrajectoryReject`] displayed with joint names; from [`TrajectoryReject::named`].
pub struct NamedReject<'a, S> {
    reject: &'a TrajectoryReject,
    names: &'a [S],
}

impl<S: AsRef<str>> fmt::Display for NamedReject<'_, S> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let names = self.names;
        self.reject.write(f, &|joint| match names.get(joint) {
            Some(name) => JointName::Name(name.as_ref()),
            None => JointName::Index(joint),
        })
    }
}

/// A number shown with 5 significant digits, trailing zeros trimmed but at least one decimal:
/// `3.2`, `2.0`, `0.00012346`, `1234.6`. Formats without allocating.
struct Num(f64);

impl fmt::Display for Num {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let value = self.0;
        if !value.is_finite() {
            return write!(f, "{value}");
        }
        if value == 0.0 {
            return f.write_str("0.0");
        }
        let magnitude = value.abs().log10().floor() as i32;
        let decimals = (4 - magnitude).clamp(1, 15) as usize;
        let mut buffer = StackText::default();
        // Writing into a fixed buffer only fails when it is full; then print it plainly.
        if fmt::write(&mut buffer, format_args!("{value:.decimals$}")).is_err() {
            return write!(f, "{value}");
        }
        let mut text = buffer.as_str();
        if text.contains('.') {
            text = text.trim_end_matches('0');
            if text.ends_with('.') {
                // Keep one decimal: "2." becomes "2.0".
                return write!(f, "{text}0");
            }
        }
        f.write_str(text)
    }
}

/// A small fixed text buffer for [`Num`].
struct StackText {
    bytes: [u8; 64],
    len: usize,
}

impl Default for StackText {
    fn default() -> Self {
        StackText {
            bytes: [0; 64],
            len: 0,
        }
    }
}

impl StackText {
    fn as_str(&self) -> &str {
        // Only whole `&str`s are ever appended, so the bytes are valid UTF-8.
        core::str::from_utf8(&self.bytes[..self.len]).unwrap_or("")
    }
}

impl fmt::Write for StackText {
    fn write_str(&mut self, text: &str) -> fmt::Result {
        let end = self.len + text.len();
        if end > self.bytes.len() {
            return Err(fmt::Error);
        }
        self.bytes[self.len..end].copy_from_slice(text.as_bytes());
        self.len = end;
        Ok(())
    }
}

/// Normalised quintic of one segment: `q(t) = sum b[k] tau^k` with `tau = (t - t0) / h`.
#[derive(Clone, Copy, Debug)]
struct Segment {
    b: [f64; 6],
    h_s: f64,
}

impl Segment {
    /// The quintic from `(p0, v0, a0)` to `(p1, v1, a1)` over `h_s` seconds.
    fn hermite(p0: f64, v0: f64, a0: f64, p1: f64, v1: f64, a1: f64, h_s: f64) -> Segment {
        let (v0h, v1h) = (v0 * h_s, v1 * h_s);
        let (a0h2, a1h2) = (a0 * h_s * h_s, a1 * h_s * h_s);
        let delta = p1 - p0;
        Segment {
            b: [
                p0,
                v0h,
                0.5 * a0h2,
                10.0 * delta - (4.0 * v1h + 6.0 * v0h) - (1.5 * a0h2 - 0.5 * a1h2),
                -15.0 * delta + (7.0 * v1h + 8.0 * v0h) + (1.5 * a0h2 - a1h2),
                6.0 * delta - 3.0 * (v1h + v0h) + 0.5 * (a1h2 - a0h2),
            ],
            h_s,
        }
    }

    /// Every coefficient and the duration finite (the duration also > 0), else
    /// [`TrajectoryReject::CurveNotFinite`] for the lowest order affected.
    fn check_finite(&self, segment_idx: usize, joint: usize) -> Result<(), TrajectoryReject> {
        let order = if !(self.h_s.is_finite() && self.h_s > 0.0) {
            Some(0)
        } else {
            (0..4).find(|&order| {
                self.derivative_tau(order)
                    .iter()
                    .any(|coefficient| !coefficient.is_finite())
            })
        };
        match order {
            None => Ok(()),
            Some(order) => Err(TrajectoryReject::CurveNotFinite {
                point: segment_idx,
                joint,
                quantity: [
                    Quantity::Position,
                    Quantity::Velocity,
                    Quantity::Acceleration,
                    Quantity::Jerk,
                ][order],
                location: Location::AtPoint,
            }),
        }
    }

    /// Coefficients in `tau` of the `order`-th time derivative, times `h^order`.
    fn derivative_tau(&self, order: usize) -> [f64; 6] {
        let mut c = self.b;
        for _ in 0..order {
            for k in 0..5 {
                c[k] = c[k + 1] * (k + 1) as f64;
            }
            c[5] = 0.0;
        }
        c
    }

    /// The `order`-th time derivative at `tau`.
    fn eval(&self, order: usize, tau: f64) -> f64 {
        let c = self.derivative_tau(order);
        horner(&c, tau) / self.h_s.powi(order as i32)
    }
}

fn horner(c: &[f64; 6], tau: f64) -> f64 {
    ((((c[5] * tau + c[4]) * tau + c[3]) * tau + c[2]) * tau + c[1]) * tau + c[0]
}

/// A joint-space spline trajectory with a fixed capacity of points.
#[derive(Clone, Debug)]
pub struct JointSpline {
    n_joints: usize,
    capacity: usize,
    n_points: usize,
    /// Knot times, `capacity` entries.
    t_s: Vec<f64>,
    /// Knot positions, velocities and accelerations, `capacity * n_joints` entries each, point
    /// major (`[point * n_joints + joint]`).
    q_rad: Vec<f64>,
    qd_rad_s: Vec<f64>,
    qdd_rad_s2: Vec<f64>,
    /// Scratch for the tridiagonal solve, `capacity` entries each.
    scratch_c: Vec<f64>,
    scratch_d: Vec<f64>,
}

impl JointSpline {
    /// An empty spline for up to `max_points` knots (at least 1) of `n_joints` joints (at most
    /// [`MAX_JOINTS`]; larger values are clamped). This is the only allocation.
    pub fn with_capacity(max_points: usize, n_joints: usize) -> JointSpline {
        let capacity = max_points.max(1);
        let n_joints = n_joints.min(MAX_JOINTS);
        let n_values = capacity * n_joints;
        JointSpline {
            n_joints,
            capacity,
            n_points: 0,
            t_s: vec![0.0; capacity],
            q_rad: vec![0.0; n_values],
            qd_rad_s: vec![0.0; n_values],
            qdd_rad_s2: vec![0.0; n_values],
            scratch_c: vec![0.0; capacity],
            scratch_d: vec![0.0; capacity],
        }
    }

    /// Joint count.
    pub fn n_joints(&self) -> usize {
        self.n_joints
    }

    /// Largest number of points.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Number of points (0 when empty).
    pub fn n_points(&self) -> usize {
        self.n_points
    }

    /// Whether the spline holds no trajectory (new, cleared, or after a rejection).
    pub fn is_empty(&self) -> bool {
        self.n_points == 0
    }

    /// Forgets the trajectory (no allocation).
    pub fn clear(&mut self) {
        self.n_points = 0;
    }

    /// Time of the first point (s); 0 when empty.
    pub fn start_t_s(&self) -> f64 {
        if self.n_points == 0 { 0.0 } else { self.t_s[0] }
    }

    /// Time of the last point (s); 0 when empty.
    pub fn end_t_s(&self) -> f64 {
        if self.n_points == 0 {
            0.0
        } else {
            self.t_s[self.n_points - 1]
        }
    }

    /// `end_t_s - start_t_s` (s).
    pub fn duration_s(&self) -> f64 {
        self.end_t_s() - self.start_t_s()
    }

    /// Rebuilds the spline from `knots` in place, without allocating. On error the spline is
    /// left empty. See the module documentation for the checks and their order.
    pub fn fill(
        &mut self,
        knots: &[Knot],
        limits: &Limits,
        options: &FillOptions,
        start: &Start,
    ) -> Result<(), TrajectoryReject> {
        self.n_points = 0;
        self.check_knots(knots, options)?;
        let start_state = self.check_start(knots, limits, start)?;
        self.build(knots, options.interpolation, start_state.as_ref());
        if let Err(reject) = self.check_limits(limits) {
            self.n_points = 0;
            return Err(reject);
        }
        Ok(())
    }

    /// Builds a trajectory that takes over from `current` at `timing.at_t_s` (in `current`'s
    /// time) with a C2 junction: the first knot of `knots` must lie within
    /// [`Limits::start_tolerance_rad`] of `current`'s position at that instant and is replaced
    /// by `current`'s exact position, velocity and acceleration there. The junction must be at
    /// least one cycle after `timing.now_t_s`.
    ///
    /// The caller switches from `current` to `self` when `current`'s clock reaches
    /// `timing.at_t_s`, continuing at `self`'s [`Self::start_t_s`]. `current` is not touched.
    pub fn splice(
        &mut self,
        current: &JointSpline,
        timing: SpliceTiming,
        knots: &[Knot],
        limits: &Limits,
        options: &FillOptions,
    ) -> Result<(), TrajectoryReject> {
        self.n_points = 0;
        let earliest_t_s = timing.now_t_s + timing.cycle_s;
        if !(timing.at_t_s >= earliest_t_s && earliest_t_s.is_finite() && timing.cycle_s > 0.0) {
            return Err(TrajectoryReject::SpliceTooSoon {
                at_t_s: timing.at_t_s,
                earliest_t_s,
            });
        }
        let mut state = ReferenceSample::ZERO;
        current.evaluate(timing.at_t_s, &mut state);
        self.fill(knots, limits, options, &Start::State(state))
    }

    /// Builds a stop from `state`: one minimum-jerk segment from `(q, qd, qdd)` to rest at
    /// `q_stop = q + qd T / 2 + qdd T² / 12` (the quartic with zero snap rate, i.e. the
    /// minimum-jerk profile with a free end position), from time 0 to `T`. `T` is the shortest
    /// duration, at least `min_duration_s`, for which the stop keeps every joint's acceleration
    /// within `max(qdd_max, |qdd|)` and jerk within `jerk_max` (position and velocity limits
    /// are not imposed: a stop must always be possible). Returns `T` (s).
    ///
    /// Non-finite state values are rejected (the spline is then empty).
    pub fn fill_stop(
        &mut self,
        state: &ReferenceSample,
        limits: &Limits,
        min_duration_s: f64,
    ) -> Result<f64, TrajectoryReject> {
        self.n_points = 0;
        let n = self.n_joints;
        for joint in 0..n {
            for (quantity, value) in [
                (Quantity::Position, state.q_rad[joint]),
                (Quantity::Velocity, state.qd_rad_s[joint]),
                (Quantity::Acceleration, state.qdd_rad_s2[joint]),
            ] {
                if !value.is_finite() {
                    return Err(TrajectoryReject::NotFinite {
                        point: 0,
                        joint: Some(joint),
                        quantity,
                    });
                }
            }
        }
        if self.capacity < 2 {
            return Err(TrajectoryReject::TooManyPoints {
                n_points: 2,
                capacity: self.capacity,
            });
        }
        let min_duration_s = if min_duration_s.is_finite() && min_duration_s > 0.0 {
            min_duration_s
        } else {
            1e-3
        };
        // First guess from the closed form with zero initial acceleration: peak |qdd| is
        // 1.5 |qd| / T and peak |jerk| 6 |qd| / T²; then lengthen until the check passes.
        let mut duration_s = min_duration_s;
        for joint in 0..n {
            let qd = state.qd_rad_s[joint].abs();
            let qdd = state.qdd_rad_s2[joint].abs();
            let qdd_max = limits.qdd_max_rad_s2[joint];
            let jerk_max = limits.jerk_max_rad_s3[joint];
            if qdd_max.is_finite() && qdd_max > 0.0 {
                duration_s = duration_s.max(1.5 * qd / qdd_max);
            }
            if jerk_max.is_finite() && jerk_max > 0.0 {
                duration_s = duration_s.max((6.0 * qd / jerk_max).sqrt());
                duration_s = duration_s.max(4.0 * qdd / jerk_max);
            }
        }
        for _ in 0..200 {
            self.build_stop(state, duration_s);
            if self.stop_within_limits(state, limits) {
                break;
            }
            duration_s *= 1.1;
        }
        // The stop itself must be finite everywhere (a huge state or duration can overflow).
        for joint in 0..n {
            let segment = self.segment(0, joint);
            let verdict = segment.check_finite(0, joint).and_then(|()| {
                for (order, quantity) in [
                    (0, Quantity::Position),
                    (1, Quantity::Velocity),
                    (2, Quantity::Acceleration),
                    (3, Quantity::Jerk),
                ] {
                    let (tau, value) = extreme(&segment, order, Extreme::MaxAbs);
                    if !value.is_finite() {
                        return Err(TrajectoryReject::CurveNotFinite {
                            point: 0,
                            joint,
                            quantity,
                            location: Location::AfterPoint {
                                t_s: tau * duration_s,
                            },
                        });
                    }
                }
                Ok(())
            });
            if let Err(reject) = verdict {
                self.n_points = 0;
                return Err(reject);
            }
        }
        Ok(duration_s)
    }

    fn build_stop(&mut self, state: &ReferenceSample, duration_s: f64) {
        let n = self.n_joints;
        self.t_s[0] = 0.0;
        self.t_s[1] = duration_s;
        for joint in 0..n {
            let (q, qd, qdd) = (
                state.q_rad[joint],
                state.qd_rad_s[joint],
                state.qdd_rad_s2[joint],
            );
            self.q_rad[joint] = q;
            self.qd_rad_s[joint] = qd;
            self.qdd_rad_s2[joint] = qdd;
            self.q_rad[n + joint] =
                q + qd * duration_s / 2.0 + qdd * duration_s * duration_s / 12.0;
            self.qd_rad_s[n + joint] = 0.0;
            self.qdd_rad_s2[n + joint] = 0.0;
        }
        self.n_points = 2;
    }

    fn stop_within_limits(&self, state: &ReferenceSample, limits: &Limits) -> bool {
        for joint in 0..self.n_joints {
            let segment = self.segment(0, joint);
            let qdd_max = limits.qdd_max_rad_s2[joint].max(state.qdd_rad_s2[joint].abs());
            let jerk_max = limits.jerk_max_rad_s3[joint];
            for (order, limit) in [(2, qdd_max), (3, jerk_max)] {
                if limit.is_finite() {
                    let (_, value) = extreme(&segment, order, Extreme::MaxAbs);
                    // A relative slack so that an initial acceleration at the limit passes.
                    if value.abs() > limit * (1.0 + 1e-9) {
                        return false;
                    }
                }
            }
        }
        true
    }

    /// The reference at `t_s` (in this spline's time), without allocation: binary search for
    /// the segment, then its quintic. Before the start it holds the first point, after the end
    /// the last one (zero velocity and acceleration); an empty spline gives all zeros, a NaN
    /// time the first point.
    pub fn sample(&self, t_s: f64, out: &mut ReferenceSample) {
        *out = ReferenceSample::ZERO;
        if self.n_points == 0 {
            return;
        }
        let n = self.n_joints;
        let last = self.n_points - 1;
        let hold_point = if t_s.is_nan() || t_s < self.t_s[0] || self.n_points == 1 {
            Some(0)
        } else if t_s > self.t_s[last] {
            Some(last)
        } else {
            None
        };
        match hold_point {
            Some(point) => {
                out.q_rad[..n].copy_from_slice(&self.q_rad[point * n..(point + 1) * n]);
            }
            None => self.evaluate(t_s, out),
        }
    }

    /// The full state at `t_s` clamped into the spline's time range (velocities and
    /// accelerations included at the ends, unlike [`Self::sample`]'s hold).
    fn evaluate(&self, t_s: f64, out: &mut ReferenceSample) {
        *out = ReferenceSample::ZERO;
        if self.n_points == 0 {
            return;
        }
        let n = self.n_joints;
        if self.n_points == 1 || t_s.is_nan() {
            out.q_rad[..n].copy_from_slice(&self.q_rad[..n]);
            return;
        }
        let last = self.n_points - 1;
        if t_s >= self.t_s[last] {
            let values = last * n..(last + 1) * n;
            out.q_rad[..n].copy_from_slice(&self.q_rad[values.clone()]);
            out.qd_rad_s[..n].copy_from_slice(&self.qd_rad_s[values.clone()]);
            out.qdd_rad_s2[..n].copy_from_slice(&self.qdd_rad_s2[values]);
            return;
        }
        let t_s = t_s.max(self.t_s[0]);
        // First knot strictly after t, minus one: the segment containing t.
        let after = self.t_s[..self.n_points].partition_point(|&knot_t_s| knot_t_s <= t_s);
        let segment_idx = after.saturating_sub(1).min(last - 1);
        let tau = ((t_s - self.t_s[segment_idx])
            / (self.t_s[segment_idx + 1] - self.t_s[segment_idx]))
            .clamp(0.0, 1.0);
        for joint in 0..n {
            let segment = self.segment(segment_idx, joint);
            out.q_rad[joint] = segment.eval(0, tau);
            out.qd_rad_s[joint] = segment.eval(1, tau);
            out.qdd_rad_s2[joint] = segment.eval(2, tau);
        }
    }

    /// The state at the end of the spline, velocities and accelerations included (what a
    /// queued trajectory starts from).
    pub fn end_state(&self) -> ReferenceSample {
        let mut out = ReferenceSample::ZERO;
        self.evaluate(self.end_t_s(), &mut out);
        out
    }

    fn segment(&self, segment_idx: usize, joint: usize) -> Segment {
        let n = self.n_joints;
        let (i0, i1) = (segment_idx * n + joint, (segment_idx + 1) * n + joint);
        Segment::hermite(
            self.q_rad[i0],
            self.qd_rad_s[i0],
            self.qdd_rad_s2[i0],
            self.q_rad[i1],
            self.qd_rad_s[i1],
            self.qdd_rad_s2[i1],
            self.t_s[segment_idx + 1] - self.t_s[segment_idx],
        )
    }

    fn check_knots(&self, knots: &[Knot], options: &FillOptions) -> Result<(), TrajectoryReject> {
        if knots.is_empty() {
            return Err(TrajectoryReject::Empty);
        }
        if knots.len() > self.capacity {
            return Err(TrajectoryReject::TooManyPoints {
                n_points: knots.len(),
                capacity: self.capacity,
            });
        }
        if options.knot_joints != self.n_joints {
            return Err(TrajectoryReject::JointCount {
                found: options.knot_joints,
                expected: self.n_joints,
            });
        }
        let n = self.n_joints;
        for (point, knot) in knots.iter().enumerate() {
            if !knot.t_s.is_finite() {
                return Err(TrajectoryReject::NotFinite {
                    point,
                    joint: None,
                    quantity: Quantity::Time,
                });
            }
            if knot.t_s.abs() > MAX_KNOT_TIME_S {
                return Err(TrajectoryReject::TimeOutOfRange {
                    point,
                    t_s: knot.t_s,
                    limit_s: MAX_KNOT_TIME_S,
                });
            }
            for (quantity, values) in [
                (Quantity::Position, Some(&knot.q_rad)),
                (Quantity::Velocity, knot.qd_rad_s.as_ref()),
                (Quantity::Acceleration, knot.qdd_rad_s2.as_ref()),
            ] {
                if let Some(values) = values
                    && let Some(joint) = values[..n].iter().position(|value| !value.is_finite())
                {
                    return Err(TrajectoryReject::NotFinite {
                        point,
                        joint: Some(joint),
                        quantity,
                    });
                }
            }
            if point > 0 && knot.t_s <= knots[point - 1].t_s {
                return Err(TrajectoryReject::TimeNotIncreasing {
                    point,
                    t_s: knot.t_s,
                    previous_t_s: knots[point - 1].t_s,
                });
            }
        }
        Ok(())
    }

    fn check_start(
        &self,
        knots: &[Knot],
        limits: &Limits,
        start: &Start,
    ) -> Result<Option<ReferenceSample>, TrajectoryReject> {
        let state = match *start {
            Start::Unchecked => return Ok(None),
            Start::AtRest { q_rad } => {
                let mut state = ReferenceSample::ZERO;
                state.q_rad = q_rad;
                state
            }
            Start::State(state) => state,
        };
        let tolerance_rad = limits.start_tolerance_rad;
        for joint in 0..self.n_joints {
            let (q_first_rad, q_current_rad) = (knots[0].q_rad[joint], state.q_rad[joint]);
            let distance_rad = (q_first_rad - q_current_rad).abs();
            // False for a NaN current position or tolerance too, which are then refused.
            let within_tolerance = distance_rad <= tolerance_rad;
            if !within_tolerance
                || !state.qd_rad_s[joint].is_finite()
                || !state.qdd_rad_s2[joint].is_finite()
            {
                return Err(TrajectoryReject::StartTooFar {
                    joint,
                    q_first_rad,
                    q_current_rad,
                    tolerance_rad,
                });
            }
        }
        Ok(Some(state))
    }

    /// Stores the knots and computes every knot's velocity and acceleration.
    fn build(
        &mut self,
        knots: &[Knot],
        interpolation: Interpolation,
        start_state: Option<&ReferenceSample>,
    ) {
        let n = self.n_joints;
        let n_points = knots.len();
        for (point, knot) in knots.iter().enumerate() {
            self.t_s[point] = knot.t_s;
            let values = point * n..(point + 1) * n;
            self.q_rad[values.clone()].copy_from_slice(&knot.q_rad[..n]);
            if point == 0
                && let Some(state) = start_state
            {
                self.q_rad[values].copy_from_slice(&state.q_rad[..n]);
            }
        }
        self.n_points = n_points;
        for joint in 0..n {
            match interpolation {
                Interpolation::CubicNatural | Interpolation::CubicAtRest => {
                    let at_rest = interpolation == Interpolation::CubicAtRest;
                    let start_velocity = match start_state {
                        Some(state) => Some(state.qd_rad_s[joint]),
                        None if at_rest => Some(0.0),
                        None => None,
                    };
                    let end_velocity = if at_rest { Some(0.0) } else { None };
                    self.solve_cubic(joint, start_velocity, end_velocity);
                }
                Interpolation::Quintic => self.estimate_quintic(knots, joint),
            }
            if let Some(state) = start_state {
                self.qd_rad_s[joint] = state.qd_rad_s[joint];
                self.qdd_rad_s2[joint] = state.qdd_rad_s2[joint];
            }
        }
    }

    /// C2 cubic spline of one joint: solves for the knot accelerations (Thomas algorithm on the
    /// tridiagonal system) and derives the knot velocities. `None` ends are natural.
    fn solve_cubic(
        &mut self,
        joint: usize,
        start_velocity: Option<f64>,
        end_velocity: Option<f64>,
    ) {
        let n = self.n_joints;
        let n_points = self.n_points;
        let at = |point: usize| point * n + joint;
        if n_points == 1 {
            self.qd_rad_s[at(0)] = 0.0;
            self.qdd_rad_s2[at(0)] = 0.0;
            return;
        }
        let h = |spline: &JointSpline, i: usize| spline.t_s[i + 1] - spline.t_s[i];
        let slope = |spline: &JointSpline, i: usize| {
            (spline.q_rad[at(i + 1)] - spline.q_rad[at(i)]) / h(spline, i)
        };
        // Row i: sub[i] M[i-1] + diag[i] M[i] + sup[i] M[i+1] = rhs[i]; forward sweep keeps
        // c'[i] in scratch_c and d'[i] in scratch_d.
        let last = n_points - 1;
        for i in 0..n_points {
            let (sub, diag, sup, rhs) = if i == 0 {
                match start_velocity {
                    Some(v0) => {
                        let h0 = h(self, 0);
                        (0.0, 2.0 * h0, h0, 6.0 * (slope(self, 0) - v0))
                    }
                    None => (0.0, 1.0, 0.0, 0.0),
                }
            } else if i == last {
                match end_velocity {
                    Some(vn) => {
                        let hl = h(self, last - 1);
                        (hl, 2.0 * hl, 0.0, 6.0 * (vn - slope(self, last - 1)))
                    }
                    None => (0.0, 1.0, 0.0, 0.0),
                }
            } else {
                let (h_prev, h_next) = (h(self, i - 1), h(self, i));
                (
                    h_prev,
                    2.0 * (h_prev + h_next),
                    h_next,
                    6.0 * (slope(self, i) - slope(self, i - 1)),
                )
            };
            if i == 0 {
                self.scratch_c[0] = sup / diag;
                self.scratch_d[0] = rhs / diag;
            } else {
                let denominator = diag - sub * self.scratch_c[i - 1];
                self.scratch_c[i] = sup / denominator;
                self.scratch_d[i] = (rhs - sub * self.scratch_d[i - 1]) / denominator;
            }
        }
        self.qdd_rad_s2[at(last)] = self.scratch_d[last];
        for i in (0..last).rev() {
            self.qdd_rad_s2[at(i)] =
                self.scratch_d[i] - self.scratch_c[i] * self.qdd_rad_s2[at(i + 1)];
        }
        for i in 0..last {
            let (m0, m1) = (self.qdd_rad_s2[at(i)], self.qdd_rad_s2[at(i + 1)]);
            self.qd_rad_s[at(i)] = slope(self, i) - h(self, i) * (2.0 * m0 + m1) / 6.0;
        }
        let (m0, m1) = (self.qdd_rad_s2[at(last - 1)], self.qdd_rad_s2[at(last)]);
        self.qd_rad_s[at(last)] = slope(self, last - 1) + h(self, last - 1) * (m0 + 2.0 * m1) / 6.0;
    }

    /// Knot velocities and accelerations of one joint for the quintic: given values, else
    /// three-point estimates inside and zero at both ends.
    fn estimate_quintic(&mut self, knots: &[Knot], joint: usize) {
        let n = self.n_joints;
        let n_points = self.n_points;
        let at = |point: usize| point * n + joint;
        let last = n_points - 1;
        for point in 0..n_points {
            self.qd_rad_s[at(point)] = match knots[point].qd_rad_s {
                Some(qd) => qd[joint],
                None if point == 0 || point == last => 0.0,
                None => {
                    // Weighted mean of the neighbouring secants: exact for a parabola.
                    let h_prev = self.t_s[point] - self.t_s[point - 1];
                    let h_next = self.t_s[point + 1] - self.t_s[point];
                    let s_prev = (self.q_rad[at(point)] - self.q_rad[at(point - 1)]) / h_prev;
                    let s_next = (self.q_rad[at(point + 1)] - self.q_rad[at(point)]) / h_next;
                    (h_next * s_prev + h_prev * s_next) / (h_prev + h_next)
                }
            };
        }
        for point in 0..n_points {
            self.qdd_rad_s2[at(point)] = match knots[point].qdd_rad_s2 {
                Some(qdd) => qdd[joint],
                None if point == 0 || point == last => 0.0,
                None => {
                    let span_s = self.t_s[point + 1] - self.t_s[point - 1];
                    (self.qd_rad_s[at(point + 1)] - self.qd_rad_s[at(point - 1)]) / span_s
                }
            };
        }
    }

    /// The dense limit check over every segment (see the module documentation).
    fn check_limits(&self, limits: &Limits) -> Result<(), TrajectoryReject> {
        let n = self.n_joints;
        if self.n_points == 1 {
            for joint in 0..n {
                let q = self.q_rad[joint];
                check_position(q, 0, joint, limits, Location::AtPoint)?;
            }
            return Ok(());
        }
        for segment_idx in 0..self.n_points - 1 {
            for joint in 0..n {
                let segment = self.segment(segment_idx, joint);
                check_segment(&segment, segment_idx, joint, self.t_s[segment_idx], limits)?;
            }
        }
        Ok(())
    }
}

/// The dense check of one segment of one joint (starting at point `segment_idx`, time
/// `t0_s`): coefficients and every quantity finite, then the limits.
fn check_segment(
    segment: &Segment,
    segment_idx: usize,
    joint: usize,
    t0_s: f64,
    limits: &Limits,
) -> Result<(), TrajectoryReject> {
    segment.check_finite(segment_idx, joint)?;
    let locate = |tau: f64| -> (usize, Location) {
        if tau <= 0.0 {
            (segment_idx, Location::AtPoint)
        } else if tau >= 1.0 {
            (segment_idx + 1, Location::AtPoint)
        } else {
            let t_s = t0_s + tau * segment.h_s;
            (segment_idx, Location::AfterPoint { t_s })
        }
    };
    // Every quantity must be finite on the whole segment, limited or not (a
    // comparison with a NaN is false: it would pass every limit).
    for (order, quantity) in [
        (0, Quantity::Position),
        (1, Quantity::Velocity),
        (2, Quantity::Acceleration),
        (3, Quantity::Jerk),
    ] {
        let (tau, value) = extreme(segment, order, Extreme::MaxAbs);
        if !value.is_finite() {
            let (point, location) = locate(tau);
            return Err(TrajectoryReject::CurveNotFinite {
                point,
                joint,
                quantity,
                location,
            });
        }
    }
    // Position: both bounds.
    let (tau_min, value_min) = extreme(segment, 0, Extreme::Min);
    if value_min < limits.q_min_rad[joint] {
        let (point, location) = locate(tau_min);
        return Err(TrajectoryReject::BelowLimit {
            point,
            joint,
            quantity: Quantity::Position,
            value: value_min,
            limit: limits.q_min_rad[joint],
            location,
        });
    }
    let (tau_max, value_max) = extreme(segment, 0, Extreme::Max);
    if value_max > limits.q_max_rad[joint] {
        let (point, location) = locate(tau_max);
        return Err(TrajectoryReject::AboveLimit {
            point,
            joint,
            quantity: Quantity::Position,
            value: value_max,
            limit: limits.q_max_rad[joint],
            location,
        });
    }
    for (order, quantity, limit) in [
        (1, Quantity::Velocity, limits.qd_max_rad_s[joint]),
        (2, Quantity::Acceleration, limits.qdd_max_rad_s2[joint]),
        (3, Quantity::Jerk, limits.jerk_max_rad_s3[joint]),
    ] {
        if !limit.is_finite() {
            continue;
        }
        let (tau, value) = extreme(segment, order, Extreme::MaxAbs);
        if value.abs() > limit {
            let (point, location) = locate(tau);
            return Err(TrajectoryReject::AboveLimit {
                point,
                joint,
                quantity,
                value,
                limit,
                location,
            });
        }
    }
    Ok(())
}

/// One cubic Hermite segment of one joint, from `(q0, qd0)` at `t0_s` to `(q1, qd1)` at
/// `t0_s + h_s`: the curve a setpoint stream plays between two setpoints
/// (`q(s) = h00 q0 + h10 h qd0 + h01 q1 + h11 h qd1`, `s = (t - t0) / h`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CubicHermite {
    /// Start time (s; only for messages).
    pub t0_s: f64,
    /// Duration (s).
    pub h_s: f64,
    /// Start position (rad).
    pub q0_rad: f64,
    /// Start velocity (rad/s).
    pub qd0_rad_s: f64,
    /// End position (rad).
    pub q1_rad: f64,
    /// End velocity (rad/s).
    pub qd1_rad_s: f64,
}

/// Checks a [`CubicHermite`] exactly as [`JointSpline::fill`] checks each of its segments:
/// duration finite and > 0, coefficients and position to jerk finite on the whole curve, then
/// `limits` (position, velocity, acceleration, jerk) at the curve's extremes. A rejection
/// names `point` (the segment's start) and `joint`. Allocates nothing.
pub fn check_cubic_hermite(
    curve: &CubicHermite,
    point: usize,
    joint: usize,
    limits: &Limits,
) -> Result<(), TrajectoryReject> {
    let (v0h, v1h) = (curve.qd0_rad_s * curve.h_s, curve.qd1_rad_s * curve.h_s);
    let delta = curve.q1_rad - curve.q0_rad;
    let segment = Segment {
        b: [
            curve.q0_rad,
            v0h,
            3.0 * delta - 2.0 * v0h - v1h,
            -2.0 * delta + v0h + v1h,
            0.0,
            0.0,
        ],
        h_s: curve.h_s,
    };
    check_segment(&segment, point, joint, curve.t0_s, limits)
}

fn check_position(
    q: f64,
    point: usize,
    joint: usize,
    limits: &Limits,
    location: Location,
) -> Result<(), TrajectoryReject> {
    if q < limits.q_min_rad[joint] {
        return Err(TrajectoryReject::BelowLimit {
            point,
            joint,
            quantity: Quantity::Position,
            value: q,
            limit: limits.q_min_rad[joint],
            location,
        });
    }
    if q > limits.q_max_rad[joint] {
        return Err(TrajectoryReject::AboveLimit {
            point,
            joint,
            quantity: Quantity::Position,
            value: q,
            limit: limits.q_max_rad[joint],
            location,
        });
    }
    Ok(())
}

/// Which extreme [`extreme`] looks for.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Extreme {
    /// The smallest value.
    Min,
    /// The largest value.
    Max,
    /// The value of largest magnitude (signed).
    MaxAbs,
}

/// The extreme of the `order`-th time derivative on a segment. Candidates are both ends, the
/// grid points and the roots of the next derivative, bracketed on a grid at least
/// [`DENSE_CHECK_RATE_HZ`] fine (and [`DENSE_CHECK_MIN_CELLS`] cells) and refined by bisection
/// to machine precision. Returns `(tau, value)`.
fn extreme(segment: &Segment, order: usize, kind: Extreme) -> (f64, f64) {
    let value_at = |tau: f64| segment.eval(order, tau);
    let slope_c = segment.derivative_tau(order + 1);
    let slope_at = |tau: f64| horner(&slope_c, tau);
    // A non-finite value is the worst of all (NaN would otherwise never be picked).
    let score = |value: f64| {
        if !value.is_finite() {
            return f64::INFINITY;
        }
        match kind {
            Extreme::Min => -value,
            Extreme::Max => value,
            Extreme::MaxAbs => value.abs(),
        }
    };
    let mut best = (0.0, value_at(0.0));
    let consider = |tau: f64, best: &mut (f64, f64)| {
        let value = value_at(tau);
        // Ties within rounding keep the earlier instant, so symmetric peaks report the first.
        let best_score = score(best.1);
        if score(value) > best_score + 1e-12 * best_score.abs() {
            *best = (tau, value);
        }
    };
    let n_cells = ((segment.h_s * DENSE_CHECK_RATE_HZ).ceil() as usize)
        .clamp(DENSE_CHECK_MIN_CELLS, DENSE_CHECK_MAX_CELLS);
    let cell = 1.0 / n_cells as f64;
    let mut tau_left = 0.0;
    let mut slope_left = slope_at(0.0);
    for cell_idx in 1..=n_cells {
        let tau_right = if cell_idx == n_cells {
            1.0
        } else {
            cell_idx as f64 * cell
        };
        let slope_right = slope_at(tau_right);
        consider(tau_right, &mut best);
        if slope_left * slope_right < 0.0 {
            let (mut lo, mut hi, mut slope_lo) = (tau_left, tau_right, slope_left);
            for _ in 0..60 {
                let mid = 0.5 * (lo + hi);
                let slope_mid = slope_at(mid);
                if slope_mid * slope_lo > 0.0 {
                    lo = mid;
                    slope_lo = slope_mid;
                } else {
                    hi = mid;
                }
            }
            consider(0.5 * (lo + hi), &mut best);
        }
        tau_left = tau_right;
        slope_left = slope_right;
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    fn joints(values: &[f64]) -> JointArray {
        let mut array = [0.0; MAX_JOINTS];
        array[..values.len()].copy_from_slice(values);
        array
    }

    fn options(interpolation: Interpolation, knot_joints: usize) -> FillOptions {
        FillOptions {
            interpolation,
            knot_joints,
        }
    }

    fn filled(knots: &[Knot], n_joints: usize, interpolation: Interpolation) -> JointSpline {
        let mut spline = JointSpline::with_capacity(64, n_joints);
        let result = spline.fill(
            knots,
            &Limits::UNLIMITED,
            &options(interpolation, n_joints),
            &Start::Unchecked,
        );
        assert_eq!(result, Ok(()));
        spline
    }

    #[test]
    fn hermite_segment_matches_its_ends() {
        let segment = Segment::hermite(0.3, -1.2, 4.0, 1.1, 0.7, -2.5, 0.25);
        let ends = [
            (segment.eval(0, 0.0), 0.3),
            (segment.eval(1, 0.0), -1.2),
            (segment.eval(2, 0.0), 4.0),
            (segment.eval(0, 1.0), 1.1),
            (segment.eval(1, 1.0), 0.7),
            (segment.eval(2, 1.0), -2.5),
        ];
        for (got, want) in ends {
            assert!((got - want).abs() < 1e-9, "{got} vs {want}");
        }
    }

    #[test]
    fn numbers_print_with_five_significant_digits() {
        let cases = [
            (3.2, "3.2"),
            (2.0, "2.0"),
            (-2.0, "-2.0"),
            (0.000123456, "0.00012346"),
            (1234.5678, "1234.6"),
            (3.214_356_789, "3.2144"),
            (0.0, "0.0"),
            (100.0, "100.0"),
        ];
        for (value, text) in cases {
            assert_eq!(Num(value).to_string(), text);
        }
    }

    #[test]
    fn cubic_through_knots_is_c2_and_at_rest() {
        let knots = [
            Knot::new(0.0, joints(&[0.0])),
            Knot::new(0.5, joints(&[0.4])),
            Knot::new(1.2, joints(&[-0.2])),
            Knot::new(2.0, joints(&[0.1])),
        ];
        let spline = filled(&knots, 1, Interpolation::CubicAtRest);
        let mut sample = ReferenceSample::ZERO;
        for knot in &knots {
            spline.sample(knot.t_s, &mut sample);
            assert!((sample.q_rad[0] - knot.q_rad[0]).abs() < 1e-12);
        }
        spline.sample(0.0, &mut sample);
        assert!(sample.qd_rad_s[0].abs() < 1e-12);
        spline.sample(2.0, &mut sample);
        assert!(sample.qd_rad_s[0].abs() < 1e-12);
        // Continuity of q, qd, qdd across the inner knots.
        let (mut left, mut right) = (ReferenceSample::ZERO, ReferenceSample::ZERO);
        for t_s in [0.5, 1.2] {
            spline.sample(t_s - 1e-9, &mut left);
            spline.sample(t_s + 1e-9, &mut right);
            assert!((left.q_rad[0] - right.q_rad[0]).abs() < 1e-7);
            assert!((left.qd_rad_s[0] - right.qd_rad_s[0]).abs() < 1e-6);
            assert!((left.qdd_rad_s2[0] - right.qdd_rad_s2[0]).abs() < 1e-5);
        }
    }

    #[test]
    fn natural_cubic_reproduces_a_line() {
        let knots = [
            Knot::new(0.0, joints(&[1.0, 0.0])),
            Knot::new(1.0, joints(&[2.0, -1.0])),
            Knot::new(3.0, joints(&[4.0, -3.0])),
        ];
        let spline = filled(&knots, 2, Interpolation::CubicNatural);
        let mut sample = ReferenceSample::ZERO;
        spline.sample(2.2, &mut sample);
        assert!((sample.q_rad[0] - 3.2).abs() < 1e-12);
        assert!((sample.q_rad[1] + 2.2).abs() < 1e-12);
        assert!((sample.qd_rad_s[0] - 1.0).abs() < 1e-12);
        assert!(sample.qdd_rad_s2[0].abs() < 1e-12);
    }

    #[test]
    fn quintic_with_given_derivatives_reproduces_a_quintic() {
        // q(t) = t^5 - 2 t^3 + t, sampled with exact qd and qdd: reproduced exactly.
        let q = |t: f64| t.powi(5) - 2.0 * t.powi(3) + t;
        let qd = |t: f64| 5.0 * t.powi(4) - 6.0 * t * t + 1.0;
        let qdd = |t: f64| 20.0 * t.powi(3) - 12.0 * t;
        let knots: Vec<Knot> = [0.0, 0.4, 1.0, 1.5]
            .iter()
            .map(|&t| Knot {
                t_s: t,
                q_rad: joints(&[q(t)]),
                qd_rad_s: Some(joints(&[qd(t)])),
                qdd_rad_s2: Some(joints(&[qdd(t)])),
            })
            .collect();
        let spline = filled(&knots, 1, Interpolation::Quintic);
        let mut sample = ReferenceSample::ZERO;
        for t in [0.1, 0.77, 1.23, 1.49] {
            spline.sample(t, &mut sample);
            assert!((sample.q_rad[0] - q(t)).abs() < 1e-12);
            assert!((sample.qd_rad_s[0] - qd(t)).abs() < 1e-11);
            assert!((sample.qdd_rad_s2[0] - qdd(t)).abs() < 1e-10);
        }
    }

    #[test]
    fn holds_before_and_after() {
        let knots = [
            Knot::new(1.0, joints(&[0.5])),
            Knot::with_velocity(2.0, joints(&[1.5]), joints(&[0.3])),
        ];
        let spline = filled(&knots, 1, Interpolation::Quintic);
        let mut sample = ReferenceSample::ZERO;
        spline.sample(0.0, &mut sample);
        assert_eq!((sample.q_rad[0], sample.qd_rad_s[0]), (0.5, 0.0));
        spline.sample(9.0, &mut sample);
        assert_eq!(
            (sample.q_rad[0], sample.qd_rad_s[0], sample.qdd_rad_s2[0]),
            (1.5, 0.0, 0.0)
        );
        spline.sample(f64::NAN, &mut sample);
        assert_eq!(sample.q_rad[0], 0.5);
        assert_eq!(spline.duration_s(), 1.0);
    }

    const NAMES: [&str; 2] = ["shoulder", "elbow"];

    /// Fills a 2-joint spline of capacity `capacity` and returns the named rejection text.
    fn reject_text(
        knots: &[Knot],
        capacity: usize,
        limits: &Limits,
        fill_options: FillOptions,
        start: Start,
    ) -> String {
        let mut spline = JointSpline::with_capacity(capacity, 2);
        match spline.fill(knots, limits, &fill_options, &start) {
            Ok(()) => panic!("accepted: {knots:?}"),
            Err(reject) => {
                assert!(spline.is_empty(), "a rejected fill leaves the spline empty");
                reject.named(&NAMES).to_string()
            }
        }
    }

    /// Soft limits as the daemon sets them (position and velocity; acceleration and jerk
    /// unlimited, the defaults of a joint).
    fn daemon_limits() -> Limits {
        let mut limits = Limits::UNLIMITED;
        limits.q_min_rad[..2].copy_from_slice(&[-3.0, -3.0]);
        limits.q_max_rad[..2].copy_from_slice(&[3.0, 3.0]);
        limits.qd_max_rad_s[..2].copy_from_slice(&[2.0, 2.0]);
        limits
    }

    /// Finite knots whose curve overflows: every number and every knot value passes the
    /// limits, and main accepted them (a NaN compares false with every limit). The RT loop
    /// then sampled NaN references.
    #[test]
    fn finite_knots_with_an_overflowing_curve_are_refused() {
        let at_rest = Start::AtRest {
            q_rad: joints(&[0.0, 0.0]),
        };
        // A huge but finite knot acceleration: a h^2 overflows, the quintic's coefficients
        // are inf - inf = NaN inside both segments, finite at the knots.
        let mut huge_qdd = [
            Knot::new(0.0, joints(&[0.0, 0.0])),
            Knot::new(1.0, joints(&[0.1, 0.0])),
            Knot::new(2.0, joints(&[0.2, 0.0])),
        ];
        huge_qdd[1].qdd_rad_s2 = Some(joints(&[0.0, 1e308]));
        assert_eq!(
            reject_text(
                &huge_qdd,
                8,
                &daemon_limits(),
                options(Interpolation::Quintic, 2),
                at_rest,
            ),
            "point 0, joint elbow: the interpolated velocity is not a finite number \
             (values or time steps too extreme)"
        );
        // A time step of 1e-320 s: h^2 underflows to 0 and the acceleration is 0/0.
        let tiny_step = [
            Knot::new(0.0, joints(&[0.0, 0.0])),
            Knot::new(1e-320, joints(&[0.0, 0.0])),
            Knot::new(1.0, joints(&[0.5, 0.0])),
        ];
        assert_eq!(
            reject_text(
                &tiny_step,
                8,
                &daemon_limits(),
                options(Interpolation::CubicAtRest, 2),
                at_rest,
            ),
            "point 0, joint shoulder: the interpolated acceleration is not a finite number \
             (values or time steps too extreme)"
        );
        // Times a 1 kHz clock cannot resolve (one ulp of 1e15 s is 0.125 s).
        let huge_time = [
            Knot::new(1e15, joints(&[0.0, 0.0])),
            Knot::new(1e15 + 1.0, joints(&[0.1, 0.0])),
        ];
        assert_eq!(
            reject_text(
                &huge_time,
                8,
                &daemon_limits(),
                options(Interpolation::CubicAtRest, 2),
                at_rest,
            ),
            "point 0: time 1e15 s is outside -1e6 ..= 1e6 s (a 1 kHz clock cannot resolve it)"
        );
    }

    #[test]
    fn a_stop_from_an_overflowing_state_is_refused_not_built() {
        let mut spline = JointSpline::with_capacity(2, 2);
        let mut state = ReferenceSample::ZERO;
        state.qd_rad_s[0] = 1e307;
        let mut limits = Limits::UNLIMITED;
        limits.qdd_max_rad_s2[..2].copy_from_slice(&[20.0, 20.0]);
        limits.jerk_max_rad_s3[..2].copy_from_slice(&[400.0, 400.0]);
        let reject = spline.fill_stop(&state, &limits, 0.002);
        assert!(
            matches!(
                reject,
                Err(TrajectoryReject::CurveNotFinite { joint: 0, .. })
            ),
            "{reject:?}"
        );
        assert!(spline.is_empty());
    }

    fn p2p_knots() -> [Knot; 2] {
        [
            Knot::new(0.0, joints(&[0.0, 0.0])),
            Knot::new(1.0, joints(&[1.0, 0.0])),
        ]
    }

    #[test]
    fn reject_matrix_names_point_joint_and_limit() {
        let quintic = options(Interpolation::Quintic, 2);
        let free = Start::Unchecked;
        let unlimited = Limits::UNLIMITED;
        let mut nan_time = p2p_knots();
        nan_time[1].t_s = f64::NAN;
        let mut nan_q = p2p_knots();
        nan_q[1].q_rad[1] = f64::NAN;
        let mut inf_qd = p2p_knots();
        inf_qd[1].qd_rad_s = Some(joints(&[f64::INFINITY, 0.0]));
        let mut nan_qdd = p2p_knots();
        nan_qdd[0].qdd_rad_s2 = Some(joints(&[0.0, f64::NAN]));
        let repeated_time = [
            Knot::new(0.0, joints(&[0.0, 0.0])),
            Knot::new(0.5, joints(&[0.0, 0.0])),
            Knot::new(0.5, joints(&[0.0, 0.0])),
        ];
        let mut above = unlimited;
        above.q_max_rad[1] = 1.0;
        let to_elbow_1_5 = [
            Knot::new(0.0, joints(&[0.0, 0.0])),
            Knot::new(1.0, joints(&[0.0, 1.5])),
        ];
        let mut below = unlimited;
        below.q_min_rad[0] = -1.0;
        let to_shoulder_minus_1_5 = [
            Knot::new(0.0, joints(&[0.0, 0.0])),
            Knot::new(1.0, joints(&[-1.5, 0.0])),
        ];
        // Elbow runs at 1 rad/s; point 17 claims 3.2 rad/s.
        let mut fast_point: Vec<Knot> = (0..25)
            .map(|i| {
                let t = i as f64 * 0.1;
                Knot::with_velocity(t, joints(&[0.0, t]), joints(&[0.0, 1.0]))
            })
            .collect();
        fast_point[17].qd_rad_s = Some(joints(&[0.0, 3.2]));
        let mut slow = unlimited;
        slow.qd_max_rad_s[1] = 2.0;
        let mut vel_limit = unlimited;
        vel_limit.qd_max_rad_s[0] = 1.8;
        let mut acc_limit = unlimited;
        acc_limit.qdd_max_rad_s2[0] = 5.0;
        let mut jerk_limit = unlimited;
        jerk_limit.jerk_max_rad_s3[0] = 50.0;
        let far_start = Start::AtRest {
            q_rad: joints(&[0.0, -0.1]),
        };
        let cases: Vec<(&str, String, &str)> = vec![
            (
                "empty",
                reject_text(&[], 8, &unlimited, quintic, free),
                "the trajectory has no points",
            ),
            (
                "too many",
                reject_text(&[p2p_knots()[0]; 5], 4, &unlimited, quintic, free),
                "the trajectory has 5 points, at most 4 fit (split it, or raise the configured \
                 maximum)",
            ),
            (
                "joint count",
                reject_text(
                    &p2p_knots(),
                    8,
                    &unlimited,
                    options(Interpolation::Quintic, 3),
                    free,
                ),
                "the trajectory has 3 joints, the arm has 2",
            ),
            (
                "nan time",
                reject_text(&nan_time, 8, &unlimited, quintic, free),
                "point 1: time is not a finite number",
            ),
            (
                "nan position",
                reject_text(&nan_q, 8, &unlimited, quintic, free),
                "point 1, joint elbow: position is not a finite number",
            ),
            (
                "infinite velocity",
                reject_text(&inf_qd, 8, &unlimited, quintic, free),
                "point 1, joint shoulder: velocity is not a finite number",
            ),
            (
                "nan acceleration",
                reject_text(&nan_qdd, 8, &unlimited, quintic, free),
                "point 0, joint elbow: acceleration is not a finite number",
            ),
            (
                "time not increasing",
                reject_text(&repeated_time, 8, &unlimited, quintic, free),
                "point 2: time 0.5 s is not after the previous point's 0.5 s (time must increase \
                 strictly)",
            ),
            (
                "start too far",
                reject_text(&p2p_knots(), 8, &unlimited, quintic, far_start),
                "point 0, joint elbow: position 0.0 rad is 0.1 rad from the current position \
                 -0.1 rad, tolerance 0.001 rad (start the trajectory at the current position)",
            ),
            (
                "above position limit at a knot",
                reject_text(&to_elbow_1_5, 8, &above, quintic, free),
                "point 1, joint elbow: position 1.5 rad exceeds limit 1.0 rad",
            ),
            (
                "below position limit at a knot",
                reject_text(&to_shoulder_minus_1_5, 8, &below, quintic, free),
                "point 1, joint shoulder: position -1.5 rad is below limit -1.0 rad",
            ),
            (
                "velocity at a knot",
                reject_text(&fast_point, 32, &slow, quintic, free),
                "point 17, joint elbow: velocity 3.2 rad/s exceeds limit 2.0 rad/s",
            ),
            // The quintic 0 -> 1 rad in 1 s at rest: peak velocity 15/8 rad/s at t = 0.5 s,
            // peak acceleration 10/sqrt(3) rad/s^2 at t = 1/2 - sqrt(3)/6 s, jerk 60 at t = 0.
            (
                "velocity between knots",
                reject_text(&p2p_knots(), 8, &vel_limit, quintic, free),
                "point 0, joint shoulder: velocity 1.875 rad/s exceeds limit 1.8 rad/s at t = \
                 0.5 s, between points 0 and 1",
            ),
            (
                "acceleration between knots",
                reject_text(&p2p_knots(), 8, &acc_limit, quintic, free),
                "point 0, joint shoulder: acceleration 5.7735 rad/s^2 exceeds limit 5.0 rad/s^2 \
                 at t = 0.21132 s, between points 0 and 1",
            ),
            (
                "jerk at the start",
                reject_text(&p2p_knots(), 8, &jerk_limit, quintic, free),
                "point 0, joint shoulder: jerk 60.0 rad/s^3 exceeds limit 50.0 rad/s^3",
            ),
        ];
        for (case, got, want) in cases {
            assert_eq!(got, want, "case {case}");
        }
    }

    #[test]
    fn index_display_without_names() {
        let reject = TrajectoryReject::AboveLimit {
            point: 3,
            joint: 1,
            quantity: Quantity::Velocity,
            value: 3.2,
            limit: 2.0,
            location: Location::AtPoint,
        };
        assert_eq!(
            reject.to_string(),
            "point 3, joint 1: velocity 3.2 rad/s exceeds limit 2.0 rad/s"
        );
        assert_eq!(
            reject.named(&["only-one"]).to_string(),
            "point 3, joint 1: velocity 3.2 rad/s exceeds limit 2.0 rad/s"
        );
        assert_eq!(reject.point(), Some(3));
    }

    #[test]
    fn dense_check_catches_overshoot_between_knots() {
        // Every knot is at or below 1 rad, but the at-rest cubic bulges above it between
        // points 1 and 2 (symmetric, so the peak is at t = 1.5 s; by hand: knot accelerations
        // 4, -2, -2, 4 rad/s^2, so q(1.5) = 1 + 2 / 8 = 1.25 rad).
        let knots = [
            Knot::new(0.0, joints(&[0.0, 0.0])),
            Knot::new(1.0, joints(&[0.0, 1.0])),
            Knot::new(2.0, joints(&[0.0, 1.0])),
            Knot::new(3.0, joints(&[0.0, 0.0])),
        ];
        let unchecked = filled(&knots, 2, Interpolation::CubicAtRest);
        let mut sample = ReferenceSample::ZERO;
        let mut brute_max = f64::NEG_INFINITY;
        for step in 0..=300_000 {
            unchecked.sample(step as f64 * 1e-5, &mut sample);
            brute_max = brute_max.max(sample.q_rad[1]);
        }
        assert!(brute_max > 1.05, "the example must overshoot: {brute_max}");
        let mut limits = Limits::UNLIMITED;
        limits.q_max_rad[1] = 1.0;
        let mut spline = JointSpline::with_capacity(8, 2);
        let reject = spline
            .fill(
                &knots,
                &limits,
                &options(Interpolation::CubicAtRest, 2),
                &Start::Unchecked,
            )
            .expect_err("overshoot must be refused");
        let TrajectoryReject::AboveLimit {
            point,
            joint,
            quantity,
            value,
            location: Location::AfterPoint { t_s },
            ..
        } = reject
        else {
            panic!("wrong rejection {reject:?}");
        };
        assert_eq!((point, joint, quantity), (1, 1, Quantity::Position));
        assert!((value - brute_max).abs() < 1e-9, "{value} vs {brute_max}");
        assert!((t_s - 1.5).abs() < 1e-9, "{t_s}");
        assert_eq!(
            reject.named(&NAMES).to_string(),
            "point 1, joint elbow: position 1.25 rad exceeds limit 1.0 rad at t = 1.5 s, \
             between points 1 and 2"
        );
        // With the limit just above the true peak it is accepted.
        limits.q_max_rad[1] = brute_max + 1e-9;
        assert_eq!(
            spline.fill(
                &knots,
                &limits,
                &options(Interpolation::CubicAtRest, 2),
                &Start::Unchecked
            ),
            Ok(())
        );
    }

    /// A running trajectory: each joint a smooth wave sampled every 0.1 s.
    fn running() -> JointSpline {
        let knots: Vec<Knot> = (0..=40)
            .map(|i| {
                let t = i as f64 * 0.1;
                Knot::new(
                    t,
                    joints(&[0.3 * (1.3 * t).sin(), 0.2 * (0.7 * t).sin().powi(2)]),
                )
            })
            .collect();
        filled(&knots, 2, Interpolation::CubicAtRest)
    }

    #[test]
    fn splice_is_c2_and_leaves_the_running_trajectory_untouched() {
        let current = running();
        let before = current.clone();
        let timing = SpliceTiming {
            now_t_s: 1.2,
            at_t_s: 1.2345,
            cycle_s: 0.001,
        };
        let mut at = ReferenceSample::ZERO;
        current.evaluate(timing.at_t_s, &mut at);
        for interpolation in [
            Interpolation::CubicNatural,
            Interpolation::CubicAtRest,
            Interpolation::Quintic,
        ] {
            // A new motion whose first point is 0.5 mrad off the running reference.
            let knots = [
                Knot::new(0.0, joints(&[at.q_rad[0] + 5e-4, at.q_rad[1] - 5e-4])),
                Knot::new(0.4, joints(&[0.1, 0.05])),
                Knot::new(1.0, joints(&[-0.2, 0.1])),
                Knot::new(1.5, joints(&[-0.1, 0.0])),
            ];
            let mut next = JointSpline::with_capacity(16, 2);
            next.splice(
                &current,
                timing,
                &knots,
                &Limits::UNLIMITED,
                &options(interpolation, 2),
            )
            .expect("splice within tolerance");
            let mut junction = ReferenceSample::ZERO;
            next.sample(next.start_t_s(), &mut junction);
            for joint in 0..2 {
                assert!((junction.q_rad[joint] - at.q_rad[joint]).abs() < 1e-12);
                assert!((junction.qd_rad_s[joint] - at.qd_rad_s[joint]).abs() < 1e-12);
                assert!((junction.qdd_rad_s2[joint] - at.qdd_rad_s2[joint]).abs() < 1e-12);
            }
            // Across the switch one cycle apart: old just before, new just after.
            let (mut old, mut new) = (ReferenceSample::ZERO, ReferenceSample::ZERO);
            let h_s = 1e-6;
            current.sample(timing.at_t_s - h_s, &mut old);
            next.sample(next.start_t_s() + h_s, &mut new);
            for joint in 0..2 {
                let dq = (new.q_rad[joint] - old.q_rad[joint]).abs();
                let dqd = (new.qd_rad_s[joint] - old.qd_rad_s[joint]).abs();
                let dqdd = (new.qdd_rad_s2[joint] - old.qdd_rad_s2[joint]).abs();
                assert!(dq < 1e-5, "{interpolation:?} q jump {dq}");
                assert!(dqd < 1e-3, "{interpolation:?} qd jump {dqd}");
                assert!(dqdd < 1e-1, "{interpolation:?} qdd jump {dqdd}");
            }
            // C2 at the new trajectory's inner knots as well.
            for knot in &knots[1..3] {
                let (mut left, mut right) = (ReferenceSample::ZERO, ReferenceSample::ZERO);
                next.sample(knot.t_s - 1e-9, &mut left);
                next.sample(knot.t_s + 1e-9, &mut right);
                for joint in 0..2 {
                    assert!((left.qdd_rad_s2[joint] - right.qdd_rad_s2[joint]).abs() < 1e-4);
                }
            }
        }
        // The running spline was only read.
        let (mut a, mut b) = (ReferenceSample::ZERO, ReferenceSample::ZERO);
        for step in 0..400 {
            current.sample(step as f64 * 0.01, &mut a);
            before.sample(step as f64 * 0.01, &mut b);
            assert_eq!(a, b);
        }
    }

    #[test]
    fn splice_refuses_too_soon_and_too_far() {
        let current = running();
        let mut next = JointSpline::with_capacity(16, 2);
        let knots = p2p_knots();
        let soon = SpliceTiming {
            now_t_s: 1.0,
            at_t_s: 1.0005,
            cycle_s: 0.001,
        };
        let reject = next
            .splice(
                &current,
                soon,
                &knots,
                &Limits::UNLIMITED,
                &options(Interpolation::Quintic, 2),
            )
            .expect_err("half a cycle ahead");
        assert_eq!(
            reject.to_string(),
            "splice at t = 1.0005 s is too soon, the earliest is t = 1.001 s (one cycle ahead)"
        );
        let later = SpliceTiming {
            now_t_s: 1.0,
            at_t_s: 1.5,
            cycle_s: 0.001,
        };
        let reject = next
            .splice(
                &current,
                later,
                &knots,
                &Limits::UNLIMITED,
                &options(Interpolation::Quintic, 2),
            )
            .expect_err("p2p starts at 0, the arm is elsewhere at t = 1.5 s");
        assert!(matches!(
            reject,
            TrajectoryReject::StartTooFar { joint: 0, .. }
        ));
        assert!(next.is_empty());
    }

    #[test]
    fn stop_decelerates_to_rest_within_limits() {
        let mut state = ReferenceSample::ZERO;
        state.q_rad[..2].copy_from_slice(&[0.4, -0.2]);
        state.qd_rad_s[..2].copy_from_slice(&[0.8, -0.3]);
        state.qdd_rad_s2[..2].copy_from_slice(&[-0.5, 1.0]);
        let mut limits = Limits::UNLIMITED;
        limits.qdd_max_rad_s2[..2].copy_from_slice(&[2.0, 2.0]);
        limits.jerk_max_rad_s3[..2].copy_from_slice(&[20.0, 20.0]);
        let mut stop = JointSpline::with_capacity(4, 2);
        let duration_s = stop
            .fill_stop(&state, &limits, 0.001)
            .expect("finite state");
        assert!(duration_s >= 1.5 * 0.8 / 2.0, "{duration_s}");
        let mut sample = ReferenceSample::ZERO;
        stop.sample(0.0, &mut sample);
        // At t = 0 (inside the range) the stop continues the state exactly.
        for joint in 0..2 {
            assert!((sample.q_rad[joint] - state.q_rad[joint]).abs() < 1e-15);
            assert!((sample.qd_rad_s[joint] - state.qd_rad_s[joint]).abs() < 1e-12);
            assert!((sample.qdd_rad_s2[joint] - state.qdd_rad_s2[joint]).abs() < 1e-12);
        }
        let mut end = ReferenceSample::ZERO;
        stop.evaluate(duration_s, &mut end);
        for joint in 0..2 {
            let q_stop = state.q_rad[joint]
                + state.qd_rad_s[joint] * duration_s / 2.0
                + state.qdd_rad_s2[joint] * duration_s * duration_s / 12.0;
            assert!((end.q_rad[joint] - q_stop).abs() < 1e-12);
            assert!(end.qd_rad_s[joint].abs() < 1e-12);
            assert!(end.qdd_rad_s2[joint].abs() < 1e-12);
        }
        // Dense check of the limits on the produced curve.
        let (mut prev, mut now) = (ReferenceSample::ZERO, ReferenceSample::ZERO);
        let h_s = 1e-4;
        stop.sample(0.0, &mut prev);
        let n_steps = (duration_s / h_s) as usize;
        for step in 1..=n_steps {
            stop.sample(step as f64 * h_s, &mut now);
            for joint in 0..2 {
                assert!(now.qdd_rad_s2[joint].abs() <= 2.0 + 1e-9);
                let jerk = (now.qdd_rad_s2[joint] - prev.qdd_rad_s2[joint]) / h_s;
                assert!(jerk.abs() <= 20.0 * 1.001, "jerk {jerk}");
            }
            prev = now;
        }
        // After the stop the hold is exactly the end point at rest.
        stop.sample(duration_s + 1.0, &mut now);
        assert_eq!(now.q_rad[..2], end.q_rad[..2]);
        assert_eq!(now.qd_rad_s[..2], [0.0, 0.0]);
    }

    #[test]
    fn stop_from_rest_is_a_hold_of_minimum_duration() {
        let mut state = ReferenceSample::ZERO;
        state.q_rad[0] = 0.25;
        let mut stop = JointSpline::with_capacity(2, 1);
        assert_eq!(stop.fill_stop(&state, &Limits::UNLIMITED, 0.002), Ok(0.002));
        let mut sample = ReferenceSample::ZERO;
        stop.sample(0.001, &mut sample);
        assert_eq!((sample.q_rad[0], sample.qd_rad_s[0]), (0.25, 0.0));
        state.qd_rad_s[0] = f64::NAN;
        assert_eq!(
            stop.fill_stop(&state, &Limits::UNLIMITED, 0.002)
                .map_err(|reject| reject.to_string()),
            Err("point 0, joint 0: velocity is not a finite number".to_string())
        );
    }
}
