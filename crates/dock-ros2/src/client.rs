//! The dockd side: a JSON-RPC client over newline-delimited TCP (or dockd's Unix socket, `[api]
//! socket`, when `--dockd` is a path) that authenticates (with the
//! token it reads from the token file at each connection, so a dockd started later or restarted
//! with a new token is found), subscribes to `scans` while detection is on, hands each detect
//! line to the ROS side as the contract's own type (`dock_contract`), and forwards odometry (`odometry`, a control
//! method). It reconnects with back-off, forever; dockd's refusals are logged, never fatal.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use dock_contract::json::DetectLine;
use futures::{SinkExt, StreamExt};
use serde::{Deserialize, Serialize};
use serde_json::value::RawValue;
use tokio::io::{AsyncRead, AsyncWrite};
use tokio::net::{TcpStream, UnixStream};
use tokio::sync::{mpsc, watch};
use tokio::time::Instant;
use tokio_util::codec::{Framed, LinesCodec};
use tokio_util::sync::CancellationToken;
use tracing::{info, warn};

use crate::limit::Every;

/// The longest line accepted from dockd. A detect line with many stations and faces is a few
/// kB, a `beams` notification of 2751 beams 22 kB (of the most a scan holds, 16 382 beams,
/// 131 kB); dockd's `scan` results (points of 2751 beams) stay under 1 MiB and are never asked
/// for.
pub const MAX_LINE: usize = 1 << 20;

/// First wait before reconnecting; doubled after each failure up to [`BACKOFF_MAX`].
pub const BACKOFF_MIN: Duration = Duration::from_millis(100);
/// Longest wait between attempts: a restarted dockd is found within this.
pub const BACKOFF_MAX: Duration = Duration::from_secs(2);

/// Without a readable token, the token file is tried again at most this often (while odometry
/// comes), on the same connection.
pub const REAUTH: Duration = Duration::from_secs(5);

/// How long `auth` and `subscribe` may take to answer before the connection is dropped.
pub const ANSWER_TIMEOUT: Duration = Duration::from_secs(5);

/// The longest token file read (a token is a line of a few dozen characters).
const MAX_TOKEN_FILE: u64 = 4096;

/// The `odometry` method's params: the twist in base_link, SI units.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct OdometryParams {
    /// m/s along x.
    pub vx: f64,
    /// m/s along y.
    pub vy: f64,
    /// rad/s about z.
    pub wz: f64,
    /// The odometry's header stamp as Unix seconds (the host's clock, as dockd's).
    pub time: f64,
}

/// Where dockd's API is: `[api] listen` or `[api] socket`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Endpoint {
    /// HOST:PORT over TCP.
    Tcp(SocketAddr),
    /// The path of dockd's Unix socket.
    Unix(PathBuf),
}

impl std::str::FromStr for Endpoint {
    type Err = String;

    /// A path (it starts with `/` or `.`) is the Unix socket; anything else must be IP:PORT.
    fn from_str(s: &str) -> Result<Self, String> {
        if dock_contract::endpoint::is_socket_path(s) {
            return Ok(Endpoint::Unix(PathBuf::from(s)));
        }
        s.parse().map(Endpoint::Tcp).map_err(|_| {
            format!("{s:?} is neither IP:PORT (e.g. 127.0.0.1:7070) nor the path of dockd's socket")
        })
    }
}

impl std::fmt::Display for Endpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Endpoint::Tcp(a) => write!(f, "{a}"),
            Endpoint::Unix(p) => write!(f, "{}", p.display()),
        }
    }
}

/// A connection to dockd over either transport.
trait Io: AsyncRead + AsyncWrite + Unpin + Send {}
impl<T: AsyncRead + AsyncWrite + Unpin + Send> Io for T {}

impl Endpoint {
    async fn connect(&self) -> std::io::Result<Box<dyn Io>> {
        match self {
            Endpoint::Tcp(a) => {
                let s = TcpStream::connect(a).await?;
                let _ = s.set_nodelay(true);
                Ok(Box::new(s))
            }
            Endpoint::Unix(p) => Ok(Box::new(UnixStream::connect(p).await?)),
        }
    }
}

/// What the client needs to run.
#[derive(Debug)]
pub struct Client {
    /// dockd's API.
    pub addr: Endpoint,
    /// The token file: read at each connection and sent with `auth` (odometry needs it).
    pub token_file: Option<PathBuf>,
    /// Detect lines go here; full means the ROS side is behind and the line is dropped.
    pub lines: mpsc::Sender<DetectLine>,
    /// Odometry to forward.
    pub odometry: mpsc::Receiver<OdometryParams>,
    /// Whether detection is on (subscribed to `scans`).
    pub active: watch::Receiver<bool>,
    /// Topics subscribed for the whole connection, whether detection is on or not (`beams`
    /// for the scanners' scans, `status` for diagnostics).
    pub topics: Vec<&'static str>,
    /// `beams` notifications go here; full means the ROS side is behind and the scan is
    /// dropped.
    pub beams: mpsc::Sender<dock_contract::beams::BeamsNote>,
    /// `status` notifications go here (the same when full).
    pub status: mpsc::Sender<crate::diagnostics::StatusView>,
}

/// Any message from dockd: a notification (`method`) or an answer (`id`).
#[derive(Debug, Deserialize)]
struct Incoming<'a> {
    #[serde(borrow, default)]
    method: Option<&'a str>,
    #[serde(borrow, default)]
    params: Option<&'a RawValue>,
    #[serde(default)]
    id: Option<u64>,
    #[serde(default)]
    error: Option<RpcError>,
}

#[derive(Debug, Deserialize)]
struct RpcError {
    code: i64,
    message: String,
}

/// JSON-RPC's "method not found".
const METHOD_NOT_FOUND: i64 = -32601;

/// Why a connection ended.
#[derive(Debug, thiserror::Error)]
enum Ended {
    #[error("connect to {addr}: {cause}")]
    Connect {
        addr: Endpoint,
        cause: std::io::Error,
    },
    #[error("connection lost: {0}")]
    Io(#[from] tokio_util::codec::LinesCodecError),
    #[error("dockd closed the connection")]
    Closed,
    #[error("dockd refused `{method}`: {message} (code {code})")]
    Refused {
        method: &'static str,
        code: i64,
        message: String,
    },
    #[error("no answer to `{0}` within {ANSWER_TIMEOUT:?}")]
    Timeout(&'static str),
    #[error("cancelled")]
    Cancelled,
    #[error("cannot encode the `{method}` request: {cause}")]
    Encode {
        method: &'static str,
        cause: serde_json::Error,
    },
}

type Conn = Framed<Box<dyn Io>, LinesCodec>;

/// Logs per kind of trouble, at most once per period each.
#[derive(Debug)]
struct Logs {
    odometry_unknown: Every,
    odometry_refused: Every,
    malformed: Every,
    behind: Every,
    token: Every,
    /// Odometry samples sent to dockd, and refused by it, since start.
    forwarded: u64,
    refused: u64,
}

impl Client {
    /// Runs until `shutdown`.
    pub async fn run(mut self, shutdown: CancellationToken) {
        let mut backoff = BACKOFF_MIN;
        let mut logs = Logs {
            odometry_unknown: Every::new(Duration::from_secs(60)),
            odometry_refused: Every::new(Duration::from_secs(10)),
            malformed: Every::new(Duration::from_secs(10)),
            behind: Every::new(Duration::from_secs(10)),
            token: Every::new(Duration::from_secs(60)),
            forwarded: 0,
            refused: 0,
        };
        let mut last_error = String::new();
        loop {
            let started = Instant::now();
            match self.session(&shutdown, &mut logs).await {
                Err(Ended::Cancelled) => return,
                Err(e) => {
                    let text = e.to_string();
                    if text != last_error {
                        warn!(dockd = %self.addr, cause = %text, "dockd: disconnected; retrying");
                        last_error = text;
                    }
                }
                Ok(()) => {}
            }
            if started.elapsed() > BACKOFF_MAX {
                backoff = BACKOFF_MIN;
            }
            tokio::select! {
                _ = shutdown.cancelled() => return,
                _ = tokio::time::sleep(backoff) => {}
            }
            backoff = (backoff * 2).min(BACKOFF_MAX);
        }
    }

    /// One connection, from connect to loss.
    async fn session(
        &mut self,
        shutdown: &CancellationToken,
        logs: &mut Logs,
    ) -> Result<(), Ended> {
        let addr = self.addr.clone();
        let stream = addr.connect().await.map_err(|cause| Ended::Connect {
            addr: addr.clone(),
            cause,
        })?;
        let mut conn = Framed::new(stream, LinesCodec::new_with_max_length(MAX_LINE));
        let mut next_id = 1u64;
        let mut authenticated = self.authenticate(&mut conn, &mut next_id, logs).await?;
        let mut tried = Instant::now();
        // Odometry queued while disconnected is too old to be of use.
        while self.odometry.try_recv().is_ok() {}
        let mut subscribed = false;
        info!(dockd = %addr, "dockd: connected");
        for topic in self.topics.clone() {
            let params = serde_json::json!({ "topics": [topic] });
            match call(&mut conn, &mut next_id, "subscribe", Some(params)).await {
                Ok(()) => info!(dockd = %addr, topic, "dockd: subscribed"),
                // An older dockd without the topic: the rest still works.
                Err(Ended::Refused { code, message, .. }) => {
                    warn!(dockd = %addr, topic, code, %message, "dockd refused the topic; its ROS topics stay silent")
                }
                Err(e) => return Err(e),
            }
        }
        loop {
            let want = *self.active.borrow_and_update();
            if want != subscribed {
                let method = if want { "subscribe" } else { "unsubscribe" };
                let params = serde_json::json!({ "topics": ["scans"] });
                call(&mut conn, &mut next_id, method, Some(params)).await?;
                subscribed = want;
                info!(dockd = %addr, subscribed, "dockd: scans {}", if want { "subscribed" } else { "unsubscribed" });
            }
            tokio::select! {
                _ = shutdown.cancelled() => return Err(Ended::Cancelled),
                changed = self.active.changed() => {
                    if changed.is_err() { return Err(Ended::Cancelled); }
                }
                odo = self.odometry.recv() => {
                    let Some(odo) = odo else { return Err(Ended::Cancelled) };
                    // The token file may appear later (dockd creates it at start).
                    if !authenticated && tried.elapsed() >= REAUTH {
                        authenticated = self.authenticate(&mut conn, &mut next_id, logs).await?;
                        tried = Instant::now();
                    }
                    let params = serde_json::json!({"vx": odo.vx, "vy": odo.vy, "wz": odo.wz, "time": odo.time});
                    send(&mut conn, &mut next_id, "odometry", Some(params)).await?;
                    logs.forwarded += 1;
                }
                text = conn.next() => {
                    let text = text.ok_or(Ended::Closed)??;
                    self.on_line(&text, subscribed, logs);
                }
            }
        }
    }

    /// Reads the token file and sends `auth`: true once authenticated, false without a
    /// readable token (logged); a token dockd refuses ends the session.
    async fn authenticate(
        &self,
        conn: &mut Conn,
        next_id: &mut u64,
        logs: &mut Logs,
    ) -> Result<bool, Ended> {
        let Some(path) = self.token_file.as_deref() else {
            return Ok(false);
        };
        match read_token(path) {
            Ok(token) => {
                let params = serde_json::json!({ "token": token });
                call(conn, next_id, "auth", Some(params)).await?;
                Ok(true)
            }
            Err(e) => {
                if let Some(suppressed) = logs.token.check(Instant::now()) {
                    warn!(cause = %format!("{e:#}"), suppressed,
                        "dockd: no token, not authenticated: odometry will be refused");
                }
                Ok(false)
            }
        }
    }

    /// One line from dockd outside `call`: a notification or an answer to `odometry`.
    fn on_line(&self, text: &str, subscribed: bool, logs: &mut Logs) {
        // Answers to `odometry` are the only answers read here; their results say nothing new.
        let now = Instant::now();
        let msg: Incoming<'_> = match serde_json::from_str(text) {
            Ok(m) => m,
            Err(e) => {
                if let Some(suppressed) = logs.malformed.check(now) {
                    warn!(cause = %e, suppressed, "dockd: unreadable line ignored");
                }
                return;
            }
        };
        match (msg.method, msg.params, msg.error) {
            (Some("scan"), Some(params), _) if subscribed => {
                match serde_json::from_str::<DetectLine>(params.get()) {
                    Ok(line) => {
                        if self.lines.try_send(line).is_err()
                            && let Some(suppressed) = logs.behind.check(now)
                        {
                            warn!(suppressed, "ROS side behind: detect line dropped");
                        }
                    }
                    Err(e) => {
                        if let Some(suppressed) = logs.malformed.check(now) {
                            warn!(cause = %e, suppressed, "dockd: scan notification not a detect line");
                        }
                    }
                }
            }
            (Some("beams"), Some(params), _) => {
                match serde_json::from_str::<dock_contract::beams::BeamsNote>(params.get()) {
                    Ok(note) => {
                        if self.beams.try_send(note).is_err()
                            && let Some(suppressed) = logs.behind.check(now)
                        {
                            warn!(suppressed, "ROS side behind: scan dropped");
                        }
                    }
                    Err(e) => {
                        if let Some(suppressed) = logs.malformed.check(now) {
                            warn!(cause = %e, suppressed, "dockd: beams notification not readable");
                        }
                    }
                }
            }
            (Some("status"), Some(params), _) => {
                match serde_json::from_str::<crate::diagnostics::StatusView>(params.get()) {
                    Ok(s) => {
                        let _ = self.status.try_send(s);
                    }
                    Err(e) => {
                        if let Some(suppressed) = logs.malformed.check(now) {
                            warn!(cause = %e, suppressed, "dockd: status notification not readable");
                        }
                    }
                }
            }
            (Some("lost"), Some(params), _) => {
                warn!(params = %params.get(), "dockd: notifications lost (bridge too slow)");
            }
            (None, _, Some(e)) if e.code == METHOD_NOT_FOUND => {
                if let Some(suppressed) = logs.odometry_unknown.check(now) {
                    warn!(code = e.code, message = %e.message, suppressed,
                        "dockd has no `odometry` method; odometry not forwarded (still trying)");
                }
            }
            (None, _, Some(e)) => {
                logs.refused += 1;
                if let Some(suppressed) = logs.odometry_refused.check(now) {
                    warn!(code = e.code, message = %e.message, id = ?msg.id, suppressed,
                        forwarded = logs.forwarded, refused = logs.refused,
                        "dockd refused odometry");
                }
            }
            _ => {}
        }
    }
}

/// Sends a request and returns its id.
async fn send(
    conn: &mut Conn,
    next_id: &mut u64,
    method: &'static str,
    params: Option<serde_json::Value>,
) -> Result<u64, Ended> {
    let id = *next_id;
    *next_id += 1;
    let mut line = dock_contract::rpc::request_line(id, method, params.as_ref())
        .map_err(|cause| Ended::Encode { method, cause })?;
    line.pop(); // the connection adds the newline
    conn.send(String::from_utf8_lossy(&line).into_owned())
        .await?;
    Ok(id)
}

/// Sends a request and waits for its answer, skipping notifications meanwhile (only used
/// before subscribing or for subscription changes, where losing a few scans is harmless).
async fn call(
    conn: &mut Conn,
    next_id: &mut u64,
    method: &'static str,
    params: Option<serde_json::Value>,
) -> Result<(), Ended> {
    let id = send(conn, next_id, method, params).await?;
    let deadline = Instant::now() + ANSWER_TIMEOUT;
    loop {
        let text = tokio::time::timeout_at(deadline, conn.next())
            .await
            .map_err(|_| Ended::Timeout(method))?
            .ok_or(Ended::Closed)??;
        let Ok(msg) = serde_json::from_str::<Incoming<'_>>(&text) else {
            continue;
        };
        if msg.id != Some(id) {
            continue;
        }
        return match msg.error {
            Some(e) => Err(Ended::Refused {
                method,
                code: e.code,
                message: e.message,
            }),
            None => Ok(()),
        };
    }
}

/// The token in the first line of `path`.
pub fn read_token(path: &Path) -> anyhow::Result<String> {
    use anyhow::Context as _;
    use std::io::Read;
    let mut text = String::new();
    std::fs::File::open(path)
        .and_then(|f| f.take(MAX_TOKEN_FILE).read_to_string(&mut text))
        .with_context(|| format!("token file {}", path.display()))?;
    let token = text.lines().next().unwrap_or("").trim().to_owned();
    anyhow::ensure!(!token.is_empty(), "token file {} is empty", path.display());
    Ok(token)
}

#[cfg(test)]
mod tests {
    use super::Endpoint;

    #[test]
    fn a_path_is_the_unix_socket_anything_else_must_be_ip_and_port() {
        assert_eq!(
            "127.0.0.1:7070".parse::<Endpoint>(),
            Ok(Endpoint::Tcp("127.0.0.1:7070".parse().unwrap()))
        );
        assert_eq!(
            "/run/dockd/api.sock".parse::<Endpoint>(),
            Ok(Endpoint::Unix("/run/dockd/api.sock".into()))
        );
        assert_eq!(
            "./api.sock".parse::<Endpoint>(),
            Ok(Endpoint::Unix("./api.sock".into()))
        );
        let err = "localhost".parse::<Endpoint>().unwrap_err();
        assert!(err.contains("IP:PORT") && err.contains("socket"), "{err}");
    }
}
