//! The daemon's state machine as a pure function of one cycle's inputs and its own state.
//!
//! ```text
//!            first valid frame          Start (trajectory ready)
//!   Init ────────────────────▶ Ready ───────────────────────────▶ Running
//!    │                          ▲  ▲ ◀── trajectory done ────────────┤
//!    │                          │  └──── stop done ◀── Stopping ◀────┘ Stop (or SIGTERM)
//!    │ header / NaN             │ ResetFault (valid frame, stop reaction finished)
//!    └───────────────────────▶ Fault ◀── any monitor fault or EStop, from every state
//! ```
//!
//! | from | event | to | torque |
//! |---|---|---|---|
//! | Init | first valid sensor frame | Ready (hold the measured position) | on |
//! | Ready | Start, a trajectory is prepared | Running | on |
//! | Running | trajectory done | Ready (hold its end) | on |
//! | Running | Stop / SIGTERM | Stopping (time-scaled deceleration along the path) | on |
//! | Stopping | plan ended and measured at rest ([`crate::monitors::RestMonitor`]) | Ready | on |
//! | Stopping or Fault (stopping) | not at rest `stop_timeout_s` after the plan ended | Fault (`FAULT_STOP_TIMEOUT`, or escalated) | off at once |
//! | Fault (stopping) | soft position limit crossed (stop not started by one) | Fault (escalated) | off at once |
//! | any | monitor fault, reaction *torque off* (sensing invalid, NaN torque, E-stop, backend) | Fault | off at once |
//! | any but Fault | monitor fault, reaction *controlled stop* (sensing valid) | Fault, jerk-limited stop from the measured state | on during the stop, then off (`safety.torque_off_after_stop`) or hold |
//! | Fault (stopping/holding) | a torque-off fault | Fault (escalated) | off at once |
//! | Fault | ResetFault with a valid frame, stop finished | Ready (hold the measured position, controller re-seeded) | on |
//!
//! A fault wins over any request of the same cycle. Every transition carries a [`Reason`]
//! (with the monitor's [`Fault`] and its numbers); the RT thread queues it on the event ring,
//! the supervisor thread logs it, and the telemetry carries `state` and `fault_code`.
//!
//! No I/O, no clock, no allocation: the RT thread calls [`Supervisor::step`] every cycle with
//! the sensing monitors' verdict, and [`Supervisor::output_fault`] after the control step with
//! the output monitors' verdict (see [`crate::monitors`]), and acts on the [`Transition`]s.

use core::fmt;

use tdcim_shm_types::{
    FAULT_ESTOP, FAULT_LIMIT_EXCEEDED, FAULT_NONE, STATE_FAULT, STATE_INIT, STATE_READY,
    STATE_RUNNING, STATE_STOPPING,
};

use crate::monitors::{Fault, Reaction, StopProgress};

/// The daemon's state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum State {
    /// No valid sensor frame seen yet; torque off.
    Init,
    /// Holding a fixed setpoint.
    Ready,
    /// Following a trajectory (possibly paused by Hold).
    Running,
    /// Decelerating along the path to rest.
    Stopping,
    /// Faulted: a controlled stop in progress, a hold, or torque off, until ResetFault.
    Fault,
}

impl State {
    /// The ABI value (`STATE_*`).
    pub const fn as_u32(self) -> u32 {
        match self {
            State::Init => STATE_INIT,
            State::Ready => STATE_READY,
            State::Running => STATE_RUNNING,
            State::Stopping => STATE_STOPPING,
            State::Fault => STATE_FAULT,
        }
    }

    /// Whether torque is applied in this state outside a fault reaction (see
    /// [`Supervisor::torque_on`]).
    pub const fn torque_on(self) -> bool {
        matches!(self, State::Ready | State::Running | State::Stopping)
    }
}

/// What the torque does while in Fault.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FaultTorque {
    /// Torque off.
    Off,
    /// The controlled stop is running.
    Stopping,
    /// The stop is done; holding its end with torque on (`torque_off_after_stop = false`).
    Holding,
}

/// An operator request for this cycle.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Request {
    /// Run the prepared trajectory.
    Start,
    /// Controlled stop: decelerate to rest, then hold.
    Stop,
    /// Pause the trajectory clock.
    Hold,
    /// Resume after Hold.
    Resume,
    /// Torque off at once, Fault.
    EStop,
    /// Leave Fault for Ready, holding the measured position.
    ResetFault,
}

impl Request {
    /// Whether the request may act in `state`: the one rule, applied by the supervisor and
    /// asked by the gateway before a request reaches the RT thread. What the moment must also
    /// offer (a prepared trajectory for Start; a valid frame and a finished reaction stop for
    /// ResetFault) the supervisor checks when the request arrives.
    pub const fn allowed_in(self, state: State) -> bool {
        match self {
            Request::EStop => true,
            Request::Start => matches!(state, State::Ready),
            Request::Stop => matches!(state, State::Ready | State::Running | State::Stopping),
            Request::Hold | Request::Resume => matches!(state, State::Running),
            Request::ResetFault => matches!(state, State::Fault),
        }
    }
}

/// A ResetFault waits this many cycles for a valid fresh sensor frame (the supervisor re-arms
/// only on one), then is rejected ([`Gated::ResetExpired`]).
pub const RESET_WAIT_CYCLES: u32 = 100;

/// What [`RequestGate::take`] lets through this cycle.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Gated {
    /// This request (or none) goes to [`Supervisor::step`].
    Request(Option<Request>),
    /// The pending ResetFault waited this many cycles without a valid frame: dropped.
    ResetExpired(u32),
}

/// The request of the cycle boundary and the two that wait for a frame: a ResetFault waits
/// (bounded) for a valid fresh frame, the autostart Start for the first one. What a request
/// may do is then [`Request::allowed_in`]'s and the supervisor's to decide.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RequestGate {
    pending: Option<Request>,
    reset_wait_cycles: u32,
    /// The `--start` (autostart) request waits in Init for the first valid sensor frame: the
    /// plant may publish its first frame a few cycles after the loop starts.
    autostart_waiting: bool,
}

impl RequestGate {
    /// With `autostart`, a Start waits for the first valid frame.
    pub const fn new(autostart: bool) -> RequestGate {
        RequestGate {
            pending: if autostart {
                Some(Request::Start)
            } else {
                None
            },
            reset_wait_cycles: 0,
            autostart_waiting: autostart,
        }
    }

    /// A request for the next cycle boundary (the last one wins).
    pub fn put(&mut self, request: Request) {
        self.pending = Some(request);
    }

    /// The request the supervisor sees this cycle, in `state` with a `valid` fresh frame (or
    /// not).
    pub fn take(&mut self, state: State, valid: bool) -> Gated {
        let mut request = self.pending.take();
        let mut gated = Gated::Request(None);
        if request == Some(Request::ResetFault) && state == State::Fault {
            if valid {
                self.reset_wait_cycles = 0;
            } else if self.reset_wait_cycles < RESET_WAIT_CYCLES {
                self.reset_wait_cycles += 1;
                self.pending = request.take();
            } else {
                gated = Gated::ResetExpired(self.reset_wait_cycles);
                self.reset_wait_cycles = 0;
                request = None;
            }
        } else if request == Some(Request::Start)
            && self.autostart_waiting
            && state == State::Init
            && !valid
        {
            // No first frame yet: the supervisor stays in Init this cycle. With the first
            // frame the request goes through (Init -> Ready -> Running in that same cycle).
            self.pending = request.take();
        } else if request.is_some() {
            self.reset_wait_cycles = 0;
        }
        if state != State::Init {
            self.autostart_waiting = false;
        }
        match gated {
            Gated::ResetExpired(_) => gated,
            Gated::Request(_) => Gated::Request(request),
        }
    }
}

/// What the supervisor sees in one cycle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CycleInput {
    /// A new sensor frame arrived this cycle, its header matches (magic, ABI, joint count)
    /// and every used position and velocity is finite.
    pub sensor_valid: bool,
    /// The sensing monitors' verdict for this cycle.
    pub fault: Option<Fault>,
    /// The operator's request, if any.
    pub request: Option<Request>,
    /// A trajectory is prepared (Start is allowed).
    pub trajectory_ready: bool,
    /// The running trajectory reached its end this cycle.
    pub trajectory_done: bool,
    /// Whether the stop in progress (Stopping, or the fault reaction's) has finished: its
    /// plan has ended and the measured velocities are at rest (`AtRest`, decided by
    /// [`crate::motion::Motion::stop_progress`]); `TimedOut` cuts the torque.
    pub stop_progress: StopProgress,
}

impl CycleInput {
    /// A quiet cycle with a fresh, valid frame.
    pub const GOOD: CycleInput = CycleInput {
        sensor_valid: true,
        fault: None,
        request: None,
        trajectory_ready: false,
        trajectory_done: false,
        stop_progress: StopProgress::Moving,
    };
}

/// One state change and why.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transition {
    /// State before.
    pub from: State,
    /// State after.
    pub to: State,
    /// The fault code when `to` is Fault, else `FAULT_NONE`.
    pub fault_code: u32,
    /// Why, for the log.
    pub reason: Reason,
    /// What the torque does after it (in Fault; `Off` otherwise when torque is off).
    pub torque: FaultTorque,
}

/// Why a transition happened.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Reason {
    /// The first valid sensor frame.
    FirstSensorFrame,
    /// An operator request.
    Requested(Request),
    /// The trajectory ended.
    TrajectoryDone,
    /// The controlled stop came to rest.
    StopDone,
    /// A monitor tripped.
    Fault(Fault),
    /// During a fault's controlled stop or hold, a monitor that needs torque off tripped.
    Escalated(Fault),
    /// The fault reaction's controlled stop came to rest (then torque off, or hold).
    ReactionStopDone,
}

impl fmt::Display for Reason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Reason::FirstSensorFrame => write!(f, "first valid sensor frame"),
            Reason::Requested(request) => write!(f, "{request:?} requested"),
            Reason::TrajectoryDone => write!(f, "trajectory done"),
            Reason::StopDone => write!(f, "controlled stop at rest"),
            Reason::Fault(fault) => write!(f, "{fault}"),
            Reason::Escalated(fault) => write!(f, "during the fault reaction: {fault}"),
            Reason::ReactionStopDone => write!(f, "fault reaction: stop at rest"),
        }
    }
}

/// The transitions of one cycle (at most three chain: e.g. Init → Ready → Running).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transitions {
    items: [Option<Transition>; 3],
    /// A request that was not allowed in the state it met.
    pub rejected: Option<Request>,
}

impl Transitions {
    const NONE: Transitions = Transitions {
        items: [None; 3],
        rejected: None,
    };

    fn push(&mut self, transition: Transition) {
        if let Some(slot) = self.items.iter_mut().find(|slot| slot.is_none()) {
            *slot = Some(transition);
        }
    }

    /// The transitions, in order.
    pub fn iter(&self) -> impl Iterator<Item = &Transition> {
        self.items.iter().flatten()
    }
}

/// The state machine.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Supervisor {
    state: State,
    fault_code: u32,
    holding: bool,
    fault_torque: FaultTorque,
    torque_off_after_stop: bool,
}

impl Supervisor {
    /// Starts in Init; `torque_off_after_stop` chooses what follows a fault's controlled stop.
    pub const fn new(torque_off_after_stop: bool) -> Supervisor {
        Supervisor {
            state: State::Init,
            fault_code: FAULT_NONE,
            holding: false,
            fault_torque: FaultTorque::Off,
            torque_off_after_stop,
        }
    }

    /// The current state.
    pub const fn state(&self) -> State {
        self.state
    }

    /// The active fault code (`FAULT_NONE` outside Fault).
    pub const fn fault_code(&self) -> u32 {
        self.fault_code
    }

    /// Whether the trajectory clock is paused (Hold).
    pub const fn holding(&self) -> bool {
        self.holding
    }

    /// What the torque does in Fault.
    pub const fn fault_torque(&self) -> FaultTorque {
        self.fault_torque
    }

    /// Whether torque is applied now (the state's, or a fault reaction's stop or hold).
    pub const fn torque_on(&self) -> bool {
        match self.state {
            State::Fault => !matches!(self.fault_torque, FaultTorque::Off),
            state => state.torque_on(),
        }
    }

    fn go(&mut self, out: &mut Transitions, to: State, fault_code: u32, reason: Reason) {
        if to == State::Fault {
            // A fresh fault's torque is set by the caller (`enter_fault`); leaving Fault
            // always ends the reaction.
        } else {
            self.fault_torque = FaultTorque::Off;
        }
        out.push(Transition {
            from: self.state,
            to,
            fault_code,
            reason,
            torque: self.fault_torque,
        });
        self.state = to;
        self.fault_code = fault_code;
        if to != State::Running {
            self.holding = false;
        }
    }

    /// Applies a monitor's verdict; returns whether the state is (now) Fault.
    fn enter_fault(&mut self, out: &mut Transitions, fault: Fault) -> bool {
        let reaction = fault.reaction();
        if self.state != State::Fault {
            self.fault_torque = match reaction {
                Reaction::TorqueOff => FaultTorque::Off,
                // Before the first valid frame there is no torque to stop with.
                Reaction::ControlledStop if self.state == State::Init => FaultTorque::Off,
                Reaction::ControlledStop => FaultTorque::Stopping,
            };
            self.go(out, State::Fault, fault.code(), Reason::Fault(fault));
            return true;
        }
        // A soft limit crossed during the reaction's stop: the stop does not hold the arm
        // (an external force, a torque limit too low); cut the torque. A stop that a soft
        // limit started is judged by its rest monitor instead.
        let limit_during_stop = matches!(fault, Fault::PositionLimit { .. })
            && self.fault_torque == FaultTorque::Stopping
            && self.fault_code != FAULT_LIMIT_EXCEEDED;
        if (reaction == Reaction::TorqueOff || limit_during_stop)
            && self.fault_torque != FaultTorque::Off
        {
            self.fault_torque = FaultTorque::Off;
            let code = self.fault_code;
            self.go(out, State::Fault, code, Reason::Escalated(fault));
        }
        true
    }

    /// Judges one cycle, before the reference and the control step.
    pub fn step(&mut self, input: &CycleInput) -> Transitions {
        let mut out = Transitions::NONE;
        // Monitors first: a fault wins over any request (but an E-stop still cuts the torque
        // of a controlled stop).
        if let Some(fault) = input.fault {
            self.enter_fault(&mut out, fault);
            match input.request {
                Some(Request::EStop) => {
                    self.enter_fault(&mut out, Fault::EStop);
                }
                Some(request) => out.rejected = Some(request),
                None => {}
            }
            return out;
        }
        let valid_frame = input.sensor_valid;
        if self.state == State::Init && valid_frame {
            self.go(&mut out, State::Ready, FAULT_NONE, Reason::FirstSensorFrame);
        }
        if let Some(request) = input.request {
            let reason = Reason::Requested(request);
            match (self.state, request) {
                _ if !request.allowed_in(self.state) => out.rejected = Some(request),
                (State::Fault, Request::EStop) => {
                    if self.fault_torque != FaultTorque::Off {
                        self.fault_torque = FaultTorque::Off;
                        self.go(&mut out, State::Fault, FAULT_ESTOP, reason);
                    }
                }
                (_, Request::EStop) => {
                    self.fault_torque = FaultTorque::Off;
                    self.go(&mut out, State::Fault, FAULT_ESTOP, reason)
                }
                (State::Ready, Request::Start) if input.trajectory_ready => {
                    self.go(&mut out, State::Running, FAULT_NONE, reason)
                }
                (State::Running, Request::Stop) => {
                    self.go(&mut out, State::Stopping, FAULT_NONE, reason)
                }
                // Ready or Stopping: nothing (more) to stop.
                (_, Request::Stop) => {}
                (_, Request::Hold) => self.holding = true,
                (_, Request::Resume) => self.holding = false,
                (State::Fault, Request::ResetFault)
                    if valid_frame && self.fault_torque != FaultTorque::Stopping =>
                {
                    self.go(&mut out, State::Ready, FAULT_NONE, reason)
                }
                _ => out.rejected = Some(request),
            }
        }
        let at_rest = input.stop_progress == StopProgress::AtRest;
        match self.state {
            State::Running if input.trajectory_done => {
                self.go(&mut out, State::Ready, FAULT_NONE, Reason::TrajectoryDone)
            }
            State::Stopping | State::Fault
                if let StopProgress::TimedOut(fault) = input.stop_progress
                    && (self.state == State::Stopping
                        || self.fault_torque == FaultTorque::Stopping) =>
            {
                self.enter_fault(&mut out, fault);
            }
            State::Stopping if at_rest => {
                self.go(&mut out, State::Ready, FAULT_NONE, Reason::StopDone)
            }
            State::Fault if self.fault_torque == FaultTorque::Stopping && at_rest => {
                self.fault_torque = if self.torque_off_after_stop {
                    FaultTorque::Off
                } else {
                    FaultTorque::Holding
                };
                let code = self.fault_code;
                self.go(&mut out, State::Fault, code, Reason::ReactionStopDone);
            }
            _ => {}
        }
        out
    }

    /// The output monitors tripped after the control step (a non-finite torque is not sent).
    pub fn output_fault(&mut self, fault: Fault) -> Transitions {
        let mut out = Transitions::NONE;
        self.enter_fault(&mut out, fault);
        out
    }

    /// The control step produced a non-finite torque on `joint`: Fault, torque off.
    pub fn non_finite_torque(&mut self, joint: u8) -> Transitions {
        self.output_fault(Fault::NonFiniteTorque { joint })
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use tdcim_shm_types::{FAULT_FOLLOWING_ERROR, FAULT_NON_FINITE, FAULT_SENSOR_STALE};

    fn states(transitions: &Transitions) -> Vec<(State, State)> {
        transitions.iter().map(|t| (t.from, t.to)).collect()
    }

    #[test]
    fn first_frame_and_start_chain_in_one_cycle() {
        let mut supervisor = Supervisor::new(true);
        let out = supervisor.step(&CycleInput {
            request: Some(Request::Start),
            trajectory_ready: true,
            ..CycleInput::GOOD
        });
        assert_eq!(
            states(&out),
            [(State::Init, State::Ready), (State::Ready, State::Running)]
        );
    }

    #[test]
    fn start_without_trajectory_is_rejected() {
        let mut supervisor = Supervisor::new(true);
        let out = supervisor.step(&CycleInput {
            request: Some(Request::Start),
            ..CycleInput::GOOD
        });
        assert_eq!(out.rejected, Some(Request::Start));
        assert_eq!(supervisor.state(), State::Ready);
    }

    #[test]
    fn sensor_loss_faults_after_the_configured_misses_and_reset_returns_to_ready() {
        let mut supervisor = Supervisor::new(true);
        supervisor.step(&CycleInput::GOOD);
        supervisor.step(&CycleInput {
            sensor_valid: false,
            ..CycleInput::GOOD
        });
        assert_eq!(supervisor.state(), State::Ready);
        supervisor.step(&CycleInput {
            sensor_valid: false,
            fault: Some(Fault::SensorStale { misses: 3 }),
            ..CycleInput::GOOD
        });
        assert_eq!(supervisor.state(), State::Fault);
        assert_eq!(supervisor.fault_code(), FAULT_SENSOR_STALE);
        // Reset needs a valid frame.
        let out = supervisor.step(&CycleInput {
            sensor_valid: false,
            fault: Some(Fault::SensorStale { misses: 4 }),
            request: Some(Request::ResetFault),
            ..CycleInput::GOOD
        });
        assert_eq!(out.rejected, Some(Request::ResetFault));
        supervisor.step(&CycleInput {
            request: Some(Request::ResetFault),
            ..CycleInput::GOOD
        });
        assert_eq!(supervisor.state(), State::Ready);
        assert_eq!(supervisor.fault_code(), FAULT_NONE);
    }

    #[test]
    fn nan_sensing_estop_and_nan_torque_fault() {
        let mut supervisor = Supervisor::new(true);
        supervisor.step(&CycleInput::GOOD);
        supervisor.step(&CycleInput {
            sensor_valid: false,
            fault: Some(Fault::NonFiniteSensor { joint: 0 }),
            ..CycleInput::GOOD
        });
        assert_eq!(supervisor.fault_code(), FAULT_NON_FINITE);

        let mut supervisor = Supervisor::new(true);
        supervisor.step(&CycleInput::GOOD);
        supervisor.step(&CycleInput {
            request: Some(Request::EStop),
            ..CycleInput::GOOD
        });
        assert_eq!(supervisor.fault_code(), FAULT_ESTOP);

        let mut supervisor = Supervisor::new(true);
        supervisor.step(&CycleInput::GOOD);
        supervisor.non_finite_torque(0);
        assert_eq!(supervisor.fault_code(), FAULT_NON_FINITE);
        assert_eq!(supervisor.state(), State::Fault);
        assert!(!supervisor.state().torque_on());
    }

    #[test]
    fn run_hold_stop_cycle() {
        let mut supervisor = Supervisor::new(true);
        let start = CycleInput {
            request: Some(Request::Start),
            trajectory_ready: true,
            ..CycleInput::GOOD
        };
        supervisor.step(&start);
        supervisor.step(&CycleInput {
            request: Some(Request::Hold),
            ..CycleInput::GOOD
        });
        assert!(supervisor.holding());
        supervisor.step(&CycleInput {
            request: Some(Request::Resume),
            ..CycleInput::GOOD
        });
        assert!(!supervisor.holding());
        supervisor.step(&CycleInput {
            request: Some(Request::Stop),
            ..CycleInput::GOOD
        });
        assert_eq!(supervisor.state(), State::Stopping);
        // The plan runs, or the joints still move: not done.
        supervisor.step(&CycleInput::GOOD);
        assert_eq!(supervisor.state(), State::Stopping);
        supervisor.step(&CycleInput {
            stop_progress: StopProgress::AtRest,
            ..CycleInput::GOOD
        });
        assert_eq!(supervisor.state(), State::Ready);
        supervisor.step(&start);
        supervisor.step(&CycleInput {
            trajectory_done: true,
            ..CycleInput::GOOD
        });
        assert_eq!(supervisor.state(), State::Ready);
    }

    #[test]
    fn controlled_stop_then_torque_off_or_hold_and_escalation() {
        let following = Fault::FollowingError {
            joint: 0,
            e_rad: 0.2,
            limit_rad: 0.1,
        };
        for torque_off in [true, false] {
            let mut supervisor = Supervisor::new(torque_off);
            supervisor.step(&CycleInput::GOOD);
            let out = supervisor.output_fault(following);
            assert_eq!(supervisor.state(), State::Fault);
            assert_eq!(supervisor.fault_code(), FAULT_FOLLOWING_ERROR);
            assert!(matches!(
                out.iter().next().map(|t| t.reason),
                Some(Reason::Fault(Fault::FollowingError { .. }))
            ));
            // The stop runs with torque on; reset is refused until it is done.
            assert!(supervisor.torque_on());
            let out = supervisor.step(&CycleInput {
                request: Some(Request::ResetFault),
                ..CycleInput::GOOD
            });
            assert_eq!(out.rejected, Some(Request::ResetFault));
            // The monitor keeps reporting: no new transition.
            let out = supervisor.step(&CycleInput {
                fault: Some(following),
                ..CycleInput::GOOD
            });
            assert_eq!(out.iter().count(), 0);
            // Still moving (or the plan still running): not done.
            let out = supervisor.step(&CycleInput::GOOD);
            assert_eq!(out.iter().count(), 0);
            assert_eq!(supervisor.fault_torque(), FaultTorque::Stopping);
            let out = supervisor.step(&CycleInput {
                stop_progress: StopProgress::AtRest,
                ..CycleInput::GOOD
            });
            assert_eq!(
                out.iter().next().map(|t| t.reason),
                Some(Reason::ReactionStopDone)
            );
            assert_eq!(supervisor.torque_on(), !torque_off);
            assert_eq!(supervisor.fault_code(), FAULT_FOLLOWING_ERROR);
            supervisor.step(&CycleInput {
                request: Some(Request::ResetFault),
                ..CycleInput::GOOD
            });
            assert_eq!(supervisor.state(), State::Ready);
            assert!(supervisor.torque_on());
        }
        // Sensing lost during the stop: torque off at once, the first cause kept.
        let mut supervisor = Supervisor::new(false);
        supervisor.step(&CycleInput::GOOD);
        supervisor.output_fault(following);
        let out = supervisor.step(&CycleInput {
            sensor_valid: false,
            fault: Some(Fault::SensorStale { misses: 3 }),
            ..CycleInput::GOOD
        });
        assert!(matches!(
            out.iter().next().map(|t| t.reason),
            Some(Reason::Escalated(Fault::SensorStale { .. }))
        ));
        assert!(!supervisor.torque_on());
        assert_eq!(supervisor.fault_code(), FAULT_FOLLOWING_ERROR);
        // An E-stop during a stop cuts the torque too.
        let mut supervisor = Supervisor::new(false);
        supervisor.step(&CycleInput::GOOD);
        supervisor.output_fault(following);
        supervisor.step(&CycleInput {
            request: Some(Request::EStop),
            ..CycleInput::GOOD
        });
        assert!(!supervisor.torque_on());
    }

    #[test]
    fn sensing_faults_cut_torque_at_once() {
        let mut supervisor = Supervisor::new(true);
        supervisor.step(&CycleInput::GOOD);
        supervisor.step(&CycleInput {
            fault: Some(Fault::EncoderFrozen {
                frames: 2,
                qd_rad_s: 0.1,
            }),
            request: Some(Request::Start),
            ..CycleInput::GOOD
        });
        assert_eq!(supervisor.state(), State::Fault);
        assert!(!supervisor.torque_on());
    }

    fn timeout() -> Fault {
        Fault::StopTimeout {
            joint: 0,
            qd_rad_s: 7.0,
            rest_rad_s: 0.01,
            after_s: 1.0,
        }
    }

    #[test]
    fn a_fault_stop_that_does_not_come_to_rest_times_out_to_torque_off() {
        let mut supervisor = Supervisor::new(false);
        supervisor.step(&CycleInput::GOOD);
        supervisor.output_fault(Fault::FollowingError {
            joint: 0,
            e_rad: 0.2,
            limit_rad: 0.1,
        });
        assert_eq!(supervisor.fault_torque(), FaultTorque::Stopping);
        let out = supervisor.step(&CycleInput {
            stop_progress: StopProgress::TimedOut(timeout()),
            ..CycleInput::GOOD
        });
        let transition = out.iter().next().copied().unwrap();
        assert_eq!(transition.reason, Reason::Escalated(timeout()));
        assert_eq!(transition.torque, FaultTorque::Off);
        assert!(!supervisor.torque_on());
        // The first cause is kept; never "stop at rest" afterwards.
        assert_eq!(supervisor.fault_code(), FAULT_FOLLOWING_ERROR);
        let out = supervisor.step(&CycleInput {
            stop_progress: StopProgress::AtRest,
            ..CycleInput::GOOD
        });
        assert_eq!(out.iter().count(), 0);
    }

    #[test]
    fn an_operator_stop_that_does_not_come_to_rest_faults_with_torque_off() {
        let mut supervisor = Supervisor::new(true);
        supervisor.step(&CycleInput {
            trajectory_ready: true,
            request: Some(Request::Start),
            ..CycleInput::GOOD
        });
        supervisor.step(&CycleInput {
            request: Some(Request::Stop),
            ..CycleInput::GOOD
        });
        assert_eq!(supervisor.state(), State::Stopping);
        supervisor.step(&CycleInput {
            stop_progress: StopProgress::TimedOut(timeout()),
            ..CycleInput::GOOD
        });
        assert_eq!(supervisor.state(), State::Fault);
        assert_eq!(supervisor.fault_code(), tdcim_shm_types::FAULT_STOP_TIMEOUT);
        assert!(!supervisor.torque_on());
    }

    #[test]
    fn a_soft_limit_crossed_during_a_fault_stop_cuts_the_torque() {
        let limit = Fault::PositionLimit {
            joint: 0,
            q_rad: 2.6,
            min_rad: -2.5,
            max_rad: 2.5,
        };
        let mut supervisor = Supervisor::new(false);
        supervisor.step(&CycleInput::GOOD);
        supervisor.output_fault(Fault::FollowingError {
            joint: 0,
            e_rad: 0.2,
            limit_rad: 0.1,
        });
        let out = supervisor.step(&CycleInput {
            fault: Some(limit),
            ..CycleInput::GOOD
        });
        assert_eq!(
            out.iter().next().map(|t| t.reason),
            Some(Reason::Escalated(limit))
        );
        assert!(!supervisor.torque_on());
        assert_eq!(supervisor.fault_code(), FAULT_FOLLOWING_ERROR);
        // A stop started by the soft limit itself keeps running (its rest monitor judges it).
        let mut supervisor = Supervisor::new(false);
        supervisor.step(&CycleInput::GOOD);
        supervisor.step(&CycleInput {
            fault: Some(limit),
            ..CycleInput::GOOD
        });
        assert_eq!(supervisor.fault_torque(), FaultTorque::Stopping);
        supervisor.step(&CycleInput {
            fault: Some(limit),
            ..CycleInput::GOOD
        });
        assert_eq!(supervisor.fault_torque(), FaultTorque::Stopping);
    }
}
