//! `tdcim-plant-sim`: the offline closed-loop simulator (`offline`, `compare`, `tune`) and the
//! plant process behind shared memory (`serve`).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use tdcim_control::ControllerKind;
use tdcim_plant_sim::offline::{self, RunSummary};
use tdcim_plant_sim::scenario::Scenario;

mod serve;

#[derive(Parser)]
#[command(
    name = "tdcim-plant-sim",
    version,
    about = "Plant simulator for tdcim: offline closed loop, TDC-vs-TDCIM comparison, Mbar tuning"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print shell completions to stdout (e.g. `tdcim-plant-sim completions bash >
    /// ~/.local/share/bash-completion/completions/tdcim-plant-sim`; the Debian package installs them).
    Completions {
        /// bash, zsh, fish, elvish or powershell.
        shell: clap_complete::Shell,
    },
    /// Print the man page (roff) to stdout (the Debian package installs it).
    #[command(hide = true)]
    Man,
    /// Run one controller on a scenario, in one process, as fast as the CPU allows.
    Offline {
        /// Scenario file (TOML), e.g. scenarios/paper-scara-circle.toml.
        scenario: PathBuf,
        /// Controller to run.
        #[arg(long, default_value = "tdcim", value_parser = parse_kind)]
        controller: ControllerKind,
        /// Per-joint Mbar, comma separated (default: the scenario's for this controller).
        #[arg(long, value_delimiter = ',')]
        mbar: Option<Vec<f64>>,
        /// Write one CSV row per control cycle here.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print the summary as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Run TDC and TDCIM with the scenario's gains and print the Table III analogue.
    Compare {
        /// Scenario file (TOML).
        scenario: PathBuf,
        /// Print JSON: {"scenario", "joints": [{"name", "tdc_max_deg", "tdcim_max_deg", "ratio"}]}.
        #[arg(long)]
        json: bool,
    },
    /// Search per-joint Mbar minimising the maximum tracking error inside the stable region.
    Tune {
        /// Scenario file (TOML).
        scenario: PathBuf,
        /// Controller to tune.
        #[arg(long, value_parser = parse_kind)]
        controller: ControllerKind,
        /// Print the report as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Print each joint's inertia range `[min, max]` of M_jj over the workspace (a tdcimd joint's
    /// `inertia_kg_m2`) and the scenario's Mbar against it.
    Inertia {
        /// Scenario file (TOML).
        scenario: PathBuf,
        /// Evaluate over this box on every joint, rad (`min,max`, e.g. the configuration's
        /// `position_limit_rad`) instead of the trajectory's workspace.
        #[arg(long, value_delimiter = ',', num_args = 1, allow_hyphen_values = true)]
        limits: Option<Vec<f64>>,
        /// Print the report as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Serve the scenario's plant over iceoryx2 shared memory to tdcimd (exit: SIGTERM/SIGINT).
    Serve {
        /// Scenario file (TOML).
        scenario: PathBuf,
        /// Lockstep: each command advances the simulated clock by exactly one period.
        #[arg(long)]
        lockstep: bool,
        /// Service prefix, so that private instances run side by side (same as tdcimd's; also
        /// from $TDCIM_INSTANCE).
        #[arg(long, default_value = "", env = "TDCIM_INSTANCE")]
        instance: String,
        /// Drive watchdog: torque off after this long without a command, ms.
        #[arg(long, default_value_t = 50)]
        watchdog_ms: u64,
        /// Real time (iceoryx2): sample this long before the daemon's next cycle is due, us.
        #[arg(long, default_value_t = 250)]
        sample_lead_us: u64,
        /// Lockstep: write sensor -> command round-trip statistics (ns: p50, p99, p999, max,
        /// mean, n) to this JSON file at exit.
        #[arg(long)]
        rtt_json: Option<PathBuf>,
        /// Test only: inject a fault (nan-at-cycle=N, freeze-encoder-at=N[+D],
        /// disturbance-nm=J:T@N[+D], pause-at=N); repeatable.
        #[arg(long, hide = true, value_parser = tdcim_plant_sim::inject::Injection::parse)]
        inject: Vec<tdcim_plant_sim::inject::Injection>,
        /// Emulate CiA 402 drives on this SocketCAN interface (e.g. vcan0) instead of iceoryx2.
        #[arg(long)]
        can: Option<String>,
        /// CANopen node ids of the emulated drives, one per joint (with --can).
        #[arg(long, default_value = "1,2")]
        nodes: String,
        /// SCHED_FIFO priority of the plant, 1..=99 [default: 79, one below tdcimd's default
        /// `rt.priority` 80, in real time over iceoryx2; lockstep and --can run at normal
        /// priority unless this is given].
        #[arg(long, value_parser = clap::value_parser!(u8).range(1..=99), conflicts_with = "no_rt")]
        priority: Option<u8>,
        /// Normal scheduling, whatever the mode.
        #[arg(long)]
        no_rt: bool,
    },
}

/// tdcimd's default `rt.priority`: a real-time plant runs one below it, so that the daemon's
/// cycle preempts the plant and not the other way round.
const DAEMON_DEFAULT_PRIORITY: u8 = 80;

/// The plant's scheduling for `serve`: `explicit` if given; else SCHED_FIFO one below the
/// daemon's default in real time over iceoryx2 (what the demo does); lockstep waits on the
/// daemon anyway, and emulated CAN drives under a slow VM hung it at SCHED_FIFO.
fn serve_priority(explicit: Option<u8>, no_rt: bool, lockstep: bool, can: bool) -> Option<u8> {
    match (no_rt, explicit) {
        (true, _) => None,
        (false, Some(priority)) => Some(priority),
        (false, None) if !lockstep && !can => Some(DAEMON_DEFAULT_PRIORITY - 1),
        (false, None) => None,
    }
}

/// Takes SCHED_FIFO `priority` for this thread (and the threads it starts) and says so; when
/// that is not permitted, says once that the plant runs at normal priority, and why it matters.
fn take_priority(priority: u8) {
    use thread_priority::{
        RealtimeThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
    };
    let result = ThreadPriorityValue::try_from(priority)
        .map_err(|error| error.to_string())
        .and_then(|value| {
            thread_priority::set_thread_priority_and_policy(
                thread_priority::thread_native_id(),
                ThreadPriority::Crossplatform(value),
                ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
            )
            .map_err(|error| match error {
                thread_priority::Error::OS(errno) => {
                    std::io::Error::from_raw_os_error(errno).to_string()
                }
                other => format!("{other:?}"),
            })
        });
    match result {
        Ok(()) => eprintln!(
            "tdcim-plant-sim serve: SCHED_FIFO {priority} (tdcimd's default is {DAEMON_DEFAULT_PRIORITY}; --no-rt for normal scheduling)"
        ),
        Err(reason) => eprintln!(
            "tdcim-plant-sim serve: warning: SCHED_FIFO {priority} not permitted ({reason}): the \
             plant runs at normal priority and may miss its deadlines on a loaded machine; run \
             it as root, with CAP_SYS_NICE or an rtprio limit (ulimit -r), or pass --no-rt"
        ),
    }
}

fn parse_kind(text: &str) -> Result<ControllerKind, String> {
    text.parse::<ControllerKind>()
        .map_err(|error| error.to_string())
}

fn main() {
    // A panic in any thread ends the process (the builds unwind by default): a plant that lost
    // a thread must stop answering, so the daemon sees the loss, rather than run on half-dead.
    let default_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        default_hook(info);
        std::process::abort();
    }));
    let cli = Cli::parse();
    // Before any other iceoryx2 call: join the tdcim domain (root path, prefix).
    if let Command::Completions { .. } | Command::Man = &cli.command {
        std::process::exit(print_shell_file(&cli.command));
    }
    if let Err(error) = tdcim_shm_types::setup_domain() {
        eprintln!("tdcim-plant-sim: error: {error}");
        std::process::exit(1);
    }
    let result = match cli.command {
        Command::Completions { .. } | Command::Man => Ok(()),
        Command::Offline {
            scenario,
            controller,
            mbar,
            out,
            json,
        } => run_offline(&scenario, controller, mbar, out, json),
        Command::Compare { scenario, json } => run_compare(&scenario, json),
        Command::Tune {
            scenario,
            controller,
            json,
        } => run_tune(&scenario, controller, json),
        Command::Inertia {
            scenario,
            limits,
            json,
        } => run_inertia(&scenario, limits, json),
        Command::Serve {
            scenario,
            watchdog_ms,
            can: Some(iface),
            nodes,
            priority,
            no_rt,
            lockstep,
            ..
        } => {
            if let Some(priority) = serve_priority(priority, no_rt, lockstep, true) {
                take_priority(priority);
            }
            tdcim_plant_sim::can_drives::serve_cli(&scenario, &iface, &nodes, watchdog_ms)
        }
        Command::Serve {
            scenario,
            lockstep,
            instance,
            watchdog_ms,
            sample_lead_us,
            rtt_json,
            inject,
            can: None,
            priority,
            no_rt,
            ..
        } => {
            if let Some(priority) = serve_priority(priority, no_rt, lockstep, false) {
                take_priority(priority);
            }
            serve::run(&serve::ServeOptions {
                scenario: &scenario,
                lockstep,
                instance: &instance,
                watchdog_ms,
                sample_lead_us,
                rtt_json: rtt_json.as_deref(),
                inject,
            })
        }
    };
    if let Err(error) = result {
        eprintln!("tdcim-plant-sim: error: {error:#}");
        std::process::exit(1);
    }
}

/// A progress bar that appears only once the work has taken longer than a second.
struct LateProgress {
    bar: ProgressBar,
    started: Instant,
    shown: bool,
}

impl LateProgress {
    fn new(message: &'static str) -> LateProgress {
        let bar = ProgressBar::with_draw_target(Some(1), ProgressDrawTarget::hidden());
        if let Ok(style) = ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} {elapsed}") {
            bar.set_style(style.progress_chars("=> "));
        }
        bar.set_message(message);
        LateProgress {
            bar,
            started: Instant::now(),
            shown: false,
        }
    }

    fn update(&mut self, done: usize, total: usize) {
        self.bar.set_length(total as u64);
        self.bar.set_position(done as u64);
        if !self.shown && self.started.elapsed() > Duration::from_secs(1) {
            self.bar.set_draw_target(ProgressDrawTarget::stderr());
            self.shown = true;
        }
    }

    fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

fn load(path: &std::path::Path) -> anyhow::Result<Scenario> {
    Ok(Scenario::load(path)?)
}

fn run_offline(
    path: &std::path::Path,
    kind: ControllerKind,
    mbar: Option<Vec<f64>>,
    out: Option<PathBuf>,
    json: bool,
) -> anyhow::Result<()> {
    let scenario = load(path)?;
    if let Some(mbar) = &mbar
        && mbar.len() != scenario.n_joints()
    {
        anyhow::bail!(
            "--mbar has {} values, the scenario has {} joints ({})",
            mbar.len(),
            scenario.n_joints(),
            scenario.joint_names.join(", ")
        );
    }
    let mut writer = match &out {
        Some(out_path) => {
            let file = File::create(out_path)
                .with_context(|| format!("cannot create {}", out_path.display()))?;
            let mut writer = BufWriter::new(file);
            offline::write_csv_header(&mut writer, &scenario.joint_names)?;
            Some(writer)
        }
        None => None,
    };
    let n_joints = scenario.n_joints();
    let n_cycles = scenario.n_cycles() as usize;
    let mut progress = LateProgress::new("simulating");
    let mut write_error = None;
    let summary = offline::run(&scenario, kind, mbar.as_deref(), &mut |record| {
        if let Some(writer) = writer.as_mut()
            && write_error.is_none()
            && let Err(error) = offline::write_csv_row(writer, record, n_joints)
        {
            write_error = Some(error);
        }
        if record.cycle % 256 == 0 {
            progress.update(record.cycle as usize, n_cycles);
        }
    })?;
    progress.finish();
    if let Some(error) = write_error {
        return Err(error).context("writing the CSV");
    }
    if let Some(mut writer) = writer {
        writer.flush().context("writing the CSV")?;
    }
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&summary_json(&scenario, &summary))?
        );
    } else {
        print_summary(&scenario, &summary);
        if let Some(out_path) = out {
            println!("wrote {} rows to {}", summary.n_cycles, out_path.display());
        }
    }
    if summary.diverged {
        anyhow::bail!(
            "the run diverged (error above 1 rad) after {} cycles",
            summary.n_cycles
        );
    }
    Ok(())
}

fn summary_json(scenario: &Scenario, summary: &RunSummary) -> serde_json::Value {
    serde_json::json!({
        "scenario": scenario.name,
        "controller": summary.kind.name(),
        "mbar": summary.mbar,
        "cycles": summary.n_cycles,
        "diverged": summary.diverged,
        "joints": summary.joints.iter().map(|joint| serde_json::json!({
            "name": joint.name,
            "max_error_deg": joint.max_error_rad.to_degrees(),
            "rms_error_deg": joint.rms_error_rad.to_degrees(),
            "max_true_error_deg": joint.max_true_error_rad.to_degrees(),
            "peak_torque_nm": joint.peak_torque_nm,
        })).collect::<Vec<_>>(),
    })
}

fn print_summary(scenario: &Scenario, summary: &RunSummary) {
    println!(
        "{} with {} (Mbar {:?}), {} cycles of {} ms",
        scenario.name,
        summary.kind.name(),
        summary.mbar,
        summary.n_cycles,
        scenario.period.as_secs_f64() * 1e3
    );
    println!(
        "{:<12} {:>14} {:>14} {:>16}",
        "joint", "max err (deg)", "rms err (deg)", "peak torque (Nm)"
    );
    for joint in &summary.joints {
        println!(
            "{:<12} {:>14.5} {:>14.5} {:>16.4}",
            joint.name,
            joint.max_error_rad.to_degrees(),
            joint.rms_error_rad.to_degrees(),
            joint.peak_torque_nm
        );
    }
}

fn run_compare(path: &std::path::Path, json: bool) -> anyhow::Result<()> {
    let scenario = load(path)?;
    let (comparison, tdc, tdcim) = offline::compare(&scenario)?;
    if json {
        println!("{}", serde_json::to_string(&comparison)?);
        return Ok(());
    }
    println!(
        "{}: maximum tracking error, TDC (Mbar {:?}) vs TDCIM (Mbar {:?})",
        comparison.scenario, tdc.mbar, tdcim.mbar
    );
    println!(
        "{:<12} {:>12} {:>12} {:>12}",
        "joint", "TDC (deg)", "TDCIM (deg)", "TDCIM/TDC"
    );
    for row in &comparison.joints {
        println!(
            "{:<12} {:>12.5} {:>12.5} {:>11.1} %",
            row.name,
            row.tdc_max_deg,
            row.tdcim_max_deg,
            row.ratio * 100.0
        );
    }
    for summary in [&tdc, &tdcim] {
        if summary.diverged {
            println!(
                "warning: {} diverged after {} cycles",
                summary.kind.name(),
                summary.n_cycles
            );
        }
    }
    Ok(())
}

fn run_tune(path: &std::path::Path, kind: ControllerKind, json: bool) -> anyhow::Result<()> {
    let scenario = load(path)?;
    let mut progress = LateProgress::new("tuning");
    let report = offline::tune(&scenario, kind, &mut |done, total| {
        progress.update(done, total)
    })?;
    progress.finish();
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    println!(
        "{}: {} Mbar tuned over {} offline runs",
        report.scenario, report.controller, report.n_runs
    );
    println!(
        "{:<12} {:>10} {:>14} {:>12} {:>14} {:>24} {:>24}",
        "joint",
        "Mbar",
        "max err (deg)",
        "scenario",
        "max err (deg)",
        "norm-stable range",
        "ran without diverging"
    );
    for (joint_idx, name) in scenario.joint_names.iter().enumerate() {
        println!(
            "{:<12} {:>10.5} {:>14.5} {:>12.5} {:>14.5} {:>11.5} .. {:<10.5} {:>11.5} .. {:<10.5}",
            name,
            report.mbar[joint_idx],
            report.max_error_deg[joint_idx],
            report.scenario_mbar[joint_idx],
            report.scenario_max_error_deg[joint_idx],
            report.norm_stable_range[joint_idx][0],
            report.norm_stable_range[joint_idx][1],
            report.simulated_stable_range[joint_idx][0],
            report.simulated_stable_range[joint_idx][1],
        );
    }
    println!(
        "worst-case || I - M^-1 Mbar || at the optimum: {:.3}",
        report.worst_norm
    );
    Ok(())
}

/// Grid points per joint of `inertia` (fine: the diagonal range only needs the extremes).
const INERTIA_POINTS_PER_JOINT: usize = 101;

fn run_inertia(path: &std::path::Path, limits: Option<Vec<f64>>, json: bool) -> anyhow::Result<()> {
    let scenario = load(path)?;
    let limits = match limits.as_deref() {
        None => None,
        Some(&[lower, upper]) => Some([lower, upper]),
        Some(other) => anyhow::bail!("--limits takes 2 values (min,max), got {}", other.len()),
    };
    let report = offline::inertia(&scenario, limits, INERTIA_POINTS_PER_JOINT)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    println!(
        "{}: inertia M_jj over {} ({} grid points)",
        report.scenario, report.over, report.n_points
    );
    println!(
        "{:<12} {:>12} {:>12} {:>14}   tdcimd joint key",
        "joint", "min (kg m2)", "max (kg m2)", "Mbar < 2 min"
    );
    for (joint_idx, name) in report.joints.iter().enumerate() {
        let [min, max] = report.inertia_kg_m2[joint_idx];
        let [config_min, config_max] = report.config_inertia_kg_m2[joint_idx];
        println!(
            "{name:<12} {min:>12.6} {max:>12.6} {:>14.6}   inertia_kg_m2 = [{config_min}, {config_max}]",
            2.0 * config_min
        );
    }
    for check in &report.mbar_checks {
        println!(
            "{} Mbar {:?}: per-joint norm {:?} (tdcimd's check), coupled || I - M^-1 Mbar || {:.4}{}",
            check.controller,
            check.mbar,
            check
                .diagonal_norm
                .iter()
                .map(|norm| (norm * 1e4).round() / 1e4)
                .collect::<Vec<_>>(),
            check.coupled_norm,
            if check.coupled_norm < 1.0 {
                ""
            } else {
                " (not below 1: unstable by the coupled condition)"
            }
        );
    }
    Ok(())
}

/// `completions` and `man`: writes them to stdout; the exit status.
fn print_shell_file(command: &Command) -> i32 {
    use clap::CommandFactory;
    let mut stdout = std::io::stdout();
    match command {
        Command::Completions { shell } => {
            clap_complete::generate(*shell, &mut Cli::command(), "tdcim-plant-sim", &mut stdout);
            0
        }
        _ => match clap_mangen::Man::new(Cli::command()).render(&mut stdout) {
            Ok(()) => 0,
            Err(error) => {
                eprintln!("tdcim-plant-sim: error: writing the man page: {error}");
                1
            }
        },
    }
}
