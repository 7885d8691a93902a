//! The HTTP server (`[http]`): the commissioning page (`GET /`), its live stream
//! (`GET /events`, server-sent events) and the Prometheus exposition (`GET /metrics`). The
//! JSON-RPC API stays the API; this server only shows what dockd sees.
//!
//! axum routes the requests; hyper's HTTP/1 connection, configured here, enforces the limits
//! an outsider could otherwise stretch:
//! - `http.max_clients` connections at once; at the cap the connection idle longest (no
//!   request being answered, no live stream) is closed for the new one, and only when every
//!   connection is busy is the new one answered 503 and closed;
//! - only requests whose `Host` is the listen address, `localhost`, `127.0.0.1`, `[::1]` or a
//!   name of `http.allowed_hosts` are answered; any other gets 421, so that a page of another
//!   site whose DNS name was rebound to this host cannot read it;
//! - every answer carries a strict `Content-Security-Policy` ([`CSP`]: the page's script and
//!   style only from this server, its stream only from this server, no frames, no forms) and
//!   `X-Content-Type-Options: nosniff`;
//! - `http.max_header_bytes` of request head (hyper answers 431 beyond it) and at most
//!   [`MAX_HEADERS`] header lines;
//! - `http.request_timeout_ms` for the head to arrive (a slow or idle client is disconnected)
//!   and for a page or scrape to be answered (408); and on every connection, the live stream
//!   included, for a write to make progress: a client that stops reading is disconnected once
//!   its socket buffer has been full that long (counted as `stalled`);
//! - request bodies are never read (every route is a GET);
//! - each connection's kernel send buffer is [`crate::accept::CLIENT_SEND_BUFFER`], and a
//!   live stream holds one frame at a time, never a queue.
//!
//! Nothing here runs on the pipeline's task: the live frames are built by [`live`]'s own task
//! from what the pipeline already keeps (`Shared::scanners[i].latest_scan`), at most
//! [`live::FRAME_PERIOD`] apart and only while a page is open.

mod health_metrics;
pub mod live;
pub mod metrics;

use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::atomic::Ordering::Relaxed;
use std::sync::atomic::{AtomicU64, AtomicUsize};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use axum::Extension;
use axum::Router;
use axum::extract::{Request, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use dock_config::HttpConfig;
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::service::TowerToHyperService;
use tokio::io::AsyncWriteExt;
use tokio::net::{TcpListener, TcpStream};
use tokio::time::Instant;
use tokio_io_timeout::TimeoutStream;
use tokio_util::sync::CancellationToken;
use tokio_util::task::TaskTracker;
use tower_http::timeout::TimeoutLayer;
use tracing::{debug, warn};

use crate::state::{Shared, lock};

/// Most header lines in a request head; a browser sends about 15. More is answered 431.
pub const MAX_HEADERS: usize = 64;

/// How long a refused client gets to receive its 503.
const REFUSE_WRITE_TIMEOUT: Duration = Duration::from_millis(100);

/// The commissioning page, served as it is; its script and style come from this server too
/// (`/page.js`, `/page.css`), so that [`CSP`] needs no inline exception.
pub const PAGE: &str = include_str!("page.html");

/// The page's script.
pub const PAGE_JS: &str = include_str!("page.js");

/// The page's style.
pub const PAGE_CSS: &str = include_str!("page.css");

/// The `Content-Security-Policy` of every answer: nothing by default; script, style and the
/// live stream from this server only; the page's empty icon as a data URL; never inside a
/// frame; no forms, no `<base>`.
pub const CSP: &str = "default-src 'none'; script-src 'self'; style-src 'self'; \
                       connect-src 'self'; img-src data:; base-uri 'none'; form-action 'none'; \
                       frame-ancestors 'none'";

/// What every handler shares.
#[derive(Clone, Debug)]
struct App {
    shared: Arc<Shared>,
    live: live::Hub,
    metrics: Arc<metrics::Exposition>,
}

/// Logs where the server listens, with a warning when that is not loopback: the page and the
/// metrics have no authentication.
pub fn announce(addr: SocketAddr) {
    if addr.ip().is_loopback() {
        tracing::info!(http = %addr, "commissioning page and /metrics");
    } else {
        warn!(http = %addr, "http server bound to a non-loopback address: the commissioning \
            page and /metrics are unauthenticated and visible to that network");
    }
}

/// Serves HTTP on `listener` until `shutdown` fires; every task it starts is on `tracker`.
pub async fn run(
    shared: Arc<Shared>,
    listener: TcpListener,
    config: HttpConfig,
    tracker: TaskTracker,
    shutdown: CancellationToken,
) {
    let live = live::Hub::new();
    tracker.spawn(live::produce(
        shared.clone(),
        live.clone(),
        shutdown.clone(),
    ));
    let app = App {
        metrics: Arc::new(metrics::Exposition::new(shared.clone())),
        shared: shared.clone(),
        live,
    };
    let hosts = Arc::new(Hosts::new(shared.http_listen, &config.allowed_hosts));
    let router = router(app, config.request_timeout, hosts);
    let conns = Arc::new(Mutex::new(Conns::new(shared.started)));
    let mut refusals = crate::util::Repeats::default();
    let mut failures = crate::util::Repeats::default();
    while let Some((socket, peer)) =
        crate::accept::accept_next(&listener, &shutdown, "http", &mut failures).await
    {
        let h = &shared.http;
        let full = h.clients.load(Relaxed) >= config.max_clients;
        if full && lock(&conns).evict_longest_idle() {
            h.evicted.fetch_add(1, Relaxed);
        } else if full {
            h.refused.fetch_add(1, Relaxed);
            if let Some(suppressed) = refusals.check(Instant::now()) {
                warn!(%peer, max_clients = config.max_clients, suppressed, "http client refused, too many clients");
            }
            tracker.spawn(refuse(socket));
            continue;
        }
        if let Err(e) = crate::accept::limit_send_buffer(&socket) {
            warn!(%peer, cause = %e, "http: cannot set up client socket");
            continue;
        }
        h.clients.fetch_add(1, Relaxed);
        h.accepted.fetch_add(1, Relaxed);
        let token = shutdown.child_token();
        let activity = Arc::new(Activity::default());
        let id = lock(&conns).add(token.clone(), activity.clone());
        let guard = ClientGuard(shared.clone(), conns.clone(), id);
        // The connection's activity reaches its requests as an extension (see `track`).
        let router = router.clone().layer(Extension(activity));
        tracker.spawn(serve(guard, socket, peer, router, config.clone(), token));
    }
}

/// What one connection is doing: requests being answered and live streams open (`busy`), and
/// when it was last busy (ns since the daemon started).
#[derive(Debug, Default)]
pub(crate) struct Activity {
    busy: AtomicUsize,
    idle_since_ns: AtomicU64,
}

/// Marks its connection busy while it lives: a request being answered, or a live stream.
#[derive(Debug)]
pub(crate) struct Busy(Arc<Activity>, tokio::time::Instant);

impl Busy {
    pub(crate) fn new(a: &Arc<Activity>, base: tokio::time::Instant) -> Busy {
        a.busy.fetch_add(1, Relaxed);
        Busy(a.clone(), base)
    }
}

impl Drop for Busy {
    fn drop(&mut self) {
        let ns = Instant::now().saturating_duration_since(self.1).as_nanos() as u64;
        self.0.idle_since_ns.store(ns, Relaxed);
        self.0.busy.fetch_sub(1, Relaxed);
    }
}

/// The open connections, for eviction at `http.max_clients`.
#[derive(Debug)]
struct Conns {
    base: Instant,
    next: u64,
    open: HashMap<u64, (CancellationToken, Arc<Activity>)>,
}

impl Conns {
    fn new(base: Instant) -> Self {
        Conns {
            base,
            next: 0,
            open: HashMap::new(),
        }
    }

    fn add(&mut self, token: CancellationToken, activity: Arc<Activity>) -> u64 {
        let ns = Instant::now()
            .saturating_duration_since(self.base)
            .as_nanos() as u64;
        activity.idle_since_ns.store(ns, Relaxed);
        self.next += 1;
        self.open.insert(self.next, (token, activity));
        self.next
    }

    /// Closes the connection that has been idle longest (none busy); false when all are busy.
    fn evict_longest_idle(&mut self) -> bool {
        let idle = self
            .open
            .iter()
            .filter(|(_, (_, a))| a.busy.load(Relaxed) == 0)
            .min_by_key(|(_, (_, a))| a.idle_since_ns.load(Relaxed))
            .map(|(id, _)| *id);
        match idle.and_then(|id| self.open.remove(&id)) {
            Some((token, _)) => {
                token.cancel();
                true
            }
            None => false,
        }
    }
}

/// Marks the connection busy while its request is answered.
async fn track(State(base): State<Instant>, request: Request, next: Next) -> Response {
    let busy = request
        .extensions()
        .get::<Arc<Activity>>()
        .map(|a| Busy::new(a, base));
    let response = next.run(request).await;
    drop(busy);
    response
}

/// The `Host` names the server answers to (lowercase, without port or brackets).
#[derive(Debug)]
struct Hosts(Vec<String>);

impl Hosts {
    fn new(listen: Option<SocketAddr>, allowed: &[String]) -> Hosts {
        let mut names: Vec<String> = ["localhost", "127.0.0.1", "::1"].map(String::from).to_vec();
        if let Some(l) = listen.filter(|l| !l.ip().is_unspecified()) {
            names.push(l.ip().to_string());
        }
        names.extend(allowed.iter().map(|h| host_name(h).to_string()));
        Hosts(names)
    }

    fn allows(&self, host: &str) -> bool {
        let name = host_name(host).to_ascii_lowercase();
        self.0.contains(&name)
    }
}

/// The name of a `Host` value: without `:port`, and an IPv6 address without its brackets.
fn host_name(host: &str) -> &str {
    let host = host.trim();
    if let Some(rest) = host.strip_prefix('[') {
        return rest.split(']').next().unwrap_or("");
    }
    host.split(':').next().unwrap_or("")
}

/// Answers 421 to a request whose `Host` the server does not answer to (or that has none).
async fn check_host(State(hosts): State<Arc<Hosts>>, request: Request, next: Next) -> Response {
    let host = request
        .headers()
        .get(header::HOST)
        .and_then(|h| h.to_str().ok())
        .or_else(|| request.uri().authority().map(|a| a.as_str()));
    match host {
        Some(h) if hosts.allows(h) => next.run(request).await,
        _ => (
            StatusCode::MISDIRECTED_REQUEST,
            "this server answers only its own host names (the listen address, localhost, \
             http.allowed_hosts)\n",
        )
            .into_response(),
    }
}

/// The security headers every answer carries.
async fn secure(response: Response) -> Response {
    let mut response = response;
    let h = response.headers_mut();
    h.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static(CSP),
    );
    h.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    h.insert(
        header::REFERRER_POLICY,
        HeaderValue::from_static("no-referrer"),
    );
    response
}

/// The routes, with the request timeout on everything but the live stream (which lasts as
/// long as the page is open) and the request counters on everything.
fn router(app: App, timeout: Duration, hosts: Arc<Hosts>) -> Router {
    let answered = Router::new()
        .route("/", get(page))
        .route("/page.js", get(page_js))
        .route("/page.css", get(page_css))
        .route("/metrics", get(metrics::handler))
        .layer(TimeoutLayer::with_status_code(
            StatusCode::REQUEST_TIMEOUT,
            timeout,
        ));
    Router::new()
        .route("/events", get(live::events))
        .merge(answered)
        .fallback(not_found)
        .layer(axum::middleware::from_fn_with_state(
            app.shared.started,
            track,
        ))
        .layer(axum::middleware::from_fn_with_state(hosts, check_host))
        .layer(axum::middleware::map_response(secure))
        .layer(axum::middleware::map_response_with_state(
            app.shared.clone(),
            count,
        ))
        .with_state(app)
}

/// Counts every answer, and the error answers apart.
async fn count(State(shared): State<Arc<Shared>>, response: Response) -> Response {
    shared.http.requests.fetch_add(1, Relaxed);
    if response.status() == StatusCode::MISDIRECTED_REQUEST {
        shared.http.misdirected.fetch_add(1, Relaxed);
    }
    if response.status().is_client_error() || response.status().is_server_error() {
        shared.http.errors.fetch_add(1, Relaxed);
    }
    response
}

/// One connection, served by hyper with the configured limits until it ends or `token` fires.
async fn serve(
    _guard: ClientGuard,
    socket: TcpStream,
    peer: SocketAddr,
    router: Router,
    config: HttpConfig,
    token: CancellationToken,
) {
    let shared = _guard.0.clone();
    let mut builder = hyper::server::conn::http1::Builder::new();
    builder
        .timer(TokioTimer::new())
        .header_read_timeout(config.request_timeout)
        .max_buf_size(config.max_header_bytes)
        .max_headers(MAX_HEADERS);
    // A write that cannot go on for `request_timeout` (the client stopped reading, its
    // receive window and our send buffer are full) fails the connection.
    let mut socket = TimeoutStream::new(socket);
    socket.set_write_timeout(Some(config.request_timeout));
    let io = TokioIo::new(Box::pin(socket));
    let conn = builder.serve_connection(io, TowerToHyperService::new(router));
    tokio::select! {
        r = conn => if let Err(e) = r {
            shared.http.connection_errors.fetch_add(1, Relaxed);
            if stalled(&e) {
                shared.http.stalled.fetch_add(1, Relaxed);
            }
            debug!(%peer, cause = %e, "http connection ended with an error");
        },
        // Dropping the connection closes it; a live stream has nothing to finish.
        _ = token.cancelled() => {}
    }
}

/// Whether hyper's error is the write timeout of [`TimeoutStream`]: the client stopped reading.
fn stalled(e: &hyper::Error) -> bool {
    let mut source = std::error::Error::source(e);
    while let Some(s) = source {
        if let Some(io) = s.downcast_ref::<std::io::Error>() {
            return io.kind() == std::io::ErrorKind::TimedOut;
        }
        source = s.source();
    }
    false
}

/// A 503 to a client over the cap, written without waiting for its request.
async fn refuse(mut socket: TcpStream) {
    const BODY: &str = "too many clients (http.max_clients)\n";
    let answer = format!(
        "HTTP/1.1 503 Service Unavailable\r\ncontent-type: text/plain\r\ncontent-length: {}\r\n\
         connection: close\r\nretry-after: 5\r\ncontent-security-policy: {CSP}\r\n\
         x-content-type-options: nosniff\r\n\r\n{BODY}",
        BODY.len()
    );
    let _ = tokio::time::timeout(REFUSE_WRITE_TIMEOUT, socket.write_all(answer.as_bytes())).await;
}

/// The commissioning page.
async fn page() -> Response {
    (
        [
            (header::CONTENT_TYPE, "text/html; charset=utf-8"),
            (header::CACHE_CONTROL, "no-cache"),
        ],
        PAGE,
    )
        .into_response()
}

/// The page's script.
async fn page_js() -> Response {
    (
        [
            (header::CONTENT_TYPE, "text/javascript; charset=utf-8"),
            (header::CACHE_CONTROL, "no-cache"),
        ],
        PAGE_JS,
    )
        .into_response()
}

/// The page's style.
async fn page_css() -> Response {
    (
        [
            (header::CONTENT_TYPE, "text/css; charset=utf-8"),
            (header::CACHE_CONTROL, "no-cache"),
        ],
        PAGE_CSS,
    )
        .into_response()
}

/// Any other path.
async fn not_found() -> Response {
    (
        StatusCode::NOT_FOUND,
        "not found: dockd serves / (the commissioning page, with /page.js and /page.css), \
         /events and /metrics\n",
    )
        .into_response()
}

/// Decrements the connection count and forgets the connection however it ends.
struct ClientGuard(Arc<Shared>, Arc<Mutex<Conns>>, u64);

impl Drop for ClientGuard {
    fn drop(&mut self) {
        lock(&self.1).open.remove(&self.2);
        self.0.http.clients.fetch_sub(1, Relaxed);
    }
}
