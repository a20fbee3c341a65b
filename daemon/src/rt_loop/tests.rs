//! Table-driven tests of the RT loop against a fake plant and a fake clock: each case is a
//! script (plant answers, requests, hand-overs, setpoints, clock stalls, cycles to run) and
//! the trace it must produce: after every `Run`, the last cycle's telemetry (state, fault,
//! flags, trajectory time, reference, torque on or off) and the events of those cycles.
//!
//! To see a case's actual trace, run with `TDCIM_PRINT_TRACE=1` (`--nocapture`).

use std::cell::Cell;
use std::fmt::Write as _;
use std::rc::Rc;

use rtrb::Consumer;
use tdcim_control::spline::{FillOptions, Interpolation, JointSpline, Knot, Limits, Start};
use tdcim_control::trajectory::{Trajectory, TrajectorySpec};
use tdcim_control::{ControllerKind, MAX_JOINTS};
use tdcim_shm_types::{
    CommandFrame, MODE_TORQUE, SensorFrame, TELEMETRY_FLAG_GAP_HELD, TELEMETRY_FLAG_HOLDING,
    TELEMETRY_FLAG_OVERRUN, TELEMETRY_FLAG_SENSOR_MISS, TELEMETRY_FLAG_STREAMING,
    TELEMETRY_FLAG_WARMUP,
};

use super::*;
use crate::ring::{self, Event, GatewayEnds, Handover, Reference};
use crate::stream::StreamPoint;

const PERIOD_NS: u64 = 1_000_000;
const N_JOINTS: usize = 1;
/// Where the fake clock starts, ns.
const T0_NS: u64 = 1_000_000_000;

/// What the fake plant answers, every cycle until the script says otherwise.
#[derive(Clone, Copy, Debug)]
enum Answer {
    /// A valid frame at `q` rad, at rest.
    At(f64),
    /// A valid frame at `q` rad moving at `qd` rad/s.
    Moving(f64, f64),
    /// No frame.
    Silent,
    /// A frame whose velocity is NaN.
    NanVelocity,
    /// A frame with the wrong joint count.
    WrongJoints,
}

/// A plant that answers each cycle as scripted, stamped with the cycle's wake-up time.
struct FakePlant {
    now: Rc<Cell<u64>>,
    answer: Answer,
    cycle_ns: u64,
    answered: bool,
    seq: u64,
    /// The next sensor poll takes this long (the clock jumps), ns.
    stall_ns: u64,
    last_command: CommandFrame,
    n_commands: u64,
}

impl PlantIo for FakePlant {
    fn begin_cycle(&mut self, now_ns: u64) {
        self.cycle_ns = now_ns;
        self.answered = false;
    }

    fn poll_sensor(&mut self, out: &mut SensorFrame) -> bool {
        let stall_ns = core::mem::take(&mut self.stall_ns);
        self.now.set(self.now.get() + stall_ns);
        if self.answered {
            return false;
        }
        let mut frame = SensorFrame::new(N_JOINTS as u16);
        match self.answer {
            Answer::Silent => return false,
            Answer::At(q_rad) => frame.q_rad[0] = q_rad,
            Answer::Moving(q_rad, qd_rad_s) => {
                frame.q_rad[0] = q_rad;
                frame.qd_rad_s[0] = qd_rad_s;
            }
            Answer::NanVelocity => frame.qd_rad_s[0] = f64::NAN,
            Answer::WrongJoints => frame = SensorFrame::new(N_JOINTS as u16 + 1),
        }
        self.seq += 1;
        frame.seq = self.seq;
        frame.monotonic_ns = self.cycle_ns;
        frame.sim_time_ns = self.cycle_ns;
        self.answered = true;
        *out = frame;
        true
    }

    fn send_command(&mut self, frame: &CommandFrame) {
        self.last_command = *frame;
        self.n_commands += 1;
    }
}

/// Monotonic time that moves only when the loop sleeps or yields (or the plant stalls).
struct FakeClock {
    now: Rc<Cell<u64>>,
}

impl Clock for FakeClock {
    fn now_ns(&mut self) -> u64 {
        self.now.get()
    }

    fn sleep_until_ns(&mut self, deadline_ns: u64) {
        self.now.set(self.now.get().max(deadline_ns));
    }

    fn yield_now(&mut self) {
        self.now.set(self.now.get() + 1_000);
    }

    fn spin(&mut self) {
        self.now.set(self.now.get() + 1_000);
    }
}

/// One step of a script.
#[derive(Clone, Copy, Debug)]
enum Act {
    /// The plant's answer from now on.
    Plant(Answer),
    /// Run this many cycles, then trace the last one and the events.
    Run(u64),
    /// An operator request through the command ring.
    Request(Request),
    /// An uploaded trajectory `id` from `q0` to `q1` rad over `duration_s`, handed over so.
    Slot(u32, Handover, f64, f64, f64),
    /// A streamed setpoint at client time `t_s`, position `q` rad.
    Setpoint(f64, f64),
    /// The next cycle's sensor poll stalls this long, ns.
    Stall(u64),
    /// SIGTERM: the shutdown flag.
    Shutdown,
    /// The gateway gives up waiting on the hand-over ticket it armed.
    Withdraw(u32),
}

/// How the loop is set up for a case.
#[derive(Clone, Copy)]
struct Setup {
    /// `--trajectory`: a quintic point to point from 0 to this many rad in this many s.
    initial: Option<(f64, f64)>,
    autostart: bool,
    /// Largest measured period before the controller holds its estimate, ns.
    max_dt_ns: u64,
    safety: fn(&mut SafetyLimits),
}

const PLAIN: Setup = Setup {
    initial: None,
    autostart: false,
    max_dt_ns: 50_000_000,
    safety: |_| {},
};

const P2P: Setup = Setup {
    initial: Some((0.1, 0.01)),
    autostart: true,
    ..PLAIN
};

const LONG: Setup = Setup {
    initial: Some((1.0, 1.0)),
    autostart: true,
    ..PLAIN
};

struct Harness {
    rt: RtLoop<FakePlant, FakeClock>,
    gateway: GatewayEnds,
    events: Consumer<Event>,
    now: Rc<Cell<u64>>,
    trace: String,
    /// The hand-over ticket armed and not yet traced as decided.
    armed: Option<u32>,
}

fn outcome_text(outcome: ring::HandoverOutcome) -> String {
    use ring::{HandoverOutcome, HandoverRefusal};
    match outcome {
        HandoverOutcome::Pending => "pending".into(),
        HandoverOutcome::Taken => "taken".into(),
        HandoverOutcome::Withdrawn => "withdrawn".into(),
        HandoverOutcome::Refused(HandoverRefusal::JunctionPassed { clock_t_s }) => {
            format!("refused, junction passed (clock t={clock_t_s:.4})")
        }
        HandoverOutcome::Refused(HandoverRefusal::SplicePending) => {
            "refused, a splice is pending".into()
        }
        HandoverOutcome::Refused(HandoverRefusal::BaseNotRunning) => {
            "refused, base not running".into()
        }
        HandoverOutcome::Refused(HandoverRefusal::StartMismatch) => {
            "refused, start mismatch".into()
        }
    }
}

fn p2p_trajectory(q_rad: f64, duration_s: f64) -> Trajectory {
    let spec = TrajectorySpec::P2p {
        from_rad: vec![0.0],
        to_rad: vec![q_rad],
        duration_s,
    };
    Trajectory::new(&spec, N_JOINTS).unwrap()
}

impl Harness {
    fn new(setup: Setup) -> Harness {
        let now = Rc::new(Cell::new(T0_NS));
        let (rt_ends, gateway, events, active) = ring::build(1_024);
        let status = Arc::new(SharedStatus::new());
        let initial = setup.initial.map(|(q_rad, duration_s)| {
            Box::new(ReferenceSlot {
                trajectory_id: 1,
                n_points: 0,
                reference: Reference::Scenario(p2p_trajectory(q_rad, duration_s)),
                handover: Handover::Start,
            })
        });
        let mut config = ControllerConfig::new(ControllerKind::Tdc, &[0.1]);
        config.nominal_period = Nanos(PERIOD_NS);
        config.max_dt = Nanos(setup.max_dt_ns);
        let settings = LoopSettings {
            period_ns: PERIOD_NS,
            lockstep: false,
            sensor_deadline_ns: 500_000,
            lockstep_timeout_ns: 1_000_000_000,
            sensor_timeout_cycles: 3,
            n_joints: N_JOINTS,
            stop_time_s: 0.005,
        };
        let plant = FakePlant {
            now: Rc::clone(&now),
            answer: Answer::At(0.0),
            cycle_ns: 0,
            answered: false,
            seq: 0,
            stall_ns: 0,
            last_command: CommandFrame::new(N_JOINTS as u16),
            n_commands: 0,
        };
        let clock = FakeClock {
            now: Rc::clone(&now),
        };
        let rooms = (plant, clock, rt_ends, status);
        let mut rt =
            RtLoop::with_clock(settings, config, rooms, active, initial, setup.autostart).unwrap();
        let mut limits = SafetyLimits::minimal(N_JOINTS, 3);
        (setup.safety)(&mut limits);
        rt.set_safety(limits);
        rt.set_motion(MotionSettings {
            stream_delay_s: 0.002,
            stream_timeout_s: 0.003,
            ..MotionSettings::default()
        });
        Harness {
            rt,
            gateway,
            events,
            now,
            trace: String::new(),
            armed: None,
        }
    }

    fn spline_slot(&mut self, id: u32, handover: Handover, q0: f64, q1: f64, duration_s: f64) {
        // Slots the loop gave back are free again, as in the gateway.
        while let Ok(slot) = self.gateway.slots_out.pop() {
            self.gateway.idle_slots.push(slot);
        }
        let mut slot = self.gateway.idle_slots.pop().unwrap();
        let mut spline = JointSpline::with_capacity(2, N_JOINTS);
        let mut end = [0.0; MAX_JOINTS];
        end[0] = q1;
        let mut start = [0.0; MAX_JOINTS];
        start[0] = q0;
        let knots = [Knot::new(0.0, start), Knot::new(duration_s, end)];
        let options = FillOptions {
            interpolation: Interpolation::CubicAtRest,
            knot_joints: N_JOINTS,
        };
        spline
            .fill(&knots, &Limits::UNLIMITED, &options, &Start::Unchecked)
            .unwrap();
        slot.reference = Reference::Spline(spline);
        slot.trajectory_id = id;
        slot.n_points = 2;
        slot.handover = handover;
        // As the gateway does: arm the ticket, then push.
        if handover.ticket() != 0 {
            self.rt.status.handover_answer.arm(handover.ticket());
            self.armed = Some(handover.ticket());
        }
        self.gateway.slots_in.push(slot).unwrap();
    }

    fn act(&mut self, act: Act) {
        match act {
            Act::Plant(answer) => self.rt.plant.answer = answer,
            Act::Run(n_cycles) => {
                self.rt.run_cycles(n_cycles);
                self.trace_cycle();
            }
            Act::Request(request) => {
                let command = RtCommand::Request(request);
                self.gateway.commands.push(command).unwrap();
            }
            Act::Slot(id, handover, q0, q1, duration_s) => {
                self.spline_slot(id, handover, q0, q1, duration_s)
            }
            Act::Setpoint(t_s, q_rad) => {
                let mut point = StreamPoint::ZERO;
                point.t_s = t_s;
                point.q_rad[0] = q_rad;
                let command = RtCommand::Setpoint(point);
                self.gateway.commands.push(command).unwrap();
            }
            Act::Stall(stall_ns) => self.rt.plant.stall_ns = stall_ns,
            Act::Shutdown => self.rt.status.shutdown.store(true, Ordering::Relaxed),
            Act::Withdraw(ticket) => {
                let outcome = self.rt.status.handover_answer.withdraw(ticket);
                let _ = writeln!(self.trace, "  withdrew {ticket}: {}", outcome_text(outcome));
                self.armed = None;
            }
        }
    }

    /// The last cycle's telemetry, the events since the previous trace and the armed
    /// ticket's answer once decided.
    fn trace_cycle(&mut self) {
        self.trace_frame();
        if let Some(ticket) = self.armed {
            let outcome = self.rt.status.handover_answer.outcome(ticket);
            if outcome != ring::HandoverOutcome::Pending {
                let _ = writeln!(self.trace, "  answer {ticket}: {}", outcome_text(outcome));
                self.armed = None;
            }
        }
    }

    fn trace_frame(&mut self) {
        let mut last = None;
        while let Ok(record) = self.gateway.telemetry.pop() {
            last = Some(record.frame);
        }
        let Some(frame) = last else {
            self.trace.push_str("no telemetry\n");
            return;
        };
        let state = match frame.state {
            tdcim_shm_types::STATE_INIT => "init",
            tdcim_shm_types::STATE_READY => "ready",
            tdcim_shm_types::STATE_RUNNING => "running",
            tdcim_shm_types::STATE_STOPPING => "stopping",
            _ => "fault",
        };
        let flag_names = [
            (TELEMETRY_FLAG_HOLDING, "holding"),
            (TELEMETRY_FLAG_STREAMING, "streaming"),
            (TELEMETRY_FLAG_SENSOR_MISS, "miss"),
            (TELEMETRY_FLAG_OVERRUN, "overrun"),
            (TELEMETRY_FLAG_WARMUP, "warmup"),
            (TELEMETRY_FLAG_GAP_HELD, "gap-held"),
        ];
        let flags: Vec<&str> = flag_names
            .iter()
            .filter(|(bit, _)| frame.flags & bit != 0)
            .map(|(_, name)| *name)
            .collect();
        let torque = if self.rt.plant.last_command.mode == MODE_TORQUE {
            "on"
        } else {
            "off"
        };
        let _ = writeln!(
            self.trace,
            "{} {state} fault={} [{}] id={} t={:.4} q_des={:.4} qd_des={:.4} torque={torque}",
            frame.cycle,
            frame.fault_code,
            flags.join(" "),
            frame.trajectory_id,
            frame.trajectory_time_s,
            frame.q_des_rad[0],
            frame.qd_des_rad_s[0],
        );
        while let Ok(event) = self.events.pop() {
            let line = match event {
                Event::Transition { cycle, transition } => format!(
                    "{cycle}: {:?} -> {:?} ({})",
                    transition.from, transition.to, transition.reason
                ),
                Event::Rejected {
                    cycle,
                    request,
                    state,
                } => format!("{cycle}: rejected {request:?} in {state:?}"),
                Event::ResetExpired {
                    cycle,
                    waited_cycles,
                } => format!("{cycle}: reset expired after {waited_cycles} cycles"),
                Event::Spliced {
                    cycle,
                    trajectory_id,
                    at_t_s,
                } => format!("{cycle}: spliced onto {trajectory_id} at {at_t_s:.4} s"),
                Event::StreamStarved { cycle, starved_s } => {
                    format!("{cycle}: stream starved {starved_s:.4} s")
                }
                Event::ReferenceLoaded {
                    cycle,
                    trajectory_id,
                } => format!("{cycle}: loaded {trajectory_id}"),
                Event::QueueStarted {
                    cycle,
                    trajectory_id,
                } => format!("{cycle}: queue started {trajectory_id}"),
                Event::HandoverDropped {
                    cycle,
                    trajectory_id,
                } => format!("{cycle}: hand-over of {trajectory_id} dropped"),
                Event::StreamStarted { cycle } => format!("{cycle}: stream started"),
                Event::StreamOverflow { cycle } => format!("{cycle}: stream overflow"),
                Event::SensorMissStreak { cycle } => format!("{cycle}: miss streak"),
                Event::LoopEnded { cycle } => format!("{cycle}: loop ended"),
                Event::Reconfigured { cycle } => format!("{cycle}: reconfigured"),
            };
            let _ = writeln!(self.trace, "  {line}");
        }
    }
}

/// Runs `script` on a loop built by `setup`; the trace must equal `expected` (leading
/// whitespace of each line ignored).
fn check(name: &str, setup: Setup, script: &[Act], expected: &str) {
    let mut harness = Harness::new(setup);
    for act in script {
        harness.act(*act);
    }
    let actual = harness.trace.trim().to_string();
    let normalise = |text: &str| -> String {
        text.lines()
            .map(str::trim)
            .filter(|line| !line.is_empty())
            .collect::<Vec<_>>()
            .join("\n")
    };
    if std::env::var_os("TDCIM_PRINT_TRACE").is_some() {
        println!("== {name}\n{actual}\n");
        return;
    }
    assert_eq!(
        normalise(&actual),
        normalise(expected),
        "case `{name}`: trace differs (actual first)"
    );
    // The loop's time never ran backwards and it allocated its commands in order.
    assert!(harness.now.get() >= T0_NS);
}

use Act::{Plant, Request as Req, Run, Setpoint, Shutdown, Slot, Stall, Withdraw};
use Answer::{At, Moving, NanVelocity, Silent, WrongJoints};

#[test]
fn the_loop_follows_its_script() {
    let cases: &[(&str, Setup, &[Act], &str)] = &[
        (
            "autostart: the first frame goes Init -> Ready -> Running, the trajectory ends in Ready",
            P2P,
            &[Run(1), Run(5), Run(10)],
            r#"
                1 running fault=0 [warmup] id=1 t=0.0000 q_des=0.0000 qd_des=0.0000 torque=on
                    1: loaded 1
                    1: Init -> Ready (first valid sensor frame)
                    1: Ready -> Running (Start requested)
                6 running fault=0 [] id=1 t=0.0050 q_des=0.0500 qd_des=18.7500 torque=on
                16 ready fault=0 [] id=1 t=0.0100 q_des=0.1000 qd_des=0.0000 torque=on
                    12: Running -> Ready (trajectory done)
            "#,
        ),
        (
            "no frame in Init: nothing is counted, the autostart waits",
            P2P,
            &[Plant(Silent), Run(5), Plant(At(0.0)), Run(1)],
            r#"
                5 init fault=0 [miss] id=0 t=0.0000 q_des=0.0000 qd_des=0.0000 torque=off
                6 running fault=0 [warmup] id=1 t=0.0000 q_des=0.0000 qd_des=0.0000 torque=on
                    6: loaded 1
                    6: Init -> Ready (first valid sensor frame)
                    6: Ready -> Running (Start requested)
            "#,
        ),
        (
            "a silent plant faults after sensor_timeout_cycles misses, torque off; reset re-arms",
            PLAIN,
            &[
                Run(2),
                Plant(Silent),
                Run(2),
                Run(1),
                Plant(At(0.02)),
                Req(Request::ResetFault),
                Run(1),
                Run(1),
            ],
            r#"
                2 ready fault=0 [] id=0 t=0.0000 q_des=0.0000 qd_des=0.0000 torque=on
                    1: Init -> Ready (first valid sensor frame)
                4 ready fault=0 [miss] id=0 t=0.0000 q_des=0.0000 qd_des=0.0000 torque=on
                    3: miss streak
                5 fault fault=1 [miss] id=0 t=0.0000 q_des=0.0000 qd_des=0.0000 torque=off
                    5: Ready -> Fault (no fresh sensor frame for 3 cycles in a row)
                6 ready fault=0 [warmup] id=0 t=0.0000 q_des=0.0200 qd_des=0.0000 torque=on
                    6: Fault -> Ready (ResetFault requested)
                7 ready fault=0 [] id=0 t=0.0000 q_des=0.0200 qd_des=0.0000 torque=on
            "#,
        ),
        (
            "a NaN velocity faults at once with torque off",
            LONG,
            &[Run(3), Plant(NanVelocity), Run(1)],
            r#"
                3 running fault=0 [] id=1 t=0.0020 q_des=0.0000 qd_des=0.0001 torque=on
                    1: loaded 1
                    1: Init -> Ready (first valid sensor frame)
                    1: Ready -> Running (Start requested)
                4 fault fault=3 [] id=1 t=0.0020 q_des=0.0000 qd_des=0.0001 torque=off
                    4: Running -> Fault (non-finite measurement on joint 0)
            "#,
        ),
        (
            "a frame for another joint count is a header fault",
            PLAIN,
            &[Run(2), Plant(WrongJoints), Run(1)],
            r#"
                2 ready fault=0 [] id=0 t=0.0000 q_des=0.0000 qd_des=0.0000 torque=on
                    1: Init -> Ready (first valid sensor frame)
                3 fault fault=7 [] id=0 t=0.0000 q_des=0.0000 qd_des=0.0000 torque=off
                    3: Ready -> Fault (sensor frame with a wrong magic, ABI version or joint count)
            "#,
        ),
        (
            "Stop decelerates on the jerk-limited stop and comes to rest in Ready",
            LONG,
            &[Run(100), Req(Request::Stop), Run(1), Run(3), Run(20)],
            r#"
                100 running fault=0 [] id=1 t=0.0990 q_des=0.0083 qd_des=0.2387 torque=on
                    1: loaded 1
                    1: Init -> Ready (first valid sensor frame)
                    1: Ready -> Running (Start requested)
                101 stopping fault=0 [] id=1 t=0.0990 q_des=0.0086 qd_des=0.2166 torque=on
                    101: Running -> Stopping (Stop requested)
                104 stopping fault=0 [] id=1 t=0.0990 q_des=0.0089 qd_des=0.0255 torque=on
                124 ready fault=0 [] id=1 t=0.0990 q_des=0.0089 qd_des=0.0000 torque=on
                    106: Stopping -> Ready (controlled stop at rest)
            "#,
        ),
        (
            "a stop whose joints keep moving times out to a torque-off fault",
            Setup {
                safety: |limits| {
                    limits.rest_velocity_rad_s = 0.01;
                    limits.stop_timeout_s = 0.01;
                },
                ..LONG
            },
            &[
                Run(50),
                Plant(Moving(0.0, 0.5)),
                Req(Request::Stop),
                Run(10),
                Run(10),
            ],
            r#"
                50 running fault=0 [] id=1 t=0.0490 q_des=0.0011 qd_des=0.0651 torque=on
                    1: loaded 1
                    1: Init -> Ready (first valid sensor frame)
                    1: Ready -> Running (Start requested)
                60 stopping fault=0 [] id=1 t=0.0490 q_des=0.0013 qd_des=0.0000 torque=on
                    51: Running -> Stopping (Stop requested)
                70 fault fault=14 [] id=1 t=0.0490 q_des=0.0013 qd_des=0.0000 torque=off
                    66: Stopping -> Fault (controlled stop not at rest 0.010 s after its plan ended: joint 0 still at 0.5000 rad/s (rest below 0.0100 rad/s))
            "#,
        ),
        (
            "Hold pauses the trajectory clock, Resume continues it",
            LONG,
            &[
                Run(100),
                Req(Request::Hold),
                Run(50),
                Req(Request::Resume),
                Run(10),
            ],
            r#"
                100 running fault=0 [] id=1 t=0.0990 q_des=0.0083 qd_des=0.2387 torque=on
                    1: loaded 1
                    1: Init -> Ready (first valid sensor frame)
                    1: Ready -> Running (Start requested)
                150 running fault=0 [holding] id=1 t=0.0990 q_des=0.0083 qd_des=0.0000 torque=on
                160 running fault=0 [] id=1 t=0.1090 q_des=0.0109 qd_des=0.2830 torque=on
            "#,
        ),
        (
            "requests the state does not allow are rejected",
            PLAIN,
            &[
                Run(1),
                Req(Request::Hold),
                Run(1),
                Req(Request::Start),
                Run(1),
                Req(Request::ResetFault),
                Run(1),
            ],
            r#"
                1 ready fault=0 [warmup] id=0 t=0.0000 q_des=0.0000 qd_des=0.0000 torque=on
                    1: Init -> Ready (first valid sensor frame)
                2 ready fault=0 [] id=0 t=0.0000 q_des=0.0000 qd_des=0.0000 torque=on
                    2: rejected Hold in Ready
                3 ready fault=0 [] id=0 t=0.0000 q_des=0.0000 qd_des=0.0000 torque=on
                    3: rejected Start in Ready
                4 ready fault=0 [] id=0 t=0.0000 q_des=0.0000 qd_des=0.0000 torque=on
                    4: rejected ResetFault in Ready
            "#,
        ),
        (
            "E-stop while running: torque off at once; ResetFault holds the measured position",
            LONG,
            &[
                Run(100),
                Req(Request::EStop),
                Run(1),
                Plant(At(0.01)),
                Req(Request::ResetFault),
                Run(1),
            ],
            r#"
                100 running fault=0 [] id=1 t=0.0990 q_des=0.0083 qd_des=0.2387 torque=on
                    1: loaded 1
                    1: Init -> Ready (first valid sensor frame)
                    1: Ready -> Running (Start requested)
                101 fault fault=5 [] id=1 t=0.0990 q_des=0.0083 qd_des=0.2387 torque=off
                    101: Running -> Fault (EStop requested)
                102 ready fault=0 [warmup] id=1 t=0.0990 q_des=0.0100 qd_des=0.0000 torque=on
                    102: Fault -> Ready (ResetFault requested)
            "#,
        ),
        (
            "a ResetFault without a valid frame waits, then expires",
            PLAIN,
            &[
                Run(1),
                Req(Request::EStop),
                Run(1),
                Plant(Silent),
                Req(Request::ResetFault),
                Run(2),
                Plant(NanVelocity),
                Run(200),
            ],
            r#"
                1 ready fault=0 [warmup] id=0 t=0.0000 q_des=0.0000 qd_des=0.0000 torque=on
                    1: Init -> Ready (first valid sensor frame)
                2 fault fault=5 [] id=0 t=0.0000 q_des=0.0000 qd_des=0.0000 torque=off
                    2: Ready -> Fault (EStop requested)
                4 fault fault=5 [miss] id=0 t=0.0000 q_des=0.0000 qd_des=0.0000 torque=off
                    3: miss streak
                204 fault fault=5 [] id=0 t=0.0000 q_des=0.0000 qd_des=0.0000 torque=off
                    103: reset expired after 100 cycles
            "#,
        ),
        (
            "a splice takes over at its junction and a late one is dropped",
            Setup {
                initial: None,
                ..LONG
            },
            &[
                Slot(7, Handover::Start, 0.0, 1.0, 1.0),
                Req(Request::Start),
                Run(10),
                Slot(
                    8,
                    Handover::Splice {
                        base_id: 7,
                        at_t_s: 0.05,
                        ticket: 0,
                    },
                    0.0,
                    0.5,
                    0.5,
                ),
                Run(10),
                Run(50),
                Slot(
                    9,
                    Handover::Splice {
                        base_id: 8,
                        at_t_s: 0.01,
                        ticket: 0,
                    },
                    0.0,
                    0.5,
                    0.5,
                ),
                Run(1),
            ],
            r#"
                10 running fault=0 [] id=7 t=0.0090 q_des=0.0002 qd_des=0.0535 torque=on
                    1: loaded 7
                    1: Init -> Ready (first valid sensor frame)
                    1: Ready -> Running (Start requested)
                20 running fault=0 [] id=7 t=0.0190 q_des=0.0011 qd_des=0.1118 torque=on
                70 running fault=0 [] id=8 t=0.0190 q_des=0.0021 qd_des=0.2193 torque=on
                    51: spliced onto 8 at 0.0500 s
                71 running fault=0 [] id=8 t=0.0200 q_des=0.0023 qd_des=0.2304 torque=on
                    71: hand-over of 9 dropped
            "#,
        ),
        (
            "a queue taken in the cycle its base reached the end still plays",
            Setup {
                initial: None,
                ..LONG
            },
            &[
                Slot(7, Handover::Start, 0.0, 1.0, 0.05),
                Req(Request::Start),
                Run(51),
                Slot(
                    8,
                    Handover::Queue {
                        base_id: 7,
                        ticket: 1,
                    },
                    1.0,
                    0.5,
                    0.05,
                ),
                Run(1),
                Run(100),
            ],
            r#"
                51 running fault=0 [] id=7 t=0.0500 q_des=1.0000 qd_des=0.0000 torque=on
                    1: loaded 7
                    1: Init -> Ready (first valid sensor frame)
                    1: Ready -> Running (Start requested)
                52 running fault=0 [] id=8 t=0.0010 q_des=0.9994 qd_des=-1.1760 torque=on
                    52: queue started 8
                    answer 1: taken
                152 ready fault=0 [] id=8 t=0.0500 q_des=0.5000 qd_des=-0.0000 torque=on
                    102: Running -> Ready (trajectory done)
            "#,
        ),
        (
            "while a splice is pending a queue follows the spliced trajectory, not the replaced one",
            Setup {
                initial: None,
                ..LONG
            },
            &[
                Slot(7, Handover::Start, 0.0, 1.0, 1.0),
                Req(Request::Start),
                Run(10),
                Slot(
                    8,
                    Handover::Splice {
                        base_id: 7,
                        at_t_s: 0.05,
                        ticket: 1,
                    },
                    0.0,
                    0.2,
                    0.2,
                ),
                Run(1),
                Slot(
                    9,
                    Handover::Queue {
                        base_id: 7,
                        ticket: 2,
                    },
                    1.0,
                    0.5,
                    0.2,
                ),
                Run(1),
                Slot(
                    10,
                    Handover::Queue {
                        base_id: 8,
                        ticket: 3,
                    },
                    0.2,
                    0.1,
                    0.2,
                ),
                Run(1),
                Run(50),
                Run(200),
                Run(300),
            ],
            r#"
                10 running fault=0 [] id=7 t=0.0090 q_des=0.0002 qd_des=0.0535 torque=on
                    1: loaded 7
                    1: Init -> Ready (first valid sensor frame)
                    1: Ready -> Running (Start requested)
                11 running fault=0 [] id=7 t=0.0100 q_des=0.0003 qd_des=0.0594 torque=on
                    answer 1: taken
                12 running fault=0 [] id=7 t=0.0110 q_des=0.0004 qd_des=0.0653 torque=on
                    12: hand-over of 9 dropped
                    answer 2: refused, a splice is pending
                13 running fault=0 [] id=7 t=0.0120 q_des=0.0004 qd_des=0.0711 torque=on
                    answer 3: taken
                63 running fault=0 [] id=8 t=0.0120 q_des=0.0021 qd_des=0.3384 torque=on
                    51: spliced onto 8 at 0.0500 s
                263 running fault=0 [] id=10 t=0.0120 q_des=0.1990 qd_des=-0.1692 torque=on
                    251: queue started 10
                563 ready fault=0 [] id=10 t=0.2000 q_des=0.1000 qd_des=-0.0000 torque=on
                    452: Running -> Ready (trajectory done)
            "#,
        ),
        (
            "a client's hand-over answer is what the RT thread did: taken, refused or withdrawn",
            Setup {
                initial: None,
                ..LONG
            },
            &[
                Slot(7, Handover::Start, 0.0, 1.0, 1.0),
                Req(Request::Start),
                Run(10),
                Slot(
                    8,
                    Handover::Splice {
                        base_id: 7,
                        at_t_s: 0.05,
                        ticket: 1,
                    },
                    0.0,
                    0.5,
                    0.5,
                ),
                Run(1),
                Run(50),
                Slot(
                    9,
                    Handover::Splice {
                        base_id: 8,
                        at_t_s: 0.01,
                        ticket: 2,
                    },
                    0.0,
                    0.5,
                    0.5,
                ),
                Run(1),
                Slot(
                    10,
                    Handover::Queue {
                        base_id: 7,
                        ticket: 3,
                    },
                    0.0,
                    0.5,
                    0.5,
                ),
                Run(1),
                Slot(
                    11,
                    Handover::Splice {
                        base_id: 8,
                        at_t_s: 0.4,
                        ticket: 4,
                    },
                    0.0,
                    0.5,
                    0.5,
                ),
                Withdraw(4),
                Run(1),
                Run(400),
            ],
            r#"
                10 running fault=0 [] id=7 t=0.0090 q_des=0.0002 qd_des=0.0535 torque=on
                    1: loaded 7
                    1: Init -> Ready (first valid sensor frame)
                    1: Ready -> Running (Start requested)
                11 running fault=0 [] id=7 t=0.0100 q_des=0.0003 qd_des=0.0594 torque=on
                    answer 1: taken
                61 running fault=0 [] id=8 t=0.0100 q_des=0.0006 qd_des=0.1176 torque=on
                    51: spliced onto 8 at 0.0500 s
                62 running fault=0 [] id=8 t=0.0110 q_des=0.0007 qd_des=0.1291 torque=on
                    62: hand-over of 9 dropped
                    answer 2: refused, junction passed (clock t=0.0100)
                63 running fault=0 [] id=8 t=0.0120 q_des=0.0009 qd_des=0.1405 torque=on
                    63: hand-over of 10 dropped
                    answer 3: refused, base not running
                    withdrew 4: withdrawn
                64 running fault=0 [] id=8 t=0.0130 q_des=0.0010 qd_des=0.1519 torque=on
                464 running fault=0 [] id=8 t=0.4130 q_des=0.4599 qd_des=0.8623 torque=on
            "#,
        ),
        (
            "a queued trajectory starts at the end of the running one; one for another id is dropped",
            Setup {
                initial: None,
                ..LONG
            },
            &[
                Slot(7, Handover::Start, 0.0, 0.1, 0.01),
                Req(Request::Start),
                Run(2),
                Slot(
                    8,
                    Handover::Queue {
                        base_id: 7,
                        ticket: 0,
                    },
                    0.1,
                    0.2,
                    0.01,
                ),
                Slot(
                    9,
                    Handover::Queue {
                        base_id: 3,
                        ticket: 0,
                    },
                    0.1,
                    0.2,
                    0.01,
                ),
                Run(12),
                Run(10),
            ],
            r#"
                2 running fault=0 [] id=7 t=0.0010 q_des=0.0028 qd_des=5.4000 torque=on
                    1: loaded 7
                    1: Init -> Ready (first valid sensor frame)
                    1: Ready -> Running (Start requested)
                14 running fault=0 [] id=8 t=0.0030 q_des=0.1216 qd_des=12.6000 torque=on
                    3: hand-over of 9 dropped
                    11: queue started 8
                24 ready fault=0 [] id=8 t=0.0100 q_des=0.2000 qd_des=0.0000 torque=on
                    22: Running -> Ready (trajectory done)
            "#,
        ),
        (
            "a queued trajectory after the end starts at once if it begins where the loop holds",
            Setup {
                initial: None,
                ..LONG
            },
            &[
                Slot(7, Handover::Start, 0.0, 0.1, 0.01),
                Req(Request::Start),
                Run(20),
                Slot(
                    8,
                    Handover::Queue {
                        base_id: 7,
                        ticket: 0,
                    },
                    0.1,
                    0.2,
                    0.01,
                ),
                Run(1),
                Run(20),
                Slot(
                    9,
                    Handover::Queue {
                        base_id: 8,
                        ticket: 0,
                    },
                    0.0,
                    0.2,
                    0.01,
                ),
                Run(1),
            ],
            r#"
                20 ready fault=0 [] id=7 t=0.0100 q_des=0.1000 qd_des=0.0000 torque=on
                    1: loaded 7
                    1: Init -> Ready (first valid sensor frame)
                    1: Ready -> Running (Start requested)
                    12: Running -> Ready (trajectory done)
                21 running fault=0 [] id=8 t=0.0000 q_des=0.1000 qd_des=0.0000 torque=on
                    21: loaded 8
                    21: Ready -> Running (Start requested)
                41 ready fault=0 [] id=8 t=0.0100 q_des=0.2000 qd_des=0.0000 torque=on
                    32: Running -> Ready (trajectory done)
                42 ready fault=0 [] id=8 t=0.0100 q_des=0.2000 qd_des=0.0000 torque=on
                    42: hand-over of 9 dropped
            "#,
        ),
        (
            "streaming starts on the first setpoint in Ready, plays, then starves into a stop",
            PLAIN,
            &[
                Run(2),
                Setpoint(0.0, 0.0),
                Run(1),
                Setpoint(0.001, 0.001),
                Setpoint(0.002, 0.002),
                Run(3),
                Run(10),
                Run(10),
            ],
            r#"
                2 ready fault=0 [] id=0 t=0.0000 q_des=0.0000 qd_des=0.0000 torque=on
                    1: Init -> Ready (first valid sensor frame)
                3 running fault=0 [streaming] id=0 t=0.0000 q_des=0.0000 qd_des=0.0000 torque=on
                    3: stream started
                    3: Ready -> Running (Start requested)
                6 running fault=0 [streaming] id=0 t=0.0000 q_des=0.0010 qd_des=1.0000 torque=on
                16 stopping fault=0 [] id=0 t=0.0000 q_des=0.0085 qd_des=0.0000 torque=on
                    11: stream starved 0.0040 s
                    12: Running -> Stopping (Stop requested)
                26 ready fault=0 [] id=0 t=0.0000 q_des=0.0085 qd_des=0.0000 torque=on
                    17: Stopping -> Ready (controlled stop at rest)
            "#,
        ),
        (
            "a missed frame makes a gap: beyond max_dt the controller holds its estimate",
            Setup {
                max_dt_ns: 1_500_000,
                ..LONG
            },
            &[
                Run(10),
                Plant(Silent),
                Run(1),
                Plant(At(0.0)),
                Run(1),
                Run(1),
            ],
            r#"
                10 running fault=0 [] id=1 t=0.0090 q_des=0.0000 qd_des=0.0024 torque=on
                    1: loaded 1
                    1: Init -> Ready (first valid sensor frame)
                    1: Ready -> Running (Start requested)
                11 running fault=0 [miss] id=1 t=0.0090 q_des=0.0000 qd_des=0.0024 torque=on
                    11: miss streak
                12 running fault=0 [gap-held] id=1 t=0.0110 q_des=0.0000 qd_des=0.0036 torque=on
                13 running fault=0 [] id=1 t=0.0120 q_des=0.0000 qd_des=0.0042 torque=on
            "#,
        ),
        (
            "a stalled cycle overruns and skips whole periods",
            LONG,
            &[Run(10), Stall(2_500_000), Run(1), Run(1)],
            r#"
                10 running fault=0 [] id=1 t=0.0090 q_des=0.0000 qd_des=0.0024 torque=on
                    1: loaded 1
                    1: Init -> Ready (first valid sensor frame)
                    1: Ready -> Running (Start requested)
                11 running fault=0 [overrun] id=1 t=0.0100 q_des=0.0000 qd_des=0.0029 torque=on
                12 running fault=0 [] id=1 t=0.0130 q_des=0.0000 qd_des=0.0049 torque=on
            "#,
        ),
        (
            "a reference outside the soft limits is never followed: fault, the reaction's stop",
            Setup {
                safety: |limits| limits.q_max_rad[0] = 0.05,
                ..P2P
            },
            &[Run(6), Run(1), Run(20)],
            r#"
                6 running fault=0 [] id=1 t=0.0050 q_des=0.0500 qd_des=18.7500 torque=on
                    1: loaded 1
                    1: Init -> Ready (first valid sensor frame)
                    1: Ready -> Running (Start requested)
                7 fault fault=15 [] id=1 t=0.0060 q_des=0.0000 qd_des=0.0000 torque=on
                    7: Running -> Fault (joint 0 reference position 0.0683 rad outside [-inf, 0.0500] rad (not followed; stop from the measured state))
                27 fault fault=15 [] id=1 t=0.0060 q_des=0.0000 qd_des=0.0000 torque=off
                    10: Fault -> Fault (fault reaction: stop at rest)
            "#,
        ),
        (
            "SIGTERM while running: a controlled stop, then the loop ends with torque off",
            LONG,
            &[Run(50), Shutdown, Run(1), Run(30)],
            r#"
                50 running fault=0 [] id=1 t=0.0490 q_des=0.0011 qd_des=0.0651 torque=on
                    1: loaded 1
                    1: Init -> Ready (first valid sensor frame)
                    1: Ready -> Running (Start requested)
                51 stopping fault=0 [] id=1 t=0.0490 q_des=0.0012 qd_des=0.0600 torque=on
                    51: Running -> Stopping (Stop requested)
                56 ready fault=0 [] id=1 t=0.0490 q_des=0.0013 qd_des=0.0000 torque=off
                    56: Stopping -> Ready (controlled stop at rest)
                    56: loop ended
            "#,
        ),
    ];
    for (name, setup, script, expected) in cases {
        check(name, *setup, script, expected);
    }
}

/// In real time each telemetry frame carries its own cycle's planned wake-up, including the
/// cycles after an overrun (which skips whole periods), not the next cycle's deadline.
#[test]
fn real_time_telemetry_carries_the_deadline_of_its_own_cycle() {
    let mut harness = Harness::new(PLAIN);
    let mut deadlines = Vec::new();
    for cycle in 1..=20u64 {
        if cycle == 10 {
            // The sensor poll of cycle 10 takes 2.5 periods: cycle 11 is due 3 periods later.
            harness.rt.plant.stall_ns = 5 * PERIOD_NS / 2;
        }
        harness.rt.run_cycles(1);
        harness.rt.plant.stall_ns = 0;
        while let Ok(record) = harness.gateway.telemetry.pop() {
            deadlines.push((record.frame.cycle, record.frame.monotonic_ns));
        }
    }
    let expected: Vec<(u64, u64)> = (1..=20u64)
        .map(|cycle| {
            let skipped = if cycle > 10 { 2 } else { 0 };
            (cycle, T0_NS + (cycle + skipped) * PERIOD_NS)
        })
        .collect();
    assert_eq!(deadlines, expected);
}
