//! The CAN master for tdcim's CST axes: bring-up sequencer (NMT, identity `0x1018` and
//! device name `0x1008` read and optionally pinned, SDO configuration with checked
//! responses, expedited or segmented uploads, NMT start, a window for the first TPDOs,
//! CiA 402 enable sequence) and the cyclic exchange (SYNC,
//! TPDO feedback with freshness, RPDO torque commands), with fault supervision (EMCY,
//! heartbeat, missing TPDOs, drive state) and the fault reaction (quick stop).
//!
//! Frame in, frames out, time passed in: the daemon shuttles frames between this and the
//! socket. Per cycle it calls, in order: [`Master::begin_cycle`] (SYNC), then
//! [`Master::handle_frame`] for every received frame, then [`Master::collect_feedback`],
//! runs its controller on [`Master::feedback`], then [`Master::send_commands`] (RPDOs).
//! None of these allocate: state lives in fixed arrays of [`MAX_AXES`].

use core::fmt;

use crate::cia402::{DriveCommand, DriveState, ModeOfOperation, next_controlword_toward_enabled};
use crate::emcy::decode_emcy;
use crate::frame::{CanFrame, Cob, FrameSink, NodeId, SinkFull};
use crate::nmt::{NmtCommand, NmtState, NmtTarget, decode_heartbeat, encode_nmt};
use crate::od;
use crate::pdo::{
    CstRpdo1, CstTpdo1, CstTpdo2, PdoConfig, PdoDirection, SdoWrite, cst_rpdo1_config,
    cst_tpdo1_config, cst_tpdo2_config, disable_pdo_write,
};
use crate::scaling::AxisScaling;
use crate::sdo::{
    ObjectAddress, SdoAbortCode, SdoRequest, SdoResponse, SdoValue, SegmentData, decode_response,
    encode_request,
};
use crate::sync::encode_sync;

/// Most axes one [`Master`] drives (one CAN bus carries at most about 4 at 1 kHz).
pub const MAX_AXES: usize = 8;
/// Capacity of a [`BringUpPlan`].
pub const MAX_BRING_UP_STEPS: usize = 44;
/// Bytes of the device name `0x1008` the master keeps (a longer name is read to its end
/// and truncated).
pub const MAX_DEVICE_NAME_BYTES: usize = 64;

/// Identity values a configuration requires of one drive (`0x1018` sub 1..=3); `None`
/// accepts any value.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct IdentityPin {
    /// Required vendor id `0x1018:01`.
    pub vendor_id: Option<u32>,
    /// Required product code `0x1018:02`.
    pub product_code: Option<u32>,
    /// Required revision number `0x1018:03`.
    pub revision: Option<u32>,
}

impl IdentityPin {
    fn expected(&self, sub: u8) -> Option<u32> {
        match sub {
            1 => self.vendor_id,
            2 => self.product_code,
            3 => self.revision,
            _ => None,
        }
    }
}

/// What a drive reported in `0x1018` at bring-up; `None` for an optional sub-index the
/// drive does not have (vendor id is mandatory).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct DriveIdentity {
    /// `0x1018:01`.
    pub vendor_id: Option<u32>,
    /// `0x1018:02`.
    pub product_code: Option<u32>,
    /// `0x1018:03`.
    pub revision: Option<u32>,
}

/// `vendor 0x7DC10000, product 0x00000402, revision 0x00010000` (`none` where absent).
impl fmt::Display for DriveIdentity {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let items = [
            ("vendor", self.vendor_id),
            ("product", self.product_code),
            ("revision", self.revision),
        ];
        for (item_idx, (name, value)) in items.iter().enumerate() {
            if item_idx > 0 {
                f.write_str(", ")?;
            }
            match value {
                Some(value) => write!(f, "{name} 0x{value:08X}")?,
                None => write!(f, "{name} none")?,
            }
        }
        Ok(())
    }
}

/// The name of a `0x1018` sub-index, for messages.
fn identity_item_name(sub: u8) -> &'static str {
    match sub {
        1 => "vendor id",
        2 => "product code",
        3 => "revision number",
        4 => "serial number",
        _ => "identity",
    }
}

/// One axis: its node and its scaling (the rated torque is checked against `0x6076`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AxisConfig {
    /// The drive's node id.
    pub node: NodeId,
    /// Encoder counts per motor revolution, gear ratio and expected rated torque.
    pub scaling: AxisScaling,
}

/// Bus-wide master settings.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MasterConfig {
    /// SYNC period; written to `0x1006` in µs, so a whole number of µs.
    pub cycle_period_ns: u64,
    /// Producer heartbeat time written to each drive's `0x1017`, ms (0 = off).
    pub heartbeat_producer_ms: u16,
    /// Fault if a drive's heartbeat is not seen for this long after NMT start (0 = off).
    pub heartbeat_timeout_ns: u64,
    /// Map and expect TPDO2 (velocity actual); otherwise velocity is differentiated.
    pub velocity_tpdo: bool,
    /// Time allowed for each SDO response during bring-up.
    pub sdo_timeout_ns: u64,
    /// Time allowed from NMT start until every axis reports Operation enabled.
    pub enable_timeout_ns: u64,
    /// Consecutive cycles without TPDOs after which an axis faults (≥ 1).
    pub max_missed_tpdo_cycles: u32,
    /// Grace period after NMT start during which a Pre-operational heartbeat is not a
    /// fault: a heartbeat the drive produced just before it processed the NMT start can
    /// reach the master after the start was sent. It ends early for a node once that node
    /// reports Operational (heartbeat) or sends a PDO; a boot-up or Stopped heartbeat is a
    /// fault even within it. Missing TPDOs of a node not yet heard operational are not
    /// counted within it either (a drive may process the NMT start after the first SYNC).
    pub nmt_start_grace_ns: u64,
    /// Bring-up window for the first TPDOs: until a node's first TPDO arrives, and at most
    /// this long after NMT start, its missing TPDOs are not counted. CiA 301 promises no
    /// PDO at any time after start; an Operational heartbeat does not end this window.
    /// A node with no TPDO when it ends faults ([`AxisFault::NoTpdoAfterStart`]).
    pub first_tpdo_window_ns: u64,
    /// Identity each axis must report, in the order of the axes given to
    /// [`Master::new`] (`None`: not pinned; the identity is still read and reported).
    pub identity_pins: [Option<IdentityPin>; MAX_AXES],
}

impl MasterConfig {
    /// Defaults for a cycle period: 100 ms heartbeat with a 300 ms timeout, no velocity
    /// TPDO, 100 ms SDO timeout, 2 s to enable, fault after 2 missed TPDO cycles, 200 ms
    /// grace for stale Pre-operational heartbeats after NMT start, 1 s for the first
    /// TPDOs, no identity pinned.
    pub fn new(cycle_period_ns: u64) -> Self {
        Self {
            cycle_period_ns,
            heartbeat_producer_ms: 100,
            heartbeat_timeout_ns: 300_000_000,
            velocity_tpdo: false,
            sdo_timeout_ns: 100_000_000,
            enable_timeout_ns: 2_000_000_000,
            max_missed_tpdo_cycles: 2,
            nmt_start_grace_ns: 200_000_000,
            first_tpdo_window_ns: 1_000_000_000,
            identity_pins: [None; MAX_AXES],
        }
    }
}

/// A rejected master configuration.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MasterConfigError {
    /// No axes given.
    NoAxes,
    /// More than [`MAX_AXES`] axes.
    TooManyAxes(usize),
    /// The same node id twice.
    DuplicateNode(NodeId),
    /// The cycle period is zero, not a whole number of µs, or over `u32::MAX` µs.
    InvalidCyclePeriod(u64),
    /// `max_missed_tpdo_cycles` is zero.
    ZeroMissedTpdoLimit,
    /// An identity pin for an axis index past the axes given.
    PinWithoutAxis(usize),
}

impl fmt::Display for MasterConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            MasterConfigError::NoAxes => f.write_str("no axes configured"),
            MasterConfigError::TooManyAxes(n) => {
                write!(f, "{n} axes exceed the maximum of {MAX_AXES}")
            }
            MasterConfigError::DuplicateNode(node) => write!(f, "node {node} is configured twice"),
            MasterConfigError::InvalidCyclePeriod(ns) => {
                write!(
                    f,
                    "cycle period {ns} ns is not a positive whole number of microseconds"
                )
            }
            MasterConfigError::ZeroMissedTpdoLimit => {
                f.write_str("max_missed_tpdo_cycles must be >= 1")
            }
            MasterConfigError::PinWithoutAxis(axis_idx) => {
                write!(
                    f,
                    "identity pin for axis {axis_idx}, which is not configured"
                )
            }
        }
    }
}

impl std::error::Error for MasterConfigError {}

/// How a bring-up read is checked.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReadCheck {
    /// The value must equal this (zero-extended).
    Equals(u32),
    /// The low 16 bits must equal this (device profile in `0x1000`).
    LowWordEquals(u16),
}

/// One SDO transfer of the bring-up.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BringUpStep {
    /// Expedited download; expects a download acknowledgement.
    Write(SdoWrite),
    /// Upload (expedited or segmented, as the drive chooses); the value must pass the check.
    Read {
        /// Object read.
        address: ObjectAddress,
        /// Check applied to the value.
        check: ReadCheck,
    },
    /// Upload of what the drive says about itself, kept for [`Master::identity`] and
    /// [`Master::device_name`] and checked against the axis's [`IdentityPin`].
    Record {
        /// Object read.
        address: ObjectAddress,
        /// Which item.
        item: RecordItem,
    },
}

/// What a [`BringUpStep::Record`] reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RecordItem {
    /// `0x1018:01` (mandatory in CiA 301).
    VendorId,
    /// `0x1018:02` (optional: absent is recorded as `None`).
    ProductCode,
    /// `0x1018:03` (optional).
    Revision,
    /// `0x1008` manufacturer device name (optional; a string, usually segmented).
    DeviceName,
}

impl RecordItem {
    /// Whether a drive may lack the object (abort `0x06020000` or `0x06090011`).
    fn optional(self) -> bool {
        !matches!(self, RecordItem::VendorId)
    }
}

impl BringUpStep {
    /// The object addressed.
    pub fn address(&self) -> ObjectAddress {
        match *self {
            BringUpStep::Write(write) => write.address,
            BringUpStep::Read { address, .. } | BringUpStep::Record { address, .. } => address,
        }
    }

    /// The SDO request to send.
    pub fn request(&self) -> SdoRequest {
        match *self {
            BringUpStep::Write(write) => SdoRequest::Download {
                address: write.address,
                value: write.value,
            },
            BringUpStep::Read { address, .. } | BringUpStep::Record { address, .. } => {
                SdoRequest::Upload { address }
            }
        }
    }

    fn access(&self) -> SdoAccess {
        match self {
            BringUpStep::Write(_) => SdoAccess::Write,
            BringUpStep::Read { .. } | BringUpStep::Record { .. } => SdoAccess::Read,
        }
    }
}

/// The SDO transfers that configure one axis, in order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BringUpPlan {
    steps: [BringUpStep; MAX_BRING_UP_STEPS],
    n_steps: usize,
}

impl BringUpPlan {
    fn push(&mut self, step: BringUpStep) {
        if let Some(slot) = self.steps.get_mut(self.n_steps) {
            *slot = step;
            self.n_steps += 1;
        }
    }

    fn push_pdo(&mut self, config: &PdoConfig) {
        for step_idx in 0..config.n_writes() {
            if let Some(write) = config.write(step_idx) {
                self.push(BringUpStep::Write(write));
            }
        }
    }

    /// The steps.
    pub fn steps(&self) -> &[BringUpStep] {
        &self.steps[..self.n_steps]
    }

    /// The SDO requests as frames to `0x600 + node`, in order.
    pub fn request_frames(&self, node: NodeId) -> impl Iterator<Item = CanFrame> + '_ {
        self.steps()
            .iter()
            .map(move |step| encode_request(node, &step.request()))
    }
}

/// The bring-up for one axis: read `0x1000` (must be a CiA 402 device), read the identity
/// `0x1018:01..=03` and the device name `0x1008`, write `0x1017`,
/// write `0x6060 = 10` and read back `0x6061`, read `0x6076` (must equal the configured
/// rated torque), configure RPDO1, disable RPDO2..4, configure TPDO1, configure or
/// disable TPDO2, disable TPDO3..4, write `0x1006`.
pub fn bring_up_plan(config: &MasterConfig, axis: &AxisConfig) -> BringUpPlan {
    let node = axis.node;
    let cst = ModeOfOperation::CyclicSynchronousTorque.value();
    let mut plan = BringUpPlan {
        steps: [BringUpStep::Read {
            address: ObjectAddress::new(0, 0),
            check: ReadCheck::Equals(0),
        }; MAX_BRING_UP_STEPS],
        n_steps: 0,
    };
    let write = |index, value| {
        BringUpStep::Write(SdoWrite {
            address: ObjectAddress::new(index, 0),
            value,
        })
    };
    plan.push(BringUpStep::Read {
        address: ObjectAddress::new(od::DEVICE_TYPE, 0),
        check: ReadCheck::LowWordEquals(od::DEVICE_PROFILE_402 as u16),
    });
    for (sub, item) in [
        (1, RecordItem::VendorId),
        (2, RecordItem::ProductCode),
        (3, RecordItem::Revision),
    ] {
        plan.push(BringUpStep::Record {
            address: ObjectAddress::new(od::IDENTITY, sub),
            item,
        });
    }
    plan.push(BringUpStep::Record {
        address: ObjectAddress::new(od::DEVICE_NAME, 0),
        item: RecordItem::DeviceName,
    });
    plan.push(write(
        od::PRODUCER_HEARTBEAT_TIME,
        SdoValue::u16(config.heartbeat_producer_ms),
    ));
    plan.push(write(od::MODES_OF_OPERATION, SdoValue::i8(cst)));
    plan.push(BringUpStep::Read {
        address: ObjectAddress::new(od::MODES_OF_OPERATION_DISPLAY, 0),
        check: ReadCheck::Equals(SdoValue::i8(cst).raw()),
    });
    plan.push(BringUpStep::Read {
        address: ObjectAddress::new(od::RATED_TORQUE, 0),
        check: ReadCheck::Equals(axis.scaling.rated_torque_mnm()),
    });
    plan.push_pdo(&cst_rpdo1_config(node));
    for pdo_number in 2..=4 {
        plan.push(BringUpStep::Write(disable_pdo_write(
            PdoDirection::Receive,
            pdo_number,
            node,
        )));
    }
    plan.push_pdo(&cst_tpdo1_config(node));
    if config.velocity_tpdo {
        plan.push_pdo(&cst_tpdo2_config(node));
    } else {
        plan.push(BringUpStep::Write(disable_pdo_write(
            PdoDirection::Transmit,
            2,
            node,
        )));
    }
    for pdo_number in 3..=4 {
        plan.push(BringUpStep::Write(disable_pdo_write(
            PdoDirection::Transmit,
            pdo_number,
            node,
        )));
    }
    let cycle_period_us = u32::try_from(config.cycle_period_ns / 1000).unwrap_or(u32::MAX);
    plan.push(write(od::COMM_CYCLE_PERIOD, SdoValue::u32(cycle_period_us)));
    plan
}

/// SDO direction, for messages.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SdoAccess {
    /// Upload.
    Read,
    /// Download.
    Write,
}

impl fmt::Display for SdoAccess {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            SdoAccess::Read => "read",
            SdoAccess::Write => "write",
        })
    }
}

/// What went wrong with one axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AxisFault {
    /// The drive aborted a bring-up SDO transfer.
    SdoAborted {
        /// Read or write.
        access: SdoAccess,
        /// Object.
        address: ObjectAddress,
        /// The drive's abort code.
        code: SdoAbortCode,
    },
    /// No SDO response within `sdo_timeout_ns`.
    SdoTimeout {
        /// Read or write.
        access: SdoAccess,
        /// Object.
        address: ObjectAddress,
    },
    /// An SDO response for another object or of the wrong kind.
    SdoUnexpectedResponse {
        /// Read or write.
        access: SdoAccess,
        /// Object requested.
        address: ObjectAddress,
    },
    /// A bring-up read returned a value other than the one required.
    UnexpectedValue {
        /// Object.
        address: ObjectAddress,
        /// Required value.
        expected: u32,
        /// Value read.
        actual: u32,
    },
    /// A segmented upload broke the protocol: wrong toggle bit, or a size other than the
    /// one announced.
    SdoSegmentError {
        /// Object read.
        address: ObjectAddress,
        /// The abort code that names the violation (`0x05030000`, `0x06070010`).
        code: SdoAbortCode,
    },
    /// The drive's identity differs from the one the configuration pins.
    IdentityMismatch {
        /// `0x1018:01..=03`.
        address: ObjectAddress,
        /// Pinned value.
        expected: u32,
        /// Reported value; `None` if the drive has no such sub-index.
        actual: Option<u32>,
    },
    /// No TPDO arrived within [`MasterConfig::first_tpdo_window_ns`] after NMT start.
    NoTpdoAfterStart {
        /// The window, ms.
        window_ms: u64,
    },
    /// The drive did not reach Operation enabled in time.
    EnableTimeout {
        /// Last state reported.
        state: Option<DriveState>,
    },
    /// No TPDO for this many consecutive cycles.
    TpdoMissing {
        /// Consecutive cycles without TPDO.
        missed_cycles: u32,
    },
    /// The drive sent an EMCY.
    Emergency {
        /// EMCY error code.
        error_code: u16,
        /// Error register.
        error_register: u8,
    },
    /// The statusword reports Fault or Fault reaction active.
    DriveFault {
        /// Statusword received.
        statusword: u16,
    },
    /// The drive left Operation enabled on its own.
    UnexpectedDriveState {
        /// Statusword received.
        statusword: u16,
    },
    /// No heartbeat within `heartbeat_timeout_ns`.
    HeartbeatTimeout,
    /// The heartbeat reports another NMT state than Operational (or a boot-up).
    NmtStateChanged {
        /// State reported.
        state: NmtState,
    },
    /// The torque command was NaN or infinite; it was not sent.
    InvalidTorqueCommand,
}

impl fmt::Display for AxisFault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            AxisFault::SdoAborted {
                access,
                address,
                code,
            } => {
                write!(f, "SDO {access} {address} aborted: {code}")
            }
            AxisFault::SdoTimeout { access, address } => {
                write!(f, "SDO {access} {address} timed out")
            }
            AxisFault::SdoUnexpectedResponse { access, address } => {
                write!(f, "SDO {access} {address} got an unexpected response")
            }
            AxisFault::UnexpectedValue {
                address,
                expected,
                actual,
            } => write!(
                f,
                "SDO read {address} returned {actual} (0x{actual:X}), expected {expected} (0x{expected:X})"
            ),
            AxisFault::SdoSegmentError { address, code } => {
                write!(f, "SDO segmented read {address} failed: {code}")
            }
            AxisFault::IdentityMismatch {
                address,
                expected,
                actual,
            } => {
                let item = identity_item_name(address.sub);
                match actual {
                    Some(actual) => write!(
                        f,
                        "identity {address} ({item}) is 0x{actual:08X}, expected 0x{expected:08X} (pinned)"
                    ),
                    None => write!(
                        f,
                        "identity {address} ({item}) does not exist on the drive, expected 0x{expected:08X} (pinned)"
                    ),
                }
            }
            AxisFault::NoTpdoAfterStart { window_ms } => {
                write!(f, "no TPDO within {window_ms} ms after NMT start")
            }
            AxisFault::EnableTimeout { state: Some(state) } => {
                write!(f, "not operation enabled in time (state: {state})")
            }
            AxisFault::EnableTimeout { state: None } => {
                f.write_str("not operation enabled in time (state unknown)")
            }
            AxisFault::TpdoMissing { missed_cycles } => {
                write!(f, "TPDO missing for {missed_cycles} consecutive cycles")
            }
            AxisFault::Emergency {
                error_code,
                error_register,
            } => write!(
                f,
                "EMCY error code 0x{error_code:04X}, error register 0x{error_register:02X}"
            ),
            AxisFault::DriveFault { statusword } => {
                write!(f, "drive fault (statusword 0x{statusword:04X})")
            }
            AxisFault::UnexpectedDriveState { statusword } => {
                let state = DriveState::from_statusword(statusword);
                match state {
                    Some(state) => write!(
                        f,
                        "drive left operation enabled: {state} (statusword 0x{statusword:04X})"
                    ),
                    None => write!(
                        f,
                        "drive left operation enabled (statusword 0x{statusword:04X})"
                    ),
                }
            }
            AxisFault::HeartbeatTimeout => f.write_str("heartbeat timeout"),
            AxisFault::NmtStateChanged { state } => write!(f, "NMT state changed to {state}"),
            AxisFault::InvalidTorqueCommand => f.write_str("torque command is NaN or infinite"),
        }
    }
}

/// An axis fault with its node: `node 2: SDO write 0x6060:00 aborted: 0x06090030 …`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NodeFault {
    /// The node.
    pub node: NodeId,
    /// What happened.
    pub fault: AxisFault,
}

impl fmt::Display for NodeFault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "node {}: {}", self.node, self.fault)
    }
}

impl std::error::Error for NodeFault {}

/// The first fault that stopped the master.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MasterFault {
    /// An axis fault.
    Axis(NodeFault),
    /// [`Master::send_commands`] got the wrong number of torques.
    TorqueCount {
        /// Number of axes.
        expected: usize,
        /// Number of torques given.
        got: usize,
    },
}

impl fmt::Display for MasterFault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            MasterFault::Axis(fault) => fault.fmt(f),
            MasterFault::TorqueCount { expected, got } => {
                write!(f, "{got} torque commands for {expected} axes")
            }
        }
    }
}

impl std::error::Error for MasterFault {}

/// Master phase.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MasterPhase {
    /// Not started: the first [`Master::begin_cycle`] starts the bring-up.
    Idle,
    /// SDO configuration in progress.
    Configuring,
    /// NMT started; cyclic exchange running; drives walking to Operation enabled.
    Enabling,
    /// Every axis is Operation enabled; torques are applied.
    Operational,
    /// Quick stop commanded (after a fault or [`Master::request_stop`]); torque 0.
    Stopped,
    /// Drives disabled and set pre-operational by [`Master::shutdown`].
    Disabled,
}

/// Summary after a call.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MasterStatus {
    /// Current phase.
    pub phase: MasterPhase,
    /// The first fault, if any.
    pub fault: Option<MasterFault>,
    /// Axes without fresh feedback this cycle.
    pub n_stale_axes: usize,
}

/// Per-axis feedback, refreshed by [`Master::collect_feedback`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AxisFeedback {
    /// Joint position, rad.
    pub position_rad: f64,
    /// Joint velocity, rad/s (TPDO2, or the position difference between samples).
    pub velocity_rad_s: f64,
    /// Joint torque actual, Nm.
    pub torque_nm: f64,
    /// Last statusword.
    pub statusword: u16,
    /// State decoded from the statusword.
    pub drive_state: Option<DriveState>,
    /// True if every expected TPDO arrived since the last SYNC.
    pub fresh: bool,
    /// Consecutive cycles without fresh TPDOs.
    pub missed_cycles: u32,
    /// Time of the SYNC at which the last fresh sample was taken.
    pub sample_time_ns: u64,
}

impl AxisFeedback {
    const EMPTY: AxisFeedback = AxisFeedback {
        position_rad: 0.0,
        velocity_rad_s: 0.0,
        torque_nm: 0.0,
        statusword: 0,
        drive_state: None,
        fresh: false,
        missed_cycles: 0,
        sample_time_ns: 0,
    };
}

/// What [`Master::handle_frame`] did with a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameDisposition {
    /// Used.
    Consumed,
    /// Not for this master (unrelated id, or not expected in this phase); counted.
    Ignored,
    /// For one of our nodes but undecodable (bad length or content); counted.
    Malformed,
}

#[derive(Clone, Copy, Debug)]
struct InFlightSdo {
    step_idx: usize,
    sent_ns: u64,
    /// A segmented upload of this step is in progress.
    upload: Option<SegmentedUpload>,
}

/// The client side of a segmented upload.
#[derive(Clone, Copy, Debug)]
struct SegmentedUpload {
    /// Toggle bit of the next segment request.
    toggle: bool,
    /// True when the next segment request has yet to be sent (at the next cycle).
    request_due: bool,
    /// Size the server announced, if it did.
    size_bytes: Option<u32>,
    /// Bytes received (all of them, also past the buffer).
    n_received: u32,
    buffer: [u8; MAX_DEVICE_NAME_BYTES],
}

#[derive(Clone, Copy, Debug)]
struct AxisRuntime {
    config: AxisConfig,
    plan: BringUpPlan,
    next_step_idx: usize,
    in_flight: Option<InFlightSdo>,
    feedback: AxisFeedback,
    tpdo1: Option<CstTpdo1>,
    tpdo2: Option<CstTpdo2>,
    previous_sample: Option<(i32, u64)>,
    last_heartbeat_ns: u64,
    controlword: u16,
    /// The node reported Operational (heartbeat or PDO) since NMT start: the start grace
    /// for stale Pre-operational heartbeats is over for it.
    operational_seen: bool,
    /// A TPDO of the node arrived since NMT start: missing TPDOs count from now on.
    tpdo_seen: bool,
    identity_pin: Option<IdentityPin>,
    identity: DriveIdentity,
    device_name: [u8; MAX_DEVICE_NAME_BYTES],
    /// `None`: the drive has no `0x1008` (or it was not read yet).
    device_name_len: Option<usize>,
}

impl AxisRuntime {
    fn bring_up_done(&self) -> bool {
        self.in_flight.is_none() && self.next_step_idx >= self.plan.steps().len()
    }
}

/// The CAN master for up to [`MAX_AXES`] CST axes on one bus.
#[derive(Clone, Debug)]
pub struct Master {
    config: MasterConfig,
    axes: [Option<AxisRuntime>; MAX_AXES],
    feedback: [AxisFeedback; MAX_AXES],
    n_axes: usize,
    phase: MasterPhase,
    fault: Option<MasterFault>,
    enable_started_ns: u64,
    last_sync_ns: u64,
    n_ignored_frames: u64,
    n_malformed_frames: u64,
}

impl Master {
    /// Validates the configuration and prepares the bring-up plans (the only place
    /// that can fail on configuration).
    pub fn new(config: MasterConfig, axes: &[AxisConfig]) -> Result<Self, MasterConfigError> {
        if axes.is_empty() {
            return Err(MasterConfigError::NoAxes);
        }
        if axes.len() > MAX_AXES {
            return Err(MasterConfigError::TooManyAxes(axes.len()));
        }
        let period_ns = config.cycle_period_ns;
        if period_ns == 0
            || !period_ns.is_multiple_of(1000)
            || period_ns / 1000 > u64::from(u32::MAX)
        {
            return Err(MasterConfigError::InvalidCyclePeriod(period_ns));
        }
        if config.max_missed_tpdo_cycles == 0 {
            return Err(MasterConfigError::ZeroMissedTpdoLimit);
        }
        if let Some(axis_idx) = (axes.len()..MAX_AXES).find(|&i| config.identity_pins[i].is_some())
        {
            return Err(MasterConfigError::PinWithoutAxis(axis_idx));
        }
        let mut runtimes = [None; MAX_AXES];
        for (axis_idx, axis) in axes.iter().enumerate() {
            if axes[..axis_idx].iter().any(|other| other.node == axis.node) {
                return Err(MasterConfigError::DuplicateNode(axis.node));
            }
            runtimes[axis_idx] = Some(AxisRuntime {
                config: *axis,
                plan: bring_up_plan(&config, axis),
                next_step_idx: 0,
                in_flight: None,
                feedback: AxisFeedback::EMPTY,
                tpdo1: None,
                tpdo2: None,
                previous_sample: None,
                last_heartbeat_ns: 0,
                controlword: 0,
                operational_seen: false,
                tpdo_seen: false,
                identity_pin: config.identity_pins[axis_idx],
                identity: DriveIdentity::default(),
                device_name: [0; MAX_DEVICE_NAME_BYTES],
                device_name_len: None,
            });
        }
        Ok(Self {
            config,
            axes: runtimes,
            feedback: [AxisFeedback::EMPTY; MAX_AXES],
            n_axes: axes.len(),
            phase: MasterPhase::Idle,
            fault: None,
            enable_started_ns: 0,
            last_sync_ns: 0,
            n_ignored_frames: 0,
            n_malformed_frames: 0,
        })
    }

    /// Number of axes.
    pub fn n_axes(&self) -> usize {
        self.n_axes
    }
    /// Current phase.
    pub fn phase(&self) -> MasterPhase {
        self.phase
    }
    /// The first fault, if any.
    pub fn fault(&self) -> Option<MasterFault> {
        self.fault
    }
    /// Feedback of every axis, in configuration order.
    pub fn feedback(&self) -> &[AxisFeedback] {
        &self.feedback[..self.n_axes]
    }
    /// Frames ignored so far (unrelated ids, unexpected in the phase).
    pub fn ignored_frames(&self) -> u64 {
        self.n_ignored_frames
    }
    /// Frames for our nodes that failed to decode.
    pub fn malformed_frames(&self) -> u64 {
        self.n_malformed_frames
    }
    /// The identity axis `axis_idx` reported in `0x1018` (filled during bring-up).
    pub fn identity(&self, axis_idx: usize) -> Option<DriveIdentity> {
        Some(self.axes.get(axis_idx)?.as_ref()?.identity)
    }
    /// The device name `0x1008` of axis `axis_idx` (at most [`MAX_DEVICE_NAME_BYTES`]),
    /// or `None` if the drive has none or it was not read yet.
    pub fn device_name(&self, axis_idx: usize) -> Option<&[u8]> {
        let axis = self.axes.get(axis_idx)?.as_ref()?;
        Some(&axis.device_name[..axis.device_name_len?])
    }
    /// Index of the bring-up step each axis is at (for progress reports).
    pub fn bring_up_progress(&self, axis_idx: usize) -> Option<(usize, usize)> {
        let axis = self.axes.get(axis_idx)?.as_ref()?;
        Some((axis.next_step_idx, axis.plan.steps().len()))
    }

    /// The status summary.
    pub fn status(&self) -> MasterStatus {
        MasterStatus {
            phase: self.phase,
            fault: self.fault,
            n_stale_axes: self.feedback().iter().filter(|f| !f.fresh).count(),
        }
    }

    fn raise(&mut self, node: NodeId, fault: AxisFault) {
        self.raise_master(MasterFault::Axis(NodeFault { node, fault }));
    }

    fn raise_master(&mut self, fault: MasterFault) {
        if self.fault.is_none() {
            self.fault = Some(fault);
        }
        if self.phase != MasterPhase::Disabled {
            self.phase = MasterPhase::Stopped;
        }
    }

    /// Requests a quick stop of every axis (torque 0); the next [`Master::send_commands`]
    /// sends it. Not a fault.
    pub fn request_stop(&mut self) {
        if !matches!(self.phase, MasterPhase::Disabled) {
            self.phase = MasterPhase::Stopped;
        }
    }

    /// Start of a cycle, at the SYNC deadline. Idle: NMT pre-operational to every node
    /// and the first SDO. Configuring: SDO timeouts and next requests; when all axes are
    /// configured, NMT start and the first SYNC. Cyclic phases: heartbeat and enable
    /// timeouts, then SYNC.
    pub fn begin_cycle(
        &mut self,
        now_ns: u64,
        out: &mut impl FrameSink,
    ) -> Result<MasterStatus, SinkFull> {
        match self.phase {
            MasterPhase::Idle => {
                for axis in self.axes.iter().flatten() {
                    out.push_frame(encode_nmt(
                        NmtCommand::EnterPreOperational,
                        NmtTarget::Node(axis.config.node),
                    ))?;
                }
                self.phase = MasterPhase::Configuring;
                self.configure_step(now_ns, out)?;
            }
            MasterPhase::Configuring => self.configure_step(now_ns, out)?,
            MasterPhase::Enabling | MasterPhase::Operational | MasterPhase::Stopped => {
                self.supervise_timeouts(now_ns);
                self.send_sync(now_ns, out)?;
            }
            MasterPhase::Disabled => {}
        }
        Ok(self.status())
    }

    fn configure_step(&mut self, now_ns: u64, out: &mut impl FrameSink) -> Result<(), SinkFull> {
        for axis_idx in 0..self.n_axes {
            let Some(axis) = self.axes[axis_idx] else {
                continue;
            };
            if let Some(in_flight) = axis.in_flight {
                if now_ns.saturating_sub(in_flight.sent_ns) > self.config.sdo_timeout_ns {
                    let step = axis.plan.steps()[in_flight.step_idx];
                    self.raise(
                        axis.config.node,
                        AxisFault::SdoTimeout {
                            access: step.access(),
                            address: step.address(),
                        },
                    );
                    return Ok(());
                }
                if let Some(upload) = in_flight.upload.filter(|upload| upload.request_due) {
                    let request = SdoRequest::UploadSegment {
                        toggle: upload.toggle,
                    };
                    out.push_frame(encode_request(axis.config.node, &request))?;
                    if let Some(axis) = self.axes[axis_idx].as_mut() {
                        axis.in_flight = Some(InFlightSdo {
                            sent_ns: now_ns,
                            upload: Some(SegmentedUpload {
                                request_due: false,
                                ..upload
                            }),
                            ..in_flight
                        });
                    }
                }
                continue;
            }
            if let Some(step) = axis.plan.steps().get(axis.next_step_idx) {
                out.push_frame(encode_request(axis.config.node, &step.request()))?;
                if let Some(axis) = self.axes[axis_idx].as_mut() {
                    axis.in_flight = Some(InFlightSdo {
                        step_idx: axis.next_step_idx,
                        sent_ns: now_ns,
                        upload: None,
                    });
                }
            }
        }
        if self.axes.iter().flatten().all(AxisRuntime::bring_up_done) {
            for axis in self.axes.iter_mut().flatten() {
                out.push_frame(encode_nmt(
                    NmtCommand::Start,
                    NmtTarget::Node(axis.config.node),
                ))?;
                axis.last_heartbeat_ns = now_ns;
                axis.controlword = DriveCommand::DisableVoltage.controlword();
                axis.operational_seen = false;
                axis.tpdo_seen = false;
            }
            self.phase = MasterPhase::Enabling;
            self.enable_started_ns = now_ns;
            self.send_sync(now_ns, out)?;
        }
        Ok(())
    }

    fn supervise_timeouts(&mut self, now_ns: u64) {
        if !matches!(self.phase, MasterPhase::Enabling | MasterPhase::Operational) {
            return;
        }
        let heartbeat_timeout_ns = self.config.heartbeat_timeout_ns;
        for axis_idx in 0..self.n_axes {
            let Some(axis) = self.axes[axis_idx] else {
                continue;
            };
            if heartbeat_timeout_ns > 0
                && self.config.heartbeat_producer_ms > 0
                && now_ns.saturating_sub(axis.last_heartbeat_ns) > heartbeat_timeout_ns
            {
                self.raise(axis.config.node, AxisFault::HeartbeatTimeout);
            }
        }
        if self.phase == MasterPhase::Enabling
            && now_ns.saturating_sub(self.enable_started_ns) > self.config.enable_timeout_ns
        {
            let laggard = self
                .axes
                .iter()
                .flatten()
                .find(|axis| axis.feedback.drive_state != Some(DriveState::OperationEnabled));
            if let Some(axis) = laggard {
                let (node, state) = (axis.config.node, axis.feedback.drive_state);
                self.raise(node, AxisFault::EnableTimeout { state });
            }
        }
    }

    fn send_sync(&mut self, now_ns: u64, out: &mut impl FrameSink) -> Result<(), SinkFull> {
        for axis in self.axes.iter_mut().flatten() {
            axis.tpdo1 = None;
            axis.tpdo2 = None;
        }
        self.last_sync_ns = now_ns;
        out.push_frame(encode_sync(None))
    }

    /// Consumes one received frame.
    pub fn handle_frame(&mut self, frame: &CanFrame, now_ns: u64) -> FrameDisposition {
        let disposition = self.dispatch(frame, now_ns);
        match disposition {
            FrameDisposition::Consumed => {}
            FrameDisposition::Ignored => self.n_ignored_frames += 1,
            FrameDisposition::Malformed => self.n_malformed_frames += 1,
        }
        disposition
    }

    fn axis_idx(&self, node: NodeId) -> Option<usize> {
        self.axes[..self.n_axes]
            .iter()
            .position(|axis| axis.as_ref().is_some_and(|a| a.config.node == node))
    }

    fn cyclic(&self) -> bool {
        matches!(
            self.phase,
            MasterPhase::Enabling | MasterPhase::Operational | MasterPhase::Stopped
        )
    }

    fn dispatch(&mut self, frame: &CanFrame, now_ns: u64) -> FrameDisposition {
        let node = match frame.cob() {
            Cob::SdoResponse(node)
            | Cob::Emcy(node)
            | Cob::Heartbeat(node)
            | Cob::Tpdo { node, .. } => node,
            _ => return FrameDisposition::Ignored,
        };
        let Some(axis_idx) = self.axis_idx(node) else {
            return FrameDisposition::Ignored;
        };
        match frame.cob() {
            Cob::SdoResponse(_) => self.on_sdo_response(axis_idx, frame),
            Cob::Emcy(_) => match decode_emcy(frame) {
                Ok((_, emcy)) => {
                    if !emcy.is_error_reset()
                        && matches!(self.phase, MasterPhase::Enabling | MasterPhase::Operational)
                    {
                        self.raise(
                            node,
                            AxisFault::Emergency {
                                error_code: emcy.error_code,
                                error_register: emcy.error_register,
                            },
                        );
                    }
                    FrameDisposition::Consumed
                }
                Err(_) => FrameDisposition::Malformed,
            },
            Cob::Heartbeat(_) => match decode_heartbeat(frame) {
                Ok((_, state)) => {
                    let in_start_grace = self.in_start_grace(axis_idx, now_ns);
                    if let Some(axis) = self.axes[axis_idx].as_mut() {
                        axis.last_heartbeat_ns = now_ns;
                        if state == NmtState::Operational {
                            axis.operational_seen = true;
                        }
                    }
                    let stale_pre_operational = state == NmtState::PreOperational && in_start_grace;
                    if state != NmtState::Operational
                        && !stale_pre_operational
                        && matches!(self.phase, MasterPhase::Enabling | MasterPhase::Operational)
                    {
                        self.raise(node, AxisFault::NmtStateChanged { state });
                    }
                    FrameDisposition::Consumed
                }
                Err(_) => FrameDisposition::Malformed,
            },
            Cob::Tpdo { pdo_number: 1, .. } if self.cyclic() => match CstTpdo1::decode(frame) {
                Ok((_, tpdo)) => {
                    if let Some(axis) = self.axes[axis_idx].as_mut() {
                        axis.tpdo1 = Some(tpdo);
                        axis.operational_seen = true;
                        axis.tpdo_seen = true;
                    }
                    FrameDisposition::Consumed
                }
                Err(_) => FrameDisposition::Malformed,
            },
            Cob::Tpdo { pdo_number: 2, .. } if self.cyclic() && self.config.velocity_tpdo => {
                match CstTpdo2::decode(frame) {
                    Ok((_, tpdo)) => {
                        if let Some(axis) = self.axes[axis_idx].as_mut() {
                            axis.tpdo2 = Some(tpdo);
                            axis.tpdo_seen = true;
                        }
                        FrameDisposition::Consumed
                    }
                    Err(_) => FrameDisposition::Malformed,
                }
            }
            _ => FrameDisposition::Ignored,
        }
    }

    /// Whether a Pre-operational heartbeat of axis `axis_idx` may still be a stale one
    /// produced before the NMT start ([`MasterConfig::nmt_start_grace_ns`]).
    fn in_start_grace(&self, axis_idx: usize, now_ns: u64) -> bool {
        let Some(axis) = self.axes[axis_idx].as_ref() else {
            return false;
        };
        !axis.operational_seen
            && matches!(self.phase, MasterPhase::Enabling | MasterPhase::Operational)
            && now_ns.saturating_sub(self.enable_started_ns) <= self.config.nmt_start_grace_ns
    }

    fn on_sdo_response(&mut self, axis_idx: usize, frame: &CanFrame) -> FrameDisposition {
        let Some(axis) = self.axes[axis_idx] else {
            return FrameDisposition::Ignored;
        };
        let Some(in_flight) = axis.in_flight else {
            return FrameDisposition::Ignored;
        };
        let Ok((_, response)) = decode_response(frame) else {
            return FrameDisposition::Malformed;
        };
        let step = axis.plan.steps()[in_flight.step_idx];
        let (access, address) = (step.access(), step.address());
        let node = axis.config.node;
        let outcome = match (in_flight.upload, step, response) {
            (
                Some(upload),
                _,
                SdoResponse::UploadSegment {
                    toggle, data, last, ..
                },
            ) if !upload.request_due => {
                match self.on_upload_segment(axis_idx, step, upload, toggle, data, last) {
                    Some(outcome) => outcome,
                    // More segments to come: the next request goes out at the next cycle.
                    None => return FrameDisposition::Consumed,
                }
            }
            (_, _, SdoResponse::UploadSegment { .. } | SdoResponse::DownloadSegmentAck { .. }) => {
                // A segment nobody asked for (a late answer to an aborted transfer).
                return FrameDisposition::Ignored;
            }
            _ if response.address() != Some(address) => {
                // A late answer to an earlier request: not ours to act on.
                return FrameDisposition::Ignored;
            }
            (_, _, SdoResponse::Abort { code, .. }) => match step {
                BringUpStep::Record { item, .. }
                    if item.optional()
                        && matches!(
                            code,
                            SdoAbortCode::ObjectDoesNotExist | SdoAbortCode::SubIndexDoesNotExist
                        ) =>
                {
                    self.record(axis_idx, step, None)
                }
                _ => Err(AxisFault::SdoAborted {
                    access,
                    address,
                    code,
                }),
            },
            (_, BringUpStep::Write(_), SdoResponse::DownloadAck { .. }) => Ok(()),
            (
                _,
                BringUpStep::Read { .. } | BringUpStep::Record { .. },
                SdoResponse::Upload { value, .. },
            ) => {
                let bytes = value.to_le_bytes();
                self.finish_read(axis_idx, step, &bytes[..usize::from(value.size_bytes())])
            }
            (
                _,
                BringUpStep::Read { .. } | BringUpStep::Record { .. },
                SdoResponse::SegmentedUpload { size_bytes, .. },
            ) => {
                if let Some(axis) = self.axes[axis_idx].as_mut() {
                    axis.in_flight = Some(InFlightSdo {
                        upload: Some(SegmentedUpload {
                            toggle: false,
                            request_due: true,
                            size_bytes,
                            n_received: 0,
                            buffer: [0; MAX_DEVICE_NAME_BYTES],
                        }),
                        ..in_flight
                    });
                }
                return FrameDisposition::Consumed;
            }
            _ => Err(AxisFault::SdoUnexpectedResponse { access, address }),
        };
        if let Some(axis) = self.axes[axis_idx].as_mut() {
            axis.in_flight = None;
            if outcome.is_ok() {
                axis.next_step_idx = in_flight.step_idx + 1;
            }
        }
        if let Err(fault) = outcome {
            self.raise(node, fault);
        }
        FrameDisposition::Consumed
    }

    /// One upload segment: `None` while more are due, else the step's outcome.
    fn on_upload_segment(
        &mut self,
        axis_idx: usize,
        step: BringUpStep,
        mut upload: SegmentedUpload,
        toggle: bool,
        data: SegmentData,
        last: bool,
    ) -> Option<Result<(), AxisFault>> {
        let address = step.address();
        if toggle != upload.toggle {
            return Some(Err(AxisFault::SdoSegmentError {
                address,
                code: SdoAbortCode::ToggleBitNotAlternated,
            }));
        }
        for &byte in data.as_slice() {
            if let Some(slot) = upload.buffer.get_mut(upload.n_received as usize) {
                *slot = byte;
            }
            upload.n_received = upload.n_received.saturating_add(1);
        }
        if !last {
            upload.toggle = !upload.toggle;
            upload.request_due = true;
            if let Some(axis) = self.axes[axis_idx].as_mut()
                && let Some(in_flight) = axis.in_flight.as_mut()
            {
                in_flight.upload = Some(upload);
            }
            return None;
        }
        if upload.size_bytes.is_some_and(|n| n != upload.n_received) {
            return Some(Err(AxisFault::SdoSegmentError {
                address,
                code: SdoAbortCode::LengthMismatch,
            }));
        }
        let n_kept = (upload.n_received as usize).min(MAX_DEVICE_NAME_BYTES);
        Some(self.finish_read(axis_idx, step, &upload.buffer[..n_kept]))
    }

    /// A completed upload (expedited or segmented): check or record the bytes.
    fn finish_read(
        &mut self,
        axis_idx: usize,
        step: BringUpStep,
        bytes: &[u8],
    ) -> Result<(), AxisFault> {
        let address = step.address();
        if let BringUpStep::Record {
            item: RecordItem::DeviceName,
            ..
        } = step
        {
            if let Some(axis) = self.axes[axis_idx].as_mut() {
                let n_bytes = bytes.len().min(MAX_DEVICE_NAME_BYTES);
                axis.device_name[..n_bytes].copy_from_slice(&bytes[..n_bytes]);
                axis.device_name_len = Some(n_bytes);
            }
            return Ok(());
        }
        // Numbers: 1..=4 bytes, little-endian, whether expedited or segmented.
        if bytes.is_empty() || bytes.len() > 4 {
            return Err(AxisFault::SdoUnexpectedResponse {
                access: SdoAccess::Read,
                address,
            });
        }
        let mut raw = [0u8; 4];
        raw[..bytes.len()].copy_from_slice(bytes);
        let actual = u32::from_le_bytes(raw);
        match step {
            BringUpStep::Read { check, .. } => match check {
                ReadCheck::Equals(expected) if actual != expected => {
                    Err(AxisFault::UnexpectedValue {
                        address,
                        expected,
                        actual,
                    })
                }
                ReadCheck::LowWordEquals(expected) if actual & 0xFFFF != u32::from(expected) => {
                    Err(AxisFault::UnexpectedValue {
                        address,
                        expected: u32::from(expected),
                        actual,
                    })
                }
                _ => Ok(()),
            },
            BringUpStep::Record { .. } => self.record(axis_idx, step, Some(actual)),
            BringUpStep::Write(_) => Err(AxisFault::SdoUnexpectedResponse {
                access: SdoAccess::Write,
                address,
            }),
        }
    }

    /// Keeps an identity value (`None`: the drive has no such sub-index; a device name
    /// that does not exist stays `None`) and checks it against the axis's pin.
    fn record(
        &mut self,
        axis_idx: usize,
        step: BringUpStep,
        value: Option<u32>,
    ) -> Result<(), AxisFault> {
        let BringUpStep::Record { address, item } = step else {
            return Ok(());
        };
        let Some(axis) = self.axes[axis_idx].as_mut() else {
            return Ok(());
        };
        match item {
            RecordItem::VendorId => axis.identity.vendor_id = value,
            RecordItem::ProductCode => axis.identity.product_code = value,
            RecordItem::Revision => axis.identity.revision = value,
            RecordItem::DeviceName => return Ok(()),
        }
        match axis.identity_pin.and_then(|pin| pin.expected(address.sub)) {
            Some(expected) if value != Some(expected) => Err(AxisFault::IdentityMismatch {
                address,
                expected,
                actual: value,
            }),
            _ => Ok(()),
        }
    }

    /// End of the receive window: updates feedback and freshness from the TPDOs received
    /// since the last SYNC, counts misses, checks drive states, and moves Enabling →
    /// Operational when every axis is enabled.
    pub fn collect_feedback(&mut self, now_ns: u64) -> MasterStatus {
        if !self.cyclic() {
            return self.status();
        }
        let sample_ns = self.last_sync_ns;
        for axis_idx in 0..self.n_axes {
            let Some(mut axis) = self.axes[axis_idx] else {
                continue;
            };
            let node = axis.config.node;
            let scaling = axis.config.scaling;
            let fresh =
                axis.tpdo1.is_some() && (!self.config.velocity_tpdo || axis.tpdo2.is_some());
            let mut feedback = axis.feedback;
            feedback.fresh = fresh;
            let mut fault = None;
            if let (true, Some(tpdo1)) = (fresh, axis.tpdo1) {
                feedback.missed_cycles = 0;
                feedback.position_rad = scaling.position_rad(tpdo1.position_counts);
                feedback.torque_nm = scaling.joint_torque_nm(tpdo1.torque_actual_permille);
                feedback.statusword = tpdo1.statusword;
                feedback.drive_state = DriveState::from_statusword(tpdo1.statusword);
                feedback.velocity_rad_s = match axis.tpdo2 {
                    Some(tpdo2) => scaling.velocity_rad_s(tpdo2.velocity_counts_per_s),
                    None => match axis.previous_sample {
                        Some((previous_counts, previous_ns)) if sample_ns > previous_ns => {
                            let delta_rad = scaling
                                .position_rad(tpdo1.position_counts.wrapping_sub(previous_counts));
                            delta_rad / ((sample_ns - previous_ns) as f64 * 1e-9)
                        }
                        _ => 0.0,
                    },
                };
                feedback.sample_time_ns = sample_ns;
                axis.previous_sample = Some((tpdo1.position_counts, sample_ns));
                if self.phase == MasterPhase::Operational {
                    match feedback.drive_state {
                        Some(DriveState::OperationEnabled) => {}
                        Some(DriveState::Fault | DriveState::FaultReactionActive) => {
                            fault = Some(AxisFault::DriveFault {
                                statusword: tpdo1.statusword,
                            });
                        }
                        _ => {
                            fault = Some(AxisFault::UnexpectedDriveState {
                                statusword: tpdo1.statusword,
                            })
                        }
                    }
                }
            } else if !axis.tpdo_seen
                && now_ns.saturating_sub(self.enable_started_ns) <= self.config.first_tpdo_window_ns
            {
                // Right after NMT start a drive may not have processed the start before the
                // first SYNCs, or may take a few cycles to produce PDOs (CiA 301 does not say
                // when): not a miss until its first TPDO or the end of the window.
            } else if !axis.tpdo_seen
                && matches!(self.phase, MasterPhase::Enabling | MasterPhase::Operational)
            {
                fault = Some(AxisFault::NoTpdoAfterStart {
                    window_ms: self.config.first_tpdo_window_ns / 1_000_000,
                });
            } else {
                feedback.missed_cycles = feedback.missed_cycles.saturating_add(1);
                if feedback.missed_cycles >= self.config.max_missed_tpdo_cycles
                    && matches!(self.phase, MasterPhase::Enabling | MasterPhase::Operational)
                {
                    fault = Some(AxisFault::TpdoMissing {
                        missed_cycles: feedback.missed_cycles,
                    });
                }
            }
            axis.feedback = feedback;
            self.feedback[axis_idx] = feedback;
            self.axes[axis_idx] = Some(axis);
            if let Some(fault) = fault {
                self.raise(node, fault);
            }
        }
        if self.phase == MasterPhase::Enabling
            && self
                .feedback()
                .iter()
                .all(|f| f.fresh && f.drive_state == Some(DriveState::OperationEnabled))
        {
            self.phase = MasterPhase::Operational;
        }
        self.status()
    }

    /// Sends one RPDO per axis. Enabling: the next controlword toward Operation enabled,
    /// torque 0. Operational: enable operation with `torques_nm[axis_idx]` (joint Nm).
    /// Stopped: quick stop, torque 0. A NaN or infinite torque, or a slice of the wrong
    /// length, is never encoded: the master faults and sends quick stop instead.
    pub fn send_commands(
        &mut self,
        now_ns: u64,
        torques_nm: &[f64],
        out: &mut impl FrameSink,
    ) -> Result<MasterStatus, SinkFull> {
        let _ = now_ns;
        if !self.cyclic() {
            return Ok(self.status());
        }
        if self.phase == MasterPhase::Operational {
            if torques_nm.len() != self.n_axes {
                self.raise_master(MasterFault::TorqueCount {
                    expected: self.n_axes,
                    got: torques_nm.len(),
                });
            } else {
                for axis_idx in 0..self.n_axes {
                    let Some(axis) = self.axes[axis_idx] else {
                        continue;
                    };
                    if axis
                        .config
                        .scaling
                        .joint_torque_permille(torques_nm[axis_idx])
                        .is_err()
                    {
                        self.raise(axis.config.node, AxisFault::InvalidTorqueCommand);
                        break;
                    }
                }
            }
        }
        let phase = self.phase;
        for axis_idx in 0..self.n_axes {
            let Some(axis) = self.axes[axis_idx].as_mut() else {
                continue;
            };
            let (controlword, target_torque_permille) = match phase {
                MasterPhase::Enabling => (
                    next_controlword_toward_enabled(axis.feedback.drive_state, axis.controlword),
                    0,
                ),
                MasterPhase::Operational => {
                    let torque_permille = torques_nm
                        .get(axis_idx)
                        .and_then(|torque_nm| {
                            axis.config.scaling.joint_torque_permille(*torque_nm).ok()
                        })
                        .unwrap_or(0);
                    (DriveCommand::EnableOperation.controlword(), torque_permille)
                }
                _ => (DriveCommand::QuickStop.controlword(), 0),
            };
            axis.controlword = controlword;
            out.push_frame(
                CstRpdo1 {
                    controlword,
                    target_torque_permille,
                }
                .encode(axis.config.node),
            )?;
        }
        Ok(self.status())
    }

    /// Disable on exit: RPDOs with disable voltage and torque 0, a SYNC so synchronous
    /// RPDOs take effect, then NMT enter pre-operational for every node. Phase Disabled.
    pub fn shutdown(
        &mut self,
        now_ns: u64,
        out: &mut impl FrameSink,
    ) -> Result<MasterStatus, SinkFull> {
        if self.cyclic() {
            for axis in self.axes.iter_mut().flatten() {
                axis.controlword = DriveCommand::DisableVoltage.controlword();
                out.push_frame(
                    CstRpdo1 {
                        controlword: axis.controlword,
                        target_torque_permille: 0,
                    }
                    .encode(axis.config.node),
                )?;
            }
            self.send_sync(now_ns, out)?;
        }
        for axis in self.axes.iter().flatten() {
            out.push_frame(encode_nmt(
                NmtCommand::EnterPreOperational,
                NmtTarget::Node(axis.config.node),
            ))?;
        }
        self.phase = MasterPhase::Disabled;
        Ok(self.status())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::emulator::{DriveEmulator, DriveEmulatorConfig};
    use crate::sim_bus::InProcessBus;

    const CYCLE_NS: u64 = 1_000_000;

    fn bus() -> InProcessBus {
        let scaling = AxisScaling::new(4096, 10.0, 3000).unwrap();
        let nodes = [NodeId::new(1).unwrap(), NodeId::new(2).unwrap()];
        let axes: Vec<AxisConfig> = nodes
            .iter()
            .map(|&node| AxisConfig { node, scaling })
            .collect();
        let master = Master::new(MasterConfig::new(CYCLE_NS), &axes).unwrap();
        let drives = nodes
            .iter()
            .map(|&node| {
                DriveEmulator::new(DriveEmulatorConfig {
                    node,
                    scaling,
                    watchdog_timeout_ns: 50 * CYCLE_NS,
                })
            })
            .collect();
        let mut bus = InProcessBus::new(master, drives, CYCLE_NS);
        bus.power_on_drives();
        bus
    }

    fn heartbeat(node: u8, state: NmtState) -> CanFrame {
        CanFrame::new(0x700 + u16::from(node), &[state.byte()]).unwrap()
    }

    fn run_to_enabling(bus: &mut InProcessBus) {
        let n_cycles = bus.run_until(200, &[0.0, 0.0], |s| s.phase != MasterPhase::Configuring);
        assert!(n_cycles.is_some(), "{:?}", bus.master.status());
        assert_eq!(bus.master.phase(), MasterPhase::Enabling);
    }

    #[test]
    fn stale_pre_operational_heartbeat_after_nmt_start_is_not_a_fault() {
        let mut bus = bus();
        // Node 2's first TPDO comes late, so nothing Operational is heard from it yet when
        // the stale heartbeat arrives.
        bus.set_rule(0x182, crate::sim_bus::FaultRule::Delay { cycles: 1 });
        run_to_enabling(&mut bus);
        // The drive produced this heartbeat just before it processed the NMT start; over a
        // real bus it reaches the master after the start went out.
        assert!(bus.master.in_start_grace(1, bus.now_ns()));
        bus.inject(heartbeat(2, NmtState::PreOperational));
        assert_eq!(bus.master.fault(), None);
        bus.clear_rule(0x182);
        bus.run_cycle(&[0.0, 0.0]);
        assert_eq!(bus.master.fault(), None);
        let n_cycles = bus.run_until(100, &[0.0, 0.0], |s| s.phase == MasterPhase::Operational);
        assert!(n_cycles.is_some(), "{:?}", bus.master.status());
        assert_eq!(bus.master.fault(), None);
    }

    #[test]
    fn pre_operational_heartbeat_is_a_fault_once_the_node_was_operational() {
        let mut bus = bus();
        run_to_enabling(&mut bus);
        // One cycle later node 1 has sent a TPDO: it is operational, the grace is over for it
        // even though the grace period has not elapsed.
        bus.run_cycle(&[0.0, 0.0]);
        bus.inject(heartbeat(1, NmtState::PreOperational));
        assert_eq!(
            bus.master.fault(),
            Some(MasterFault::Axis(NodeFault {
                node: NodeId::new(1).unwrap(),
                fault: AxisFault::NmtStateChanged {
                    state: NmtState::PreOperational
                },
            }))
        );
    }

    #[test]
    fn grace_period_expires_and_boot_up_is_never_excused() {
        let mut bus = bus();
        run_to_enabling(&mut bus);
        bus.master.axes[1].as_mut().unwrap().operational_seen = false;
        bus.master.enable_started_ns = 0;
        let late_ns = MasterConfig::new(CYCLE_NS).nmt_start_grace_ns + 1;
        assert!(!bus.master.in_start_grace(1, late_ns));
        assert!(bus.master.in_start_grace(1, 0));
        let mut bus = bus_with_boot_up();
        assert!(matches!(
            bus.master.fault(),
            Some(MasterFault::Axis(NodeFault {
                fault: AxisFault::NmtStateChanged {
                    state: NmtState::BootUp
                },
                ..
            }))
        ));
        bus.run_cycle(&[0.0, 0.0]);
        assert_eq!(bus.master.phase(), MasterPhase::Stopped);
    }

    #[test]
    fn missing_tpdos_right_after_nmt_start_are_not_counted_within_the_grace() {
        let mut bus = bus();
        // Node 2 answers nothing for the first 5 cycles after NMT start.
        bus.set_rule(0x182, crate::sim_bus::FaultRule::Drop);
        run_to_enabling(&mut bus);
        for _ in 0..5 {
            bus.run_cycle(&[0.0, 0.0]);
        }
        assert_eq!(bus.master.fault(), None);
        bus.clear_rule(0x182);
        let n_cycles = bus.run_until(100, &[0.0, 0.0], |s| s.phase == MasterPhase::Operational);
        assert!(n_cycles.is_some(), "{:?}", bus.master.status());
        // Once heard, misses count again.
        bus.set_rule(0x182, crate::sim_bus::FaultRule::Drop);
        bus.run_cycle(&[0.0, 0.0]);
        bus.run_cycle(&[0.0, 0.0]);
        assert!(matches!(
            bus.master.fault(),
            Some(MasterFault::Axis(NodeFault {
                fault: AxisFault::TpdoMissing { missed_cycles: 2 },
                ..
            }))
        ));
    }

    fn bus_with_boot_up() -> InProcessBus {
        let mut bus = bus();
        run_to_enabling(&mut bus);
        bus.inject(heartbeat(2, NmtState::BootUp));
        bus
    }
}
