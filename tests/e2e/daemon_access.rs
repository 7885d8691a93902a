//! Hostile clients: idle connections cannot lock others out, control methods need
//! the token, and a flood of unauthenticated `reset`s changes nothing the pipeline computes.

use std::time::{Duration, Instant};

use serde_json::json;
use tokio::io::AsyncReadExt;
use tokio::net::TcpStream;

use crate::daemon::code;
use crate::daemon::{
    Client, PATIENCE, both_legs, cycled, loopback, send_scans, start, wait_status,
};

/// The AS1 configuration on loopback with `[api]` keys added.
fn config(api_keys: &str) -> String {
    loopback(&both_legs().0.config_text).replace("[api]\n", &format!("[api]\n{api_keys}\n"))
}

/// Reads until the daemon closes `s` (true) or `within` passes (false).
async fn closed_within(s: &mut TcpStream, within: Duration) -> bool {
    let mut buf = [0u8; 4096];
    let deadline = tokio::time::Instant::now() + within;
    loop {
        match tokio::time::timeout_at(deadline, s.read(&mut buf)).await {
            Err(_) => return false,
            Ok(Ok(0)) | Ok(Err(_)) => return true,
            Ok(Ok(_)) => continue,
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sixty_four_idle_connections_then_a_new_client_gets_status_at_once() {
    // The default max_clients (64), and an idle timeout far beyond the test, so that only the
    // cap can close anything.
    let d = start(&config("idle_timeout_ms = 600000")).await;
    let mut idle = Vec::with_capacity(64);
    for _ in 0..63 {
        idle.push(TcpStream::connect(d.api).await.expect("connect"));
    }
    // The 64th asks for status until the daemon has accepted all 64, then idles too.
    let mut last = Client::connect(d.api).await;
    wait_status(&mut last, "64 clients", |s| {
        s["api"]["clients"] == json!(64)
    })
    .await;
    let t = Instant::now();
    let mut new = Client::connect(d.api).await;
    let s = new.result("status", json!({})).await;
    let took = t.elapsed();
    assert!(took < Duration::from_secs(2), "status took {took:?}");
    assert_eq!(s["api"]["refused"], json!(0), "nobody refused: {s}");
    assert_eq!(s["api"]["evicted"], json!(1), "{s}");
    // The one that made room is the longest idle: the first connection.
    assert!(
        closed_within(&mut idle[0], PATIENCE).await,
        "the longest idle connection was closed"
    );
    let s = wait_status(&mut new, "the evicted one gone", |s| {
        s["api"]["clients"] == json!(64)
    })
    .await;
    assert_eq!(s["api"]["evicted"], json!(1), "{s}");
    d.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_idle_timeout_closes_an_idle_connection_but_not_a_subscriber() {
    let d = start(&config("idle_timeout_ms = 300")).await;
    let mut idle = TcpStream::connect(d.api).await.unwrap();
    let mut asked = Client::connect(d.api).await;
    asked.result("status", json!({})).await;
    let mut subscriber = Client::connect(d.api).await;
    subscriber
        .result("subscribe", json!({"topics": ["stations"]}))
        .await;
    assert!(closed_within(&mut idle, PATIENCE).await, "idle one closed");
    // Well past the timeout, the subscriber (which never sends again) is still served.
    tokio::time::sleep(Duration::from_millis(900)).await;
    let s = subscriber.result("status", json!({})).await;
    assert!(
        s["api"]["idle_closed"].as_u64().unwrap() >= 2,
        "the silent one and the one that asked once: {s}"
    );
    assert_eq!(s["api"]["clients"], json!(1), "{s}");
    d.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reset_needs_auth_and_a_wrong_token_is_refused() {
    let d = start(&config("")).await;
    let mut c = Client::connect(d.api).await;
    let v = c.call("reset", json!({"station": "AS1"})).await;
    assert_eq!(code(&v), -32006, "{v}");
    let msg = v["error"]["message"].as_str().unwrap();
    assert!(msg.contains("auth") && msg.contains("token"), "{msg}");
    // Read-only methods stay open.
    c.result("stations", json!({})).await;
    let v = c.call("auth", json!({"token": "guess"})).await;
    assert_eq!(code(&v), -32007, "{v}");
    let v = c.call("auth", json!({})).await;
    assert_eq!(code(&v), -32602, "the token is required: {v}");
    let v = c.call("reset", json!({"station": "AS1"})).await;
    assert_eq!(code(&v), -32006, "a failed auth unlocks nothing: {v}");
    // Right after a wrong token even the right one is not looked at: one try a second.
    let v = c.call("auth", json!({"token": d.secret})).await;
    assert_eq!(code(&v), -32007, "{v}");
    assert!(
        v["error"]["message"]
            .as_str()
            .unwrap()
            .contains("without checking"),
        "{v}"
    );
    tokio::time::sleep(std::time::Duration::from_millis(1050)).await;
    c.auth(&d.secret).await;
    let r = c.result("reset", json!({"station": "AS1"})).await;
    assert_eq!(r, json!({"station": "AS1", "reset": true}));
    // Per connection: a new one starts unauthenticated.
    let mut other = Client::connect(d.api).await;
    let v = other.call("reset", json!({"station": "AS1"})).await;
    assert_eq!(code(&v), -32006, "{v}");
    let s = other.result("status", json!({})).await;
    assert_eq!(s["api"]["auth_failures"], json!(2), "{s}");
    assert_eq!(s["api"]["unauthenticated"], json!(3), "{s}");
    d.stop().await;
}

/// Counts (held, all) station entries in the `scan` notifications `c` receives until `stop`.
async fn count_held(c: &mut Client, until: tokio::time::Instant) -> (u64, u64) {
    let (mut held, mut all) = (0, 0);
    while tokio::time::Instant::now() < until {
        let Ok(v) = tokio::time::timeout_at(until, c.line()).await else {
            break;
        };
        if v["method"] != "scan" {
            continue;
        }
        for st in v["params"]["stations"].as_array().into_iter().flatten() {
            all += 1;
            if st["held"] == json!(true) {
                held += 1;
            }
        }
    }
    (held, all)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unauthenticated_resets_every_10_ms_change_nothing() {
    let d = start(&config("")).await;
    let mut watcher = Client::connect(d.api).await;
    watcher
        .result("subscribe", json!({"topics": ["scans"]}))
        .await;
    // 3.5 s of scans at the device's 30 ms, the flood inside it.
    let scans = cycled(&both_legs().1, 115, 7000);
    let udp = d.udp.clone();
    let sender =
        tokio::spawn(async move { send_scans(&udp, &scans, Duration::from_millis(30)).await });
    let flood = {
        let api = d.api;
        tokio::spawn(async move {
            let mut attacker = Client::connect(api).await;
            let (mut sent, mut refused) = (0u32, 0u32);
            let t = Instant::now();
            while t.elapsed() < Duration::from_secs(3) {
                let v = attacker.call("reset", json!({"station": "AS1"})).await;
                sent += 1;
                if v["error"]["code"] == json!(-32006) {
                    refused += 1;
                }
                tokio::time::sleep(Duration::from_millis(10)).await;
            }
            (sent, refused)
        })
    };
    let until = tokio::time::Instant::now() + Duration::from_millis(3300);
    let (held, all) = count_held(&mut watcher, until).await;
    let (sent, refused) = flood.await.unwrap();
    sender.await.unwrap();
    assert!(sent >= 100, "the flood ran: {sent} resets");
    assert_eq!(refused, sent, "every reset refused");
    assert!(all >= 20, "stations were detected meanwhile: {all}");
    assert!(held * 10 < all, "{held} of {all} station entries held");
    let s = watcher.result("status", json!({})).await;
    assert_eq!(s["api"]["unauthenticated"], json!(sent), "{s}");
    d.stop().await;
}
