//! Property tests: every decoder accepts arbitrary frames without panicking, and the
//! emulator and master survive arbitrary traffic.

#![allow(clippy::unwrap_used)]

use proptest::prelude::*;
use tdcim_can::emcy::decode_emcy;
use tdcim_can::emulator::{DriveEmulator, DriveEmulatorConfig};
use tdcim_can::master::{AxisConfig, Master, MasterConfig};
use tdcim_can::nmt::{decode_heartbeat, decode_nmt};
use tdcim_can::pdo::{CstRpdo1, CstTpdo1, CstTpdo2};
use tdcim_can::scaling::AxisScaling;
use tdcim_can::sdo::{decode_request, decode_response, encode_request, encode_response};
use tdcim_can::sync::decode_sync;
use tdcim_can::{CanFrame, FrameBuffer, NodeId};

fn any_frame() -> impl Strategy<Value = CanFrame> {
    (0u16..=0x7FF, proptest::collection::vec(any::<u8>(), 0..=8))
        .prop_map(|(id, payload)| CanFrame::new(id, &payload).unwrap())
}

proptest! {
    #[test]
    fn decoders_never_panic(frame in any_frame()) {
        let _ = decode_nmt(&frame);
        let _ = decode_heartbeat(&frame);
        let _ = decode_sync(&frame);
        let _ = decode_emcy(&frame);
        let _ = CstRpdo1::decode(&frame);
        let _ = CstTpdo1::decode(&frame);
        let _ = CstTpdo2::decode(&frame);
        let _ = frame.cob();
        let _ = frame.to_string();
        if let Ok((node, request)) = decode_request(&frame) {
            // Re-encoding a decoded request gives a decodable frame with the same meaning.
            prop_assert_eq!(decode_request(&encode_request(node, &request)).unwrap(), (node, request));
        }
        if let Ok((node, response)) = decode_response(&frame) {
            prop_assert_eq!(decode_response(&encode_response(node, &response)).unwrap(), (node, response));
        }
    }

    #[test]
    fn from_parts_never_panics(id in any::<u16>(), len in any::<u8>(), data in any::<[u8; 8]>()) {
        match CanFrame::from_parts(id, len, data) {
            Ok(frame) => {
                prop_assert!(frame.id() <= 0x7FF && frame.len() <= 8);
                prop_assert_eq!(frame.payload(), &data[..usize::from(len)]);
            }
            Err(_) => prop_assert!(id > 0x7FF || len > 8),
        }
    }

    #[test]
    fn emulator_and_master_survive_arbitrary_traffic(frames in proptest::collection::vec(any_frame(), 0..64)) {
        let node = NodeId::new(1).unwrap();
        let scaling = AxisScaling::new(4096, 1.0, 1000).unwrap();
        let mut drive = DriveEmulator::new(DriveEmulatorConfig { node, scaling, watchdog_timeout_ns: 1_000_000 });
        let mut master = Master::new(MasterConfig::new(1_000_000), &[AxisConfig { node, scaling }]).unwrap();
        let mut out = FrameBuffer::<64>::new();
        drive.power_on(0, &mut out).unwrap();
        for (frame_idx, frame) in frames.iter().enumerate() {
            let now_ns = frame_idx as u64 * 100_000;
            out.clear();
            drive.handle_frame(frame, now_ns, &mut out).unwrap();
            drive.tick(now_ns, &mut out).unwrap();
            master.handle_frame(frame, now_ns);
            out.clear();
            master.begin_cycle(now_ns, &mut out).unwrap();
            master.collect_feedback(now_ns);
            master.send_commands(now_ns, &[0.0], &mut out).unwrap();
        }
    }
}
