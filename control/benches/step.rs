//! Cost of one controller step (TDC, TDCIM direct, TDCIM internal model) at 1 to 16 joints.
//! Goal (issue 8): at most 1 us at 12 joints.

use criterion::{BenchmarkId, Criterion, black_box, criterion_main};
use tdcim_control::{
    Controller, ControllerConfig, ControllerKind, Nanos, StepInput, StepOutput, TdcimForm,
};

pub(crate) fn bench_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("controller_step");
    for (label, kind, form) in [
        ("tdc", ControllerKind::Tdc, TdcimForm::Direct),
        ("tdcim", ControllerKind::Tdcim, TdcimForm::Direct),
        ("tdcim_imc", ControllerKind::Tdcim, TdcimForm::InternalModel),
    ] {
        for n_joints in [1usize, 2, 6, 12, 16] {
            let mut config = ControllerConfig::new(kind, &vec![0.05; n_joints]);
            config.tdcim_form = form;
            config.tde_cutoff_hz = Some(200.0);
            let mut controller = Controller::new(config).expect("valid config");
            let mut input = StepInput::ZERO;
            input.dt = Nanos(1_000_000);
            let mut output = StepOutput::ZERO;
            let mut step_idx = 0u64;
            group.bench_with_input(
                BenchmarkId::new(label, n_joints),
                &n_joints,
                |b, &n_joints| {
                    b.iter(|| {
                        step_idx += 1;
                        input.now = Nanos(step_idx * 1_000_000);
                        let phase = step_idx as f64 * 1e-3;
                        for joint_idx in 0..n_joints {
                            input.q_rad[joint_idx] = phase.sin() * 0.1;
                            input.qd_rad_s[joint_idx] = phase.cos() * 0.1;
                        }
                        let _ = black_box(controller.step(black_box(&input), &mut output));
                    });
                },
            );
        }
    }
    group.finish();
}

mod group {
    //! The criterion entry points (a module so the generated function can carry no docs).
    #![allow(missing_docs)]
    criterion::criterion_group!(benches, super::bench_step);
}
criterion_main!(group::benches);
