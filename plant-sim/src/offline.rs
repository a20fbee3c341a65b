//! The offline closed-loop simulator: controller and plant in one process, in lockstep, as fast
//! as the CPU allows. Also the TDC-vs-TDCIM comparison and the `Mbar` tuner built on it.
//!
//! One cycle, the same order as on the real system: measure the plant at `t_k` → reference at
//! `t_k` → controller step with the measured period → hold the torque for one period.
//! [`Rig`] is that plant side alone, shared with the shared-memory plant process so that a
//! lockstep run over iceoryx2 sees exactly the numbers an offline run does.

use std::io::Write;
use tdcim_shm_types::telemetry_csv::{self, Tail};

use tdcim_control::stability::{self, WorkspaceGrid};
use tdcim_control::trajectory::ReferenceSample;
use tdcim_control::{
    Controller, ControllerKind, JointArray, MAX_JOINTS, Nanos, StepInput, StepOutput,
};

use crate::drive::DriveChain;
use crate::plant::{Plant, PlantError, PlantState};
use crate::scenario::Scenario;
use crate::sensor::Sensor;

/// The plant side of a cycle: a plant and its sensor, with the simulated clock.
pub struct Rig {
    plant: Plant,
    sensor: Sensor,
    period: Nanos,
}

/// What the sensors report at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Measurement {
    /// Simulated time of the measurement.
    pub t: Nanos,
    /// Measured positions (rad).
    pub q_rad: JointArray,
    /// Measured velocities (rad/s).
    pub qd_rad_s: JointArray,
}

impl Rig {
    /// The scenario's plant and sensor in their initial state.
    pub fn new(scenario: &Scenario) -> Result<Rig, PlantError> {
        let plant = scenario.build_plant()?;
        let mut sensor = scenario.build_sensor()?;
        sensor.reset(plant.state());
        Ok(Rig {
            plant,
            sensor,
            period: scenario.period,
        })
    }

    /// Reads the sensors; `dt` is the time since the previous reading.
    pub fn measure(&mut self, dt: Nanos) -> Measurement {
        let mut measurement = Measurement {
            t: self.plant.state().t,
            q_rad: [0.0; MAX_JOINTS],
            qd_rad_s: [0.0; MAX_JOINTS],
        };
        self.sensor.measure(
            self.plant.state(),
            dt.as_secs_f64(),
            &mut measurement.q_rad,
            &mut measurement.qd_rad_s,
        );
        measurement
    }

    /// Holds `tau_nm` on the plant for `dt`.
    pub fn apply(&mut self, tau_nm: &JointArray, dt: Nanos) {
        self.plant.advance(tau_nm, dt);
    }

    /// The true plant state.
    pub fn state(&self) -> &PlantState {
        self.plant.state()
    }

    /// The nominal control period of the scenario.
    pub fn period(&self) -> Nanos {
        self.period
    }
}

/// Everything about one control cycle of an offline run.
#[derive(Clone, Copy, Debug)]
pub struct CycleRecord {
    /// Cycle index.
    pub cycle: u64,
    /// The controller's input (measurement and reference).
    pub input: StepInput,
    /// The controller's output.
    pub output: StepOutput,
    /// True plant position at the measurement (rad).
    pub q_true_rad: JointArray,
}

/// Per-joint figures of a run.
#[derive(Clone, Debug, PartialEq)]
pub struct JointSummary {
    /// Joint name.
    pub name: String,
    /// Largest `|q_des - q_measured|` (rad), as an encoder-based experiment reports it.
    pub max_error_rad: f64,
    /// RMS of the measured error (rad).
    pub rms_error_rad: f64,
    /// Largest `|q_des - q_true|` (rad).
    pub max_true_error_rad: f64,
    /// Largest `|tau|` (Nm).
    pub peak_torque_nm: f64,
}

/// The outcome of one offline run.
#[derive(Clone, Debug, PartialEq)]
pub struct RunSummary {
    /// The controller that ran.
    pub kind: ControllerKind,
    /// Its `Mbar`.
    pub mbar: Vec<f64>,
    /// Cycles run.
    pub n_cycles: u64,
    /// The run was stopped because the error exceeded 1 rad or became non-finite.
    pub diverged: bool,
    /// Per joint.
    pub joints: Vec<JointSummary>,
}

impl RunSummary {
    /// The worst measured error over all joints (rad).
    pub fn worst_error_rad(&self) -> f64 {
        self.joints
            .iter()
            .map(|joint| joint.max_error_rad)
            .fold(0.0, f64::max)
    }
}

/// An error above this ends a run as diverged.
const DIVERGED_ERROR_RAD: f64 = 1.0;

/// Runs the scenario with a controller kind and optionally another `Mbar`; `on_cycle` sees
/// every cycle (for CSV output or tests).
pub fn run(
    scenario: &Scenario,
    kind: ControllerKind,
    mbar: Option<&[f64]>,
    on_cycle: &mut dyn FnMut(&CycleRecord),
) -> anyhow::Result<RunSummary> {
    let n_joints = scenario.n_joints();
    let config = scenario.controller_config(kind, mbar);
    let mut controller = Controller::new(config)
        .map_err(|error| anyhow::anyhow!("{}: controller: {error}", scenario.path.display()))?;
    let mut rig = Rig::new(scenario)
        .map_err(|error| anyhow::anyhow!("{}: plant: {error}", scenario.path.display()))?;
    let mut chain = match &scenario.drive {
        Some(spec) => Some(
            DriveChain::new(spec, n_joints)
                .map_err(|error| anyhow::anyhow!("{}: drive: {error}", scenario.path.display()))?,
        ),
        None => None,
    };
    let mut tau_plant_nm = [0.0; MAX_JOINTS];
    let period = scenario.period;
    let mut reference = ReferenceSample::ZERO;
    let mut input = StepInput::ZERO;
    let mut output = StepOutput::ZERO;
    let mut sum_sq = [0.0; MAX_JOINTS];
    let mut joints: Vec<JointSummary> = scenario
        .joint_names
        .iter()
        .map(|name| JointSummary {
            name: name.clone(),
            max_error_rad: 0.0,
            rms_error_rad: 0.0,
            max_true_error_rad: 0.0,
            peak_torque_nm: 0.0,
        })
        .collect();
    let n_cycles = scenario.n_cycles();
    let mut diverged = false;
    let mut cycles_run = 0;
    for cycle in 0..n_cycles {
        let mut measurement = rig.measure(period);
        if let Some(chain) = &mut chain {
            // What the drives report at this SYNC.
            for joint_idx in 0..n_joints {
                let (q_rad, qd_rad_s) = chain.sample(
                    joint_idx,
                    measurement.q_rad[joint_idx],
                    measurement.qd_rad_s[joint_idx],
                    period.as_secs_f64(),
                );
                measurement.q_rad[joint_idx] = q_rad;
                measurement.qd_rad_s[joint_idx] = qd_rad_s;
            }
        }
        scenario
            .trajectory
            .sample(measurement.t.as_secs_f64(), &mut reference);
        fill_input(&mut input, &measurement, &reference, period);
        let _ = controller.step(&input, &mut output);
        let q_true_rad = rig.state().q_rad;
        on_cycle(&CycleRecord {
            cycle,
            input,
            output,
            q_true_rad,
        });
        cycles_run += 1;
        for (joint_idx, joint) in joints.iter_mut().enumerate() {
            let error_rad = output.diag.e_rad[joint_idx];
            let true_error_rad = input.q_des_rad[joint_idx] - q_true_rad[joint_idx];
            joint.max_error_rad = joint.max_error_rad.max(error_rad.abs());
            joint.max_true_error_rad = joint.max_true_error_rad.max(true_error_rad.abs());
            joint.peak_torque_nm = joint.peak_torque_nm.max(output.tau_nm[joint_idx].abs());
            sum_sq[joint_idx] += error_rad * error_rad;
            if error_rad.is_nan() || error_rad.abs() >= DIVERGED_ERROR_RAD {
                diverged = true;
            }
        }
        if diverged {
            break;
        }
        match &mut chain {
            Some(chain) => {
                // The RPDO carries ‰; the drive latches it at a later SYNC and its current
                // loop puts it on the joint.
                for joint_idx in 0..n_joints {
                    let commanded_nm = chain.quantise_torque(output.tau_nm[joint_idx]);
                    let latched_nm = chain.latch(joint_idx, commanded_nm);
                    tau_plant_nm[joint_idx] = chain.actuate(
                        joint_idx,
                        latched_nm,
                        q_true_rad[joint_idx],
                        period.as_secs_f64(),
                    );
                }
                rig.apply(&tau_plant_nm, period);
            }
            None => rig.apply(&output.tau_nm, period),
        }
    }
    for (joint_idx, joint) in joints.iter_mut().enumerate().take(n_joints) {
        joint.rms_error_rad = (sum_sq[joint_idx] / cycles_run.max(1) as f64).sqrt();
    }
    Ok(RunSummary {
        kind,
        mbar: config.mbar()[..n_joints].to_vec(),
        n_cycles: cycles_run,
        diverged,
        joints,
    })
}

/// Builds the controller input of one cycle.
pub fn fill_input(
    input: &mut StepInput,
    measurement: &Measurement,
    reference: &ReferenceSample,
    dt: Nanos,
) {
    input.now = measurement.t;
    input.dt = dt;
    input.q_rad = measurement.q_rad;
    input.qd_rad_s = measurement.qd_rad_s;
    input.q_des_rad = reference.q_rad;
    input.qd_des_rad_s = reference.qd_rad_s;
    input.qdd_des_rad_s2 = reference.qdd_rad_s2;
}

/// Writes the CSV header: `t_s` then, per joint, q, qd, q_des, e, tau, hhat, eps (the
/// telemetry CSV's columns, [`telemetry_csv::JOINT_COLUMNS`]).
pub fn write_csv_header(out: &mut dyn Write, joint_names: &[String]) -> std::io::Result<()> {
    telemetry_csv::write_header(out, joint_names, Tail::None)?;
    writeln!(out)
}

/// Writes one CSV row. Floats use Rust's shortest round-trip form, so equal runs give equal
/// bytes and the file reads back to the exact values.
pub fn write_csv_row(
    out: &mut dyn Write,
    record: &CycleRecord,
    n_joints: usize,
) -> std::io::Result<()> {
    write!(out, "{}", record.input.now.as_secs_f64())?;
    for joint_idx in 0..n_joints {
        telemetry_csv::write_joint_values(
            out,
            &[
                record.input.q_rad[joint_idx],
                record.input.qd_rad_s[joint_idx],
                record.input.q_des_rad[joint_idx],
                record.output.diag.e_rad[joint_idx],
                record.output.tau_nm[joint_idx],
                record.output.diag.hhat_nm[joint_idx],
                record.output.diag.eps_rad_s2[joint_idx],
            ],
        )?;
    }
    writeln!(out)
}

/// One row of the TDC-vs-TDCIM comparison.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ComparisonRow {
    /// Joint name.
    pub name: String,
    /// TDC's maximum tracking error (deg).
    pub tdc_max_deg: f64,
    /// TDCIM's maximum tracking error (deg).
    pub tdcim_max_deg: f64,
    /// `tdcim_max_deg / tdc_max_deg`.
    pub ratio: f64,
}

/// The Table III analogue of a scenario.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Comparison {
    /// Scenario name.
    pub scenario: String,
    /// Per joint.
    pub joints: Vec<ComparisonRow>,
}

/// Runs TDC and TDCIM with the scenario's gains.
pub fn compare(scenario: &Scenario) -> anyhow::Result<(Comparison, RunSummary, RunSummary)> {
    let tdc = run(scenario, ControllerKind::Tdc, None, &mut |_| {})?;
    let tdcim = run(scenario, ControllerKind::Tdcim, None, &mut |_| {})?;
    let joints = tdc
        .joints
        .iter()
        .zip(&tdcim.joints)
        .map(|(tdc_joint, tdcim_joint)| {
            let tdc_max_deg = tdc_joint.max_error_rad.to_degrees();
            let tdcim_max_deg = tdcim_joint.max_error_rad.to_degrees();
            ComparisonRow {
                name: tdc_joint.name.clone(),
                tdc_max_deg,
                tdcim_max_deg,
                ratio: tdcim_max_deg / tdc_max_deg,
            }
        })
        .collect();
    Ok((
        Comparison {
            scenario: scenario.name.clone(),
            joints,
        },
        tdc,
        tdcim,
    ))
}

/// The result of tuning `Mbar` for one controller.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct TuneReport {
    /// Scenario name.
    pub scenario: String,
    /// Controller tuned.
    pub controller: String,
    /// The optimum `Mbar`.
    pub mbar: Vec<f64>,
    /// Per-joint maximum error at the optimum (deg).
    pub max_error_deg: Vec<f64>,
    /// The scenario's own `Mbar` and its maximum errors (deg), for reference.
    pub scenario_mbar: Vec<f64>,
    /// Maximum errors with the scenario's `Mbar` (deg).
    pub scenario_max_error_deg: Vec<f64>,
    /// Per joint, the interval of `Mbar` (others at the optimum) where
    /// `|| I - M^-1 Mbar ||_2 < 1` over the trajectory's workspace.
    pub norm_stable_range: Vec<[f64; 2]>,
    /// Per joint, the smallest and largest candidate `Mbar` that ran without diverging.
    pub simulated_stable_range: Vec<[f64; 2]>,
    /// Worst-case norm at the optimum.
    pub worst_norm: f64,
    /// Offline runs made.
    pub n_runs: usize,
}

/// The joint-space box the trajectory visits, with a margin, as a grid for the stability check.
pub fn trajectory_grid(
    scenario: &Scenario,
    margin_rad: f64,
    points_per_joint: usize,
) -> WorkspaceGrid {
    let n_joints = scenario.n_joints();
    let mut lower_rad = vec![f64::INFINITY; n_joints];
    let mut upper_rad = vec![f64::NEG_INFINITY; n_joints];
    let mut sample = ReferenceSample::ZERO;
    let duration_s = scenario.duration.as_secs_f64();
    for sample_idx in 0..=200 {
        scenario
            .trajectory
            .sample(duration_s * sample_idx as f64 / 200.0, &mut sample);
        for joint_idx in 0..n_joints {
            lower_rad[joint_idx] = lower_rad[joint_idx].min(sample.q_rad[joint_idx]);
            upper_rad[joint_idx] = upper_rad[joint_idx].max(sample.q_rad[joint_idx]);
        }
    }
    for joint_idx in 0..n_joints {
        lower_rad[joint_idx] -= margin_rad;
        upper_rad[joint_idx] += margin_rad;
    }
    WorkspaceGrid {
        lower_rad,
        upper_rad,
        points_per_joint,
    }
}

/// Searches per-joint `Mbar` minimising the worst maximum tracking error, inside the region
/// where the stability condition holds; `progress` is told each run (done, expected total).
pub fn tune(
    scenario: &Scenario,
    kind: ControllerKind,
    progress: &mut dyn FnMut(usize, usize),
) -> anyhow::Result<TuneReport> {
    let n_joints = scenario.n_joints();
    let body = scenario
        .build_plant()
        .map_err(|error| anyhow::anyhow!("{error}"))?;
    let grid = trajectory_grid(scenario, 0.1, 25);
    let scenario_mbar = scenario.mbar(kind).to_vec();
    let baseline = run(scenario, kind, Some(&scenario_mbar), &mut |_| {})?;
    let mut n_runs = 1;
    const N_CANDIDATES: usize = 11;
    const N_REFINE: usize = 6;
    const N_PASSES: usize = 2;
    let expected_runs = 1 + N_PASSES * n_joints * (N_CANDIDATES + N_REFINE);
    progress(n_runs, expected_runs);

    let mut best_mbar = scenario_mbar.clone();
    let mut best_score = if baseline.diverged {
        f64::INFINITY
    } else {
        baseline.worst_error_rad()
    };
    let mut simulated_range = vec![[f64::INFINITY, 0.0]; n_joints];
    let mut norm_range = vec![[0.0, 0.0]; n_joints];
    let evaluate = |mbar: &[f64], n_runs: &mut usize| -> anyhow::Result<(f64, bool)> {
        let summary = run(scenario, kind, Some(mbar), &mut |_| {})?;
        *n_runs += 1;
        Ok((summary.worst_error_rad(), summary.diverged))
    };
    for _pass in 0..N_PASSES {
        for joint_idx in 0..n_joints {
            let interval = stability::stable_interval(body.body(), &best_mbar, joint_idx, &grid)
                .unwrap_or((best_mbar[joint_idx] * 0.05, best_mbar[joint_idx] * 2.0));
            // The condition is only sufficient and the interval's ends are marginal: search
            // strictly inside, from 2 % of the upper bound up to 98 % of it.
            let lower = interval.0.max(interval.1 * 0.02);
            let upper = interval.1 * 0.98;
            norm_range[joint_idx] = [interval.0, interval.1];
            let mut candidates = [0.0; N_CANDIDATES];
            let mut scores = [f64::INFINITY; N_CANDIDATES];
            for (candidate_idx, candidate) in candidates.iter_mut().enumerate() {
                let fraction = candidate_idx as f64 / (N_CANDIDATES - 1) as f64;
                *candidate = lower * (upper / lower).powf(fraction);
                let mut trial = best_mbar.clone();
                trial[joint_idx] = *candidate;
                let (score, diverged) = evaluate(&trial, &mut n_runs)?;
                progress(n_runs, expected_runs);
                if !diverged {
                    simulated_range[joint_idx][0] = simulated_range[joint_idx][0].min(*candidate);
                    simulated_range[joint_idx][1] = simulated_range[joint_idx][1].max(*candidate);
                    scores[candidate_idx] = score;
                }
            }
            let Some((best_idx, _)) = scores.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1))
            else {
                continue;
            };
            let mut bracket_low = candidates[best_idx.saturating_sub(1)];
            let mut bracket_high = candidates[(best_idx + 1).min(N_CANDIDATES - 1)];
            let mut local_best = (candidates[best_idx], scores[best_idx]);
            // Golden-section refinement in log space inside the bracket.
            for _ in 0..N_REFINE {
                let (log_low, log_high) = (bracket_low.ln(), bracket_high.ln());
                let probe_a = (log_high - 0.618 * (log_high - log_low)).exp();
                let probe_b = (log_low + 0.618 * (log_high - log_low)).exp();
                let probe = if (probe_a - local_best.0).abs() > (probe_b - local_best.0).abs() {
                    probe_a
                } else {
                    probe_b
                };
                let mut trial = best_mbar.clone();
                trial[joint_idx] = probe;
                let (score, diverged) = evaluate(&trial, &mut n_runs)?;
                progress(n_runs, expected_runs);
                if !diverged && score < local_best.1 {
                    if probe < local_best.0 {
                        bracket_high = local_best.0
                    } else {
                        bracket_low = local_best.0
                    }
                    local_best = (probe, score);
                } else if probe < local_best.0 {
                    bracket_low = probe;
                } else {
                    bracket_high = probe;
                }
            }
            if local_best.1 < best_score {
                best_score = local_best.1;
                best_mbar[joint_idx] = local_best.0;
            }
        }
    }
    let best = run(scenario, kind, Some(&best_mbar), &mut |_| {})?;
    n_runs += 1;
    progress(expected_runs, expected_runs);
    let worst_norm = stability::worst_case(body.body(), &best_mbar, &grid).worst_norm;
    Ok(TuneReport {
        scenario: scenario.name.clone(),
        controller: kind.name().to_string(),
        mbar: best_mbar,
        max_error_deg: best
            .joints
            .iter()
            .map(|joint| joint.max_error_rad.to_degrees())
            .collect(),
        scenario_mbar,
        scenario_max_error_deg: baseline
            .joints
            .iter()
            .map(|joint| joint.max_error_rad.to_degrees())
            .collect(),
        norm_stable_range: norm_range,
        simulated_stable_range: simulated_range,
        worst_norm,
        n_runs,
    })
}

/// The range of each joint's own inertia `M_jj(q)` over a workspace (what a daemon joint's
/// `inertia_kg_m2` holds), from `tdcim-plant-sim inertia`.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct InertiaReport {
    /// Scenario name.
    pub scenario: String,
    /// Joint names.
    pub joints: Vec<String>,
    /// The box evaluated, per joint `[lower, upper]` (rad).
    pub workspace_rad: Vec<[f64; 2]>,
    /// Whether the box is the trajectory's (with a 0.1 rad margin) or the given limits.
    pub over: String,
    /// Grid points evaluated.
    pub n_points: usize,
    /// Per joint, smallest and largest `M_jj` on the grid (kg m^2).
    pub inertia_kg_m2: Vec<[f64; 2]>,
    /// The same, rounded outward to 4 significant digits (min down, max up): the value to
    /// write into the daemon's configuration.
    pub config_inertia_kg_m2: Vec<[f64; 2]>,
    /// Per controller (`tdc`, `tdcim`): the scenario's Mbar, the decoupled worst norm of each
    /// joint over its range, and the coupled worst-case `|| I - M^-1 Mbar ||_2` over the grid.
    pub mbar_checks: Vec<MbarCheck>,
}

/// One controller's Mbar against the inertia (see [`InertiaReport`]).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct MbarCheck {
    /// `tdc` or `tdcim`.
    pub controller: String,
    /// The scenario's Mbar.
    pub mbar: Vec<f64>,
    /// Per joint, `max |1 - Mbar / M_jj|` over the range (the daemon's check; < 1 passes).
    pub diagonal_norm: Vec<f64>,
    /// Worst `|| I - M^-1 Mbar ||_2` of the full (coupled) inertia over the grid.
    pub coupled_norm: f64,
}

/// `value` rounded to 4 significant digits, down (`up == false`) or up.
fn round_outward(value: f64, up: bool) -> f64 {
    if !(value.is_finite() && value > 0.0) {
        return value;
    }
    let scale = 10f64.powi(3 - value.log10().floor() as i32);
    let scaled = value * scale;
    // Decimal text of the rounded value, so the result is the shortest float of that text.
    let rounded = if up { scaled.ceil() } else { scaled.floor() };
    format!("{}", rounded / scale).parse().unwrap_or(value)
}

/// The per-joint inertia ranges of the scenario's plant over the trajectory's workspace (0.1
/// rad margin) or, with `limits_rad`, over that box on every joint; a grid of
/// `points_per_joint` per joint.
pub fn inertia(
    scenario: &Scenario,
    limits_rad: Option<[f64; 2]>,
    points_per_joint: usize,
) -> anyhow::Result<InertiaReport> {
    use tdcim_control::stability::InertiaModel;
    let n_joints = scenario.n_joints();
    let plant = scenario
        .build_plant()
        .map_err(|error| anyhow::anyhow!("{error}"))?;
    let body = plant.body();
    let (grid, over) = match limits_rad {
        Some([lower, upper]) => {
            if !(lower.is_finite() && upper.is_finite() && lower <= upper) {
                anyhow::bail!("--limits [{lower}, {upper}] is invalid, expected finite min <= max");
            }
            (
                WorkspaceGrid {
                    lower_rad: vec![lower; n_joints],
                    upper_rad: vec![upper; n_joints],
                    points_per_joint,
                },
                format!("the box [{lower}, {upper}] rad on every joint"),
            )
        }
        None => (
            trajectory_grid(scenario, 0.1, points_per_joint),
            "the trajectory's workspace (0.1 rad margin)".to_string(),
        ),
    };
    let mut ranges = vec![[f64::INFINITY, f64::NEG_INFINITY]; n_joints];
    let mut mass = vec![0.0; n_joints * n_joints];
    let mut n_points = 0;
    grid.for_each(|q_rad| {
        body.mass_matrix(q_rad, &mut mass);
        n_points += 1;
        for (joint_idx, range) in ranges.iter_mut().enumerate() {
            let inertia = mass[joint_idx * n_joints + joint_idx];
            range[0] = range[0].min(inertia);
            range[1] = range[1].max(inertia);
        }
    });
    let config_ranges: Vec<[f64; 2]> = ranges
        .iter()
        .map(|&[min, max]| [round_outward(min, false), round_outward(max, true)])
        .collect();
    let mbar_checks = [ControllerKind::Tdc, ControllerKind::Tdcim]
        .into_iter()
        .map(|kind| {
            let mbar = scenario.mbar(kind).to_vec();
            MbarCheck {
                controller: kind.name().to_string(),
                diagonal_norm: mbar
                    .iter()
                    .zip(&config_ranges)
                    .map(|(mbar, range)| stability::diagonal_range_norm(*mbar, *range))
                    .collect(),
                coupled_norm: stability::worst_case(body, &mbar, &grid).worst_norm,
                mbar,
            }
        })
        .collect();
    Ok(InertiaReport {
        scenario: scenario.name.clone(),
        joints: scenario.joint_names.clone(),
        workspace_rad: grid
            .lower_rad
            .iter()
            .zip(&grid.upper_rad)
            .map(|(lower, upper)| [*lower, *upper])
            .collect(),
        over,
        n_points,
        inertia_kg_m2: ranges,
        config_inertia_kg_m2: config_ranges,
        mbar_checks,
    })
}
