//! `verify` needs a vehicle standing still: replaying a moving fixture (the vehicle drives at
//! 0.1 m/s turning −2°/s, `fixtures/moving-slow`), it fails with `VEHICLE_MOVING`, naming the
//! window's mean twist, which the station track measured, near the fixture's speed.

use dock_api::rpc::code;
use serde_json::json;

use crate::daemon::{Client, loopback, start};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn verify_on_a_moving_vehicle_says_it_moved() {
    let f = crate::daemon::fixture("moving-slow");
    let d = start(&loopback(&f.config)).await;
    let mut c = Client::connect(d.api).await;
    // 10 of the fixture's 40 scans, asked for before the replay starts: the track has a twist
    // from the third detection on.
    let call = tokio::spawn(async move {
        let v = c
            .call(
                "verify",
                json!({"station": "AS1", "scans": 10, "timeout_ms": 5000}),
            )
            .await;
        (c, v)
    });
    tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    crate::daemon::replay_once(&f.datagrams, crate::daemon::to(d.udp[0])).await;
    let (_c, v) = call.await.expect("verify call");
    let e = &v["error"];
    assert_eq!(e["code"], json!(code::VEHICLE_MOVING), "{v}");
    let msg = e["message"].as_str().unwrap();
    assert!(msg.contains("the vehicle moved"), "{msg}");
    assert_eq!(e["data"]["motion"], "track", "{v}");
    // The fixture's twist: 0.1 m/s forward, turning −2°/s. The window's mean twist is below
    // it by the share of scans before the track had three poses (zero twist: up to 3 of the
    // 10 when the replay starts with the window) and scatters with the track's first
    // estimates (noise ~14 mm/s from three poses, `TRACK_MIN_POSES`): between half of it and
    // 30 % above, far beyond the 10 mm/s of standing still either way.
    let vx = e["data"]["twist"]["vx"].as_f64().unwrap();
    assert!((0.05..0.13).contains(&vx), "{v}");
    d.stop().await;
}
