//! The SocketCAN backend: CiA 402 drives in cyclic synchronous torque mode, driven by the
//! `tdcim-can` [`Master`] over one SocketCAN socket (a real or virtual CAN interface, or in
//! tests one end of a Unix socketpair wrapped as a socketcan socket).
//!
//! Start-up ([`CanBackend::bring_up`], in the RT thread before its loop): NMT to
//! pre-operational, the SDO configuration of every drive (mode 10, PDO mappings, cycle
//! period, heartbeat, rated torque read back), NMT start and the CiA 402 enable sequence,
//! paced at the loop period, each SDO with its timeout, errors naming the node and object.
//!
//! Per cycle (the RT loop calls [`PlantIo`]): [`PlantIo::begin_cycle`] closes the previous
//! cycle (a receive window that ended without every TPDO counts a miss; RPDOs the loop did
//! not send go out with the last torques), drains what arrived late, and sends SYNC;
//! [`PlantIo::poll_sensor`] reads the socket without blocking (at most
//! [`RX_FRAMES_PER_POLL`] frames per call) and returns a sensor frame once every axis's
//! TPDOs of this SYNC are in; [`PlantIo::send_command`] sends the RPDOs. On the bus, per
//! period: SYNC, TPDOs (sampled at the SYNC), RPDOs (latched by the drives at the next
//! SYNC): one period of latency. Nothing here allocates, blocks or logs: counters go to
//! [`CanStatus`] (atomics) and the first fault into a wait-free ring, both read by the
//! supervisor thread ([`CanMonitor`]).
//!
//! Faults ([`BackendFault`], torque off in the supervisor): EMCY (with the drive's error
//! code), `miss_limit` cycles in a row without a drive's TPDO, heartbeat lost or NMT state
//! change, drive fault or drive leaving Operation enabled, error frames for bus-off or
//! error-passive, and ENOBUFS (the transmit queue is full: frames are not leaving; never
//! retried). On a fault the master quick-stops every drive; on exit ([`PlantIo::finish`])
//! the drives are disabled (disable voltage) and set pre-operational.

use std::io;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::time::Duration;

use tdcim_can::busload::{BusLoad, BusLoadInput, DEFAULT_LOAD_BUDGET};
use tdcim_can::cia402::DriveState;
use tdcim_can::frame::{Cob, FrameBuffer};
use tdcim_can::master::{
    AxisConfig, AxisFault, FrameDisposition, MAX_AXES, Master, MasterConfig, MasterFault,
    MasterPhase,
};
use tdcim_can::socket::{
    CAN_ERR_ALL_CLASSES, CAN_ERR_BUSOFF, CAN_ERR_CRTL, CAN_ERR_CRTL_PASSIVE, RxEvent, SocketLink,
    TxError,
};
use tdcim_can::{CanFrame, NodeId};
use tdcim_shm_types::{
    CommandFrame, JOINT_STATUS_FAULT, JOINT_STATUS_TORQUE_ENABLED, JOINT_STATUS_VALID, MODE_TORQUE,
    PLANT_TORQUE_ENABLED, SensorFrame,
};

use crate::backend::PlantIo;
use crate::monitors::BackendFault;
use crate::sys;

/// Most frames one [`PlantIo::poll_sensor`] call reads (the RT loop polls again until its
/// deadline, so a flood of unrelated frames cannot hold the thread).
pub const RX_FRAMES_PER_POLL: usize = 64;
/// Most frames drained at the start of a cycle (late answers, heartbeats, noise).
pub const RX_FRAMES_PER_CYCLE_START: usize = 256;
/// Error classes the socket subscribes to (`CAN_ERR_*`): TX timeout, lost arbitration,
/// controller, protocol, transceiver, ACK, bus-off, bus error, restarted, counters.
pub const ERROR_MASK: u32 = CAN_ERR_ALL_CLASSES;
/// Frames the master may produce in one call (SYNC or SDOs plus one RPDO per axis).
const OUT_CAPACITY: usize = 4 * MAX_AXES + 8;

// ----------------------------------------------------------------------------------------
// Settings (built from the configuration by `DaemonConfig::can_settings`)
// ----------------------------------------------------------------------------------------

/// Everything the CAN backend needs, validated (`DaemonConfig::can_settings` builds it).
#[derive(Debug, Clone, PartialEq)]
pub struct CanSettings {
    /// SocketCAN interface.
    pub interface: String,
    /// Bit rate the bus runs at (the interface is configured outside the daemon).
    pub bitrate: u32,
    /// One axis per joint, in joint order.
    pub axes: Vec<AxisConfig>,
    /// Master settings (cycle period, heartbeat, timeouts, miss limit, velocity TPDO).
    pub master: MasterConfig,
    /// Receive window after SYNC, ns (`loop.sensor_deadline_us`; in lockstep
    /// `loop.lockstep_timeout_ms`).
    pub receive_window_ns: u64,
    /// Loop rate, Hz (for the bus-load arithmetic).
    pub rate_hz: u32,
    /// Lockstep (`tdcimd --lockstep`): the SYNC is the simulated clock of emulated drives,
    /// so bring-up waits for each SYNC's TPDOs as the loop does (see [`CanSettings::lockstep`]).
    pub lockstep: bool,
}

impl CanSettings {
    /// The settings for lockstep (`tdcimd --lockstep` over CAN): drives that integrate one
    /// period per SYNC, as `tdcim-plant-sim serve --can` does, so that the next SYNC goes out
    /// as soon as the loop has answered instead of on the wall clock. Every SYNC waits up to
    /// `lockstep_timeout_ns` for its TPDOs (a miss after that, as in the loop), bring-up
    /// included. Refused without the velocity TPDO: the master's position difference divides
    /// by the wall-clock time between SYNCs, which lockstep does not keep.
    pub fn lockstep(mut self, lockstep_timeout_ns: u64) -> Result<CanSettings, (String, String)> {
        if !self.master.velocity_tpdo {
            return Err((
                "backend.velocity_tpdo".to_string(),
                "false is invalid with --lockstep, expected true (the velocity differenced \
                 from positions needs SYNCs paced by the clock)"
                    .to_string(),
            ));
        }
        self.receive_window_ns = lockstep_timeout_ns;
        self.lockstep = true;
        Ok(self)
    }

    /// The worst-case bus load of the cyclic traffic, or why it is over budget (both with
    /// the arithmetic).
    pub fn bus_load(&self) -> Result<BusLoad, String> {
        let input = BusLoadInput::cst(
            self.axes.len() as u32,
            self.bitrate,
            self.rate_hz,
            self.master.velocity_tpdo,
        );
        let load = input.compute().map_err(|error| error.to_string())?;
        load.check(DEFAULT_LOAD_BUDGET)
            .map_err(|error| format!("{error}; the arithmetic:\n{load}"))?;
        Ok(load)
    }
}

// ----------------------------------------------------------------------------------------
// Status shared with the supervisor thread
// ----------------------------------------------------------------------------------------

/// Counters of the CAN backend, written by the RT thread once per cycle (Relaxed).
#[derive(Debug, Default)]
pub struct CanStatus {
    /// Data frames received.
    pub rx_frames: AtomicU64,
    /// Frames not for this master (unrelated ids, remote or extended frames).
    pub rx_ignored: AtomicU64,
    /// Frames for our nodes that failed to decode.
    pub rx_malformed: AtomicU64,
    /// Receive errors other than "nothing pending".
    pub rx_errors: AtomicU64,
    /// Error frames received.
    pub error_frames: AtomicU64,
    /// Error frames reporting bus-off.
    pub bus_off: AtomicU64,
    /// Error frames reporting error-passive.
    pub error_passive: AtomicU64,
    /// Frames sent.
    pub tx_frames: AtomicU64,
    /// Frames dropped because the socket buffer was full (EAGAIN).
    pub tx_dropped: AtomicU64,
    /// ENOBUFS (device queue full) events; each drops the rest of its batch.
    pub tx_nobufs: AtomicU64,
    /// Other send errors.
    pub tx_errors: AtomicU64,
    /// SYNCs sent.
    pub syncs: AtomicU64,
    /// Cycles in which at least one axis's TPDO did not arrive in the receive window.
    pub stale_cycles: AtomicU64,
    /// Master phase as a number (0 idle .. 5 disabled).
    pub phase: AtomicU32,
    /// Set when a fault was raised.
    pub faulted: AtomicBool,
}

/// A plain copy of [`CanStatus`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CanCounters {
    /// See [`CanStatus::rx_frames`].
    pub rx_frames: u64,
    /// See [`CanStatus::rx_ignored`].
    pub rx_ignored: u64,
    /// See [`CanStatus::rx_malformed`].
    pub rx_malformed: u64,
    /// See [`CanStatus::rx_errors`].
    pub rx_errors: u64,
    /// See [`CanStatus::error_frames`].
    pub error_frames: u64,
    /// See [`CanStatus::bus_off`].
    pub bus_off: u64,
    /// See [`CanStatus::error_passive`].
    pub error_passive: u64,
    /// See [`CanStatus::tx_frames`].
    pub tx_frames: u64,
    /// See [`CanStatus::tx_dropped`].
    pub tx_dropped: u64,
    /// See [`CanStatus::tx_nobufs`].
    pub tx_nobufs: u64,
    /// See [`CanStatus::tx_errors`].
    pub tx_errors: u64,
    /// See [`CanStatus::syncs`].
    pub syncs: u64,
    /// See [`CanStatus::stale_cycles`].
    pub stale_cycles: u64,
}

impl CanStatus {
    /// Reads every counter.
    pub fn counters(&self) -> CanCounters {
        let get = |counter: &AtomicU64| counter.load(Ordering::Relaxed);
        CanCounters {
            rx_frames: get(&self.rx_frames),
            rx_ignored: get(&self.rx_ignored),
            rx_malformed: get(&self.rx_malformed),
            rx_errors: get(&self.rx_errors),
            error_frames: get(&self.error_frames),
            bus_off: get(&self.bus_off),
            error_passive: get(&self.error_passive),
            tx_frames: get(&self.tx_frames),
            tx_dropped: get(&self.tx_dropped),
            tx_nobufs: get(&self.tx_nobufs),
            tx_errors: get(&self.tx_errors),
            syncs: get(&self.syncs),
            stale_cycles: get(&self.stale_cycles),
        }
    }

    fn publish(&self, counters: &CanCounters, phase: MasterPhase) {
        let set = |counter: &AtomicU64, value: u64| counter.store(value, Ordering::Relaxed);
        set(&self.rx_frames, counters.rx_frames);
        set(&self.rx_ignored, counters.rx_ignored);
        set(&self.rx_malformed, counters.rx_malformed);
        set(&self.rx_errors, counters.rx_errors);
        set(&self.error_frames, counters.error_frames);
        set(&self.bus_off, counters.bus_off);
        set(&self.error_passive, counters.error_passive);
        set(&self.tx_frames, counters.tx_frames);
        set(&self.tx_dropped, counters.tx_dropped);
        set(&self.tx_nobufs, counters.tx_nobufs);
        set(&self.tx_errors, counters.tx_errors);
        set(&self.syncs, counters.syncs);
        set(&self.stale_cycles, counters.stale_cycles);
        self.phase.store(phase_number(phase), Ordering::Relaxed);
    }
}

impl core::fmt::Display for CanCounters {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "rx {} (ignored {}, malformed {}, errors {}), error frames {} (bus-off {}, \
             error-passive {}), tx {} (dropped {}, ENOBUFS {}, errors {}), SYNC {}, cycles with \
             a missing TPDO {}",
            self.rx_frames,
            self.rx_ignored,
            self.rx_malformed,
            self.rx_errors,
            self.error_frames,
            self.bus_off,
            self.error_passive,
            self.tx_frames,
            self.tx_dropped,
            self.tx_nobufs,
            self.tx_errors,
            self.syncs,
            self.stale_cycles
        )
    }
}

fn phase_number(phase: MasterPhase) -> u32 {
    match phase {
        MasterPhase::Idle => 0,
        MasterPhase::Configuring => 1,
        MasterPhase::Enabling => 2,
        MasterPhase::Operational => 3,
        MasterPhase::Stopped => 4,
        MasterPhase::Disabled => 5,
    }
}

/// The first fault of the CAN backend, with everything the master knew (node, code).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CanFault {
    /// The master's fault (EMCY, missing TPDO, heartbeat, drive state, …).
    Master(MasterFault),
    /// A bus fault (bus-off, error-passive, transmit failure).
    Bus(BackendFault),
}

impl core::fmt::Display for CanFault {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            CanFault::Master(fault) => write!(f, "{fault}"),
            CanFault::Bus(BackendFault::BusOff) => f.write_str("CAN bus-off"),
            CanFault::Bus(BackendFault::ErrorPassive) => {
                f.write_str("CAN controller error-passive")
            }
            CanFault::Bus(BackendFault::TxFailed { errno }) if *errno == libc::ENOBUFS => {
                f.write_str("CAN transmit queue full (ENOBUFS): frames are not leaving")
            }
            CanFault::Bus(BackendFault::TxFailed { errno }) => {
                write!(
                    f,
                    "CAN transmit failed: {}",
                    io::Error::from_raw_os_error(*errno)
                )
            }
            CanFault::Bus(other) => write!(f, "{other:?}"),
        }
    }
}

/// The supervisor thread's end: counters and the fault report.
pub struct CanMonitor {
    /// The counters.
    pub status: Arc<CanStatus>,
    faults: rtrb::Consumer<CanFault>,
}

impl CanMonitor {
    /// The next fault report, if one is pending.
    pub fn pop_fault(&mut self) -> Option<CanFault> {
        self.faults.pop().ok()
    }
}

/// The RT thread's end, handed to [`CanBackend`].
pub struct CanReporter {
    status: Arc<CanStatus>,
    faults: rtrb::Producer<CanFault>,
}

/// A connected [`CanMonitor`] / [`CanReporter`] pair (allocates: call at start-up).
pub fn monitor_channel() -> (CanMonitor, CanReporter) {
    let status = Arc::new(CanStatus::default());
    let (producer, consumer) = rtrb::RingBuffer::new(8);
    (
        CanMonitor {
            status: Arc::clone(&status),
            faults: consumer,
        },
        CanReporter {
            status,
            faults: producer,
        },
    )
}

// ----------------------------------------------------------------------------------------
// The backend
// ----------------------------------------------------------------------------------------

/// Why the CAN backend could not start.
#[derive(Debug, thiserror::Error)]
pub enum CanBackendError {
    /// The socket could not be opened or configured.
    #[error("{interface}: {what}: {error}")]
    Socket {
        /// The interface.
        interface: String,
        /// What was attempted.
        what: &'static str,
        /// The OS error.
        error: io::Error,
    },
    /// The master refused the configuration.
    #[error("CAN master configuration: {0}")]
    Config(String),
    /// A drive failed its bring-up (the message names the node and the object).
    #[error("CAN bring-up failed: {0}")]
    BringUp(String),
    /// The drives did not all reach Operation enabled in time.
    #[error("CAN bring-up did not finish within {timeout_s} s ({detail})")]
    BringUpTimeout {
        /// The limit.
        timeout_s: f64,
        /// Progress per node.
        detail: String,
    },
    /// Shutdown was requested during the bring-up.
    #[error("shutdown requested during the CAN bring-up")]
    Cancelled,
}

/// The CAN backend: the master, its socket and the cycle bookkeeping.
pub struct CanBackend {
    socket: SocketLink,
    master: Master,
    nodes: [Option<NodeId>; MAX_AXES],
    out: FrameBuffer<OUT_CAPACITY>,
    n_axes: usize,
    expected_mask: u32,
    received_mask: u32,
    cycle_open: bool,
    commands_sent: bool,
    sync_ns: u64,
    start_ns: u64,
    receive_deadline_ns: u64,
    receive_window_ns: u64,
    lockstep: bool,
    period_ns: u64,
    torques_nm: [f64; MAX_AXES],
    sensor_seq: u64,
    command_seq: u64,
    fault: Option<BackendFault>,
    finished: bool,
    counters: CanCounters,
    reporter: Option<CanReporter>,
    fault_reported: bool,
}

impl CanBackend {
    /// Opens `settings.interface` nonblocking with the error-frame mask set.
    pub fn open(
        settings: &CanSettings,
        reporter: Option<CanReporter>,
    ) -> Result<CanBackend, CanBackendError> {
        let socket = SocketLink::open(&settings.interface, ERROR_MASK).map_err(|error| {
            CanBackendError::Socket {
                interface: settings.interface.clone(),
                what: error.step.what(),
                error: error.error,
            }
        })?;
        CanBackend::from_link(socket, settings, reporter)
    }

    /// Wraps an open socket (for tests: one end of a Unix socketpair, where CAN socket
    /// options do not apply), setting it nonblocking.
    pub fn from_socket(
        socket: socketcan::CanSocket,
        settings: &CanSettings,
        reporter: Option<CanReporter>,
    ) -> Result<CanBackend, CanBackendError> {
        let socket = SocketLink::from_socket(socket).map_err(|error| CanBackendError::Socket {
            interface: settings.interface.clone(),
            what: tdcim_can::socket::OpenStep::Nonblocking.what(),
            error,
        })?;
        CanBackend::from_link(socket, settings, reporter)
    }

    fn from_link(
        socket: SocketLink,
        settings: &CanSettings,
        reporter: Option<CanReporter>,
    ) -> Result<CanBackend, CanBackendError> {
        let master = Master::new(settings.master, &settings.axes)
            .map_err(|error| CanBackendError::Config(error.to_string()))?;
        let n_axes = settings.axes.len();
        let mut expected_mask = (1u32 << n_axes) - 1;
        if settings.master.velocity_tpdo {
            expected_mask |= expected_mask << MAX_AXES;
        }
        let mut nodes = [None; MAX_AXES];
        for (slot, axis) in nodes.iter_mut().zip(&settings.axes) {
            *slot = Some(axis.node);
        }
        Ok(CanBackend {
            socket,
            master,
            nodes,
            out: FrameBuffer::new(),
            n_axes,
            expected_mask,
            received_mask: 0,
            cycle_open: false,
            commands_sent: true,
            sync_ns: 0,
            start_ns: 0,
            receive_deadline_ns: 0,
            receive_window_ns: settings.receive_window_ns,
            lockstep: settings.lockstep,
            period_ns: settings.master.cycle_period_ns,
            torques_nm: [0.0; MAX_AXES],
            sensor_seq: 0,
            command_seq: 0,
            fault: None,
            finished: false,
            counters: CanCounters::default(),
            reporter,
            fault_reported: false,
        })
    }

    /// The master (phase, feedback, fault).
    pub fn master(&self) -> &Master {
        &self.master
    }

    /// The counters.
    pub fn counters(&self) -> CanCounters {
        self.counters
    }

    /// The first CAN fault in full (node, code), if any.
    pub fn can_fault(&self) -> Option<CanFault> {
        match (self.master.fault(), self.fault) {
            (Some(fault), _) => Some(CanFault::Master(fault)),
            (None, Some(fault)) => Some(CanFault::Bus(fault)),
            (None, None) => None,
        }
    }

    /// One bring-up cycle at `now_ns`, then the receive window is the caller's: call
    /// [`CanBackend::poll_at`] until the window ends and [`CanBackend::end_cycle_at`].
    /// Returns the master's phase; a fault is an error naming the node and the object.
    pub fn bring_up_step(&mut self, now_ns: u64) -> Result<MasterPhase, CanBackendError> {
        if let Some(fault) = self.master.fault() {
            return Err(CanBackendError::BringUp(fault.to_string()));
        }
        if let Some(fault) = self.can_fault() {
            return Err(CanBackendError::BringUp(fault.to_string()));
        }
        self.begin_cycle_at(now_ns);
        Ok(self.master.phase())
    }

    /// Closes a cycle that the sensor poll did not close: counts the miss (collect
    /// feedback) and sends the RPDOs with the last torques if none went out.
    pub fn end_cycle_at(&mut self, now_ns: u64) {
        if self.cycle_open {
            self.collect(now_ns);
        }
        if !self.commands_sent {
            self.send_rpdos(now_ns);
        }
    }

    /// The start-up: paced at the loop period on the monotonic clock, until every drive is
    /// Operation enabled; `timeout` bounds the whole bring-up; `cancel` aborts it.
    pub fn bring_up(
        &mut self,
        period_ns: u64,
        timeout: Duration,
        cancel: &AtomicBool,
    ) -> Result<(), CanBackendError> {
        let start_ns = sys::monotonic_ns();
        let timeout_ns = timeout.as_nanos() as u64;
        let mut deadline_ns = start_ns;
        let mut scratch = SensorFrame::zeroed();
        loop {
            if cancel.load(Ordering::Relaxed) {
                return Err(CanBackendError::Cancelled);
            }
            let now_ns = sys::monotonic_ns();
            if now_ns.saturating_sub(start_ns) > timeout_ns {
                return Err(CanBackendError::BringUpTimeout {
                    timeout_s: timeout.as_secs_f64(),
                    detail: self.progress(),
                });
            }
            let phase = self.bring_up_step(now_ns)?;
            if phase == MasterPhase::Operational && self.master.fault().is_none() {
                // Operation enabled everywhere; the RT loop carries on from the next SYNC.
                self.end_cycle_at(sys::monotonic_ns());
                self.log_identities();
                return Ok(());
            }
            // A cyclic step waits for its TPDOs within the receive window: at most a period
            // on the clock, the whole window in lockstep (the drives answer the SYNC, not the
            // clock). SDO steps take one period.
            let window_ns = if self.lockstep && self.cycle_open {
                self.receive_window_ns
            } else {
                self.receive_window_ns.max(100_000).min(period_ns)
            };
            let window_end_ns = now_ns + window_ns;
            while sys::monotonic_ns() < window_end_ns {
                if self.poll_at(sys::monotonic_ns(), &mut scratch) {
                    break;
                }
                std::thread::sleep(Duration::from_micros(100));
            }
            self.end_cycle_at(sys::monotonic_ns());
            deadline_ns += period_ns;
            let now_ns = sys::monotonic_ns();
            if deadline_ns > now_ns {
                std::thread::sleep(Duration::from_nanos(deadline_ns - now_ns));
            } else {
                deadline_ns = now_ns;
            }
        }
    }

    /// Logs what each drive said about itself at bring-up: `0x1018` and `0x1008`.
    fn log_identities(&self) {
        for axis_idx in 0..self.n_axes {
            let (Some(node), Some(identity)) =
                (self.node_of(axis_idx), self.master.identity(axis_idx))
            else {
                continue;
            };
            let name = match self.master.device_name(axis_idx) {
                Some(bytes) => format!("{:?}", String::from_utf8_lossy(bytes)),
                None => "none".to_string(),
            };
            tracing::info!("CAN node {node} (axis {axis_idx}): {identity}, device name {name}");
        }
    }

    /// Bring-up progress per node, for messages.
    pub fn progress(&self) -> String {
        let mut parts = Vec::new();
        for axis_idx in 0..self.n_axes {
            let feedback = self.master.feedback()[axis_idx];
            let (step, n_steps) = self.master.bring_up_progress(axis_idx).unwrap_or((0, 0));
            parts.push(format!(
                "axis {axis_idx}: SDO step {step}/{n_steps}, drive state {}",
                feedback
                    .drive_state
                    .map(|state| state.to_string())
                    .unwrap_or_else(|| "unknown".into())
            ));
        }
        format!("phase {:?}; {}", self.master.phase(), parts.join("; "))
    }

    /// Start of a cycle at `now_ns`: closes the previous one, drains late frames, SYNC.
    pub fn begin_cycle_at(&mut self, now_ns: u64) {
        if self.finished {
            return;
        }
        if self.start_ns == 0 {
            self.start_ns = now_ns;
        }
        self.end_cycle_at(now_ns);
        // Anything pending now answers an earlier SYNC (or is not a PDO): handled before the
        // SYNC, which clears the master's TPDO slots.
        self.drain(now_ns, RX_FRAMES_PER_CYCLE_START);
        self.out.clear();
        let cyclic_before = matches!(
            self.master.phase(),
            MasterPhase::Enabling | MasterPhase::Operational | MasterPhase::Stopped
        );
        let _ = self.master.begin_cycle(now_ns, &mut self.out);
        let cyclic = matches!(
            self.master.phase(),
            MasterPhase::Enabling | MasterPhase::Operational | MasterPhase::Stopped
        );
        self.transmit(now_ns);
        if cyclic {
            self.counters.syncs += 1;
            self.sync_ns = now_ns;
            self.received_mask = 0;
            self.cycle_open = true;
            self.commands_sent = false;
            self.receive_deadline_ns = now_ns + self.receive_window_ns;
        } else {
            let _ = cyclic_before;
            self.cycle_open = false;
            self.commands_sent = true;
        }
        self.check_faults();
        self.publish();
    }

    /// Reads what is pending (at most [`RX_FRAMES_PER_POLL`] frames); true with `out`
    /// filled when every axis's TPDOs of this SYNC arrived. When the receive window has
    /// passed without them, the cycle is closed as a miss and false is returned.
    pub fn poll_at(&mut self, now_ns: u64, out: &mut SensorFrame) -> bool {
        if self.finished {
            return false;
        }
        self.drain(now_ns, RX_FRAMES_PER_POLL);
        self.check_faults();
        if !self.cycle_open {
            return false;
        }
        if self.received_mask & self.expected_mask == self.expected_mask {
            self.collect(now_ns);
            let status = self.master.status();
            if status.n_stale_axes == 0 {
                self.fill_sensor(out);
                return true;
            }
            return false;
        }
        if now_ns >= self.receive_deadline_ns {
            self.collect(now_ns);
        }
        false
    }

    /// Sends the RPDOs for `frame` (torque per joint in `MODE_TORQUE`, else 0).
    pub fn send_command_at(&mut self, now_ns: u64, frame: &CommandFrame) {
        if self.finished {
            return;
        }
        for axis_idx in 0..self.n_axes {
            let torque = frame.torque_nm[axis_idx];
            self.torques_nm[axis_idx] = if frame.mode == MODE_TORQUE
                && frame.is_joint_enabled(axis_idx)
                && torque.is_finite()
            {
                torque
            } else {
                0.0
            };
        }
        self.command_seq = frame.seq;
        if self.cycle_open {
            // The loop computed without this cycle's feedback (it never does over CAN; kept
            // for safety): close the window first so misses are counted.
            self.collect(now_ns);
        }
        if !self.commands_sent {
            self.send_rpdos(now_ns);
        }
        self.check_faults();
        self.publish();
    }

    /// Quick stop of every drive (torque 0) from the next RPDOs on; idempotent.
    pub fn stop_at(&mut self, now_ns: u64) {
        let _ = now_ns;
        if self.master.phase() != MasterPhase::Stopped {
            self.master.request_stop();
        }
    }

    /// Disable on exit: disable voltage, SYNC, NMT pre-operational; idempotent.
    pub fn finish_at(&mut self, now_ns: u64) {
        if self.finished {
            return;
        }
        self.out.clear();
        let _ = self.master.shutdown(now_ns, &mut self.out);
        self.transmit(now_ns);
        self.finished = true;
        self.publish();
    }

    fn collect(&mut self, now_ns: u64) {
        let status = self.master.collect_feedback(now_ns);
        if status.n_stale_axes > 0 {
            self.counters.stale_cycles += 1;
        }
        self.cycle_open = false;
    }

    fn send_rpdos(&mut self, now_ns: u64) {
        self.out.clear();
        let n_axes = self.n_axes;
        let torques = self.torques_nm;
        let _ = self
            .master
            .send_commands(now_ns, &torques[..n_axes], &mut self.out);
        self.transmit(now_ns);
        self.commands_sent = true;
    }

    fn fill_sensor(&mut self, out: &mut SensorFrame) {
        self.sensor_seq += 1;
        let n = self.n_axes;
        *out = SensorFrame::new(n as u16);
        out.seq = self.sensor_seq;
        out.monotonic_ns = self.sync_ns;
        // The nominal SYNC time: one period per SYNC (the lockstep time base).
        out.sim_time_ns = self.counters.syncs.saturating_mul(self.period_ns);
        out.applied_command_seq = self.command_seq;
        let operational = self.master.phase() == MasterPhase::Operational;
        out.plant_status = if operational { PLANT_TORQUE_ENABLED } else { 0 };
        for (axis_idx, feedback) in self.master.feedback().iter().enumerate().take(n) {
            out.q_rad[axis_idx] = feedback.position_rad;
            out.qd_rad_s[axis_idx] = feedback.velocity_rad_s;
            out.tau_measured_nm[axis_idx] = feedback.torque_nm;
            let mut status = JOINT_STATUS_VALID;
            match feedback.drive_state {
                Some(DriveState::OperationEnabled) => status |= JOINT_STATUS_TORQUE_ENABLED,
                Some(DriveState::Fault | DriveState::FaultReactionActive) => {
                    status |= JOINT_STATUS_FAULT
                }
                _ => {}
            }
            out.joint_status[axis_idx] = status;
        }
    }

    /// Reads up to `budget` frames without blocking and hands them to the master.
    fn drain(&mut self, now_ns: u64, budget: usize) {
        for _ in 0..budget {
            let event = match self.socket.try_recv() {
                Ok(Some(event)) => event,
                Ok(None) => return,
                Err(_) => {
                    self.counters.rx_errors += 1;
                    return;
                }
            };
            match event {
                RxEvent::Data(frame) => {
                    self.counters.rx_frames += 1;
                    self.on_frame(&frame, now_ns);
                }
                RxEvent::Error { class_bits, data } => {
                    self.counters.error_frames += 1;
                    let controller = data[1];
                    if class_bits & CAN_ERR_BUSOFF != 0 {
                        self.counters.bus_off += 1;
                        self.raise(BackendFault::BusOff);
                    } else if class_bits & CAN_ERR_CRTL != 0
                        && controller & CAN_ERR_CRTL_PASSIVE != 0
                    {
                        self.counters.error_passive += 1;
                        self.raise(BackendFault::ErrorPassive);
                    }
                }
                // Remote, extended, or a standard data frame that does not decode.
                RxEvent::Foreign => {
                    self.counters.rx_frames += 1;
                    self.counters.rx_ignored += 1;
                }
            }
        }
    }

    fn on_frame(&mut self, frame: &CanFrame, now_ns: u64) {
        match self.master.handle_frame(frame, now_ns) {
            FrameDisposition::Consumed => {
                if let Cob::Tpdo { pdo_number, node } = frame.cob()
                    && let Some(axis_idx) = self.axis_of(node)
                {
                    match pdo_number {
                        1 => self.received_mask |= 1 << axis_idx,
                        2 => self.received_mask |= 1 << (axis_idx + MAX_AXES),
                        _ => {}
                    }
                }
            }
            FrameDisposition::Ignored => self.counters.rx_ignored += 1,
            FrameDisposition::Malformed => self.counters.rx_malformed += 1,
        }
    }

    fn axis_of(&self, node: NodeId) -> Option<usize> {
        (0..self.n_axes).find(|&axis_idx| self.node_of(axis_idx) == Some(node))
    }

    fn node_of(&self, axis_idx: usize) -> Option<NodeId> {
        self.nodes.get(axis_idx).copied().flatten()
    }

    /// Writes the master's frames; ENOBUFS is a bus fault and drops the rest of the batch
    /// (no retry), EAGAIN drops the rest of the batch and is counted.
    fn transmit(&mut self, _now_ns: u64) {
        for frame_idx in 0..self.out.len() {
            let frame = self.out.as_slice()[frame_idx];
            match self.socket.send(&frame) {
                Ok(()) => self.counters.tx_frames += 1,
                Err(TxError::Unconvertible) => self.counters.tx_errors += 1,
                Err(TxError::NoBufs) => {
                    self.counters.tx_nobufs += 1;
                    self.raise(BackendFault::TxFailed {
                        errno: libc::ENOBUFS,
                    });
                    break;
                }
                Err(TxError::WouldBlock) => {
                    self.counters.tx_dropped += (self.out.len() - frame_idx) as u64;
                    break;
                }
                Err(TxError::Io(error)) => {
                    self.counters.tx_errors += 1;
                    self.raise(BackendFault::TxFailed {
                        errno: error.raw_os_error().unwrap_or(0),
                    });
                    break;
                }
            }
        }
        self.out.clear();
    }

    fn raise(&mut self, fault: BackendFault) {
        if self.fault.is_none() {
            self.fault = Some(fault);
        }
        self.master.request_stop();
    }

    /// Maps the master's fault into the backend fault (once) and reports it.
    fn check_faults(&mut self) {
        if self.fault.is_none()
            && let Some(fault) = self.master.fault()
        {
            self.fault = Some(self.backend_fault_of(fault));
        }
        if !self.fault_reported
            && let Some(fault) = self.can_fault()
        {
            self.fault_reported = true;
            if let Some(reporter) = self.reporter.as_mut() {
                reporter.status.faulted.store(true, Ordering::Release);
                let _ = reporter.faults.push(fault);
            }
        }
    }

    fn backend_fault_of(&self, fault: MasterFault) -> BackendFault {
        let MasterFault::Axis(node_fault) = fault else {
            return BackendFault::DriveState {
                joint: 0,
                statusword: 0,
            };
        };
        let joint = self.axis_of(node_fault.node).unwrap_or(0) as u8;
        match node_fault.fault {
            AxisFault::Emergency { error_code, .. } => BackendFault::Emergency {
                joint,
                code: error_code,
            },
            AxisFault::HeartbeatTimeout => BackendFault::HeartbeatLost { joint },
            AxisFault::TpdoMissing { missed_cycles } => BackendFault::PdoMissing {
                joint,
                cycles: missed_cycles,
            },
            AxisFault::NoTpdoAfterStart { window_ms } => BackendFault::PdoMissing {
                joint,
                cycles: u32::try_from(window_ms * 1_000_000 / self.period_ns.max(1))
                    .unwrap_or(u32::MAX),
            },
            AxisFault::NmtStateChanged { state } => BackendFault::NmtState {
                joint,
                state: state.byte(),
            },
            AxisFault::DriveFault { statusword }
            | AxisFault::UnexpectedDriveState { statusword } => {
                BackendFault::DriveState { joint, statusword }
            }
            _ => BackendFault::DriveState {
                joint,
                statusword: 0,
            },
        }
    }

    fn publish(&self) {
        if let Some(reporter) = self.reporter.as_ref() {
            reporter.status.publish(&self.counters, self.master.phase());
        }
    }
}

impl Drop for CanBackend {
    fn drop(&mut self) {
        if !self.finished && self.master.phase() != MasterPhase::Idle {
            self.finish_at(sys::monotonic_ns());
        }
    }
}

impl PlantIo for CanBackend {
    #[inline]
    fn begin_cycle(&mut self, now_ns: u64) {
        self.begin_cycle_at(now_ns);
    }

    #[inline]
    fn poll_sensor(&mut self, out: &mut SensorFrame) -> bool {
        self.poll_at(sys::monotonic_ns(), out)
    }

    #[inline]
    fn send_command(&mut self, frame: &CommandFrame) {
        self.send_command_at(sys::monotonic_ns(), frame);
    }

    #[inline]
    fn backend_fault(&self) -> Option<BackendFault> {
        self.fault
    }

    #[inline]
    fn stop(&mut self) {
        self.stop_at(sys::monotonic_ns());
    }

    #[inline]
    fn finish(&mut self) {
        self.finish_at(sys::monotonic_ns());
    }
}
