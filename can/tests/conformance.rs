//! Standard conformance of both sides on the in-process bus, with the exact frames: the
//! master reads the identity `0x1018` and the device name `0x1008` (segmented upload with
//! its toggle bit), refuses a drive whose identity differs from the pinned one, and waits
//! for the first TPDOs of a drive that reports Operational at once but produces PDOs only
//! some cycles later (CiA 301 promises nothing sooner).

#![allow(clippy::unwrap_used)]

use tdcim_can::cia402::DriveState;
use tdcim_can::emulator::{
    DriveEmulator, DriveEmulatorConfig, EMULATOR_DEVICE_NAME, EMULATOR_PRODUCT_CODE,
    EMULATOR_REVISION, EMULATOR_VENDOR_ID, EmulatorIdentity, EmulatorNmt,
};
use tdcim_can::master::{
    AxisConfig, AxisFault, DriveIdentity, IdentityPin, Master, MasterConfig, MasterFault,
    MasterPhase, NodeFault, bring_up_plan,
};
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

fn axes() -> Vec<AxisConfig> {
    NODES
        .iter()
        .map(|&n| AxisConfig {
            node: node(n),
            scaling: scaling(),
        })
        .collect()
}

fn bus_with(master_config: MasterConfig, setup: impl Fn(&mut DriveEmulator)) -> InProcessBus {
    let master = Master::new(master_config, &axes()).unwrap();
    let drives = NODES
        .iter()
        .map(|&n| {
            let mut drive = DriveEmulator::new(DriveEmulatorConfig {
                node: node(n),
                scaling: scaling(),
                watchdog_timeout_ns: 50 * CYCLE_NS,
            });
            setup(&mut drive);
            drive
        })
        .collect();
    let mut bus = InProcessBus::new(master, drives, CYCLE_NS);
    bus.power_on_drives();
    bus
}

fn run_to_operational(bus: &mut InProcessBus, max_cycles: u64) -> u64 {
    let n_cycles = bus.run_until(max_cycles, &[0.0, 0.0], |s| {
        s.phase == MasterPhase::Operational || s.fault.is_some()
    });
    assert_eq!(bus.master.fault(), None, "{:?}", bus.master.status());
    assert_eq!(bus.master.phase(), MasterPhase::Operational);
    n_cycles.unwrap()
}

/// The SDO frames between the master and node 1, in bus order.
fn sdo_frames_of_node1(bus: &InProcessBus) -> Vec<String> {
    bus.log()
        .iter()
        .filter(|(_, _, frame)| matches!(frame.id(), 0x581 | 0x601))
        .map(|(_, _, frame)| frame.to_string())
        .collect()
}

fn axis_fault(bus: &InProcessBus) -> NodeFault {
    match bus.master.fault() {
        Some(MasterFault::Axis(fault)) => fault,
        other => panic!("expected an axis fault, got {other:?}"),
    }
}

#[test]
fn identity_and_device_name_are_read_at_bring_up_with_exact_frames() {
    let mut bus = bus_with(MasterConfig::new(CYCLE_NS), |_| {});
    run_to_operational(&mut bus, 200);
    let frames = sdo_frames_of_node1(&bus);
    // 0x1000 first, then the identity (expedited U32 reads), then the device name.
    assert_eq!(
        frames[..16],
        [
            "601#4000100000000000",
            "581#4300100092010200",
            "601#4018100100000000",
            "581#431810010000C17D",
            "601#4018100200000000",
            "581#4318100202040000",
            "601#4018100300000000",
            "581#4318100300000100",
            // Segmented upload: initiate (0x41, 28 bytes), then 4 segments with the toggle
            // bit alternating 0, 1, 0, 1; the last has c = 1.
            "601#4008100000000000",
            "581#410810001C000000",
            "601#6000000000000000",
            "581#00746463696D2065",
            "601#7000000000000000",
            "581#106D756C61746564",
            "601#6000000000000000",
            "581#0020436941203430",
        ]
    );
    assert_eq!(
        frames[16..18],
        ["601#7000000000000000", "581#1132206472697665"]
    );
    // Next comes the heartbeat write: the name transfer is over.
    assert_eq!(frames[18], "601#2B17100064000000");
    for axis_idx in 0..2 {
        assert_eq!(
            bus.master.identity(axis_idx),
            Some(DriveIdentity {
                vendor_id: Some(EMULATOR_VENDOR_ID),
                product_code: Some(EMULATOR_PRODUCT_CODE),
                revision: Some(EMULATOR_REVISION),
            })
        );
        assert_eq!(
            bus.master.device_name(axis_idx),
            Some(EMULATOR_DEVICE_NAME.as_bytes())
        );
    }
    assert_eq!(
        bus.master.identity(0).unwrap().to_string(),
        "vendor 0x7DC10000, product 0x00000402, revision 0x00010000"
    );
}

#[test]
fn matching_pins_come_up() {
    let mut config = MasterConfig::new(CYCLE_NS);
    config.identity_pins[0] = Some(IdentityPin {
        vendor_id: Some(EMULATOR_VENDOR_ID),
        product_code: Some(EMULATOR_PRODUCT_CODE),
        revision: Some(EMULATOR_REVISION),
    });
    config.identity_pins[1] = Some(IdentityPin {
        product_code: Some(EMULATOR_PRODUCT_CODE),
        ..IdentityPin::default()
    });
    let mut bus = bus_with(config, |_| {});
    run_to_operational(&mut bus, 200);
}

#[test]
fn wrong_pinned_identity_fails_bring_up_naming_node_object_expected_and_got() {
    let mut config = MasterConfig::new(CYCLE_NS);
    config.identity_pins[1] = Some(IdentityPin {
        vendor_id: Some(EMULATOR_VENDOR_ID),
        revision: Some(0x0002_0000),
        ..IdentityPin::default()
    });
    let mut bus = bus_with(config, |_| {});
    let n_cycles = bus.run_until(200, &[0.0, 0.0], |s| s.fault.is_some());
    assert!(n_cycles.is_some(), "{:?}", bus.master.status());
    let fault = axis_fault(&bus);
    assert_eq!(
        fault.fault,
        AxisFault::IdentityMismatch {
            address: ObjectAddress::new(0x1018, 3),
            expected: 0x0002_0000,
            actual: Some(EMULATOR_REVISION),
        }
    );
    assert_eq!(
        fault.to_string(),
        "node 2: identity 0x1018:03 (revision number) is 0x00010000, expected 0x00020000 (pinned)"
    );
    assert_eq!(bus.master.phase(), MasterPhase::Stopped);
    // Nobody was started: no NMT start frame went out.
    assert!(
        !bus.log()
            .iter()
            .any(|(_, sender, f)| *sender == Sender::Master && f.id() == 0 && f.payload()[0] == 1)
    );
    for drive in &bus.drives {
        assert_eq!(drive.nmt_state(), EmulatorNmt::PreOperational);
    }

    // A drive with another product code fails on the product code.
    let mut config = MasterConfig::new(CYCLE_NS);
    config.identity_pins[0] = Some(IdentityPin {
        product_code: Some(EMULATOR_PRODUCT_CODE),
        ..IdentityPin::default()
    });
    let mut bus = bus_with(config, |drive| {
        drive.set_identity(EmulatorIdentity {
            product_code: 0x0000_0403,
            ..drive.identity()
        })
    });
    bus.run_until(200, &[0.0, 0.0], |s| s.fault.is_some());
    assert_eq!(
        axis_fault(&bus).to_string(),
        "node 1: identity 0x1018:02 (product code) is 0x00000403, expected 0x00000402 (pinned)"
    );
}

#[test]
fn a_pin_past_the_configured_axes_is_refused() {
    let mut config = MasterConfig::new(CYCLE_NS);
    config.identity_pins[2] = Some(IdentityPin::default());
    let error = Master::new(config, &axes()).unwrap_err();
    assert_eq!(
        error.to_string(),
        "identity pin for axis 2, which is not configured"
    );
}

/// Drives that report Operational in a heartbeat at the NMT start and produce their first
/// TPDO only at the `delay`-th SYNC after it.
fn late_tpdo_bus(config: MasterConfig, delay_syncs: u32) -> InProcessBus {
    bus_with(config, |drive| drive.set_start_behaviour(true, delay_syncs))
}

#[test]
fn drive_operational_at_once_with_first_tpdo_cycles_later_comes_up() {
    const DELAY_SYNCS: u32 = 20;
    let mut bus = late_tpdo_bus(MasterConfig::new(CYCLE_NS), DELAY_SYNCS);
    run_to_operational(&mut bus, 300);
    // The drives did report Operational at once: a 0x705-style heartbeat right after the
    // NMT start, long before their first TPDO.
    let log = bus.log();
    let start_idx = log
        .iter()
        .position(|(_, _, f)| f.id() == 0 && f.payload() == [0x01, 0x01])
        .unwrap();
    let heartbeat_idx = log
        .iter()
        .position(|(_, _, f)| f.to_string() == "701#05")
        .unwrap();
    let first_tpdo_idx = log.iter().position(|(_, _, f)| f.id() == 0x181).unwrap();
    assert!(start_idx < heartbeat_idx && heartbeat_idx < first_tpdo_idx);
    let (start_cycle, tpdo_cycle) = (log[start_idx].0, log[first_tpdo_idx].0);
    assert_eq!(tpdo_cycle - start_cycle, u64::from(DELAY_SYNCS));
    for drive in &bus.drives {
        assert_eq!(drive.drive_state(), DriveState::OperationEnabled);
    }
}

#[test]
fn first_tpdo_window_bounds_the_wait() {
    // The same drives with a window shorter than their silence: a named fault, not a hang.
    let mut config = MasterConfig::new(CYCLE_NS);
    config.first_tpdo_window_ns = 10 * CYCLE_NS;
    let mut bus = late_tpdo_bus(config, 20);
    let n_cycles = bus.run_until(300, &[0.0, 0.0], |s| s.fault.is_some());
    assert!(n_cycles.is_some(), "{:?}", bus.master.status());
    assert_eq!(
        axis_fault(&bus).to_string(),
        "node 1: no TPDO within 10 ms after NMT start"
    );
    // Once a node's TPDOs flow, a miss counts again at once (miss limit 2).
    let mut bus = late_tpdo_bus(MasterConfig::new(CYCLE_NS), 3);
    run_to_operational(&mut bus, 300);
    bus.set_rule(0x182, FaultRule::Drop);
    bus.run_cycle(&[0.0, 0.0]);
    bus.run_cycle(&[0.0, 0.0]);
    assert_eq!(
        axis_fault(&bus).fault,
        AxisFault::TpdoMissing { missed_cycles: 2 }
    );
}

#[test]
fn wrong_toggle_bit_in_a_segment_fails_the_upload() {
    let mut bus = bus_with(MasterConfig::new(CYCLE_NS), |_| {});
    let plan = bring_up_plan(&MasterConfig::new(CYCLE_NS), &axes()[0]);
    let name_idx = plan
        .steps()
        .iter()
        .position(|step| step.address() == ObjectAddress::new(0x1008, 0))
        .unwrap();
    for _ in 0..30 {
        if bus.master.bring_up_progress(0).unwrap().0 == name_idx {
            break;
        }
        bus.run_cycle(&[0.0, 0.0]);
    }
    // This cycle sends the initiate and gets 0x41; from now on flip the toggle bit of
    // node 1's answers.
    bus.run_cycle(&[0.0, 0.0]);
    let initiate = CanFrame::new(0x581, &[0x41, 0x08, 0x10, 0, 28, 0, 0, 0]).unwrap();
    assert!(bus.log().iter().any(|(_, _, frame)| *frame == initiate));
    bus.set_rule(
        0x581,
        FaultRule::Corrupt {
            xor_mask: [0x10, 0, 0, 0, 0, 0, 0, 0],
            len: None,
        },
    );
    bus.run_cycle(&[0.0, 0.0]);
    assert_eq!(
        axis_fault(&bus).to_string(),
        "node 1: SDO segmented read 0x1008:00 failed: 0x05030000 toggle bit not alternated"
    );
}
