//! The HTTP server (`[http]`) on loopback: the page, the live stream and `/metrics` answer;
//! unknown paths, wrong methods, oversized heads, slow clients and clients over the cap get
//! HTTP errors or are disconnected, and the JSON-RPC API is served throughout.

use std::net::SocketAddr;
use std::time::Duration;

use dockd::{Bound, CancellationToken};
use serde_json::{Value, json};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

use crate::daemon::{Client, PACE, PATIENCE, both_legs, cycled, loopback, send_scans};

/// The AS1 configuration on loopback with an `[http]` table carrying `extra` keys.
fn config(extra: &str) -> String {
    let text = loopback(&both_legs().0.config_text);
    let with = text.replacen(
        "[codes]",
        &format!("[http]\nlisten = \"127.0.0.1:0\"\n{extra}\n\n[codes]"),
        1,
    );
    assert!(with.contains("[http]"), "the fixture has a [codes] table");
    with
}

struct Http {
    api: SocketAddr,
    http: SocketAddr,
    udp: Vec<SocketAddr>,
    token: CancellationToken,
    task: tokio::task::JoinHandle<()>,
}

async fn start(extra: &str) -> Http {
    let config = dock_config::parse(&config(extra), "test").expect("valid");
    let bound = Bound::bind(config).await.expect("bind");
    let (api, udp) = (bound.api_addr(), bound.scanner_addrs());
    let http = bound.http_addr().expect("[http] is configured");
    let token = CancellationToken::new();
    let task = tokio::spawn(bound.run(token.clone()));
    Http {
        api,
        http,
        udp,
        token,
        task,
    }
}

impl Http {
    async fn stop(self) {
        self.token.cancel();
        tokio::time::timeout(PATIENCE, self.task)
            .await
            .expect("the daemon stops with its HTTP connections open")
            .unwrap();
    }
}

/// Sends `request` as it is and reads until the server closes (or `PATIENCE`).
async fn exchange(addr: SocketAddr, request: &[u8]) -> String {
    let mut s = TcpStream::connect(addr).await.unwrap();
    s.write_all(request).await.unwrap();
    read_to_close(&mut s).await
}

async fn read_to_close(s: &mut TcpStream) -> String {
    let mut out = Vec::new();
    let _ = tokio::time::timeout(PATIENCE, s.read_to_end(&mut out))
        .await
        .expect("the server answers and closes");
    String::from_utf8_lossy(&out).into_owned()
}

fn get(path: &str) -> Vec<u8> {
    format!("GET {path} HTTP/1.1\r\nhost: localhost\r\nconnection: close\r\n\r\n").into_bytes()
}

fn status_line(answer: &str) -> &str {
    answer.lines().next().unwrap_or("")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn page_metrics_and_errors_are_answered_and_counted() {
    let d = start("").await;
    let page = exchange(d.http, &get("/")).await;
    assert_eq!(status_line(&page), "HTTP/1.1 200 OK", "{page:.200}");
    assert!(page.contains("text/html"), "{page:.300}");
    let script = exchange(d.http, &get("/page.js")).await;
    assert_eq!(status_line(&script), "HTTP/1.1 200 OK", "{script:.200}");
    assert!(script.contains("text/javascript"), "{script:.300}");
    assert!(script.contains("data-station") && script.contains("EventSource"));
    let style = exchange(d.http, &get("/page.css")).await;
    assert!(
        style.contains("text/css") && style.contains(".key span"),
        "{style:.300}"
    );
    for text in [&page, &script, &style] {
        assert!(
            !text.contains("http://") && !text.contains("https://"),
            "self-contained"
        );
    }
    // What the page's CSP allows is all it uses: no inline script, style or handler.
    let body = dockd::http::PAGE;
    assert!(body.contains("<script src=\"page.js\"></script>"), "{body}");
    assert!(
        body.contains("<link rel=\"stylesheet\" href=\"page.css\">"),
        "{body}"
    );
    for inline in [
        "<script>",
        "<style",
        "style=",
        "onclick=",
        "onload=",
        "javascript:",
    ] {
        assert!(!body.contains(inline), "{inline:?} in the page");
    }
    let metrics = exchange(d.http, &get("/metrics")).await;
    assert_eq!(status_line(&metrics), "HTTP/1.1 200 OK");
    assert!(metrics.contains("dockd_build_info{version=\""), "{metrics}");
    assert!(
        metrics.contains("dockd_datagrams_total{scanner=\"front\"} 0"),
        "{metrics}"
    );
    assert!(metrics.trim_end().ends_with("# EOF"), "{metrics}");
    let missing = exchange(d.http, &get("/nope")).await;
    assert_eq!(status_line(&missing), "HTTP/1.1 404 Not Found", "{missing}");
    let post = exchange(
        d.http,
        b"POST /metrics HTTP/1.1\r\nhost: localhost\r\ncontent-length: 2\r\nconnection: close\r\n\r\n{}",
    )
    .await;
    assert_eq!(
        status_line(&post),
        "HTTP/1.1 405 Method Not Allowed",
        "{post}"
    );
    // A request head over http.max_header_bytes (16 KiB by default).
    let huge = format!(
        "GET / HTTP/1.1\r\nhost: localhost\r\nx-big: {}\r\n\r\n",
        "a".repeat(40_000)
    );
    let answer = exchange(d.http, huge.as_bytes()).await;
    assert_eq!(
        status_line(&answer),
        "HTTP/1.1 431 Request Header Fields Too Large",
        "{answer:.200}"
    );
    let garbage = exchange(d.http, b"\x16\x03\x01 not http at all\r\n\r\n").await;
    assert!(
        status_line(&garbage).starts_with("HTTP/1.1 400"),
        "{garbage:?}"
    );
    // The API is served, and counts what the HTTP server saw.
    let mut c = Client::connect(d.api).await;
    let s = c.result("status", json!({})).await;
    let h = &s["http"];
    assert_eq!(h["listen"], json!(d.http.to_string()), "{s}");
    assert_eq!(h["requests"], json!(6), "{h}");
    assert_eq!(h["errors"], json!(2), "{h}");
    assert!(h["connection_errors"].as_u64().unwrap() >= 2, "{h}");
    assert_eq!(h["accepted"], json!(8), "{h}");
    d.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn slow_and_surplus_clients_are_cut_off_while_the_api_is_served() {
    let d = start("max_clients = 2\nrequest_timeout_ms = 300").await;
    // A client that sends half a head and waits: disconnected after the timeout.
    let mut slow = TcpStream::connect(d.http).await.unwrap();
    slow.write_all(b"GET / HTTP/1.1\r\nhost:").await.unwrap();
    let started = tokio::time::Instant::now();
    let answer = read_to_close(&mut slow).await;
    assert!(!answer.contains("200 OK"), "{answer}");
    assert!(started.elapsed() < PATIENCE);
    // Two live streams hold both slots, busy: a third connection is answered 503 at once.
    let mut streams = Vec::new();
    for _ in 0..2 {
        let mut s = TcpStream::connect(d.http).await.unwrap();
        s.write_all(b"GET /events HTTP/1.1\r\nhost: localhost\r\n\r\n")
            .await
            .unwrap();
        let mut head = [0u8; 15];
        s.read_exact(&mut head).await.unwrap();
        assert_eq!(&head, b"HTTP/1.1 200 OK");
        streams.push(s);
    }
    let refused = exchange(d.http, &get("/")).await;
    assert!(
        status_line(&refused).starts_with("HTTP/1.1 503"),
        "{refused}"
    );
    assert!(
        refused.contains("x-content-type-options: nosniff"),
        "{refused}"
    );
    let mut c = Client::connect(d.api).await;
    assert_eq!(
        c.result("status", json!({})).await["http"]["refused"],
        json!(1)
    );
    // Their slots are free again once they go.
    drop(streams);
    let deadline = tokio::time::Instant::now() + PATIENCE;
    loop {
        let page = exchange(d.http, &get("/")).await;
        if status_line(&page) == "HTTP/1.1 200 OK" {
            break;
        }
        assert!(tokio::time::Instant::now() < deadline, "{page}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    d.stop().await;
}

/// 16 connections (the default cap) opened and left idle, each reopened as soon as it is
/// closed: a new client still gets its page, every time, because the connection idle longest
/// makes room for it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reopened_idle_sockets_do_not_keep_a_new_client_out() {
    let d = start("").await;
    let stop = CancellationToken::new();
    let hog = {
        let (addr, stop) = (d.http, stop.clone());
        tokio::spawn(async move {
            let mut held: Vec<TcpStream> = Vec::new();
            let mut opened = 0u32;
            while !stop.is_cancelled() && opened < 100_000 {
                // An evicted socket reads 0 bytes (closed): let it go and open another.
                held.retain(|s| {
                    let mut b = [0u8; 64];
                    matches!(s.try_read(&mut b), Err(e) if e.kind() == std::io::ErrorKind::WouldBlock)
                });
                while held.len() < 16 {
                    if let Ok(s) = TcpStream::connect(addr).await {
                        held.push(s);
                        opened += 1;
                    }
                }
                tokio::time::sleep(Duration::from_millis(5)).await;
            }
            opened
        })
    };
    tokio::time::sleep(Duration::from_millis(200)).await;
    for round in 0..10 {
        let page = exchange(d.http, &get("/")).await;
        assert_eq!(
            status_line(&page),
            "HTTP/1.1 200 OK",
            "round {round}: {page:.200}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    stop.cancel();
    let opened = hog.await.unwrap();
    let mut c = Client::connect(d.api).await;
    let h = c.result("status", json!({})).await["http"].clone();
    eprintln!("16 idle sockets reopened ({opened} opened): {h}");
    assert!(h["evicted"].as_u64().unwrap() >= 10, "{h}");
    assert_eq!(h["refused"], json!(0), "{h}");
    d.stop().await;
}

/// A request for another host name (a DNS-rebinding page) gets 421 and no data; every answer
/// carries the CSP and nosniff; `http.allowed_hosts` adds names.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn only_own_host_names_are_answered_and_every_answer_is_locked_down() {
    let d = start("allowed_hosts = [\"agv-17.plant\"]").await;
    let ask = |host: &str, path: &str| {
        format!("GET {path} HTTP/1.1\r\nhost: {host}\r\nconnection: close\r\n\r\n").into_bytes()
    };
    for path in ["/metrics", "/events", "/"] {
        let a = exchange(d.http, &ask("attacker.example", path)).await;
        assert_eq!(status_line(&a), "HTTP/1.1 421 Misdirected Request", "{a}");
        let body = a.split("\r\n\r\n").nth(1).unwrap_or("");
        assert!(
            body.starts_with("this server answers only its own host names"),
            "{a}"
        );
    }
    let port = d.http.port();
    for host in [
        format!("127.0.0.1:{port}"),
        format!("localhost:{port}"),
        "LOCALHOST".to_string(),
        format!("agv-17.plant:{port}"),
        format!("[::1]:{port}"),
    ] {
        let a = exchange(d.http, &ask(&host, "/metrics")).await;
        assert_eq!(status_line(&a), "HTTP/1.1 200 OK", "{host}: {a:.200}");
    }
    let no_host = exchange(d.http, b"GET /metrics HTTP/1.0\r\n\r\n").await;
    assert!(status_line(&no_host).contains("421"), "{no_host}");
    for path in ["/", "/page.js", "/metrics", "/nope"] {
        let a = exchange(d.http, &get(path)).await;
        let head = a.split("\r\n\r\n").next().unwrap().to_ascii_lowercase();
        assert!(
            head.contains(&format!("content-security-policy: {}", dockd::http::CSP)),
            "{path}: {head}"
        );
        assert!(
            head.contains("x-content-type-options: nosniff"),
            "{path}: {head}"
        );
    }
    let mut c = Client::connect(d.api).await;
    let h = c.result("status", json!({})).await["http"].clone();
    assert_eq!(h["misdirected"], json!(4), "{h}");
    d.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_live_stream_sends_frames_with_the_scan_and_stations() {
    let d = start("").await;
    let (_, frames) = both_legs();
    let scans = cycled(frames, 20, 1);
    send_scans(&d.udp, &scans, PACE).await;
    let mut s = TcpStream::connect(d.http).await.unwrap();
    s.write_all(b"GET /events HTTP/1.1\r\nhost: localhost\r\n\r\n")
        .await
        .unwrap();
    let mut buf = Vec::new();
    let mut chunk = vec![0u8; 64 * 1024];
    let deadline = tokio::time::Instant::now() + PATIENCE;
    let frame: Value = loop {
        let n = tokio::time::timeout_at(deadline, s.read(&mut chunk))
            .await
            .expect("a frame within PATIENCE")
            .unwrap();
        assert!(n > 0, "stream closed early");
        buf.extend_from_slice(&chunk[..n]);
        let text = String::from_utf8_lossy(&buf);
        // Chunked transfer: the event's JSON is one line starting with "data: ".
        if let Some(line) = text
            .lines()
            .find(|l| l.starts_with("data: ") && l.ends_with('}'))
        {
            break serde_json::from_str(&line[6..]).expect("a JSON frame");
        }
    };
    assert!(String::from_utf8_lossy(&buf).contains("text/event-stream"));
    assert_eq!(
        frame["status"]["scanners"][0]["name"], "front",
        "{frame:.300}"
    );
    let scan = &frame["scans"][0];
    assert!(
        scan["points"].as_array().unwrap().len() > 400,
        "{scan:.300}"
    );
    assert_eq!(scan["points"].as_array().unwrap().len() % 4, 0);
    assert_eq!(frame["stations"][0]["station"], "AS1", "{frame:.300}");
    let mut c = Client::connect(d.api).await;
    let h = c.result("status", json!({})).await["http"].clone();
    assert_eq!(h["live_clients"], json!(1), "{h}");
    assert!(h["frames"].as_u64().unwrap() >= 1, "{h}");
    drop(s);
    d.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_live_stream_that_stops_reading_is_closed_and_counted() {
    // The stall bound is `request_timeout_ms`; short here so that the test is quick.
    let d = start("request_timeout_ms = 400").await;
    let (_, frames) = both_legs();
    let scans = cycled(frames, 150, 1);
    let udp = d.udp.clone();
    let feeder = tokio::spawn(async move { send_scans(&udp, &scans, PACE).await });
    // A small receive window, never read: the frames (tens of KB each) fill it and the
    // daemon's send buffer within a few periods.
    let socket = tokio::net::TcpSocket::new_v4().unwrap();
    socket.set_recv_buffer_size(4096).unwrap();
    let mut s = socket.connect(d.http).await.unwrap();
    s.write_all(b"GET /events HTTP/1.1\r\nhost: localhost\r\n\r\n")
        .await
        .unwrap();
    let mut c = Client::connect(d.api).await;
    let deadline = tokio::time::Instant::now() + PATIENCE;
    let h = loop {
        let h = c.result("status", json!({})).await["http"].clone();
        if h["stalled"].as_u64().unwrap() >= 1 {
            break h;
        }
        assert!(
            tokio::time::Instant::now() < deadline,
            "the stalled stream is still open after {PATIENCE:?}: {h}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    assert_eq!(h["live_clients"], json!(0), "{h}");
    assert_eq!(h["clients"], json!(0), "{h}");
    // The daemon went on: a new page is served and the scans still come through.
    let answer = exchange(d.http, &get("/metrics")).await;
    assert_eq!(status_line(&answer), "HTTP/1.1 200 OK", "{answer:.200}");
    assert!(
        answer.contains("dockd_http_stalled_connections_total 1"),
        "{answer:.2000}"
    );
    feeder.abort();
    drop(s);
    d.stop().await;
}

/// Opens `/events` and reads its first frame.
async fn first_frame(http: SocketAddr) -> (TcpStream, Value) {
    let mut s = TcpStream::connect(http).await.unwrap();
    s.write_all(b"GET /events HTTP/1.1\r\nhost: localhost\r\n\r\n")
        .await
        .unwrap();
    let mut buf = Vec::new();
    let mut chunk = vec![0u8; 64 * 1024];
    let deadline = tokio::time::Instant::now() + PATIENCE;
    loop {
        let n = tokio::time::timeout_at(deadline, s.read(&mut chunk))
            .await
            .expect("a frame within PATIENCE")
            .unwrap();
        assert!(n > 0, "stream closed early");
        buf.extend_from_slice(&chunk[..n]);
        let text = String::from_utf8_lossy(&buf);
        if let Some(line) = text
            .lines()
            .find(|l| l.starts_with("data: ") && l.ends_with('}'))
        {
            let frame = serde_json::from_str(&line[6..]).expect("a JSON frame");
            return (s, frame);
        }
    }
}

/// Nothing is built while no page is open, so the frame the hub still holds from a page closed
/// earlier is old: a new page's first frame is built after it connected, not that one.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_new_live_stream_starts_with_a_current_frame() {
    let d = start("").await;
    let mut c = Client::connect(d.api).await;
    let (first, old) = first_frame(d.http).await;
    drop(first);
    tokio::time::sleep(Duration::from_secs(1)).await;
    let before = c.result("status", json!({})).await["uptime_s"]
        .as_f64()
        .unwrap();
    let (second, frame) = first_frame(d.http).await;
    let built = frame["status"]["uptime_s"].as_f64().unwrap();
    assert!(
        built >= before,
        "first frame built at {built} s, before the page connected at {before} s (the previous \
         page's first frame was {} at {} s)",
        old["frame"],
        old["status"]["uptime_s"]
    );
    assert!(
        frame["frame"].as_u64() > old["frame"].as_u64(),
        "{:.200}",
        frame
    );
    drop(second);
    d.stop().await;
}
