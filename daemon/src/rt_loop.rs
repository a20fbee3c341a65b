//! The RT thread's loop: one control cycle per period — sleep to the absolute deadline (or, in
//! lockstep, wait for the plant's answer) → newest sensor frame (bounded poll) → gateway
//! commands at the cycle boundary → monitors and supervisor → reference ([`crate::motion`]) →
//! `Controller::step` → command → one telemetry record and any events into preallocated rings.
//!
//! [`RtLoop`] is generic over its plant ([`PlantIo`]: iceoryx2 or CAN, the closed
//! [`Plant`] in production) and its [`Clock`] ([`SystemClock`] in production), statically
//! dispatched; the unit tests run it against a fake plant and a fake clock.
//!
//! Inside [`RtLoop::run_cycle`] there is no allocation, no logging, no lock and no system call
//! but `clock_gettime` and `clock_nanosleep` (lockstep adds `sched_yield` while it spins for
//! the plant's answer, and sleeps after [`crate::sensing::LOCKSTEP_SPIN_NS`]). The
//! counting-allocator test in `daemon/tests/` checks it over 10 000 cycles.

use std::sync::Arc;
use std::sync::atomic::Ordering;

use tdcim_control::{
    Controller, ControllerConfig, MAX_JOINTS, Nanos, StepInput, StepOutput, StepStatus,
};
use tdcim_shm_types::{
    COMMAND_FLAG_LOCKSTEP, CommandFrame, MODE_DISABLED, MODE_TORQUE, TELEMETRY_FLAG_GAP_HELD,
    TELEMETRY_FLAG_HOLDING, TELEMETRY_FLAG_LOCKSTEP, TELEMETRY_FLAG_OVERRUN,
    TELEMETRY_FLAG_SENSOR_MISS, TELEMETRY_FLAG_STREAMING, TELEMETRY_FLAG_WARMUP, TelemetryFrame,
};

pub use crate::clock::{Clock, SystemClock};
pub use crate::loop_stats::{CycleTiming, LoopHistograms, LoopTotals};
pub use crate::motion::MotionSettings;

use crate::backend::{Plant, PlantIo};
use crate::monitors::{Monitors, SafetyLimits, SensingInput};
use crate::motion::Motion;
use crate::ring::{
    Event, ReferenceSlot, RingOutbox, RtCommand, RtEnds, SharedStatus, TelemetryRecord,
};
use crate::sensing::{SENSOR_POLL_STEP_NS, SensorIntake, Wait};
use crate::supervisor::{
    CycleInput, FaultTorque, Gated, Reason, Request, RequestGate, State, Supervisor, Transitions,
};

pub use crate::supervisor::RESET_WAIT_CYCLES;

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

/// The loop's whole state; everything is allocated in [`RtLoop::new`].
pub struct RtLoop<P: PlantIo = Plant, C: Clock = SystemClock> {
    settings: LoopSettings,
    plant: P,
    clock: C,
    ends: RtEnds,
    status: Arc<SharedStatus>,
    controller: Controller,
    supervisor: Supervisor,
    monitors: Monitors,
    motion: Motion,
    requests: RequestGate,
    intake: SensorIntake,
    command: CommandFrame,
    record: TelemetryRecord,
    input: StepInput,
    output: StepOutput,
    joint_enable_mask: u32,
    last_measurement_ns: Option<u64>,
    last_overrun: bool,
    command_seq: u64,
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

impl<P: PlantIo> RtLoop<P, SystemClock> {
    /// Builds the loop on the system clock; `initial` is a prepared reference
    /// (`--trajectory`) and `autostart` starts it on the first valid sensor frame.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        settings: LoopSettings,
        controller_config: ControllerConfig,
        plant: P,
        ends: RtEnds,
        status: Arc<SharedStatus>,
        active: Box<ReferenceSlot>,
        initial: Option<Box<ReferenceSlot>>,
        autostart: bool,
    ) -> Result<RtLoop<P, SystemClock>, RtLoopError> {
        let rooms = (plant, SystemClock, ends, status);
        RtLoop::with_clock(
            settings,
            controller_config,
            rooms,
            active,
            initial,
            autostart,
        )
    }
}

impl<P: PlantIo, C: Clock> RtLoop<P, C> {
    /// Builds the loop on `clock` (`rooms`: plant, clock, ring ends, shared status).
    pub fn with_clock(
        settings: LoopSettings,
        controller_config: ControllerConfig,
        rooms: (P, C, RtEnds, Arc<SharedStatus>),
        active: Box<ReferenceSlot>,
        initial: Option<Box<ReferenceSlot>>,
        autostart: bool,
    ) -> Result<RtLoop<P, C>, RtLoopError> {
        let (plant, clock, ends, status) = rooms;
        let controller = Controller::new(controller_config).map_err(RtLoopError::Controller)?;
        let n = settings.n_joints;
        let joint_enable_mask = if n >= 32 { u32::MAX } else { (1u32 << n) - 1 };
        let n_joints = n.min(MAX_JOINTS) as u16;
        let mut record = TelemetryRecord::ZERO;
        record.frame = TelemetryFrame::new(n_joints);
        let safety = SafetyLimits::minimal(n, settings.sensor_timeout_cycles);
        Ok(RtLoop {
            settings,
            plant,
            clock,
            ends,
            status,
            controller,
            supervisor: Supervisor::new(true),
            monitors: Monitors::new(safety),
            motion: Motion::new(
                n,
                settings.period_ns,
                settings.stop_time_s,
                safety,
                active,
                initial,
            ),
            requests: RequestGate::new(autostart),
            intake: SensorIntake::new(),
            command: CommandFrame::new(n_joints),
            record,
            input: StepInput::ZERO,
            output: StepOutput::ZERO,
            joint_enable_mask,
            last_measurement_ns: None,
            last_overrun: false,
            command_seq: 0,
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
        self.motion.set_safety(limits);
    }

    /// Sets the stop limits and streaming play-out (before running; allocates nothing).
    pub fn set_motion(&mut self, motion: MotionSettings) {
        self.motion.set_settings(motion);
    }

    /// Whether the loop is following a setpoint stream.
    pub fn streaming(&self) -> bool {
        self.motion.streaming()
    }

    /// The current state.
    pub fn state(&self) -> State {
        self.supervisor.state()
    }

    /// Totals so far.
    pub fn totals(&self) -> LoopTotals {
        self.totals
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

    /// One cycle.
    pub fn run_cycle(&mut self) {
        let (wake_ns, wakeup_latency_ns) = self.wake();
        let deadline_ns = self.next_deadline_ns; // before `pace` moves it to the next cycle
        self.totals.cycles += 1;
        let cycle = self.totals.cycles;
        self.plant.begin_cycle(wake_ns);

        // Sensing: the newest frame, counted if missing, judged by the sensing monitors.
        let fresh = self.receive(wake_ns);
        let sensor_ns = self.clock.now_ns();
        let mut flags = self.count_miss(fresh, cycle);
        let valid = fresh && self.intake.valid(self.settings.n_joints);
        let fault = self.check_sensing(fresh, sensor_ns);

        // Requests at the cycle boundary, then the supervisor judges the cycle, once.
        self.drain_commands();
        let shutdown = self.status.shutdown.load(Ordering::Relaxed);
        let request = self.take_request(valid, shutdown, cycle);
        let (state, fault_torque) = (self.supervisor.state(), self.supervisor.fault_torque());
        let (qd_rad_s, now_ns) = (self.intake.frame.qd_rad_s, self.measurement_ns());
        let stop_progress =
            (self.motion).stop_progress(state, fault_torque, valid, &qd_rad_s, now_ns);
        let transitions = self.supervisor.step(&CycleInput {
            sensor_valid: valid,
            fault,
            request,
            trajectory_ready: self.motion.trajectory_ready(),
            trajectory_done: self.motion.trajectory_done(),
            stop_progress,
        });
        self.on_transitions(&transitions);

        // Reference, control step and command.
        let send = self.control(fresh, &mut flags);
        if self.supervisor.state() == State::Fault {
            self.plant.stop();
        }
        let compute_done_ns = self.clock.now_ns();
        if send && (fresh || self.command_seq > 0 || !self.settings.lockstep) {
            self.send_command(compute_done_ns);
        }
        let sent_ns = self.clock.now_ns();
        flags |= self.pace(sent_ns);
        if self.supervisor.holding() {
            flags |= TELEMETRY_FLAG_HOLDING;
        }
        if self.motion.streaming() {
            flags |= TELEMETRY_FLAG_STREAMING;
        }

        let timing = CycleTiming {
            deadline_ns,
            wake_ns,
            wakeup_latency_ns,
            sensor_wait_ns: sensor_ns.saturating_sub(wake_ns),
            compute_ns: compute_done_ns.saturating_sub(sensor_ns),
            send_ns: sent_ns.saturating_sub(compute_done_ns),
        };
        self.histograms.record(&timing);
        self.publish_telemetry(cycle, &timing, flags);

        let state = self.supervisor.state();
        if shutdown
            && (matches!(state, State::Ready | State::Init | State::Fault)
                || self.intake.consecutive_misses >= 2)
        {
            self.finish(cycle);
        }
    }

    /// Waits (bounded) for this cycle's frame; returns whether a fresh one arrived.
    fn receive(&mut self, wake_ns: u64) -> bool {
        let lockstep = self.settings.lockstep;
        let wait = Wait {
            lockstep,
            cycle_start_ns: wake_ns,
            deadline_ns: if lockstep {
                wake_ns + self.settings.lockstep_timeout_ns
            } else {
                self.next_deadline_ns + self.settings.sensor_deadline_ns
            },
            command_seq: self.command_seq,
        };
        let (plant, clock) = (&mut self.plant, &mut self.clock);
        self.intake.wait(plant, clock, &wait, &self.status.shutdown)
    }

    /// The request the supervisor sees (SIGTERM stops a motion; see [`RequestGate`]).
    fn take_request(&mut self, valid: bool, shutdown: bool, cycle: u64) -> Option<Request> {
        if shutdown && self.supervisor.state() == State::Running {
            self.requests.put(Request::Stop);
        }
        match self.requests.take(self.supervisor.state(), valid) {
            Gated::Request(request) => request,
            Gated::ResetExpired(waited_cycles) => {
                let expired = Event::ResetExpired {
                    cycle,
                    waited_cycles,
                };
                self.emit(expired);
                None
            }
        }
    }

    /// Sleeps to the deadline (real time) or not at all (lockstep); returns the wake-up time
    /// and its latency past the deadline.
    fn wake(&mut self) -> (u64, u64) {
        if self.next_deadline_ns == 0 {
            self.next_deadline_ns = self.clock.now_ns() + self.settings.period_ns;
        }
        if self.settings.lockstep {
            return (self.clock.now_ns(), 0);
        }
        self.clock.sleep_until_ns(self.next_deadline_ns);
        let wake_ns = self.clock.now_ns();
        (wake_ns, wake_ns.saturating_sub(self.next_deadline_ns))
    }

    /// The time of the newest measurement: the plant's simulated clock in lockstep, the
    /// sensor's monotonic stamp in real time (the one place the choice is made).
    fn measurement_ns(&self) -> u64 {
        if self.settings.lockstep {
            self.intake.frame.sim_time_ns
        } else {
            self.intake.frame.monotonic_ns
        }
    }

    /// Counts a missed frame; returns the cycle's first telemetry flags.
    fn count_miss(&mut self, fresh: bool, cycle: u64) -> u32 {
        let mut flags = if self.settings.lockstep {
            TELEMETRY_FLAG_LOCKSTEP
        } else {
            0
        };
        if fresh {
            return flags;
        }
        let armed = self.supervisor.state() != State::Init;
        if self.intake.consecutive_misses == 1 && armed {
            self.emit(Event::SensorMissStreak { cycle });
        }
        if armed {
            self.totals.sensor_misses += 1;
        }
        flags |= TELEMETRY_FLAG_SENSOR_MISS;
        flags
    }

    fn check_sensing(&mut self, fresh: bool, sensor_ns: u64) -> Option<crate::monitors::Fault> {
        let sensing = SensingInput {
            fresh,
            frame: &self.intake.frame,
            consecutive_misses: self.intake.consecutive_misses,
            armed: self.supervisor.state() != State::Init,
            age_ns: (!self.settings.lockstep && fresh)
                .then(|| sensor_ns.saturating_sub(self.intake.frame.monotonic_ns)),
            overrun_last_cycle: self.last_overrun,
            backend: self.plant.backend_fault(),
        };
        self.monitors.check_sensing(&sensing)
    }

    fn emit(&mut self, event: Event) {
        // A full event ring loses the event; the telemetry still shows the state.
        let _ = self.ends.events.push(event);
    }

    /// Acts on a set of transitions (the controller, the monitors and playback), then
    /// queues them as events.
    fn on_transitions(&mut self, transitions: &Transitions) {
        let measurement_ns = self.measurement_ns();
        for transition in transitions.iter() {
            match (transition.to, transition.reason, transition.torque) {
                (State::Ready, Reason::Requested(Request::ResetFault), _) => {
                    // Re-arm bumplessly: the controller re-seeds from the next measurement
                    // with the torque the joints carry now (0 after torque off).
                    let tau_applied_nm = self.controller.applied_torque();
                    self.controller.reset(&tau_applied_nm);
                    self.monitors.reset();
                    self.last_measurement_ns = None;
                }
                (State::Fault, _, FaultTorque::Off) => {
                    self.controller.set_applied_torque(&[0.0; MAX_JOINTS]);
                }
                _ => {}
            }
            let (q_rad, qd_rad_s) = (self.intake.frame.q_rad, self.intake.frame.qd_rad_s);
            let mut outbox = RingOutbox::new(&mut self.ends, self.totals.cycles);
            self.motion
                .on_transition(transition, &q_rad, &qd_rad_s, measurement_ns, &mut outbox);
        }
        self.motion.settle(self.supervisor.state());
        let cycle = self.totals.cycles;
        for &transition in transitions.iter() {
            self.emit(Event::Transition { cycle, transition });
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

    fn drain_commands(&mut self) {
        let state = self.supervisor.state();
        let now_s = Nanos(self.measurement_ns()).as_secs_f64();
        while let Ok(command) = self.ends.commands.pop() {
            let request = match command {
                RtCommand::Request(request) => Some(request),
                RtCommand::SetParams(config) => {
                    if self.controller.reconfigure(config).is_ok() {
                        let cycle = self.totals.cycles;
                        self.emit(Event::Reconfigured { cycle });
                    }
                    None
                }
                RtCommand::Setpoint(point) => {
                    let mut outbox = RingOutbox::new(&mut self.ends, self.totals.cycles);
                    let motion = &mut self.motion;
                    motion.take_setpoint(state, &point, now_s, &mut outbox)
                }
            };
            if let Some(request) = request {
                self.requests.put(request);
            }
        }
        while let Ok(slot) = self.ends.slots_in.pop() {
            let mut outbox = RingOutbox::new(&mut self.ends, self.totals.cycles);
            let answer = &self.status.handover_answer;
            let confirm = |ticket, verdict| answer.decide(ticket, verdict);
            if let Some(request) = self.motion.take_slot(state, slot, confirm, &mut outbox) {
                self.requests.put(request);
            }
        }
    }

    /// Samples the reference for the state at the measurement; a starved stream asks for Stop.
    fn sample_reference(&mut self, measurement_ns: u64, dt_ns: u64) {
        let (state, holding) = (self.supervisor.state(), self.supervisor.holding());
        let mut outbox = RingOutbox::new(&mut self.ends, self.totals.cycles);
        let motion = &mut self.motion;
        if let Some(request) = motion.sample(state, holding, measurement_ns, dt_ns, &mut outbox) {
            self.requests.put(request);
        }
    }

    /// The control step (only on a fresh frame while torque is on); returns whether to send.
    /// A missed frame sends nothing: the drive holds the last torque (its watchdog outlasts
    /// the miss limit), and a repeated command would only push the plant's next sample later.
    fn control(&mut self, fresh: bool, flags: &mut u32) -> bool {
        let n = self.settings.n_joints;
        let measurement_ns = self.measurement_ns();
        let torque_on = self.supervisor.torque_on();
        let mut send = false;
        if torque_on && fresh {
            let dt_ns = match self.last_measurement_ns {
                Some(previous_ns) => measurement_ns.saturating_sub(previous_ns),
                None => self.settings.period_ns,
            };
            self.last_measurement_ns = Some(measurement_ns);
            self.sample_reference(measurement_ns, dt_ns);
            self.guard_reference(measurement_ns, dt_ns);
            let reference = self.motion.reference();
            let input = &mut self.input;
            input.now = Nanos(measurement_ns);
            input.dt = Nanos(dt_ns);
            input.q_rad = self.intake.frame.q_rad;
            input.qd_rad_s = self.intake.frame.qd_rad_s;
            input.q_des_rad = reference.q_rad;
            input.qd_des_rad_s = reference.qd_rad_s;
            input.qdd_des_rad_s2 = reference.qdd_rad_s2;
            *flags |= match self.controller.step(&self.input, &mut self.output) {
                StepStatus::Warmup => TELEMETRY_FLAG_WARMUP,
                StepStatus::GapHeld => TELEMETRY_FLAG_GAP_HELD,
                // Non-finite torques are caught below; the rest repeat the previous torque.
                _ => 0,
            };
            // Output monitors: a non-finite torque is never sent (Fault, torque off below);
            // following error and saturation start the controlled stop next cycle.
            let diag = &self.output.diag;
            let verdict =
                self.monitors
                    .check_output(&diag.e_rad, &self.output.tau_nm, diag.saturated_mask);
            if self.output.tau_nm[..n].iter().all(|tau| tau.is_finite()) {
                self.command.mode = MODE_TORQUE;
                self.command.torque_nm = self.output.tau_nm;
            }
            if let Some(fault) = verdict {
                let transitions = self.supervisor.output_fault(fault);
                self.on_transitions(&transitions);
            }
            send = true;
        } else if !torque_on {
            if fresh {
                self.last_measurement_ns = Some(measurement_ns);
            }
            // Torque off; in lockstep answer only fresh frames so the plant clock keeps pace.
            send = fresh || !self.settings.lockstep;
        }
        if !self.supervisor.torque_on() {
            self.command.mode = MODE_DISABLED;
            self.command.torque_nm = [0.0; MAX_JOINTS];
        }
        send
    }

    /// Defence in depth, before the control step: a reference that is not finite or lies
    /// outside the soft limits is never followed, whatever produced it (upload, stream,
    /// splice, queue, stop). Fault `bad-reference`: the reaction's stop from the measured
    /// state (or torque off if the reaction's own stop is bad); this cycle already follows
    /// the reaction, or the measured position. Allocates nothing.
    fn guard_reference(&mut self, measurement_ns: u64, dt_ns: u64) {
        let in_fault = self.supervisor.state() == State::Fault;
        let reference = self.motion.reference();
        let Some(fault) = self.monitors.check_reference(reference, in_fault) else {
            return;
        };
        let transitions = self.supervisor.output_fault(fault);
        self.on_transitions(&transitions);
        if self.supervisor.torque_on() && self.supervisor.state() == State::Fault {
            self.sample_reference(measurement_ns, dt_ns);
        }
        let reference = self.motion.reference();
        if self.monitors.check_reference(reference, true).is_some() {
            self.motion.fall_back_to_measured(&self.intake.frame.q_rad);
        }
    }

    fn send_command(&mut self, sent_ns: u64) {
        self.command_seq += 1;
        let command = &mut self.command;
        command.seq = self.command_seq;
        command.answers_seq = self.intake.frame.seq;
        command.period_ns = self.settings.period_ns;
        command.flags = if self.settings.lockstep {
            COMMAND_FLAG_LOCKSTEP
        } else {
            0
        };
        command.joint_enable_mask = self.joint_enable_mask;
        command.sent_monotonic_ns = sent_ns;
        self.plant.send_command(&self.command);
    }

    /// Real time: the next deadline; an overrun skips whole periods (no catch-up burst).
    /// Returns the overrun flag.
    fn pace(&mut self, sent_ns: u64) -> u32 {
        let period_ns = self.settings.period_ns;
        let mut flags = 0;
        if !self.settings.lockstep {
            self.next_deadline_ns += period_ns;
            if sent_ns >= self.next_deadline_ns {
                let behind = (sent_ns - self.next_deadline_ns) / period_ns + 1;
                self.next_deadline_ns += behind * period_ns;
                self.totals.overruns += 1;
                self.totals.skipped_periods += behind;
                flags |= TELEMETRY_FLAG_OVERRUN;
            }
        }
        self.last_overrun = flags != 0;
        flags
    }

    /// Shutdown complete (controlled stop done, or the plant gone): torque off and end.
    fn finish(&mut self, cycle: u64) {
        self.command.mode = MODE_DISABLED;
        self.command.torque_nm = [0.0; MAX_JOINTS];
        self.command_seq += 1;
        self.command.seq = self.command_seq;
        self.command.sent_monotonic_ns = self.clock.now_ns();
        self.plant.send_command(&self.command);
        self.plant.finish();
        self.ended = true;
        self.emit(Event::LoopEnded { cycle });
        self.status.loop_ended.store(true, Ordering::Release);
    }

    fn publish_telemetry(&mut self, cycle: u64, timing: &CycleTiming, flags: u32) {
        let n = self.settings.n_joints;
        let status = &self.status;
        let gateway_drops = status.gateway_drops.load(Ordering::Relaxed);
        let (trajectory_id, trajectory_points) = self.motion.active_id();
        let reference = self.motion.reference();
        let measurement_ns = self.measurement_ns();
        let frame = &mut self.record.frame;
        frame.cycle = cycle;
        // Lockstep runs on the plant's clock: its recordings carry the simulated time.
        frame.monotonic_ns = if self.settings.lockstep {
            measurement_ns
        } else {
            timing.deadline_ns
        };
        frame.sensor_seq = self.intake.frame.seq;
        frame.wakeup_latency_ns = timing.wakeup_latency_ns;
        frame.sensor_wait_ns = timing.sensor_wait_ns;
        frame.compute_ns = timing.compute_ns;
        frame.overrun_count = self.totals.overruns;
        frame.sensor_misses = self.totals.sensor_misses;
        frame.telemetry_drops = self.totals.telemetry_drops + gateway_drops;
        frame.state = self.supervisor.state().as_u32();
        frame.fault_code = self.supervisor.fault_code();
        frame.flags = flags;
        frame.saturated_mask = self.output.diag.saturated_mask;
        frame.trajectory_id = trajectory_id;
        frame.trajectory_time_s = self.motion.trajectory_time_s();
        frame.q_rad[..n].copy_from_slice(&self.intake.frame.q_rad[..n]);
        frame.qd_rad_s[..n].copy_from_slice(&self.intake.frame.qd_rad_s[..n]);
        frame.q_des_rad[..n].copy_from_slice(&reference.q_rad[..n]);
        frame.qd_des_rad_s[..n].copy_from_slice(&reference.qd_rad_s[..n]);
        frame.qdd_des_rad_s2[..n].copy_from_slice(&reference.qdd_rad_s2[..n]);
        frame.e_rad[..n].copy_from_slice(&self.output.diag.e_rad[..n]);
        frame.tau_nm[..n].copy_from_slice(&self.command.torque_nm[..n]);
        frame.hhat_nm[..n].copy_from_slice(&self.output.diag.hhat_nm[..n]);
        frame.eps[..n].copy_from_slice(&self.output.diag.eps_rad_s2[..n]);
        self.record.measurement_time_ns = measurement_ns;
        status.trajectory_id.store(trajectory_id, Ordering::Relaxed);
        status
            .trajectory_points
            .store(trajectory_points, Ordering::Relaxed);
        let mut pushed = self.ends.telemetry.push(self.record);
        if self.settings.lockstep {
            // Lockstep is not real time: the loop waits for its slowest consumer instead of
            // dropping telemetry (a run must be complete to be compared), up to the lockstep
            // timeout in case the gateway is gone.
            let give_up_ns = self
                .clock
                .now_ns()
                .saturating_add(self.settings.lockstep_timeout_ns);
            while let Err(rtrb::PushError::Full(record)) = pushed {
                if self.clock.now_ns() > give_up_ns {
                    pushed = Err(rtrb::PushError::Full(record));
                    break;
                }
                // A sleep, not a yield: the gateway runs at a lower priority, perhaps on
                // this core.
                let now_ns = self.clock.now_ns();
                self.clock.sleep_until_ns(now_ns + SENSOR_POLL_STEP_NS);
                pushed = self.ends.telemetry.push(record);
            }
        }
        let status = &self.status;
        if pushed.is_err() {
            self.totals.telemetry_drops += 1;
            status
                .rt_drops
                .store(self.totals.telemetry_drops, Ordering::Relaxed);
        }
        let frame = &self.record.frame;
        status.publish_cycle(frame, &self.intake.frame.q_rad[..n]);
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests;
