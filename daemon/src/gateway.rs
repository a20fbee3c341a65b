//! The gateway thread (normal priority): publishes the RT thread's telemetry records on
//! `TELEMETRY_SERVICE`, optionally writes them to a CSV file, and serves the client command
//! channel on `CONTROL_SERVICE` (request-response `ClientRequest` → `ClientResponse`).
//!
//! It owns every iceoryx2 port that clients touch, so clients coming and going never cause a
//! system call in the RT thread. It talks to the RT thread only through the rings of `ring`.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use iceoryx2::node::NodeCreationFailure;
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;
use iceoryx2::service::builder::request_response::RequestResponseOpenOrCreateError;
use iceoryx2::service::port_factory::server::ServerCreateError;
use tdcim_control::spline::{JointSpline, SpliceTiming};
use tdcim_control::trajectory::{ReferenceSample, Trajectory};
use tdcim_control::{ControllerConfig, ControllerKind, MAX_JOINTS};
use tdcim_shm_types::*;

use crate::csv_output::CsvOutput;
use crate::ring::{
    GatewayEnds, Handover, HandoverOutcome, HandoverRefusal, Reference, ReferenceSlot, RtCommand,
    SharedStatus, TelemetryRecord,
};
use crate::supervisor::{Request, State};
use crate::upload::{CommitBase, Upload};
use crate::{health, recorder};

/// What the gateway needs to know.
pub struct GatewaySettings {
    /// Service prefix.
    pub instance: String,
    /// Joint names, in order.
    pub joint_names: Vec<String>,
    /// The controller configuration in force at start (SetParams edits a copy of it).
    pub controller_config: ControllerConfig,
    /// Each joint's `inertia_kg_m2` (`None`: Mbar not checked against the plant).
    pub inertia_ranges: Vec<Option<[f64; 2]>>,
    /// Telemetry subscriber buffer, frames.
    pub subscriber_buffer: usize,
    /// Maximum telemetry subscribers.
    pub max_subscribers: usize,
    /// Write every telemetry record here as CSV (debug / tests), opened at start.
    pub telemetry_csv: Option<CsvOutput>,
    /// Id of the trajectory given with `--trajectory` (0: none).
    pub cli_trajectory_id: u32,
    /// The `--trajectory` reference (a Start with its id runs it again once an uploaded
    /// trajectory replaced it).
    pub cli_trajectory: Option<Trajectory>,
    /// A Start runs only if every joint is this close to the trajectory's start, rad
    /// (`trajectory.start_tolerance_rad`).
    pub start_tolerance_rad: f64,
    /// Upload limits and staging.
    pub upload: Upload,
    /// How far ahead of the running trajectory's clock a splice takes effect, s.
    pub splice_lead_s: f64,
    /// Control period, s.
    pub period_s: f64,
    /// The flight recorder (`None`: off).
    pub recorder: Option<recorder::RecorderSettings>,
    /// TDC health indicators and their warning thresholds.
    pub health: crate::safety_config::HealthSection,
}

/// Why the gateway could not start serving, or could not finish its telemetry CSV (each
/// variant names the step that failed; iceoryx2's errors are shown as their `Debug` names).
#[derive(Debug, thiserror::Error)]
pub enum GatewayError {
    /// `TDCIMD_TEST_PANIC` names no request kind.
    #[error("{TEST_PANIC_ENV}={0}: not a request kind")]
    TestPanicKind(String),
    /// `tdcimd-gateway` is not a valid iceoryx2 node name.
    #[error("node name: {0:?}")]
    NodeName(SemanticStringError),
    /// The gateway's iceoryx2 node could not be created.
    #[error("create the gateway node: {0:?}")]
    CreateNode(NodeCreationFailure),
    /// The instance gives no valid telemetry service name.
    #[error("telemetry service name: {0}")]
    TelemetryServiceName(ServiceNameError),
    /// A service name is not a valid iceoryx2 service name.
    #[error("service name: {0:?}")]
    ServiceName(iceoryx2::service::service_name::ServiceNameError),
    /// The telemetry service could not be opened or created.
    #[error("create the telemetry service: {0:?}")]
    CreateTelemetryService(PublishSubscribeOpenOrCreateError),
    /// The telemetry publisher could not be created.
    #[error("create the telemetry publisher: {0:?}")]
    CreateTelemetryPublisher(PublisherCreateError),
    /// The instance gives no valid control service name.
    #[error("control service name: {0}")]
    ControlServiceName(ServiceNameError),
    /// The control (request-response) service could not be opened or created.
    #[error("create the control service: {0:?}")]
    CreateControlService(RequestResponseOpenOrCreateError),
    /// The control server could not be created.
    #[error("create the control server: {0:?}")]
    CreateControlServer(ServerCreateError),
    /// The flight recorder's writer could not start.
    #[error("starting the flight recorder: {0}")]
    Recorder(std::io::Error),
    /// The `--telemetry-csv` file could not be finished when the gateway ended.
    #[error(transparent)]
    Csv(#[from] crate::csv_output::CsvOutputError),
}

/// Test-only fault injection: with `TDCIMD_TEST_PANIC=<request kind>` (`dump`, `status`, ...
/// as `RequestKind::name`) the gateway panics while handling a request of that kind, so that
/// process-level tests can check what a dying non-RT thread does to the motion.
pub const TEST_PANIC_ENV: &str = "TDCIMD_TEST_PANIC";

/// Runs the gateway until the RT loop has ended and every record is out. `serving` gets a
/// message once the control server exists (every client command is answered from then on);
/// a setup failure ends the thread with the error instead.
pub fn run(
    settings: GatewaySettings,
    mut ends: GatewayEnds,
    status: Arc<SharedStatus>,
    serving: std::sync::mpsc::Sender<()>,
) -> Result<(), GatewayError> {
    let n_joints = settings.joint_names.len();
    let panic_on = match std::env::var(TEST_PANIC_ENV) {
        Ok(name) => {
            let kind = RequestKind::ALL
                .into_iter()
                .find(|kind| kind.name() == name)
                .ok_or_else(|| GatewayError::TestPanicKind(name.clone()))?;
            tracing::warn!(
                "{TEST_PANIC_ENV}={name}: the gateway panics on that request (test only)"
            );
            Some(kind)
        }
        Err(_) => None,
    };
    let node = NodeBuilder::new()
        .name(
            &"tdcimd-gateway"
                .try_into()
                .map_err(GatewayError::NodeName)?,
        )
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(GatewayError::CreateNode)?;
    let telemetry_name = service_name(&settings.instance, TELEMETRY_SERVICE)
        .map_err(GatewayError::TelemetryServiceName)?;
    let telemetry_service = node
        .service_builder(
            &telemetry_name
                .as_str()
                .try_into()
                .map_err(GatewayError::ServiceName)?,
        )
        .publish_subscribe::<TelemetryFrame>()
        .max_publishers(1)
        .max_subscribers(settings.max_subscribers)
        .history_size(0)
        .subscriber_max_buffer_size(settings.subscriber_buffer)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(GatewayError::CreateTelemetryService)?;
    let telemetry = telemetry_service
        .publisher_builder()
        .create()
        .map_err(GatewayError::CreateTelemetryPublisher)?;
    let control_name = service_name(&settings.instance, CONTROL_SERVICE)
        .map_err(GatewayError::ControlServiceName)?;
    let control_service = node
        .service_builder(
            &control_name
                .as_str()
                .try_into()
                .map_err(GatewayError::ServiceName)?,
        )
        .request_response::<ClientRequest, ClientResponse>()
        .max_servers(1)
        .max_clients(CONTROL_MAX_CLIENTS)
        .max_nodes(CONTROL_MAX_NODES)
        .max_active_requests_per_client(1)
        // Not for the clients (each waits for its answer): in iceoryx2 0.9.3 only this gives
        // the server the expired-connection buffer without which it never frees the
        // connection of a client that went away (see `ControlChannel`).
        .enable_fire_and_forget_requests(true)
        .open_or_create()
        .map_err(GatewayError::CreateControlService)?;
    let expired_connection_buffer = node
        .config()
        .defaults
        .request_response
        .server_expired_connection_buffer;
    let mut control = ControlChannel::new(control_service, expired_connection_buffer)?;

    let mut csv = settings.telemetry_csv;
    let mut server_state = ServerState {
        n_joints,
        config: settings.controller_config,
        inertia_ranges: settings.inertia_ranges,
        cli_trajectory_id: settings.cli_trajectory_id,
        cli_trajectory: settings.cli_trajectory,
        start_tolerance_rad: settings.start_tolerance_rad,
        upload: settings.upload,
        splice_lead_s: settings.splice_lead_s,
        period_s: settings.period_s,
        last: TelemetryFrame::zeroed(),
        mirrors: Vec::new(),
        stream_check: crate::stream::StreamCheck::new(),
        stream_sent_at: None,
        health: health::Health::new(n_joints, settings.period_s, &settings.health),
        recorder: match settings.recorder {
            Some(recorder_settings) => Some(
                recorder::FlightRecorder::new(recorder_settings, Arc::clone(&status))
                    .map_err(GatewayError::Recorder)?,
            ),
            None => None,
        },
        dump_path: None,
        last_ticket: 0,
        pending_queue: None,
        pending_splice: None,
        backlog: Vec::new(),
    };
    for slot in ends.idle_slots.iter_mut() {
        server_state.upload.prepare_slot(slot);
    }
    tracing::info!("serving `{control_name}`");
    // The supervisor may be gone only if it is failing itself.
    let _ = serving.send(());
    loop {
        let mut n_moved = 0;
        // Records taken off the ring while a request waited for the RT thread come first.
        let mut backlog = std::mem::take(&mut server_state.backlog);
        let from_ring = core::iter::from_fn(|| ends.telemetry.pop().ok());
        for record in backlog.drain(..).chain(from_ring) {
            server_state.last = record.frame;
            server_state.track_handovers();
            if telemetry.send_copy(record.frame).is_err() {
                status.gateway_drops.fetch_add(1, Ordering::Relaxed);
            }
            if let Some(csv) = csv.as_mut() {
                csv.push(&record, n_joints, &status);
            }
            server_state.observe(&record);
            n_moved += 1;
        }
        server_state.backlog = backlog;
        if let Some(recorder) = server_state.recorder.as_mut() {
            recorder.poll();
        }
        if let Some(csv) = csv.as_mut() {
            csv.poll(&status);
        }
        while let Ok(slot) = ends.slots_out.pop() {
            let id = slot.trajectory_id;
            server_state
                .mirrors
                .retain(|(mirror_id, _)| *mirror_id != id);
            ends.idle_slots.push(slot);
        }
        control.serve(|request, client| {
            if let Some(kind) = panic_on
                && request.kind == kind.as_u32()
            {
                panic!(
                    "{TEST_PANIC_ENV}: injected panic on a {} request",
                    kind.name()
                );
            }
            server_state.handle(request, client, &mut ends, &status)
        });
        if control.maintain(&telemetry_service) {
            let n_ended = server_state.upload.retain_clients(&control.connected);
            if n_ended > 0 {
                tracing::info!("{n_ended} upload(s) of departed clients discarded");
            }
        }
        if status.loop_ended.load(Ordering::Acquire) && ends.telemetry.is_empty() {
            break;
        }
        if n_moved == 0 {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    if let Some(mut recorder) = server_state.recorder.take() {
        recorder.finish();
    }
    match csv {
        Some(csv) => Ok(csv.finish(&status)?),
        None => Ok(()),
    }
}

/// Most `tdcim-client` processes the control service admits at once (30 concurrent clients
/// and a margin). Each holds a client port while it runs; a SIGKILLed one holds it until the
/// gateway removes its dead node. One more is refused by iceoryx2 when it attaches (the
/// client reports "busy").
pub const CONTROL_MAX_CLIENTS: usize = 40;
/// iceoryx2 nodes the control service admits: one per client, the gateway's, spares.
const CONTROL_MAX_NODES: usize = CONTROL_MAX_CLIENTS + 8;
/// How often the gateway removes the resources of dead nodes from its services.
const DEAD_NODE_CLEANUP_PERIOD: Duration = Duration::from_millis(250);
/// How often at most while the client slots are nearly all taken.
const DEAD_NODE_CLEANUP_BUSY_PERIOD: Duration = Duration::from_millis(10);
/// How long the gateway waits before retrying a control server that could not be created.
const SERVER_RETRY_PERIOD: Duration = Duration::from_millis(100);

type ControlService = iceoryx2::service::port_factory::request_response::PortFactory<
    ipc::Service,
    ClientRequest,
    (),
    ClientResponse,
    (),
>;
type ControlServer =
    iceoryx2::port::server::Server<ipc::Service, ClientRequest, (), ClientResponse, ()>;

/// The control service's server port, kept alive under client churn.
///
/// iceoryx2 0.9.3's server keeps its client connections in a fixed `SlotMap` of
/// `server_expired_connection_buffer` (128 by default) + `max_clients` entries
/// (`port/server.rs`, `Server::new`). With fire-and-forget requests disabled it has no
/// expired-connection buffer, and then `Receiver::prepare_connection_removal`
/// (`port/details/receiver.rs`) never removes a departed client's entry: every client port
/// that ever connected leaks one, and the next connection after the map is full ends in
/// `fatal_panic!("… Internal connection storage capacity exceeded.")` in `Receiver::create`,
/// a process abort (tdcimd's panic hook aborts). The service therefore enables fire-and-forget
/// requests (which makes iceoryx2 free the entries). As a second line, this counts the
/// distinct client ports seen since the server was created and recreates the server (a fresh,
/// empty map) well before the map could fill: when no client is connected once half of it
/// could be used, unconditionally before it could be full. Dead client nodes (SIGKILLed
/// clients still holding a client slot) are removed periodically, and at once when the slots
/// are nearly all taken. A receive error is logged and the server recreated; a server that
/// cannot be created is retried.
struct ControlChannel {
    service: ControlService,
    server: Option<ControlServer>,
    /// Distinct client port ids seen since `server` was created.
    seen: Vec<u128>,
    /// Recreate the server when no client is connected and `seen` has this many.
    idle_recreate_after: usize,
    /// Recreate the server, connected clients or not, when `seen` has this many.
    recreate_after: usize,
    last_cleanup: std::time::Instant,
    retry_at: Option<std::time::Instant>,
    /// Servers created after the first.
    n_recreated: u64,
    /// The client ports connected at the last cleanup (uploads of others are reclaimed).
    connected: Vec<u128>,
}

impl ControlChannel {
    fn new(
        service: ControlService,
        expired_connection_buffer: usize,
    ) -> Result<Self, GatewayError> {
        let server = service
            .server_builder()
            .create()
            .map_err(GatewayError::CreateControlServer)?;
        let capacity = expired_connection_buffer + CONTROL_MAX_CLIENTS;
        // Margin for ports that come and go between two looks at the client list.
        let recreate_after = capacity
            .saturating_sub(2 * CONTROL_MAX_CLIENTS)
            .max(CONTROL_MAX_CLIENTS);
        Ok(ControlChannel {
            service,
            server: Some(server),
            seen: Vec::with_capacity(recreate_after + CONTROL_MAX_CLIENTS),
            idle_recreate_after: (capacity / 2).min(recreate_after),
            recreate_after,
            last_cleanup: std::time::Instant::now(),
            retry_at: None,
            n_recreated: 0,
            connected: Vec::with_capacity(CONTROL_MAX_CLIENTS),
        })
    }

    /// Answers every pending request with `handle` (the request and its client's port id).
    fn serve(&mut self, mut handle: impl FnMut(&ClientRequest, u128) -> ClientResponse) {
        self.note_clients();
        let Some(server) = self.server.as_ref() else {
            return;
        };
        let mut failed = false;
        loop {
            match server.receive() {
                Ok(Some(active)) => {
                    let response = handle(active.payload(), active.origin().value());
                    if let Err(error) = active.send_copy(response) {
                        // The client went away (or was killed) before its answer.
                        tracing::debug!("control response not delivered: {error:?}");
                    }
                }
                Ok(None) => break,
                Err(error) => {
                    tracing::warn!("control server receive failed ({error:?}); recreating it");
                    failed = true;
                    break;
                }
            }
        }
        self.note_clients();
        if failed {
            self.recreate();
        }
    }

    /// Dead-node cleanup, server recreation and retries; between two `serve`s. Returns true
    /// when it refreshed `connected`.
    fn maintain<S: PortFactory>(&mut self, telemetry_service: &S) -> bool {
        let mut refreshed = false;
        let now = std::time::Instant::now();
        let n_clients = self.service.dynamic_config().number_of_clients();
        let period = if n_clients + 2 >= CONTROL_MAX_CLIENTS {
            DEAD_NODE_CLEANUP_BUSY_PERIOD
        } else {
            DEAD_NODE_CLEANUP_PERIOD
        };
        if now.duration_since(self.last_cleanup) >= period {
            self.last_cleanup = now;
            let control = self.service.try_cleanup_dead_nodes();
            let telemetry = telemetry_service.try_cleanup_dead_nodes();
            let (removed, failed) = (
                control.cleanups + telemetry.cleanups,
                control.failed_cleanups + telemetry.failed_cleanups,
            );
            if removed > 0 {
                tracing::debug!("removed {removed} dead client node(s)");
            }
            if failed > 0 {
                tracing::warn!("could not remove {failed} dead client node(s)");
            }
            let connected = &mut self.connected;
            connected.clear();
            self.service.dynamic_config().list_clients(|details| {
                connected.push(details.client_id.value());
                CallbackProgression::Continue
            });
            refreshed = true;
        }
        match self.server {
            Some(_) => {
                let n_seen = self.seen.len();
                if n_seen >= self.recreate_after
                    || (n_seen >= self.idle_recreate_after && n_clients == 0)
                {
                    self.recreate();
                    tracing::info!(
                        "control server served {n_seen} client ports ({n_clients} connected): \
                         recreated it (server {} since start)",
                        self.n_recreated + 1
                    );
                }
            }
            None => {
                if self.retry_at.is_none_or(|at| now >= at) {
                    self.recreate();
                }
            }
        }
        refreshed
    }

    /// Adds the client ports connected now to `seen`.
    fn note_clients(&mut self) {
        let seen = &mut self.seen;
        self.service.dynamic_config().list_clients(|details| {
            let id = details.client_id.value();
            if !seen.contains(&id) {
                seen.push(id);
            }
            CallbackProgression::Continue
        });
    }

    /// Drops the server and creates a fresh one (on failure: logged, retried later).
    fn recreate(&mut self) {
        self.server = None;
        self.seen.clear();
        match self.service.server_builder().create() {
            Ok(server) => {
                self.server = Some(server);
                self.retry_at = None;
                self.n_recreated += 1;
            }
            Err(error) => {
                tracing::warn!(
                    "cannot create the control server ({error:?}); retrying in {} ms",
                    SERVER_RETRY_PERIOD.as_millis()
                );
                self.retry_at = Some(std::time::Instant::now() + SERVER_RETRY_PERIOD);
            }
        }
    }
}

struct ServerState {
    n_joints: usize,
    config: ControllerConfig,
    inertia_ranges: Vec<Option<[f64; 2]>>,
    cli_trajectory_id: u32,
    cli_trajectory: Option<Trajectory>,
    start_tolerance_rad: f64,
    upload: Upload,
    splice_lead_s: f64,
    period_s: f64,
    /// The newest telemetry frame (the RT thread's state a cycle or two ago).
    last: TelemetryFrame,
    /// Copies of the splines handed to the RT thread (id, spline), to splice onto.
    mirrors: Vec<(u32, JointSpline)>,
    /// The current stream's accepted setpoints, as far as the curve checks need them.
    stream_check: crate::stream::StreamCheck,
    /// When it was sent to the RT thread.
    stream_sent_at: Option<std::time::Instant>,
    /// TDC health indicators.
    health: health::Health,
    /// The flight recorder.
    recorder: Option<recorder::FlightRecorder>,
    /// The file of the Dump being answered.
    dump_path: Option<String>,
    /// The last [`crate::ring::HandoverAnswer`] ticket handed out.
    last_ticket: u32,
    /// The queue the RT thread took and has not started: (trajectory, the one it follows).
    pending_queue: Option<(u32, u32)>,
    /// The splice the RT thread took and has not reached: (trajectory, the one it replaces).
    pending_splice: Option<(u32, u32)>,
    /// Telemetry records taken off the ring while a request waited for the RT thread, to be
    /// forwarded next (in order).
    backlog: Vec<TelemetryRecord>,
}

/// How long a commit waits for the RT thread to take or refuse its queue or splice hand-over.
/// The RT thread looks at its slots at the start of every cycle, so a few periods; at least
/// 100 ms (a busy machine), at most 2 s (a slow rate; the client waits 10 s for any answer).
fn handover_answer_wait(period_s: f64) -> Duration {
    Duration::from_secs_f64((20.0 * period_s).clamp(0.1, 2.0))
}

/// Polling step of that wait.
const HANDOVER_ANSWER_POLL: Duration = Duration::from_micros(50);

/// Largest distance between a committed trajectory's first point and the held setpoint at
/// Start, rad (the commit made them equal; anything more means the arm moved since).
const START_MATCH_RAD: f64 = 1e-6;

fn status_report(status: &SharedStatus, upload: &Upload) -> StatusReport {
    let mut report = StatusReport::zeroed();
    report.state = status.state.load(Ordering::Relaxed);
    report.fault_code = status.fault_code.load(Ordering::Relaxed);
    report.cycle = status.heartbeat.load(Ordering::Relaxed);
    report.overrun_count = status.overruns.load(Ordering::Relaxed);
    report.sensor_misses = status.sensor_misses.load(Ordering::Relaxed);
    report.telemetry_drops = status.telemetry_drops();
    report.flags = status.flags.load(Ordering::Relaxed);
    report.csv_rows_lost = status.csv_rows_lost.load(Ordering::Relaxed);
    report.recorder_failures = status.recorder_failures.load(Ordering::Relaxed);
    for (joint_idx, name) in upload.joint_names().iter().enumerate() {
        // The configuration refused names that do not fit (`JOINT_NAME_MAX_BYTES`).
        report.set_joint_name(joint_idx, name);
    }
    // What an upload is checked against, so that a client checks a file exactly as the
    // commit will (all but the start position).
    let limits = upload.spline_limits();
    report.max_trajectory_points = u32::try_from(upload.capacity()).unwrap_or(u32::MAX);
    report.position_min_rad = limits.q_min_rad;
    report.position_max_rad = limits.q_max_rad;
    report.velocity_limit_rad_s = limits.qd_max_rad_s;
    report.acceleration_limit_rad_s2 = limits.qdd_max_rad_s2;
    report.jerk_limit_rad_s3 = limits.jerk_max_rad_s3;
    match upload.committed() {
        Some((id, n_points)) if status.state.load(Ordering::Relaxed) != STATE_RUNNING => {
            report.trajectory_id = id;
            report.trajectory_points = n_points;
        }
        _ => {
            report.trajectory_id = status.trajectory_id.load(Ordering::Relaxed);
            report.trajectory_points = status.trajectory_points.load(Ordering::Relaxed);
        }
    }
    report
}

impl ServerState {
    fn handle(
        &mut self,
        request: &ClientRequest,
        client: u128,
        ends: &mut GatewayEnds,
        status: &SharedStatus,
    ) -> ClientResponse {
        let n_joints = self.n_joints as u16;
        let mut response = match self.decide(request, client, ends, status) {
            Ok(message) => {
                let mut response = ClientResponse::accepted(request, n_joints);
                response.set_message(&message);
                response
            }
            Err((code, message)) => ClientResponse::rejected(request, n_joints, code, &message),
        };
        response.status = status_report(status, &self.upload);
        if let Some(recorder) = &self.recorder {
            response.status.set_recorder_path(recorder.last_path());
        }
        // The answer to a Dump names the file being written (the client waits until `status`
        // names it, or the recorder's failure count moves).
        if let Some(path) = self.dump_path.take()
            && response.is_accepted()
        {
            response.status.set_recorder_path(&path);
        }
        response
    }

    /// Forgets the pending queue and splice that the newest frame shows taken over, or whose
    /// motion is over (stopped, ended, faulted: the RT thread gave them back).
    fn track_handovers(&mut self) {
        let running = self.last.state == STATE_RUNNING;
        let now_id = self.last.trajectory_id;
        self.pending_splice = self
            .pending_splice
            .filter(|&(id, base_id)| running && id != now_id && base_id == now_id);
        let splice_id = self.pending_splice.map(|(id, _)| id);
        self.pending_queue = self.pending_queue.filter(|&(id, base_id)| {
            running && id != now_id && (base_id == now_id || Some(base_id) == splice_id)
        });
    }

    /// What a stop or E-stop discards, for its answer: the accepted queue and splice that have
    /// not taken over (the motion they follow ends; the RT thread gives them back).
    fn discarded_handovers(&mut self) -> String {
        let mut text = String::new();
        if let Some((id, _)) = self.pending_splice.take() {
            text.push_str(&format!("; pending splice {id} discarded"));
        }
        if let Some((id, _)) = self.pending_queue.take() {
            text.push_str(&format!("; queued {id} discarded"));
        }
        text
    }

    /// Health indicators and the flight recorder take one telemetry record.
    fn observe(&mut self, record: &TelemetryRecord) {
        for warning in self.health.update(&record.frame).iter().flatten() {
            tracing::warn!(
                cycle = warning.cycle,
                "TDC health: {} is {:.4}, above its warning threshold {}",
                warning.what,
                warning.value,
                warning.threshold
            );
        }
        if let Some(recorder) = self.recorder.as_mut() {
            recorder.push(record, self.health.snapshot());
        }
    }

    fn health_message(&self) -> String {
        let health = self.health.snapshot();
        format!(
            "TDC health: TDE error RMS {:.4} Nm, saturation ratio {:.3}, chattering RMS {:.4} Nm",
            health.tde_error_rms_nm, health.saturation_ratio, health.chatter_rms_nm
        )
    }

    fn push(&self, ends: &mut GatewayEnds, command: RtCommand) -> Result<(), (u32, String)> {
        ends.commands.push(command).map_err(|_| {
            (
                REJECT_BUSY,
                "the RT thread's command ring is full, retry".to_string(),
            )
        })
    }

    fn decide(
        &mut self,
        request: &ClientRequest,
        client: u128,
        ends: &mut GatewayEnds,
        status: &SharedStatus,
    ) -> Result<String, (u32, String)> {
        let kind = request
            .validate()
            .map_err(|error| (REJECT_BAD_REQUEST, error.to_string()))?;
        let state = status.state.load(Ordering::Relaxed);
        let state_text = state_name(state);
        let need_state = |request: Request, what: &str| -> Result<(), (u32, String)> {
            if request.allowed_in(state_of(status)) {
                Ok(())
            } else {
                Err((
                    REJECT_INVALID_STATE,
                    format!("{what} is not allowed in state {state_text}"),
                ))
            }
        };
        match kind {
            RequestKind::Status => Ok(self.health_message()),
            RequestKind::Start => {
                need_state(Request::Start, "start")?;
                let id = request.trajectory_id;
                if let Some(first) = self.committed_first_point(id) {
                    let n = self.n_joints;
                    if (0..n).any(|joint| {
                        (first.q_rad[joint] - self.last.q_des_rad[joint]).abs() > START_MATCH_RAD
                    }) {
                        return Err((
                            REJECT_INVALID_STATE,
                            "the held position moved since the commit (the committed trajectory \
                             began at the end of a motion that did not complete); upload it again"
                                .into(),
                        ));
                    }
                }
                // What the RT thread runs without a new slot: its active reference.
                let active_id = match status.trajectory_id.load(Ordering::Relaxed) {
                    0 => self.cli_trajectory_id,
                    active_id => active_id,
                };
                if let Some(slot) = self.upload.take_committed_slot(id) {
                    self.hand_over(slot, Handover::Start, ends)?;
                } else if active_id != 0 && (id == 0 || id == active_id) {
                    // The RT thread re-runs it from its start: refuse if that is not where the
                    // arm is (the reference would jump there).
                    let start = self.start_position(active_id);
                    self.check_start(active_id, start)?;
                } else if let Some(trajectory) = self.cli_trajectory
                    && id == self.cli_trajectory_id
                {
                    // The `--trajectory` reference, replaced since by an upload: hand it over
                    // again.
                    let mut first = ReferenceSample::ZERO;
                    trajectory.sample(0.0, &mut first);
                    self.check_start(id, Some(first.q_rad))?;
                    let Some(mut slot) = ends.idle_slots.pop() else {
                        return Err((
                            REJECT_BUSY,
                            "every trajectory slot is in use; retry later".into(),
                        ));
                    };
                    slot.reference = Reference::Scenario(trajectory);
                    slot.trajectory_id = id;
                    slot.n_points = 0;
                    self.hand_over(slot, Handover::Start, ends)?;
                } else {
                    return Err((
                        REJECT_INVALID_ARGUMENT,
                        format!("no committed trajectory with id {id}"),
                    ));
                }
                self.push(ends, RtCommand::Request(Request::Start))?;
                Ok(format!("starting trajectory {id}"))
            }
            RequestKind::Stop => {
                need_state(Request::Stop, "stop")?;
                self.push(ends, RtCommand::Request(Request::Stop))?;
                Ok(format!(
                    "decelerating to hold{}",
                    self.discarded_handovers()
                ))
            }
            RequestKind::Hold => {
                need_state(Request::Hold, "hold")?;
                self.push(ends, RtCommand::Request(Request::Hold))?;
                Ok("trajectory clock paused".into())
            }
            RequestKind::Resume => {
                need_state(Request::Resume, "resume")?;
                self.push(ends, RtCommand::Request(Request::Resume))?;
                Ok("trajectory clock running".into())
            }
            RequestKind::EStop => {
                self.push(ends, RtCommand::Request(Request::EStop))?;
                Ok(format!(
                    "torque off, fault estop{}",
                    self.discarded_handovers()
                ))
            }
            RequestKind::ResetFault => {
                need_state(Request::ResetFault, "reset-fault")?;
                self.push(ends, RtCommand::Request(Request::ResetFault))?;
                Ok(format!(
                    "back to ready, holding the measured position, on the next valid sensor \
                     frame (within {} cycles)",
                    crate::rt_loop::RESET_WAIT_CYCLES
                ))
            }
            RequestKind::SetParams => {
                let config = merge_params(
                    &self.config,
                    self.upload.joint_names(),
                    &self.inertia_ranges,
                    request,
                )?;
                self.push(ends, RtCommand::SetParams(config))?;
                self.config = config;
                Ok(format!("parameters applied ({})", config.kind.name()))
            }
            RequestKind::UploadBegin => self.upload.begin(client, request, self.n_joints),
            RequestKind::UploadChunk => self.upload.chunk(client, request, self.n_joints),
            RequestKind::UploadCommit => {
                let message = self.commit(request, client, ends, status, state)?;
                Ok(format!(
                    "{message} (points checksum {:016x})",
                    self.upload.last_checksum()
                ))
            }
            RequestKind::StreamSetpoint => self.stream_setpoint(request, ends, state),
            RequestKind::Dump => match self.recorder.as_mut() {
                Some(recorder) => {
                    let path = recorder
                        .dump()
                        .map_err(|error| (REJECT_INTERNAL, error.to_string()))?;
                    let path = path.display().to_string();
                    let message = format!(
                        "flight recorder: capturing into {path}; `status` names it once it is \
                         written"
                    );
                    self.dump_path = Some(path);
                    Ok(message)
                }
                None => Err((
                    REJECT_INTERNAL,
                    "the flight recorder is off (recorder.enabled = false)".into(),
                )),
            },
        }
    }

    /// Where trajectory `id` (the RT thread's active reference) starts, if the gateway knows.
    fn start_position(&self, id: u32) -> Option<[f64; MAX_JOINTS]> {
        let mut first = ReferenceSample::ZERO;
        if id == self.cli_trajectory_id {
            self.cli_trajectory?.sample(0.0, &mut first);
        } else {
            let spline = self.mirror(id)?;
            spline.sample(spline.start_t_s(), &mut first);
        }
        Some(first.q_rad)
    }

    /// A Start of a trajectory beginning at `start` is allowed only if every joint's measured
    /// position is within `start_tolerance_rad` of it (otherwise the reference would jump).
    fn check_start(&self, id: u32, start: Option<[f64; MAX_JOINTS]>) -> Result<(), (u32, String)> {
        let Some(start) = start else {
            return Err((
                REJECT_INVALID_STATE,
                format!("the start of trajectory {id} is unknown to the gateway; upload it again"),
            ));
        };
        let names = self.upload.joint_names();
        let tolerance = self.start_tolerance_rad;
        for joint in 0..self.n_joints {
            let distance = (start[joint] - self.last.q_rad[joint]).abs();
            if distance.is_nan() || distance > tolerance {
                let name = names.get(joint).map(String::as_str).unwrap_or("?");
                return Err((
                    REJECT_INVALID_STATE,
                    format!(
                        "joint {name}: trajectory {id} starts {distance:.4} rad from the measured \
                         position (tolerance {tolerance} rad); move there first"
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The first point of the committed trajectory `id` (0: any), if one is committed.
    fn committed_first_point(&self, id: u32) -> Option<ReferenceSample> {
        let slot = self.upload.committed_slot()?;
        if id != 0 && slot.trajectory_id != id {
            return None;
        }
        let Reference::Spline(spline) = &slot.reference else {
            return None;
        };
        let mut first = ReferenceSample::ZERO;
        spline.sample(spline.start_t_s(), &mut first);
        Some(first)
    }

    /// Hands `slot` to the RT thread, keeping a copy of its spline to splice onto later.
    fn hand_over(
        &mut self,
        mut slot: Box<ReferenceSlot>,
        handover: Handover,
        ends: &mut GatewayEnds,
    ) -> Result<(), (u32, String)> {
        slot.handover = handover;
        let id = slot.trajectory_id;
        let copy = match &slot.reference {
            Reference::Spline(spline) => Some(spline.clone()),
            _ => None,
        };
        if let Err(rtrb::PushError::Full(slot)) = ends.slots_in.push(slot) {
            ends.idle_slots.push(slot);
            return Err((
                REJECT_BUSY,
                "the RT thread did not take the trajectory, retry".into(),
            ));
        }
        if let Some(copy) = copy {
            self.mirrors.retain(|(mirror_id, _)| *mirror_id != id);
            self.mirrors.push((id, copy));
        }
        Ok(())
    }

    /// A fresh ticket, armed in `status` (before its slot is pushed).
    fn arm_ticket(&mut self, status: &SharedStatus) -> u32 {
        self.last_ticket = self.last_ticket.wrapping_add(1).max(1);
        status.handover_answer.arm(self.last_ticket);
        self.last_ticket
    }

    /// Waits until the RT thread took or refused the hand-over of `ticket`; past
    /// [`handover_answer_wait`] (or when the loop has ended) withdraws it. Meanwhile it keeps
    /// the telemetry ring from filling: in lockstep the RT thread waits for room there and
    /// would never reach the slot.
    fn await_handover(
        &mut self,
        ticket: u32,
        ends: &mut GatewayEnds,
        status: &SharedStatus,
    ) -> HandoverOutcome {
        let give_up = std::time::Instant::now() + handover_answer_wait(self.period_s);
        loop {
            let outcome = status.handover_answer.outcome(ticket);
            if outcome != HandoverOutcome::Pending {
                return outcome;
            }
            if status.loop_ended.load(Ordering::Acquire) || std::time::Instant::now() >= give_up {
                return status.handover_answer.withdraw(ticket);
            }
            while let Ok(record) = ends.telemetry.pop() {
                self.backlog.push(record);
            }
            std::thread::sleep(HANDOVER_ANSWER_POLL);
        }
    }

    /// The client's answer to a queue or splice hand-over, from what the RT thread did.
    fn handover_answer(
        &self,
        outcome: HandoverOutcome,
        what: &str,
        base_id: u32,
        accepted: String,
    ) -> Result<String, (u32, String)> {
        let refused = |reason: String| {
            Err((
                REJECT_INVALID_STATE,
                format!("{what}: {reason}; nothing changed, upload it again"),
            ))
        };
        match outcome {
            HandoverOutcome::Taken => Ok(accepted),
            HandoverOutcome::Refused(HandoverRefusal::JunctionPassed { clock_t_s }) => {
                refused(format!(
                    "the junction had passed when the RT thread got it (trajectory {base_id} was \
                     at t = {clock_t_s:.3} s; a larger trajectory.splice_lead_s leaves more time)"
                ))
            }
            HandoverOutcome::Refused(HandoverRefusal::BaseNotRunning) => {
                refused(format!("trajectory {base_id} no longer runs"))
            }
            HandoverOutcome::Refused(HandoverRefusal::SplicePending) => refused(format!(
                "a splice onto trajectory {base_id} is pending and replaces its end"
            )),
            HandoverOutcome::Refused(HandoverRefusal::StartMismatch) => refused(format!(
                "trajectory {base_id} had ended and it does not begin where the loop holds"
            )),
            HandoverOutcome::Withdrawn | HandoverOutcome::Pending => Err((
                REJECT_BUSY,
                format!(
                    "{what}: the RT thread did not take it within {} ms; nothing changed, retry",
                    handover_answer_wait(self.period_s).as_millis()
                ),
            )),
        }
    }

    fn mirror(&self, id: u32) -> Option<&JointSpline> {
        self.mirrors
            .iter()
            .rev()
            .find(|(mirror_id, _)| *mirror_id == id)
            .map(|(_, spline)| spline)
    }

    /// `UploadCommit`, by state and flags (`UPLOAD_FLAG_*` of shm-types).
    fn commit(
        &mut self,
        request: &ClientRequest,
        client: u128,
        ends: &mut GatewayEnds,
        status: &SharedStatus,
        state: u32,
    ) -> Result<String, (u32, String)> {
        let flags = request.flags;
        let queue = flags & UPLOAD_FLAG_QUEUE != 0;
        let splice = flags & UPLOAD_FLAG_SPLICE != 0;
        let unknown = flags & !(UPLOAD_FLAG_QUEUE | UPLOAD_FLAG_SPLICE);
        if unknown != 0 || (queue && splice) {
            self.upload.discard(client, request.trajectory_id);
            return Err((
                REJECT_INVALID_ARGUMENT,
                format!("commit flags {flags:#x}: expected 0, 1 (queue) or 2 (splice), not both"),
            ));
        }
        let id = request.trajectory_id;
        let streaming = self.last.flags & TELEMETRY_FLAG_STREAMING != 0;
        let hold = self.last.q_des_rad;
        match state {
            STATE_READY => {
                let slot = self.upload.commit(
                    client,
                    request,
                    CommitBase::AtRest(hold),
                    &mut ends.idle_slots,
                )?;
                let n_points = slot.n_points;
                if queue || splice {
                    self.hand_over(slot, Handover::Start, ends)?;
                    self.push(ends, RtCommand::Request(Request::Start))?;
                    Ok(format!(
                        "trajectory {id} ({n_points} points) valid; nothing running, started"
                    ))
                } else {
                    self.upload.keep_committed(slot, &mut ends.idle_slots);
                    Ok(format!(
                        "trajectory {id} ({n_points} points) valid and committed; start it"
                    ))
                }
            }
            STATE_RUNNING if !streaming => {
                let base_id = self.last.trajectory_id;
                let Some(current) = self.mirror(base_id).cloned() else {
                    self.upload.discard(client, request.trajectory_id);
                    return Err((
                        REJECT_INVALID_STATE,
                        format!(
                            "trajectory {base_id} runs but was not uploaded (--trajectory): \
                             stop it or wait until it ends"
                        ),
                    ));
                };
                if splice {
                    let now_t_s = self.last.trajectory_time_s;
                    let timing = SpliceTiming {
                        now_t_s,
                        at_t_s: now_t_s + self.splice_lead_s.max(self.period_s),
                        cycle_s: self.period_s,
                    };
                    // A junction at or past the end never comes: the base ends first, and the
                    // splice would be given back unplayed after the client was told "spliced".
                    if timing.at_t_s >= current.end_t_s() {
                        self.upload.discard(client, request.trajectory_id);
                        return Err((
                            REJECT_INVALID_STATE,
                            format!(
                                "trajectory {id} not spliced onto {base_id}: the junction at its \
                                 t = {:.3} s (now {now_t_s:.3} s + trajectory.splice_lead_s) is \
                                 not before its end at t = {:.3} s; nothing changed, upload it \
                                 again (with --queue if it begins where {base_id} ends)",
                                timing.at_t_s,
                                current.end_t_s()
                            ),
                        ));
                    }
                    let slot = self.upload.commit(
                        client,
                        request,
                        CommitBase::Splice(&current, timing),
                        &mut ends.idle_slots,
                    )?;
                    let ticket = self.arm_ticket(status);
                    let handover = Handover::Splice {
                        base_id,
                        at_t_s: timing.at_t_s,
                        ticket,
                    };
                    self.hand_over(slot, handover, ends)?;
                    let outcome = self.await_handover(ticket, ends, status);
                    let mut accepted = format!(
                        "trajectory {id} spliced onto {base_id} at its t = {:.3} s",
                        timing.at_t_s
                    );
                    if outcome == HandoverOutcome::Taken {
                        if let Some((old_id, _)) = self.pending_splice.replace((id, base_id)) {
                            accepted.push_str(&format!("; replaces pending splice {old_id}"));
                        }
                        if let Some((queued_id, _)) = self.pending_queue.take() {
                            accepted.push_str(&format!(
                                "; queued {queued_id} dropped (it followed the replaced end)"
                            ));
                        }
                    }
                    self.handover_answer(
                        outcome,
                        &format!("trajectory {id} not spliced onto {base_id}"),
                        base_id,
                        accepted,
                    )
                } else {
                    // A queue or plain commit follows a pending splice (which replaces the
                    // running trajectory's end).
                    let (base_id, current) = match self.pending_splice {
                        Some((splice_id, _)) => match self.mirror(splice_id) {
                            Some(spliced) => (splice_id, spliced.clone()),
                            None => (base_id, current),
                        },
                        _ => (base_id, current),
                    };
                    let end = current.end_state();
                    let slot = self.upload.commit(
                        client,
                        request,
                        CommitBase::After(end),
                        &mut ends.idle_slots,
                    )?;
                    if queue {
                        let ticket = self.arm_ticket(status);
                        self.hand_over(slot, Handover::Queue { base_id, ticket }, ends)?;
                        let outcome = self.await_handover(ticket, ends, status);
                        let mut accepted = format!(
                            "trajectory {id} queued: starts when {base_id} ends at its t = {:.3} s",
                            current.end_t_s()
                        );
                        if outcome == HandoverOutcome::Taken
                            && let Some((old_id, _)) = self.pending_queue.replace((id, base_id))
                        {
                            accepted.push_str(&format!("; replaces queued {old_id}"));
                        }
                        self.handover_answer(
                            outcome,
                            &format!("trajectory {id} not queued after {base_id}"),
                            base_id,
                            accepted,
                        )
                    } else {
                        self.upload.keep_committed(slot, &mut ends.idle_slots);
                        Ok(format!(
                            "trajectory {id} valid and committed (from the end of {base_id}); \
                             start it when {base_id} has ended, or commit with the queue or \
                             splice flag"
                        ))
                    }
                }
            }
            _ => {
                self.upload.discard(client, request.trajectory_id);
                Err((
                    REJECT_INVALID_STATE,
                    format!(
                        "commit is not allowed in state {}{}; wait for ready",
                        state_name(state),
                        if streaming { " (streaming)" } else { "" }
                    ),
                ))
            }
        }
    }

    /// `StreamSetpoint`: checks the setpoints and queues them for the RT thread.
    fn stream_setpoint(
        &mut self,
        request: &ClientRequest,
        ends: &mut GatewayEnds,
        state: u32,
    ) -> Result<String, (u32, String)> {
        let streaming = self.last.flags & TELEMETRY_FLAG_STREAMING != 0;
        match state {
            STATE_READY => {}
            STATE_RUNNING if streaming => {}
            _ => {
                return Err((
                    REJECT_INVALID_STATE,
                    format!(
                        "stream setpoints are not allowed in state {}{}",
                        state_name(state),
                        if state == STATE_RUNNING {
                            " (a trajectory runs; stop it first)"
                        } else {
                            ""
                        }
                    ),
                ));
            }
        }
        if usize::from(request.header.n_joints) != self.n_joints {
            return Err((
                REJECT_INVALID_ARGUMENT,
                format!(
                    "the setpoint has {} joints, the daemon drives {}",
                    request.header.n_joints, self.n_joints
                ),
            ));
        }
        let points = request.valid_points();
        if points.is_empty() {
            return Err((
                REJECT_INVALID_ARGUMENT,
                "n_points is 0: send one setpoint (or several in time order)".into(),
            ));
        }
        // In Ready a new stream begins, unless its first setpoints are still on their way to
        // the RT thread (sent moments ago); a stream that starved and stopped is over.
        let recent = self
            .stream_sent_at
            .is_some_and(|sent| sent.elapsed() < Duration::from_millis(50));
        if !(state == STATE_RUNNING || recent) {
            self.stream_check.reset();
        }
        let limits = *self.upload.spline_limits();
        // All points checked (on a copy) before any is queued: a rejected request queues none.
        let mut check = self.stream_check;
        crate::stream::check_setpoints(
            points,
            &mut check,
            &limits,
            self.upload.joint_names(),
            self.n_joints,
            &self.last.q_des_rad,
        )
        .map_err(|message| (REJECT_INVALID_TRAJECTORY, message))?;
        for point in points {
            let stream_point = crate::stream::stream_point(point);
            self.push(ends, RtCommand::Setpoint(stream_point))?;
            // Passes: the same points passed on the copy.
            let _ = self
                .stream_check
                .check(&stream_point, &limits, self.n_joints);
            self.stream_sent_at = Some(std::time::Instant::now());
        }
        Ok(String::new())
    }
}

/// The `PARAM_*` bits a `SetParams` may carry; any other bit is refused (a newer client's
/// field that this daemon would silently ignore).
pub const KNOWN_PARAM_BITS: u32 =
    PARAM_MBAR | PARAM_KD | PARAM_KP | PARAM_TORQUE_LIMIT | PARAM_TDE_CUTOFF | PARAM_CONTROLLER;

/// `SetParams`: `current` with the fields of `request.param_mask` replaced, checked whole
/// before anything is applied (`ControllerConfig::validate`: `mbar` finite and > 0, gains
/// finite and >= 0, torque limits > 0, cut-off finite and > 0; then
/// `stability::check_rate_bounds`: `0 < kd dt < 2`, `0 <= kp dt^2 < 4 - 2 kd dt`; then, for
/// TDC and TDCIM, `stability::check_inertia_ranges`: `0 < mbar < 2 min` of each joint's
/// `inertia_ranges` entry, where the configuration gives one). A refusal
/// is `REJECT_INVALID_ARGUMENT` with a message naming the joint (by `joint_names`), the
/// parameter, its value and the bound. Pure: the gateway calls it, tests call it directly.
pub fn merge_params(
    current: &ControllerConfig,
    joint_names: &[String],
    inertia_ranges: &[Option<[f64; 2]>],
    request: &ClientRequest,
) -> Result<ControllerConfig, (u32, String)> {
    let n_joints = current.n_joints.min(MAX_JOINTS);
    let joint_name =
        |joint_idx: usize| -> &str { joint_names.get(joint_idx).map_or("?", String::as_str) };
    let mask = request.param_mask;
    if mask == 0 {
        return Err((
            REJECT_INVALID_ARGUMENT,
            "param_mask is 0: nothing to change".into(),
        ));
    }
    if mask & !KNOWN_PARAM_BITS != 0 {
        return Err((
            REJECT_INVALID_ARGUMENT,
            format!(
                "param_mask {mask:#x} has unknown bits {:#x} (known: {KNOWN_PARAM_BITS:#x}); \
                 nothing applied",
                mask & !KNOWN_PARAM_BITS
            ),
        ));
    }
    let joint_fields = PARAM_MBAR | PARAM_KD | PARAM_KP | PARAM_TORQUE_LIMIT;
    if mask & joint_fields != 0 && request.header.n_joints as usize != n_joints {
        return Err((
            REJECT_INVALID_ARGUMENT,
            format!(
                "the request carries {} joints, the daemon drives {n_joints}",
                request.header.n_joints
            ),
        ));
    }
    let params = &request.params;
    let mut config = *current;
    for joint_idx in 0..n_joints {
        let joint = &mut config.joints[joint_idx];
        if mask & PARAM_MBAR != 0 {
            joint.mbar = params.mbar[joint_idx];
        }
        if mask & PARAM_KD != 0 {
            joint.kd = params.kd_per_s[joint_idx];
        }
        if mask & PARAM_KP != 0 {
            joint.kp = params.kp_per_s2[joint_idx];
        }
        if mask & PARAM_TORQUE_LIMIT != 0 {
            joint.torque_limit_nm = params.torque_limit_nm[joint_idx];
        }
    }
    if mask & PARAM_TDE_CUTOFF != 0 {
        config.tde_cutoff_hz = if params.tde_cutoff_hz == 0.0 {
            None
        } else {
            Some(params.tde_cutoff_hz)
        };
    }
    if mask & PARAM_CONTROLLER != 0 {
        config.kind = match params.controller {
            CONTROLLER_PD => ControllerKind::Pd,
            CONTROLLER_TDC => ControllerKind::Tdc,
            CONTROLLER_TDCIM => ControllerKind::Tdcim,
            other => {
                return Err((
                    REJECT_INVALID_ARGUMENT,
                    format!("controller {other} is unknown, expected 0 (pd), 1 (tdc) or 2 (tdcim)"),
                ));
            }
        };
    }
    config.validate().map_err(|error| {
        let message = match error {
            // "joint 0: mbar = -1 is invalid, …" names the joint by its index; say its name.
            tdcim_control::ConfigError::Gain { joint_idx, .. } => {
                let text = error.to_string();
                let prefix = format!("joint {joint_idx}: ");
                format!(
                    "joint {}: {}",
                    joint_name(joint_idx),
                    text.strip_prefix(&prefix).unwrap_or(&text)
                )
            }
            other => other.to_string(),
        };
        (REJECT_INVALID_ARGUMENT, message)
    })?;
    // Checked before anything is applied: gains that cannot be stable at this rate.
    tdcim_control::stability::check_rate_bounds(&config).map_err(|error| {
        (
            REJECT_INVALID_ARGUMENT,
            format!("joint {}: {error}", joint_name(error.joint_idx())),
        )
    })?;
    // And Mbar against the plant's inertia range, where the configuration gives one.
    // ... and the closed loop over that range: gains and Mbar that pass both bounds and still
    // never come to rest.
    tdcim_control::stability::check_plant_bounds(&config, inertia_ranges).map_err(|error| {
        (
            REJECT_INVALID_ARGUMENT,
            format!("joint {}: {error}", joint_name(error.joint_idx())),
        )
    })?;
    Ok(config)
}

/// The daemon state as the gateway sees it (for messages).
pub fn state_of(status: &SharedStatus) -> State {
    match status.state.load(Ordering::Relaxed) {
        STATE_READY => State::Ready,
        STATE_RUNNING => State::Running,
        STATE_STOPPING => State::Stopping,
        STATE_FAULT => State::Fault,
        _ => State::Init,
    }
}
