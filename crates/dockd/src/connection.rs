//! One API client: reads request lines, answers them, forwards the notifications it subscribed
//! to. Requests that wait for scans (`verify`, `teach`) run beside the loop, so a client keeps
//! receiving notifications and quick answers meanwhile; answers carry the request's id.
//!
//! Nothing here can slow the pipeline: notifications come from broadcast channels whose
//! senders never wait, and a client that falls behind loses its oldest notifications and gets
//! a `lost` notification saying how many.
//!
//! Nothing here can hold a slot or the shutdown either: a connection with no subscription and
//! no request in flight is closed after `api.idle_timeout_ms` (or earlier, when a new client
//! needs its place at `api.max_clients`), and every write races the shutdown token, so that a
//! client that does not read cannot delay SIGTERM. Control methods
//! ([`Method::needs_auth`]) need `auth` with the daemon's token first.

use std::net::SocketAddr;
use std::pin::Pin;
use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;

use bytes::Bytes;
use dock_api::method::auth::Auth;
use dock_api::method::subscribe::{Lost, Subscribed, Topic};
use dock_api::method::{Method, Reply};
use dock_api::rpc::{self, Id, RpcError, code};
use futures::stream::FuturesUnordered;
use futures::{Future, FutureExt, StreamExt};
use serde_json::Value;
use tokio::io::AsyncWriteExt;
use tokio::net::TcpStream;
use tokio::net::tcp::{OwnedReadHalf, OwnedWriteHalf};
use tokio::sync::broadcast::{
    self,
    error::{RecvError, TryRecvError},
};
use tokio::time::{Instant, Sleep};
use tokio_util::codec::FramedRead;
use tokio_util::sync::CancellationToken;
use tracing::{debug, info, warn};

use crate::codec::{Frame, LineCodec};
use crate::state::{BUSY, ClientSlot, Shared, log_now};
use crate::{cmd, limits};

type Pending = Pin<Box<dyn Future<Output = Option<Bytes>> + Send>>;

/// Why a connection ended early.
#[derive(Debug, thiserror::Error)]
pub enum ConnectionError {
    /// Reading or writing the socket failed.
    #[error("socket error: {0}")]
    Io(#[from] std::io::Error),
    /// The client did not read for [`limits::WRITE_TIMEOUT`].
    #[error("client did not read for {} s", limits::WRITE_TIMEOUT.as_secs())]
    WriteTimeout,
    /// A write was cut short because the daemon is stopping.
    #[error("daemon shutting down")]
    ShuttingDown,
}

/// A client connection and its subscriptions.
pub struct Connection {
    shared: Arc<Shared>,
    peer: SocketAddr,
    reader: FramedRead<OwnedReadHalf, LineCodec>,
    writer: OwnedWriteHalf,
    scans: Option<broadcast::Receiver<Bytes>>,
    stations: Option<broadcast::Receiver<Bytes>>,
    status: Option<broadcast::Receiver<Bytes>>,
    lost_total: u64,
    /// Notifications taken from a queue at once, written in one vectored write (reused).
    batch: Vec<Bytes>,
    pending: FuturesUnordered<Pending>,
    shutdown: CancellationToken,
    slot: Arc<ClientSlot>,
    authenticated: bool,
}

impl std::fmt::Debug for Connection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Connection")
            .field("peer", &self.peer)
            .finish_non_exhaustive()
    }
}

impl Connection {
    /// Wraps an accepted socket; `shutdown` ends it (and cuts its writes short), `slot` is its
    /// entry in [`Shared::clients`](crate::state::Shared::clients).
    pub fn new(
        shared: Arc<Shared>,
        socket: TcpStream,
        peer: SocketAddr,
        shutdown: CancellationToken,
        slot: Arc<ClientSlot>,
    ) -> Self {
        // Small answers should leave at once rather than wait for more bytes.
        let _ = socket.set_nodelay(true);
        let (r, w) = socket.into_split();
        let codec = LineCodec::new(shared.caps.max_line);
        Connection {
            shared,
            peer,
            reader: FramedRead::new(r, codec),
            writer: w,
            scans: None,
            stations: None,
            status: None,
            lost_total: 0,
            batch: Vec::with_capacity(limits::WRITE_BATCH),
            pending: FuturesUnordered::new(),
            shutdown,
            slot,
            authenticated: false,
        }
    }

    /// Serves the client until it hangs up, fails, idles out, is evicted, or the shutdown
    /// token fires.
    pub async fn run(mut self) -> Result<(), ConnectionError> {
        // Made once, not per turn of the loop: a fresh future each turn would register with the
        // token and unregister again for every notification forwarded.
        let shutdown = self.shutdown.clone();
        let cancelled = shutdown.cancelled();
        tokio::pin!(cancelled);
        let slot = self.slot.clone();
        let evicted = slot.evict.cancelled();
        tokio::pin!(evicted);
        let idle_timeout = self.shared.caps.idle_timeout;
        let idle = tokio::time::sleep(idle_timeout);
        tokio::pin!(idle);
        loop {
            let busy = self.busy();
            // In this order, so that a task woken for a `scan` notification polls one branch
            // and writes: with 100 subscribers, polling every branch on every wake-up was a
            // measurable part of the fan-out. Nothing starves: notifications come at most a
            // queue's worth at a time, and shutdown is seen as soon as the rest is idle (and
            // at once by a write that waits).
            tokio::select! {
                biased;
                r = recv(&mut self.scans) => self.forward(Topic::Scans, r).await?,
                r = recv(&mut self.stations) => self.forward(Topic::Stations, r).await?,
                r = recv(&mut self.status) => self.forward(Topic::Status, r).await?,
                Some(answer) = self.pending.next(), if !self.pending.is_empty() => {
                    if let Some(answer) = answer {
                        self.write(&answer).await?;
                    }
                    self.touch(&mut idle);
                }
                frame = self.reader.next() => {
                    match frame {
                        None => return Ok(()),
                        Some(Err(e)) => return Err(e.into()),
                        Some(Ok(frame)) => self.on_frame(frame).await?,
                    }
                    self.touch(&mut idle);
                }
                _ = &mut cancelled => {
                    self.answer_pending_at_shutdown().await;
                    return Ok(());
                }
                _ = &mut evicted => {
                    self.log_idle("idle client closed to make room for a new one");
                    return Ok(());
                }
                _ = &mut idle, if !busy => {
                    self.shared.api.idle_closed.fetch_add(1, Relaxed);
                    self.log_idle("idle client closed");
                    return Ok(());
                }
            }
        }
    }

    /// Whether the connection has a subscription or a request in flight (so is never idle).
    fn busy(&self) -> bool {
        self.scans.is_some()
            || self.stations.is_some()
            || self.status.is_some()
            || !self.pending.is_empty()
    }

    /// Restarts the idle clock after the client did something, and tells the accept loop.
    fn touch(&self, idle: &mut Pin<&mut Sleep>) {
        let now = Instant::now();
        idle.as_mut().reset(now + self.shared.caps.idle_timeout);
        let since = if self.busy() {
            BUSY
        } else {
            self.shared.since_start_ns(now)
        };
        self.slot.idle_since_ns.store(since, Relaxed);
    }

    fn log_idle(&self, what: &'static str) {
        if let Some(suppressed) = log_now(&self.shared.clients.log_idle, Instant::now()) {
            debug!(peer = %self.peer, suppressed, "{what}");
        }
    }

    /// At shutdown, each waiting `verify` / `teach` has already given up (its future races the
    /// same token) with -32004: the answers go out if the socket takes them at once or
    /// within [`limits::SHUTDOWN_WRITE_GRACE`], so that the client knows why it got no result.
    async fn answer_pending_at_shutdown(&mut self) {
        let deadline = Instant::now() + limits::SHUTDOWN_WRITE_GRACE;
        for _ in 0..self.pending.len() {
            let Some(Some(Some(answer))) = self.pending.next().now_or_never() else {
                continue;
            };
            let _ = tokio::time::timeout_at(deadline, self.writer.write_all(&answer)).await;
        }
    }

    /// Writes one whole line. The usual case is one `write` syscall that takes it all; only
    /// when the socket buffer is full does it wait (with a timer, and racing the shutdown
    /// token) for the rest.
    async fn write(&mut self, bytes: &[u8]) -> Result<(), ConnectionError> {
        let done = match self.writer.try_write(bytes) {
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => 0,
            Err(e) => return Err(e.into()),
        };
        let rest = &bytes[done..];
        if rest.is_empty() {
            return Ok(());
        }
        tokio::select! {
            r = tokio::time::timeout(limits::WRITE_TIMEOUT, self.writer.write_all(rest)) => match r {
                Ok(r) => Ok(r?),
                Err(_) => Err(ConnectionError::WriteTimeout),
            },
            _ = self.shutdown.cancelled() => Err(ConnectionError::ShuttingDown),
        }
    }

    async fn answer(
        &mut self,
        id: &Id,
        result: Result<Reply, RpcError>,
    ) -> Result<(), ConnectionError> {
        let line = answer_line(&self.shared, id, result);
        self.write(&line).await
    }

    async fn on_frame(&mut self, frame: Frame) -> Result<(), ConnectionError> {
        let line = match frame {
            Frame::Line(line) => line,
            Frame::TooLong => {
                let err = RpcError::new(
                    code::INVALID_REQUEST,
                    format!(
                        "request line longer than {} bytes (api.max_line_bytes); it was skipped \
                         up to its newline",
                        self.shared.caps.max_line
                    ),
                );
                return self.answer(&Value::Null, Err(err)).await;
            }
            Frame::NotUtf8 => {
                let err = RpcError::new(code::PARSE_ERROR, "request line is not UTF-8");
                return self.answer(&Value::Null, Err(err)).await;
            }
        };
        if line.trim().is_empty() {
            return Ok(());
        }
        let request = match rpc::parse_request(&line) {
            Ok(r) => r,
            Err((err, id)) => return self.answer(&id, Err(err)).await,
        };
        // A notification (no id) is carried out but never answered, not even with an error.
        let id = request.id;
        let command = match Method::parse(&request.method, request.params) {
            Ok(c) => c,
            Err(err) => match id {
                Some(id) => return self.answer(&id, Err(err)).await,
                None => return Ok(()),
            },
        };
        if let Some(suppressed) = log_now(&self.shared.clients.log_request, Instant::now()) {
            debug!(peer = %self.peer, method = %request.method, suppressed, "request");
        }
        let result = match command {
            Method::Auth(p) => self.auth(&p.token),
            c if c.needs_auth() && !self.authenticated => Err(self.unauthenticated(&c)),
            Method::Subscribe(p) => {
                for t in p.topics {
                    self.subscribe(t);
                }
                Ok(self.subscribed())
            }
            Method::Unsubscribe(p) => {
                for t in p.topics.unwrap_or_else(|| Topic::ALL.to_vec()) {
                    *self.slot(t) = None;
                }
                Ok(self.subscribed())
            }
            c if c.waits() => {
                if self.pending.len() >= limits::MAX_PENDING_PER_CLIENT {
                    Err(RpcError::new(
                        code::TOO_MANY_REQUESTS,
                        format!(
                            "{} requests already in flight on this connection; wait for their \
                             answers",
                            limits::MAX_PENDING_PER_CLIENT
                        ),
                    ))
                } else {
                    let shared = self.shared.clone();
                    let shutdown = self.shutdown.clone();
                    self.pending.push(Box::pin(async move {
                        let result = tokio::select! {
                            biased;
                            _ = shutdown.cancelled() => Err(RpcError::new(
                                code::SHUTTING_DOWN,
                                "the daemon is shutting down; the measurement was abandoned",
                            )),
                            r = cmd::execute(c, &shared) => r,
                        };
                        id.map(|id| answer_line(&shared, &id, result))
                    }));
                    return Ok(());
                }
            }
            c => cmd::execute(c, &self.shared).await,
        };
        match id {
            Some(id) => self.answer(&id, result).await,
            None => Ok(()),
        }
    }

    /// `auth`: a right token unlocks the control methods on this connection.
    fn auth(&mut self, offered: &str) -> Result<Reply, RpcError> {
        if self.shared.token.matches(offered) {
            self.authenticated = true;
            return Ok(Reply::Auth(Auth {
                authenticated: true,
            }));
        }
        self.shared.api.auth_failures.fetch_add(1, Relaxed);
        if let Some(suppressed) = log_now(&self.shared.clients.log_auth_failed, Instant::now()) {
            warn!(peer = %self.peer, suppressed, "auth with a wrong token");
        }
        Err(RpcError::new(
            code::AUTH_FAILED,
            format!(
                "wrong token; the token is the content of {} on the daemon's host ([api] \
                 token_file)",
                self.shared.token.path.display()
            ),
        ))
    }

    fn unauthenticated(&self, method: &Method) -> RpcError {
        self.shared.api.unauthenticated.fetch_add(1, Relaxed);
        if matches!(method, Method::Odometry(_)) {
            crate::state::lock(&self.shared.odometry).unauthenticated();
        }
        if let Some(suppressed) = log_now(&self.shared.clients.log_unauthenticated, Instant::now())
        {
            info!(peer = %self.peer, method = method.name(), suppressed,
                "control request refused, connection not authenticated");
        }
        RpcError::new(
            code::AUTH_REQUIRED,
            format!(
                "`{}` changes what dockd computes: call `auth` with {{\"token\": ...}} first on \
                 this connection; the token is the content of {} on the daemon's host \
                 ([api] token_file; dockctl reads it with --token-file)",
                method.name(),
                self.shared.token.path.display()
            ),
        )
    }

    fn slot(&mut self, t: Topic) -> &mut Option<broadcast::Receiver<Bytes>> {
        match t {
            Topic::Scans => &mut self.scans,
            Topic::Stations => &mut self.stations,
            Topic::Status => &mut self.status,
        }
    }

    fn subscribe(&mut self, t: Topic) {
        let topics = &self.shared.topics;
        let sender = match t {
            Topic::Scans => &topics.scans,
            Topic::Stations => &topics.stations,
            Topic::Status => &topics.status,
        };
        let rx = sender.subscribe();
        let slot = self.slot(t);
        if slot.is_none() {
            *slot = Some(rx);
        }
    }

    fn subscribed(&self) -> Reply {
        let mut topics = Vec::new();
        for (t, s) in [
            (Topic::Scans, &self.scans),
            (Topic::Stations, &self.stations),
            (Topic::Status, &self.status),
        ] {
            if s.is_some() {
                topics.push(t);
            }
        }
        Reply::Subscribed(Subscribed { subscribed: topics })
    }

    async fn forward(
        &mut self,
        t: Topic,
        r: Result<Bytes, RecvError>,
    ) -> Result<(), ConnectionError> {
        match r {
            Ok(line) => self.forward_batch(t, line).await,
            Err(RecvError::Lagged(n)) => self.lagged(t, n).await,
            Err(RecvError::Closed) => {
                *self.slot(t) = None;
                Ok(())
            }
        }
    }

    /// Writes `first` and whatever else the topic's queue already holds (at most
    /// [`limits::WRITE_BATCH`] in all) with one vectored write; a loss found on the way is
    /// reported after them.
    async fn forward_batch(&mut self, t: Topic, first: Bytes) -> Result<(), ConnectionError> {
        let mut batch = std::mem::take(&mut self.batch);
        batch.push(first);
        let mut lagged = None;
        if let Some(rx) = self.slot(t) {
            while batch.len() < limits::WRITE_BATCH {
                match rx.try_recv() {
                    Ok(line) => batch.push(line),
                    Err(TryRecvError::Lagged(n)) => {
                        lagged = Some(n);
                        break;
                    }
                    Err(TryRecvError::Empty | TryRecvError::Closed) => break,
                }
            }
        }
        let r = self.write_all_lines(&batch).await;
        batch.clear();
        self.batch = batch;
        r?;
        match lagged {
            Some(n) => self.lagged(t, n).await,
            None => Ok(()),
        }
    }

    /// Writes whole lines: one `writev` that usually takes them all; what it leaves goes out
    /// through [`Connection::write`] (which waits, with its timer and the shutdown token).
    async fn write_all_lines(&mut self, lines: &[Bytes]) -> Result<(), ConnectionError> {
        if let [one] = lines {
            return self.write(one).await;
        }
        let mut slices = [std::io::IoSlice::new(&[]); limits::WRITE_BATCH];
        for (s, l) in slices.iter_mut().zip(lines) {
            *s = std::io::IoSlice::new(l);
        }
        let n = lines.len().min(limits::WRITE_BATCH);
        let mut done = match self.writer.try_write_vectored(&slices[..n]) {
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => 0,
            Err(e) => return Err(e.into()),
        };
        for l in lines {
            if done >= l.len() {
                done -= l.len();
                continue;
            }
            let rest = l.slice(done..);
            done = 0;
            self.write(&rest).await?;
        }
        Ok(())
    }

    /// A subscriber that fell behind by `n` notifications: counted, and told.
    async fn lagged(&mut self, t: Topic, n: u64) -> Result<(), ConnectionError> {
        self.lost_total += n;
        self.shared.api.lost.fetch_add(n, Relaxed);
        if self.lost_total == n {
            info!(peer = %self.peer, topic = t.name(), lost = n, "slow subscriber losing notifications");
        }
        let note = rpc::notification(
            "lost",
            &Lost {
                topic: t.name().to_string(),
                lost: n,
                lost_total: self.lost_total,
            },
        );
        self.write(&note).await
    }
}

fn answer_line(shared: &Shared, id: &Id, result: Result<Reply, RpcError>) -> Bytes {
    shared.api.requests.fetch_add(1, Relaxed);
    match result {
        Ok(v) => rpc::response(id, &v),
        Err(e) => {
            shared.api.errors.fetch_add(1, Relaxed);
            rpc::error_response(id, &e)
        }
    }
}

async fn recv(rx: &mut Option<broadcast::Receiver<Bytes>>) -> Result<Bytes, RecvError> {
    match rx {
        Some(rx) => rx.recv().await,
        None => std::future::pending().await,
    }
}

/// Logs how a connection ended: a hang-up or a shutdown is normal; the rest is a warning,
/// rate-limited like every line a client can cause.
pub fn log_end(shared: &Shared, peer: SocketAddr, r: Result<(), ConnectionError>) {
    let now = Instant::now();
    match r {
        Ok(()) | Err(ConnectionError::ShuttingDown) => {
            if let Some(suppressed) = log_now(&shared.clients.log_idle, now) {
                debug!(%peer, suppressed, "client disconnected");
            }
        }
        Err(e) => {
            if let Some(suppressed) = log_now(&shared.clients.log_dropped, now) {
                warn!(%peer, cause = %e, suppressed, "client dropped");
            }
        }
    }
}
