//! Per-cycle compute cost of the controller against joint count (1 to 16), for `bench/run`:
//! the median and p99 of batches of 1000 TDCIM steps, in ns per step, plus the telemetry bytes a
//! cycle publishes. Prints one JSON object.

use std::time::Instant;

use tdcim_control::{Controller, ControllerConfig, ControllerKind, Nanos, StepInput, StepOutput};
use tdcim_shm_types::TelemetryFrame;

const BATCH: usize = 1000;

fn cost_ns_per_step(n_joints: usize, n_batches: usize) -> anyhow::Result<(f64, f64)> {
    let mut config = ControllerConfig::new(ControllerKind::Tdcim, &vec![0.05; n_joints]);
    config.tde_cutoff_hz = Some(200.0);
    let mut controller = Controller::new(config).map_err(|error| anyhow::anyhow!("{error}"))?;
    let mut input = StepInput::ZERO;
    input.dt = Nanos(1_000_000);
    let mut output = StepOutput::ZERO;
    let mut per_step_ns = Vec::with_capacity(n_batches);
    let mut step_idx = 0u64;
    for _ in 0..n_batches {
        let started = Instant::now();
        for _ in 0..BATCH {
            step_idx += 1;
            input.now = Nanos(step_idx * 1_000_000);
            let phase = step_idx as f64 * 1e-3;
            for joint_idx in 0..n_joints {
                input.q_rad[joint_idx] = phase.sin() * 0.1;
                input.qd_rad_s[joint_idx] = phase.cos() * 0.1;
            }
            let _ =
                std::hint::black_box(controller.step(std::hint::black_box(&input), &mut output));
        }
        per_step_ns.push(started.elapsed().as_nanos() as f64 / BATCH as f64);
    }
    per_step_ns.sort_by(f64::total_cmp);
    let median = per_step_ns[per_step_ns.len() / 2];
    let p99 = per_step_ns[(per_step_ns.len() * 99 / 100).min(per_step_ns.len() - 1)];
    Ok((median, p99))
}

fn main() -> anyhow::Result<()> {
    let quick = std::env::args().any(|arg| arg == "--quick");
    let n_batches = if quick { 200 } else { 2000 };
    let mut rows = Vec::new();
    for n_joints in [1usize, 2, 4, 6, 8, 12, 16] {
        let (median_ns, p99_ns) = cost_ns_per_step(n_joints, n_batches)?;
        // Per joint the frame carries 9 f64 arrays; the frame itself is fixed-size.
        let payload_bytes = 9 * 8 * n_joints;
        rows.push(serde_json::json!({
            "n_joints": n_joints,
            "step_median_ns": median_ns,
            "step_p99_ns": p99_ns,
            "telemetry_frame_bytes": std::mem::size_of::<TelemetryFrame>(),
            "telemetry_joint_payload_bytes": payload_bytes,
        }));
    }
    println!(
        "{}",
        serde_json::json!({ "controller": "tdcim", "rows": rows })
    );
    Ok(())
}
