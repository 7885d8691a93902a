//! `verify` needs a vehicle standing still: replaying a moving fixture (the vehicle drives at
//! 0.1 m/s turning −2°/s, `fixtures/moving-slow`), it fails with `VEHICLE_MOVING`, naming the
//! window's mean twist, which the station track measured, near the fixture's speed. `teach`
//! checks the same and fails the same way (a `dock` taught while moving would be wrong).

use dock_api::rpc::code;
use serde_json::json;

use crate::daemon::{Client, loopback, start};

/// Calls `method` on station AS1 for 10 scans, asked for before `fixtures/moving-slow`'s replay
/// starts, and returns the answer.
async fn measure_while_moving(method: &str) -> serde_json::Value {
    let f = crate::daemon::fixture("moving-slow");
    let d = start(&loopback(&f.config)).await;
    let mut c = Client::connect(d.api).await;
    // 10 of the fixture's 40 scans, asked for before the replay starts: the track has a twist
    // from the third detection on.
    let method = method.to_string();
    let call = tokio::spawn(async move {
        let v = c
            .call(
                &method,
                json!({"station": "AS1", "scans": 10, "timeout_ms": 5000}),
            )
            .await;
        (c, v)
    });
    tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    crate::daemon::replay_once(&f.datagrams, crate::daemon::to(d.udp[0])).await;
    let (_c, v) = call.await.expect("measurement call");
    d.stop().await;
    v
}

/// Checks that `v` is the `VEHICLE_MOVING` error of `method`, with the track's mean twist.
fn assert_moved(method: &str, v: &serde_json::Value) {
    let e = &v["error"];
    assert_eq!(e["code"], json!(code::VEHICLE_MOVING), "{v}");
    let msg = e["message"].as_str().unwrap();
    assert!(
        msg.contains(&format!("the vehicle moved during `{method}`")),
        "{msg}"
    );
    assert_eq!(e["data"]["motion"], "track", "{v}");
    // The fixture's twist: 0.1 m/s forward, turning −2°/s. The window's mean twist is below
    // it by the share of scans before the track had its four poses (`TRACK_MIN_POSES`; zero
    // twist: the 4 scans after the first, which the filter holds back and the window does not
    // count, when the replay starts with the window) and scatters with the track's first
    // estimates (a few mm/s): between 40 % of it and 30 % above, far beyond the 10 mm/s of
    // standing still either way.
    let vx = e["data"]["twist"]["vx"].as_f64().unwrap();
    assert!((0.04..0.13).contains(&vx), "{v}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn verify_on_a_moving_vehicle_says_it_moved() {
    let v = measure_while_moving("verify").await;
    assert_moved("verify", &v);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn teach_on_a_moving_vehicle_says_it_moved() {
    let v = measure_while_moving("teach").await;
    assert_moved("teach", &v);
}
