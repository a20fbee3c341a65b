//! The daemon's command channel from the client side: opens `CONTROL_SERVICE`
//! (request-response `ClientRequest` → `ClientResponse`), sends one request at a time and waits
//! for its answer with a timeout; chunked trajectory upload. Failures map to the exit codes
//! (rejected input → 2; refused in the daemon's state, busy or internal → 1; unreachable → 3).

use std::time::{Duration, Instant};

use iceoryx2::pending_response::PendingResponse;
use iceoryx2::port::client::Client;
use iceoryx2::prelude::*;
use tdcim_shm_types::*;

use iceoryx2::service::builder::request_response::RequestResponseOpenError;
use iceoryx2::service::port_factory::client::ClientCreateError;

use crate::exit::{Failure, fail_busy, fail_refused, fail_rejected, fail_unreachable};
use crate::trajfile::TrajFile;

/// A connection to tdcimd's command channel.
pub struct Daemon {
    // The node must outlive its ports.
    client: Client<ipc::Service, ClientRequest, (), ClientResponse, ()>,
    service: iceoryx2::service::port_factory::request_response::PortFactory<
        ipc::Service,
        ClientRequest,
        (),
        ClientResponse,
        (),
    >,
    _node: Node<ipc::Service>,
    next_request_id: u32,
    timeout: Duration,
    instance: String,
}

/// A request sent by [`Daemon::send`] whose answer has not been read yet.
pub struct Pending {
    pending: PendingResponse<ipc::Service, ClientRequest, (), ClientResponse, ()>,
    request_id: u32,
    kind_name: &'static str,
}

/// `response` to `request` if the daemon accepted it; a rejection becomes an error naming the
/// reason: exit 2 for a rejected request (bad argument, trajectory, sequence, capacity), exit 1
/// for one refused in the daemon's current state (`invalid-state`: start while running, reset
/// without a fault), for `busy` and for `internal`.
pub fn accepted(
    request: &ClientRequest,
    response: ClientResponse,
) -> anyhow::Result<ClientResponse> {
    if response.is_accepted() {
        return Ok(response);
    }
    let kind_name = RequestKind::from_u32(request.kind).map_or("?", RequestKind::name);
    if response.reject_code == REJECT_BUSY {
        return Err(fail_busy(format!(
            "tdcimd is busy: {kind_name} not done ({}); retry",
            response.message()
        )));
    }
    let message = format!(
        "{kind_name} rejected ({}): {}",
        reject_name(response.reject_code),
        response.message()
    );
    // Not now (the daemon's state) or not this daemon (internal) is exit 1; the request
    // itself being wrong is exit 2.
    match response.reject_code {
        REJECT_INVALID_STATE | REJECT_INTERNAL => Err(fail_refused(message)),
        _ => Err(fail_rejected(message)),
    }
}

/// The name `tdcim` shows in a rejection, for a `REJECT_*` code.
pub fn reject_name(code: u32) -> &'static str {
    match code {
        REJECT_NONE => "none",
        REJECT_BAD_REQUEST => "bad-request",
        REJECT_INVALID_STATE => "invalid-state",
        REJECT_INVALID_ARGUMENT => "invalid-argument",
        REJECT_UPLOAD_SEQUENCE => "upload-sequence",
        REJECT_CAPACITY => "capacity",
        REJECT_INVALID_TRAJECTORY => "invalid-trajectory",
        REJECT_BUSY => "busy",
        REJECT_INTERNAL => "internal",
        _ => "unknown",
    }
}

/// Creates an iceoryx2 node for the client; `handle_signals` lets `node.wait` report Ctrl-C
/// and SIGTERM instead of the process dying.
pub fn client_node(name: &str, handle_signals: bool) -> anyhow::Result<Node<ipc::Service>> {
    set_log_level(LogLevel::Error);
    // A user outside group tdcim may still get a node (measured in the systemd VM test) but
    // never sees the services under the root path: that is "join the group", not "no tdcimd
    // serves", which told a non-member to start a daemon that was running.
    if let Some(root_path) = root_path_denied() {
        return Err(Failure::permission_denied(&root_path).into());
    }
    let mode = if handle_signals {
        SignalHandlingMode::HandleTerminationRequests
    } else {
        SignalHandlingMode::Disabled
    };
    NodeBuilder::new()
        .name(
            &name
                .try_into()
                .map_err(|error| anyhow::anyhow!("node name {name}: {error:?}"))?,
        )
        .signal_handling_mode(mode)
        .create::<ipc::Service>()
        .map_err(|error| {
            if let Some(root_path) = root_path_denied() {
                anyhow::Error::new(Failure::permission_denied(&root_path))
            } else {
                anyhow::anyhow!("cannot create an iceoryx2 node: {error:?}")
            }
        })
}

/// The iceoryx2 root path, when this user may not enter it: the installed one,
/// `/run/tdcim`, is `tdcim:tdcim 0770`, so only members of group `tdcim` get in.
fn root_path_denied() -> Option<String> {
    let root_path = iceoryx2::config::Config::global_config()
        .global
        .root_path()
        .to_string();
    match std::fs::read_dir(&root_path) {
        Err(error) if error.kind() == std::io::ErrorKind::PermissionDenied => Some(root_path),
        _ => None,
    }
}

/// The iceoryx2 service name of `base` under `instance`.
pub fn iox_service_name(instance: &str, base: &str) -> anyhow::Result<ServiceName> {
    let name = service_name(instance, base)
        .map_err(|error| Failure::rejected(format!("instance name `{instance}`: {error}")))?;
    name.as_str()
        .try_into()
        .map_err(|error| anyhow::anyhow!("service name {name}: {error:?}"))
}

impl Daemon {
    /// Opens the command channel of the daemon instance `instance` (empty: the default one).
    pub fn connect(instance: &str, timeout: Duration) -> anyhow::Result<Daemon> {
        let node = client_node("tdcim-client", false)?;
        let name = iox_service_name(instance, CONTROL_SERVICE)?;
        let service = node
            .service_builder(&name)
            .request_response::<ClientRequest, ClientResponse>()
            .open()
            .map_err(|error| open_error(&name, error))?;
        let client = service
            .client_builder()
            .create()
            .map_err(|error| match error {
                ClientCreateError::ExceedsMaxSupportedClients => fail_busy(format!(
                    "tdcimd on `{name}` is busy: all {} client slots are taken; retry when a \
                 client has finished",
                    service.static_config().max_clients()
                )),
                other => anyhow::anyhow!("cannot attach to `{name}`: {other:?}"),
            })?;
        Ok(Daemon {
            client,
            service,
            _node: node,
            next_request_id: std::process::id().wrapping_mul(1000),
            timeout,
            instance: instance.to_string(),
        })
    }

    /// Sends `request` (its `request_id` is set here) and waits for the answer as long as
    /// `--timeout-ms` (the `timeout` given to [`Self::connect`]) allows.
    pub fn call(&mut self, request: ClientRequest) -> anyhow::Result<ClientResponse> {
        self.call_within(request, self.timeout)
    }

    /// Like [`Self::call`], but waits at most `timeout` for this one answer.
    pub fn call_within(
        &mut self,
        request: ClientRequest,
        timeout: Duration,
    ) -> anyhow::Result<ClientResponse> {
        let pending = self.send(request)?;
        self.answer(&pending, timeout)
    }

    /// Sends `request` (its `request_id` is set here) without waiting: its answer is read
    /// with [`Self::answer`]; a dropped [`Pending`] tells the daemon nobody listens.
    pub fn send(&mut self, mut request: ClientRequest) -> anyhow::Result<Pending> {
        self.next_request_id = self.next_request_id.wrapping_add(1);
        request.request_id = self.next_request_id;
        let kind_name = RequestKind::from_u32(request.kind).map_or("?", RequestKind::name);
        let pending = self.client.send_copy(request).map_err(|error| {
            fail_unreachable(format!("cannot send {kind_name} to tdcimd: {error:?}"))
        })?;
        Ok(Pending {
            pending,
            request_id: request.request_id,
            kind_name,
        })
    }

    /// Waits at most `timeout` for the answer to `pending`. No answer in time is "busy"
    /// (exit 1) while the daemon's server port is there, "unreachable" (exit 3) otherwise;
    /// both messages name the request and the time waited.
    pub fn answer(&self, pending: &Pending, timeout: Duration) -> anyhow::Result<ClientResponse> {
        let kind_name = pending.kind_name;
        let deadline = Instant::now() + timeout;
        loop {
            match pending.pending.receive() {
                Ok(Some(response)) => {
                    let response = *response.payload();
                    response.validate().map_err(|error| {
                        anyhow::anyhow!("the daemon's answer is malformed: {error}")
                    })?;
                    if response.request_id != pending.request_id {
                        continue;
                    }
                    return Ok(response);
                }
                Ok(None) => {}
                Err(error) => {
                    return Err(fail_unreachable(format!(
                        "lost the answer to {kind_name}: {error:?}"
                    )));
                }
            }
            if Instant::now() >= deadline {
                return Err(self.no_answer(kind_name, timeout));
            }
            std::thread::sleep(Duration::from_micros(200));
        }
    }

    /// The error for no answer to `kind_name` within `timeout`.
    fn no_answer(&self, kind_name: &str, timeout: Duration) -> anyhow::Error {
        let instance = if self.instance.is_empty() {
            "the default instance".to_string()
        } else {
            format!("instance `{}`", self.instance)
        };
        if self.service.dynamic_config().number_of_servers() > 0 {
            // The daemon's server port is there: it runs, but did not get to us.
            return fail_busy(format!(
                "tdcimd ({instance}) is busy: it did not answer {kind_name} within {:.1} s; \
                 retry, or allow longer with --timeout-ms",
                timeout.as_secs_f64()
            ));
        }
        fail_unreachable(format!(
            "tdcimd ({instance}) did not answer {kind_name} within {:.1} s; is it running? \
             (`systemctl status tdcimd`, or start it)",
            timeout.as_secs_f64()
        ))
    }

    /// Like [`Self::call`], but a rejection becomes an error naming the reason: exit 2 for a
    /// rejected request (bad argument, trajectory, sequence, capacity), exit 1 for one refused
    /// in the daemon's current state (`invalid-state`: start while running, reset without a
    /// fault), for `busy` and for `internal`.
    pub fn call_accepted(&mut self, request: ClientRequest) -> anyhow::Result<ClientResponse> {
        let response = self.call(request)?;
        accepted(&request, response)
    }

    /// Uploads `file` atomically as trajectory `trajectory_id`: begin, chunks of
    /// [`MAX_POINTS_PER_CHUNK`] points, commit with `flags` (0, [`UPLOAD_FLAG_QUEUE`] or
    /// [`UPLOAD_FLAG_SPLICE`]). Returns the commit's answer.
    pub fn upload(
        &mut self,
        file: &TrajFile,
        trajectory_id: u32,
        flags: u32,
    ) -> anyhow::Result<ClientResponse> {
        let points: Vec<TrajPoint> = file.points.iter().map(to_traj_point).collect();
        let (commit, response) =
            self.upload_points(&points, file.n_joints() as u16, trajectory_id, flags)?;
        accepted(&commit, response)
    }

    /// Uploads `points` of `n_joints` joints as trajectory `trajectory_id` like
    /// [`Self::upload`]; a rejected begin or chunk is an error, the commit's answer is
    /// returned as it came (with the commit request), accepted or not.
    pub fn upload_points(
        &mut self,
        points: &[TrajPoint],
        n_joints: u16,
        trajectory_id: u32,
        flags: u32,
    ) -> anyhow::Result<(ClientRequest, ClientResponse)> {
        let total_points = u32::try_from(points.len())
            .map_err(|_| fail_rejected("the trajectory has too many points"))?;
        let mut begin = ClientRequest::new(RequestKind::UploadBegin, 0, n_joints);
        begin.trajectory_id = trajectory_id;
        begin.total_points = total_points;
        self.call_accepted(begin)?;
        for (chunk_index, chunk) in points.chunks(MAX_POINTS_PER_CHUNK).enumerate() {
            let mut request = ClientRequest::new(RequestKind::UploadChunk, 0, n_joints);
            request.trajectory_id = trajectory_id;
            request.chunk_index = chunk_index as u32;
            request.n_points = chunk.len() as u32;
            request.points[..chunk.len()].copy_from_slice(chunk);
            self.call_accepted(request)?;
        }
        let mut commit = ClientRequest::new(RequestKind::UploadCommit, 0, n_joints);
        commit.trajectory_id = trajectory_id;
        commit.total_points = total_points;
        commit.flags = flags;
        let response = self.call(commit)?;
        Ok((commit, response))
    }

    /// A request of `kind` without payload.
    pub fn simple(&mut self, kind: RequestKind) -> anyhow::Result<ClientResponse> {
        self.call_accepted(ClientRequest::new(kind, 0, 0))
    }

    /// The daemon's status.
    pub fn status(&mut self) -> anyhow::Result<StatusReport> {
        Ok(self.simple(RequestKind::Status)?.status)
    }
}

/// The client's error for a failed open of the control service: exit 3 only when no daemon
/// serves it, "busy" (exit 1) when it is there but full.
fn open_error(name: &ServiceName, error: RequestResponseOpenError) -> anyhow::Error {
    use RequestResponseOpenError as E;
    match error {
        E::DoesNotExist => fail_unreachable(format!(
            "no tdcimd serves `{name}`; start it (`tdcimd --config ...`, or `systemctl start \
             tdcimd`), or pass the right --instance"
        )),
        E::IsMarkedForDestruction => fail_unreachable(format!(
            "tdcimd on `{name}` is shutting down; start it again, or retry"
        )),
        E::ExceedsMaxNumberOfNodes => fail_busy(format!(
            "tdcimd on `{name}` is busy: the most processes that may use it at once already \
             do; retry when a client has finished"
        )),
        E::InsufficientPermissions => match root_path_denied() {
            Some(root_path) => Failure::permission_denied(&root_path).into(),
            None => anyhow::anyhow!("permission denied opening `{name}`"),
        },
        E::IncompatibleRequestType | E::IncompatibleResponseType => anyhow::anyhow!(
            "tdcimd on `{name}` speaks another frame layout than this client (ABI v{ABI_VERSION}); \
             install client and daemon from one release"
        ),
        other => anyhow::anyhow!("cannot open `{name}`: {other:?}"),
    }
}

/// A file point as a wire point.
pub fn to_traj_point(point: &crate::trajfile::FilePoint) -> TrajPoint {
    let mut wire = TrajPoint::zeroed();
    wire.t_s = point.t;
    for (slot, value) in wire.q_rad.iter_mut().zip(&point.q) {
        *slot = *value;
    }
    if let Some(qd) = &point.qd {
        for (slot, value) in wire.qd_rad_s.iter_mut().zip(qd) {
            *slot = *value;
        }
        wire.flags |= POINT_FLAG_HAS_VELOCITY;
    }
    wire
}

/// A JSON view of a status report.
pub fn status_json(status: &StatusReport) -> serde_json::Value {
    serde_json::json!({
        "state": state_name(status.state),
        "fault": fault_name(status.fault_code),
        "fault_code": status.fault_code,
        "cycle": status.cycle,
        "overruns": status.overrun_count,
        "sensor_misses": status.sensor_misses,
        "telemetry_drops": status.telemetry_drops,
        "trajectory_id": status.trajectory_id,
        "trajectory_points": status.trajectory_points,
        "holding": status.flags & TELEMETRY_FLAG_HOLDING != 0,
        "lockstep": status.flags & TELEMETRY_FLAG_LOCKSTEP != 0,
        "streaming": status.flags & TELEMETRY_FLAG_STREAMING != 0,
        "recorder_path": status.recorder_path(),
        "joints": joint_names(status),
        "max_trajectory_points": status.max_trajectory_points,
        "csv_rows_lost": status.csv_rows_lost,
        "recorder_failures": status.recorder_failures,
    })
}

/// The joint names a status report carries (up to the first empty one).
pub fn joint_names(status: &StatusReport) -> Vec<String> {
    (0..MAX_JOINTS)
        .map(|joint_idx| status.joint_name(joint_idx))
        .take_while(|name| !name.is_empty())
        .map(str::to_string)
        .collect()
}

/// A human view of a status report, one line.
pub fn status_text(status: &StatusReport) -> String {
    let mut flags = Vec::new();
    if status.flags & TELEMETRY_FLAG_HOLDING != 0 {
        flags.push("holding");
    }
    if status.flags & TELEMETRY_FLAG_LOCKSTEP != 0 {
        flags.push("lockstep");
    }
    if status.flags & TELEMETRY_FLAG_STREAMING != 0 {
        flags.push("streaming");
    }
    format!(
        "state {} (fault {}), cycle {}, overruns {}, sensor misses {}, telemetry drops {}, \
         trajectory {} ({} points), joints {}{}",
        state_name(status.state),
        fault_name(status.fault_code),
        status.cycle,
        status.overrun_count,
        status.sensor_misses,
        status.telemetry_drops,
        status.trajectory_id,
        status.trajectory_points,
        joint_names(status).join(", "),
        if flags.is_empty() {
            String::new()
        } else {
            format!(", {}", flags.join(", "))
        }
    ) + &output_failures(status)
}

/// The daemon's output failures, said only when there are any.
fn output_failures(status: &StatusReport) -> String {
    let mut failures = Vec::new();
    if status.csv_rows_lost > 0 {
        failures.push(format!("{} telemetry CSV rows lost", status.csv_rows_lost));
    }
    if status.recorder_failures > 0 {
        failures.push(format!(
            "{} flight-recorder files not written",
            status.recorder_failures
        ));
    }
    if failures.is_empty() {
        String::new()
    } else {
        format!("; OUTPUT FAILURES: {}", failures.join(", "))
    }
}
