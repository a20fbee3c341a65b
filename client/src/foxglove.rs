//! `tdcim-client foxglove`: the daemon's live telemetry served over the Foxglove WebSocket
//! protocol (`foxglove.sdk.v1`, the Foxglove SDK's server). The channels, schemas and
//! messages are [`Topics`]'s, the ones `record --out x.mcap` writes, so a live session and a
//! recording look the same in Foxglove (and the same layout opens both). Every telemetry
//! frame is logged with the frame's deadline (`monotonic_ns`) as its log time, as in MCAP.
//! A client that falls more than [`MESSAGE_BACKLOG`] messages behind loses the oldest.
//! Stops cleanly on Ctrl-C / SIGTERM through iceoryx2's signal handling (`Node::wait`).

use std::time::Duration;

use foxglove::{ChannelBuilder, Context, PartialMetadata, Schema, WebSocketServer};
use tdcim_control::trajectory::PlanarArm2;

use crate::channel::client_node;
use crate::telemetry::{GapCounter, TelemetrySource, Topics};

/// Messages queued per connected client before the oldest are dropped: 8 s of telemetry at
/// 1 kHz with the tool path (the SDK's default, 1024, is half a second).
const MESSAGE_BACKLOG: usize = 16_384;

/// Serves instance `instance`'s telemetry on `host:port` (port 0: any free port) until a
/// termination signal; says on stderr where it listens once it does.
pub fn serve(
    instance: &str,
    host: &str,
    port: u16,
    joint_names: &[String],
    arm: Option<PlanarArm2>,
) -> anyhow::Result<()> {
    let node = client_node("tdcim-client-foxglove", true)?;
    let source = TelemetrySource::open(&node, instance)?;
    let mut topics = Topics::new(joint_names, arm);
    let context = Context::new();
    let mut channels = Vec::new();
    for spec in topics.specs()? {
        let channel = ChannelBuilder::new(spec.topic)
            .schema(Schema::new(spec.schema_name, "jsonschema", spec.schema))
            .message_encoding("json")
            .metadata(spec.metadata)
            .context(&context)
            .build_raw()
            .map_err(|error| anyhow::anyhow!("Foxglove channel {}: {error}", spec.topic))?;
        channels.push(channel);
    }
    let server = WebSocketServer::new()
        .name("tdcimd")
        .context(&context)
        .message_backlog_size(MESSAGE_BACKLOG)
        .bind(host, port)
        .start_blocking()
        .map_err(|error| anyhow::anyhow!("cannot serve on {host}:{port}: {error}"))?;
    let tool = match arm.filter(|_| channels.len() > 1) {
        Some(arm) => format!(
            ", tool path with links [{}, {}] m",
            arm.link1_m, arm.link2_m
        ),
        None => String::new(),
    };
    tdcim_client::warnln!(
        "foxglove: serving ws://{host}:{} (foxglove.sdk.v1), joints {}{tool}",
        server.port(),
        joint_names.join(",")
    );
    let mut gaps = GapCounter::default();
    let mut invalid = 0;
    loop {
        let n = source.drain(&mut invalid, |frame| {
            let missing = gaps.see(frame.cycle);
            if missing > 0 {
                tdcim_client::warnln!(
                    "foxglove: {missing} cycles missing before cycle {} (telemetry drop)",
                    frame.cycle
                );
            }
            let meta = PartialMetadata::with_log_time(frame.monotonic_ns);
            for (index, data) in topics.messages(frame)? {
                if let Some(channel) = channels.get(index) {
                    channel.log_with_meta(&data, meta);
                }
            }
            Ok(())
        })?;
        let pause = if n > 0 {
            Duration::ZERO
        } else {
            Duration::from_micros(500)
        };
        if node.wait(pause).is_err() {
            break;
        }
    }
    server.stop().wait_blocking();
    tdcim_client::warnln!(
        "foxglove: stopped after {} frames ({} cycles missing in {} gaps)",
        gaps.n_frames,
        gaps.n_missing,
        gaps.n_gaps
    );
    Ok(())
}
