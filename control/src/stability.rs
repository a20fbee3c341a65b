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
}
