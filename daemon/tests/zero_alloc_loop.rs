//! The RT loop with the real iceoryx2 backend makes 0 calls into the allocator and takes 0
//! minor page faults over 10 000 cycles: one process, the loop in this thread (lockstep), a
//! plant stub answering every command from a second thread. Only the loop's thread is counted.

#![allow(clippy::unwrap_used)] // Tests may unwrap: a panic is the failure report.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use tdcim_control::trajectory::{Trajectory, TrajectorySpec};
use tdcim_control::{ControllerConfig, ControllerKind};
use tdcim_shm_types::*;
use tdcimd::backend::PlantPorts;
use tdcimd::ring::{self, Reference, ReferenceSlot, SharedStatus};
use tdcimd::rt_loop::{LoopSettings, RtLoop};
use tdcimd::supervisor::State;
use tdcimd::sys;

struct CountingAllocator;

static N_ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
}

fn count() {
    if ARMED.with(Cell::get) {
        N_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    }
}

// SAFETY: forwards every call unchanged to the system allocator; only counts.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

const N_JOINTS: usize = 2;
const PERIOD_NS: u64 = 1_000_000;

/// A lockstep plant in a thread: answers each command with the next frame.
fn plant_stub(instance: String, stop: Arc<AtomicBool>, ready: Arc<AtomicBool>) {
    set_log_level(LogLevel::Error);
    let node = NodeBuilder::new()
        .name(&"plant-stub".try_into().unwrap())
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .unwrap();
    let sensor_name = service_name(&instance, SENSOR_SERVICE).unwrap();
    let command_name = service_name(&instance, COMMAND_SERVICE).unwrap();
    let sensor = node
        .service_builder(&sensor_name.as_str().try_into().unwrap())
        .publish_subscribe::<SensorFrame>()
        .max_publishers(1)
        .max_subscribers(1)
        .history_size(0)
        .subscriber_max_buffer_size(1)
        .subscriber_max_borrowed_samples(1)
        .enable_safe_overflow(true)
        .create()
        .unwrap();
    let command = node
        .service_builder(&command_name.as_str().try_into().unwrap())
        .publish_subscribe::<CommandFrame>()
        .max_publishers(1)
        .max_subscribers(1)
        .history_size(0)
        .subscriber_max_buffer_size(1)
        .subscriber_max_borrowed_samples(1)
        .enable_safe_overflow(true)
        .create()
        .unwrap();
    let publisher = sensor.publisher_builder().create().unwrap();
    let subscriber = command.subscriber_builder().create().unwrap();
    ready.store(true, Ordering::Release);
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

#[test]
fn ten_thousand_cycles_without_allocation_or_page_fault() {
    set_log_level(LogLevel::Error);
    let instance = format!("zeroalloc-{}", std::process::id());
    let stop = Arc::new(AtomicBool::new(false));
    let ready = Arc::new(AtomicBool::new(false));
    let plant = {
        let (instance, stop, ready) = (instance.clone(), Arc::clone(&stop), Arc::clone(&ready));
        std::thread::spawn(move || plant_stub(instance, stop, ready))
    };
    while !ready.load(Ordering::Acquire) {
        std::thread::sleep(Duration::from_millis(1));
    }

    let cancel = AtomicBool::new(false);
    let ports = PlantPorts::open(
        &instance,
        "zeroalloc-rt",
        Some(Duration::from_secs(10)),
        &cancel,
    )
    .expect("open the stub's services");
    let (rt_ends, _gateway_ends, _events, active) = ring::build(16_384);
    let status = Arc::new(SharedStatus::new());
    let spec = TrajectorySpec::Sine {
        offset_rad: vec![0.0, 0.0],
        amplitude_rad: vec![0.1, 0.05],
        frequency_hz: vec![0.2, 0.3],
        duration_s: 100.0,
    };
    let initial = Box::new(ReferenceSlot {
        trajectory_id: 1,
        n_points: 0,
        reference: Reference::Scenario(Trajectory::new(&spec, N_JOINTS).unwrap()),
    });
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

    sys::prefault_stack(256 * 1024);
    rt_loop.run_cycles(1_000);
    assert_eq!(rt_loop.state(), State::Running);

    let (minor_before, _) = sys::thread_page_faults();
    ARMED.with(|armed| armed.set(true));
    rt_loop.run_cycles(10_000);
    ARMED.with(|armed| armed.set(false));
    let (minor_after, _) = sys::thread_page_faults();
    let n_allocations = N_ALLOCATIONS.load(Ordering::Relaxed);

    stop.store(true, Ordering::Relaxed);
    plant.join().unwrap();
    let totals = rt_loop.totals();
    println!(
        "{} cycles, {} sensor misses, {n_allocations} allocator calls, {} minor page faults",
        totals.cycles,
        totals.sensor_misses,
        minor_after - minor_before
    );
    assert_eq!(totals.cycles, 11_000);
    assert_eq!(totals.sensor_misses, 0);
    assert_eq!(rt_loop.state(), State::Running);
    assert_eq!(n_allocations, 0, "allocator calls inside the loop");
    assert_eq!(
        minor_after - minor_before,
        0,
        "minor page faults inside the loop"
    );
}
