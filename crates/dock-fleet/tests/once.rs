//! `dockctl-fleet --once` against a real broker (mosquitto on loopback): retained messages in
//! dockd's topic tree become the JSON view; an unreachable broker is exit code 2 with a reason.

#[path = "../../dockd/tests/broker/mod.rs"]
mod broker;

use std::process::Command;
use std::time::Duration;

use broker::{Broker, free_port, require_mosquitto};
use rumqttc::{Client, Event, MqttOptions, Outgoing, Packet, QoS};
use serde_json::{Value, json};

const ENTRY: &str = r#"{"age_ms":3,"correction":{"dx":1.5,"dy":0.05,"dyaw":-0.035},"dock":{"x":1.5,"y":0.05,"yaw":-0.035},"dock_filtered":{"x":1.5,"y":0.05,"yaw":-0.035},"markers":["left","right"],"points":160,"pose":{"x":1.5,"y":0.6,"yaw":1.5},"rms":0.002,"scanners":["front"],"station":"AS1"}"#;

/// Publishes `messages` retained and returns once the broker has acknowledged every one (and
/// so holds them): rumqttc reports a packet as outgoing when it is queued, not when it has left,
/// so leaving at the `Disconnect` could drop publishes still in the write buffer.
fn publish(broker: &Broker, messages: &[(&str, &[u8])]) {
    let (client, mut conn) = Client::new(MqttOptions::new("pub", "127.0.0.1", broker.port), 16);
    for (t, p) in messages {
        client
            .publish(*t, QoS::AtLeastOnce, true, p.to_vec())
            .unwrap();
    }
    let mut acked = 0;
    for e in conn.iter().take(1000) {
        match e {
            Ok(Event::Incoming(Packet::PubAck(_))) => {
                acked += 1;
                if acked == messages.len() {
                    client.disconnect().unwrap();
                }
            }
            Ok(Event::Outgoing(Outgoing::Disconnect)) => return,
            Ok(_) => {}
            Err(e) => panic!("publishing: {e}"),
        }
    }
    panic!(
        "publisher never disconnected ({acked} of {} acknowledged)",
        messages.len()
    );
}

fn fleet(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_dockctl-fleet"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

#[test]
fn once_json_lists_the_vehicles_and_their_stations() {
    let Some(bin) = require_mosquitto("fleet once") else {
        return;
    };
    let broker = Broker::start(&bin, "fleet", "");
    publish(
        &broker,
        &[
            ("dockd/agv-1/online", b"true"),
            ("dockd/agv-1/stations/AS1", ENTRY.as_bytes()),
            ("dockd/agv-2/online", b"false"),
            ("dockd/agv-2/stations/AS1", b"not json"),
        ],
    );
    let (code, out, err) = fleet(&[
        "--broker",
        &broker.addr(),
        "--once",
        "--json",
        "--wait-ms",
        "3000",
    ]);
    assert_eq!(code, 0, "{err}");
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines.len(), 1, "{out}");
    let v: Value = serde_json::from_str(lines[0]).unwrap();
    assert_eq!(v["vehicles"][0]["vehicle"], json!("agv-1"));
    assert_eq!(v["vehicles"][0]["online"], json!(true));
    assert_eq!(
        v["vehicles"][0]["stations"][0]["correction"]["dx"],
        json!(1.5)
    );
    assert_eq!(v["vehicles"][1]["online"], json!(false));
    assert_eq!(v["refused"], json!(1));
    assert!(
        err.contains("dockd/agv-2/stations/AS1: payload is not a station entry"),
        "{err}"
    );

    let (code, out, _) = fleet(&["--broker", &broker.addr(), "--once", "--wait-ms", "3000"]);
    assert_eq!(code, 0);
    assert!(out.contains("agv-1  online"), "{out}");
    assert!(out.contains("AS1  dx +1.500 m"), "{out}");
    assert!(out.contains("agv-2  OFFLINE"), "{out}");
}

#[test]
fn an_unreachable_broker_is_exit_code_2_with_the_reason() {
    let port = free_port();
    let t = std::time::Instant::now();
    let (code, _, err) = fleet(&[
        "--broker",
        &format!("127.0.0.1:{port}"),
        "--once",
        "--wait-ms",
        "500",
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains(&format!("no connection to 127.0.0.1:{port}")),
        "{err}"
    );
    assert!(t.elapsed() < Duration::from_secs(10));
}
