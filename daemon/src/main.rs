//! `tdcimd`: the command line and the supervisor thread — signals (signalfd), sd_notify
//! (READY, WATCHDOG fed by loop health, STOPPING), stale iceoryx2 cleanup, and logging of the
//! events the RT thread queues. The work itself lives in the `tdcimd` library.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::{Parser, Subcommand};
use iceoryx2::prelude::*;
use tdcim_control::ControllerKind;
use tdcim_shm_types::{fault_name, state_name};
use tdcimd::config::{DEFAULT_CONFIG_PATH, DaemonConfig};
use tdcimd::csv_output::CsvOutput;
use tdcimd::gateway::{self, GatewaySettings};
use tdcimd::recorder::RecorderSettings;
use tdcimd::ring::{self, Event, Reference, ReferenceSlot, SharedStatus};
use tdcimd::rt_loop::{LoopHistograms, LoopTotals, RtLoop};
use tdcimd::scenario::ScenarioTrajectory;
use tdcimd::upload::{Upload, UploadLimits};
use tracing::{error, info, warn};

#[derive(Parser)]
#[command(
    name = "tdcimd",
    version,
    about = "Real-time TDCIM daemon: runs the control loop against a plant over iceoryx2",
    args_conflicts_with_subcommands = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    /// Configuration file.
    #[arg(long, default_value = DEFAULT_CONFIG_PATH)]
    config: PathBuf,
    /// Lockstep with the plant's simulated clock: no sleeping, one period per command.
    #[arg(long)]
    lockstep: bool,
    /// Run the [trajectory] of this plant-sim scenario, with its [controller] gains.
    #[arg(long)]
    trajectory: Option<PathBuf>,
    /// Controller kind (overrides the config's controller.kind): tdc, tdcim or pd.
    #[arg(long, value_parser = parse_kind)]
    controller: Option<ControllerKind>,
    /// Service prefix (overrides backend.instance; also from $TDCIM_INSTANCE).
    #[arg(long, env = "TDCIM_INSTANCE")]
    instance: Option<String>,
    /// Write every telemetry record to this CSV file (from the gateway thread).
    #[arg(long)]
    telemetry_csv: Option<PathBuf>,
    /// With --trajectory: load it but wait for a Start request instead of starting at once.
    #[arg(long)]
    no_autostart: bool,
}

#[derive(Subcommand)]
enum Command {
    /// Print shell completions to stdout (e.g. `tdcimd completions bash >
    /// ~/.local/share/bash-completion/completions/tdcimd`; the Debian package installs them).
    Completions {
        /// bash, zsh, fish, elvish or powershell.
        shell: clap_complete::Shell,
    },
    /// Print the man page (roff) to stdout (the Debian package installs it).
    #[command(hide = true)]
    Man,
    /// Validate a configuration file and exit (0: valid).
    CheckConfig {
        /// The file.
        file: PathBuf,
    },
    /// Preflight of this machine for real-time control: kernel, rlimits, isolated CPUs, CPU
    /// governor, cpu_dma_latency, CAN interfaces, the systemd unit. Exit 0 when nothing fails.
    Doctor {
        /// Print the checks as JSON.
        #[arg(long)]
        json: bool,
        /// Also check this configuration's settings (CAN interface, CPU, priority).
        #[arg(long)]
        config: Option<PathBuf>,
    },
}

fn parse_kind(text: &str) -> Result<ControllerKind, String> {
    text.parse::<ControllerKind>()
        .map_err(|error| error.to_string())
}

fn main() {
    let cli = Cli::parse();
    // Colours only on a terminal: a log file or the journal gets plain text. Under systemd
    // (JOURNAL_STREAM set) the journal stamps each line, so the subscriber does not.
    let builder = tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        );
    if std::env::var_os("JOURNAL_STREAM").is_some() {
        builder.without_time().init();
    } else {
        builder.init();
    }
    // Before any other iceoryx2 call: join the tdcim domain (root path, prefix).
    if let Some(Command::Completions { .. } | Command::Man) = &cli.command {
        std::process::exit(print_shell_file(cli.command.as_ref()));
    }
    if let Err(error) = tdcim_shm_types::setup_domain() {
        eprintln!("tdcimd: error: {error}");
        std::process::exit(1);
    }
    match &cli.command {
        Some(Command::CheckConfig { file }) => {
            // A configuration that does not pass is rejected input: exit 2, said once.
            if let Err(error) = check_config(file) {
                eprintln!("tdcimd: error: {error:#}");
                std::process::exit(EXIT_REJECTED);
            }
        }
        Some(Command::Doctor { json, config }) => {
            std::process::exit(tdcimd::doctor::run(*json, config.as_deref()))
        }
        Some(Command::Completions { .. } | Command::Man) => {}
        None => {
            // Once, on stderr (the journal under systemd), whatever RUST_LOG filters.
            if let Err(error) = run_daemon(&cli) {
                eprintln!("tdcimd: error: {error:#}");
                std::process::exit(1);
            }
        }
    }
}

/// `completions` and `man`: writes them to stdout; the exit status.
fn print_shell_file(command: Option<&Command>) -> i32 {
    use clap::CommandFactory;
    let mut stdout = std::io::stdout();
    match command {
        Some(Command::Completions { shell }) => {
            clap_complete::generate(*shell, &mut Cli::command(), "tdcimd", &mut stdout);
            0
        }
        _ => match clap_mangen::Man::new(Cli::command()).render(&mut stdout) {
            Ok(()) => 0,
            Err(error) => {
                eprintln!("tdcimd: error: writing the man page: {error}");
                1
            }
        },
    }
}

/// Exit status of `check-config` for a file that does not pass (as the client's exit 2).
const EXIT_REJECTED: i32 = 2;

/// Logs the CAN backend's faults as they come and its counters every 2 s when they changed
/// (and always with `last`).
fn log_can(
    monitor: &mut tdcimd::can_backend::CanMonitor,
    logged: &mut (Instant, tdcimd::can_backend::CanCounters),
    last: bool,
) {
    while let Some(fault) = monitor.pop_fault() {
        error!("CAN fault: {fault}");
    }
    let counters = monitor.status.counters();
    if last || (logged.0.elapsed() >= Duration::from_secs(2) && counters != logged.1) {
        info!("CAN counters: {counters}");
        *logged = (Instant::now(), counters);
    }
}

fn check_config(path: &Path) -> anyhow::Result<()> {
    let config = DaemonConfig::load(path)?;
    if config.backend.kind == tdcimd::config::BackendKind::Can {
        let settings = config.can_settings().map_err(|(key, message)| {
            anyhow::anyhow!("{}: key `{key}`: {message}", path.display())
        })?;
        match settings.bus_load() {
            Ok(load) => println!(
                "CAN bus load on {} ({} axes, velocity TPDO {}), budget {:.0} %:\n{load}",
                settings.interface,
                settings.axes.len(),
                if settings.master.velocity_tpdo {
                    "on"
                } else {
                    "off"
                },
                tdcim_can::busload::DEFAULT_LOAD_BUDGET * 100.0
            ),
            Err(message) => anyhow::bail!("{}: {message}", path.display()),
        }
    }
    if let Some(note) = inertia_note(&config) {
        eprintln!("tdcimd: note: {note}");
    }
    println!(
        "{}: valid ({} joints: {}, {} Hz, controller {})",
        path.display(),
        config.n_joints(),
        config
            .joints
            .iter()
            .map(|joint| joint.name.as_str())
            .collect::<Vec<_>>()
            .join(", "),
        config.cycle.rate_hz,
        config.controller.kind.name()
    );
    Ok(())
}

/// What to say, once, when joints have no `inertia_kg_m2`.
fn inertia_note(config: &DaemonConfig) -> Option<String> {
    let unchecked = config.joints_without_inertia();
    (!unchecked.is_empty()).then(|| {
        let (joints, have) = if unchecked.len() == 1 {
            ("joint", "has")
        } else {
            ("joints", "have")
        };
        format!(
            "{joints} {} {have} no inertia_kg_m2: Mbar is not checked against the plant's \
             inertia (docs/safety.md)",
            unchecked.join(", ")
        )
    })
}

/// Takes the instance's lock, `<iceoryx2 root path>/tdcimd-<instance>.lock` (an exclusive
/// `flock`, released by the kernel however the process ends), and writes this pid into it; a
/// second tdcimd on the same instance is refused with the holder's pid.
fn lock_instance(instance: &str) -> anyhow::Result<nix::fcntl::Flock<std::fs::File>> {
    use nix::fcntl::{Flock, FlockArg};
    let root = PathBuf::from(Config::global_config().global.root_path().to_string());
    std::fs::create_dir_all(&root)
        .with_context(|| format!("cannot create the iceoryx2 root path {}", root.display()))?;
    let label = if instance.is_empty() {
        "default"
    } else {
        instance
    };
    let path = root.join(format!("tdcimd-{label}.lock"));
    let file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&path)
        .with_context(|| format!("cannot open the instance lock {}", path.display()))?;
    match Flock::lock(file, FlockArg::LockExclusiveNonblock) {
        Ok(lock) => {
            let mut file: &std::fs::File = &lock;
            file.set_len(0)
                .and_then(|()| writeln!(file, "{}", std::process::id()))
                .with_context(|| format!("cannot write the instance lock {}", path.display()))?;
            Ok(lock)
        }
        Err((mut file, nix::errno::Errno::EWOULDBLOCK)) => {
            let mut text = String::new();
            let _ = file.read_to_string(&mut text);
            let holder = match text.trim().parse::<u32>() {
                Ok(pid) => format!("pid {pid}"),
                Err(_) => "another process".to_string(),
            };
            anyhow::bail!(
                "instance `{label}` is taken by {holder} (it holds {}); stop that tdcimd or \
                 pass another --instance",
                path.display()
            )
        }
        Err((_, errno)) => anyhow::bail!("cannot lock {}: {errno}", path.display()),
    }
}

/// What the panic hook needs: the loop's status and how long a controlled stop may take.
static PANIC_STOP: OnceLock<(Arc<SharedStatus>, Duration)> = OnceLock::new();

/// A panic in a non-RT thread (gateway, recorder writer, supervisor) loses that thread's work,
/// and the process must not run on without it: so the hook first logs the thread and the
/// cause, asks the RT loop for its controlled stop and waits (bounded) until it has turned the
/// torque off. Then it aborts the process (non-zero), whatever the build's panic strategy: no
/// panic unwinds once the daemon's threads run. A panic in the RT thread cannot wait for
/// itself: logged, then the abort (the drives' watchdog takes the torque off).
fn install_panic_hook() {
    let default_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let thread = std::thread::current();
        let name = thread.name().unwrap_or("unnamed").to_string();
        match PANIC_STOP.get() {
            Some((status, wait))
                if name != "tdcimd-rt" && !status.loop_ended.load(Ordering::Acquire) =>
            {
                error!(
                    "thread {name} panicked ({info}): controlled stop, then torque off, then \
                     abort"
                );
                eprintln!("tdcimd: thread {name} panicked: stopping the motion, then abort");
                status.shutdown.store(true, Ordering::Relaxed);
                let deadline = Instant::now() + *wait;
                while !status.loop_ended.load(Ordering::Acquire) && Instant::now() < deadline {
                    std::thread::sleep(Duration::from_millis(5));
                }
                if status.loop_ended.load(Ordering::Acquire) {
                    error!("thread {name} panicked: the loop has stopped, torque off; aborting");
                } else {
                    error!(
                        "thread {name} panicked: the loop did not stop within {:.1} s; aborting",
                        wait.as_secs_f64()
                    );
                }
            }
            _ => error!("thread {name} panicked ({info}); aborting"),
        }
        default_hook(info);
        std::process::abort();
    }));
}

/// Removes the iceoryx2 resources of dead nodes (a crashed predecessor or plant).
fn cleanup_stale_nodes() {
    let mut n_removed = 0;
    let mut n_failed = 0;
    let result = Node::<ipc::Service>::list(Config::global_config(), |state| {
        if let NodeState::Dead(view) = state {
            match view.try_remove_stale_resources() {
                Ok(_) => n_removed += 1,
                Err(_) => n_failed += 1,
            }
        }
        CallbackProgression::Continue
    });
    if let Err(error) = result {
        warn!("listing iceoryx2 nodes failed: {error:?}");
    }
    if n_removed + n_failed > 0 {
        info!(
            "removed the stale resources of {n_removed} dead iceoryx2 node(s), {n_failed} failed"
        );
    }
}

fn log_event(event: &Event, recorder: Option<&RecorderSettings>) {
    match *event {
        Event::Transition { cycle, transition } => {
            if transition.to == tdcimd::supervisor::State::Fault {
                // A new fault (not an escalation within one) has a flight-recorder file.
                let file = match recorder {
                    Some(recorder) if transition.from != tdcimd::supervisor::State::Fault => {
                        format!(
                            "; flight recorder: {}",
                            recorder.fault_path(cycle, transition.fault_code).display()
                        )
                    }
                    _ => String::new(),
                };
                warn!(
                    cycle,
                    "state {:?} -> {:?}: {} (fault {}, torque {:?}){file}",
                    transition.from,
                    transition.to,
                    transition.reason,
                    fault_name(transition.fault_code),
                    transition.torque
                );
            } else {
                info!(
                    cycle,
                    "state {:?} -> {:?}: {:?}", transition.from, transition.to, transition.reason
                );
            }
        }
        Event::Rejected {
            cycle,
            request,
            state,
        } => warn!(cycle, "request {request:?} ignored in state {state:?}"),
        Event::ResetExpired {
            cycle,
            waited_cycles,
        } => warn!(
            cycle,
            "ResetFault rejected: no valid fresh sensor frame in {waited_cycles} cycles (is the \
             plant or drive sending?); still in fault, retry the reset"
        ),
        Event::Reconfigured { cycle } => info!(cycle, "controller parameters applied"),
        Event::ReferenceLoaded {
            cycle,
            trajectory_id,
        } => info!(cycle, "running trajectory {trajectory_id}"),
        Event::SensorMissStreak { cycle } => warn!(cycle, "sensor frame missed its deadline"),
        Event::LoopEnded { cycle } => info!(cycle, "loop ended: torque off"),
        Event::QueueStarted {
            cycle,
            trajectory_id,
        } => info!(cycle, "queued trajectory {trajectory_id} took over"),
        Event::Spliced {
            cycle,
            trajectory_id,
            at_t_s,
        } => info!(
            cycle,
            "trajectory {trajectory_id} spliced in at t = {at_t_s:.3} s"
        ),
        Event::HandoverDropped {
            cycle,
            trajectory_id,
        } => warn!(
            cycle,
            "trajectory {trajectory_id} dropped: its queue or splice no longer applies (the \
             motion it followed ended or changed, or the junction had passed); the running \
             motion is untouched"
        ),
        Event::StreamStarted { cycle } => info!(cycle, "setpoint stream started"),
        Event::StreamStarved { cycle, starved_s } => warn!(
            cycle,
            "setpoint stream starved ({:.0} ms without a setpoint to play): decelerating to hold",
            starved_s * 1e3
        ),
        Event::StreamOverflow { cycle } => warn!(
            cycle,
            "stream setpoint dropped: buffer full (the client runs too far ahead)"
        ),
    }
}

fn percentiles(name: &str, histogram: &hdrhistogram::Histogram<u64>) -> String {
    format!(
        "{name} p50 {:.1} us, p99 {:.1} us, p99.9 {:.1} us, max {:.1} us",
        histogram.value_at_quantile(0.5) as f64 / 1e3,
        histogram.value_at_quantile(0.99) as f64 / 1e3,
        histogram.value_at_quantile(0.999) as f64 / 1e3,
        histogram.max() as f64 / 1e3
    )
}

fn report(totals: &LoopTotals, histograms: &LoopHistograms) {
    info!(
        "{} cycles, {} overruns ({} periods skipped), {} sensor misses, {} telemetry drops",
        totals.cycles,
        totals.overruns,
        totals.skipped_periods,
        totals.sensor_misses,
        totals.telemetry_drops
    );
    info!(
        "{}",
        percentiles("wake-up latency", &histograms.wakeup_latency_ns)
    );
    info!("{}", percentiles("sensor wait", &histograms.sensor_wait_ns));
    info!("{}", percentiles("compute", &histograms.compute_ns));
    info!("{}", percentiles("send", &histograms.send_ns));
}

fn run_daemon(cli: &Cli) -> anyhow::Result<()> {
    // Block the termination signals in every thread (threads inherit the mask) and read them
    // from a signalfd in this supervisor thread.
    let mut termination = tdcim_signals::Termination::install()?;

    let mut config = DaemonConfig::load(&cli.config)?;
    if let Some(kind) = cli.controller {
        config.controller.kind = kind;
    }
    if let Some(instance) = &cli.instance {
        config.backend.instance = instance.clone();
        tdcim_shm_types::service_name(instance, "tdcim")
            .map_err(|error| anyhow::anyhow!("--instance: {error}"))?;
    }
    // Before anything that could disturb a daemon already serving this instance (its CSV,
    // its services, its plant).
    let _instance_lock = lock_instance(&config.backend.instance)?;
    if let Some(note) = inertia_note(&config) {
        warn!("{note}");
    }
    let n_joints = config.n_joints();
    let joint_names: Vec<String> = config
        .joints
        .iter()
        .map(|joint| joint.name.clone())
        .collect();
    let mut controller_config = config.controller_config();
    let mut initial = None;
    let mut cli_trajectory = None;
    const CLI_TRAJECTORY_ID: u32 = 1;
    if let Some(path) = &cli.trajectory {
        let scenario = ScenarioTrajectory::load(path)?;
        if scenario.joint_names.len() != n_joints {
            anyhow::bail!(
                "{}: {} joints ({}), the configuration has {n_joints} ({})",
                path.display(),
                scenario.joint_names.len(),
                scenario.joint_names.join(", "),
                joint_names.join(", ")
            );
        }
        if scenario.period != config.period() {
            anyhow::bail!(
                "{}: run.period_s is {} s, the configuration's loop.rate_hz gives {} s",
                path.display(),
                scenario.period.as_secs_f64(),
                config.period().as_secs_f64()
            );
        }
        controller_config = scenario.controller_config(config.controller.kind);
        if scenario.actuation_delay_cycles().is_none() {
            controller_config.actuation_delay_cycles = config.actuation_delay_cycles();
        }
        controller_config
            .validate()
            .map_err(|error| anyhow::anyhow!("{}: controller: {error}", path.display()))?;
        tdcim_control::stability::check_rate_bounds(&controller_config).map_err(|error| {
            let name = joint_names
                .get(error.joint_idx())
                .map_or("?", String::as_str);
            anyhow::anyhow!("{}: controller: joint {name}: {error}", path.display())
        })?;
        config.check_inertia(&controller_config).map_err(|error| {
            anyhow::anyhow!(
                "{}: controller: {}",
                path.display(),
                config.inertia_message(&error)
            )
        })?;
        cli_trajectory = Some(scenario.trajectory);
        initial = Some(Box::new(ReferenceSlot {
            trajectory_id: CLI_TRAJECTORY_ID,
            n_points: 0,
            reference: Reference::Scenario(scenario.trajectory),
            handover: ring::Handover::Start,
        }));
        info!(
            "trajectory from {} ({} s), controller {} with the scenario's gains",
            path.display(),
            scenario.trajectory.duration_s(),
            controller_config.kind.name()
        );
    }

    set_log_level(LogLevel::Error);
    cleanup_stale_nodes();

    let (rt_ends, gateway_ends, mut events, active) = ring::build(config.telemetry.ring_capacity);
    let status = Arc::new(SharedStatus::new());
    let settings = config.loop_settings(cli.lockstep);
    let motion = config.motion_settings();
    let autostart = initial.is_some() && !cli.no_autostart;
    let (setup_tx, setup_rx) = std::sync::mpsc::channel::<Result<Vec<String>, String>>();
    let rt_status = Arc::clone(&status);
    let rt_section = config.rt.clone();
    let plant_settings = config.plant_settings(settings.lockstep);
    let safety_limits = config.safety_limits();
    let mut recorder_settings = config.recorder.enabled.then(|| {
        RecorderSettings::new(
            &config.recorder,
            config.cycle.rate_hz,
            joint_names.clone(),
            RecorderSettings::run_prefix(),
        )
    });
    // Outputs that cannot be written are refused now, before any thread or motion. A user who
    // may not write the system directory records to its own state directory (when
    // recorder.dir is not set), and is told where.
    if let Some(recorder) = &mut recorder_settings {
        let state_dir = tdcimd::recorder::user_state_dir(
            std::env::var("XDG_STATE_HOME").ok().as_deref(),
            std::env::var("HOME").ok().as_deref(),
        );
        let line = recorder.choose_dir(state_dir).map_err(anyhow::Error::new)?;
        info!("{line}");
    }
    let telemetry_csv = match &cli.telemetry_csv {
        Some(path) => Some(CsvOutput::create(path, &joint_names)?),
        None => None,
    };
    let stop_wait_s = (config.trajectory.stop_time_s + 5.0).clamp(5.0, 60.0);
    let _ = PANIC_STOP.set((Arc::clone(&status), Duration::from_secs_f64(stop_wait_s)));
    install_panic_hook();
    let (mut can_monitor, can_reporter) = match config.backend.kind {
        tdcimd::config::BackendKind::Can => {
            let (monitor, reporter) = tdcimd::can_backend::monitor_channel();
            info!(
                "CAN backend: {}, nodes {:?}: bring-up (NMT, SDO configuration, enable)",
                config.backend.interface, config.backend.nodes
            );
            (Some(monitor), Some(reporter))
        }
        tdcimd::config::BackendKind::Iceoryx2 => (None, None),
    };
    let mut can_logged = (Instant::now(), tdcimd::can_backend::CanCounters::default());

    let gateway_settings = GatewaySettings {
        instance: config.backend.instance.clone(),
        joint_names: joint_names.clone(),
        controller_config,
        inertia_ranges: config.inertia_ranges(),
        subscriber_buffer: config.telemetry.subscriber_buffer,
        max_subscribers: config.telemetry.max_subscribers,
        telemetry_csv,
        cli_trajectory_id: if cli.trajectory.is_some() {
            CLI_TRAJECTORY_ID
        } else {
            0
        },
        cli_trajectory,
        start_tolerance_rad: config.trajectory.start_tolerance_rad,
        upload: Upload::new(
            UploadLimits {
                joint_names: joint_names.clone(),
                position_rad: config
                    .joints
                    .iter()
                    .map(|joint| joint.position_limit_rad)
                    .collect(),
                velocity_rad_s: config
                    .joints
                    .iter()
                    .map(|joint| joint.velocity_limit_rad_s)
                    .collect(),
                acceleration_rad_s2: config
                    .joints
                    .iter()
                    .map(|joint| joint.acceleration_limit_rad_s2)
                    .collect(),
                jerk_rad_s3: config
                    .joints
                    .iter()
                    .map(|joint| joint.jerk_limit_rad_s3)
                    .collect(),
                start_tolerance_rad: config.trajectory.start_tolerance_rad,
            },
            config.trajectory.max_points,
        ),
        splice_lead_s: config.trajectory.splice_lead_s,
        period_s: config.period().as_secs_f64(),
        recorder: recorder_settings.clone(),
        health: config.health.clone(),
    };
    // The gateway first: the control service serves before the loop can reach Ready (and
    // before READY), so a client started at READY is answered.
    let gateway_status = Arc::clone(&status);
    let (serving_tx, serving_rx) = std::sync::mpsc::channel::<()>();
    let gateway_thread = std::thread::Builder::new()
        .name("tdcimd-gateway".into())
        .spawn(move || gateway::run(gateway_settings, gateway_ends, gateway_status, serving_tx))
        .context("spawning the gateway thread")?;
    if serving_rx.recv().is_err() {
        // The gateway ended during its setup: nothing moved yet.
        status.loop_ended.store(true, Ordering::Release);
        return match gateway_thread.join() {
            Ok(Err(error)) => Err(anyhow::Error::new(error).context("gateway")),
            Ok(Ok(())) => anyhow::bail!("the gateway ended before it served"),
            Err(_) => anyhow::bail!("the gateway thread panicked"),
        };
    }
    let mut gateway_thread = Some(gateway_thread);
    let mut gateway_failure = None;

    let rt_thread = std::thread::Builder::new()
        .name("tdcimd-rt".into())
        .spawn(move || -> Option<(LoopTotals, LoopHistograms)> {
            let ports = match plant_settings.and_then(|plant_settings| {
                tdcimd::backend::open_plant(
                    &plant_settings,
                    settings.lockstep,
                    "tdcimd-rt",
                    &rt_status.shutdown,
                    can_reporter,
                )
            }) {
                Ok(ports) => ports,
                Err(tdcimd::backend::BackendError::Cancelled) => {
                    let _ = setup_tx.send(Err(String::new()));
                    return None;
                }
                Err(error) => {
                    let _ = setup_tx.send(Err(error.to_string()));
                    return None;
                }
            };
            let mut rt_loop = match RtLoop::new(
                settings,
                controller_config,
                ports,
                rt_ends,
                Arc::clone(&rt_status),
                active,
                initial,
                autostart,
            ) {
                Ok(mut rt_loop) => {
                    rt_loop.set_motion(motion);
                    rt_loop.set_safety(safety_limits);
                    rt_loop
                }
                Err(error) => {
                    let _ = setup_tx.send(Err(error.to_string()));
                    return None;
                }
            };
            let report = match tdcimd::realtime::setup_realtime(&rt_section) {
                Ok(report) => report,
                Err(message) => {
                    let _ = setup_tx.send(Err(format!("rt.require_rt = true: {message}")));
                    return None;
                }
            };
            let _ = setup_tx.send(Ok(report.warnings));
            rt_loop.run();
            drop(report.dma_latency);
            let totals = rt_loop.totals();
            Some((totals, rt_loop.into_histograms()))
        })
        .context("spawning the RT thread")?;

    info!(
        "tdcimd {}: {n_joints} joints ({}), {} Hz, {} mode, instance `{}`",
        env!("CARGO_PKG_VERSION"),
        joint_names.join(", "),
        config.cycle.rate_hz,
        if cli.lockstep {
            "lockstep"
        } else {
            "real-time"
        },
        config.backend.instance
    );

    let mut watchdog_usec = 0;
    let watchdog = sd_notify::watchdog_enabled(false, &mut watchdog_usec);
    let watchdog_interval = Duration::from_micros((watchdog_usec / 2).max(1));
    let mut last_pet = Instant::now();
    let mut last_heartbeat = 0;
    let mut ready_sent = false;
    let mut setup_done = false;
    let mut setup_failed = None;
    let mut shutdown_requested_at = None;
    loop {
        while let Some(signal) = termination.pending() {
            if shutdown_requested_at.is_none() {
                info!("{}: controlled stop, then torque off", signal.name());
                status.shutdown.store(true, Ordering::Relaxed);
                shutdown_requested_at = Some(Instant::now());
            }
        }
        if !setup_done {
            match setup_rx.try_recv() {
                Ok(Ok(warnings)) => {
                    setup_done = true;
                    for warning in warnings {
                        warn!("best-effort real time: {warning}");
                    }
                }
                Ok(Err(message)) => {
                    setup_done = true;
                    if !message.is_empty() {
                        setup_failed = Some(message);
                    }
                    status.loop_ended.store(true, Ordering::Release);
                }
                Err(std::sync::mpsc::TryRecvError::Empty) => {}
                Err(std::sync::mpsc::TryRecvError::Disconnected) => {
                    setup_done = true;
                    status.loop_ended.store(true, Ordering::Release);
                }
            }
        }
        while let Ok(event) = events.pop() {
            log_event(&event, recorder_settings.as_ref());
        }
        if let Some(monitor) = can_monitor.as_mut() {
            log_can(monitor, &mut can_logged, false);
        }
        let good_cycles = status.good_cycles.load(Ordering::Relaxed);
        if !ready_sent && good_cycles >= u64::from(config.cycle.ready_after_cycles) {
            ready_sent = true;
            let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Ready]);
            info!("ready: {good_cycles} good cycles");
        }
        // The watchdog asks "is the loop alive", not "is the run going well": a Fault (torque
        // off, latched until an operator's reset) keeps it fed. Starving it in Fault made
        // systemd kill and restart the daemon, and the new one came up in Ready, holding with
        // torque on: a latched fault cleared with nobody asking.
        let heartbeat = status.heartbeat.load(Ordering::Acquire);
        let healthy = heartbeat != last_heartbeat;
        if watchdog && healthy && last_pet.elapsed() >= watchdog_interval {
            let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Watchdog]);
            last_pet = Instant::now();
            last_heartbeat = heartbeat;
        } else if !watchdog {
            last_heartbeat = heartbeat;
        }
        if let Some(handle) = gateway_thread.take_if(|handle| handle.is_finished()) {
            let cause = match handle.join() {
                Ok(Ok(())) => "it returned".to_string(),
                Ok(Err(error)) => format!("{:#}", anyhow::Error::new(error)),
                Err(_) => "it panicked".to_string(),
            };
            if !status.loop_ended.load(Ordering::Acquire) {
                error!(
                    "the gateway thread ended ({cause}): no command channel; controlled stop, \
                     then torque off, then exit"
                );
                status.shutdown.store(true, Ordering::Relaxed);
                gateway_failure = Some(cause);
            }
        }
        if status.loop_ended.load(Ordering::Acquire) || rt_thread.is_finished() {
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Stopping]);
    status.loop_ended.store(true, Ordering::Release);
    let rt_result = rt_thread.join();
    if let Some(monitor) = can_monitor.as_mut() {
        log_can(monitor, &mut can_logged, true);
    }
    while let Ok(event) = events.pop() {
        log_event(&event, recorder_settings.as_ref());
    }
    let gateway_result = gateway_thread.map(std::thread::JoinHandle::join);
    match rt_result {
        Ok(Some((totals, histograms))) => report(&totals, &histograms),
        Ok(None) => {}
        Err(_) => anyhow::bail!("the RT thread panicked"),
    }
    if let Some(cause) = gateway_failure {
        anyhow::bail!("the gateway thread ended while the loop ran ({cause}); motion stopped");
    }
    match gateway_result {
        None | Some(Ok(Ok(()))) => {}
        Some(Ok(Err(error))) => return Err(anyhow::Error::new(error).context("gateway")),
        Some(Err(_)) => anyhow::bail!("the gateway thread panicked"),
    }
    if let Some(message) = setup_failed {
        anyhow::bail!("{message}");
    }
    let state = status.state.load(Ordering::Relaxed);
    info!("exit in state {}", state_name(state));
    Ok(())
}
