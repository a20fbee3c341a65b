//! Master and emulated drives on the in-process bus: bring-up, cyclic exchange, and the
//! fault paths (missing drive, EMCY, SDO abort and timeout, corrupt and late frames,
//! heartbeat loss, NaN torque), plus unrelated traffic.

#![allow(clippy::unwrap_used)]

use tdcim_can::cia402::DriveState;
use tdcim_can::emulator::{DriveEmulator, DriveEmulatorConfig, EmulatorNmt};
use tdcim_can::master::{
    AxisConfig, AxisFault, Master, MasterConfig, MasterFault, MasterPhase, NodeFault, bring_up_plan,
};
use tdcim_can::pdo::CstRpdo1;
use tdcim_can::scaling::AxisScaling;
use tdcim_can::sdo::ObjectAddress;
use tdcim_can::sim_bus::{FaultRule, InProcessBus, Sender};
use tdcim_can::{CanFrame, NodeId};

const CYCLE_NS: u64 = 1_000_000;
const NODES: [u8; 2] = [1, 2];

fn node(raw: u8) -> NodeId {
    NodeId::new(raw).unwrap()
}

fn scaling() -> AxisScaling {
    AxisScaling::new(4096, 10.0, 3000).unwrap()
}

fn bus_with(master_config: MasterConfig, drive_rated_torque_mnm: u32) -> InProcessBus {
    let axes: Vec<AxisConfig> = NODES
        .iter()
        .map(|&n| AxisConfig {
            node: node(n),
            scaling: scaling(),
        })
        .collect();
    let master = Master::new(master_config, &axes).unwrap();
    let drives = NODES
        .iter()
        .map(|&n| {
            DriveEmulator::new(DriveEmulatorConfig {
                node: node(n),
                scaling: scaling()
                    .with_rated_torque_mnm(drive_rated_torque_mnm)
                    .unwrap(),
                watchdog_timeout_ns: 20 * CYCLE_NS,
            })
        })
        .collect();
    let mut bus = InProcessBus::new(master, drives, CYCLE_NS);
    bus.power_on_drives();
    bus
}

fn bus() -> InProcessBus {
    bus_with(MasterConfig::new(CYCLE_NS), 3000)
}

/// Runs until the master is Operational, asserting it gets there within 100 cycles.
fn operational_bus() -> InProcessBus {
    let mut bus = bus();
    let n_cycles = bus.run_until(100, &[0.0, 0.0], |s| s.phase == MasterPhase::Operational);
    assert!(
        n_cycles.is_some(),
        "not operational: {:?}",
        bus.master.status()
    );
    bus
}

fn axis_fault(bus: &InProcessBus) -> NodeFault {
    match bus.master.fault() {
        Some(MasterFault::Axis(fault)) => fault,
        other => panic!("expected an axis fault, got {other:?}"),
    }
}

fn master_frames(bus: &InProcessBus, id: u16) -> Vec<CanFrame> {
    bus.log()
        .iter()
        .filter(|(_, sender, frame)| *sender == Sender::Master && frame.id() == id)
        .map(|(_, _, frame)| *frame)
        .collect()
}

#[test]
fn two_drives_power_on_to_operation_enabled() {
    let mut bus = bus();
    let n_cycles = bus
        .run_until(100, &[0.0, 0.0], |s| s.phase == MasterPhase::Operational)
        .unwrap();
    let plan = bring_up_plan(
        &MasterConfig::new(CYCLE_NS),
        &AxisConfig {
            node: node(1),
            scaling: scaling(),
        },
    );
    // One SDO per cycle, 4 segments of the device name, NMT start + 4 enable cycles.
    assert!(
        n_cycles as usize <= plan.steps().len() + 4 + 6,
        "{n_cycles} cycles"
    );
    for drive in &bus.drives {
        assert_eq!(drive.nmt_state(), EmulatorNmt::Operational);
        assert_eq!(drive.drive_state(), DriveState::OperationEnabled);
    }
    assert_eq!(bus.master.fault(), None);

    // Frame order for node 1: boot-up, NMT pre-op, the planned SDOs, NMT start, SYNC,
    // RPDOs walking shutdown → switch on → enable operation.
    let master_to_node1: Vec<String> = bus
        .log()
        .iter()
        .filter(|(_, sender, frame)| {
            *sender == Sender::Master
                && matches!(frame.id(), 0x000 | 0x080 | 0x201 | 0x601)
                && (frame.id() != 0 || frame.payload()[1] == 1)
        })
        .map(|(_, _, frame)| frame.to_string())
        .collect();
    let mut expected = vec!["000#8001".to_string()];
    for frame in plan.request_frames(node(1)) {
        expected.push(frame.to_string());
        if frame.to_string() == "601#4008100000000000" {
            // The 28-byte device name comes in 4 segments, toggle 0, 1, 0, 1.
            for toggle in ["60", "70", "60", "70"] {
                expected.push(format!("601#{toggle}00000000000000"));
            }
        }
    }
    expected.push("000#0101".to_string());
    assert_eq!(&master_to_node1[..expected.len()], &expected[..]);
    assert!(expected.contains(&"601#2F6060000A000000".to_string()));
    assert!(expected.contains(&"601#4076600000000000".to_string()));
    let rpdo_controlwords: Vec<String> = master_frames(&bus, 0x201)
        .iter()
        .map(|f| f.to_string())
        .collect();
    // The first TPDO (Switch on disabled) arrives in the NMT-start cycle.
    assert_eq!(
        rpdo_controlwords[..3],
        ["201#06000000", "201#07000000", "201#0F000000"]
    );
    assert!(rpdo_controlwords[2..].iter().all(|f| f == "201#0F000000"));
    assert_eq!(bus.log()[0].2.to_string(), "701#00");
}

#[test]
fn torque_commands_reach_the_drives_and_feedback_is_scaled() {
    let mut bus = operational_bus();
    bus.drives[0].set_physical_state(1.25, -0.5, 15.0).unwrap();
    bus.drives[1].set_physical_state(-2.0, 3.0, -30.0).unwrap();
    bus.run_cycle(&[15.0, -30.0]);
    // RPDOs are latched at the next SYNC.
    assert_eq!(bus.drives[0].applied_torque_nm(), 0.0);
    let status = bus.run_cycle(&[15.0, -30.0]);
    assert_eq!(status.phase, MasterPhase::Operational);
    assert_eq!(status.n_stale_axes, 0);
    // 15 Nm at the joint, gear 10 → 1.5 Nm motor → 500 ‰ of 3000 mNm.
    assert_eq!(bus.drives[0].target_torque_permille(), 500);
    assert!((bus.drives[0].applied_torque_nm() - 15.0).abs() < 1e-9);
    assert!((bus.drives[1].applied_torque_nm() + 30.0).abs() < 1e-9);
    let feedback = bus.master.feedback();
    let position_quantum_rad = core::f64::consts::TAU / (4096.0 * 10.0);
    assert!(feedback[0].fresh);
    assert!((feedback[0].position_rad - 1.25).abs() <= position_quantum_rad);
    assert!((feedback[1].position_rad + 2.0).abs() <= position_quantum_rad);
    assert!((feedback[0].torque_nm - 15.0).abs() < 1e-9);
    assert_eq!(feedback[0].drive_state, Some(DriveState::OperationEnabled));
    // Velocity is differentiated from position when TPDO2 is off: move drive 0 by 0.01 rad.
    bus.drives[0].set_physical_state(1.26, 10.0, 15.0).unwrap();
    bus.run_cycle(&[15.0, -30.0]);
    let velocity = bus.master.feedback()[0].velocity_rad_s;
    assert!((velocity - 10.0).abs() < 0.2, "velocity {velocity}");
    assert_eq!(
        master_frames(&bus, 0x201).last().unwrap().to_string(),
        "201#0F00F401"
    );
}

#[test]
fn velocity_tpdo_is_configured_and_decoded() {
    let mut config = MasterConfig::new(CYCLE_NS);
    config.velocity_tpdo = true;
    let mut bus = bus_with(config, 3000);
    bus.run_until(100, &[0.0, 0.0], |s| s.phase == MasterPhase::Operational)
        .unwrap();
    bus.drives[1].set_physical_state(0.0, -4.0, 0.0).unwrap();
    bus.run_cycle(&[0.0, 0.0]);
    let velocity = bus.master.feedback()[1].velocity_rad_s;
    assert!((velocity + 4.0).abs() < 1e-3, "velocity {velocity}");
    assert!(
        bus.log()
            .iter()
            .any(|(_, sender, f)| *sender == Sender::Drive(1) && f.id() == 0x282)
    );
}

#[test]
fn a_silent_drive_is_reported_missing_within_three_cycles() {
    let mut bus = operational_bus();
    bus.set_muted(1, true);
    let n_cycles = bus.run_until(3, &[1.0, 1.0], |s| s.fault.is_some());
    assert!(n_cycles.is_some(), "no fault after 3 cycles");
    let fault = axis_fault(&bus);
    assert_eq!(fault.node, node(2));
    assert!(matches!(
        fault.fault,
        AxisFault::TpdoMissing { missed_cycles: 2 }
    ));
    assert_eq!(
        fault.to_string(),
        "node 2: TPDO missing for 2 consecutive cycles"
    );
    assert!(!bus.master.feedback()[1].fresh);
    // Fault reaction: quick stop to every axis, torque 0.
    assert_eq!(bus.master.phase(), MasterPhase::Stopped);
    assert_eq!(
        master_frames(&bus, 0x201).last().unwrap().to_string(),
        "201#02000000"
    );
    bus.run_cycle(&[1.0, 1.0]);
    assert_eq!(bus.drives[0].drive_state(), DriveState::QuickStopActive);
    assert_eq!(bus.drives[0].applied_torque_nm(), 0.0);
}

#[test]
fn emcy_faults_the_master_with_its_code() {
    let mut bus = operational_bus();
    bus.inject_drive_fault(0, 0x4310);
    let fault = axis_fault(&bus);
    assert_eq!(fault.node, node(1));
    assert_eq!(
        fault.fault,
        AxisFault::Emergency {
            error_code: 0x4310,
            error_register: 0x09
        }
    );
    assert_eq!(
        fault.to_string(),
        "node 1: EMCY error code 0x4310, error register 0x09"
    );
    bus.run_cycle(&[0.0, 0.0]);
    assert_eq!(
        master_frames(&bus, 0x202).last().unwrap().to_string(),
        "202#02000000"
    );
    // The quick stop RPDO takes effect at the next SYNC.
    bus.run_cycle(&[0.0, 0.0]);
    assert_eq!(bus.drives[1].drive_state(), DriveState::QuickStopActive);
}

#[test]
fn drive_fault_in_statusword_faults_even_without_emcy() {
    let mut bus = operational_bus();
    bus.set_rule(0x081, FaultRule::Drop);
    bus.inject_drive_fault(0, 0x2310);
    assert_eq!(bus.master.fault(), None);
    bus.run_cycle(&[0.0, 0.0]);
    let fault = axis_fault(&bus);
    assert_eq!(fault.node, node(1));
    assert!(
        matches!(fault.fault, AxisFault::DriveFault { .. }),
        "{fault}"
    );
}

#[test]
fn unrelated_frames_are_ignored_and_counted() {
    let mut bus = operational_bus();
    let ignored_before = bus.master.ignored_frames();
    let drive_ignored_before = bus.drives[0].ignored_frames();
    for frame in [
        CanFrame::new(0x123, &[1, 2, 3]).unwrap(),
        CanFrame::new(0x185, &[0; 8]).unwrap(), // TPDO1 of node 5, not ours
        CanFrame::new(0x7E5, &[0x04]).unwrap(), // LSS
        CanFrame::new(0x703, &[0x05]).unwrap(), // heartbeat of node 3
    ] {
        bus.inject(frame);
    }
    assert_eq!(bus.master.ignored_frames(), ignored_before + 4);
    assert!(bus.drives[0].ignored_frames() >= drive_ignored_before + 4);
    let status = bus.run_cycle(&[0.0, 0.0]);
    assert_eq!(status.phase, MasterPhase::Operational);
    assert_eq!(status.fault, None);
}

#[test]
fn sdo_abort_during_bring_up_names_node_object_and_code() {
    let mut bus = bus();
    // Run until node 2's next request is the 0x6060 write, then corrupt its value 10 → 9
    // on the wire: the emulated drive supports CST only and aborts.
    let plan = bring_up_plan(
        &MasterConfig::new(CYCLE_NS),
        &AxisConfig {
            node: node(2),
            scaling: scaling(),
        },
    );
    let write_idx = plan
        .steps()
        .iter()
        .position(|step| step.address() == ObjectAddress::new(0x6060, 0))
        .unwrap();
    for _ in 0..30 {
        if bus.master.bring_up_progress(1).unwrap().0 == write_idx {
            break;
        }
        bus.run_cycle(&[0.0, 0.0]);
    }
    assert_eq!(bus.master.bring_up_progress(1).unwrap().0, write_idx);
    bus.set_rule(
        0x602,
        FaultRule::Corrupt {
            xor_mask: [0, 0, 0, 0, 0x03, 0, 0, 0],
            len: None,
        },
    );
    bus.run_cycle(&[0.0, 0.0]);
    assert_eq!(
        axis_fault(&bus).to_string(),
        "node 2: SDO write 0x6060:00 aborted: 0x06090030 value range of parameter exceeded"
    );
    assert_eq!(bus.master.phase(), MasterPhase::Stopped);
    // Node 2 never got NMT start.
    assert_eq!(bus.drives[1].nmt_state(), EmulatorNmt::PreOperational);
}

#[test]
fn rated_torque_mismatch_is_refused() {
    let mut bus = bus_with(MasterConfig::new(CYCLE_NS), 2500);
    bus.run_until(20, &[0.0, 0.0], |s| s.fault.is_some())
        .unwrap();
    assert_eq!(
        axis_fault(&bus).to_string(),
        "node 1: SDO read 0x6076:00 returned 2500 (0x9C4), expected 3000 (0xBB8)"
    );
}

#[test]
fn sdo_timeout_when_a_drive_does_not_answer() {
    let mut bus = bus();
    bus.set_rule(0x582, FaultRule::Drop);
    let n_cycles = bus
        .run_until(200, &[0.0, 0.0], |s| s.fault.is_some())
        .unwrap();
    // Default SDO timeout 100 ms at 1 ms per cycle.
    assert!((100..=103).contains(&n_cycles), "{n_cycles}");
    assert_eq!(
        axis_fault(&bus).to_string(),
        "node 2: SDO read 0x1000:00 timed out"
    );
}

#[test]
fn corrupt_tpdos_are_counted_malformed_then_missing() {
    let mut bus = operational_bus();
    bus.set_rule(
        0x181,
        FaultRule::Corrupt {
            xor_mask: [0; 8],
            len: Some(6),
        },
    );
    let malformed_before = bus.master.malformed_frames();
    bus.run_until(3, &[0.0, 0.0], |s| s.fault.is_some())
        .unwrap();
    assert_eq!(bus.master.malformed_frames(), malformed_before + 2);
    assert_eq!(
        axis_fault(&bus).fault,
        AxisFault::TpdoMissing { missed_cycles: 2 }
    );
    assert_eq!(axis_fault(&bus).node, node(1));
}

#[test]
fn late_tpdos_count_as_missing() {
    let mut bus = operational_bus();
    bus.set_rule(0x182, FaultRule::Delay { cycles: 1 });
    let status = bus.run_cycle(&[0.0, 0.0]);
    assert_eq!(status.n_stale_axes, 1);
    assert_eq!(status.fault, None);
    bus.run_cycle(&[0.0, 0.0]);
    assert_eq!(axis_fault(&bus).node, node(2));
    assert!(bus.stats().n_delayed >= 2);
}

#[test]
fn heartbeat_loss_faults_after_the_timeout() {
    let mut bus = operational_bus();
    bus.set_rule(0x701, FaultRule::Drop);
    let n_cycles = bus
        .run_until(500, &[0.0, 0.0], |s| s.fault.is_some())
        .unwrap();
    // Producer 100 ms, consumer timeout 300 ms: the last heartbeat seen was at most
    // 100 ms before the rule.
    assert!((200..=302).contains(&n_cycles), "{n_cycles}");
    assert_eq!(axis_fault(&bus).to_string(), "node 1: heartbeat timeout");
}

#[test]
fn nan_torque_is_never_encoded() {
    let mut bus = operational_bus();
    bus.clear_log();
    bus.run_cycle(&[f64::NAN, 1.0]);
    assert_eq!(
        axis_fault(&bus).to_string(),
        "node 1: torque command is NaN or infinite"
    );
    let rpdos: Vec<String> = bus
        .log()
        .iter()
        .filter(|(_, sender, f)| *sender == Sender::Master && matches!(f.id(), 0x201 | 0x202))
        .map(|(_, _, f)| f.to_string())
        .collect();
    assert_eq!(rpdos, ["201#02000000", "202#02000000"]);
    let decoded = CstRpdo1::decode(&master_frames(&bus, 0x202)[0]).unwrap().1;
    assert_eq!(decoded.target_torque_permille, 0);
}

#[test]
fn wrong_torque_count_stops_the_master() {
    let mut bus = operational_bus();
    bus.run_cycle(&[1.0]);
    assert_eq!(
        bus.master.fault(),
        Some(MasterFault::TorqueCount {
            expected: 2,
            got: 1
        })
    );
    assert_eq!(
        bus.master.fault().unwrap().to_string(),
        "1 torque commands for 2 axes"
    );
}

#[test]
fn request_stop_then_shutdown_disables_the_drives() {
    let mut bus = operational_bus();
    bus.master.request_stop();
    bus.run_cycle(&[0.0, 0.0]);
    bus.run_cycle(&[0.0, 0.0]);
    assert_eq!(bus.master.fault(), None);
    assert!(
        bus.drives
            .iter()
            .all(|d| d.drive_state() == DriveState::QuickStopActive)
    );
    bus.clear_log();
    let status = bus.shutdown();
    assert_eq!(status.phase, MasterPhase::Disabled);
    let frames: Vec<String> = bus
        .log()
        .iter()
        .filter(|(_, sender, _)| *sender == Sender::Master)
        .map(|(_, _, f)| f.to_string())
        .collect();
    assert_eq!(
        frames,
        [
            "201#00000000",
            "202#00000000",
            "080#",
            "000#8001",
            "000#8002"
        ]
    );
    for drive in &bus.drives {
        assert_eq!(drive.drive_state(), DriveState::SwitchOnDisabled);
        assert_eq!(drive.nmt_state(), EmulatorNmt::PreOperational);
    }
}

#[test]
fn a_drive_booting_in_fault_is_reset_during_enable() {
    let mut bus = bus();
    bus.inject_drive_fault(1, 0x3210);
    let n_cycles = bus.run_until(100, &[0.0, 0.0], |s| {
        s.phase == MasterPhase::Operational || s.fault.is_some()
    });
    assert!(n_cycles.is_some());
    assert_eq!(bus.master.fault(), None);
    assert_eq!(bus.drives[1].drive_state(), DriveState::OperationEnabled);
    let controlwords: Vec<String> = master_frames(&bus, 0x202)
        .iter()
        .take(3)
        .map(|f| f.to_string())
        .collect();
    assert_eq!(
        controlwords,
        ["202#80000000", "202#06000000", "202#07000000"]
    );
}

#[test]
fn drive_watchdog_stops_torque_when_the_master_goes_quiet() {
    let mut bus = operational_bus();
    bus.run_cycle(&[10.0, 10.0]);
    bus.run_cycle(&[10.0, 10.0]);
    assert!(bus.drives[0].applied_torque_nm() > 9.0);
    // The master stops: only drive ticks from now on.
    let mut now_ns = bus.now_ns();
    let mut out = tdcim_can::FrameBuffer::<8>::new();
    for _ in 0..25 {
        now_ns += CYCLE_NS;
        out.clear();
        bus.drives[0].tick(now_ns, &mut out).unwrap();
    }
    assert_eq!(bus.drives[0].drive_state(), DriveState::QuickStopActive);
    assert_eq!(bus.drives[0].applied_torque_nm(), 0.0);
}
