//! The MQTT bridge against a real broker (mosquitto) on loopback, with real `dockd` processes
//! fed the both-legs capture by fake-scanner's replay: two vehicles publish, their station
//! messages are their APIs' entries, SIGKILL fires the last will, a broker restart neither
//! stalls the pipeline nor loses the retained topics, and bad broker settings are reported in
//! `status` and the log while the API keeps answering. Every wait is bounded.

mod broker;
mod loopback;

use std::io::{BufRead, BufReader, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use broker::{Broker, free_port, require_mosquitto};
use fake_scanner::replay::{ReplayOptions, Speed, Targets, load_capture, replay_blocking};
use rumqttc::{Client, Event, MqttOptions, Packet, QoS};
use serde_json::{Value, json};

/// Bound on a single wait (a loaded 2-core machine).
const PATIENCE: Duration = Duration::from_secs(10);

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A `dockd` process and what it logs.
struct Vehicle {
    child: Child,
    api: SocketAddr,
    udp: SocketAddr,
    log: Arc<Mutex<Vec<String>>>,
}

impl Vehicle {
    /// Starts `dockd` on the both-legs configuration with an `[mqtt]` table of `mqtt` lines.
    fn start(tag: &str, mqtt: &str) -> Vehicle {
        let text = std::fs::read_to_string(root().join("fixtures/both-legs/dockd.toml")).unwrap();
        // The feeders replay the capture from a fresh socket each round, as a scanner that
        // restarts would: the shortest source release lets each new round's sender take over.
        let text = loopback::loopback(&text).replacen(
            "[[scanner]]",
            "[[scanner]]\nsource_release_ms = 100",
            1,
        );
        let text = format!("{text}\n\n[mqtt]\n{mqtt}\n");
        let path =
            std::env::temp_dir().join(format!("dockd-mqtt-{tag}-{}.toml", std::process::id()));
        std::fs::write(&path, text).unwrap();
        let mut child = Command::new(env!("CARGO_BIN_EXE_dockd"))
            .arg("--config")
            .arg(&path)
            .env("RUST_LOG", "info")
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("dockd starts");
        let stderr = child.stderr.take().unwrap();
        let log = Arc::new(Mutex::new(Vec::new()));
        let (tx, rx) = mpsc::channel();
        let sink = log.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                if line.contains("dockd running") {
                    let _ = tx.send(line.clone());
                }
                sink.lock().unwrap().push(line);
            }
        });
        let line = rx.recv_timeout(PATIENCE).expect("dockd running");
        let field = |k: &str| -> SocketAddr {
            let at = line.find(&format!("{k}=")).unwrap() + k.len() + 1;
            line[at..]
                .split([' ', ','])
                .next()
                .unwrap()
                .parse()
                .unwrap()
        };
        Vehicle {
            api: field("api"),
            udp: field("udp"),
            child,
            log,
        }
    }

    /// One JSON-RPC call; the `result` (panics on an error reply).
    fn call(&self, method: &str, params: Value) -> Value {
        let mut s = TcpStream::connect(self.api).unwrap();
        s.set_read_timeout(Some(PATIENCE)).unwrap();
        let req = json!({"jsonrpc": "2.0", "method": method, "params": params, "id": 1});
        s.write_all(format!("{req}\n").as_bytes()).unwrap();
        let mut line = String::new();
        BufReader::new(s).read_line(&mut line).unwrap();
        let v: Value = serde_json::from_str(&line).unwrap();
        assert!(v.get("error").is_none(), "{method}: {v}");
        v["result"].clone()
    }

    fn status(&self) -> Value {
        self.call("status", json!({}))
    }

    /// Polls `status` until `pred` holds; panics with the last status after [`PATIENCE`].
    fn wait_status(&self, what: &str, pred: impl Fn(&Value) -> bool) -> Value {
        let deadline = Instant::now() + PATIENCE;
        loop {
            let s = self.status();
            if pred(&s) {
                return s;
            }
            assert!(Instant::now() < deadline, "{what}: {s}");
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    fn logged(&self, piece: &str) -> bool {
        self.log.lock().unwrap().iter().any(|l| l.contains(piece))
    }
}

impl Drop for Vehicle {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Sends the both-legs capture (20 scans at 33 Hz) to `to`, `loops` times, on a thread.
fn feed(to: SocketAddr, loops: u32) -> std::thread::JoinHandle<()> {
    let (datagrams, _) = load_capture(&root().join("fixtures/both-legs/capture.pcap")).unwrap();
    std::thread::spawn(move || {
        let opts = ReplayOptions {
            speed: Speed::Factor(1.0),
            loops,
            targets: Targets {
                default: Some(to),
                ..Default::default()
            },
            faults: Default::default(),
            seed: 0,
        };
        replay_blocking(&datagrams, &opts).unwrap();
    })
}

/// Feeds the capture over and over until the flag is cleared (at most a minute).
fn feed_until(to: SocketAddr, run: Arc<AtomicBool>) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let deadline = Instant::now() + Duration::from_secs(60);
        while run.load(Ordering::Relaxed) && Instant::now() < deadline {
            feed(to, 1).join().unwrap();
        }
    })
}

/// One received message.
#[derive(Clone, Debug)]
struct Msg {
    topic: String,
    payload: Vec<u8>,
    retain: bool,
    /// When the watcher received it, Unix seconds.
    received: f64,
}

impl Msg {
    fn json(&self) -> Value {
        serde_json::from_slice(&self.payload).unwrap()
    }
}

/// A subscriber to `dockd/#`: messages arrive on a channel from its own thread.
struct Watcher {
    rx: mpsc::Receiver<Msg>,
    _client: Client,
}

impl Watcher {
    fn new(broker: &Broker, id: &str) -> Watcher {
        Watcher::with_keep_alive(broker, id, Duration::from_secs(5))
    }

    fn with_keep_alive(broker: &Broker, id: &str, keep_alive: Duration) -> Watcher {
        let mut o = MqttOptions::new(id, "127.0.0.1", broker.port);
        o.set_keep_alive(keep_alive);
        let (client, mut connection) = Client::new(o, 64);
        client.subscribe("dockd/#", QoS::AtLeastOnce).unwrap();
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for n in connection.iter().take(1_000_000) {
                match n {
                    Ok(Event::Incoming(Packet::Publish(p))) => {
                        let m = Msg {
                            topic: p.topic.clone(),
                            payload: p.payload.to_vec(),
                            retain: p.retain,
                            received: unix_now(),
                        };
                        if tx.send(m).is_err() {
                            return;
                        }
                    }
                    Ok(_) => {}
                    Err(rumqttc::ConnectionError::RequestsDone) => return,
                    Err(_) => std::thread::sleep(Duration::from_millis(100)),
                }
            }
        });
        Watcher {
            rx,
            _client: client,
        }
    }

    /// The first message (from now) that `pred` accepts, within `within`.
    fn wait(&self, within: Duration, what: &str, pred: impl Fn(&Msg) -> bool) -> Msg {
        let deadline = Instant::now() + within;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.rx.recv_timeout(left) {
                Ok(m) if pred(&m) => return m,
                Ok(_) => {}
                Err(_) => panic!("no {what} within {within:?}"),
            }
        }
    }

    /// Everything received so far.
    fn drain(&self) -> Vec<(Instant, Msg)> {
        let mut out = Vec::new();
        while let Ok(m) = self.rx.try_recv() {
            out.push((Instant::now(), m));
        }
        out
    }
}

fn mqtt_lines(broker: &Broker, vehicle: &str) -> String {
    format!(
        "broker = \"{}\"\nvehicle = \"{vehicle}\"\nkeep_alive_s = 1\nrate_hz = 10",
        broker.addr()
    )
}

fn connected(s: &Value) -> bool {
    s["mqtt"]["connected"] == json!(true)
}

/// A station entry without its age and `host_time` (which differ between any two reads).
fn ageless(mut v: Value) -> Value {
    v.as_object_mut().unwrap().remove("age_ms");
    v.as_object_mut().unwrap().remove("host_time");
    v
}

fn unix_now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_secs_f64()
}

#[test]
fn two_vehicles_publish_what_their_apis_answer_and_sigkill_fires_the_last_will() {
    let Some(bin) = require_mosquitto("two_vehicles") else {
        return;
    };
    let broker = Broker::start(&bin, "two", "");
    // Sees each vehicle's `online` reach the broker: `connected` is set at the CONNACK, and the
    // retained `online` is published just after it, so a subscriber that came right after
    // `connected` could get it live (retain flag clear) rather than as the retained message.
    let first = Watcher::new(&broker, "first");
    // agv-a with a long keep-alive: its `online = false` at the end can only be its own goodbye.
    let a = Vehicle::start(
        "agv-a",
        &mqtt_lines(&broker, "agv-a").replace("keep_alive_s = 1", "keep_alive_s = 60"),
    );
    let mut b = Vehicle::start("agv-b", &mqtt_lines(&broker, "agv-b"));
    a.wait_status("agv-a connected", connected);
    b.wait_status("agv-b connected", connected);
    for v in ["agv-a", "agv-b"] {
        let m = first.wait(PATIENCE, "online", |m| {
            m.topic == format!("dockd/{v}/online")
        });
        assert_eq!(m.payload, b"true");
    }

    // A subscriber that comes later gets `online` retained, `true`, for both.
    let late = Watcher::new(&broker, "late");
    for v in ["agv-a", "agv-b"] {
        let m = late.wait(PATIENCE, "retained online", |m| {
            m.topic == format!("dockd/{v}/online")
        });
        assert!(m.retain, "{m:?}");
        assert_eq!(m.payload, b"true");
    }

    // Both see AS1; each one's last station message is its API's entry, number for number.
    let w = Watcher::new(&broker, "watcher");
    let started = Instant::now();
    let (fa, fb) = (feed(a.udp, 1), feed(b.udp, 1));
    fa.join().unwrap();
    fb.join().unwrap();
    let fed_for = started.elapsed();
    std::thread::sleep(Duration::from_millis(600));
    let got = w.drain();
    for v in [&a, &b] {
        let name = if std::ptr::eq(v, &a) {
            "agv-a"
        } else {
            "agv-b"
        };
        let topic = format!("dockd/{name}/stations/AS1");
        let msgs: Vec<&Msg> = got
            .iter()
            .map(|(_, m)| m)
            .filter(|m| m.topic == topic)
            .collect();
        assert!(!msgs.is_empty(), "no {topic} among {} messages", got.len());
        // At most rate_hz (10) a second over the time scans came, plus the first and last.
        let bound = (fed_for.as_secs_f64() * 10.0).ceil() as usize + 2;
        assert!(
            msgs.len() <= bound,
            "{} messages on {topic} in {fed_for:?}",
            msgs.len()
        );
        assert!(
            msgs.iter().all(|m| !m.retain),
            "station messages are not retained"
        );
        let api = v.call("stations", json!({"station": "AS1"}))["stations"][0].clone();
        let last = msgs.last().unwrap().json();
        assert_eq!(ageless(last), ageless(api.clone()), "{topic}");
        assert!(api["correction"]["dx"].as_f64().unwrap() > 1.0, "{api}");
    }
    // The fleet watcher's view of the same messages: both vehicles online, streaming, AS1 as
    // their APIs say.
    let mut fleet = dock_fleet::Fleet::default();
    for (_, m) in &got {
        fleet
            .on_message(&m.topic, &m.payload, Duration::ZERO)
            .unwrap();
    }
    let view = fleet.view(Duration::ZERO);
    assert_eq!(view.refused, 0);
    let names: Vec<&str> = view.vehicles.iter().map(|v| v.vehicle.as_str()).collect();
    assert_eq!(names, ["agv-a", "agv-b"]);
    for (vv, v) in view.vehicles.iter().zip([&a, &b]) {
        assert_eq!(vv.online, Some(true), "{vv:?}");
        assert_eq!(vv.scanners[0].name, "front");
        let api = v.call("stations", json!({"station": "AS1"}))["stations"][0].clone();
        let seen = serde_json::to_value(&vv.stations[0].entry).unwrap();
        assert_eq!(ageless(seen), ageless(api));
    }

    // A `verify` on the API is published on verify/AS1, the same result.
    let feeding = feed(a.udp, 1);
    let result = a.call(
        "verify",
        json!({"station": "AS1", "scans": 5, "timeout_ms": 5000}),
    );
    let m = w.wait(PATIENCE, "verify result", |m| {
        m.topic == "dockd/agv-a/verify/AS1"
    });
    let mut published = m.json();
    assert!(published["host_time"].as_f64().unwrap() <= unix_now());
    published.as_object_mut().unwrap().remove("host_time");
    assert_eq!(published, result);
    feeding.join().unwrap();

    // SIGKILL (no goodbye): the broker publishes agv-b's last will, retained `false`.
    let killed = Instant::now();
    b.child.kill().unwrap();
    let m = w.wait(PATIENCE, "agv-b's last will", |m| {
        m.topic == "dockd/agv-b/online"
    });
    assert_eq!(m.payload, b"false", "{m:?}");
    assert!(
        killed.elapsed() <= Duration::from_secs(10),
        "{:?}",
        killed.elapsed()
    );
    eprintln!("last will after SIGKILL: {:?}", killed.elapsed());
    let after = Watcher::new(&broker, "after");
    for (v, want) in [("agv-a", &b"true"[..]), ("agv-b", &b"false"[..])] {
        let m = after.wait(PATIENCE, "retained online", |m| {
            m.topic == format!("dockd/{v}/online")
        });
        assert_eq!((m.payload.as_slice(), m.retain), (want, true), "{v}");
    }
    assert!(a.logged("mqtt connected"));

    // SIGTERM: a clean stop publishes `online = false` itself (no last will on a clean
    // disconnect), long before the 90 s after which the broker would give up on agv-a.
    let stopping = Instant::now();
    let term = Command::new("kill")
        .arg("-TERM")
        .arg(a.child.id().to_string())
        .status();
    assert!(term.unwrap().success());
    let m = after.wait(PATIENCE, "agv-a's goodbye", |m| {
        m.topic == "dockd/agv-a/online"
    });
    assert_eq!(m.payload, b"false", "{m:?}");
    assert!(
        stopping.elapsed() < Duration::from_secs(5),
        "{:?}",
        stopping.elapsed()
    );
    eprintln!("online = false after SIGTERM: {:?}", stopping.elapsed());
}

#[test]
fn a_broker_restart_never_stalls_the_pipeline_and_the_retained_topics_come_back() {
    let Some(bin) = require_mosquitto("broker_restart") else {
        return;
    };
    let mut broker = Broker::start(&bin, "restart", "");
    let v = Vehicle::start("restart", &mqtt_lines(&broker, "agv-r"));
    v.wait_status("connected", connected);
    let run = Arc::new(AtomicBool::new(true));
    let feeder = feed_until(v.udp, run.clone());
    let w = Watcher::new(&broker, "w1");
    w.wait(PATIENCE, "a station message", |m| {
        m.topic == "dockd/agv-r/stations/AS1"
    });

    broker.stop();
    let s = v.wait_status("broker gone", |s| {
        !connected(s) && !s["mqtt"]["last_error"].is_null()
    });
    let before = s["scanners"][0]["scans"].as_u64().unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    let s = v.status();
    let during = s["scanners"][0]["scans"].as_u64().unwrap();
    // 1.5 s at 33 Hz is about 50 scans; the pipeline must not wait for the broker.
    assert!(
        during >= before + 25,
        "scans {before} → {during} while the broker was down"
    );
    eprintln!(
        "scans while the broker was down for 1.5 s: {}",
        during - before
    );
    assert!(s["mqtt"]["dropped"].as_u64().unwrap() > 0, "{s}");

    broker.restart();
    let restarted = Instant::now();
    let w2 = Watcher::new(&broker, "w2");
    w2.wait(
        Duration::from_secs(5),
        "a station message after the restart",
        |m| m.topic == "dockd/agv-r/stations/AS1",
    );
    assert!(restarted.elapsed() <= Duration::from_secs(5));
    eprintln!(
        "station messages again after the broker restart: {:?}",
        restarted.elapsed()
    );
    let late = Watcher::new(&broker, "w3");
    let online = late.wait(PATIENCE, "retained online", |m| {
        m.topic == "dockd/agv-r/online"
    });
    assert_eq!(
        (online.payload.as_slice(), online.retain),
        (&b"true"[..], true)
    );
    let status = late.wait(PATIENCE, "retained status", |m| {
        m.topic == "dockd/agv-r/status" && m.retain
    });
    assert_eq!(status.json()["mqtt"]["vehicle"], json!("agv-r"));
    let s = v.wait_status("reconnected", |s| {
        connected(s) && s["mqtt"]["reconnects"].as_u64() >= Some(1)
    });
    assert!(s["scanners"][0]["scans"].as_u64().unwrap() > during);
    run.store(false, Ordering::Relaxed);
    feeder.join().unwrap();
}

/// The broker frozen (SIGSTOP) for [`STALL`]: the bridge notices within 5 s although its
/// keep-alive is a minute, says why and when, and after the broker resumes no station message
/// older than `mqtt.max_age_ms` reaches a subscriber but the one that was in flight
/// (`MQTT_INFLIGHT` = 1) when the broker froze, which its `host_time` shows as old.
#[test]
fn a_stalled_broker_is_noticed_and_no_old_message_arrives_as_new_after_it() {
    const STALL: Duration = Duration::from_secs(4);
    const MAX_AGE_MS: f64 = 150.0;
    let Some(bin) = require_mosquitto("stall") else {
        return;
    };
    let broker = Broker::start(&bin, "stall", "");
    let v = Vehicle::start(
        "stall",
        &format!(
            "broker = \"{}\"\nvehicle = \"agv-s\"\nkeep_alive_s = 60\nrate_hz = 10\n\
             max_age_ms = {MAX_AGE_MS}",
            broker.addr()
        ),
    );
    v.wait_status("connected", connected);
    let run = Arc::new(AtomicBool::new(true));
    let feeder = feed_until(v.udp, run.clone());
    // A subscriber whose own keep-alive outlasts the stall, so that it is still subscribed
    // when the broker resumes and sees whatever the broker then delivers.
    let w = Watcher::with_keep_alive(&broker, "stall-w", Duration::from_secs(60));
    w.wait(PATIENCE, "a station message", |m| {
        m.topic == "dockd/agv-s/stations/AS1"
    });
    let before = w.drain();
    broker.signal("STOP");
    let stopped = Instant::now();
    let s = v.wait_status("the stall noticed", |s| !connected(s));
    let noticed = stopped.elapsed();
    eprintln!("stalled broker noticed after {noticed:?}: {}", s["mqtt"]);
    assert!(noticed <= Duration::from_secs(5), "{noticed:?}");
    let err = s["mqtt"]["last_error"].as_str().unwrap();
    assert!(err.contains("acknowledged no publish"), "{err}");
    assert!(
        s["mqtt"]["last_error_age_ms"].as_u64().unwrap() < 5000,
        "{s}"
    );
    assert!(
        s["mqtt"]["last_error_at"].as_f64().unwrap() <= unix_now(),
        "{s}"
    );
    std::thread::sleep(STALL.saturating_sub(stopped.elapsed()));
    broker.signal("CONT");
    let s = v.wait_status("reconnected", connected);
    assert!(s["mqtt"]["dropped"].as_u64().unwrap() > 0, "{s}");
    w.wait(PATIENCE, "a station message after the stall", |m| {
        m.topic == "dockd/agv-s/stations/AS1"
            && m.received - m.json()["host_time"].as_f64().unwrap() < 0.1
    });
    std::thread::sleep(Duration::from_millis(500));
    run.store(false, Ordering::Relaxed);
    feeder.join().unwrap();
    let after = w.drain();
    let ages: Vec<f64> = after
        .iter()
        .map(|(_, m)| m)
        .filter(|m| m.topic == "dockd/agv-s/stations/AS1")
        .map(|m| (m.received - m.json()["host_time"].as_f64().unwrap()) * 1e3)
        .collect();
    let late: Vec<&f64> = ages.iter().filter(|a| **a > MAX_AGE_MS).collect();
    eprintln!(
        "{} station messages before the stall, {} after it; late ones (ms): {late:?}",
        before.len(),
        ages.len()
    );
    assert!(ages.len() >= 3, "{ages:?}");
    assert!(
        late.len() <= 1,
        "messages older than {MAX_AGE_MS} ms: {late:?}"
    );
}

#[test]
fn an_unreachable_broker_is_reported_and_the_api_keeps_serving() {
    // No broker at all is needed here: nothing listens on the port.
    let port = free_port();
    let v = Vehicle::start(
        "unreachable",
        &format!("broker = \"127.0.0.1:{port}\"\nvehicle = \"agv-u\""),
    );
    let s = v.wait_status("the error in status", |s| {
        !s["mqtt"]["last_error"].is_null()
    });
    let err = s["mqtt"]["last_error"].as_str().unwrap();
    assert!(
        err.contains(&format!("cannot reach broker 127.0.0.1:{port}")),
        "{err}"
    );
    assert_eq!(s["mqtt"]["connected"], json!(false));
    assert_eq!(s["mqtt"]["broker"], json!(format!("127.0.0.1:{port}")));
    // The API answers, and the pipeline runs.
    feed(v.udp, 1).join().unwrap();
    v.wait_status("scans counted", |s| {
        s["scanners"][0]["scans"].as_u64() >= Some(15)
    });
    assert_eq!(
        v.call("stations", json!({}))["stations"][0]["station"],
        json!("AS1")
    );
    assert!(
        v.logged("cannot reach broker"),
        "{:?}",
        v.log.lock().unwrap()
    );
}

#[test]
fn bad_credentials_are_a_clear_error_and_good_ones_connect() {
    let Some(bin) = require_mosquitto("bad_credentials") else {
        return;
    };
    // The password file is made by mosquitto's own tool, in the broker's folder.
    let dir = std::env::temp_dir().join(format!("dockd-mqtt-auth-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let passwd = dir.join("passwd");
    let ok = Command::new("mosquitto_passwd")
        .args(["-c", "-b"])
        .arg(&passwd)
        .args(["agv", "right-secret"])
        .status()
        .expect("mosquitto_passwd runs");
    assert!(ok.success());
    // Readable by the user mosquitto drops to when started as root.
    std::fs::set_permissions(&passwd, std::os::unix::fs::PermissionsExt::from_mode(0o644)).unwrap();
    let broker = Broker::start(
        &bin,
        "auth",
        &format!(
            "allow_anonymous false\npassword_file {}\n",
            passwd.display()
        ),
    );
    let secret = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        std::fs::set_permissions(&p, std::os::unix::fs::PermissionsExt::from_mode(0o600)).unwrap();
        p
    };
    let wrong = secret("wrong", "wrong-secret\n");
    let right = secret("right", "right-secret\n");
    let creds = |vehicle: &str, file: &PathBuf| {
        format!(
            "broker = \"{}\"\nvehicle = \"{vehicle}\"\nusername = \"agv\"\npassword_file = \"{}\"",
            broker.addr(),
            file.display()
        )
    };
    let bad = Vehicle::start("bad-creds", &creds("agv-x", &wrong));
    let s = bad.wait_status("refused", |s| !s["mqtt"]["last_error"].is_null());
    let err = s["mqtt"]["last_error"].as_str().unwrap();
    assert!(err.contains("refused the connection"), "{err}");
    assert!(err.contains("mqtt.password_file"), "{err}");
    assert_eq!(s["mqtt"]["connected"], json!(false));
    assert!(bad.logged("refused the connection"));
    assert_eq!(bad.call("stations", json!({})), json!({"stations": []}));

    let good = Vehicle::start("good-creds", &creds("agv-y", &right));
    good.wait_status("connected", connected);
    // A password file that is missing, a FIFO (no writer: it would block a read) or
    // readable by others: dockd does not start, and says which file and why in one line.
    let fifo = dir.join("fifo");
    assert!(
        Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap()
            .success()
    );
    std::fs::set_permissions(&fifo, std::os::unix::fs::PermissionsExt::from_mode(0o600)).unwrap();
    let open = secret("open", "right-secret\n");
    std::fs::set_permissions(&open, std::os::unix::fs::PermissionsExt::from_mode(0o644)).unwrap();
    for (file, why) in [
        (dir.join("absent"), "cannot open it"),
        (fifo, "is not a regular file (a FIFO)"),
        (open, "mode 0644"),
    ] {
        let (code, stderr) = refused_start("bad-file", &creds("agv-z", &file));
        assert_eq!(code, Some(2), "{stderr}");
        let lines: Vec<&str> = stderr
            .lines()
            .filter(|l| l.starts_with("dockd: "))
            .collect();
        assert_eq!(lines.len(), 1, "{stderr}");
        assert!(
            lines[0].contains(&format!("mqtt.password_file {}: {why}", file.display())),
            "{stderr}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Runs `dockd` on the both-legs configuration with `mqtt` lines that must stop its start:
/// its exit status and what it wrote, within [`PATIENCE`] (killed after).
fn refused_start(tag: &str, mqtt: &str) -> (Option<i32>, String) {
    let text = std::fs::read_to_string(root().join("fixtures/both-legs/dockd.toml")).unwrap();
    let text = format!("{}\n\n[mqtt]\n{mqtt}\n", loopback::loopback(&text));
    let path = std::env::temp_dir().join(format!("dockd-mqtt-{tag}-{}.toml", std::process::id()));
    std::fs::write(&path, text).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_dockd"))
        .arg("--config")
        .arg(&path)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("dockd starts");
    let deadline = Instant::now() + PATIENCE;
    let code = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status.code();
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("dockd did not refuse to start within {PATIENCE:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut stderr).unwrap();
    (code, stderr)
}

/// Runs openssl with `args` in `dir`; panics with its stderr on failure.
fn openssl(dir: &std::path::Path, args: &[&str]) {
    let out = Command::new("openssl")
        .args(args)
        .current_dir(dir)
        .output()
        .expect("openssl runs");
    assert!(
        out.status.success(),
        "openssl {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A CA (`NAME.pem`, `NAME.key`) made by openssl in `dir`.
fn make_ca(dir: &std::path::Path, name: &str) {
    let (key, pem) = (format!("{name}.key"), format!("{name}.pem"));
    openssl(
        dir,
        &[
            "req",
            "-x509",
            "-newkey",
            "ec",
            "-pkeyopt",
            "ec_paramgen_curve:prime256v1",
            "-nodes",
            "-keyout",
            &key,
            "-out",
            &pem,
            "-days",
            "2",
            "-subj",
            "/CN=dockd test CA",
        ],
    );
}

#[test]
fn tls_with_the_right_ca_connects_and_a_wrong_ca_is_a_clear_error() {
    let Some(bin) = require_mosquitto("tls") else {
        return;
    };
    if Command::new("openssl").arg("version").output().is_err() {
        let msg = "tls: openssl is not installed (apt-get install openssl; .ci/run does this)";
        assert!(
            std::env::var("CI").is_ok_and(|v| v != "true") || std::env::var("CI").is_err(),
            "{msg}"
        );
        eprintln!("\n!!!!!!!! SKIPPED {msg} !!!!!!!!\n");
        return;
    }
    let dir = std::env::temp_dir().join(format!("dockd-mqtt-tls-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    make_ca(&dir, "ca");
    make_ca(&dir, "other");
    // The broker's certificate, signed by "ca", for the address dockd connects to.
    std::fs::write(
        dir.join("ext.cnf"),
        "subjectAltName=IP:127.0.0.1\nbasicConstraints=CA:FALSE\nextendedKeyUsage=serverAuth\n",
    )
    .unwrap();
    openssl(
        &dir,
        &[
            "req",
            "-newkey",
            "ec",
            "-pkeyopt",
            "ec_paramgen_curve:prime256v1",
            "-nodes",
            "-keyout",
            "server.key",
            "-out",
            "server.csr",
            "-subj",
            "/CN=127.0.0.1",
        ],
    );
    openssl(
        &dir,
        &[
            "x509",
            "-req",
            "-in",
            "server.csr",
            "-CA",
            "ca.pem",
            "-CAkey",
            "ca.key",
            "-CAcreateserial",
            "-out",
            "server.pem",
            "-days",
            "2",
            "-extfile",
            "ext.cnf",
        ],
    );
    for f in ["server.key", "server.pem", "ca.pem"] {
        std::fs::set_permissions(
            dir.join(f),
            std::os::unix::fs::PermissionsExt::from_mode(0o644),
        )
        .unwrap();
    }
    let broker = Broker::start(
        &bin,
        "tls",
        &format!(
            "allow_anonymous true\ncafile {0}/ca.pem\ncertfile {0}/server.pem\nkeyfile {0}/server.key\n",
            dir.display()
        ),
    );
    let with_ca = |tag: &str, ca: &str| {
        let lines = format!(
            "{}\nca_file = \"{}\"",
            mqtt_lines(&broker, tag),
            dir.join(ca).display()
        );
        Vehicle::start(tag, &lines)
    };
    let good = with_ca("agv-tls", "ca.pem");
    let t = Instant::now();
    good.wait_status("connected over TLS", connected);
    eprintln!("connected over TLS after {:?}", t.elapsed());

    let t = Instant::now();
    let wrong = with_ca("agv-other-ca", "other.pem");
    let s = wrong.wait_status("TLS refused", |s| !s["mqtt"]["last_error"].is_null());
    let err = s["mqtt"]["last_error"].as_str().unwrap();
    assert!(err.contains("TLS with broker"), "{err}");
    assert!(err.contains("mqtt.ca_file"), "{err}");
    assert_eq!(s["mqtt"]["connected"], json!(false));
    eprintln!("wrong CA reported after {:?}: {err}", t.elapsed());

    // A CA file that cannot be used stops the start (exit 2), naming it.
    std::fs::write(dir.join("empty.pem"), "").unwrap();
    let lines = format!(
        "{}\nca_file = \"{}\"",
        mqtt_lines(&broker, "agv-empty-ca"),
        dir.join("empty.pem").display()
    );
    let (code, stderr) = refused_start("empty-ca", &lines);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("holds no PEM certificate"), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}
