//! `tdcim-client foxglove` against a real-time `tdcim-plant-sim serve` + `tdcimd` pair: a
//! WebSocket client speaking `foxglove.sdk.v1` subscribes to the advertised channels
//! while the SCARA circle runs, and every message it gets equals the daemon's own telemetry
//! of that cycle (its `--telemetry-csv`): per joint position, velocity, reference, error,
//! torque, TDE estimate and eps, and state and fault code; the tool path equals the forward
//! kinematics of those joint values; and the channels (topics, schemas, metadata) are the
//! ones `record --out x.mcap` writes. Every wait is on an event (a line, a row count, a
//! message); timeouts only bound a failure.
//!
//! Real time, not lockstep: a lockstep loop outruns any live viewer (the server drops what its
//! client has not read yet), so a lockstep circle could end before the client had its
//! running messages. At 1 kHz the circle's 4000 running cycles come at the pace they are shown.

#![allow(clippy::unwrap_used)] // Tests may unwrap: a panic is the failure report.

use std::collections::{BTreeMap, HashMap};
use std::net::TcpStream;
use std::time::{Duration, Instant};

use serde_json::Value;
use tdcim_control::trajectory::PlanarArm2;
use tdcim_shm_types::telemetry_csv::JOINT_COLUMNS;
use tdcim_tests::*;
use tungstenite::client::IntoClientRequest;
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

const SCENARIO: &str = "scenarios/paper-scara-circle.toml";
const JOINTS: [&str; 2] = ["shoulder", "elbow"];
const TELEMETRY_TOPIC: &str = "/tdcim/telemetry";
const TOOL_TOPIC: &str = "/tdcim/tool";
/// The SCARA of the scenario's `[plant]` (`--links` default).
const ARM: PlanarArm2 = PlanarArm2 {
    link1_m: 0.35,
    link2_m: 0.2,
};
/// Running cycles the WebSocket client collects before it stops.
const RUNNING_MESSAGES: usize = 300;
const STATE_RUNNING: u64 = 2;

fn client(instance: &str, args: &[&str]) -> std::process::Output {
    let mut all = vec!["--instance", instance];
    all.extend_from_slice(args);
    std::process::Command::new(bin_dir().join("tdcim-client"))
        .current_dir(workspace_root())
        .args(&all)
        .output()
        .expect("run tdcim-client")
}

/// A number of a JSON message; `null` (how JSON writes NaN) is NaN.
fn number(value: &Value) -> f64 {
    value.as_f64().unwrap_or(f64::NAN)
}

fn same(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}

fn read_json(socket: &mut WebSocket<MaybeTlsStream<TcpStream>>) -> Value {
    loop {
        match socket.read().expect("read from the Foxglove server") {
            Message::Text(text) => return serde_json::from_str(&text).expect("JSON text"),
            Message::Binary(_) => panic!("a binary message before the subscription"),
            _ => {}
        }
    }
}

/// A recorded MCAP channel: message encoding, schema name, schema bytes, metadata.
type RecordedChannel = (String, String, Vec<u8>, BTreeMap<String, String>);

/// An advertised channel: id, message encoding, schema name, encoding and text.
#[derive(Debug)]
struct Advertised {
    id: u64,
    encoding: String,
    schema_name: String,
    schema_encoding: String,
    schema: String,
}

#[test]
fn foxglove_serves_the_daemon_s_telemetry_with_the_record_s_channels() {
    let dir = TempDir::new("foxglove");
    let instance = instance("foxglove");
    let csv = dir.path().join("daemon.csv");
    // The paper config with a sensor-loss limit for a noisy, non-RT test machine (a late
    // plant wake-up is not what this test is about).
    let text =
        std::fs::read_to_string(workspace_root().join("daemon/config/paper-scara.toml")).unwrap();
    assert!(text.contains("sensor_timeout_cycles = 10"));
    let config = dir.path().join("tdcimd.toml");
    std::fs::write(
        &config,
        text.replace("sensor_timeout_cycles = 10", "sensor_timeout_cycles = 200"),
    )
    .unwrap();
    let (config, csv_text) = (config.display().to_string(), csv.display().to_string());
    let bin = bin_dir();
    // `serve` takes SCHED_FIFO below the daemon's when it may (the tests run as root).
    let mut plant = ChildGuard::spawn(
        "plant",
        &bin.join("tdcim-plant-sim"),
        &["serve", SCENARIO, "--instance", &instance],
        dir.path(),
    );
    let mut daemon = ChildGuard::spawn(
        "daemon",
        &bin.join("tdcimd"),
        &[
            "--config",
            &config,
            "--trajectory",
            SCENARIO,
            "--no-autostart",
            "--controller",
            "tdcim",
            "--instance",
            &instance,
            "--telemetry-csv",
            &csv_text,
        ],
        dir.path(),
    );
    // The loop holds and the gateway serves once its telemetry rows come.
    let mut rows = LineCounter::new(&csv);
    assert!(
        wait_until(Duration::from_secs(60), || rows.count() > 10
            || !daemon.is_running()),
        "the daemon did not start:\n{}\nplant:\n{}",
        daemon.stderr(),
        plant.stderr()
    );

    let mut server = ChildGuard::spawn(
        "foxglove",
        &bin.join("tdcim-client"),
        &["--instance", &instance, "foxglove", "--port", "0"],
        dir.path(),
    );
    let mut port = None;
    assert!(
        wait_until(Duration::from_secs(60), || {
            port = server.stderr().lines().find_map(|line| {
                let rest = line.split("serving ws://127.0.0.1:").nth(1)?;
                rest.split(' ').next()?.parse::<u16>().ok()
            });
            port.is_some() || !server.is_running()
        }),
        "the Foxglove server did not say where it serves:\n{}",
        server.stderr()
    );
    let port = port.unwrap_or_else(|| panic!("the server ended:\n{}", server.stderr()));
    assert!(
        server
            .stderr()
            .contains("joints shoulder,elbow, tool path with links [0.35, 0.2] m"),
        "{}",
        server.stderr()
    );

    // The channels `record` writes, from a short recording of the same daemon.
    let mcap_path = dir.path().join("hold.mcap");
    let record = client(
        &instance,
        &[
            "record",
            "--out",
            mcap_path.to_str().unwrap(),
            "--cycles",
            "20",
        ],
    );
    assert!(
        record.status.success(),
        "record failed: {}",
        String::from_utf8_lossy(&record.stderr)
    );
    let mcap_bytes = std::fs::read(&mcap_path).unwrap();
    let summary = mcap::read::Summary::read(&mcap_bytes).unwrap().unwrap();
    let recorded: BTreeMap<String, RecordedChannel> = summary
        .channels
        .values()
        .map(|channel| {
            let schema = channel.schema.as_ref().unwrap();
            (
                channel.topic.clone(),
                (
                    channel.message_encoding.clone(),
                    schema.name.clone(),
                    schema.data.to_vec(),
                    channel.metadata.clone(),
                ),
            )
        })
        .collect();
    assert_eq!(
        recorded.keys().map(String::as_str).collect::<Vec<_>>(),
        [TELEMETRY_TOPIC, TOOL_TOPIC]
    );

    // The WebSocket client.
    let mut request = format!("ws://127.0.0.1:{port}")
        .into_client_request()
        .unwrap();
    request
        .headers_mut()
        .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
    let (mut socket, response) = tungstenite::connect(request).expect("connect");
    assert_eq!(
        response
            .headers()
            .get("Sec-WebSocket-Protocol")
            .map(|value| value.to_str().unwrap()),
        Some("foxglove.sdk.v1")
    );
    if let MaybeTlsStream::Plain(stream) = socket.get_mut() {
        // A failure bound, not a timing assertion: the server sends every cycle.
        stream
            .set_read_timeout(Some(Duration::from_secs(30)))
            .unwrap();
    }
    let mut advertised: HashMap<String, Advertised> = HashMap::new();
    let mut server_info = None;
    for _ in 0..20 {
        if server_info.is_some() && advertised.len() == 2 {
            break;
        }
        let message = read_json(&mut socket);
        match message["op"].as_str() {
            Some("serverInfo") => server_info = Some(message),
            Some("advertise") => {
                for channel in message["channels"].as_array().unwrap() {
                    advertised.insert(
                        channel["topic"].as_str().unwrap().to_string(),
                        Advertised {
                            id: channel["id"].as_u64().unwrap(),
                            encoding: channel["encoding"].as_str().unwrap().to_string(),
                            schema_name: channel["schemaName"].as_str().unwrap().to_string(),
                            schema_encoding: channel["schemaEncoding"]
                                .as_str()
                                .unwrap_or("")
                                .to_string(),
                            schema: channel["schema"].as_str().unwrap().to_string(),
                        },
                    );
                }
            }
            _ => {}
        }
    }
    let server_info = server_info.expect("a serverInfo message");
    assert_eq!(server_info["name"], "tdcimd", "{server_info}");
    for (topic, channel) in &advertised {
        let (encoding, schema_name, schema, _) = &recorded[topic];
        assert_eq!(&channel.encoding, encoding, "{topic}");
        assert_eq!(&channel.schema_name, schema_name, "{topic}");
        assert_eq!(channel.schema_encoding, "jsonschema", "{topic}");
        assert_eq!(channel.schema.as_bytes(), schema.as_slice(), "{topic}");
    }
    let telemetry_id = advertised[TELEMETRY_TOPIC].id;
    let tool_id = advertised[TOOL_TOPIC].id;
    let subscribe = serde_json::json!({
        "op": "subscribe",
        "subscriptions": [
            {"id": 1, "channelId": telemetry_id},
            {"id": 2, "channelId": tool_id},
        ],
    });
    socket
        .send(Message::Text(subscribe.to_string().into()))
        .unwrap();

    // Messages flow while holding; then the circle starts.
    let mut telemetry: BTreeMap<u64, (u64, Value)> = BTreeMap::new();
    let mut tool: BTreeMap<u64, Value> = BTreeMap::new();
    let mut starter = None;
    let mut n_running = 0;
    // Only a failure bound: the loop ends on the messages themselves.
    let deadline = Instant::now() + Duration::from_secs(120);
    while n_running < RUNNING_MESSAGES {
        assert!(
            Instant::now() < deadline,
            "{n_running} running messages after 120 s; daemon:\n{}",
            daemon.stderr()
        );
        let Message::Binary(bytes) = socket.read().expect("read a message") else {
            continue;
        };
        assert_eq!(bytes[0], 0x01, "a Message Data opcode");
        let subscription = u32::from_le_bytes(bytes[1..5].try_into().unwrap());
        let log_time_ns = u64::from_le_bytes(bytes[5..13].try_into().unwrap());
        let value: Value = serde_json::from_slice(&bytes[13..]).unwrap();
        let cycle = value["cycle"].as_u64().unwrap();
        match subscription {
            1 => {
                let state = value["state"].as_u64();
                if state == Some(STATE_RUNNING) {
                    n_running += 1;
                } else if n_running > 0 {
                    panic!(
                        "the run stopped (state {state:?}, fault {}) after {n_running} running \
                         messages; daemon:\n{}",
                        value["fault_code"],
                        daemon.stderr()
                    );
                }
                telemetry.insert(cycle, (log_time_ns, value));
            }
            2 => {
                tool.insert(cycle, value);
            }
            other => panic!("a message for subscription {other}"),
        }
        if starter.is_none() {
            // Started from a thread: this one keeps reading meanwhile.
            let instance = instance.clone();
            starter = Some(std::thread::spawn(move || {
                client(&instance, &["--timeout-ms", "30000", "start"])
            }));
        }
    }
    let start = starter.unwrap().join().unwrap();
    assert!(
        start.status.success(),
        "start failed: {}",
        String::from_utf8_lossy(&start.stderr)
    );
    let _ = socket.close(None);
    server.signal(nix::sys::signal::Signal::SIGTERM);
    assert!(server.wait_timeout(Duration::from_secs(10)).is_some());
    daemon.signal(nix::sys::signal::Signal::SIGTERM);
    assert!(
        daemon.wait_timeout(Duration::from_secs(30)).is_some(),
        "the daemon did not exit:\n{}",
        daemon.stderr()
    );
    plant.signal(nix::sys::signal::Signal::SIGTERM);
    let _ = plant.wait_timeout(Duration::from_secs(10));

    // Every message equals the daemon's telemetry of its cycle.
    let table = Csv::read(&csv);
    let cycles = table.floats("cycle");
    let row_of: HashMap<u64, usize> = cycles
        .iter()
        .enumerate()
        .map(|(row, cycle)| (*cycle as u64, row))
        .collect();
    let state = table.floats("state");
    let fault = table.floats("fault_code");
    let mut columns: HashMap<String, Vec<f64>> = HashMap::new();
    for joint in JOINTS {
        for column in JOINT_COLUMNS {
            let name = format!("{column}_{joint}");
            columns.insert(name.clone(), table.floats(&name));
        }
    }
    let mut n_compared = 0;
    for (cycle, (log_time_ns, message)) in &telemetry {
        let row = *row_of
            .get(cycle)
            .unwrap_or_else(|| panic!("cycle {cycle} is not in the daemon's telemetry"));
        assert_eq!(
            message["state"].as_u64(),
            Some(state[row] as u64),
            "{cycle}"
        );
        assert_eq!(
            message["fault_code"].as_u64(),
            Some(fault[row] as u64),
            "{cycle}"
        );
        assert_eq!(Some(*log_time_ns), message["monotonic_ns"].as_u64());
        for joint in JOINTS {
            for column in JOINT_COLUMNS {
                let got = number(&message["joints"][joint][column]);
                let want = columns[&format!("{column}_{joint}")][row];
                assert!(
                    same(got, want),
                    "cycle {cycle} {joint} {column}: Foxglove {got}, telemetry {want}"
                );
            }
        }
        if let Some(tip) = tool.get(cycle) {
            let q = |column: &str| {
                [
                    number(&message["joints"][JOINTS[0]][column]),
                    number(&message["joints"][JOINTS[1]][column]),
                ]
            };
            let [x_m, y_m] = ARM.forward(q("q_rad"));
            let [x_des_m, y_des_m] = ARM.forward(q("q_des_rad"));
            for (key, want) in [
                ("x_m", x_m),
                ("y_m", y_m),
                ("x_des_m", x_des_m),
                ("y_des_m", y_des_m),
            ] {
                assert!(same(number(&tip[key]), want), "cycle {cycle} tool {key}");
            }
            assert_eq!(tip["t_s"], message["t_s"]);
        }
        n_compared += 1;
    }
    assert!(n_compared >= RUNNING_MESSAGES, "{n_compared} compared");
    assert!(
        tool.len() * 2 >= telemetry.len(),
        "tool path messages: {} for {} telemetry messages",
        tool.len(),
        telemetry.len()
    );
    println!(
        "compared {n_compared} telemetry messages ({n_running} running) and {} tool path \
         messages with the daemon's telemetry",
        tool.len()
    );
}
