//! `demo`: the README's first command. Starts `tdcim-plant-sim serve` and `tdcimd` (found next
//! to this executable) on a private instance for the paper's SCARA, runs the circle once with
//! TDC and once with TDCIM over shared memory (parameters from the scenario's Table II), records
//! both runs, prints the Table III analogue and writes the plots. Its processes are stopped on
//! every exit path, Ctrl-C included.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::Args;
use serde::Serialize;
use tdcim_control::trajectory::Elbow;
use tdcim_shm_types::*;

use crate::channel::{Daemon, client_node};
use crate::exit::{Failure, fail_rejected};
use crate::generate::{CircleParams, circle};
use crate::live::{RecordStop, record};
use crate::plot::{PlotOptions, Run, plot};

/// Options of `demo`.
#[derive(Args)]
pub struct DemoArgs {
    /// Plant scenario (default: scenarios/paper-scara-circle.toml, here or in the repository).
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Daemon configuration (default: daemon/config/paper-scara.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Output directory for recordings and plots.
    #[arg(long, default_value = "out")]
    out_dir: PathBuf,
    /// Lockstep instead of real time (deterministic, faster than real time).
    #[arg(long)]
    lockstep: bool,
    /// Knots per second of the uploaded circle.
    #[arg(long, default_value_t = 100.0, value_parser = tdcim_client::options::positive, allow_negative_numbers = true)]
    rate: f64,
}

/// One row of the Table III analogue.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DemoJoint {
    /// Joint name.
    pub name: String,
    /// TDC's largest |e| while running (deg).
    pub tdc_max_deg: f64,
    /// TDCIM's largest |e| while running (deg).
    pub tdcim_max_deg: f64,
    /// `tdcim_max_deg / tdc_max_deg`.
    pub ratio: f64,
}

/// The demo's result (`--json` prints exactly this).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DemoReport {
    /// Per joint.
    pub joints: Vec<DemoJoint>,
    /// Cycles recorded over both runs.
    pub cycles: u64,
    /// Cycle overruns over both runs.
    pub overruns: u64,
    /// Telemetry frames lost over both runs (daemon drops plus cycles missing here).
    pub telemetry_drops: u64,
    /// Plot files written.
    pub plots: Vec<String>,
}

/// Child processes stopped (SIGTERM, then SIGKILL after 3 s) when dropped.
struct Children {
    children: Vec<(String, Child)>,
}

impl Children {
    fn spawn(&mut self, name: &str, command: &mut Command, log: &Path) -> anyhow::Result<()> {
        let log_file = std::fs::File::create(log)
            .with_context(|| format!("cannot create {}", log.display()))?;
        let child = command
            .stdout(Stdio::null())
            .stderr(log_file)
            .spawn()
            .with_context(|| format!("cannot start {name}"))?;
        self.children.push((name.to_string(), child));
        Ok(())
    }

    /// Fails if a child has exited already.
    fn check_alive(&mut self) -> anyhow::Result<()> {
        for (name, child) in &mut self.children {
            if let Some(status) = child.try_wait()? {
                bail!("{name} exited early ({status}); see its log in the output directory");
            }
        }
        Ok(())
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        // Newest first: the daemon stops before the plant it drives.
        for (_, child) in self.children.iter_mut().rev() {
            if matches!(child.try_wait(), Ok(None)) {
                let _ = Command::new("kill")
                    .arg("-TERM")
                    .arg(child.id().to_string())
                    .status();
                let deadline = Instant::now() + Duration::from_secs(3);
                while matches!(child.try_wait(), Ok(None)) && Instant::now() < deadline {
                    std::thread::sleep(Duration::from_millis(20));
                }
                if matches!(child.try_wait(), Ok(None)) {
                    let _ = child.kill();
                }
                let _ = child.wait();
            }
        }
    }
}

/// Finds `relative` in the working directory or the repository the executable was built in.
fn locate(relative: &str, explicit: Option<&PathBuf>) -> anyhow::Result<PathBuf> {
    if let Some(path) = explicit {
        return Ok(path.clone());
    }
    let mut candidates = vec![PathBuf::from(relative)];
    if let Ok(exe) = std::env::current_exe()
        && let Some(dir) = exe.parent()
    {
        // target/<profile>/tdcim-client → the repository root is two levels up.
        for up in [dir.join("../.."), dir.join("../../..")] {
            candidates.push(up.join(relative));
        }
    }
    candidates
        .into_iter()
        .find(|path| path.exists())
        .ok_or_else(|| {
            fail_rejected(format!(
                "cannot find {relative}; run from the repository root or pass its path"
            ))
        })
}

fn sibling_binary(name: &str) -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("cannot find this executable's path")?;
    let path = exe
        .parent()
        .map(|dir| dir.join(name))
        .ok_or_else(|| anyhow::anyhow!("this executable has no directory"))?;
    if !path.exists() {
        bail!(
            "{} not found next to tdcim-client; build everything first: `cargo build --release`",
            path.display()
        );
    }
    Ok(path)
}

/// The scenario numbers the demo needs.
struct ScenarioNumbers {
    joints: Vec<String>,
    mbar_tdc: Vec<f64>,
    mbar_tdcim: Vec<f64>,
    kd: Vec<f64>,
    kp: Vec<f64>,
    circle: CircleParams,
}

fn numbers(value: &toml::Value, path: &str) -> anyhow::Result<Vec<f64>> {
    let mut node = value;
    for key in path.split('.') {
        node = node
            .get(key)
            .ok_or_else(|| anyhow::anyhow!("the scenario has no `{path}`"))?;
    }
    let array = node
        .as_array()
        .ok_or_else(|| anyhow::anyhow!("`{path}` is not an array"))?;
    array
        .iter()
        .map(|item| {
            item.as_float()
                .or_else(|| item.as_integer().map(|i| i as f64))
                .ok_or_else(|| anyhow::anyhow!("`{path}` has a non-number"))
        })
        .collect()
}

fn number(value: &toml::Value, path: &str) -> anyhow::Result<f64> {
    let mut node = value;
    for key in path.split('.') {
        node = node
            .get(key)
            .ok_or_else(|| anyhow::anyhow!("the scenario has no `{path}`"))?;
    }
    node.as_float()
        .or_else(|| node.as_integer().map(|i| i as f64))
        .ok_or_else(|| anyhow::anyhow!("`{path}` is not a number"))
}

fn read_scenario(path: &Path) -> anyhow::Result<ScenarioNumbers> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let value: toml::Value =
        toml::from_str(&text).with_context(|| format!("{} is not valid TOML", path.display()))?;
    let joints = value
        .get("joints")
        .and_then(|joints| joints.as_array())
        .map(|joints| {
            joints
                .iter()
                .filter_map(|name| name.as_str().map(str::to_string))
                .collect::<Vec<_>>()
        })
        .ok_or_else(|| anyhow::anyhow!("the scenario has no `joints`"))?;
    let center = numbers(&value, "trajectory.center_m")?;
    if center.len() != 2 || joints.len() != 2 {
        bail!("the demo needs the 2-joint SCARA circle scenario");
    }
    let elbow = match value
        .get("trajectory")
        .and_then(|t| t.get("elbow"))
        .and_then(|e| e.as_str())
    {
        Some("right") => Elbow::Right,
        _ => Elbow::Left,
    };
    Ok(ScenarioNumbers {
        mbar_tdc: numbers(&value, "controller.mbar.tdc")?,
        mbar_tdcim: numbers(&value, "controller.mbar.tdcim")?,
        kd: numbers(&value, "controller.kd")?,
        kp: numbers(&value, "controller.kp")?,
        circle: CircleParams {
            links_m: [
                number(&value, "trajectory.link1_m")?,
                number(&value, "trajectory.link2_m")?,
            ],
            center_m: [center[0], center[1]],
            radius_m: number(&value, "trajectory.radius_m")?,
            period_s: number(&value, "trajectory.period_s")?,
            start_angle_rad: number(&value, "trajectory.start_angle_rad").unwrap_or(0.0),
            elbow,
        },
        joints,
    })
}

/// Waits until the daemon answers a status request and is ready, or fails after `limit`.
fn wait_ready(
    instance: &str,
    timeout: Duration,
    limit: Duration,
    children: &mut Children,
    node: &iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>,
) -> anyhow::Result<Daemon> {
    let deadline = Instant::now() + limit;
    loop {
        children.check_alive()?;
        let last_error = match Daemon::connect(instance, timeout) {
            Ok(mut daemon) => match daemon.status() {
                Ok(status) if status.state == STATE_READY => return Ok(daemon),
                Ok(status) if status.state == STATE_FAULT => {
                    // A fault between runs (on a loaded machine, most often sensor-stale):
                    // say so and re-arm; the daemon holds the measured position after reset.
                    tdcim_client::warnln!(
                        "demo: tdcimd reports fault {}; resetting it",
                        fault_name(status.fault_code)
                    );
                    let _ = daemon.call(ClientRequest::new(RequestKind::ResetFault, 0, 0));
                    format!("fault {}", fault_name(status.fault_code))
                }
                Ok(status) => format!("state {}", state_name(status.state)),
                Err(error) => format!("{error:#}"),
            },
            Err(error) => format!("{error:#}"),
        };
        if Instant::now() > deadline {
            return Err(Failure::unreachable(format!(
                "tdcimd did not become ready within {:.0} s ({last_error}); see out/tdcimd.log",
                limit.as_secs_f64()
            ))
            .into());
        }
        if node.wait(Duration::from_millis(100)).is_err() {
            bail!("interrupted");
        }
    }
}

/// Whether `chrt -f 70` works here (root, or CAP_SYS_NICE / RLIMIT_RTPRIO).
fn chrt_allowed() -> bool {
    Command::new("chrt")
        .args(["-f", "70", "true"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .is_ok_and(|status| status.success())
}

/// Runs the demo.
pub fn run(args: &DemoArgs, instance: &str, json: bool, timeout: Duration) -> anyhow::Result<()> {
    let scenario_path = locate("scenarios/paper-scara-circle.toml", args.scenario.as_ref())?;
    let config_path = locate("daemon/config/paper-scara.toml", args.config.as_ref())?;
    let scenario = read_scenario(&scenario_path)?;
    let plant_bin = sibling_binary("tdcim-plant-sim")?;
    let daemon_bin = sibling_binary("tdcimd")?;
    std::fs::create_dir_all(&args.out_dir)
        .with_context(|| format!("cannot create {}", args.out_dir.display()))?;
    // `--instance` names the demo's private instance; by default one is made up per process.
    let instance = if instance.is_empty() {
        format!("demo-{}", std::process::id())
    } else {
        instance.to_string()
    };
    // Ctrl-C and SIGTERM end the waits below; `children` is then dropped, stopping both.
    let node = client_node("tdcim-client-demo", true)?;
    let mut children = Children {
        children: Vec::new(),
    };
    // Real drives do not wait for the scheduler: in real time, run the simulated plant at a
    // SCHED_FIFO priority below the daemon's (80) when this user may, else best effort.
    let plant_rt = !args.lockstep && chrt_allowed();
    let mut plant = if plant_rt {
        let mut command = Command::new("chrt");
        command.args(["-f", "70"]).arg(&plant_bin);
        command
    } else {
        Command::new(&plant_bin)
    };
    plant
        .arg("serve")
        .arg(&scenario_path)
        .arg("--instance")
        .arg(&instance);
    let mut daemon_command = Command::new(&daemon_bin);
    daemon_command
        .arg("--config")
        .arg(&config_path)
        .arg("--instance")
        .arg(&instance);
    if args.lockstep {
        plant.arg("--lockstep");
        daemon_command.arg("--lockstep");
    }
    // The plant keeps the priority chrt gave it (serve would take 79 by itself), or says
    // nothing more than the line below when it may not.
    if plant_rt {
        plant.args(["--priority", "70"]);
    } else {
        plant.arg("--no-rt");
    }
    if !json {
        tdcim_client::outln!(
            "demo: starting {} and {} (instance {instance}{})",
            plant_bin.display(),
            daemon_bin.display(),
            if args.lockstep {
                ", lockstep"
            } else if plant_rt {
                ", real time, plant at SCHED_FIFO 70 below the daemon's 80"
            } else {
                ", real time, plant at normal priority (chrt not permitted)"
            }
        );
    }
    children.spawn(
        "tdcim-plant-sim",
        &mut plant,
        &args.out_dir.join("plant-sim.log"),
    )?;
    std::thread::sleep(Duration::from_millis(200));
    children.spawn(
        "tdcimd",
        &mut daemon_command,
        &args.out_dir.join("tdcimd.log"),
    )?;
    let mut daemon = wait_ready(
        &instance,
        timeout,
        Duration::from_secs(20),
        &mut children,
        &node,
    )?;

    let trajectory = circle(&scenario.circle, &scenario.joints, args.rate)?;
    let mut runs = Vec::new();
    let mut cycles = 0;
    let mut overruns = 0;
    let mut drops = 0;
    let plan = [
        ("tdc", CONTROLLER_TDC, &scenario.mbar_tdc),
        ("tdcim", CONTROLLER_TDCIM, &scenario.mbar_tdcim),
    ];
    let mut attempts = 0;
    let mut run_idx = 0;
    while run_idx < plan.len() {
        let (label, controller, mbar) = plan[run_idx];
        attempts += 1;
        let n_joints = scenario.joints.len();
        let mut params = ClientRequest::new(RequestKind::SetParams, 0, n_joints as u16);
        params.params.controller = controller;
        params.params.mbar[..n_joints].copy_from_slice(mbar);
        params.params.kd_per_s[..n_joints].copy_from_slice(&scenario.kd);
        params.params.kp_per_s2[..n_joints].copy_from_slice(&scenario.kp);
        params.param_mask = PARAM_CONTROLLER | PARAM_MBAR | PARAM_KD | PARAM_KP;
        daemon.call_accepted(params)?;
        // Let the controller settle at the start point with its new parameters.
        if node.wait(Duration::from_millis(300)).is_err() {
            bail!("interrupted");
        }
        let csv = args.out_dir.join(format!("demo-{label}.csv"));
        let (subscribed_tx, subscribed_rx) = std::sync::mpsc::channel();
        let recorder = {
            let instance = instance.clone();
            let csv = csv.clone();
            let joints = scenario.joints.clone();
            std::thread::spawn(move || {
                record(
                    &instance,
                    &csv,
                    &joints,
                    None,
                    RecordStop {
                        duration: None,
                        cycles: None,
                        until_idle: true,
                        tail_cycles: 200,
                        silence_timeout: Duration::from_secs(5),
                        start_timeout: Duration::from_secs(30),
                    },
                    || {
                        // The receiver waits below; if it is gone the demo is ending anyway.
                        let _ = subscribed_tx.send(());
                        Ok(())
                    },
                )
            })
        };
        // The motion starts once the recorder's subscriber exists (it records every frame
        // published after that); a recorder that failed to subscribe reports why below.
        let _ = subscribed_rx.recv();
        let id = 100 + controller;
        daemon.upload(&trajectory, id, 0)?;
        let mut start = ClientRequest::new(RequestKind::Start, 0, 0);
        start.trajectory_id = id;
        daemon.call_accepted(start)?;
        if !json {
            tdcim_client::outln!(
                "demo: {label}: circle started (trajectory {id}), recording to {}",
                csv.display()
            );
        }
        let summary = recorder
            .join()
            .map_err(|_| anyhow::anyhow!("the recorder thread panicked"))??;
        if summary.ended_by == "signal" {
            bail!("interrupted");
        }
        children.check_alive()?;
        cycles += summary.frames;
        overruns += summary.overruns;
        drops += summary.daemon_drops + summary.missing_cycles;
        let status = Daemon::connect(&instance, timeout)?.status()?;
        if status.state == STATE_FAULT {
            // The run was cut short (on a loaded machine, a sensor-stale fault): its numbers
            // are not a tracking result. Retry it a couple of times, then give up loudly.
            let reason = fault_name(status.fault_code);
            if attempts >= 3 {
                bail!(
                    "the {label} run faulted ({reason}) three times: this machine is too loaded \
                     for real time; try `tdcim-client demo --lockstep`, see out/tdcimd.log"
                );
            }
            tdcim_client::warnln!("demo: the {label} run faulted ({reason}); running it again");
        } else {
            runs.push(Run::read(&csv, label)?);
            run_idx += 1;
            attempts = 0;
        }
        // Wait for ready (the motion ended, or the fault was reset) before the next run.
        daemon = wait_ready(
            &instance,
            timeout,
            Duration::from_secs(10),
            &mut children,
            &node,
        )?;
    }

    let tdc_max = runs[0].max_abs_error_deg();
    let tdcim_max = runs[1].max_abs_error_deg();
    let joints: Vec<DemoJoint> = scenario
        .joints
        .iter()
        .enumerate()
        .map(|(joint, name)| DemoJoint {
            name: name.clone(),
            tdc_max_deg: tdc_max[joint],
            tdcim_max_deg: tdcim_max[joint],
            ratio: tdcim_max[joint] / tdc_max[joint],
        })
        .collect();
    let mut plots = Vec::new();
    let plot_options = |title: &str| PlotOptions {
        title: title.to_string(),
        links_m: scenario.circle.links_m,
        xy: true,
        size_px: (1600, 1000),
    };
    for (run, file, title) in [
        (
            &runs[0],
            "demo-tdc.png",
            "Paper SCARA circle over shared memory: TDC",
        ),
        (
            &runs[1],
            "demo-tdcim.png",
            "Paper SCARA circle over shared memory: TDCIM",
        ),
    ] {
        let path = args.out_dir.join(file);
        plot(std::slice::from_ref(run), &plot_options(title), &path)?;
        plots.push(path.display().to_string());
    }
    let compare = args.out_dir.join("demo-compare.png");
    plot(
        &runs,
        &plot_options("Paper SCARA circle: TDC vs TDCIM"),
        &compare,
    )?;
    plots.push(compare.display().to_string());
    drop(children);

    let report = DemoReport {
        joints,
        cycles,
        overruns,
        telemetry_drops: drops,
        plots,
    };
    if json {
        tdcim_client::outln!("{}", serde_json::to_string(&report)?);
    } else {
        tdcim_client::outln!("\nTable III analogue (max |e| while running, over shared memory):");
        tdcim_client::outln!(
            "{:<10} {:>14} {:>16} {:>8}",
            "joint",
            "TDC (deg)",
            "TDCIM (deg)",
            "ratio"
        );
        for joint in &report.joints {
            tdcim_client::outln!(
                "{:<10} {:>14.6} {:>16.6} {:>8.3}",
                joint.name,
                joint.tdc_max_deg,
                joint.tdcim_max_deg,
                joint.ratio
            );
        }
        tdcim_client::outln!(
            "cycles {}, overruns {}, telemetry drops {}",
            report.cycles,
            report.overruns,
            report.telemetry_drops
        );
        tdcim_client::outln!("plots: {}", report.plots.join(", "));
    }
    Ok(())
}
