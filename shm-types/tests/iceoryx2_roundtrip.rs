//! Round-trips the shm-types frames through real iceoryx2 services in one process: type names,
//! pub/sub with the RT QoS, request-response for the client channel, and type mismatch refusal.
//! Each test uses its own instance prefix (pid + test name), so tests run in parallel.

use iceoryx2::prelude::*;
use tdcim_shm_types::*;

type TestResult = Result<(), Box<dyn core::error::Error>>;

fn node() -> Result<Node<ipc::Service>, Box<dyn core::error::Error>> {
    set_log_level(LogLevel::Error);
    Ok(NodeBuilder::new()
        .name(&"tdcim-shm-types-test".try_into()?)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()?)
}

fn unique(test: &str, base: &str) -> Result<ServiceName, Box<dyn core::error::Error>> {
    let instance = format!("shmtest-{}-{test}", std::process::id());
    Ok(service_name(&instance, base)?.as_str().try_into()?)
}

fn type_name_of<T: ZeroCopySend>() -> &'static str {
    // SAFETY: calling `type_name` has no precondition; its `# Safety` section is an obligation
    // on whoever implements the trait (here the derive with an explicit `#[type_name]`).
    unsafe { T::type_name() }
}

#[test]
fn type_names_are_explicit_and_versioned() {
    let suffix = format!("/v{ABI_VERSION}");
    let names = [
        ("FrameHeader", type_name_of::<FrameHeader>()),
        ("SensorFrame", type_name_of::<SensorFrame>()),
        ("CommandFrame", type_name_of::<CommandFrame>()),
        ("TelemetryFrame", type_name_of::<TelemetryFrame>()),
        ("TrajPoint", type_name_of::<TrajPoint>()),
        ("ControlParams", type_name_of::<ControlParams>()),
        ("ClientRequest", type_name_of::<ClientRequest>()),
        ("StatusReport", type_name_of::<StatusReport>()),
        ("ClientResponse", type_name_of::<ClientResponse>()),
    ];
    for (ty, name) in names {
        assert_eq!(name, format!("tdcim::{ty}{suffix}"));
    }
}

#[test]
fn sensor_frame_pub_sub_round_trip() -> TestResult {
    let node = node()?;
    let service = rt_service(
        node.service_builder(&unique("sensor", SENSOR_SERVICE)?)
            .publish_subscribe::<SensorFrame>(),
    )
    .create()?;
    let publisher = service.publisher_builder().max_loaned_samples(1).create()?;
    let subscriber = service.subscriber_builder().create()?;

    let mut frame = SensorFrame::new(6);
    frame.seq = 1;
    frame.monotonic_ns = 123_456_789;
    frame.sim_time_ns = 1_000_000;
    frame.plant_status = PLANT_TORQUE_ENABLED | PLANT_LOCKSTEP;
    for joint_idx in 0..6 {
        frame.joint_status[joint_idx] = JOINT_STATUS_VALID | JOINT_STATUS_TORQUE_ENABLED;
        frame.q_rad[joint_idx] = 0.1 * joint_idx as f64;
        frame.qd_rad_s[joint_idx] = -0.5 * joint_idx as f64;
        frame.tau_measured_nm[joint_idx] = 2.0 + joint_idx as f64;
    }
    publisher.loan_uninit()?.write_payload(frame).send()?;

    let sample = subscriber.receive()?.ok_or("no sample")?;
    assert_eq!(*sample, frame);
    assert_eq!(sample.validate(), Ok(()));
    drop(sample);

    // Buffer 1 with safe overflow: the newest frame wins, the sender never blocks.
    for seq in 2..=4 {
        frame.seq = seq;
        publisher.send_copy(frame)?;
    }
    assert_eq!(subscriber.receive()?.map(|s| s.seq), Some(4));
    assert!(subscriber.receive()?.is_none());

    // A second subscriber does not fit the frozen topology.
    assert!(service.subscriber_builder().create().is_err());
    Ok(())
}

#[test]
fn command_and_telemetry_round_trip() -> TestResult {
    let node = node()?;
    let commands = node
        .service_builder(&unique("cmd", COMMAND_SERVICE)?)
        .publish_subscribe::<CommandFrame>()
        .subscriber_max_buffer_size(1)
        .create()?;
    let telemetry = node
        .service_builder(&unique("cmd", TELEMETRY_SERVICE)?)
        .publish_subscribe::<TelemetryFrame>()
        .subscriber_max_buffer_size(8)
        .create()?;
    let cmd_pub = commands.publisher_builder().create()?;
    let cmd_sub = commands.subscriber_builder().create()?;
    let tel_pub = telemetry.publisher_builder().create()?;
    let tel_sub = telemetry.subscriber_builder().create()?;

    let mut cmd = CommandFrame::new(2);
    cmd.seq = 10;
    cmd.answers_seq = 9;
    cmd.period_ns = 1_000_000;
    cmd.mode = MODE_TORQUE;
    cmd.flags = COMMAND_FLAG_LOCKSTEP;
    cmd.joint_enable_mask = 0b11;
    cmd.torque_nm[..2].copy_from_slice(&[1.25, -3.5]);
    cmd_pub.send_copy(cmd)?;
    let got = cmd_sub.receive()?.ok_or("no command")?;
    assert_eq!(*got, cmd);
    assert!(got.is_joint_enabled(1));

    let mut record = TelemetryFrame::new(2);
    for cycle in 1..=3 {
        record.cycle = cycle;
        record.state = STATE_RUNNING;
        record.hhat_nm[1] = cycle as f64;
        tel_pub.send_copy(record)?;
    }
    let mut cycles = Vec::new();
    while let Some(sample) = tel_sub.receive()? {
        assert_eq!(sample.validate(), Ok(()));
        cycles.push(sample.cycle);
    }
    assert_eq!(cycles, [1, 2, 3]);
    Ok(())
}

#[test]
fn client_request_response_round_trip() -> TestResult {
    let node = node()?;
    let service = node
        .service_builder(&unique("ctl", CONTROL_SERVICE)?)
        .request_response::<ClientRequest, ClientResponse>()
        .max_servers(1)
        .max_clients(2)
        .max_active_requests_per_client(1)
        .enable_fire_and_forget_requests(false)
        .create()?;
    let server = service.server_builder().create()?;
    let client = service.client_builder().create()?;
    assert!(server.receive()?.is_none());

    let mut request = ClientRequest::new(RequestKind::UploadChunk, 77, 3);
    request.trajectory_id = 5;
    request.chunk_index = 0;
    request.n_points = 2;
    request.points[1].t_s = 0.5;
    request.points[1].q_rad[2] = 1.0;
    request.points[1].flags = POINT_FLAG_HAS_VELOCITY;
    let pending = client.send_copy(request)?;

    let active = server.receive()?.ok_or("no request")?;
    assert_eq!(active.payload().validate(), Ok(RequestKind::UploadChunk));
    assert_eq!(*active.payload(), request);
    let mut response = ClientResponse::rejected(
        active.payload(),
        3,
        REJECT_UPLOAD_SEQUENCE,
        "no UploadBegin for trajectory 5",
    );
    response.status.state = STATE_READY;
    response.status.set_recorder_path("/tmp/tdcim/flight.mcap");
    active.send_copy(response)?;
    drop(active);

    let answer = pending.receive()?.ok_or("no response")?;
    assert_eq!(answer.validate(), Ok(()));
    assert_eq!(answer.request_id, 77);
    assert!(!answer.is_accepted());
    assert_eq!(answer.reject_code, REJECT_UPLOAD_SEQUENCE);
    assert_eq!(answer.message(), "no UploadBegin for trajectory 5");
    assert_eq!(answer.status.recorder_path(), "/tmp/tdcim/flight.mcap");
    Ok(())
}

#[test]
fn opening_with_another_frame_type_is_refused() -> TestResult {
    let node = node()?;
    let name = unique("mismatch", SENSOR_SERVICE)?;
    let _service = node
        .service_builder(&name)
        .publish_subscribe::<SensorFrame>()
        .create()?;
    let wrong = node
        .service_builder(&name)
        .publish_subscribe::<CommandFrame>()
        .open();
    assert!(
        wrong.is_err(),
        "a CommandFrame opener must not attach to the sensor service"
    );
    Ok(())
}
