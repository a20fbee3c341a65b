//! `tdcim-client`: the operator's tool for tdcimd — trajectory files and generators, the
//! command channel (upload, start, stop, hold, resume, E-stop, reset, status, parameters,
//! streaming, dump), live telemetry (`watch`, `record`), the paper's figures (`plot`) and the
//! end-to-end `demo`.
//!
//! Exit codes: 0 success, 1 other failure, 2 rejected input, 3 daemon unreachable. Every
//! command takes `--json` for machine-readable output.
#![forbid(unsafe_code)]

mod channel;
mod demo;
mod exit;
mod generate;
mod live;
mod plot;
mod telemetry;
mod trajfile;

use std::io::BufRead;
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
use crate::trajfile::{Format, TrajFile, csv_point_line};

#[derive(Parser)]
#[command(
    name = "tdcim-client",
    version,
    about = "Operator tool for tdcimd: trajectories, commands, live telemetry, recordings, plots",
    long_about = "Operator tool for tdcimd.\n\nFirst run: `tdcim-client demo` starts the plant \
                  simulator and the daemon for the paper's SCARA, runs the circle with TDC and \
                  TDCIM and prints the Table III analogue.\n\nExit codes: 0 success, 1 other \
                  failure, 2 rejected input, 3 daemon unreachable."
)]
struct Cli {
    /// Daemon instance (service prefix; empty for the default instance).
    #[arg(long, global = true, default_value = "")]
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
    Status,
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
    /// Plot run CSVs: tracking error, torque, and the SCARA XY path.
    Plot(PlotArgs),
    /// Run the paper's SCARA circle with TDC and TDCIM over shared memory and compare.
    Demo(demo::DemoArgs),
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
    #[arg(long, default_value_t = 100.0)]
    rate: f64,
    /// Joint names, comma separated (default: shoulder,elbow for the circle, else j0,j1,...).
    #[arg(long, value_delimiter = ',')]
    joints: Option<Vec<String>>,
    /// Circle centre x,y (m).
    #[arg(long, value_delimiter = ',', default_values_t = [0.35, 0.2])]
    center: Vec<f64>,
    /// Circle radius (m).
    #[arg(long, default_value_t = 0.01)]
    radius: f64,
    /// Circle lap time (s).
    #[arg(long, default_value_t = 4.0)]
    period: f64,
    /// Link lengths l1,l2 (m).
    #[arg(long, value_delimiter = ',', default_values_t = [0.35, 0.2])]
    links: Vec<f64>,
    /// Circle start angle (rad).
    #[arg(long, default_value_t = 0.0)]
    start_angle: f64,
    /// Elbow branch: left (positive elbow angle) or right.
    #[arg(long, default_value = "left")]
    elbow: String,
    /// Sine amplitude per joint (rad).
    #[arg(long, value_delimiter = ',')]
    amplitude: Option<Vec<f64>>,
    /// Sine frequency per joint (Hz).
    #[arg(long, value_delimiter = ',')]
    frequency: Option<Vec<f64>>,
    /// Sine centre per joint (rad).
    #[arg(long, value_delimiter = ',')]
    offset: Option<Vec<f64>>,
    /// p2p start per joint (rad).
    #[arg(long, value_delimiter = ',')]
    from: Option<Vec<f64>>,
    /// p2p end per joint (rad).
    #[arg(long, value_delimiter = ',')]
    to: Option<Vec<f64>>,
    /// Hold positions per joint (rad).
    #[arg(long, value_delimiter = ',')]
    q: Option<Vec<f64>>,
    /// Duration (s) of sine, p2p and hold.
    #[arg(long, default_value_t = 2.0)]
    duration: f64,
}

#[derive(Args)]
struct LimitArgs {
    /// Velocity limit per joint (rad/s; one value for all).
    #[arg(long, value_delimiter = ',')]
    max_velocity: Option<Vec<f64>>,
    /// Acceleration limit per joint (rad/s²).
    #[arg(long, value_delimiter = ',')]
    max_acceleration: Option<Vec<f64>>,
}

#[derive(Args)]
struct CheckArgs {
    /// Trajectory file.
    file: PathBuf,
    #[command(flatten)]
    limits: LimitArgs,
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
    #[arg(long, value_delimiter = ',')]
    mbar: Option<Vec<f64>>,
    /// Derivative gain per joint (1/s).
    #[arg(long, value_delimiter = ',')]
    kd: Option<Vec<f64>>,
    /// Proportional gain per joint (1/s²).
    #[arg(long, value_delimiter = ',')]
    kp: Option<Vec<f64>>,
    /// Torque limit per joint (Nm).
    #[arg(long, value_delimiter = ',')]
    torque_limit: Option<Vec<f64>>,
    /// Delay-estimate low-pass cut-off (Hz; 0 disables it).
    #[arg(long)]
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
    #[arg(long)]
    rate: Option<f64>,
}

#[derive(Args)]
struct WatchArgs {
    /// Joint names for the display (default j0, j1, ...).
    #[arg(long, value_delimiter = ',')]
    joints: Option<Vec<String>>,
    /// Stop after this long (default: until Ctrl-C).
    #[arg(long, value_parser = parse_duration)]
    duration: Option<Duration>,
}

#[derive(Args)]
struct RecordArgs {
    /// Output: .mcap (Foxglove, PlotJuggler) or .csv.
    #[arg(long)]
    out: PathBuf,
    /// Daemon time to record (frame deadlines), e.g. 10s, 500ms; default until Ctrl-C.
    #[arg(long, value_parser = parse_duration)]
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
    /// Joint names for the columns (default j0, j1, ...; the daemon config's names).
    #[arg(long, value_delimiter = ',')]
    joints: Option<Vec<String>>,
    /// Give up when no frame arrives for this long.
    #[arg(long, default_value = "3s", value_parser = parse_duration)]
    silence_timeout: Duration,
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
    #[arg(long, value_delimiter = ',', default_values_t = [0.35, 0.2])]
    links: Vec<f64>,
    /// Figure title.
    #[arg(long)]
    title: Option<String>,
    /// Skip the XY panels even for 2 joints.
    #[arg(long)]
    no_xy: bool,
}

/// Parses `10s`, `500ms`, `2m`, `1.5` (seconds).
fn parse_duration(text: &str) -> Result<Duration, String> {
    let text = text.trim();
    let (number, scale) = if let Some(ms) = text.strip_suffix("ms") {
        (ms, 1e-3)
    } else if let Some(s) = text.strip_suffix('s') {
        (s, 1.0)
    } else if let Some(m) = text.strip_suffix('m') {
        (m, 60.0)
    } else {
        (text, 1.0)
    };
    let value: f64 = number
        .trim()
        .parse()
        .map_err(|_| format!("`{text}` is not a duration (examples: 10s, 500ms, 2m)"))?;
    if !(value.is_finite() && value >= 0.0) {
        return Err(format!("`{text}` must be >= 0"));
    }
    Ok(Duration::from_secs_f64(value * scale))
}

fn main() {
    let cli = Cli::parse();
    let json = cli.json;
    // Before any other iceoryx2 call: join the tdcim domain (root path, prefix).
    if let Err(error) = tdcim_shm_types::setup_domain() {
        eprintln!("tdcim-client: {error}");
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
                println!("{}", json!({"error": message, "exit_code": code}));
            }
            eprintln!("tdcim-client: {message}");
            code
        }
    };
    std::process::exit(code);
}

fn run(cli: Cli) -> anyhow::Result<()> {
    let timeout = Duration::from_millis(cli.timeout_ms);
    let instance = cli.instance.as_str();
    let json = cli.json;
    let connect = || Daemon::connect(instance, timeout);
    match cli.command {
        Command::Gen(args) => gen_command(&args, json),
        Command::Check(args) => {
            let (file, text) = read_traj(&args.file)?;
            let limits = limits_from(&args.limits, file.n_joints())?;
            check_file(&file, &text, &args.file, &limits)?;
            report(
                json,
                json!({"ok": true, "points": file.points.len(), "joints": file.joints}),
                &format!(
                    "{}: {} points, {} joints ({}), valid",
                    args.file.display(),
                    file.points.len(),
                    file.n_joints(),
                    file.joints.join(", ")
                ),
            );
            Ok(())
        }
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
            let response = connect()?.simple(RequestKind::Dump)?;
            report(
                json,
                json!({"accepted": true, "path": response.status.recorder_path(),
                       "message": response.message()}),
                &format!(
                    "flight recorder written to {} ({})",
                    response.status.recorder_path(),
                    response.message()
                ),
            );
            Ok(())
        }
        Command::Status => {
            let status = connect()?.status()?;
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
            let names = args
                .joints
                .unwrap_or_else(|| default_joint_names(MAX_JOINTS));
            live::watch(instance, &names, args.duration, json)
        }
        Command::Record(args) => {
            let names = match args.joints {
                Some(names) => names,
                None => default_joint_names(recorded_joint_count(&mut connect()?)?),
            };
            let summary = live::record(
                instance,
                &args.out,
                &names,
                live::RecordStop {
                    duration: args.duration,
                    cycles: args.cycles,
                    until_idle: args.until_idle,
                    tail_cycles: args.tail,
                    silence_timeout: args.silence_timeout,
                    start_timeout: Duration::from_secs(3600),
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
            if summary.missing_cycles > 0 {
                eprintln!(
                    "tdcim-client: {} cycles were dropped before reaching this recorder; the \
                     file is incomplete (see the gaps above)",
                    summary.missing_cycles
                );
            }
            Ok(())
        }
        Command::Plot(args) => plot_command(&args, json),
        Command::Demo(args) => demo::run(&args, json, timeout),
    }
}

/// The joint count of the daemon, from a status answer's header.
fn recorded_joint_count(daemon: &mut Daemon) -> anyhow::Result<usize> {
    let response = daemon.call(ClientRequest::new(RequestKind::Status, 0, 0))?;
    Ok((response.header.n_joints as usize).clamp(1, MAX_JOINTS))
}

fn report(json: bool, value: serde_json::Value, text: &str) {
    if json {
        println!("{value}");
    } else {
        println!("{text}");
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

fn read_traj(path: &Path) -> anyhow::Result<(TrajFile, String)> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let file = TrajFile::parse(&text, Format::of_path(path))
        .map_err(|error| fail_rejected(format!("{}: {error}", path.display())))?;
    Ok((file, text))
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

/// Runs the spline validation on a file; a rejection names the point, joint, limit and (for a
/// CSV) the line.
fn check_file(file: &TrajFile, text: &str, path: &Path, limits: &Limits) -> anyhow::Result<()> {
    if let Err(reject) = file.check(limits) {
        let location = match (Format::of_path(path), reject.point()) {
            (Format::Csv, Some(point)) => csv_point_line(text, point)
                .map(|line| format!(" (line {line})"))
                .unwrap_or_default(),
            _ => String::new(),
        };
        return Err(fail_rejected(format!(
            "{}{location}: {}; fix the file and retry",
            path.display(),
            reject.named(&file.joints)
        )));
    }
    Ok(())
}

fn new_trajectory_id() -> u32 {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|elapsed| elapsed.subsec_nanos() ^ (elapsed.as_secs() as u32).rotate_left(7))
        .unwrap_or(1);
    (nanos ^ std::process::id()) | 1
}

fn upload_command(args: &UploadArgs, daemon: &mut Daemon, json: bool) -> anyhow::Result<()> {
    let (file, text) = read_traj(&args.file)?;
    let limits = limits_from(&args.limits, file.n_joints())?;
    check_file(&file, &text, &args.file, &limits)?;
    let id = args.id.unwrap_or_else(new_trajectory_id);
    let flags = if args.queue {
        UPLOAD_FLAG_QUEUE
    } else if args.splice {
        UPLOAD_FLAG_SPLICE
    } else {
        0
    };
    let response = daemon.upload(&file, id, flags)?;
    // With a flag the daemon starts, queues or splices it itself.
    let mut started = flags != 0;
    if args.start {
        let mut request = ClientRequest::new(RequestKind::Start, 0, 0);
        request.trajectory_id = id;
        daemon.call_accepted(request)?;
        started = true;
    }
    report(
        json,
        json!({"accepted": true, "trajectory_id": id, "points": file.points.len(),
               "started": started, "message": response.message()}),
        &format!(
            "uploaded trajectory {id} ({} points){}: {}",
            file.points.len(),
            if args.queue || args.splice {
                ""
            } else if started {
                ", started"
            } else {
                "; run it with `tdcim-client start`"
            },
            response.message()
        ),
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
            if let Some(bad) = values.iter().find(|value| !value.is_finite()) {
                return Err(fail_rejected(format!(
                    "--{name}: {bad} is not a finite number"
                )));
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
        None => print!(
            "{}",
            file.to_text(if json { Format::Json } else { Format::Csv })
        ),
    }
    Ok(())
}

fn stream_command(args: &StreamArgs, daemon: &mut Daemon, json: bool) -> anyhow::Result<()> {
    let mut n_sent = 0u64;
    let started = Instant::now();
    let mut send = |daemon: &mut Daemon, point: &trajfile::FilePoint| -> anyhow::Result<()> {
        let mut request = ClientRequest::new(RequestKind::StreamSetpoint, 0, point.q.len() as u16);
        request.n_points = 1;
        request.points[0] = channel::to_traj_point(point);
        daemon.call_accepted(request)?;
        n_sent += 1;
        Ok(())
    };
    if args.source == "-" {
        // Live: each line is sent as soon as it is read (rate-limited by --rate).
        let stdin = std::io::stdin();
        let mut lines = stdin.lock().lines();
        let header = lines
            .next()
            .transpose()?
            .ok_or_else(|| fail_rejected("stdin is empty; expected a header `t,<joints>`"))?;
        let min_gap = args
            .rate
            .map(|rate| Duration::from_secs_f64(1.0 / rate.max(1e-3)));
        let mut last_sent: Option<Instant> = None;
        for (idx, line) in lines.enumerate() {
            let line = line?;
            if line.trim().is_empty() {
                continue;
            }
            let one =
                TrajFile::parse(&format!("{header}\n{line}\n"), Format::Csv).map_err(|error| {
                    fail_rejected(format!("stdin line {}: {}", idx + 2, error.message))
                })?;
            if let (Some(gap), Some(last)) = (min_gap, last_sent) {
                let due = last + gap;
                let now = Instant::now();
                if due > now {
                    std::thread::sleep(due - now);
                }
            }
            send(daemon, &one.points[0])?;
            last_sent = Some(Instant::now());
        }
    } else {
        let path = PathBuf::from(&args.source);
        let (file, text) = read_traj(&path)?;
        check_file(&file, &text, &path, &Limits::UNLIMITED)?;
        let points = match args.rate {
            None => file.points.clone(),
            Some(rate) => resample(&file, rate)?,
        };
        let t0 = points.first().map_or(0.0, |point| point.t);
        for point in &points {
            let due = started + Duration::from_secs_f64((point.t - t0).max(0.0));
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            }
            send(daemon, point)?;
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

/// The file's spline sampled at `rate_hz`.
fn resample(file: &TrajFile, rate_hz: f64) -> anyhow::Result<Vec<trajfile::FilePoint>> {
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
    let n_steps = (spline.duration_s() * rate_hz).ceil() as usize;
    let mut sample = ReferenceSample::ZERO;
    Ok((0..=n_steps)
        .map(|step| {
            let t = (spline.start_t_s() + step as f64 / rate_hz).min(spline.end_t_s());
            spline.sample(t, &mut sample);
            trajfile::FilePoint {
                t,
                q: sample.q_rad[..n_joints].to_vec(),
                qd: Some(sample.qd_rad_s[..n_joints].to_vec()),
            }
        })
        .collect())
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
