//! Bare iceoryx2 ping-pong between two processes with tdcim's payloads: the "ping" side
//! publishes a `SensorFrame` and busy-waits for a `CommandFrame` answering it, as the plant and
//! the daemon do, with no controller in between. `bench/run` compares the daemon's
//! sensor→command round trip with this one, measured in the same run.
//!
//! Usage: `iox-pingpong [--iterations N] [--warmup N]` prints one JSON object of round-trip
//! percentiles (ns). It starts its own "pong" child (`iox-pingpong pong <instance>`).

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use iceoryx2::prelude::*;
use tdcim_shm_types::{COMMAND_SERVICE, CommandFrame, SENSOR_SERVICE, SensorFrame, service_name};

fn node(name: &str) -> anyhow::Result<Node<ipc::Service>> {
    set_log_level(LogLevel::Error);
    Ok(NodeBuilder::new()
        .name(&name.try_into()?)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()?)
}

fn rt_service<T: std::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    instance: &str,
    base: &str,
) -> anyhow::Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
> {
    let name: ServiceName = service_name(instance, base)?.as_str().try_into()?;
    Ok(
        tdcim_shm_types::rt_service(node.service_builder(&name).publish_subscribe::<T>())
            .open_or_create()?,
    )
}

/// The answering side: every sensor frame gets a command frame carrying its sequence.
fn pong(instance: &str) -> anyhow::Result<()> {
    let node = node("iox-pong")?;
    let sensor = rt_service::<SensorFrame>(&node, instance, SENSOR_SERVICE)?;
    let command = rt_service::<CommandFrame>(&node, instance, COMMAND_SERVICE)?;
    let subscriber = sensor.subscriber_builder().create()?;
    let publisher = command.publisher_builder().max_loaned_samples(1).create()?;
    let mut reply = CommandFrame::new(2);
    let idle_limit = Duration::from_secs(5);
    let mut last_seen = Instant::now();
    loop {
        if let Some(sample) = subscriber.receive()? {
            if sample.seq == u64::MAX {
                return Ok(());
            }
            reply.answers_seq = sample.seq;
            reply.seq = sample.seq;
            publisher.loan_uninit()?.write_payload(reply).send()?;
            last_seen = Instant::now();
        } else if last_seen.elapsed() > idle_limit {
            bail!("no ping for {idle_limit:?}");
        } else {
            std::hint::spin_loop();
        }
    }
}

fn ping(iterations: u64, warmup: u64) -> anyhow::Result<()> {
    let instance = format!("pingpong-{}", std::process::id());
    let node = node("iox-ping")?;
    let sensor = rt_service::<SensorFrame>(&node, &instance, SENSOR_SERVICE)?;
    let command = rt_service::<CommandFrame>(&node, &instance, COMMAND_SERVICE)?;
    let publisher = sensor.publisher_builder().max_loaned_samples(1).create()?;
    let subscriber = command.subscriber_builder().create()?;
    let exe = std::env::current_exe()?;
    let mut child = Command::new(exe)
        .args(["pong", &instance])
        .stdin(Stdio::null())
        .spawn()
        .context("starting the pong process")?;
    let mut histogram = hdrhistogram::Histogram::<u64>::new_with_bounds(1, 1_000_000_000, 3)?;
    let mut frame = SensorFrame::new(2);
    let deadline = Duration::from_secs(2);
    // Wait until the pong side is connected and answering.
    let connect_started = Instant::now();
    let mut seq = 0u64;
    'connect: loop {
        seq += 1;
        frame.seq = seq;
        publisher.loan_uninit()?.write_payload(frame).send()?;
        let sent = Instant::now();
        while sent.elapsed() < Duration::from_millis(10) {
            if let Some(sample) = subscriber.receive()?
                && sample.answers_seq == seq
            {
                break 'connect;
            }
        }
        if connect_started.elapsed() > Duration::from_secs(10) {
            let _ = child.kill();
            bail!("the pong process never answered");
        }
    }
    for iteration in 0..(warmup + iterations) {
        seq += 1;
        frame.seq = seq;
        let sent = Instant::now();
        publisher.loan_uninit()?.write_payload(frame).send()?;
        loop {
            if let Some(sample) = subscriber.receive()?
                && sample.answers_seq == seq
            {
                break;
            }
            if sent.elapsed() > deadline {
                let _ = child.kill();
                bail!("no answer to {seq} within {deadline:?}");
            }
            std::hint::spin_loop();
        }
        if iteration >= warmup {
            histogram.record(sent.elapsed().as_nanos().max(1) as u64)?;
        }
    }
    frame.seq = u64::MAX;
    publisher.loan_uninit()?.write_payload(frame).send()?;
    let _ = child.wait();
    let report = serde_json::json!({
        "iterations": iterations,
        "sensor_frame_bytes": std::mem::size_of::<SensorFrame>(),
        "command_frame_bytes": std::mem::size_of::<CommandFrame>(),
        "rtt_ns": {
            "p50": histogram.value_at_quantile(0.5),
            "p99": histogram.value_at_quantile(0.99),
            "p999": histogram.value_at_quantile(0.999),
            "max": histogram.max(),
            "mean": histogram.mean(),
        }
    });
    println!("{report}");
    Ok(())
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.first().map(String::as_str) == Some("pong") {
        let instance = args.get(1).context("usage: iox-pingpong pong <instance>")?;
        return pong(instance);
    }
    let mut iterations = 100_000u64;
    let mut warmup = 1_000u64;
    let mut arg_idx = 0;
    while arg_idx < args.len() {
        let value = args
            .get(arg_idx + 1)
            .and_then(|text| text.parse::<u64>().ok());
        match (args[arg_idx].as_str(), value) {
            ("--iterations", Some(value)) => iterations = value,
            ("--warmup", Some(value)) => warmup = value,
            (other, _) => bail!(
                "unknown or incomplete argument `{other}`; usage: iox-pingpong [--iterations N] [--warmup N]"
            ),
        }
        arg_idx += 2;
    }
    ping(iterations, warmup)
}
