//! Proves `Controller::step` never allocates: a counting global allocator over 10 000 TDCIM
//! steps at 12 joints (both TDCIM forms, with the low-pass on).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use tdcim_control::{
    AccelSource, Controller, ControllerConfig, ControllerKind, Nanos, StepInput, StepOutput,
    TdcimForm,
};

struct CountingAllocator;

static N_ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    /// Set on the measuring thread only: the test harness's own threads allocate whenever they
    /// like (1 run in 10 counted 4 of theirs), and they are not `step()`.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

fn count() {
    if COUNTING.try_with(Cell::get).unwrap_or(false) {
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
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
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

fn run(form: TdcimForm, accel_source: AccelSource) -> usize {
    let mut config = ControllerConfig::new(ControllerKind::Tdcim, &[0.05; 12]);
    config.tdcim_form = form;
    config.accel_source = accel_source;
    config.tde_cutoff_hz = Some(200.0);
    for joint in &mut config.joints[..12] {
        joint.torque_limit_nm = 3.0;
    }
    let mut controller = Controller::new(config).expect("valid config");
    let mut input = StepInput::ZERO;
    let mut output = StepOutput::ZERO;
    let before = N_ALLOCATIONS.load(Ordering::Relaxed);
    COUNTING.with(|counting| counting.set(true));
    for step_idx in 0..10_000u64 {
        let t_s = step_idx as f64 * 1e-3;
        input.now = Nanos(step_idx * 1_000_000);
        input.dt = Nanos(1_000_000);
        for joint_idx in 0..12 {
            input.q_rad[joint_idx] = (t_s + joint_idx as f64).sin() * 0.1;
            input.qd_rad_s[joint_idx] = (t_s + joint_idx as f64).cos() * 0.1;
            input.q_des_rad[joint_idx] = (t_s * 1.1).sin() * 0.1;
        }
        std::hint::black_box(controller.step(&input, &mut output));
    }
    COUNTING.with(|counting| counting.set(false));
    N_ALLOCATIONS.load(Ordering::Relaxed) - before
}

#[test]
fn tdcim_step_makes_no_allocation_at_12_joints() {
    assert_eq!(run(TdcimForm::Direct, AccelSource::Velocity), 0);
    assert_eq!(run(TdcimForm::InternalModel, AccelSource::Position), 0);
}
