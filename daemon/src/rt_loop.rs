//! The RT thread: real-time setup, then one control cycle per period — sleep to the absolute
//! deadline (or, in lockstep, wait for the plant's answer) → newest sensor frame (bounded poll)
//! → gateway commands at the cycle boundary → supervisor → reference → `Controller::step` →
//! command → one telemetry record and any events into preallocated rings.
//!
//! Inside [`RtLoop::run_cycle`] there is no allocation, no logging, no lock and no system call
//! but `clock_gettime` and `clock_nanosleep` (lockstep adds `sched_yield` while it spins for
//! the plant's answer, and sleeps after [`LOCKSTEP_SPIN_NS`]). The counting-allocator test in `daemon/tests/` checks it over 10 000 cycles.

use std::sync::Arc;
use std::sync::atomic::Ordering;

use hdrhistogram::Histogram;
use tdcim_control::spline::{JointSpline, Limits};
use tdcim_control::trajectory::ReferenceSample;
use tdcim_control::{Controller, ControllerConfig, MAX_JOINTS, Nanos, StepInput, StepOutput};
use tdcim_shm_types::{
    COMMAND_FLAG_LOCKSTEP, CommandFrame, MODE_DISABLED, MODE_TORQUE, SensorFrame,
    TELEMETRY_FLAG_HOLDING, TELEMETRY_FLAG_LOCKSTEP, TELEMETRY_FLAG_OVERRUN,
    TELEMETRY_FLAG_SENSOR_MISS, TELEMETRY_FLAG_STREAMING, TelemetryFrame,
};

use crate::backend::{Plant, PlantIo};
use crate::monitors::{Monitors, RestMonitor, SafetyLimits, SensingInput, StopProgress};
use crate::ring::{
    Event, Handover, Reference, ReferenceSlot, RtCommand, RtEnds, SharedStatus, TelemetryRecord,
};
use crate::stream::{StreamBuffer, StreamPoint, StreamStatus};
use crate::supervisor::{CycleInput, FaultTorque, Reason, Request, State, Supervisor, Transitions};
use crate::sys;

/// A ResetFault waits this many cycles for a valid fresh sensor frame (the supervisor re-arms
/// only on one), then is rejected with [`Event::ResetExpired`].
pub const RESET_WAIT_CYCLES: u32 = 100;

/// Real time: step between sensor polls while the frame has not arrived, ns.
const SENSOR_POLL_STEP_NS: u64 = 20_000;
/// Lockstep: how long the loop spins (yielding) for the plant's answer before it sleeps
/// [`SENSOR_POLL_STEP_NS`] between polls, ns. A plant at a lower priority on the same core
/// (emulated CAN drives under TCG) gets no CPU from a SCHED_FIFO thread that only yields.
const LOCKSTEP_SPIN_NS: u64 = 200_000;

/// Fixed settings of the loop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoopSettings {
    /// Control period, ns.
    pub period_ns: u64,
    /// Lockstep with the plant's simulated clock (no sleeping).
    pub lockstep: bool,
    /// Real time: sensor poll budget from the planned wake-up, ns.
    pub sensor_deadline_ns: u64,
    /// Lockstep: how long to wait for the plant's answer before counting a miss, ns.
    pub lockstep_timeout_ns: u64,
    /// Misses in a row that make a fault.
    pub sensor_timeout_cycles: u32,
    /// Joints in use.
    pub n_joints: usize,
    /// Duration of the controlled stop, s.
    pub stop_time_s: f64,
}

/// Motion settings of the loop beyond [`LoopSettings`]: the limits of the jerk-limited stop and
/// the streaming play-out ([`RtLoop::set_motion`]; the defaults suit tests).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotionSettings {
    /// Acceleration and jerk limits of the controlled stop (`JointSpline::fill_stop`); its
    /// duration is at least `LoopSettings::stop_time_s`.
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

/// Timing histograms of the loop, ns (preallocated; recording never allocates).
pub struct LoopHistograms {
    /// Actual minus planned wake-up.
    pub wakeup_latency_ns: Histogram<u64>,
    /// Sensor poll time.
    pub sensor_wait_ns: Histogram<u64>,
    /// Frame to command (supervisor, reference, step).
    pub compute_ns: Histogram<u64>,
    /// Publishing the command.
    pub send_ns: Histogram<u64>,
}

impl LoopHistograms {
    fn new() -> Result<LoopHistograms, hdrhistogram::CreationError> {
        let make = || Histogram::<u64>::new_with_bounds(1, 10_000_000_000, 3);
        Ok(LoopHistograms {
            wakeup_latency_ns: make()?,
            sensor_wait_ns: make()?,
            compute_ns: make()?,
            send_ns: make()?,
        })
    }
}

/// Totals of a run, for the final report.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LoopTotals {
    /// Cycles run.
    pub cycles: u64,
    /// Cycles that overran their period.
    pub overruns: u64,
    /// Whole periods skipped after overruns.
    pub skipped_periods: u64,
    /// Cycles without a fresh sensor frame.
    pub sensor_misses: u64,
    /// Telemetry records dropped (ring full).
    pub telemetry_drops: u64,
}

/// The loop's whole state; everything is allocated in [`RtLoop::new`].
pub struct RtLoop {
    settings: LoopSettings,
    ports: Plant,
    ends: RtEnds,
    status: Arc<SharedStatus>,
    controller: Controller,
    supervisor: Supervisor,
    monitors: Monitors,
    fault_stop: JointSpline,
    fault_stop_start_ns: u64,
    fault_stop_duration_s: f64,
    reaction_done: bool,
    /// Whether the stop in progress (Stopping or the fault reaction's) is at rest.
    rest: RestMonitor,
    last_overrun: bool,
    active: Box<ReferenceSlot>,
    next: Option<Box<ReferenceSlot>>,
    pending_request: Option<Request>,
    /// Cycles the pending ResetFault has waited for a valid fresh frame.
    reset_wait_cycles: u32,
    /// The `--start` (autostart) request waits in Init for the first valid sensor frame: the
    /// plant may publish its first frame a few cycles after the loop starts.
    autostart_waiting: bool,
    sensor: SensorFrame,
    scratch: SensorFrame,
    command: CommandFrame,
    record: TelemetryRecord,
    input: StepInput,
    output: StepOutput,
    reference: ReferenceSample,
    hold: ReferenceSample,
    joint_enable_mask: u32,
    last_sensor_seq: u64,
    last_sensor_monotonic_ns: u64,
    last_measurement_ns: Option<u64>,
    consecutive_misses: u32,
    command_seq: u64,
    trajectory_start_ns: u64,
    paused_ns: u64,
    trajectory_time_s: f64,
    trajectory_done: bool,
    motion: MotionSettings,
    /// The running trajectory's time is `active_offset_s + elapsed`.
    active_offset_s: f64,
    queued: Option<Box<ReferenceSlot>>,
    splice: Option<Box<ReferenceSlot>>,
    stop_spline: JointSpline,
    stop_elapsed_s: f64,
    stop_duration_s: f64,
    stop_done: bool,
    stream: StreamBuffer,
    streaming: bool,
    stream_starting: bool,
    next_deadline_ns: u64,
    totals: LoopTotals,
    histograms: LoopHistograms,
    ended: bool,
}

/// Why the loop could not be built.
#[derive(Debug, thiserror::Error)]
pub enum RtLoopError {
    /// The controller configuration is invalid.
    #[error("controller: {0}")]
    Controller(tdcim_control::ConfigError),
    /// A histogram could not be created.
    #[error("histogram: {0}")]
    Histogram(hdrhistogram::CreationError),
}

impl RtLoop {
    /// Builds the loop; `initial` is a prepared reference (`--trajectory`) and `autostart`
    /// starts it on the first valid sensor frame.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        settings: LoopSettings,
        controller_config: ControllerConfig,
        ports: impl Into<Plant>,
        ends: RtEnds,
        status: Arc<SharedStatus>,
        active: Box<ReferenceSlot>,
        initial: Option<Box<ReferenceSlot>>,
        autostart: bool,
    ) -> Result<RtLoop, RtLoopError> {
        let controller = Controller::new(controller_config).map_err(RtLoopError::Controller)?;
        let joint_enable_mask = if settings.n_joints >= 32 {
            u32::MAX
        } else {
            (1u32 << settings.n_joints) - 1
        };
        let n_joints = settings.n_joints.min(MAX_JOINTS) as u16;
        let mut record = TelemetryRecord::ZERO;
        record.frame = TelemetryFrame::new(n_joints);
        Ok(RtLoop {
            settings,
            ports: ports.into(),
            ends,
            status,
            controller,
            supervisor: Supervisor::new(true),
            monitors: Monitors::new(SafetyLimits::minimal(
                settings.n_joints,
                settings.sensor_timeout_cycles,
            )),
            fault_stop: JointSpline::with_capacity(2, settings.n_joints),
            fault_stop_start_ns: 0,
            fault_stop_duration_s: 0.0,
            reaction_done: false,
            rest: RestMonitor::new(),
            last_overrun: false,
            active,
            next: initial,
            pending_request: if autostart {
                Some(Request::Start)
            } else {
                None
            },
            reset_wait_cycles: 0,
            autostart_waiting: autostart,
            sensor: SensorFrame::zeroed(),
            scratch: SensorFrame::zeroed(),
            command: CommandFrame::new(n_joints),
            record,
            input: StepInput::ZERO,
            output: StepOutput::ZERO,
            reference: ReferenceSample::ZERO,
            hold: ReferenceSample::ZERO,
            joint_enable_mask,
            last_sensor_seq: 0,
            last_sensor_monotonic_ns: 0,
            last_measurement_ns: None,
            consecutive_misses: 0,
            command_seq: 0,
            trajectory_start_ns: 0,
            paused_ns: 0,
            trajectory_time_s: 0.0,
            trajectory_done: false,
            motion: MotionSettings::default(),
            active_offset_s: 0.0,
            queued: None,
            splice: None,
            stop_spline: JointSpline::with_capacity(2, settings.n_joints),
            stop_elapsed_s: 0.0,
            stop_duration_s: 0.0,
            stop_done: false,
            stream: StreamBuffer::new(
                settings.n_joints,
                MotionSettings::default().stream_delay_s,
                MotionSettings::default().stream_timeout_s,
            ),
            streaming: false,
            stream_starting: false,
            next_deadline_ns: 0,
            totals: LoopTotals::default(),
            histograms: LoopHistograms::new().map_err(RtLoopError::Histogram)?,
            ended: false,
        })
    }

    /// Sets the safety monitors' thresholds and the fault reaction (before running).
    pub fn set_safety(&mut self, limits: SafetyLimits) {
        self.monitors = Monitors::new(limits);
        self.supervisor = Supervisor::new(limits.torque_off_after_stop);
    }

    /// The monitors' thresholds in force.
    pub fn safety(&self) -> &SafetyLimits {
        self.monitors.limits()
    }

    /// Starts the fault reaction's jerk-limited stop from the measured state (q, qd, rest
    /// acceleration), so that nothing jumps; allocates nothing.
    fn start_fault_stop(&mut self, measurement_ns: u64) {
        let n = self.settings.n_joints;
        let safety = *self.monitors.limits();
        let mut state = ReferenceSample::ZERO;
        state.q_rad[..n].copy_from_slice(&self.sensor.q_rad[..n]);
        state.qd_rad_s[..n].copy_from_slice(&self.sensor.qd_rad_s[..n]);
        let mut limits = Limits::UNLIMITED;
        limits.qdd_max_rad_s2 = safety.stop_accel_rad_s2;
        limits.jerk_max_rad_s3 = safety.stop_jerk_rad_s3;
        let min_duration_s = 2.0 * Nanos(self.settings.period_ns).as_secs_f64();
        self.fault_stop_start_ns = measurement_ns;
        self.reaction_done = false;
        self.rest.reset();
        self.fault_stop_duration_s =
            match self.fault_stop.fill_stop(&state, &limits, min_duration_s) {
                Ok(duration_s) => duration_s,
                Err(_) => {
                    // A valid frame is finite, but a velocity so large that the stop overflows
                    // is refused: hold the measured position (never the origin).
                    state.qd_rad_s = [0.0; MAX_JOINTS];
                    let _ = self.fault_stop.fill_stop(&state, &limits, min_duration_s);
                    0.0
                }
            };
    }

    /// Sets the stop limits and streaming play-out (before running; allocates nothing).
    pub fn set_motion(&mut self, motion: MotionSettings) {
        self.motion = motion;
        self.stream = StreamBuffer::new(
            self.settings.n_joints,
            motion.stream_delay_s,
            motion.stream_timeout_s,
        );
    }

    /// Whether the loop is following a setpoint stream.
    pub fn streaming(&self) -> bool {
        self.streaming
    }

    /// The current state.
    pub fn state(&self) -> State {
        self.supervisor.state()
    }

    /// Totals so far.
    pub fn totals(&self) -> LoopTotals {
        self.totals
    }

    /// The timing histograms.
    pub fn histograms(&self) -> &LoopHistograms {
        &self.histograms
    }

    /// Gives up the loop, keeping its histograms.
    pub fn into_histograms(self) -> LoopHistograms {
        self.histograms
    }

    /// Whether the loop has finished its shutdown.
    pub fn ended(&self) -> bool {
        self.ended
    }

    /// Runs cycles until shutdown completes.
    pub fn run(&mut self) {
        while !self.ended {
            self.run_cycle();
        }
    }

    /// Runs `n_cycles` cycles (or fewer if the loop ends).
    pub fn run_cycles(&mut self, n_cycles: u64) {
        for _ in 0..n_cycles {
            if self.ended {
                return;
            }
            self.run_cycle();
        }
    }

    fn emit(&mut self, event: Event) {
        // A full event ring loses the event; the telemetry still shows the state.
        let _ = self.ends.events.push(event);
    }

    fn emit_transitions(&mut self, transitions: &Transitions) {
        let cycle = self.totals.cycles;
        for transition in transitions.iter() {
            let _ = self.ends.events.push(Event::Transition {
                cycle,
                transition: *transition,
            });
        }
        if let Some(request) = transitions.rejected {
            let state = self.supervisor.state();
            self.emit(Event::Rejected {
                cycle,
                request,
                state,
            });
        }
    }

    /// Waits for the sensor frame of this cycle; returns whether a fresh one arrived.
    fn wait_sensor(&mut self, cycle_start_ns: u64) -> bool {
        let lockstep = self.settings.lockstep;
        let deadline_ns = if lockstep {
            cycle_start_ns + self.settings.lockstep_timeout_ns
        } else {
            self.next_deadline_ns + self.settings.sensor_deadline_ns
        };
        let mut n_spins: u32 = 0;
        loop {
            if self.ports.poll_sensor(&mut self.scratch) {
                let frame = &self.scratch;
                let new = frame.seq != self.last_sensor_seq
                    || frame.monotonic_ns != self.last_sensor_monotonic_ns;
                let answers = !lockstep
                    || self.command_seq == 0
                    || frame.applied_command_seq >= self.command_seq
                    || frame.applied_command_seq == 0;
                if new && answers {
                    self.sensor = *frame;
                    self.last_sensor_seq = frame.seq;
                    self.last_sensor_monotonic_ns = frame.monotonic_ns;
                    return true;
                }
            }
            let now_ns = sys::monotonic_ns();
            if now_ns >= deadline_ns {
                return false;
            }
            if lockstep
                && self.status.shutdown.load(Ordering::Relaxed)
                && now_ns >= cycle_start_ns + 20_000_000
            {
                return false;
            }
            n_spins = n_spins.wrapping_add(1);
            if lockstep && now_ns >= cycle_start_ns + LOCKSTEP_SPIN_NS {
                sys::sleep_until_ns(now_ns + SENSOR_POLL_STEP_NS);
            } else if lockstep {
                if n_spins.is_multiple_of(32) {
                    std::thread::yield_now();
                } else {
                    std::hint::spin_loop();
                }
            } else if now_ns + 2 * SENSOR_POLL_STEP_NS < deadline_ns {
                // Sleep between polls rather than spin: at SCHED_FIFO a spinning RT thread
                // would starve the very process that is about to answer (on few cores).
                sys::sleep_until_ns(now_ns + SENSOR_POLL_STEP_NS);
            } else {
                std::hint::spin_loop();
            }
        }
    }

    fn drain_commands(&mut self) {
        while let Ok(command) = self.ends.commands.pop() {
            match command {
                RtCommand::Request(request) => self.pending_request = Some(request),
                RtCommand::SetParams(config) => {
                    if self.controller.reconfigure(config).is_ok() {
                        let cycle = self.totals.cycles;
                        self.emit(Event::Reconfigured { cycle });
                    }
                }
                RtCommand::Setpoint(point) => self.take_setpoint(&point),
            }
        }
        while let Ok(slot) = self.ends.slots_in.pop() {
            self.take_slot(slot);
        }
    }

    fn measurement_now_ns(&self) -> u64 {
        if self.settings.lockstep {
            self.sensor.sim_time_ns
        } else {
            self.sensor.monotonic_ns
        }
    }

    fn take_setpoint(&mut self, point: &StreamPoint) {
        let now_s = Nanos(self.measurement_now_ns()).as_secs_f64();
        let cycle = self.totals.cycles;
        match self.supervisor.state() {
            State::Ready => {
                if !self.stream_starting {
                    self.stream.clear();
                    self.stream_starting = true;
                    self.pending_request = Some(Request::Start);
                }
                if !self.stream.push(point, now_s) {
                    self.emit(Event::StreamOverflow { cycle });
                }
            }
            State::Running if self.streaming => {
                let pushed = self.stream.push(point, now_s);
                if !pushed {
                    self.emit(Event::StreamOverflow { cycle });
                }
            }
            // The gateway checked the state; a setpoint racing a state change is dropped.
            _ => {}
        }
    }

    fn drop_slot(&mut self, slot: Box<ReferenceSlot>) {
        let cycle = self.totals.cycles;
        let trajectory_id = slot.trajectory_id;
        self.give_back(slot);
        self.emit(Event::HandoverDropped {
            cycle,
            trajectory_id,
        });
    }

    fn take_slot(&mut self, slot: Box<ReferenceSlot>) {
        let state = self.supervisor.state();
        let running = state == State::Running && !self.streaming && !self.stream_starting;
        match slot.handover {
            Handover::Start => {
                if let Some(old) = self.next.replace(slot) {
                    self.give_back(old);
                }
            }
            Handover::Queue { base_id } if running && self.active.trajectory_id == base_id => {
                if let Some(old) = self.queued.replace(slot) {
                    self.drop_slot(old);
                }
            }
            Handover::Queue { .. } if state == State::Ready && !self.stream_starting => {
                // The trajectory it follows has ended already: start it now, if it begins
                // where the loop holds.
                let mut first = ReferenceSample::ZERO;
                if let Reference::Spline(spline) = &slot.reference {
                    spline.sample(spline.start_t_s(), &mut first);
                }
                let n = self.settings.n_joints;
                let matches = (0..n).all(|joint| {
                    (first.q_rad[joint] - self.hold.q_rad[joint]).abs()
                        <= self.motion.queue_match_rad
                });
                if matches {
                    if let Some(old) = self.next.replace(slot) {
                        self.give_back(old);
                    }
                    self.pending_request = Some(Request::Start);
                } else {
                    self.drop_slot(slot);
                }
            }
            Handover::Splice { base_id, at_t_s }
                if running
                    && self.active.trajectory_id == base_id
                    && at_t_s > self.trajectory_time_s =>
            {
                if let Some(old) = self.splice.replace(slot) {
                    self.drop_slot(old);
                }
            }
            _ => self.drop_slot(slot),
        }
    }

    /// Returns the queued and spliced slots (the motion they belonged to is over).
    fn drop_pending_handovers(&mut self) {
        if let Some(slot) = self.queued.take() {
            self.give_back(slot);
        }
        if let Some(slot) = self.splice.take() {
            self.give_back(slot);
        }
    }

    /// Makes `slot` the active reference, its clock at `t_s` now (elapsed `elapsed_s`).
    fn switch_active(&mut self, slot: Box<ReferenceSlot>, t_s: f64, elapsed_s: f64) {
        let old = core::mem::replace(&mut self.active, slot);
        self.give_back(old);
        self.active_offset_s = t_s - elapsed_s;
        self.status
            .trajectory_id
            .store(self.active.trajectory_id, Ordering::Relaxed);
        self.status
            .trajectory_points
            .store(self.active.n_points, Ordering::Relaxed);
    }

    fn give_back(&mut self, slot: Box<ReferenceSlot>) {
        if let Err(rtrb::PushError::Full(slot)) = self.ends.slots_out.push(slot) {
            // Cannot happen (the ring holds every slot there is); never free in the RT thread.
            core::mem::forget(slot);
        }
    }

    fn measured_hold(&mut self) {
        self.hold = ReferenceSample::ZERO;
        let n = self.settings.n_joints;
        self.hold.q_rad[..n].copy_from_slice(&self.sensor.q_rad[..n]);
    }

    fn on_transitions(&mut self, transitions: &Transitions, measurement_ns: u64) {
        for transition in transitions.iter() {
            match (transition.to, transition.reason) {
                (State::Ready, Reason::FirstSensorFrame) => self.measured_hold(),
                (State::Ready, Reason::Requested(Request::ResetFault)) => {
                    // Re-arm bumplessly: the controller re-seeds from the next measurement
                    // with the torque the joints carry now (0 after torque off), and the
                    // reference holds the measured position.
                    let tau_applied_nm = self.controller.applied_torque();
                    self.controller.reset(&tau_applied_nm);
                    self.monitors.reset();
                    self.last_measurement_ns = None;
                    self.measured_hold();
                }
                (State::Ready, Reason::TrajectoryDone) => self.hold = self.reference,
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
                    let cycle = self.totals.cycles;
                    self.emit(Event::StreamStarted { cycle });
                }
                (State::Running, _) => {
                    if let Some(slot) = self.next.take() {
                        let old = core::mem::replace(&mut self.active, slot);
                        self.give_back(old);
                    }
                    self.trajectory_start_ns = measurement_ns;
                    self.paused_ns = 0;
                    self.active_offset_s = self.active.start_t_s();
                    self.trajectory_done = false;
                    let cycle = self.totals.cycles;
                    let trajectory_id = self.active.trajectory_id;
                    self.status
                        .trajectory_id
                        .store(trajectory_id, Ordering::Relaxed);
                    self.status
                        .trajectory_points
                        .store(self.active.n_points, Ordering::Relaxed);
                    self.emit(Event::ReferenceLoaded {
                        cycle,
                        trajectory_id,
                    });
                }
                (State::Stopping, _) => {
                    // Jerk-limited deceleration to rest from the last reference.
                    self.streaming = false;
                    self.stream.clear();
                    self.drop_pending_handovers();
                    self.stop_elapsed_s = 0.0;
                    self.stop_done = false;
                    self.rest.reset();
                    self.stop_duration_s = self
                        .stop_spline
                        .fill_stop(
                            &self.reference,
                            &self.motion.stop_limits,
                            self.settings.stop_time_s,
                        )
                        .unwrap_or(0.0);
                }
                (State::Fault, _) => {
                    self.streaming = false;
                    self.stream.clear();
                    self.drop_pending_handovers();
                    match transition.torque {
                        FaultTorque::Off => self.controller.set_applied_torque(&[0.0; MAX_JOINTS]),
                        FaultTorque::Stopping if transition.from != State::Fault => {
                            self.start_fault_stop(measurement_ns)
                        }
                        _ => {}
                    }
                }
                (State::Ready, _) => {
                    self.streaming = false;
                    self.stream.clear();
                    self.drop_pending_handovers();
                }
                _ => {}
            }
        }
    }

    fn sample_active(&self, t_s: f64, out: &mut ReferenceSample) {
        match &self.active.reference {
            Reference::Scenario(trajectory) => trajectory.sample(t_s, out),
            Reference::Spline(spline) => spline.sample(t_s, out),
            Reference::Empty => *out = self.hold,
        }
    }

    /// End of the active reference, in its own time (s).
    fn active_end_t_s(&self) -> f64 {
        self.active.start_t_s() + self.active.duration_s()
    }

    /// Switches to a pending splice or queued trajectory when the clock `t_s` reaches it;
    /// returns the (possibly new) trajectory time.
    fn take_handovers(&mut self, mut t_s: f64, elapsed_s: f64) -> f64 {
        let cycle = self.totals.cycles;
        let splice_at = match self.splice.as_ref().map(|slot| slot.handover) {
            Some(Handover::Splice { at_t_s, .. }) => Some(at_t_s),
            _ => None,
        };
        if let Some(at_t_s) = splice_at
            && t_s >= at_t_s
            && let Some(slot) = self.splice.take()
        {
            let new_t_s = slot.start_t_s() + (t_s - at_t_s);
            self.switch_active(slot, new_t_s, elapsed_s);
            t_s = new_t_s;
            // A queue entry followed the replaced trajectory, not this one.
            if let Some(queued) = self.queued.take() {
                self.drop_slot(queued);
            }
            let trajectory_id = self.active.trajectory_id;
            self.emit(Event::Spliced {
                cycle,
                trajectory_id,
                at_t_s,
            });
        }
        let end_t_s = self.active_end_t_s();
        if t_s >= end_t_s
            && let Some(slot) = self.queued.take()
        {
            let new_t_s = slot.start_t_s() + (t_s - end_t_s);
            self.switch_active(slot, new_t_s, elapsed_s);
            t_s = new_t_s;
            let trajectory_id = self.active.trajectory_id;
            self.emit(Event::QueueStarted {
                cycle,
                trajectory_id,
            });
        }
        t_s
    }

    /// Computes this cycle's reference for the state; `dt_s` is the measured period.
    fn update_reference(&mut self, measurement_ns: u64, dt_ns: u64) {
        match self.supervisor.state() {
            State::Running => {
                if self.supervisor.holding() {
                    self.paused_ns = self.paused_ns.saturating_add(dt_ns);
                    // Hold the setpoint reached: the trajectory clock is paused.
                    self.reference.qd_rad_s = [0.0; MAX_JOINTS];
                    self.reference.qdd_rad_s2 = [0.0; MAX_JOINTS];
                    return;
                }
                if self.streaming {
                    let now_s = Nanos(measurement_ns).as_secs_f64();
                    let mut reference = ReferenceSample::ZERO;
                    let status = self.stream.sample(now_s, &mut reference);
                    self.reference = reference;
                    if let StreamStatus::Starved(starved_s) = status {
                        self.streaming = false;
                        self.pending_request = Some(Request::Stop);
                        let cycle = self.totals.cycles;
                        self.emit(Event::StreamStarved { cycle, starved_s });
                    }
                    return;
                }
                let elapsed_ns = measurement_ns
                    .saturating_sub(self.trajectory_start_ns)
                    .saturating_sub(self.paused_ns);
                let elapsed_s = Nanos(elapsed_ns).as_secs_f64();
                let t_s = self.take_handovers(self.active_offset_s + elapsed_s, elapsed_s);
                self.trajectory_time_s = t_s;
                let mut reference = ReferenceSample::ZERO;
                self.sample_active(t_s, &mut reference);
                self.reference = reference;
                self.trajectory_done = t_s >= self.active_end_t_s();
            }
            State::Stopping => {
                // The minimum-jerk stop built at the transition, sampled on its own clock.
                self.stop_elapsed_s += Nanos(dt_ns).as_secs_f64();
                if self.stop_spline.is_empty() {
                    self.reference.qd_rad_s = [0.0; MAX_JOINTS];
                    self.reference.qdd_rad_s2 = [0.0; MAX_JOINTS];
                } else {
                    let mut reference = ReferenceSample::ZERO;
                    self.stop_spline.sample(self.stop_elapsed_s, &mut reference);
                    self.reference = reference;
                }
                self.stop_done = self.stop_elapsed_s >= self.stop_duration_s;
            }
            State::Fault => {
                // The fault reaction's stop (from the measured state), then its end held.
                let t_s =
                    Nanos(measurement_ns.saturating_sub(self.fault_stop_start_ns)).as_secs_f64();
                let mut reference = ReferenceSample::ZERO;
                self.fault_stop.sample(t_s, &mut reference);
                self.reference = reference;
                self.reaction_done = t_s >= self.fault_stop_duration_s;
            }
            _ => self.reference = self.hold,
        }
    }

    /// Defence in depth, before the control step: a reference that is not finite or lies
    /// outside the soft limits is never followed, whatever produced it (upload, stream,
    /// splice, queue, stop). Fault `bad-reference`: the reaction's stop from the measured
    /// state (or torque off if the reaction's own stop is bad); this cycle already follows
    /// the reaction, or the measured position. Allocates nothing.
    fn guard_reference(&mut self, measurement_ns: u64, dt_ns: u64) {
        let in_fault = self.supervisor.state() == State::Fault;
        let Some(fault) = self.monitors.check_reference(&self.reference, in_fault) else {
            return;
        };
        self.trajectory_done = false;
        let transitions = self.supervisor.output_fault(fault);
        self.on_transitions(&transitions, measurement_ns);
        self.emit_transitions(&transitions);
        if self.supervisor.torque_on() && self.supervisor.state() == State::Fault {
            self.update_reference(measurement_ns, dt_ns);
        }
        if self
            .monitors
            .check_reference(&self.reference, true)
            .is_some()
        {
            self.measured_hold();
            self.reference = self.hold;
        }
    }

    /// One cycle.
    pub fn run_cycle(&mut self) {
        let period_ns = self.settings.period_ns;
        let lockstep = self.settings.lockstep;
        if self.next_deadline_ns == 0 {
            self.next_deadline_ns = sys::monotonic_ns() + period_ns;
        }
        let wake_ns = if lockstep {
            sys::monotonic_ns()
        } else {
            sys::sleep_until_ns(self.next_deadline_ns);
            sys::monotonic_ns()
        };
        let wakeup_latency_ns = if lockstep {
            0
        } else {
            wake_ns.saturating_sub(self.next_deadline_ns)
        };
        self.totals.cycles += 1;
        let cycle = self.totals.cycles;
        self.ports.begin_cycle(wake_ns);

        let fresh = self.wait_sensor(wake_ns);
        let sensor_ns = sys::monotonic_ns();
        let sensor_wait_ns = sensor_ns.saturating_sub(wake_ns);
        let mut flags = if lockstep { TELEMETRY_FLAG_LOCKSTEP } else { 0 };
        if fresh {
            self.consecutive_misses = 0;
        } else {
            if self.consecutive_misses == 0 && self.supervisor.state() != State::Init {
                self.emit(Event::SensorMissStreak { cycle });
            }
            self.consecutive_misses = self.consecutive_misses.saturating_add(1);
            if self.supervisor.state() != State::Init {
                self.totals.sensor_misses += 1;
            }
            flags |= TELEMETRY_FLAG_SENSOR_MISS;
        }

        self.drain_commands();
        let shutdown = self.status.shutdown.load(Ordering::Relaxed);
        if shutdown && self.supervisor.state() == State::Running {
            self.pending_request = Some(Request::Stop);
        }

        let n = self.settings.n_joints;
        let header_ok = self.sensor.validate().is_ok() && self.sensor.header.n_joints as usize == n;
        let finite = self.sensor.q_rad[..n].iter().all(|value| value.is_finite())
            && self.sensor.qd_rad_s[..n]
                .iter()
                .all(|value| value.is_finite());
        let sensing = SensingInput {
            fresh,
            frame: &self.sensor,
            consecutive_misses: self.consecutive_misses,
            armed: self.supervisor.state() != State::Init,
            age_ns: (!lockstep && fresh)
                .then(|| sensor_ns.saturating_sub(self.sensor.monotonic_ns)),
            overrun_last_cycle: self.last_overrun,
            backend: self.ports.backend_fault(),
        };
        let fault = self.monitors.check_sensing(&sensing);
        let mut request = self.pending_request.take();
        if request == Some(Request::ResetFault) && self.supervisor.state() == State::Fault {
            // Re-arming needs a valid fresh frame: keep the reset until one comes (bounded).
            if fresh && header_ok && finite {
                self.reset_wait_cycles = 0;
            } else if self.reset_wait_cycles < RESET_WAIT_CYCLES {
                self.reset_wait_cycles += 1;
                self.pending_request = request.take();
            } else {
                let waited_cycles = self.reset_wait_cycles;
                self.reset_wait_cycles = 0;
                request = None;
                self.emit(Event::ResetExpired {
                    cycle,
                    waited_cycles,
                });
            }
        } else if request == Some(Request::Start)
            && self.autostart_waiting
            && self.supervisor.state() == State::Init
            && !(fresh && header_ok && finite)
        {
            // No first frame yet: the supervisor stays in Init this cycle. With the first
            // frame the request goes through (Init -> Ready -> Running in that same cycle).
            self.pending_request = request.take();
        } else if request.is_some() {
            self.reset_wait_cycles = 0;
        }
        if self.supervisor.state() != State::Init {
            self.autostart_waiting = false;
        }
        // A stop is done when its plan has ended and the measured joints are at rest.
        let stop_progress = match (self.supervisor.state(), self.supervisor.fault_torque()) {
            (State::Stopping, _) => {
                let since_plan_end_s = (self.stop_elapsed_s - self.stop_duration_s).max(0.0);
                self.rest.update(
                    self.monitors.limits(),
                    fresh && header_ok && finite,
                    &self.sensor.qd_rad_s[..n],
                    self.stop_done,
                    since_plan_end_s,
                )
            }
            (State::Fault, FaultTorque::Stopping) => {
                let now_ns = if lockstep {
                    self.sensor.sim_time_ns
                } else {
                    self.sensor.monotonic_ns
                };
                let t_s = Nanos(now_ns.saturating_sub(self.fault_stop_start_ns)).as_secs_f64();
                self.rest.update(
                    self.monitors.limits(),
                    fresh && header_ok && finite,
                    &self.sensor.qd_rad_s[..n],
                    self.reaction_done,
                    (t_s - self.fault_stop_duration_s).max(0.0),
                )
            }
            _ => StopProgress::Moving,
        };
        let trajectory_ready = self.next.is_some()
            || self.stream_starting
            || !matches!(self.active.reference, Reference::Empty);
        let input = CycleInput {
            sensor_fresh: fresh,
            sensor_header_ok: header_ok,
            sensor_finite: finite,
            fault,
            request,
            trajectory_ready,
            trajectory_done: self.trajectory_done,
            stop_done: self.stop_done,
            reaction_done: self.reaction_done,
            stop_progress,
        };
        let transitions = self.supervisor.step(&input);
        // Lockstep measures on the plant's clock; real time on the sensor's monotonic stamp.
        let measurement_ns = if lockstep {
            self.sensor.sim_time_ns
        } else {
            self.sensor.monotonic_ns
        };
        self.on_transitions(&transitions, measurement_ns);
        self.emit_transitions(&transitions);
        if self.stream_starting && self.supervisor.state() != State::Ready {
            // The stream's Start was refused: forget it.
            self.stream_starting = false;
            self.stream.clear();
        }
        if self.supervisor.state() != State::Running {
            self.trajectory_done = false;
        }
        if self.supervisor.state() != State::Stopping {
            self.stop_done = false;
        }

        // Control step (only on a fresh, valid frame while torque is on). A missed frame sends
        // nothing: the drive holds the last torque (its watchdog outlasts the miss limit), and
        // a repeated command would only push the plant's next sample later.
        let mut send = false;
        let torque_on = self.supervisor.torque_on();
        if torque_on && fresh {
            let dt_ns = match self.last_measurement_ns {
                Some(previous_ns) => measurement_ns.saturating_sub(previous_ns),
                None => period_ns,
            };
            self.last_measurement_ns = Some(measurement_ns);
            self.update_reference(measurement_ns, dt_ns);
            self.guard_reference(measurement_ns, dt_ns);
            let input = &mut self.input;
            input.now = Nanos(measurement_ns);
            input.dt = Nanos(dt_ns);
            input.q_rad = self.sensor.q_rad;
            input.qd_rad_s = self.sensor.qd_rad_s;
            input.q_des_rad = self.reference.q_rad;
            input.qd_des_rad_s = self.reference.qd_rad_s;
            input.qdd_des_rad_s2 = self.reference.qdd_rad_s2;
            self.controller.step(&self.input, &mut self.output);
            // Output monitors: a non-finite torque is never sent (Fault, torque off below);
            // following error and saturation start the controlled stop next cycle.
            let verdict = self.monitors.check_output(
                &self.output.diag.e_rad,
                &self.output.tau_nm,
                self.output.diag.saturated_mask,
            );
            if self.output.tau_nm[..n].iter().all(|tau| tau.is_finite()) {
                self.command.mode = MODE_TORQUE;
                self.command.torque_nm = self.output.tau_nm;
            }
            if let Some(fault) = verdict {
                let transitions = self.supervisor.output_fault(fault);
                self.on_transitions(&transitions, measurement_ns);
                self.emit_transitions(&transitions);
            }
            send = true;
        } else if !torque_on {
            self.last_measurement_ns = if fresh {
                Some(measurement_ns)
            } else {
                self.last_measurement_ns
            };
            // Torque off; in lockstep answer only fresh frames so the plant clock keeps pace.
            send = fresh || !lockstep;
        }
        if !self.supervisor.torque_on() {
            self.command.mode = MODE_DISABLED;
            self.command.torque_nm = [0.0; MAX_JOINTS];
        }
        if self.supervisor.state() == State::Fault {
            self.ports.stop();
        }
        let compute_done_ns = sys::monotonic_ns();
        if send && (fresh || self.command_seq > 0 || !lockstep) {
            self.command_seq += 1;
            self.command.seq = self.command_seq;
            self.command.answers_seq = self.sensor.seq;
            self.command.period_ns = period_ns;
            self.command.flags = if lockstep { COMMAND_FLAG_LOCKSTEP } else { 0 };
            self.command.joint_enable_mask = self.joint_enable_mask;
            self.command.sent_monotonic_ns = compute_done_ns;
            self.ports.send_command(&self.command);
        }
        let sent_ns = sys::monotonic_ns();

        // Pacing: next deadline; an overrun skips whole periods (no catch-up burst).
        if !lockstep {
            self.next_deadline_ns += period_ns;
            if sent_ns >= self.next_deadline_ns {
                let behind = (sent_ns - self.next_deadline_ns) / period_ns + 1;
                self.next_deadline_ns += behind * period_ns;
                self.totals.overruns += 1;
                self.totals.skipped_periods += behind;
                flags |= TELEMETRY_FLAG_OVERRUN;
            }
        }
        self.last_overrun = flags & TELEMETRY_FLAG_OVERRUN != 0;
        if self.supervisor.holding() {
            flags |= TELEMETRY_FLAG_HOLDING;
        }
        if self.streaming {
            flags |= TELEMETRY_FLAG_STREAMING;
        }

        let histograms = &mut self.histograms;
        histograms
            .wakeup_latency_ns
            .saturating_record(wakeup_latency_ns.max(1));
        histograms
            .sensor_wait_ns
            .saturating_record(sensor_wait_ns.max(1));
        let compute_ns = compute_done_ns.saturating_sub(sensor_ns);
        histograms.compute_ns.saturating_record(compute_ns.max(1));
        histograms
            .send_ns
            .saturating_record(sent_ns.saturating_sub(compute_done_ns).max(1));

        self.publish_telemetry(
            cycle,
            wake_ns,
            wakeup_latency_ns,
            sensor_wait_ns,
            compute_ns,
            flags,
            measurement_ns,
        );

        let state = self.supervisor.state();
        if shutdown
            && (matches!(state, State::Ready | State::Init | State::Fault)
                || self.consecutive_misses >= 2)
        {
            // Controlled stop done (or the plant is gone): torque off and end.
            self.command.mode = MODE_DISABLED;
            self.command.torque_nm = [0.0; MAX_JOINTS];
            self.command_seq += 1;
            self.command.seq = self.command_seq;
            self.command.sent_monotonic_ns = sys::monotonic_ns();
            self.ports.send_command(&self.command);
            self.ports.finish();
            self.ended = true;
            self.emit(Event::LoopEnded { cycle });
            self.status.loop_ended.store(true, Ordering::Release);
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn publish_telemetry(
        &mut self,
        cycle: u64,
        wake_ns: u64,
        wakeup_latency_ns: u64,
        sensor_wait_ns: u64,
        compute_ns: u64,
        flags: u32,
        measurement_ns: u64,
    ) {
        let n = self.settings.n_joints;
        let status = &self.status;
        let gateway_drops = status.gateway_drops.load(Ordering::Relaxed);
        let frame = &mut self.record.frame;
        frame.cycle = cycle;
        frame.monotonic_ns = if self.settings.lockstep {
            wake_ns
        } else {
            self.next_deadline_ns
        };
        frame.sensor_seq = self.sensor.seq;
        frame.wakeup_latency_ns = wakeup_latency_ns;
        frame.sensor_wait_ns = sensor_wait_ns;
        frame.compute_ns = compute_ns;
        frame.overrun_count = self.totals.overruns;
        frame.sensor_misses = self.totals.sensor_misses;
        frame.telemetry_drops = self.totals.telemetry_drops + gateway_drops;
        frame.state = self.supervisor.state().as_u32();
        frame.fault_code = self.supervisor.fault_code();
        frame.flags = flags;
        frame.saturated_mask = self.output.diag.saturated_mask;
        frame.trajectory_id = self.active.trajectory_id;
        frame.trajectory_time_s = self.trajectory_time_s;
        frame.q_rad[..n].copy_from_slice(&self.sensor.q_rad[..n]);
        frame.qd_rad_s[..n].copy_from_slice(&self.sensor.qd_rad_s[..n]);
        frame.q_des_rad[..n].copy_from_slice(&self.reference.q_rad[..n]);
        frame.qd_des_rad_s[..n].copy_from_slice(&self.reference.qd_rad_s[..n]);
        frame.qdd_des_rad_s2[..n].copy_from_slice(&self.reference.qdd_rad_s2[..n]);
        frame.e_rad[..n].copy_from_slice(&self.output.diag.e_rad[..n]);
        frame.tau_nm[..n].copy_from_slice(&self.command.torque_nm[..n]);
        frame.hhat_nm[..n].copy_from_slice(&self.output.diag.hhat_nm[..n]);
        frame.eps[..n].copy_from_slice(&self.output.diag.eps_rad_s2[..n]);
        let state = frame.state;
        let fault_code = frame.fault_code;
        self.record.measurement_time_ns = measurement_ns;
        let mut pushed = self.ends.telemetry.push(self.record);
        if self.settings.lockstep {
            // Lockstep is not real time: the loop waits for its slowest consumer instead of
            // dropping telemetry (a run must be complete to be compared), up to the lockstep
            // timeout in case the gateway is gone.
            let give_up_ns = sys::monotonic_ns().saturating_add(self.settings.lockstep_timeout_ns);
            while let Err(rtrb::PushError::Full(record)) = pushed {
                if sys::monotonic_ns() > give_up_ns {
                    pushed = Err(rtrb::PushError::Full(record));
                    break;
                }
                // A sleep, not a yield: the gateway runs at a lower priority, perhaps on
                // this core.
                sys::sleep_until_ns(sys::monotonic_ns() + SENSOR_POLL_STEP_NS);
                pushed = self.ends.telemetry.push(record);
            }
        }
        if pushed.is_err() {
            self.totals.telemetry_drops += 1;
            status
                .rt_drops
                .store(self.totals.telemetry_drops, Ordering::Relaxed);
        }
        status.heartbeat.store(cycle, Ordering::Release);
        if flags & TELEMETRY_FLAG_SENSOR_MISS == 0 {
            status.good_cycles.fetch_add(1, Ordering::Relaxed);
        }
        status.state.store(state, Ordering::Relaxed);
        status.fault_code.store(fault_code, Ordering::Relaxed);
        status.flags.store(flags, Ordering::Relaxed);
        status
            .overruns
            .store(self.totals.overruns, Ordering::Relaxed);
        status
            .sensor_misses
            .store(self.totals.sensor_misses, Ordering::Relaxed);
        for joint_idx in 0..n {
            status.q_rad_bits[joint_idx]
                .store(self.sensor.q_rad[joint_idx].to_bits(), Ordering::Relaxed);
        }
    }
}

/// What real-time setup achieved; warnings name the missing capability or rlimit.
#[derive(Debug, Default)]
pub struct RtSetupReport {
    /// Settings that could not be applied (best effort continues).
    pub warnings: Vec<String>,
    /// Held open while the loop runs.
    pub dma_latency: Option<sys::CpuDmaLatency>,
}

/// Applies the real-time settings to the calling thread; with `require_rt` the first failure
/// is an error, otherwise failures become warnings.
pub fn setup_realtime(rt: &crate::config::RtSection) -> Result<RtSetupReport, String> {
    let mut report = RtSetupReport::default();
    let problem = |message: String, report: &mut RtSetupReport| -> Result<(), String> {
        if rt.require_rt {
            Err(message)
        } else {
            report.warnings.push(message);
            Ok(())
        }
    };
    if rt.lock_memory
        && let Err(error) = sys::lock_all_memory()
    {
        problem(error.to_string(), &mut report)?;
    }
    sys::prefault_stack(rt.stack_prefault_bytes);
    if let Some(cpu) = rt.cpu {
        let pinned = core_affinity::get_core_ids()
            .and_then(|ids| ids.into_iter().find(|id| id.id == cpu))
            .map(core_affinity::set_for_current)
            .unwrap_or(false);
        if !pinned {
            problem(
                format!("could not pin the RT thread to CPU {cpu}"),
                &mut report,
            )?;
        }
    }
    if let Err(error) = sys::set_fifo_priority(rt.priority) {
        problem(error.to_string(), &mut report)?;
    }
    if rt.cpu_dma_latency {
        match sys::CpuDmaLatency::hold_zero() {
            Ok(guard) => report.dma_latency = Some(guard),
            Err(error) => problem(error.to_string(), &mut report)?,
        }
    }
    Ok(report)
}
