//! Odometry pushed over the API: at 50 Hz, authenticated, with the true twist of a
//! moving fixture and the track estimate switched off, the daemon's raw docking poses meet the
//! odometry bounds with `motion: "odometry"`; bad odometry is refused with the right error,
//! counted in `status` and `/metrics`, and the daemon falls back to the track estimate.

use std::net::SocketAddr;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use dockd::{Bound, CancellationToken};
use serde_json::{Value, json};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio::time::Instant;

use crate::daemon::{Client, PACE, PATIENCE, loopback, send_scans, temp_token_file};

/// A daemon on a moving fixture's configuration, with `[http]` for `/metrics`.
struct Odo {
    api: SocketAddr,
    http: SocketAddr,
    udp: Vec<SocketAddr>,
    secret: String,
    token: CancellationToken,
    task: tokio::task::JoinHandle<()>,
}

impl Odo {
    async fn start(fixture: &str, detector: &str) -> Odo {
        let path = dockd_tests::fixture(&format!("{fixture}/dockd.toml"));
        let text = loopback(&std::fs::read_to_string(path).unwrap()).replacen(
            "[codes]",
            &format!("[http]\nlisten = \"127.0.0.1:0\"\n\n[detector]\n{detector}\n\n[codes]"),
            1,
        );
        let mut config = dock_config::parse(&text, "test").expect("valid");
        config.api.token_file = Some(temp_token_file());
        let bound = Bound::bind(config).await.expect("bind");
        let secret = std::fs::read_to_string(bound.token_file())
            .unwrap()
            .trim()
            .to_string();
        let (api, udp) = (bound.api_addr(), bound.scanner_addrs());
        let http = bound.http_addr().expect("[http] is configured");
        let token = CancellationToken::new();
        let task = tokio::spawn(bound.run(token.clone()));
        Odo {
            api,
            http,
            udp,
            secret,
            token,
            task,
        }
    }

    async fn stop(self) {
        self.token.cancel();
        tokio::time::timeout(PATIENCE, self.task)
            .await
            .expect("daemon stops")
            .unwrap();
    }

    async fn metrics(&self) -> String {
        let mut s = TcpStream::connect(self.http).await.unwrap();
        s.write_all(b"GET /metrics HTTP/1.1\r\nhost: localhost\r\nconnection: close\r\n\r\n")
            .await
            .unwrap();
        let mut out = Vec::new();
        let _ = tokio::time::timeout(PATIENCE, s.read_to_end(&mut out)).await;
        String::from_utf8_lossy(&out).into_owned()
    }
}

/// The scans of a fixture's capture: its datagrams grouped by identification, in order.
fn capture_scans(fixture: &str) -> Vec<(usize, Vec<Vec<u8>>)> {
    let path = dockd_tests::fixture(&format!("{fixture}/capture.pcap"));
    let mut scans: Vec<(usize, Vec<Vec<u8>>)> = Vec::new();
    let mut last_id: Option<Vec<u8>> = None;
    for d in capture::CaptureReader::open(&path).unwrap() {
        let p = d.unwrap().payload;
        let id = p[12..16].to_vec();
        if last_id.as_ref() != Some(&id) {
            scans.push((0, Vec::new()));
            last_id = Some(id);
        }
        scans.last_mut().unwrap().1.push(p);
    }
    scans
}

fn truth(fixture: &str) -> Vec<Value> {
    let path = dockd_tests::fixture(&format!("{fixture}/truth.jsonl"));
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// The true twist of a moving fixture's scene.
fn scene_twist(fixture: &str) -> dock_detect::Twist {
    match crate::daemon::scene(&format!("{fixture}.toml")).vehicle {
        fake_scanner::scene::Vehicle::Twist { twist, .. } => twist,
        other => panic!("{fixture} does not drive a twist: {other:?}"),
    }
}

fn unix_now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_secs_f64()
}

fn odometry(tw: &dock_detect::Twist, time: f64) -> Value {
    json!({"vx": tw.vx, "vy": tw.vy, "wz": tw.wz, "time": time})
}

/// Pushes `twist` stamped now every 20 ms until `stop`, on an authenticated connection;
/// returns (sent, refused).
async fn push_odometry(
    api: SocketAddr,
    secret: String,
    twist: dock_detect::Twist,
    stop: CancellationToken,
) -> (u64, u64) {
    let mut c = Client::connect(api).await;
    c.auth(&secret).await;
    let mut tick = tokio::time::interval(Duration::from_millis(20));
    let (mut sent, mut refused) = (0, 0);
    let deadline = Instant::now() + 3 * PATIENCE;
    while !stop.is_cancelled() && Instant::now() < deadline {
        tick.tick().await;
        let v = c.call("odometry", odometry(&twist, unix_now())).await;
        sent += 1;
        if v.get("error").is_some() {
            refused += 1;
        }
    }
    (sent, refused)
}

/// The `scan` notifications `c` gets until `until` or `n` of them with a station.
async fn station_lines(c: &mut Client, n: usize, until: Instant) -> Vec<(Instant, Value)> {
    let mut got = Vec::new();
    while got.len() < n && Instant::now() < until {
        let Ok(v) = tokio::time::timeout_at(until, c.line()).await else {
            break;
        };
        if v["method"] == "scan"
            && v["params"]["stations"]
                .as_array()
                .is_some_and(|s| !s.is_empty())
        {
            got.push((Instant::now(), v["params"].clone()));
        }
    }
    got
}

fn f(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} missing in {v}"))
}

/// The raw `dock`'s (bias, spread) per axis against the truth after the first 5 scans.
fn dock_stats(fixture: &str, lines: &[(Instant, Value)]) -> ([f64; 3], [f64; 3]) {
    let truth = truth(fixture);
    let errs: Vec<[f64; 3]> = lines
        .iter()
        .map(|(_, l)| l)
        .filter(|l| l["scan_number"].as_u64().unwrap() > 5)
        .map(|l| {
            let sn = l["scan_number"].as_u64();
            let t = truth
                .iter()
                .find(|t| t["scan_number"].as_u64() == sn)
                .unwrap();
            let (d, td) = (&l["stations"][0]["dock"], &t["stations"][0]["dock"]);
            let dyaw = f(d, "yaw") - f(td, "yaw");
            [
                f(d, "x") - f(td, "x"),
                f(d, "y") - f(td, "y"),
                dyaw.sin().atan2(dyaw.cos()),
            ]
        })
        .collect();
    assert!(errs.len() >= 30, "{} scans after the first 5", errs.len());
    let n = errs.len() as f64;
    let mut bias = [0.0; 3];
    let mut spread = [0.0; 3];
    for k in 0..3 {
        bias[k] = errs.iter().map(|e| e[k]).sum::<f64>() / n;
        spread[k] = (errs.iter().map(|e| (e[k] - bias[k]).powi(2)).sum::<f64>() / n).sqrt();
    }
    (bias, spread)
}

/// moving-turn (0.25 m/s, +5°/s; no tape bias, so any bias is the motion's), odometry pushed
/// at 50 Hz, `motion_track = false`. The bounds are the odometry targets, fair for the reasons
/// `dockctl`'s moving-fixture test gives (standing still the raw docking pose spreads 0.2–0.3 mm
/// per axis at 1.7 m; with the exact twist the compensation adds no noise, so the raw spread
/// stays within 1.5× that, and a bias beyond 0.5 mm or 0.03° would be the compensation's). The
/// pipeline's pace (40 ms, not the capture's 30 ms) does not enter: each scan's beams are moved
/// with the twist over their own interbeam times.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn odometry_at_50_hz_compensates_the_motion_without_the_track() {
    let fixture = "moving-turn";
    let d = Odo::start(fixture, "motion_track = false").await;
    let mut watcher = Client::connect(d.api).await;
    watcher
        .result("subscribe", json!({"topics": ["scans"]}))
        .await;
    let twist = scene_twist(fixture);
    let stop = CancellationToken::new();
    let pusher = tokio::spawn(push_odometry(d.api, d.secret.clone(), twist, stop.clone()));
    let mut status = Client::connect(d.api).await;
    crate::daemon::wait_status(&mut status, "odometry flowing", |s| {
        s["odometry"]["accepted"].as_u64() >= Some(5)
    })
    .await;
    let scans = capture_scans(fixture);
    assert_eq!(scans.len(), 40);
    let udp = d.udp.clone();
    let sender = tokio::spawn(async move { send_scans(&udp, &scans, PACE).await });
    let lines = station_lines(&mut watcher, 40, Instant::now() + 2 * PATIENCE).await;
    sender.await.unwrap();
    stop.cancel();
    let (sent, refused) = pusher.await.unwrap();
    assert!(lines.len() >= 36, "{} of 40 scans showed AS1", lines.len());
    for (_, l) in &lines {
        let s = &l["stations"][0];
        assert_eq!(s["motion"], "odometry", "scan {}: {s}", l["scan_number"]);
        assert!((f(&s["twist"], "wz") - twist.wz).abs() < 1e-6, "{s}");
    }
    let (bias, spread) = dock_stats(fixture, &lines);
    let msg = format!("dock with pushed odometry: bias {bias:?} spread {spread:?}");
    eprintln!("{fixture} {msg}");
    assert!(bias[0].abs() <= 0.5e-3 && bias[1].abs() <= 0.5e-3, "{msg}");
    assert!(bias[2].abs() <= 0.03f64.to_radians(), "{msg}");
    assert!(spread[0] <= 0.45e-3 && spread[1] <= 0.45e-3, "{msg}");
    assert_eq!(refused, 0, "every sample accepted");
    let s = status.result("status", json!({})).await;
    let o = &s["odometry"];
    assert_eq!(o["accepted"], json!(sent), "{o}");
    assert_eq!(o["rejected"], json!(0), "{o}");
    assert!(sent >= 60, "{sent} samples pushed");
    d.stop().await;
}

fn error(v: &Value) -> (i64, &Value) {
    (
        v["error"]["code"]
            .as_i64()
            .unwrap_or_else(|| panic!("not an error: {v}")),
        &v["error"]["data"],
    )
}

/// Each bad sample gets -32008 with the reason and field (or -32006 without `auth`), each
/// reason is counted in `status` and `/metrics`.
async fn bad_samples_are_refused(d: &Odo, twist: &dock_detect::Twist) {
    let mut c = Client::connect(d.api).await;
    let v = c.call("odometry", odometry(twist, unix_now())).await;
    assert_eq!(error(&v).0, -32006, "unauthenticated: {v}");
    c.auth(&d.secret).await;
    let now = unix_now();
    let cases = [
        (
            json!({"vx": null, "vy": 0.0, "wz": 0.0, "time": now}),
            "not_finite",
            "vx",
        ),
        (
            json!({"vx": 50.0, "vy": 0.0, "wz": 0.0, "time": now}),
            "too_fast",
            "vx",
        ),
        (
            json!({"vx": 0.1, "vy": 0.0, "wz": -9.0, "time": now}),
            "too_fast",
            "wz",
        ),
        (
            json!({"vx": 0.1, "vy": 0.0, "wz": 0.0, "time": now - 2.0}),
            "stale",
            "time",
        ),
        (
            json!({"vx": 0.1, "vy": 0.0, "wz": 0.0, "time": now + 1.0}),
            "future",
            "time",
        ),
    ];
    for (params, reason, field) in &cases {
        let v = c.call("odometry", params.clone()).await;
        let (code, data) = error(&v);
        assert_eq!(code, -32008, "{v}");
        assert_eq!(data["reason"], json!(reason), "{v}");
        assert_eq!(data["field"], json!(field), "{v}");
    }
    let r = c.result("odometry", odometry(twist, now)).await;
    assert_eq!(r["accepted"], json!(true), "{r}");
    let v = c.call("odometry", odometry(twist, now - 0.01)).await;
    let (code, data) = error(&v);
    assert_eq!(
        (code, &data["reason"]),
        (-32008, &json!("out_of_order")),
        "{v}"
    );
    // The previous sample's time, as the daemon holds it (converted to its own clock and back:
    // equal within a microsecond, not to the last bit).
    let limit = data["limit"].as_f64().unwrap_or(f64::NAN);
    assert!(
        (limit - now).abs() < 1e-6,
        "the previous sample's time {now}: {v}"
    );
    let s = c.result("status", json!({})).await;
    let o = &s["odometry"];
    assert_eq!(o["accepted"], json!(1), "{o}");
    assert_eq!(o["rejected"], json!(7), "{o}");
    assert_eq!(
        o["rejected_by"],
        json!({"not_finite": 1, "too_fast": 2, "stale": 1, "future": 1, "out_of_order": 1,
            "unauthenticated": 1, "not_owner": 0}),
        "{o}"
    );
    let m = d.metrics().await;
    for line in [
        "dockd_odometry_accepted_samples_total 1",
        "dockd_odometry_rejected_samples_total{reason=\"too_fast\"} 2",
        "dockd_odometry_rejected_samples_total{reason=\"unauthenticated\"} 1",
    ] {
        assert!(m.contains(line), "{line} in {m}");
    }
}

/// Two authenticated senders: the vehicle's odometry, and a second connection pushing the
/// opposite twist 50 times a second. The second is refused (-32011) every time, and the docking
/// poses meet the same bounds as with one sender; once the first disconnects, the second may
/// send.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_second_odometry_sender_is_refused_and_changes_nothing() {
    let fixture = "moving-turn";
    let d = Odo::start(fixture, "motion_track = false").await;
    let mut watcher = Client::connect(d.api).await;
    watcher
        .result("subscribe", json!({"topics": ["scans"]}))
        .await;
    let twist = scene_twist(fixture);
    let stop = CancellationToken::new();
    let owner = tokio::spawn(push_odometry(d.api, d.secret.clone(), twist, stop.clone()));
    let mut status = Client::connect(d.api).await;
    crate::daemon::wait_status(&mut status, "odometry flowing", |s| {
        s["odometry"]["accepted"].as_u64() >= Some(5)
    })
    .await;
    let wrong = dock_detect::Twist {
        vx: -twist.vx,
        vy: -twist.vy,
        wz: -twist.wz,
    };
    let mut other = Client::connect(d.api).await;
    other.auth(&d.secret).await;
    let v = other.call("odometry", odometry(&wrong, unix_now())).await;
    assert_eq!(error(&v).0, -32011, "{v}");
    assert!(
        v["error"]["message"]
            .as_str()
            .unwrap()
            .contains("another connection"),
        "{v}"
    );
    let stop_intruder = CancellationToken::new();
    let intruder = tokio::spawn(push_odometry(
        d.api,
        d.secret.clone(),
        wrong,
        stop_intruder.clone(),
    ));
    let scans = capture_scans(fixture);
    let udp = d.udp.clone();
    let sender = tokio::spawn(async move { send_scans(&udp, &scans, PACE).await });
    let lines = station_lines(&mut watcher, 40, Instant::now() + 2 * PATIENCE).await;
    sender.await.unwrap();
    // The intruder first: once the owner has gone, its samples would be taken.
    stop_intruder.cancel();
    let (intruder_sent, intruder_refused) = intruder.await.unwrap();
    stop.cancel();
    let (sent, refused) = owner.await.unwrap();
    assert_eq!(
        refused, 0,
        "the owner's samples are all accepted ({sent} sent)"
    );
    assert!(intruder_sent >= 30, "{intruder_sent}");
    assert_eq!(
        intruder_refused, intruder_sent,
        "every intruding sample refused"
    );
    assert!(lines.len() >= 36, "{} of 40 scans showed AS1", lines.len());
    for (_, l) in &lines {
        let s = &l["stations"][0];
        assert!((f(&s["twist"], "wz") - twist.wz).abs() < 1e-6, "{s}");
    }
    let (bias, spread) = dock_stats(fixture, &lines);
    let msg = format!("dock with a second sender refused: bias {bias:?} spread {spread:?}");
    eprintln!("{fixture} {msg}");
    assert!(bias[0].abs() <= 0.5e-3 && bias[1].abs() <= 0.5e-3, "{msg}");
    assert!(spread[0] <= 0.45e-3 && spread[1] <= 0.45e-3, "{msg}");
    let s = status.result("status", json!({})).await;
    assert_eq!(
        s["odometry"]["rejected_by"]["not_owner"],
        json!(intruder_sent + 1),
        "{s}"
    );
    // The owner has disconnected: the other connection may send now (once the daemon has
    // seen the owner's connection close).
    let deadline = Instant::now() + PATIENCE;
    loop {
        let v = other.call("odometry", odometry(&twist, unix_now())).await;
        if v["result"]["accepted"] == json!(true) {
            break;
        }
        assert!(Instant::now() < deadline, "still refused: {v}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    d.stop().await;
}

/// Bad odometry is refused and counted; while good odometry flows the station objects say
/// `odometry`, and once only bad samples come (NaN, stale) they fall back to `track`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_odometry_is_refused_counted_and_the_track_takes_over() {
    let fixture = "moving-fast";
    let d = Odo::start(fixture, "").await;
    let twist = scene_twist(fixture);
    bad_samples_are_refused(&d, &twist).await;

    let mut watcher = Client::connect(d.api).await;
    watcher
        .result("subscribe", json!({"topics": ["scans"]}))
        .await;
    let stop = CancellationToken::new();
    let good = tokio::spawn(push_odometry(d.api, d.secret.clone(), twist, stop.clone()));
    let scans = capture_scans(fixture);
    let udp = d.udp.clone();
    let sender = tokio::spawn(async move { send_scans(&udp, &scans, PACE).await });
    // Good odometry for the first 15 scans, then only bad samples.
    let first = station_lines(&mut watcher, 15, Instant::now() + PATIENCE).await;
    stop.cancel();
    good.await.unwrap();
    let switched = Instant::now();
    let bad = {
        let (api, secret) = (d.api, d.secret.clone());
        tokio::spawn(async move {
            let mut c = Client::connect(api).await;
            c.auth(&secret).await;
            let mut refused = 0u64;
            for k in 0..40 {
                let t = unix_now() - if k % 2 == 0 { 1.0 } else { 0.0 };
                let vx = if k % 2 == 0 { 0.5 } else { f64::NAN };
                let params = json!({"vx": if vx.is_nan() { Value::Null } else { json!(vx) },
                    "vy": 0.0, "wz": 0.0, "time": t});
                if c.call("odometry", params).await.get("error").is_some() {
                    refused += 1;
                }
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
            refused
        })
    };
    let rest = station_lines(&mut watcher, 25, Instant::now() + PATIENCE).await;
    sender.await.unwrap();
    assert_eq!(bad.await.unwrap(), 40, "every bad sample refused");
    let with_odometry = first
        .iter()
        .filter(|(_, l)| l["stations"][0]["motion"] == "odometry")
        .count();
    assert!(
        with_odometry >= 10,
        "{with_odometry} of {} scans used odometry",
        first.len()
    );
    // 100 ms of freshness plus a scan in the pipeline after the switch, all say "track".
    let late: Vec<&Value> = rest
        .iter()
        .filter(|(at, _)| *at > switched + Duration::from_millis(300))
        .map(|(_, l)| &l["stations"][0])
        .collect();
    assert!(late.len() >= 10, "{} late scans", late.len());
    for s in &late {
        assert_eq!(s["motion"], "track", "{s}");
    }
    let mut c = Client::connect(d.api).await;
    let s = c.result("status", json!({})).await;
    let o = &s["odometry"];
    assert_eq!(o["rejected_by"]["stale"], json!(21), "{o}");
    assert_eq!(o["rejected_by"]["not_finite"], json!(21), "{o}");
    assert!(o["last_age_s"].as_f64().unwrap() > 0.3, "{o}");
    d.stop().await;
}
