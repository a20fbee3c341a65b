//! The RT thread's two iceoryx2 ports: the sensor subscriber and the command publisher, with
//! the frozen topology (one publisher, one subscriber, buffer 1, safe overflow).
//!
//! Who creates what: the **plant** (`tdcim-plant-sim serve`, or a hardware bridge) creates the
//! sensor and command services (`open_or_create`), because it stands for the drives on the bus;
//! the daemon only opens them, retrying while they do not exist yet, so either process may start
//! first and the daemon may restart while the plant runs. The daemon creates the telemetry and
//! control services (see `gateway`).
//!
//! The plant declares its pacing and joint count as service attributes
//! (`tdcim_shm_types::PLANT_ATTRIBUTE_MODE`, `PLANT_ATTRIBUTE_JOINTS`); [`open_plant`] refuses a
//! plant whose mode (lockstep / real time) or joint count differs from the daemon's, or that
//! declares neither, before the loop runs a cycle.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
use tdcim_shm_types::{
    COMMAND_SERVICE, CommandFrame, PLANT_ATTRIBUTE_JOINTS, PLANT_ATTRIBUTE_MODE,
    PLANT_MODE_LOCKSTEP, PLANT_MODE_REAL_TIME, SENSOR_SERVICE, SensorFrame, service_name,
};

/// Why the ports could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum BackendError {
    /// A service name could not be built from the instance name.
    #[error("service name: {0}")]
    Name(String),
    /// iceoryx2 refused something.
    #[error("{what}: {detail}")]
    Iceoryx2 {
        /// What was attempted.
        what: String,
        /// iceoryx2's error.
        detail: String,
    },
    /// The plant's services did not appear in time.
    #[error(
        "the plant's services `{0}` did not appear within the open timeout: is `tdcim-plant-sim \
         serve` running with the same --instance?"
    )]
    Timeout(String),
    /// Shutdown was requested while waiting.
    #[error("shutdown requested while waiting for the plant")]
    Cancelled,
    /// The CAN backend could not start (socket, configuration, bring-up of a node).
    #[error("{0}")]
    Can(crate::can_backend::CanBackendError),
    /// The plant is not the one this daemon is configured for (mode or joint count).
    #[error("{0}")]
    PlantMismatch(String),
}

fn iox(what: &str, detail: impl core::fmt::Debug) -> BackendError {
    BackendError::Iceoryx2 {
        what: what.to_string(),
        detail: format!("{detail:?}"),
    }
}

/// The sensor subscriber and command publisher of the RT thread.
pub struct PlantPorts {
    _node: Node<ipc::Service>,
    sensor: Subscriber<ipc::Service, SensorFrame, ()>,
    command: Publisher<ipc::Service, CommandFrame, ()>,
    /// The sensor service's attributes: (key, value) as text.
    attributes: Vec<(String, String)>,
}

/// When the first "waiting for the plant" line comes, and then how often.
const WAIT_REPORT_FIRST: Duration = Duration::from_secs(2);
const WAIT_REPORT_PERIOD: Duration = Duration::from_secs(5);

/// Why a plant service does not open yet, for the operator.
fn open_reason(error: PublishSubscribeOpenError) -> &'static str {
    match error {
        PublishSubscribeOpenError::DoesNotExist => "does not exist (no plant has created it)",
        PublishSubscribeOpenError::HangsInCreation => {
            "hangs in creation (a creator died half-way, or a peer built with other iceoryx2 \
             permissions: docs/iceoryx2-version.md)"
        }
        PublishSubscribeOpenError::IsMarkedForDestruction => "is being removed",
        PublishSubscribeOpenError::ServiceInCorruptedState => "is in a corrupted state",
        _ => "cannot be opened yet",
    }
}

fn retryable(error: PublishSubscribeOpenError) -> bool {
    matches!(
        error,
        PublishSubscribeOpenError::DoesNotExist
            | PublishSubscribeOpenError::HangsInCreation
            | PublishSubscribeOpenError::IsMarkedForDestruction
            | PublishSubscribeOpenError::ServiceInCorruptedState
            | PublishSubscribeOpenError::InternalFailure
    )
}

impl PlantPorts {
    /// Opens the plant's services under `instance`, retrying every 10 ms while they do not
    /// exist; `timeout` `None` waits until `cancel` is set.
    pub fn open(
        instance: &str,
        node_name: &str,
        timeout: Option<Duration>,
        cancel: &AtomicBool,
    ) -> Result<PlantPorts, BackendError> {
        let sensor_name = service_name(instance, SENSOR_SERVICE)
            .map_err(|error| BackendError::Name(error.to_string()))?;
        let command_name = service_name(instance, COMMAND_SERVICE)
            .map_err(|error| BackendError::Name(error.to_string()))?;
        let sensor_name: ServiceName = sensor_name
            .as_str()
            .try_into()
            .map_err(|error| iox("sensor service name", error))?;
        let command_name: ServiceName = command_name
            .as_str()
            .try_into()
            .map_err(|error| iox("command service name", error))?;
        let node = NodeBuilder::new()
            .name(
                &node_name
                    .try_into()
                    .map_err(|error| iox("node name", error))?,
            )
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|error| iox("create node", error))?;
        let started = Instant::now();
        let mut next_report = started + WAIT_REPORT_FIRST;
        let (sensor_service, command_service) = loop {
            let sensor = node
                .service_builder(&sensor_name)
                .publish_subscribe::<SensorFrame>()
                .open();
            let command = node
                .service_builder(&command_name)
                .publish_subscribe::<CommandFrame>()
                .open();
            let why = match (sensor, command) {
                (Ok(sensor), Ok(command)) => break (sensor, command),
                (Err(error), _) | (_, Err(error)) if !retryable(error) => {
                    return Err(iox("open the plant's services", error));
                }
                (Err(error), _) => format!("`{}`: {}", sensor_name.as_str(), open_reason(error)),
                (_, Err(error)) => format!("`{}`: {}", command_name.as_str(), open_reason(error)),
            };
            let timed_out = timeout.is_some_and(|timeout| started.elapsed() > timeout);
            // Never a silent wait: say what is missing, and why, every few seconds and once
            // more when giving up (however late this thread got to run).
            if Instant::now() >= next_report || timed_out {
                next_report += WAIT_REPORT_PERIOD;
                tracing::warn!(
                    "waiting {:.0} s for the plant's services ({why}); is `tdcim-plant-sim serve` \
                     running with --instance `{instance}`? {}",
                    started.elapsed().as_secs_f64(),
                    match timeout {
                        Some(timeout) => format!(
                            "giving up after backend.open_timeout_s = {}",
                            timeout.as_secs_f64()
                        ),
                        None => "backend.open_timeout_s = 0: waiting forever".to_string(),
                    }
                );
            }
            if cancel.load(Ordering::Relaxed) {
                return Err(BackendError::Cancelled);
            }
            if timed_out {
                return Err(BackendError::Timeout(sensor_name.as_str().to_string()));
            }
            std::thread::sleep(Duration::from_millis(10));
        };
        let attributes = sensor_service
            .attributes()
            .iter()
            .map(|attribute| (attribute.key().to_string(), attribute.value().to_string()))
            .collect();
        let sensor = sensor_service
            .subscriber_builder()
            .create()
            .map_err(|error| iox("create the sensor subscriber", error))?;
        let command = command_service
            .publisher_builder()
            .max_loaned_samples(1)
            .create()
            .map_err(|error| {
                iox(
                    "create the command publisher (is another tdcimd running?)",
                    error,
                )
            })?;
        Ok(PlantPorts {
            _node: node,
            sensor,
            command,
            attributes,
        })
    }

    /// The value the plant gave its sensor service for attribute `key`.
    pub fn attribute(&self, key: &str) -> Option<&str> {
        self.attributes
            .iter()
            .find(|(found, _)| found == key)
            .map(|(_, value)| value.as_str())
    }

    /// Refuses a plant paced otherwise than this daemon (`lockstep`) or with another joint
    /// count than `joint_names`; `instance` is for the messages.
    pub fn check_plant(
        &self,
        instance: &str,
        lockstep: bool,
        joint_names: &[String],
    ) -> Result<(), BackendError> {
        let ours = if lockstep {
            PLANT_MODE_LOCKSTEP
        } else {
            PLANT_MODE_REAL_TIME
        };
        let (Some(mode), Some(joints)) = (
            self.attribute(PLANT_ATTRIBUTE_MODE),
            self.attribute(PLANT_ATTRIBUTE_JOINTS),
        ) else {
            return Err(BackendError::PlantMismatch(format!(
                "the plant on instance `{instance}` does not declare its mode and joint count \
                 (service attributes `{PLANT_ATTRIBUTE_MODE}`, `{PLANT_ATTRIBUTE_JOINTS}`; an \
                 older tdcim-plant-sim or bridge?): refusing to run against it"
            )));
        };
        if mode != ours {
            let (flag, other) = if lockstep {
                ("with --lockstep", "without")
            } else {
                ("without --lockstep", "with")
            };
            return Err(BackendError::PlantMismatch(format!(
                "the plant on instance `{instance}` runs {mode}, this tdcimd {ours} (started \
                 {flag}): start both with --lockstep or neither; the plant was started {other} it"
            )));
        }
        if joints != joint_names.len().to_string() {
            return Err(BackendError::PlantMismatch(format!(
                "the plant on instance `{instance}` has {joints} joints, the configuration {} \
                 ({}): refusing to run against it",
                joint_names.len(),
                joint_names.join(", ")
            )));
        }
        Ok(())
    }

    /// Copies the newest pending sensor frame into `out`, dropping older ones; `Ok(false)` when
    /// none is pending. No allocation, no blocking.
    #[inline]
    pub fn poll_newest(&self, out: &mut SensorFrame) -> Result<bool, iceoryx2::port::ReceiveError> {
        let mut got = false;
        while let Some(sample) = self.sensor.receive()? {
            *out = *sample;
            got = true;
        }
        Ok(got)
    }

    /// Publishes one command (loan → write → send). No allocation with iceoryx2 0.9.3.
    #[inline]
    pub fn send(&self, frame: &CommandFrame) -> Result<(), iceoryx2::port::SendError> {
        let sample = self.command.loan_uninit()?;
        sample.write_payload(*frame).send()?;
        Ok(())
    }
}

/// What the RT loop needs from a plant backend, once per cycle and without allocating,
/// blocking or logging: [`PlantPorts`] (iceoryx2) and [`crate::can_backend::CanBackend`]
/// (SocketCAN CiA 402 drives) implement it.
pub trait PlantIo {
    /// Start of a cycle, right after the wake-up (CAN: close the last cycle, SYNC).
    fn begin_cycle(&mut self, now_ns: u64) {
        let _ = now_ns;
    }
    /// Copies a new sensor frame into `out` when one is available; never blocks.
    fn poll_sensor(&mut self, out: &mut SensorFrame) -> bool;
    /// Sends the cycle's command (errors are the backend's to count or report as faults).
    fn send_command(&mut self, frame: &CommandFrame);
    /// A fault the backend raised (sticky), for the monitors.
    fn backend_fault(&self) -> Option<crate::monitors::BackendFault> {
        None
    }
    /// The supervisor is in Fault: stop the drives now (CAN: quick stop); idempotent.
    fn stop(&mut self) {}
    /// The loop ended: torque off and release the drives (CAN: disable, pre-operational).
    fn finish(&mut self) {}
}

impl PlantIo for PlantPorts {
    #[inline]
    fn poll_sensor(&mut self, out: &mut SensorFrame) -> bool {
        matches!(self.poll_newest(out), Ok(true))
    }

    #[inline]
    fn send_command(&mut self, frame: &CommandFrame) {
        // A full or broken port loses this command; the plant's watchdog covers a dead daemon.
        let _ = self.send(frame);
    }
}

/// The backend the RT loop runs against (an enum, so the loop stays free of dynamic
/// dispatch and generics).
pub enum Plant {
    /// iceoryx2 shared memory with `tdcim-plant-sim serve` or a bridge.
    Iceoryx2(PlantPorts),
    /// SocketCAN CiA 402 drives.
    Can(Box<crate::can_backend::CanBackend>),
}

impl From<PlantPorts> for Plant {
    fn from(ports: PlantPorts) -> Plant {
        Plant::Iceoryx2(ports)
    }
}

impl From<crate::can_backend::CanBackend> for Plant {
    fn from(backend: crate::can_backend::CanBackend) -> Plant {
        Plant::Can(Box::new(backend))
    }
}

impl PlantIo for Plant {
    #[inline]
    fn begin_cycle(&mut self, now_ns: u64) {
        match self {
            Plant::Iceoryx2(ports) => ports.begin_cycle(now_ns),
            Plant::Can(can) => can.begin_cycle(now_ns),
        }
    }
    #[inline]
    fn poll_sensor(&mut self, out: &mut SensorFrame) -> bool {
        match self {
            Plant::Iceoryx2(ports) => ports.poll_sensor(out),
            Plant::Can(can) => can.poll_sensor(out),
        }
    }
    #[inline]
    fn send_command(&mut self, frame: &CommandFrame) {
        match self {
            Plant::Iceoryx2(ports) => ports.send_command(frame),
            Plant::Can(can) => can.send_command(frame),
        }
    }
    #[inline]
    fn backend_fault(&self) -> Option<crate::monitors::BackendFault> {
        match self {
            Plant::Iceoryx2(ports) => ports.backend_fault(),
            Plant::Can(can) => can.backend_fault(),
        }
    }
    #[inline]
    fn stop(&mut self) {
        match self {
            Plant::Iceoryx2(ports) => ports.stop(),
            Plant::Can(can) => can.stop(),
        }
    }
    #[inline]
    fn finish(&mut self) {
        match self {
            Plant::Iceoryx2(ports) => ports.finish(),
            Plant::Can(can) => can.finish(),
        }
    }
}

/// What [`open_plant`] opens, built from the configuration once
/// (`DaemonConfig::plant_settings`): the RT thread never sees the configuration.
#[derive(Debug, Clone, PartialEq)]
pub enum PlantSettings {
    /// Shared memory with the plant simulator (or a bridge speaking its ABI).
    Iceoryx2 {
        /// Service prefix (`backend.instance`).
        instance: String,
        /// How long to wait for the plant's services (`None`: forever).
        open_timeout: Option<Duration>,
        /// The daemon's joint names, in order (checked against the plant's).
        joint_names: Vec<String>,
    },
    /// SocketCAN CiA 402 drives, with the lockstep adjustment already applied.
    Can(Box<crate::can_backend::CanSettings>),
}

/// Opens the configured backend: the iceoryx2 ports (waiting for the plant), or the CAN
/// socket followed by the bring-up of every drive to Operation enabled. Runs in the RT
/// thread before its loop; `can_reporter` receives the CAN counters and faults.
pub fn open_plant(
    settings: &PlantSettings,
    lockstep: bool,
    node_name: &str,
    cancel: &AtomicBool,
    can_reporter: Option<crate::can_backend::CanReporter>,
) -> Result<Plant, BackendError> {
    use crate::can_backend::{CanBackend, CanBackendError};
    match settings {
        PlantSettings::Iceoryx2 {
            instance,
            open_timeout,
            joint_names,
        } => {
            let ports = PlantPorts::open(instance, node_name, *open_timeout, cancel)?;
            ports.check_plant(instance, lockstep, joint_names)?;
            Ok(Plant::from(ports))
        }
        PlantSettings::Can(settings) => {
            let mut backend =
                CanBackend::open(settings, can_reporter).map_err(BackendError::Can)?;
            // SDO steps at one per period, plus the enable timeout and a margin (in lockstep
            // a step may wait its whole receive window).
            let step_ns = if settings.lockstep {
                settings.receive_window_ns
            } else {
                settings.master.cycle_period_ns
            };
            let timeout = Duration::from_nanos(
                step_ns * 64
                    + settings.master.enable_timeout_ns
                    + settings.master.sdo_timeout_ns * 4,
            )
            .max(Duration::from_secs(2));
            match backend.bring_up(settings.master.cycle_period_ns, timeout, cancel) {
                Ok(()) => Ok(Plant::from(backend)),
                Err(CanBackendError::Cancelled) => Err(BackendError::Cancelled),
                Err(error) => Err(BackendError::Can(error)),
            }
        }
    }
}
