//! The HTTP server (`[http]`): the commissioning page (`GET /`), its live stream
//! (`GET /events`, server-sent events) and the Prometheus exposition (`GET /metrics`). The
//! JSON-RPC API stays the API; this server only shows what dockd sees.
//!
//! axum routes the requests; hyper's HTTP/1 connection, configured here, enforces the limits
//! an outsider could otherwise stretch:
//! - `http.max_clients` connections at once; one more is answered 503 and closed;
//! - `http.max_header_bytes` of request head (hyper answers 431 beyond it) and at most
//!   [`MAX_HEADERS`] header lines;
//! - `http.request_timeout_ms` for the head to arrive (a slow or idle client is disconnected)
//!   and for a page or scrape to be answered (408); and on every connection, the live stream
//!   included, for a write to make progress: a client that stops reading is disconnected once
//!   its socket buffer has been full that long (counted as `stalled`);
//! - request bodies are never read (every route is a GET);
//! - each connection's kernel send buffer is [`crate::server::CLIENT_SEND_BUFFER`], and a
//!   live stream holds one frame at a time, never a queue.
//!
//! Nothing here runs on the pipeline's task: the live frames are built by [`live`]'s own task
//! from what the pipeline already keeps (`Shared::scanners[i].latest_scan`), at most
//! [`live::FRAME_PERIOD`] apart and only while a page is open.

mod health_metrics;
pub mod live;
pub mod metrics;

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;
use std::time::Duration;

use axum::Router;
use axum::extract::State;
use axum::http::{StatusCode, header};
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

use crate::state::Shared;

/// Most header lines in a request head; a browser sends about 15. More is answered 431.
pub const MAX_HEADERS: usize = 64;

/// How long a refused client gets to receive its 503.
const REFUSE_WRITE_TIMEOUT: Duration = Duration::from_millis(100);

/// The commissioning page, served as it is: one file, no external resources.
pub const PAGE: &str = include_str!("page.html");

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
    let router = router(app, config.request_timeout);
    let mut refusals = crate::state::Repeats::default();
    while let Some((socket, peer)) = crate::server::accept_next(&listener, &shutdown, "http").await
    {
        let h = &shared.http;
        if h.clients.load(Relaxed) >= config.max_clients {
            h.refused.fetch_add(1, Relaxed);
            if let Some(suppressed) = refusals.check(Instant::now()) {
                warn!(%peer, max_clients = config.max_clients, suppressed, "http client refused, too many clients");
            }
            tracker.spawn(refuse(socket));
            continue;
        }
        if let Err(e) = crate::server::limit_send_buffer(&socket) {
            warn!(%peer, cause = %e, "http: cannot set up client socket");
            continue;
        }
        h.clients.fetch_add(1, Relaxed);
        h.accepted.fetch_add(1, Relaxed);
        let guard = ClientGuard(shared.clone());
        tracker.spawn(serve(
            guard,
            socket,
            peer,
            router.clone(),
            config.clone(),
            shutdown.child_token(),
        ));
    }
}

/// The routes, with the request timeout on everything but the live stream (which lasts as
/// long as the page is open) and the request counters on everything.
fn router(app: App, timeout: Duration) -> Router {
    let answered = Router::new()
        .route("/", get(page))
        .route("/metrics", get(metrics::handler))
        .layer(TimeoutLayer::with_status_code(
            StatusCode::REQUEST_TIMEOUT,
            timeout,
        ));
    Router::new()
        .route("/events", get(live::events))
        .merge(answered)
        .fallback(not_found)
        .layer(axum::middleware::map_response_with_state(
            app.shared.clone(),
            count,
        ))
        .with_state(app)
}

/// Counts every answer, and the error answers apart.
async fn count(State(shared): State<Arc<Shared>>, response: Response) -> Response {
    shared.http.requests.fetch_add(1, Relaxed);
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
         connection: close\r\nretry-after: 5\r\n\r\n{BODY}",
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

/// Any other path.
async fn not_found() -> Response {
    (
        StatusCode::NOT_FOUND,
        "not found: dockd serves / (the commissioning page), /events and /metrics\n",
    )
        .into_response()
}

/// Decrements the connection count however the connection ends.
struct ClientGuard(Arc<Shared>);

impl Drop for ClientGuard {
    fn drop(&mut self) {
        self.0.http.clients.fetch_sub(1, Relaxed);
    }
}
