//! What crosses between the daemon's threads, and how: preallocated wait-free SPSC rings
//! (`rtrb`) for telemetry records, events and gateway commands, a pair of rings that moves
//! preallocated trajectory slots to the RT thread and back, and a block of atomics with the
//! RT thread's status. Nothing here blocks, locks or allocates after construction.

use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};

use rtrb::{Consumer, Producer, RingBuffer};
use tdcim_control::spline::JointSpline;
use tdcim_control::trajectory::Trajectory;
use tdcim_control::{ControllerConfig, MAX_JOINTS};
use tdcim_shm_types::TelemetryFrame;

use crate::stream::StreamPoint;
use crate::supervisor::{Request, State, Transition};

/// One cycle's telemetry, as the RT thread queues it for the gateway.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TelemetryRecord {
    /// The frame the gateway publishes.
    pub frame: TelemetryFrame,
    /// Plant time of the measurement used (sim time in lockstep, else the sensor's monotonic
    /// timestamp), ns; the CSV's `t_s`.
    pub measurement_time_ns: u64,
}

impl TelemetryRecord {
    /// All zero.
    pub const ZERO: TelemetryRecord = TelemetryRecord {
        frame: TelemetryFrame::zeroed(),
        measurement_time_ns: 0,
    };
}

/// Something the RT thread tells the supervisor, which logs it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Event {
    /// A state change.
    Transition {
        /// Cycle number.
        cycle: u64,
        /// The change.
        transition: Transition,
    },
    /// A request that the state did not allow.
    Rejected {
        /// Cycle number.
        cycle: u64,
        /// The request.
        request: Request,
        /// The state it met.
        state: State,
    },
    /// A ResetFault waited [`crate::rt_loop::RESET_WAIT_CYCLES`] cycles for a valid fresh
    /// sensor frame and was rejected.
    ResetExpired {
        /// Cycle number.
        cycle: u64,
        /// Cycles it waited.
        waited_cycles: u32,
    },
    /// New controller parameters took effect.
    Reconfigured {
        /// Cycle number.
        cycle: u64,
    },
    /// A new reference slot was taken over.
    ReferenceLoaded {
        /// Cycle number.
        cycle: u64,
        /// Its id.
        trajectory_id: u32,
    },
    /// The first cycle with a sensor miss after good ones (a streak starts).
    SensorMissStreak {
        /// Cycle number.
        cycle: u64,
    },
    /// The loop came to its end (shutdown complete).
    LoopEnded {
        /// Cycle number.
        cycle: u64,
    },
    /// A queued trajectory took over at the end of the running one.
    QueueStarted {
        /// Cycle number.
        cycle: u64,
        /// Id of the trajectory that now runs.
        trajectory_id: u32,
    },
    /// A spliced trajectory took over (C2 junction).
    Spliced {
        /// Cycle number.
        cycle: u64,
        /// Id of the trajectory that now runs.
        trajectory_id: u32,
        /// Junction, in the previous trajectory's time (s).
        at_t_s: f64,
    },
    /// A splice or queue hand-over arrived too late or onto another trajectory; dropped, the
    /// running motion is untouched.
    HandoverDropped {
        /// Cycle number.
        cycle: u64,
        /// Id of the dropped trajectory.
        trajectory_id: u32,
    },
    /// Streaming began (the first setpoint was taken in Ready).
    StreamStarted {
        /// Cycle number.
        cycle: u64,
    },
    /// The setpoint stream starved past `stream_timeout_s`: decelerating to hold.
    StreamStarved {
        /// Cycle number.
        cycle: u64,
        /// Time since the newest setpoint's play-out instant (s).
        starved_s: f64,
    },
    /// Setpoints were dropped because the stream buffer was full (client ahead of time).
    StreamOverflow {
        /// Cycle number.
        cycle: u64,
    },
}

/// A command from the gateway (or the supervisor) to the RT thread. `SetParams` is large
/// (a whole `ControllerConfig`), deliberately: it travels by value through a preallocated
/// ring, so no box (and no allocation) is involved.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RtCommand {
    /// A state-machine request.
    Request(Request),
    /// New controller parameters (validated by the sender; applied bumplessly).
    SetParams(ControllerConfig),
    /// A streamed setpoint (validated by the sender).
    Setpoint(StreamPoint),
}

/// A reference the RT thread can follow; lives in a preallocated, boxed slot (so the size
/// difference of the variants costs nothing per cycle).
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug)]
pub enum Reference {
    /// Nothing loaded.
    Empty,
    /// A trajectory from a scenario file (`--trajectory`).
    Scenario(Trajectory),
    /// An uploaded trajectory, filled in place by the gateway (its time runs from
    /// `start_t_s()` to `end_t_s()`).
    Spline(JointSpline),
}

/// How the RT thread takes over a slot it receives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Handover {
    /// Becomes the next trajectory; a `Start` request runs it.
    Start,
    /// Runs when the active trajectory `base_id` ends (at once if the loop is already Ready).
    Queue {
        /// The trajectory it follows.
        base_id: u32,
        /// The [`HandoverAnswer`] ticket the gateway waits on (0: nobody waits).
        ticket: u32,
    },
    /// Takes over from the active trajectory `base_id` when its clock reaches `at_t_s`.
    Splice {
        /// The trajectory it splices onto.
        base_id: u32,
        /// Junction, in the base trajectory's time (s).
        at_t_s: f64,
        /// The [`HandoverAnswer`] ticket the gateway waits on (0: nobody waits).
        ticket: u32,
    },
}

impl Handover {
    /// The ticket a client's answer waits on (0: none).
    pub const fn ticket(self) -> u32 {
        match self {
            Handover::Start => 0,
            Handover::Queue { ticket, .. } | Handover::Splice { ticket, .. } => ticket,
        }
    }
}

/// Why the RT thread did not take a queue or splice hand-over (the running motion is
/// untouched).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum HandoverRefusal {
    /// The trajectory it follows or splices onto is not the one running any more (it ended,
    /// was stopped or replaced, or a stream runs).
    BaseNotRunning,
    /// The junction had passed when the RT thread got it: its clock was at `clock_t_s`.
    JunctionPassed {
        /// The RT thread's trajectory clock at the decision, s.
        clock_t_s: f64,
    },
    /// The base had ended, and the queued trajectory does not begin where the loop holds.
    StartMismatch,
    /// A queue after the running trajectory while a splice onto it is pending: the splice
    /// replaces its end, so the queue would never run (it must follow the spliced trajectory).
    SplicePending,
}

/// What became of the hand-over the gateway waits on: one cell, written by whoever decides
/// first. The gateway arms it with a ticket before it pushes the slot; the RT thread decides
/// (take or refuse) with one compare-and-swap before it touches its motion; a gateway that
/// waited too long withdraws the ticket with the same compare-and-swap, and then the RT thread
/// gives the slot back untouched. So the client's answer is always what the RT thread did.
///
/// Lock-free and allocation-free: a `u64` holding the ticket (high half) and its state (low
/// half), plus the RT thread's trajectory clock for a refused splice.
pub struct HandoverAnswer {
    cell: AtomicU64,
    clock_t_s_bits: AtomicU64,
}

/// The state of one ticket in [`HandoverAnswer`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum HandoverOutcome {
    /// Nobody decided yet.
    Pending,
    /// The RT thread took it.
    Taken,
    /// The RT thread refused it.
    Refused(HandoverRefusal),
    /// The gateway withdrew it before the RT thread decided.
    Withdrawn,
}

const ANSWER_PENDING: u64 = 1;
const ANSWER_TAKEN: u64 = 2;
const ANSWER_BASE_NOT_RUNNING: u64 = 3;
const ANSWER_JUNCTION_PASSED: u64 = 4;
const ANSWER_START_MISMATCH: u64 = 5;
const ANSWER_WITHDRAWN: u64 = 6;
const ANSWER_SPLICE_PENDING: u64 = 7;

impl HandoverAnswer {
    /// No ticket.
    pub const fn new() -> HandoverAnswer {
        HandoverAnswer {
            cell: AtomicU64::new(0),
            clock_t_s_bits: AtomicU64::new(0),
        }
    }

    const fn word(ticket: u32, state: u64) -> u64 {
        ((ticket as u64) << 32) | state
    }

    /// Gateway: `ticket` is pending (before its slot is pushed).
    pub fn arm(&self, ticket: u32) {
        self.cell
            .store(Self::word(ticket, ANSWER_PENDING), Ordering::Release);
    }

    /// RT thread: decides `ticket` (`Ok`: taken). False when the gateway withdrew it first
    /// (or it is not the armed ticket): then the slot goes back untouched.
    pub fn decide(&self, ticket: u32, verdict: Result<(), HandoverRefusal>) -> bool {
        let state = match verdict {
            Ok(()) => ANSWER_TAKEN,
            Err(HandoverRefusal::BaseNotRunning) => ANSWER_BASE_NOT_RUNNING,
            Err(HandoverRefusal::JunctionPassed { clock_t_s }) => {
                self.clock_t_s_bits
                    .store(clock_t_s.to_bits(), Ordering::Relaxed);
                ANSWER_JUNCTION_PASSED
            }
            Err(HandoverRefusal::StartMismatch) => ANSWER_START_MISMATCH,
            Err(HandoverRefusal::SplicePending) => ANSWER_SPLICE_PENDING,
        };
        self.cell
            .compare_exchange(
                Self::word(ticket, ANSWER_PENDING),
                Self::word(ticket, state),
                Ordering::AcqRel,
                Ordering::Acquire,
            )
            .is_ok()
    }

    /// Gateway: withdraws `ticket` if the RT thread has not decided it; returns the outcome
    /// that stands (`Withdrawn`, or the RT thread's decision).
    pub fn withdraw(&self, ticket: u32) -> HandoverOutcome {
        match self.cell.compare_exchange(
            Self::word(ticket, ANSWER_PENDING),
            Self::word(ticket, ANSWER_WITHDRAWN),
            Ordering::AcqRel,
            Ordering::Acquire,
        ) {
            Ok(_) => HandoverOutcome::Withdrawn,
            Err(_) => self.outcome(ticket),
        }
    }

    /// The state of `ticket` (`Withdrawn` also for a ticket that is not the armed one).
    pub fn outcome(&self, ticket: u32) -> HandoverOutcome {
        let word = self.cell.load(Ordering::Acquire);
        if (word >> 32) as u32 != ticket {
            return HandoverOutcome::Withdrawn;
        }
        match word & 0xffff_ffff {
            ANSWER_PENDING => HandoverOutcome::Pending,
            ANSWER_TAKEN => HandoverOutcome::Taken,
            ANSWER_BASE_NOT_RUNNING => HandoverOutcome::Refused(HandoverRefusal::BaseNotRunning),
            ANSWER_JUNCTION_PASSED => HandoverOutcome::Refused(HandoverRefusal::JunctionPassed {
                clock_t_s: f64::from_bits(self.clock_t_s_bits.load(Ordering::Relaxed)),
            }),
            ANSWER_START_MISMATCH => HandoverOutcome::Refused(HandoverRefusal::StartMismatch),
            ANSWER_SPLICE_PENDING => HandoverOutcome::Refused(HandoverRefusal::SplicePending),
            _ => HandoverOutcome::Withdrawn,
        }
    }
}

impl Default for HandoverAnswer {
    fn default() -> Self {
        Self::new()
    }
}

/// A preallocated trajectory slot moved between gateway and RT thread.
#[derive(Clone, Debug)]
pub struct ReferenceSlot {
    /// Client- or CLI-chosen id (0: none).
    pub trajectory_id: u32,
    /// Number of points (0 for analytic references).
    pub n_points: u32,
    /// The reference.
    pub reference: Reference,
    /// How the RT thread takes it over.
    pub handover: Handover,
}

impl ReferenceSlot {
    /// An empty slot.
    pub fn empty() -> ReferenceSlot {
        ReferenceSlot {
            trajectory_id: 0,
            n_points: 0,
            reference: Reference::Empty,
            handover: Handover::Start,
        }
    }

    /// Duration, s (0 if empty).
    pub fn duration_s(&self) -> f64 {
        match &self.reference {
            Reference::Empty => 0.0,
            Reference::Scenario(trajectory) => trajectory.duration_s(),
            Reference::Spline(spline) => spline.duration_s(),
        }
    }

    /// Time of the reference's first instant, s (the spline's first knot; else 0).
    pub fn start_t_s(&self) -> f64 {
        match &self.reference {
            Reference::Spline(spline) => spline.start_t_s(),
            _ => 0.0,
        }
    }
}

/// Counters and state the RT thread publishes every cycle (relaxed atomics: each is a value
/// on its own; readers tolerate one cycle of skew between them).
pub struct SharedStatus {
    /// Cycles completed; the supervisor pets the watchdog only when this advances.
    pub heartbeat: AtomicU64,
    /// Cycles with a good sensor frame.
    pub good_cycles: AtomicU64,
    /// `STATE_*`.
    pub state: AtomicU32,
    /// `FAULT_*`.
    pub fault_code: AtomicU32,
    /// `TELEMETRY_FLAG_*` of the last cycle.
    pub flags: AtomicU32,
    /// Overruns so far.
    pub overruns: AtomicU64,
    /// Sensor misses so far.
    pub sensor_misses: AtomicU64,
    /// Telemetry records dropped by the RT thread (ring full).
    pub rt_drops: AtomicU64,
    /// Telemetry frames the gateway could not publish; the RT thread adds them to its frames.
    pub gateway_drops: AtomicU64,
    /// Id of the trajectory in the RT thread's active slot.
    pub trajectory_id: AtomicU32,
    /// Points of that trajectory.
    pub trajectory_points: AtomicU32,
    /// Last measured positions, `f64::to_bits`.
    pub q_rad_bits: [AtomicU64; MAX_JOINTS],
    /// Set by the supervisor: controlled stop, then end the loop.
    pub shutdown: AtomicBool,
    /// Set by the RT thread when its loop has ended.
    pub loop_ended: AtomicBool,
    /// Telemetry CSV rows that could not be written (`--telemetry-csv`; gateway thread).
    pub csv_rows_lost: AtomicU64,
    /// Flight-recorder files that could not be written (recorder writer thread).
    pub recorder_failures: AtomicU64,
    /// The fate of the queue or splice hand-over a client's answer waits on.
    pub handover_answer: HandoverAnswer,
}

impl SharedStatus {
    /// Publishes the RT thread's cycle `frame` (heartbeat first) and the measured
    /// positions `q_rad` of the used joints; relaxed stores, no allocation.
    pub fn publish_cycle(&self, frame: &TelemetryFrame, q_rad: &[f64]) {
        self.heartbeat.store(frame.cycle, Ordering::Release);
        if frame.flags & tdcim_shm_types::TELEMETRY_FLAG_SENSOR_MISS == 0 {
            self.good_cycles.fetch_add(1, Ordering::Relaxed);
        }
        self.state.store(frame.state, Ordering::Relaxed);
        self.fault_code.store(frame.fault_code, Ordering::Relaxed);
        self.flags.store(frame.flags, Ordering::Relaxed);
        self.overruns.store(frame.overrun_count, Ordering::Relaxed);
        self.sensor_misses
            .store(frame.sensor_misses, Ordering::Relaxed);
        for (bits, q) in self.q_rad_bits.iter().zip(q_rad) {
            bits.store(q.to_bits(), Ordering::Relaxed);
        }
    }

    /// Zeroed, state Init.
    pub fn new() -> SharedStatus {
        SharedStatus {
            heartbeat: AtomicU64::new(0),
            good_cycles: AtomicU64::new(0),
            state: AtomicU32::new(State::Init.as_u32()),
            fault_code: AtomicU32::new(0),
            flags: AtomicU32::new(0),
            overruns: AtomicU64::new(0),
            sensor_misses: AtomicU64::new(0),
            rt_drops: AtomicU64::new(0),
            gateway_drops: AtomicU64::new(0),
            trajectory_id: AtomicU32::new(0),
            trajectory_points: AtomicU32::new(0),
            q_rad_bits: core::array::from_fn(|_| AtomicU64::new(0)),
            shutdown: AtomicBool::new(false),
            loop_ended: AtomicBool::new(false),
            csv_rows_lost: AtomicU64::new(0),
            recorder_failures: AtomicU64::new(0),
            handover_answer: HandoverAnswer::new(),
        }
    }

    /// The last measured position of `joint_idx`.
    pub fn q_rad(&self, joint_idx: usize) -> f64 {
        self.q_rad_bits
            .get(joint_idx)
            .map(|bits| f64::from_bits(bits.load(Ordering::Relaxed)))
            .unwrap_or(f64::NAN)
    }

    /// Total telemetry drops (RT ring and gateway).
    pub fn telemetry_drops(&self) -> u64 {
        self.rt_drops.load(Ordering::Relaxed) + self.gateway_drops.load(Ordering::Relaxed)
    }
}

impl Default for SharedStatus {
    fn default() -> Self {
        SharedStatus::new()
    }
}

/// Number of preallocated reference slots (one active in the RT thread, one queued or
/// spliced there, one committed in the gateway, one being filled).
pub const N_REFERENCE_SLOTS: usize = 4;

/// Capacity of the event ring (RT thread → supervisor), events.
pub const EVENT_RING_CAPACITY: usize = 1024;

/// The RT thread's ends of the rings.
pub struct RtEnds {
    /// Telemetry records to the gateway.
    pub telemetry: Producer<TelemetryRecord>,
    /// Events to the supervisor.
    pub events: Producer<Event>,
    /// Commands from the gateway.
    pub commands: Consumer<RtCommand>,
    /// Reference slots from the gateway (a `Start` request takes the newest).
    pub slots_in: Consumer<Box<ReferenceSlot>>,
    /// Reference slots given back to the gateway, never freed in the RT thread.
    pub slots_out: Producer<Box<ReferenceSlot>>,
}

/// The RT thread's ends of the slot and event rings, as playback's [`Outbox`].
pub struct RingOutbox<'a> {
    ends: &'a mut RtEnds,
    cycle: u64,
}

impl RingOutbox<'_> {
    /// The outbox of cycle `cycle`.
    pub fn new(ends: &mut RtEnds, cycle: u64) -> RingOutbox<'_> {
        RingOutbox { ends, cycle }
    }
}

impl crate::motion::Outbox for RingOutbox<'_> {
    fn give_back(&mut self, slot: Box<ReferenceSlot>) {
        if let Err(rtrb::PushError::Full(slot)) = self.ends.slots_out.push(slot) {
            // Cannot happen (the ring holds every slot there is); never free in the RT thread.
            core::mem::forget(slot);
        }
    }

    fn emit(&mut self, event: crate::motion::MotionEvent) {
        // A full event ring loses the event; the telemetry still shows the state.
        let _ = self.ends.events.push(event.at(self.cycle));
    }
}

/// The gateway's ends.
pub struct GatewayEnds {
    /// Telemetry records from the RT thread.
    pub telemetry: Consumer<TelemetryRecord>,
    /// Commands to the RT thread.
    pub commands: Producer<RtCommand>,
    /// Reference slots to the RT thread.
    pub slots_in: Producer<Box<ReferenceSlot>>,
    /// Slots coming back (idle, to be rebuilt in place).
    pub slots_out: Consumer<Box<ReferenceSlot>>,
    /// Idle slots owned by the gateway.
    pub idle_slots: Vec<Box<ReferenceSlot>>,
}

/// Builds every ring, writing each telemetry slot once so that its pages exist before the loop
/// (no first-touch page fault in the RT thread). The RT thread starts with one active slot.
pub fn build(
    telemetry_capacity: usize,
) -> (RtEnds, GatewayEnds, Consumer<Event>, Box<ReferenceSlot>) {
    let (mut telemetry_tx, mut telemetry_rx) = RingBuffer::new(telemetry_capacity);
    for _ in 0..telemetry_capacity {
        if telemetry_tx.push(TelemetryRecord::ZERO).is_err() {
            break;
        }
    }
    while telemetry_rx.pop().is_ok() {}
    let (events_tx, events_rx) = RingBuffer::new(EVENT_RING_CAPACITY);
    let (commands_tx, commands_rx) = RingBuffer::new(64);
    let (slots_in_tx, slots_in_rx) = RingBuffer::new(N_REFERENCE_SLOTS + 1);
    let (slots_out_tx, slots_out_rx) = RingBuffer::new(N_REFERENCE_SLOTS + 1);
    let idle_slots = (1..N_REFERENCE_SLOTS)
        .map(|_| Box::new(ReferenceSlot::empty()))
        .collect();
    (
        RtEnds {
            telemetry: telemetry_tx,
            events: events_tx,
            commands: commands_rx,
            slots_in: slots_in_rx,
            slots_out: slots_out_tx,
        },
        GatewayEnds {
            telemetry: telemetry_rx,
            commands: commands_tx,
            slots_in: slots_in_tx,
            slots_out: slots_out_rx,
            idle_slots,
        },
        events_rx,
        Box::new(ReferenceSlot::empty()),
    )
}

#[cfg(test)]
mod tests {
    use super::{HandoverAnswer, HandoverOutcome, HandoverRefusal};

    #[test]
    fn the_rt_threads_decision_stands_against_a_later_withdrawal() {
        let answer = HandoverAnswer::new();
        answer.arm(7);
        assert_eq!(answer.outcome(7), HandoverOutcome::Pending);
        assert!(answer.decide(7, Ok(())));
        assert_eq!(answer.withdraw(7), HandoverOutcome::Taken);
        assert_eq!(answer.outcome(7), HandoverOutcome::Taken);
    }

    #[test]
    fn a_withdrawn_ticket_cannot_be_taken() {
        let answer = HandoverAnswer::new();
        answer.arm(8);
        assert_eq!(answer.withdraw(8), HandoverOutcome::Withdrawn);
        assert!(!answer.decide(8, Ok(())));
        assert_eq!(answer.outcome(8), HandoverOutcome::Withdrawn);
    }

    #[test]
    fn a_refusal_carries_its_reason_and_the_rt_clock() {
        let answer = HandoverAnswer::new();
        answer.arm(9);
        let refusal = HandoverRefusal::JunctionPassed { clock_t_s: 1.25 };
        assert!(answer.decide(9, Err(refusal)));
        assert_eq!(answer.withdraw(9), HandoverOutcome::Refused(refusal));
        answer.arm(10);
        assert!(answer.decide(10, Err(HandoverRefusal::BaseNotRunning)));
        assert_eq!(
            answer.outcome(10),
            HandoverOutcome::Refused(HandoverRefusal::BaseNotRunning)
        );
    }

    #[test]
    fn only_the_armed_ticket_is_decided() {
        let answer = HandoverAnswer::new();
        answer.arm(11);
        assert!(
            !answer.decide(12, Ok(())),
            "an old ticket decided the new one"
        );
        assert_eq!(answer.outcome(11), HandoverOutcome::Pending);
        assert_eq!(answer.outcome(12), HandoverOutcome::Withdrawn);
    }
}
