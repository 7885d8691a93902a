//! The API on a Unix socket (`[api] socket`): the same methods, notifications, token rule and
//! client cap as over TCP; the socket file is owner-and-group only and goes when the daemon
//! stops.

use std::os::unix::fs::{FileTypeExt, PermissionsExt};
use std::path::PathBuf;

use serde_json::json;

use crate::daemon::code;
use crate::daemon::{
    Client, PACE, both_legs, cycled, loopback, read_until_lost, send_scans, start, wait_processed,
    wait_status,
};

/// A directory of its own for each test's socket (a Unix socket path holds 107 bytes).
fn socket_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dockd-sock-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The AS1 configuration on loopback, its API also on `socket`, with more `[api]` keys.
fn config(socket: &std::path::Path, api_keys: &str) -> String {
    loopback(&both_legs().0.config_text).replace(
        "[api]\n",
        &format!(
            "[api]\nsocket = {:?}\n{api_keys}\n",
            socket.display().to_string()
        ),
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_socket_client_gets_what_a_tcp_client_gets_under_the_same_rules() {
    let dir = socket_dir("same");
    let path = dir.join("api.sock");
    let d = start(&config(&path, "")).await;
    let m = std::fs::metadata(&path).expect("the daemon made its socket");
    assert!(m.file_type().is_socket());
    assert_eq!(
        m.permissions().mode() & 0o777,
        0o660,
        "owner and group only"
    );

    let mut unix = Client::connect_unix(&path).await;
    let mut tcp = Client::connect(d.api).await;
    for c in [&mut unix, &mut tcp] {
        let r = c.result("subscribe", json!({"topics": ["stations"]})).await;
        assert_eq!(r["subscribed"], json!(["stations"]), "{r}");
    }
    let (_, frames) = both_legs();
    send_scans(
        &d.udp,
        &cycled(frames, 5, 1),
        std::time::Duration::from_millis(40),
    )
    .await;
    let (a, b) = (unix.line().await, tcp.line().await);
    assert_eq!(a["method"], json!("stations"), "{a}");
    assert_eq!(
        a["params"], b["params"],
        "the same notification on both transports"
    );

    // Control methods need the token on the socket too.
    let r = unix.call("reset", json!({"station": "AS1"})).await;
    assert_eq!(code(&r), dock_api::rpc::code::AUTH_REQUIRED, "{r}");
    unix.auth(&d.secret).await;
    let r = unix.result("reset", json!({"station": "AS1"})).await;
    assert!(r.is_object(), "{r}");
    let s = wait_status(&mut tcp, "two clients", |s| s["api"]["clients"] == json!(2)).await;
    assert_eq!(s["api"]["unauthenticated"], json!(1), "{s}");

    // A socket subscriber that goes away while notifications keep coming is forgotten; the
    // TCP one goes on receiving.
    drop(unix);
    send_scans(&d.udp, &cycled(frames, 5, 100), PACE).await;
    wait_status(&mut tcp, "one client", |s| s["api"]["clients"] == json!(1)).await;
    // `wait_status` skipped the notifications so far: these scans' come after it.
    send_scans(&d.udp, &cycled(frames, 5, 200), PACE).await;
    let mut more = false;
    for _ in 0..1000 {
        if tcp.line().await["method"] == json!("stations") {
            more = true;
            break;
        }
    }
    assert!(more, "the TCP subscriber still gets stations");

    d.stop().await;
    assert!(!path.exists(), "the socket file is removed at shutdown");
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_client_cap_counts_both_transports_and_a_stale_socket_is_replaced() {
    let dir = socket_dir("cap");
    let path = dir.join("api.sock");
    // What a daemon that was killed leaves behind: a socket file nobody listens on.
    drop(std::os::unix::net::UnixListener::bind(&path).unwrap());
    let d = start(&config(&path, "max_clients = 2")).await;
    // Two subscribed clients (one per transport) cannot be evicted as idle.
    let mut tcp = Client::connect(d.api).await;
    let mut unix = Client::connect_unix(&path).await;
    for c in [&mut tcp, &mut unix] {
        c.result("subscribe", json!({"topics": ["status"]})).await;
    }
    let mut third = Client::connect_unix(&path).await;
    let refused = third.line().await;
    assert_eq!(
        code(&refused),
        dock_api::rpc::code::TOO_MANY_CLIENTS,
        "{refused}"
    );
    assert!(
        refused["error"]["message"]
            .as_str()
            .is_some_and(|m| m.contains("max_clients = 2")),
        "{refused}"
    );
    let s = tcp.result("status", json!({})).await;
    assert_eq!(s["api"]["refused"], json!(1), "{s}");
    assert_eq!(s["api"]["clients"], json!(2), "{s}");
    d.stop().await;
    assert!(!path.exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::test]
async fn a_socket_another_daemon_answers_on_is_not_taken() {
    let dir = socket_dir("taken");
    let path = dir.join("api.sock");
    let first = start(&config(&path, "")).await;
    let text = config(&path, "");
    let mut c = dock_config::parse(&text, "second").unwrap();
    c.api.token_file = Some(crate::daemon::temp_token_file());
    let err = dockd::Bound::bind(c).await.expect_err("the path is in use");
    let msg = err.to_string();
    assert!(
        msg.contains("[api] socket") && msg.contains(&path.display().to_string()),
        "{msg}"
    );
    assert!(msg.contains("another dockd"), "{msg}");
    assert!(
        std::error::Error::source(&err).is_none(),
        "said once, also by an error-chain printer"
    );
    assert!(path.exists(), "the first daemon's socket stays");
    let mut c = Client::connect_unix(&path).await;
    c.result("status", json!({})).await;
    first.stop().await;
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_socket_subscriber_that_stops_reading_catches_up_and_is_told_its_losses() {
    let dir = socket_dir("lazy");
    let path = dir.join("api.sock");
    let d = start(&config(&path, "subscriber_queue = 4")).await;
    let mut lazy = Client::connect_unix(&path).await;
    let r = lazy
        .result(
            "subscribe",
            json!({"topics": ["scans", "stations", "status"]}),
        )
        .await;
    assert_eq!(r["subscribed"].as_array().map(Vec::len), Some(3), "{r}");
    let mut good = Client::connect(d.api).await;
    // Far more than the socket's buffer holds: the daemon's writes to it block soon, and its
    // connection task then waits for the socket to take bytes again.
    const SCANS: u64 = 100;
    send_scans(&d.udp, &cycled(&both_legs().1, SCANS as usize, 3000), PACE).await;
    wait_processed(&mut good, SCANS).await;
    // Reading again, it gets what the socket held, then what its task writes once the socket
    // takes bytes (the wait for write readiness), with the count of what it lost.
    assert!(
        read_until_lost(&mut lazy).await,
        "the lazy subscriber was told of its losses"
    );
    // Caught up, it is an ordinary client again.
    let s = lazy.result("status", json!({})).await;
    assert!(s["api"]["lost_notifications"].as_u64() > Some(0), "{s}");
    d.stop().await;
    let _ = std::fs::remove_dir_all(&dir);
}
