//! The CAN master for tdcim's CST axes: bring-up sequencer (NMT, SDO configuration with
//! checked responses, NMT start, CiA 402 enable sequence) and the cyclic exchange (SYNC,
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
    ObjectAddress, SdoAbortCode, SdoRequest, SdoResponse, SdoValue, decode_response, encode_request,
};
use crate::sync::encode_sync;

/// Most axes one [`Master`] drives (one CAN bus carries at most about 4 at 1 kHz).
pub const MAX_AXES: usize = 8;
/// Capacity of a [`BringUpPlan`].
pub const MAX_BRING_UP_STEPS: usize = 40;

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
}

impl MasterConfig {
    /// Defaults for a cycle period: 100 ms heartbeat with a 300 ms timeout, no velocity
    /// TPDO, 100 ms SDO timeout, 2 s to enable, fault after 2 missed TPDO cycles, 200 ms
    /// grace for stale Pre-operational heartbeats after NMT start.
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
    /// Upload; expects an expedited upload response that passes the check.
    Read {
        /// Object read.
        address: ObjectAddress,
        /// Check applied to the value.
        check: ReadCheck,
    },
}

impl BringUpStep {
    /// The object addressed.
    pub fn address(&self) -> ObjectAddress {
        match *self {
            BringUpStep::Write(write) => write.address,
            BringUpStep::Read { address, .. } => address,
        }
    }

    /// The SDO request to send.
    pub fn request(&self) -> SdoRequest {
        match *self {
            BringUpStep::Write(write) => SdoRequest::Download {
                address: write.address,
                value: write.value,
            },
            BringUpStep::Read { address, .. } => SdoRequest::Upload { address },
        }
    }

    fn access(&self) -> SdoAccess {
        match self {
            BringUpStep::Write(_) => SdoAccess::Write,
            BringUpStep::Read { .. } => SdoAccess::Read,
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

/// The bring-up for one axis: read `0x1000` (must be a CiA 402 device), write `0x1017`,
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
                continue;
            }
            if let Some(step) = axis.plan.steps().get(axis.next_step_idx) {
                out.push_frame(encode_request(axis.config.node, &step.request()))?;
                if let Some(axis) = self.axes[axis_idx].as_mut() {
                    axis.in_flight = Some(InFlightSdo {
                        step_idx: axis.next_step_idx,
                        sent_ns: now_ns,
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
        if response.address() != address {
            // A late answer to an earlier request: not ours to act on.
            return FrameDisposition::Ignored;
        }
        let outcome = match (step, response) {
            (_, SdoResponse::Abort { code, .. }) => Err(AxisFault::SdoAborted {
                access,
                address,
                code,
            }),
            (BringUpStep::Write(_), SdoResponse::DownloadAck { .. }) => Ok(()),
            (BringUpStep::Read { check, .. }, SdoResponse::Upload { value, .. }) => {
                let actual = value.raw();
                match check {
                    ReadCheck::Equals(expected) if actual != expected => {
                        Err(AxisFault::UnexpectedValue {
                            address,
                            expected,
                            actual,
                        })
                    }
                    ReadCheck::LowWordEquals(expected)
                        if actual & 0xFFFF != u32::from(expected) =>
                    {
                        Err(AxisFault::UnexpectedValue {
                            address,
                            expected: u32::from(expected),
                            actual,
                        })
                    }
                    _ => Ok(()),
                }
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
            } else if self.in_start_grace(axis_idx, now_ns) {
                // Right after NMT start a drive may not have processed the start before the
                // first SYNCs: not a miss until it was heard operational or the grace ended.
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
