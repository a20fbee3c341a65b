//! Joint sensors as a drive reports them: seeded Gaussian position noise, encoder
//! quantisation, and the velocity either ideal or a low-pass-filtered backward difference of
//! the measured positions.
//!
//! The noise generator is a self-contained SplitMix64 stream (one `u64` of state, seeded from
//! [`SensorSpec::seed`]) with Box–Muller normals, so a sequence depends only on the seed and
//! the order of calls — not on a library version.

use std::f64::consts::TAU;

use serde::{Deserialize, Serialize};
use tdcim_control::{JointArray, MAX_JOINTS};

use crate::plant::{PlantError, PlantState};

fn default_seed() -> u64 {
    1
}

/// Sensor configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorSpec {
    /// Joint-side encoder counts per revolution (> 0); `None` = no quantisation.
    #[serde(default)]
    pub counts_per_rev: Option<f64>,
    /// Standard deviation of the Gaussian position noise (rad), >= 0. Default 0.
    #[serde(default)]
    pub noise_std_rad: f64,
    /// Noise seed: the same seed gives the same sequence. Default 1.
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// How the velocity is measured. Default ideal.
    #[serde(default)]
    pub velocity: VelocityMode,
}

/// How the sensor reports velocity, tagged by `mode`.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "mode", rename_all = "snake_case", deny_unknown_fields)]
pub enum VelocityMode {
    /// The true joint velocity, without noise or quantisation.
    #[default]
    Ideal,
    /// `(q_meas(k) − q_meas(k−1)) / dt` through a first-order low-pass filter.
    FilteredDifference {
        /// Filter cut-off (Hz), > 0.
        cutoff_hz: f64,
    },
}

/// SplitMix64: a 64-bit-state generator with a full 2^64 period, enough for sensor noise.
#[derive(Clone, Debug)]
struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in (0, 1]: 53 random bits, never 0 (safe for `ln`).
    fn next_open01(&mut self) -> f64 {
        ((self.next_u64() >> 11) + 1) as f64 * (1.0 / (1u64 << 53) as f64)
    }
}

/// A sensor for `n_joints` joints (built by [`Sensor::new`]).
#[derive(Clone, Debug)]
pub struct Sensor {
    n: usize,
    step_rad: Option<f64>,
    noise_std_rad: f64,
    rng: SplitMix64,
    spare_normal: Option<f64>,
    cutoff_hz: Option<f64>,
    prev_q_rad: JointArray,
    velocity_rad_s: JointArray,
    seeded: bool,
}

impl Sensor {
    /// Validates the spec (counts finite and > 0, noise finite and >= 0, cut-off finite and
    /// > 0, `1 <= n_joints <= MAX_JOINTS`). The error names the field.
    pub fn new(spec: &SensorSpec, n_joints: usize) -> Result<Sensor, PlantError> {
        if n_joints == 0 || n_joints > MAX_JOINTS {
            return Err(PlantError::invalid(
                "n_joints",
                format!("must be in 1..={MAX_JOINTS}, got {n_joints}"),
            ));
        }
        let step_rad = match spec.counts_per_rev {
            None => None,
            Some(c) if c.is_finite() && c > 0.0 => Some(TAU / c),
            Some(c) => {
                return Err(PlantError::invalid(
                    "counts_per_rev",
                    format!("must be finite and > 0, got {c}"),
                ));
            }
        };
        if !spec.noise_std_rad.is_finite() || spec.noise_std_rad < 0.0 {
            return Err(PlantError::invalid(
                "noise_std_rad",
                format!("must be finite and >= 0, got {}", spec.noise_std_rad),
            ));
        }
        let cutoff_hz = match spec.velocity {
            VelocityMode::Ideal => None,
            VelocityMode::FilteredDifference { cutoff_hz } => {
                if !cutoff_hz.is_finite() || cutoff_hz <= 0.0 {
                    return Err(PlantError::invalid(
                        "velocity.cutoff_hz",
                        format!("must be finite and > 0, got {cutoff_hz}"),
                    ));
                }
                Some(cutoff_hz)
            }
        };
        Ok(Sensor {
            n: n_joints,
            step_rad,
            noise_std_rad: spec.noise_std_rad,
            rng: SplitMix64 { state: spec.seed },
            spare_normal: None,
            cutoff_hz,
            prev_q_rad: [0.0; MAX_JOINTS],
            velocity_rad_s: [0.0; MAX_JOINTS],
            seeded: false,
        })
    }

    /// The quantisation step `2 pi / counts_per_rev` (rad), `None` without quantisation.
    pub fn quantisation_step_rad(&self) -> Option<f64> {
        self.step_rad
    }

    /// Seeds the velocity filter at the state's velocity and the previous position at the
    /// quantised (noise-free) current position. Does not consume noise.
    pub fn reset(&mut self, state: &PlantState) {
        for i in 0..self.n {
            self.prev_q_rad[i] = self.quantise(state.q_rad[i]);
            self.velocity_rad_s[i] = state.qd_rad_s[i];
        }
        self.seeded = true;
    }

    /// Measures `state` after a sample period `dt_s`: positions get noise, then quantisation
    /// (rounding to the nearest count); velocities are the true ones ([`VelocityMode::Ideal`])
    /// or the filtered backward difference of the measured positions. Without a prior
    /// [`Sensor::reset`] the first call resets first. A non-finite or non-positive `dt_s`
    /// keeps the filtered velocity and only takes the new position as the previous one.
    /// Entries beyond `n_joints` are written as 0. Does not allocate.
    pub fn measure(
        &mut self,
        state: &PlantState,
        dt_s: f64,
        q_out: &mut JointArray,
        qd_out: &mut JointArray,
    ) {
        if !self.seeded {
            self.reset(state);
        }
        *q_out = [0.0; MAX_JOINTS];
        *qd_out = [0.0; MAX_JOINTS];
        let gain = match self.cutoff_hz {
            Some(fc) if dt_s.is_finite() && dt_s > 0.0 => Some(1.0 - (-TAU * fc * dt_s).exp()),
            _ => None,
        };
        for i in 0..self.n {
            let noisy = if self.noise_std_rad > 0.0 {
                state.q_rad[i] + self.noise_std_rad * self.standard_normal()
            } else {
                state.q_rad[i]
            };
            let q_meas = self.quantise(noisy);
            q_out[i] = q_meas;
            qd_out[i] = match self.cutoff_hz {
                None => state.qd_rad_s[i],
                Some(_) => {
                    if let Some(g) = gain {
                        let raw = (q_meas - self.prev_q_rad[i]) / dt_s;
                        self.velocity_rad_s[i] += g * (raw - self.velocity_rad_s[i]);
                    }
                    self.prev_q_rad[i] = q_meas;
                    self.velocity_rad_s[i]
                }
            };
        }
    }

    fn quantise(&self, q_rad: f64) -> f64 {
        match self.step_rad {
            Some(step) => (q_rad / step).round() * step,
            None => q_rad,
        }
    }

    /// A standard normal sample (Box–Muller, the second value of each pair kept for the next
    /// call).
    fn standard_normal(&mut self) -> f64 {
        if let Some(z) = self.spare_normal.take() {
            return z;
        }
        let u1 = self.rng.next_open01();
        let u2 = self.rng.next_open01();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (TAU * u2).sin_cos();
        self.spare_normal = Some(r * s);
        r * c
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use tdcim_control::Nanos;

    fn state(q: &[f64], qd: &[f64]) -> PlantState {
        let mut s = PlantState {
            t: Nanos(0),
            q_rad: [0.0; MAX_JOINTS],
            qd_rad_s: [0.0; MAX_JOINTS],
            qdd_rad_s2: [0.0; MAX_JOINTS],
            friction_nm: [0.0; MAX_JOINTS],
            stuck_mask: 0,
        };
        s.q_rad[..q.len()].copy_from_slice(q);
        s.qd_rad_s[..qd.len()].copy_from_slice(qd);
        s
    }

    fn spec(counts: Option<f64>, noise: f64, seed: u64, velocity: VelocityMode) -> SensorSpec {
        SensorSpec {
            counts_per_rev: counts,
            noise_std_rad: noise,
            seed,
            velocity,
        }
    }

    #[test]
    fn quantisation_step_is_two_pi_over_counts() {
        let counts = 4096.0;
        let step = TAU / counts;
        let mut sensor = Sensor::new(&spec(Some(counts), 0.0, 1, VelocityMode::Ideal), 1).unwrap();
        assert_eq!(sensor.quantisation_step_rad(), Some(step));
        let (mut q, mut qd) = ([0.0; MAX_JOINTS], [0.0; MAX_JOINTS]);
        let mut levels = Vec::new();
        for k in 0..200 {
            let q_true = -0.05 + k as f64 * step / 7.0;
            sensor.measure(&state(&[q_true], &[0.0]), 1e-3, &mut q, &mut qd);
            assert!((q[0] - q_true).abs() <= 0.5 * step + 1e-15);
            let count = q[0] / step;
            assert!(
                (count - count.round()).abs() < 1e-9,
                "not on the grid: {count}"
            );
            if levels.last() != Some(&q[0]) {
                levels.push(q[0]);
            }
        }
        assert!(levels.len() > 20);
        for w in levels.windows(2) {
            assert!(
                ((w[1] - w[0]) - step).abs() < 1e-12,
                "level gap {}",
                w[1] - w[0]
            );
        }
    }

    fn noise_sequence(seed: u64, n: usize) -> Vec<f64> {
        let mut sensor = Sensor::new(&spec(None, 1e-3, seed, VelocityMode::Ideal), 2).unwrap();
        let (mut q, mut qd) = ([0.0; MAX_JOINTS], [0.0; MAX_JOINTS]);
        let s = state(&[0.0, 0.0], &[0.0, 0.0]);
        let mut out = Vec::with_capacity(2 * n);
        for _ in 0..n {
            sensor.measure(&s, 1e-3, &mut q, &mut qd);
            out.extend_from_slice(&q[..2]);
            assert!(q[2..].iter().all(|&x| x == 0.0));
        }
        out
    }

    #[test]
    fn same_seed_same_noise_different_seed_different_noise() {
        let a = noise_sequence(7, 1000);
        let b = noise_sequence(7, 1000);
        let c = noise_sequence(8, 1000);
        assert_eq!(
            a.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            b.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
        );
        let same = a.iter().zip(&c).filter(|(x, y)| x == y).count();
        assert_eq!(same, 0, "{same} of 2000 samples equal across seeds");
    }

    #[test]
    fn noise_has_the_configured_standard_deviation() {
        let samples = noise_sequence(3, 10_000);
        let n = samples.len() as f64;
        let mean = samples.iter().sum::<f64>() / n;
        let std = (samples.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        // 20 000 samples: std error of the std ~0.5 %, of the mean ~7e-6 rad.
        assert!((std - 1e-3).abs() < 0.03e-3, "std {std}");
        assert!(mean.abs() < 4e-5, "mean {mean}");
        // Roughly Gaussian tails: about 4.6 % beyond 2 sigma.
        let beyond = samples.iter().filter(|x| x.abs() > 2e-3).count() as f64 / n;
        assert!((0.035..0.058).contains(&beyond), "beyond 2 sigma {beyond}");
    }

    #[test]
    fn filtered_difference_converges_to_ramp_velocity() {
        let v_ramp = 0.3;
        let dt = 1e-3;
        // Exact positions: converges from a wrong seed (0) to the ramp speed.
        let mut sensor = Sensor::new(
            &spec(
                None,
                0.0,
                1,
                VelocityMode::FilteredDifference { cutoff_hz: 50.0 },
            ),
            1,
        )
        .unwrap();
        sensor.reset(&state(&[0.1], &[0.0]));
        let (mut q, mut qd) = ([0.0; MAX_JOINTS], [0.0; MAX_JOINTS]);
        let mut after_10ms = 0.0;
        for k in 1..=300 {
            let s = state(&[0.1 + v_ramp * k as f64 * dt], &[v_ramp]);
            sensor.measure(&s, dt, &mut q, &mut qd);
            if k == 10 {
                after_10ms = qd[0];
            }
        }
        // Time constant 1 / (2 pi 50) = 3.2 ms: after 10 ms ~96 % there, after 300 ms exact.
        assert!(
            after_10ms > 0.9 * v_ramp && after_10ms < v_ramp,
            "{after_10ms}"
        );
        assert!((qd[0] - v_ramp).abs() < 1e-9, "{}", qd[0]);

        // Quantised (2^16 counts: ~3.1 counts per sample): the mean over 0.5 s within 0.5 %.
        let mut sensor = Sensor::new(
            &spec(
                Some(65536.0),
                0.0,
                1,
                VelocityMode::FilteredDifference { cutoff_hz: 50.0 },
            ),
            1,
        )
        .unwrap();
        sensor.reset(&state(&[0.0], &[v_ramp]));
        let mut sum = 0.0;
        for k in 1..=1000 {
            let s = state(&[v_ramp * k as f64 * dt], &[v_ramp]);
            sensor.measure(&s, dt, &mut q, &mut qd);
            if k > 500 {
                sum += qd[0];
            }
        }
        let mean = sum / 500.0;
        assert!((mean - v_ramp).abs() < 0.005 * v_ramp, "mean {mean}");
    }

    #[test]
    fn ideal_velocity_is_the_true_velocity() {
        let mut sensor = Sensor::new(&spec(Some(1000.0), 1e-2, 5, VelocityMode::Ideal), 2).unwrap();
        let (mut q, mut qd) = ([0.0; MAX_JOINTS], [0.0; MAX_JOINTS]);
        sensor.measure(&state(&[1.0, 2.0], &[0.25, -0.5]), 1e-3, &mut q, &mut qd);
        assert_eq!(&qd[..2], &[0.25, -0.5]);
        assert!(q[0] != 0.0 && q[1] != 0.0);
    }

    #[test]
    fn validation_names_the_field() {
        let err = Sensor::new(&spec(Some(0.0), 0.0, 1, VelocityMode::Ideal), 1).unwrap_err();
        assert!(err.to_string().starts_with("counts_per_rev:"), "{err}");
        let err = Sensor::new(&spec(None, -1.0, 1, VelocityMode::Ideal), 1).unwrap_err();
        assert!(err.to_string().starts_with("noise_std_rad:"), "{err}");
        let err = Sensor::new(
            &spec(
                None,
                0.0,
                1,
                VelocityMode::FilteredDifference {
                    cutoff_hz: f64::NAN,
                },
            ),
            1,
        )
        .unwrap_err();
        assert!(err.to_string().starts_with("velocity.cutoff_hz:"), "{err}");
        assert!(Sensor::new(&spec(None, 0.0, 1, VelocityMode::Ideal), 0).is_err());
        assert!(Sensor::new(&spec(None, 0.0, 1, VelocityMode::Ideal), MAX_JOINTS + 1).is_err());
    }

    #[test]
    fn spec_deserialises_with_defaults() {
        let s: SensorSpec = toml::from_str("counts_per_rev = 4096.0\n[velocity]\nmode = \"filtered_difference\"\ncutoff_hz = 100.0\n").unwrap();
        assert_eq!(
            s,
            spec(
                Some(4096.0),
                0.0,
                1,
                VelocityMode::FilteredDifference { cutoff_hz: 100.0 }
            )
        );
        let d: SensorSpec = toml::from_str("").unwrap();
        assert_eq!(d, spec(None, 0.0, 1, VelocityMode::Ideal));
    }
}
