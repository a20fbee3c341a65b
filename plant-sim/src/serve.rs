//! `tdcim-plant-sim serve`: the scenario's plant ([`offline::Rig`]) behind iceoryx2, answering
//! each `CommandFrame` with the next `SensorFrame`, like a drive on a bus.
//!
//! - Lockstep: each new command advances the simulated clock by exactly one period with its
//!   torque, then the plant measures and publishes; the same call sequence as an offline run,
//!   so the numbers are the same bit for bit.
//! - Real time: on each command the plant first integrates the wall-clock time that elapsed
//!   since the previous one with the previous torque held, then holds the new torque; one
//!   period minus `--sample-lead-us` after the command it integrates up to that instant,
//!   measures and publishes, so the daemon's next cycle finds a sample taken just before it
//!   (as a drive latches its inputs on SYNC) instead of one a whole period old. Without
//!   commands it keeps integrating (every 10 ms) and publishing.
//! - Drive watchdog: no command for `--watchdog-ms` → torque zero, `PLANT_WATCHDOG_TRIPPED`
//!   in `plant_status`, one line on stderr; the next command re-enables.
//!
//! Services: the plant **creates** (open_or_create) the sensor and command services with the
//! frozen RT topology (1 publisher, 1 subscriber, buffer 1, safe overflow, history 0) and
//! tdcimd only opens them, retrying while they do not exist, so either may start first. While
//! no command has answered its newest frame the plant republishes that frame every 10 ms, so a
//! (re)starting daemon always finds one. SIGTERM / SIGINT end it with exit code 0. Both
//! services carry the attributes `tdcim.plant.mode` (lockstep / real-time) and
//! `tdcim.plant.joints`, which tdcimd checks against its own mode and configuration.

use std::path::Path;
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use nix::sys::signal::Signal;
use tdcim_control::{MAX_JOINTS, Nanos};
use tdcim_plant_sim::offline::{Measurement, Rig};
use tdcim_plant_sim::scenario::Scenario;
use tdcim_shm_types::{
    COMMAND_SERVICE, CommandFrame, JOINT_STATUS_TORQUE_ENABLED, JOINT_STATUS_VALID,
    PLANT_ATTRIBUTE_JOINTS, PLANT_ATTRIBUTE_MODE, PLANT_LOCKSTEP, PLANT_MODE_LOCKSTEP,
    PLANT_MODE_REAL_TIME, PLANT_TORQUE_ENABLED, PLANT_WATCHDOG_TRIPPED, SENSOR_SERVICE,
    SensorFrame, rt_service, service_name,
};

/// Options of `serve`.
pub struct ServeOptions<'a> {
    /// Scenario file.
    pub scenario: &'a Path,
    /// Lockstep mode.
    pub lockstep: bool,
    /// Service prefix.
    pub instance: &'a str,
    /// Drive watchdog, ms.
    pub watchdog_ms: u64,
    /// Real time: the sample is taken this long before the daemon's next cycle is due, µs.
    pub sample_lead_us: u64,
    /// Lockstep: write round-trip statistics (publishing a sensor frame → receiving the command
    /// that answers it, ns) here as JSON at exit.
    pub rtt_json: Option<&'a Path>,
    /// Test only: injected faults (`--inject`, see `tdcim_plant_sim::inject`).
    pub inject: Vec<tdcim_plant_sim::inject::Injection>,
}

/// Sensor → command round trips of lockstep mode, ns.
struct RoundTrips {
    histogram: hdrhistogram::Histogram<u64>,
    /// When the frame now waiting for its answer was first published, and its `seq`.
    published: Option<(Instant, u64)>,
}

impl RoundTrips {
    fn new() -> anyhow::Result<RoundTrips> {
        Ok(RoundTrips {
            histogram: hdrhistogram::Histogram::new_with_bounds(1, 60_000_000_000, 3)
                .map_err(|error| anyhow::anyhow!("round-trip histogram: {error}"))?,
            published: None,
        })
    }

    fn published(&mut self, seq: u64, at: Instant) {
        if self.published.is_none_or(|(_, waiting)| waiting != seq) {
            self.published = Some((at, seq));
        }
    }

    fn answered(&mut self, seq: u64, at: Instant) {
        if let Some((sent, waiting)) = self.published
            && waiting == seq
        {
            let ns = at.saturating_duration_since(sent).as_nanos() as u64;
            self.histogram.saturating_record(ns.max(1));
            self.published = None;
        }
    }

    fn write(&self, path: &Path) -> anyhow::Result<()> {
        let histogram = &self.histogram;
        let n = histogram.len();
        let stats = serde_json::json!({
            "p50": if n > 0 { histogram.value_at_quantile(0.50) } else { 0 },
            "p99": if n > 0 { histogram.value_at_quantile(0.99) } else { 0 },
            "p999": if n > 0 { histogram.value_at_quantile(0.999) } else { 0 },
            "max": histogram.max(),
            "mean": histogram.mean(),
            "n": n,
        });
        std::fs::write(path, format!("{stats}\n"))
            .map_err(|error| anyhow::anyhow!("cannot write {}: {error}", path.display()))
    }
}

/// How long without an answer before the newest frame is published again.
const REPUBLISH_INTERVAL: Duration = Duration::from_millis(10);

fn monotonic_ns() -> u64 {
    nix::time::clock_gettime(nix::time::ClockId::CLOCK_MONOTONIC)
        .map(|ts| ts.tv_sec() as u64 * 1_000_000_000 + ts.tv_nsec() as u64)
        .unwrap_or(0)
}

fn iox<E: core::fmt::Debug>(what: &'static str) -> impl FnOnce(E) -> anyhow::Error {
    move |error| anyhow::anyhow!("{what}: {error:?}")
}

struct Frames {
    frame: SensorFrame,
    n_joints: usize,
    inject: tdcim_plant_sim::inject::Injector,
}

impl Frames {
    fn fill(&mut self, measurement: &Measurement, tau_nm: &[f64; MAX_JOINTS], status: u32) {
        let frame = &mut self.frame;
        frame.seq += 1;
        frame.monotonic_ns = monotonic_ns();
        frame.sim_time_ns = measurement.t.0;
        frame.plant_status = status;
        for joint_idx in 0..self.n_joints {
            frame.joint_status[joint_idx] = JOINT_STATUS_VALID
                | if status & PLANT_TORQUE_ENABLED != 0 {
                    JOINT_STATUS_TORQUE_ENABLED
                } else {
                    0
                };
        }
        frame.q_rad = measurement.q_rad;
        frame.qd_rad_s = measurement.qd_rad_s;
        frame.tau_measured_nm = *tau_nm;
        self.inject.sensor(frame);
    }

    /// The torque the plant really gets: the held one plus any injected disturbance.
    fn applied(&self, tau_nm: &[f64; MAX_JOINTS]) -> [f64; MAX_JOINTS] {
        self.inject.torque(self.frame.seq, tau_nm)
    }
}

/// Runs the plant process until SIGTERM or SIGINT.
pub fn run(options: &ServeOptions) -> anyhow::Result<()> {
    let mut termination = tdcim_signals::Termination::install()?;

    let scenario = Scenario::load(options.scenario)?;
    let n_joints = scenario.n_joints();
    let mut rig = Rig::new(&scenario)
        .map_err(|error| anyhow::anyhow!("{}: plant: {error}", scenario.path.display()))?;
    let period = scenario.period;

    set_log_level(LogLevel::Error);
    // A crashed predecessor (plant or daemon) may still hold a port slot of our services.
    let _ = Node::<ipc::Service>::list(Config::global_config(), |state| {
        if let NodeState::Dead(view) = state {
            let _ = view.try_remove_stale_resources();
        }
        CallbackProgression::Continue
    });
    let node = NodeBuilder::new()
        .name(&"tdcim-plant-sim".try_into().map_err(iox("node name"))?)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(iox("create node"))?;
    let sensor_name = service_name(options.instance, SENSOR_SERVICE)
        .map_err(|error| anyhow::anyhow!("--instance: {error}"))?;
    let command_name = service_name(options.instance, COMMAND_SERVICE)
        .map_err(|error| anyhow::anyhow!("--instance: {error}"))?;
    // The mode and joint count, for tdcimd to check (it refuses a plant that is not its own).
    let mode = if options.lockstep {
        PLANT_MODE_LOCKSTEP
    } else {
        PLANT_MODE_REAL_TIME
    };
    let attribute = |text: &str| -> anyhow::Result<iceoryx2::service::attribute::AttributeKey> {
        text.try_into()
            .map_err(|error| anyhow::anyhow!("service attribute {text}: {error:?}"))
    };
    let value = |text: &str| -> anyhow::Result<iceoryx2::service::attribute::AttributeValue> {
        text.try_into()
            .map_err(|error| anyhow::anyhow!("service attribute value {text}: {error:?}"))
    };
    let attributes = AttributeVerifier::new()
        .require(&attribute(PLANT_ATTRIBUTE_MODE)?, &value(mode)?)
        .map_err(iox("service attributes"))?
        .require(
            &attribute(PLANT_ATTRIBUTE_JOINTS)?,
            &value(&n_joints.to_string())?,
        )
        .map_err(iox("service attributes"))?;
    let exists_otherwise = |what: &'static str| {
        move |error: iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError| {
            anyhow::anyhow!(
                "create the {what} service: {error:?} (if it exists with another mode or joint \
                 count, a tdcimd still holds it from a plant of another kind: stop that daemon \
                 first; this plant is {mode} with {n_joints} joints)"
            )
        }
    };
    let sensor_service = rt_service(
        node.service_builder(
            &sensor_name
                .as_str()
                .try_into()
                .map_err(iox("service name"))?,
        )
        .publish_subscribe::<SensorFrame>(),
    )
    .open_or_create_with_attributes(&attributes)
    .map_err(exists_otherwise("sensor"))?;
    let command_service = rt_service(
        node.service_builder(
            &command_name
                .as_str()
                .try_into()
                .map_err(iox("service name"))?,
        )
        .publish_subscribe::<CommandFrame>(),
    )
    .open_or_create_with_attributes(&attributes)
    .map_err(exists_otherwise("command"))?;
    let publisher = sensor_service
        .publisher_builder()
        .max_loaned_samples(1)
        .create()
        .map_err(iox(
            "create the sensor publisher (is another plant running?)",
        ))?;
    let subscriber = command_service
        .subscriber_builder()
        .create()
        .map_err(iox("create the command subscriber"))?;

    let watchdog = Duration::from_millis(options.watchdog_ms.max(1));
    let lockstep_status = if options.lockstep { PLANT_LOCKSTEP } else { 0 };
    let mut frames = Frames {
        frame: SensorFrame::new(n_joints as u16),
        n_joints,
        inject: tdcim_plant_sim::inject::Injector::new(options.inject.clone()),
    };
    let mut held_tau_nm = [0.0; MAX_JOINTS];
    let mut torque_enabled = false;
    let mut tripped = false;
    let mut last_command_seq = 0;
    let mut last_command_at = Instant::now();
    let mut last_advance_at = Instant::now();
    let mut last_publish_at = Instant::now();
    let mut answered = false;
    let mut last_signal_check = Instant::now();
    let mut n_commands: u64 = 0;
    let mut command = CommandFrame::zeroed();
    let mut next_sample_at: Option<Instant> = None;
    let sample_lead = Duration::from_micros(options.sample_lead_us);

    let mut round_trips = RoundTrips::new()?;
    let measurement = rig.measure(period);
    frames.fill(&measurement, &held_tau_nm, lockstep_status);
    publisher
        .send_copy(frames.frame)
        .map_err(iox("publish the first sensor frame"))?;
    // The first frame waits for a daemon to start: it is not a round trip, so not recorded.
    eprintln!(
        "tdcim-plant-sim serve: {} ({} joints), {} mode, instance `{}`, drive watchdog {} ms",
        scenario.name,
        n_joints,
        if options.lockstep {
            "lockstep"
        } else {
            "real-time"
        },
        options.instance,
        watchdog.as_millis()
    );

    let mut n_spins: u32 = 0;
    loop {
        let mut fresh = false;
        while let Ok(Some(sample)) = subscriber.receive() {
            if sample.validate().is_ok() && sample.seq != last_command_seq {
                command = *sample;
                fresh = true;
                if options.lockstep {
                    round_trips.answered(command.answers_seq, Instant::now());
                }
            }
        }
        let now = Instant::now();
        if fresh {
            last_command_seq = command.seq;
            last_command_at = now;
            n_commands += 1;
            if tripped {
                tripped = false;
                eprintln!("tdcim-plant-sim serve: commands again, drive watchdog cleared");
            }
            let mut tau_nm = [0.0; MAX_JOINTS];
            for joint_idx in 0..n_joints {
                if command.is_joint_enabled(joint_idx) && command.torque_nm[joint_idx].is_finite() {
                    tau_nm[joint_idx] = command.torque_nm[joint_idx];
                }
            }
            let enabled = command.is_joint_enabled(0);
            if options.lockstep {
                if command.answers_seq == frames.frame.seq {
                    let dt = if command.period_ns > 0 {
                        Nanos(command.period_ns)
                    } else {
                        period
                    };
                    rig.apply(&frames.applied(&tau_nm), dt);
                    held_tau_nm = tau_nm;
                    torque_enabled = enabled;
                    let measurement = rig.measure(period);
                    frames.frame.applied_command_seq = command.seq;
                    let status = lockstep_status
                        | if torque_enabled {
                            PLANT_TORQUE_ENABLED
                        } else {
                            0
                        };
                    frames.fill(&measurement, &held_tau_nm, status);
                    if frames.inject.pauses_before(frames.frame.seq) {
                        // Test only (`--inject pause-at=N`): freeze here until SIGCONT.
                        eprintln!(
                            "tdcim-plant-sim serve: pausing before frame {} (inject pause-at)",
                            frames.frame.seq
                        );
                        let _ = nix::sys::signal::raise(Signal::SIGSTOP);
                    }
                    let _ = publisher.send_copy(frames.frame);
                    round_trips.published(frames.frame.seq, Instant::now());
                    last_publish_at = now;
                    answered = false;
                } else {
                    answered = true;
                }
            } else {
                // Hold the previous torque up to now, then the new one; the sample comes one
                // period minus the lead after the command, just before the daemon's next
                // cycle, like a drive latching its inputs on SYNC.
                let elapsed = Nanos(now.duration_since(last_advance_at).as_nanos() as u64);
                rig.apply(&frames.applied(&held_tau_nm), elapsed);
                last_advance_at = now;
                held_tau_nm = tau_nm;
                torque_enabled = enabled;
                let period_ns = if command.period_ns > 0 {
                    command.period_ns
                } else {
                    period.0
                };
                next_sample_at = Some(
                    now + Duration::from_nanos(
                        period_ns.saturating_sub(sample_lead.as_nanos() as u64),
                    ),
                );
            }
        } else if let Some(sample_at) = next_sample_at
            && now >= sample_at
        {
            next_sample_at = None;
            let elapsed = Nanos(now.duration_since(last_advance_at).as_nanos() as u64);
            rig.apply(&frames.applied(&held_tau_nm), elapsed);
            last_advance_at = now;
            let measurement = rig.measure(elapsed);
            frames.frame.applied_command_seq = last_command_seq;
            let status = if torque_enabled {
                PLANT_TORQUE_ENABLED
            } else {
                0
            };
            frames.fill(&measurement, &held_tau_nm, status);
            let _ = publisher.send_copy(frames.frame);
            last_publish_at = now;
        } else {
            if !tripped && n_commands > 0 && now.duration_since(last_command_at) > watchdog {
                tripped = true;
                held_tau_nm = [0.0; MAX_JOINTS];
                torque_enabled = false;
                eprintln!(
                    "tdcim-plant-sim serve: drive watchdog: no command for {} ms, torque off",
                    watchdog.as_millis()
                );
            }
            let status = lockstep_status
                | if torque_enabled {
                    PLANT_TORQUE_ENABLED
                } else {
                    0
                }
                | if tripped { PLANT_WATCHDOG_TRIPPED } else { 0 };
            if now.duration_since(last_publish_at) > REPUBLISH_INTERVAL {
                if options.lockstep {
                    // Nobody answered the newest frame: publish it again, unchanged but for
                    // the status, so a daemon that (re)started finds it.
                    let _ = answered;
                    frames.frame.plant_status = status;
                    let _ = publisher.send_copy(frames.frame);
                } else {
                    let elapsed = Nanos(now.duration_since(last_advance_at).as_nanos() as u64);
                    rig.apply(&frames.applied(&held_tau_nm), elapsed);
                    last_advance_at = now;
                    let measurement = rig.measure(elapsed);
                    frames.fill(&measurement, &held_tau_nm, status);
                    let _ = publisher.send_copy(frames.frame);
                }
                last_publish_at = now;
            }
        }
        if now.duration_since(last_signal_check) > Duration::from_millis(2) {
            last_signal_check = now;
            if let Some(signal) = termination.pending() {
                eprintln!(
                    "tdcim-plant-sim serve: {}: exiting after {n_commands} commands, plant time {} s",
                    signal.name(),
                    rig.state().t.as_secs_f64()
                );
                if let Some(path) = options.rtt_json {
                    round_trips.write(path)?;
                }
                return Ok(());
            }
        }
        if options.lockstep {
            n_spins = n_spins.wrapping_add(1);
            if n_spins.is_multiple_of(32) {
                std::thread::yield_now();
            } else {
                std::hint::spin_loop();
            }
        } else if next_sample_at.is_some_and(|sample_at| {
            sample_at.saturating_duration_since(now) < Duration::from_micros(100)
        }) {
            std::thread::yield_now();
        } else {
            std::thread::sleep(Duration::from_micros(20));
        }
    }
}
