//! The real binary under signals and systemd: SIGTERM during traffic exits 0 within a second,
//! SIGHUP reloads (a bad file is rejected, clients stay), READY / WATCHDOG / STOPPING reach
//! `NOTIFY_SOCKET`, and a bad file fails at start with a message naming the key.

mod loopback;

use std::io::{BufRead, BufReader, Write};
use std::net::{SocketAddr, TcpStream, UdpSocket};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, mpsc};
use std::time::{Duration, Instant};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// config/dockd.toml with every listen address on 127.0.0.1:0 and the API token in a temp
/// directory of its own, written to a temp file.
fn config_file(tag: &str, edit: impl Fn(String) -> String) -> PathBuf {
    let text = std::fs::read_to_string(root().join("config/dockd.toml")).unwrap();
    let token =
        std::env::temp_dir().join(format!("dockd-{tag}-{}-token/token", std::process::id()));
    let text = loopback::loopback(&text).replacen(
        "[api]\n",
        &format!("[api]\ntoken_file = {:?}\n", token.display().to_string()),
        1,
    );
    let path = std::env::temp_dir().join(format!("dockd-{tag}-{}.toml", std::process::id()));
    std::fs::write(&path, edit(text)).unwrap();
    path
}

/// Pulls `key=value` out of a log line.
fn field(line: &str, key: &str) -> Option<String> {
    let at = line.find(&format!("{key}="))? + key.len() + 1;
    Some(line[at..].split_whitespace().next()?.to_string())
}

#[test]
fn sigterm_during_traffic_exits_zero_within_a_second() {
    let path = config_file("sigterm", |t| t);
    let (mut child, api, udp) = spawn_dockd(&path);
    // Traffic: the shipped capture's datagrams in a loop, and a subscribed API client.
    let stop = Arc::new(AtomicBool::new(false));
    let sender = stream_capture(udp, stop.clone());
    let mut client = TcpStream::connect(api).unwrap();
    client
        .write_all(b"{\"jsonrpc\":\"2.0\",\"method\":\"subscribe\",\"params\":{\"topics\":[\"scans\",\"status\"]},\"id\":1}\n")
        .unwrap();
    let mut lines = BufReader::new(client.try_clone().unwrap());
    let mut first = String::new();
    lines.read_line(&mut first).unwrap();
    assert!(first.contains("subscribed"), "{first}");
    std::thread::sleep(Duration::from_millis(300));

    let (status, took) = terminate(&mut child);
    stop.store(true, Ordering::Relaxed);
    assert!(sender.join().unwrap() > 0);
    assert!(status.success(), "exit status {status:?}");
    assert!(took < Duration::from_secs(1), "exit took {took:?}");
    std::fs::remove_file(&path).ok();
}

/// Starts the binary on `path`; returns it and its API and UDP addresses from the log.
fn spawn_dockd(path: &PathBuf) -> (std::process::Child, SocketAddr, SocketAddr) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_dockd"))
        .arg("--config")
        .arg(path)
        .env("RUST_LOG", "info")
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .expect("dockd starts");
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            if line.contains("dockd running") {
                let _ = tx.send(line.clone());
            }
        }
    });
    let line = rx
        .recv_timeout(Duration::from_secs(20))
        .expect("dockd reports running");
    let api = field(&line, "api").unwrap().parse().unwrap();
    let udp = field(&line, "udp").unwrap().parse().unwrap();
    (child, api, udp)
}

/// Sends `SIGTERM` and returns the exit status and how long the exit took (at most 5 s).
fn terminate(child: &mut std::process::Child) -> (std::process::ExitStatus, Duration) {
    let t = Instant::now();
    let kill = Command::new("kill")
        .arg("-TERM")
        .arg(child.id().to_string())
        .status()
        .unwrap();
    assert!(kill.success());
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return (s, t.elapsed());
        }
        assert!(t.elapsed() < Duration::from_secs(5), "dockd did not exit");
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// A thread that sends the shipped capture's datagrams to `udp` in a loop until `stop`.
fn stream_capture(udp: SocketAddr, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<u64> {
    let mut reader =
        capture::CaptureReader::open(root().join("fixtures/both-legs/capture.pcap")).unwrap();
    let mut payloads = Vec::new();
    while let Some(d) = reader.next_datagram() {
        payloads.push(d.unwrap().payload);
    }
    std::thread::spawn(move || {
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        let mut sent = 0u64;
        // Bounded: at most a minute even if the test never says stop.
        let t = Instant::now();
        while !stop.load(Ordering::Relaxed) && t.elapsed() < Duration::from_secs(60) {
            for p in &payloads {
                let _ = sock.send_to(p, udp);
                sent += 1;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        sent
    })
}

/// The must-hold: a subscriber that never reads, with a small receive buffer, while
/// scans stream, used to hold the exit for up to the 5 s write timeout; a `verify` waiting on
/// another connection gets -32004 before its connection closes.
#[test]
fn sigterm_with_a_subscriber_that_never_reads_exits_zero_within_a_second() {
    let path = config_file("sigterm-stuck", |t| t);
    let (mut child, api, udp) = spawn_dockd(&path);
    let stop = Arc::new(AtomicBool::new(false));
    let sender = stream_capture(udp, stop.clone());

    let mut stuck = small_rcvbuf_client(api);
    stuck
        .write_all(b"{\"jsonrpc\":\"2.0\",\"method\":\"subscribe\",\"params\":{\"topics\":[\"scans\",\"stations\",\"status\"]},\"id\":1}\n")
        .unwrap();
    // A verify that cannot finish before the SIGTERM (an unknown station would fail at once,
    // so ask AS1 for more scans than a second brings).
    let mut waiting = TcpStream::connect(api).unwrap();
    waiting
        .write_all(b"{\"jsonrpc\":\"2.0\",\"method\":\"verify\",\"params\":{\"station\":\"AS1\",\"scans\":1000,\"timeout_ms\":60000},\"id\":7}\n")
        .unwrap();
    // Long enough for the stuck client's buffers (daemon send and client receive) to fill:
    // a few hundred scans' lines of ~1 KB at 33 Hz.
    std::thread::sleep(Duration::from_millis(1500));

    let (status, took) = terminate(&mut child);
    stop.store(true, Ordering::Relaxed);
    assert!(sender.join().unwrap() > 0);
    assert!(status.success(), "exit status {status:?}");
    assert!(took < Duration::from_secs(1), "exit took {took:?}");
    waiting
        .set_read_timeout(Some(Duration::from_secs(2)))
        .unwrap();
    let mut answer = String::new();
    BufReader::new(&waiting).read_line(&mut answer).unwrap();
    let v: serde_json::Value = serde_json::from_str(&answer).unwrap();
    assert_eq!(v["error"]["code"], serde_json::json!(-32004), "{v}");
    assert_eq!(v["id"], serde_json::json!(7), "{v}");
    drop(stuck);
    std::fs::remove_file(&path).ok();
}

/// A client socket with a 4 KiB receive buffer (set before connecting, so that the window it
/// offers stays small) that the test never reads from.
fn small_rcvbuf_client(api: SocketAddr) -> TcpStream {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let s = tokio::net::TcpSocket::new_v4().unwrap();
        s.set_recv_buffer_size(4096).unwrap();
        let std = s.connect(api).await.unwrap().into_std().unwrap();
        std.set_nonblocking(false).unwrap();
        std
    })
}

#[test]
fn a_bad_file_fails_at_start_naming_the_key() {
    let path = config_file("bad", |t| {
        t.replace("filter_window = 5", "filter_windw = 5")
    });
    let out = Command::new(env!("CARGO_BIN_EXE_dockd"))
        .arg("--config")
        .arg(&path)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("filter_windw"), "{err}");
    std::fs::remove_file(&path).ok();
}

#[test]
fn systemd_gets_ready_watchdog_kicks_and_stopping() {
    use std::os::unix::net::UnixDatagram;
    let dir = std::env::temp_dir().join(format!("dockd-notify-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let sock_path = dir.join("notify.sock");
    let _ = std::fs::remove_file(&sock_path);
    let sock = UnixDatagram::bind(&sock_path).unwrap();
    sock.set_read_timeout(Some(Duration::from_secs(20)))
        .unwrap();
    let path = config_file("notify", |t| t);
    let mut child = Command::new(env!("CARGO_BIN_EXE_dockd"))
        .arg("--config")
        .arg(&path)
        .env("NOTIFY_SOCKET", &sock_path)
        // A 400 ms watchdog: dockd must kick it every 200 ms while its pipeline is healthy.
        .env("WATCHDOG_USEC", "400000")
        .env_remove("WATCHDOG_PID")
        .stderr(Stdio::null())
        .stdout(Stdio::null())
        .spawn()
        .expect("dockd starts");
    let mut buf = [0u8; 4096];
    let mut recv = || {
        let n = sock.recv(&mut buf).expect("a notification in time");
        String::from_utf8_lossy(&buf[..n]).to_string()
    };
    let first = recv();
    assert!(first.contains("READY=1"), "{first:?}");
    let mut kicks = 0;
    let t = Instant::now();
    while kicks < 3 {
        if recv().contains("WATCHDOG=1") {
            kicks += 1;
        }
        assert!(
            t.elapsed() < Duration::from_secs(10),
            "watchdog kicked too rarely"
        );
    }
    let kill = Command::new("kill")
        .arg("-TERM")
        .arg(child.id().to_string())
        .status()
        .unwrap();
    assert!(kill.success());
    let mut stopping = false;
    for _ in 0..20 {
        if recv().contains("STOPPING=1") {
            stopping = true;
            break;
        }
    }
    assert!(stopping, "STOPPING=1 sent at SIGTERM");
    assert!(child.wait().unwrap().success());
    std::fs::remove_dir_all(&dir).ok();
    std::fs::remove_file(&path).ok();
}

/// Asks the daemon for its status over the API.
fn status(api: SocketAddr) -> serde_json::Value {
    let mut s = TcpStream::connect(api).unwrap();
    s.write_all(b"{\"jsonrpc\":\"2.0\",\"method\":\"status\",\"id\":1}\n")
        .unwrap();
    let mut line = String::new();
    BufReader::new(s).read_line(&mut line).unwrap();
    serde_json::from_str::<serde_json::Value>(&line).unwrap()["result"].clone()
}

#[test]
fn sighup_reloads_stations_and_rejects_a_bad_file_keeping_clients() {
    let path = config_file("sighup", |t| t);
    let good = std::fs::read_to_string(&path).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_dockd"))
        .arg("--config")
        .arg(&path)
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .expect("dockd starts");
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let wait_for = |what: &str| loop {
        let line = rx.recv_timeout(Duration::from_secs(20)).expect(what);
        if line.contains(what) {
            return line;
        }
    };
    let api: SocketAddr = field(&wait_for("dockd running"), "api")
        .unwrap()
        .parse()
        .unwrap();
    // A client that stays connected across both reloads.
    let kept = TcpStream::connect(api).unwrap();
    let hup = || {
        let s = Command::new("kill")
            .arg("-HUP")
            .arg(child.id().to_string())
            .status()
            .unwrap();
        assert!(s.success());
    };

    std::fs::write(&path, good.replace("[codes]", "[codez]")).unwrap();
    hup();
    let line = wait_for("reload rejected");
    assert!(line.contains("codez"), "the log names the bad key: {line}");
    let s = status(api);
    assert_eq!(
        s["stations"],
        serde_json::json!(["AS1"]),
        "old stations kept: {s}"
    );
    assert_eq!(s["api"]["reload_failures"], serde_json::json!(1));

    std::fs::write(&path, good.replace("name = \"AS1\"", "name = \"AS2\"")).unwrap();
    hup();
    wait_for("stations reloaded");
    let s = status(api);
    assert_eq!(s["stations"], serde_json::json!(["AS2"]), "{s}");
    assert_eq!(
        s["api"]["clients"],
        serde_json::json!(2),
        "the first client is still there"
    );
    drop(kept);
    let _ = Command::new("kill")
        .arg("-TERM")
        .arg(child.id().to_string())
        .status();
    assert!(child.wait().unwrap().success());
    std::fs::remove_file(&path).ok();
}
