//! Joint friction models (viscous, Coulomb, Karnopp stick-slip, Stribeck): their
//! configuration, validation, the slip-regime torque and the static level used by the plant's
//! stick check.
//!
//! Sign convention: the friction torque `F` enters `M q'' + V + G + F = tau`, so a positive
//! `F` opposes positive motion.

use serde::{Deserialize, Serialize};

use crate::plant::PlantError;

fn default_stribeck_exponent() -> f64 {
    2.0
}

/// Friction of one joint, tagged by `kind`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum FrictionSpec {
    /// No friction.
    None,
    /// `F = Fv v`.
    Viscous {
        /// Viscous coefficient `Fv` (Nm s/rad), >= 0.
        viscous_nm_s_rad: f64,
    },
    /// Coulomb, eq. (41): `F = T_slip sgn(v) + Fv v`. No band: at exactly `v = 0` the joint
    /// holds up to `T_slip`, and a velocity sign change within a sub-step stops the joint (see
    /// [`crate::plant`]).
    Coulomb {
        /// Coulomb level `T_slip` (Nm), >= 0.
        slip_nm: f64,
        /// Viscous coefficient `Fv` (Nm s/rad), >= 0. Default 0.
        #[serde(default)]
        viscous_nm_s_rad: f64,
    },
    /// Karnopp (Fig. 9): inside `|v| < alpha` the joint sticks while the needed friction is at
    /// most `T_max`; outside, `F = T_slip sgn(v) + Fv v`.
    Karnopp {
        /// Static (breakaway) level `T_max` (Nm), >= `slip_nm`.
        static_nm: f64,
        /// Slip level `T_slip` (Nm), >= 0.
        slip_nm: f64,
        /// Zero-velocity band `alpha` (rad/s), > 0.
        zero_band_rad_s: f64,
        /// Viscous coefficient `Fv` (Nm s/rad), >= 0. Default 0.
        #[serde(default)]
        viscous_nm_s_rad: f64,
    },
    /// Karnopp stick band with the Stribeck slip curve
    /// `F = [Tc + (Ts - Tc) exp(-(|v| / vs)^delta)] sgn(v) + Fv v`.
    Stribeck {
        /// Static level `Ts` (Nm), >= `coulomb_nm`.
        static_nm: f64,
        /// Coulomb level `Tc` (Nm), >= 0.
        coulomb_nm: f64,
        /// Stribeck velocity `vs` (rad/s), > 0.
        stribeck_velocity_rad_s: f64,
        /// Stribeck exponent `delta`, > 0. Default 2.
        #[serde(default = "default_stribeck_exponent")]
        exponent: f64,
        /// Zero-velocity band `alpha` (rad/s), > 0.
        zero_band_rad_s: f64,
        /// Viscous coefficient `Fv` (Nm s/rad), >= 0. Default 0.
        #[serde(default)]
        viscous_nm_s_rad: f64,
    },
}

/// A validated friction model (built by [`Friction::new`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Friction {
    /// Level at high speed (Coulomb / slip), Nm.
    coulomb_nm: f64,
    /// Extra level at zero speed for the Stribeck curve (`Ts - Tc`), Nm; 0 otherwise.
    stribeck_extra_nm: f64,
    /// Stribeck velocity (rad/s); only used when `stribeck_extra_nm > 0`.
    stribeck_velocity_rad_s: f64,
    /// Stribeck exponent.
    exponent: f64,
    /// Viscous coefficient (Nm s/rad).
    viscous_nm_s_rad: f64,
    /// `(alpha, T_static)` for the models with a stick band.
    stick: Option<(f64, f64)>,
    /// Friction available to hold the joint at exactly zero velocity (Nm): the static level
    /// for banded models, `T_slip` for Coulomb, `None` when the model has no dry friction.
    hold_nm: Option<f64>,
}

fn non_negative(field: &str, value: f64) -> Result<f64, PlantError> {
    if !value.is_finite() || value < 0.0 {
        return Err(PlantError::invalid(
            field,
            format!("must be finite and >= 0, got {value}"),
        ));
    }
    Ok(value)
}

fn positive(field: &str, value: f64) -> Result<f64, PlantError> {
    if !value.is_finite() || value <= 0.0 {
        return Err(PlantError::invalid(
            field,
            format!("must be finite and > 0, got {value}"),
        ));
    }
    Ok(value)
}

fn static_at_least(
    field: &str,
    static_nm: f64,
    other: &str,
    level_nm: f64,
) -> Result<(), PlantError> {
    if static_nm < level_nm {
        return Err(PlantError::invalid(
            field,
            format!("must be >= {other} ({level_nm}), got {static_nm}"),
        ));
    }
    Ok(())
}

impl Friction {
    /// Validates the spec: every value finite and >= 0, bands, Stribeck velocity and exponent
    /// > 0, static level >= slip level. The error names the field.
    pub fn new(spec: &FrictionSpec) -> Result<Friction, PlantError> {
        let mut f = Friction {
            coulomb_nm: 0.0,
            stribeck_extra_nm: 0.0,
            stribeck_velocity_rad_s: 1.0,
            exponent: 2.0,
            viscous_nm_s_rad: 0.0,
            stick: None,
            hold_nm: None,
        };
        match *spec {
            FrictionSpec::None => {}
            FrictionSpec::Viscous { viscous_nm_s_rad } => {
                f.viscous_nm_s_rad = non_negative("viscous_nm_s_rad", viscous_nm_s_rad)?;
            }
            FrictionSpec::Coulomb {
                slip_nm,
                viscous_nm_s_rad,
            } => {
                f.coulomb_nm = non_negative("slip_nm", slip_nm)?;
                f.viscous_nm_s_rad = non_negative("viscous_nm_s_rad", viscous_nm_s_rad)?;
                f.hold_nm = (f.coulomb_nm > 0.0).then_some(f.coulomb_nm);
            }
            FrictionSpec::Karnopp {
                static_nm,
                slip_nm,
                zero_band_rad_s,
                viscous_nm_s_rad,
            } => {
                let ts = non_negative("static_nm", static_nm)?;
                f.coulomb_nm = non_negative("slip_nm", slip_nm)?;
                static_at_least("static_nm", ts, "slip_nm", f.coulomb_nm)?;
                let band = positive("zero_band_rad_s", zero_band_rad_s)?;
                f.viscous_nm_s_rad = non_negative("viscous_nm_s_rad", viscous_nm_s_rad)?;
                f.stick = Some((band, ts));
                f.hold_nm = Some(ts);
            }
            FrictionSpec::Stribeck {
                static_nm,
                coulomb_nm,
                stribeck_velocity_rad_s,
                exponent,
                zero_band_rad_s,
                viscous_nm_s_rad,
            } => {
                let ts = non_negative("static_nm", static_nm)?;
                f.coulomb_nm = non_negative("coulomb_nm", coulomb_nm)?;
                static_at_least("static_nm", ts, "coulomb_nm", f.coulomb_nm)?;
                f.stribeck_extra_nm = ts - f.coulomb_nm;
                f.stribeck_velocity_rad_s =
                    positive("stribeck_velocity_rad_s", stribeck_velocity_rad_s)?;
                f.exponent = positive("exponent", exponent)?;
                let band = positive("zero_band_rad_s", zero_band_rad_s)?;
                f.viscous_nm_s_rad = non_negative("viscous_nm_s_rad", viscous_nm_s_rad)?;
                f.stick = Some((band, ts));
                f.hold_nm = Some(ts);
            }
        }
        Ok(f)
    }

    /// Slip-regime friction torque (Nm) at velocity `v_rad_s`: dry level times `sgn(v)`
    /// (0 at `v = 0`) plus `Fv v`.
    pub fn sliding_torque(&self, v_rad_s: f64) -> f64 {
        let speed = v_rad_s.abs();
        let mut dry_nm = self.coulomb_nm;
        if self.stribeck_extra_nm > 0.0 {
            let ratio = speed / self.stribeck_velocity_rad_s;
            let shape = if self.exponent == 2.0 {
                ratio * ratio
            } else {
                ratio.powf(self.exponent)
            };
            dry_nm += self.stribeck_extra_nm * (-shape).exp();
        }
        let sign = if v_rad_s > 0.0 {
            1.0
        } else if v_rad_s < 0.0 {
            -1.0
        } else {
            0.0
        };
        dry_nm * sign + self.viscous_nm_s_rad * v_rad_s
    }

    /// `(band alpha rad/s, static torque Nm)` for the stick check; `None` when the model has no
    /// stick band (none, viscous, Coulomb).
    pub fn stick(&self) -> Option<(f64, f64)> {
        self.stick
    }

    /// The largest friction (Nm) the joint can supply at exactly zero velocity: the static
    /// level for Karnopp / Stribeck, `T_slip` for Coulomb, `None` without dry friction. The
    /// plant uses it to stop a Coulomb joint whose velocity crosses zero.
    pub fn holding_limit_nm(&self) -> Option<f64> {
        self.hold_nm
    }

    /// The zero-velocity band (rad/s): `alpha` for banded models, 0 otherwise (only an exact
    /// zero velocity counts as at rest).
    pub fn zero_band_rad_s(&self) -> f64 {
        self.stick.map_or(0.0, |(band, _)| band)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn coulomb_and_viscous_sliding_torque() {
        let f = Friction::new(&FrictionSpec::Coulomb {
            slip_nm: 5.0,
            viscous_nm_s_rad: 0.5,
        })
        .unwrap();
        assert_eq!(f.sliding_torque(2.0), 6.0);
        assert_eq!(f.sliding_torque(-2.0), -6.0);
        assert_eq!(f.sliding_torque(0.0), 0.0);
        assert_eq!(f.stick(), None);
        assert_eq!(f.holding_limit_nm(), Some(5.0));
        let v = Friction::new(&FrictionSpec::Viscous {
            viscous_nm_s_rad: 0.25,
        })
        .unwrap();
        assert_eq!(v.sliding_torque(-4.0), -1.0);
        assert_eq!(v.holding_limit_nm(), None);
        let none = Friction::new(&FrictionSpec::None).unwrap();
        assert_eq!(none.sliding_torque(3.0), 0.0);
    }

    #[test]
    fn karnopp_levels() {
        let f = Friction::new(&FrictionSpec::Karnopp {
            static_nm: 10.0,
            slip_nm: 5.0,
            zero_band_rad_s: 1e-3,
            viscous_nm_s_rad: 0.0,
        })
        .unwrap();
        assert_eq!(f.stick(), Some((1e-3, 10.0)));
        assert_eq!(f.sliding_torque(0.1), 5.0);
        assert_eq!(f.sliding_torque(-1e-3), -5.0);
        assert_eq!(f.zero_band_rad_s(), 1e-3);
    }

    #[test]
    fn stribeck_curve_runs_from_static_to_coulomb() {
        let f = Friction::new(&FrictionSpec::Stribeck {
            static_nm: 2.0,
            coulomb_nm: 1.5,
            stribeck_velocity_rad_s: 0.01,
            exponent: 2.0,
            zero_band_rad_s: 1e-4,
            viscous_nm_s_rad: 0.25,
        })
        .unwrap();
        // Just above zero: nearly the static level.
        assert!((f.sliding_torque(1e-6) - 2.0).abs() < 1e-6);
        // At vs: Tc + (Ts - Tc) / e + Fv vs.
        let expected = 1.5 + 0.5 * (-1.0f64).exp() + 0.25 * 0.01;
        assert!((f.sliding_torque(0.01) - expected).abs() < 1e-12);
        // Far above vs: Coulomb plus viscous, odd in v.
        assert!((f.sliding_torque(-1.0) + 1.75).abs() < 1e-9);
        // A non-default exponent takes the general path.
        let g = Friction::new(&FrictionSpec::Stribeck {
            static_nm: 2.0,
            coulomb_nm: 1.5,
            stribeck_velocity_rad_s: 0.01,
            exponent: 1.0,
            zero_band_rad_s: 1e-4,
            viscous_nm_s_rad: 0.0,
        })
        .unwrap();
        assert!((g.sliding_torque(0.02) - (1.5 + 0.5 * (-2.0f64).exp())).abs() < 1e-12);
    }

    #[test]
    fn validation_names_the_field() {
        let cases = [
            (
                FrictionSpec::Karnopp {
                    static_nm: 4.0,
                    slip_nm: 5.0,
                    zero_band_rad_s: 1e-3,
                    viscous_nm_s_rad: 0.0,
                },
                "static_nm:",
            ),
            (
                FrictionSpec::Karnopp {
                    static_nm: 10.0,
                    slip_nm: 5.0,
                    zero_band_rad_s: 0.0,
                    viscous_nm_s_rad: 0.0,
                },
                "zero_band_rad_s:",
            ),
            (
                FrictionSpec::Coulomb {
                    slip_nm: f64::INFINITY,
                    viscous_nm_s_rad: 0.0,
                },
                "slip_nm:",
            ),
            (
                FrictionSpec::Viscous {
                    viscous_nm_s_rad: -0.1,
                },
                "viscous_nm_s_rad:",
            ),
            (
                FrictionSpec::Stribeck {
                    static_nm: 2.0,
                    coulomb_nm: 1.0,
                    stribeck_velocity_rad_s: f64::NAN,
                    exponent: 2.0,
                    zero_band_rad_s: 1e-3,
                    viscous_nm_s_rad: 0.0,
                },
                "stribeck_velocity_rad_s:",
            ),
        ];
        for (spec, field) in cases {
            let err = Friction::new(&spec).unwrap_err();
            assert!(
                err.to_string().starts_with(field),
                "{err} should name {field}"
            );
        }
    }

    #[test]
    fn spec_deserialises_with_defaults() {
        let spec: FrictionSpec = toml::from_str(
            "kind = \"stribeck\"\nstatic_nm = 2.0\ncoulomb_nm = 1.5\n\
             stribeck_velocity_rad_s = 0.01\nzero_band_rad_s = 1e-4\n",
        )
        .unwrap();
        assert_eq!(
            spec,
            FrictionSpec::Stribeck {
                static_nm: 2.0,
                coulomb_nm: 1.5,
                stribeck_velocity_rad_s: 0.01,
                exponent: 2.0,
                zero_band_rad_s: 1e-4,
                viscous_nm_s_rad: 0.0,
            }
        );
        let none: FrictionSpec = serde_json::from_str("{\"kind\":\"none\"}").unwrap();
        assert_eq!(none, FrictionSpec::None);
        assert!(
            toml::from_str::<FrictionSpec>("kind = \"coulomb\"\nslip_nm = 1.0\nstatic = 2.0\n")
                .is_err()
        );
    }
}
