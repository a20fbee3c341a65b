//! Telemetry from the client side: the `TELEMETRY_SERVICE` subscriber, gap detection on cycle
//! numbers (drops are counted and reported, never silent), and the recorders: CSV with the
//! columns of `tdcim-plant-sim offline --out` (then the daemon's own), and MCAP with a JSON
//! schema (`jsonschema` encoding, JSON messages) that Foxglove and PlotJuggler open.
//! [`Topics`] defines the channels, their schemas and messages once, for the MCAP recorder
//! and the live Foxglove server (`foxglove.rs`), so a recording and a live session look the
//! same.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;
use std::sync::Arc;

use anyhow::Context;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use serde_json::{Map, Value, json};
use tdcim_control::trajectory::PlanarArm2;
use tdcim_shm_types::telemetry_csv::{
    self, DAEMON_COLUMNS, JOINT_COLUMNS, TRAJECTORY_COLUMNS, Tail,
};
use tdcim_shm_types::*;

use crate::channel::iox_service_name;
use crate::exit::fail_unreachable;

/// MCAP topic of the telemetry messages.
pub const MCAP_TOPIC: &str = "/tdcim/telemetry";
/// MCAP schema name.
pub const MCAP_SCHEMA_NAME: &str = "tdcim.Telemetry";
/// MCAP channel metadata key: the joint names in the daemon's order, a JSON array.
pub const MCAP_JOINT_NAMES_KEY: &str = "joint_names";
/// Topic of the SCARA tool path (forward kinematics of the first two joints).
pub const TOOL_TOPIC: &str = "/tdcim/tool";
/// Schema name of the tool path messages.
pub const TOOL_SCHEMA_NAME: &str = "tdcim.ToolPath";
/// Tool channel metadata key: the link lengths `[l1, l2]` in m, a JSON array.
pub const TOOL_LINKS_KEY: &str = "links_m";

/// Columns after the per-joint ones (the daemon's own, then the reference's).
fn tail_columns() -> impl Iterator<Item = &'static str> {
    DAEMON_COLUMNS.into_iter().chain(TRAJECTORY_COLUMNS)
}

/// A subscriber to the daemon's telemetry.
pub struct TelemetrySource {
    subscriber: Subscriber<ipc::Service, TelemetryFrame, ()>,
}

impl TelemetrySource {
    /// Subscribes to instance `instance`'s telemetry through `node`.
    pub fn open(node: &Node<ipc::Service>, instance: &str) -> anyhow::Result<TelemetrySource> {
        let name = iox_service_name(instance, TELEMETRY_SERVICE)?;
        let service = node
            .service_builder(&name)
            .publish_subscribe::<TelemetryFrame>()
            .open()
            .map_err(|error| {
                fail_unreachable(format!(
                    "no telemetry on `{name}` ({error:?}); is tdcimd running with this \
                     --instance?"
                ))
            })?;
        // The subscriber's own buffer defaults to 2 frames; take all the service allows
        // (the daemon creates it with room for a few hundred), so a burst (lockstep runs far
        // faster than 1 kHz) waits in shared memory instead of being overwritten.
        let buffer_size = service.static_config().subscriber_max_buffer_size();
        let subscriber = service
            .subscriber_builder()
            .buffer_size(buffer_size)
            .create()
            .map_err(|error| {
                fail_unreachable(format!(
                    "cannot subscribe to `{name}` ({error:?}); too many subscribers? close one"
                ))
            })?;
        Ok(TelemetrySource { subscriber })
    }

    /// Hands every frame waiting in the buffer to `on_frame`; returns how many there were.
    /// Frames failing header validation are skipped and counted in `invalid`.
    pub fn drain(
        &self,
        invalid: &mut u64,
        mut on_frame: impl FnMut(&TelemetryFrame) -> anyhow::Result<()>,
    ) -> anyhow::Result<usize> {
        let mut n = 0;
        loop {
            let sample = self
                .subscriber
                .receive()
                .map_err(|error| anyhow::anyhow!("telemetry receive failed: {error:?}"))?;
            let Some(sample) = sample else {
                return Ok(n);
            };
            let frame: TelemetryFrame = *sample;
            drop(sample);
            if frame.validate().is_err() {
                *invalid += 1;
                continue;
            }
            on_frame(&frame)?;
            n += 1;
        }
    }
}

/// Counts frames and the cycles missing between them.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct GapCounter {
    /// Frames seen.
    pub n_frames: u64,
    /// Cycles missing between the first and the last frame seen.
    pub n_missing: u64,
    /// Number of separate gaps.
    pub n_gaps: u64,
    /// First cycle seen.
    pub first_cycle: Option<u64>,
    /// Last cycle seen.
    pub last_cycle: Option<u64>,
    /// Frames whose cycle did not increase (daemon restart or reordering).
    pub n_out_of_order: u64,
}

impl GapCounter {
    /// Accounts for one frame's cycle number; returns the cycles missing just before it.
    pub fn see(&mut self, cycle: u64) -> u64 {
        self.n_frames += 1;
        let missing = match self.last_cycle {
            None => {
                self.first_cycle = Some(cycle);
                0
            }
            Some(last) if cycle > last => cycle - last - 1,
            Some(_) => {
                self.n_out_of_order += 1;
                0
            }
        };
        if missing > 0 {
            self.n_missing += missing;
            self.n_gaps += 1;
        }
        self.last_cycle = Some(cycle);
        missing
    }
}

/// Writes recorded frames somewhere.
pub trait FrameSink {
    /// One frame.
    fn write(&mut self, frame: &TelemetryFrame) -> anyhow::Result<()>;
    /// Flushes and closes; `gaps` is written into the file's summary where the format has one.
    fn finish(self: Box<Self>, gaps: &GapCounter) -> anyhow::Result<()>;
}

/// Opens a recorder for `path`: `.mcap` is MCAP (with the tool path for `arm`), anything
/// else CSV.
pub fn open_sink(
    path: &Path,
    joint_names: &[String],
    arm: Option<PlanarArm2>,
) -> anyhow::Result<Box<dyn FrameSink>> {
    let file = File::create(path).with_context(|| {
        format!(
            "cannot create {} (does its directory exist?)",
            path.display()
        )
    })?;
    let writer = BufWriter::with_capacity(1 << 20, file);
    if path.extension().and_then(|ext| ext.to_str()) == Some("mcap") {
        Ok(Box::new(McapSink::new(
            writer,
            Topics::new(joint_names, arm),
        )?))
    } else {
        Ok(Box::new(CsvSink::new(writer, joint_names)?))
    }
}

/// Records time relative to the first frame's deadline.
#[derive(Default)]
struct Clock {
    first_ns: Option<u64>,
}

impl Clock {
    fn t_s(&mut self, frame: &TelemetryFrame) -> f64 {
        let first = *self.first_ns.get_or_insert(frame.monotonic_ns);
        frame.monotonic_ns.saturating_sub(first) as f64 * 1e-9
    }
}

/// The CSV recorder.
pub struct CsvSink<W: Write> {
    out: W,
    n_joints: usize,
    clock: Clock,
}

/// The CSV header for `joint_names` (no newline).
#[cfg(test)]
fn csv_header(joint_names: &[String]) -> String {
    let mut header = Vec::new();
    // Writing into a Vec cannot fail, and the names are UTF-8.
    let _ = telemetry_csv::write_header(&mut header, joint_names, Tail::DaemonTrajectory);
    String::from_utf8_lossy(&header).into_owned()
}

impl<W: Write> CsvSink<W> {
    /// Writes the header.
    pub fn new(mut out: W, joint_names: &[String]) -> anyhow::Result<CsvSink<W>> {
        telemetry_csv::write_header(&mut out, joint_names, Tail::DaemonTrajectory)?;
        writeln!(out)?;
        Ok(CsvSink {
            out,
            n_joints: joint_names.len(),
            clock: Clock::default(),
        })
    }
}

impl<W: Write> FrameSink for CsvSink<W> {
    fn write(&mut self, frame: &TelemetryFrame) -> anyhow::Result<()> {
        let t_s = self.clock.t_s(frame);
        telemetry_csv::write_row(
            &mut self.out,
            t_s,
            frame,
            self.n_joints,
            Tail::DaemonTrajectory,
        )?;
        writeln!(self.out)?;
        Ok(())
    }

    fn finish(mut self: Box<Self>, _gaps: &GapCounter) -> anyhow::Result<()> {
        self.out.flush()?;
        Ok(())
    }
}

/// The JSON schema of one MCAP telemetry message for `joint_names`.
pub fn mcap_schema(joint_names: &[String]) -> Value {
    let number = json!({"type": "number"});
    let integer = json!({"type": "integer"});
    let mut joint_properties = Map::new();
    for column in JOINT_COLUMNS {
        joint_properties.insert(column.to_string(), number.clone());
    }
    let joint_schema = json!({"type": "object", "properties": joint_properties});
    let mut joints = Map::new();
    for name in joint_names {
        joints.insert(name.clone(), joint_schema.clone());
    }
    let mut properties = Map::new();
    properties.insert("t_s".into(), number.clone());
    properties.insert("state_name".into(), json!({"type": "string"}));
    for column in tail_columns() {
        let kind = if column == "trajectory_time_s" {
            number.clone()
        } else {
            integer.clone()
        };
        properties.insert(column.into(), kind);
    }
    properties.insert("monotonic_ns".into(), integer);
    properties.insert(
        "joints".into(),
        json!({"type": "object", "properties": joints}),
    );
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": MCAP_SCHEMA_NAME,
        "description": "One tdcimd control cycle (TelemetryFrame)",
        "type": "object",
        "properties": properties,
    })
}

/// One frame as the MCAP message's JSON value.
pub fn frame_json(frame: &TelemetryFrame, joint_names: &[String], t_s: f64) -> Value {
    let mut joints = Map::new();
    for (joint, name) in joint_names.iter().enumerate() {
        let values = telemetry_csv::joint_values(frame, joint);
        let mut object = Map::new();
        for (column, value) in JOINT_COLUMNS.iter().zip(values) {
            object.insert((*column).to_string(), json!(value));
        }
        joints.insert(name.clone(), Value::Object(object));
    }
    json!({
        "t_s": t_s,
        "cycle": frame.cycle,
        "monotonic_ns": frame.monotonic_ns,
        "state": frame.state,
        "state_name": state_name(frame.state),
        "fault_code": frame.fault_code,
        "flags": frame.flags,
        "sensor_seq": frame.sensor_seq,
        "wakeup_latency_ns": frame.wakeup_latency_ns,
        "sensor_wait_ns": frame.sensor_wait_ns,
        "compute_ns": frame.compute_ns,
        "overrun_count": frame.overrun_count,
        "sensor_misses": frame.sensor_misses,
        "telemetry_drops": frame.telemetry_drops,
        "trajectory_id": frame.trajectory_id,
        "trajectory_time_s": frame.trajectory_time_s,
        "joints": joints,
    })
}

/// The JSON schema of one tool path message.
pub fn tool_schema() -> Value {
    let number = json!({"type": "number"});
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": TOOL_SCHEMA_NAME,
        "description": "The SCARA tool tip in the arm's base frame: measured (x_m, y_m) and \
                        reference (x_des_m, y_des_m), forward kinematics of the first two joints",
        "type": "object",
        "properties": {
            "t_s": number,
            "cycle": {"type": "integer"},
            "x_m": number,
            "y_m": number,
            "x_des_m": number,
            "y_des_m": number,
        },
    })
}

/// One frame as the tool path message's JSON value.
pub fn tool_json(frame: &TelemetryFrame, arm: &PlanarArm2, t_s: f64) -> Value {
    let [x_m, y_m] = arm.forward([frame.q_rad[0], frame.q_rad[1]]);
    let [x_des_m, y_des_m] = arm.forward([frame.q_des_rad[0], frame.q_des_rad[1]]);
    json!({
        "t_s": t_s,
        "cycle": frame.cycle,
        "x_m": x_m,
        "y_m": y_m,
        "x_des_m": x_des_m,
        "y_des_m": y_des_m,
    })
}

/// One channel of [`Topics`]: what an MCAP channel or a Foxglove advertisement carries.
#[derive(Clone, Debug, PartialEq)]
pub struct TopicSpec {
    /// Topic.
    pub topic: &'static str,
    /// Schema name.
    pub schema_name: &'static str,
    /// The JSON schema (`jsonschema` encoding; messages are `json`).
    pub schema: Vec<u8>,
    /// Channel metadata.
    pub metadata: BTreeMap<String, String>,
}

/// The channels of a recording and of a live session, and the messages of each frame:
/// [`MCAP_TOPIC`] always, [`TOOL_TOPIC`] when the daemon has two joints or more and link
/// lengths are given.
pub struct Topics {
    joint_names: Vec<String>,
    arm: Option<PlanarArm2>,
    clock: Clock,
}

impl Topics {
    /// The channels for `joint_names`; the tool path with `arm` and at least two joints.
    pub fn new(joint_names: &[String], arm: Option<PlanarArm2>) -> Topics {
        Topics {
            joint_names: joint_names.to_vec(),
            arm: arm.filter(|_| joint_names.len() >= 2),
            clock: Clock::default(),
        }
    }

    /// The channels, in the order of [`Topics::messages`]'s indices.
    pub fn specs(&self) -> anyhow::Result<Vec<TopicSpec>> {
        let mut specs = vec![TopicSpec {
            topic: MCAP_TOPIC,
            schema_name: MCAP_SCHEMA_NAME,
            schema: serde_json::to_vec(&mcap_schema(&self.joint_names))?,
            // The joints in the daemon's order (the JSON objects sort their keys): `plot`
            // reads them back in this order.
            metadata: BTreeMap::from([(
                MCAP_JOINT_NAMES_KEY.to_string(),
                serde_json::to_string(&self.joint_names)?,
            )]),
        }];
        if let Some(arm) = &self.arm {
            specs.push(TopicSpec {
                topic: TOOL_TOPIC,
                schema_name: TOOL_SCHEMA_NAME,
                schema: serde_json::to_vec(&tool_schema())?,
                metadata: BTreeMap::from([(
                    TOOL_LINKS_KEY.to_string(),
                    serde_json::to_string(&[arm.link1_m, arm.link2_m])?,
                )]),
            });
        }
        Ok(specs)
    }

    /// The messages of `frame`: `(index into specs, JSON bytes)`.
    pub fn messages(&mut self, frame: &TelemetryFrame) -> anyhow::Result<Vec<(usize, Vec<u8>)>> {
        let t_s = self.clock.t_s(frame);
        let mut messages = vec![(
            0,
            serde_json::to_vec(&frame_json(frame, &self.joint_names, t_s))?,
        )];
        if let Some(arm) = &self.arm {
            messages.push((1, serde_json::to_vec(&tool_json(frame, arm, t_s))?));
        }
        Ok(messages)
    }
}

/// The MCAP recorder.
pub struct McapSink<W: Write + std::io::Seek> {
    writer: mcap::Writer<'static, W>,
    channel_ids: Vec<u16>,
    topics: Topics,
    sequence: u32,
}

impl<W: Write + std::io::Seek> McapSink<W> {
    /// Writes the header, the schemas and the channels of `topics`.
    pub fn new(out: W, topics: Topics) -> anyhow::Result<McapSink<W>> {
        let mut writer = mcap::Writer::new(out).context("cannot start the MCAP file")?;
        let mut channel_ids = Vec::new();
        for spec in topics.specs()? {
            let schema = mcap::Schema {
                name: spec.schema_name.to_string(),
                encoding: "jsonschema".to_string(),
                data: spec.schema.into(),
            };
            let channel = mcap::Channel {
                topic: spec.topic.to_string(),
                schema: Some(Arc::new(schema)),
                message_encoding: "json".to_string(),
                metadata: spec.metadata,
            };
            let channel_id = writer
                .add_channel(&channel)
                .with_context(|| format!("cannot add the MCAP channel {}", spec.topic))?;
            channel_ids.push(channel_id);
        }
        Ok(McapSink {
            writer,
            channel_ids,
            topics,
            sequence: 0,
        })
    }
}

impl<W: Write + std::io::Seek> FrameSink for McapSink<W> {
    fn write(&mut self, frame: &TelemetryFrame) -> anyhow::Result<()> {
        self.sequence = self.sequence.wrapping_add(1);
        for (index, data) in self.topics.messages(frame)? {
            let Some(&channel_id) = self.channel_ids.get(index) else {
                anyhow::bail!("MCAP: no channel {index}");
            };
            self.writer
                .write_to_known_channel(
                    &mcap::records::MessageHeader {
                        channel_id,
                        sequence: self.sequence,
                        log_time: frame.monotonic_ns,
                        publish_time: frame.monotonic_ns,
                    },
                    &data,
                )
                .context("cannot write an MCAP message")?;
        }
        Ok(())
    }

    fn finish(mut self: Box<Self>, gaps: &GapCounter) -> anyhow::Result<()> {
        let mut metadata = BTreeMap::new();
        metadata.insert("frames".to_string(), gaps.n_frames.to_string());
        metadata.insert("missing_cycles".to_string(), gaps.n_missing.to_string());
        metadata.insert("gaps".to_string(), gaps.n_gaps.to_string());
        if let (Some(first), Some(last)) = (gaps.first_cycle, gaps.last_cycle) {
            metadata.insert("first_cycle".to_string(), first.to_string());
            metadata.insert("last_cycle".to_string(), last.to_string());
        }
        self.writer
            .write_metadata(&mcap::records::Metadata {
                name: "tdcim.recording".to_string(),
                metadata,
            })
            .context("cannot write the MCAP metadata")?;
        self.writer
            .finish()
            .context("cannot finish the MCAP file")?;
        Ok(())
    }
}

/// Rolling statistics of one nanosecond quantity.
#[derive(Clone, Copy, Debug, Default)]
pub struct NsStats {
    n: u64,
    sum: f64,
    min: u64,
    max: u64,
}

impl NsStats {
    /// Adds a value.
    pub fn add(&mut self, value_ns: u64) {
        if self.n == 0 || value_ns < self.min {
            self.min = value_ns;
        }
        self.max = self.max.max(value_ns);
        self.sum += value_ns as f64;
        self.n += 1;
    }

    /// `(min, mean, max)` in microseconds, or zeros without values.
    pub fn summary_us(&self) -> (f64, f64, f64) {
        if self.n == 0 {
            return (0.0, 0.0, 0.0);
        }
        (
            self.min as f64 * 1e-3,
            self.sum / self.n as f64 * 1e-3,
            self.max as f64 * 1e-3,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gap_counter_counts_missing_cycles() {
        let mut gaps = GapCounter::default();
        for cycle in [5, 6, 7, 10, 11, 15, 15] {
            gaps.see(cycle);
        }
        assert_eq!(gaps.n_frames, 7);
        assert_eq!(gaps.n_missing, 2 + 3);
        assert_eq!(gaps.n_gaps, 2);
        assert_eq!(gaps.n_out_of_order, 1);
        assert_eq!((gaps.first_cycle, gaps.last_cycle), (Some(5), Some(15)));
    }

    #[test]
    fn csv_header_starts_with_the_offline_columns() {
        let header = csv_header(&["shoulder".to_string()]);
        assert!(header.starts_with(
            "t_s,q_rad_shoulder,qd_rad_s_shoulder,q_des_rad_shoulder,e_rad_shoulder,\
             tau_nm_shoulder,hhat_nm_shoulder,eps_rad_s2_shoulder,cycle,"
        ));
    }
}
