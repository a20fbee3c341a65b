//! The simulated drives on a real kernel vcan interface, driven by the tdcim-can master over
//! a second socket: bring-up of two drives, torque moving the plant, bus-off error frames
//! reaching the drives' error mask, drive-side watchdog. Needs `TDCIM_VCAN=1` and vcan
//! (`TDCIM_VCAN_IFACE`, default vcan0): run inside `tests/vm/run-vcan`. Without it every
//! test prints a SKIPPED line.

#![allow(clippy::unwrap_used)]

use std::io::{self, Write};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread;
use std::time::{Duration, Instant};

use socketcan::{CanErrorFrame, CanSocket, Socket};
use tdcim_can::FrameBuffer;
use tdcim_can::cia402::DriveState;
use tdcim_can::master::{AxisConfig, Master, MasterConfig, MasterPhase};
use tdcim_can::socket::{CAN_ERR_BUSOFF, RxEvent, rx_event, to_socketcan};
use tdcim_plant_sim::can_drives::{CanDrives, CanDrivesConfig, open_link, parse_nodes};
use tdcim_plant_sim::scenario::Scenario;

const CYCLE: Duration = Duration::from_millis(5);

/// The interface, or None (after a loud SKIPPED line) when vcan tests are not enabled.
fn vcan_iface(test: &str) -> Option<String> {
    if std::env::var("TDCIM_VCAN").as_deref() != Ok("1") {
        // Written to the stderr handle, not eprintln!: libtest does not capture it, so the
        // line shows in every `cargo test` run.
        let line =
            format!("SKIPPED: {test}: no vcan (set TDCIM_VCAN=1 inside tests/vm/run-vcan)\n");
        let _ = io::stderr().write_all(line.as_bytes());
        return None;
    }
    Some(std::env::var("TDCIM_VCAN_IFACE").unwrap_or_else(|_| "vcan0".to_string()))
}

fn scara() -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper-scara-circle.toml");
    Scenario::load(&path).unwrap()
}

/// How long the drives may take to act on a silent bus once the master fell silent: only a
/// bound that turns a watchdog that never fires into a failure (the VM's clock is emulated and
/// a loaded host stalls it for whole seconds), not a timing assertion.
const SILENCE_BOUND: Duration = Duration::from_secs(30);

/// Runs the drives on `iface` in a thread; once `silence` is set (the master stopped talking)
/// until every drive has quick-stopped on its own watchdog, or [`SILENCE_BOUND`] passed; returns
/// them at the end.
fn spawn_drives(iface: &str, watchdog_ms: u64) -> (Arc<AtomicBool>, thread::JoinHandle<CanDrives>) {
    let mut config = CanDrivesConfig::new().unwrap();
    config.watchdog_timeout_ns = watchdog_ms * 1_000_000;
    let mut drives = CanDrives::new(&scara(), &parse_nodes("1,2").unwrap(), config).unwrap();
    let mut link = open_link(iface).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let stop_flag = stop.clone();
    let handle = thread::spawn(move || {
        let mut silent_since = None;
        drives
            .run(&mut link, Duration::from_millis(1), &mut |drives| {
                if !stop_flag.load(Ordering::Relaxed) {
                    return false;
                }
                let since = *silent_since.get_or_insert_with(Instant::now);
                let all_stopped = drives
                    .drives()
                    .iter()
                    .all(|drive| drive.drive_state() == DriveState::QuickStopActive);
                all_stopped || since.elapsed() > SILENCE_BOUND
            })
            .unwrap();
        drives
    });
    (stop, handle)
}

fn master() -> Master {
    let scaling = CanDrivesConfig::new().unwrap().scaling;
    let axes: Vec<AxisConfig> = parse_nodes("1,2")
        .unwrap()
        .into_iter()
        .map(|node| AxisConfig { node, scaling })
        .collect();
    // Generous timeouts: the VM's timing is emulated (no timing assertions here).
    let mut config = MasterConfig::new(CYCLE.as_nanos() as u64);
    config.sdo_timeout_ns = 2_000_000_000;
    config.enable_timeout_ns = 10_000_000_000;
    // No heartbeat: a drive's pre-operational heartbeat produced just before it handles NMT
    // start can reach the master after it sent start; tdcim-can's Master faults on that
    // (NmtStateChanged) — a real race, reported, not this test's subject.
    config.heartbeat_producer_ms = 0;
    config.heartbeat_timeout_ns = 0;
    config.max_missed_tpdo_cycles = 50;
    Master::new(config, &axes).unwrap()
}

/// One real-time master cycle on `socket`: SYNC/SDO, wait, feedback, commands.
fn cycle(master: &mut Master, socket: &CanSocket, start: Instant, torques_nm: &[f64]) {
    let now_ns = start.elapsed().as_nanos() as u64;
    let mut out = FrameBuffer::<64>::new();
    master.begin_cycle(now_ns, &mut out).unwrap();
    for frame in out.as_slice() {
        socket.write_frame(&to_socketcan(frame).unwrap()).unwrap();
    }
    let deadline = Instant::now() + CYCLE;
    while let Some(left) = deadline.checked_duration_since(Instant::now()) {
        match socket.read_frame_timeout(left) {
            Ok(frame) => {
                if let RxEvent::Data(frame) = rx_event(&frame) {
                    master.handle_frame(&frame, start.elapsed().as_nanos() as u64);
                }
            }
            Err(error) if error.kind() == io::ErrorKind::TimedOut => break,
            Err(error) if error.kind() == io::ErrorKind::WouldBlock => break,
            Err(error) => panic!("read: {error}"),
        }
    }
    let now_ns = start.elapsed().as_nanos() as u64;
    master.collect_feedback(now_ns);
    out.clear();
    master.send_commands(now_ns, torques_nm, &mut out).unwrap();
    for frame in out.as_slice() {
        socket.write_frame(&to_socketcan(frame).unwrap()).unwrap();
    }
}

#[test]
fn two_drives_on_vcan_reach_operation_enabled_move_and_stop_on_silence() {
    let Some(iface) = vcan_iface("two_drives_on_vcan_reach_operation_enabled") else {
        return;
    };
    let socket = CanSocket::open(&iface).unwrap();
    let (stop, handle) = spawn_drives(&iface, 200);
    let mut master = master();
    let start = Instant::now();
    let mut n_cycles = 0;
    while master.phase() != MasterPhase::Operational {
        n_cycles += 1;
        assert!(n_cycles < 1000, "not operational: {:?}", master.status());
        assert!(master.fault().is_none(), "{:?}", master.status());
        cycle(&mut master, &socket, start, &[0.0, 0.0]);
    }
    println!("operational after {n_cycles} cycles");
    let q0_rad: Vec<f64> = master.feedback().iter().map(|f| f.position_rad).collect();
    for _ in 0..100 {
        cycle(&mut master, &socket, start, &[3.0, -1.5]);
    }
    assert!(master.fault().is_none(), "{:?}", master.status());
    let feedback = master.feedback();
    assert!(
        feedback[0].position_rad > q0_rad[0] + 1e-4,
        "{q0_rad:?} {feedback:?}"
    );
    assert!(
        feedback[1].position_rad < q0_rad[1] - 1e-4,
        "{q0_rad:?} {feedback:?}"
    );
    assert!((feedback[0].torque_nm - 3.0).abs() < 0.05, "{feedback:?}");
    // A bus-off error frame reaches the drives' socket through its error mask.
    let bus_off = CanErrorFrame::new_error(CAN_ERR_BUSOFF, &[0; 8]).unwrap();
    socket.write_frame(&bus_off).unwrap();
    // Silence: the drive-side watchdog (200 ms) removes torque; the drives' thread ends when
    // every drive has (waiting on that event, not on 600 ms of an emulated clock).
    stop.store(true, Ordering::Relaxed);
    let drives = handle.join().unwrap();
    let stats = drives.stats();
    assert_eq!(stats.n_rx_bus_off, 1, "{stats:?}");
    // One plant period per SYNC: at least the 100 torque cycles.
    assert!(stats.n_physics_steps >= 100, "{stats:?}");
    for drive in drives.drives() {
        assert_eq!(drive.drive_state(), DriveState::QuickStopActive);
        assert_eq!(drive.applied_torque_nm(), 0.0);
    }
}
