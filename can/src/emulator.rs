//! An emulated CiA 402 drive for the plant simulator: NMT, an SDO server (expedited and
//! segmented; block transfer answered with abort `0x05040001`) for the mandatory CiA 301 /
//! CiA 402 objects and those tdcim uses, PDO communication records with the standard
//! sub-indices and mapping parameters, the CiA 402 state machine, SYNC-driven and
//! event-timer TPDOs (no RTR: every TPDO COB-ID has bit 30 set), EMCY with a matching
//! `0x1001`, heartbeat, and a drive-side watchdog. Frame in, frames out: the caller
//! shuttles frames and passes time in; the emulator does no I/O.

use core::fmt;

use crate::cia402::{DriveState, ModeOfOperation};
use crate::emcy::{EMCY_COMMUNICATION, EMCY_NO_ERROR, EMCY_RPDO_TIMEOUT, Emcy, encode_emcy};
use crate::frame::{CanFrame, Cob, FrameSink, NodeId, SinkFull};
use crate::nmt::{NmtCommand, NmtState, decode_nmt, encode_heartbeat};
use crate::od;
use crate::pdo::{
    MAX_MAPPED_ENTRIES, PDO_COB_ID_INVALID, PDO_COB_ID_NO_RTR, PdoDirection, PdoMapEntry,
    default_pdo_cob_id,
};
use crate::scaling::{AxisScaling, ScalingError};
use crate::sdo::{
    ObjectAddress, SdoAbortCode, SdoRequest, SdoResponse, SdoValue, SegmentData, decode_request,
    encode_response,
};
use crate::sync::decode_sync;

/// EMCY code the emulator sends when an RPDO has the wrong length (`0x8210`).
pub const EMCY_PDO_LENGTH: u16 = 0x8210;
/// Device type the emulator reports in `0x1000`: CiA 402, servo drive.
pub const EMULATOR_DEVICE_TYPE: u32 = 0x0002_0000 | od::DEVICE_PROFILE_402;

/// Vendor id the emulator reports in `0x1018:01` by default. Not a CiA-assigned id (those
/// are small sequential numbers): an emulated device must not claim a real vendor's.
pub const EMULATOR_VENDOR_ID: u32 = 0x7DC1_0000;
/// Product code in `0x1018:02` by default.
pub const EMULATOR_PRODUCT_CODE: u32 = 0x0000_0402;
/// Revision number in `0x1018:03` by default (major 1, minor 0).
pub const EMULATOR_REVISION: u32 = 0x0001_0000;
/// Manufacturer device name `0x1008` (longer than 4 bytes: read by segmented upload).
pub const EMULATOR_DEVICE_NAME: &str = "tdcim emulated CiA 402 drive";
/// Manufacturer software version `0x100A`.
pub const EMULATOR_SOFTWARE_VERSION: &str = concat!("tdcim-can ", env!("CARGO_PKG_VERSION"));
/// `0x6502` supported drive modes: cyclic synchronous torque (bit 9) only.
pub const EMULATOR_SUPPORTED_DRIVE_MODES: u32 = 1 << 9;
/// Default quick stop option code `0x605A`: quick stop ramp, stay in Quick stop active
/// (the emulator's torque ramp is a step to 0).
pub const EMULATOR_DEFAULT_QUICK_STOP_OPTION: i16 = 6;

const N_PDOS: usize = 4;
const NS_PER_MS: u64 = 1_000_000;

/// Configuration of one emulated drive.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DriveEmulatorConfig {
    /// The drive's node id.
    pub node: NodeId,
    /// Encoder, gear and rated torque (`0x6076` default) of the emulated axis.
    pub scaling: AxisScaling,
    /// Drive-side watchdog: with no SYNC or no RPDO for this long while Operation
    /// enabled, the drive quick-stops and removes torque. 0 disables it.
    pub watchdog_timeout_ns: u64,
}

/// The identity object `0x1018` of an emulated drive.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EmulatorIdentity {
    /// `0x1018:01` vendor id.
    pub vendor_id: u32,
    /// `0x1018:02` product code.
    pub product_code: u32,
    /// `0x1018:03` revision number.
    pub revision: u32,
    /// `0x1018:04` serial number.
    pub serial: u32,
}

impl EmulatorIdentity {
    /// The default identity of the drive at `node`: the emulator's vendor, product and
    /// revision, the node id as serial number.
    pub fn default_for(node: NodeId) -> Self {
        Self {
            vendor_id: EMULATOR_VENDOR_ID,
            product_code: EMULATOR_PRODUCT_CODE,
            revision: EMULATOR_REVISION,
            serial: u32::from(node.get()),
        }
    }
}

/// A segmented SDO transfer in progress on the emulator's server.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum SdoTransfer {
    Idle,
    Upload {
        address: ObjectAddress,
        data: &'static [u8],
        offset: usize,
        toggle: bool,
    },
    Download {
        address: ObjectAddress,
        size_bytes: Option<u32>,
        buffer: [u8; 4],
        len: usize,
        toggle: bool,
    },
}

/// NMT state of the emulated node, including "not powered".
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EmulatorNmt {
    /// Before [`DriveEmulator::power_on`].
    PoweredOff,
    /// Pre-operational: SDO, no PDO.
    PreOperational,
    /// Operational: SDO and PDO.
    Operational,
    /// Stopped: NMT and heartbeat only.
    Stopped,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct PdoSlot {
    cob_id: u32,
    transmission_type: u8,
    /// Sub 3 (TPDO): minimum time between two transmissions, 100 µs units.
    inhibit_time_100us: u16,
    /// Sub 5: TPDO event timer / RPDO deadline, ms (0 = off).
    event_timer_ms: u16,
    /// Sub 6 (TPDO): SYNC start value. The emulator's SYNC carries no counter (`0x1019`
    /// is 0), and CiA 301 then ignores it; stored and read back.
    sync_start: u8,
    mapping: [u32; MAX_MAPPED_ENTRIES],
    n_mapped: u8,
    n_syncs_since_sent: u8,
    /// TPDO: last transmission; RPDO: last reception (for the event timer).
    last_ns: u64,
    /// RPDO: the deadline was missed and EMCY `0x8250` sent; cleared by the next RPDO.
    deadline_missed: bool,
}

impl PdoSlot {
    fn new(cob_id: u32, transmission_type: u8, mapping: &[u32]) -> Self {
        let mut words = [0u32; MAX_MAPPED_ENTRIES];
        words[..mapping.len()].copy_from_slice(mapping);
        Self {
            cob_id,
            transmission_type,
            inhibit_time_100us: 0,
            event_timer_ms: 0,
            sync_start: 0,
            mapping: words,
            n_mapped: mapping.len() as u8,
            n_syncs_since_sent: 0,
            last_ns: 0,
            deadline_missed: false,
        }
    }

    fn is_valid(&self) -> bool {
        self.cob_id & PDO_COB_ID_INVALID == 0
    }

    fn entries(&self) -> impl Iterator<Item = PdoMapEntry> + '_ {
        self.mapping[..usize::from(self.n_mapped)]
            .iter()
            .map(|w| PdoMapEntry::from_word(*w))
    }

    fn payload_bytes(&self) -> usize {
        self.entries().map(|e| usize::from(e.bit_length / 8)).sum()
    }
}

/// Physical state of the emulated joint, set by the simulator each step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
struct MeasuredState {
    position_counts: i32,
    velocity_counts_per_s: i32,
    torque_actual_permille: i16,
}

/// What tripped the drive-side watchdog.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WatchdogTrip {
    /// No SYNC within the timeout.
    SyncTimeout,
    /// No RPDO within the timeout.
    RpdoTimeout,
}

impl fmt::Display for WatchdogTrip {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            WatchdogTrip::SyncTimeout => "SYNC timeout",
            WatchdogTrip::RpdoTimeout => "RPDO timeout",
        })
    }
}

/// One emulated CiA 402 drive.
#[derive(Clone, Debug)]
pub struct DriveEmulator {
    config: DriveEmulatorConfig,
    scaling: AxisScaling,
    nmt: EmulatorNmt,
    drive_state: DriveState,
    controlword: u16,
    mode_of_operation: i8,
    target_torque_permille: i16,
    heartbeat_time_ms: u16,
    comm_cycle_period_us: u32,
    abort_connection_option: i16,
    quick_stop_option: i16,
    error_code: u16,
    error_register: u8,
    identity: EmulatorIdentity,
    sdo_transfer: SdoTransfer,
    heartbeat_on_state_change: bool,
    first_tpdo_delay_syncs: u32,
    syncs_since_start: u32,
    rpdos: [PdoSlot; N_PDOS],
    tpdos: [PdoSlot; N_PDOS],
    pending_rpdos: [Option<CanFrame>; N_PDOS],
    measured: MeasuredState,
    next_heartbeat_ns: u64,
    last_sync_ns: u64,
    last_rpdo_ns: u64,
    watchdog_trip: Option<WatchdogTrip>,
    n_ignored_frames: u64,
    n_syncs: u64,
    pending_emcy_reset: bool,
}

impl DriveEmulator {
    /// A powered-off drive; call [`DriveEmulator::power_on`] to boot it.
    pub fn new(config: DriveEmulatorConfig) -> Self {
        let mut emulator = Self {
            config,
            scaling: config.scaling,
            nmt: EmulatorNmt::PoweredOff,
            drive_state: DriveState::NotReadyToSwitchOn,
            controlword: 0,
            mode_of_operation: 0,
            target_torque_permille: 0,
            heartbeat_time_ms: 0,
            comm_cycle_period_us: 0,
            abort_connection_option: 1,
            quick_stop_option: EMULATOR_DEFAULT_QUICK_STOP_OPTION,
            error_code: 0,
            error_register: 0,
            identity: EmulatorIdentity::default_for(config.node),
            sdo_transfer: SdoTransfer::Idle,
            heartbeat_on_state_change: false,
            first_tpdo_delay_syncs: 0,
            syncs_since_start: 0,
            rpdos: [PdoSlot::new(PDO_COB_ID_INVALID, 255, &[]); N_PDOS],
            tpdos: [PdoSlot::new(PDO_COB_ID_INVALID, 255, &[]); N_PDOS],
            pending_rpdos: [None; N_PDOS],
            measured: MeasuredState::default(),
            next_heartbeat_ns: 0,
            last_sync_ns: 0,
            last_rpdo_ns: 0,
            watchdog_trip: None,
            n_ignored_frames: 0,
            n_syncs: 0,
            pending_emcy_reset: false,
        };
        emulator.reset_communication_objects();
        emulator
    }

    /// The drive's node id.
    pub fn node(&self) -> NodeId {
        self.config.node
    }
    /// NMT state.
    pub fn nmt_state(&self) -> EmulatorNmt {
        self.nmt
    }
    /// CiA 402 state.
    pub fn drive_state(&self) -> DriveState {
        self.drive_state
    }
    /// The statusword the drive reports.
    pub fn statusword(&self) -> u16 {
        self.drive_state.statusword()
    }
    /// Last controlword received.
    pub fn controlword(&self) -> u16 {
        self.controlword
    }
    /// Commanded target torque `0x6071`, ‰.
    pub fn target_torque_permille(&self) -> i16 {
        self.target_torque_permille
    }
    /// Current error code `0x603F` (0 = none).
    pub fn error_code(&self) -> u16 {
        self.error_code
    }
    /// What tripped the watchdog, if it tripped since the last fault reset / enable.
    pub fn watchdog_trip(&self) -> Option<WatchdogTrip> {
        self.watchdog_trip
    }
    /// Frames received that were not for this drive or not valid in its state.
    pub fn ignored_frames(&self) -> u64 {
        self.n_ignored_frames
    }
    /// SYNC frames processed while Operational.
    pub fn syncs_processed(&self) -> u64 {
        self.n_syncs
    }
    /// The identity object `0x1018`.
    pub fn identity(&self) -> EmulatorIdentity {
        self.identity
    }
    /// Replaces the identity object `0x1018` (a different product, revision or serial).
    pub fn set_identity(&mut self, identity: EmulatorIdentity) {
        self.identity = identity;
    }
    /// Start-up behaviour of a standard drive tdcim did not write: with
    /// `heartbeat_on_state_change` the drive sends a heartbeat as soon as its NMT state
    /// changes (as CANopenNode devices do), not only when the producer time elapses; with
    /// `first_tpdo_delay_syncs = n` it sends no TPDO for the first `n` SYNCs after NMT
    /// start (CiA 301 promises no PDO at a given time after start).
    pub fn set_start_behaviour(
        &mut self,
        heartbeat_on_state_change: bool,
        first_tpdo_delay_syncs: u32,
    ) {
        self.heartbeat_on_state_change = heartbeat_on_state_change;
        self.first_tpdo_delay_syncs = first_tpdo_delay_syncs;
    }

    /// Joint torque the drive applies: the target torque in Operation enabled, else 0.
    pub fn applied_torque_nm(&self) -> f64 {
        if self.drive_state.applies_torque() && self.nmt == EmulatorNmt::Operational {
            self.scaling.joint_torque_nm(self.target_torque_permille)
        } else {
            0.0
        }
    }

    /// Sets the physical state reported in the next TPDOs (joint units). Rejects NaN and
    /// infinities and then keeps the previous state.
    pub fn set_physical_state(
        &mut self,
        position_rad: f64,
        velocity_rad_s: f64,
        torque_nm: f64,
    ) -> Result<(), ScalingError> {
        let measured = MeasuredState {
            position_counts: self.scaling.position_counts(position_rad)?,
            velocity_counts_per_s: self.scaling.velocity_counts_per_s(velocity_rad_s)?,
            torque_actual_permille: self.scaling.joint_torque_permille(torque_nm)?,
        };
        self.measured = measured;
        Ok(())
    }

    /// Boots the drive: boot-up message, Pre-operational, CiA 402 Switch on disabled.
    pub fn power_on(&mut self, now_ns: u64, out: &mut impl FrameSink) -> Result<(), SinkFull> {
        self.reset_application_objects();
        self.reset_communication_objects();
        self.boot(now_ns, out)
    }

    fn boot(&mut self, now_ns: u64, out: &mut impl FrameSink) -> Result<(), SinkFull> {
        self.nmt = EmulatorNmt::PreOperational;
        if self.drive_state == DriveState::NotReadyToSwitchOn {
            self.drive_state = DriveState::SwitchOnDisabled;
        }
        self.schedule_heartbeat(now_ns);
        out.push_frame(encode_heartbeat(self.config.node, NmtState::BootUp))
    }

    fn reset_application_objects(&mut self) {
        self.drive_state = DriveState::NotReadyToSwitchOn;
        self.controlword = 0;
        self.mode_of_operation = 0;
        self.target_torque_permille = 0;
        self.abort_connection_option = 1;
        self.quick_stop_option = EMULATOR_DEFAULT_QUICK_STOP_OPTION;
        self.error_code = 0;
        self.error_register = 0;
        self.scaling = self.config.scaling;
        self.watchdog_trip = None;
    }

    /// Defaults of the communication area: PDO1 enabled with CiA 402-style mappings
    /// (controlword / statusword, event driven), PDO2..4 disabled, no heartbeat.
    fn reset_communication_objects(&mut self) {
        let node = self.config.node;
        for pdo_idx in 0..N_PDOS {
            let pdo_number = pdo_idx as u8 + 1;
            let rpdo_cob = u32::from(default_pdo_cob_id(PdoDirection::Receive, pdo_number, node));
            let tpdo_cob = u32::from(default_pdo_cob_id(PdoDirection::Transmit, pdo_number, node));
            let (rpdo_valid, tpdo_valid) = if pdo_idx == 0 {
                (0, 0)
            } else {
                (PDO_COB_ID_INVALID, PDO_COB_ID_INVALID)
            };
            let (rpdo_map, tpdo_map): (&[u32], &[u32]) = if pdo_idx == 0 {
                (&[0x6040_0010], &[0x6041_0010])
            } else {
                (&[], &[])
            };
            self.rpdos[pdo_idx] = PdoSlot::new(rpdo_cob | rpdo_valid, 255, rpdo_map);
            // No RTR: the emulator does not answer remote frames, so it says so (bit 30).
            self.tpdos[pdo_idx] =
                PdoSlot::new(tpdo_cob | tpdo_valid | PDO_COB_ID_NO_RTR, 255, tpdo_map);
        }
        self.pending_rpdos = [None; N_PDOS];
        self.sdo_transfer = SdoTransfer::Idle;
        self.heartbeat_time_ms = 0;
        self.comm_cycle_period_us = 0;
    }

    fn schedule_heartbeat(&mut self, now_ns: u64) {
        self.next_heartbeat_ns =
            now_ns.saturating_add(u64::from(self.heartbeat_time_ms) * NS_PER_MS);
    }

    /// Injects a drive fault: Fault reaction active (then Fault on the next tick),
    /// torque off, EMCY with `error_code` (unless the node is stopped or off).
    pub fn inject_fault(
        &mut self,
        error_code: u16,
        out: &mut impl FrameSink,
    ) -> Result<(), SinkFull> {
        self.drive_state = DriveState::FaultReactionActive;
        self.error_code = error_code;
        self.error_register = Emcy::register_for_code(error_code);
        self.send_emcy(error_code, out)
    }

    fn send_emcy(&mut self, error_code: u16, out: &mut impl FrameSink) -> Result<(), SinkFull> {
        if !matches!(
            self.nmt,
            EmulatorNmt::PreOperational | EmulatorNmt::Operational
        ) {
            return Ok(());
        }
        if error_code != EMCY_NO_ERROR {
            // 0x1001 holds what the EMCY says: the bits already set plus the code's family.
            self.error_register |= Emcy::register_for_code(error_code);
        }
        let emcy = Emcy {
            error_code,
            error_register: if error_code == EMCY_NO_ERROR {
                0
            } else {
                self.error_register
            },
            manufacturer: [0; 5],
        };
        out.push_frame(encode_emcy(self.config.node, &emcy))
    }

    /// Time-driven behaviour: heartbeat production, Fault reaction → Fault, watchdog.
    pub fn tick(&mut self, now_ns: u64, out: &mut impl FrameSink) -> Result<(), SinkFull> {
        if self.nmt == EmulatorNmt::PoweredOff {
            return Ok(());
        }
        if self.drive_state == DriveState::FaultReactionActive {
            self.drive_state = DriveState::Fault;
        }
        if self.drive_state == DriveState::QuickStopActive && self.quick_stop_option <= 4 {
            // Options 0..=4 end the quick stop in Switch on disabled (torque is already 0).
            self.drive_state = DriveState::SwitchOnDisabled;
        }
        if self.nmt == EmulatorNmt::Operational {
            self.run_pdo_timers(now_ns, out)?;
        }
        let timeout_ns = self.config.watchdog_timeout_ns;
        if timeout_ns > 0
            && self.nmt == EmulatorNmt::Operational
            && self.drive_state == DriveState::OperationEnabled
        {
            let trip = if now_ns.saturating_sub(self.last_sync_ns) > timeout_ns {
                Some(WatchdogTrip::SyncTimeout)
            } else if now_ns.saturating_sub(self.last_rpdo_ns) > timeout_ns {
                Some(WatchdogTrip::RpdoTimeout)
            } else {
                None
            };
            if let Some(trip) = trip {
                self.watchdog_trip = Some(trip);
                self.drive_state = DriveState::QuickStopActive;
                self.target_torque_permille = 0;
                self.error_register |= crate::emcy::ERROR_REGISTER_COMMUNICATION;
                let code = match trip {
                    WatchdogTrip::SyncTimeout => EMCY_COMMUNICATION,
                    WatchdogTrip::RpdoTimeout => EMCY_RPDO_TIMEOUT,
                };
                self.send_emcy(code, out)?;
            }
        }
        if self.heartbeat_time_ms > 0 && now_ns >= self.next_heartbeat_ns {
            let period_ns = u64::from(self.heartbeat_time_ms) * NS_PER_MS;
            self.next_heartbeat_ns = self.next_heartbeat_ns.saturating_add(period_ns);
            if self.next_heartbeat_ns <= now_ns {
                // Fell behind (the caller ticked late): restart the schedule from now.
                self.next_heartbeat_ns = now_ns.saturating_add(period_ns);
            }
            out.push_frame(encode_heartbeat(self.config.node, self.heartbeat_state()))?;
        }
        Ok(())
    }

    /// TPDO event timers (transmission types 254/255) with their inhibit time, and RPDO
    /// deadline monitoring (EMCY `0x8250` once per missed deadline).
    fn run_pdo_timers(&mut self, now_ns: u64, out: &mut impl FrameSink) -> Result<(), SinkFull> {
        for pdo_idx in 0..N_PDOS {
            let slot = self.tpdos[pdo_idx];
            if !slot.is_valid() || slot.event_timer_ms == 0 || slot.transmission_type < 254 {
                continue;
            }
            let period_ns = u64::from(slot.event_timer_ms) * NS_PER_MS;
            let inhibit_ns = u64::from(slot.inhibit_time_100us) * 100_000;
            let elapsed_ns = now_ns.saturating_sub(slot.last_ns);
            if elapsed_ns >= period_ns && elapsed_ns >= inhibit_ns && self.tpdo_allowed() {
                self.tpdos[pdo_idx].last_ns = now_ns;
                out.push_frame(self.build_tpdo(&slot))?;
            }
        }
        for pdo_idx in 0..N_PDOS {
            let slot = self.rpdos[pdo_idx];
            if !slot.is_valid() || slot.event_timer_ms == 0 || slot.deadline_missed {
                continue;
            }
            if now_ns.saturating_sub(slot.last_ns) > u64::from(slot.event_timer_ms) * NS_PER_MS {
                self.rpdos[pdo_idx].deadline_missed = true;
                self.send_emcy(EMCY_RPDO_TIMEOUT, out)?;
            }
        }
        Ok(())
    }

    /// False during the configured silence after NMT start
    /// ([`DriveEmulator::set_start_behaviour`]).
    fn tpdo_allowed(&self) -> bool {
        self.syncs_since_start >= self.first_tpdo_delay_syncs
    }

    fn heartbeat_state(&self) -> NmtState {
        match self.nmt {
            EmulatorNmt::Operational => NmtState::Operational,
            EmulatorNmt::Stopped => NmtState::Stopped,
            EmulatorNmt::PreOperational | EmulatorNmt::PoweredOff => NmtState::PreOperational,
        }
    }

    /// Processes one received frame; responses (SDO, TPDOs on SYNC, EMCY, boot-up) go to
    /// `out`. Frames not for this drive are counted in [`DriveEmulator::ignored_frames`].
    pub fn handle_frame(
        &mut self,
        frame: &CanFrame,
        now_ns: u64,
        out: &mut impl FrameSink,
    ) -> Result<(), SinkFull> {
        self.dispatch_frame(frame, now_ns, out)?;
        if self.pending_emcy_reset {
            // A fault reset was accepted: announce "error reset / no error".
            self.pending_emcy_reset = false;
            self.send_emcy(EMCY_NO_ERROR, out)?;
        }
        Ok(())
    }

    fn dispatch_frame(
        &mut self,
        frame: &CanFrame,
        now_ns: u64,
        out: &mut impl FrameSink,
    ) -> Result<(), SinkFull> {
        if self.nmt == EmulatorNmt::PoweredOff {
            self.n_ignored_frames += 1;
            return Ok(());
        }
        let node = self.config.node;
        match frame.cob() {
            Cob::Nmt => self.handle_nmt(frame, now_ns, out),
            Cob::Sync if self.nmt == EmulatorNmt::Operational => {
                self.handle_sync(frame, now_ns, out)
            }
            Cob::SdoRequest(target) if target == node && self.nmt != EmulatorNmt::Stopped => {
                self.handle_sdo(frame, now_ns, out)
            }
            _ if self.nmt == EmulatorNmt::Operational => {
                let id = u32::from(frame.id());
                match self
                    .rpdos
                    .iter()
                    .position(|slot| slot.is_valid() && slot.cob_id & 0x7FF == id)
                {
                    Some(pdo_idx) => self.handle_rpdo(pdo_idx, frame, now_ns, out),
                    None => {
                        self.n_ignored_frames += 1;
                        Ok(())
                    }
                }
            }
            _ => {
                self.n_ignored_frames += 1;
                Ok(())
            }
        }
    }

    fn handle_nmt(
        &mut self,
        frame: &CanFrame,
        now_ns: u64,
        out: &mut impl FrameSink,
    ) -> Result<(), SinkFull> {
        let Ok((command, target)) = decode_nmt(frame) else {
            self.n_ignored_frames += 1;
            return Ok(());
        };
        if !target.addresses(self.config.node) {
            self.n_ignored_frames += 1;
            return Ok(());
        }
        let was_operational = self.nmt == EmulatorNmt::Operational;
        let previous_nmt = self.nmt;
        match command {
            NmtCommand::Start => {
                if !was_operational {
                    // Arm the watchdog from the moment PDO exchange becomes possible.
                    self.last_sync_ns = now_ns;
                    self.last_rpdo_ns = now_ns;
                    self.syncs_since_start = 0;
                    for slot in self.rpdos.iter_mut().chain(self.tpdos.iter_mut()) {
                        slot.last_ns = now_ns;
                        slot.deadline_missed = false;
                    }
                }
                self.nmt = EmulatorNmt::Operational;
            }
            NmtCommand::Stop => self.nmt = EmulatorNmt::Stopped,
            NmtCommand::EnterPreOperational => self.nmt = EmulatorNmt::PreOperational,
            NmtCommand::ResetNode => {
                self.reset_application_objects();
                self.reset_communication_objects();
                return self.boot(now_ns, out);
            }
            NmtCommand::ResetCommunication => {
                self.reset_communication_objects();
                self.leave_operational_safely(was_operational);
                return self.boot(now_ns, out);
            }
        }
        self.leave_operational_safely(was_operational && self.nmt != EmulatorNmt::Operational);
        if self.heartbeat_on_state_change && self.heartbeat_time_ms > 0 && self.nmt != previous_nmt
        {
            self.schedule_heartbeat(now_ns);
            out.push_frame(encode_heartbeat(self.config.node, self.heartbeat_state()))?;
        }
        Ok(())
    }

    /// Leaving Operational while enabled means the master stopped PDO traffic: quick stop.
    fn leave_operational_safely(&mut self, left_operational: bool) {
        if left_operational && self.drive_state == DriveState::OperationEnabled {
            self.drive_state = DriveState::QuickStopActive;
            self.target_torque_permille = 0;
        }
        if left_operational {
            self.pending_rpdos = [None; N_PDOS];
        }
    }

    fn handle_sync(
        &mut self,
        frame: &CanFrame,
        now_ns: u64,
        out: &mut impl FrameSink,
    ) -> Result<(), SinkFull> {
        if decode_sync(frame).is_err() {
            self.n_ignored_frames += 1;
            return Ok(());
        }
        self.n_syncs += 1;
        self.last_sync_ns = now_ns;
        let tpdo_allowed = self.tpdo_allowed();
        self.syncs_since_start = self.syncs_since_start.saturating_add(1);
        // Synchronous RPDOs received since the previous SYNC take effect now.
        for pdo_idx in 0..N_PDOS {
            if let Some(pending) = self.pending_rpdos[pdo_idx].take() {
                self.apply_rpdo(pdo_idx, &pending, now_ns);
            }
        }
        for pdo_idx in 0..N_PDOS {
            let slot = self.tpdos[pdo_idx];
            if !slot.is_valid() || slot.transmission_type == 0 || slot.transmission_type > 240 {
                continue;
            }
            let n_syncs = slot.n_syncs_since_sent.saturating_add(1);
            if !tpdo_allowed {
                continue;
            }
            if n_syncs >= slot.transmission_type {
                self.tpdos[pdo_idx].n_syncs_since_sent = 0;
                self.tpdos[pdo_idx].last_ns = now_ns;
                out.push_frame(self.build_tpdo(&slot))?;
            } else {
                self.tpdos[pdo_idx].n_syncs_since_sent = n_syncs;
            }
        }
        Ok(())
    }

    fn build_tpdo(&self, slot: &PdoSlot) -> CanFrame {
        let mut payload = [0u8; 8];
        let mut offset = 0usize;
        for entry in slot.entries() {
            let n_bytes = usize::from(entry.bit_length / 8);
            let value = self
                .read_object(ObjectAddress::new(entry.index, entry.sub))
                .map_or(0, SdoValue::raw);
            let bytes = value.to_le_bytes();
            if offset + n_bytes <= payload.len() && n_bytes <= bytes.len() {
                payload[offset..offset + n_bytes].copy_from_slice(&bytes[..n_bytes]);
            }
            offset += n_bytes;
        }
        CanFrame::new_unchecked((slot.cob_id & 0x7FF) as u16, &payload[..offset.min(8)])
    }

    fn handle_rpdo(
        &mut self,
        pdo_idx: usize,
        frame: &CanFrame,
        now_ns: u64,
        out: &mut impl FrameSink,
    ) -> Result<(), SinkFull> {
        let slot = self.rpdos[pdo_idx];
        if usize::from(frame.len()) != slot.payload_bytes() {
            return self.send_emcy(EMCY_PDO_LENGTH, out);
        }
        self.last_rpdo_ns = now_ns;
        self.rpdos[pdo_idx].last_ns = now_ns;
        self.rpdos[pdo_idx].deadline_missed = false;
        if slot.transmission_type <= 240 {
            self.pending_rpdos[pdo_idx] = Some(*frame);
        } else {
            self.apply_rpdo(pdo_idx, frame, now_ns);
        }
        Ok(())
    }

    fn apply_rpdo(&mut self, pdo_idx: usize, frame: &CanFrame, now_ns: u64) {
        let slot = self.rpdos[pdo_idx];
        let payload = frame.payload();
        let mut offset = 0usize;
        for entry in slot.entries() {
            let n_bytes = usize::from(entry.bit_length / 8);
            let Some(bytes) = payload.get(offset..offset + n_bytes) else {
                return;
            };
            let mut raw = [0u8; 4];
            raw[..n_bytes.min(4)].copy_from_slice(&bytes[..n_bytes.min(4)]);
            if let Some(value) = SdoValue::new(n_bytes as u8, u32::from_le_bytes(raw)) {
                // Mapping was validated on write, so only mappable, writable objects arrive here.
                let _ =
                    self.write_object(ObjectAddress::new(entry.index, entry.sub), value, now_ns);
            }
            offset += n_bytes;
        }
    }

    fn handle_sdo(
        &mut self,
        frame: &CanFrame,
        now_ns: u64,
        out: &mut impl FrameSink,
    ) -> Result<(), SinkFull> {
        let Ok((_, request)) = decode_request(frame) else {
            self.n_ignored_frames += 1;
            return Ok(());
        };
        let response = self.serve_sdo(request, now_ns);
        match response {
            Some(response) => out.push_frame(encode_response(self.config.node, &response)),
            None => Ok(()),
        }
    }

    /// One SDO request → the server's answer (`None` for a client abort). A new initiate
    /// replaces a segmented transfer in progress; a segment without a transfer, or with the
    /// wrong toggle bit, aborts.
    fn serve_sdo(&mut self, request: SdoRequest, now_ns: u64) -> Option<SdoResponse> {
        let abort = |address, code| Some(SdoResponse::Abort { address, code });
        match request {
            SdoRequest::Download { address, value } => {
                self.sdo_transfer = SdoTransfer::Idle;
                Some(match self.write_object(address, value, now_ns) {
                    Ok(()) => SdoResponse::DownloadAck { address },
                    Err(code) => SdoResponse::Abort { address, code },
                })
            }
            SdoRequest::Upload { address } => {
                self.sdo_transfer = SdoTransfer::Idle;
                if let Some(text) = string_object(address) {
                    return Some(self.start_string_upload(address, text));
                }
                Some(match self.read_object(address) {
                    Ok(value) => SdoResponse::Upload { address, value },
                    Err(code) => SdoResponse::Abort { address, code },
                })
            }
            SdoRequest::DownloadSegmented {
                address,
                size_bytes,
            } => {
                self.sdo_transfer = SdoTransfer::Idle;
                if string_object(address).is_some() {
                    return abort(address, SdoAbortCode::ReadOnly);
                }
                let size = match self.read_object(address) {
                    Ok(value) => u32::from(value.size_bytes()),
                    Err(code) => return abort(address, code),
                };
                match size_bytes {
                    Some(n) if n > size => abort(address, SdoAbortCode::LengthTooHigh),
                    Some(n) if n < size => abort(address, SdoAbortCode::LengthTooLow),
                    _ => {
                        self.sdo_transfer = SdoTransfer::Download {
                            address,
                            size_bytes,
                            buffer: [0; 4],
                            len: 0,
                            toggle: false,
                        };
                        Some(SdoResponse::DownloadAck { address })
                    }
                }
            }
            SdoRequest::DownloadSegment { toggle, data, last } => {
                let SdoTransfer::Download {
                    address,
                    size_bytes,
                    mut buffer,
                    len,
                    toggle: expected_toggle,
                } = self.sdo_transfer
                else {
                    return self.abort_transfer(SdoAbortCode::InvalidCommandSpecifier);
                };
                if toggle != expected_toggle {
                    return self.abort_transfer(SdoAbortCode::ToggleBitNotAlternated);
                }
                let new_len = len + data.len();
                if new_len > buffer.len() {
                    return self.abort_transfer(SdoAbortCode::LengthTooHigh);
                }
                buffer[len..new_len].copy_from_slice(data.as_slice());
                if !last {
                    self.sdo_transfer = SdoTransfer::Download {
                        address,
                        size_bytes,
                        buffer,
                        len: new_len,
                        toggle: !toggle,
                    };
                    return Some(SdoResponse::DownloadSegmentAck { toggle });
                }
                self.sdo_transfer = SdoTransfer::Idle;
                if size_bytes.is_some_and(|n| n != new_len as u32) {
                    return abort(address, SdoAbortCode::LengthMismatch);
                }
                let Some(value) = SdoValue::new(new_len as u8, u32::from_le_bytes(buffer)) else {
                    return abort(address, SdoAbortCode::LengthTooLow);
                };
                Some(match self.write_object(address, value, now_ns) {
                    Ok(()) => SdoResponse::DownloadSegmentAck { toggle },
                    Err(code) => SdoResponse::Abort { address, code },
                })
            }
            SdoRequest::UploadSegment { toggle } => {
                let SdoTransfer::Upload {
                    address,
                    data,
                    offset,
                    toggle: expected_toggle,
                } = self.sdo_transfer
                else {
                    return self.abort_transfer(SdoAbortCode::InvalidCommandSpecifier);
                };
                if toggle != expected_toggle {
                    return self.abort_transfer(SdoAbortCode::ToggleBitNotAlternated);
                }
                let end = (offset + SegmentData::CAPACITY).min(data.len());
                let last = end == data.len();
                self.sdo_transfer = if last {
                    SdoTransfer::Idle
                } else {
                    SdoTransfer::Upload {
                        address,
                        data,
                        offset: end,
                        toggle: !toggle,
                    }
                };
                Some(SdoResponse::UploadSegment {
                    toggle,
                    data: SegmentData::new(&data[offset..end]),
                    last,
                })
            }
            // Block transfer is optional in CiA 301; a server without it aborts the initiate
            // with 0x05040001 and the client falls back to segmented transfer.
            SdoRequest::Unsupported { address, .. } => {
                self.sdo_transfer = SdoTransfer::Idle;
                abort(address, SdoAbortCode::InvalidCommandSpecifier)
            }
            SdoRequest::Abort { .. } => {
                self.sdo_transfer = SdoTransfer::Idle;
                None
            }
        }
    }

    /// Expedited for up to 4 bytes, else the initiate of a segmented upload.
    fn start_string_upload(&mut self, address: ObjectAddress, text: &'static [u8]) -> SdoResponse {
        if text.len() <= 4 {
            let mut raw = [0u8; 4];
            raw[..text.len()].copy_from_slice(text);
            if let Some(value) = SdoValue::new(text.len() as u8, u32::from_le_bytes(raw)) {
                return SdoResponse::Upload { address, value };
            }
        }
        self.sdo_transfer = SdoTransfer::Upload {
            address,
            data: text,
            offset: 0,
            toggle: false,
        };
        SdoResponse::SegmentedUpload {
            address,
            size_bytes: Some(text.len() as u32),
        }
    }

    /// Ends the transfer in progress with an abort naming its object (`0x0000:00` if none).
    fn abort_transfer(&mut self, code: SdoAbortCode) -> Option<SdoResponse> {
        let address = match self.sdo_transfer {
            SdoTransfer::Upload { address, .. } | SdoTransfer::Download { address, .. } => address,
            SdoTransfer::Idle => ObjectAddress::new(0, 0),
        };
        self.sdo_transfer = SdoTransfer::Idle;
        Some(SdoResponse::Abort { address, code })
    }

    /// Reads an object as the SDO server would (also used to build TPDOs).
    pub fn read_object(&self, address: ObjectAddress) -> Result<SdoValue, SdoAbortCode> {
        let ObjectAddress { index, sub } = address;
        let only_sub0 = |value: SdoValue| {
            if sub == 0 {
                Ok(value)
            } else {
                Err(SdoAbortCode::SubIndexDoesNotExist)
            }
        };
        match index {
            od::DEVICE_TYPE => only_sub0(SdoValue::u32(EMULATOR_DEVICE_TYPE)),
            od::ERROR_REGISTER => only_sub0(SdoValue::u8(self.error_register)),
            od::COMM_CYCLE_PERIOD => only_sub0(SdoValue::u32(self.comm_cycle_period_us)),
            // Strings are served by segmented upload; no 4-byte view of them exists.
            od::DEVICE_NAME | od::SOFTWARE_VERSION if sub == 0 => Err(SdoAbortCode::LengthTooHigh),
            od::DEVICE_NAME | od::SOFTWARE_VERSION => Err(SdoAbortCode::SubIndexDoesNotExist),
            od::PRODUCER_HEARTBEAT_TIME => only_sub0(SdoValue::u16(self.heartbeat_time_ms)),
            od::IDENTITY => match sub {
                0 => Ok(SdoValue::u8(4)),
                1 => Ok(SdoValue::u32(self.identity.vendor_id)),
                2 => Ok(SdoValue::u32(self.identity.product_code)),
                3 => Ok(SdoValue::u32(self.identity.revision)),
                4 => Ok(SdoValue::u32(self.identity.serial)),
                _ => Err(SdoAbortCode::SubIndexDoesNotExist),
            },
            0x1400..=0x1403 => {
                let slot = self.pdo_slot(index);
                match sub {
                    0 => Ok(SdoValue::u8(5)),
                    1 => Ok(SdoValue::u32(slot.cob_id)),
                    2 => Ok(SdoValue::u8(slot.transmission_type)),
                    5 => Ok(SdoValue::u16(slot.event_timer_ms)),
                    _ => Err(SdoAbortCode::SubIndexDoesNotExist),
                }
            }
            0x1800..=0x1803 => {
                let slot = self.pdo_slot(index);
                match sub {
                    0 => Ok(SdoValue::u8(6)),
                    1 => Ok(SdoValue::u32(slot.cob_id)),
                    2 => Ok(SdoValue::u8(slot.transmission_type)),
                    3 => Ok(SdoValue::u16(slot.inhibit_time_100us)),
                    5 => Ok(SdoValue::u16(slot.event_timer_ms)),
                    6 => Ok(SdoValue::u8(slot.sync_start)),
                    _ => Err(SdoAbortCode::SubIndexDoesNotExist),
                }
            }
            0x1600..=0x1603 | 0x1A00..=0x1A03 => {
                let slot = self.pdo_slot(index);
                match sub {
                    0 => Ok(SdoValue::u8(slot.n_mapped)),
                    1..=8 => Ok(SdoValue::u32(slot.mapping[usize::from(sub - 1)])),
                    _ => Err(SdoAbortCode::SubIndexDoesNotExist),
                }
            }
            od::ABORT_CONNECTION_OPTION => only_sub0(SdoValue::i16(self.abort_connection_option)),
            od::QUICK_STOP_OPTION => only_sub0(SdoValue::i16(self.quick_stop_option)),
            od::SUPPORTED_DRIVE_MODES => only_sub0(SdoValue::u32(EMULATOR_SUPPORTED_DRIVE_MODES)),
            od::ERROR_CODE => only_sub0(SdoValue::u16(self.error_code)),
            od::CONTROLWORD => only_sub0(SdoValue::u16(self.controlword)),
            od::STATUSWORD => only_sub0(SdoValue::u16(self.statusword())),
            od::MODES_OF_OPERATION => only_sub0(SdoValue::i8(self.mode_of_operation)),
            od::MODES_OF_OPERATION_DISPLAY => only_sub0(SdoValue::i8(self.mode_of_operation)),
            od::POSITION_ACTUAL => only_sub0(SdoValue::i32(self.measured.position_counts)),
            od::VELOCITY_ACTUAL => only_sub0(SdoValue::i32(self.measured.velocity_counts_per_s)),
            od::TARGET_TORQUE => only_sub0(SdoValue::i16(self.target_torque_permille)),
            od::RATED_TORQUE => only_sub0(SdoValue::u32(self.scaling.rated_torque_mnm())),
            od::TORQUE_ACTUAL => only_sub0(SdoValue::i16(self.measured.torque_actual_permille)),
            od::ENCODER_RESOLUTION => match sub {
                0 => Ok(SdoValue::u8(2)),
                1 => Ok(SdoValue::u32(self.scaling.counts_per_motor_rev())),
                2 => Ok(SdoValue::u32(1)),
                _ => Err(SdoAbortCode::SubIndexDoesNotExist),
            },
            _ => Err(SdoAbortCode::ObjectDoesNotExist),
        }
    }

    fn pdo_slot(&self, index: u16) -> &PdoSlot {
        let pdo_idx = usize::from(index & 0x3);
        match index & 0xFE00 {
            0x1400 | 0x1600 => &self.rpdos[pdo_idx],
            _ => &self.tpdos[pdo_idx],
        }
    }

    fn pdo_slot_mut(&mut self, index: u16) -> (&mut PdoSlot, PdoDirection) {
        let pdo_idx = usize::from(index & 0x3);
        match index & 0xFE00 {
            0x1400 | 0x1600 => (&mut self.rpdos[pdo_idx], PdoDirection::Receive),
            _ => (&mut self.tpdos[pdo_idx], PdoDirection::Transmit),
        }
    }

    /// Writes an object as the SDO server would (also used to apply RPDOs).
    pub fn write_object(
        &mut self,
        address: ObjectAddress,
        value: SdoValue,
        now_ns: u64,
    ) -> Result<(), SdoAbortCode> {
        let ObjectAddress { index, sub } = address;
        if string_object(address).is_some() {
            return Err(SdoAbortCode::ReadOnly);
        }
        // Existence and sub-index are checked by reading first; read-only objects below.
        self.read_object(address)?;
        let size = |n_bytes: u8| {
            if value.size_bytes() == n_bytes {
                Ok(())
            } else {
                Err(SdoAbortCode::LengthMismatch)
            }
        };
        match index {
            od::DEVICE_TYPE
            | od::ERROR_REGISTER
            | od::ERROR_CODE
            | od::STATUSWORD
            | od::MODES_OF_OPERATION_DISPLAY
            | od::POSITION_ACTUAL
            | od::VELOCITY_ACTUAL
            | od::TORQUE_ACTUAL
            | od::ENCODER_RESOLUTION
            | od::IDENTITY
            | od::SUPPORTED_DRIVE_MODES => Err(SdoAbortCode::ReadOnly),
            od::COMM_CYCLE_PERIOD => {
                size(4)?;
                self.comm_cycle_period_us = value.raw();
                Ok(())
            }
            od::PRODUCER_HEARTBEAT_TIME => {
                size(2)?;
                self.heartbeat_time_ms = value.raw() as u16;
                self.schedule_heartbeat(now_ns);
                Ok(())
            }
            0x1400..=0x1403 | 0x1800..=0x1803 => self.write_pdo_comm(index, sub, value),
            0x1600..=0x1603 | 0x1A00..=0x1A03 => self.write_pdo_map(index, sub, value),
            od::ABORT_CONNECTION_OPTION => {
                size(2)?;
                let option = value.as_signed();
                if !(0..=3).contains(&option) {
                    return Err(SdoAbortCode::ValueRange);
                }
                self.abort_connection_option = option as i16;
                Ok(())
            }
            od::QUICK_STOP_OPTION => {
                size(2)?;
                // 0 disable drive function, 1..=4 stop then Switch on disabled, 5..=8 stop
                // and stay in Quick stop active; the emulator's stop is a torque step to 0.
                let option = value.as_signed();
                if !(0..=8).contains(&option) {
                    return Err(SdoAbortCode::ValueRange);
                }
                self.quick_stop_option = option as i16;
                Ok(())
            }
            od::CONTROLWORD => {
                size(2)?;
                self.apply_controlword(value.raw() as u16, now_ns);
                Ok(())
            }
            od::MODES_OF_OPERATION => {
                size(1)?;
                // The emulator implements cyclic synchronous torque only.
                if value.as_signed() != i32::from(ModeOfOperation::CyclicSynchronousTorque.value())
                {
                    return Err(SdoAbortCode::ValueRange);
                }
                self.mode_of_operation = value.as_signed() as i8;
                Ok(())
            }
            od::TARGET_TORQUE => {
                size(2)?;
                self.target_torque_permille = value.as_signed() as i16;
                Ok(())
            }
            od::RATED_TORQUE => {
                size(4)?;
                self.scaling = self
                    .scaling
                    .with_rated_torque_mnm(value.raw())
                    .map_err(|_| SdoAbortCode::ValueRange)?;
                Ok(())
            }
            _ => Err(SdoAbortCode::ObjectDoesNotExist),
        }
    }

    fn apply_controlword(&mut self, controlword: u16, _now_ns: u64) {
        let previous_state = self.drive_state;
        self.drive_state = self
            .drive_state
            .on_controlword(self.controlword, controlword);
        self.controlword = controlword;
        if previous_state == DriveState::Fault && self.drive_state == DriveState::SwitchOnDisabled {
            self.error_code = 0;
            self.error_register = 0;
            self.watchdog_trip = None;
            self.pending_emcy_reset = true;
        }
        if self.drive_state == DriveState::OperationEnabled
            && previous_state != DriveState::OperationEnabled
        {
            self.watchdog_trip = None;
        }
    }

    fn write_pdo_comm(&mut self, index: u16, sub: u8, value: SdoValue) -> Result<(), SdoAbortCode> {
        let (slot, direction) = self.pdo_slot_mut(index);
        let size = |n_bytes: u8| {
            if value.size_bytes() == n_bytes {
                Ok(())
            } else {
                Err(SdoAbortCode::LengthMismatch)
            }
        };
        match sub {
            0 => Err(SdoAbortCode::ReadOnly),
            1 => {
                if value.size_bytes() != 4 {
                    return Err(SdoAbortCode::LengthMismatch);
                }
                let cob_id = value.raw();
                let new_valid = cob_id & PDO_COB_ID_INVALID == 0;
                if cob_id & (1 << 29) != 0 || (cob_id & 0x1FFF_FFFF) > 0x7FF {
                    return Err(SdoAbortCode::ValueRange);
                }
                // CiA 301: the COB-ID may only change while the PDO is invalid.
                if slot.is_valid() && new_valid && (slot.cob_id & 0x7FF) != (cob_id & 0x7FF) {
                    return Err(SdoAbortCode::ValueRange);
                }
                slot.cob_id = match direction {
                    // The emulator does not answer RTR: a TPDO must keep "no RTR" (bit 30).
                    PdoDirection::Transmit if cob_id & PDO_COB_ID_NO_RTR == 0 => {
                        return Err(SdoAbortCode::ValueRange);
                    }
                    PdoDirection::Transmit => cob_id,
                    // Bit 30 is reserved for an RPDO.
                    PdoDirection::Receive => cob_id & !PDO_COB_ID_NO_RTR,
                };
                slot.n_syncs_since_sent = 0;
                Ok(())
            }
            2 => {
                size(1)?;
                let transmission_type = value.raw() as u8;
                // 241..=251 are reserved; 252/253 are RTR-only, and there is no RTR here.
                if (241..=253).contains(&transmission_type) {
                    return Err(SdoAbortCode::ValueRange);
                }
                slot.transmission_type = transmission_type;
                slot.n_syncs_since_sent = 0;
                Ok(())
            }
            3 if direction == PdoDirection::Transmit => {
                size(2)?;
                // CiA 301: the inhibit time may only change while the PDO is invalid.
                if slot.is_valid() {
                    return Err(SdoAbortCode::ValueRange);
                }
                slot.inhibit_time_100us = value.raw() as u16;
                Ok(())
            }
            5 => {
                size(2)?;
                slot.event_timer_ms = value.raw() as u16;
                Ok(())
            }
            6 if direction == PdoDirection::Transmit => {
                size(1)?;
                let sync_start = value.raw() as u8;
                if slot.is_valid() || sync_start > 240 {
                    return Err(SdoAbortCode::ValueRange);
                }
                slot.sync_start = sync_start;
                Ok(())
            }
            _ => Err(SdoAbortCode::SubIndexDoesNotExist),
        }
    }

    fn write_pdo_map(&mut self, index: u16, sub: u8, value: SdoValue) -> Result<(), SdoAbortCode> {
        let (slot, direction) = self.pdo_slot_mut(index);
        if slot.is_valid() {
            return Err(SdoAbortCode::UnsupportedAccess);
        }
        match sub {
            0 => {
                if value.size_bytes() != 1 {
                    return Err(SdoAbortCode::LengthMismatch);
                }
                let n_mapped = value.raw() as u8;
                if usize::from(n_mapped) > MAX_MAPPED_ENTRIES {
                    return Err(SdoAbortCode::ValueRange);
                }
                let n_bits: u32 = slot.mapping[..usize::from(n_mapped)]
                    .iter()
                    .map(|w| u32::from(PdoMapEntry::from_word(*w).bit_length))
                    .sum();
                if n_bits > 64 {
                    return Err(SdoAbortCode::PdoLengthExceeded);
                }
                for word in &slot.mapping[..usize::from(n_mapped)] {
                    if mappable_bits(PdoMapEntry::from_word(*word), direction).is_none() {
                        return Err(SdoAbortCode::NotMappable);
                    }
                }
                slot.n_mapped = n_mapped;
                Ok(())
            }
            1..=8 => {
                if value.size_bytes() != 4 {
                    return Err(SdoAbortCode::LengthMismatch);
                }
                if slot.n_mapped != 0 {
                    return Err(SdoAbortCode::UnsupportedAccess);
                }
                if mappable_bits(PdoMapEntry::from_word(value.raw()), direction).is_none() {
                    return Err(SdoAbortCode::NotMappable);
                }
                slot.mapping[usize::from(sub - 1)] = value.raw();
                Ok(())
            }
            _ => Err(SdoAbortCode::SubIndexDoesNotExist),
        }
    }
}

/// The VISIBLE_STRING objects the emulator serves (by segmented upload when > 4 bytes).
fn string_object(address: ObjectAddress) -> Option<&'static [u8]> {
    match (address.index, address.sub) {
        (od::DEVICE_NAME, 0) => Some(EMULATOR_DEVICE_NAME.as_bytes()),
        (od::SOFTWARE_VERSION, 0) => Some(EMULATOR_SOFTWARE_VERSION.as_bytes()),
        _ => None,
    }
}

/// Which objects the emulator can map, with their bit length.
fn mappable_bits(entry: PdoMapEntry, direction: PdoDirection) -> Option<u8> {
    let bits = match (direction, entry.index, entry.sub) {
        (PdoDirection::Receive, od::CONTROLWORD, 0) => 16,
        (PdoDirection::Receive, od::TARGET_TORQUE, 0) => 16,
        (PdoDirection::Receive, od::MODES_OF_OPERATION, 0) => 8,
        (PdoDirection::Transmit, od::STATUSWORD, 0) => 16,
        (PdoDirection::Transmit, od::POSITION_ACTUAL, 0) => 32,
        (PdoDirection::Transmit, od::VELOCITY_ACTUAL, 0) => 32,
        (PdoDirection::Transmit, od::TORQUE_ACTUAL, 0) => 16,
        (PdoDirection::Transmit, od::MODES_OF_OPERATION_DISPLAY, 0) => 8,
        (PdoDirection::Transmit, od::ERROR_CODE, 0) => 16,
        _ => return None,
    };
    (entry.bit_length == bits).then_some(bits)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::FrameBuffer;
    use crate::nmt::{NmtTarget, encode_nmt};
    use crate::pdo::{
        CstRpdo1, CstTpdo1, CstTpdo2, cst_rpdo1_config, cst_tpdo1_config, cst_tpdo2_config,
    };
    use crate::sdo::{SdoRequest, SdoResponse, SegmentData, download_request, upload_request};
    use crate::sync::encode_sync;

    const NODE: u8 = 5;

    fn node() -> NodeId {
        NodeId::new(NODE).unwrap()
    }

    fn emulator(watchdog_timeout_ns: u64) -> DriveEmulator {
        DriveEmulator::new(DriveEmulatorConfig {
            node: node(),
            scaling: AxisScaling::new(4096, 1.0, 3000).unwrap(),
            watchdog_timeout_ns,
        })
    }

    fn send(emu: &mut DriveEmulator, frame: CanFrame, now_ns: u64) -> Vec<String> {
        let mut out = FrameBuffer::<16>::new();
        emu.handle_frame(&frame, now_ns, &mut out).unwrap();
        out.as_slice().iter().map(|f| f.to_string()).collect()
    }

    fn write(emu: &mut DriveEmulator, index: u16, sub: u8, value: SdoValue) -> Vec<String> {
        send(
            emu,
            download_request(node(), ObjectAddress::new(index, sub), value),
            0,
        )
    }

    fn booted() -> DriveEmulator {
        let mut emu = emulator(0);
        let mut out = FrameBuffer::<4>::new();
        emu.power_on(0, &mut out).unwrap();
        assert_eq!(out.as_slice()[0].to_string(), "705#00");
        emu
    }

    /// Configures CST PDOs over SDO, expecting an acknowledgement for every write.
    fn configure_cst(emu: &mut DriveEmulator, velocity_tpdo: bool) {
        let mut configs = vec![cst_rpdo1_config(node()), cst_tpdo1_config(node())];
        if velocity_tpdo {
            configs.push(cst_tpdo2_config(node()));
        }
        for config in configs {
            for step_idx in 0..config.n_writes() {
                let w = config.write(step_idx).unwrap();
                let responses = write(emu, w.address.index, w.address.sub, w.value);
                assert_eq!(responses.len(), 1);
                assert!(responses[0].starts_with("585#60"), "{w:?} → {responses:?}");
            }
        }
        assert_eq!(
            write(emu, 0x6060, 0, SdoValue::i8(10)),
            ["585#6060600000000000"]
        );
    }

    #[test]
    fn sdo_server_aborts_with_the_right_codes() {
        let mut emu = booted();
        // Unknown object → 0x06020000.
        assert_eq!(
            send(
                &mut emu,
                upload_request(node(), ObjectAddress::new(0x2000, 0)),
                0
            ),
            ["585#8000200000000206"]
        );
        // Wrong size: 0x6060 is I8, written as U16 → 0x06070010.
        assert_eq!(
            write(&mut emu, 0x6060, 0, SdoValue::u16(10)),
            ["585#8060600010000706"]
        );
        // Read-only statusword → 0x06010002.
        assert_eq!(
            write(&mut emu, 0x6041, 0, SdoValue::u16(0)),
            ["585#8041600002000106"]
        );
        // Unsupported mode → 0x06090030.
        assert_eq!(
            write(&mut emu, 0x6060, 0, SdoValue::i8(8)),
            ["585#8060600030000906"]
        );
        // Missing sub-index → 0x06090011.
        assert_eq!(
            send(
                &mut emu,
                upload_request(node(), ObjectAddress::new(0x1017, 1)),
                0
            ),
            ["585#8017100111000906"]
        );
        // Mapping a non-mappable object → 0x06040041 (PDO disabled first).
        assert_eq!(
            write(&mut emu, 0x1401, 1, SdoValue::u32(0x8000_0305)),
            ["585#6001140100000000"]
        );
        assert_eq!(
            write(&mut emu, 0x1601, 1, SdoValue::u32(0x6076_0020)),
            ["585#8001160141000406"]
        );
        // Mapping while the PDO is valid → 0x06010000.
        assert_eq!(
            write(&mut emu, 0x1600, 1, SdoValue::u32(0x6040_0010)),
            ["585#8000160100000106"]
        );
        // Segmented download initiate of an unknown object → 0x06020000.
        let segmented = CanFrame::new(0x605, &[0x21, 0x00, 0x20, 0x00, 9, 0, 0, 0]).unwrap();
        assert_eq!(send(&mut emu, segmented, 0), ["585#8000200000000206"]);
        // Block download initiate (ccs 6) → 0x05040001: block transfer is not served.
        let block = CanFrame::new(0x605, &[0xC6, 0x17, 0x10, 0x00, 2, 0, 0, 0]).unwrap();
        assert_eq!(send(&mut emu, block, 0), ["585#8017100001000405"]);
        // Block upload initiate (ccs 5) → 0x05040001.
        let block = CanFrame::new(0x605, &[0xA4, 0x08, 0x10, 0x00, 127, 0, 0, 0]).unwrap();
        assert_eq!(send(&mut emu, block, 0), ["585#8008100001000405"]);
        // Another node's request is ignored and counted.
        let before = emu.ignored_frames();
        assert!(
            send(
                &mut emu,
                CanFrame::new(0x606, &[0x40, 0, 0x10, 0, 0, 0, 0, 0]).unwrap(),
                0
            )
            .is_empty()
        );
        assert_eq!(emu.ignored_frames(), before + 1);
    }

    fn upload(emu: &mut DriveEmulator, index: u16, sub: u8) -> Vec<String> {
        send(
            emu,
            upload_request(node(), ObjectAddress::new(index, sub)),
            0,
        )
    }

    fn request(emu: &mut DriveEmulator, request: SdoRequest) -> Vec<String> {
        send(emu, crate::sdo::encode_request(node(), &request), 0)
    }

    #[test]
    fn identity_drive_modes_and_quick_stop_option_are_served() {
        let mut emu = booted();
        // 0x1018: highest sub-index 4, vendor, product, revision, serial (= node id).
        assert_eq!(upload(&mut emu, 0x1018, 0), ["585#4F18100004000000"]);
        assert_eq!(upload(&mut emu, 0x1018, 1), ["585#431810010000C17D"]);
        assert_eq!(upload(&mut emu, 0x1018, 2), ["585#4318100202040000"]);
        assert_eq!(upload(&mut emu, 0x1018, 3), ["585#4318100300000100"]);
        assert_eq!(upload(&mut emu, 0x1018, 4), ["585#4318100405000000"]);
        assert_eq!(upload(&mut emu, 0x1018, 5), ["585#8018100511000906"]);
        assert_eq!(
            write(&mut emu, 0x1018, 1, SdoValue::u32(1)),
            ["585#8018100102000106"]
        );
        // 0x6502: cyclic synchronous torque only (bit 9), read-only.
        assert_eq!(upload(&mut emu, 0x6502, 0), ["585#4302650000020000"]);
        assert_eq!(
            write(&mut emu, 0x6502, 0, SdoValue::u32(0)),
            ["585#8002650002000106"]
        );
        // 0x605A: default 6, 0..=8 accepted, 9 out of range.
        assert_eq!(upload(&mut emu, 0x605A, 0), ["585#4B5A600006000000"]);
        assert_eq!(
            write(&mut emu, 0x605A, 0, SdoValue::i16(9)),
            ["585#805A600030000906"]
        );
        assert_eq!(
            write(&mut emu, 0x605A, 0, SdoValue::i16(2)),
            ["585#605A600000000000"]
        );
        emu.set_identity(EmulatorIdentity {
            revision: 0x0002_0003,
            ..emu.identity()
        });
        assert_eq!(upload(&mut emu, 0x1018, 3), ["585#4318100303000200"]);
    }

    #[test]
    fn quick_stop_option_decides_where_a_quick_stop_ends() {
        for (option, end_state) in [
            (6i16, DriveState::QuickStopActive),
            (2, DriveState::SwitchOnDisabled),
        ] {
            let mut emu = booted();
            write(&mut emu, 0x605A, 0, SdoValue::i16(option));
            for controlword in [0x0006u16, 0x0007, 0x000F, 0x0002] {
                write(&mut emu, 0x6040, 0, SdoValue::u16(controlword));
            }
            assert_eq!(emu.drive_state(), DriveState::QuickStopActive);
            let mut out = FrameBuffer::<4>::new();
            emu.tick(0, &mut out).unwrap();
            assert_eq!(emu.drive_state(), end_state, "option {option}");
        }
    }

    #[test]
    fn device_name_is_served_by_segmented_upload_with_alternating_toggle() {
        let mut emu = booted();
        let name = EMULATOR_DEVICE_NAME.as_bytes();
        assert_eq!(name.len(), 28);
        // Initiate: segmented (0x41), size 28 = 0x1C.
        assert_eq!(upload(&mut emu, 0x1008, 0), ["585#410810001C000000"]);
        let mut received = Vec::new();
        let mut frames = Vec::new();
        for segment_idx in 0..4 {
            let toggle = segment_idx % 2 == 1;
            let answer = request(&mut emu, SdoRequest::UploadSegment { toggle });
            assert_eq!(answer.len(), 1);
            let frame = CanFrame::new(
                0x585,
                &(0..8)
                    .map(|i| u8::from_str_radix(&answer[0][4 + 2 * i..6 + 2 * i], 16).unwrap())
                    .collect::<Vec<_>>(),
            )
            .unwrap();
            let (_, response) = crate::sdo::decode_response(&frame).unwrap();
            let SdoResponse::UploadSegment {
                toggle: t,
                data,
                last,
            } = response
            else {
                panic!("{response:?}");
            };
            assert_eq!(t, toggle);
            assert_eq!(last, segment_idx == 3);
            received.extend_from_slice(data.as_slice());
            frames.push(answer[0].clone());
        }
        assert_eq!(received, name);
        // 4 segments of 7 bytes: commands 0x00, 0x10, 0x00, 0x11 (toggle 1, n = 0, last).
        assert_eq!(
            frames,
            [
                "585#00746463696D2065",
                "585#106D756C61746564",
                "585#0020436941203430",
                "585#1132206472697665"
            ]
        );
        // The transfer is over: another segment request is a protocol error.
        assert_eq!(
            request(&mut emu, SdoRequest::UploadSegment { toggle: false }),
            ["585#8000000001000405"]
        );
        // A wrong toggle bit aborts with 0x05030000.
        upload(&mut emu, 0x1008, 0);
        assert_eq!(
            request(&mut emu, SdoRequest::UploadSegment { toggle: true }),
            ["585#8008100000000305"]
        );
        // Strings are read-only, expedited or segmented.
        assert_eq!(
            write(&mut emu, 0x1008, 0, SdoValue::u32(0)),
            ["585#8008100002000106"]
        );
    }

    #[test]
    fn segmented_download_writes_like_an_expedited_one() {
        let mut emu = booted();
        let heartbeat = ObjectAddress::new(0x1017, 0);
        // Initiate with size 2 → 0x60 ack; one last segment of 2 bytes → ack toggle 0.
        assert_eq!(
            request(
                &mut emu,
                SdoRequest::DownloadSegmented {
                    address: heartbeat,
                    size_bytes: Some(2)
                }
            ),
            ["585#6017100000000000"]
        );
        assert_eq!(
            request(
                &mut emu,
                SdoRequest::DownloadSegment {
                    toggle: false,
                    data: SegmentData::new(&[0x64, 0x00]),
                    last: true
                }
            ),
            ["585#2000000000000000"]
        );
        assert_eq!(upload(&mut emu, 0x1017, 0), ["585#4B17100064000000"]);
        // Unsized initiate, two segments (toggle 0 then 1): 0x1006 = 0x000003E8.
        request(
            &mut emu,
            SdoRequest::DownloadSegmented {
                address: ObjectAddress::new(0x1006, 0),
                size_bytes: None,
            },
        );
        assert_eq!(
            request(
                &mut emu,
                SdoRequest::DownloadSegment {
                    toggle: false,
                    data: SegmentData::new(&[0xE8, 0x03]),
                    last: false
                }
            ),
            ["585#2000000000000000"]
        );
        assert_eq!(
            request(
                &mut emu,
                SdoRequest::DownloadSegment {
                    toggle: true,
                    data: SegmentData::new(&[0x00, 0x00]),
                    last: true
                }
            ),
            ["585#3000000000000000"]
        );
        assert_eq!(upload(&mut emu, 0x1006, 0), ["585#43061000E8030000"]);
        // Announced size larger than the object → 0x06070012 at the initiate.
        assert_eq!(
            request(
                &mut emu,
                SdoRequest::DownloadSegmented {
                    address: heartbeat,
                    size_bytes: Some(8)
                }
            ),
            ["585#8017100012000706"]
        );
        // A repeated toggle bit → 0x05030000, and the value is not written.
        request(
            &mut emu,
            SdoRequest::DownloadSegmented {
                address: heartbeat,
                size_bytes: Some(2),
            },
        );
        request(
            &mut emu,
            SdoRequest::DownloadSegment {
                toggle: false,
                data: SegmentData::new(&[0x01]),
                last: false,
            },
        );
        assert_eq!(
            request(
                &mut emu,
                SdoRequest::DownloadSegment {
                    toggle: false,
                    data: SegmentData::new(&[0x00]),
                    last: true
                }
            ),
            ["585#8017100000000305"]
        );
        assert_eq!(upload(&mut emu, 0x1017, 0), ["585#4B17100064000000"]);
        // A segment without a transfer → 0x05040001.
        assert_eq!(
            request(
                &mut emu,
                SdoRequest::DownloadSegment {
                    toggle: false,
                    data: SegmentData::new(&[0x00]),
                    last: true
                }
            ),
            ["585#8000000001000405"]
        );
    }

    #[test]
    fn pdo_communication_records_have_the_standard_sub_indices() {
        let mut emu = booted();
        // TPDO1: highest sub-index 6; COB-ID with bit 30 (no RTR): 0x40000185.
        assert_eq!(upload(&mut emu, 0x1800, 0), ["585#4F00180006000000"]);
        assert_eq!(upload(&mut emu, 0x1800, 1), ["585#4300180185010040"]);
        assert_eq!(upload(&mut emu, 0x1800, 2), ["585#4F001802FF000000"]);
        assert_eq!(upload(&mut emu, 0x1800, 3), ["585#4B00180300000000"]);
        assert_eq!(upload(&mut emu, 0x1800, 4), ["585#8000180411000906"]);
        assert_eq!(upload(&mut emu, 0x1800, 5), ["585#4B00180500000000"]);
        assert_eq!(upload(&mut emu, 0x1800, 6), ["585#4F00180600000000"]);
        assert_eq!(upload(&mut emu, 0x1800, 7), ["585#8000180711000906"]);
        // RPDO1: highest sub-index 5 (no inhibit time, no SYNC start on an RPDO).
        assert_eq!(upload(&mut emu, 0x1400, 0), ["585#4F00140005000000"]);
        assert_eq!(upload(&mut emu, 0x1400, 1), ["585#4300140105020000"]);
        assert_eq!(upload(&mut emu, 0x1400, 3), ["585#8000140311000906"]);
        assert_eq!(upload(&mut emu, 0x1400, 5), ["585#4B00140500000000"]);
        // Sub 0 is read-only.
        assert_eq!(
            write(&mut emu, 0x1800, 0, SdoValue::u8(2)),
            ["585#8000180002000106"]
        );
        // Inhibit time and SYNC start only while the PDO is invalid; event timer any time.
        assert_eq!(
            write(&mut emu, 0x1800, 3, SdoValue::u16(10)),
            ["585#8000180330000906"]
        );
        assert_eq!(
            write(&mut emu, 0x1800, 5, SdoValue::u16(20)),
            ["585#6000180500000000"]
        );
        assert_eq!(
            write(&mut emu, 0x1800, 1, SdoValue::u32(0xC000_0185)),
            ["585#6000180100000000"]
        );
        assert_eq!(
            write(&mut emu, 0x1800, 3, SdoValue::u16(10)),
            ["585#6000180300000000"]
        );
        assert_eq!(
            write(&mut emu, 0x1800, 6, SdoValue::u8(241)),
            ["585#8000180630000906"]
        );
        assert_eq!(
            write(&mut emu, 0x1800, 6, SdoValue::u8(3)),
            ["585#6000180600000000"]
        );
        assert_eq!(upload(&mut emu, 0x1800, 6), ["585#4F00180603000000"]);
        // Wrong size of an event timer → 0x06070010.
        assert_eq!(
            write(&mut emu, 0x1400, 5, SdoValue::u8(1)),
            ["585#8000140510000706"]
        );
    }

    #[test]
    fn tpdos_advertise_no_rtr_and_refuse_rtr_only_settings() {
        let mut emu = booted();
        // The emulator does not answer remote frames: clearing bit 30 is refused…
        assert_eq!(
            write(&mut emu, 0x1800, 1, SdoValue::u32(0x8000_0185)),
            ["585#8000180130000906"]
        );
        // …and so are the RTR-only transmission types 252 and 253.
        for transmission_type in [252u8, 253] {
            assert_eq!(
                write(&mut emu, 0x1800, 2, SdoValue::u8(transmission_type)),
                ["585#8000180230000906"]
            );
        }
        // Every TPDO, enabled or not, reads back with bit 30 set.
        for (sub_index, text) in [
            (0x1800u16, "585#4300180185010040"),
            (0x1801, "585#43011801850200C0"),
            (0x1802, "585#43021801850300C0"),
            (0x1803, "585#43031801850400C0"),
        ] {
            assert_eq!(upload(&mut emu, sub_index, 1), [text]);
        }
        // On an RPDO bit 30 is reserved: accepted and not stored.
        assert_eq!(
            write(&mut emu, 0x1401, 1, SdoValue::u32(0xC000_0305)),
            ["585#6001140100000000"]
        );
        assert_eq!(upload(&mut emu, 0x1401, 1), ["585#4301140105030080"]);
    }

    #[test]
    fn event_timer_tpdo_respects_the_inhibit_time_and_rpdo_deadline_raises_emcy() {
        let mut emu = booted();
        let ms = 1_000_000;
        // TPDO1 (statusword, event-driven type 255): event timer 10 ms, inhibit 15 ms.
        write(&mut emu, 0x1800, 1, SdoValue::u32(0xC000_0185));
        write(&mut emu, 0x1800, 3, SdoValue::u16(150));
        write(&mut emu, 0x1800, 1, SdoValue::u32(0x4000_0185));
        write(&mut emu, 0x1800, 5, SdoValue::u16(10));
        // RPDO1 deadline 30 ms.
        write(&mut emu, 0x1400, 5, SdoValue::u16(30));
        send(&mut emu, encode_nmt(NmtCommand::Start, NmtTarget::All), 0);
        let mut sent_ms = Vec::new();
        let mut emcys = Vec::new();
        for now_ms in 0..=40u64 {
            let mut out = FrameBuffer::<4>::new();
            emu.tick(now_ms * ms, &mut out).unwrap();
            for frame in out.as_slice() {
                match frame.id() {
                    0x185 => sent_ms.push(now_ms),
                    0x085 => emcys.push((now_ms, frame.to_string())),
                    _ => panic!("{frame}"),
                }
            }
        }
        assert_eq!(sent_ms, [15, 30]);
        assert_eq!(emcys, [(31, "085#5082110000000000".to_string())]);
        // 0x1001 reads what the EMCY carried.
        assert_eq!(upload(&mut emu, 0x1001, 0), ["585#4F01100011000000"]);
    }

    #[test]
    fn error_register_equals_what_the_emcy_carried() {
        let mut emu = emulator(3_000_000);
        let mut out = FrameBuffer::<8>::new();
        emu.power_on(0, &mut out).unwrap();
        for controlword in [0x0006u16, 0x0007, 0x000F] {
            write(&mut emu, 0x6040, 0, SdoValue::u16(controlword));
        }
        send(&mut emu, encode_nmt(NmtCommand::Start, NmtTarget::All), 0);
        out.clear();
        emu.tick(3_000_001, &mut out).unwrap();
        // SYNC timeout: EMCY 0x8100 with register 0x11 (generic + communication)…
        assert_eq!(out.as_slice()[0].to_string(), "085#0081110000000000");
        // …and 0x1001 says 0x11 too (it said 0x10 before).
        assert_eq!(upload(&mut emu, 0x1001, 0), ["585#4F01100011000000"]);
    }

    #[test]
    fn start_behaviour_heartbeat_at_once_and_late_first_tpdo() {
        let mut emu = booted();
        configure_cst(&mut emu, false);
        write(&mut emu, 0x1017, 0, SdoValue::u16(100));
        emu.set_start_behaviour(true, 3);
        // Operational heartbeat right at the NMT start.
        assert_eq!(
            send(&mut emu, encode_nmt(NmtCommand::Start, NmtTarget::All), 0),
            ["705#05"]
        );
        let n_tpdos: Vec<usize> = (0..5)
            .map(|_| send(&mut emu, encode_sync(None), 0).len())
            .collect();
        assert_eq!(n_tpdos, [0, 0, 0, 1, 1]);
    }

    #[test]
    fn sdo_server_reads_device_and_motor_data() {
        let mut emu = booted();
        assert_eq!(
            send(
                &mut emu,
                upload_request(node(), ObjectAddress::new(0x1000, 0)),
                0
            ),
            ["585#4300100092010200"]
        );
        assert_eq!(
            send(
                &mut emu,
                upload_request(node(), ObjectAddress::new(0x6076, 0)),
                0
            ),
            ["585#43766000B80B0000"]
        );
        assert_eq!(
            send(
                &mut emu,
                upload_request(node(), ObjectAddress::new(0x6041, 0)),
                0
            ),
            ["585#4B41600050020000"]
        );
        assert_eq!(
            send(
                &mut emu,
                upload_request(node(), ObjectAddress::new(0x608F, 1)),
                0
            ),
            ["585#438F600100100000"]
        );
    }

    #[test]
    fn configured_drive_sends_cst_tpdos_on_sync_and_latches_rpdos() {
        let mut emu = booted();
        configure_cst(&mut emu, true);
        emu.set_physical_state(core::f64::consts::PI, -core::f64::consts::TAU, 1.5)
            .unwrap();
        // No PDO traffic in pre-operational.
        assert!(send(&mut emu, encode_sync(None), 1000).is_empty());
        assert!(
            send(
                &mut emu,
                encode_nmt(NmtCommand::Start, NmtTarget::All),
                1000
            )
            .is_empty()
        );
        assert_eq!(emu.nmt_state(), EmulatorNmt::Operational);
        let tpdos = send(&mut emu, encode_sync(None), 2000);
        let expected_tpdo1 = CstTpdo1 {
            statusword: 0x0250,
            position_counts: 2048,
            torque_actual_permille: 500,
        };
        let expected_tpdo2 = CstTpdo2 {
            velocity_counts_per_s: -4096,
        };
        assert_eq!(
            tpdos,
            [
                expected_tpdo1.encode(node()).to_string(),
                expected_tpdo2.encode(node()).to_string()
            ]
        );
        assert_eq!(tpdos[0], "185#500200080000F401");

        // RPDO with shutdown is applied at the next SYNC (synchronous transmission type).
        let rpdo = CstRpdo1 {
            controlword: 0x0006,
            target_torque_permille: 0,
        }
        .encode(node());
        assert!(send(&mut emu, rpdo, 2500).is_empty());
        assert_eq!(emu.drive_state(), DriveState::SwitchOnDisabled);
        send(&mut emu, encode_sync(None), 3000);
        assert_eq!(emu.drive_state(), DriveState::ReadyToSwitchOn);
        for controlword in [0x0007, 0x000F] {
            send(
                &mut emu,
                CstRpdo1 {
                    controlword,
                    target_torque_permille: 500,
                }
                .encode(node()),
                3500,
            );
            send(&mut emu, encode_sync(None), 4000);
        }
        assert_eq!(emu.drive_state(), DriveState::OperationEnabled);
        assert_eq!(emu.applied_torque_nm(), 1.5);
        // A wrong-length RPDO is not applied and raises EMCY 0x8210.
        let short = CanFrame::new(0x205, &[0x0F, 0x00]).unwrap();
        assert_eq!(send(&mut emu, short, 4500), ["085#1082110000000000"]);
        // Disable operation drops torque.
        send(
            &mut emu,
            CstRpdo1 {
                controlword: 0x0007,
                target_torque_permille: 500,
            }
            .encode(node()),
            5000,
        );
        send(&mut emu, encode_sync(None), 6000);
        assert_eq!(emu.drive_state(), DriveState::SwitchedOn);
        assert_eq!(emu.applied_torque_nm(), 0.0);
    }

    #[test]
    fn applied_torque_is_zero_unless_operation_enabled() {
        let mut emu = booted();
        assert_eq!(
            write(&mut emu, 0x6071, 0, SdoValue::i16(500)),
            ["585#6071600000000000"]
        );
        assert_eq!(emu.applied_torque_nm(), 0.0);
        for controlword in [0x0006u16, 0x0007, 0x000F] {
            write(&mut emu, 0x6040, 0, SdoValue::u16(controlword));
        }
        assert_eq!(emu.drive_state(), DriveState::OperationEnabled);
        // Still pre-operational: the power stage is enabled but no torque without PDOs.
        assert_eq!(emu.applied_torque_nm(), 0.0);
        send(
            &mut emu,
            encode_nmt(NmtCommand::Start, NmtTarget::Node(node())),
            0,
        );
        assert_eq!(emu.applied_torque_nm(), 1.5);
        // Leaving operational while enabled quick-stops the drive.
        send(
            &mut emu,
            encode_nmt(NmtCommand::EnterPreOperational, NmtTarget::Node(node())),
            0,
        );
        assert_eq!(emu.drive_state(), DriveState::QuickStopActive);
        assert_eq!(emu.applied_torque_nm(), 0.0);
    }

    #[test]
    fn heartbeat_is_produced_at_the_configured_period() {
        let mut emu = booted();
        write(&mut emu, 0x1017, 0, SdoValue::u16(100));
        let mut out = FrameBuffer::<8>::new();
        let ms = 1_000_000;
        for now_ms in 0..=250 {
            emu.tick(now_ms * ms, &mut out).unwrap();
        }
        let frames: Vec<String> = out.as_slice().iter().map(|f| f.to_string()).collect();
        assert_eq!(frames, ["705#7F", "705#7F"]);
        send(
            &mut emu,
            encode_nmt(NmtCommand::Start, NmtTarget::All),
            250 * ms,
        );
        out.clear();
        emu.tick(300 * ms, &mut out).unwrap();
        assert_eq!(out.as_slice()[0].to_string(), "705#05");
        send(
            &mut emu,
            encode_nmt(NmtCommand::Stop, NmtTarget::All),
            300 * ms,
        );
        out.clear();
        emu.tick(400 * ms, &mut out).unwrap();
        assert_eq!(out.as_slice()[0].to_string(), "705#04");
        // Reset communication: boot-up, heartbeat back to 0 (off).
        assert_eq!(
            send(
                &mut emu,
                encode_nmt(NmtCommand::ResetCommunication, NmtTarget::All),
                400 * ms
            ),
            ["705#00"]
        );
        out.clear();
        emu.tick(900 * ms, &mut out).unwrap();
        assert!(out.is_empty());
    }

    #[test]
    fn watchdog_quick_stops_without_sync_or_rpdo() {
        let mut emu = emulator(5_000_000);
        let mut out = FrameBuffer::<8>::new();
        emu.power_on(0, &mut out).unwrap();
        configure_cst(&mut emu, false);
        send(&mut emu, encode_nmt(NmtCommand::Start, NmtTarget::All), 0);
        let ms = 1_000_000;
        let mut now_ns = 0;
        for controlword in [0x0006, 0x0007, 0x000F, 0x000F] {
            now_ns += ms;
            send(
                &mut emu,
                CstRpdo1 {
                    controlword,
                    target_torque_permille: 100,
                }
                .encode(node()),
                now_ns,
            );
            send(&mut emu, encode_sync(None), now_ns);
            out.clear();
            emu.tick(now_ns, &mut out).unwrap();
            assert!(out.is_empty());
        }
        assert_eq!(emu.drive_state(), DriveState::OperationEnabled);
        // SYNC keeps coming but RPDOs stop: trips after 5 ms.
        for _ in 0..5 {
            now_ns += ms;
            send(&mut emu, encode_sync(None), now_ns);
            emu.tick(now_ns, &mut out).unwrap();
        }
        assert_eq!(emu.drive_state(), DriveState::OperationEnabled);
        now_ns += ms;
        send(&mut emu, encode_sync(None), now_ns);
        out.clear();
        emu.tick(now_ns, &mut out).unwrap();
        assert_eq!(emu.drive_state(), DriveState::QuickStopActive);
        assert_eq!(emu.watchdog_trip(), Some(WatchdogTrip::RpdoTimeout));
        assert_eq!(emu.applied_torque_nm(), 0.0);
        assert_eq!(out.as_slice()[0].to_string(), "085#5082110000000000");
    }

    #[test]
    fn watchdog_trips_on_missing_sync() {
        let mut emu = emulator(3_000_000);
        let mut out = FrameBuffer::<8>::new();
        emu.power_on(0, &mut out).unwrap();
        for controlword in [0x0006u16, 0x0007, 0x000F] {
            write(&mut emu, 0x6040, 0, SdoValue::u16(controlword));
        }
        send(&mut emu, encode_nmt(NmtCommand::Start, NmtTarget::All), 0);
        out.clear();
        emu.tick(3_000_000, &mut out).unwrap();
        assert_eq!(emu.drive_state(), DriveState::OperationEnabled);
        emu.tick(3_000_001, &mut out).unwrap();
        assert_eq!(emu.watchdog_trip(), Some(WatchdogTrip::SyncTimeout));
        assert_eq!(emu.drive_state(), DriveState::QuickStopActive);
        assert_eq!(out.as_slice()[0].to_string(), "085#0081110000000000");
    }

    #[test]
    fn injected_fault_sends_emcy_and_needs_a_fault_reset_edge() {
        let mut emu = booted();
        for controlword in [0x0006u16, 0x0007, 0x000F] {
            write(&mut emu, 0x6040, 0, SdoValue::u16(controlword));
        }
        let mut out = FrameBuffer::<8>::new();
        emu.inject_fault(0x2310, &mut out).unwrap();
        assert_eq!(out.as_slice()[0].to_string(), "085#1023030000000000");
        assert_eq!(emu.drive_state(), DriveState::FaultReactionActive);
        emu.tick(0, &mut out).unwrap();
        assert_eq!(emu.drive_state(), DriveState::Fault);
        assert_eq!(emu.statusword(), 0x0218);
        assert_eq!(
            send(
                &mut emu,
                upload_request(node(), ObjectAddress::new(0x603F, 0)),
                0
            ),
            ["585#4B3F600010230000"]
        );
        // Enable operation does nothing in Fault; a fault reset edge clears it.
        write(&mut emu, 0x6040, 0, SdoValue::u16(0x000F));
        assert_eq!(emu.drive_state(), DriveState::Fault);
        write(&mut emu, 0x6040, 0, SdoValue::u16(0x0000));
        let responses = write(&mut emu, 0x6040, 0, SdoValue::u16(0x0080));
        assert_eq!(responses, ["585#6040600000000000", "085#0000000000000000"]);
        assert_eq!(emu.drive_state(), DriveState::SwitchOnDisabled);
        assert_eq!(emu.error_code(), 0);
    }

    #[test]
    fn powered_off_drive_ignores_everything() {
        let mut emu = emulator(0);
        assert!(send(&mut emu, encode_nmt(NmtCommand::Start, NmtTarget::All), 0).is_empty());
        assert_eq!(emu.nmt_state(), EmulatorNmt::PoweredOff);
        assert_eq!(emu.ignored_frames(), 1);
        assert_eq!(
            emu.set_physical_state(f64::NAN, 0.0, 0.0),
            Err(ScalingError::NotFinite)
        );
    }
}
