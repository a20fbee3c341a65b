//! SDO transfers (CiA 301): expedited and segmented upload and download (initiate,
//! segments with their toggle bit, acknowledgements) and abort with the standard abort
//! codes. Block transfers are not implemented: a block-initiate frame decodes to
//! [`SdoRequest::Unsupported`] so a server can answer it with abort `0x05040001`, which
//! CiA 301 lets a client take as "fall back to segmented".

use core::fmt;

use crate::frame::{
    COB_SDO_REQUEST_BASE, COB_SDO_RESPONSE_BASE, CanFrame, Cob, FrameError, NodeId, le_u16, le_u32,
};

/// The standard CiA 301 SDO abort codes, plus `Other` for codes outside the standard.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SdoAbortCode {
    /// `0x05030000` toggle bit not alternated.
    ToggleBitNotAlternated,
    /// `0x05040000` SDO protocol timed out.
    Timeout,
    /// `0x05040001` client/server command specifier not valid or unknown.
    InvalidCommandSpecifier,
    /// `0x05040002` invalid block size.
    InvalidBlockSize,
    /// `0x05040003` invalid sequence number.
    InvalidSequenceNumber,
    /// `0x05040004` CRC error.
    CrcError,
    /// `0x05040005` out of memory.
    OutOfMemory,
    /// `0x06010000` unsupported access to an object.
    UnsupportedAccess,
    /// `0x06010001` attempt to read a write-only object.
    WriteOnly,
    /// `0x06010002` attempt to write a read-only object.
    ReadOnly,
    /// `0x06020000` object does not exist in the object dictionary.
    ObjectDoesNotExist,
    /// `0x06040041` object cannot be mapped to the PDO.
    NotMappable,
    /// `0x06040042` number and length of mapped objects would exceed PDO length.
    PdoLengthExceeded,
    /// `0x06040043` general parameter incompatibility.
    ParameterIncompatibility,
    /// `0x06040047` general internal incompatibility in the device.
    InternalIncompatibility,
    /// `0x06060000` access failed due to a hardware error.
    HardwareError,
    /// `0x06070010` data type does not match, length of service parameter does not match.
    LengthMismatch,
    /// `0x06070012` data type does not match, length of service parameter too high.
    LengthTooHigh,
    /// `0x06070013` data type does not match, length of service parameter too low.
    LengthTooLow,
    /// `0x06090011` sub-index does not exist.
    SubIndexDoesNotExist,
    /// `0x06090030` value range of parameter exceeded.
    ValueRange,
    /// `0x06090031` value of parameter written too high.
    ValueTooHigh,
    /// `0x06090032` value of parameter written too low.
    ValueTooLow,
    /// `0x06090036` maximum value is less than minimum value.
    MaxLessThanMin,
    /// `0x060A0023` resource not available: SDO connection.
    ResourceNotAvailable,
    /// `0x08000000` general error.
    GeneralError,
    /// `0x08000020` data cannot be transferred or stored to the application.
    CannotStore,
    /// `0x08000021` data cannot be stored because of local control.
    CannotStoreLocalControl,
    /// `0x08000022` data cannot be stored because of the present device state.
    CannotStoreDeviceState,
    /// `0x08000023` object dictionary not present or dynamic generation failed.
    NoObjectDictionary,
    /// `0x08000024` no data available.
    NoDataAvailable,
    /// A code outside the CiA 301 list (vendor specific).
    Other(u32),
}

/// Every standard code with its value and message, in ascending order.
const ABORT_TABLE: [(SdoAbortCode, u32, &str); 31] = [
    (
        SdoAbortCode::ToggleBitNotAlternated,
        0x0503_0000,
        "toggle bit not alternated",
    ),
    (SdoAbortCode::Timeout, 0x0504_0000, "SDO protocol timed out"),
    (
        SdoAbortCode::InvalidCommandSpecifier,
        0x0504_0001,
        "client/server command specifier not valid or unknown",
    ),
    (
        SdoAbortCode::InvalidBlockSize,
        0x0504_0002,
        "invalid block size",
    ),
    (
        SdoAbortCode::InvalidSequenceNumber,
        0x0504_0003,
        "invalid sequence number",
    ),
    (SdoAbortCode::CrcError, 0x0504_0004, "CRC error"),
    (SdoAbortCode::OutOfMemory, 0x0504_0005, "out of memory"),
    (
        SdoAbortCode::UnsupportedAccess,
        0x0601_0000,
        "unsupported access to an object",
    ),
    (
        SdoAbortCode::WriteOnly,
        0x0601_0001,
        "attempt to read a write-only object",
    ),
    (
        SdoAbortCode::ReadOnly,
        0x0601_0002,
        "attempt to write a read-only object",
    ),
    (
        SdoAbortCode::ObjectDoesNotExist,
        0x0602_0000,
        "object does not exist in the object dictionary",
    ),
    (
        SdoAbortCode::NotMappable,
        0x0604_0041,
        "object cannot be mapped to the PDO",
    ),
    (
        SdoAbortCode::PdoLengthExceeded,
        0x0604_0042,
        "number and length of objects to be mapped exceeds PDO length",
    ),
    (
        SdoAbortCode::ParameterIncompatibility,
        0x0604_0043,
        "general parameter incompatibility",
    ),
    (
        SdoAbortCode::InternalIncompatibility,
        0x0604_0047,
        "general internal incompatibility in the device",
    ),
    (
        SdoAbortCode::HardwareError,
        0x0606_0000,
        "access failed due to a hardware error",
    ),
    (
        SdoAbortCode::LengthMismatch,
        0x0607_0010,
        "data type does not match, length of service parameter does not match",
    ),
    (
        SdoAbortCode::LengthTooHigh,
        0x0607_0012,
        "data type does not match, length of service parameter too high",
    ),
    (
        SdoAbortCode::LengthTooLow,
        0x0607_0013,
        "data type does not match, length of service parameter too low",
    ),
    (
        SdoAbortCode::SubIndexDoesNotExist,
        0x0609_0011,
        "sub-index does not exist",
    ),
    (
        SdoAbortCode::ValueRange,
        0x0609_0030,
        "value range of parameter exceeded",
    ),
    (
        SdoAbortCode::ValueTooHigh,
        0x0609_0031,
        "value of parameter written too high",
    ),
    (
        SdoAbortCode::ValueTooLow,
        0x0609_0032,
        "value of parameter written too low",
    ),
    (
        SdoAbortCode::MaxLessThanMin,
        0x0609_0036,
        "maximum value is less than minimum value",
    ),
    (
        SdoAbortCode::ResourceNotAvailable,
        0x060A_0023,
        "resource not available: SDO connection",
    ),
    (SdoAbortCode::GeneralError, 0x0800_0000, "general error"),
    (
        SdoAbortCode::CannotStore,
        0x0800_0020,
        "data cannot be transferred or stored to the application",
    ),
    (
        SdoAbortCode::CannotStoreLocalControl,
        0x0800_0021,
        "data cannot be transferred or stored because of local control",
    ),
    (
        SdoAbortCode::CannotStoreDeviceState,
        0x0800_0022,
        "data cannot be transferred or stored because of the present device state",
    ),
    (
        SdoAbortCode::NoObjectDictionary,
        0x0800_0023,
        "object dictionary dynamic generation failed or no object dictionary present",
    ),
    (
        SdoAbortCode::NoDataAvailable,
        0x0800_0024,
        "no data available",
    ),
];

impl SdoAbortCode {
    /// The 32-bit code on the wire.
    pub fn code(self) -> u32 {
        if let SdoAbortCode::Other(code) = self {
            return code;
        }
        ABORT_TABLE
            .iter()
            .find(|(variant, _, _)| *variant == self)
            .map_or(0, |(_, code, _)| *code)
    }

    /// Maps a wire code to its variant (`Other` for non-standard codes).
    pub fn from_code(code: u32) -> Self {
        ABORT_TABLE
            .iter()
            .find(|(_, value, _)| *value == code)
            .map_or(SdoAbortCode::Other(code), |(variant, _, _)| *variant)
    }

    /// A human-readable message (CiA 301 wording, lower case).
    pub fn message(self) -> &'static str {
        ABORT_TABLE
            .iter()
            .find(|(variant, _, _)| *variant == self)
            .map_or("vendor-specific abort code", |(_, _, message)| message)
    }
}

/// `0x06090030 value range of parameter exceeded`.
impl fmt::Display for SdoAbortCode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "0x{:08X} {}", self.code(), self.message())
    }
}

/// An expedited SDO value: 1 to 4 bytes, held little-endian in a u32.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct SdoValue {
    size_bytes: u8,
    raw: u32,
}

impl SdoValue {
    /// Builds a value of `size_bytes` (1..=4) bytes; bits above the size are dropped.
    /// Returns `None` for a size outside 1..=4.
    pub const fn new(size_bytes: u8, raw: u32) -> Option<Self> {
        if size_bytes == 0 || size_bytes > 4 {
            return None;
        }
        let mask = if size_bytes == 4 {
            u32::MAX
        } else {
            (1u32 << (8 * size_bytes as u32)) - 1
        };
        Some(Self {
            size_bytes,
            raw: raw & mask,
        })
    }

    /// An UNSIGNED8 value.
    pub const fn u8(value: u8) -> Self {
        Self {
            size_bytes: 1,
            raw: value as u32,
        }
    }
    /// An UNSIGNED16 value.
    pub const fn u16(value: u16) -> Self {
        Self {
            size_bytes: 2,
            raw: value as u32,
        }
    }
    /// An UNSIGNED32 value.
    pub const fn u32(value: u32) -> Self {
        Self {
            size_bytes: 4,
            raw: value,
        }
    }
    /// An INTEGER8 value.
    pub const fn i8(value: i8) -> Self {
        Self::u8(value as u8)
    }
    /// An INTEGER16 value.
    pub const fn i16(value: i16) -> Self {
        Self::u16(value as u16)
    }
    /// An INTEGER32 value.
    pub const fn i32(value: i32) -> Self {
        Self::u32(value as u32)
    }

    /// Size in bytes, 1..=4.
    pub const fn size_bytes(self) -> u8 {
        self.size_bytes
    }
    /// The value zero-extended to u32.
    pub const fn raw(self) -> u32 {
        self.raw
    }
    /// The value sign-extended from its size to i32.
    pub const fn as_signed(self) -> i32 {
        let shift = 32 - 8 * self.size_bytes as u32;
        ((self.raw << shift) as i32) >> shift
    }
    /// The value as 4 little-endian bytes (unused high bytes zero).
    pub const fn to_le_bytes(self) -> [u8; 4] {
        self.raw.to_le_bytes()
    }
}

impl fmt::Display for SdoValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let width = usize::from(self.size_bytes) * 2;
        write!(f, "0x{:0width$X}", self.raw)
    }
}

/// An object dictionary address: index and sub-index.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct ObjectAddress {
    /// Object index.
    pub index: u16,
    /// Sub-index.
    pub sub: u8,
}

impl ObjectAddress {
    /// Builds an address.
    pub const fn new(index: u16, sub: u8) -> Self {
        Self { index, sub }
    }
}

/// `0x6060:00`.
impl fmt::Display for ObjectAddress {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "0x{:04X}:{:02X}", self.index, self.sub)
    }
}

/// A client → server SDO frame (`0x600 + id`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SdoRequest {
    /// Expedited download (write).
    Download {
        /// Object written.
        address: ObjectAddress,
        /// Value written.
        value: SdoValue,
    },
    /// Initiate upload (read); the server answers expedited or starts a segmented upload.
    Upload {
        /// Object read.
        address: ObjectAddress,
    },
    /// Initiate a segmented download (write); the data follows in
    /// [`SdoRequest::DownloadSegment`]s.
    DownloadSegmented {
        /// Object written.
        address: ObjectAddress,
        /// Total size announced (`s = 1`), or `None` when not indicated.
        size_bytes: Option<u32>,
    },
    /// One segment of a segmented download.
    DownloadSegment {
        /// Toggle bit: 0 for the first segment, then alternating.
        toggle: bool,
        /// The segment's data, 0..=7 bytes.
        data: SegmentData,
        /// `c = 1`: no more segments follow.
        last: bool,
    },
    /// Request for the next segment of a segmented upload.
    UploadSegment {
        /// Toggle bit: 0 for the first segment, then alternating.
        toggle: bool,
    },
    /// A transfer this codec does not support (block transfer, unknown command specifier);
    /// the server should abort with [`SdoAbortCode::InvalidCommandSpecifier`].
    Unsupported {
        /// The address bytes of the frame, as sent.
        address: ObjectAddress,
        /// The command byte.
        command: u8,
    },
    /// Abort by the client.
    Abort {
        /// Object of the aborted transfer.
        address: ObjectAddress,
        /// Reason.
        code: SdoAbortCode,
    },
}

/// A server → client SDO frame (`0x580 + id`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SdoResponse {
    /// Download (write) confirmed.
    DownloadAck {
        /// Object written.
        address: ObjectAddress,
    },
    /// Expedited upload (read) response.
    Upload {
        /// Object read.
        address: ObjectAddress,
        /// Value read.
        value: SdoValue,
    },
    /// The server started a segmented upload; the client fetches the data with
    /// [`SdoRequest::UploadSegment`].
    SegmentedUpload {
        /// Object read.
        address: ObjectAddress,
        /// Announced size in bytes (`s = 1`), or `None` when not indicated.
        size_bytes: Option<u32>,
    },
    /// One segment of a segmented upload.
    UploadSegment {
        /// Toggle bit, equal to the request's.
        toggle: bool,
        /// The segment's data, 0..=7 bytes.
        data: SegmentData,
        /// `c = 1`: the upload is complete.
        last: bool,
    },
    /// A download segment confirmed.
    DownloadSegmentAck {
        /// Toggle bit, equal to the segment's.
        toggle: bool,
    },
    /// Transfer aborted by the server.
    Abort {
        /// Object of the aborted transfer.
        address: ObjectAddress,
        /// Reason.
        code: SdoAbortCode,
    },
}

impl SdoResponse {
    /// The object the response refers to; `None` for segments, which carry no address.
    pub fn address(&self) -> Option<ObjectAddress> {
        match *self {
            SdoResponse::DownloadAck { address }
            | SdoResponse::Upload { address, .. }
            | SdoResponse::SegmentedUpload { address, .. }
            | SdoResponse::Abort { address, .. } => Some(address),
            SdoResponse::UploadSegment { .. } | SdoResponse::DownloadSegmentAck { .. } => None,
        }
    }
}

/// The data of one SDO segment: up to 7 bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub struct SegmentData {
    bytes: [u8; 7],
    len: u8,
}

impl SegmentData {
    /// Most bytes one segment carries.
    pub const CAPACITY: usize = 7;

    /// The first up to 7 bytes of `data`.
    pub fn new(data: &[u8]) -> Self {
        let len = data.len().min(Self::CAPACITY);
        let mut bytes = [0u8; 7];
        bytes[..len].copy_from_slice(&data[..len]);
        Self {
            bytes,
            len: len as u8,
        }
    }

    /// The bytes.
    pub fn as_slice(&self) -> &[u8] {
        &self.bytes[..usize::from(self.len)]
    }

    /// Number of bytes, 0..=7.
    pub fn len(&self) -> usize {
        usize::from(self.len)
    }

    /// True for an empty segment.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

const CCS_DOWNLOAD_SEGMENT: u8 = 0;
const CCS_DOWNLOAD_INITIATE: u8 = 1;
const CCS_UPLOAD_INITIATE: u8 = 2;
const CCS_UPLOAD_SEGMENT: u8 = 3;
const CS_ABORT: u8 = 4;
const SCS_UPLOAD_SEGMENT: u8 = 0;
const SCS_DOWNLOAD_SEGMENT: u8 = 1;
const SCS_UPLOAD_INITIATE: u8 = 2;
const SCS_DOWNLOAD_INITIATE: u8 = 3;
/// Toggle bit of segment frames (bit 4 of the command byte).
const TOGGLE_BIT: u8 = 0x10;

/// A segment frame: `cs<<5 | t<<4 | (7 - len)<<1 | c`, then up to 7 data bytes.
fn segment_payload(cs: u8, toggle: bool, data: SegmentData, last: bool) -> [u8; 8] {
    let mut payload = [0u8; 8];
    payload[0] = (cs << 5)
        | if toggle { TOGGLE_BIT } else { 0 }
        | (((SegmentData::CAPACITY - data.len()) as u8) << 1)
        | u8::from(last);
    payload[1..1 + data.len()].copy_from_slice(data.as_slice());
    payload
}

/// Reads the toggle, data and last flag of a segment frame (`n` = bytes without data).
fn segment_of(payload: &[u8]) -> (bool, SegmentData, bool) {
    let command = payload[0];
    let n_unused = usize::from((command >> 1) & 0b111);
    let len = SegmentData::CAPACITY - n_unused;
    (
        command & TOGGLE_BIT != 0,
        SegmentData::new(&payload[1..1 + len]),
        command & 0b1 != 0,
    )
}

/// A command byte with only the specifier and the toggle bit (segment request / ack).
fn toggle_payload(cs: u8, toggle: bool) -> [u8; 8] {
    let mut payload = [0u8; 8];
    payload[0] = (cs << 5) | if toggle { TOGGLE_BIT } else { 0 };
    payload
}

fn sdo_payload(command: u8, address: ObjectAddress, data: [u8; 4]) -> [u8; 8] {
    let index = address.index.to_le_bytes();
    [
        command,
        index[0],
        index[1],
        address.sub,
        data[0],
        data[1],
        data[2],
        data[3],
    ]
}

/// Command byte of an expedited transfer with size indicated: `cs<<5 | n<<2 | e | s`.
fn expedited_command(cs: u8, value: SdoValue) -> u8 {
    (cs << 5) | ((4 - value.size_bytes()) << 2) | 0b11
}

/// Splits an 8-byte SDO payload into command, address and data.
fn split(payload: &[u8]) -> (u8, ObjectAddress, u32) {
    (
        payload[0],
        ObjectAddress::new(le_u16(payload, 1), payload[3]),
        le_u32(payload, 4),
    )
}

/// Reads the expedited data of an initiate frame: size from `n` if `s` is set, else 4.
fn expedited_value(command: u8, data: u32) -> SdoValue {
    let size_bytes = if command & 0b01 != 0 {
        4 - ((command >> 2) & 0b11)
    } else {
        4
    };
    SdoValue::new(size_bytes, data).unwrap_or(SdoValue::u32(data))
}

/// Encodes a client request to `0x600 + node`.
pub fn encode_request(node: NodeId, request: &SdoRequest) -> CanFrame {
    let payload = match *request {
        SdoRequest::Download { address, value } => sdo_payload(
            expedited_command(CCS_DOWNLOAD_INITIATE, value),
            address,
            value.to_le_bytes(),
        ),
        SdoRequest::Upload { address } => sdo_payload(CCS_UPLOAD_INITIATE << 5, address, [0; 4]),
        SdoRequest::DownloadSegmented {
            address,
            size_bytes,
        } => sdo_payload(
            (CCS_DOWNLOAD_INITIATE << 5) | u8::from(size_bytes.is_some()),
            address,
            size_bytes.unwrap_or(0).to_le_bytes(),
        ),
        SdoRequest::DownloadSegment { toggle, data, last } => {
            segment_payload(CCS_DOWNLOAD_SEGMENT, toggle, data, last)
        }
        SdoRequest::UploadSegment { toggle } => toggle_payload(CCS_UPLOAD_SEGMENT, toggle),
        SdoRequest::Unsupported { address, command } => sdo_payload(command, address, [0; 4]),
        SdoRequest::Abort { address, code } => {
            sdo_payload(CS_ABORT << 5, address, code.code().to_le_bytes())
        }
    };
    CanFrame::new_unchecked(node.cob_id(COB_SDO_REQUEST_BASE), &payload)
}

/// Shorthand: expedited download (write) request.
pub fn download_request(node: NodeId, address: ObjectAddress, value: SdoValue) -> CanFrame {
    encode_request(node, &SdoRequest::Download { address, value })
}

/// Shorthand: upload (read) request.
pub fn upload_request(node: NodeId, address: ObjectAddress) -> CanFrame {
    encode_request(node, &SdoRequest::Upload { address })
}

/// Decodes a client request (`0x600 + id`, 8 bytes).
pub fn decode_request(frame: &CanFrame) -> Result<(NodeId, SdoRequest), FrameError> {
    let id = frame.id();
    let Cob::SdoRequest(node) = frame.cob() else {
        return Err(FrameError::UnexpectedId { id });
    };
    let payload = frame.payload();
    if payload.len() != 8 {
        return Err(FrameError::UnexpectedLength {
            id,
            len: frame.len(),
        });
    }
    let (command, address, data) = split(payload);
    let request = match command >> 5 {
        CCS_DOWNLOAD_SEGMENT => {
            let (toggle, data, last) = segment_of(payload);
            SdoRequest::DownloadSegment { toggle, data, last }
        }
        CCS_DOWNLOAD_INITIATE if command & 0b10 != 0 => SdoRequest::Download {
            address,
            value: expedited_value(command, data),
        },
        CCS_DOWNLOAD_INITIATE => SdoRequest::DownloadSegmented {
            address,
            size_bytes: (command & 0b01 != 0).then_some(data),
        },
        CCS_UPLOAD_INITIATE => SdoRequest::Upload { address },
        CCS_UPLOAD_SEGMENT => SdoRequest::UploadSegment {
            toggle: command & TOGGLE_BIT != 0,
        },
        CS_ABORT => SdoRequest::Abort {
            address,
            code: SdoAbortCode::from_code(data),
        },
        _ => SdoRequest::Unsupported { address, command },
    };
    Ok((node, request))
}

/// Encodes a server response to `0x580 + node`.
pub fn encode_response(node: NodeId, response: &SdoResponse) -> CanFrame {
    let payload = match *response {
        SdoResponse::DownloadAck { address } => {
            sdo_payload(SCS_DOWNLOAD_INITIATE << 5, address, [0; 4])
        }
        SdoResponse::Upload { address, value } => sdo_payload(
            expedited_command(SCS_UPLOAD_INITIATE, value),
            address,
            value.to_le_bytes(),
        ),
        SdoResponse::SegmentedUpload {
            address,
            size_bytes,
        } => sdo_payload(
            (SCS_UPLOAD_INITIATE << 5) | u8::from(size_bytes.is_some()),
            address,
            size_bytes.unwrap_or(0).to_le_bytes(),
        ),
        SdoResponse::UploadSegment { toggle, data, last } => {
            segment_payload(SCS_UPLOAD_SEGMENT, toggle, data, last)
        }
        SdoResponse::DownloadSegmentAck { toggle } => toggle_payload(SCS_DOWNLOAD_SEGMENT, toggle),
        SdoResponse::Abort { address, code } => {
            sdo_payload(CS_ABORT << 5, address, code.code().to_le_bytes())
        }
    };
    CanFrame::new_unchecked(node.cob_id(COB_SDO_RESPONSE_BASE), &payload)
}

/// Decodes a server response (`0x580 + id`, 8 bytes).
pub fn decode_response(frame: &CanFrame) -> Result<(NodeId, SdoResponse), FrameError> {
    let id = frame.id();
    let Cob::SdoResponse(node) = frame.cob() else {
        return Err(FrameError::UnexpectedId { id });
    };
    let payload = frame.payload();
    if payload.len() != 8 {
        return Err(FrameError::UnexpectedLength {
            id,
            len: frame.len(),
        });
    }
    let (command, address, data) = split(payload);
    let response = match command >> 5 {
        SCS_UPLOAD_SEGMENT => {
            let (toggle, data, last) = segment_of(payload);
            SdoResponse::UploadSegment { toggle, data, last }
        }
        SCS_DOWNLOAD_SEGMENT => SdoResponse::DownloadSegmentAck {
            toggle: command & TOGGLE_BIT != 0,
        },
        SCS_DOWNLOAD_INITIATE => SdoResponse::DownloadAck { address },
        SCS_UPLOAD_INITIATE if command & 0b10 != 0 => SdoResponse::Upload {
            address,
            value: expedited_value(command, data),
        },
        SCS_UPLOAD_INITIATE => SdoResponse::SegmentedUpload {
            address,
            size_bytes: (command & 0b01 != 0).then_some(data),
        },
        CS_ABORT => SdoResponse::Abort {
            address,
            code: SdoAbortCode::from_code(data),
        },
        _ => {
            return Err(FrameError::InvalidContent {
                id,
                byte_idx: 0,
                value: command,
            });
        }
    };
    Ok((node, response))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn node(raw: u8) -> NodeId {
        NodeId::new(raw).unwrap()
    }

    #[test]
    fn download_golden_frames_match_the_reference() {
        // SDO download of 0x6060:00 = 10 (I8) to node 5: the brief's and §3.3 step 4.
        let frame = download_request(node(5), ObjectAddress::new(0x6060, 0), SdoValue::i8(10));
        assert_eq!(frame.id(), 0x605);
        assert_eq!(frame.payload(), &[0x2F, 0x60, 0x60, 0x00, 0x0A, 0, 0, 0]);
        // §2.5, node 4.
        assert_eq!(
            download_request(node(4), ObjectAddress::new(0x1017, 0), SdoValue::u16(0)).to_string(),
            "604#2B17100000000000"
        );
        assert_eq!(
            download_request(
                node(4),
                ObjectAddress::new(0x1400, 1),
                SdoValue::u32(0x8000_0204)
            )
            .to_string(),
            "604#2300140104020080"
        );
        // §3.3 bring-up rows.
        assert_eq!(
            download_request(node(5), ObjectAddress::new(0x1017, 0), SdoValue::u16(100))
                .to_string(),
            "605#2B17100064000000"
        );
        assert_eq!(
            download_request(node(5), ObjectAddress::new(0x60C2, 2), SdoValue::i8(-3)).to_string(),
            "605#2FC26002FD000000"
        );
        assert_eq!(
            download_request(node(5), ObjectAddress::new(0x1006, 0), SdoValue::u32(1000))
                .to_string(),
            "605#23061000E8030000"
        );
        // 3-byte value uses command 0x27.
        assert_eq!(
            download_request(
                node(1),
                ObjectAddress::new(0x2000, 1),
                SdoValue::new(3, 0x0A0B0C).unwrap()
            )
            .payload(),
            &[0x27, 0x00, 0x20, 0x01, 0x0C, 0x0B, 0x0A, 0x00]
        );
    }

    #[test]
    fn response_golden_frames_match_the_reference() {
        let ack = encode_response(
            node(4),
            &SdoResponse::DownloadAck {
                address: ObjectAddress::new(0x1017, 0),
            },
        );
        assert_eq!(ack.to_string(), "584#6017100000000000");
        let upload = encode_response(
            node(5),
            &SdoResponse::Upload {
                address: ObjectAddress::new(0x6061, 0),
                value: SdoValue::i8(10),
            },
        );
        assert_eq!(upload.to_string(), "585#4F6160000A000000");
        let upload32 = encode_response(
            node(5),
            &SdoResponse::Upload {
                address: ObjectAddress::new(0x6076, 0),
                value: SdoValue::u32(3000),
            },
        );
        assert_eq!(upload32.to_string(), "585#43766000B80B0000");
        let abort = encode_response(
            node(2),
            &SdoResponse::Abort {
                address: ObjectAddress::new(0x6060, 0),
                code: SdoAbortCode::ValueRange,
            },
        );
        assert_eq!(abort.to_string(), "582#8060600030000906");
        assert_eq!(
            upload_request(node(5), ObjectAddress::new(0x6061, 0)).to_string(),
            "605#4061600000000000"
        );
    }

    #[test]
    fn requests_and_responses_round_trip() {
        let address = ObjectAddress::new(0x1A00, 2);
        for value in [
            SdoValue::u8(0xAB),
            SdoValue::u16(0xBEEF),
            SdoValue::u32(0x6064_0020),
            SdoValue::new(3, 0x12_3456).unwrap(),
        ] {
            let request = SdoRequest::Download { address, value };
            assert_eq!(
                decode_request(&encode_request(node(7), &request)),
                Ok((node(7), request))
            );
            let response = SdoResponse::Upload { address, value };
            assert_eq!(
                decode_response(&encode_response(node(7), &response)),
                Ok((node(7), response))
            );
        }
        let abort = SdoResponse::Abort {
            address,
            code: SdoAbortCode::Other(0x1234_5678),
        };
        assert_eq!(
            decode_response(&encode_response(node(7), &abort)),
            Ok((node(7), abort))
        );
        let segmented = SdoResponse::SegmentedUpload {
            address,
            size_bytes: Some(20),
        };
        assert_eq!(
            decode_response(&encode_response(node(7), &segmented)),
            Ok((node(7), segmented))
        );
    }

    #[test]
    fn segmented_upload_golden_frames_match_cia_301() {
        let name = ObjectAddress::new(0x1008, 0);
        // Initiate upload of 0x1008 (device name), node 5.
        assert_eq!(
            upload_request(node(5), name).to_string(),
            "605#4008100000000000"
        );
        // The server announces a segmented upload of 10 bytes: command 0x41 (e = 0, s = 1).
        let initiate = SdoResponse::SegmentedUpload {
            address: name,
            size_bytes: Some(10),
        };
        assert_eq!(
            encode_response(node(5), &initiate).to_string(),
            "585#410810000A000000"
        );
        // Segment requests: 0x60 with toggle 0, 0x70 with toggle 1.
        assert_eq!(
            encode_request(node(5), &SdoRequest::UploadSegment { toggle: false }).to_string(),
            "605#6000000000000000"
        );
        assert_eq!(
            encode_request(node(5), &SdoRequest::UploadSegment { toggle: true }).to_string(),
            "605#7000000000000000"
        );
        // Segment 1: toggle 0, 7 bytes (n = 0), not last: command 0x00.
        let first = SdoResponse::UploadSegment {
            toggle: false,
            data: SegmentData::new(b"tdcim d"),
            last: false,
        };
        assert_eq!(
            encode_response(node(5), &first).to_string(),
            "585#00746463696D2064"
        );
        // Segment 2: toggle 1, 3 bytes (n = 4), last: 0x10 | 4 << 1 | 1 = 0x19, padding zero.
        let last = SdoResponse::UploadSegment {
            toggle: true,
            data: SegmentData::new(b"rv1"),
            last: true,
        };
        assert_eq!(
            encode_response(node(5), &last).to_string(),
            "585#1972763100000000"
        );
        for response in [initiate, first, last] {
            assert_eq!(
                decode_response(&encode_response(node(5), &response)),
                Ok((node(5), response))
            );
        }
        // Without size indication (s = 0) the command is 0x40 and the size is None.
        let unsized_frame = CanFrame::new(0x585, &[0x40, 0x08, 0x10, 0, 0, 0, 0, 0]).unwrap();
        assert_eq!(
            decode_response(&unsized_frame).unwrap().1,
            SdoResponse::SegmentedUpload {
                address: name,
                size_bytes: None
            }
        );
    }

    #[test]
    fn segmented_download_golden_frames_match_cia_301() {
        let address = ObjectAddress::new(0x1017, 0);
        let initiate = SdoRequest::DownloadSegmented {
            address,
            size_bytes: Some(2),
        };
        assert_eq!(
            encode_request(node(5), &initiate).to_string(),
            "605#2117100002000000"
        );
        // The server acknowledges the initiate like an expedited one (0x60).
        assert_eq!(
            encode_response(node(5), &SdoResponse::DownloadAck { address }).to_string(),
            "585#6017100000000000"
        );
        // One segment, toggle 0, 2 bytes (n = 5), last: 5 << 1 | 1 = 0x0B.
        let segment = SdoRequest::DownloadSegment {
            toggle: false,
            data: SegmentData::new(&[0x64, 0x00]),
            last: true,
        };
        assert_eq!(
            encode_request(node(5), &segment).to_string(),
            "605#0B64000000000000"
        );
        // Segment acknowledgements: 0x20 (toggle 0), 0x30 (toggle 1).
        for (toggle, text) in [
            (false, "585#2000000000000000"),
            (true, "585#3000000000000000"),
        ] {
            let ack = SdoResponse::DownloadSegmentAck { toggle };
            assert_eq!(encode_response(node(5), &ack).to_string(), text);
            assert_eq!(
                decode_response(&encode_response(node(5), &ack)),
                Ok((node(5), ack))
            );
        }
        for request in [initiate, segment] {
            assert_eq!(
                decode_request(&encode_request(node(5), &request)),
                Ok((node(5), request))
            );
        }
        assert_eq!(
            SdoResponse::DownloadSegmentAck { toggle: true }.address(),
            None
        );
    }

    #[test]
    fn download_without_size_indication_is_four_bytes() {
        let frame = CanFrame::new(0x601, &[0x22, 0x00, 0x20, 0x00, 1, 2, 3, 4]).unwrap();
        let (_, request) = decode_request(&frame).unwrap();
        assert_eq!(
            request,
            SdoRequest::Download {
                address: ObjectAddress::new(0x2000, 0),
                value: SdoValue::u32(0x0403_0201)
            }
        );
        // Segmented download initiate (e = 0, s = 1): size in bytes 4..7.
        let segmented = CanFrame::new(0x601, &[0x21, 0x00, 0x20, 0x00, 9, 0, 0, 0]).unwrap();
        assert_eq!(
            decode_request(&segmented).unwrap().1,
            SdoRequest::DownloadSegmented {
                address: ObjectAddress::new(0x2000, 0),
                size_bytes: Some(9)
            }
        );
        // Block download initiate (ccs 6) is reported as unsupported.
        let block = CanFrame::new(0x601, &[0xC6, 0x00, 0x20, 0x00, 9, 0, 0, 0]).unwrap();
        assert_eq!(
            decode_request(&block).unwrap().1,
            SdoRequest::Unsupported {
                address: ObjectAddress::new(0x2000, 0),
                command: 0xC6
            }
        );
    }

    #[test]
    fn decode_rejects_wrong_lengths_and_commands() {
        let short = CanFrame::new(0x585, &[0x60, 0, 0]).unwrap();
        assert_eq!(
            decode_response(&short),
            Err(FrameError::UnexpectedLength { id: 0x585, len: 3 })
        );
        let bad = CanFrame::new(0x585, &[0xE0, 0, 0, 0, 0, 0, 0, 0]).unwrap();
        assert_eq!(
            decode_response(&bad),
            Err(FrameError::InvalidContent {
                id: 0x585,
                byte_idx: 0,
                value: 0xE0
            })
        );
        let wrong_id = CanFrame::new(0x605, &[0x60, 0, 0, 0, 0, 0, 0, 0]).unwrap();
        assert_eq!(
            decode_response(&wrong_id),
            Err(FrameError::UnexpectedId { id: 0x605 })
        );
    }

    #[test]
    fn abort_codes_have_standard_values_and_messages() {
        assert_eq!(SdoAbortCode::ObjectDoesNotExist.code(), 0x0602_0000);
        assert_eq!(SdoAbortCode::LengthMismatch.code(), 0x0607_0010);
        assert_eq!(SdoAbortCode::ReadOnly.code(), 0x0601_0002);
        assert_eq!(SdoAbortCode::Timeout.code(), 0x0504_0000);
        assert_eq!(SdoAbortCode::CannotStoreDeviceState.code(), 0x0800_0022);
        assert_eq!(
            SdoAbortCode::ValueRange.to_string(),
            "0x06090030 value range of parameter exceeded"
        );
        assert_eq!(
            SdoAbortCode::from_code(0x0609_0011),
            SdoAbortCode::SubIndexDoesNotExist
        );
        assert_eq!(
            SdoAbortCode::from_code(0xDEAD_BEEF).to_string(),
            "0xDEADBEEF vendor-specific abort code"
        );
        for (variant, code, _) in ABORT_TABLE {
            assert_eq!(SdoAbortCode::from_code(code), variant);
            assert_eq!(variant.code(), code);
        }
    }

    #[test]
    fn sdo_value_sizes_and_sign_extension() {
        assert_eq!(SdoValue::i8(-3).raw(), 0xFD);
        assert_eq!(SdoValue::i8(-3).as_signed(), -3);
        assert_eq!(SdoValue::i16(-2).as_signed(), -2);
        assert_eq!(SdoValue::i32(-5).as_signed(), -5);
        assert_eq!(SdoValue::new(2, 0x1_FFFF), Some(SdoValue::u16(0xFFFF)));
        assert_eq!(SdoValue::new(0, 1), None);
        assert_eq!(SdoValue::new(5, 1), None);
        assert_eq!(SdoValue::u16(0x1F).to_string(), "0x001F");
        assert_eq!(ObjectAddress::new(0x6060, 0).to_string(), "0x6060:00");
    }
}
