//! EMCY (`0x080 + id`, 8 bytes): error code, error register (`0x1001`), 5 manufacturer bytes.

use crate::frame::{COB_EMCY_BASE, CanFrame, Cob, FrameError, NodeId, le_u16};

/// Error code `0x0000`: error reset / no error.
pub const EMCY_NO_ERROR: u16 = 0x0000;
/// Error code `0x8130`: heartbeat / life-guard error.
pub const EMCY_HEARTBEAT_ERROR: u16 = 0x8130;
/// Error code `0x8100`: generic communication error (used for a SYNC timeout).
pub const EMCY_COMMUNICATION: u16 = 0x8100;
/// Error code `0x8250`: RPDO timeout.
pub const EMCY_RPDO_TIMEOUT: u16 = 0x8250;

/// Error register bit 0: generic error.
pub const ERROR_REGISTER_GENERIC: u8 = 1 << 0;
/// Error register bit 1: current.
pub const ERROR_REGISTER_CURRENT: u8 = 1 << 1;
/// Error register bit 2: voltage.
pub const ERROR_REGISTER_VOLTAGE: u8 = 1 << 2;
/// Error register bit 3: temperature.
pub const ERROR_REGISTER_TEMPERATURE: u8 = 1 << 3;
/// Error register bit 4: communication.
pub const ERROR_REGISTER_COMMUNICATION: u8 = 1 << 4;
/// Error register bit 5: device-profile specific.
pub const ERROR_REGISTER_PROFILE: u8 = 1 << 5;
/// Error register bit 7: manufacturer specific.
pub const ERROR_REGISTER_MANUFACTURER: u8 = 1 << 7;

/// A decoded emergency message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Emcy {
    /// CiA 301 / CiA 402 error code (`0x0000` = error reset).
    pub error_code: u16,
    /// Copy of the error register `0x1001`.
    pub error_register: u8,
    /// Manufacturer-specific bytes.
    pub manufacturer: [u8; 5],
}

impl Emcy {
    /// True for the "error reset / no error" message.
    pub fn is_error_reset(&self) -> bool {
        self.error_code == EMCY_NO_ERROR
    }

    /// Error register bits that match the error code's family (generic bit always set
    /// for a non-zero code), as a drive would report them.
    pub fn register_for_code(error_code: u16) -> u8 {
        if error_code == EMCY_NO_ERROR {
            return 0;
        }
        let family = match error_code >> 12 {
            0x2 => ERROR_REGISTER_CURRENT,
            0x3 => ERROR_REGISTER_VOLTAGE,
            0x4 => ERROR_REGISTER_TEMPERATURE,
            0x8 => ERROR_REGISTER_COMMUNICATION,
            0xF => ERROR_REGISTER_PROFILE,
            0xFF => ERROR_REGISTER_MANUFACTURER,
            _ => 0,
        };
        ERROR_REGISTER_GENERIC | family
    }
}

/// Encodes an EMCY frame: `[code_lo, code_hi, register, mfr0..mfr4]`.
pub fn encode_emcy(node: NodeId, emcy: &Emcy) -> CanFrame {
    let code = emcy.error_code.to_le_bytes();
    let m = emcy.manufacturer;
    CanFrame::new_unchecked(
        node.cob_id(COB_EMCY_BASE),
        &[
            code[0],
            code[1],
            emcy.error_register,
            m[0],
            m[1],
            m[2],
            m[3],
            m[4],
        ],
    )
}

/// Decodes an EMCY frame. The payload must be exactly 8 bytes.
pub fn decode_emcy(frame: &CanFrame) -> Result<(NodeId, Emcy), FrameError> {
    let id = frame.id();
    let Cob::Emcy(node) = frame.cob() else {
        return Err(FrameError::UnexpectedId { id });
    };
    let payload = frame.payload();
    if payload.len() != 8 {
        return Err(FrameError::UnexpectedLength {
            id,
            len: frame.len(),
        });
    }
    let mut manufacturer = [0u8; 5];
    manufacturer.copy_from_slice(&payload[3..8]);
    Ok((
        node,
        Emcy {
            error_code: le_u16(payload, 0),
            error_register: payload[2],
            manufacturer,
        },
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn emcy_golden_frame_and_round_trip() {
        let node = NodeId::new(3).unwrap();
        let emcy = Emcy {
            error_code: 0x8130,
            error_register: 0x11,
            manufacturer: [1, 2, 3, 4, 5],
        };
        let frame = encode_emcy(node, &emcy);
        assert_eq!(frame.to_string(), "083#3081110102030405");
        assert_eq!(decode_emcy(&frame), Ok((node, emcy)));
        assert!(!emcy.is_error_reset());
    }

    #[test]
    fn emcy_decode_rejects_short_frames_and_sync() {
        let short = CanFrame::new(0x083, &[0x30, 0x81, 0x11]).unwrap();
        assert_eq!(
            decode_emcy(&short),
            Err(FrameError::UnexpectedLength { id: 0x083, len: 3 })
        );
        let sync = CanFrame::new(0x080, &[0; 8]).unwrap();
        assert_eq!(
            decode_emcy(&sync),
            Err(FrameError::UnexpectedId { id: 0x080 })
        );
    }

    #[test]
    fn error_register_follows_code_family() {
        assert_eq!(Emcy::register_for_code(0x0000), 0x00);
        assert_eq!(Emcy::register_for_code(0x2310), 0x03);
        assert_eq!(Emcy::register_for_code(0x3210), 0x05);
        assert_eq!(Emcy::register_for_code(0x4210), 0x09);
        assert_eq!(Emcy::register_for_code(0x8130), 0x11);
        assert_eq!(Emcy::register_for_code(0x7500), 0x01);
    }
}
