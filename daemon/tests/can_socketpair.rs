//! The daemon's CAN backend against emulated CiA 402 drives (`tdcim_can::emulator`) over a
//! Unix socketpair wrapped as socketcan sockets (no kernel CAN): power-on to Operation
//! enabled, a muted drive faulting within
//! 3 cycles with the other drive quick-stopped, EMCY with its code, bus-off, ENOBUFS-free
//! noise handling, and disable on exit. The circle through the RT loop against the simulator's
//! drives (TDCIM, the drive chain, the offline prediction) is `tests/tests/can_chain.rs`.

#![allow(clippy::unwrap_used)] // Tests may unwrap: a panic is the failure report.

use std::os::fd::OwnedFd;
use std::os::unix::net::UnixDatagram;

use socketcan::{CanErrorFrame, CanSocket, EmbeddedFrame, Frame, ShouldRetry, Socket};
use tdcim_can::cia402::DriveState;
use tdcim_can::emulator::{DriveEmulator, DriveEmulatorConfig, EmulatorNmt};
use tdcim_can::frame::{COB_SYNC, FrameBuffer};
use tdcim_can::master::{AxisConfig, AxisFault, MasterConfig, MasterFault, MasterPhase, NodeFault};
use tdcim_can::scaling::AxisScaling;
use tdcim_can::socket::to_socketcan;
use tdcim_can::{CanFrame, NodeId};
use tdcim_shm_types::{CommandFrame, MODE_TORQUE, SensorFrame};
use tdcimd::backend::PlantIo;
use tdcimd::can_backend::{CanBackend, CanFault, CanSettings};
use tdcimd::monitors::BackendFault;

const INERTIA_KG_M2: [f64; 2] = [0.1, 0.03];

fn scaling() -> AxisScaling {
    AxisScaling::new(4096, 10.0, 3000).unwrap()
}

fn node(raw: u8) -> NodeId {
    NodeId::new(raw).unwrap()
}

fn settings(period_ns: u64, velocity_tpdo: bool, miss_limit: u32) -> CanSettings {
    let mut master = MasterConfig::new(period_ns);
    master.velocity_tpdo = velocity_tpdo;
    master.max_missed_tpdo_cycles = miss_limit;
    master.heartbeat_timeout_ns = 0;
    CanSettings {
        interface: "socketpair".into(),
        bitrate: 1_000_000,
        axes: vec![
            AxisConfig {
                node: node(1),
                scaling: scaling(),
            },
            AxisConfig {
                node: node(2),
                scaling: scaling(),
            },
        ],
        master,
        receive_window_ns: period_ns / 2,
        rate_hz: (1_000_000_000 / period_ns) as u32,
        lockstep: false,
    }
}

/// Two emulated drives on one end of the pair, each driving a rigid joint (J q'' = tau).
struct Drives {
    socket: CanSocket,
    drives: Vec<DriveEmulator>,
    muted: [bool; 2],
    q_rad: [f64; 2],
    qd_rad_s: [f64; 2],
    period_s: f64,
    frames_seen: Vec<CanFrame>,
}

impl Drives {
    fn new(socket: CanSocket, period_ns: u64) -> Drives {
        socket.set_nonblocking(true).unwrap();
        let drives = [1, 2]
            .iter()
            .map(|&raw| {
                DriveEmulator::new(DriveEmulatorConfig {
                    node: node(raw),
                    scaling: scaling(),
                    watchdog_timeout_ns: 0,
                })
            })
            .collect();
        let mut drives = Drives {
            socket,
            drives,
            muted: [false; 2],
            q_rad: [0.0; 2],
            qd_rad_s: [0.0; 2],
            period_s: period_ns as f64 * 1e-9,
            frames_seen: Vec::new(),
        };
        for drive_idx in 0..2 {
            let mut out = FrameBuffer::<16>::new();
            drives.drives[drive_idx].power_on(0, &mut out).unwrap();
            drives.send(drive_idx, &out);
        }
        drives
    }

    fn send<const N: usize>(&mut self, drive_idx: usize, out: &FrameBuffer<N>) {
        if self.muted[drive_idx] {
            return;
        }
        for frame in out.as_slice() {
            self.socket
                .write_frame(&to_socketcan(frame).unwrap())
                .unwrap();
        }
    }

    /// Handles everything the master sent; a SYNC samples and then advances the joints.
    fn pump(&mut self, now_ns: u64) {
        loop {
            let frame = match self.socket.read_frame() {
                Ok(socketcan::CanFrame::Data(data)) => {
                    CanFrame::new(data.raw_id() as u16, data.data()).unwrap()
                }
                Ok(_) => continue,
                Err(error) if error.should_retry() => break,
                Err(error) => panic!("{error}"),
            };
            self.frames_seen.push(frame);
            let is_sync = frame.id() == COB_SYNC;
            if is_sync {
                for (joint_idx, drive) in self.drives.iter_mut().enumerate() {
                    let tau = drive.applied_torque_nm();
                    drive
                        .set_physical_state(self.q_rad[joint_idx], self.qd_rad_s[joint_idx], tau)
                        .unwrap();
                }
            }
            for drive_idx in 0..2 {
                if self.muted[drive_idx] {
                    continue;
                }
                let mut out = FrameBuffer::<16>::new();
                self.drives[drive_idx]
                    .handle_frame(&frame, now_ns, &mut out)
                    .unwrap();
                self.send(drive_idx, &out);
            }
            if is_sync {
                // One period per SYNC (lockstep with the master's SYNC clock).
                let dt_s = self.period_s;
                for joint_idx in 0..2 {
                    let tau = self.drives[joint_idx].applied_torque_nm();
                    let qdd = tau / INERTIA_KG_M2[joint_idx];
                    self.qd_rad_s[joint_idx] += qdd * dt_s;
                    self.q_rad[joint_idx] += self.qd_rad_s[joint_idx] * dt_s;
                }
            }
        }
        for drive_idx in 0..2 {
            let mut out = FrameBuffer::<16>::new();
            let _ = self.drives[drive_idx].tick(now_ns, &mut out);
            self.send(drive_idx, &out);
        }
    }
}

fn pair() -> (CanSocket, CanSocket) {
    let (a, b) = UnixDatagram::pair().unwrap();
    (
        CanSocket::from(OwnedFd::from(a)),
        CanSocket::from(OwnedFd::from(b)),
    )
}

const PERIOD_NS: u64 = 1_000_000;

fn command(torques: [f64; 2], seq: u64) -> CommandFrame {
    let mut frame = CommandFrame::new(2);
    frame.seq = seq;
    frame.mode = MODE_TORQUE;
    frame.joint_enable_mask = 0b11;
    frame.torque_nm[..2].copy_from_slice(&torques);
    frame
}

/// One lockstep cycle on synthetic time: SYNC, the drives answer, poll, RPDOs, the drives
/// take them. Returns whether a sensor frame came back.
fn cycle(
    backend: &mut CanBackend,
    drives: &mut Drives,
    now_ns: u64,
    command: &CommandFrame,
    sensor: &mut SensorFrame,
) -> bool {
    backend.begin_cycle_at(now_ns);
    drives.pump(now_ns);
    let mut fresh = backend.poll_at(now_ns + 100_000, sensor);
    if !fresh {
        // Past the receive window: the cycle closes as a miss.
        fresh = backend.poll_at(now_ns + PERIOD_NS, sensor);
    }
    backend.send_command_at(now_ns + PERIOD_NS / 2, command);
    drives.pump(now_ns + PERIOD_NS / 2);
    fresh
}

/// Brings both drives up; returns the time of the last cycle.
fn operational(backend: &mut CanBackend, drives: &mut Drives) -> u64 {
    let mut now_ns = 0;
    let idle = command([0.0; 2], 0);
    let mut sensor = SensorFrame::zeroed();
    for _ in 0..200 {
        now_ns += PERIOD_NS;
        let phase = backend.bring_up_step(now_ns).unwrap();
        drives.pump(now_ns);
        backend.poll_at(now_ns + PERIOD_NS, &mut sensor);
        backend.end_cycle_at(now_ns + PERIOD_NS / 2);
        drives.pump(now_ns + PERIOD_NS / 2);
        if phase == MasterPhase::Operational {
            // One normal cycle so the loop's first SYNC follows.
            now_ns += PERIOD_NS;
            assert!(cycle(backend, drives, now_ns, &idle, &mut sensor));
            return now_ns;
        }
    }
    panic!("not operational: {}", backend.progress());
}

fn setup(velocity_tpdo: bool, miss_limit: u32) -> (CanBackend, Drives) {
    let (master_side, drive_side) = pair();
    let settings = settings(PERIOD_NS, velocity_tpdo, miss_limit);
    let backend = CanBackend::from_socket(master_side, &settings, None).unwrap();
    let drives = Drives::new(drive_side, PERIOD_NS);
    (backend, drives)
}

#[test]
fn power_on_to_operation_enabled_and_torque_reaches_the_drives() {
    let (mut backend, mut drives) = setup(true, 2);
    let mut now_ns = operational(&mut backend, &mut drives);
    for drive in &drives.drives {
        assert_eq!(drive.nmt_state(), EmulatorNmt::Operational);
        assert_eq!(drive.drive_state(), DriveState::OperationEnabled);
    }
    // The bring-up went NMT pre-operational first, read 0x1000, ended with NMT start.
    let texts: Vec<String> = drives.frames_seen.iter().map(|f| f.to_string()).collect();
    assert_eq!(&texts[..2], ["000#8001", "000#8002"]);
    assert!(texts.contains(&"601#4000100000000000".to_string()));
    assert!(texts.contains(&"000#0101".to_string()) && texts.contains(&"000#0102".to_string()));
    let mut sensor = SensorFrame::zeroed();
    for seq in 1..=50 {
        now_ns += PERIOD_NS;
        assert!(cycle(
            &mut backend,
            &mut drives,
            now_ns,
            &command([1.5, -0.6], seq),
            &mut sensor
        ));
    }
    // 1.5 Nm at the joint = 0.15 Nm motor = 50 per mille of 3000 mNm.
    assert_eq!(drives.drives[0].target_torque_permille(), 50);
    assert_eq!(drives.drives[1].target_torque_permille(), -20);
    assert!(drives.q_rad[0] > 0.0 && drives.q_rad[1] < 0.0);
    let count_rad = std::f64::consts::TAU / 40960.0;
    assert!((sensor.q_rad[0] - drives.q_rad[0]).abs() < 0.05 + 2.0 * count_rad);
    assert!(
        sensor.qd_rad_s[0] > 0.0,
        "velocity TPDO: {}",
        sensor.qd_rad_s[0]
    );
    assert_eq!(backend.backend_fault(), None);
    // Per cycle on the wire: SYNC, then the RPDOs (the TPDOs go the other way).
    drives.frames_seen.clear();
    now_ns += PERIOD_NS;
    cycle(
        &mut backend,
        &mut drives,
        now_ns,
        &command([1.5, -0.6], 51),
        &mut sensor,
    );
    let texts: Vec<String> = drives.frames_seen.iter().map(|f| f.to_string()).collect();
    assert_eq!(texts, ["080#", "201#0F003200", "202#0F00ECFF"]);
    // Disable on exit: disable voltage, SYNC, NMT pre-operational.
    drives.frames_seen.clear();
    backend.finish_at(now_ns + PERIOD_NS);
    drives.pump(now_ns + PERIOD_NS);
    let texts: Vec<String> = drives.frames_seen.iter().map(|f| f.to_string()).collect();
    assert_eq!(
        texts,
        [
            "201#00000000",
            "202#00000000",
            "080#",
            "000#8001",
            "000#8002"
        ]
    );
    for drive in &drives.drives {
        assert_eq!(drive.drive_state(), DriveState::SwitchOnDisabled);
        assert_eq!(drive.nmt_state(), EmulatorNmt::PreOperational);
    }
}

#[test]
fn muted_drive_faults_within_three_cycles_and_the_other_is_quick_stopped() {
    let (mut backend, mut drives) = setup(false, 2);
    let mut now_ns = operational(&mut backend, &mut drives);
    let mut sensor = SensorFrame::zeroed();
    drives.muted[1] = true;
    let mut n_cycles = 0;
    while backend.backend_fault().is_none() {
        n_cycles += 1;
        assert!(n_cycles <= 3, "no fault after 3 cycles");
        now_ns += PERIOD_NS;
        cycle(
            &mut backend,
            &mut drives,
            now_ns,
            &command([0.5, 0.5], n_cycles),
            &mut sensor,
        );
    }
    assert_eq!(
        backend.backend_fault(),
        Some(BackendFault::PdoMissing {
            joint: 1,
            cycles: 2
        })
    );
    assert_eq!(
        backend.can_fault(),
        Some(CanFault::Master(MasterFault::Axis(NodeFault {
            node: node(2),
            fault: AxisFault::TpdoMissing { missed_cycles: 2 },
        })))
    );
    assert!(backend.can_fault().unwrap().to_string().contains("node 2"));
    // The next RPDO quick-stops node 1 (controlword 0x0002, torque 0).
    now_ns += PERIOD_NS;
    cycle(
        &mut backend,
        &mut drives,
        now_ns,
        &command([0.5, 0.5], 9),
        &mut sensor,
    );
    assert_eq!(drives.drives[0].controlword(), 0x0002);
    assert_eq!(drives.drives[0].drive_state(), DriveState::QuickStopActive);
    assert_eq!(drives.drives[0].applied_torque_nm(), 0.0);
    assert!(backend.counters().stale_cycles >= 2);
}

#[test]
fn emcy_is_a_fault_carrying_the_drive_code() {
    let (mut backend, mut drives) = setup(false, 2);
    let mut now_ns = operational(&mut backend, &mut drives);
    let mut out = FrameBuffer::<16>::new();
    drives.drives[1].inject_fault(0x2310, &mut out).unwrap();
    drives.send(1, &out);
    let mut sensor = SensorFrame::zeroed();
    now_ns += PERIOD_NS;
    cycle(
        &mut backend,
        &mut drives,
        now_ns,
        &command([0.0; 2], 1),
        &mut sensor,
    );
    assert_eq!(
        backend.backend_fault(),
        Some(BackendFault::Emergency {
            joint: 1,
            code: 0x2310
        })
    );
    let text = backend.can_fault().unwrap().to_string();
    assert!(text.contains("node 2") && text.contains("0x2310"), "{text}");
    now_ns += PERIOD_NS;
    cycle(
        &mut backend,
        &mut drives,
        now_ns,
        &command([0.0; 2], 2),
        &mut sensor,
    );
    assert_eq!(drives.drives[0].drive_state(), DriveState::QuickStopActive);
}

#[test]
fn noise_is_ignored_and_counted_and_bus_off_is_a_fault() {
    let (mut backend, mut drives) = setup(false, 2);
    let mut now_ns = operational(&mut backend, &mut drives);
    let mut sensor = SensorFrame::zeroed();
    let ignored_before = backend.counters().rx_ignored;
    for seq in 1..=20 {
        for id in [0x123u16, 0x7E5] {
            let noise = CanFrame::new(id, &[0xDE, 0xAD, 0xBE, 0xEF]).unwrap();
            drives
                .socket
                .write_frame(&to_socketcan(&noise).unwrap())
                .unwrap();
        }
        now_ns += PERIOD_NS;
        assert!(cycle(
            &mut backend,
            &mut drives,
            now_ns,
            &command([0.1, 0.1], seq),
            &mut sensor
        ));
    }
    assert_eq!(backend.counters().rx_ignored - ignored_before, 40);
    assert_eq!(backend.backend_fault(), None);
    assert_eq!(backend.counters().stale_cycles, 0);
    // An error frame with the bus-off class.
    let bus_off = CanErrorFrame::new_error(0x040, &[0; 8]).unwrap();
    drives.socket.write_frame(&bus_off).unwrap();
    now_ns += PERIOD_NS;
    cycle(
        &mut backend,
        &mut drives,
        now_ns,
        &command([0.1, 0.1], 21),
        &mut sensor,
    );
    assert_eq!(backend.backend_fault(), Some(BackendFault::BusOff));
    assert_eq!(backend.counters().bus_off, 1);
    assert_eq!(backend.can_fault().unwrap().to_string(), "CAN bus-off");
    now_ns += PERIOD_NS;
    cycle(
        &mut backend,
        &mut drives,
        now_ns,
        &command([0.1, 0.1], 22),
        &mut sensor,
    );
    for drive in &drives.drives {
        assert_eq!(drive.drive_state(), DriveState::QuickStopActive);
    }
}
