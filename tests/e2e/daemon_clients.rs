//! Bad clients: malformed JSON, unknown methods, wrong params, an over-long line, a thousand
//! connections, a subscriber that never reads. Throughout, a well-behaved client is served.

use std::time::{Duration, Instant};

use serde_json::{Value, json};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpSocket, TcpStream};

use crate::daemon::code;
use crate::daemon::{
    Client, PACE, PATIENCE, both_legs, cycled, loopback, read_until_lost, send_scans, start,
    wait_processed, wait_status,
};

/// The AS1 configuration on loopback with small API caps, so that the caps are reached fast.
fn config(max_clients: usize, max_line: usize, queue: usize) -> String {
    let text = loopback(&both_legs().0.config_text);
    text.replace(
        "[api]\n",
        &format!(
            "[api]\nmax_clients = {max_clients}\nmax_line_bytes = {max_line}\nsubscriber_queue = {queue}\n"
        ),
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn malformed_requests_get_json_rpc_errors_and_the_connection_lives_on() {
    let d = start(&config(16, 1024, 16)).await;
    let mut c = Client::connect(d.api).await;
    c.send_raw(b"{this is not json\n").await;
    let v = c.response().await;
    assert_eq!((code(&v), &v["id"]), (-32700, &Value::Null), "{v}");
    c.send_raw(b"[1,2]\n").await;
    assert_eq!(code(&c.response().await), -32600);
    c.send_raw(b"{\"jsonrpc\":\"2.0\",\"method\":\"status\",\"id\":1,\"extra\":true}\n")
        .await;
    let v = c.response().await;
    assert_eq!((code(&v), &v["id"]), (-32600, &json!(1)), "{v}");
    let v = c.call("launch", json!({})).await;
    assert_eq!(code(&v), -32601);
    assert!(
        v["error"]["message"].as_str().unwrap().contains("status"),
        "lists the methods: {v}"
    );
    let v = c.call("verify", json!({"station": 5})).await;
    assert_eq!(code(&v), -32602, "{v}");
    let v = c
        .call("verify", json!({"station": "AS1", "scnas": 5}))
        .await;
    assert_eq!(code(&v), -32602);
    assert!(
        v["error"]["message"]
            .as_str()
            .unwrap()
            .contains("unknown field `scnas`"),
        "{v}"
    );
    let v = c
        .call("verify", json!({"station": "AS1", "scans": 0}))
        .await;
    assert_eq!(code(&v), -32602);
    let v = c.call("reset", json!(["AS1"])).await;
    assert_eq!(code(&v), -32602);
    let v = c.call("subscribe", json!({"topics": ["weather"]})).await;
    assert_eq!(code(&v), -32602);
    // An over-long line: one error, then the next request is served.
    let mut long = vec![b'x'; 5000];
    long.push(b'\n');
    c.send_raw(&long).await;
    let v = c.response().await;
    assert_eq!(code(&v), -32600);
    assert!(
        v["error"]["message"].as_str().unwrap().contains("1024"),
        "{v}"
    );
    c.send_raw(b"\xff\xfe\n").await;
    assert_eq!(code(&c.response().await), -32700);
    // A notification (no id) is never answered, so the next answer is for the next request.
    c.send_raw(b"{\"jsonrpc\":\"2.0\",\"method\":\"nope\"}\n")
        .await;
    let s = c.result("status", json!({})).await;
    assert!(s["api"]["errors"].as_u64().unwrap() >= 10, "{s}");
    d.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_thousand_connections_are_capped_and_the_good_client_is_still_served() {
    const MAX: usize = 16;
    let d = start(&config(MAX, 1024, 16)).await;
    // Every client here is busy (subscribed), so none is idle and so none makes room: the cap
    // refuses. (Idle ones would be evicted instead: daemon_access.rs.)
    let mut good = Client::connect(d.api).await;
    good.result("subscribe", json!({"topics": ["status"]}))
        .await;
    let mut held = Vec::with_capacity(1000);
    for _ in 0..MAX - 1 {
        let mut c = Client::connect(d.api).await;
        c.result("subscribe", json!({"topics": ["status"]})).await;
        held.push(c);
    }
    let mut refused_ones = Vec::with_capacity(1000);
    for _ in 0..1000 - (MAX - 1) {
        refused_ones.push(TcpStream::connect(d.api).await.expect("connect"));
    }
    // The good client is answered promptly while a thousand sockets hang on the daemon.
    let t = Instant::now();
    good.result("status", json!({})).await;
    assert!(
        t.elapsed() < Duration::from_secs(2),
        "status took {:?}",
        t.elapsed()
    );
    let s = wait_status(&mut good, "refusals", |s| {
        s["api"]["refused"].as_u64() == Some(1000 - (MAX as u64 - 1))
    })
    .await;
    assert_eq!(s["api"]["clients"].as_u64(), Some(MAX as u64), "{s}");
    assert_eq!(s["api"]["evicted"].as_u64(), Some(0), "{s}");
    // A refused connection gets one line saying why, then is closed.
    let mut refused = refused_ones.pop().unwrap();
    let mut buf = String::new();
    tokio::time::timeout(PATIENCE, refused.read_to_string(&mut buf))
        .await
        .expect("refusal in time")
        .expect("read");
    let v: Value = serde_json::from_str(buf.trim()).unwrap();
    assert_eq!(code(&v), -32002, "{v}");
    drop(held);
    drop(refused_ones);
    // Once they are gone, new clients get in again.
    wait_status(&mut good, "clients to leave", |s| {
        s["api"]["clients"].as_u64() == Some(1)
    })
    .await;
    let mut again = Client::connect(d.api).await;
    again.result("status", json!({})).await;
    d.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_subscriber_that_never_reads_loses_notifications_not_the_pipeline() {
    let d = start(&config(16, 1024, 4)).await;
    // A small receive window, so that the daemon's writes to it block soon.
    let sock = TcpSocket::new_v4().unwrap();
    sock.set_recv_buffer_size(4096).unwrap();
    let mut lazy = sock.connect(d.api).await.unwrap();
    lazy.write_all(b"{\"jsonrpc\":\"2.0\",\"method\":\"subscribe\",\"params\":{\"topics\":[\"scans\",\"stations\",\"status\"]},\"id\":1}\n")
        .await
        .unwrap();
    let mut good = Client::connect(d.api).await;
    // Paced so that even an unoptimized build's pipeline keeps up on an idle machine.
    const SCANS: u64 = 100;
    let scans = cycled(&both_legs().1, SCANS as usize, 3000);
    let udp = d.udp.clone();
    let sender = tokio::spawn(async move { send_scans(&udp, &scans, PACE).await });
    // While the lazy subscriber blocks, the good client's requests are answered promptly.
    let mut worst = Duration::ZERO;
    while !sender.is_finished() {
        let t = Instant::now();
        good.result("stations", json!({})).await;
        worst = worst.max(t.elapsed());
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    sender.await.unwrap();
    assert!(worst < Duration::from_secs(2), "slowest answer {worst:?}");
    let s = wait_processed(&mut good, SCANS).await;
    // Had the pipeline waited for the subscriber, it would have stalled after the few dozen
    // notifications the socket holds and dropped the rest. A loaded machine may drop a few
    // scans on its own (an unoptimized pipeline is close to the scan rate), never most.
    let detections = s["scanners"][0]["detections"].as_u64().unwrap();
    assert!(detections >= SCANS * 9 / 10, "the pipeline kept going: {s}");
    // When it finally reads, it is told how many it lost.
    let mut lazy = Client::from_stream(lazy);
    assert!(
        read_until_lost(&mut lazy).await,
        "the lazy subscriber was told of its losses"
    );
    // The loss is found when its task next takes from its queue, i.e. as it catches up.
    wait_status(&mut good, "lost notifications counted", |s| {
        s["api"]["lost_notifications"].as_u64() > Some(0)
    })
    .await;
    d.stop().await;
}
