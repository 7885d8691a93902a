//! Helpers for the daemon's end-to-end tests: run dockd in-process on loopback (every port
//! chosen by the OS), feed it synthesized scans, and talk JSON-RPC to it like a client would.

use std::net::SocketAddr;
use std::path::Path;
use std::time::Duration;

use dockd::{Bound, CancellationToken, Reloader};
use fake_scanner::scene::Scene;
use fake_scanner::synth::{Frame, render};
use serde_json::{Value, json};
use tokio::io::{AsyncBufReadExt, AsyncRead, AsyncWrite, AsyncWriteExt, BufReader};
use tokio::net::{TcpStream, UdpSocket, UnixStream};
use tokio::task::JoinHandle;

/// A shipped fixture (`fixtures/NAME`): its daemon configuration and its capture's datagrams.
pub struct Fixture {
    /// `fixtures/NAME/dockd.toml`, as shipped (not yet on loopback).
    pub config: String,
    /// `fixtures/NAME/capture.pcap`'s datagrams.
    pub datagrams: Vec<fake_scanner::Datagram>,
    /// The fixture's folder (for `truth.jsonl` and the like).
    pub dir: std::path::PathBuf,
}

/// Loads the shipped fixture `name`.
pub fn fixture(name: &str) -> Fixture {
    let dir = dockd_tests::fixture(name);
    let config = std::fs::read_to_string(dir.join("dockd.toml")).expect("fixture config");
    let (datagrams, _) =
        fake_scanner::replay::load_capture(&dir.join("capture.pcap")).expect("fixture capture");
    Fixture {
        config,
        datagrams,
        dir,
    }
}

/// Replays `datagrams` once at their recorded timing (30 ms per scan: an unoptimized pipeline
/// keeps up) to `targets`, as the fake scanner's `replay` does.
pub async fn replay_once(
    datagrams: &[fake_scanner::Datagram],
    targets: fake_scanner::replay::Targets,
) -> fake_scanner::replay::ReplayStats {
    use fake_scanner::replay::{ReplayOptions, Speed, replay};
    let opts = ReplayOptions {
        speed: Speed::Factor(1.0),
        loops: 1,
        targets,
        faults: Default::default(),
        seed: 1,
    };
    replay(datagrams, &opts).await.expect("replay")
}

/// Replay targets that send every datagram to `to`.
pub fn to(to: SocketAddr) -> fake_scanner::replay::Targets {
    fake_scanner::replay::Targets {
        default: Some(to),
        ..Default::default()
    }
}

/// Generous bound on any single wait in these tests (a loaded 2-core CI machine).
pub const PATIENCE: Duration = Duration::from_secs(10);

/// A daemon running in this process.
pub struct Daemon {
    /// The API address.
    pub api: SocketAddr,
    /// Each scanner's UDP address.
    pub udp: Vec<SocketAddr>,
    /// Stops the daemon.
    pub token: CancellationToken,
    /// The daemon's task.
    pub task: JoinHandle<()>,
    /// Reloads stations.
    pub reloader: Reloader,
    /// The API token the daemon created in its (per-test) token file.
    pub secret: String,
    /// The token file's directory, removed at `stop`.
    token_dir: Option<std::path::PathBuf>,
    /// Stops the daemon when a test panics before `stop`: otherwise its pipeline thread keeps
    /// the test's runtime from shutting down, and the failing test hangs instead of failing.
    _stop_on_drop: tokio_util::sync::DropGuard,
}

impl Daemon {
    /// Stops the daemon and waits until it is gone; returns how long that took.
    pub async fn stop(self) -> Duration {
        let t = std::time::Instant::now();
        self.token.cancel();
        tokio::time::timeout(PATIENCE, self.task)
            .await
            .expect("daemon did not stop")
            .expect("daemon task panicked");
        let took = t.elapsed();
        if let Some(dir) = &self.token_dir {
            let _ = std::fs::remove_dir_all(dir);
        }
        took
    }
}

/// The configuration text with every listen address moved to `127.0.0.1:0`.
pub fn loopback(config: &str) -> String {
    config
        .lines()
        .map(|l| {
            let t = l.trim_start();
            if t.starts_with("listen") {
                "listen = \"127.0.0.1:0\"".to_string()
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// [`loopback`] with a `[scanner.cola2]` table for the first scanner (the one mounted at
/// x = 0.40) that arms the device at `peer` from 127.0.0.1; `keys` are the table's further
/// `key = value` lines.
pub fn with_cola2(config: &str, peer: impl std::fmt::Display, keys: &str) -> String {
    loopback(config).replacen(
        "mount = { x = 0.40, y = 0.0, yaw_deg = 0.0 }",
        &format!(
            "mount = {{ x = 0.40, y = 0.0, yaw_deg = 0.0 }}\n\n[scanner.cola2]\naddress = \"{peer}\"\n\
             host = \"127.0.0.1\"\n{keys}"
        ),
        1,
    )
}

/// Starts dockd on `config` (TOML text).
pub async fn start(config: &str) -> Daemon {
    let mut config = dock_config::parse(config, "test config").expect("test config is valid");
    if config.api.token_file.is_none() {
        config.api.token_file = Some(temp_token_file());
    }
    let token_dir = config
        .api
        .token_file
        .as_ref()
        .and_then(|f| f.parent())
        .filter(|d| d.starts_with(std::env::temp_dir()))
        .map(|d| d.to_path_buf());
    let bound = Bound::bind(config).await.expect("bind");
    let secret = std::fs::read_to_string(bound.token_file())
        .expect("the daemon created its token file")
        .trim()
        .to_string();
    let api = bound.api_addr();
    let udp = bound.scanner_addrs();
    let reloader = bound.reloader();
    let token = CancellationToken::new();
    let task = tokio::spawn(bound.run(token.clone()));
    Daemon {
        api,
        udp,
        _stop_on_drop: token.clone().drop_guard(),
        token,
        task,
        reloader,
        secret,
        token_dir,
    }
}

/// A token file path of its own for each daemon a test starts (the file does not exist yet, so
/// the daemon creates it).
pub fn temp_token_file() -> std::path::PathBuf {
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!("dockd-e2e-{}-{n}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir.join("token")
}

/// A scene from `fixtures/scenes/`.
pub fn scene(name: &str) -> Scene {
    let path = dockd_tests::fixture(&format!("scenes/{name}"));
    Scene::load(Path::new(&path)).expect("scene loads")
}

/// `n` rendered frames of `scene` with its own seed.
pub fn frames(scene: &Scene, n: usize) -> Vec<Frame> {
    render(scene, scene.seed, n).collect()
}

/// Frames of `fixtures/scenes/both-legs.toml` (a vehicle standing still in front of AS1),
/// rendered once per test process: ray-casting is slow in an unoptimized build.
pub fn both_legs() -> &'static (Scene, Vec<Frame>) {
    static FRAMES: std::sync::OnceLock<(Scene, Vec<Frame>)> = std::sync::OnceLock::new();
    FRAMES.get_or_init(|| {
        let sc = scene("both-legs.toml");
        let fr = frames(&sc, 8);
        (sc, fr)
    })
}

/// Byte range of the identification in the datagram header (sick-protocol.md §1).
const IDENTIFICATION: std::ops::Range<usize> = 12..16;

/// The datagrams of `frames[k % len]` for scans k = 0..n, each scan with a fresh
/// identification (`first + k`), so that a few rendered scans stand for any number of them.
pub fn cycled(frames: &[Frame], n: usize, first: u32) -> Vec<(usize, Vec<Vec<u8>>)> {
    (0..n)
        .map(|k| {
            let f = &frames[k % frames.len()];
            let id = first.wrapping_add(k as u32).to_le_bytes();
            let ds = f
                .datagrams
                .iter()
                .map(|d| {
                    let mut p = d.payload.clone();
                    p[IDENTIFICATION].copy_from_slice(&id);
                    p
                })
                .collect();
            (f.scanner, ds)
        })
        .collect()
}

/// The one address and port every [`send_scans`] sends from, as a device does: the intake locks
/// onto its scanner's sender (address and port) and refuses others until it falls silent.
fn device_socket() -> UdpSocket {
    static SOCKET: std::sync::OnceLock<std::net::UdpSocket> = std::sync::OnceLock::new();
    let s = SOCKET.get_or_init(|| {
        let s = std::net::UdpSocket::bind("127.0.0.1:0").expect("udp bind");
        s.set_nonblocking(true).expect("non-blocking");
        s
    });
    UdpSocket::from_std(s.try_clone().expect("udp clone")).expect("udp socket in this runtime")
}

/// Sends scans (scanner index, datagrams) one every `period`, always from the same sender.
pub async fn send_scans(udp: &[SocketAddr], scans: &[(usize, Vec<Vec<u8>>)], period: Duration) {
    let sock = device_socket();
    let mut tick = tokio::time::interval(period);
    for (scanner, ds) in scans {
        tick.tick().await;
        for d in ds {
            sock.send_to(d, udp[*scanner]).await.expect("udp send");
        }
    }
}

/// A scan period an unoptimized build's pipeline keeps up with on a loaded 2-core machine
/// (it needs about 25 ms per microScan3 scan; the device's own period is 30 ms).
pub const PACE: Duration = Duration::from_millis(40);

/// A JSON-RPC client, over TCP or the daemon's Unix socket.
pub struct Client {
    reader: BufReader<Box<dyn AsyncRead + Unpin + Send>>,
    writer: Box<dyn AsyncWrite + Unpin + Send>,
    next_id: u64,
}

impl Client {
    /// Connects.
    pub async fn connect(addr: SocketAddr) -> Client {
        Client::from_stream(TcpStream::connect(addr).await.expect("connect"))
    }

    /// Connects to the daemon's Unix socket (`[api] socket`).
    pub async fn connect_unix(path: &Path) -> Client {
        let (r, w) = UnixStream::connect(path)
            .await
            .expect("connect to the socket")
            .into_split();
        Client::from_halves(Box::new(r), Box::new(w))
    }

    /// Wraps a connected socket.
    pub fn from_stream(s: TcpStream) -> Client {
        let (r, w) = s.into_split();
        Client::from_halves(Box::new(r), Box::new(w))
    }

    fn from_halves(
        r: Box<dyn AsyncRead + Unpin + Send>,
        w: Box<dyn AsyncWrite + Unpin + Send>,
    ) -> Client {
        Client {
            reader: BufReader::new(r),
            writer: w,
            next_id: 1,
        }
    }

    /// Sends raw bytes.
    pub async fn send_raw(&mut self, bytes: &[u8]) {
        self.writer.write_all(bytes).await.expect("write");
    }

    /// The next line from the daemon, parsed.
    pub async fn line(&mut self) -> Value {
        let mut s = String::new();
        let n = tokio::time::timeout(PATIENCE, self.reader.read_line(&mut s))
            .await
            .expect("daemon answered in time")
            .expect("read");
        assert!(n > 0, "daemon closed the connection");
        serde_json::from_str(&s).unwrap_or_else(|e| panic!("not JSON ({e}): {s:?}"))
    }

    /// The next response (skipping notifications).
    pub async fn response(&mut self) -> Value {
        loop {
            let v = self.line().await;
            if v.get("method").is_none() {
                return v;
            }
        }
    }

    /// Calls `method` and returns the whole response object.
    pub async fn call(&mut self, method: &str, params: Value) -> Value {
        let id = self.next_id;
        self.next_id += 1;
        let line = dock_api::rpc::request_line(id, method, Some(&params)).unwrap();
        self.send_raw(&line).await;
        let v = self.response().await;
        assert_eq!(v["id"], json!(id), "answer to the right request: {v}");
        v
    }

    /// Authenticates the connection for the control methods (`reset`).
    pub async fn auth(&mut self, secret: &str) {
        let r = self.result("auth", json!({"token": secret})).await;
        assert_eq!(r, json!({"authenticated": true}));
    }

    /// Calls `method` and returns its result, failing on an error.
    pub async fn result(&mut self, method: &str, params: Value) -> Value {
        let v = self.call(method, params).await;
        assert!(v.get("error").is_none(), "{method} failed: {v}");
        v["result"].clone()
    }
}

/// Waits until the first scanner has processed `scans` scans (detected or dropped); returns
/// that `status`.
pub async fn wait_processed(c: &mut Client, scans: u64) -> Value {
    wait_status(c, "all scans processed", |s| {
        let f = &s["scanners"][0];
        f["detections"]
            .as_u64()
            .zip(f["dropped"].as_u64())
            .map(|(a, b)| a + b)
            == Some(scans)
    })
    .await
}

/// The code of a JSON-RPC error answer; panics when `v` is not one.
pub fn code(v: &Value) -> i64 {
    v["error"]["code"]
        .as_i64()
        .unwrap_or_else(|| panic!("not an error: {v}"))
}

/// Reads a subscriber that fell behind until its `lost` notification, checking that it counts
/// at least one loss; false when none came in 10 000 lines.
pub async fn read_until_lost(c: &mut Client) -> bool {
    for _ in 0..10_000 {
        let v = c.line().await;
        if v["method"] == "lost" {
            assert!(v["params"]["lost"].as_u64().unwrap() > 0, "{v}");
            return true;
        }
    }
    false
}

/// Waits until `status` shows `pred` true (polling), or panics with the last status.
pub async fn wait_status(c: &mut Client, what: &str, pred: impl Fn(&Value) -> bool) -> Value {
    let deadline = tokio::time::Instant::now() + PATIENCE;
    loop {
        let s = c.result("status", json!({})).await;
        if pred(&s) {
            return s;
        }
        assert!(
            tokio::time::Instant::now() < deadline,
            "timed out waiting for {what}: {s}"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// Tolerances from the scene's noise model (fixtures/scenes/both-legs.toml, default `Noise`):
/// one range reading has σ(r) = 2.5 mm + 0.5 mm/m · r, about 3.5 mm at the 2 m the legs are
/// seen from, and retro-reflective tape reads 3 mm long (a bias the detector cannot know). A
/// fit over hundreds of beams averages the noise far below σ, so one σ-sized allowance for
/// noise plus the tape bias, times three, bounds the station position; the yaw follows from
/// that error at both legs 1.2 m apart, and the docking pose (0.55 m from the station origin)
/// adds its lever arm.
pub fn tolerances(scene: &fake_scanner::scene::Scene) -> (f64, f64) {
    let pos = 3.0 * (scene.noise.sigma(2.0) + scene.noise.tape_bias);
    let yaw = 2.0 * pos / 1.2;
    (pos + 0.55 * yaw, yaw)
}

/// Every station in the `scan` notifications received so far, checked against both-legs'
/// truth (`what` names the failure); returns how many were checked, reading until the
/// stream has been quiet for 300 ms.
pub async fn check_stations(what: &str, watcher: &mut Client) -> usize {
    let (sc, fr) = both_legs();
    let truth = &fr[0].truth.stations[0];
    let (pos_tol, yaw_tol) = tolerances(sc);
    let mut checked = 0;
    while let Ok(v) = tokio::time::timeout(Duration::from_millis(300), watcher.line()).await {
        if v["method"] != "scan" {
            continue;
        }
        for st in v["params"]["stations"].as_array().unwrap() {
            let p = &st["pose"];
            let dx = p["x"].as_f64().unwrap() - truth.pose.x;
            let dy = p["y"].as_f64().unwrap() - truth.pose.y;
            let dyaw = p["yaw"].as_f64().unwrap() - truth.pose.yaw;
            assert!(
                dx.abs() < pos_tol && dy.abs() < pos_tol && dyaw.abs() < yaw_tol,
                "{what}: {st}"
            );
            checked += 1;
        }
    }
    checked
}
