//! The CoLa2 path: dockd configures the fake scanner's data output over CoLa2 (to the port the
//! OS gave dockd's UDP socket), data flows; the fake restarts (forgetting the setting) and later
//! goes silent; each time dockd notices the silence, re-arms it and data flows again, without
//! dockd being restarted.

use std::net::{Ipv4Addr, SocketAddrV4};
use std::sync::Arc;
use std::time::Duration;

use fake_scanner::Datagram;
use fake_scanner::serve::{ServeConfig, Source, spawn};
use serde_json::{Value, json};

use crate::daemon::{Client, PACE, both_legs, cycled, start, wait_status, with_cola2};

/// A capture of `n` scans, one every [`PACE`], with distinct identifications (a real device
/// counts them up; the fake loops the capture only after all `n`).
fn capture(n: usize) -> Vec<Datagram> {
    let any = SocketAddrV4::new(Ipv4Addr::LOCALHOST, 1);
    cycled(&both_legs().1, n, 50_000)
        .into_iter()
        .enumerate()
        .flat_map(|(k, (_, ds))| {
            ds.into_iter()
                .enumerate()
                .map(move |(i, payload)| Datagram {
                    time: PACE * k as u32 + Duration::from_micros(120 * i as u64),
                    src: any,
                    dst: any,
                    payload,
                })
        })
        .collect()
}

/// The body of `GET path` from the HTTP server at `addr`.
async fn http_get(addr: &str, path: &str) -> String {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    let req = format!("GET {path} HTTP/1.1\r\nhost: localhost\r\nconnection: close\r\n\r\n");
    s.write_all(req.as_bytes()).await.unwrap();
    let mut out = Vec::new();
    tokio::time::timeout(crate::daemon::PATIENCE, s.read_to_end(&mut out))
        .await
        .expect("answered")
        .unwrap();
    String::from_utf8_lossy(&out).into_owned()
}

fn cola2(s: &Value) -> &Value {
    &s["scanners"][0]["cola2"]
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dockd_arms_the_scanner_and_re_arms_it_after_restart_and_silence() {
    let (sc, _) = both_legs();
    let mut fake_cfg = ServeConfig::new("127.0.0.1:0".parse().unwrap(), Arc::new(sc.clone()));
    fake_cfg.source = Source::Capture(Arc::new(capture(400)));
    fake_cfg.boot_time = Duration::from_millis(300);
    let fake = spawn(fake_cfg).await.expect("fake scanner starts");
    // Give the front scanner a [scanner.cola2] table pointing at the fake.
    let config = with_cola2(
        &sc.config_text,
        fake.local_addr(),
        "silence_timeout_ms = 400\nrequest_timeout_ms = 1000\nbackoff_initial_ms = 50\nbackoff_max_ms = 400",
    );
    assert!(config.contains("[scanner.cola2]"), "{config}");
    let config = config.replacen("[codes]", "[http]\nlisten = \"127.0.0.1:0\"\n\n[codes]", 1);
    let d = start(&config).await;
    let mut c = Client::connect(d.api).await;

    let s = wait_status(&mut c, "armed and streaming", |s| {
        cola2(s)["state"] == "streaming" && s["scanners"][0]["detections"].as_u64() >= Some(5)
    })
    .await;
    let dev = &cola2(&s)["device"];
    assert_eq!(dev["type_code"], "MICS3-CBAZ55ZA1P01", "{s}");
    assert_eq!(dev["serial"], "21470000");
    assert_eq!(dev["firmware"], "V1.1.0");
    // The rest of the identity, read once per connection, also per scanner in `status`.
    let id = &s["scanners"][0]["identity"];
    assert_eq!(id, dev, "{s}");
    assert_eq!(id["part_number"], "1075843", "{s}");
    assert_eq!(id["device_name"], "fake-scanner", "{s}");
    assert_eq!(id["project_name"], "dockd test cell", "{s}");
    assert_eq!(id["config_checksum"], "C0FFEE42", "{s}");
    assert_eq!(id["application_checksum"], "1A2B3C4D", "{s}");
    assert_eq!(id["config_transferred"], "2026-12-13T10:01:00.000Z", "{s}");
    let metrics = http_get(s["http"]["listen"].as_str().unwrap(), "/metrics").await;
    assert!(
        metrics.contains(
            "dockd_scanner_info{scanner=\"front\",type_code=\"MICS3-CBAZ55ZA1P01\",\
             serial=\"21470000\",firmware=\"V1.1.0\",part_number=\"1075843\",\
             device_name=\"fake-scanner\",project_name=\"dockd test cell\",\
             config_checksum=\"C0FFEE42\"} 1"
        ),
        "{metrics}"
    );
    let port = d.udp[0].port();
    assert_eq!(
        fake.stats().target,
        Some(SocketAddrV4::new(Ipv4Addr::LOCALHOST, port))
    );
    assert_eq!(fake.stats().comm_settings, 1);

    // Restart: the fake forgets where to send and refuses connections while it boots.
    fake.restart();
    let before = s["scanners"][0]["scans"].as_u64().unwrap();
    let s = wait_status(&mut c, "re-armed after restart", |s| {
        cola2(s)["rearms"].as_u64() >= Some(1)
            && cola2(s)["state"] == "streaming"
            && s["scanners"][0]["scans"].as_u64() >= Some(before + 5)
    })
    .await;
    assert!(fake.stats().comm_settings >= 2, "{:?}", fake.stats());
    let attempts = cola2(&s)["attempts"].as_u64().unwrap();
    assert!(attempts >= 2, "{s}");

    // Silence without a restart: dockd re-arms again once the silence timeout passes.
    fake.silence(Duration::from_millis(800));
    let rearms = cola2(&s)["rearms"].as_u64().unwrap();
    let before = s["scanners"][0]["scans"].as_u64().unwrap();
    let s = wait_status(&mut c, "re-armed after silence", |s| {
        cola2(s)["rearms"].as_u64() > Some(rearms)
            && s["scanners"][0]["scans"].as_u64() >= Some(before + 5)
    })
    .await;
    assert_eq!(s["scanners"][0]["pipeline_errors"], json!(0), "{s}");
    let stations = c.result("stations", json!({})).await;
    assert_eq!(stations["stations"][0]["station"], "AS1");
    d.stop().await;
    fake.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_refused_start_up_is_reported_and_retried_with_back_off() {
    let (sc, _) = both_legs();
    let mut fake_cfg = ServeConfig::new("127.0.0.1:0".parse().unwrap(), Arc::new(sc.clone()));
    fake_cfg.source = Source::Capture(Arc::new(capture(10)));
    let fake = spawn(fake_cfg).await.expect("fake scanner starts");
    // The fake, like PyCola, accepts a publishing frequency of 1 to 40 and answers 'F','A'
    // (invalid data) otherwise, so every_nth = 50 fails the start-up every time.
    let config = with_cola2(
        &sc.config_text,
        fake.local_addr(),
        "every_nth = 50\nrequest_timeout_ms = 1000\nbackoff_initial_ms = 50\nbackoff_max_ms = 200",
    );
    let d = start(&config).await;
    let mut c = Client::connect(d.api).await;
    let s = wait_status(&mut c, "several refused attempts", |s| {
        cola2(s)["attempts"].as_u64() >= Some(4)
    })
    .await;
    let err = cola2(&s)["last_error"]
        .as_str()
        .unwrap_or_default()
        .to_string();
    assert!(
        err.contains("change comm settings") && err.contains("refused"),
        "{s}"
    );
    assert_eq!(cola2(&s)["rearms"], json!(0));
    // The device identity was read before the refusal.
    assert_eq!(
        cola2(&s)["device"],
        Value::Null,
        "identity is kept only once armed: {s}"
    );
    assert_eq!(fake.stats().comm_settings, 0);
    assert!(fake.stats().error_replies >= 3, "{:?}", fake.stats());
    d.stop().await;
    fake.shutdown().await;
}
