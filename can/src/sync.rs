//! SYNC (`0x080`): the master's cycle tick, with or without a 1-byte counter.

use crate::frame::{COB_SYNC, CanFrame, FrameError};

/// Encodes a SYNC frame: empty, or with a counter when `0x1019` > 1.
pub fn encode_sync(counter: Option<u8>) -> CanFrame {
    match counter {
        None => CanFrame::new_unchecked(COB_SYNC, &[]),
        Some(counter) => CanFrame::new_unchecked(COB_SYNC, &[counter]),
    }
}

/// Decodes a SYNC frame into its optional counter.
pub fn decode_sync(frame: &CanFrame) -> Result<Option<u8>, FrameError> {
    let id = frame.id();
    if id != COB_SYNC {
        return Err(FrameError::UnexpectedId { id });
    }
    match frame.payload() {
        [] => Ok(None),
        [counter] => Ok(Some(*counter)),
        _ => Err(FrameError::UnexpectedLength {
            id,
            len: frame.len(),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sync_golden_frames_and_decode() {
        assert_eq!(encode_sync(None).to_string(), "080#");
        assert_eq!(encode_sync(Some(7)).to_string(), "080#07");
        assert_eq!(decode_sync(&encode_sync(None)), Ok(None));
        assert_eq!(decode_sync(&encode_sync(Some(240))), Ok(Some(240)));
        let long = CanFrame::new(0x080, &[1, 2]).unwrap();
        assert_eq!(
            decode_sync(&long),
            Err(FrameError::UnexpectedLength { id: 0x080, len: 2 })
        );
        let emcy = CanFrame::new(0x081, &[]).unwrap();
        assert_eq!(
            decode_sync(&emcy),
            Err(FrameError::UnexpectedId { id: 0x081 })
        );
    }
}
