//! TDC health indicators, computed by the gateway thread from the telemetry stream it already
//! drains (every frame passes through it, so the RT thread does nothing extra and the ABI is
//! unchanged): the time-delay-estimation error, the saturation ratio and a chattering
//! indicator, each a running RMS (or mean) over `health.window_s`, with warning thresholds
//! (a logged warning, never a fault). Fixed-size state; no allocation per frame.
//!
//! - **TDE error**: `Hhat(t) - Hhat(t - L)`, the one-step change of the delay estimate. With
//!   `Hhat(t) = tau(t - L) - Mbar qdd(t - L)` this is `H(t - L) - H(t - 2L)`, the error the
//!   time-delay estimation makes by using a value one period old; its RMS over the window,
//!   largest joint, Nm.
//! - **Saturation ratio**: the fraction of cycles in the window with any joint at its torque
//!   limit.
//! - **Chattering**: a first-order high-pass (`health.highpass_hz`) of each joint's torque;
//!   its RMS over the window, largest joint, Nm: torque energy at high frequency.

use tdcim_control::MAX_JOINTS;
use tdcim_shm_types::{STATE_FAULT, STATE_INIT, TELEMETRY_FLAG_SENSOR_MISS, TelemetryFrame};

use crate::safety_config::HealthSection;

/// The indicators after one frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct HealthSnapshot {
    /// RMS time-delay-estimation error, largest joint, Nm.
    pub tde_error_rms_nm: f64,
    /// Fraction of recent cycles with a saturated joint.
    pub saturation_ratio: f64,
    /// RMS of the high-passed torque, largest joint, Nm.
    pub chatter_rms_nm: f64,
}

/// An indicator crossed its warning threshold.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HealthWarning {
    /// Which indicator.
    pub what: &'static str,
    /// Its value.
    pub value: f64,
    /// The threshold.
    pub threshold: f64,
    /// Cycle of the frame.
    pub cycle: u64,
}

/// The running indicators.
#[derive(Clone, Debug)]
pub struct Health {
    n_joints: usize,
    settings: HealthSection,
    beta: f64,
    highpass_a: f64,
    have_previous: bool,
    previous_tau_nm: [f64; MAX_JOINTS],
    previous_hhat_nm: [f64; MAX_JOINTS],
    highpass_nm: [f64; MAX_JOINTS],
    tde_ms: [f64; MAX_JOINTS],
    chatter_ms: [f64; MAX_JOINTS],
    saturation_mean: f64,
    armed: [bool; 3],
    snapshot: HealthSnapshot,
}

impl Health {
    /// Indicators for `n_joints` joints at the control period `period_s`.
    pub fn new(n_joints: usize, period_s: f64, settings: &HealthSection) -> Health {
        let period_s = if period_s > 0.0 { period_s } else { 1e-3 };
        let rc_s = 1.0 / (2.0 * core::f64::consts::PI * settings.highpass_hz.max(1e-6));
        Health {
            n_joints: n_joints.min(MAX_JOINTS),
            settings: settings.clone(),
            beta: (period_s / settings.window_s.max(period_s)).clamp(0.0, 1.0),
            highpass_a: rc_s / (rc_s + period_s),
            have_previous: false,
            previous_tau_nm: [0.0; MAX_JOINTS],
            previous_hhat_nm: [0.0; MAX_JOINTS],
            highpass_nm: [0.0; MAX_JOINTS],
            tde_ms: [0.0; MAX_JOINTS],
            chatter_ms: [0.0; MAX_JOINTS],
            saturation_mean: 0.0,
            armed: [true; 3],
            snapshot: HealthSnapshot::default(),
        }
    }

    /// The indicators now.
    pub fn snapshot(&self) -> HealthSnapshot {
        self.snapshot
    }

    /// Takes one telemetry frame; cycles without a fresh frame or with torque off are skipped
    /// (and restart the differences). Returns a warning for each indicator that crosses its
    /// threshold (re-armed once it falls below 80 % of it).
    pub fn update(&mut self, frame: &TelemetryFrame) -> [Option<HealthWarning>; 3] {
        let torque_off = frame.state == STATE_INIT || frame.state == STATE_FAULT;
        if frame.flags & TELEMETRY_FLAG_SENSOR_MISS != 0 || torque_off {
            self.have_previous = false;
            return [None; 3];
        }
        let n = self.n_joints;
        let beta = self.beta;
        let mut tde_max = 0.0_f64;
        let mut chatter_max = 0.0_f64;
        for joint_idx in 0..n {
            let (tau, hhat) = (frame.tau_nm[joint_idx], frame.hhat_nm[joint_idx]);
            if !(tau.is_finite() && hhat.is_finite()) {
                continue;
            }
            if self.have_previous {
                let tde = hhat - self.previous_hhat_nm[joint_idx];
                self.tde_ms[joint_idx] += beta * (tde * tde - self.tde_ms[joint_idx]);
                let highpass = self.highpass_a
                    * (self.highpass_nm[joint_idx] + tau - self.previous_tau_nm[joint_idx]);
                self.highpass_nm[joint_idx] = highpass;
                self.chatter_ms[joint_idx] +=
                    beta * (highpass * highpass - self.chatter_ms[joint_idx]);
            }
            self.previous_tau_nm[joint_idx] = tau;
            self.previous_hhat_nm[joint_idx] = hhat;
            tde_max = tde_max.max(self.tde_ms[joint_idx].sqrt());
            chatter_max = chatter_max.max(self.chatter_ms[joint_idx].sqrt());
        }
        self.have_previous = true;
        let saturated = if frame.saturated_mask != 0 { 1.0 } else { 0.0 };
        self.saturation_mean += beta * (saturated - self.saturation_mean);
        self.snapshot = HealthSnapshot {
            tde_error_rms_nm: tde_max,
            saturation_ratio: self.saturation_mean,
            chatter_rms_nm: chatter_max,
        };
        let checks = [
            (
                "TDE error RMS (Nm)",
                tde_max,
                self.settings.tde_error_warn_nm,
            ),
            (
                "saturation ratio",
                self.saturation_mean,
                self.settings.saturation_ratio_warn,
            ),
            (
                "chattering RMS (Nm)",
                chatter_max,
                self.settings.chatter_rms_warn_nm,
            ),
        ];
        let mut warnings = [None; 3];
        for (idx, (what, value, threshold)) in checks.into_iter().enumerate() {
            if threshold <= 0.0 {
                continue;
            }
            if self.armed[idx] && value > threshold {
                self.armed[idx] = false;
                warnings[idx] = Some(HealthWarning {
                    what,
                    value,
                    threshold,
                    cycle: frame.cycle,
                });
            } else if value < 0.8 * threshold {
                self.armed[idx] = true;
            }
        }
        warnings
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use tdcim_shm_types::STATE_RUNNING;

    fn frame(cycle: u64, tau: f64, hhat: f64, saturated: bool) -> TelemetryFrame {
        let mut frame = TelemetryFrame::new(1);
        frame.cycle = cycle;
        frame.state = STATE_RUNNING;
        frame.tau_nm[0] = tau;
        frame.hhat_nm[0] = hhat;
        frame.saturated_mask = u32::from(saturated);
        frame
    }

    #[test]
    fn smooth_torque_is_quiet_and_alternating_torque_chatters() {
        let settings = HealthSection::default();
        let mut health = Health::new(1, 1e-3, &settings);
        for cycle in 0..2000 {
            let t = cycle as f64 * 1e-3;
            assert_eq!(
                health.update(&frame(cycle, (t * 3.0).sin(), 0.0, false)),
                [None; 3]
            );
        }
        let quiet = health.snapshot();
        assert!(quiet.chatter_rms_nm < 0.05, "{quiet:?}");
        assert_eq!(quiet.saturation_ratio, 0.0);
        let mut warnings = Vec::new();
        for cycle in 2000..4000 {
            let tau = if cycle % 2 == 0 { 3.0 } else { -3.0 };
            for warning in health
                .update(&frame(cycle, tau, tau, true))
                .iter()
                .flatten()
            {
                warnings.push(warning.what);
            }
        }
        let loud = health.snapshot();
        assert!(loud.chatter_rms_nm > 1.0, "{loud:?}");
        assert!(loud.tde_error_rms_nm > 2.0, "{loud:?}");
        assert!(loud.saturation_ratio > 0.9, "{loud:?}");
        // Each indicator warns once (no repeat while it stays high).
        assert_eq!(warnings.len(), 3, "{warnings:?}");
    }
}
