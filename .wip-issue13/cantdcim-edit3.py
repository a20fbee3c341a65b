R='/work/wt/cantdcim/'
p=R+'daemon/tests/can_socketpair.rs'
s=open(p).read()
start=s.index('/// What one circle run over CAN gave.')
s=s[:start]+r'''/// What one circle run over CAN gave, with the offline prediction of the same chain.
struct CircleRun {
    max_error_rad: [f64; 2],
    offline_max_error_rad: [f64; 2],
}

/// The scenario whose plant, drive chain and circle the drives play: `paper-scara-can.toml`
/// at `rate_hz` and with the drives' encoder and rated torque of `drive`.
fn can_scenario(rate_hz: u64, drive: Option<(u32, u32)>) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper-scara-can.toml");
    let mut scenario = Scenario::load(&path).unwrap();
    scenario.period = tdcim_control::Nanos(1_000_000_000 / rate_hz);
    if let (Some(spec), Some((counts_per_motor_rev, rated_torque_mnm))) =
        (scenario.drive.as_mut(), drive)
    {
        spec.counts_per_motor_rev = counts_per_motor_rev;
        spec.rated_torque_mnm = rated_torque_mnm;
    }
    scenario
}

/// The whole SCARA circle (the scenario's 4.5 s) through the RT loop over CAN with the
/// shipped `daemon/config/paper-scara-can.toml`, against the emulated drives of
/// `tdcim-plant-sim` (the scenario's SCARA plant, friction and drive chain) in their own
/// thread, lockstep on the SYNC clock (deterministic on a loaded machine); and the offline
/// run of the same scenario (`tdcim-plant-sim compare`'s prediction).
fn circle_over_can(
    kind: tdcim_control::ControllerKind,
    scenario: Scenario,
    tweak: &dyn Fn(&mut tdcim_control::ControllerConfig),
) -> CircleRun {
    let rate_hz = Nanos::PER_SECOND / scenario.period.0;
    let loop_period_ns: u64 = scenario.period.0;
    let config_path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("config/paper-scara-can.toml");
    let mut daemon_config = DaemonConfig::load(&config_path).unwrap();
    daemon_config.cycle.rate_hz = rate_hz as u32;
    daemon_config.controller.kind = kind;
    let drive = scenario.drive.unwrap();
    for axis in &mut daemon_config.backend.axes {
        axis.counts_per_rev = drive.counts_per_motor_rev;
        axis.rated_torque_mnm = drive.rated_torque_mnm;
    }
    let mut settings = CanSettings::from_config(&daemon_config).unwrap();
    // Lockstep: the loop waits for the answer, so the receive window only bounds a stall (a
    // loaded machine can take milliseconds to schedule the drive thread).
    settings.receive_window_ns = 500_000_000;
    settings.master.heartbeat_timeout_ns = 0;
    // Bring-up is paced by the wall clock: generous SDO and enable bounds so that a loaded
    // machine (the drive thread not scheduled for a while) fails nothing.
    settings.master.sdo_timeout_ns = 2_000_000_000;
    settings.master.enable_timeout_ns = 20_000_000_000;
    let trajectory_path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper-scara-can.toml");
    let trajectory = ScenarioTrajectory::load(&trajectory_path).unwrap();
    // The scenario's gains for `kind` (TDC has its own Mbar); for TDCIM exactly the shipped
    // configuration's controller.
    let mut controller = trajectory.controller_config(kind);
    controller.nominal_period = Nanos(loop_period_ns);
    controller.max_dt = Nanos(loop_period_ns * 50);
    if kind == ControllerKind::Tdcim {
        assert_eq!(controller, daemon_config.controller_config());
    }
    tweak(&mut controller);
    let (master_side, drive_side) = pair();
    let (mut monitor, reporter) = monitor_channel();
    let mut backend = CanBackend::from_socket(master_side, &settings, Some(reporter)).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let drive_thread = {
        let stop = Arc::clone(&stop);
        let scenario = scenario.clone();
        std::thread::spawn(move || {
            let mut config = CanDrivesConfig::for_scenario(&scenario).unwrap();
            // The drive watchdog runs on the wall clock: off, the loop is lockstep.
            config.watchdog_timeout_ns = 0;
            let nodes = [node(1), node(2)];
            let mut drives = CanDrives::new(&scenario, &nodes, config).unwrap();
            let mut link = SocketLink::from_socket(drive_side).unwrap();
            drives
                .run(&mut link, Duration::from_millis(1), &mut |_| {
                    stop.load(Ordering::Relaxed)
                })
                .unwrap();
            drives
        })
    };
    let cancel = AtomicBool::new(false);
    backend
        .bring_up(loop_period_ns, Duration::from_secs(60), &cancel)
        .unwrap();
    assert_eq!(backend.master().phase(), MasterPhase::Operational);

    let n_cycles = scenario.n_cycles();
    let (rt_ends, mut gateway_ends, _events, active) = ring::build(8192);
    let status = Arc::new(SharedStatus::new());
    let initial = Box::new(ReferenceSlot {
        trajectory_id: 1,
        n_points: 0,
        reference: Reference::Scenario(trajectory.trajectory),
        handover: Handover::Start,
    });
    let loop_settings = LoopSettings {
        period_ns: loop_period_ns,
        lockstep: true,
        sensor_deadline_ns: loop_period_ns / 2,
        lockstep_timeout_ns: 1_000_000_000,
        sensor_timeout_cycles: 10,
        n_joints: 2,
        stop_time_s: 0.5,
    };
    let mut rt_loop = RtLoop::new(
        loop_settings,
        controller,
        backend,
        rt_ends,
        Arc::clone(&status),
        active,
        Some(initial),
        true,
    )
    .unwrap();
    let mut max_error_rad = [0.0f64; 2];
    let mut n_records = 0u64;
    let mut drain = |max_error_rad: &mut [f64; 2], n_records: &mut u64| {
        while let Ok(record) = gateway_ends.telemetry.pop() {
            if record.frame.state == State::Running.as_u32() && *n_records < n_cycles {
                *n_records += 1;
                for joint_idx in 0..2 {
                    max_error_rad[joint_idx] =
                        max_error_rad[joint_idx].max(record.frame.e_rad[joint_idx].abs());
                }
            }
        }
    };
    let mut cycles_run = 0;
    while cycles_run < n_cycles + 50 {
        rt_loop.run_cycles(1000.min(n_cycles + 50 - cycles_run));
        cycles_run += 1000.min(n_cycles + 50 - cycles_run);
        drain(&mut max_error_rad, &mut n_records);
    }
    let state = rt_loop.state();
    let fault = monitor.pop_fault();
    // Shutdown: controlled stop, torque off, drives disabled.
    status.shutdown.store(true, Ordering::Relaxed);
    rt_loop.run_cycles(rate_hz * 2);
    assert!(rt_loop.ended());
    std::thread::sleep(Duration::from_millis(20));
    stop.store(true, Ordering::Relaxed);
    let drives = drive_thread.join().unwrap();
    let counters = monitor.status.counters();
    let offline = offline::run(&scenario, kind, None, &mut |_| {}).unwrap();
    let offline_max_error_rad = [
        offline.joints[0].max_error_rad,
        offline.joints[1].max_error_rad,
    ];
    println!(
        "circle over CAN, {} at {rate_hz} Hz, drive {} counts/motor rev, {} mNm rated: \
         {n_records} running cycles, max |e| {:.3e} / {:.3e} rad (offline chain {:.3e} / \
         {:.3e}), {} sensor misses, counters: {counters}",
        kind.name(),
        drive.counts_per_motor_rev,
        drive.rated_torque_mnm,
        max_error_rad[0],
        max_error_rad[1],
        offline_max_error_rad[0],
        offline_max_error_rad[1],
        rt_loop.totals().sensor_misses
    );
    assert_eq!(state, State::Running, "fault: {fault:?}");
    assert!(fault.is_none(), "{fault:?}");
    assert_eq!(n_records, n_cycles, "running cycles");
    for drive in drives.drives() {
        assert_eq!(drive.drive_state(), DriveState::SwitchOnDisabled);
        assert_eq!(drive.nmt_state(), EmulatorNmt::PreOperational);
    }
    CircleRun {
        max_error_rad,
        offline_max_error_rad,
    }
}

#[test]
fn tdcim_tracks_the_scara_circle_over_can_at_half_tdc_s_error_as_predicted_offline() {
    let tdcim = circle_over_can(ControllerKind::Tdcim, can_scenario(1000, None), &|_| {});
    let tdc = circle_over_can(ControllerKind::Tdc, can_scenario(1000, None), &|_| {});
    for joint_idx in 0..2 {
        let (tdcim_rad, tdc_rad) = (tdcim.max_error_rad[joint_idx], tdc.max_error_rad[joint_idx]);
        assert!(
            tdcim_rad <= 0.5 * tdc_rad,
            "joint {joint_idx}: TDCIM {tdcim_rad:.3e} rad against TDC {tdc_rad:.3e}"
        );
        for (name, run) in [("TDCIM", &tdcim), ("TDC", &tdc)] {
            let ratio = run.max_error_rad[joint_idx] / run.offline_max_error_rad[joint_idx];
            assert!(
                (1.0 / 1.5..=1.5).contains(&ratio),
                "joint {joint_idx}: {name} over CAN {:.3e} rad, offline {:.3e}: ratio {ratio:.2}",
                run.max_error_rad[joint_idx],
                run.offline_max_error_rad[joint_idx]
            );
        }
    }
}

#[test]
fn tdcim_unaware_of_the_actuation_delay_diverges_over_can() {
    // The issue-13 reproduction, kept as a regression: without pairing the estimate with the
    // torque that produced the measured acceleration, TDCIM oscillates over CAN.
    let run = circle_over_can(ControllerKind::Tdcim, can_scenario(1000, None), &|config| {
        config.actuation_delay_cycles = 0
    });
    let worst_rad = run.max_error_rad[0].max(run.max_error_rad[1]);
    assert!(worst_rad > 1e-2, "max |e| {worst_rad:.3e} rad");
}

#[test]
#[ignore = "the docs/can.md sweep: cargo test --release -p tdcimd --test can_socketpair sweep -- --ignored --nocapture"]
fn sweep_encoder_torque_resolution_and_rate() {
    println!("| motor encoder | torque step | rate | TDC max (CAN / offline) | TDCIM max (CAN / offline) |");
    println!("|---|---|---|---|---|");
    // 0.1 per mille of 3000 mNm is 1 per mille of 300 mNm (the wire carries whole per mille).
    for (bits, counts) in [(12, 4096u32), (17, 131_072), (20, 1_048_576)] {
        for (step, rated_mnm) in [("1 ‰", 3000u32), ("0.1 ‰", 300)] {
            for rate_hz in [250u64, 1000] {
                let mut cells = Vec::new();
                for kind in [ControllerKind::Tdc, ControllerKind::Tdcim] {
                    let run = circle_over_can(
                        kind,
                        can_scenario(rate_hz, Some((counts, rated_mnm))),
                        &|_| {},
                    );
                    cells.push(format!(
                        "{:.4}° / {:.4}°, {:.4}° / {:.4}°",
                        run.max_error_rad[0].to_degrees(),
                        run.offline_max_error_rad[0].to_degrees(),
                        run.max_error_rad[1].to_degrees(),
                        run.offline_max_error_rad[1].to_degrees(),
                    ));
                }
                println!(
                    "| {bits} bit × 10 | {step} | {rate_hz} Hz | {} | {} |",
                    cells[0], cells[1]
                );
            }
        }
    }
}
'''
s=s.replace('''use tdcimd::scenario::ScenarioTrajectory;''','''use tdcim_control::{ControllerKind, Nanos};
use tdcim_plant_sim::can_drives::{CanDrives, CanDrivesConfig, SocketLink};
use tdcim_plant_sim::offline;
use tdcim_plant_sim::scenario::Scenario;
use tdcimd::config::DaemonConfig;
use tdcimd::scenario::ScenarioTrajectory;''')
s=s.replace('''//! Unix socketpair wrapped as socketcan sockets (no kernel CAN): power-on to Operation
//! enabled, the SCARA circle tracked through the real RT loop,''','''//! Unix socketpair wrapped as socketcan sockets (no kernel CAN): power-on to Operation
//! enabled, the SCARA circle tracked with TDCIM through the real RT loop against
//! `tdcim-plant-sim`'s drives (TDCIM at most half TDC's error, within 1.5x of the offline
//! prediction of the same drive chain),''')
open(p,'w').write(s)
p=R+'daemon/Cargo.toml'
s=open(p).read()
s=s.replace('''[lints]
workspace = true
''','''[dev-dependencies]
# The socketpair CAN tests play the drives with the simulator's emulated CiA 402 drives and
# compare with its offline run of the same drive chain (tests only: tdcimd itself never
# links the simulator).
tdcim-plant-sim = { path = "../plant-sim" }

[lints]
workspace = true
''',1)
open(p,'w').write(s)
