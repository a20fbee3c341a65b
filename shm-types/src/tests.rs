//! Unit tests of the behaviour around the frames: header validation, text truncation at UTF-8
//! boundaries, service-name building and request-kind conversion.

use std::string::String;

use crate::*;

#[test]
fn new_frames_validate() {
    assert_eq!(SensorFrame::new(6).validate(), Ok(()));
    assert_eq!(CommandFrame::new(1).validate(), Ok(()));
    assert_eq!(TelemetryFrame::new(16).validate(), Ok(()));
    assert_eq!(ClientResponse::zeroed().header.magic, 0);
}

#[test]
fn zeroed_frames_fail_on_magic() {
    assert_eq!(
        SensorFrame::zeroed().validate(),
        Err(HeaderError::BadMagic {
            found: 0,
            expected: SENSOR_MAGIC
        })
    );
}

#[test]
fn wrong_frame_type_is_bad_magic() {
    let mut frame = SensorFrame::new(2);
    frame.header.magic = COMMAND_MAGIC;
    assert_eq!(
        frame.validate(),
        Err(HeaderError::BadMagic {
            found: COMMAND_MAGIC,
            expected: SENSOR_MAGIC
        })
    );
}

#[test]
fn other_abi_version_is_refused() {
    let mut frame = CommandFrame::new(2);
    frame.header.abi_version = ABI_VERSION + 1;
    assert_eq!(
        frame.validate(),
        Err(HeaderError::VersionMismatch {
            found: ABI_VERSION + 1,
            expected: ABI_VERSION
        })
    );
}

#[test]
fn joint_count_range() {
    for n in [0u16, 17, u16::MAX] {
        assert_eq!(
            TelemetryFrame::new(n).validate(),
            Err(HeaderError::JointCountOutOfRange { found: n }),
            "n_joints = {n}"
        );
    }
    assert_eq!(
        FrameHeader::new(REQUEST_MAGIC, 0).validate_allow_no_joints(REQUEST_MAGIC),
        Ok(())
    );
    assert_eq!(
        FrameHeader::new(REQUEST_MAGIC, 17).validate_allow_no_joints(REQUEST_MAGIC),
        Err(HeaderError::JointCountOutOfRange { found: 17 })
    );
    assert_eq!(FrameHeader::new(SENSOR_MAGIC, 16).joint_count(), Some(16));
    assert_eq!(FrameHeader::new(SENSOR_MAGIC, 17).joint_count(), None);
}

#[test]
fn header_errors_display() {
    let text = std::format!("{}", HeaderError::JointCountOutOfRange { found: 40 });
    assert_eq!(text, "joint count 40 outside 1..=16");
    let text = std::format!(
        "{}",
        HeaderError::VersionMismatch {
            found: 2,
            expected: 1
        }
    );
    assert_eq!(text, "shm ABI version 2, expected 1");
    let text = std::format!(
        "{}",
        HeaderError::BadMagic {
            found: 0,
            expected: 0x4653_4454
        }
    );
    assert_eq!(text, "bad frame magic 0x00000000, expected 0x46534454");
}

#[test]
fn command_joint_enable() {
    let mut cmd = CommandFrame::new(3);
    cmd.joint_enable_mask = 0b101;
    assert!(!cmd.is_joint_enabled(0), "disabled mode enables nothing");
    cmd.mode = MODE_TORQUE;
    assert!(cmd.is_joint_enabled(0));
    assert!(!cmd.is_joint_enabled(1));
    assert!(cmd.is_joint_enabled(2));
    assert!(!cmd.is_joint_enabled(40));
    cmd.mode = 7;
    assert!(!cmd.is_joint_enabled(0), "unknown modes are disabled");
}

#[test]
fn message_round_trip() {
    let request = ClientRequest::new(RequestKind::Start, 42, 0);
    let mut response = ClientResponse::accepted(&request, 6);
    assert_eq!(response.validate(), Ok(()));
    assert!(response.is_accepted());
    assert_eq!(response.request_id, 42);
    assert_eq!(response.kind, RequestKind::Start.as_u32());
    assert!(!response.set_message("started trajectory 7"));
    assert_eq!(response.message(), "started trajectory 7");
    assert_eq!(response.message_len, 20);
    assert!(!response.set_message(""));
    assert_eq!(response.message(), "");
    assert!(
        response.message.iter().all(|&b| b == 0),
        "old text is cleared"
    );
}

#[test]
fn message_truncates_at_char_boundary() {
    let mut response = ClientResponse::zeroed();
    // 255 ASCII bytes, then a 2-byte 'é' that would end at byte 257: it must be dropped whole.
    let mut text = String::new();
    text.extend(std::iter::repeat_n('a', 255));
    text.push('é');
    text.push_str("tail");
    assert!(response.set_message(&text));
    assert_eq!(response.message_len, 255);
    assert_eq!(response.message(), &text[..255]);

    // Four-byte chars: 64 of them fill exactly 256 bytes, the 65th is dropped.
    let text: String = std::iter::repeat_n('𝄞', 65).collect();
    assert!(response.set_message(&text));
    assert_eq!(response.message_len, 256);
    assert_eq!(response.message().chars().count(), 64);

    // 255 bytes of 'a' then a 4-byte char: only the ASCII part fits.
    let mut text: String = std::iter::repeat_n('a', 253).collect();
    text.push('𝄞');
    assert!(response.set_message(&text));
    assert_eq!(response.message_len, 253);
}

#[test]
fn message_from_a_hostile_peer_is_safe() {
    let mut response = ClientResponse::zeroed();
    response.message_len = 10_000;
    response.message[..3].copy_from_slice(b"abc");
    assert_eq!(response.message().len(), MESSAGE_CAPACITY, "len clamped");
    response.message_len = 5;
    response.message[3] = 0xff; // not UTF-8
    assert_eq!(response.message(), "abc", "only the valid prefix");
    response.message[0] = 0xc3; // a lone lead byte
    assert_eq!(response.message(), "");
}

#[test]
fn rejected_response_carries_code_and_message() {
    let request = ClientRequest::new(RequestKind::UploadChunk, 9, 6);
    let response = ClientResponse::rejected(
        &request,
        6,
        REJECT_UPLOAD_SEQUENCE,
        "chunk 3 expected, got 5",
    );
    assert!(!response.is_accepted());
    assert_eq!(response.outcome, RESPONSE_REJECTED);
    assert_eq!(response.reject_code, REJECT_UPLOAD_SEQUENCE);
    assert_eq!(response.message(), "chunk 3 expected, got 5");
}

#[test]
fn recorder_path_truncates() {
    let mut status = StatusReport::zeroed();
    assert!(!status.set_recorder_path("/var/lib/tdcim/dump-1.mcap"));
    assert_eq!(status.recorder_path(), "/var/lib/tdcim/dump-1.mcap");
    let long: String = std::iter::repeat_n('ü', 100).collect(); // 200 bytes
    assert!(status.set_recorder_path(&long));
    assert_eq!(status.recorder_path_len, 128);
    assert_eq!(status.recorder_path().chars().count(), 64);
}

#[test]
fn joint_names_round_trip_and_are_never_truncated() {
    let mut status = StatusReport::zeroed();
    assert!(status.set_joint_name(0, "shoulder"));
    assert!(status.set_joint_name(1, "Ellbogen-ü"));
    let longest: String = std::iter::repeat_n('a', JOINT_NAME_MAX_BYTES).collect();
    assert!(status.set_joint_name(MAX_JOINTS - 1, &longest));
    assert_eq!(status.joint_name(0), "shoulder");
    assert_eq!(status.joint_name(1), "Ellbogen-ü");
    assert_eq!(status.joint_name(2), "");
    assert_eq!(status.joint_name(MAX_JOINTS - 1), longest);
    assert_eq!(status.joint_names[MAX_JOINTS - 1][JOINT_NAME_MAX_BYTES], 0);
    // Refused, and nothing stored: too long, a NUL inside, an index past the arrays.
    let too_long: String = std::iter::repeat_n('b', JOINT_NAME_SLOT).collect();
    assert!(!status.set_joint_name(0, &too_long));
    assert!(!status.set_joint_name(0, "a\0b"));
    assert!(!status.set_joint_name(MAX_JOINTS, "x"));
    assert_eq!(status.joint_name(0), "shoulder");
    assert_eq!(status.joint_name(MAX_JOINTS), "");
    // A shorter name overwrites a longer one completely.
    assert!(status.set_joint_name(1, "el"));
    assert_eq!(status.joint_name(1), "el");
}

#[test]
fn joint_name_from_a_broken_peer_is_read_safely() {
    let mut status = StatusReport::zeroed();
    // No NUL at all and invalid UTF-8 in the middle: the valid prefix is returned.
    status.joint_names[0] = [b'x'; JOINT_NAME_SLOT];
    assert_eq!(status.joint_name(0).len(), JOINT_NAME_SLOT);
    status.joint_names[1][..4].copy_from_slice(&[b'o', b'k', 0xFF, b'z']);
    assert_eq!(status.joint_name(1), "ok");
}

#[test]
fn request_kinds_round_trip() {
    for (i, kind) in RequestKind::ALL.iter().enumerate() {
        assert_eq!(kind.as_u32() as usize, i + 1);
        assert_eq!(RequestKind::from_u32(kind.as_u32()), Some(*kind));
    }
    assert_eq!(RequestKind::from_u32(0), None);
    assert_eq!(RequestKind::from_u32(14), None);
    assert_eq!(RequestKind::from_u32(u32::MAX), None);
    assert_eq!(RequestKind::EStop.name(), "estop");
}

#[test]
fn request_validation() {
    let mut request = ClientRequest::new(RequestKind::UploadChunk, 1, 6);
    request.n_points = MAX_POINTS_PER_CHUNK as u32;
    assert_eq!(request.validate(), Ok(RequestKind::UploadChunk));
    assert_eq!(request.valid_points().len(), MAX_POINTS_PER_CHUNK);

    request.n_points = MAX_POINTS_PER_CHUNK as u32 + 1;
    assert_eq!(
        request.validate(),
        Err(RequestError::TooManyPoints { found: 65 })
    );
    assert_eq!(
        request.valid_points().len(),
        MAX_POINTS_PER_CHUNK,
        "clamped"
    );

    request.n_points = 0;
    request.kind = 99;
    assert_eq!(
        request.validate(),
        Err(RequestError::UnknownKind { found: 99 })
    );

    assert_eq!(
        ClientRequest::new(RequestKind::Status, 2, 0).validate(),
        Ok(RequestKind::Status),
        "no joints is fine for a status request"
    );
    let zeroed = ClientRequest::zeroed();
    assert!(matches!(
        zeroed.validate(),
        Err(RequestError::Header(HeaderError::BadMagic { .. }))
    ));
}

#[test]
fn service_names() {
    assert_eq!(
        service_name("", SENSOR_SERVICE).map(|n| n.to_string()),
        Ok("tdcim/sensor".into())
    );
    let name = service_name("test-4711_a.b", COMMAND_SERVICE);
    assert_eq!(
        name.map(|n| n.to_string()),
        Ok("test-4711_a.b/tdcim/command".into())
    );
    assert_eq!(
        service_name("bad/instance", TELEMETRY_SERVICE),
        Err(ServiceNameError::InvalidInstanceByte { index: 3 })
    );
    assert_eq!(
        service_name("ä", TELEMETRY_SERVICE),
        Err(ServiceNameError::InvalidInstanceByte { index: 0 })
    );
    let long: String = std::iter::repeat_n('x', 65).collect();
    assert_eq!(
        service_name(&long, CONTROL_SERVICE),
        Err(ServiceNameError::InstanceTooLong { len: 65 })
    );
    assert_eq!(service_name("a", ""), Err(ServiceNameError::EmptyBase));
    let base: String = std::iter::repeat_n('b', 254).collect();
    assert_eq!(
        service_name("a", &base),
        Err(ServiceNameError::TooLong { len: 256 })
    );
    let base: String = std::iter::repeat_n('b', 253).collect();
    assert_eq!(service_name("a", &base).map(|n| n.as_str().len()), Ok(255));
}

trait ToStdString {
    fn to_string(&self) -> String;
}

impl ToStdString for ServiceNameBuf {
    fn to_string(&self) -> String {
        String::from(self.as_str())
    }
}

#[test]
fn upload_flags_are_distinct_bits_on_the_wire() {
    assert_eq!(UPLOAD_FLAG_QUEUE, 1);
    assert_eq!(UPLOAD_FLAG_SPLICE, 2);
    assert_eq!(UPLOAD_FLAG_QUEUE & UPLOAD_FLAG_SPLICE, 0);
}
