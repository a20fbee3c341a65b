//! The classic CAN data frame (11-bit identifier, up to 8 bytes), node ids, COB-ID
//! classification per the CiA 301 predefined connection set, and fixed-capacity frame
//! sinks. No I/O: callers convert to and from their socket's frame type.

use core::fmt;

/// Largest standard (11-bit) CAN identifier.
pub const MAX_STANDARD_ID: u16 = 0x7FF;
/// Largest classic CAN payload, in bytes.
pub const MAX_PAYLOAD_BYTES: usize = 8;

/// COB-ID of the NMT node-control frame.
pub const COB_NMT: u16 = 0x000;
/// COB-ID of the SYNC frame.
pub const COB_SYNC: u16 = 0x080;
/// Base COB-ID of EMCY frames (`+ node id`).
pub const COB_EMCY_BASE: u16 = 0x080;
/// Base COB-ID of TPDO1 (`+ node id`); TPDO2..4 are at `+0x100` steps.
pub const COB_TPDO1_BASE: u16 = 0x180;
/// Base COB-ID of RPDO1 (`+ node id`); RPDO2..4 are at `+0x100` steps.
pub const COB_RPDO1_BASE: u16 = 0x200;
/// Base COB-ID of SDO server → client responses (`+ node id`).
pub const COB_SDO_RESPONSE_BASE: u16 = 0x580;
/// Base COB-ID of SDO client → server requests (`+ node id`).
pub const COB_SDO_REQUEST_BASE: u16 = 0x600;
/// Base COB-ID of NMT error control (heartbeat and boot-up, `+ node id`).
pub const COB_HEARTBEAT_BASE: u16 = 0x700;

/// Why a frame could not be built or decoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameError {
    /// The identifier does not fit in 11 bits.
    IdOutOfRange {
        /// The rejected identifier.
        id: u16,
    },
    /// The payload is longer than 8 bytes.
    PayloadTooLong {
        /// The rejected payload length.
        len: usize,
    },
    /// The frame has the wrong COB-ID for the decoder it was given.
    UnexpectedId {
        /// The frame's identifier.
        id: u16,
    },
    /// The frame has the wrong payload length for its protocol.
    UnexpectedLength {
        /// The frame's identifier.
        id: u16,
        /// The frame's payload length.
        len: u8,
    },
    /// A byte in the payload has a value the protocol does not define.
    InvalidContent {
        /// The frame's identifier.
        id: u16,
        /// Index of the offending byte.
        byte_idx: u8,
        /// The offending value.
        value: u8,
    },
}

impl fmt::Display for FrameError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            FrameError::IdOutOfRange { id } => {
                write!(f, "CAN id 0x{id:03X} does not fit in 11 bits")
            }
            FrameError::PayloadTooLong { len } => {
                write!(f, "CAN payload of {len} bytes exceeds 8 bytes")
            }
            FrameError::UnexpectedId { id } => write!(f, "unexpected COB-ID 0x{id:03X}"),
            FrameError::UnexpectedLength { id, len } => {
                write!(f, "frame 0x{id:03X} has unexpected length {len}")
            }
            FrameError::InvalidContent {
                id,
                byte_idx,
                value,
            } => write!(
                f,
                "frame 0x{id:03X} byte {byte_idx} has invalid value 0x{value:02X}"
            ),
        }
    }
}

impl std::error::Error for FrameError {}

/// A classic CAN data frame with a standard 11-bit identifier.
///
/// Invariants: `id <= 0x7FF`, `len <= 8`, and payload bytes past `len` are zero, so
/// two frames with the same id and payload compare equal.
#[derive(Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct CanFrame {
    id: u16,
    len: u8,
    data: [u8; MAX_PAYLOAD_BYTES],
}

impl CanFrame {
    /// Builds a frame, checking the identifier and the payload length.
    pub fn new(id: u16, payload: &[u8]) -> Result<Self, FrameError> {
        if id > MAX_STANDARD_ID {
            return Err(FrameError::IdOutOfRange { id });
        }
        if payload.len() > MAX_PAYLOAD_BYTES {
            return Err(FrameError::PayloadTooLong { len: payload.len() });
        }
        let mut data = [0u8; MAX_PAYLOAD_BYTES];
        data[..payload.len()].copy_from_slice(payload);
        Ok(Self {
            id,
            len: payload.len() as u8,
            data,
        })
    }

    /// Builds a frame from a fixed 8-byte buffer of which the first `len` bytes are used.
    pub fn from_parts(id: u16, len: u8, data: [u8; MAX_PAYLOAD_BYTES]) -> Result<Self, FrameError> {
        let len_usize = usize::from(len);
        if len_usize > MAX_PAYLOAD_BYTES {
            return Err(FrameError::PayloadTooLong { len: len_usize });
        }
        Self::new(id, &data[..len_usize])
    }

    /// Internal constructor for identifiers and lengths the codec knows are valid.
    pub(crate) fn new_unchecked(id: u16, payload: &[u8]) -> Self {
        debug_assert!(id <= MAX_STANDARD_ID && payload.len() <= MAX_PAYLOAD_BYTES);
        let mut data = [0u8; MAX_PAYLOAD_BYTES];
        let len = payload.len().min(MAX_PAYLOAD_BYTES);
        data[..len].copy_from_slice(&payload[..len]);
        Self {
            id: id & MAX_STANDARD_ID,
            len: len as u8,
            data,
        }
    }

    /// The 11-bit identifier (COB-ID).
    pub fn id(&self) -> u16 {
        self.id
    }

    /// The payload length (DLC), 0..=8.
    pub fn len(&self) -> u8 {
        self.len
    }

    /// True when the frame carries no payload (for example SYNC without counter).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The payload bytes (`len` of them).
    pub fn payload(&self) -> &[u8] {
        &self.data[..usize::from(self.len)]
    }

    /// The payload bytes, mutable (the length stays fixed). Used for fault injection.
    pub fn payload_mut(&mut self) -> &mut [u8] {
        &mut self.data[..usize::from(self.len)]
    }

    /// The full 8-byte buffer; bytes past `len` are zero.
    pub fn raw_data(&self) -> [u8; MAX_PAYLOAD_BYTES] {
        self.data
    }

    /// Changes the payload length, zeroing bytes that fall outside it and keeping the rest.
    /// Lengths over 8 are clamped to 8.
    pub fn set_len(&mut self, len: u8) {
        let len = len.min(MAX_PAYLOAD_BYTES as u8);
        for byte in &mut self.data[usize::from(len)..] {
            *byte = 0;
        }
        self.len = len;
    }

    /// Classifies the identifier per the predefined connection set.
    pub fn cob(&self) -> Cob {
        Cob::classify(self.id)
    }
}

impl fmt::Debug for CanFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Display::fmt(self, f)
    }
}

/// can-utils notation: `ID#DATA` in hex, e.g. `605#2F6060000A000000`.
impl fmt::Display for CanFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:03X}#", self.id)?;
        for byte in self.payload() {
            write!(f, "{byte:02X}")?;
        }
        Ok(())
    }
}

/// A CANopen node id, 1..=127.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct NodeId(u8);

/// The value is not a valid CANopen node id (1..=127).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct InvalidNodeId(pub u8);

impl fmt::Display for InvalidNodeId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "node id {} is outside 1..=127", self.0)
    }
}

impl std::error::Error for InvalidNodeId {}

impl NodeId {
    /// Checks and wraps a node id.
    pub const fn new(raw: u8) -> Result<Self, InvalidNodeId> {
        if raw >= 1 && raw <= 127 {
            Ok(Self(raw))
        } else {
            Err(InvalidNodeId(raw))
        }
    }

    /// The raw node id.
    pub const fn get(self) -> u8 {
        self.0
    }

    /// Adds the node id to a COB-ID base (`0x580 + id`, …).
    pub const fn cob_id(self, base: u16) -> u16 {
        base + self.0 as u16
    }
}

impl fmt::Display for NodeId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0)
    }
}

/// What a COB-ID means in the CiA 301 predefined connection set.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Cob {
    /// `0x000`: NMT node control.
    Nmt,
    /// `0x080`: SYNC.
    Sync,
    /// `0x080 + id`: emergency.
    Emcy(NodeId),
    /// `0x100`: TIME.
    Time,
    /// `0x180/0x280/0x380/0x480 + id`: transmit PDO `pdo_number` (1..=4) of a node.
    Tpdo {
        /// PDO number, 1..=4.
        pdo_number: u8,
        /// The producing node.
        node: NodeId,
    },
    /// `0x200/0x300/0x400/0x500 + id`: receive PDO `pdo_number` (1..=4) of a node.
    Rpdo {
        /// PDO number, 1..=4.
        pdo_number: u8,
        /// The consuming node.
        node: NodeId,
    },
    /// `0x580 + id`: SDO response from a node's server.
    SdoResponse(NodeId),
    /// `0x600 + id`: SDO request to a node's server.
    SdoRequest(NodeId),
    /// `0x700 + id`: heartbeat or boot-up of a node.
    Heartbeat(NodeId),
    /// Anything else (LSS, node id 0 in a per-node range, …).
    Other(u16),
}

impl Cob {
    /// Classifies an 11-bit identifier.
    pub fn classify(id: u16) -> Cob {
        let function = id & 0x780;
        let node = NodeId::new((id & 0x7F) as u8);
        match (function, node) {
            (0x000, _) if id == COB_NMT => Cob::Nmt,
            (0x080, _) if id == COB_SYNC => Cob::Sync,
            (0x080, Ok(node)) => Cob::Emcy(node),
            (0x100, _) if id == 0x100 => Cob::Time,
            (0x180 | 0x280 | 0x380 | 0x480, Ok(node)) => Cob::Tpdo {
                pdo_number: ((function - 0x180) >> 8) as u8 + 1,
                node,
            },
            (0x200 | 0x300 | 0x400 | 0x500, Ok(node)) => Cob::Rpdo {
                pdo_number: ((function - 0x200) >> 8) as u8 + 1,
                node,
            },
            (0x580, Ok(node)) => Cob::SdoResponse(node),
            (0x600, Ok(node)) => Cob::SdoRequest(node),
            (0x700, Ok(node)) => Cob::Heartbeat(node),
            _ => Cob::Other(id),
        }
    }
}

/// The sink was full: the frame was not stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SinkFull;

impl fmt::Display for SinkFull {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("frame sink is full")
    }
}

impl std::error::Error for SinkFull {}

/// Where protocol state machines put the frames they produce.
///
/// Implemented by [`FrameBuffer`]; a caller may implement it over its own fixed storage.
/// Implementations used on the cyclic path must not allocate.
pub trait FrameSink {
    /// Stores one frame, or reports that there is no room.
    fn push_frame(&mut self, frame: CanFrame) -> Result<(), SinkFull>;
}

/// A fixed-capacity list of frames, for allocation-free output.
#[derive(Clone, Copy, Debug)]
pub struct FrameBuffer<const N: usize> {
    frames: [CanFrame; N],
    n_frames: usize,
}

impl<const N: usize> Default for FrameBuffer<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> FrameBuffer<N> {
    /// An empty buffer.
    pub const fn new() -> Self {
        Self {
            frames: [CanFrame {
                id: 0,
                len: 0,
                data: [0; MAX_PAYLOAD_BYTES],
            }; N],
            n_frames: 0,
        }
    }

    /// The frames stored so far, in push order.
    pub fn as_slice(&self) -> &[CanFrame] {
        &self.frames[..self.n_frames]
    }

    /// Number of frames stored.
    pub fn len(&self) -> usize {
        self.n_frames
    }

    /// True when no frame is stored.
    pub fn is_empty(&self) -> bool {
        self.n_frames == 0
    }

    /// Removes all frames.
    pub fn clear(&mut self) {
        self.n_frames = 0;
    }

    /// The capacity `N`.
    pub const fn capacity(&self) -> usize {
        N
    }
}

impl<const N: usize> FrameSink for FrameBuffer<N> {
    fn push_frame(&mut self, frame: CanFrame) -> Result<(), SinkFull> {
        let slot = self.frames.get_mut(self.n_frames).ok_or(SinkFull)?;
        *slot = frame;
        self.n_frames += 1;
        Ok(())
    }
}

/// Reads a little-endian u16 at `offset` (caller guarantees bounds).
pub(crate) fn le_u16(bytes: &[u8], offset: usize) -> u16 {
    u16::from_le_bytes([bytes[offset], bytes[offset + 1]])
}

/// Reads a little-endian u32 at `offset` (caller guarantees bounds).
pub(crate) fn le_u32(bytes: &[u8], offset: usize) -> u32 {
    u32::from_le_bytes([
        bytes[offset],
        bytes[offset + 1],
        bytes[offset + 2],
        bytes[offset + 3],
    ])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_construction_validates_id_and_length() {
        assert_eq!(
            CanFrame::new(0x800, &[]),
            Err(FrameError::IdOutOfRange { id: 0x800 })
        );
        assert_eq!(
            CanFrame::new(0x123, &[0; 9]),
            Err(FrameError::PayloadTooLong { len: 9 })
        );
        let frame = CanFrame::new(0x7FF, &[1, 2, 3]).unwrap();
        assert_eq!(frame.id(), 0x7FF);
        assert_eq!(frame.len(), 3);
        assert_eq!(frame.payload(), &[1, 2, 3]);
        assert_eq!(frame.raw_data(), [1, 2, 3, 0, 0, 0, 0, 0]);
        assert_eq!(frame.to_string(), "7FF#010203");
        assert_eq!(
            CanFrame::from_parts(0x10, 9, [0; 8]),
            Err(FrameError::PayloadTooLong { len: 9 })
        );
    }

    #[test]
    fn set_len_zeroes_bytes_past_the_new_length() {
        let mut frame = CanFrame::new(0x181, &[1, 2, 3, 4]).unwrap();
        frame.set_len(2);
        assert_eq!(frame.raw_data(), [1, 2, 0, 0, 0, 0, 0, 0]);
        frame.set_len(4);
        assert_eq!(frame.payload(), &[1, 2, 0, 0]);
    }

    #[test]
    fn node_id_range() {
        assert_eq!(NodeId::new(0), Err(InvalidNodeId(0)));
        assert_eq!(NodeId::new(128), Err(InvalidNodeId(128)));
        assert_eq!(NodeId::new(127).unwrap().get(), 127);
        assert_eq!(NodeId::new(5).unwrap().cob_id(COB_SDO_REQUEST_BASE), 0x605);
    }

    #[test]
    fn cob_classification_follows_the_predefined_connection_set() {
        let n5 = NodeId::new(5).unwrap();
        let cases = [
            (0x000, Cob::Nmt),
            (0x080, Cob::Sync),
            (0x085, Cob::Emcy(n5)),
            (0x100, Cob::Time),
            (
                0x185,
                Cob::Tpdo {
                    pdo_number: 1,
                    node: n5,
                },
            ),
            (
                0x285,
                Cob::Tpdo {
                    pdo_number: 2,
                    node: n5,
                },
            ),
            (
                0x485,
                Cob::Tpdo {
                    pdo_number: 4,
                    node: n5,
                },
            ),
            (
                0x205,
                Cob::Rpdo {
                    pdo_number: 1,
                    node: n5,
                },
            ),
            (
                0x505,
                Cob::Rpdo {
                    pdo_number: 4,
                    node: n5,
                },
            ),
            (0x585, Cob::SdoResponse(n5)),
            (0x605, Cob::SdoRequest(n5)),
            (0x705, Cob::Heartbeat(n5)),
            (0x180, Cob::Other(0x180)),
            (0x7E5, Cob::Other(0x7E5)),
            (0x001, Cob::Other(0x001)),
        ];
        for (id, expected) in cases {
            assert_eq!(Cob::classify(id), expected, "id 0x{id:03X}");
        }
    }

    #[test]
    fn frame_buffer_reports_full() {
        let mut buffer = FrameBuffer::<2>::new();
        let frame = CanFrame::new(0x80, &[]).unwrap();
        assert_eq!(buffer.push_frame(frame), Ok(()));
        assert_eq!(buffer.push_frame(frame), Ok(()));
        assert_eq!(buffer.push_frame(frame), Err(SinkFull));
        assert_eq!(buffer.len(), 2);
        buffer.clear();
        assert!(buffer.is_empty());
    }
}
