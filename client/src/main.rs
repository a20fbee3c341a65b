//! `tdcim-client`: the operator's tool for tdcimd — trajectory files and generators, the
//! command channel (upload, start, stop, hold, resume, E-stop, reset, status, parameters,
//! streaming, dump), live telemetry (`watch`, `record`), the paper's figures (`plot`) and the
//! end-to-end `demo`.
//!
//! Exit codes: 0 success, 1 other failure (busy, or refused in the daemon's state), 2 rejected
//! input, 3 daemon unreachable. Every
//! command takes `--json` for machine-readable output.
#![forbid(unsafe_code)]

mod demo;
mod foxglove;
mod live;
mod plot;
mod telemetry;

use tdcim_client::{channel, exit, generate, input, options, trajfile};

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::{Args, Parser, Subcommand, ValueEnum};
use serde_json::json;
use tdcim_control::MAX_JOINTS;
use tdcim_control::spline::{FillOptions, JointSpline, Limits, Start};
use tdcim_control::trajectory::{Elbow, ReferenceSample, TrajectorySpec};
use tdcim_shm_types::*;

use crate::channel::{Daemon, status_json, status_text};
use crate::exit::{EXIT_OK, Failure, exit_code_of, fail_rejected};
use crate::generate::{CircleParams, default_joint_names, per_joint};
use crate::trajfile::{Format, Target, TrajFile};

#[derive(Parser)]
#[command(
    name = "tdcim-client",
    version,
    about = "Operator tool for tdcimd: trajectories, commands, live telemetry, recordings, plots",
    long_about = "Operator tool for tdcimd.\n\nFirst run: `tdcim-client demo` starts the plant \
                  simulator and the daemon for the paper's SCARA, runs the circle with TDC and \
                  TDCIM and prints the Table III analogue.\n\nExit codes: 0 success, 1 other \
                  failure (busy, or refused in the daemon's state, e.g. start while running), \
                  2 rejected input, 3 daemon unreachable."
)]
struct Cli {
    /// Daemon instance (service prefix; empty for the default instance; also from
    /// $TDCIM_INSTANCE).
    #[arg(long, global = true, default_value = "", env = "TDCIM_INSTANCE")]
    instance: String,
    /// Print machine-readable JSON instead of text.
    #[arg(long, global = true)]
    json: bool,
    /// How long to wait for the daemon's answer to one request, ms.
    #[arg(long, global = true, default_value_t = 2000)]
    timeout_ms: u64,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Generate a trajectory file (CSV, or JSON with a .json --out).
    Gen(GenArgs),
    /// Check a trajectory file locally (syntax, finite numbers, increasing time, limits).
    Check(CheckArgs),
    /// Upload a trajectory file to the daemon (atomic: whole or nothing).
    Upload(UploadArgs),
    /// Start the committed trajectory.
    Start {
        /// Trajectory id (0: the committed one).
        #[arg(long, default_value_t = 0)]
        id: u32,
    },
    /// Controlled stop: jerk-limited deceleration to hold.
    Stop,
    /// Pause the trajectory clock and hold.
    Hold,
    /// Resume after hold.
    Resume,
    /// Emergency stop: torque off now, fault state.
    Estop,
    /// Reset a fault (back to ready, holding).
    Reset,
    /// Print the daemon's status.
    Status {
        /// Wait up to this long for a daemon to answer and leave init (for scripts that start
        /// one: `tdcimd ... & tdcim-client status --wait 30s`).
        #[arg(long, value_parser = options::duration, allow_negative_numbers = true)]
        wait: Option<Duration>,
        /// With --wait: wait until the daemon is ready with no motion left to run (holding,
        /// nothing running, stopping or queued); a fault on the way is an error (exit 1).
        #[arg(long, requires = "wait")]
        until_idle: bool,
    },
    /// Change controller parameters (bumpless switch in the daemon).
    SetParams(SetParamsArgs),
    /// Stream setpoints (t, q[, qd]) from a file or stdin (`-`) to the daemon.
    Stream(StreamArgs),
    /// Dump the daemon's flight recorder to a file.
    Dump,
    /// Live terminal view of the telemetry (10 Hz).
    Watch(WatchArgs),
    /// Record every telemetry cycle to MCAP (.mcap) or CSV.
    Record(RecordArgs),
    /// Serve the live telemetry to Foxglove (WebSocket, foxglove.sdk.v1), with the
    /// channels `record --out x.mcap` writes.
    Foxglove(FoxgloveArgs),
    /// Plot run CSVs: tracking error, torque, and the SCARA XY path.
    Plot(PlotArgs),
    /// Run the paper's SCARA circle with TDC and TDCIM over shared memory and compare.
    Demo(demo::DemoArgs),
    /// Print shell completions to stdout (e.g. `tdcim-client completions bash >
    /// ~/.local/share/bash-completion/completions/tdcim-client`; the Debian package installs them).
    Completions {
        /// bash, zsh, fish, elvish or powershell.
        shell: clap_complete::Shell,
    },
    /// Print the man page (roff) to stdout (the Debian package installs it).
    #[command(hide = true)]
    Man,
}

#[derive(Clone, Copy, ValueEnum)]
enum GenKind {
    /// SCARA Cartesian circle by inverse kinematics.
    Circle,
    /// Joint sines.
    Sine,
    /// Quintic point to point, rest to rest.
    P2p,
    /// Hold fixed positions.
    Hold,
}

#[derive(Args)]
struct GenArgs {
    /// What to generate.
    kind: GenKind,
    /// Output file (CSV, or JSON if it ends in .json); stdout if absent.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Knots per second.
    #[arg(long, default_value_t = 100.0, value_parser = options::positive, allow_negative_numbers = true)]
    rate: f64,
    /// Joint names, comma separated (default: shoulder,elbow for the circle, else j0,j1,...).
    #[arg(long, value_delimiter = ',')]
    joints: Option<Vec<String>>,
    /// Circle centre x,y (m).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, default_values_t = [0.35, 0.2],
          value_parser = options::finite)]
    center: Vec<f64>,
    /// Circle radius (m).
    #[arg(long, default_value_t = 0.01, value_parser = options::positive, allow_negative_numbers = true)]
    radius: f64,
    /// Circle lap time (s).
    #[arg(long, default_value_t = 4.0, value_parser = options::positive, allow_negative_numbers = true)]
    period: f64,
    /// Link lengths l1,l2 (m).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, default_values_t = [0.35, 0.2],
          value_parser = options::positive)]
    links: Vec<f64>,
    /// Circle start angle (rad).
    #[arg(long, default_value_t = 0.0, value_parser = options::finite, allow_negative_numbers = true)]
    start_angle: f64,
    /// Elbow branch: left (positive elbow angle) or right.
    #[arg(long, default_value = "left")]
    elbow: String,
    /// Sine amplitude per joint (rad).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, value_parser = options::finite)]
    amplitude: Option<Vec<f64>>,
    /// Sine frequency per joint (Hz).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, value_parser = options::non_negative)]
    frequency: Option<Vec<f64>>,
    /// Sine centre per joint (rad).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, value_parser = options::finite)]
    offset: Option<Vec<f64>>,
    /// p2p start per joint (rad).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, value_parser = options::finite)]
    from: Option<Vec<f64>>,
    /// p2p end per joint (rad).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, value_parser = options::finite)]
    to: Option<Vec<f64>>,
    /// Hold positions per joint (rad).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, value_parser = options::finite)]
    q: Option<Vec<f64>>,
    /// Duration (s) of sine, p2p and hold.
    #[arg(long, default_value_t = 2.0, value_parser = options::positive, allow_negative_numbers = true)]
    duration: f64,
}

#[derive(Args)]
struct LimitArgs {
    /// Velocity limit per joint (rad/s; one value for all), on top of the daemon's.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, value_parser = options::positive)]
    max_velocity: Option<Vec<f64>>,
    /// Acceleration limit per joint (rad/s²), on top of the daemon's.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, value_parser = options::positive)]
    max_acceleration: Option<Vec<f64>>,
    /// Joint names the file's columns are mapped by, in the daemon's order (default: the
    /// daemon's own; given to upload or stream they must equal the daemon's).
    #[arg(long, value_delimiter = ',')]
    joints: Option<Vec<String>>,
}

#[derive(Args)]
struct CheckArgs {
    /// Trajectory file.
    file: PathBuf,
    #[command(flatten)]
    limits: LimitArgs,
    /// With --joints (offline): the capacity to check against, points (default 8192, the
    /// daemon's default trajectory.max_points).
    #[arg(long, requires = "joints")]
    max_points: Option<usize>,
}

#[derive(Args)]
struct UploadArgs {
    /// Trajectory file (CSV or JSON).
    file: PathBuf,
    /// Queue it in the daemon (`UPLOAD_FLAG_QUEUE`): it starts when the running trajectory
    /// ends (its first point must be that one's last), or at once if nothing runs.
    #[arg(long, conflicts_with_all = ["splice", "start"])]
    queue: bool,
    /// Splice it onto the running trajectory (`UPLOAD_FLAG_SPLICE`): C2-continuous, at
    /// `trajectory.splice_lead_s` ahead of its clock (its first point must be near the running
    /// trajectory's position there), or at once if nothing runs.
    #[arg(long, conflicts_with = "start")]
    splice: bool,
    /// Start the trajectory right after the commit.
    #[arg(long)]
    start: bool,
    /// Trajectory id (default: chosen from the clock).
    #[arg(long)]
    id: Option<u32>,
    #[command(flatten)]
    limits: LimitArgs,
}

#[derive(Args)]
struct SetParamsArgs {
    /// Constant inertia estimate per joint (kg m²).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, value_parser = options::positive)]
    mbar: Option<Vec<f64>>,
    /// Derivative gain per joint (1/s).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, value_parser = options::non_negative)]
    kd: Option<Vec<f64>>,
    /// Proportional gain per joint (1/s²).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, value_parser = options::non_negative)]
    kp: Option<Vec<f64>>,
    /// Torque limit per joint (Nm; inf for none).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, value_parser = options::positive_or_inf)]
    torque_limit: Option<Vec<f64>>,
    /// Delay-estimate low-pass cut-off (Hz; 0 disables it).
    #[arg(long, value_parser = options::non_negative, allow_negative_numbers = true)]
    tde_cutoff: Option<f64>,
    /// Controller: tdc, tdcim or pd.
    #[arg(long)]
    controller: Option<String>,
}

#[derive(Args)]
struct StreamArgs {
    /// Setpoint file (CSV `t,<joints>[,qd_<joint>...]`), or `-` for stdin (sent as read).
    source: String,
    /// Send rate (Hz): the file is resampled through its spline at this rate (default: the
    /// file's own points at their times).
    #[arg(long, value_parser = options::positive, allow_negative_numbers = true)]
    rate: Option<f64>,
    /// Joint names of the columns, in the daemon's order (default: the daemon's own; if
    /// given they must equal the daemon's).
    #[arg(long, value_delimiter = ',')]
    joints: Option<Vec<String>>,
}

#[derive(Args)]
struct WatchArgs {
    /// Joint names for the display (default: the daemon's, from its status answer).
    #[arg(long, value_delimiter = ',')]
    joints: Option<Vec<String>>,
    /// Stop after this long (default: until Ctrl-C).
    #[arg(long, value_parser = options::duration, allow_negative_numbers = true)]
    duration: Option<Duration>,
    /// Stop after this many snapshots that show telemetry (one every 100 ms).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    count: Option<u64>,
}

#[derive(Args)]
struct RecordArgs {
    /// Output: .mcap (Foxglove, PlotJuggler) or .csv.
    #[arg(long)]
    out: PathBuf,
    /// Send Start (the committed or loaded trajectory) once recording, so that the whole
    /// motion is in the file: `record --out run.mcap --start --until-idle`.
    #[arg(long)]
    start: bool,
    /// Daemon time to record (frame deadlines; in lockstep the simulated time), e.g. 10s,
    /// 500ms; default until Ctrl-C.
    #[arg(long, value_parser = options::duration, allow_negative_numbers = true)]
    duration: Option<Duration>,
    /// Number of cycles to record (e.g. 10000 for 10 s at 1 kHz).
    #[arg(long)]
    cycles: Option<u64>,
    /// Stop once a motion has run and the daemon is back to ready (plus --tail cycles).
    #[arg(long)]
    until_idle: bool,
    /// Cycles kept after the motion with --until-idle.
    #[arg(long, default_value_t = 0)]
    tail: u64,
    /// Joint names for the columns (default: the daemon's, from its status answer).
    #[arg(long, value_delimiter = ',')]
    joints: Option<Vec<String>>,
    /// Give up when no frame arrives for this long.
    #[arg(long, default_value = "3s", value_parser = options::duration, allow_negative_numbers = true)]
    silence_timeout: Duration,
    /// Link lengths l1,l2 (m) of the MCAP's SCARA tool path (/tdcim/tool, two joints or more;
    /// the daemon does not report its kinematics): default the paper's SCARA, as in
    /// scenarios/paper-scara-circle.toml.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, default_values_t = [0.35, 0.2],
          value_parser = options::positive)]
    links: Vec<f64>,
}

#[derive(Args)]
struct FoxgloveArgs {
    /// TCP port of the WebSocket server (0: any free port, said at start).
    #[arg(long, default_value_t = 8765)]
    port: u16,
    /// Address to listen on (127.0.0.1: this machine only; 0.0.0.0 to let others connect).
    #[arg(long, default_value = "127.0.0.1")]
    host: String,
    /// Joint names (default: the daemon's).
    #[arg(long, value_delimiter = ',')]
    joints: Option<Vec<String>>,
    /// Link lengths l1,l2 (m) of the SCARA tool path (/tdcim/tool, two joints or more; the
    /// daemon does not report its kinematics): default the paper's SCARA, as in
    /// scenarios/paper-scara-circle.toml.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, default_values_t = [0.35, 0.2],
          value_parser = options::positive)]
    links: Vec<f64>,
}

/// The arm of `--links l1,l2` (clap checks that each length is a number > 0).
fn arm_of(links: &[f64]) -> anyhow::Result<tdcim_control::trajectory::PlanarArm2> {
    match *links {
        [link1_m, link2_m] => Ok(tdcim_control::trajectory::PlanarArm2 { link1_m, link2_m }),
        _ => Err(fail_rejected(format!(
            "--links: {} lengths given, expected two: l1,l2 (m)",
            links.len()
        ))),
    }
}

#[derive(Args)]
struct PlotArgs {
    /// Run CSVs (record --out x.csv, or tdcim-plant-sim offline --out); several overlay.
    #[arg(required = true)]
    runs: Vec<PathBuf>,
    /// Output PNG.
    #[arg(long)]
    out: PathBuf,
    /// Legend labels, one per run (default: file stems).
    #[arg(long, value_delimiter = ',')]
    labels: Option<Vec<String>>,
    /// Link lengths l1,l2 for the XY path (m).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, default_values_t = [0.35, 0.2],
          value_parser = options::positive)]
    links: Vec<f64>,
    /// Figure title.
    #[arg(long)]
    title: Option<String>,
    /// Skip the XY panels even for 2 joints.
    #[arg(long)]
    no_xy: bool,
}

fn main() {
    // A panic in any thread ends the process (the builds unwind by default): a recorder or
    // Foxglove thread that died must not leave the command waiting, or a file half-written
    // as if complete.
    let default_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        default_hook(info);
        std::process::abort();
    }));
    let cli = Cli::parse();
    if let Command::Completions { .. } | Command::Man = &cli.command {
        std::process::exit(print_shell_file(&cli.command));
    }
    let json = cli.json;
    // Before any other iceoryx2 call: join the tdcim domain (root path, prefix).
    if let Err(error) = tdcim_shm_types::setup_domain() {
        tdcim_client::warnln!("tdcim-client: {error}");
        std::process::exit(exit::EXIT_FAILURE);
    }
    let code = match run(cli) {
        Ok(()) => EXIT_OK,
        Err(error) => {
            let code = exit_code_of(&error);
            let message = match error.downcast_ref::<Failure>() {
                Some(failure) => failure.message.clone(),
                None => format!("{error:#}"),
            };
            if json {
                tdcim_client::outln!("{}", json!({"error": message, "exit_code": code}));
            }
            tdcim_client::warnln!("tdcim-client: {message}");
            code
        }
    };
    std::process::exit(code);
}

/// `completions` and `man`: writes them to stdout; the exit status.
fn print_shell_file(command: &Command) -> i32 {
    use clap::CommandFactory;
    let mut stdout = std::io::stdout();
    match command {
        Command::Completions { shell } => {
            clap_complete::generate(*shell, &mut Cli::command(), "tdcim-client", &mut stdout);
            EXIT_OK
        }
        _ => match clap_mangen::Man::new(Cli::command()).render(&mut stdout) {
            Ok(()) => EXIT_OK,
            Err(error) => {
                tdcim_client::warnln!("tdcim-client: writing the man page: {error}");
                exit::EXIT_FAILURE
            }
        },
    }
}

/// `status --wait`: the first status of a daemon past init (with `until_idle`: the first in
/// ready), retrying every 100 ms for `wait`; after that the last error (no daemon: exit 3) or a
/// refusal naming the state. With `until_idle` a fault ends the wait at once (exit 1).
fn wait_for_daemon(
    connect: &dyn Fn() -> anyhow::Result<Daemon>,
    wait: Duration,
    until_idle: bool,
) -> anyhow::Result<StatusReport> {
    use tdcim_shm_types::{STATE_FAULT, STATE_INIT, STATE_READY, fault_name, state_name};
    let give_up = Instant::now() + wait;
    let failure = |message: String| {
        anyhow::Error::new(Failure {
            code: exit::EXIT_FAILURE,
            message,
        })
    };
    loop {
        let attempt = connect().and_then(|mut daemon| daemon.status());
        let last_error = match attempt {
            Ok(status) if status.state == STATE_FAULT && until_idle => {
                return Err(failure(format!(
                    "tdcimd is in fault ({}) instead of idle: `tdcim-client reset` after the cause",
                    fault_name(status.fault_code)
                )));
            }
            Ok(status) if until_idle && status.state == STATE_READY => return Ok(status),
            Ok(status) if !until_idle && status.state != STATE_INIT => return Ok(status),
            Ok(status) if until_idle => failure(format!(
                "tdcimd is still {} after {:.1} s, not idle",
                state_name(status.state),
                wait.as_secs_f64()
            )),
            Ok(_) => failure(format!(
                "tdcimd answered but is still in init after {:.1} s",
                wait.as_secs_f64()
            )),
            Err(error) => error,
        };
        if Instant::now() >= give_up {
            return Err(last_error);
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    let timeout = Duration::from_millis(cli.timeout_ms);
    let instance = cli.instance.as_str();
    let json = cli.json;
    let connect = || Daemon::connect(instance, timeout);
    match cli.command {
        Command::Completions { .. } | Command::Man => Ok(()),
        Command::Gen(args) => gen_command(&args, json),
        Command::Check(args) => check_command(&args, instance, timeout, json),
        Command::Upload(args) => upload_command(&args, &mut connect()?, json),
        Command::Start { id } => {
            let mut request = ClientRequest::new(RequestKind::Start, 0, 0);
            request.trajectory_id = id;
            let response = connect()?.call_accepted(request)?;
            print_response(&response, json);
            Ok(())
        }
        Command::Stop => simple(&mut connect()?, RequestKind::Stop, json),
        Command::Hold => simple(&mut connect()?, RequestKind::Hold, json),
        Command::Resume => simple(&mut connect()?, RequestKind::Resume, json),
        Command::Estop => simple(&mut connect()?, RequestKind::EStop, json),
        Command::Reset => simple(&mut connect()?, RequestKind::ResetFault, json),
        Command::Dump => {
            // The daemon writes the file after its post-trigger window: "written" only once
            // `status` names it; a failure of the recorder meanwhile is an error (exit 1).
            let mut daemon = connect()?;
            let response = daemon.simple(RequestKind::Dump)?;
            let path = response.status.recorder_path().to_string();
            let failures_before = response.status.recorder_failures;
            let deadline = Instant::now() + Duration::from_secs(60);
            loop {
                let status = daemon.status()?;
                if status.recorder_path() == path {
                    break;
                }
                if status.recorder_failures > failures_before {
                    anyhow::bail!(
                        "flight recorder: {path} was not written (the daemon's log says why; \
                         {} recorder failures so far)",
                        status.recorder_failures
                    );
                }
                if Instant::now() >= deadline {
                    anyhow::bail!("flight recorder: {path} was not written within 60 s");
                }
                std::thread::sleep(Duration::from_millis(50));
            }
            report(
                json,
                json!({"accepted": true, "path": path, "message": response.message()}),
                &format!("flight recorder written to {path}"),
            );
            Ok(())
        }
        Command::Status { wait, until_idle } => {
            let status = match wait {
                None => connect()?.status()?,
                Some(wait) => wait_for_daemon(&connect, wait, until_idle)?,
            };
            report(json, status_json(&status), &status_text(&status));
            Ok(())
        }
        Command::SetParams(args) => {
            let request = set_params_request(&args)?;
            let response = connect()?.call_accepted(request)?;
            print_response(&response, json);
            Ok(())
        }
        Command::Stream(args) => stream_command(&args, &mut connect()?, json),
        Command::Watch(args) => {
            // The daemon's names, as `record` takes them; --joints only overrides.
            let names = match args.joints {
                Some(names) => names,
                None => DaemonInfo::ask(&mut connect()?)?.joints,
            };
            let stop = live::WatchStop {
                duration: args.duration,
                snapshots: args.count,
            };
            live::watch(instance, &names, stop, json)
        }
        Command::Foxglove(args) => {
            let arm = arm_of(&args.links)?;
            let names = match args.joints {
                Some(names) => names,
                None => DaemonInfo::ask(&mut connect()?)?.joints,
            };
            foxglove::serve(instance, &args.host, args.port, &names, Some(arm))
        }
        Command::Record(args) => {
            let arm = arm_of(&args.links)?;
            let names = match args.joints {
                Some(names) => names,
                None => DaemonInfo::ask(&mut connect()?)?.joints,
            };
            let summary = live::record(
                instance,
                &args.out,
                &names,
                Some(arm),
                live::RecordStop {
                    duration: args.duration,
                    cycles: args.cycles,
                    until_idle: args.until_idle,
                    tail_cycles: args.tail,
                    silence_timeout: args.silence_timeout,
                    start_timeout: Duration::from_secs(3600),
                },
                || {
                    if args.start {
                        let request = ClientRequest::new(RequestKind::Start, 0, 0);
                        connect()?.call_accepted(request)?;
                    }
                    Ok(())
                },
            )?;
            let text = format!(
                "recorded {} frames (cycles {}..{}) to {}: {} cycles missing in {} gaps, daemon \
                 telemetry drops {}, overruns {}, ended by {}",
                summary.frames,
                summary.first_cycle.unwrap_or(0),
                summary.last_cycle.unwrap_or(0),
                summary.out,
                summary.missing_cycles,
                summary.gaps,
                summary.daemon_drops,
                summary.overruns,
                summary.ended_by
            );
            report(json, serde_json::to_value(&summary)?, &text);
            record_verdict(&summary)
        }
        Command::Plot(args) => plot_command(&args, json),
        Command::Demo(args) => demo::run(&args, instance, json, timeout),
    }
}

/// A recording that lost cycles, or whose daemon stopped sending, is a failure (exit 1) that
/// says how much is missing; the file holds what arrived.
fn record_verdict(summary: &live::RecordSummary) -> anyhow::Result<()> {
    let mut problems = Vec::new();
    if summary.missing_cycles > 0 {
        problems.push(format!(
            "{} cycles were lost in {} gaps before reaching this recorder",
            summary.missing_cycles, summary.gaps
        ));
    }
    if summary.ended_by == "silence" {
        problems.push(format!(
            "the daemon stopped sending telemetry after cycle {} (did tdcimd die?)",
            summary.last_cycle.unwrap_or(0)
        ));
    }
    if problems.is_empty() {
        return Ok(());
    }
    Err(anyhow::anyhow!(
        "record: {}; {} is incomplete ({} frames)",
        problems.join(", and "),
        summary.out,
        summary.frames
    ))
}

/// What the daemon tells a client about its joints: names in order, the limits an upload is
/// checked against and its capacity.
struct DaemonInfo {
    joints: Vec<String>,
    limits: Limits,
    max_points: usize,
}

impl DaemonInfo {
    fn ask(daemon: &mut Daemon) -> anyhow::Result<DaemonInfo> {
        let response = daemon.call_accepted(ClientRequest::new(RequestKind::Status, 0, 0))?;
        let n_joints = response.header.n_joints as usize;
        let status = &response.status;
        let joints: Vec<String> = (0..n_joints.min(MAX_JOINTS))
            .map(|joint_idx| status.joint_name(joint_idx).to_string())
            .collect();
        if n_joints == 0 || n_joints > MAX_JOINTS || joints.iter().any(String::is_empty) {
            anyhow::bail!(
                "tdcimd reports {n_joints} joints without names (`{}`); client and daemon do \
                 not match, install both from one release",
                joints.join(",")
            );
        }
        let mut limits = Limits::UNLIMITED;
        limits.q_min_rad[..n_joints].copy_from_slice(&status.position_min_rad[..n_joints]);
        limits.q_max_rad[..n_joints].copy_from_slice(&status.position_max_rad[..n_joints]);
        limits.qd_max_rad_s[..n_joints].copy_from_slice(&status.velocity_limit_rad_s[..n_joints]);
        limits.qdd_max_rad_s2[..n_joints]
            .copy_from_slice(&status.acceleration_limit_rad_s2[..n_joints]);
        limits.jerk_max_rad_s3[..n_joints].copy_from_slice(&status.jerk_limit_rad_s3[..n_joints]);
        Ok(DaemonInfo {
            joints,
            limits,
            max_points: (status.max_trajectory_points as usize).max(2),
        })
    }

    /// The target for a file to upload or stream: the daemon's joints (`--joints`, if given,
    /// must equal them), its limits tightened by the command's own.
    fn target(&self, args: &LimitArgs) -> anyhow::Result<Target> {
        if let Some(names) = &args.joints
            && names != &self.joints
        {
            return Err(fail_rejected(format!(
                "--joints {} differs from the joints the daemon drives ({}); leave --joints \
                 out to use the daemon's",
                names.join(","),
                self.joints.join(", ")
            )));
        }
        let mut limits = self.limits;
        tighten(&mut limits, args, self.joints.len())?;
        Ok(Target {
            joints: self.joints.clone(),
            source: "the daemon drives".into(),
            limits,
            max_points: self.max_points,
        })
    }
}

/// Lowers `limits` to the command's `--max-velocity` / `--max-acceleration` where smaller.
fn tighten(limits: &mut Limits, args: &LimitArgs, n_joints: usize) -> anyhow::Result<()> {
    let own = limits_from(args, n_joints)?;
    for joint_idx in 0..n_joints {
        limits.qd_max_rad_s[joint_idx] =
            limits.qd_max_rad_s[joint_idx].min(own.qd_max_rad_s[joint_idx]);
        limits.qdd_max_rad_s2[joint_idx] =
            limits.qdd_max_rad_s2[joint_idx].min(own.qdd_max_rad_s2[joint_idx]);
    }
    Ok(())
}

/// Reads and checks a trajectory file for `target` (see [`trajfile::prepare`]).
fn load_traj(path: &Path, target: &Target) -> anyhow::Result<TrajFile> {
    let bytes = input::read_file_bounded(
        path,
        target.max_bytes(),
        &format!("{} points", target.max_points),
    )?;
    Ok(trajfile::prepare(
        &path.display().to_string(),
        &bytes,
        Format::of_path(path),
        target,
    )?)
}

/// `check`: exactly the checks of `upload`, against the daemon's joints, limits and capacity
/// (asked from the running daemon), or offline against `--joints` and `--max-points`.
fn check_command(
    args: &CheckArgs,
    instance: &str,
    timeout: Duration,
    json: bool,
) -> anyhow::Result<()> {
    let (target, against) = match &args.limits.joints {
        Some(names) => {
            if names.is_empty() || names.len() > MAX_JOINTS || names.iter().any(String::is_empty) {
                return Err(fail_rejected(format!(
                    "--joints needs 1..={MAX_JOINTS} non-empty names, comma separated"
                )));
            }
            let mut limits = Limits::UNLIMITED;
            tighten(&mut limits, &args.limits, names.len())?;
            let max_points = args
                .max_points
                .unwrap_or(trajfile::DEFAULT_MAX_POINTS)
                .max(2);
            (
                Target {
                    joints: names.clone(),
                    source: "--joints gives".into(),
                    limits,
                    max_points,
                },
                format!(
                    "offline: joints from --joints, capacity {max_points} points, only the limits \
                     given here"
                ),
            )
        }
        None => {
            let mut daemon = Daemon::connect(instance, timeout).map_err(|error| {
                if exit_code_of(&error) == exit::EXIT_UNREACHABLE {
                    fail_rejected(format!(
                        "check maps the file's columns by the daemon's joint names: give them \
                         with --joints a,b (offline), or start tdcimd so that check can ask it \
                         ({error:#})"
                    ))
                } else {
                    error
                }
            })?;
            let info = DaemonInfo::ask(&mut daemon)?;
            let target = info.target(&args.limits)?;
            let against = format!(
                "checked against tdcimd: joints, limits, capacity {} points",
                target.max_points
            );
            (target, against)
        }
    };
    let file = load_traj(&args.file, &target)?;
    report(
        json,
        json!({"ok": true, "points": file.points.len(), "joints": file.joints,
               "against": against}),
        &format!(
            "{}: {} points, {} joints ({}), valid ({against}; the start position is checked at \
             upload)",
            args.file.display(),
            file.points.len(),
            file.n_joints(),
            file.joints.join(", ")
        ),
    );
    Ok(())
}

fn report(json: bool, value: serde_json::Value, text: &str) {
    if json {
        tdcim_client::outln!("{value}");
    } else {
        tdcim_client::outln!("{text}");
    }
}

fn print_response(response: &ClientResponse, json: bool) {
    let kind = RequestKind::from_u32(response.kind).map_or("?", RequestKind::name);
    report(
        json,
        json!({"accepted": response.is_accepted(), "kind": kind, "message": response.message(),
               "status": status_json(&response.status)}),
        &format!(
            "{kind}: accepted{}{}\n{}",
            if response.message().is_empty() {
                ""
            } else {
                ": "
            },
            response.message(),
            status_text(&response.status)
        ),
    );
}

fn simple(daemon: &mut Daemon, kind: RequestKind, json: bool) -> anyhow::Result<()> {
    let response = daemon.simple(kind)?;
    print_response(&response, json);
    Ok(())
}

fn limits_from(args: &LimitArgs, n_joints: usize) -> anyhow::Result<Limits> {
    let mut limits = Limits::UNLIMITED;
    if let Some(values) = &args.max_velocity {
        let values = per_joint("max-velocity", values, n_joints)
            .map_err(|e| fail_rejected(e.to_string()))?;
        limits.qd_max_rad_s[..n_joints].copy_from_slice(&values);
    }
    if let Some(values) = &args.max_acceleration {
        let values = per_joint("max-acceleration", values, n_joints)
            .map_err(|e| fail_rejected(e.to_string()))?;
        limits.qdd_max_rad_s2[..n_joints].copy_from_slice(&values);
    }
    Ok(limits)
}

/// `": message"`, or nothing for an empty message.
fn suffix(message: &str) -> String {
    if message.is_empty() {
        String::new()
    } else {
        format!(": {message}")
    }
}

fn new_trajectory_id() -> u32 {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|elapsed| elapsed.subsec_nanos() ^ (elapsed.as_secs() as u32).rotate_left(7))
        .unwrap_or(1);
    (nanos ^ std::process::id()) | 1
}

fn upload_command(args: &UploadArgs, daemon: &mut Daemon, json: bool) -> anyhow::Result<()> {
    let target = DaemonInfo::ask(daemon)?.target(&args.limits)?;
    let file = load_traj(&args.file, &target)?;
    let id = args.id.unwrap_or_else(new_trajectory_id);
    let flags = if args.queue {
        UPLOAD_FLAG_QUEUE
    } else if args.splice {
        UPLOAD_FLAG_SPLICE
    } else {
        0
    };
    let mut response = daemon.upload(&file, id, flags)?;
    // With a flag the daemon starts, queues or splices it itself.
    let started = flags != 0 || args.start;
    let text = if args.start {
        let mut request = ClientRequest::new(RequestKind::Start, 0, 0);
        request.trajectory_id = id;
        // The commit's message says how to start it; after the start, the start's answer is
        // the one that tells what happened.
        response = daemon.call_accepted(request)?;
        format!(
            "uploaded and started trajectory {id} ({} points){}",
            file.points.len(),
            suffix(response.message())
        )
    } else if flags != 0 {
        format!(
            "uploaded trajectory {id} ({} points){}",
            file.points.len(),
            suffix(response.message())
        )
    } else {
        format!(
            "uploaded trajectory {id} ({} points); run it with `tdcim-client start --id {id}`",
            file.points.len()
        )
    };
    report(
        json,
        json!({"accepted": true, "trajectory_id": id, "points": file.points.len(),
               "started": started, "message": response.message()}),
        &text,
    );
    Ok(())
}

fn set_params_request(args: &SetParamsArgs) -> anyhow::Result<ClientRequest> {
    let lists = [
        ("mbar", &args.mbar, PARAM_MBAR),
        ("kd", &args.kd, PARAM_KD),
        ("kp", &args.kp, PARAM_KP),
        ("torque-limit", &args.torque_limit, PARAM_TORQUE_LIMIT),
    ];
    let mut n_joints: Option<usize> = None;
    for (name, values, _) in &lists {
        if let Some(values) = values {
            if values.is_empty() || values.len() > MAX_JOINTS {
                return Err(fail_rejected(format!(
                    "--{name} needs 1..={MAX_JOINTS} values, one per joint"
                )));
            }
            match n_joints {
                Some(n) if n != values.len() => {
                    return Err(fail_rejected(format!(
                        "--{name} has {} values, the other lists {n}; give one value per joint \
                         everywhere",
                        values.len()
                    )));
                }
                _ => n_joints = Some(values.len()),
            }
        }
    }
    let mut request = ClientRequest::new(RequestKind::SetParams, 0, n_joints.unwrap_or(0) as u16);
    for (_, values, bit) in &lists {
        if let Some(values) = values {
            let target = match *bit {
                PARAM_MBAR => &mut request.params.mbar,
                PARAM_KD => &mut request.params.kd_per_s,
                PARAM_KP => &mut request.params.kp_per_s2,
                _ => &mut request.params.torque_limit_nm,
            };
            target[..values.len()].copy_from_slice(values);
            request.param_mask |= bit;
        }
    }
    if let Some(cutoff) = args.tde_cutoff {
        request.params.tde_cutoff_hz = cutoff;
        request.param_mask |= PARAM_TDE_CUTOFF;
    }
    if let Some(controller) = &args.controller {
        request.params.controller = match controller.as_str() {
            "pd" => CONTROLLER_PD,
            "tdc" => CONTROLLER_TDC,
            "tdcim" => CONTROLLER_TDCIM,
            other => {
                return Err(fail_rejected(format!(
                    "--controller {other}: expected tdc, tdcim or pd"
                )));
            }
        };
        request.param_mask |= PARAM_CONTROLLER;
    }
    if request.param_mask == 0 {
        return Err(fail_rejected(
            "nothing to set; give --mbar, --kd, --kp, --torque-limit, --tde-cutoff or --controller",
        ));
    }
    Ok(request)
}

fn gen_command(args: &GenArgs, json: bool) -> anyhow::Result<()> {
    let reject = |error: anyhow::Error| fail_rejected(format!("{error:#}"));
    let file = match args.kind {
        GenKind::Circle => {
            let joints = args
                .joints
                .clone()
                .unwrap_or_else(|| vec!["shoulder".into(), "elbow".into()]);
            if args.center.len() != 2 || args.links.len() != 2 {
                return Err(fail_rejected(
                    "--center and --links take two values each (x,y; l1,l2)",
                ));
            }
            let elbow = match args.elbow.as_str() {
                "left" => Elbow::Left,
                "right" => Elbow::Right,
                other => {
                    return Err(fail_rejected(format!(
                        "--elbow {other}: expected left or right"
                    )));
                }
            };
            let params = CircleParams {
                links_m: [args.links[0], args.links[1]],
                center_m: [args.center[0], args.center[1]],
                radius_m: args.radius,
                period_s: args.period,
                start_angle_rad: args.start_angle,
                elbow,
            };
            generate::circle(&params, &joints, args.rate).map_err(reject)?
        }
        GenKind::Sine | GenKind::P2p | GenKind::Hold => {
            let first_list = match args.kind {
                GenKind::Sine => &args.amplitude,
                GenKind::P2p => &args.to,
                _ => &args.q,
            };
            let n_joints = args
                .joints
                .as_ref()
                .map(Vec::len)
                .or_else(|| first_list.as_ref().map(Vec::len))
                .ok_or_else(|| {
                    fail_rejected(match args.kind {
                        GenKind::Sine => "sine needs --amplitude (and --frequency)",
                        GenKind::P2p => "p2p needs --from and --to",
                        _ => "hold needs --q",
                    })
                })?;
            let joints = args
                .joints
                .clone()
                .unwrap_or_else(|| default_joint_names(n_joints));
            let list = |name: &str, values: &Option<Vec<f64>>, default: Option<f64>| match (
                values, default,
            ) {
                (Some(values), _) => per_joint(name, values, n_joints).map_err(reject),
                (None, Some(default)) => Ok(vec![default; n_joints]),
                (None, None) => Err(fail_rejected(format!("--{name} is required"))),
            };
            let spec = match args.kind {
                GenKind::Sine => TrajectorySpec::Sine {
                    offset_rad: list("offset", &args.offset, Some(0.0))?,
                    amplitude_rad: list("amplitude", &args.amplitude, None)?,
                    frequency_hz: list("frequency", &args.frequency, None)?,
                    duration_s: args.duration,
                },
                GenKind::P2p => TrajectorySpec::P2p {
                    from_rad: list("from", &args.from, None)?,
                    to_rad: list("to", &args.to, None)?,
                    duration_s: args.duration,
                },
                _ => TrajectorySpec::Hold {
                    q_rad: list("q", &args.q, None)?,
                },
            };
            generate::sample_spec(&spec, &joints, args.rate, args.duration).map_err(reject)?
        }
    };
    match &args.out {
        Some(path) => {
            std::fs::write(path, file.to_text(Format::of_path(path)))
                .with_context(|| format!("cannot write {}", path.display()))?;
            report(
                json,
                json!({"out": path.display().to_string(), "points": file.points.len(),
                       "joints": file.joints}),
                &format!(
                    "wrote {} points for {} to {}",
                    file.points.len(),
                    file.joints.join(", "),
                    path.display()
                ),
            );
        }
        None => tdcim_client::out!(
            "{}",
            file.to_text(if json { Format::Json } else { Format::Csv })
        ),
    }
    Ok(())
}

/// Most points of a stream file sent with `--rate` (it is interpolated as a whole, so it is
/// read whole: 100 000 points are 100 s at 1 kHz).
const STREAM_FILE_MAX_POINTS: usize = 100_000;

fn stream_command(args: &StreamArgs, daemon: &mut Daemon, json: bool) -> anyhow::Result<()> {
    let info = DaemonInfo::ask(daemon)?;
    let limit_args = LimitArgs {
        max_velocity: None,
        max_acceleration: None,
        joints: args.joints.clone(),
    };
    let target = info.target(&limit_args)?;
    let n_joints = target.joints.len() as u16;
    let mut n_sent = 0u64;
    let started = Instant::now();
    let mut send = |daemon: &mut Daemon, point: &trajfile::FilePoint| -> anyhow::Result<()> {
        let mut request = ClientRequest::new(RequestKind::StreamSetpoint, 0, n_joints);
        request.n_points = 1;
        request.points[0] = channel::to_traj_point(point);
        daemon.call_accepted(request)?;
        n_sent += 1;
        Ok(())
    };
    let source_name = if args.source == "-" {
        "stdin".to_string()
    } else {
        args.source.clone()
    };
    let in_source = |failure: exit::Failure| exit::Failure {
        code: failure.code,
        message: format!("{source_name}: {}", failure.message),
    };
    match (args.source.as_str(), args.rate) {
        (_, Some(rate)) if args.source != "-" => {
            // Resampled through the file's spline: the file is checked whole, as an upload.
            let mut file_target = target.clone();
            file_target.max_points = STREAM_FILE_MAX_POINTS;
            let file = load_traj(Path::new(&args.source), &file_target)?;
            let mut stream = trajfile::SetpointStream::from_target(&target);
            let mut result = Ok(());
            resample(&file, rate, |point| {
                if result.is_err() {
                    return;
                }
                result = stream
                    .accept(&point)
                    .map_err(|message| {
                        fail_rejected(format!(
                            "{source_name}: resampled at t = {} s: {message}",
                            point.t
                        ))
                    })
                    .and_then(|()| {
                        let due = started
                            + Duration::from_secs_f64((point.t - file.points[0].t).max(0.0));
                        let now = Instant::now();
                        if due > now {
                            std::thread::sleep(due - now);
                        }
                        send(daemon, &point)
                    });
            })?;
            result?;
        }
        _ => {
            // Line by line, each sent as soon as it is read and checked (a file at its own
            // times, stdin as it comes, rate-limited by --rate).
            let reader: Box<dyn std::io::BufRead> = if args.source == "-" {
                Box::new(std::io::stdin().lock())
            } else {
                let file = std::fs::File::open(&args.source)
                    .with_context(|| format!("cannot read {}", args.source))?;
                Box::new(std::io::BufReader::new(file))
            };
            let from_file = args.source != "-";
            let mut lines = input::BoundedLines::new(reader);
            let mut stream = None;
            let min_gap = args.rate.map(|rate| Duration::from_secs_f64(1.0 / rate));
            let mut last_sent: Option<Instant> = None;
            let mut t0: Option<f64> = None;
            while let Some((line_no, line)) = lines.next_line().map_err(in_source)? {
                let trimmed = line.trim();
                if trimmed.is_empty() || trimmed.starts_with('#') {
                    continue;
                }
                let Some(stream) = stream.as_mut() else {
                    stream = Some(
                        trajfile::SetpointStream::new(line_no, &line, &target)
                            .map_err(in_source)?,
                    );
                    continue;
                };
                let point = stream.point(line_no, &line).map_err(in_source)?;
                let due = if from_file && min_gap.is_none() {
                    let t0 = *t0.get_or_insert(point.t);
                    Some(started + Duration::from_secs_f64((point.t - t0).max(0.0)))
                } else {
                    match (min_gap, last_sent) {
                        (Some(gap), Some(last)) => Some(last + gap),
                        _ => None,
                    }
                };
                if let Some(due) = due {
                    let now = Instant::now();
                    if due > now {
                        std::thread::sleep(due - now);
                    }
                }
                send(daemon, &point)?;
                last_sent = Some(Instant::now());
            }
            if stream.is_none() {
                return Err(fail_rejected(format!(
                    "{source_name} is empty; expected a header `t,<joints>`"
                )));
            }
        }
    }
    report(
        json,
        json!({"sent": n_sent, "seconds": started.elapsed().as_secs_f64()}),
        &format!(
            "streamed {n_sent} setpoints in {:.3} s; the daemon holds the last one",
            started.elapsed().as_secs_f64()
        ),
    );
    Ok(())
}

/// Samples the file's spline at `rate_hz`, one point at a time (nothing is collected, so a
/// long file at a high rate costs no memory).
fn resample(
    file: &TrajFile,
    rate_hz: f64,
    mut each: impl FnMut(trajfile::FilePoint),
) -> anyhow::Result<()> {
    if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= 10_000.0) {
        return Err(fail_rejected(format!(
            "--rate {rate_hz}: expected 0 < rate <= 10000 Hz"
        )));
    }
    let n_joints = file.n_joints();
    let mut spline = JointSpline::with_capacity(file.points.len(), n_joints);
    spline
        .fill(
            &file.knots(),
            &Limits::UNLIMITED,
            &FillOptions {
                interpolation: file.interpolation(),
                knot_joints: n_joints,
            },
            &Start::Unchecked,
        )
        .map_err(|reject| fail_rejected(reject.named(&file.joints).to_string()))?;
    let mut sample = ReferenceSample::ZERO;
    for t in resample_times(spline.start_t_s(), spline.end_t_s(), rate_hz) {
        spline.sample(t, &mut sample);
        each(trajfile::FilePoint {
            t,
            q: sample.q_rad[..n_joints].to_vec(),
            qd: Some(sample.qd_rad_s[..n_joints].to_vec()),
        });
    }
    Ok(())
}

/// Closest two setpoints of a stream may be, s (the daemon's `stream::MIN_SETPOINT_STEP_S`).
const MIN_SETPOINT_STEP_S: f64 = 1e-6;

/// The instants of a resampled stream: `start + k / rate` while at least
/// [`MIN_SETPOINT_STEP_S`] before `end`, then `end` itself (a duration that is a whole number
/// of periods plus float noise made the last step land 1e-16 s after the one before, which the
/// daemon refuses).
fn resample_times(start_s: f64, end_s: f64, rate_hz: f64) -> impl Iterator<Item = f64> {
    let n_regular = ((end_s - start_s - MIN_SETPOINT_STEP_S) * rate_hz).floor();
    let n_regular = if n_regular.is_finite() && n_regular >= 0.0 {
        n_regular as u64 + 1
    } else {
        0
    };
    (0..n_regular)
        .map(move |step| start_s + step as f64 / rate_hz)
        .chain(std::iter::once(end_s))
}

fn plot_command(args: &PlotArgs, json: bool) -> anyhow::Result<()> {
    if args.links.len() != 2 {
        return Err(fail_rejected("--links takes two values, l1,l2 (m)"));
    }
    let mut runs = Vec::new();
    for (idx, path) in args.runs.iter().enumerate() {
        let label = match &args.labels {
            Some(labels) => labels
                .get(idx)
                .cloned()
                .unwrap_or_else(|| format!("run {idx}")),
            None => path
                .file_stem()
                .and_then(|stem| stem.to_str())
                .unwrap_or("run")
                .to_string(),
        };
        runs.push(plot::Run::read(path, &label)?);
    }
    let title = args.title.clone().unwrap_or_else(|| {
        let labels: Vec<&str> = runs.iter().map(|run| run.label.as_str()).collect();
        format!("tdcim run: {}", labels.join(" vs "))
    });
    plot::plot(
        &runs,
        &plot::PlotOptions {
            title,
            links_m: [args.links[0], args.links[1]],
            xy: !args.no_xy,
            size_px: (1600, 1000),
        },
        &args.out,
    )?;
    let maxima: Vec<serde_json::Value> = runs
        .iter()
        .map(|run| {
            json!({"label": run.label, "joints": run.joints, "max_abs_error_deg": run.max_abs_error_deg()})
        })
        .collect();
    report(
        json,
        json!({"out": args.out.display().to_string(), "runs": maxima}),
        &format!("wrote {}", args.out.display()),
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every option that takes numbers (one, or a comma-separated list) takes negative ones:
    /// its value parser then says what is wrong with the value, never clap's "unexpected
    /// argument '-0'". Walks every subcommand, so a new option cannot forget it.
    #[test]
    fn every_numeric_option_takes_a_leading_minus() {
        use clap::CommandFactory;
        use std::any::TypeId;
        fn walk(command: &clap::Command, path: &str, numeric: &mut Vec<String>) {
            for arg in command.get_arguments() {
                let type_id = arg.get_value_parser().type_id();
                if type_id == TypeId::of::<f64>() || type_id == TypeId::of::<std::time::Duration>()
                {
                    numeric.push(format!("{path} --{}", arg.get_id()));
                    let list = arg.get_value_delimiter().is_some();
                    assert!(
                        if list {
                            arg.is_allow_hyphen_values_set()
                        } else {
                            arg.is_allow_negative_numbers_set() || arg.is_allow_hyphen_values_set()
                        },
                        "{path} --{}: a leading minus would be taken for an option",
                        arg.get_id()
                    );
                }
            }
            for sub in command.get_subcommands() {
                walk(sub, &format!("{path} {}", sub.get_name()), numeric);
            }
        }
        let mut numeric = Vec::new();
        walk(&Cli::command(), "tdcim-client", &mut numeric);
        assert!(
            numeric.len() >= 20,
            "the walk found the numeric options: {numeric:?}"
        );
        let cli = Cli::try_parse_from([
            "tdcim-client",
            "gen",
            "sine",
            "--offset",
            "-0.0016,0.002",
            "--amplitude",
            "-0.1,0.1",
            "--start-angle",
            "-1.5",
        ])
        .expect("negative numbers parse");
        let Command::Gen(args) = cli.command else {
            panic!("gen");
        };
        assert_eq!(args.offset, Some(vec![-0.0016, 0.002]));
        assert_eq!(args.amplitude, Some(vec![-0.1, 0.1]));
        assert_eq!(args.start_angle, -1.5);
        let error = Cli::try_parse_from(["tdcim-client", "gen", "circle", "--radius", "-0.01"])
            .err()
            .expect("a negative radius is refused")
            .to_string();
        assert!(
            error.contains("invalid value '-0.01' for '--radius <RADIUS>': -0.01 is invalid, expected a finite number > 0"),
            "{error}"
        );
    }

    /// The resampled instants keep the rate and end on the end, never closer than the
    /// daemon's minimum step (0.3 s at 1 kHz used to end 0.30000000000000004 s after 0.3).
    #[test]
    fn resampled_instants_end_on_the_end_and_keep_the_minimum_step() {
        for (start, end, rate) in [
            (0.0, 0.3, 1000.0),
            (0.0, 0.1 + 0.2, 1000.0),
            (1.0, 1.0, 100.0),
            (0.0, 1.0000005, 1000.0),
            (0.25, 4.25, 250.0),
        ] {
            let times: Vec<f64> = resample_times(start, end, rate).collect();
            assert_eq!(times.first(), Some(&start.min(end)), "{start} {end} {rate}");
            assert_eq!(times.last(), Some(&end), "{start} {end} {rate}");
            for pair in times.windows(2) {
                let step = pair[1] - pair[0];
                assert!(
                    step >= MIN_SETPOINT_STEP_S && step <= 1.0 / rate + 1e-6,
                    "{start} {end} {rate}: step {step}"
                );
            }
        }
        assert_eq!(resample_times(0.0, 0.3, 1000.0).count(), 301);
    }
}
