//! The daemon's TOML configuration (`/etc/tdcim/tdcimd.toml` by default): loop rate, joints,
//! controller, backend, real-time settings, telemetry. Loading validates everything; errors
//! name the key and say what is allowed.

use std::path::{Path, PathBuf};

use serde::Deserialize;
use tdcim_control::{
    ControllerConfig, ControllerKind, ControllerOptions, JointGains, MAX_JOINTS, Nanos, TableKey,
};

/// Default location of the configuration file.
pub const DEFAULT_CONFIG_PATH: &str = "/etc/tdcim/tdcimd.toml";

/// A configuration that could not be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}: {}{message}", path.display(), key.as_ref().map(|key| format!("key `{key}`: ")).unwrap_or_default())]
pub struct ConfigFileError {
    /// The file.
    pub path: PathBuf,
    /// The dotted key at fault, when known.
    pub key: Option<String>,
    /// What is wrong and what is allowed.
    pub message: String,
}

/// The whole file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DaemonConfig {
    /// `[loop]`: rate and sensor deadline.
    #[serde(rename = "loop", default)]
    pub cycle: LoopSection,
    /// `[controller]`: law, acceleration source, low-pass.
    #[serde(default)]
    pub controller: ControllerSection,
    /// `[[joints]]`: one entry per joint, in bus order.
    pub joints: Vec<JointSection>,
    /// `[backend]`: how the plant is reached.
    #[serde(default)]
    pub backend: BackendSection,
    /// `[rt]`: real-time settings.
    #[serde(default)]
    pub rt: RtSection,
    /// `[telemetry]`.
    #[serde(default)]
    pub telemetry: TelemetrySection,
    /// `[trajectory]`: limits of uploaded trajectories and motion defaults.
    #[serde(default)]
    pub trajectory: TrajectorySection,
    /// `[safety]`: monitor thresholds and fault reactions (see `docs/safety.md`).
    #[serde(default)]
    pub safety: crate::safety_config::SafetySection,
    /// `[recorder]`: the flight recorder.
    #[serde(default)]
    pub recorder: crate::safety_config::RecorderSection,
    /// `[health]`: TDC health warning thresholds.
    #[serde(default)]
    pub health: crate::safety_config::HealthSection,
}

/// `[loop]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoopSection {
    /// Control rate, Hz (1..=10000).
    #[serde(default = "default_rate_hz")]
    pub rate_hz: u32,
    /// Real time: how long into the cycle the RT thread polls for the sensor frame, µs.
    #[serde(default = "default_sensor_deadline_us")]
    pub sensor_deadline_us: u32,
    /// Lockstep: how long the RT thread waits for the plant's answer before counting a miss, ms.
    #[serde(default = "default_lockstep_timeout_ms")]
    pub lockstep_timeout_ms: u32,
    /// Consecutive cycles without a fresh sensor frame that make a fault (torque off).
    #[serde(default = "default_sensor_timeout_cycles")]
    pub sensor_timeout_cycles: u32,
    /// Cycles with a good sensor frame before the daemon reports READY to systemd.
    #[serde(default = "default_ready_after_cycles")]
    pub ready_after_cycles: u32,
}

fn default_rate_hz() -> u32 {
    1000
}
fn default_sensor_deadline_us() -> u32 {
    500
}
fn default_lockstep_timeout_ms() -> u32 {
    200
}
fn default_sensor_timeout_cycles() -> u32 {
    10
}
fn default_ready_after_cycles() -> u32 {
    10
}

impl Default for LoopSection {
    fn default() -> Self {
        LoopSection {
            rate_hz: default_rate_hz(),
            sensor_deadline_us: default_sensor_deadline_us(),
            lockstep_timeout_ms: default_lockstep_timeout_ms(),
            sensor_timeout_cycles: default_sensor_timeout_cycles(),
            ready_after_cycles: default_ready_after_cycles(),
        }
    }
}

/// `[controller]`: the law and the controller's global options (the ones a scenario's
/// `[controller]` sets too, [`ControllerOptions`]). Unknown keys are refused.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerSection {
    /// `"tdc"`, `"tdcim"` or `"pd"`.
    pub kind: ControllerKind,
    /// `accel_source` (`"velocity"` or `"position"`), `tdcim_form` (`"direct"` or
    /// `"internal_model"`), `tde_cutoff_hz` and `accel_cutoff_hz` (omit for none), and
    /// `actuation_delay_cycles`: periods of actuation delay beyond the zero-order hold that
    /// the delay estimate pairs (`docs/can.md`); omit for the backend's: 1 on CAN
    /// (synchronous RPDOs), 0 on iceoryx2.
    pub options: ControllerOptions,
}

/// The keys of `[controller]`, in the order its errors list them.
const CONTROLLER_KEYS: [&str; 6] = [
    "kind",
    ControllerOptions::KEYS[0],
    ControllerOptions::KEYS[1],
    ControllerOptions::KEYS[2],
    ControllerOptions::KEYS[3],
    ControllerOptions::KEYS[4],
];

impl<'de> Deserialize<'de> for ControllerSection {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct SectionVisitor;

        impl<'de> serde::de::Visitor<'de> for SectionVisitor {
            type Value = ControllerSection;

            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("struct ControllerSection")
            }

            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut seq: A,
            ) -> Result<ControllerSection, A::Error> {
                let kind = seq.next_element()?.unwrap_or_else(default_kind);
                let options = ControllerOptions::read_seq(&mut seq)?;
                Ok(ControllerSection { kind, options })
            }

            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                mut map: A,
            ) -> Result<ControllerSection, A::Error> {
                let mut section = ControllerSection::default();
                while let Some(key) = map.next_key_seed(TableKey(&CONTROLLER_KEYS))? {
                    if key == "kind" {
                        section.kind = map.next_value()?;
                    } else {
                        section.options.read_key(key, &mut map)?;
                    }
                }
                Ok(section)
            }
        }

        deserializer.deserialize_struct("ControllerSection", &CONTROLLER_KEYS, SectionVisitor)
    }
}

fn default_kind() -> ControllerKind {
    ControllerKind::Tdcim
}

impl Default for ControllerSection {
    fn default() -> Self {
        ControllerSection {
            kind: default_kind(),
            options: ControllerOptions::default(),
        }
    }
}

/// One `[[joints]]` entry.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointSection {
    /// Name (used in messages and by the client).
    pub name: String,
    /// `[min, max]` position, rad.
    #[serde(default = "default_position_limit")]
    pub position_limit_rad: [f64; 2],
    /// Symmetric velocity limit, rad/s.
    #[serde(default = "default_velocity_limit")]
    pub velocity_limit_rad_s: f64,
    /// Symmetric acceleration limit of uploaded trajectories and of the stop, rad/s² (`inf`
    /// for none).
    #[serde(default = "default_unlimited")]
    pub acceleration_limit_rad_s2: f64,
    /// Jerk limit of uploaded trajectories and of the controlled stop, rad/s³ (`inf` for
    /// none).
    #[serde(default = "default_unlimited")]
    pub jerk_limit_rad_s3: f64,
    /// Symmetric torque limit, Nm (`inf` for none).
    #[serde(default = "default_torque_limit")]
    pub torque_limit_nm: f64,
    /// Constant inertia estimate, kg m², > 0.
    pub mbar: f64,
    /// `[min, max]` of the inertia this joint sees over its workspace, kg m² (rotor x gear²
    /// plus the links, from a datasheet or `tdcim-plant-sim inertia`); with it `mbar` must
    /// keep `|| I - M^-1 Mbar ||_2 < 1`, i.e. `0 < mbar < 2 min`. Omit: not checked.
    #[serde(default)]
    pub inertia_kg_m2: Option<[f64; 2]>,
    /// Derivative gain, 1/s.
    #[serde(default = "default_kd")]
    pub kd: f64,
    /// Proportional gain, 1/s².
    #[serde(default = "default_kp")]
    pub kp: f64,
}

fn default_position_limit() -> [f64; 2] {
    [-core::f64::consts::PI, core::f64::consts::PI]
}
fn default_velocity_limit() -> f64 {
    2.0
}
fn default_torque_limit() -> f64 {
    f64::INFINITY
}
fn default_unlimited() -> f64 {
    f64::INFINITY
}
fn default_kd() -> f64 {
    20.0
}
fn default_kp() -> f64 {
    100.0
}

/// Which transport reaches the plant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BackendKind {
    /// Shared memory with `tdcim-plant-sim serve` (or a bridge speaking the same ABI).
    Iceoryx2,
    /// SocketCAN CiA 402 drives in cyclic synchronous torque mode (`docs/can.md`).
    Can,
}

/// `[backend]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BackendSection {
    /// `"iceoryx2"` or `"can"`.
    #[serde(default = "default_backend")]
    pub kind: BackendKind,
    /// CAN: the SocketCAN interface.
    #[serde(default = "default_interface")]
    pub interface: String,
    /// CAN: node id of each joint's drive, in joint order.
    #[serde(default)]
    pub nodes: Vec<u8>,
    /// CAN: bit rate of the bus, bit/s (for the bus-load check; the interface is set up
    /// outside the daemon).
    #[serde(default = "default_bitrate")]
    pub bitrate: u32,
    /// CAN: map a second TPDO with the velocity actual value (else velocity is the
    /// difference of positions).
    #[serde(default)]
    pub velocity_tpdo: bool,
    /// CAN: cycles in a row without a drive's TPDO that make a fault.
    #[serde(default = "default_miss_limit")]
    pub miss_limit: u32,
    /// CAN: producer heartbeat of every drive, ms (0: off).
    #[serde(default = "default_heartbeat_ms")]
    pub heartbeat_ms: u16,
    /// CAN: a drive's heartbeat missing this long is a fault, ms.
    #[serde(default = "default_heartbeat_timeout_ms")]
    pub heartbeat_timeout_ms: u32,
    /// CAN: time for each bring-up SDO answer, ms.
    #[serde(default = "default_sdo_timeout_ms")]
    pub sdo_timeout_ms: u32,
    /// CAN: time from NMT start until every drive is Operation enabled, ms.
    #[serde(default = "default_enable_timeout_ms")]
    pub enable_timeout_ms: u32,
    /// CAN: `[[backend.axes]]`, the scaling of each joint's drive, in joint order.
    #[serde(default)]
    pub axes: Vec<CanAxisSection>,
    /// Service prefix: services are `<instance>/tdcim/...`; empty for the plain names.
    #[serde(default)]
    pub instance: String,
    /// How long to wait for the plant's services at start, s (0: forever).
    #[serde(default = "default_open_timeout_s")]
    pub open_timeout_s: f64,
}

/// A minute: long enough for a plant started after the daemon (a unit ordering), short enough
/// that a daemon waiting for a plant that never comes ends (systemd restarts it).
fn default_open_timeout_s() -> f64 {
    60.0
}

fn default_backend() -> BackendKind {
    BackendKind::Iceoryx2
}

impl Default for BackendSection {
    fn default() -> Self {
        BackendSection {
            kind: default_backend(),
            interface: default_interface(),
            nodes: Vec::new(),
            bitrate: default_bitrate(),
            velocity_tpdo: false,
            miss_limit: default_miss_limit(),
            heartbeat_ms: default_heartbeat_ms(),
            heartbeat_timeout_ms: default_heartbeat_timeout_ms(),
            sdo_timeout_ms: default_sdo_timeout_ms(),
            enable_timeout_ms: default_enable_timeout_ms(),
            axes: Vec::new(),
            instance: String::new(),
            open_timeout_s: default_open_timeout_s(),
        }
    }
}

/// One `[[backend.axes]]` entry: the scaling of the drive of one joint.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CanAxisSection {
    /// Encoder increments per motor revolution (`0x6064` units).
    pub counts_per_rev: u32,
    /// Motor revolutions per joint revolution.
    pub gear_ratio: f64,
    /// Motor rated torque `0x6076`, mNm (read back from the drive and compared).
    pub rated_torque_mnm: u32,
    /// `identity = { vendor_id = 0x…, product_code = 0x…, revision = 0x… }`: the identity
    /// `0x1018` the drive must report (each key optional); a mismatch fails the bring-up.
    #[serde(default)]
    pub identity: Option<CanIdentityPin>,
}

/// The `identity` pin of one `[[backend.axes]]` entry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CanIdentityPin {
    /// Required vendor id `0x1018:01`.
    pub vendor_id: Option<u32>,
    /// Required product code `0x1018:02`.
    pub product_code: Option<u32>,
    /// Required revision number `0x1018:03`.
    pub revision: Option<u32>,
}

/// Default `backend.interface`.
fn default_interface() -> String {
    "can0".into()
}
/// Default `backend.bitrate`, bit/s.
fn default_bitrate() -> u32 {
    1_000_000
}
/// Default `backend.miss_limit`.
fn default_miss_limit() -> u32 {
    2
}
/// Default `backend.heartbeat_ms`.
fn default_heartbeat_ms() -> u16 {
    100
}
/// Default `backend.heartbeat_timeout_ms`.
fn default_heartbeat_timeout_ms() -> u32 {
    300
}
/// Default `backend.sdo_timeout_ms`.
fn default_sdo_timeout_ms() -> u32 {
    100
}
/// Default `backend.enable_timeout_ms`.
fn default_enable_timeout_ms() -> u32 {
    2000
}

/// `[rt]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RtSection {
    /// SCHED_FIFO priority of the RT thread, 1..=99.
    #[serde(default = "default_priority")]
    pub priority: i32,
    /// CPU the RT thread is pinned to; omit for no pinning.
    #[serde(default)]
    pub cpu: Option<usize>,
    /// `mlockall` at start.
    #[serde(default = "default_true")]
    pub lock_memory: bool,
    /// Hold `/dev/cpu_dma_latency` at 0.
    #[serde(default = "default_true")]
    pub cpu_dma_latency: bool,
    /// Exit when a real-time setting cannot be applied, instead of warning once.
    #[serde(default)]
    pub require_rt: bool,
    /// Stack bytes the RT thread touches before the loop.
    #[serde(default = "default_stack_prefault")]
    pub stack_prefault_bytes: usize,
}

fn default_priority() -> i32 {
    80
}
fn default_true() -> bool {
    true
}
fn default_stack_prefault() -> usize {
    256 * 1024
}

impl Default for RtSection {
    fn default() -> Self {
        RtSection {
            priority: default_priority(),
            cpu: None,
            lock_memory: true,
            cpu_dma_latency: true,
            require_rt: false,
            stack_prefault_bytes: default_stack_prefault(),
        }
    }
}

/// `[telemetry]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TelemetrySection {
    /// Records the RT thread can queue for the gateway (a power of two is not required).
    #[serde(default = "default_ring_capacity")]
    pub ring_capacity: usize,
    /// Buffer of each telemetry subscriber, frames (>= 256).
    #[serde(default = "default_subscriber_buffer")]
    pub subscriber_buffer: usize,
    /// Maximum number of telemetry subscribers at once.
    #[serde(default = "default_max_subscribers")]
    pub max_subscribers: usize,
}

fn default_ring_capacity() -> usize {
    16_384
}
fn default_subscriber_buffer() -> usize {
    1024
}
fn default_max_subscribers() -> usize {
    8
}

impl Default for TelemetrySection {
    fn default() -> Self {
        TelemetrySection {
            ring_capacity: default_ring_capacity(),
            subscriber_buffer: default_subscriber_buffer(),
            max_subscribers: default_max_subscribers(),
        }
    }
}

/// `[trajectory]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrajectorySection {
    /// Largest number of points of an uploaded trajectory.
    #[serde(default = "default_max_points")]
    pub max_points: usize,
    /// Time of the controlled stop (deceleration along the path to rest), s.
    #[serde(default = "default_stop_time")]
    pub stop_time_s: f64,
    /// Largest distance of an uploaded trajectory's first point from the measured position, rad.
    #[serde(default = "default_start_tolerance")]
    pub start_tolerance_rad: f64,
    /// How far ahead of the running trajectory's clock a splice takes effect, s (at least one
    /// cycle).
    #[serde(default = "default_splice_lead")]
    pub splice_lead_s: f64,
    /// Streaming: play-out delay behind the newest setpoint's time, s (two setpoint intervals
    /// of the stream's rate is right: 0.02 s suits 100 Hz and faster).
    #[serde(default = "default_stream_delay")]
    pub stream_delay_s: f64,
    /// Streaming: the stream starves (decelerate to hold) this long after the play-out passed
    /// the newest setpoint, s.
    #[serde(default = "default_stream_timeout")]
    pub stream_timeout_s: f64,
}

fn default_max_points() -> usize {
    8192
}
fn default_stop_time() -> f64 {
    0.5
}
fn default_start_tolerance() -> f64 {
    0.01
}
fn default_splice_lead() -> f64 {
    0.05
}
fn default_stream_delay() -> f64 {
    0.02
}
fn default_stream_timeout() -> f64 {
    0.1
}

impl Default for TrajectorySection {
    fn default() -> Self {
        TrajectorySection {
            max_points: default_max_points(),
            stop_time_s: default_stop_time(),
            start_tolerance_rad: default_start_tolerance(),
            splice_lead_s: default_splice_lead(),
            stream_delay_s: default_stream_delay(),
            stream_timeout_s: default_stream_timeout(),
        }
    }
}

impl DaemonConfig {
    /// Reads and validates a file.
    pub fn load(path: &Path) -> Result<DaemonConfig, ConfigFileError> {
        let text = std::fs::read_to_string(path).map_err(|error| ConfigFileError {
            path: path.to_path_buf(),
            key: None,
            message: format!("cannot read the file: {error}"),
        })?;
        DaemonConfig::parse(path, &text)
    }

    /// Validates a configuration given as text; `path` is only used in messages.
    pub fn parse(path: &Path, text: &str) -> Result<DaemonConfig, ConfigFileError> {
        let config: DaemonConfig = toml::from_str(text).map_err(|error| ConfigFileError {
            path: path.to_path_buf(),
            key: None,
            message: error.to_string().trim_end().replace('\n', "\n  "),
        })?;
        config
            .validate()
            .map_err(|(key, message)| ConfigFileError {
                path: path.to_path_buf(),
                key: Some(key),
                message,
            })?;
        Ok(config)
    }

    fn validate(&self) -> Result<(), (String, String)> {
        let fail = |key: &str, message: String| Err((key.to_string(), message));
        if !(1..=10_000).contains(&self.cycle.rate_hz) {
            return fail(
                "loop.rate_hz",
                format!("{} is invalid, expected 1..=10000", self.cycle.rate_hz),
            );
        }
        let period_us = 1_000_000 / u64::from(self.cycle.rate_hz);
        if u64::from(self.cycle.sensor_deadline_us) >= period_us {
            return fail(
                "loop.sensor_deadline_us",
                format!(
                    "{} is invalid, expected less than the period ({period_us} us)",
                    self.cycle.sensor_deadline_us
                ),
            );
        }
        if self.cycle.sensor_timeout_cycles == 0 {
            return fail(
                "loop.sensor_timeout_cycles",
                "0 is invalid, expected >= 1".into(),
            );
        }
        if self.cycle.lockstep_timeout_ms == 0 {
            return fail(
                "loop.lockstep_timeout_ms",
                "0 is invalid, expected >= 1".into(),
            );
        }
        if self.joints.is_empty() || self.joints.len() > MAX_JOINTS {
            return fail(
                "joints",
                format!(
                    "{} entries, expected 1..={MAX_JOINTS} [[joints]] tables",
                    self.joints.len()
                ),
            );
        }
        for (joint_idx, joint) in self.joints.iter().enumerate() {
            let key = |field: &str| format!("joints[{joint_idx}].{field}");
            if joint.name.is_empty() {
                return fail(&key("name"), "empty, expected a joint name".into());
            }
            if let Some(problem) = joint_name_problem(&joint.name) {
                return fail(
                    &key("name"),
                    format!("`{}` {problem}", joint.name.escape_debug()),
                );
            }
            if self.joints[..joint_idx]
                .iter()
                .any(|other| other.name == joint.name)
            {
                return fail(&key("name"), format!("`{}` is used twice", joint.name));
            }
            let [lower, upper] = joint.position_limit_rad;
            if !(lower.is_finite() && upper.is_finite() && lower < upper) {
                return fail(
                    &key("position_limit_rad"),
                    format!(
                        "[{lower}, {upper}] is invalid, expected finite [min, max] with min < max"
                    ),
                );
            }
            if joint.velocity_limit_rad_s.is_nan() || joint.velocity_limit_rad_s <= 0.0 {
                return fail(
                    &key("velocity_limit_rad_s"),
                    format!(
                        "{} is invalid, expected a number > 0",
                        joint.velocity_limit_rad_s
                    ),
                );
            }
            for (field, value) in [
                ("acceleration_limit_rad_s2", joint.acceleration_limit_rad_s2),
                ("jerk_limit_rad_s3", joint.jerk_limit_rad_s3),
            ] {
                if value.is_nan() || value <= 0.0 {
                    return fail(
                        &key(field),
                        format!("{value} is invalid, expected a number > 0 (or inf)"),
                    );
                }
            }
        }
        for (joint_idx, joint) in self.joints.iter().enumerate() {
            if let Some([min, max]) = joint.inertia_kg_m2
                && !(min.is_finite() && max.is_finite() && min > 0.0 && min <= max)
            {
                return fail(
                    &format!("joints[{joint_idx}].inertia_kg_m2"),
                    format!(
                        "[{min}, {max}] is invalid, expected finite [min, max] with 0 < min <= \
                         max (kg m^2)"
                    ),
                );
            }
        }
        if let Err(error) = self.controller_config().validate() {
            return fail("joints / controller", error.to_string());
        }
        // The gains must give a stable sampled error dynamics at this rate.
        if let Err(error) = tdcim_control::stability::check_rate_bounds(&self.controller_config()) {
            let joint_idx = error.joint_idx();
            let name = self
                .joints
                .get(joint_idx)
                .map_or("?", |joint| joint.name.as_str());
            return fail(
                &format!("joints[{joint_idx}].{}", error.field()),
                format!("joint {name}: {error}"),
            );
        }
        // Mbar against the plant's inertia range (the TDC condition, decoupled), then the
        // closed loop over that range.
        if let Err(error) = self.check_inertia(&self.controller_config()) {
            let field = match error {
                tdcim_control::stability::PlantBoundError::Inertia(_) => "mbar",
                tdcim_control::stability::PlantBoundError::ClosedLoop(_) => "inertia_kg_m2",
            };
            return fail(
                &format!("joints[{}].{field}", error.joint_idx()),
                self.inertia_message(&error),
            );
        }
        if self.backend.kind == BackendKind::Can {
            self.can_settings()?;
        }
        if let Err(error) = tdcim_shm_types::service_name(&self.backend.instance, "tdcim") {
            return fail("backend.instance", error.to_string());
        }
        if !(self.backend.open_timeout_s >= 0.0 && self.backend.open_timeout_s.is_finite()) {
            return fail(
                "backend.open_timeout_s",
                format!(
                    "{} is invalid, expected a number >= 0",
                    self.backend.open_timeout_s
                ),
            );
        }
        if !(1..=99).contains(&self.rt.priority) {
            return fail(
                "rt.priority",
                format!("{} is invalid, expected 1..=99", self.rt.priority),
            );
        }
        if let Some(cpu) = self.rt.cpu {
            let n_cpus = core_affinity::get_core_ids()
                .map(|ids| ids.len())
                .unwrap_or(0);
            if n_cpus > 0 && cpu >= n_cpus {
                return fail(
                    "rt.cpu",
                    format!("{cpu} is invalid, this machine has CPUs 0..={}", n_cpus - 1),
                );
            }
        }
        if self.telemetry.ring_capacity < 16 {
            return fail(
                "telemetry.ring_capacity",
                format!(
                    "{} is invalid, expected >= 16",
                    self.telemetry.ring_capacity
                ),
            );
        }
        if self.telemetry.subscriber_buffer < 256 {
            return fail(
                "telemetry.subscriber_buffer",
                format!(
                    "{} is invalid, expected >= 256",
                    self.telemetry.subscriber_buffer
                ),
            );
        }
        if self.telemetry.max_subscribers == 0 {
            return fail(
                "telemetry.max_subscribers",
                "0 is invalid, expected >= 1".into(),
            );
        }
        if !(2..=1_000_000).contains(&self.trajectory.max_points) {
            return fail(
                "trajectory.max_points",
                format!(
                    "{} is invalid, expected 2..=1000000",
                    self.trajectory.max_points
                ),
            );
        }
        if !(self.trajectory.stop_time_s > 0.0 && self.trajectory.stop_time_s <= 10.0) {
            return fail(
                "trajectory.stop_time_s",
                format!(
                    "{} is invalid, expected a number in (0, 10]",
                    self.trajectory.stop_time_s
                ),
            );
        }
        if self.trajectory.start_tolerance_rad.is_nan()
            || self.trajectory.start_tolerance_rad <= 0.0
        {
            return fail(
                "trajectory.start_tolerance_rad",
                format!(
                    "{} is invalid, expected a number > 0",
                    self.trajectory.start_tolerance_rad
                ),
            );
        }
        let period_s = 1.0 / f64::from(self.cycle.rate_hz.max(1));
        for (key, value, lowest) in [
            (
                "trajectory.splice_lead_s",
                self.trajectory.splice_lead_s,
                period_s,
            ),
            (
                "trajectory.stream_delay_s",
                self.trajectory.stream_delay_s,
                0.0,
            ),
            (
                "trajectory.stream_timeout_s",
                self.trajectory.stream_timeout_s,
                period_s,
            ),
        ] {
            if !(value >= lowest && value <= 10.0) {
                return fail(
                    key,
                    format!("{value} is invalid, expected a number in [{lowest}, 10] s"),
                );
            }
        }
        self.safety.validate(self.joints.len())?;
        self.recorder.validate()?;
        self.health.validate()?;
        Ok(())
    }

    /// Number of joints.
    pub fn n_joints(&self) -> usize {
        self.joints.len()
    }

    /// The control period.
    pub fn period(&self) -> Nanos {
        Nanos(1_000_000_000 / u64::from(self.cycle.rate_hz.max(1)))
    }

    /// The actuation delay the controller pairs: `controller.actuation_delay_cycles`, else the
    /// backend's: 1 on CAN (a synchronous RPDO is latched at the next SYNC, so the torque of
    /// step k acts from step k + 1), 0 on iceoryx2 (the plant applies the command within its
    /// period). `docs/can.md` ("Why TDCIM oscillated over CAN") has the experiment.
    pub fn actuation_delay_cycles(&self) -> u8 {
        self.controller
            .options
            .actuation_delay_cycles
            .unwrap_or(match self.backend.kind {
                BackendKind::Can => 1,
                BackendKind::Iceoryx2 => 0,
            })
    }

    /// Each joint's `inertia_kg_m2`, in joint order.
    pub fn inertia_ranges(&self) -> Vec<Option<[f64; 2]>> {
        self.joints
            .iter()
            .map(|joint| joint.inertia_kg_m2)
            .collect()
    }

    /// The names of the joints without an `inertia_kg_m2` (their Mbar is not checked against
    /// the plant).
    pub fn joints_without_inertia(&self) -> Vec<&str> {
        self.joints
            .iter()
            .filter(|joint| joint.inertia_kg_m2.is_none())
            .map(|joint| joint.name.as_str())
            .collect()
    }

    /// `tdcim_control::stability::check_plant_bounds` of `config` (this file's, or the
    /// `--trajectory` scenario's gains) against this file's inertia ranges: the delay
    /// estimate's norm, then the closed loop over the range.
    pub fn check_inertia(
        &self,
        config: &ControllerConfig,
    ) -> Result<(), tdcim_control::stability::PlantBoundError> {
        tdcim_control::stability::check_plant_bounds(config, &self.inertia_ranges())
    }

    /// The message of a plant bound error, with the joint's name.
    pub fn inertia_message(&self, error: &tdcim_control::stability::PlantBoundError) -> String {
        let name = self
            .joints
            .get(error.joint_idx())
            .map_or("?", |joint| joint.name.as_str());
        format!("joint {name}: {error}")
    }

    /// The controller configuration this file describes (gap threshold: 50 periods).
    pub fn controller_config(&self) -> ControllerConfig {
        let mbar: Vec<f64> = self.joints.iter().map(|joint| joint.mbar).collect();
        let mut config = ControllerConfig::new(self.controller.kind, &mbar);
        self.controller
            .options
            .apply(&mut config, self.actuation_delay_cycles());
        config.nominal_period = self.period();
        config.max_dt = Nanos(self.period().0.saturating_mul(50));
        for (slot, joint) in config.joints.iter_mut().zip(&self.joints) {
            *slot = JointGains {
                mbar: joint.mbar,
                kd: joint.kd,
                kp: joint.kp,
                torque_limit_nm: joint.torque_limit_nm,
            };
        }
        config
    }
}

/// Why `name` cannot be a joint name, if it cannot: it must fit the status report
/// (`JOINT_NAME_MAX_BYTES`) and be usable as a CSV/JSON trajectory column header.
fn joint_name_problem(name: &str) -> Option<String> {
    use tdcim_shm_types::JOINT_NAME_MAX_BYTES;
    if name.len() > JOINT_NAME_MAX_BYTES {
        return Some(format!(
            "is {} bytes, expected at most {JOINT_NAME_MAX_BYTES}",
            name.len()
        ));
    }
    if name == "t" || name.starts_with("qd_") {
        return Some("is reserved for trajectory file columns (`t`, `qd_<joint>`)".into());
    }
    if name.trim() != name || name.chars().any(|c| c.is_control() || c == ',' || c == '"') {
        return Some(
            "is invalid, expected no control characters, commas, quotes or surrounding blanks"
                .into(),
        );
    }
    None
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    const MINIMAL: &str = r#"
[[joints]]
name = "shoulder"
mbar = 0.03

[[joints]]
name = "elbow"
mbar = 0.0058
"#;

    fn parse(text: &str) -> Result<DaemonConfig, ConfigFileError> {
        DaemonConfig::parse(Path::new("t.toml"), text)
    }

    /// Gains that cannot be stable at the rate are refused with the number and the bound
    /// (on main `kd = 2500` at 1 kHz was accepted).
    #[test]
    fn gains_beyond_the_rate_bounds_are_refused() {
        let text = MINIMAL.replace("mbar = 0.0058", "mbar = 0.0058\nkd = 2500.0");
        let error = parse(&text).unwrap_err();
        assert_eq!(error.key.as_deref(), Some("joints[1].kd"));
        assert_eq!(
            error.message,
            "joint elbow: kd 2500 with 1000 Hz: kd*dt = 2.5 exceeds 2.0 (the sampled error \
             dynamics is unstable; bound kd < 2000)"
        );
        let text = MINIMAL.replace("mbar = 0.03", "mbar = 0.03\nkd = 0.0");
        let error = parse(&text).unwrap_err();
        assert_eq!(error.key.as_deref(), Some("joints[0].kd"));
        let text = MINIMAL.replace("mbar = 0.03", "mbar = 0.03\nkp = 4.0e6");
        let error = parse(&text).unwrap_err();
        assert_eq!(error.key.as_deref(), Some("joints[0].kp"));
        assert!(
            error.message.starts_with(
                "joint shoulder: kp 4000000 with 1000 Hz and kd 20: kp*dt^2 = 4 exceeds"
            ),
            "{}",
            error.message
        );
        // Just inside both bounds: accepted.
        let text = MINIMAL.replace("mbar = 0.03", "mbar = 0.03\nkd = 1950.0\nkp = 4.0e4");
        parse(&text).unwrap();
    }

    /// Mbar is checked against the configured inertia range: `0 < mbar < 2 min` (on main any
    /// `mbar > 0` was accepted, e.g. 0.07 on an elbow of 0.031 kg m^2: bang-bang torque).
    #[test]
    fn mbar_beyond_twice_the_smallest_inertia_is_refused() {
        let ranged = MINIMAL
            .replace(
                "mbar = 0.03",
                "mbar = 0.03\ninertia_kg_m2 = [0.2477, 0.3877]",
            )
            .replace(
                "mbar = 0.0058",
                "mbar = 0.0058\ninertia_kg_m2 = [0.031, 0.031]",
            );
        let config = parse(&ranged).unwrap();
        assert!(config.joints_without_inertia().is_empty());
        let error = parse(&ranged.replace("mbar = 0.0058", "mbar = 0.07")).unwrap_err();
        assert_eq!(
            error.to_string(),
            "t.toml: key `joints[1].mbar`: joint elbow: mbar 0.07 with inertia_kg_m2 [0.031, \
             0.031]: || I - M^-1 Mbar ||_2 = 1.2581 is not below 1 (the time-delay estimate is \
             not stable for every inertia in the range; bound 0 < mbar < 0.062 = 2 x the \
             smallest inertia)"
        );
        // Exactly at the bound is refused, just below accepted.
        let error = parse(&ranged.replace("mbar = 0.03\n", "mbar = 0.4954\n")).unwrap_err();
        assert_eq!(error.key.as_deref(), Some("joints[0].mbar"));
        assert!(
            error
                .message
                .starts_with("joint shoulder: mbar 0.4954 with inertia_kg_m2 [0.2477, 0.3877]"),
            "{}",
            error.message
        );
        // Just below it the norm holds, but the closed loop with these gains does not settle
        // at the range's ends: refused by the closed-loop check, keyed to the range.
        let error = parse(&ranged.replace("mbar = 0.03\n", "mbar = 0.4953\n")).unwrap_err();
        assert_eq!(error.key.as_deref(), Some("joints[0].inertia_kg_m2"));
        assert!(
            error.message.starts_with(
                "joint shoulder: mbar 0.4953 with kd 20, kp 100 and inertia_kg_m2 [0.2477, 0.3877]: \
                 on an inertia of "
            ),
            "{}",
            error.message
        );
        parse(&ranged.replace("mbar = 0.03\n", "mbar = 0.3\n")).unwrap();
        // PD has no delay estimate: not checked.
        let pd = format!("[controller]\nkind = \"pd\"\n{ranged}")
            .replace("mbar = 0.0058", "mbar = 0.07");
        parse(&pd).unwrap();
        // Without a range: accepted (existing files keep working), and said.
        let config = parse(MINIMAL).unwrap();
        assert_eq!(config.joints_without_inertia(), ["shoulder", "elbow"]);
        // A range must be a range.
        for (range, shown) in [
            ("[0.0, 0.1]", "[0, 0.1]"),
            ("[0.2, 0.1]", "[0.2, 0.1]"),
            ("[nan, 0.1]", "[NaN, 0.1]"),
            ("[0.1, inf]", "[0.1, inf]"),
        ] {
            let text = MINIMAL.replace(
                "mbar = 0.0058",
                &format!("mbar = 0.0058\ninertia_kg_m2 = {range}"),
            );
            assert_eq!(
                parse(&text).unwrap_err().to_string(),
                format!(
                    "t.toml: key `joints[1].inertia_kg_m2`: {shown} is invalid, expected finite \
                     [min, max] with 0 < min <= max (kg m^2)"
                )
            );
        }
    }

    #[test]
    fn minimal_file_gets_defaults() {
        let config = parse(MINIMAL).unwrap();
        assert_eq!(config.n_joints(), 2);
        assert_eq!(config.period(), Nanos(1_000_000));
        assert_eq!(config.controller.kind, ControllerKind::Tdcim);
        assert_eq!(config.controller_config().max_dt, Nanos(50_000_000));
    }

    #[test]
    fn joint_names_must_fit_the_status_report_and_a_csv_header() {
        let long = "a".repeat(32);
        let cases = [
            (
                long.as_str(),
                format!("t.toml: key `joints[1].name`: `{long}` is 32 bytes, expected at most 31"),
            ),
            (
                "t",
                "t.toml: key `joints[1].name`: `t` is reserved for trajectory file columns \
                 (`t`, `qd_<joint>`)"
                    .to_string(),
            ),
            (
                "a,b",
                "t.toml: key `joints[1].name`: `a,b` is invalid, expected no control \
                 characters, commas, quotes or surrounding blanks"
                    .to_string(),
            ),
        ];
        for (name, expected) in cases {
            let text = MINIMAL.replace("\"elbow\"", &format!("\"{name}\""));
            assert_eq!(parse(&text).unwrap_err().to_string(), expected);
        }
        let fits = "b".repeat(31);
        let config = parse(&MINIMAL.replace("\"elbow\"", &format!("\"{fits}\""))).unwrap();
        assert_eq!(config.joints[1].name, fits);
    }

    /// `[controller]` reads the law and the shared [`ControllerOptions`]; any other key is
    /// refused at the key with every allowed one listed (as serde's derive said it).
    #[test]
    fn controller_keys_are_the_law_and_the_shared_options() {
        let text = format!(
            "[controller]\nkind = \"pd\"\naccel_source = \"position\"\n\
             tdcim_form = \"internal_model\"\ntde_cutoff_hz = 40.0\naccel_cutoff_hz = 80.0\n\
             actuation_delay_cycles = 2\n{MINIMAL}"
        );
        let config = parse(&text).unwrap();
        assert_eq!(config.controller.kind, ControllerKind::Pd);
        let built = config.controller_config();
        assert_eq!(built.accel_source, tdcim_control::AccelSource::Position);
        assert_eq!(built.tdcim_form, tdcim_control::TdcimForm::InternalModel);
        assert_eq!(built.tde_cutoff_hz, Some(40.0));
        assert_eq!(built.accel_cutoff_hz, Some(80.0));
        assert_eq!(built.actuation_delay_cycles, 2);
        let text = format!("[controller]\nkinds = \"pd\"\n{MINIMAL}");
        assert_eq!(
            parse(&text).unwrap_err().to_string(),
            "t.toml: TOML parse error at line 2, column 1\n    |\n  2 | kinds = \"pd\"\n    | \
             ^^^^^\n  unknown field `kinds`, expected one of `kind`, `accel_source`, \
             `tdcim_form`, `tde_cutoff_hz`, `accel_cutoff_hz`, `actuation_delay_cycles`"
        );
    }

    #[test]
    fn unknown_key_is_named() {
        let text = format!("[rt]\npriorty = 3\n{MINIMAL}");
        let message = parse(&text).unwrap_err().to_string();
        assert!(message.contains("unknown field `priorty`"), "{message}");
        assert!(message.contains("priority"), "{message}");
    }

    #[test]
    fn bad_values_name_key_and_allowed_range() {
        let text = format!("[loop]\nrate_hz = 0\n{MINIMAL}");
        assert_eq!(
            parse(&text).unwrap_err().to_string(),
            "t.toml: key `loop.rate_hz`: 0 is invalid, expected 1..=10000"
        );
        let text = MINIMAL.replace("mbar = 0.03", "mbar = -1.0");
        let message = parse(&text).unwrap_err().to_string();
        assert!(
            message.contains("joint 0: mbar = -1 is invalid"),
            "{message}"
        );
        let text = format!("[backend]\nkind = \"can\"\n{MINIMAL}");
        assert!(
            parse(&text)
                .unwrap_err()
                .to_string()
                .contains("backend.nodes")
        );
        let text = format!("[controller]\nkind = \"lqr\"\n{MINIMAL}");
        assert!(parse(&text).unwrap_err().to_string().contains("tdcim"));
    }

    #[test]
    fn lockstep_over_can_waits_for_each_sync_and_needs_the_velocity_tpdo() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/paper-scara-can.toml");
        let shipped = std::fs::read_to_string(&path).unwrap();
        let config = parse(&shipped).unwrap();
        let settings = config.can_settings().unwrap();
        assert!(!settings.lockstep);
        assert_eq!(settings.receive_window_ns, 500_000, "sensor_deadline_us");
        let lockstep = settings.lockstep(200_000_000).unwrap();
        assert!(lockstep.lockstep);
        assert_eq!(lockstep.receive_window_ns, 200_000_000);
        let differenced =
            parse(&shipped.replacen("velocity_tpdo = true", "velocity_tpdo = false", 1)).unwrap();
        let error = differenced
            .can_settings()
            .unwrap()
            .lockstep(200_000_000)
            .unwrap_err();
        assert_eq!(
            error,
            (
                "backend.velocity_tpdo".to_string(),
                "false is invalid with --lockstep, expected true (the velocity differenced from \
                 positions needs SYNCs paced by the clock)"
                    .to_string()
            )
        );
    }

    #[test]
    fn plant_settings_carry_what_the_rt_thread_opens() {
        use crate::backend::{BackendError, PlantSettings};
        let config = parse(&format!("[backend]\ninstance = \"t1\"\n{MINIMAL}")).unwrap();
        assert_eq!(
            config.plant_settings(true).unwrap(),
            PlantSettings::Iceoryx2 {
                instance: "t1".to_string(),
                open_timeout: Some(std::time::Duration::from_secs(60)),
                joint_names: vec!["shoulder".to_string(), "elbow".to_string()],
            }
        );
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/paper-scara-can.toml");
        let shipped = std::fs::read_to_string(&path).unwrap();
        let can = parse(&shipped).unwrap();
        match can.plant_settings(true).unwrap() {
            PlantSettings::Can(settings) => assert!(settings.lockstep),
            other => panic!("{other:?}"),
        }
        // Lockstep refused: the backend's configuration error, as the RT thread reports it.
        let differenced =
            parse(&shipped.replacen("velocity_tpdo = true", "velocity_tpdo = false", 1)).unwrap();
        assert!(matches!(
            differenced.plant_settings(false).unwrap(),
            PlantSettings::Can(_)
        ));
        let error = differenced.plant_settings(true).unwrap_err();
        assert!(matches!(error, BackendError::Can(_)));
        assert!(
            error
                .to_string()
                .contains("backend.velocity_tpdo: false is invalid with --lockstep"),
            "{error}"
        );
    }

    #[test]
    fn can_identity_pin_reaches_the_master_and_bad_keys_are_named() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/paper-scara-can.toml");
        let shipped = std::fs::read_to_string(&path).unwrap();
        let pinned = shipped.replacen(
            "rated_torque_mnm = 3000\n",
            "rated_torque_mnm = 3000\nidentity = { vendor_id = 0x7DC10000, revision = 0x10000 }\n",
            1,
        );
        let config = parse(&pinned).unwrap();
        let settings = config.can_settings().unwrap();
        assert_eq!(
            settings.master.identity_pins[..2],
            [
                Some(tdcim_can::master::IdentityPin {
                    vendor_id: Some(0x7DC1_0000),
                    product_code: None,
                    revision: Some(0x1_0000),
                }),
                None
            ]
        );
        let typo = shipped.replacen(
            "rated_torque_mnm = 3000\n",
            "rated_torque_mnm = 3000\nidentity = { vendor = 1 }\n",
            1,
        );
        let message = parse(&typo).unwrap_err().to_string();
        assert!(message.contains("unknown field `vendor`"), "{message}");
        assert!(message.contains("vendor_id"), "{message}");
    }

    #[test]
    fn the_actuation_delay_defaults_to_the_backend_s_and_an_explicit_value_wins() {
        let config_dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("config");
        let shm = DaemonConfig::load(&config_dir.join("paper-scara.toml")).unwrap();
        assert_eq!(shm.actuation_delay_cycles(), 0);
        assert_eq!(shm.controller_config().actuation_delay_cycles, 0);
        let can_text = std::fs::read_to_string(config_dir.join("paper-scara-can.toml")).unwrap();
        let can = parse(&can_text).unwrap();
        assert_eq!(can.controller_config().actuation_delay_cycles, 1);
        // Without the key, CAN still pairs one period (synchronous RPDOs).
        let implicit: String = can_text
            .lines()
            .filter(|line| !line.starts_with("actuation_delay_cycles"))
            .map(|line| format!("{line}\n"))
            .collect();
        assert!(
            parse(&implicit)
                .unwrap()
                .controller
                .options
                .actuation_delay_cycles
                .is_none()
        );
        assert_eq!(parse(&implicit).unwrap().actuation_delay_cycles(), 1);
        let explicit = implicit.replacen(
            "[controller]\n",
            "[controller]\nactuation_delay_cycles = 0\n",
            1,
        );
        assert_eq!(parse(&explicit).unwrap().actuation_delay_cycles(), 0);
    }

    #[test]
    fn shipped_examples_load() {
        for name in [
            "paper-scara.toml",
            "full-example.toml",
            "paper-scara-can.toml",
        ] {
            let path = Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("config")
                .join(name);
            let config = DaemonConfig::load(&path).unwrap_or_else(|error| panic!("{error}"));
            // Every shipped file carries the inertia ranges, and its Mbar passes them.
            assert!(
                config.joints_without_inertia().is_empty(),
                "{name}: {:?}",
                config.joints_without_inertia()
            );
        }
    }
}
