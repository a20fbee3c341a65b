//! NMT node control (`0x000`) and NMT error control: heartbeat and boot-up (`0x700 + id`).

use core::fmt;

use crate::frame::{COB_HEARTBEAT_BASE, COB_NMT, CanFrame, Cob, FrameError, NodeId};

/// NMT command specifiers (byte 0 of the `0x000` frame).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NmtCommand {
    /// `0x01`: start remote node → Operational.
    Start,
    /// `0x02`: stop remote node → Stopped.
    Stop,
    /// `0x80`: enter Pre-operational.
    EnterPreOperational,
    /// `0x81`: reset node (application and communication).
    ResetNode,
    /// `0x82`: reset communication.
    ResetCommunication,
}

impl NmtCommand {
    /// The command specifier byte.
    pub const fn specifier(self) -> u8 {
        match self {
            NmtCommand::Start => 0x01,
            NmtCommand::Stop => 0x02,
            NmtCommand::EnterPreOperational => 0x80,
            NmtCommand::ResetNode => 0x81,
            NmtCommand::ResetCommunication => 0x82,
        }
    }

    /// Parses a command specifier byte.
    pub const fn from_specifier(byte: u8) -> Option<Self> {
        match byte {
            0x01 => Some(NmtCommand::Start),
            0x02 => Some(NmtCommand::Stop),
            0x80 => Some(NmtCommand::EnterPreOperational),
            0x81 => Some(NmtCommand::ResetNode),
            0x82 => Some(NmtCommand::ResetCommunication),
            _ => None,
        }
    }
}

/// Which nodes an NMT command addresses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NmtTarget {
    /// Node id 0 on the wire: every node.
    All,
    /// One node.
    Node(NodeId),
}

impl NmtTarget {
    /// The node id byte on the wire (0 = all).
    pub const fn raw(self) -> u8 {
        match self {
            NmtTarget::All => 0,
            NmtTarget::Node(node) => node.get(),
        }
    }

    /// True if a node with this id must obey the command.
    pub fn addresses(self, node: NodeId) -> bool {
        match self {
            NmtTarget::All => true,
            NmtTarget::Node(target) => target == node,
        }
    }
}

/// Encodes an NMT node-control frame: `000#<cs><node>`.
pub fn encode_nmt(command: NmtCommand, target: NmtTarget) -> CanFrame {
    CanFrame::new_unchecked(COB_NMT, &[command.specifier(), target.raw()])
}

/// Decodes an NMT node-control frame.
pub fn decode_nmt(frame: &CanFrame) -> Result<(NmtCommand, NmtTarget), FrameError> {
    let id = frame.id();
    if id != COB_NMT {
        return Err(FrameError::UnexpectedId { id });
    }
    let payload = frame.payload();
    if payload.len() != 2 {
        return Err(FrameError::UnexpectedLength {
            id,
            len: frame.len(),
        });
    }
    let command = NmtCommand::from_specifier(payload[0]).ok_or(FrameError::InvalidContent {
        id,
        byte_idx: 0,
        value: payload[0],
    })?;
    let target = match payload[1] {
        0 => NmtTarget::All,
        raw => NmtTarget::Node(NodeId::new(raw).map_err(|_| FrameError::InvalidContent {
            id,
            byte_idx: 1,
            value: raw,
        })?),
    };
    Ok((command, target))
}

/// The NMT state a node reports in its heartbeat (`0x700 + id`, 1 byte).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NmtState {
    /// `0x00`: boot-up message (the node just entered Pre-operational).
    BootUp,
    /// `0x04`: Stopped.
    Stopped,
    /// `0x05`: Operational.
    Operational,
    /// `0x7F`: Pre-operational.
    PreOperational,
}

impl NmtState {
    /// The state byte on the wire.
    pub const fn byte(self) -> u8 {
        match self {
            NmtState::BootUp => 0x00,
            NmtState::Stopped => 0x04,
            NmtState::Operational => 0x05,
            NmtState::PreOperational => 0x7F,
        }
    }

    /// Parses a state byte; bit 7 (the node-guarding toggle bit) is ignored.
    pub const fn from_byte(byte: u8) -> Option<Self> {
        match byte & 0x7F {
            0x00 => Some(NmtState::BootUp),
            0x04 => Some(NmtState::Stopped),
            0x05 => Some(NmtState::Operational),
            0x7F => Some(NmtState::PreOperational),
            _ => None,
        }
    }
}

impl fmt::Display for NmtState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            NmtState::BootUp => "boot-up",
            NmtState::Stopped => "stopped",
            NmtState::Operational => "operational",
            NmtState::PreOperational => "pre-operational",
        })
    }
}

/// Encodes a heartbeat (or, with [`NmtState::BootUp`], the boot-up message).
pub fn encode_heartbeat(node: NodeId, state: NmtState) -> CanFrame {
    CanFrame::new_unchecked(node.cob_id(COB_HEARTBEAT_BASE), &[state.byte()])
}

/// Decodes a heartbeat or boot-up message.
pub fn decode_heartbeat(frame: &CanFrame) -> Result<(NodeId, NmtState), FrameError> {
    let id = frame.id();
    let Cob::Heartbeat(node) = frame.cob() else {
        return Err(FrameError::UnexpectedId { id });
    };
    let payload = frame.payload();
    if payload.len() != 1 {
        return Err(FrameError::UnexpectedLength {
            id,
            len: frame.len(),
        });
    }
    let state = NmtState::from_byte(payload[0]).ok_or(FrameError::InvalidContent {
        id,
        byte_idx: 0,
        value: payload[0],
    })?;
    Ok((node, state))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn node(raw: u8) -> NodeId {
        NodeId::new(raw).unwrap()
    }

    #[test]
    fn nmt_golden_frames() {
        let n5 = NmtTarget::Node(node(5));
        assert_eq!(encode_nmt(NmtCommand::Start, n5).to_string(), "000#0105");
        assert_eq!(encode_nmt(NmtCommand::Stop, n5).to_string(), "000#0205");
        assert_eq!(
            encode_nmt(NmtCommand::EnterPreOperational, n5).to_string(),
            "000#8005"
        );
        assert_eq!(
            encode_nmt(NmtCommand::ResetNode, n5).to_string(),
            "000#8105"
        );
        assert_eq!(
            encode_nmt(NmtCommand::ResetCommunication, NmtTarget::Node(node(4))).to_string(),
            "000#8204"
        );
        assert_eq!(
            encode_nmt(NmtCommand::Start, NmtTarget::All).payload(),
            &[0x01, 0x00]
        );
    }

    #[test]
    fn nmt_round_trip_and_errors() {
        let frame = encode_nmt(NmtCommand::ResetCommunication, NmtTarget::All);
        assert_eq!(
            decode_nmt(&frame),
            Ok((NmtCommand::ResetCommunication, NmtTarget::All))
        );
        let bad_cs = CanFrame::new(0, &[0x03, 0x05]).unwrap();
        assert_eq!(
            decode_nmt(&bad_cs),
            Err(FrameError::InvalidContent {
                id: 0,
                byte_idx: 0,
                value: 0x03
            })
        );
        let bad_node = CanFrame::new(0, &[0x01, 0x80]).unwrap();
        assert_eq!(
            decode_nmt(&bad_node),
            Err(FrameError::InvalidContent {
                id: 0,
                byte_idx: 1,
                value: 0x80
            })
        );
        let short = CanFrame::new(0, &[0x01]).unwrap();
        assert_eq!(
            decode_nmt(&short),
            Err(FrameError::UnexpectedLength { id: 0, len: 1 })
        );
        assert!(NmtTarget::All.addresses(node(9)));
        assert!(!NmtTarget::Node(node(8)).addresses(node(9)));
    }

    #[test]
    fn heartbeat_golden_frames() {
        assert_eq!(
            encode_heartbeat(node(4), NmtState::BootUp).to_string(),
            "704#00"
        );
        assert_eq!(
            encode_heartbeat(node(5), NmtState::Operational).to_string(),
            "705#05"
        );
        assert_eq!(
            encode_heartbeat(node(5), NmtState::PreOperational).to_string(),
            "705#7F"
        );
        assert_eq!(
            encode_heartbeat(node(5), NmtState::Stopped).to_string(),
            "705#04"
        );
    }

    #[test]
    fn heartbeat_decode_ignores_toggle_bit() {
        let frame = CanFrame::new(0x705, &[0x85]).unwrap();
        assert_eq!(
            decode_heartbeat(&frame),
            Ok((node(5), NmtState::Operational))
        );
        let bad = CanFrame::new(0x705, &[0x06]).unwrap();
        assert_eq!(
            decode_heartbeat(&bad),
            Err(FrameError::InvalidContent {
                id: 0x705,
                byte_idx: 0,
                value: 0x06
            })
        );
        let wrong_id = CanFrame::new(0x185, &[0x05]).unwrap();
        assert_eq!(
            decode_heartbeat(&wrong_id),
            Err(FrameError::UnexpectedId { id: 0x185 })
        );
    }
}
