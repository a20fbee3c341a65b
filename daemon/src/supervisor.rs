//! The daemon's state machine as a pure function of one cycle's inputs and its own state:
//! Init → Ready (holding) → Running → Stopping → Ready, and Fault on sensor loss, invalid or
//! non-finite sensing, a non-finite torque or an E-stop; ResetFault returns to Ready.
//!
//! No I/O, no clock, no allocation: the RT thread calls [`Supervisor::step`] every cycle and
//! acts on the [`Transition`]s it reports. The safety issue extends the monitors here.

use tdcim_shm_types::{
    FAULT_ABI_MISMATCH, FAULT_ESTOP, FAULT_NON_FINITE, FAULT_NONE, FAULT_SENSOR_STALE, STATE_FAULT,
    STATE_INIT, STATE_READY, STATE_RUNNING, STATE_STOPPING,
};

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
    /// Torque off until ResetFault.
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

    /// Whether torque is applied in this state.
    pub const fn torque_on(self) -> bool {
        matches!(self, State::Ready | State::Running | State::Stopping)
    }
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

/// What the supervisor sees in one cycle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CycleInput {
    /// A new sensor frame arrived this cycle.
    pub sensor_fresh: bool,
    /// The frame's header matches (magic, ABI, joint count).
    pub sensor_header_ok: bool,
    /// Every used position and velocity is finite.
    pub sensor_finite: bool,
    /// Cycles in a row without a fresh frame (0 when fresh).
    pub consecutive_misses: u32,
    /// The operator's request, if any.
    pub request: Option<Request>,
    /// A trajectory is prepared (Start is allowed).
    pub trajectory_ready: bool,
    /// The running trajectory reached its end this cycle.
    pub trajectory_done: bool,
    /// The controlled stop came to rest this cycle.
    pub stop_done: bool,
}

impl CycleInput {
    /// A quiet cycle with a fresh, valid frame.
    pub const GOOD: CycleInput = CycleInput {
        sensor_fresh: true,
        sensor_header_ok: true,
        sensor_finite: true,
        consecutive_misses: 0,
        request: None,
        trajectory_ready: false,
        trajectory_done: false,
        stop_done: false,
    };
}

/// One state change and why.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Transition {
    /// State before.
    pub from: State,
    /// State after.
    pub to: State,
    /// The fault code when `to` is Fault, else `FAULT_NONE`.
    pub fault_code: u32,
    /// Why, for the log.
    pub reason: Reason,
}

/// Why a transition happened.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reason {
    /// The first valid sensor frame.
    FirstSensorFrame,
    /// An operator request.
    Requested(Request),
    /// The trajectory ended.
    TrajectoryDone,
    /// The controlled stop came to rest.
    StopDone,
    /// Too many cycles without a sensor frame.
    SensorStale,
    /// A frame with a wrong header.
    AbiMismatch,
    /// A non-finite measurement.
    NonFiniteSensor,
    /// The controller produced a non-finite torque.
    NonFiniteTorque,
}

/// The transitions of one cycle (at most three chain: e.g. Init → Ready → Running).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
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
    sensor_timeout_cycles: u32,
}

impl Supervisor {
    /// Starts in Init; `sensor_timeout_cycles` misses in a row make a fault.
    pub const fn new(sensor_timeout_cycles: u32) -> Supervisor {
        Supervisor {
            state: State::Init,
            fault_code: FAULT_NONE,
            holding: false,
            sensor_timeout_cycles,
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

    fn go(&mut self, out: &mut Transitions, to: State, fault_code: u32, reason: Reason) {
        out.push(Transition {
            from: self.state,
            to,
            fault_code,
            reason,
        });
        self.state = to;
        self.fault_code = fault_code;
        if to != State::Running {
            self.holding = false;
        }
    }

    /// Judges one cycle, before the reference and the control step.
    pub fn step(&mut self, input: &CycleInput) -> Transitions {
        let mut out = Transitions::NONE;
        // Monitors first: a fault wins over any request.
        if self.state != State::Fault {
            let fault = if input.sensor_fresh && !input.sensor_header_ok {
                Some((FAULT_ABI_MISMATCH, Reason::AbiMismatch))
            } else if input.sensor_fresh && !input.sensor_finite {
                Some((FAULT_NON_FINITE, Reason::NonFiniteSensor))
            } else if self.state != State::Init
                && input.consecutive_misses >= self.sensor_timeout_cycles
            {
                Some((FAULT_SENSOR_STALE, Reason::SensorStale))
            } else {
                None
            };
            if let Some((code, reason)) = fault {
                self.go(&mut out, State::Fault, code, reason);
                if let Some(request) = input.request
                    && request != Request::EStop
                {
                    out.rejected = Some(request);
                }
                return out;
            }
        }
        let valid_frame = input.sensor_fresh && input.sensor_header_ok && input.sensor_finite;
        if self.state == State::Init && valid_frame {
            self.go(&mut out, State::Ready, FAULT_NONE, Reason::FirstSensorFrame);
        }
        if let Some(request) = input.request {
            let reason = Reason::Requested(request);
            match (self.state, request) {
                (_, Request::EStop) => self.go(&mut out, State::Fault, FAULT_ESTOP, reason),
                (State::Ready, Request::Start) if input.trajectory_ready => {
                    self.go(&mut out, State::Running, FAULT_NONE, reason)
                }
                (State::Running, Request::Stop) => {
                    self.go(&mut out, State::Stopping, FAULT_NONE, reason)
                }
                (State::Ready | State::Stopping, Request::Stop) => {}
                (State::Running, Request::Hold) => self.holding = true,
                (State::Running, Request::Resume) => self.holding = false,
                (State::Fault, Request::ResetFault) if valid_frame => {
                    self.go(&mut out, State::Ready, FAULT_NONE, reason)
                }
                _ => out.rejected = Some(request),
            }
        }
        match self.state {
            State::Running if input.trajectory_done => {
                self.go(&mut out, State::Ready, FAULT_NONE, Reason::TrajectoryDone)
            }
            State::Stopping if input.stop_done => {
                self.go(&mut out, State::Ready, FAULT_NONE, Reason::StopDone)
            }
            _ => {}
        }
        out
    }

    /// The control step produced a non-finite torque: Fault (the torque is not sent).
    pub fn non_finite_torque(&mut self) -> Transitions {
        let mut out = Transitions::NONE;
        if self.state != State::Fault {
            self.go(
                &mut out,
                State::Fault,
                FAULT_NON_FINITE,
                Reason::NonFiniteTorque,
            );
        }
        out
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn states(transitions: &Transitions) -> Vec<(State, State)> {
        transitions.iter().map(|t| (t.from, t.to)).collect()
    }

    #[test]
    fn first_frame_and_start_chain_in_one_cycle() {
        let mut supervisor = Supervisor::new(3);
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
        let mut supervisor = Supervisor::new(3);
        let out = supervisor.step(&CycleInput {
            request: Some(Request::Start),
            ..CycleInput::GOOD
        });
        assert_eq!(out.rejected, Some(Request::Start));
        assert_eq!(supervisor.state(), State::Ready);
    }

    #[test]
    fn sensor_loss_faults_after_the_configured_misses_and_reset_returns_to_ready() {
        let mut supervisor = Supervisor::new(3);
        supervisor.step(&CycleInput::GOOD);
        for misses in 1..3 {
            supervisor.step(&CycleInput {
                sensor_fresh: false,
                consecutive_misses: misses,
                ..CycleInput::GOOD
            });
            assert_eq!(supervisor.state(), State::Ready);
        }
        supervisor.step(&CycleInput {
            sensor_fresh: false,
            consecutive_misses: 3,
            ..CycleInput::GOOD
        });
        assert_eq!(supervisor.state(), State::Fault);
        assert_eq!(supervisor.fault_code(), FAULT_SENSOR_STALE);
        // Reset needs a valid frame.
        let out = supervisor.step(&CycleInput {
            sensor_fresh: false,
            consecutive_misses: 4,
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
        let mut supervisor = Supervisor::new(3);
        supervisor.step(&CycleInput::GOOD);
        supervisor.step(&CycleInput {
            sensor_finite: false,
            ..CycleInput::GOOD
        });
        assert_eq!(supervisor.fault_code(), FAULT_NON_FINITE);

        let mut supervisor = Supervisor::new(3);
        supervisor.step(&CycleInput::GOOD);
        supervisor.step(&CycleInput {
            request: Some(Request::EStop),
            ..CycleInput::GOOD
        });
        assert_eq!(supervisor.fault_code(), FAULT_ESTOP);

        let mut supervisor = Supervisor::new(3);
        supervisor.step(&CycleInput::GOOD);
        supervisor.non_finite_torque();
        assert_eq!(supervisor.state(), State::Fault);
        assert!(!supervisor.state().torque_on());
    }

    #[test]
    fn run_hold_stop_cycle() {
        let mut supervisor = Supervisor::new(3);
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
        supervisor.step(&CycleInput {
            stop_done: true,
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
}
