//! Replay → dockd → API: the station the daemon reports matches the scene's ground truth, and
//! `verify` returns the mean and spread of fresh detections.

use std::time::Duration;

use serde_json::{Value, json};

use crate::daemon::{Client, PACE, both_legs, cycled, loopback, send_scans, start, tolerances};

fn num(v: &Value, path: &[&str]) -> f64 {
    let mut v = v;
    for k in path {
        v = &v[*k];
    }
    v.as_f64()
        .unwrap_or_else(|| panic!("{path:?} is not a number in {v}"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn replayed_scene_gives_the_true_station_and_correction() {
    let (sc, fr) = both_legs();
    let d = start(&loopback(&sc.config_text)).await;
    send_scans(&d.udp, &cycled(fr, 12, 1000), PACE).await;
    let mut c = Client::connect(d.api).await;
    let s = crate::daemon::wait_status(&mut c, "12 scans", |s| {
        s["scanners"][0]["scans"].as_u64() == Some(12)
            && s["scanners"][0]["detections"].as_u64() == Some(12)
    })
    .await;
    assert_eq!(s["scanners"][0]["malformed"], json!(0));
    let stations = c.result("stations", json!({})).await;
    let st = &stations["stations"][0];
    assert_eq!(st["station"], "AS1", "{stations}");
    assert_eq!(st["scanners"], json!(["front"]));
    assert!(st["age_ms"].as_u64().unwrap() < 5000);
    let truth = &fr.last().unwrap().truth.stations[0];
    let (pos_tol, yaw_tol) = tolerances(sc);
    for (k, t) in [("x", truth.pose.x), ("y", truth.pose.y)] {
        let got = num(st, &["pose", k]);
        assert!(
            (got - t).abs() < pos_tol,
            "pose.{k} {got} vs truth {t} (tol {pos_tol})"
        );
    }
    let yaw = num(st, &["pose", "yaw"]);
    assert!(
        (yaw - truth.pose.yaw).abs() < yaw_tol,
        "yaw {yaw} vs {}",
        truth.pose.yaw
    );
    for (k, t) in [("dx", truth.correction.dx), ("dy", truth.correction.dy)] {
        let got = num(st, &["correction", k]);
        assert!(
            (got - t).abs() < pos_tol,
            "correction.{k} {got} vs truth {t} (tol {pos_tol})"
        );
    }
    let dyaw = num(st, &["correction", "dyaw"]);
    assert!((dyaw - truth.correction.dyaw).abs() < yaw_tol);
    let only = c.result("stations", json!({"station": "AS1"})).await;
    assert_eq!(only["stations"].as_array().unwrap().len(), 1);
    let v = c.call("stations", json!({"station": "AS2"})).await;
    assert_eq!(v["error"]["code"], json!(-32000), "{v}");
    let markers = c.result("markers", json!({})).await;
    assert_eq!(markers["markers"].as_array().unwrap().len(), 2, "{markers}");
    let took = d.stop().await;
    assert!(took < Duration::from_secs(1), "stop took {took:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn verify_returns_mean_and_spread_of_fresh_detections() {
    let (sc, fr) = both_legs();
    let d = start(&loopback(&sc.config_text)).await;
    let scans = cycled(fr, 16, 2000);
    let mut c = Client::connect(d.api).await;
    // No scans yet: verify must time out with an error that says so.
    let v = c
        .call(
            "verify",
            json!({"station":"AS1","scans":3,"timeout_ms":100}),
        )
        .await;
    assert_eq!(v["error"]["code"], json!(-32001), "{v}");
    assert!(
        v["error"]["message"]
            .as_str()
            .unwrap()
            .contains("only 0 of 3"),
        "{v}"
    );
    let udp = d.udp.clone();
    let sender = tokio::spawn(async move { send_scans(&udp, &scans, PACE).await });
    let r = c
        .result(
            "verify",
            json!({"station":"AS1","scans":10,"timeout_ms":5000}),
        )
        .await;
    sender.await.unwrap();
    assert_eq!(r["count"], json!(10));
    assert_eq!(r["markers"], json!(["left", "right"]));
    let truth = &fr[0].truth.stations[0];
    let (pos_tol, yaw_tol) = tolerances(sc);
    assert!(
        (num(&r, &["mean", "dx"]) - truth.correction.dx).abs() < pos_tol,
        "{r}"
    );
    assert!(
        (num(&r, &["mean", "dy"]) - truth.correction.dy).abs() < pos_tol,
        "{r}"
    );
    assert!(
        (num(&r, &["mean", "dyaw"]) - truth.correction.dyaw).abs() < yaw_tol,
        "{r}"
    );
    // The scans are noisy, so the spread is positive, and well inside the tolerance.
    for k in ["dx", "dy", "dyaw"] {
        let s = num(&r, &["std", k]);
        assert!(s > 0.0 && s < pos_tol, "std.{k} = {s}");
    }
    // Unknown station: a server error naming the configured ones.
    let v = c.call("verify", json!({"station":"AS9"})).await;
    assert_eq!(v["error"]["code"], json!(-32000));
    assert!(
        v["error"]["message"].as_str().unwrap().contains("AS1"),
        "{v}"
    );
    let took = d.stop().await;
    assert!(took < Duration::from_secs(1), "stop took {took:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn teach_returns_the_dock_entry_of_the_current_pose() {
    let (sc, fr) = both_legs();
    let d = start(&loopback(&sc.config_text)).await;
    let scans = cycled(fr, 16, 4000);
    let udp = d.udp.clone();
    let sender = tokio::spawn(async move { send_scans(&udp, &scans, PACE).await });
    let mut c = Client::connect(d.api).await;
    let r = c
        .result(
            "teach",
            json!({"station":"AS1","scans":10,"timeout_ms":5000}),
        )
        .await;
    sender.await.unwrap();
    // base_link in station coordinates is the inverse of the true station pose P.
    let p = &fr[0].truth.stations[0].pose;
    let (s, c_) = p.yaw.sin_cos();
    let want = (
        -(c_ * p.x + s * p.y),
        -(-s * p.x + c_ * p.y),
        (-p.yaw).to_degrees(),
    );
    let (pos_tol, yaw_tol) = tolerances(sc);
    let got = (
        num(&r, &["dock", "x"]),
        num(&r, &["dock", "y"]),
        num(&r, &["dock", "yaw_deg"]),
    );
    assert!((got.0 - want.0).abs() < pos_tol, "{r} vs {want:?}");
    assert!((got.1 - want.1).abs() < pos_tol, "{r} vs {want:?}");
    assert!(
        (got.2 - want.2).abs() < yaw_tol.to_degrees(),
        "{r} vs {want:?}"
    );
    assert_eq!(r["count"], json!(10));
    let line = r["toml"].as_str().unwrap();
    assert!(line.starts_with("dock = { x = "), "{line}");
    d.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_shipped_fixture_replayed_by_fake_scanner_matches_its_truth() {
    let f = crate::daemon::fixture("both-legs");
    let (dir, datagrams) = (&f.dir, &f.datagrams);
    let d = start(&loopback(&f.config)).await;
    let stats = crate::daemon::replay_once(datagrams, crate::daemon::to(d.udp[0])).await;
    assert_eq!(stats.sent, datagrams.len() as u64);
    let truth: Vec<Value> = std::fs::read_to_string(dir.join("truth.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let mut c = Client::connect(d.api).await;
    let s = crate::daemon::wait_status(&mut c, "the capture processed", |s| {
        let f = &s["scanners"][0];
        f["scans"].as_u64() == Some(truth.len() as u64)
            && f["detections"]
                .as_u64()
                .zip(f["dropped"].as_u64())
                .map(|(a, b)| a + b)
                == Some(truth.len() as u64)
    })
    .await;
    assert_eq!(s["scanners"][0]["malformed"], json!(0), "{s}");
    let st = &c.result("stations", json!({})).await["stations"][0];
    let t = &truth.last().unwrap()["stations"][0];
    let (pos_tol, yaw_tol) = tolerances(&both_legs().0);
    for k in ["x", "y"] {
        let (got, want) = (num(st, &["pose", k]), num(t, &["pose", k]));
        assert!((got - want).abs() < pos_tol, "pose.{k} {got} vs {want}");
    }
    assert!((num(st, &["pose", "yaw"]) - num(t, &["pose", "yaw"])).abs() < yaw_tol);
    for k in ["dx", "dy"] {
        let (got, want) = (num(st, &["correction", k]), num(t, &["correction", k]));
        assert!(
            (got - want).abs() < pos_tol,
            "correction.{k} {got} vs {want}"
        );
    }
    assert!((num(st, &["correction", "dyaw"]) - num(t, &["correction", "dyaw"])).abs() < yaw_tol);
    d.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_scanners_are_fed_by_port_and_the_station_names_its_scanner() {
    use fake_scanner::replay::Targets;
    let f = crate::daemon::fixture("two-scanners");
    let dir = &f.dir;
    let d = start(&loopback(&f.config)).await;
    let targets = Targets {
        by_port: [(6060, d.udp[0]), (6061, d.udp[1])].into_iter().collect(),
        ..Targets::default()
    };
    crate::daemon::replay_once(&f.datagrams, targets).await;
    let mut c = Client::connect(d.api).await;
    // fixtures/README.md: 20 scans each; AS1 in the 20 front scans, the rear sees walls.
    let s = crate::daemon::wait_status(&mut c, "both scanners' scans", |s| {
        let done = |i: usize| {
            let f = &s["scanners"][i];
            f["scans"].as_u64() == Some(20)
                && f["detections"]
                    .as_u64()
                    .zip(f["dropped"].as_u64())
                    .map(|(a, b)| a + b)
                    >= Some(if i == 0 { 20 } else { 0 })
        };
        done(0) && done(1)
    })
    .await;
    assert_eq!(s["scanners"][1]["detections"], json!(0), "{s}");
    let st = &c.result("stations", json!({})).await["stations"][0];
    assert_eq!(st["station"], "AS1");
    assert_eq!(st["scanners"], json!(["front"]), "{st}");
    // The truth of the last front scan (truth.jsonl has one line per scan of either scanner).
    let truth: Value = std::fs::read_to_string(dir.join("truth.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<Value>(l).unwrap())
        .rfind(|t| t["scanner"] == "front")
        .unwrap();
    let t = &truth["stations"][0];
    let (pos_tol, yaw_tol) = tolerances(&both_legs().0);
    for k in ["dx", "dy"] {
        let (got, want) = (num(st, &["correction", k]), num(t, &["correction", k]));
        assert!(
            (got - want).abs() < pos_tol,
            "correction.{k} {got} vs {want}"
        );
    }
    assert!((num(st, &["correction", "dyaw"]) - num(t, &["correction", "dyaw"])).abs() < yaw_tol);
    d.stop().await;
}
