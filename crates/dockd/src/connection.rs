//! One API client: reads request lines, answers them, forwards the notifications it subscribed
//! to. Requests that wait for scans (`verify`, `teach`) run beside the loop, so a client keeps
//! receiving notifications and quick answers meanwhile; answers carry the request's id.
//!
//! Nothing here can slow the pipeline: notifications come from broadcast channels whose
//! senders never wait, and a client that falls behind loses its oldest notifications and gets
//! a `lost` notification saying how many.

use std::net::SocketAddr;
use std::pin::Pin;
use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;

use bytes::Bytes;
use dock_api::method::subscribe::{Lost, Subscribed, Topic};
use dock_api::method::{Method, Reply};
use dock_api::rpc::{self, Id, RpcError, code};
use futures::stream::FuturesUnordered;
use futures::{Future, StreamExt};
use serde_json::Value;
use tokio::io::AsyncWriteExt;
use tokio::net::TcpStream;
use tokio::net::tcp::{OwnedReadHalf, OwnedWriteHalf};
use tokio::sync::broadcast::{self, error::RecvError};
use tokio_util::codec::FramedRead;
use tokio_util::sync::CancellationToken;
use tracing::{debug, info, warn};

use crate::codec::{Frame, LineCodec};
use crate::state::Shared;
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
    pending: FuturesUnordered<Pending>,
}

impl std::fmt::Debug for Connection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Connection")
            .field("peer", &self.peer)
            .finish_non_exhaustive()
    }
}

impl Connection {
    /// Wraps an accepted socket.
    pub fn new(shared: Arc<Shared>, socket: TcpStream, peer: SocketAddr) -> Self {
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
            pending: FuturesUnordered::new(),
        }
    }

    /// Serves the client until it hangs up, fails, or `shutdown` fires.
    pub async fn run(mut self, shutdown: CancellationToken) -> Result<(), ConnectionError> {
        // Made once, not per turn of the loop: a fresh future each turn would register with the
        // token and unregister again for every notification forwarded.
        let cancelled = shutdown.cancelled();
        tokio::pin!(cancelled);
        loop {
            // In this order, so that a task woken for a `scan` notification polls one branch
            // and writes: with 100 subscribers, polling every branch on every wake-up was a
            // measurable part of the fan-out. Nothing starves: notifications come at most a
            // queue's worth at a time, and shutdown is seen as soon as the rest is idle.
            tokio::select! {
                biased;
                r = recv(&mut self.scans) => self.forward(Topic::Scans, r).await?,
                r = recv(&mut self.stations) => self.forward(Topic::Stations, r).await?,
                r = recv(&mut self.status) => self.forward(Topic::Status, r).await?,
                Some(answer) = self.pending.next(), if !self.pending.is_empty() => {
                    if let Some(answer) = answer {
                        self.write(&answer).await?;
                    }
                }
                frame = self.reader.next() => match frame {
                    None => return Ok(()),
                    Some(Err(e)) => return Err(e.into()),
                    Some(Ok(frame)) => self.on_frame(frame).await?,
                },
                _ = &mut cancelled => return Ok(()),
            }
        }
    }

    /// Writes one whole line. The usual case is one `write` syscall that takes it all; only
    /// when the socket buffer is full does it wait (with a timer) for the rest.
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
        match tokio::time::timeout(limits::WRITE_TIMEOUT, self.writer.write_all(rest)).await {
            Ok(r) => Ok(r?),
            Err(_) => Err(ConnectionError::WriteTimeout),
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
        debug!(peer = %self.peer, method = %request.method, "request");
        let result = match command {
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
                    self.pending.push(Box::pin(async move {
                        let result = cmd::execute(c, &shared).await;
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
            Ok(line) => self.write(&line).await,
            Err(RecvError::Lagged(n)) => {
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
            Err(RecvError::Closed) => {
                *self.slot(t) = None;
                Ok(())
            }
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

async fn recv(rx: &mut Option<broadcast::Receiver<Bytes>>) -> Result<Bytes, RecvError> {
    match rx {
        Some(rx) => rx.recv().await,
        None => std::future::pending().await,
    }
}

/// Logs how a connection ended: a hang-up is normal, the rest is one line per client.
pub fn log_end(peer: SocketAddr, r: Result<(), ConnectionError>) {
    match r {
        Ok(()) => debug!(%peer, "client disconnected"),
        Err(e) => warn!(%peer, cause = %e, "client dropped"),
    }
}
