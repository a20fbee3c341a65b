//! The simulated CAN drives over a Unix socketpair wrapped as socketcan sockets (no kernel
//! CAN needed): exact frames for NMT/SDO/SYNC/EMCY, the tdcim-can master bringing two drives
//! to Operation enabled and moving the SCARA plant, watchdog, noise, error frames, ENOBUFS.

#![allow(clippy::unwrap_used)]

use std::io;
use std::os::fd::OwnedFd;
use std::os::unix::net::UnixDatagram;
use std::path::Path;
use std::time::Duration;

use socketcan::{CanErrorFrame, CanSocket, EmbeddedFrame, Socket, StandardId};
use tdcim_can::cia402::DriveState;
use tdcim_can::emulator::EmulatorNmt;
use tdcim_can::master::{AxisConfig, Master, MasterConfig, MasterPhase};
use tdcim_can::socket::{CAN_ERR_BUSOFF, RxEvent, SocketLink, TxError, rx_event, to_socketcan};
use tdcim_can::{CanFrame, FrameBuffer, NodeId};
use tdcim_plant_sim::can_drives::{CanDrives, CanDrivesConfig, CanLink, parse_nodes};
use tdcim_plant_sim::scenario::Scenario;

const CYCLE_NS: u64 = 1_000_000;

fn scara() -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper-scara-circle.toml");
    Scenario::load(&path).unwrap()
}

fn nodes() -> Vec<NodeId> {
    parse_nodes("1,2").unwrap()
}

/// The drives' link and the test's ("master") socket, connected point to point.
fn pair() -> (SocketLink, CanSocket) {
    let (a, b) = UnixDatagram::pair().unwrap();
    let drive_side = CanSocket::from(OwnedFd::from(a));
    let master_side = CanSocket::from(OwnedFd::from(b));
    master_side.set_nonblocking(true).unwrap();
    (SocketLink::from_socket(drive_side).unwrap(), master_side)
}

fn send(socket: &CanSocket, text: &str) {
    let (id, data) = text.split_once('#').unwrap();
    let id = u16::from_str_radix(id, 16).unwrap();
    let bytes: Vec<u8> = (0..data.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&data[i..i + 2], 16).unwrap())
        .collect();
    let frame = CanFrame::new(id, &bytes).unwrap();
    socket.write_frame(&to_socketcan(&frame).unwrap()).unwrap();
}

/// Every frame waiting on the master side, in can-utils notation.
fn drain(socket: &CanSocket) -> Vec<String> {
    let mut frames = Vec::new();
    loop {
        match socket.read_frame() {
            Ok(frame) => match rx_event(&frame) {
                RxEvent::Data(frame) => frames.push(frame.to_string()),
                other => panic!("unexpected {other:?}"),
            },
            Err(error) if error.kind() == io::ErrorKind::WouldBlock => return frames,
            Err(error) => panic!("read: {error}"),
        }
    }
}

/// Lets the drives process everything waiting on their link.
fn pump(drives: &mut CanDrives, link: &mut SocketLink, now_ns: u64) {
    while let Some(event) = link.recv_timeout(Duration::ZERO).unwrap() {
        drives.handle_event(&event, now_ns, link);
    }
}

fn booted() -> (CanDrives, SocketLink, CanSocket) {
    let (mut link, master) = pair();
    let mut drives = CanDrives::new(&scara(), &nodes(), CanDrivesConfig::new().unwrap()).unwrap();
    drives.power_on(0, &mut link);
    (drives, link, master)
}

#[test]
fn boot_up_sdo_answers_and_aborts_are_exact() {
    let (mut drives, mut link, master) = booted();
    assert_eq!(drain(&master), ["701#00", "702#00"]);
    // Upload statusword 0x6041 of node 1: Switch on disabled (0x40) | voltage enabled (0x10)
    // | remote (0x200) = 0x0250.
    send(&master, "601#4041600000000000");
    pump(&mut drives, &mut link, 1_000);
    assert_eq!(drain(&master), ["581#4B41600050020000"]);
    // Upload device type 0x1000 of node 2: CiA 402 servo drive, 0x00020192.
    send(&master, "602#4000100000000000");
    pump(&mut drives, &mut link, 2_000);
    assert_eq!(drain(&master), ["582#4300100092010200"]);
    // Unknown object 0x2345: abort 0x06020000.
    send(&master, "601#4045230000000000");
    // Write 0x6060 (mode of operation, 1 byte) with 2 bytes: abort 0x06070010.
    send(&master, "601#2B6060000A000000");
    // Write mode 10 (cyclic synchronous torque) correctly.
    send(&master, "601#2F6060000A000000");
    pump(&mut drives, &mut link, 3_000);
    assert_eq!(
        drain(&master),
        [
            "581#8045230000000206",
            "581#8060600010000706",
            "581#6060600000000000"
        ]
    );
    assert_eq!(drives.drives()[0].nmt_state(), EmulatorNmt::PreOperational);
    // NMT start node 2 only.
    send(&master, "000#0102");
    pump(&mut drives, &mut link, 4_000);
    assert_eq!(drives.drives()[0].nmt_state(), EmulatorNmt::PreOperational);
    assert_eq!(drives.drives()[1].nmt_state(), EmulatorNmt::Operational);
    // SYNC: only the operational node answers, with its default TPDO1 (statusword).
    send(&master, "080#");
    pump(&mut drives, &mut link, 5_000);
    assert_eq!(drain(&master), Vec::<String>::new());
    assert_eq!(drives.stats().n_physics_steps, 1);
}

#[test]
fn injected_fault_sends_emcy_and_mute_silences_the_drive() {
    let (mut drives, mut link, master) = booted();
    drain(&master);
    // Simulation object 0x2F00 := 0x2310 (output overcurrent) on node 2.
    send(&master, "602#2B002F0010230000");
    pump(&mut drives, &mut link, 1_000);
    assert_eq!(
        drain(&master),
        ["582#60002F0000000000", "082#1023030000000000"]
    );
    assert_eq!(drives.drives()[1].error_code(), 0x2310);
    assert_eq!(drives.drives()[0].error_code(), 0);
    drives.tick(2_000, &mut link);
    assert_eq!(drives.drives()[1].drive_state(), DriveState::Fault);
    // Mute node 1: the acknowledgement, then silence.
    send(&master, "601#2F012F0001000000");
    pump(&mut drives, &mut link, 3_000);
    assert_eq!(drain(&master), ["581#60012F0000000000"]);
    send(&master, "601#4041600000000000");
    send(&master, "602#4041600000000000");
    pump(&mut drives, &mut link, 4_000);
    // Node 2 is in Fault: fault (0x08) | voltage enabled (0x10) | remote (0x200).
    assert_eq!(drain(&master), ["582#4B41600018020000"]);
}

#[test]
fn unrelated_frames_and_error_frames_are_ignored_and_counted() {
    let (mut drives, mut link, master) = booted();
    drain(&master);
    for text in [
        "123#DEADBEEF",
        "7E5#00",
        "183#0102",
        "603#4041600000000000",
        "000#0105",
    ] {
        send(&master, text);
    }
    let extended =
        socketcan::CanDataFrame::new(socketcan::ExtendedId::new(0x601).unwrap(), &[0x40]).unwrap();
    master.write_frame(&extended).unwrap();
    let bus_off = CanErrorFrame::new_error(CAN_ERR_BUSOFF, &[0; 8]).unwrap();
    master.write_frame(&bus_off).unwrap();
    pump(&mut drives, &mut link, 1_000);
    assert_eq!(drain(&master), Vec::<String>::new());
    let stats = drives.stats();
    assert_eq!(stats.n_rx_frames, 5);
    assert_eq!(stats.n_rx_foreign, 1);
    assert_eq!((stats.n_rx_error_frames, stats.n_rx_bus_off), (1, 1));
    assert_eq!(stats.n_tx_frames, 2, "only the two boot-ups were sent");
    for drive in drives.drives() {
        assert_eq!(drive.nmt_state(), EmulatorNmt::PreOperational);
        assert_eq!(drive.drive_state(), DriveState::SwitchOnDisabled);
    }
    // A standard id converted back keeps id and bytes.
    let id = StandardId::new(0x123).unwrap();
    let frame = socketcan::CanFrame::Data(socketcan::CanDataFrame::new(id, &[1, 2]).unwrap());
    assert_eq!(
        rx_event(&frame),
        RxEvent::Data(CanFrame::new(0x123, &[1, 2]).unwrap())
    );
}

/// One lockstep cycle of the tdcim-can master against the drives over the socketpair.
fn master_cycle(
    master: &mut Master,
    socket: &CanSocket,
    drives: &mut CanDrives,
    link: &mut SocketLink,
    now_ns: u64,
    torques_nm: &[f64],
) {
    drives.tick(now_ns, link);
    let mut out = FrameBuffer::<64>::new();
    master.begin_cycle(now_ns, &mut out).unwrap();
    for frame in out.as_slice() {
        socket.write_frame(&to_socketcan(frame).unwrap()).unwrap();
    }
    pump(drives, link, now_ns);
    loop {
        match socket.read_frame() {
            Ok(frame) => {
                if let RxEvent::Data(frame) = rx_event(&frame) {
                    master.handle_frame(&frame, now_ns);
                }
            }
            Err(error) if error.kind() == io::ErrorKind::WouldBlock => break,
            Err(error) => panic!("{error}"),
        }
    }
    master.collect_feedback(now_ns);
    out.clear();
    master.send_commands(now_ns, torques_nm, &mut out).unwrap();
    for frame in out.as_slice() {
        socket.write_frame(&to_socketcan(frame).unwrap()).unwrap();
    }
    pump(drives, link, now_ns);
}

fn master_for(drives: &CanDrives) -> Master {
    let scaling = CanDrivesConfig::new().unwrap().scaling;
    let axes: Vec<AxisConfig> = nodes()
        .into_iter()
        .map(|node| AxisConfig { node, scaling })
        .collect();
    assert_eq!(drives.drives().len(), 2);
    Master::new(MasterConfig::new(CYCLE_NS), &axes).unwrap()
}

#[test]
fn master_brings_two_drives_to_operation_enabled_and_torque_moves_the_plant() {
    let (mut drives, mut link, socket) = booted();
    let mut master = master_for(&drives);
    let mut now_ns = 0;
    let mut n_cycles = 0;
    while master.phase() != MasterPhase::Operational {
        n_cycles += 1;
        assert!(n_cycles < 200, "not operational: {:?}", master.status());
        now_ns += CYCLE_NS;
        master_cycle(
            &mut master,
            &socket,
            &mut drives,
            &mut link,
            now_ns,
            &[0.0, 0.0],
        );
    }
    for drive in drives.drives() {
        assert_eq!(drive.drive_state(), DriveState::OperationEnabled);
        assert_eq!(drive.nmt_state(), EmulatorNmt::Operational);
    }
    let q0_rad = drives.rig().state().q_rad;
    // Constant +3 Nm on joint 1, -1.5 Nm on joint 2 for 300 cycles.
    for _ in 0..300 {
        now_ns += CYCLE_NS;
        master_cycle(
            &mut master,
            &socket,
            &mut drives,
            &mut link,
            now_ns,
            &[3.0, -1.5],
        );
    }
    assert!(master.fault().is_none(), "{:?}", master.status());
    let torque_step_nm = 3.0 * 10.0 / 1000.0;
    assert!((drives.drives()[0].applied_torque_nm() - 3.0).abs() <= torque_step_nm);
    assert!((drives.drives()[1].applied_torque_nm() + 1.5).abs() <= torque_step_nm);
    let q_rad = drives.rig().state().q_rad;
    assert!(
        q_rad[0] > q0_rad[0] + 1e-3,
        "joint 1 did not move up: {q_rad:?}"
    );
    assert!(
        q_rad[1] < q0_rad[1] - 1e-3,
        "joint 2 did not move down: {q_rad:?}"
    );
    // The TPDOs carry the plant's position (one encoder count = 2 pi / 40960 rad).
    let count_rad = std::f64::consts::TAU / 40960.0;
    for joint_idx in 0..2 {
        let fed_back = master.feedback()[joint_idx].position_rad;
        let moved = q_rad[joint_idx] - q0_rad[joint_idx];
        assert!(
            (fed_back - q_rad[joint_idx]).abs() < moved.abs() * 0.05 + 2.0 * count_rad,
            "joint {joint_idx}: feedback {fed_back} vs plant {}",
            q_rad[joint_idx]
        );
    }
    // Silence from the master: the drive-side watchdog quick-stops and removes torque.
    let before_ns = now_ns;
    while now_ns < before_ns + 150 * CYCLE_NS {
        now_ns += CYCLE_NS;
        drives.tick(now_ns, &mut link);
    }
    for drive in drives.drives() {
        assert_eq!(drive.drive_state(), DriveState::QuickStopActive);
        assert_eq!(drive.applied_torque_nm(), 0.0);
        assert!(drive.watchdog_trip().is_some());
    }
}

/// A link whose device queue is always full.
struct FullQueue {
    n_sends: usize,
}

impl CanLink for FullQueue {
    fn send(&mut self, _frame: &CanFrame) -> Result<(), TxError> {
        self.n_sends += 1;
        Err(TxError::NoBufs)
    }
    fn recv_timeout(&mut self, _timeout: Duration) -> io::Result<Option<RxEvent>> {
        Ok(None)
    }
}

#[test]
fn enobufs_is_a_counted_bus_fault_without_retries() {
    let mut drives = CanDrives::new(&scara(), &nodes(), CanDrivesConfig::new().unwrap()).unwrap();
    let mut link = FullQueue { n_sends: 0 };
    drives.power_on(0, &mut link);
    assert_eq!(link.n_sends, 2, "one attempt per boot-up frame, no retry");
    // The fault injection answers with two frames (ack + EMCY): the first fails, the second
    // is not attempted.
    let request = CanFrame::new(0x601, &[0x2B, 0x00, 0x2F, 0x00, 0x10, 0x23, 0, 0]).unwrap();
    drives.handle_event(&RxEvent::Data(request), 1_000, &mut link);
    assert_eq!(link.n_sends, 3);
    let stats = drives.stats();
    assert_eq!((stats.n_tx_nobufs, stats.n_tx_frames), (3, 0));
}

#[test]
fn node_lists_are_validated() {
    assert_eq!(parse_nodes("1, 2").unwrap(), nodes());
    assert!(parse_nodes("0").is_err());
    assert!(parse_nodes("1,x").is_err());
    let config = CanDrivesConfig::new().unwrap();
    assert!(CanDrives::new(&scara(), &parse_nodes("1").unwrap(), config).is_err());
    assert!(CanDrives::new(&scara(), &parse_nodes("3,3").unwrap(), config).is_err());
}

#[test]
fn the_drives_subscribe_to_every_error_class_but_arbitration_and_transceiver() {
    // TX timeout, controller, protocol, ACK, bus-off, bus error, restarted, counters.
    assert_eq!(tdcim_plant_sim::can_drives::ERROR_MASK, 0x3ED);
}
