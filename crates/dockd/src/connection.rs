//! One API client: reads request lines, answers them, forwards the notifications it subscribed
//! to. Requests that wait for scans (`verify`, `teach`) run beside the loop, so a client keeps
//! receiving notifications and quick answers meanwhile; answers carry the request's id.
//!
//! Nothing here can slow the pipeline: notifications are written by their publisher
//! ([`crate::fanout`]) straight to the socket when it takes them; only what the socket did not
//! take is left in the connection's outlet for this task to write, and a client that falls
//! behind loses its oldest notifications and gets a `lost` notification saying how many.
//!
//! Nothing here can hold a slot or the shutdown either: a connection with no subscription and
//! no request in flight is closed after `api.idle_timeout_ms` (or earlier, when a new client
//! needs its place at `api.max_clients`), and every write races the shutdown token, so that a
//! client that does not read cannot delay SIGTERM. Control methods
//! ([`Method::needs_auth`]) need `auth` with the daemon's token first.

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
use tokio::time::{Instant, Sleep};
use tokio_util::codec::FramedRead;
use tokio_util::sync::CancellationToken;
use tracing::{debug, info, warn};

use crate::codec::{Frame, LineCodec};
use crate::fanout::{Outlet, index};
use crate::state::{BUSY, ClientSlot, Shared, log_now};
use crate::stream::{Peer, ReadHalf, Stream, WriteHalf};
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
    peer: Peer,
    reader: FramedRead<ReadHalf, LineCodec>,
    /// The writing side, shared with the publishers: every line goes through it.
    outlet: Arc<Outlet>,
    /// Subscribed topics, by [`index`].
    topics: [bool; Topic::ALL.len()],
    lost_total: u64,
    /// Lines taken from the outlet at once, written in one vectored write (reused).
    batch: Vec<Bytes>,
    pending: FuturesUnordered<Pending>,
    shutdown: CancellationToken,
    slot: Arc<ClientSlot>,
    authenticated: bool,
    /// This connection's identity as an odometry sender (`cmd::odometry::connection_id`).
    odometry_id: u64,
    /// After a wrong token, no `auth` is checked before this instant.
    auth_pause_until: Option<Instant>,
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
        socket: Stream,
        peer: Peer,
        shutdown: CancellationToken,
        slot: Arc<ClientSlot>,
    ) -> Self {
        let (r, w) = socket.into_split();
        let codec = LineCodec::new(shared.caps.max_line);
        Connection {
            peer,
            reader: FramedRead::new(r, codec),
            outlet: Outlet::new(w, shared.caps.subscriber_queue),
            topics: [false; Topic::ALL.len()],
            lost_total: 0,
            batch: Vec::with_capacity(MAX_LINES),
            pending: FuturesUnordered::new(),
            shutdown,
            slot,
            authenticated: false,
            odometry_id: cmd::odometry::connection_id(),
            auth_pause_until: None,
            shared,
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
        let outlet = self.outlet.clone();
        loop {
            let busy = self.busy();
            // Notifications reach this task only when the fan-out could not write them (the
            // socket was full): then it writes what is left, waiting, before anything else.
            tokio::select! {
                biased;
                _ = outlet.wake.notified() => self.drain().await?,
                Some(answer) = self.pending.next(), if !self.pending.is_empty() => {
                    if let Some(answer) = answer {
                        self.write(answer).await?;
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
        self.topics.contains(&true) || !self.pending.is_empty()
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
            // Cut short, a line may be half written: nothing more may follow it.
            if !self.outlet.answer(answer)
                && !matches!(
                    tokio::time::timeout_at(deadline, self.write_queued()).await,
                    Ok(Ok(()))
                )
            {
                return;
            }
        }
    }

    /// Writes one whole answer. The usual case is one `write` syscall that takes it all; only
    /// when the socket is full (or the outlet holds notifications the fan-out left) does it
    /// wait, writing what is queued before it.
    async fn write(&mut self, line: Bytes) -> Result<(), ConnectionError> {
        if self.outlet.answer(line) {
            return Ok(());
        }
        self.drain().await
    }

    /// Writes what the outlet holds until it is empty (and the fan-out writes again), with
    /// [`limits::WRITE_TIMEOUT`] and racing the shutdown token.
    async fn drain(&mut self) -> Result<(), ConnectionError> {
        let shutdown = self.shutdown.clone();
        tokio::select! {
            r = self.write_queued() => r,
            _ = shutdown.cancelled() => Err(ConnectionError::ShuttingDown),
        }
    }

    /// Takes the outlet's lines a batch at once, with a `lost` notification after them for
    /// each topic that lost some, and writes them.
    async fn write_queued(&mut self) -> Result<(), ConnectionError> {
        let mut batch = std::mem::take(&mut self.batch);
        let r = loop {
            batch.clear();
            let Some(taken) = self.outlet.take(&mut batch, limits::WRITE_BATCH) else {
                break Ok(());
            };
            for (t, n) in taken.lost() {
                batch.push(self.lost_note(t, n));
            }
            if let Err(e) = write_lines(self.outlet.writer(), &batch).await {
                break Err(e);
            }
        };
        batch.clear();
        self.batch = batch;
        r
    }

    async fn answer(
        &mut self,
        id: &Id,
        result: Result<Reply, RpcError>,
    ) -> Result<(), ConnectionError> {
        let line = answer_line(&self.shared, id, result);
        self.write(line).await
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
            Method::Odometry(p) => {
                cmd::odometry::execute(p, &self.shared, self.odometry_id).map(Reply::Odometry)
            }
            Method::Subscribe(p) => return self.subscribe(id, &p.topics).await,
            Method::Unsubscribe(p) => {
                for t in p.topics.unwrap_or_else(|| Topic::ALL.to_vec()) {
                    self.unsubscribe(t);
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

    /// `auth`: a right token unlocks the control methods on this connection. After a wrong
    /// one, the connection may try again only after [`limits::AUTH_RETRY_PAUSE`]: an attempt
    /// earlier is refused without looking at the token (and counted as a failure too).
    fn auth(&mut self, offered: &str) -> Result<Reply, RpcError> {
        let now = Instant::now();
        if let Some(until) = self.auth_pause_until.filter(|u| now < *u) {
            self.shared.api.auth_failures.fetch_add(1, Relaxed);
            return Err(RpcError::new(
                code::AUTH_FAILED,
                format!(
                    "auth refused without checking: the last try on this connection had a \
                     wrong token; wait {} ms (one try per {} ms per connection)",
                    until.saturating_duration_since(now).as_millis(),
                    limits::AUTH_RETRY_PAUSE.as_millis()
                ),
            ));
        }
        if self.shared.token.matches(offered) {
            self.authenticated = true;
            self.auth_pause_until = None;
            return Ok(Reply::Auth(Auth {
                authenticated: true,
            }));
        }
        self.auth_pause_until = Some(now + limits::AUTH_RETRY_PAUSE);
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

    /// `subscribe`: answered first, then registered with the fan-out, so that the answer
    /// precedes the topic's first notification on the wire.
    async fn subscribe(&mut self, id: Option<Id>, topics: &[Topic]) -> Result<(), ConnectionError> {
        let mut new = [false; Topic::ALL.len()];
        for t in topics {
            let i = index(*t);
            if !self.topics[i] {
                new[i] = true;
                self.topics[i] = true;
            }
        }
        if let Some(id) = id {
            let reply = self.subscribed();
            self.answer(&id, Ok(reply)).await?;
        }
        for t in Topic::ALL {
            if new[index(t)] {
                self.outlet.set_subscribed(t, true);
                self.shared.topics.get(t).add(&self.outlet);
            }
        }
        Ok(())
    }

    /// Stops the topic's notifications, before the answer says so: none follows it.
    fn unsubscribe(&mut self, t: Topic) {
        let i = index(t);
        if self.topics[i] {
            self.shared.topics.get(t).remove(&self.outlet);
            self.outlet.set_subscribed(t, false);
            self.topics[i] = false;
        }
    }

    fn subscribed(&self) -> Reply {
        let topics = Topic::ALL
            .into_iter()
            .filter(|t| self.topics[index(*t)])
            .collect();
        Reply::Subscribed(Subscribed { subscribed: topics })
    }

    /// A subscriber that fell behind by `n` notifications: counted, and told (the line is
    /// written after the batch it came with).
    fn lost_note(&mut self, t: Topic, n: u64) -> Bytes {
        self.lost_total += n;
        self.shared.api.lost.fetch_add(n, Relaxed);
        if self.lost_total == n {
            info!(peer = %self.peer, topic = t.name(), lost = n, "slow subscriber losing notifications");
        }
        rpc::notification(
            "lost",
            &Lost {
                topic: t.name().to_string(),
                lost: n,
                lost_total: self.lost_total,
            },
        )
    }
}

impl Drop for Connection {
    /// A connection that ends leaves the fan-out's lists, so that its socket closes.
    fn drop(&mut self) {
        for t in Topic::ALL {
            if self.topics[index(t)] {
                self.shared.topics.get(t).remove(&self.outlet);
            }
        }
        crate::state::lock(&self.shared.odometry).release(self.odometry_id);
    }
}

/// Most lines one vectored write of the connection task carries: a batch and a `lost`
/// notification per topic.
const MAX_LINES: usize = limits::WRITE_BATCH + Topic::ALL.len();

/// Writes whole lines, waiting when the socket is full: `writev` as often as the socket takes
/// bytes; a client that takes none for [`limits::WRITE_TIMEOUT`] is dropped.
async fn write_lines(w: &WriteHalf, lines: &[Bytes]) -> Result<(), ConnectionError> {
    let (mut line, mut off) = (0, 0);
    let mut deadline = Instant::now() + limits::WRITE_TIMEOUT;
    loop {
        while line < lines.len() && off >= lines[line].len() {
            line += 1;
            off = 0;
        }
        if line == lines.len() {
            return Ok(());
        }
        let mut slices = [std::io::IoSlice::new(&[]); MAX_LINES];
        let mut k = 0;
        for (s, l) in slices.iter_mut().zip(&lines[line..]) {
            *s = std::io::IoSlice::new(if k == 0 { &l[off..] } else { l });
            k += 1;
        }
        match w.try_write_vectored(&slices[..k]) {
            Ok(0) => return Err(std::io::Error::from(std::io::ErrorKind::WriteZero).into()),
            Ok(mut n) => {
                deadline = Instant::now() + limits::WRITE_TIMEOUT;
                while n > 0 {
                    let left = lines[line].len() - off;
                    if n >= left {
                        n -= left;
                        line += 1;
                        off = 0;
                    } else {
                        off += n;
                        n = 0;
                    }
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                match tokio::time::timeout_at(deadline, w.writable()).await {
                    Ok(r) => r?,
                    Err(_) => return Err(ConnectionError::WriteTimeout),
                }
            }
            Err(e) => return Err(e.into()),
        }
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

/// Logs how a connection ended: a hang-up or a shutdown is normal; the rest is a warning,
/// rate-limited like every line a client can cause.
pub fn log_end(shared: &Shared, peer: Peer, r: Result<(), ConnectionError>) {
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
