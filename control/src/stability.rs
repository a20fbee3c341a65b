//! The TDC stability condition `|| I - M(q)^-1 Mbar ||_2 < 1`, evaluated over a grid of the
//! workspace, and the per-joint range of `Mbar` that keeps it. Start-up and tooling code: it
//! allocates (nalgebra dynamic matrices) and is never called from a control cycle.

use nalgebra::DMatrix;

/// A plant whose inertia matrix can be evaluated at a configuration.
pub trait InertiaModel {
    /// Number of joints.
    fn n_joints(&self) -> usize;
    /// Writes `M(q)` (row-major, `n_joints` x `n_joints`, kg m^2) into `mass_out`.
    fn mass_matrix(&self, q_rad: &[f64], mass_out: &mut [f64]);
}

/// A regular grid over joint space: `points_per_joint` values from `lower_rad` to `upper_rad`.
#[derive(Clone, Debug, PartialEq)]
pub struct WorkspaceGrid {
    /// Lower bound per joint (rad).
    pub lower_rad: Vec<f64>,
    /// Upper bound per joint (rad).
    pub upper_rad: Vec<f64>,
    /// Samples per joint (>= 1); a joint with equal bounds is sampled once.
    pub points_per_joint: usize,
}

impl WorkspaceGrid {
    /// Visits every grid point.
    pub fn for_each(&self, mut visit: impl FnMut(&[f64])) {
        let n_joints = self.lower_rad.len();
        let points = self.points_per_joint.max(1);
        let mut index = vec![0usize; n_joints];
        let mut q_rad = vec![0.0; n_joints];
        loop {
            for joint_idx in 0..n_joints {
                let (lower, upper) = (self.lower_rad[joint_idx], self.upper_rad[joint_idx]);
                q_rad[joint_idx] = if points == 1 || lower == upper {
                    lower
                } else {
                    lower + (upper - lower) * index[joint_idx] as f64 / (points - 1) as f64
                };
            }
            visit(&q_rad);
            let mut joint_idx = 0;
            loop {
                if joint_idx == n_joints {
                    return;
                }
                let last = if self.lower_rad[joint_idx] == self.upper_rad[joint_idx] {
                    0
                } else {
                    points - 1
                };
                if index[joint_idx] < last {
                    index[joint_idx] += 1;
                    break;
                }
                index[joint_idx] = 0;
                joint_idx += 1;
            }
        }
    }
}

/// The outcome of a stability check.
#[derive(Clone, Debug, PartialEq)]
pub struct StabilityReport {
    /// Largest `|| I - M^-1 Mbar ||_2` found (infinite where `M` was singular).
    pub worst_norm: f64,
    /// Where it was found.
    pub worst_q_rad: Vec<f64>,
    /// Grid points evaluated.
    pub n_points: usize,
}

impl StabilityReport {
    /// The sufficient condition holds everywhere on the grid.
    pub fn is_stable(&self) -> bool {
        self.worst_norm < 1.0
    }
}

/// `|| I - M(q)^-1 Mbar ||_2` at one configuration.
pub fn norm_at(model: &dyn InertiaModel, q_rad: &[f64], mbar: &[f64]) -> f64 {
    let n_joints = model.n_joints();
    let mut mass = vec![0.0; n_joints * n_joints];
    model.mass_matrix(q_rad, &mut mass);
    let mass = DMatrix::from_row_slice(n_joints, n_joints, &mass);
    let Some(mass_inverse) = mass.try_inverse() else {
        return f64::INFINITY;
    };
    let mbar = DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(&mbar[..n_joints]));
    let deviation = DMatrix::identity(n_joints, n_joints) - mass_inverse * mbar;
    deviation.singular_values().max()
}

/// Evaluates the condition over the grid and reports the worst case.
pub fn worst_case(model: &dyn InertiaModel, mbar: &[f64], grid: &WorkspaceGrid) -> StabilityReport {
    let mut report = StabilityReport {
        worst_norm: f64::NEG_INFINITY,
        worst_q_rad: Vec::new(),
        n_points: 0,
    };
    grid.for_each(|q_rad| {
        let norm = norm_at(model, q_rad, mbar);
        report.n_points += 1;
        if norm > report.worst_norm || norm.is_nan() {
            report.worst_norm = if norm.is_nan() { f64::INFINITY } else { norm };
            report.worst_q_rad = q_rad.to_vec();
        }
    });
    report
}

/// The interval of `Mbar[joint_idx]` (others fixed) over which the condition holds on the
/// whole grid, found by bisection from the given `mbar`, which must itself be stable.
/// Returns `None` if it is not.
pub fn stable_interval(
    model: &dyn InertiaModel,
    mbar: &[f64],
    joint_idx: usize,
    grid: &WorkspaceGrid,
) -> Option<(f64, f64)> {
    let stable_with = |value: f64| {
        let mut trial = mbar.to_vec();
        trial[joint_idx] = value;
        worst_case(model, &trial, grid).is_stable()
    };
    let start = mbar[joint_idx];
    if !(start > 0.0 && stable_with(start)) {
        return None;
    }
    // Upper bound: grow until unstable, then bisect.
    let (mut inside, mut outside) = (start, start * 2.0);
    let mut n_growths = 0;
    while stable_with(outside) {
        inside = outside;
        outside *= 2.0;
        n_growths += 1;
        if n_growths > 60 {
            return Some((0.0, f64::INFINITY));
        }
    }
    for _ in 0..40 {
        let mid = 0.5 * (inside + outside);
        if stable_with(mid) {
            inside = mid
        } else {
            outside = mid
        }
    }
    let upper = inside;
    // Lower bound: shrink toward zero.
    let (mut inside, mut outside) = (start, start * 0.5);
    let mut n_shrinks = 0;
    while stable_with(outside) {
        inside = outside;
        outside *= 0.5;
        n_shrinks += 1;
        if n_shrinks > 60 {
            return Some((0.0, upper));
        }
    }
    for _ in 0..40 {
        let mid = 0.5 * (inside + outside);
        if stable_with(mid) {
            inside = mid
        } else {
            outside = mid
        }
    }
    Some((inside, upper))
}

/// Why a joint's gains cannot give a stable error dynamics at the sample rate (see
/// [`check_rate_bounds`]). `Display` gives the number and the bound.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RateBoundError {
    /// `kd dt` is not in (0, 2): the discrete error dynamics has a pole on or outside the
    /// unit circle (no damping at 0, a growing alternation beyond 2).
    Kd {
        /// Joint index.
        joint_idx: usize,
        /// The gain (1/s).
        kd: f64,
        /// The rate (Hz).
        rate_hz: f64,
    },
    /// `kp dt^2` is not below `4 - 2 kd dt` (or `kp` is negative).
    Kp {
        /// Joint index.
        joint_idx: usize,
        /// The gain (1/s^2).
        kp: f64,
        /// The derivative gain (1/s).
        kd: f64,
        /// The rate (Hz).
        rate_hz: f64,
    },
}

impl RateBoundError {
    /// The joint the error is about.
    pub fn joint_idx(&self) -> usize {
        match *self {
            RateBoundError::Kd { joint_idx, .. } | RateBoundError::Kp { joint_idx, .. } => {
                joint_idx
            }
        }
    }

    /// The configuration field (`kd` or `kp`).
    pub fn field(&self) -> &'static str {
        match self {
            RateBoundError::Kd { .. } => "kd",
            RateBoundError::Kp { .. } => "kp",
        }
    }
}

impl core::fmt::Display for RateBoundError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        use crate::config::Compact;
        match *self {
            RateBoundError::Kd { kd, rate_hz, .. } => {
                let product = kd / rate_hz;
                let (kd, rate) = (Compact(kd), Compact(rate_hz));
                if product <= 0.0 {
                    write!(
                        f,
                        "kd {kd} with {rate} Hz: kd*dt = {} must be > 0 (without damping the \
                         error never decays and a stop never reaches rest)",
                        Compact(product)
                    )
                } else {
                    write!(
                        f,
                        "kd {kd} with {rate} Hz: kd*dt = {} exceeds 2.0 (the sampled error \
                         dynamics is unstable; bound kd < {})",
                        Compact(product),
                        Compact(2.0 * rate_hz)
                    )
                }
            }
            RateBoundError::Kp {
                kp, kd, rate_hz, ..
            } => {
                let dt = 1.0 / rate_hz;
                let bound = 4.0 - 2.0 * kd * dt;
                write!(
                    f,
                    "kp {} with {} Hz and kd {}: kp*dt^2 = {} exceeds 4 - 2*kd*dt = {} (the \
                     sampled error dynamics is unstable; bound kp < {})",
                    Compact(kp),
                    Compact(rate_hz),
                    Compact(kd),
                    Compact(kp * dt * dt),
                    Compact(bound),
                    Compact(bound / (dt * dt))
                )
            }
        }
    }
}

impl core::error::Error for RateBoundError {}

/// The gain bounds of the sampled closed loop (derivation in `docs/safety.md`): with the
/// inertia estimate exact, the error `e` of each joint under `u = qdd_des + kd e' + kp e`, the
/// plant integrating semi-implicitly over the period `dt` with the torque held, obeys
/// `x[k+1] = A x[k]`, `A = [[1 - kp dt^2, dt (1 - kd dt)], [-kp dt, 1 - kd dt]]` on
/// `x = (e, e')`, whose characteristic polynomial is `z^2 - (2 - kd dt - kp dt^2) z + (1 - kd
/// dt)`. Jury's conditions for both roots inside the unit circle: `0 < kd dt < 2`, `kp dt^2 >
/// 0`, `kp dt^2 < 4 - 2 kd dt`. `kp = 0` is accepted (a pole at 1: the error stops, at rest,
/// without returning); every other violation is refused.
pub fn check_rate_bounds(config: &crate::ControllerConfig) -> Result<(), RateBoundError> {
    let period_s = config.nominal_period.0 as f64 * 1e-9;
    let rate_hz = 1.0 / period_s;
    for (joint_idx, joint) in config.joints[..config.n_joints.min(crate::MAX_JOINTS)]
        .iter()
        .enumerate()
    {
        let kd_dt = joint.kd * period_s;
        // Written so that NaN fails too.
        if !(kd_dt > 0.0 && kd_dt < 2.0) {
            return Err(RateBoundError::Kd {
                joint_idx,
                kd: joint.kd,
                rate_hz,
            });
        }
        let kp_dt2 = joint.kp * period_s * period_s;
        if !(kp_dt2 >= 0.0 && kp_dt2 < 4.0 - 2.0 * kd_dt) {
            return Err(RateBoundError::Kp {
                joint_idx,
                kp: joint.kp,
                kd: joint.kd,
                rate_hz,
            });
        }
    }
    Ok(())
}

/// A decoupled (diagonal) plant of which only the range of each joint's inertia over the
/// workspace is known (a datasheet's rotor inertia times gear ratio squared plus the links, or
/// `tdcim-plant-sim inertia`): joint `j` sees `M_jj = min_j + q_j (max_j - min_j)` for
/// `q_j` in `[0, 1]` ([`DiagonalInertiaRange::grid`] spans exactly that), no coupling.
#[derive(Clone, Debug, PartialEq)]
pub struct DiagonalInertiaRange {
    /// `[min, max]` per joint, kg m^2.
    pub ranges_kg_m2: Vec<[f64; 2]>,
}

impl DiagonalInertiaRange {
    /// The grid over the ranges' parameter (`q_j` from 0, the smallest inertia, to 1, the
    /// largest), `points_per_joint` samples each.
    pub fn grid(&self, points_per_joint: usize) -> WorkspaceGrid {
        let n_joints = self.ranges_kg_m2.len();
        WorkspaceGrid {
            lower_rad: vec![0.0; n_joints],
            upper_rad: vec![1.0; n_joints],
            points_per_joint,
        }
    }
}

impl InertiaModel for DiagonalInertiaRange {
    fn n_joints(&self) -> usize {
        self.ranges_kg_m2.len()
    }

    fn mass_matrix(&self, q_rad: &[f64], mass_out: &mut [f64]) {
        let n_joints = self.ranges_kg_m2.len();
        mass_out.fill(0.0);
        for (joint_idx, [min, max]) in self.ranges_kg_m2.iter().copied().enumerate() {
            let fraction = q_rad.get(joint_idx).copied().unwrap_or(0.0);
            if let Some(entry) = mass_out.get_mut(joint_idx * n_joints + joint_idx) {
                *entry = min + fraction * (max - min);
            }
        }
    }
}

/// `max over M in [min, max] of |1 - Mbar / M|`, the worst `|| I - M^-1 Mbar ||_2` of one
/// decoupled joint whose inertia lies anywhere in the range (closed form: `1 - Mbar / M` is
/// monotone in `M`, so the worst case is at an end). `< 1` iff `0 < Mbar < 2 min`. NaN in,
/// infinity out.
pub fn diagonal_range_norm(mbar: f64, range_kg_m2: [f64; 2]) -> f64 {
    let [min, max] = range_kg_m2;
    let norm = (1.0 - mbar / min).abs().max((1.0 - mbar / max).abs());
    if norm.is_nan() { f64::INFINITY } else { norm }
}

/// A joint's `Mbar` breaks `|| I - M^-1 Mbar ||_2 < 1` for some inertia in its configured
/// range (see [`check_inertia_ranges`]). `Display` gives the number, the norm and the bound.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InertiaBoundError {
    /// Joint index.
    pub joint_idx: usize,
    /// The joint's `Mbar` (kg m^2).
    pub mbar: f64,
    /// The joint's inertia range `[min, max]` (kg m^2).
    pub range_kg_m2: [f64; 2],
    /// The worst norm over the range.
    pub norm: f64,
}

impl core::fmt::Display for InertiaBoundError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let [min, max] = self.range_kg_m2;
        write!(
            f,
            "mbar {} with inertia_kg_m2 [{min}, {max}]: || I - M^-1 Mbar ||_2 = {:.4} is not \
             below 1 (the time-delay estimate is not stable for every inertia in the range; \
             bound 0 < mbar < {} = 2 x the smallest inertia)",
            crate::config::Compact(self.mbar),
            self.norm,
            2.0 * min
        )
    }
}

impl core::error::Error for InertiaBoundError {}

/// The TDC condition `|| I - M^-1 Mbar ||_2 < 1` for a decoupled plant with per-joint inertia
/// ranges (`ranges[j]`, `None`: the joint is not checked): every joint's
/// [`diagonal_range_norm`] must be below 1, i.e. `0 < Mbar_j < 2 min_j`. PD has no delay
/// estimate and is not checked. Coupling (off-diagonal inertia) is outside this model: it is
/// what [`worst_case`] over a full [`InertiaModel`] checks (`tdcim-plant-sim tune`).
pub fn check_inertia_ranges(
    config: &crate::ControllerConfig,
    ranges_kg_m2: &[Option<[f64; 2]>],
) -> Result<(), InertiaBoundError> {
    if config.kind == crate::ControllerKind::Pd {
        return Ok(());
    }
    let n_joints = config.n_joints.min(crate::MAX_JOINTS);
    for (joint_idx, (joint, range)) in config.joints[..n_joints]
        .iter()
        .zip(ranges_kg_m2)
        .enumerate()
    {
        let Some(range) = *range else { continue };
        let norm = diagonal_range_norm(joint.mbar, range);
        // Never NaN (`diagonal_range_norm` maps it to infinity).
        if norm >= 1.0 {
            return Err(InertiaBoundError {
                joint_idx,
                mbar: joint.mbar,
                range_kg_m2: range,
                norm,
            });
        }
    }
    Ok(())
}

/// Inertias tried per joint range by [`check_closed_loop`] (geometric, both ends included).
pub const CLOSED_LOOP_SAMPLES: usize = 9;
/// The error left at the end of [`check_closed_loop`]'s run, as a fraction of its start.
pub const CLOSED_LOOP_RESIDUAL: f64 = 0.01;
/// The error [`check_closed_loop`] starts from, rad.
const CLOSED_LOOP_INITIAL_ERROR_RAD: f64 = 1e-3;

/// The gains and `Mbar` of a joint, together, do not bring the linear closed loop back to rest
/// for some inertia in the joint's range (see [`check_closed_loop`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClosedLoopError {
    /// Joint index.
    pub joint_idx: usize,
    /// The joint's `Mbar`, `kd`, `kp`.
    pub mbar: f64,
    /// Derivative gain (1/s).
    pub kd: f64,
    /// Proportional gain (1/s^2).
    pub kp: f64,
    /// The joint's inertia range (kg m^2).
    pub range_kg_m2: [f64; 2],
    /// The inertia in the range where the loop failed (kg m^2).
    pub inertia_kg_m2: f64,
    /// Largest `|e|` over the run's last tenth, as a fraction of the initial error (infinite
    /// when the run diverged).
    pub residual: f64,
    /// How long the run lasted (s).
    pub duration_s: f64,
    /// Periods of actuation delay the run modelled.
    pub actuation_delay_cycles: u8,
}

impl core::fmt::Display for ClosedLoopError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        use crate::config::Compact;
        let [min, max] = self.range_kg_m2;
        let left = if self.residual.is_finite() {
            format!(
                "keeps {:.1} % of a 1 mrad error after {:.2} s",
                100.0 * self.residual,
                self.duration_s
            )
        } else {
            format!(
                "diverges from a 1 mrad error within {:.2} s",
                self.duration_s
            )
        };
        write!(
            f,
            "mbar {} with kd {}, kp {} and inertia_kg_m2 [{min}, {max}]: on an inertia of {} \
             kg m^2 the closed loop ({} period(s) of actuation delay, no torque limit) {left}, \
             where at most {} % may remain (the gains and Mbar are not stable together for \
             every inertia in the range)",
            Compact(self.mbar),
            Compact(self.kd),
            Compact(self.kp),
            Compact(self.inertia_kg_m2),
            self.actuation_delay_cycles,
            100.0 * CLOSED_LOOP_RESIDUAL
        )
    }
}

impl core::error::Error for ClosedLoopError {}

/// What [`check_plant_bounds`] refused.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PlantBoundError {
    /// The delay estimate's norm over the inertia range ([`check_inertia_ranges`]).
    Inertia(InertiaBoundError),
    /// The closed loop over the inertia range ([`check_closed_loop`]).
    ClosedLoop(ClosedLoopError),
}

impl PlantBoundError {
    /// The joint refused.
    pub fn joint_idx(&self) -> usize {
        match self {
            PlantBoundError::Inertia(error) => error.joint_idx,
            PlantBoundError::ClosedLoop(error) => error.joint_idx,
        }
    }
}

impl core::fmt::Display for PlantBoundError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            PlantBoundError::Inertia(error) => error.fmt(f),
            PlantBoundError::ClosedLoop(error) => error.fmt(f),
        }
    }
}

impl core::error::Error for PlantBoundError {}

/// Everything known about the plant, checked against `config`: [`check_inertia_ranges`],
/// then [`check_closed_loop`]. Call after [`check_rate_bounds`].
pub fn check_plant_bounds(
    config: &crate::ControllerConfig,
    ranges_kg_m2: &[Option<[f64; 2]>],
) -> Result<(), PlantBoundError> {
    check_inertia_ranges(config, ranges_kg_m2).map_err(PlantBoundError::Inertia)?;
    check_closed_loop(config, ranges_kg_m2).map_err(PlantBoundError::ClosedLoop)
}

/// The slowest time constant of the desired error dynamics `s^2 + kd s + kp` (s).
fn design_time_constant_s(kd: f64, kp: f64) -> f64 {
    let discriminant = kd * kd - 4.0 * kp;
    if discriminant >= 0.0 {
        // Both roots real: the slow one is (kd - sqrt(kd^2 - 4 kp)) / 2 = 2 kp / (kd + sqrt).
        (kd + discriminant.sqrt()) / (2.0 * kp)
    } else {
        2.0 / kd
    }
}

/// The closed loop of `config` as it will run, on a pure inertia anywhere in each joint's
/// range: the controller itself (its law, `Mbar`, gains, estimator, `actuation_delay_cycles`)
/// with the torque limit lifted (the linear loop), on decoupled rigid joints with the torque
/// held over the period and applied `actuation_delay_cycles` periods late, from a 1 mrad
/// error at rest on a held reference. For [`CLOSED_LOOP_SAMPLES`] inertias of each range the
/// error must have fallen below [`CLOSED_LOOP_RESIDUAL`] of its start over the run's last
/// tenth; the run lasts 20 time constants of the desired dynamics (at least 10 s, at most
/// 60 s: slow but stable sets pass, as a stop must come to rest anyway). This catches what the rate bounds (derived for `Mbar` = the inertia) and the
/// delay-estimate norm (which says nothing about the gains) cannot see together: a set that
/// passes both and still never comes to rest. Joints without a range, or with `kp = 0` (no
/// return to the reference by design), are not run. Call it after
/// [`check_rate_bounds`] and [`check_inertia_ranges`]. It allocates nothing but is not for a
/// control cycle: up to `CLOSED_LOOP_SAMPLES x 60 s` of steps.
pub fn check_closed_loop(
    config: &crate::ControllerConfig,
    ranges_kg_m2: &[Option<[f64; 2]>],
) -> Result<(), ClosedLoopError> {
    let n_joints = config.n_joints.min(crate::MAX_JOINTS);
    if config.nominal_period.0 == 0 {
        return Ok(());
    }
    for joint_idx in 0..n_joints {
        let Some(range) = ranges_kg_m2.get(joint_idx).copied().flatten() else {
            continue;
        };
        let joint = config.joints[joint_idx];
        if !(joint.kp > 0.0 && joint.kd > 0.0 && range[0] > 0.0 && range[1] >= range[0]) {
            continue;
        }
        // Each joint alone: the controller repeats its previous torques for every joint when
        // one joint's is not finite, so a diverging joint would freeze the others.
        let mut single = *config;
        single.n_joints = 1;
        single.joints[0] = crate::JointGains {
            torque_limit_nm: f64::INFINITY,
            ..joint
        };
        let duration_s = (20.0 * design_time_constant_s(joint.kd, joint.kp)).clamp(10.0, 60.0);
        for sample_idx in 0..CLOSED_LOOP_SAMPLES {
            let fraction = sample_idx as f64 / (CLOSED_LOOP_SAMPLES - 1) as f64;
            let inertia_kg_m2 = range[0] * (range[1] / range[0]).powf(fraction);
            let residual = residual_after(&single, inertia_kg_m2, duration_s);
            // NaN (diverged, or a configuration the controller refuses) fails too.
            if residual.is_nan() || residual > CLOSED_LOOP_RESIDUAL {
                return Err(ClosedLoopError {
                    joint_idx,
                    mbar: joint.mbar,
                    kd: joint.kd,
                    kp: joint.kp,
                    range_kg_m2: range,
                    inertia_kg_m2,
                    residual: if residual.is_finite() {
                        residual
                    } else {
                        f64::INFINITY
                    },
                    duration_s,
                    actuation_delay_cycles: config.actuation_delay_cycles,
                });
            }
        }
    }
    Ok(())
}

/// The largest `|e|` over the last tenth of `duration_s`, as a fraction of the initial
/// error, of `single` (one joint) on a pure inertia (see [`check_closed_loop`]); NaN when the
/// controller refuses the configuration or the run diverged.
fn residual_after(single: &crate::ControllerConfig, inertia_kg_m2: f64, duration_s: f64) -> f64 {
    use crate::{Controller, MAX_ACTUATION_DELAY_CYCLES, Nanos, StepInput, StepOutput};
    let Ok(mut controller) = Controller::new(*single) else {
        return f64::NAN;
    };
    let period_s = single.nominal_period.0 as f64 * 1e-9;
    let n_steps = (duration_s / period_s).ceil() as usize;
    let tail_start = n_steps - n_steps / 10;
    let delay = usize::from(
        single
            .actuation_delay_cycles
            .min(MAX_ACTUATION_DELAY_CYCLES),
    );
    let mut input = StepInput::ZERO;
    let mut output = StepOutput::ZERO;
    input.dt = single.nominal_period;
    let mut q_rad = -CLOSED_LOOP_INITIAL_ERROR_RAD;
    let mut qd_rad_s = 0.0;
    // Commanded torques of the last `delay` + 1 steps, oldest first.
    let mut pending_nm = [0.0; MAX_ACTUATION_DELAY_CYCLES as usize + 1];
    let mut tail_max_rad: f64 = 0.0;
    for step_idx in 0..n_steps {
        input.now = Nanos(single.nominal_period.0.saturating_mul(step_idx as u64 + 1));
        input.q_rad[0] = q_rad;
        input.qd_rad_s[0] = qd_rad_s;
        let _ = controller.step(&input, &mut output);
        pending_nm.copy_within(1..=delay, 0);
        pending_nm[delay] = output.tau_nm[0];
        let accel = pending_nm[0] / inertia_kg_m2;
        q_rad += qd_rad_s * period_s + 0.5 * accel * period_s * period_s;
        qd_rad_s += accel * period_s;
        if !q_rad.is_finite() {
            return f64::NAN;
        }
        if step_idx >= tail_start {
            tail_max_rad = tail_max_rad.max(q_rad.abs());
        }
    }
    tail_max_rad / CLOSED_LOOP_INITIAL_ERROR_RAD
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A diagonal plant with constant inertias.
    struct Diagonal(Vec<f64>);

    impl InertiaModel for Diagonal {
        fn n_joints(&self) -> usize {
            self.0.len()
        }
        fn mass_matrix(&self, _q_rad: &[f64], mass_out: &mut [f64]) {
            let n_joints = self.0.len();
            mass_out.fill(0.0);
            for joint_idx in 0..n_joints {
                mass_out[joint_idx * n_joints + joint_idx] = self.0[joint_idx];
            }
        }
    }

    fn grid(n_joints: usize) -> WorkspaceGrid {
        WorkspaceGrid {
            lower_rad: vec![-1.0; n_joints],
            upper_rad: vec![1.0; n_joints],
            points_per_joint: 3,
        }
    }

    #[test]
    fn scalar_condition_is_zero_to_twice_the_inertia() {
        let plant = Diagonal(vec![1.0]);
        let interval = stable_interval(&plant, &[0.5], 0, &grid(1)).expect("0.5 is stable");
        assert!(interval.0 < 1e-6, "lower bound {}", interval.0);
        assert!(
            (interval.1 - 2.0).abs() < 1e-6,
            "upper bound {}",
            interval.1
        );
    }

    #[test]
    fn exact_inertia_gives_zero_norm() {
        let plant = Diagonal(vec![0.3, 0.03]);
        let report = worst_case(&plant, &[0.3, 0.03], &grid(2));
        assert!(report.worst_norm < 1e-12);
        assert_eq!(report.n_points, 9);
        assert!(!worst_case(&plant, &[0.7, 0.03], &grid(2)).is_stable());
    }

    /// The closed form the daemon applies agrees with the general grid check over the same
    /// decoupled model, and its bound is exactly `2 min`.
    #[test]
    fn diagonal_range_closed_form_agrees_with_the_grid_check() {
        let ranges = [[0.2477, 0.3877], [0.031, 0.031], [0.5, 4.0]];
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..300 {
            let mbar: Vec<f64> = ranges.iter().map(|[_, max]| next() * 2.5 * max).collect();
            let model = DiagonalInertiaRange {
                ranges_kg_m2: ranges.to_vec(),
            };
            let report = worst_case(&model, &mbar, &model.grid(5));
            let closed = ranges
                .iter()
                .zip(&mbar)
                .map(|(range, mbar)| diagonal_range_norm(*mbar, *range))
                .fold(0.0, f64::max);
            assert!(
                (report.worst_norm - closed).abs() <= 1e-12 * closed.max(1.0),
                "mbar {mbar:?}: grid {} closed form {closed}",
                report.worst_norm
            );
        }
        for [min, max] in ranges {
            assert!(diagonal_range_norm(2.0 * min * (1.0 - 1e-12), [min, max]) < 1.0);
            assert!(diagonal_range_norm(2.0 * min, [min, max]) >= 1.0);
            assert!(diagonal_range_norm(1e-3 * min, [min, max]) < 1.0);
            assert_eq!(diagonal_range_norm(f64::NAN, [min, max]), f64::INFINITY);
        }
    }

    #[test]
    fn inertia_ranges_refuse_with_the_number_the_norm_and_the_bound() {
        let mut config = crate::ControllerConfig::new(crate::ControllerKind::Tdc, &[0.1, 0.07]);
        let ranges = [Some([0.2477, 0.3877]), Some([0.031, 0.031])];
        let error = check_inertia_ranges(&config, &ranges).expect_err("0.07 is beyond 2 x 0.031");
        assert_eq!(error.joint_idx, 1);
        assert_eq!(
            error.to_string(),
            "mbar 0.07 with inertia_kg_m2 [0.031, 0.031]: || I - M^-1 Mbar ||_2 = 1.2581 is not \
             below 1 (the time-delay estimate is not stable for every inertia in the range; \
             bound 0 < mbar < 0.062 = 2 x the smallest inertia)"
        );
        // A joint without a range is not checked; PD has no delay estimate.
        assert_eq!(check_inertia_ranges(&config, &[ranges[0], None]), Ok(()));
        config.kind = crate::ControllerKind::Pd;
        assert_eq!(check_inertia_ranges(&config, &ranges), Ok(()));
    }

    fn paper(kind: crate::ControllerKind, mbar: [f64; 2], delay: u8) -> crate::ControllerConfig {
        let mut config = crate::ControllerConfig::new(kind, &mbar);
        config.actuation_delay_cycles = delay;
        for joint in &mut config.joints[..2] {
            joint.kd = 20.0;
            joint.kp = 100.0;
        }
        config
    }

    /// The shipped configurations' ranges (daemon/config/paper-scara*.toml).
    const PAPER_RANGES: [Option<[f64; 2]>; 2] = [Some([0.2616, 0.3878]), Some([0.031, 0.031])];

    #[test]
    fn the_paper_gains_settle_on_every_inertia_of_the_range_with_and_without_delay() {
        use crate::ControllerKind::{Pd, Tdc, Tdcim};
        for delay in [0, 1] {
            for (kind, mbar) in [
                (Tdc, [0.1, 0.025]),
                (Tdcim, [0.03, 0.0058]),
                (Pd, [0.3, 0.031]),
            ] {
                let config = paper(kind, mbar, delay);
                assert_eq!(
                    check_closed_loop(&config, &PAPER_RANGES),
                    Ok(()),
                    "{kind:?} delay {delay}"
                );
            }
        }
    }

    #[test]
    fn sets_that_pass_both_bounds_but_never_settle_are_refused() {
        use crate::ControllerKind::{Tdc, Tdcim};
        // Found by tests/tests/set_params_props.rs: each passes check_rate_bounds and
        // check_inertia_ranges, and the real controller on the elbow never comes to rest.
        let mut high_kp = paper(Tdc, [0.1, 0.0058], 0);
        high_kp.joints[1].kp = 1e5;
        let mut high_kd = paper(Tdc, [0.1, 0.05], 0);
        high_kd.joints[1].kd = 1000.0;
        let heavy_tdcim = paper(Tdcim, [0.03, 0.05], 0);
        for config in [high_kp, high_kd, heavy_tdcim] {
            assert_eq!(check_rate_bounds(&config), Ok(()));
            assert_eq!(check_inertia_ranges(&config, &PAPER_RANGES), Ok(()));
            let error = check_closed_loop(&config, &PAPER_RANGES).expect_err("never settles");
            assert_eq!(error.joint_idx, 1, "{error}");
            assert_eq!(error.inertia_kg_m2, 0.031);
        }
        // The message: the numbers, the inertia, what remains, the bound.
        let error = check_closed_loop(&heavy_tdcim, &PAPER_RANGES).expect_err("never settles");
        let text = error.to_string();
        assert!(
            text.starts_with(
                "mbar 0.05 with kd 20, kp 100 and inertia_kg_m2 [0.031, 0.031]: on an inertia \
                 of 0.031 kg m^2 the closed loop (0 period(s) of actuation delay, no torque \
                 limit) "
            ),
            "{text}"
        );
        assert!(
            text.ends_with(
                "diverges from a 1 mrad error within 10.00 s, where at most 1 % may remain (the \
                 gains and Mbar are not stable together for every inertia in the range)"
            ),
            "{text}"
        );
        let mut slow = paper(Tdc, [0.1, 0.0058], 0);
        slow.joints[1].kp = 1e5;
        let text = check_closed_loop(&slow, &PAPER_RANGES)
            .expect_err("never settles")
            .to_string();
        assert!(text.contains(" within 10.00 s, where"), "{text}");
        // A pure inertia with one period of actuation delay (CAN): TDCIM paired with it
        // settles on the rigid joints of docs/can.md.
        let rigid: [Option<[f64; 2]>; 2] = [Some([0.1, 0.1]), Some([0.03, 0.03])];
        assert_eq!(
            check_closed_loop(&paper(Tdcim, [0.03, 0.0058], 1), &rigid),
            Ok(())
        );
    }

    #[test]
    fn joints_without_a_range_or_without_kp_are_not_run() {
        let mut config = paper(crate::ControllerKind::Tdc, [0.1, 0.0058], 0);
        config.joints[1].kp = 1e5;
        assert_eq!(check_closed_loop(&config, &[PAPER_RANGES[0], None]), Ok(()));
        config.joints[1].kp = 0.0;
        assert_eq!(check_closed_loop(&config, &PAPER_RANGES), Ok(()));
    }
}
