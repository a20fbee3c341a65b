//! The per-room settings, built once from a validated [`DaemonConfig`]: the RT loop's
//! ([`LoopSettings`]), playback's ([`MotionSettings`]), the safety monitors'
//! ([`SafetyLimits`]), the plant backend's ([`PlantSettings`], with [`CanSettings`] for CAN).
//! The runtime modules (`rt_loop`, `motion`, `monitors`, `backend`, `can_backend`) take these
//! values and never see the configuration.

use std::time::Duration;

use tdcim_can::NodeId;
use tdcim_can::master::{AxisConfig, IdentityPin, MAX_AXES, Master, MasterConfig};
use tdcim_can::scaling::AxisScaling;
use tdcim_control::MAX_JOINTS;

use crate::backend::{BackendError, PlantSettings};
use crate::can_backend::{CanBackendError, CanSettings};
use crate::config::{BackendKind, DaemonConfig};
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
        if self.backend.kind == BackendKind::Can {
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

    /// The CAN backend's settings from `[backend]` (and the loop's period and receive
    /// window), checked; errors name the key.
    pub fn can_settings(&self) -> Result<CanSettings, (String, String)> {
        let config = self;
        let backend = &config.backend;
        let fail = |key: &str, message: String| Err((key.to_string(), message));
        if backend.interface.is_empty() || backend.interface.len() > 15 {
            return fail(
                "backend.interface",
                format!(
                    "`{}` is invalid, expected an interface name of 1..=15 characters",
                    backend.interface
                ),
            );
        }
        let n_joints = config.n_joints();
        if backend.nodes.len() != n_joints {
            return fail(
                "backend.nodes",
                format!(
                    "{} node ids for {n_joints} joints, expected one node id per joint",
                    backend.nodes.len()
                ),
            );
        }
        if n_joints > MAX_AXES {
            return fail(
                "backend.nodes",
                format!("{n_joints} axes, at most {MAX_AXES} per bus"),
            );
        }
        if backend.axes.len() != n_joints {
            return fail(
                "backend.axes",
                format!(
                    "{} [[backend.axes]] entries for {n_joints} joints, expected one per joint",
                    backend.axes.len()
                ),
            );
        }
        let mut axes = Vec::with_capacity(n_joints);
        let mut identity_pins = [None; MAX_AXES];
        for (idx, (&raw, axis)) in backend.nodes.iter().zip(&backend.axes).enumerate() {
            if let Some(pin) = axis.identity {
                identity_pins[idx] = Some(IdentityPin {
                    vendor_id: pin.vendor_id,
                    product_code: pin.product_code,
                    revision: pin.revision,
                });
            }
            let node = match NodeId::new(raw) {
                Ok(node) => node,
                Err(error) => return fail(&format!("backend.nodes[{idx}]"), error.to_string()),
            };
            if backend.nodes[..idx].contains(&raw) {
                return fail(
                    &format!("backend.nodes[{idx}]"),
                    format!("node {raw} is given twice"),
                );
            }
            let scaling =
                match AxisScaling::new(axis.counts_per_rev, axis.gear_ratio, axis.rated_torque_mnm)
                {
                    Ok(scaling) => scaling,
                    Err(error) => return fail(&format!("backend.axes[{idx}]"), error.to_string()),
                };
            axes.push(AxisConfig { node, scaling });
        }
        if !(10_000..=1_000_000).contains(&backend.bitrate) {
            return fail(
                "backend.bitrate",
                format!(
                    "{} is invalid, expected 10000..=1000000 bit/s (classic CAN)",
                    backend.bitrate
                ),
            );
        }
        if backend.miss_limit == 0 {
            return fail("backend.miss_limit", "0 is invalid, expected >= 1".into());
        }
        let period_ns = config.period().0;
        if !period_ns.is_multiple_of(1000) {
            return fail(
                "loop.rate_hz",
                format!(
                    "{} Hz gives a SYNC period of {period_ns} ns, expected a whole number of µs",
                    config.cycle.rate_hz
                ),
            );
        }
        let mut master = MasterConfig::new(period_ns);
        master.velocity_tpdo = backend.velocity_tpdo;
        master.max_missed_tpdo_cycles = backend.miss_limit;
        master.heartbeat_producer_ms = backend.heartbeat_ms;
        master.heartbeat_timeout_ns = u64::from(backend.heartbeat_timeout_ms) * 1_000_000;
        master.sdo_timeout_ns = u64::from(backend.sdo_timeout_ms).max(1) * 1_000_000;
        master.enable_timeout_ns = u64::from(backend.enable_timeout_ms).max(1) * 1_000_000;
        master.identity_pins = identity_pins;
        if let Err(error) = Master::new(master, &axes) {
            return fail("backend", error.to_string());
        }
        let settings = CanSettings {
            interface: backend.interface.clone(),
            bitrate: backend.bitrate,
            axes,
            master,
            receive_window_ns: u64::from(config.cycle.sensor_deadline_us) * 1_000,
            rate_hz: config.cycle.rate_hz,
            lockstep: false,
        };
        if let Err(message) = settings.bus_load() {
            return fail("backend", message);
        }
        Ok(settings)
    }

    /// What the RT thread's [`open_plant`](crate::backend::open_plant) opens; `lockstep` is
    /// the `--lockstep` flag. A CAN configuration that lockstep refuses is the backend's
    /// configuration error, as the RT thread reports it.
    pub fn plant_settings(&self, lockstep: bool) -> Result<PlantSettings, BackendError> {
        match self.backend.kind {
            BackendKind::Iceoryx2 => Ok(PlantSettings::Iceoryx2 {
                instance: self.backend.instance.clone(),
                open_timeout: (self.backend.open_timeout_s > 0.0)
                    .then(|| Duration::from_secs_f64(self.backend.open_timeout_s)),
                joint_names: self.joints.iter().map(|joint| joint.name.clone()).collect(),
            }),
            BackendKind::Can => {
                let config_error = |(key, message): (String, String)| {
                    BackendError::Can(CanBackendError::Config(format!("{key}: {message}")))
                };
                let mut settings = self.can_settings().map_err(config_error)?;
                if lockstep {
                    settings = settings
                        .lockstep(u64::from(self.cycle.lockstep_timeout_ms) * 1_000_000)
                        .map_err(config_error)?;
                }
                Ok(PlantSettings::Can(Box::new(settings)))
            }
        }
    }
}
