//! Proves `Controller::step` never allocates: a counting global allocator over 10 000 TDCIM
//! steps at 12 joints (both TDCIM forms, with the low-pass on).

use tdcim_alloc_count::{CountingAllocator, Counts, measure};
use tdcim_control::{
    AccelSource, Controller, ControllerConfig, ControllerKind, Nanos, StepInput, StepOutput,
    TdcimForm,
};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

fn run(form: TdcimForm, accel_source: AccelSource) -> Counts {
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
    // Only this thread is counted: the test harness's own threads allocate whenever they like.
    let ((), counts) = measure(|| {
        for step_idx in 0..10_000u64 {
            let t_s = step_idx as f64 * 1e-3;
            input.now = Nanos(step_idx * 1_000_000);
            input.dt = Nanos(1_000_000);
            for joint_idx in 0..12 {
                input.q_rad[joint_idx] = (t_s + joint_idx as f64).sin() * 0.1;
                input.qd_rad_s[joint_idx] = (t_s + joint_idx as f64).cos() * 0.1;
                input.q_des_rad[joint_idx] = (t_s * 1.1).sin() * 0.1;
            }
            let _ = std::hint::black_box(controller.step(&input, &mut output));
        }
    });
    counts
}

#[test]
fn tdcim_step_makes_no_allocation_at_12_joints() {
    assert_eq!(run(TdcimForm::Direct, AccelSource::Velocity), Counts::ZERO);
    assert_eq!(
        run(TdcimForm::InternalModel, AccelSource::Position),
        Counts::ZERO
    );
}
