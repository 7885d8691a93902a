//! `dockctl status | stations | markers | scan | verify | teach | reset | watch`: talk to a running
//! dockd over its JSON-RPC API (one JSON object per line on TCP). Human-readable by default,
//! `--json` prints the daemon's result (or each notification) as one JSON line for scripts.
//!
//! Plain blocking sockets: one request, one answer (or a stream of notifications for `watch`).

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{TcpStream, ToSocketAddrs};
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, bail};
use dockd::cmd::markers::Markers;
use dockd::cmd::stations::Stations;
use dockd::cmd::status::Status;
use dockd::cmd::teach::Teach;
use dockd::cmd::verify::Verify;
use dockd::json::ScanPicture;
use serde_json::{Map, Value, json};

/// Longest line accepted from the daemon: the largest `scan` reply the daemon can send (a
/// `status` of 16 scanners is a few kilobytes, a detect line of a cluttered scan tens).
const MAX_REPLY_LINE: usize = dockd::cmd::scan::MAX_REPLY_BYTES;

/// How much of a bad line an error message quotes.
const QUOTE_BYTES: usize = 200;

/// Time allowed for the daemon's answer on top of the request's own timeout.
const REPLY_MARGIN: Duration = Duration::from_secs(3);

/// Where the daemon is and how to print.
#[derive(Debug, clap::Args)]
pub struct Conn {
    /// The daemon's API address.
    #[arg(long, default_value = "127.0.0.1:7070", value_name = "HOST:PORT")]
    pub addr: String,
    /// Print the daemon's JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

/// `dockctl status`.
#[derive(Debug, clap::Args)]
pub struct StatusArgs {
    #[command(flatten)]
    conn: Conn,
}

/// `dockctl stations [STATION]`.
#[derive(Debug, clap::Args)]
pub struct StationsArgs {
    #[command(flatten)]
    conn: Conn,
    /// Only this station.
    station: Option<String>,
}

/// `dockctl markers`.
#[derive(Debug, clap::Args)]
pub struct MarkersArgs {
    #[command(flatten)]
    conn: Conn,
}

/// `dockctl verify STATION`.
#[derive(Debug, clap::Args)]
pub struct VerifyArgs {
    #[command(flatten)]
    conn: Conn,
    /// The station.
    station: String,
    /// Fresh detections to average.
    #[arg(long, default_value_t = dockd::cmd::verify::DEFAULT_SCANS)]
    scans: u32,
    /// How long to wait for them (ms).
    #[arg(long, default_value_t = dockd::cmd::verify::DEFAULT_TIMEOUT_MS)]
    timeout_ms: u64,
}

/// `dockctl teach STATION`.
#[derive(Debug, clap::Args)]
pub struct TeachArgs {
    #[command(flatten)]
    conn: Conn,
    /// The station.
    station: String,
    /// Fresh detections to average.
    #[arg(long, default_value_t = dockd::cmd::teach::DEFAULT_SCANS)]
    scans: u32,
    /// How long to wait for them (ms).
    #[arg(long, default_value_t = dockd::cmd::teach::DEFAULT_TIMEOUT_MS)]
    timeout_ms: u64,
}

/// `dockctl scan [--scanner NAME]`.
#[derive(Debug, clap::Args)]
pub struct ScanArgs {
    #[command(flatten)]
    conn: Conn,
    /// The scanner (needed when the daemon has more than one).
    #[arg(long, value_name = "NAME")]
    scanner: Option<String>,
}

/// `dockctl reset STATION`.
#[derive(Debug, clap::Args)]
pub struct ResetArgs {
    #[command(flatten)]
    conn: Conn,
    /// The station.
    station: String,
}

/// `dockctl watch`.
#[derive(Debug, clap::Args)]
pub struct WatchArgs {
    #[command(flatten)]
    conn: Conn,
    /// Topics: scans, stations, status (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "stations")]
    topics: Vec<String>,
    /// Stop after this many notifications.
    #[arg(long)]
    count: Option<u64>,
}

/// A connection to the daemon.
struct Client {
    reader: BufReader<TcpStream>,
    writer: TcpStream,
    next_id: u64,
}

impl Client {
    fn connect(addr: &str, reply_timeout: Duration) -> anyhow::Result<Client> {
        let target = addr
            .to_socket_addrs()
            .with_context(|| format!("bad --addr {addr:?} (expected HOST:PORT)"))?
            .next()
            .with_context(|| format!("--addr {addr:?} resolves to no address"))?;
        let stream =
            TcpStream::connect_timeout(&target, Duration::from_secs(3)).with_context(|| {
                format!("cannot connect to dockd at {addr} (is it running? see --addr)")
            })?;
        stream.set_read_timeout(Some(reply_timeout))?;
        stream.set_nodelay(true)?;
        Ok(Client {
            reader: BufReader::new(stream.try_clone()?),
            writer: stream,
            next_id: 1,
        })
    }

    /// Reads one line from the daemon.
    fn line(&mut self) -> anyhow::Result<Value> {
        let mut buf = String::new();
        let n = Read::by_ref(&mut self.reader)
            .take(MAX_REPLY_LINE as u64 + 1)
            .read_line(&mut buf)
            .context("no answer from dockd")?;
        if n == 0 {
            bail!("dockd closed the connection");
        }
        if n > MAX_REPLY_LINE {
            bail!("dockd sent a line longer than {MAX_REPLY_LINE} bytes; it is not a reply");
        }
        serde_json::from_str(&buf).with_context(|| {
            let mut end = buf.len().min(QUOTE_BYTES);
            while !buf.is_char_boundary(end) {
                end -= 1;
            }
            format!(
                "dockd sent a line that is not JSON ({n} bytes): {:?}",
                &buf[..end]
            )
        })
    }

    /// Sends a request and returns its result; a daemon error becomes an error.
    fn call(&mut self, method: &str, params: Value) -> anyhow::Result<Value> {
        let id = self.next_id;
        self.next_id += 1;
        let mut line =
            serde_json::to_vec(&json!({"jsonrpc":"2.0","method":method,"params":params,"id":id}))?;
        line.push(b'\n');
        self.writer
            .write_all(&line)
            .context("cannot send to dockd")?;
        loop {
            let v = self.line()?;
            // Notifications may come before the answer; skip them.
            if v.get("id").is_none() && v.get("method").is_some() {
                continue;
            }
            if let Some(err) = v.get("error") {
                let code = err.get("code").and_then(Value::as_i64).unwrap_or(0);
                let msg = err
                    .get("message")
                    .and_then(Value::as_str)
                    .unwrap_or("(no message)");
                bail!("dockd: {msg} (error {code})");
            }
            return v
                .get("result")
                .cloned()
                .context("dockd's answer has neither result nor error");
        }
    }
}

fn one_call(conn: &Conn, method: &str, params: Value, wait: Duration) -> anyhow::Result<Value> {
    request(&conn.addr, method, params, wait)
}

/// One request to the daemon at `addr` on a fresh connection; `wait` is how long the method
/// itself may take (on top of the usual reply margin).
pub fn request(addr: &str, method: &str, params: Value, wait: Duration) -> anyhow::Result<Value> {
    Client::connect(addr, wait + REPLY_MARGIN)?.call(method, params)
}

fn print_json(v: &Value) -> anyhow::Result<ExitCode> {
    println!("{}", serde_json::to_string(v)?);
    Ok(ExitCode::SUCCESS)
}

/// `status`.
pub fn status(a: StatusArgs) -> anyhow::Result<ExitCode> {
    let v = one_call(&a.conn, "status", json!({}), Duration::ZERO)?;
    if a.conn.json {
        return print_json(&v);
    }
    let s: Status = serde_json::from_value(v).context("unexpected status from dockd")?;
    println!(
        "dockd {}, up {:.1} s, stations: {}",
        s.version,
        s.uptime_s,
        s.stations.join(", ")
    );
    let api = &s.api;
    println!(
        "api: {} client(s), {} refused, {} requests, {} errors, {} notifications lost, {} reloads ({} rejected)",
        api.clients,
        api.refused,
        api.requests,
        api.errors,
        api.lost_notifications,
        api.reloads,
        api.reload_failures
    );
    for sc in &s.scanners {
        let age = sc.last_scan_age_ms.map_or("no scan yet".to_string(), |ms| {
            format!("last scan {ms} ms ago")
        });
        println!(
            "scanner {}  udp {}  {}  {:.1} Hz  {}",
            sc.name, sc.listen, sc.state, sc.scan_rate_hz, age
        );
        println!(
            "  datagrams {}  scans {}  incomplete {}  malformed {}  rejected {}  rejected_source {}  duplicates {}  dropped {}  pipeline_errors {}  detections {}",
            sc.datagrams,
            sc.scans,
            sc.incomplete,
            sc.malformed,
            sc.rejected,
            sc.rejected_source,
            sc.duplicates,
            sc.dropped,
            sc.pipeline_errors,
            sc.detections
        );
        if let Some(l) = &sc.latency_us {
            println!(
                "  latency datagram -> notification  p50 {} us  p99 {} us  max {} us",
                l.p50, l.p99, l.max
            );
        }
        if let Some(c) = &sc.cola2 {
            print!(
                "  cola2 {}  {} for {:.1} s  attempts {}  rearms {}",
                c.address,
                c.state,
                c.since_ms as f64 / 1000.0,
                c.attempts,
                c.rearms
            );
            if let Some(d) = &c.device {
                print!(
                    "  device {} serial {} firmware {}",
                    d.type_code.as_deref().unwrap_or("?"),
                    d.serial.as_deref().unwrap_or("?"),
                    d.firmware.as_deref().unwrap_or("?")
                );
            }
            println!();
            if let Some(e) = &c.last_error {
                println!("  last cola2 error: {e}");
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn f(o: &Map<String, Value>, path: &[&str]) -> f64 {
    let mut v = o.get(path[0]);
    for k in &path[1..] {
        v = v.and_then(|v| v.get(k));
    }
    v.and_then(Value::as_f64).unwrap_or(f64::NAN)
}

fn strs(o: &Map<String, Value>, key: &str) -> String {
    match o.get(key) {
        Some(Value::Array(a)) => a
            .iter()
            .filter_map(Value::as_str)
            .collect::<Vec<_>>()
            .join(","),
        _ => String::new(),
    }
}

fn print_station(o: &Map<String, Value>) {
    let name = o.get("station").and_then(Value::as_str).unwrap_or("?");
    let age = o
        .get("age_ms")
        .and_then(Value::as_u64)
        .map_or(String::new(), |a| format!("  age {a} ms"));
    println!(
        "{name}  markers {}  scanners {}{age}",
        strs(o, "markers"),
        strs(o, "scanners")
    );
    for (label, key) in [
        ("pose", "pose"),
        ("dock", "dock"),
        ("dock_filtered", "dock_filtered"),
    ] {
        println!(
            "  {label:<14} x {:>8.4} m  y {:>8.4} m  yaw {:>8.3} deg",
            f(o, &[key, "x"]),
            f(o, &[key, "y"]),
            f(o, &[key, "yaw"]).to_degrees()
        );
    }
    println!(
        "  {:<14} dx {:>7.4} m  dy {:>7.4} m  dyaw {:>7.3} deg   rms {:.2} mm, {} points",
        "correction",
        f(o, &["correction", "dx"]),
        f(o, &["correction", "dy"]),
        f(o, &["correction", "dyaw"]).to_degrees(),
        f(o, &["rms"]) * 1000.0,
        o.get("points").and_then(Value::as_u64).unwrap_or(0)
    );
}

/// `stations`.
pub fn stations(a: StationsArgs) -> anyhow::Result<ExitCode> {
    let params = match &a.station {
        Some(s) => json!({ "station": s }),
        None => json!({}),
    };
    let v = one_call(&a.conn, "stations", params, Duration::ZERO)?;
    if a.conn.json {
        return print_json(&v);
    }
    let s: Stations = serde_json::from_value(v).context("unexpected stations from dockd")?;
    if s.stations.is_empty() {
        eprintln!("dockctl: no station detected yet (see `dockctl status`)");
        return Ok(ExitCode::from(1));
    }
    for o in &s.stations {
        print_station(o);
    }
    Ok(ExitCode::SUCCESS)
}

/// `markers`.
pub fn markers(a: MarkersArgs) -> anyhow::Result<ExitCode> {
    let v = one_call(&a.conn, "markers", json!({}), Duration::ZERO)?;
    if a.conn.json {
        return print_json(&v);
    }
    let m: Markers = serde_json::from_value(v).context("unexpected markers from dockd")?;
    if m.markers.is_empty() {
        eprintln!("dockctl: no marker in the latest scans");
        return Ok(ExitCode::from(1));
    }
    for v in &m.markers {
        let Some(o) = v.as_object() else { continue };
        println!(
            "{}/{}  x {:>8.4} m  y {:>8.4} m  yaw {:>8.3} deg  scanner {}  age {} ms",
            o.get("station").and_then(Value::as_str).unwrap_or("?"),
            o.get("marker").and_then(Value::as_str).unwrap_or("?"),
            f(o, &["x"]),
            f(o, &["y"]),
            f(o, &["yaw"]).to_degrees(),
            o.get("scanner").and_then(Value::as_str).unwrap_or("?"),
            o.get("age_ms").and_then(Value::as_u64).unwrap_or(0)
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// `scan`: the latest scan of a scanner, as the daemon's `scan` method gives it.
pub fn scan(a: ScanArgs) -> anyhow::Result<ExitCode> {
    let params = match &a.scanner {
        Some(s) => json!({ "scanner": s }),
        None => json!({}),
    };
    let v = one_call(&a.conn, "scan", params, Duration::ZERO)?;
    if a.conn.json {
        return print_json(&v);
    }
    let p: ScanPicture = serde_json::from_value(v).context("unexpected scan reply from dockd")?;
    let d = &p.detect;
    println!(
        "scanner {}  scan {}  {}  age {} ms",
        d.scanner,
        d.scan_number,
        d.timestamp,
        p.age_ms.unwrap_or(0)
    );
    let c = &p.counts;
    println!(
        "  {} beams: {} points ({} dropped for status, {} for range), {} straight segments",
        p.beams,
        p.points.len(),
        c.beams_status,
        c.beams_range,
        p.straight_segments.len()
    );
    match &p.threshold {
        Some(t) => println!(
            "  threshold {} ({}, {}{})",
            t.value.map_or("-".to_string(), |v| format!("{v:.1}")),
            t.kind,
            t.statistic,
            t.separability
                .map_or(String::new(), |s| format!(", separability {s:.3}"))
        ),
        None => println!("  no segment of a model face's length (no threshold)"),
    }
    println!(
        "  dropped faces: {} length, {} undecodable, {} unknown code, {} low margin, {} low contrast, {} over limit, {} unpaired",
        c.length_mismatch,
        c.undecodable,
        c.unknown_code,
        c.low_margin,
        c.low_contrast,
        c.over_limit,
        c.unpaired
    );
    for f in &p.coded_faces {
        let at = f.assignment.as_ref().map_or("unpaired".to_string(), |a| {
            format!("{}/{} face {}", a.station, a.marker, a.face)
        });
        println!(
            "  face {} = {}  from ({:.3}, {:.3}) to ({:.3}, {:.3})  {} points  margin {:.1}  {at}",
            f.bits, f.code, f.from[0], f.from[1], f.to[0], f.to[1], f.points, f.margin
        );
    }
    for m in &d.markers {
        println!(
            "  marker {}/{}  x {:>8.4} m  y {:>8.4} m  yaw {:>8.3} deg",
            m.station,
            m.marker,
            m.x,
            m.y,
            m.yaw.to_degrees()
        );
    }
    for s in &d.stations {
        println!(
            "  station {}  pose x {:.4} y {:.4} yaw {:.3} deg  correction dx {:.4} dy {:.4} dyaw {:.3} deg",
            s.station,
            s.pose.x,
            s.pose.y,
            s.pose.yaw.to_degrees(),
            s.correction.dx,
            s.correction.dy,
            s.correction.dyaw.to_degrees()
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// `verify`.
pub fn verify(a: VerifyArgs) -> anyhow::Result<ExitCode> {
    let params = json!({"station": a.station, "scans": a.scans, "timeout_ms": a.timeout_ms});
    let v = one_call(
        &a.conn,
        "verify",
        params,
        Duration::from_millis(a.timeout_ms),
    )?;
    if a.conn.json {
        return print_json(&v);
    }
    let r: Verify = serde_json::from_value(v).context("unexpected verify result from dockd")?;
    println!(
        "{}: {} detections in {} ms, markers {}, scanners {}",
        r.station,
        r.count,
        r.elapsed_ms,
        r.markers.join(","),
        r.scanners.join(",")
    );
    println!(
        "  correction mean  dx {:>8.4} m  dy {:>8.4} m  dyaw {:>7.3} deg",
        r.mean.dx,
        r.mean.dy,
        r.mean.dyaw.to_degrees()
    );
    println!(
        "  std dev          dx {:>8.4} m  dy {:>8.4} m  dyaw {:>7.3} deg",
        r.std.dx,
        r.std.dy,
        r.std.dyaw.to_degrees()
    );
    Ok(ExitCode::SUCCESS)
}

/// `teach`.
pub fn teach(a: TeachArgs) -> anyhow::Result<ExitCode> {
    let params = json!({"station": a.station, "scans": a.scans, "timeout_ms": a.timeout_ms});
    let v = one_call(
        &a.conn,
        "teach",
        params,
        Duration::from_millis(a.timeout_ms),
    )?;
    if a.conn.json {
        return print_json(&v);
    }
    let t: Teach = serde_json::from_value(v).context("unexpected teach result from dockd")?;
    println!(
        "# station {}: {} detections in {} ms, markers {}; std dev x {:.4} m, y {:.4} m, yaw {:.3} deg",
        t.station,
        t.count,
        t.elapsed_ms,
        t.markers.join(","),
        t.std.x,
        t.std.y,
        t.std.yaw_deg
    );
    println!("# paste into the [[station]] table named {:?}:", t.station);
    println!("{}", t.toml);
    Ok(ExitCode::SUCCESS)
}

/// `reset`.
pub fn reset(a: ResetArgs) -> anyhow::Result<ExitCode> {
    let v = one_call(
        &a.conn,
        "reset",
        json!({"station": a.station}),
        Duration::ZERO,
    )?;
    if a.conn.json {
        return print_json(&v);
    }
    println!("{}: filter reset", a.station);
    Ok(ExitCode::SUCCESS)
}

/// `watch`: subscribe and print notifications until interrupted (or `--count`).
pub fn watch(a: WatchArgs) -> anyhow::Result<ExitCode> {
    // Notifications come at scan rate; a minute of silence is worth saying.
    let mut c = Client::connect(&a.conn.addr, Duration::from_secs(60))?;
    c.call("subscribe", json!({ "topics": a.topics }))?;
    let mut seen = 0u64;
    while a.count.is_none_or(|n| seen < n) {
        let v = c.line()?;
        seen += 1;
        if a.conn.json {
            println!("{}", serde_json::to_string(&v)?);
            continue;
        }
        let method = v.get("method").and_then(Value::as_str).unwrap_or("");
        let empty = Map::new();
        let p = v.get("params").and_then(Value::as_object).unwrap_or(&empty);
        match method {
            "scan" => {
                let stations: Vec<String> = p
                    .get("stations")
                    .and_then(Value::as_array)
                    .map(|a| {
                        a.iter()
                            .filter_map(Value::as_object)
                            .map(|s| {
                                format!(
                                    "{} dx {:.4} dy {:.4} dyaw {:.3}deg",
                                    s.get("station").and_then(Value::as_str).unwrap_or("?"),
                                    f(s, &["correction", "dx"]),
                                    f(s, &["correction", "dy"]),
                                    f(s, &["correction", "dyaw"]).to_degrees()
                                )
                            })
                            .collect()
                    })
                    .unwrap_or_default();
                println!(
                    "scan {} #{}  {} segments  {} markers  {}",
                    p.get("scanner").and_then(Value::as_str).unwrap_or("?"),
                    p.get("scan_number").and_then(Value::as_u64).unwrap_or(0),
                    p.get("segments")
                        .and_then(Value::as_array)
                        .map_or(0, Vec::len),
                    p.get("markers")
                        .and_then(Value::as_array)
                        .map_or(0, Vec::len),
                    if stations.is_empty() {
                        "no station".to_string()
                    } else {
                        stations.join("; ")
                    }
                );
            }
            "stations" => {
                for s in p
                    .get("stations")
                    .and_then(Value::as_array)
                    .into_iter()
                    .flatten()
                {
                    if let Some(o) = s.as_object() {
                        print_station(o);
                    }
                }
            }
            "status" => {
                let line: Vec<String> = p
                    .get("scanners")
                    .and_then(Value::as_array)
                    .into_iter()
                    .flatten()
                    .filter_map(Value::as_object)
                    .map(|s| {
                        format!(
                            "{} {} {:.1} Hz",
                            s.get("name").and_then(Value::as_str).unwrap_or("?"),
                            s.get("state").and_then(Value::as_str).unwrap_or("?"),
                            f(s, &["scan_rate_hz"])
                        )
                    })
                    .collect();
                println!("status: {}", line.join(", "));
            }
            "lost" => println!(
                "(lost {} {} notifications; {} in total)",
                p.get("lost").and_then(Value::as_u64).unwrap_or(0),
                p.get("topic").and_then(Value::as_str).unwrap_or("?"),
                p.get("lost_total").and_then(Value::as_u64).unwrap_or(0)
            ),
            _ => println!("{}", serde_json::to_string(&v)?),
        }
    }
    Ok(ExitCode::SUCCESS)
}
