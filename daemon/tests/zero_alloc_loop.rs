//! The RT loop with the real iceoryx2 backend makes 0 calls into the allocator and takes 0
//! minor page faults over 10 000 cycles: one process, the loop in this thread (lockstep), a
//! plant stub answering every command from a second thread. Only the loop's thread is counted.
//! A second test runs the uploaded-trajectory path the same way: a spline reference, a splice
//! taking over, the jerk-limited stop, then a setpoint stream that starves into a stop.
//! A third runs the loop in real time against a plant whose first frame comes late: the
//! `--start` request waits in Init for it instead of being dropped.

#![allow(clippy::unwrap_used)] // Tests may unwrap: a panic is the failure report.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use tdcim_control::spline::{
    FillOptions, Interpolation, JointSpline, Knot, Limits, SpliceTiming, Start,
};
use tdcim_control::trajectory::{Trajectory, TrajectorySpec};
use tdcim_control::{ControllerConfig, ControllerKind, MAX_JOINTS};
use tdcim_shm_types::*;
use tdcimd::backend::PlantPorts;
use tdcimd::ring::{self, Event, Handover, Reference, ReferenceSlot, RtCommand, SharedStatus};
use tdcimd::rt_loop::{LoopSettings, RtLoop};
use tdcimd::stream::StreamPoint;
use tdcimd::supervisor::Request;
use tdcimd::supervisor::State;
use tdcimd::sys;

use tdcim_alloc_count::{CountingAllocator, Counts, measure};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

const N_JOINTS: usize = 2;
const PERIOD_NS: u64 = 1_000_000;

/// The loop's ports to a plant stub in a thread, its stop flag and its handle. The stub
/// publishes nothing until `speak` is set after its services exist, then runs [`plant_stub`].
fn stub_and_ports(
    instance: &str,
    node_name: &str,
    speak: Arc<AtomicBool>,
) -> (PlantPorts, Arc<AtomicBool>, std::thread::JoinHandle<()>) {
    let stop = Arc::new(AtomicBool::new(false));
    let ready = Arc::new(AtomicBool::new(false));
    let plant = {
        let (instance, stop, ready) = (instance.to_string(), Arc::clone(&stop), Arc::clone(&ready));
        std::thread::spawn(move || plant_stub(instance, stop, ready, speak))
    };
    while !ready.load(Ordering::Acquire) {
        std::thread::sleep(Duration::from_millis(1));
    }
    let cancel = AtomicBool::new(false);
    let ports = PlantPorts::open(instance, node_name, Some(Duration::from_secs(10)), &cancel)
        .expect("open the stub's services");
    (ports, stop, plant)
}

/// A 100 s slow sine on both joints, ready to start.
fn sine_slot() -> Box<ReferenceSlot> {
    let spec = TrajectorySpec::Sine {
        offset_rad: vec![0.0, 0.0],
        amplitude_rad: vec![0.1, 0.05],
        frequency_hz: vec![0.2, 0.3],
        duration_s: 100.0,
    };
    Box::new(ReferenceSlot {
        trajectory_id: 1,
        n_points: 0,
        reference: Reference::Scenario(Trajectory::new(&spec, N_JOINTS).unwrap()),
        handover: Handover::Start,
    })
}

/// A lockstep plant in a thread: publishes nothing until the test sets `speak` (an event the
/// test controls, not a duration), then answers each command with the next frame.
fn plant_stub(
    instance: String,
    stop: Arc<AtomicBool>,
    ready: Arc<AtomicBool>,
    speak: Arc<AtomicBool>,
) {
    set_log_level(LogLevel::Error);
    let node = NodeBuilder::new()
        .name(&"plant-stub".try_into().unwrap())
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .unwrap();
    let sensor_name = service_name(&instance, SENSOR_SERVICE).unwrap();
    let command_name = service_name(&instance, COMMAND_SERVICE).unwrap();
    let sensor = rt_service(
        node.service_builder(&sensor_name.as_str().try_into().unwrap())
            .publish_subscribe::<SensorFrame>(),
    )
    .create()
    .unwrap();
    let command = rt_service(
        node.service_builder(&command_name.as_str().try_into().unwrap())
            .publish_subscribe::<CommandFrame>(),
    )
    .create()
    .unwrap();
    let publisher = sensor.publisher_builder().create().unwrap();
    let subscriber = command.subscriber_builder().create().unwrap();
    ready.store(true, Ordering::Release);
    while !speak.load(Ordering::Acquire) {
        if stop.load(Ordering::Relaxed) {
            return;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    while subscriber.receive().unwrap().is_some() {}
    let mut frame = SensorFrame::new(N_JOINTS as u16);
    frame.seq = 1;
    let mut last_publish = Instant::now();
    publisher.send_copy(frame).unwrap();
    let mut last_command = 0;
    while !stop.load(Ordering::Relaxed) {
        let mut answered = false;
        while let Some(sample) = subscriber.receive().unwrap() {
            if sample.seq != last_command && sample.answers_seq == frame.seq {
                last_command = sample.seq;
                answered = true;
            }
        }
        if answered {
            frame.seq += 1;
            frame.sim_time_ns += PERIOD_NS;
            frame.applied_command_seq = last_command;
            let t_s = frame.sim_time_ns as f64 * 1e-9;
            frame.q_rad[0] = 0.1 * t_s.sin();
            frame.qd_rad_s[0] = 0.1 * t_s.cos();
            frame.q_rad[1] = 0.05 * t_s.sin();
            frame.qd_rad_s[1] = 0.05 * t_s.cos();
            publisher.send_copy(frame).unwrap();
            last_publish = Instant::now();
        } else if last_publish.elapsed() > Duration::from_millis(10) {
            publisher.send_copy(frame).unwrap();
            last_publish = Instant::now();
        } else {
            std::thread::yield_now();
        }
    }
}

/// Every monitor of `tdcimd::monitors` enabled, with thresholds the stub plant never reaches.
fn all_monitors_armed() -> tdcimd::monitors::SafetyLimits {
    let mut limits = tdcimd::monitors::SafetyLimits::minimal(N_JOINTS, 1_000);
    limits.sensor_max_age_ns = 1_000_000_000;
    limits.encoder_frozen_cycles = 2;
    limits.encoder_frozen_min_velocity_rad_s = 0.01;
    limits.q_min_rad = [-10.0; MAX_JOINTS];
    limits.q_max_rad = [10.0; MAX_JOINTS];
    limits.qd_max_rad_s = [100.0; MAX_JOINTS];
    limits.following_error_rad = [10.0; MAX_JOINTS];
    limits.torque_saturation_cycles = u32::MAX;
    limits.deadline_misses = 1_024;
    limits.deadline_window_cycles = 1_024;
    // The stub moves at up to 0.1 rad/s whatever the command: count that as rest.
    limits.rest_velocity_rad_s = 1.0;
    limits
}

/// `mlockall` as `tdcimd` does before its loop: without it the kernel may unmap a page under
/// memory pressure (a loaded CI machine) and the next touch is a minor fault that is not the
/// loop's. Without the right (not root, small RLIMIT_MEMLOCK) the test runs unlocked and says so.
fn lock_memory_as_the_daemon_does() {
    if let Err(error) = sys::lock_all_memory() {
        eprintln!("memory not locked ({error}): a page fault may then come from reclaim");
    }
}

#[test]
fn ten_thousand_cycles_without_allocation_or_page_fault() {
    set_log_level(LogLevel::Error);
    let instance = format!("zeroalloc-{}", std::process::id());
    let (ports, stop, plant) =
        stub_and_ports(&instance, "zeroalloc-rt", Arc::new(AtomicBool::new(true)));
    let (rt_ends, _gateway_ends, _events, active) = ring::build(16_384);
    let status = Arc::new(SharedStatus::new());
    let initial = sine_slot();
    let mut config = ControllerConfig::new(ControllerKind::Tdcim, &[0.03, 0.006]);
    config.tde_cutoff_hz = Some(200.0);
    let settings = LoopSettings {
        period_ns: PERIOD_NS,
        lockstep: true,
        sensor_deadline_ns: 500_000,
        lockstep_timeout_ns: 1_000_000_000,
        sensor_timeout_cycles: 10,
        n_joints: N_JOINTS,
        stop_time_s: 0.5,
    };
    let mut rt_loop = RtLoop::new(
        settings,
        config,
        ports,
        rt_ends,
        Arc::clone(&status),
        active,
        Some(initial),
        true,
    )
    .unwrap();
    // Every monitor armed (thresholds the stub plant stays within), so they run each cycle.
    rt_loop.set_safety(all_monitors_armed());

    lock_memory_as_the_daemon_does();
    sys::prefault_stack(256 * 1024);
    rt_loop.run_cycles(1_000);
    assert_eq!(rt_loop.state(), State::Running);

    let (minor_before, _) = sys::thread_page_faults();
    let ((), counts) = measure(|| rt_loop.run_cycles(10_000));
    let (minor_after, _) = sys::thread_page_faults();

    stop.store(true, Ordering::Relaxed);
    plant.join().unwrap();
    let totals = rt_loop.totals();
    println!(
        "{} cycles, {} sensor misses, {counts:?} allocator calls, {} minor page faults",
        totals.cycles,
        totals.sensor_misses,
        minor_after - minor_before
    );
    assert_eq!(totals.cycles, 11_000);
    assert_eq!(totals.sensor_misses, 0);
    assert_eq!(rt_loop.state(), State::Running);
    assert_eq!(counts, Counts::ZERO, "allocator calls inside the loop");
    assert_eq!(
        minor_after - minor_before,
        0,
        "minor page faults inside the loop"
    );
}

/// Knots of a slow sine on both joints, `rate_hz` knots per second over `duration_s`.
fn sine_knots(duration_s: f64, rate_hz: f64, phase: f64) -> Vec<Knot> {
    let n = (duration_s * rate_hz) as usize + 1;
    (0..n)
        .map(|idx| {
            let t_s = idx as f64 / rate_hz;
            let mut q = [0.0; MAX_JOINTS];
            q[0] = 0.1 * (0.5 * t_s + phase).sin();
            q[1] = 0.05 * (0.7 * t_s + phase).sin();
            Knot::new(t_s, q)
        })
        .collect()
}

#[test]
fn spline_splice_stop_and_stream_without_allocation_or_page_fault() {
    set_log_level(LogLevel::Error);
    let instance = format!("zeroalloc-spline-{}", std::process::id());
    let (ports, stop, plant) = stub_and_ports(
        &instance,
        "zeroalloc-spline-rt",
        Arc::new(AtomicBool::new(true)),
    );
    let (rt_ends, mut gateway_ends, mut events, active) = ring::build(16_384);
    let status = Arc::new(SharedStatus::new());

    // Everything the gateway would do, done before the counted window: fill the splines.
    let options = FillOptions {
        interpolation: Interpolation::CubicAtRest,
        knot_joints: N_JOINTS,
    };
    let mut base = JointSpline::with_capacity(2_000, N_JOINTS);
    base.fill(
        &sine_knots(20.0, 50.0, 0.0),
        &Limits::UNLIMITED,
        &options,
        &Start::Unchecked,
    )
    .unwrap();
    let mut spliced = JointSpline::with_capacity(2_000, N_JOINTS);
    // Junction at t = 3 s of the base (the counted window starts near t = 1 s).
    let timing = SpliceTiming {
        now_t_s: 1.0,
        at_t_s: 3.0,
        cycle_s: 1e-3,
    };
    let mut knots = sine_knots(20.0, 50.0, 0.2);
    let mut at_junction = tdcim_control::trajectory::ReferenceSample::ZERO;
    base.sample(3.0, &mut at_junction);
    knots[0].q_rad = at_junction.q_rad;
    spliced
        .splice(&base, timing, &knots, &Limits::UNLIMITED, &options)
        .unwrap();
    let initial = Box::new(ReferenceSlot {
        trajectory_id: 1,
        n_points: 1_001,
        reference: Reference::Spline(base),
        handover: Handover::Start,
    });
    let splice_slot = Box::new(ReferenceSlot {
        trajectory_id: 2,
        n_points: 1_001,
        reference: Reference::Spline(spliced),
        handover: Handover::Splice {
            base_id: 1,
            at_t_s: 3.0,
            ticket: 0,
        },
    });

    let config = ControllerConfig::new(ControllerKind::Tdcim, &[0.03, 0.006]);
    let settings = LoopSettings {
        period_ns: PERIOD_NS,
        lockstep: true,
        sensor_deadline_ns: 500_000,
        lockstep_timeout_ns: 1_000_000_000,
        sensor_timeout_cycles: 10,
        n_joints: N_JOINTS,
        stop_time_s: 0.5,
    };
    let mut rt_loop = RtLoop::new(
        settings,
        config,
        ports,
        rt_ends,
        Arc::clone(&status),
        active,
        Some(initial),
        true,
    )
    .unwrap();
    lock_memory_as_the_daemon_does();
    sys::prefault_stack(256 * 1024);
    // This thread plays the gateway too: its pushes would take the first-touch page faults
    // of the command and event rings (in the daemon the gateway thread does). Cycle both rings
    // once end to end before counting.
    let n_events = tdcimd::ring::EVENT_RING_CAPACITY;
    let mut n_pushed = 0;
    while n_pushed < n_events {
        while n_pushed < n_events
            && gateway_ends
                .commands
                .push(RtCommand::SetParams(config))
                .is_ok()
        {
            n_pushed += 1;
        }
        rt_loop.run_cycles(1);
        while events.pop().is_ok() {}
    }
    rt_loop.run_cycles(1_000);
    while events.pop().is_ok() {}
    assert_eq!(rt_loop.state(), State::Running);

    let mut setpoint = StreamPoint::ZERO;
    let (minor_before, _) = sys::thread_page_faults();
    let ((pushed_splice, spliced_running, pushed_stop, stopped, streamed, was_streaming), counts) =
        measure(|| {
            // Splice (junction at t = 3 s, about 2 000 cycles in).
            let pushed_splice = gateway_ends.slots_in.push(splice_slot).is_ok();
            rt_loop.run_cycles(3_000);
            let spliced_running = rt_loop.state() == State::Running;
            // Controlled stop (minimum-jerk, >= 0.5 s), then Ready.
            let pushed_stop = gateway_ends
                .commands
                .push(RtCommand::Request(Request::Stop))
                .is_ok();
            rt_loop.run_cycles(1_000);
            let stopped = rt_loop.state() == State::Ready;
            // A 1 kHz setpoint stream for 1 s, then silence: starves, stops, Ready.
            let mut streamed = true;
            for idx in 0..1_000 {
                setpoint.t_s = idx as f64 * 1e-3;
                setpoint.q_rad[0] = 1e-4 * idx as f64;
                streamed &= gateway_ends
                    .commands
                    .push(RtCommand::Setpoint(setpoint))
                    .is_ok();
                rt_loop.run_cycles(1);
            }
            let was_streaming = rt_loop.streaming();
            rt_loop.run_cycles(2_000);
            (
                pushed_splice,
                spliced_running,
                pushed_stop,
                stopped,
                streamed,
                was_streaming,
            )
        });
    let (minor_after, _) = sys::thread_page_faults();

    stop.store(true, Ordering::Relaxed);
    plant.join().unwrap();
    let mut seen = Vec::new();
    while let Ok(event) = events.pop() {
        seen.push(event);
    }
    let spliced_event = seen.iter().any(|event| {
        matches!(
            event,
            Event::Spliced {
                trajectory_id: 2,
                ..
            }
        )
    });
    let starved_event = seen
        .iter()
        .any(|event| matches!(event, Event::StreamStarved { .. }));
    println!(
        "{} cycles, {counts:?} allocator calls, {} minor page faults, events {seen:?}",
        rt_loop.totals().cycles,
        minor_after - minor_before
    );
    assert!(pushed_splice && pushed_stop && streamed);
    assert!(spliced_running, "still running after the splice");
    assert!(spliced_event, "the splice took over");
    assert!(stopped, "the stop came to rest");
    assert!(was_streaming, "the stream was followed");
    assert!(starved_event, "the stream starved");
    assert_eq!(rt_loop.state(), State::Ready);
    assert_eq!(counts, Counts::ZERO, "allocator calls inside the loop");
    assert_eq!(
        minor_after - minor_before,
        0,
        "minor page faults inside the loop"
    );
}

#[test]
fn autostart_waits_in_init_for_a_late_first_frame() {
    set_log_level(LogLevel::Error);
    let instance = format!("autostart-{}", std::process::id());
    let speak = Arc::new(AtomicBool::new(false));
    let (ports, stop, plant) = stub_and_ports(&instance, "autostart-rt", Arc::clone(&speak));
    let (rt_ends, _gateway_ends, _events, active) = ring::build(16_384);
    let status = Arc::new(SharedStatus::new());
    let initial = sine_slot();
    let config = ControllerConfig::new(ControllerKind::Tdc, &[0.03, 0.006]);
    // Real time: the loop does not wait for frames, so the first cycles see none.
    let settings = LoopSettings {
        period_ns: PERIOD_NS,
        lockstep: false,
        sensor_deadline_ns: 500_000,
        lockstep_timeout_ns: 1_000_000_000,
        sensor_timeout_cycles: 1_000,
        n_joints: N_JOINTS,
        stop_time_s: 0.5,
    };
    let mut rt_loop = RtLoop::new(
        settings,
        config,
        ports,
        rt_ends,
        Arc::clone(&status),
        active,
        Some(initial),
        true,
    )
    .unwrap();
    // The stub's frames carry no wall-clock stamp and repeat while unanswered: the sensor
    // timeout alone is armed (1000 cycles; the supervisor does not count it before a first frame).
    rt_loop.set_safety(tdcimd::monitors::SafetyLimits::minimal(N_JOINTS, 1_000));
    rt_loop.run_cycles(10);
    // Init means no frame has arrived: the first one moves the supervisor to Ready.
    let state_while_silent = rt_loop.state();
    // Only now may the stub speak: the silence lasted exactly as long as the test said.
    speak.store(true, Ordering::Release);
    // The 5 s bound only turns a lost request into a failure instead of a hang.
    let deadline = Instant::now() + Duration::from_secs(5);
    while rt_loop.state() != State::Running && Instant::now() < deadline {
        rt_loop.run_cycles(10);
    }
    stop.store(true, Ordering::Relaxed);
    plant.join().unwrap();
    println!(
        "state after 10 silent cycles: {state_while_silent:?}; then {:?} after {} cycles",
        rt_loop.state(),
        rt_loop.totals().cycles
    );
    assert_eq!(state_while_silent, State::Init);
    assert_eq!(
        rt_loop.state(),
        State::Running,
        "the autostart request was lost"
    );
}
