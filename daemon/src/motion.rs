//! Motion playback, pure: which reference the loop follows and where it is on it. Owns the
//! active / next / queued / spliced trajectory slots, the setpoint stream, the trajectory
//! clock (with Hold), the controlled stop (Stopping) and the fault reaction's stop, and judges
//! whether a stop has come to rest ([`RestMonitor`]). [`Motion::sample`] answers the cycle's
//! reference for a state, a time and a measured period.
//!
//! No I/O, no clock, no allocation: times come in as arguments; slots that are done with go
//! back and events go out through an [`Outbox`] (the RT thread's rings; a `Vec` in tests).

use tdcim_control::spline::{JointSpline, Limits};
use tdcim_control::trajectory::ReferenceSample;
use tdcim_control::{MAX_JOINTS, Nanos};

use crate::monitors::{RestMonitor, SafetyLimits, StopProgress};
use crate::ring::{Event, Handover, HandoverRefusal, Reference, ReferenceSlot};
use crate::stream::{StreamBuffer, StreamPoint, StreamStatus};
use crate::supervisor::{FaultTorque, Reason, Request, State, Transition};

/// Motion settings: the limits of the jerk-limited stop and the streaming play-out (the
/// defaults suit tests).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotionSettings {
    /// Acceleration and jerk limits of the controlled stop (`JointSpline::fill_stop`); its
    /// duration is at least `crate::rt_loop::LoopSettings::stop_time_s`.
    pub stop_limits: Limits,
    /// Streaming play-out delay, s.
    pub stream_delay_s: f64,
    /// Streaming: starved this long past the newest setpoint, s.
    pub stream_timeout_s: f64,
    /// A queued trajectory starts in Ready only if its first point is this close to the held
    /// setpoint, rad.
    pub queue_match_rad: f64,
}

impl Default for MotionSettings {
    fn default() -> Self {
        MotionSettings {
            stop_limits: Limits::UNLIMITED,
            stream_delay_s: 0.02,
            stream_timeout_s: 0.1,
            queue_match_rad: 1e-6,
        }
    }
}

/// What playback tells the supervisor thread (the loop adds the cycle, [`MotionEvent::at`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MotionEvent {
    /// A trajectory started (Ready → Running).
    ReferenceLoaded(u32),
    /// A queued trajectory took over at the end of the running one.
    QueueStarted(u32),
    /// A spliced trajectory took over at `at_t_s` of the previous one.
    Spliced(u32, f64),
    /// A hand-over arrived too late or onto another trajectory; dropped.
    HandoverDropped(u32),
    /// Streaming began.
    StreamStarted,
    /// The stream starved this long (s): decelerating to hold.
    StreamStarved(f64),
    /// Setpoints were dropped: the stream buffer was full.
    StreamOverflow,
}

impl MotionEvent {
    /// The event of cycle `cycle`.
    pub const fn at(self, cycle: u64) -> Event {
        match self {
            MotionEvent::ReferenceLoaded(trajectory_id) => Event::ReferenceLoaded {
                cycle,
                trajectory_id,
            },
            MotionEvent::QueueStarted(trajectory_id) => Event::QueueStarted {
                cycle,
                trajectory_id,
            },
            MotionEvent::Spliced(trajectory_id, at_t_s) => Event::Spliced {
                cycle,
                trajectory_id,
                at_t_s,
            },
            MotionEvent::HandoverDropped(trajectory_id) => Event::HandoverDropped {
                cycle,
                trajectory_id,
            },
            MotionEvent::StreamStarted => Event::StreamStarted { cycle },
            MotionEvent::StreamStarved(starved_s) => Event::StreamStarved { cycle, starved_s },
            MotionEvent::StreamOverflow => Event::StreamOverflow { cycle },
        }
    }
}

/// Where playback's side effects go: slots it is done with (never freed here) and events.
pub trait Outbox {
    /// Returns a slot to its owner.
    fn give_back(&mut self, slot: Box<ReferenceSlot>);
    /// Reports an event.
    fn emit(&mut self, event: MotionEvent);
}

/// A jerk-limited stop to rest and whether its plan has ended.
struct StopPlan {
    spline: JointSpline,
    duration_s: f64,
    plan_ended: bool,
}

impl StopPlan {
    fn new(n_joints: usize) -> StopPlan {
        StopPlan {
            spline: JointSpline::with_capacity(2, n_joints),
            duration_s: 0.0,
            plan_ended: false,
        }
    }
}

/// The playback state; everything is allocated in [`Motion::new`].
pub struct Motion {
    n_joints: usize,
    period_ns: u64,
    /// Least duration of the controlled stop, s.
    stop_time_s: f64,
    settings: MotionSettings,
    safety: SafetyLimits,
    active: Box<ReferenceSlot>,
    next: Option<Box<ReferenceSlot>>,
    queued: Option<Box<ReferenceSlot>>,
    splice: Option<Box<ReferenceSlot>>,
    stream: StreamBuffer,
    streaming: bool,
    stream_starting: bool,
    trajectory_start_ns: u64,
    paused_ns: u64,
    /// The running trajectory's time is `active_offset_s + elapsed`.
    active_offset_s: f64,
    trajectory_time_s: f64,
    trajectory_done: bool,
    /// Stopping: the controlled stop from the last reference, on its own clock.
    stop: StopPlan,
    stop_elapsed_s: f64,
    /// Fault: the reaction's stop from the measured state, on the measurement clock.
    reaction: StopPlan,
    reaction_start_ns: u64,
    /// Whether the stop in progress (either) is at rest.
    rest: RestMonitor,
    hold: ReferenceSample,
    reference: ReferenceSample,
}

impl Motion {
    /// Playback of `n_joints` at `period_ns`, controlled stops of at least `stop_time_s`;
    /// `active` is the (empty) active slot, `initial` the prepared `--trajectory`, if any.
    pub fn new(
        n_joints: usize,
        period_ns: u64,
        stop_time_s: f64,
        safety: SafetyLimits,
        active: Box<ReferenceSlot>,
        initial: Option<Box<ReferenceSlot>>,
    ) -> Motion {
        let settings = MotionSettings::default();
        Motion {
            n_joints,
            period_ns,
            stop_time_s,
            settings,
            safety,
            active,
            next: initial,
            queued: None,
            splice: None,
            stream: StreamBuffer::new(n_joints, settings.stream_delay_s, settings.stream_timeout_s),
            streaming: false,
            stream_starting: false,
            trajectory_start_ns: 0,
            paused_ns: 0,
            active_offset_s: 0.0,
            trajectory_time_s: 0.0,
            trajectory_done: false,
            stop: StopPlan::new(n_joints),
            stop_elapsed_s: 0.0,
            reaction: StopPlan::new(n_joints),
            reaction_start_ns: 0,
            rest: RestMonitor::new(),
            hold: ReferenceSample::ZERO,
            reference: ReferenceSample::ZERO,
        }
    }

    /// Sets the stop limits and the streaming play-out (before running; allocates nothing).
    pub fn set_settings(&mut self, settings: MotionSettings) {
        self.settings = settings;
        self.stream = StreamBuffer::new(
            self.n_joints,
            settings.stream_delay_s,
            settings.stream_timeout_s,
        );
    }

    /// Sets the fault reaction's stop limits and the rest thresholds.
    pub fn set_safety(&mut self, safety: SafetyLimits) {
        self.safety = safety;
    }

    /// This cycle's reference (after [`Motion::sample`]).
    pub const fn reference(&self) -> &ReferenceSample {
        &self.reference
    }

    /// Whether a setpoint stream is followed.
    pub const fn streaming(&self) -> bool {
        self.streaming
    }

    /// Id and point count of the active trajectory.
    pub const fn active_id(&self) -> (u32, u32) {
        (self.active.trajectory_id, self.active.n_points)
    }

    /// The trajectory clock, s.
    pub const fn trajectory_time_s(&self) -> f64 {
        self.trajectory_time_s
    }

    /// Something to run: Start is allowed.
    pub fn trajectory_ready(&self) -> bool {
        self.next.is_some()
            || self.stream_starting
            || !matches!(self.active.reference, Reference::Empty)
    }

    /// The running trajectory reached its end and nothing follows it: false while a queue
    /// entry that follows it waits (one taken in the very cycle the end was reached starts
    /// at the next sample; before, the loop went Ready and the answered queue stayed unplayed).
    pub fn trajectory_done(&self) -> bool {
        let active_id = self.active.trajectory_id;
        self.trajectory_done
            && !self.queued.as_deref().is_some_and(|queued| {
                matches!(queued.handover, Handover::Queue { base_id, .. } if base_id == active_id)
            })
    }

    /// A streamed setpoint at `now_s`; returns Start when it opens a stream in Ready.
    pub fn take_setpoint(
        &mut self,
        state: State,
        point: &StreamPoint,
        now_s: f64,
        out: &mut impl Outbox,
    ) -> Option<Request> {
        let mut request = None;
        match state {
            State::Ready => {
                if !self.stream_starting {
                    self.stream.clear();
                    self.stream_starting = true;
                    request = Some(Request::Start);
                }
            }
            State::Running if self.streaming => {}
            // The gateway checked the state; a setpoint racing a state change is dropped.
            _ => return None,
        }
        if !self.stream.push(point, now_s) {
            out.emit(MotionEvent::StreamOverflow);
        }
        request
    }

    fn drop_slot(slot: Box<ReferenceSlot>, out: &mut impl Outbox) {
        let trajectory_id = slot.trajectory_id;
        out.give_back(slot);
        out.emit(MotionEvent::HandoverDropped(trajectory_id));
    }

    /// Whether [`Motion::take_slot`] would take `slot` in `state` (a `Start` slot always).
    pub fn judge(&self, state: State, slot: &ReferenceSlot) -> Result<(), HandoverRefusal> {
        let running = state == State::Running && !self.streaming && !self.stream_starting;
        match slot.handover {
            Handover::Start => Ok(()),
            // A pending splice replaces the active trajectory's end: a queue entry follows the
            // spliced trajectory then, never the one it replaces (that one would never end).
            Handover::Queue { base_id, .. } if running => match self.splice.as_deref() {
                Some(splice) if splice.trajectory_id == base_id => Ok(()),
                Some(_) if self.active.trajectory_id == base_id => {
                    Err(HandoverRefusal::SplicePending)
                }
                None if self.active.trajectory_id == base_id => Ok(()),
                _ => Err(HandoverRefusal::BaseNotRunning),
            },
            Handover::Queue { .. } if state == State::Ready && !self.stream_starting => {
                let mut first = ReferenceSample::ZERO;
                if let Reference::Spline(spline) = &slot.reference {
                    spline.sample(spline.start_t_s(), &mut first);
                }
                let matches = (0..self.n_joints).all(|joint| {
                    (first.q_rad[joint] - self.hold.q_rad[joint]).abs()
                        <= self.settings.queue_match_rad
                });
                if matches {
                    Ok(())
                } else {
                    Err(HandoverRefusal::StartMismatch)
                }
            }
            Handover::Splice {
                base_id, at_t_s, ..
            } if running && self.active.trajectory_id == base_id => {
                if at_t_s > self.trajectory_time_s {
                    Ok(())
                } else {
                    Err(HandoverRefusal::JunctionPassed {
                        clock_t_s: self.trajectory_time_s,
                    })
                }
            }
            Handover::Queue { .. } | Handover::Splice { .. } => {
                Err(HandoverRefusal::BaseNotRunning)
            }
        }
    }

    /// A trajectory slot from the gateway; returns Start when a queued trajectory starts at
    /// once (the one it follows has ended already and it begins where the loop holds).
    ///
    /// `confirm` gets the decision ([`Motion::judge`]) before anything changes; when it
    /// returns false (the client's answer was withdrawn) the slot goes back untouched.
    pub fn take_slot(
        &mut self,
        state: State,
        slot: Box<ReferenceSlot>,
        confirm: impl FnOnce(u32, Result<(), HandoverRefusal>) -> bool,
        out: &mut impl Outbox,
    ) -> Option<Request> {
        let verdict = self.judge(state, &slot);
        let ticket = slot.handover.ticket();
        if ticket != 0 && !confirm(ticket, verdict) {
            out.give_back(slot);
            return None;
        }
        if verdict.is_err() {
            Self::drop_slot(slot, out);
            return None;
        }
        match slot.handover {
            Handover::Start => {
                if let Some(old) = self.next.replace(slot) {
                    out.give_back(old);
                }
            }
            Handover::Queue { .. } if state == State::Ready => {
                if let Some(old) = self.next.replace(slot) {
                    out.give_back(old);
                }
                return Some(Request::Start);
            }
            Handover::Queue { .. } => {
                // A newer queue entry replaces the older one (whose client was answered).
                if let Some(old) = self.queued.replace(slot) {
                    Self::drop_slot(old, out);
                }
            }
            Handover::Splice { .. } => {
                if let Some(old) = self.splice.replace(slot) {
                    Self::drop_slot(old, out);
                }
            }
        }
        None
    }

    /// Ends the stream and returns the queued and spliced slots (their motion is over).
    fn end_motion(&mut self, out: &mut impl Outbox) {
        self.streaming = false;
        self.stream.clear();
        if let Some(slot) = self.queued.take() {
            out.give_back(slot);
        }
        if let Some(slot) = self.splice.take() {
            out.give_back(slot);
        }
    }

    fn hold_measured(&mut self, q_rad: &[f64; MAX_JOINTS]) {
        self.hold = ReferenceSample::ZERO;
        let n = self.n_joints;
        self.hold.q_rad[..n].copy_from_slice(&q_rad[..n]);
    }

    /// Follows the measured position `q_rad` from now on (a reference that must not be
    /// followed was produced).
    pub fn fall_back_to_measured(&mut self, q_rad: &[f64; MAX_JOINTS]) {
        self.hold_measured(q_rad);
        self.reference = self.hold;
    }

    /// Acts on one state change; `q_rad`, `qd_rad_s` are the newest measurement, taken at
    /// `measurement_ns`.
    pub fn on_transition(
        &mut self,
        transition: &Transition,
        q_rad: &[f64; MAX_JOINTS],
        qd_rad_s: &[f64; MAX_JOINTS],
        measurement_ns: u64,
        out: &mut impl Outbox,
    ) {
        match (transition.to, transition.reason) {
            (State::Ready, Reason::FirstSensorFrame | Reason::Requested(Request::ResetFault)) => {
                self.hold_measured(q_rad)
            }
            (State::Ready, Reason::TrajectoryDone) => {
                self.hold = self.reference;
                // Nothing outlives the motion (a queue or splice that no longer applies).
                self.end_motion(out);
            }
            (State::Ready, Reason::StopDone) => {
                self.hold = self.reference;
                self.hold.qd_rad_s = [0.0; MAX_JOINTS];
                self.hold.qdd_rad_s2 = [0.0; MAX_JOINTS];
            }
            (State::Running, _) if self.stream_starting => {
                self.stream_starting = false;
                self.streaming = true;
                self.trajectory_done = false;
                self.trajectory_time_s = 0.0;
                out.emit(MotionEvent::StreamStarted);
            }
            (State::Running, _) => {
                if let Some(slot) = self.next.take() {
                    let old = core::mem::replace(&mut self.active, slot);
                    out.give_back(old);
                }
                self.trajectory_start_ns = measurement_ns;
                self.paused_ns = 0;
                self.active_offset_s = self.active.start_t_s();
                self.trajectory_done = false;
                out.emit(MotionEvent::ReferenceLoaded(self.active.trajectory_id));
            }
            (State::Stopping, _) => {
                // Jerk-limited deceleration to rest from the last reference.
                self.end_motion(out);
                self.stop_elapsed_s = 0.0;
                self.stop.plan_ended = false;
                self.rest.reset();
                self.stop.duration_s = self
                    .stop
                    .spline
                    .fill_stop(
                        &self.reference,
                        &self.settings.stop_limits,
                        self.stop_time_s,
                    )
                    .unwrap_or(0.0);
            }
            (State::Fault, _) => {
                self.end_motion(out);
                if transition.torque == FaultTorque::Stopping && transition.from != State::Fault {
                    self.start_reaction(q_rad, qd_rad_s, measurement_ns);
                }
            }
            (State::Ready, _) => self.end_motion(out),
            _ => {}
        }
    }

    /// After the cycle's transitions, in `state`: forgets what no longer applies.
    pub fn settle(&mut self, state: State) {
        if self.stream_starting && state != State::Ready {
            // The stream's Start was refused: forget it.
            self.stream_starting = false;
            self.stream.clear();
        }
        if state != State::Running {
            self.trajectory_done = false;
        }
        if state != State::Stopping {
            self.stop.plan_ended = false;
        }
    }

    /// Starts the fault reaction's jerk-limited stop from the measured state (q, qd, rest
    /// acceleration), so that nothing jumps.
    fn start_reaction(
        &mut self,
        q_rad: &[f64; MAX_JOINTS],
        qd_rad_s: &[f64; MAX_JOINTS],
        measurement_ns: u64,
    ) {
        let n = self.n_joints;
        let mut state = ReferenceSample::ZERO;
        state.q_rad[..n].copy_from_slice(&q_rad[..n]);
        state.qd_rad_s[..n].copy_from_slice(&qd_rad_s[..n]);
        let mut limits = Limits::UNLIMITED;
        limits.qdd_max_rad_s2 = self.safety.stop_accel_rad_s2;
        limits.jerk_max_rad_s3 = self.safety.stop_jerk_rad_s3;
        let min_duration_s = 2.0 * Nanos(self.period_ns).as_secs_f64();
        self.reaction_start_ns = measurement_ns;
        self.reaction.plan_ended = false;
        self.rest.reset();
        let spline = &mut self.reaction.spline;
        self.reaction.duration_s = match spline.fill_stop(&state, &limits, min_duration_s) {
            Ok(duration_s) => duration_s,
            Err(_) => {
                // A valid frame is finite, but a velocity so large that the stop overflows
                // is refused: hold the measured position (never the origin).
                state.qd_rad_s = [0.0; MAX_JOINTS];
                let _ = spline.fill_stop(&state, &limits, min_duration_s);
                0.0
            }
        };
    }

    /// Whether the stop in progress has finished: its plan has ended and the measured
    /// velocities `qd_rad_s` (of a `valid` fresh frame taken at `now_ns`) are at rest. The one
    /// place that decides it, for both the controlled stop (Stopping) and the fault reaction.
    pub fn stop_progress(
        &mut self,
        state: State,
        fault_torque: FaultTorque,
        valid: bool,
        qd_rad_s: &[f64; MAX_JOINTS],
        now_ns: u64,
    ) -> StopProgress {
        let qd = &qd_rad_s[..self.n_joints];
        match (state, fault_torque) {
            (State::Stopping, _) => {
                let since_plan_end_s = (self.stop_elapsed_s - self.stop.duration_s).max(0.0);
                let ended = self.stop.plan_ended;
                self.rest
                    .update(&self.safety, valid, qd, ended, since_plan_end_s)
            }
            (State::Fault, FaultTorque::Stopping) => {
                let t_s = Nanos(now_ns.saturating_sub(self.reaction_start_ns)).as_secs_f64();
                let since_plan_end_s = (t_s - self.reaction.duration_s).max(0.0);
                let ended = self.reaction.plan_ended;
                self.rest
                    .update(&self.safety, valid, qd, ended, since_plan_end_s)
            }
            _ => StopProgress::Moving,
        }
    }

    /// Computes the cycle's reference ([`Motion::reference`]) for `state` (`holding`: the
    /// trajectory clock is paused) at `now_ns`, `dt_ns` after the previous one. Returns Stop
    /// when the setpoint stream has starved.
    pub fn sample(
        &mut self,
        state: State,
        holding: bool,
        now_ns: u64,
        dt_ns: u64,
        out: &mut impl Outbox,
    ) -> Option<Request> {
        match state {
            State::Running if holding => {
                self.paused_ns = self.paused_ns.saturating_add(dt_ns);
                // Hold the setpoint reached: the trajectory clock is paused.
                self.reference.qd_rad_s = [0.0; MAX_JOINTS];
                self.reference.qdd_rad_s2 = [0.0; MAX_JOINTS];
            }
            State::Running if self.streaming => {
                let now_s = Nanos(now_ns).as_secs_f64();
                let mut reference = ReferenceSample::ZERO;
                let status = self.stream.sample(now_s, &mut reference);
                self.reference = reference;
                if let StreamStatus::Starved(starved_s) = status {
                    self.streaming = false;
                    out.emit(MotionEvent::StreamStarved(starved_s));
                    return Some(Request::Stop);
                }
            }
            State::Running => {
                let elapsed_ns = now_ns
                    .saturating_sub(self.trajectory_start_ns)
                    .saturating_sub(self.paused_ns);
                let elapsed_s = Nanos(elapsed_ns).as_secs_f64();
                let t_s = self.take_handovers(self.active_offset_s + elapsed_s, elapsed_s, out);
                self.trajectory_time_s = t_s;
                let mut reference = ReferenceSample::ZERO;
                match &self.active.reference {
                    Reference::Scenario(trajectory) => trajectory.sample(t_s, &mut reference),
                    Reference::Spline(spline) => spline.sample(t_s, &mut reference),
                    Reference::Empty => reference = self.hold,
                }
                self.reference = reference;
                self.trajectory_done = t_s >= self.active_end_t_s();
            }
            State::Stopping => {
                // The stop built at the transition, sampled on its own clock.
                self.stop_elapsed_s += Nanos(dt_ns).as_secs_f64();
                if self.stop.spline.is_empty() {
                    self.reference.qd_rad_s = [0.0; MAX_JOINTS];
                    self.reference.qdd_rad_s2 = [0.0; MAX_JOINTS];
                } else {
                    let mut reference = ReferenceSample::ZERO;
                    self.stop.spline.sample(self.stop_elapsed_s, &mut reference);
                    self.reference = reference;
                }
                self.stop.plan_ended = self.stop_elapsed_s >= self.stop.duration_s;
            }
            State::Fault => {
                // The fault reaction's stop (from the measured state), then its end held.
                let t_s = Nanos(now_ns.saturating_sub(self.reaction_start_ns)).as_secs_f64();
                let mut reference = ReferenceSample::ZERO;
                self.reaction.spline.sample(t_s, &mut reference);
                self.reference = reference;
                self.reaction.plan_ended = t_s >= self.reaction.duration_s;
            }
            State::Init | State::Ready => self.reference = self.hold,
        }
        None
    }

    /// End of the active reference, in its own time (s).
    fn active_end_t_s(&self) -> f64 {
        self.active.start_t_s() + self.active.duration_s()
    }

    /// Makes `slot` the active reference, its clock at `t_s` now (elapsed `elapsed_s`).
    fn switch_active(
        &mut self,
        slot: Box<ReferenceSlot>,
        t_s: f64,
        elapsed_s: f64,
        out: &mut impl Outbox,
    ) {
        let old = core::mem::replace(&mut self.active, slot);
        out.give_back(old);
        self.active_offset_s = t_s - elapsed_s;
    }

    /// Switches to a pending splice or queued trajectory when the clock `t_s` reaches it;
    /// returns the (possibly new) trajectory time.
    fn take_handovers(&mut self, mut t_s: f64, elapsed_s: f64, out: &mut impl Outbox) -> f64 {
        let splice_at = match self.splice.as_ref().map(|slot| slot.handover) {
            Some(Handover::Splice { at_t_s, .. }) => Some(at_t_s),
            _ => None,
        };
        if let Some(at_t_s) = splice_at
            && t_s >= at_t_s
            && let Some(slot) = self.splice.take()
        {
            let new_t_s = slot.start_t_s() + (t_s - at_t_s);
            self.switch_active(slot, new_t_s, elapsed_s, out);
            t_s = new_t_s;
            // A queue entry that followed the replaced trajectory goes (its client was told at
            // the splice's answer); one that follows the spliced trajectory stays.
            let spliced_id = self.active.trajectory_id;
            if let Some(queued) = self.queued.take_if(|queued| {
                !matches!(queued.handover, Handover::Queue { base_id, .. } if base_id == spliced_id)
            }) {
                Self::drop_slot(queued, out);
            }
            out.emit(MotionEvent::Spliced(self.active.trajectory_id, at_t_s));
        }
        let end_t_s = self.active_end_t_s();
        let active_id = self.active.trajectory_id;
        // Only a queue entry that follows the active trajectory starts at its end (one that
        // follows a pending splice waits for it).
        if t_s >= end_t_s
            && let Some(slot) = self.queued.take_if(|queued| {
                matches!(queued.handover, Handover::Queue { base_id, .. } if base_id == active_id)
            })
        {
            let new_t_s = slot.start_t_s() + (t_s - end_t_s);
            self.switch_active(slot, new_t_s, elapsed_s, out);
            t_s = new_t_s;
            out.emit(MotionEvent::QueueStarted(self.active.trajectory_id));
        }
        t_s
    }
}
