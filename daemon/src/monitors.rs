//! The safety monitors, run by the RT thread every cycle: pure functions of the cycle's sensor
//! frame, the controller's output and their own fixed-size state. No I/O, no clock, no
//! allocation; each trip is a [`Fault`] with a `FAULT_*` code, a reaction class and a human
//! message (its `Display`, formatted by the supervisor thread, never in the RT thread).
//!
//! | monitor | input | fault code | reaction |
//! |---|---|---|---|
//! | header | fresh frame's magic, ABI, joint count | `FAULT_ABI_MISMATCH` | torque off |
//! | NaN/Inf sensing | q, qd, measured torque of the used joints | `FAULT_NON_FINITE` | torque off |
//! | sensor sequence | misses in a row ≥ `loop.sensor_timeout_cycles` | `FAULT_SENSOR_STALE` | torque off |
//! | sensor age | real time: cycle − frame timestamp > `safety.sensor_max_age_us` | `FAULT_SENSOR_STALE` | torque off |
//! | frozen encoder | q and qd repeat bit for bit with \|qd\| ≥ min for N frames, and the reported \|qd\| adds up to 2 position steps over them (a quantised encoder repeats while it moves less) | `FAULT_ENCODER_FROZEN` | torque off |
//! | plant / drive fault | `PLANT_FAULT` or `JOINT_STATUS_FAULT` bits | `FAULT_PLANT` | torque off |
//! | backend | [`BackendFault`] raised by the backend (CAN EMCY, heartbeat, bus-off) | `FAULT_BACKEND` | torque off |
//! | soft position limit | q outside `position_limit_rad` ± tolerance | `FAULT_LIMIT_EXCEEDED` | controlled stop |
//! | velocity limit | \|qd\| > factor × `velocity_limit_rad_s` | `FAULT_VELOCITY_LIMIT` | controlled stop |
//! | missed deadlines | ≥ M overruns in the last K cycles | `FAULT_OVERRUN` | controlled stop |
//! | following error | \|q_des − q\| > limit (after the step) | `FAULT_FOLLOWING_ERROR` | controlled stop |
//! | torque saturation | a joint saturated for ≥ N steps in a row | `FAULT_TORQUE_SATURATED` | controlled stop |
//! | NaN/Inf torque | the step's torque (never sent) | `FAULT_NON_FINITE` | torque off |
//! | bad reference | the cycle's q_des, qd_des, qdd_des non-finite, or q_des/qd_des outside the soft limits (before the step; not followed) | `FAULT_BAD_REFERENCE` | controlled stop (torque off in the fault's own stop) |
//! | stop at rest ([`RestMonitor`]) | a controlled stop's plan ended, some \|qd\| ≥ `safety.rest_velocity_rad_s` still `safety.stop_timeout_s` later | `FAULT_STOP_TIMEOUT` | torque off |

use core::fmt;

use tdcim_control::MAX_JOINTS;
use tdcim_control::trajectory::ReferenceSample;
use tdcim_shm_types::{
    FAULT_ABI_MISMATCH, FAULT_BACKEND, FAULT_BAD_REFERENCE, FAULT_ENCODER_FROZEN, FAULT_ESTOP,
    FAULT_FOLLOWING_ERROR, FAULT_LIMIT_EXCEEDED, FAULT_NON_FINITE, FAULT_OVERRUN, FAULT_PLANT,
    FAULT_SENSOR_STALE, FAULT_STOP_TIMEOUT, FAULT_TORQUE_SATURATED, FAULT_VELOCITY_LIMIT,
    JOINT_STATUS_FAULT, PLANT_FAULT, SensorFrame,
};

/// A fault the drive backend raises (the CAN backend will; the iceoryx2 backend has none).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BackendFault {
    /// A drive sent an emergency message (CANopen EMCY) with this error code.
    Emergency {
        /// Joint of the drive.
        joint: u8,
        /// CiA 301 emergency error code.
        code: u16,
    },
    /// A drive's heartbeat stopped.
    HeartbeatLost {
        /// Joint of the drive.
        joint: u8,
    },
    /// The CAN controller went bus-off.
    BusOff,
    /// A drive's TPDO was missing for this many cycles in a row (`backend.miss_limit`).
    PdoMissing {
        /// Joint of the drive.
        joint: u8,
        /// Consecutive cycles without it.
        cycles: u32,
    },
    /// A drive reported Fault or left Operation enabled (statusword as received; 0 when
    /// the drive never reported one).
    DriveState {
        /// Joint of the drive.
        joint: u8,
        /// CiA 402 statusword.
        statusword: u16,
    },
    /// A drive's heartbeat reported another NMT state than Operational (the state byte).
    NmtState {
        /// Joint of the drive.
        joint: u8,
        /// NMT state byte (0x00 boot-up, 0x04 stopped, 0x7F pre-operational).
        state: u8,
    },
    /// The CAN controller reported error-passive.
    ErrorPassive,
    /// A CAN frame could not be sent (ENOBUFS: the transmit queue is full).
    TxFailed {
        /// The OS error number.
        errno: i32,
    },
}

/// How the daemon reacts to a fault.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reaction {
    /// Sensing is lost or invalid (or the torque is): torque off at once.
    TorqueOff,
    /// Sensing is valid: a jerk-limited stop from the measured state to hold, then torque off
    /// if `safety.torque_off_after_stop`.
    ControlledStop,
}

/// One tripped monitor, with what it saw.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Fault {
    /// No fresh sensor frame for `misses` cycles in a row.
    SensorStale {
        /// Misses in a row.
        misses: u32,
    },
    /// A fresh frame older than allowed.
    SensorAge {
        /// Its age, µs.
        age_us: u64,
        /// The limit, µs.
        limit_us: u64,
    },
    /// A frame with a wrong magic, ABI version or joint count.
    AbiMismatch,
    /// A non-finite measurement.
    NonFiniteSensor {
        /// The joint.
        joint: u8,
    },
    /// The control step produced a non-finite torque (not sent).
    NonFiniteTorque {
        /// The joint.
        joint: u8,
    },
    /// Positions and velocities repeated bit for bit while moving.
    EncoderFrozen {
        /// Frames in a row.
        frames: u32,
        /// Largest reported |qd|, rad/s.
        qd_rad_s: f64,
    },
    /// The plant or a drive flagged a fault.
    PlantFault {
        /// `SensorFrame::plant_status`.
        plant_status: u32,
    },
    /// A backend fault.
    Backend(BackendFault),
    /// A soft position limit.
    PositionLimit {
        /// The joint.
        joint: u8,
        /// Measured position, rad.
        q_rad: f64,
        /// Lower limit, rad.
        min_rad: f64,
        /// Upper limit, rad.
        max_rad: f64,
    },
    /// A velocity limit.
    VelocityLimit {
        /// The joint.
        joint: u8,
        /// Measured velocity, rad/s.
        qd_rad_s: f64,
        /// The limit, rad/s.
        limit_rad_s: f64,
    },
    /// Too many missed deadlines.
    DeadlineMisses {
        /// Overruns in the window.
        missed: u32,
        /// The window, cycles.
        window: u32,
    },
    /// Following error.
    FollowingError {
        /// The joint.
        joint: u8,
        /// `q_des - q`, rad.
        e_rad: f64,
        /// The limit, rad.
        limit_rad: f64,
    },
    /// Torque saturated too long.
    TorqueSaturated {
        /// The joint.
        joint: u8,
        /// Steps in a row.
        cycles: u32,
    },
    /// Emergency stop requested by a client.
    EStop,
    /// The loop's reference (what the controller would follow this cycle) is non-finite or
    /// outside the soft limits. It is not followed.
    BadReference {
        /// The joint.
        joint: u8,
        /// Which quantity: 0 position, 1 velocity, 2 acceleration.
        order: u8,
        /// Its value.
        value: f64,
        /// Lowest allowed value.
        min: f64,
        /// Highest allowed value.
        max: f64,
        /// Whether it is the reference of the fault reaction's own stop (then there is
        /// nothing to stop with: torque off).
        in_fault_stop: bool,
    },
    /// A controlled stop's plan ended but the joints did not come to rest in time.
    StopTimeout {
        /// The fastest joint at the timeout.
        joint: u8,
        /// Its measured velocity, rad/s.
        qd_rad_s: f64,
        /// The rest threshold, rad/s.
        rest_rad_s: f64,
        /// How long after the plan ended, s.
        after_s: f64,
    },
}

impl Fault {
    /// The `FAULT_*` code.
    pub const fn code(&self) -> u32 {
        match self {
            Fault::SensorStale { .. } | Fault::SensorAge { .. } => FAULT_SENSOR_STALE,
            Fault::AbiMismatch => FAULT_ABI_MISMATCH,
            Fault::NonFiniteSensor { .. } | Fault::NonFiniteTorque { .. } => FAULT_NON_FINITE,
            Fault::EncoderFrozen { .. } => FAULT_ENCODER_FROZEN,
            Fault::PlantFault { .. } => FAULT_PLANT,
            Fault::Backend(_) => FAULT_BACKEND,
            Fault::PositionLimit { .. } => FAULT_LIMIT_EXCEEDED,
            Fault::VelocityLimit { .. } => FAULT_VELOCITY_LIMIT,
            Fault::DeadlineMisses { .. } => FAULT_OVERRUN,
            Fault::FollowingError { .. } => FAULT_FOLLOWING_ERROR,
            Fault::TorqueSaturated { .. } => FAULT_TORQUE_SATURATED,
            Fault::EStop => FAULT_ESTOP,
            Fault::StopTimeout { .. } => FAULT_STOP_TIMEOUT,
            Fault::BadReference { .. } => FAULT_BAD_REFERENCE,
        }
    }

    /// The reaction: torque off when sensing (or the torque) cannot be trusted, else a
    /// controlled stop.
    pub const fn reaction(&self) -> Reaction {
        match self {
            Fault::PositionLimit { .. }
            | Fault::VelocityLimit { .. }
            | Fault::DeadlineMisses { .. }
            | Fault::FollowingError { .. }
            | Fault::TorqueSaturated { .. }
            | Fault::BadReference {
                in_fault_stop: false,
                ..
            } => Reaction::ControlledStop,
            _ => Reaction::TorqueOff,
        }
    }
}

impl fmt::Display for Fault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Fault::SensorStale { misses } => {
                write!(f, "no fresh sensor frame for {misses} cycles in a row")
            }
            Fault::SensorAge { age_us, limit_us } => {
                write!(f, "sensor frame is {age_us} us old (limit {limit_us} us)")
            }
            Fault::AbiMismatch => write!(
                f,
                "sensor frame with a wrong magic, ABI version or joint count"
            ),
            Fault::NonFiniteSensor { joint } => {
                write!(f, "non-finite measurement on joint {joint}")
            }
            Fault::NonFiniteTorque { joint } => write!(
                f,
                "the controller produced a non-finite torque on joint {joint} (not sent)"
            ),
            Fault::EncoderFrozen { frames, qd_rad_s } => write!(
                f,
                "encoder frozen: positions and velocities repeated for {frames} frames while \
                 |qd| = {qd_rad_s:.4} rad/s"
            ),
            Fault::PlantFault { plant_status } => {
                write!(f, "the plant reports a fault (status {plant_status:#x})")
            }
            Fault::Backend(BackendFault::Emergency { joint, code }) => {
                write!(f, "drive of joint {joint}: emergency {code:#06x}")
            }
            Fault::Backend(BackendFault::HeartbeatLost { joint }) => {
                write!(f, "drive of joint {joint}: heartbeat lost")
            }
            Fault::Backend(BackendFault::BusOff) => write!(f, "CAN bus-off"),
            Fault::Backend(BackendFault::PdoMissing { joint, cycles }) => {
                write!(f, "drive of joint {joint}: no TPDO for {cycles} cycles")
            }
            Fault::Backend(BackendFault::DriveState { joint, statusword }) => {
                write!(f, "drive of joint {joint}: statusword {statusword:#06x}")
            }
            Fault::Backend(BackendFault::NmtState { joint, state }) => {
                write!(f, "drive of joint {joint}: NMT state {state:#04x}")
            }
            Fault::Backend(BackendFault::ErrorPassive) => write!(f, "CAN error-passive"),
            Fault::Backend(BackendFault::TxFailed { errno }) => {
                write!(f, "CAN transmit failed (errno {errno})")
            }
            Fault::PositionLimit {
                joint,
                q_rad,
                min_rad,
                max_rad,
            } => write!(
                f,
                "joint {joint} at {q_rad:.4} rad, outside its soft limits [{min_rad:.4}, {max_rad:.4}]"
            ),
            Fault::VelocityLimit {
                joint,
                qd_rad_s,
                limit_rad_s,
            } => write!(
                f,
                "joint {joint} at {qd_rad_s:.4} rad/s, beyond its limit {limit_rad_s:.4} rad/s"
            ),
            Fault::DeadlineMisses { missed, window } => {
                write!(f, "{missed} missed deadlines in the last {window} cycles")
            }
            Fault::FollowingError {
                joint,
                e_rad,
                limit_rad,
            } => write!(
                f,
                "joint {joint} following error {e_rad:.5} rad beyond {limit_rad:.5} rad"
            ),
            Fault::TorqueSaturated { joint, cycles } => {
                write!(f, "joint {joint} torque saturated for {cycles} cycles")
            }
            Fault::EStop => write!(f, "emergency stop requested"),
            Fault::BadReference {
                joint,
                order,
                value,
                min,
                max,
                in_fault_stop,
            } => {
                let (name, unit) = match order {
                    0 => ("position", "rad"),
                    1 => ("velocity", "rad/s"),
                    _ => ("acceleration", "rad/s^2"),
                };
                write!(f, "joint {joint} reference {name} {value:.4} {unit} ")?;
                if value.is_finite() {
                    write!(f, "outside [{min:.4}, {max:.4}] {unit}")?;
                } else {
                    write!(f, "is not finite")?;
                }
                if in_fault_stop {
                    write!(
                        f,
                        " in the fault reaction's stop (not followed, torque off)"
                    )
                } else {
                    write!(f, " (not followed; stop from the measured state)")
                }
            }
            Fault::StopTimeout {
                joint,
                qd_rad_s,
                rest_rad_s,
                after_s,
            } => write!(
                f,
                "controlled stop not at rest {after_s:.3} s after its plan ended: joint {joint} \
                 still at {qd_rad_s:.4} rad/s (rest below {rest_rad_s:.4} rad/s)"
            ),
        }
    }
}

/// Monitor thresholds (fixed arrays; built once from the configuration).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SafetyLimits {
    /// Joints in use.
    pub n_joints: usize,
    /// Misses in a row that make a fault.
    pub sensor_timeout_cycles: u32,
    /// Largest age of a fresh frame, ns (0: off).
    pub sensor_max_age_ns: u64,
    /// Frozen frames in a row that make a fault (0: off).
    pub encoder_frozen_cycles: u32,
    /// Least |qd| for which a repeated frame counts as frozen, rad/s.
    pub encoder_frozen_min_velocity_rad_s: f64,
    /// Position step of each joint's encoder, rad (0: continuous). A frozen run trips only
    /// once the reported velocity adds up to [`FROZEN_TRAVEL_STEPS`] of these on a joint.
    pub position_resolution_rad: [f64; MAX_JOINTS],
    /// The loop period, s (the time each repeated frame stands for).
    pub period_s: f64,
    /// Lowest allowed position, rad (tolerance included).
    pub q_min_rad: [f64; MAX_JOINTS],
    /// Highest allowed position, rad (tolerance included).
    pub q_max_rad: [f64; MAX_JOINTS],
    /// Largest allowed |qd|, rad/s.
    pub qd_max_rad_s: [f64; MAX_JOINTS],
    /// Largest allowed |q_des - q|, rad.
    pub following_error_rad: [f64; MAX_JOINTS],
    /// Saturated steps in a row that make a fault (0: off).
    pub torque_saturation_cycles: u32,
    /// Overruns in the window that make a fault (0: off).
    pub deadline_misses: u32,
    /// The window, cycles (1..=1024).
    pub deadline_window_cycles: u32,
    /// Controlled stop: acceleration bound, rad/s².
    pub stop_accel_rad_s2: [f64; MAX_JOINTS],
    /// Controlled stop: jerk bound, rad/s³.
    pub stop_jerk_rad_s3: [f64; MAX_JOINTS],
    /// Torque off once the controlled stop is done.
    pub torque_off_after_stop: bool,
    /// A stop is at rest below this measured |qd| on every joint, rad/s.
    pub rest_velocity_rad_s: f64,
    /// ... for this many fresh frames in a row.
    pub rest_cycles: u32,
    /// A stop not at rest this long after its plan ended: [`Fault::StopTimeout`], s.
    pub stop_timeout_s: f64,
}

/// Largest deadline window.
pub const MAX_DEADLINE_WINDOW: u32 = 1024;

/// Position steps a joint must have travelled, by its reported velocity, over repeated frames
/// before they count as a frozen encoder: below one step a quantised encoder repeats
/// legitimately, and two leave room for the velocity's own quantisation.
pub const FROZEN_TRAVEL_STEPS: f64 = 2.0;

impl SafetyLimits {
    /// Only the sensor-loss monitor (and the always-on header/NaN checks): what the daemon did
    /// before the configurable monitors.
    pub const fn minimal(n_joints: usize, sensor_timeout_cycles: u32) -> SafetyLimits {
        SafetyLimits {
            n_joints,
            sensor_timeout_cycles,
            sensor_max_age_ns: 0,
            encoder_frozen_cycles: 0,
            encoder_frozen_min_velocity_rad_s: f64::INFINITY,
            position_resolution_rad: [0.0; MAX_JOINTS],
            period_s: 0.0,
            q_min_rad: [f64::NEG_INFINITY; MAX_JOINTS],
            q_max_rad: [f64::INFINITY; MAX_JOINTS],
            qd_max_rad_s: [f64::INFINITY; MAX_JOINTS],
            following_error_rad: [f64::INFINITY; MAX_JOINTS],
            torque_saturation_cycles: 0,
            deadline_misses: 0,
            deadline_window_cycles: 1,
            stop_accel_rad_s2: [20.0; MAX_JOINTS],
            stop_jerk_rad_s3: [400.0; MAX_JOINTS],
            torque_off_after_stop: true,
            // Off: a stop is done when its plan ends (`DaemonConfig::safety_limits` arms it).
            rest_velocity_rad_s: f64::INFINITY,
            rest_cycles: 1,
            stop_timeout_s: f64::INFINITY,
        }
    }
}

/// Whether a controlled stop has come to rest (see [`RestMonitor::update`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum StopProgress {
    /// The plan still runs, or the joints still move.
    Moving,
    /// The plan has ended and every joint stayed below the rest velocity long enough.
    AtRest,
    /// Not at rest `stop_timeout_s` after the plan ended.
    TimedOut(Fault),
}

/// Judges a controlled stop by the measured velocities, not by its plan alone: the plan ending
/// (`JointSpline::fill_stop` from the measured state) says nothing about a joint an external
/// force keeps moving. Fixed-size state, no clock (the caller passes the stop's time).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RestMonitor {
    still_frames: u32,
}

impl RestMonitor {
    /// A monitor for a new stop.
    pub const fn new() -> RestMonitor {
        RestMonitor { still_frames: 0 }
    }

    /// Forgets the count (a new stop begins).
    pub fn reset(&mut self) {
        self.still_frames = 0;
    }

    /// One cycle of a stop: `fresh` and `qd` the measurement (used joints only), `plan_ended`
    /// whether the stop's plan has ended, `since_plan_end_s` how long ago (0 before).
    pub fn update(
        &mut self,
        limits: &SafetyLimits,
        fresh: bool,
        qd: &[f64],
        plan_ended: bool,
        since_plan_end_s: f64,
    ) -> StopProgress {
        let n = limits.n_joints.min(qd.len());
        let mut fastest = (0_usize, 0.0_f64);
        let mut all_slow = true;
        for (joint_idx, &velocity) in qd.iter().enumerate().take(n) {
            // NaN counts as moving (the sensing monitors cut the torque for it anyway).
            all_slow &= velocity.abs() < limits.rest_velocity_rad_s;
            if velocity.is_nan() || velocity.abs() > fastest.1.abs() {
                fastest = (joint_idx, velocity);
                if velocity.is_nan() {
                    break;
                }
            }
        }
        if fresh {
            if all_slow {
                self.still_frames = self.still_frames.saturating_add(1);
            } else {
                self.still_frames = 0;
            }
        }
        if plan_ended && self.still_frames >= limits.rest_cycles.max(1) {
            return StopProgress::AtRest;
        }
        // A NaN time counts as overdue.
        let overdue = since_plan_end_s >= limits.stop_timeout_s || since_plan_end_s.is_nan();
        if plan_ended && overdue {
            return StopProgress::TimedOut(Fault::StopTimeout {
                joint: fastest.0 as u8,
                qd_rad_s: fastest.1,
                rest_rad_s: limits.rest_velocity_rad_s,
                after_s: since_plan_end_s,
            });
        }
        StopProgress::Moving
    }
}

impl Default for RestMonitor {
    fn default() -> Self {
        RestMonitor::new()
    }
}

/// What the sensing monitors see in one cycle (before the control step).
#[derive(Clone, Copy, Debug)]
pub struct SensingInput<'a> {
    /// A new frame arrived this cycle.
    pub fresh: bool,
    /// The newest frame (the previous one when not fresh).
    pub frame: &'a SensorFrame,
    /// Misses in a row (0 when fresh).
    pub consecutive_misses: u32,
    /// Whether the sensor-loss monitor is armed (not in Init).
    pub armed: bool,
    /// Real time: the frame's age at this cycle, ns (`None` in lockstep).
    pub age_ns: Option<u64>,
    /// The previous cycle overran its period.
    pub overrun_last_cycle: bool,
    /// A backend fault raised this cycle.
    pub backend: Option<BackendFault>,
}

/// The monitors' state: fixed-size counters only.
#[derive(Clone, Copy, Debug)]
pub struct Monitors {
    limits: SafetyLimits,
    have_previous: bool,
    previous_q_bits: [u64; MAX_JOINTS],
    previous_qd_bits: [u64; MAX_JOINTS],
    frozen_frames: u32,
    frozen_travel_rad: [f64; MAX_JOINTS],
    saturated_cycles: [u32; MAX_JOINTS],
    deadline_bits: [u64; (MAX_DEADLINE_WINDOW / 64) as usize],
    deadline_pos: u32,
    deadline_count: u32,
}

impl Monitors {
    /// Fresh monitors.
    pub const fn new(limits: SafetyLimits) -> Monitors {
        Monitors {
            limits,
            have_previous: false,
            previous_q_bits: [0; MAX_JOINTS],
            previous_qd_bits: [0; MAX_JOINTS],
            frozen_frames: 0,
            frozen_travel_rad: [0.0; MAX_JOINTS],
            saturated_cycles: [0; MAX_JOINTS],
            deadline_bits: [0; (MAX_DEADLINE_WINDOW / 64) as usize],
            deadline_pos: 0,
            deadline_count: 0,
        }
    }

    /// The thresholds.
    pub const fn limits(&self) -> &SafetyLimits {
        &self.limits
    }

    /// Forgets the counters (after ResetFault): a persisting condition trips again from zero.
    pub fn reset(&mut self) {
        *self = Monitors::new(self.limits);
    }

    fn note_deadline(&mut self, missed: bool) {
        let window = self
            .limits
            .deadline_window_cycles
            .clamp(1, MAX_DEADLINE_WINDOW);
        let pos = self.deadline_pos % window;
        let (word, bit) = ((pos / 64) as usize, pos % 64);
        let old = self.deadline_bits[word] >> bit & 1 == 1;
        if old {
            self.deadline_count -= 1;
        }
        if missed {
            self.deadline_bits[word] |= 1 << bit;
            self.deadline_count += 1;
        } else {
            self.deadline_bits[word] &= !(1 << bit);
        }
        self.deadline_pos = (pos + 1) % window;
    }

    /// The sensing monitors, in order of severity; the first that trips is returned.
    pub fn check_sensing(&mut self, input: &SensingInput) -> Option<Fault> {
        let limits = self.limits;
        let n = limits.n_joints;
        self.note_deadline(input.overrun_last_cycle);
        let frame = input.frame;
        if input.fresh {
            if frame.validate().is_err() || frame.header.n_joints as usize != n {
                self.have_previous = false;
                return Some(Fault::AbiMismatch);
            }
            for joint_idx in 0..n {
                if !(frame.q_rad[joint_idx].is_finite()
                    && frame.qd_rad_s[joint_idx].is_finite()
                    && frame.tau_measured_nm[joint_idx].is_finite())
                {
                    self.have_previous = false;
                    return Some(Fault::NonFiniteSensor {
                        joint: joint_idx as u8,
                    });
                }
            }
        }
        // A backend fault (CAN EMCY, missing drive, bus-off) counts with or without a fresh
        // frame: a silent drive produces no frames at all.
        if let Some(backend) = input.backend {
            return Some(Fault::Backend(backend));
        }
        if input.armed && input.consecutive_misses >= limits.sensor_timeout_cycles {
            return Some(Fault::SensorStale {
                misses: input.consecutive_misses,
            });
        }
        if !input.fresh {
            return self.check_deadlines();
        }
        if let Some(age_ns) = input.age_ns
            && limits.sensor_max_age_ns > 0
            && age_ns > limits.sensor_max_age_ns
        {
            return Some(Fault::SensorAge {
                age_us: age_ns / 1_000,
                limit_us: limits.sensor_max_age_ns / 1_000,
            });
        }
        // Frozen encoder: every position and velocity bit-identical to the previous fresh
        // frame while a velocity is reported, until the velocity says some joint has moved
        // two encoder steps (a moving joint cannot repeat its position; a quantised one
        // repeats while it moves less than a step).
        let mut repeated = self.have_previous;
        let mut qd_max = 0.0_f64;
        for joint_idx in 0..n {
            let (q, qd) = (frame.q_rad[joint_idx], frame.qd_rad_s[joint_idx]);
            repeated &= q.to_bits() == self.previous_q_bits[joint_idx]
                && qd.to_bits() == self.previous_qd_bits[joint_idx];
            qd_max = qd_max.max(qd.abs());
            self.previous_q_bits[joint_idx] = q.to_bits();
            self.previous_qd_bits[joint_idx] = qd.to_bits();
        }
        self.have_previous = true;
        let mut travelled_steps = false;
        if repeated && qd_max >= limits.encoder_frozen_min_velocity_rad_s {
            self.frozen_frames = self.frozen_frames.saturating_add(1);
            for joint_idx in 0..n {
                self.frozen_travel_rad[joint_idx] +=
                    frame.qd_rad_s[joint_idx].abs() * limits.period_s;
                travelled_steps |= self.frozen_travel_rad[joint_idx]
                    >= FROZEN_TRAVEL_STEPS * limits.position_resolution_rad[joint_idx];
            }
        } else {
            self.frozen_frames = 0;
            self.frozen_travel_rad = [0.0; MAX_JOINTS];
        }
        if limits.encoder_frozen_cycles > 0
            && self.frozen_frames >= limits.encoder_frozen_cycles
            && travelled_steps
        {
            return Some(Fault::EncoderFrozen {
                frames: self.frozen_frames,
                qd_rad_s: qd_max,
            });
        }
        if frame.plant_status & PLANT_FAULT != 0
            || frame.joint_status[..n]
                .iter()
                .any(|status| status & JOINT_STATUS_FAULT != 0)
        {
            return Some(Fault::PlantFault {
                plant_status: frame.plant_status,
            });
        }
        for joint_idx in 0..n {
            let q = frame.q_rad[joint_idx];
            let (min_rad, max_rad) = (limits.q_min_rad[joint_idx], limits.q_max_rad[joint_idx]);
            if q < min_rad || q > max_rad {
                return Some(Fault::PositionLimit {
                    joint: joint_idx as u8,
                    q_rad: q,
                    min_rad,
                    max_rad,
                });
            }
        }
        for joint_idx in 0..n {
            let qd = frame.qd_rad_s[joint_idx];
            let limit_rad_s = limits.qd_max_rad_s[joint_idx];
            if qd.abs() > limit_rad_s {
                return Some(Fault::VelocityLimit {
                    joint: joint_idx as u8,
                    qd_rad_s: qd,
                    limit_rad_s,
                });
            }
        }
        self.check_deadlines()
    }

    fn check_deadlines(&self) -> Option<Fault> {
        let limits = &self.limits;
        if limits.deadline_misses > 0 && self.deadline_count >= limits.deadline_misses {
            Some(Fault::DeadlineMisses {
                missed: self.deadline_count,
                window: limits.deadline_window_cycles,
            })
        } else {
            None
        }
    }

    /// The reference monitor, before the control step: every used joint's reference
    /// position, velocity and acceleration finite, and (unless `finite_only`, for the fault
    /// reaction's stop, whose end may lie past a soft limit it was started by) position and
    /// velocity within the soft limits. Pure; no counters.
    pub fn check_reference(&self, reference: &ReferenceSample, finite_only: bool) -> Option<Fault> {
        let limits = &self.limits;
        for joint_idx in 0..limits.n_joints {
            let qd_max = limits.qd_max_rad_s[joint_idx];
            let bounds = [
                (limits.q_min_rad[joint_idx], limits.q_max_rad[joint_idx]),
                (-qd_max, qd_max),
                (f64::NEG_INFINITY, f64::INFINITY),
            ];
            let values = [
                reference.q_rad[joint_idx],
                reference.qd_rad_s[joint_idx],
                reference.qdd_rad_s2[joint_idx],
            ];
            for (order, (value, (min, max))) in values.into_iter().zip(bounds).enumerate() {
                let inside = value >= min && value <= max;
                if !value.is_finite() || (!finite_only && !inside) {
                    return Some(Fault::BadReference {
                        joint: joint_idx as u8,
                        order: order as u8,
                        value,
                        min,
                        max,
                        in_fault_stop: finite_only,
                    });
                }
            }
        }
        None
    }

    /// The output monitors, after a control step: non-finite torque, following error, torque
    /// saturation (counted per joint over consecutive steps).
    pub fn check_output(
        &mut self,
        e_rad: &[f64; MAX_JOINTS],
        tau_nm: &[f64; MAX_JOINTS],
        saturated_mask: u32,
    ) -> Option<Fault> {
        let limits = self.limits;
        let n = limits.n_joints;
        for joint_idx in 0..n {
            if !tau_nm[joint_idx].is_finite() {
                return Some(Fault::NonFiniteTorque {
                    joint: joint_idx as u8,
                });
            }
        }
        let mut fault = None;
        for joint_idx in 0..n {
            let saturated = saturated_mask & (1 << joint_idx) != 0;
            let count = &mut self.saturated_cycles[joint_idx];
            *count = if saturated {
                count.saturating_add(1)
            } else {
                0
            };
            if fault.is_none()
                && limits.torque_saturation_cycles > 0
                && *count >= limits.torque_saturation_cycles
            {
                fault = Some(Fault::TorqueSaturated {
                    joint: joint_idx as u8,
                    cycles: *count,
                });
            }
        }
        for joint_idx in 0..n {
            let e = e_rad[joint_idx];
            let limit_rad = limits.following_error_rad[joint_idx];
            // A NaN error is a fault too.
            if e.is_nan() || e.abs() > limit_rad {
                return Some(Fault::FollowingError {
                    joint: joint_idx as u8,
                    e_rad: e,
                    limit_rad,
                });
            }
        }
        fault
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn limits() -> SafetyLimits {
        let mut limits = SafetyLimits::minimal(2, 3);
        limits.sensor_max_age_ns = 5_000_000;
        limits.encoder_frozen_cycles = 2;
        limits.encoder_frozen_min_velocity_rad_s = 0.01;
        limits.q_min_rad[..2].copy_from_slice(&[-1.0, -1.0]);
        limits.q_max_rad[..2].copy_from_slice(&[1.0, 1.0]);
        limits.qd_max_rad_s[..2].copy_from_slice(&[2.0, 2.0]);
        limits.following_error_rad[..2].copy_from_slice(&[0.1, 0.1]);
        limits.torque_saturation_cycles = 3;
        limits.deadline_misses = 2;
        limits.deadline_window_cycles = 4;
        limits
    }

    fn frame(q0: f64, qd0: f64) -> SensorFrame {
        let mut frame = SensorFrame::new(2);
        frame.q_rad[0] = q0;
        frame.qd_rad_s[0] = qd0;
        frame
    }

    fn input(frame: &SensorFrame) -> SensingInput<'_> {
        SensingInput {
            fresh: true,
            frame,
            consecutive_misses: 0,
            armed: true,
            age_ns: Some(100_000),
            overrun_last_cycle: false,
            backend: None,
        }
    }

    #[test]
    fn a_non_finite_or_out_of_limit_reference_is_a_bad_reference() {
        let monitors = Monitors::new(limits());
        let mut reference = ReferenceSample::ZERO;
        reference.q_rad[1] = 0.9;
        reference.qd_rad_s[1] = 1.9;
        assert_eq!(monitors.check_reference(&reference, false), None);
        let mut nan = reference;
        nan.qdd_rad_s2[1] = f64::NAN;
        let fault = monitors.check_reference(&nan, false).unwrap();
        assert_eq!(fault.code(), FAULT_BAD_REFERENCE);
        assert_eq!(fault.reaction(), Reaction::ControlledStop);
        assert_eq!(
            fault.to_string(),
            "joint 1 reference acceleration NaN rad/s^2 is not finite (not followed; stop from \
             the measured state)"
        );
        let mut beyond = reference;
        beyond.q_rad[0] = 1.5;
        assert_eq!(
            monitors
                .check_reference(&beyond, false)
                .unwrap()
                .to_string(),
            "joint 0 reference position 1.5000 rad outside [-1.0000, 1.0000] rad (not followed; \
             stop from the measured state)"
        );
        // The fault reaction's own stop may end past the limit that started it; only a
        // non-finite value counts there, and it cuts the torque.
        assert_eq!(monitors.check_reference(&beyond, true), None);
        let fault = monitors.check_reference(&nan, true).unwrap();
        assert_eq!(fault.reaction(), Reaction::TorqueOff);
    }

    #[test]
    fn good_frames_pass() {
        let mut monitors = Monitors::new(limits());
        for step in 0..10 {
            let frame = frame(0.01 * step as f64, 0.5);
            assert_eq!(monitors.check_sensing(&input(&frame)), None);
        }
    }

    #[test]
    fn header_nan_and_age() {
        let mut monitors = Monitors::new(limits());
        let mut bad = frame(0.0, 0.0);
        bad.header.n_joints = 3;
        assert_eq!(
            monitors.check_sensing(&input(&bad)),
            Some(Fault::AbiMismatch)
        );
        let mut nan = frame(0.0, 0.0);
        nan.qd_rad_s[1] = f64::INFINITY;
        let fault = monitors.check_sensing(&input(&nan)).unwrap();
        assert_eq!(fault, Fault::NonFiniteSensor { joint: 1 });
        assert_eq!(fault.code(), FAULT_NON_FINITE);
        assert_eq!(fault.reaction(), Reaction::TorqueOff);
        let old = frame(0.0, 0.0);
        let fault = monitors
            .check_sensing(&SensingInput {
                age_ns: Some(6_000_000),
                ..input(&old)
            })
            .unwrap();
        assert_eq!(fault.code(), FAULT_SENSOR_STALE);
        // Lockstep has no age.
        assert_eq!(
            monitors.check_sensing(&SensingInput {
                age_ns: None,
                ..input(&old)
            }),
            None
        );
    }

    #[test]
    fn misses_trip_only_when_armed() {
        let mut monitors = Monitors::new(limits());
        let frame = frame(0.0, 0.0);
        let missed = |misses, armed| SensingInput {
            fresh: false,
            consecutive_misses: misses,
            armed,
            ..input(&frame)
        };
        assert_eq!(monitors.check_sensing(&missed(2, true)), None);
        assert_eq!(monitors.check_sensing(&missed(9, false)), None);
        assert_eq!(
            monitors.check_sensing(&missed(3, true)),
            Some(Fault::SensorStale { misses: 3 })
        );
    }

    #[test]
    fn frozen_encoder_trips_after_the_configured_frames_only_while_moving() {
        let mut monitors = Monitors::new(limits());
        let moving = frame(0.2, 0.5);
        assert_eq!(monitors.check_sensing(&input(&moving)), None);
        assert_eq!(monitors.check_sensing(&input(&moving)), None); // 1 repeat
        let fault = monitors.check_sensing(&input(&moving)).unwrap(); // 2 repeats
        assert_eq!(fault.code(), FAULT_ENCODER_FROZEN);
        // At rest a repeated frame is normal.
        let mut monitors = Monitors::new(limits());
        let rest = frame(0.2, 0.0);
        for _ in 0..10 {
            assert_eq!(monitors.check_sensing(&input(&rest)), None);
        }
    }

    #[test]
    fn a_quantised_encoder_repeats_while_it_moves_less_than_two_steps() {
        // 4096 counts × gear 10 per revolution at 1 kHz (the shipped CAN config).
        let step_rad = core::f64::consts::TAU / 40_960.0;
        let mut limits = limits();
        limits.position_resolution_rad[..2].fill(step_rad);
        limits.period_s = 0.001;
        // The VM circle's slow start: 0.0156 rad/s is a tenth of a step per frame, so the
        // position legitimately repeats for ~10 frames.
        let slow = frame(0.2, 0.0156);
        let frames_for_two_steps = (2.0 * step_rad / (0.0156 * 0.001)).ceil() as usize;
        assert_eq!(frames_for_two_steps, 20);
        let mut monitors = Monitors::new(limits);
        for repeat in 0..frames_for_two_steps {
            assert_eq!(
                monitors.check_sensing(&input(&slow)),
                None,
                "repeat {repeat}"
            );
        }
        // Two steps of reported travel without a change: frozen.
        let fault = monitors.check_sensing(&input(&slow)).unwrap();
        assert_eq!(fault.code(), FAULT_ENCODER_FROZEN);
        // A new position restarts the count.
        let mut monitors = Monitors::new(limits);
        for _ in 0..15 {
            assert_eq!(monitors.check_sensing(&input(&slow)), None);
        }
        assert_eq!(
            monitors.check_sensing(&input(&frame(0.2 + step_rad, 0.0156))),
            None
        );
        for _ in 0..15 {
            assert_eq!(
                monitors.check_sensing(&input(&frame(0.2 + step_rad, 0.0156))),
                None
            );
        }
        // Fast motion (a step per frame and more) trips after the configured frames, as with
        // a continuous encoder.
        let mut monitors = Monitors::new(limits);
        let fast = frame(0.2, 0.5);
        assert_eq!(monitors.check_sensing(&input(&fast)), None);
        assert_eq!(monitors.check_sensing(&input(&fast)), None);
        assert_eq!(
            monitors
                .check_sensing(&input(&fast))
                .map(|fault| fault.code()),
            Some(FAULT_ENCODER_FROZEN)
        );
    }

    #[test]
    fn limits_plant_fault_and_backend() {
        let mut monitors = Monitors::new(limits());
        let fault = monitors.check_sensing(&input(&frame(1.5, 0.0))).unwrap();
        assert_eq!(fault.code(), FAULT_LIMIT_EXCEEDED);
        assert_eq!(fault.reaction(), Reaction::ControlledStop);
        let fault = monitors.check_sensing(&input(&frame(0.0, -2.5))).unwrap();
        assert_eq!(fault.code(), FAULT_VELOCITY_LIMIT);
        let mut plant = frame(0.0, 0.0);
        plant.joint_status[1] = JOINT_STATUS_FAULT;
        assert_eq!(
            monitors.check_sensing(&input(&plant)).unwrap().code(),
            FAULT_PLANT
        );
        let fault = monitors
            .check_sensing(&SensingInput {
                backend: Some(BackendFault::BusOff),
                ..input(&frame(0.3, 0.0))
            })
            .unwrap();
        assert_eq!(fault.code(), FAULT_BACKEND);
        assert_eq!(fault.reaction(), Reaction::TorqueOff);
        assert_eq!(fault.to_string(), "CAN bus-off");
    }

    #[test]
    fn deadline_misses_m_of_k() {
        let mut monitors = Monitors::new(limits());
        let frame = frame(0.0, 0.0);
        let cycle = |monitors: &mut Monitors, overrun| {
            monitors.check_sensing(&SensingInput {
                overrun_last_cycle: overrun,
                ..input(&frame)
            })
        };
        // 1 of 4, then the window slides past it.
        assert_eq!(cycle(&mut monitors, true), None);
        for _ in 0..4 {
            assert_eq!(cycle(&mut monitors, false), None);
        }
        assert_eq!(cycle(&mut monitors, true), None);
        assert_eq!(cycle(&mut monitors, false), None);
        let fault = cycle(&mut monitors, true).unwrap();
        assert_eq!(
            fault,
            Fault::DeadlineMisses {
                missed: 2,
                window: 4
            }
        );
    }

    #[test]
    fn output_monitors() {
        let mut monitors = Monitors::new(limits());
        let zero = [0.0; MAX_JOINTS];
        let mut tau = zero;
        tau[1] = f64::NAN;
        assert_eq!(
            monitors.check_output(&zero, &tau, 0),
            Some(Fault::NonFiniteTorque { joint: 1 })
        );
        let mut e = zero;
        e[0] = -0.2;
        let fault = monitors.check_output(&e, &zero, 0).unwrap();
        assert_eq!(fault.code(), FAULT_FOLLOWING_ERROR);
        assert!(fault.to_string().contains("joint 0"), "{fault}");
        e[0] = f64::NAN;
        assert!(monitors.check_output(&e, &zero, 0).is_some());
        assert_eq!(monitors.check_output(&zero, &zero, 0b10), None);
        assert_eq!(monitors.check_output(&zero, &zero, 0b10), None);
        assert_eq!(
            monitors.check_output(&zero, &zero, 0b10),
            Some(Fault::TorqueSaturated {
                joint: 1,
                cycles: 3
            })
        );
        assert_eq!(monitors.check_output(&zero, &zero, 0), None);
    }

    #[test]
    fn rest_needs_the_plan_ended_and_slow_joints_for_n_frames_else_times_out() {
        let mut limits = SafetyLimits::minimal(2, 3);
        limits.rest_velocity_rad_s = 0.01;
        limits.rest_cycles = 3;
        limits.stop_timeout_s = 1.0;
        let mut rest = RestMonitor::new();
        // The plan has ended but the shoulder still moves at 7 rad/s: moving.
        assert_eq!(
            rest.update(&limits, true, &[7.0, 0.0], true, 0.1),
            StopProgress::Moving
        );
        // Slow, but the plan still runs: moving, however long.
        for _ in 0..5 {
            assert_eq!(
                rest.update(&limits, true, &[0.001, -0.002], false, 0.0),
                StopProgress::Moving
            );
        }
        assert_eq!(
            rest.update(&limits, true, &[0.001, -0.002], true, 0.0),
            StopProgress::AtRest
        );
        // One fast frame starts the count again; missed frames do not count.
        rest.reset();
        rest.update(&limits, true, &[0.0, 0.0], true, 0.0);
        rest.update(&limits, true, &[0.0, 0.02], true, 0.0);
        rest.update(&limits, false, &[0.0, 0.0], true, 0.0);
        rest.update(&limits, true, &[0.0, 0.0], true, 0.0);
        assert_eq!(
            rest.update(&limits, true, &[0.0, 0.0], true, 0.0),
            StopProgress::Moving
        );
        assert_eq!(
            rest.update(&limits, true, &[0.0, 0.0], true, 0.0),
            StopProgress::AtRest
        );
        // Still moving when the timeout passes: the fault names the fastest joint.
        rest.reset();
        match rest.update(&limits, true, &[0.5, -7.0], true, 1.0) {
            StopProgress::TimedOut(fault) => {
                assert_eq!(fault.code(), FAULT_STOP_TIMEOUT);
                assert_eq!(fault.reaction(), Reaction::TorqueOff);
                assert!(matches!(
                    fault,
                    Fault::StopTimeout { joint: 1, qd_rad_s, .. } if qd_rad_s == -7.0
                ));
            }
            other => panic!("{other:?}"),
        }
        // NaN is never at rest.
        rest.reset();
        for _ in 0..5 {
            assert_ne!(
                rest.update(&limits, true, &[f64::NAN, 0.0], true, 0.5),
                StopProgress::AtRest
            );
        }
    }
}
