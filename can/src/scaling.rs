//! Unit scaling between drive units (encoder increments, ‰ of rated torque) and joint
//! units (rad, rad/s, Nm). Conversions into drive units saturate at the integer range
//! and reject non-finite input, so a NaN never reaches the wire.
//!
//! Convention: the drive's position and velocity are measured at the motor, before the
//! gearbox, and its torque is the motor torque that `0x6076` (rated torque, mNm) refers
//! to. Joint quantities are after the gearbox: `θ_joint = θ_motor / gear_ratio`,
//! `τ_joint = τ_motor · gear_ratio` (gearbox losses ignored). With `gear_ratio = 1`
//! both sides coincide.

use core::f64::consts::TAU;
use core::fmt;

/// Why a scaling configuration or a conversion was rejected.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ScalingError {
    /// The input was NaN or infinite.
    NotFinite,
    /// Encoder counts per motor revolution must be positive.
    ZeroCountsPerRev,
    /// The gear ratio must be finite and positive.
    InvalidGearRatio,
    /// The rated torque must be positive.
    ZeroRatedTorque,
}

impl fmt::Display for ScalingError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            ScalingError::NotFinite => "value is NaN or infinite",
            ScalingError::ZeroCountsPerRev => "encoder counts per motor revolution must be > 0",
            ScalingError::InvalidGearRatio => "gear ratio must be finite and > 0",
            ScalingError::ZeroRatedTorque => "rated torque must be > 0 mNm",
        })
    }
}

impl std::error::Error for ScalingError {}

/// Scaling of one axis, validated at construction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AxisScaling {
    counts_per_motor_rev: u32,
    gear_ratio: f64,
    rated_torque_mnm: u32,
}

impl AxisScaling {
    /// Validates and builds the scaling.
    ///
    /// `gear_ratio` is motor revolutions per joint revolution; `rated_torque_mnm` is the
    /// drive's `0x6076`.
    pub fn new(
        counts_per_motor_rev: u32,
        gear_ratio: f64,
        rated_torque_mnm: u32,
    ) -> Result<Self, ScalingError> {
        if counts_per_motor_rev == 0 {
            return Err(ScalingError::ZeroCountsPerRev);
        }
        if !gear_ratio.is_finite() || gear_ratio <= 0.0 {
            return Err(ScalingError::InvalidGearRatio);
        }
        if rated_torque_mnm == 0 {
            return Err(ScalingError::ZeroRatedTorque);
        }
        Ok(Self {
            counts_per_motor_rev,
            gear_ratio,
            rated_torque_mnm,
        })
    }

    /// Encoder increments per motor revolution.
    pub fn counts_per_motor_rev(&self) -> u32 {
        self.counts_per_motor_rev
    }
    /// Motor revolutions per joint revolution.
    pub fn gear_ratio(&self) -> f64 {
        self.gear_ratio
    }
    /// Rated motor torque `0x6076`, mNm.
    pub fn rated_torque_mnm(&self) -> u32 {
        self.rated_torque_mnm
    }

    /// The same scaling with another rated torque (e.g. read back from the drive).
    pub fn with_rated_torque_mnm(&self, rated_torque_mnm: u32) -> Result<Self, ScalingError> {
        Self::new(self.counts_per_motor_rev, self.gear_ratio, rated_torque_mnm)
    }

    fn counts_per_joint_rad(&self) -> f64 {
        f64::from(self.counts_per_motor_rev) * self.gear_ratio / TAU
    }

    /// Joint position from encoder increments: `inc · 2π / (counts_per_rev · gear)`.
    pub fn position_rad(&self, counts: i32) -> f64 {
        f64::from(counts) / self.counts_per_joint_rad()
    }

    /// Joint velocity from increments per second.
    pub fn velocity_rad_s(&self, counts_per_s: i32) -> f64 {
        f64::from(counts_per_s) / self.counts_per_joint_rad()
    }

    /// Encoder increments from a joint position, rounded and saturated to i32.
    pub fn position_counts(&self, position_rad: f64) -> Result<i32, ScalingError> {
        saturating_i32(position_rad * self.counts_per_joint_rad())
    }

    /// Increments per second from a joint velocity, rounded and saturated to i32.
    pub fn velocity_counts_per_s(&self, velocity_rad_s: f64) -> Result<i32, ScalingError> {
        saturating_i32(velocity_rad_s * self.counts_per_joint_rad())
    }

    /// Motor torque from ‰ of rated torque: `T = v · rated_mNm · 1e−6`.
    pub fn motor_torque_nm(&self, torque_permille: i16) -> f64 {
        f64::from(torque_permille) * f64::from(self.rated_torque_mnm) * 1e-6
    }

    /// ‰ of rated torque from a motor torque, rounded and saturated to i16.
    /// NaN and ±∞ are rejected: both only arise from a bug upstream.
    pub fn motor_torque_permille(&self, motor_torque_nm: f64) -> Result<i16, ScalingError> {
        saturating_i16(motor_torque_nm * 1e6 / f64::from(self.rated_torque_mnm))
    }

    /// Joint torque from ‰ of rated (motor) torque.
    pub fn joint_torque_nm(&self, torque_permille: i16) -> f64 {
        self.motor_torque_nm(torque_permille) * self.gear_ratio
    }

    /// ‰ of rated (motor) torque from a joint torque; saturating, non-finite rejected.
    pub fn joint_torque_permille(&self, joint_torque_nm: f64) -> Result<i16, ScalingError> {
        if !joint_torque_nm.is_finite() {
            return Err(ScalingError::NotFinite);
        }
        self.motor_torque_permille(joint_torque_nm / self.gear_ratio)
    }
}

fn saturating_i32(value: f64) -> Result<i32, ScalingError> {
    if !value.is_finite() {
        return Err(ScalingError::NotFinite);
    }
    // `as` saturates for finite values out of range.
    Ok(value.round() as i32)
}

fn saturating_i16(value: f64) -> Result<i16, ScalingError> {
    if !value.is_finite() {
        return Err(ScalingError::NotFinite);
    }
    Ok(value.round() as i16)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reference_torque_vector() {
        // §3.1: 1.5 Nm at rated 3000 mNm → 500.
        let scaling = AxisScaling::new(4096, 1.0, 3000).unwrap();
        assert_eq!(scaling.motor_torque_permille(1.5), Ok(500));
        assert_eq!(scaling.joint_torque_permille(1.5), Ok(500));
        assert_eq!(scaling.motor_torque_nm(500), 1.5);
        assert_eq!(scaling.motor_torque_permille(-1.5), Ok(-500));
    }

    #[test]
    fn gear_ratio_applies_to_joint_torque_and_position() {
        let scaling = AxisScaling::new(4096, 100.0, 3000).unwrap();
        // 150 Nm at the joint = 1.5 Nm at the motor.
        assert_eq!(scaling.joint_torque_permille(150.0), Ok(500));
        assert!((scaling.joint_torque_nm(500) - 150.0).abs() < 1e-9);
        // One joint revolution = 100 motor revolutions = 409600 counts.
        assert_eq!(scaling.position_counts(TAU), Ok(409_600));
        assert!((scaling.position_rad(409_600) - TAU).abs() < 1e-12);
        assert!((scaling.velocity_rad_s(-204_800) + TAU / 2.0).abs() < 1e-12);
        assert_eq!(scaling.velocity_counts_per_s(TAU / 2.0), Ok(204_800));
    }

    #[test]
    fn conversions_saturate_and_reject_non_finite() {
        let scaling = AxisScaling::new(4096, 1.0, 1000).unwrap();
        assert_eq!(scaling.motor_torque_permille(1e9), Ok(i16::MAX));
        assert_eq!(scaling.motor_torque_permille(-1e9), Ok(i16::MIN));
        assert_eq!(
            scaling.joint_torque_permille(f64::NAN),
            Err(ScalingError::NotFinite)
        );
        assert_eq!(
            scaling.motor_torque_permille(f64::NAN),
            Err(ScalingError::NotFinite)
        );
        assert_eq!(
            scaling.joint_torque_permille(f64::INFINITY),
            Err(ScalingError::NotFinite)
        );
        assert_eq!(scaling.position_counts(1e300), Ok(i32::MAX));
        assert_eq!(scaling.position_counts(-1e300), Ok(i32::MIN));
        assert_eq!(
            scaling.velocity_counts_per_s(f64::NAN),
            Err(ScalingError::NotFinite)
        );
    }

    #[test]
    fn round_trips_are_within_one_quantum() {
        let scaling = AxisScaling::new(16_384, 9.0, 2500).unwrap();
        for step in -100..=100 {
            let torque_nm = f64::from(step) * 0.37;
            let permille = scaling.joint_torque_permille(torque_nm).unwrap();
            let quantum_nm = 2500e-6 * 9.0;
            assert!(
                (scaling.joint_torque_nm(permille) - torque_nm).abs() <= quantum_nm / 2.0 + 1e-12
            );
            let position_rad = f64::from(step) * 0.123;
            let counts = scaling.position_counts(position_rad).unwrap();
            assert_eq!(
                scaling.position_counts(scaling.position_rad(counts)),
                Ok(counts)
            );
        }
    }

    #[test]
    fn invalid_configurations_are_rejected() {
        assert_eq!(
            AxisScaling::new(0, 1.0, 1),
            Err(ScalingError::ZeroCountsPerRev)
        );
        assert_eq!(
            AxisScaling::new(1, 0.0, 1),
            Err(ScalingError::InvalidGearRatio)
        );
        assert_eq!(
            AxisScaling::new(1, f64::NAN, 1),
            Err(ScalingError::InvalidGearRatio)
        );
        assert_eq!(
            AxisScaling::new(1, -2.0, 1),
            Err(ScalingError::InvalidGearRatio)
        );
        assert_eq!(
            AxisScaling::new(1, 1.0, 0),
            Err(ScalingError::ZeroRatedTorque)
        );
        assert_eq!(
            ScalingError::NotFinite.to_string(),
            "value is NaN or infinite"
        );
    }
}
