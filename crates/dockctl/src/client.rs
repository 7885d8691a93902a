//! `dockctl status | stations | markers | scan | verify | teach | reset | watch`: talk to a running
//! dockd over its JSON-RPC API (one JSON object per line on TCP, or on the daemon's Unix socket
//! when `--addr` is a path). Human-readable by default,
//! `--json` prints the daemon's result (or each notification) exactly as the daemon sent it, as
//! one JSON line for scripts. The text output reads the results into `dock_api`'s own types, the
//! ones the daemon serializes.
//!
//! Plain blocking sockets: one request, one answer (or a stream of notifications for `watch`).

use std::io::{BufRead, BufReader, ErrorKind, Read, Write};
use std::net::{TcpStream, ToSocketAddrs};
use std::os::unix::net::UnixStream;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, bail};
use dock_api::ScanPicture;
use dock_api::json::DetectLine;
use dock_api::method::markers::Markers;
use dock_api::method::stations::Stations;
use dock_api::method::status::Status;
use dock_api::method::subscribe::Lost;
use dock_api::method::teach::Teach;
use dock_api::method::verify::Verify;
use dock_api::rpc::{ErrorData, RpcError, code};
use serde::Deserialize;
use serde::de::DeserializeOwned;
use serde_json::json;
use serde_json::value::RawValue;

use crate::out::Out;

mod print;
use print::{print_bridges, print_picture, print_scanner, print_station};

/// Longest line accepted from the daemon: the largest `scan` reply the daemon can send (a
/// `status` of 16 scanners is a few kilobytes, a detect line of a cluttered scan tens).
const MAX_REPLY_LINE: usize = dock_api::method::scan::MAX_REPLY_BYTES;

/// How much of a bad line an error message quotes.
const QUOTE_BYTES: usize = 200;

/// Time allowed for the daemon's answer on top of the request's own timeout.
const REPLY_MARGIN: Duration = Duration::from_secs(3);

/// How long `watch` waits in silence before saying so (it then keeps waiting).
const WATCH_SILENCE: Duration = Duration::from_secs(10);

/// Where the daemon is and how to print.
#[derive(Debug, clap::Args)]
pub struct Conn {
    /// The daemon's API address: HOST:PORT, or the path of its Unix socket (`[api] socket`,
    /// e.g. /run/dockd/api.sock; a path starts with '/' or '.').
    #[arg(long, default_value = "127.0.0.1:7070", value_name = "HOST:PORT|PATH")]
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
    #[arg(long, default_value_t = dock_api::method::verify::DEFAULT_SCANS)]
    scans: u32,
    /// How long to wait for them (ms).
    #[arg(long, default_value_t = dock_api::method::verify::DEFAULT_TIMEOUT_MS)]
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
    #[arg(long, default_value_t = dock_api::method::teach::DEFAULT_SCANS)]
    scans: u32,
    /// How long to wait for them (ms).
    #[arg(long, default_value_t = dock_api::method::teach::DEFAULT_TIMEOUT_MS)]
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
    /// The daemon's API token file (control methods need `auth` first). Default: `token` in
    /// `$RUNTIME_DIRECTORY`, else /run/dockd/token, where the systemd unit's dockd keeps it
    /// (readable by root: `sudo dockctl reset ...`).
    #[arg(long, value_name = "FILE")]
    token_file: Option<PathBuf>,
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

/// One line from the daemon: a response (`result` or `error` with an `id`) or a notification
/// (`method` and `params`). The payloads stay raw until the caller knows their type.
#[derive(Debug, Deserialize)]
struct Envelope<'a> {
    #[serde(borrow, default)]
    result: Option<&'a RawValue>,
    #[serde(default)]
    error: Option<RpcError>,
    #[serde(default)]
    method: Option<String>,
    #[serde(borrow, default)]
    params: Option<&'a RawValue>,
}

/// A daemon's answer that is an error: kept typed so callers can add the hint that fixes it,
/// and so `main` can tell it (exit 3) from not reaching the daemon at all (exit 2).
#[derive(Debug, thiserror::Error)]
#[error("dockd: {} (error {})", .0.message, .0.code)]
pub struct DaemonError(pub RpcError);

/// A [`DaemonError`] said again as the dockctl flag that fixes it (the daemon's own wording
/// names a JSON parameter).
#[derive(Debug, thiserror::Error)]
#[error("{hint}")]
pub struct HintedDaemonError {
    /// What to type instead.
    pub hint: String,
    /// The daemon's error (not a `source`: the hint replaces its wording).
    pub error: RpcError,
}

/// The daemon's error answer in `err`'s chain, if the daemon refused the request (rather than
/// dockctl failing to reach it or to read its answer).
pub fn daemon_refusal(err: &anyhow::Error) -> Option<&RpcError> {
    err.chain().find_map(|e| {
        e.downcast_ref::<DaemonError>()
            .map(|d| &d.0)
            .or_else(|| e.downcast_ref::<HintedDaemonError>().map(|h| &h.error))
    })
}

/// A connection to the daemon, over TCP or its Unix socket.
enum Socket {
    Tcp(TcpStream),
    Unix(UnixStream),
}

impl Socket {
    fn connect(addr: &str) -> anyhow::Result<Socket> {
        if dock_config::is_socket_path(addr) {
            let s = UnixStream::connect(addr).map_err(|e| {
                let hint = if e.kind() == std::io::ErrorKind::PermissionDenied {
                    "this user may not open it: the socket is for dockd's user and group, and \
                     [api] socket_group's members (deployment.md, \"The API on a Unix socket\")"
                        .to_string()
                } else {
                    format!("is it running with [api] socket = {addr:?}? see --addr")
                };
                anyhow::Error::new(e).context(format!(
                    "cannot connect to dockd's Unix socket {addr} ({hint})"
                ))
            })?;
            return Ok(Socket::Unix(s));
        }
        let target = addr
            .to_socket_addrs()
            .with_context(|| format!("bad --addr {addr:?} (expected HOST:PORT or a socket path)"))?
            .next()
            .with_context(|| format!("--addr {addr:?} resolves to no address"))?;
        let stream =
            TcpStream::connect_timeout(&target, Duration::from_secs(3)).with_context(|| {
                format!("cannot connect to dockd at {addr} (is it running? see --addr)")
            })?;
        stream.set_nodelay(true)?;
        Ok(Socket::Tcp(stream))
    }

    fn set_read_timeout(&self, t: Duration) -> std::io::Result<()> {
        match self {
            Socket::Tcp(s) => s.set_read_timeout(Some(t)),
            Socket::Unix(s) => s.set_read_timeout(Some(t)),
        }
    }

    fn try_clone(&self) -> std::io::Result<Socket> {
        Ok(match self {
            Socket::Tcp(s) => Socket::Tcp(s.try_clone()?),
            Socket::Unix(s) => Socket::Unix(s.try_clone()?),
        })
    }
}

impl Read for Socket {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        match self {
            Socket::Tcp(s) => s.read(buf),
            Socket::Unix(s) => s.read(buf),
        }
    }
}

impl Write for Socket {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        match self {
            Socket::Tcp(s) => s.write(buf),
            Socket::Unix(s) => s.write(buf),
        }
    }

    fn flush(&mut self) -> std::io::Result<()> {
        match self {
            Socket::Tcp(s) => s.flush(),
            Socket::Unix(s) => s.flush(),
        }
    }
}

/// A connection to the daemon.
struct Client {
    reader: BufReader<Socket>,
    writer: Socket,
    next_id: u64,
    buf: String,
}

impl Client {
    fn connect(addr: &str, reply_timeout: Duration) -> anyhow::Result<Client> {
        let stream = Socket::connect(addr)?;
        stream.set_read_timeout(reply_timeout)?;
        Ok(Client {
            reader: BufReader::new(stream.try_clone()?),
            writer: stream,
            next_id: 1,
            buf: String::new(),
        })
    }

    /// Reads one line from the daemon into `self.buf`; `Ok(false)` when the read timed out.
    fn read_line(&mut self) -> anyhow::Result<bool> {
        self.buf.clear();
        let n = match Read::by_ref(&mut self.reader)
            .take(MAX_REPLY_LINE as u64 + 1)
            .read_line(&mut self.buf)
        {
            Ok(n) => n,
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                return Ok(false);
            }
            Err(e) => return Err(e).context("reading from dockd failed"),
        };
        if n == 0 {
            bail!("dockd closed the connection");
        }
        if n > MAX_REPLY_LINE {
            bail!("dockd sent a line longer than {MAX_REPLY_LINE} bytes; it is not a reply");
        }
        Ok(true)
    }

    /// The line just read, as an envelope.
    fn envelope(&self) -> anyhow::Result<Envelope<'_>> {
        let buf = &self.buf;
        serde_json::from_str(buf).with_context(|| {
            let mut end = buf.len().min(QUOTE_BYTES);
            while !buf.is_char_boundary(end) {
                end -= 1;
            }
            format!(
                "dockd sent a line that is not a JSON-RPC message ({} bytes): {:?}",
                buf.len(),
                &buf[..end]
            )
        })
    }

    /// Sends a request and returns its raw result text; a daemon error becomes a
    /// [`DaemonError`].
    fn call_raw(&mut self, method: &str, params: serde_json::Value) -> anyhow::Result<String> {
        let id = self.next_id;
        self.next_id += 1;
        let line = dock_api::rpc::request_line(id, method, Some(&params))?;
        self.writer
            .write_all(&line)
            .context("cannot send to dockd")?;
        loop {
            if !self.read_line()? {
                bail!("no answer from dockd to `{method}` in time");
            }
            let e = self.envelope()?;
            // Notifications may come before the answer; skip them.
            if e.method.is_some() {
                continue;
            }
            if let Some(err) = e.error {
                return Err(DaemonError(err).into());
            }
            return e
                .result
                .map(|r| r.get().to_string())
                .context("dockd's answer has neither result nor error");
        }
    }
}

/// A result as text (`--json`) or read into its type.
enum Answer<T> {
    /// `--json`: the daemon's result, as it sent it.
    Raw(String),
    /// The typed result.
    Typed(T),
}

/// One request to the daemon on a fresh connection; `wait` is how long the method itself may
/// take (on top of the usual reply margin). With `json` the result is printed as sent.
fn ask<T: DeserializeOwned>(
    conn: &Conn,
    method: &str,
    params: serde_json::Value,
    wait: Duration,
) -> anyhow::Result<Answer<T>> {
    let raw = Client::connect(&conn.addr, wait + REPLY_MARGIN)?.call_raw(method, params)?;
    if conn.json {
        return Ok(Answer::Raw(raw));
    }
    serde_json::from_str(&raw)
        .map(Answer::Typed)
        .with_context(|| format!("unexpected `{method}` result from dockd"))
}

/// One request to the daemon at `addr` on a fresh connection, its result read as `T`.
pub fn request<T: DeserializeOwned>(
    addr: &str,
    method: &str,
    params: serde_json::Value,
    wait: Duration,
) -> anyhow::Result<T> {
    let raw = Client::connect(addr, wait + REPLY_MARGIN)?.call_raw(method, params)?;
    serde_json::from_str(&raw).with_context(|| format!("unexpected `{method}` result from dockd"))
}

/// Prints the raw result line; `empty` says the result holds nothing to show (exit 1, the same
/// as the text output).
fn print_raw(out: &mut Out, raw: &str, empty: bool) -> anyhow::Result<ExitCode> {
    out.line(raw)?;
    Ok(if empty {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// `status`.
pub fn status(a: StatusArgs) -> anyhow::Result<ExitCode> {
    let mut out = Out::stdout();
    let s: Status = match ask(&a.conn, "status", json!({}), Duration::ZERO)? {
        Answer::Raw(raw) => return print_raw(&mut out, &raw, false),
        Answer::Typed(s) => s,
    };
    out.line(&format!(
        "dockd {}, up {:.1} s, stations: {}",
        s.version,
        s.uptime_s,
        s.stations.join(", ")
    ))?;
    let api = &s.api;
    out.line(&format!(
        "api: {} client(s), {} refused, {} requests, {} errors, {} notifications lost, {} reloads ({} rejected)",
        api.clients,
        api.refused,
        api.requests,
        api.errors,
        api.lost_notifications,
        api.reloads,
        api.reload_failures
    ))?;
    for sc in &s.scanners {
        print_scanner(&mut out, sc)?;
    }
    print_bridges(&mut out, &s)?;
    for (station, m) in &s.marker_health {
        out.line(&crate::health::marker_line(station, m))?;
    }
    Ok(ExitCode::SUCCESS)
}

/// `stations`.
pub fn stations(a: StationsArgs) -> anyhow::Result<ExitCode> {
    let params = match &a.station {
        Some(s) => json!({ "station": s }),
        None => json!({}),
    };
    let mut out = Out::stdout();
    let s: Stations = match ask(&a.conn, "stations", params, Duration::ZERO)? {
        Answer::Raw(raw) => {
            let empty = serde_json::from_str::<Stations>(&raw).is_ok_and(|s| s.stations.is_empty());
            return print_raw(&mut out, &raw, empty);
        }
        Answer::Typed(s) => s,
    };
    if s.stations.is_empty() {
        eprintln!("dockctl: no station detected yet (see `dockctl status`)");
        return Ok(ExitCode::from(1));
    }
    for st in &s.stations {
        print_station(&mut out, st)?;
    }
    Ok(ExitCode::SUCCESS)
}

/// `markers`.
pub fn markers(a: MarkersArgs) -> anyhow::Result<ExitCode> {
    let mut out = Out::stdout();
    let m: Markers = match ask(&a.conn, "markers", json!({}), Duration::ZERO)? {
        Answer::Raw(raw) => {
            let empty = serde_json::from_str::<Markers>(&raw).is_ok_and(|m| m.markers.is_empty());
            return print_raw(&mut out, &raw, empty);
        }
        Answer::Typed(m) => m,
    };
    if m.markers.is_empty() {
        eprintln!("dockctl: no marker in the latest scans");
        return Ok(ExitCode::from(1));
    }
    for m in &m.markers {
        out.line(&format!(
            "{}/{}  x {:>8.4} m  y {:>8.4} m  yaw {:>8.3} deg  scanner {}  age {} ms",
            m.station,
            m.marker,
            m.x,
            m.y,
            m.yaw.to_degrees(),
            m.scanner,
            m.age_ms
        ))?;
    }
    Ok(ExitCode::SUCCESS)
}

/// The `scan` request, with the hint `dockctl` users need when a scanner must be named.
pub fn scan_picture(addr: &str, scanner: Option<&str>) -> anyhow::Result<ScanPicture> {
    let params = match scanner {
        Some(s) => json!({ "scanner": s }),
        None => json!({}),
    };
    request(addr, "scan", params, Duration::ZERO).map_err(scanner_hint)
}

/// Turns the daemon's "name one with {"scanner": …}" into the flag that does it.
fn scanner_hint(e: anyhow::Error) -> anyhow::Error {
    let Some(DaemonError(err)) = e.downcast_ref::<DaemonError>() else {
        return e;
    };
    let names = match &err.data {
        Some(ErrorData::Scanners { scanners }) => scanners,
        _ => return e,
    };
    // An unknown name: the daemon's message already names it and the configured ones.
    if err.code != code::INVALID_PARAMS || names.len() < 2 || err.message.contains("unknown") {
        return e;
    }
    let hint = format!(
        "dockd has {} scanners ({}): name one with --scanner {}",
        names.len(),
        names.join(", "),
        names[0]
    );
    HintedDaemonError {
        hint,
        error: err.clone(),
    }
    .into()
}

/// Turns the daemon's "raise "timeout_ms"" (a JSON parameter) into the flag that does it.
fn timeout_hint(e: anyhow::Error) -> anyhow::Error {
    let Some(DaemonError(err)) = e.downcast_ref::<DaemonError>() else {
        return e;
    };
    if err.code != code::TIMEOUT || !err.message.contains("\"timeout_ms\"") {
        return e;
    }
    let hint = format!(
        "dockd: {} (error {})",
        err.message.replace("\"timeout_ms\"", "--timeout-ms"),
        err.code
    );
    HintedDaemonError {
        hint,
        error: err.clone(),
    }
    .into()
}

/// `scan`: the latest scan of a scanner, as the daemon's `scan` method gives it.
pub fn scan(a: ScanArgs) -> anyhow::Result<ExitCode> {
    let mut out = Out::stdout();
    if a.conn.json {
        let params = match &a.scanner {
            Some(s) => json!({ "scanner": s }),
            None => json!({}),
        };
        let raw = Client::connect(&a.conn.addr, REPLY_MARGIN)?
            .call_raw("scan", params)
            .map_err(scanner_hint)?;
        return print_raw(&mut out, &raw, false);
    }
    let p = scan_picture(&a.conn.addr, a.scanner.as_deref())?;
    print_picture(&mut out, &p)?;
    Ok(ExitCode::SUCCESS)
}

/// `verify`.
pub fn verify(a: VerifyArgs) -> anyhow::Result<ExitCode> {
    let params = json!({"station": a.station, "scans": a.scans, "timeout_ms": a.timeout_ms});
    let wait = Duration::from_millis(a.timeout_ms);
    let mut out = Out::stdout();
    let r: Verify = match ask(&a.conn, "verify", params, wait).map_err(timeout_hint)? {
        Answer::Raw(raw) => return print_raw(&mut out, &raw, false),
        Answer::Typed(r) => r,
    };
    out.line(&format!(
        "{}: {} detections in {} ms, markers {}, scanners {}",
        r.station,
        r.count,
        r.elapsed_ms,
        r.markers.join(","),
        r.scanners.join(",")
    ))?;
    for (label, c) in [("correction mean", &r.mean), ("std dev", &r.std)] {
        out.line(&format!(
            "  {label:<16} dx {:>8.4} m  dy {:>8.4} m  dyaw {:>7.3} deg",
            c.dx,
            c.dy,
            c.dyaw.to_degrees()
        ))?;
    }
    Ok(ExitCode::SUCCESS)
}

/// `teach`.
pub fn teach(a: TeachArgs) -> anyhow::Result<ExitCode> {
    let params = json!({"station": a.station, "scans": a.scans, "timeout_ms": a.timeout_ms});
    let wait = Duration::from_millis(a.timeout_ms);
    let mut out = Out::stdout();
    let t: Teach = match ask(&a.conn, "teach", params, wait).map_err(timeout_hint)? {
        Answer::Raw(raw) => return print_raw(&mut out, &raw, false),
        Answer::Typed(t) => t,
    };
    out.line(&format!(
        "# station {}: {} detections in {} ms, markers {}; std dev x {:.4} m, y {:.4} m, yaw {:.3} deg",
        t.station,
        t.count,
        t.elapsed_ms,
        t.markers.join(","),
        t.std.x,
        t.std.y,
        t.std.yaw_deg
    ))?;
    out.line(&format!(
        "# paste into the [[station]] table named {:?}:",
        t.station
    ))?;
    out.line(&t.toml)?;
    Ok(ExitCode::SUCCESS)
}

/// The token in `path` (or the default token file), for `auth`.
fn read_token(path: Option<PathBuf>) -> anyhow::Result<String> {
    let path = path.unwrap_or_else(|| {
        dock_config::defaults::token_file(std::env::var_os("RUNTIME_DIRECTORY").as_deref())
    });
    let text = std::fs::read_to_string(&path).with_context(|| {
        format!(
            "cannot read the API token from {} (dockd creates it at start; it is readable by \
             dockd's user and root only: try sudo, or pass --token-file)",
            path.display()
        )
    })?;
    let token = text.trim();
    if token.is_empty() {
        bail!("the API token file {} is empty", path.display());
    }
    Ok(token.to_string())
}

/// `reset`: `auth` with the token, then `reset`, on one connection.
pub fn reset(a: ResetArgs) -> anyhow::Result<ExitCode> {
    let mut out = Out::stdout();
    let token = read_token(a.token_file)?;
    let mut client = Client::connect(&a.conn.addr, REPLY_MARGIN)?;
    client.call_raw("auth", json!({"token": token}))?;
    let raw = client.call_raw("reset", json!({"station": a.station}))?;
    let answer = if a.conn.json {
        Answer::Raw(raw)
    } else {
        Answer::Typed(
            serde_json::from_str::<dock_api::method::reset::Reset>(&raw)
                .context("unexpected `reset` result from dockd")?,
        )
    };
    match answer {
        Answer::Raw(raw) => print_raw(&mut out, &raw, false),
        Answer::Typed(r) => {
            out.line(&format!("{}: filter reset", r.station))?;
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// A notification `watch` prints.
enum Note {
    Scan(DetectLine),
    Stations(Stations),
    Status(Box<Status>),
    Lost(Lost),
    Other,
}

impl Note {
    fn parse(method: &str, params: &str) -> anyhow::Result<Note> {
        let what = || format!("unexpected `{method}` notification from dockd");
        Ok(match method {
            "scan" => Note::Scan(serde_json::from_str(params).with_context(what)?),
            "stations" => Note::Stations(serde_json::from_str(params).with_context(what)?),
            "status" => Note::Status(serde_json::from_str(params).with_context(what)?),
            "lost" => Note::Lost(serde_json::from_str(params).with_context(what)?),
            _ => Note::Other,
        })
    }
}

/// `watch`: subscribe and print notifications until interrupted (or `--count`). A silent
/// scanner is no error: `watch` says so on stderr and keeps waiting.
pub fn watch(a: WatchArgs) -> anyhow::Result<ExitCode> {
    let mut c = Client::connect(&a.conn.addr, WATCH_SILENCE)?;
    c.call_raw("subscribe", json!({ "topics": a.topics }))?;
    let mut out = Out::stdout();
    let mut seen = 0u64;
    let mut silent_for = Duration::ZERO;
    while a.count.is_none_or(|n| seen < n) {
        if !c.read_line()? {
            silent_for += WATCH_SILENCE;
            eprintln!(
                "dockctl: no notification for {} s; still subscribed to {}, waiting (is the \
                 scanner streaming? see `dockctl status`)",
                silent_for.as_secs(),
                a.topics.join(",")
            );
            continue;
        }
        silent_for = Duration::ZERO;
        seen += 1;
        if a.conn.json {
            out.line(c.buf.trim_end())?;
            continue;
        }
        let e = c.envelope()?;
        let note = match (&e.method, e.params) {
            (Some(m), Some(p)) => Note::parse(m, p.get())?,
            _ => Note::Other,
        };
        print_note(&mut out, note, c.buf.trim_end())?;
    }
    Ok(ExitCode::SUCCESS)
}

fn print_note(out: &mut Out, note: Note, line: &str) -> anyhow::Result<()> {
    match note {
        Note::Scan(d) => {
            let stations: Vec<String> = d
                .stations
                .iter()
                .map(|s| {
                    format!(
                        "{} dx {:.4} dy {:.4} dyaw {:.3}deg",
                        s.station,
                        s.correction.dx,
                        s.correction.dy,
                        s.correction.dyaw.to_degrees()
                    )
                })
                .collect();
            out.line(&format!(
                "scan {} #{}  {} segments  {} markers  {}",
                d.scanner,
                d.scan_number,
                d.segments.len(),
                d.markers.len(),
                if stations.is_empty() {
                    "no station".to_string()
                } else {
                    stations.join("; ")
                }
            ))
        }
        Note::Stations(s) => {
            for st in &s.stations {
                print_station(out, st)?;
            }
            Ok(())
        }
        Note::Status(s) => {
            let line: Vec<String> = s
                .scanners
                .iter()
                .map(|s| format!("{} {} {:.1} Hz", s.name, s.state, s.scan_rate_hz))
                .collect();
            out.line(&format!("status: {}", line.join(", ")))
        }
        Note::Lost(l) => out.line(&format!(
            "(lost {} {} notifications; {} in total)",
            l.lost, l.topic, l.lost_total
        )),
        Note::Other => out.line(line),
    }
}
