//! The per-room settings, built once from a validated [`DaemonConfig`]: the RT loop's
//! ([`LoopSettings`]), playback's ([`MotionSettings`]) and the safety monitors'
//! ([`SafetyLimits`]). The runtime modules (`rt_loop`, `motion`, `monitors`) take these
//! fixed-size values and never see the configuration.

use tdcim_control::MAX_JOINTS;

use crate::config::DaemonConfig;
use crate::monitors::{MAX_DEADLINE_WINDOW, SafetyLimits};
use crate::motion::MotionSettings;
use crate::rt_loop::LoopSettings;

impl DaemonConfig {
    /// The loop's settings; `lockstep` is the `--lockstep` flag.
    pub fn loop_settings(&self, lockstep: bool) -> LoopSettings {
        LoopSettings {
            period_ns: self.period().0,
            lockstep,
            sensor_deadline_ns: u64::from(self.cycle.sensor_deadline_us) * 1_000,
            lockstep_timeout_ns: u64::from(self.cycle.lockstep_timeout_ms) * 1_000_000,
            sensor_timeout_cycles: self.cycle.sensor_timeout_cycles,
            n_joints: self.n_joints(),
            stop_time_s: self.trajectory.stop_time_s,
        }
    }

    /// Playback's settings: the operator stop's limits are the joints' acceleration and jerk
    /// limits; the streaming play-out from `[trajectory]`.
    pub fn motion_settings(&self) -> MotionSettings {
        let mut motion = MotionSettings {
            stream_delay_s: self.trajectory.stream_delay_s,
            stream_timeout_s: self.trajectory.stream_timeout_s,
            ..MotionSettings::default()
        };
        for (joint_idx, joint) in self.joints.iter().enumerate().take(MAX_JOINTS) {
            motion.stop_limits.qdd_max_rad_s2[joint_idx] = joint.acceleration_limit_rad_s2;
            motion.stop_limits.jerk_max_rad_s3[joint_idx] = joint.jerk_limit_rad_s3;
        }
        motion
    }

    /// The safety monitors' thresholds and the fault reaction.
    pub fn safety_limits(&self) -> SafetyLimits {
        let n = self.n_joints().min(MAX_JOINTS);
        let safety = &self.safety;
        let mut limits = SafetyLimits::minimal(n, self.cycle.sensor_timeout_cycles);
        limits.sensor_max_age_ns = u64::from(safety.sensor_max_age_us) * 1_000;
        limits.encoder_frozen_cycles = safety.encoder_frozen_cycles;
        limits.encoder_frozen_min_velocity_rad_s = safety.encoder_frozen_min_velocity_rad_s;
        limits.period_s = self.period().as_secs_f64();
        if self.backend.kind == crate::config::BackendKind::Can {
            // Counts per joint revolution = motor counts × gear.
            for (joint_idx, axis) in self.backend.axes.iter().enumerate().take(n) {
                let counts_per_joint_rev = f64::from(axis.counts_per_rev) * axis.gear_ratio;
                if counts_per_joint_rev > 0.0 {
                    limits.position_resolution_rad[joint_idx] =
                        core::f64::consts::TAU / counts_per_joint_rev;
                }
            }
        }
        for (joint_idx, joint) in self.joints.iter().enumerate().take(n) {
            limits.q_min_rad[joint_idx] =
                joint.position_limit_rad[0] - safety.position_tolerance_rad;
            limits.q_max_rad[joint_idx] =
                joint.position_limit_rad[1] + safety.position_tolerance_rad;
            limits.qd_max_rad_s[joint_idx] =
                joint.velocity_limit_rad_s * safety.velocity_limit_factor;
        }
        limits.following_error_rad = safety.following_error_rad.to_array(n);
        let rate_hz = f64::from(self.cycle.rate_hz);
        limits.torque_saturation_cycles = (safety.torque_saturation_s * rate_hz).ceil() as u32;
        limits.deadline_misses = safety.deadline_misses;
        limits.deadline_window_cycles = safety.deadline_window_cycles.clamp(1, MAX_DEADLINE_WINDOW);
        limits.stop_accel_rad_s2 = safety.stop_accel_rad_s2.to_array(n);
        limits.stop_jerk_rad_s3 = safety.stop_jerk_rad_s3.to_array(n);
        limits.torque_off_after_stop = safety.torque_off_after_stop;
        limits.rest_velocity_rad_s = safety.rest_velocity_rad_s;
        limits.rest_cycles = safety.rest_cycles.max(1);
        limits.stop_timeout_s = safety.stop_timeout_s;
        limits
    }
}
