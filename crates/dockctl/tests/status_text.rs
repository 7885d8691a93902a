//! Text `dockctl status` shows the HTTP server's and the MQTT bridge's state, and says when the
//! bridge's last error happened.

mod common;

use std::time::{Duration, Instant};

use common::{dockctl, fixture};

#[test]
fn status_shows_http_and_mqtt_and_how_old_the_last_mqtt_error_is() {
    // A broker port nobody listens on: the bridge fails to connect and keeps retrying.
    let closed = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let text = std::fs::read_to_string(fixture("both-legs/dockd.toml")).unwrap();
    let text: Vec<String> = text
        .lines()
        .map(|l| {
            if l.trim_start().starts_with("listen") {
                "listen = \"127.0.0.1:0\"".to_string()
            } else {
                l.to_string()
            }
        })
        .collect();
    let text = text.join("\n").replacen(
        "[codes]",
        &format!(
            "[http]\nlisten = \"127.0.0.1:0\"\n\n[mqtt]\nbroker = \"127.0.0.1:{closed}\"\n\
             vehicle = \"agv-7\"\n\n[codes]"
        ),
        1,
    );
    let dir = std::env::temp_dir().join(format!("dockctl-status-{}", std::process::id()));
    let mut config = dock_config::parse(&text, "test").expect("valid");
    config.api.token_file = Some(dir.join("token"));
    let rt = tokio::runtime::Runtime::new().unwrap();
    let bound = rt.block_on(dockd::Bound::bind(config)).expect("bind");
    let api = bound.api_addr().to_string();
    let http = bound.http_addr().expect("[http]");
    let stop = dockd::CancellationToken::new();
    let task = rt.spawn(bound.run(stop.clone()));
    let _stop_on_drop = stop.clone().drop_guard();

    let deadline = Instant::now() + Duration::from_secs(10);
    let out = loop {
        let o = dockctl(&["status", "--addr", &api]);
        assert_eq!(o.status.code(), Some(0));
        let out = String::from_utf8_lossy(&o.stdout).into_owned();
        if out.contains("last mqtt error") || Instant::now() > deadline {
            break out;
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    assert!(
        out.lines()
            .any(|l| l.starts_with(&format!("http {http}  "))),
        "{out}"
    );
    let mqtt = out
        .lines()
        .find(|l| l.starts_with("mqtt "))
        .unwrap_or_else(|| panic!("{out}"));
    assert!(
        mqtt.starts_with(&format!(
            "mqtt 127.0.0.1:{closed}  vehicle agv-7  NOT CONNECTED"
        )),
        "{mqtt}"
    );
    let err = out
        .lines()
        .find(|l| l.contains("last mqtt error"))
        .unwrap_or_else(|| panic!("{out}"));
    // "  last mqtt error 0.3 s ago: cannot reach broker …"
    let ago: f64 = err
        .split_whitespace()
        .nth(3)
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("{err}"));
    assert!((0.0..10.0).contains(&ago), "{err}");
    assert!(err.contains(" s ago: cannot reach broker"), "{err}");

    // And the JSON has the age the text printed.
    let o = dockctl(&["status", "--addr", &api, "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(v["mqtt"]["last_error_age_ms"].is_u64(), "{}", v["mqtt"]);

    stop.cancel();
    rt.block_on(task).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
}
