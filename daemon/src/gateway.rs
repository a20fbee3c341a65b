//! The gateway thread (normal priority): publishes the RT thread's telemetry records on
//! `TELEMETRY_SERVICE`, optionally writes them to a CSV file, and serves the client command
//! channel on `CONTROL_SERVICE` (request-response `ClientRequest` → `ClientResponse`).
//!
//! It owns every iceoryx2 port that clients touch, so clients coming and going never cause a
//! system call in the RT thread. It talks to the RT thread only through the rings of `ring`.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use iceoryx2::prelude::*;
use tdcim_control::{ControllerConfig, ControllerKind, MAX_JOINTS, Nanos};
use tdcim_shm_types::*;

use crate::ring::{GatewayEnds, RtCommand, SharedStatus, TelemetryRecord};
use crate::supervisor::{Request, State};
use crate::upload::Upload;

/// What the gateway needs to know.
pub struct GatewaySettings {
    /// Service prefix.
    pub instance: String,
    /// Joint names, in order.
    pub joint_names: Vec<String>,
    /// The controller configuration in force at start (SetParams edits a copy of it).
    pub controller_config: ControllerConfig,
    /// Telemetry subscriber buffer, frames.
    pub subscriber_buffer: usize,
    /// Maximum telemetry subscribers.
    pub max_subscribers: usize,
    /// Write every telemetry record here as CSV (debug / tests).
    pub telemetry_csv: Option<PathBuf>,
    /// Id of the trajectory given with `--trajectory` (0: none).
    pub cli_trajectory_id: u32,
    /// Upload limits and staging.
    pub upload: Upload,
}

fn iox_error(what: &str, error: impl core::fmt::Debug) -> anyhow::Error {
    anyhow::anyhow!("{what}: {error:?}")
}

/// Writes the CSV header: the columns of `tdcim-plant-sim offline --out` first (`t_s`, then per
/// joint q, qd, q_des, e, tau, hhat, eps), then the daemon's own columns.
pub fn write_csv_header(out: &mut dyn Write, joint_names: &[String]) -> std::io::Result<()> {
    write!(out, "t_s")?;
    for name in joint_names {
        for column in [
            "q_rad",
            "qd_rad_s",
            "q_des_rad",
            "e_rad",
            "tau_nm",
            "hhat_nm",
            "eps_rad_s2",
        ] {
            write!(out, ",{column}_{name}")?;
        }
    }
    writeln!(
        out,
        ",cycle,state,fault_code,flags,sensor_seq,wakeup_latency_ns,sensor_wait_ns,compute_ns,\
         overrun_count,sensor_misses,telemetry_drops"
    )
}

/// Writes one record as a CSV row; floats in Rust's shortest round-trip form, like offline.
pub fn write_csv_row(
    out: &mut dyn Write,
    record: &TelemetryRecord,
    n_joints: usize,
) -> std::io::Result<()> {
    let frame = &record.frame;
    write!(out, "{}", Nanos(record.measurement_time_ns).as_secs_f64())?;
    for joint_idx in 0..n_joints {
        write!(
            out,
            ",{},{},{},{},{},{},{}",
            frame.q_rad[joint_idx],
            frame.qd_rad_s[joint_idx],
            frame.q_des_rad[joint_idx],
            frame.e_rad[joint_idx],
            frame.tau_nm[joint_idx],
            frame.hhat_nm[joint_idx],
            frame.eps[joint_idx],
        )?;
    }
    writeln!(
        out,
        ",{},{},{},{},{},{},{},{},{},{},{}",
        frame.cycle,
        frame.state,
        frame.fault_code,
        frame.flags,
        frame.sensor_seq,
        frame.wakeup_latency_ns,
        frame.sensor_wait_ns,
        frame.compute_ns,
        frame.overrun_count,
        frame.sensor_misses,
        frame.telemetry_drops
    )
}

/// Runs the gateway until the RT loop has ended and every record is out.
pub fn run(
    settings: GatewaySettings,
    mut ends: GatewayEnds,
    status: Arc<SharedStatus>,
) -> anyhow::Result<()> {
    let n_joints = settings.joint_names.len();
    let node = NodeBuilder::new()
        .name(
            &"tdcimd-gateway"
                .try_into()
                .map_err(|e| iox_error("node name", e))?,
        )
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| iox_error("create the gateway node", e))?;
    let telemetry_name = service_name(&settings.instance, TELEMETRY_SERVICE)
        .map_err(|e| anyhow::anyhow!("telemetry service name: {e}"))?;
    let telemetry_service = node
        .service_builder(
            &telemetry_name
                .as_str()
                .try_into()
                .map_err(|e| iox_error("service name", e))?,
        )
        .publish_subscribe::<TelemetryFrame>()
        .max_publishers(1)
        .max_subscribers(settings.max_subscribers)
        .history_size(0)
        .subscriber_max_buffer_size(settings.subscriber_buffer)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| iox_error("create the telemetry service", e))?;
    let telemetry = telemetry_service
        .publisher_builder()
        .create()
        .map_err(|e| iox_error("create the telemetry publisher", e))?;
    let control_name = service_name(&settings.instance, CONTROL_SERVICE)
        .map_err(|e| anyhow::anyhow!("control service name: {e}"))?;
    let control_service = node
        .service_builder(
            &control_name
                .as_str()
                .try_into()
                .map_err(|e| iox_error("service name", e))?,
        )
        .request_response::<ClientRequest, ClientResponse>()
        .max_servers(1)
        .max_clients(8)
        .max_active_requests_per_client(1)
        .enable_fire_and_forget_requests(false)
        .open_or_create()
        .map_err(|e| iox_error("create the control service", e))?;
    let server = control_service
        .server_builder()
        .create()
        .map_err(|e| iox_error("create the control server", e))?;

    let mut csv = match &settings.telemetry_csv {
        Some(path) => {
            let file = File::create(path)
                .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", path.display()))?;
            let mut writer = BufWriter::with_capacity(1 << 20, file);
            write_csv_header(&mut writer, &settings.joint_names)?;
            Some(writer)
        }
        None => None,
    };
    let mut server_state = ServerState {
        n_joints,
        config: settings.controller_config,
        cli_trajectory_id: settings.cli_trajectory_id,
        upload: settings.upload,
    };
    let mut csv_error = None;
    loop {
        let mut n_moved = 0;
        while let Ok(record) = ends.telemetry.pop() {
            if telemetry.send_copy(record.frame).is_err() {
                status.gateway_drops.fetch_add(1, Ordering::Relaxed);
            }
            if let Some(writer) = csv.as_mut()
                && csv_error.is_none()
                && let Err(error) = write_csv_row(writer, &record, n_joints)
            {
                csv_error = Some(error);
            }
            n_moved += 1;
        }
        while let Ok(slot) = ends.slots_out.pop() {
            ends.idle_slots.push(slot);
        }
        loop {
            match server.receive() {
                Ok(Some(active)) => {
                    let response = server_state.handle(active.payload(), &mut ends, &status);
                    let _ = active.send_copy(response);
                }
                Ok(None) => break,
                Err(_) => break,
            }
        }
        if status.loop_ended.load(Ordering::Acquire) && ends.telemetry.is_empty() {
            break;
        }
        if n_moved == 0 {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    if let Some(mut writer) = csv {
        writer.flush()?;
    }
    if let Some(error) = csv_error {
        return Err(anyhow::anyhow!("writing the telemetry CSV: {error}"));
    }
    Ok(())
}

struct ServerState {
    n_joints: usize,
    config: ControllerConfig,
    cli_trajectory_id: u32,
    upload: Upload,
}

fn status_report(status: &SharedStatus, upload: &Upload) -> StatusReport {
    let mut report = StatusReport::zeroed();
    report.state = status.state.load(Ordering::Relaxed);
    report.fault_code = status.fault_code.load(Ordering::Relaxed);
    report.cycle = status.heartbeat.load(Ordering::Relaxed);
    report.overrun_count = status.overruns.load(Ordering::Relaxed);
    report.sensor_misses = status.sensor_misses.load(Ordering::Relaxed);
    report.telemetry_drops = status.telemetry_drops();
    report.flags = status.flags.load(Ordering::Relaxed);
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
        ends: &mut GatewayEnds,
        status: &SharedStatus,
    ) -> ClientResponse {
        let n_joints = self.n_joints as u16;
        let mut response = match self.decide(request, ends, status) {
            Ok(message) => {
                let mut response = ClientResponse::accepted(request, n_joints);
                response.set_message(&message);
                response
            }
            Err((code, message)) => ClientResponse::rejected(request, n_joints, code, &message),
        };
        response.status = status_report(status, &self.upload);
        response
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
        ends: &mut GatewayEnds,
        status: &SharedStatus,
    ) -> Result<String, (u32, String)> {
        let kind = request
            .validate()
            .map_err(|error| (REJECT_BAD_REQUEST, error.to_string()))?;
        let state = status.state.load(Ordering::Relaxed);
        let state_text = state_name(state);
        let need_state = |allowed: &[u32], what: &str| -> Result<(), (u32, String)> {
            if allowed.contains(&state) {
                Ok(())
            } else {
                Err((
                    REJECT_INVALID_STATE,
                    format!("{what} is not allowed in state {state_text}"),
                ))
            }
        };
        match kind {
            RequestKind::Status => Ok(String::new()),
            RequestKind::Start => {
                need_state(&[STATE_READY], "start")?;
                let id = request.trajectory_id;
                if let Some(slot) = self.upload.take_committed_slot(id) {
                    if let Err(rtrb::PushError::Full(slot)) = ends.slots_in.push(slot) {
                        ends.idle_slots.push(slot);
                        return Err((
                            REJECT_BUSY,
                            "the RT thread did not take the trajectory, retry".into(),
                        ));
                    }
                } else if !(id == 0 && status.trajectory_id.load(Ordering::Relaxed) != 0
                    || id != 0
                        && (id == self.cli_trajectory_id
                            || id == status.trajectory_id.load(Ordering::Relaxed)))
                {
                    return Err((
                        REJECT_INVALID_ARGUMENT,
                        format!("no committed trajectory with id {id}"),
                    ));
                }
                self.push(ends, RtCommand::Request(Request::Start))?;
                Ok(format!("starting trajectory {id}"))
            }
            RequestKind::Stop => {
                need_state(&[STATE_RUNNING, STATE_STOPPING, STATE_READY], "stop")?;
                self.push(ends, RtCommand::Request(Request::Stop))?;
                Ok("decelerating to hold".into())
            }
            RequestKind::Hold => {
                need_state(&[STATE_RUNNING], "hold")?;
                self.push(ends, RtCommand::Request(Request::Hold))?;
                Ok("trajectory clock paused".into())
            }
            RequestKind::Resume => {
                need_state(&[STATE_RUNNING], "resume")?;
                self.push(ends, RtCommand::Request(Request::Resume))?;
                Ok("trajectory clock running".into())
            }
            RequestKind::EStop => {
                self.push(ends, RtCommand::Request(Request::EStop))?;
                Ok("torque off, fault estop".into())
            }
            RequestKind::ResetFault => {
                need_state(&[STATE_FAULT], "reset-fault")?;
                self.push(ends, RtCommand::Request(Request::ResetFault))?;
                Ok("back to ready, holding the measured position".into())
            }
            RequestKind::SetParams => {
                let config = self.merge_params(request)?;
                self.push(ends, RtCommand::SetParams(config))?;
                self.config = config;
                Ok(format!("parameters applied ({})", config.kind.name()))
            }
            RequestKind::UploadBegin => self.upload.begin(request, self.n_joints),
            RequestKind::UploadChunk => self.upload.chunk(request, self.n_joints),
            RequestKind::UploadCommit => {
                let measured: [f64; MAX_JOINTS] =
                    core::array::from_fn(|joint_idx| status.q_rad(joint_idx));
                let ready = state == STATE_READY || state == STATE_RUNNING;
                self.upload
                    .commit(request, &measured, ready, &mut ends.idle_slots)
            }
            RequestKind::StreamSetpoint => Err((
                REJECT_INVALID_STATE,
                "streaming is not implemented yet; upload a trajectory instead".into(),
            )),
            RequestKind::Dump => Err((
                REJECT_INTERNAL,
                "the flight recorder is not implemented yet".into(),
            )),
        }
    }

    fn merge_params(&self, request: &ClientRequest) -> Result<ControllerConfig, (u32, String)> {
        let mask = request.param_mask;
        if mask == 0 {
            return Err((
                REJECT_INVALID_ARGUMENT,
                "param_mask is 0: nothing to change".into(),
            ));
        }
        let joint_fields = PARAM_MBAR | PARAM_KD | PARAM_KP | PARAM_TORQUE_LIMIT;
        if mask & joint_fields != 0 && request.header.n_joints as usize != self.n_joints {
            return Err((
                REJECT_INVALID_ARGUMENT,
                format!(
                    "the request carries {} joints, the daemon drives {}",
                    request.header.n_joints, self.n_joints
                ),
            ));
        }
        let params = &request.params;
        let mut config = self.config;
        for joint_idx in 0..self.n_joints {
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
                        format!(
                            "controller {other} is unknown, expected 0 (pd), 1 (tdc) or 2 (tdcim)"
                        ),
                    ));
                }
            };
        }
        config
            .validate()
            .map_err(|error| (REJECT_INVALID_ARGUMENT, error.to_string()))?;
        Ok(config)
    }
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
