//! The scenario file's `[controller]` section, one schema for every reader (the offline
//! simulator and the daemon's `--trajectory`): what the keys are, how their lengths are
//! checked and how a [`ControllerConfig`] is built from them.

use core::fmt;

use serde::de::{self, DeserializeSeed, MapAccess, SeqAccess, Visitor};
use serde::{Deserialize, Deserializer};

use crate::{AccelSource, ControllerConfig, ControllerKind, JointGains, Nanos, TdcimForm};

/// The controller's global options, one set of keys for every `[controller]` table (the
/// daemon's configuration and a scenario file): acceleration source, TDCIM form, the two
/// cut-offs and the actuation delay. Each table that holds them reads them with
/// [`ControllerOptions::read_key`] beside its own keys and refuses every other key.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ControllerOptions {
    /// How the acceleration is estimated (`"velocity"` or `"position"`).
    pub accel_source: AccelSource,
    /// TDCIM's correction form (`"direct"` or `"internal_model"`).
    pub tdcim_form: TdcimForm,
    /// Low-pass cut-off of the whole delay estimate (Hz), if any.
    pub tde_cutoff_hz: Option<f64>,
    /// Low-pass cut-off of the acceleration estimate alone (Hz), if any.
    pub accel_cutoff_hz: Option<f64>,
    /// Periods of actuation delay beyond the zero-order hold that the delay estimate pairs, if
    /// the table sets one (the reader decides the default).
    pub actuation_delay_cycles: Option<u8>,
}

impl ControllerOptions {
    /// The keys, in the order the tables list them.
    pub const KEYS: [&'static str; 5] = [
        "accel_source",
        "tdcim_form",
        "tde_cutoff_hz",
        "accel_cutoff_hz",
        "actuation_delay_cycles",
    ];

    /// Reads the value of `key` from `map` when `key` is one of [`Self::KEYS`] (true), else
    /// leaves `map` alone (false): the table's own visitor handles its other keys, and its
    /// [`TableKey`] has refused any key it does not know.
    pub fn read_key<'de, A: MapAccess<'de>>(
        &mut self,
        key: &str,
        map: &mut A,
    ) -> Result<bool, A::Error> {
        match key {
            "accel_source" => self.accel_source = map.next_value()?,
            "tdcim_form" => self.tdcim_form = map.next_value()?,
            "tde_cutoff_hz" => self.tde_cutoff_hz = map.next_value()?,
            "accel_cutoff_hz" => self.accel_cutoff_hz = map.next_value()?,
            "actuation_delay_cycles" => self.actuation_delay_cycles = map.next_value()?,
            _ => return Ok(false),
        }
        Ok(true)
    }

    /// Reads the options in the order of [`Self::KEYS`] from a table given as a sequence, as
    /// serde's derive does (a missing one is its default).
    pub fn read_seq<'de, A: SeqAccess<'de>>(seq: &mut A) -> Result<ControllerOptions, A::Error> {
        Ok(ControllerOptions {
            accel_source: seq.next_element()?.unwrap_or_default(),
            tdcim_form: seq.next_element()?.unwrap_or_default(),
            tde_cutoff_hz: seq.next_element()?.unwrap_or_default(),
            accel_cutoff_hz: seq.next_element()?.unwrap_or_default(),
            actuation_delay_cycles: seq.next_element()?.unwrap_or_default(),
        })
    }

    /// Sets these options in `config`, the actuation delay to `actuation_delay_cycles` when
    /// the table sets none.
    pub fn apply(&self, config: &mut ControllerConfig, actuation_delay_cycles: u8) {
        config.accel_source = self.accel_source;
        config.tdcim_form = self.tdcim_form;
        config.tde_cutoff_hz = self.tde_cutoff_hz;
        config.accel_cutoff_hz = self.accel_cutoff_hz;
        config.actuation_delay_cycles = self
            .actuation_delay_cycles
            .unwrap_or(actuation_delay_cycles);
    }
}

/// A key of a table whose keys are `.0`: deserializes to the matching entry, and refuses any
/// other key as serde's derive does for `deny_unknown_fields` (same message, and raised while
/// the key is read, so that the TOML error points at the key).
pub struct TableKey(pub &'static [&'static str]);

impl<'de> DeserializeSeed<'de> for TableKey {
    type Value = &'static str;

    fn deserialize<D: Deserializer<'de>>(self, deserializer: D) -> Result<&'static str, D::Error> {
        struct KeyVisitor(&'static [&'static str]);

        impl Visitor<'_> for KeyVisitor {
            type Value = &'static str;

            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("field identifier")
            }

            fn visit_str<E: de::Error>(self, key: &str) -> Result<&'static str, E> {
                self.0
                    .iter()
                    .find(|known| **known == key)
                    .copied()
                    .ok_or_else(|| E::unknown_field(key, self.0))
            }
        }

        deserializer.deserialize_identifier(KeyVisitor(self.0))
    }
}

/// `[controller]` of a scenario file. Unknown keys are refused.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerSpec {
    /// Derivative gain per joint (1/s).
    pub kd: Vec<f64>,
    /// Proportional gain per joint (1/s²).
    pub kp: Vec<f64>,
    /// Torque limit per joint (N·m); empty: unlimited.
    pub torque_limit_nm: Vec<f64>,
    /// Acceleration source, TDCIM form, cut-offs, actuation delay (0 when unset).
    pub options: ControllerOptions,
    /// `[controller.mbar]`.
    pub mbar: MbarSpec,
}

/// The keys of a scenario's `[controller]`, in the order its errors list them.
const SPEC_KEYS: [&str; 9] = [
    "kd",
    "kp",
    "torque_limit_nm",
    ControllerOptions::KEYS[0],
    ControllerOptions::KEYS[1],
    ControllerOptions::KEYS[2],
    ControllerOptions::KEYS[3],
    ControllerOptions::KEYS[4],
    "mbar",
];

impl<'de> Deserialize<'de> for ControllerSpec {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct SpecVisitor;

        impl<'de> Visitor<'de> for SpecVisitor {
            type Value = ControllerSpec;

            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("struct ControllerSpec")
            }

            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<ControllerSpec, A::Error> {
                let length = |index| {
                    de::Error::invalid_length(index, &"struct ControllerSpec with 9 elements")
                };
                let kd = seq.next_element()?.ok_or_else(|| length(0))?;
                let kp = seq.next_element()?.ok_or_else(|| length(1))?;
                let torque_limit_nm = seq.next_element()?.unwrap_or_default();
                let options = ControllerOptions::read_seq(&mut seq)?;
                let mbar = seq.next_element()?.ok_or_else(|| length(8))?;
                Ok(ControllerSpec {
                    kd,
                    kp,
                    torque_limit_nm,
                    options,
                    mbar,
                })
            }

            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<ControllerSpec, A::Error> {
                let (mut kd, mut kp, mut torque_limit_nm, mut mbar) = (None, None, None, None);
                let mut options = ControllerOptions::default();
                while let Some(key) = map.next_key_seed(TableKey(&SPEC_KEYS))? {
                    match key {
                        "kd" => kd = Some(map.next_value()?),
                        "kp" => kp = Some(map.next_value()?),
                        "torque_limit_nm" => torque_limit_nm = Some(map.next_value()?),
                        "mbar" => mbar = Some(map.next_value()?),
                        other => {
                            options.read_key(other, &mut map)?;
                        }
                    }
                }
                Ok(ControllerSpec {
                    kd: kd.ok_or_else(|| de::Error::missing_field("kd"))?,
                    kp: kp.ok_or_else(|| de::Error::missing_field("kp"))?,
                    torque_limit_nm: torque_limit_nm.unwrap_or_default(),
                    options,
                    mbar: mbar.ok_or_else(|| de::Error::missing_field("mbar"))?,
                })
            }
        }

        deserializer.deserialize_struct("ControllerSpec", &SPEC_KEYS, SpecVisitor)
    }
}

/// `[controller.mbar]`: the constant inertia estimate per controller kind.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MbarSpec {
    /// For TDC (kg·m²).
    pub tdc: Vec<f64>,
    /// For TDCIM (kg·m²).
    pub tdcim: Vec<f64>,
    /// For PD; empty: TDC's.
    #[serde(default)]
    pub pd: Vec<f64>,
}

/// A `[controller]` value that does not fit the scenario's joints.
#[derive(Debug, Clone, PartialEq)]
pub struct SpecError {
    /// The dotted key at fault, from the file's root (`controller.kd`).
    pub key: &'static str,
    /// What is wrong and what is expected.
    pub message: String,
}

impl fmt::Display for SpecError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "key `{}`: {}", self.key, self.message)
    }
}

impl std::error::Error for SpecError {}

impl ControllerSpec {
    /// Checks that every per-joint list has one finite value per joint (the optional ones may
    /// be empty).
    pub fn check(&self, n_joints: usize) -> Result<(), SpecError> {
        for (key, values, allow_empty) in [
            ("controller.kd", &self.kd, false),
            ("controller.kp", &self.kp, false),
            ("controller.torque_limit_nm", &self.torque_limit_nm, true),
            ("controller.mbar.tdc", &self.mbar.tdc, false),
            ("controller.mbar.tdcim", &self.mbar.tdcim, false),
            ("controller.mbar.pd", &self.mbar.pd, true),
        ] {
            check_per_joint(key, values, n_joints, allow_empty)?;
        }
        Ok(())
    }

    /// The `Mbar` for a controller kind (PD falls back to TDC's).
    pub fn mbar(&self, kind: ControllerKind) -> &[f64] {
        match kind {
            ControllerKind::Tdc => &self.mbar.tdc,
            ControllerKind::Tdcim => &self.mbar.tdcim,
            ControllerKind::Pd if self.mbar.pd.is_empty() => &self.mbar.tdc,
            ControllerKind::Pd => &self.mbar.pd,
        }
    }

    /// The controller for `kind` at `period` over `n_joints` joints, with `mbar` in place of
    /// the scenario's when given: gains, limits, acceleration source, cut-offs, actuation delay
    /// and a gap threshold of 50 periods. Call [`Self::check`] first: a missing value becomes
    /// NaN and fails [`ControllerConfig::validate`].
    pub fn config(
        &self,
        kind: ControllerKind,
        mbar: Option<&[f64]>,
        period: Nanos,
        n_joints: usize,
    ) -> ControllerConfig {
        let mbar = mbar.unwrap_or(self.mbar(kind));
        let mut config = ControllerConfig::new(kind, mbar);
        self.options.apply(&mut config, 0);
        config.nominal_period = period;
        config.max_dt = Nanos(period.0.saturating_mul(50));
        let value = |values: &[f64], joint_idx: usize, absent: f64| {
            values.get(joint_idx).copied().unwrap_or(absent)
        };
        for (joint_idx, gains) in config.joints.iter_mut().enumerate().take(n_joints) {
            *gains = JointGains {
                mbar: value(mbar, joint_idx, f64::NAN),
                kd: value(&self.kd, joint_idx, f64::NAN),
                kp: value(&self.kp, joint_idx, f64::NAN),
                torque_limit_nm: value(&self.torque_limit_nm, joint_idx, f64::INFINITY),
            };
        }
        config
    }
}

/// Checks that `values` has one finite value per joint (or none, if `allow_empty`).
pub fn check_per_joint(
    key: &'static str,
    values: &[f64],
    n_joints: usize,
    allow_empty: bool,
) -> Result<(), SpecError> {
    if !((allow_empty && values.is_empty()) || values.len() == n_joints) {
        return Err(SpecError {
            key,
            message: format!(
                "{} values, expected {n_joints} (one per joint)",
                values.len()
            ),
        });
    }
    if let Some(value) = values.iter().find(|value| !value.is_finite()) {
        return Err(SpecError {
            key,
            message: format!("{value} is not a finite number"),
        });
    }
    Ok(())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    /// The shared options are read beside the spec's own keys; an unknown key is refused at
    /// the key, every allowed one listed (as serde's derive said it).
    #[test]
    fn options_are_read_and_other_keys_refused_at_the_key() {
        let text = "kd = [1.0]\nkp = [1.0]\naccel_source = \"position\"\ntdcim_form = \
                    \"internal_model\"\ntde_cutoff_hz = 40.0\naccel_cutoff_hz = 80.0\n\
                    actuation_delay_cycles = 1\n[mbar]\ntdc = [1.0]\ntdcim = [1.0]\n";
        let spec = toml::from_str::<ControllerSpec>(text).unwrap();
        assert_eq!(
            spec.options,
            ControllerOptions {
                accel_source: AccelSource::Position,
                tdcim_form: TdcimForm::InternalModel,
                tde_cutoff_hz: Some(40.0),
                accel_cutoff_hz: Some(80.0),
                actuation_delay_cycles: Some(1),
            }
        );
        let config = spec.config(ControllerKind::Tdc, None, Nanos(1_000_000), 1);
        assert_eq!(config.actuation_delay_cycles, 1);
        assert_eq!(config.accel_cutoff_hz, Some(80.0));
        let text = "kd = [1.0]\nkp = [1.0]\nkind = \"pd\"\n[mbar]\ntdc = [1.0]\ntdcim = [1.0]\n";
        assert_eq!(
            toml::from_str::<ControllerSpec>(text)
                .unwrap_err()
                .to_string(),
            "TOML parse error at line 3, column 1\n  |\n3 | kind = \"pd\"\n  | ^^^^\nunknown \
             field `kind`, expected one of `kd`, `kp`, `torque_limit_nm`, `accel_source`, \
             `tdcim_form`, `tde_cutoff_hz`, `accel_cutoff_hz`, `actuation_delay_cycles`, `mbar`\n"
        );
    }

    #[test]
    fn unknown_key_is_refused_by_name() {
        let text = "kd = [1.0]\nkp = [1.0]\nkdd = 3\n[mbar]\ntdc = [1.0]\ntdcim = [1.0]\n";
        let message = toml::from_str::<ControllerSpec>(text)
            .unwrap_err()
            .to_string();
        assert!(message.contains("unknown field `kdd`"), "{message}");
        let text = "kd = [1.0]\nkp = [1.0]\n[mbar]\ntdc = [1.0]\ntdcim = [1.0]\ntdcm = [1.0]\n";
        let message = toml::from_str::<ControllerSpec>(text)
            .unwrap_err()
            .to_string();
        assert!(message.contains("unknown field `tdcm`"), "{message}");
    }

    #[test]
    fn lengths_and_finiteness_name_the_key() {
        let spec = ControllerSpec {
            kd: vec![20.0],
            kp: vec![100.0],
            torque_limit_nm: vec![],
            options: ControllerOptions::default(),
            mbar: MbarSpec {
                tdc: vec![1.0],
                tdcim: vec![0.5],
                pd: vec![],
            },
        };
        spec.check(1).unwrap();
        assert_eq!(
            spec.check(2).unwrap_err().to_string(),
            "key `controller.kd`: 1 values, expected 2 (one per joint)"
        );
        let mut bad = spec.clone();
        bad.mbar.tdcim = vec![f64::NAN];
        assert_eq!(
            bad.check(1).unwrap_err().to_string(),
            "key `controller.mbar.tdcim`: NaN is not a finite number"
        );
        assert_eq!(spec.mbar(ControllerKind::Pd), &[1.0]);
        let config = spec.config(ControllerKind::Tdcim, None, Nanos(1_000_000), 1);
        assert_eq!(config.joints[0].mbar, 0.5);
        assert_eq!(config.joints[0].torque_limit_nm, f64::INFINITY);
        assert_eq!(config.max_dt, Nanos(50_000_000));
        config.validate().unwrap();
    }
}
