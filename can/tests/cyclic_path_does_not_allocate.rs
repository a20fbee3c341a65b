//! Checks the architecture invariant that the master's and the emulator's cyclic
//! functions do not allocate: a counting global allocator (per thread, so parallel
//! tests do not interfere) must see zero allocations over 2000 operational cycles.

#![allow(clippy::unwrap_used)]

use tdcim_alloc_count::{CountingAllocator, Counts, measure};
use tdcim_can::emulator::{DriveEmulator, DriveEmulatorConfig};
use tdcim_can::master::{AxisConfig, Master, MasterConfig, MasterPhase};
use tdcim_can::scaling::AxisScaling;
use tdcim_can::{FrameBuffer, NodeId};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

const CYCLE_NS: u64 = 1_000_000;

#[test]
fn operational_cycles_do_not_allocate() {
    let scaling = AxisScaling::new(4096, 10.0, 3000).unwrap();
    let nodes = [NodeId::new(1).unwrap(), NodeId::new(2).unwrap()];
    let axes = nodes.map(|node| AxisConfig { node, scaling });
    let mut config = MasterConfig::new(CYCLE_NS);
    config.velocity_tpdo = true;
    let mut master = Master::new(config, &axes).unwrap();
    let mut drives = nodes.map(|node| {
        DriveEmulator::new(DriveEmulatorConfig {
            node,
            scaling,
            watchdog_timeout_ns: 10 * CYCLE_NS,
        })
    });
    let mut to_drives = FrameBuffer::<32>::new();
    let mut to_master = FrameBuffer::<32>::new();
    for drive in &mut drives {
        drive.power_on(0, &mut to_master).unwrap();
    }

    // One cycle of the daemon's loop, with the drives answering in-line.
    let mut run_cycle =
        |now_ns: u64, torques_nm: &[f64], master: &mut Master, drives: &mut [DriveEmulator; 2]| {
            to_drives.clear();
            to_master.clear();
            for drive in drives.iter_mut() {
                drive.tick(now_ns, &mut to_master).unwrap();
            }
            master.begin_cycle(now_ns, &mut to_drives).unwrap();
            for frame in to_drives.as_slice() {
                for drive in drives.iter_mut() {
                    drive.handle_frame(frame, now_ns, &mut to_master).unwrap();
                }
            }
            for frame in to_master.as_slice() {
                master.handle_frame(frame, now_ns);
            }
            master.collect_feedback(now_ns);
            to_drives.clear();
            master
                .send_commands(now_ns, torques_nm, &mut to_drives)
                .unwrap();
            to_master.clear();
            for frame in to_drives.as_slice() {
                for drive in drives.iter_mut() {
                    drive.handle_frame(frame, now_ns, &mut to_master).unwrap();
                }
            }
            master.phase()
        };

    let mut now_ns = 0;
    let mut phase = MasterPhase::Idle;
    for _ in 0..100 {
        phase = run_cycle(now_ns, &[0.0, 0.0], &mut master, &mut drives);
        now_ns += CYCLE_NS;
        if phase == MasterPhase::Operational {
            break;
        }
    }
    assert_eq!(phase, MasterPhase::Operational);

    let ((), counts) = measure(|| {
        for cycle_idx in 0..2000u32 {
            let torque_nm = f64::from(cycle_idx % 100) * 0.1;
            for (drive_idx, drive) in drives.iter_mut().enumerate() {
                drive
                    .set_physical_state(
                        f64::from(cycle_idx) * 1e-3,
                        1.0,
                        torque_nm * drive_idx as f64,
                    )
                    .unwrap();
            }
            phase = run_cycle(now_ns, &[torque_nm, -torque_nm], &mut master, &mut drives);
            now_ns += CYCLE_NS;
        }
    });
    assert_eq!(phase, MasterPhase::Operational, "{:?}", master.fault());
    assert_eq!(counts, Counts::ZERO);
    assert!(master.feedback().iter().all(|f| f.fresh));
    // The counter works: a heap allocation on this thread is seen.
    let (boxed, counts) = measure(|| std::hint::black_box(Box::new(7u64)));
    assert_eq!(*boxed, 7);
    assert_eq!(counts.allocations, 1);
}
