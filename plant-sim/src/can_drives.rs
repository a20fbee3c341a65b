//! Simulated CiA 402 drives on a CAN bus: one [`DriveEmulator`] per node, the scenario's
//! plant driven by the drives' applied torques, over a [`CanLink`] (a real SocketCAN socket,
//! or a Unix socketpair wrapped as one for tests without kernel CAN).
//!
//! The plant advances in lockstep with the bus: on every SYNC the sensors are read (the
//! TPDOs sent in answer to that SYNC carry this measurement and the torque in force), the
//! drives apply the RPDOs received since the previous SYNC, and the plant integrates one
//! scenario period under the drives' applied torques. So a run is deterministic whatever the
//! emulation speed (the VM), and the master's SYNC period is the simulated period.
//!
//! Simulation control objects, served by this module on top of the drive's SDO server:
//! - `0x2F00:00` (u16, write): inject a drive fault with that error code (EMCY follows);
//! - `0x2F01:00` (u8, write): 1 mutes the drive after the acknowledgement (it neither
//!   receives nor sends: "the drive stops answering"), 0 unmutes it (only via the API).

use std::io;
use std::time::{Duration, Instant};

use anyhow::Context;
use tdcim_can::emulator::{DriveEmulator, DriveEmulatorConfig};
use tdcim_can::frame::{COB_SYNC, FrameBuffer, FrameSink};
use tdcim_can::scaling::AxisScaling;
use tdcim_can::sdo::{
    ObjectAddress, SdoAbortCode, SdoRequest, SdoResponse, decode_request, encode_response,
};
use tdcim_can::socket::{
    CAN_ERR_ALL_CLASSES, CAN_ERR_BUSOFF, CAN_ERR_LOSTARB, CAN_ERR_TRX, OpenStep, RxEvent,
    SocketLink, TxError,
};
use tdcim_can::{CanFrame, NodeId};
use tdcim_control::{JointArray, MAX_JOINTS, Nanos};

use crate::drive::DriveChain;
use crate::offline::Rig;
use crate::scenario::Scenario;

/// Object that injects a drive fault: write the error code (u16).
pub const OBJ_SIM_INJECT_FAULT: u16 = 0x2F00;
/// Object that mutes the drive: write 1 (u8).
pub const OBJ_SIM_MUTE: u16 = 0x2F01;
/// Encoder increments per motor revolution of the simulated drives.
pub const DEFAULT_COUNTS_PER_MOTOR_REV: u32 = 4096;
/// Motor revolutions per joint revolution of the simulated drives.
pub const DEFAULT_GEAR_RATIO: f64 = 10.0;
/// Rated motor torque `0x6076` of the simulated drives, mNm.
pub const DEFAULT_RATED_TORQUE_MNM: u32 = 3000;
/// Drive-side watchdog of the simulated drives (generous: the VM's timing is emulated).
pub const DEFAULT_WATCHDOG_TIMEOUT_NS: u64 = 100_000_000;
/// Error classes the socket subscribes to (`CAN_ERR_*`: TX timeout, controller, protocol,
/// ACK, bus-off, bus error, restarted, counters): all but lost arbitration and transceiver.
pub const ERROR_MASK: u32 = CAN_ERR_ALL_CLASSES & !(CAN_ERR_LOSTARB | CAN_ERR_TRX);

/// Frames a drive may emit for one received frame or tick.
const OUT_CAPACITY: usize = 16;

/// A CAN endpoint the drives talk through.
pub trait CanLink {
    /// Sends one frame without blocking.
    fn send(&mut self, frame: &CanFrame) -> Result<(), TxError>;
    /// Waits up to `timeout` for one event; `Ok(None)` when none arrived.
    fn recv_timeout(&mut self, timeout: Duration) -> io::Result<Option<RxEvent>>;
}

/// Opens `iface` for the drives: nonblocking, with the error-frame mask [`ERROR_MASK`] set.
pub fn open_link(iface: &str) -> anyhow::Result<SocketLink> {
    SocketLink::open(iface, ERROR_MASK).map_err(|error| {
        let context = match error.step {
            OpenStep::Open => format!("opening CAN interface {iface}"),
            step => format!("{iface}: {}", step.what()),
        };
        anyhow::Error::new(error.error).context(context)
    })
}

impl CanLink for SocketLink {
    fn send(&mut self, frame: &CanFrame) -> Result<(), TxError> {
        SocketLink::send(self, frame)
    }

    fn recv_timeout(&mut self, timeout: Duration) -> io::Result<Option<RxEvent>> {
        SocketLink::recv_timeout(self, timeout)
    }
}

/// Configuration of the simulated drives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CanDrivesConfig {
    /// Scaling of every drive.
    pub scaling: AxisScaling,
    /// Drive-side watchdog (no SYNC or RPDO for this long → quick stop, torque off).
    pub watchdog_timeout_ns: u64,
}

impl CanDrivesConfig {
    /// The defaults: [`DEFAULT_COUNTS_PER_MOTOR_REV`], [`DEFAULT_GEAR_RATIO`],
    /// [`DEFAULT_RATED_TORQUE_MNM`], [`DEFAULT_WATCHDOG_TIMEOUT_NS`].
    pub fn new() -> anyhow::Result<CanDrivesConfig> {
        let scaling = AxisScaling::new(
            DEFAULT_COUNTS_PER_MOTOR_REV,
            DEFAULT_GEAR_RATIO,
            DEFAULT_RATED_TORQUE_MNM,
        )
        .map_err(|error| anyhow::anyhow!("drive scaling: {error}"))?;
        Ok(CanDrivesConfig {
            scaling,
            watchdog_timeout_ns: DEFAULT_WATCHDOG_TIMEOUT_NS,
        })
    }

    /// The scenario's drives: the scaling of its `[drive]` section, else [`Self::new`]'s.
    pub fn for_scenario(scenario: &Scenario) -> anyhow::Result<CanDrivesConfig> {
        let mut config = CanDrivesConfig::new()?;
        if let Some(drive) = &scenario.drive {
            config.scaling = drive.scaling().map_err(|error| {
                anyhow::anyhow!("{}: key `drive`: {error}", scenario.path.display())
            })?;
        }
        Ok(config)
    }
}

/// Counters of the drive side of the bus.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CanDrivesStats {
    /// Data frames received.
    pub n_rx_frames: u64,
    /// Error frames received.
    pub n_rx_error_frames: u64,
    /// Error frames with the bus-off class.
    pub n_rx_bus_off: u64,
    /// Remote or extended frames (ignored).
    pub n_rx_foreign: u64,
    /// Frames sent.
    pub n_tx_frames: u64,
    /// Frames dropped because the socket buffer was full.
    pub n_tx_would_block: u64,
    /// ENOBUFS bus faults (each drops the rest of its batch; nothing is retried).
    pub n_tx_nobufs: u64,
    /// Other send errors.
    pub n_tx_errors: u64,
    /// Plant periods integrated (one per SYNC).
    pub n_physics_steps: u64,
    /// Measurements the drives could not encode (NaN, out of range).
    pub n_bad_measurements: u64,
}

/// The drives, the plant they move, and the bookkeeping between them.
pub struct CanDrives {
    drives: Vec<DriveEmulator>,
    muted: Vec<bool>,
    rig: Rig,
    period: Nanos,
    stats: CanDrivesStats,
    tau_nm: JointArray,
    /// The scenario's drive chain (`[drive]`): the drives' velocity, current loop, ripple.
    chain: Option<DriveChain>,
}

impl CanDrives {
    /// One drive per node, node `nodes[j]` driving joint `j` of the scenario's plant.
    pub fn new(
        scenario: &Scenario,
        nodes: &[NodeId],
        config: CanDrivesConfig,
    ) -> anyhow::Result<CanDrives> {
        let n_joints = scenario.n_joints();
        anyhow::ensure!(
            nodes.len() == n_joints,
            "{} nodes given for the {} joints of {}: give one node per joint",
            nodes.len(),
            n_joints,
            scenario.path.display()
        );
        for (idx, node) in nodes.iter().enumerate() {
            anyhow::ensure!(!nodes[..idx].contains(node), "node {node} is given twice");
        }
        let rig = Rig::new(scenario)
            .map_err(|error| anyhow::anyhow!("{}: plant: {error}", scenario.path.display()))?;
        let chain = match &scenario.drive {
            Some(spec) => {
                let chain = DriveChain::new(spec, n_joints).map_err(|error| {
                    anyhow::anyhow!("{}: key `drive`: {error}", scenario.path.display())
                })?;
                anyhow::ensure!(
                    spec.actuation_delay_cycles == 1
                        && spec.quantise_position
                        && spec.quantise_torque,
                    "{}: key `drive`: actuation_delay_cycles = {}, quantise_position = {}, \
                     quantise_torque = {} are offline experiments; drives on a bus latch the \
                     RPDO at the next SYNC (1) and carry whole counts and per mille (true)",
                    scenario.path.display(),
                    spec.actuation_delay_cycles,
                    spec.quantise_position,
                    spec.quantise_torque
                );
                anyhow::ensure!(
                    chain.scaling() == config.scaling,
                    "{}: the drives' scaling {:?} differs from the scenario's [drive] {:?}",
                    scenario.path.display(),
                    config.scaling,
                    chain.scaling()
                );
                Some(chain)
            }
            None => None,
        };
        let drives = nodes
            .iter()
            .map(|&node| {
                DriveEmulator::new(DriveEmulatorConfig {
                    node,
                    scaling: config.scaling,
                    watchdog_timeout_ns: config.watchdog_timeout_ns,
                })
            })
            .collect();
        let mut can_drives = CanDrives {
            drives,
            muted: vec![false; nodes.len()],
            rig,
            period: scenario.period,
            stats: CanDrivesStats::default(),
            tau_nm: [0.0; MAX_JOINTS],
            chain,
        };
        can_drives.update_measurements();
        Ok(can_drives)
    }

    /// The drives, in joint order.
    pub fn drives(&self) -> &[DriveEmulator] {
        &self.drives
    }

    /// The simulated plant.
    pub fn rig(&self) -> &Rig {
        &self.rig
    }

    /// Counters.
    pub fn stats(&self) -> CanDrivesStats {
        self.stats
    }

    /// Mutes or unmutes drive `drive_idx` (a muted drive neither receives nor sends).
    pub fn set_muted(&mut self, drive_idx: usize, muted: bool) {
        if let Some(slot) = self.muted.get_mut(drive_idx) {
            *slot = muted;
        }
    }

    /// Injects a fault with `error_code` into drive `drive_idx` (EMCY is sent).
    pub fn inject_fault(
        &mut self,
        drive_idx: usize,
        error_code: u16,
        link: &mut impl CanLink,
    ) -> anyhow::Result<()> {
        let mut out = FrameBuffer::<OUT_CAPACITY>::new();
        let drive = self
            .drives
            .get_mut(drive_idx)
            .with_context(|| format!("no drive {drive_idx}"))?;
        let _ = drive.inject_fault(error_code, &mut out);
        self.send_all(drive_idx, &out, link);
        Ok(())
    }

    /// Boots every drive (boot-up messages).
    pub fn power_on(&mut self, now_ns: u64, link: &mut impl CanLink) {
        for drive_idx in 0..self.drives.len() {
            let mut out = FrameBuffer::<OUT_CAPACITY>::new();
            // A full sink only loses frames beyond the capacity; the boot-up fits.
            let _ = self.drives[drive_idx].power_on(now_ns, &mut out);
            self.send_all(drive_idx, &out, link);
        }
    }

    /// Processes one bus event at `now_ns`.
    pub fn handle_event(&mut self, event: &RxEvent, now_ns: u64, link: &mut impl CanLink) {
        match *event {
            RxEvent::Data(frame) => {
                self.stats.n_rx_frames += 1;
                self.handle_frame(&frame, now_ns, link);
            }
            RxEvent::Error { class_bits, .. } => {
                self.stats.n_rx_error_frames += 1;
                if class_bits & CAN_ERR_BUSOFF != 0 {
                    self.stats.n_rx_bus_off += 1;
                }
            }
            RxEvent::Foreign => self.stats.n_rx_foreign += 1,
        }
    }

    fn handle_frame(&mut self, frame: &CanFrame, now_ns: u64, link: &mut impl CanLink) {
        let is_sync = frame.id() == COB_SYNC;
        if is_sync {
            self.update_measurements();
        }
        for drive_idx in 0..self.drives.len() {
            if self.muted[drive_idx] {
                continue;
            }
            let mut out = FrameBuffer::<OUT_CAPACITY>::new();
            if !self.handle_sim_object(drive_idx, frame, &mut out) {
                let _ = self.drives[drive_idx].handle_frame(frame, now_ns, &mut out);
            }
            self.send_all(drive_idx, &out, link);
        }
        if is_sync {
            let period_s = self.period.as_secs_f64();
            for (joint_idx, drive) in self.drives.iter().enumerate() {
                let latched_nm = drive.applied_torque_nm();
                self.tau_nm[joint_idx] = match &mut self.chain {
                    Some(chain) => chain.actuate(
                        joint_idx,
                        latched_nm,
                        self.rig.state().q_rad[joint_idx],
                        period_s,
                    ),
                    None => latched_nm,
                };
            }
            self.rig.apply(&self.tau_nm, self.period);
            self.stats.n_physics_steps += 1;
        }
    }

    /// Serves the simulation control objects; true when `frame` was one of them.
    fn handle_sim_object(
        &mut self,
        drive_idx: usize,
        frame: &CanFrame,
        out: &mut impl FrameSink,
    ) -> bool {
        let node = self.drives[drive_idx].node();
        let Ok((target, request)) = decode_request(frame) else {
            return false;
        };
        if target != node {
            return false;
        }
        let SdoRequest::Download { address, value } = request else {
            return false;
        };
        let response = match address {
            ObjectAddress {
                index: OBJ_SIM_INJECT_FAULT,
                sub: 0,
            } => {
                if value.size_bytes() != 2 {
                    SdoResponse::Abort {
                        address,
                        code: SdoAbortCode::LengthMismatch,
                    }
                } else {
                    let _ = out
                        .push_frame(encode_response(node, &SdoResponse::DownloadAck { address }));
                    let _ = self.drives[drive_idx].inject_fault(value.raw() as u16, out);
                    return true;
                }
            }
            ObjectAddress {
                index: OBJ_SIM_MUTE,
                sub: 0,
            } => {
                if value.size_bytes() != 1 {
                    SdoResponse::Abort {
                        address,
                        code: SdoAbortCode::LengthMismatch,
                    }
                } else {
                    // The acknowledgement still goes out: muting takes effect after it.
                    self.muted[drive_idx] = value.raw() == 1;
                    SdoResponse::DownloadAck { address }
                }
            }
            _ => return false,
        };
        let _ = out.push_frame(encode_response(node, &response));
        true
    }

    /// Time-driven drive behaviour (heartbeat, watchdog, fault reaction).
    pub fn tick(&mut self, now_ns: u64, link: &mut impl CanLink) {
        for drive_idx in 0..self.drives.len() {
            if self.muted[drive_idx] {
                continue;
            }
            let mut out = FrameBuffer::<OUT_CAPACITY>::new();
            let _ = self.drives[drive_idx].tick(now_ns, &mut out);
            self.send_all(drive_idx, &out, link);
        }
    }

    fn update_measurements(&mut self) {
        let measurement = self.rig.measure(self.period);
        let period_s = self.period.as_secs_f64();
        for (joint_idx, drive) in self.drives.iter_mut().enumerate() {
            let torque_nm = drive.applied_torque_nm();
            let (q_rad, qd_rad_s) = match &mut self.chain {
                Some(chain) => chain.sample(
                    joint_idx,
                    measurement.q_rad[joint_idx],
                    measurement.qd_rad_s[joint_idx],
                    period_s,
                ),
                None => (
                    measurement.q_rad[joint_idx],
                    measurement.qd_rad_s[joint_idx],
                ),
            };
            if drive
                .set_physical_state(q_rad, qd_rad_s, torque_nm)
                .is_err()
            {
                self.stats.n_bad_measurements += 1;
            }
        }
    }

    fn send_all<const N: usize>(
        &mut self,
        drive_idx: usize,
        out: &FrameBuffer<N>,
        link: &mut impl CanLink,
    ) {
        if self.muted.get(drive_idx).copied().unwrap_or(false) && out.is_empty() {
            return;
        }
        for frame in out.as_slice() {
            match link.send(frame) {
                Ok(()) => self.stats.n_tx_frames += 1,
                Err(TxError::WouldBlock) => self.stats.n_tx_would_block += 1,
                Err(TxError::NoBufs) => {
                    // The queue is full: frames are not leaving. Count it as a bus fault
                    // and drop the rest of the batch instead of retrying into a full queue.
                    self.stats.n_tx_nobufs += 1;
                    if self.stats.n_tx_nobufs.is_power_of_two() {
                        eprintln!(
                            "tdcim-plant-sim: CAN bus fault: transmit queue full (ENOBUFS), \
                             {} so far; frames dropped",
                            self.stats.n_tx_nobufs
                        );
                    }
                    return;
                }
                Err(error @ (TxError::Io(_) | TxError::Unconvertible)) => {
                    self.stats.n_tx_errors += 1;
                    if self.stats.n_tx_errors.is_power_of_two() {
                        eprintln!("tdcim-plant-sim: CAN send failed: {error}");
                    }
                }
            }
        }
    }

    /// Runs the drives on `link` until `should_stop` returns true: power on, then receive
    /// and tick with a `tick_period` granularity. Time is the monotonic clock since start.
    pub fn run(
        &mut self,
        link: &mut impl CanLink,
        tick_period: Duration,
        should_stop: &mut dyn FnMut(&CanDrives) -> bool,
    ) -> anyhow::Result<()> {
        let start = Instant::now();
        let now_ns = |start: Instant| start.elapsed().as_nanos() as u64;
        self.power_on(now_ns(start), link);
        let mut next_tick = Instant::now() + tick_period;
        while !should_stop(self) {
            let timeout = next_tick.saturating_duration_since(Instant::now());
            if let Some(event) = link.recv_timeout(timeout).context("CAN receive")? {
                self.handle_event(&event, now_ns(start), link);
            }
            if Instant::now() >= next_tick {
                self.tick(now_ns(start), link);
                next_tick += tick_period;
                if next_tick < Instant::now() {
                    next_tick = Instant::now() + tick_period;
                }
            }
        }
        Ok(())
    }
}

/// Parses `1,2,3` into node ids.
pub fn parse_nodes(text: &str) -> anyhow::Result<Vec<NodeId>> {
    text.split(',')
        .map(|part| {
            let raw: u8 = part
                .trim()
                .parse()
                .with_context(|| format!("node id {part:?} is not a number 1..=127"))?;
            NodeId::new(raw).map_err(|error| anyhow::anyhow!("{error}"))
        })
        .collect()
}

/// `tdcim-plant-sim serve <scenario> --can <iface> --nodes 1,2`: runs until killed; a
/// `watchdog_timeout_ns` of 0 disables the drive-side watchdog.
pub fn serve(
    scenario: &Scenario,
    iface: &str,
    nodes: &[NodeId],
    watchdog_timeout_ns: u64,
) -> anyhow::Result<()> {
    let mut config = CanDrivesConfig::for_scenario(scenario)?;
    config.watchdog_timeout_ns = watchdog_timeout_ns;
    let mut drives = CanDrives::new(scenario, nodes, config)?;
    let mut link = open_link(iface)?;
    let node_list: Vec<String> = nodes.iter().map(|node| node.to_string()).collect();
    eprintln!(
        "tdcim-plant-sim: CiA 402 drives {} on {iface} for {} (watchdog {} ms, {} counts/rev, \
         gear {}, rated {} mNm)",
        node_list.join(","),
        scenario.name,
        config.watchdog_timeout_ns / 1_000_000,
        config.scaling.counts_per_motor_rev(),
        config.scaling.gear_ratio(),
        config.scaling.rated_torque_mnm()
    );
    drives.run(&mut link, Duration::from_millis(1), &mut |_| false)
}

/// The `serve --can` entry point: loads the scenario, parses `--nodes`, runs [`serve`]
/// with a drive-side watchdog of `watchdog_ms`.
pub fn serve_cli(
    scenario_path: &std::path::Path,
    iface: &str,
    nodes: &str,
    watchdog_ms: u64,
) -> anyhow::Result<()> {
    let scenario = Scenario::load(scenario_path)?;
    let nodes = parse_nodes(nodes)?;
    serve(
        &scenario,
        iface,
        &nodes,
        watchdog_ms.saturating_mul(1_000_000),
    )
}
