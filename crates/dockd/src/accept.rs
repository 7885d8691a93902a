//! Accepting connections, for the API's listeners and the HTTP server alike: a failed
//! `accept` is logged and retried after a pause, and every accepted socket gets a bounded
//! kernel send buffer.

use std::time::Duration;

use tokio::net::{TcpListener, TcpStream};
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;
use tracing::error;

use crate::util::Repeats;

/// Kernel send buffer per API client (Linux doubles it for bookkeeping). Explicit, because
/// autotuning grows it to megabytes on loopback: this bounds the kernel memory a client that
/// stops reading can pin to a few dozen notifications, so that the daemon's own per-subscriber
/// queue (`api.subscriber_queue`, counted and reported when it overflows) is what holds the
/// backlog rather than minutes of invisible kernel buffering.
pub const CLIENT_SEND_BUFFER: u32 = 16 * 1024;

/// Pause after a failed `accept` (e.g. out of file descriptors) before trying again.
const ACCEPT_BACKOFF: Duration = Duration::from_millis(100);

/// The next connection on `listener`; `None` once `shutdown` is cancelled. A failed accept
/// (e.g. out of file descriptors) is logged, naming the `server`, at most once per
/// [`crate::limits::LOG_REPEAT_PERIOD`] per listener (`failures`, with the number not
/// logged), and retried after [`ACCEPT_BACKOFF`], so that a full descriptor table neither
/// spins the loop nor floods the journal.
pub(crate) async fn accept_next(
    listener: &TcpListener,
    shutdown: &CancellationToken,
    server: &'static str,
    failures: &mut Repeats,
) -> Option<(TcpStream, std::net::SocketAddr)> {
    accept_retrying(|| listener.accept(), shutdown, server, failures).await
}

/// `accept()` until it gives a connection or `shutdown` is cancelled, as [`accept_next`] says.
pub(crate) async fn accept_retrying<T, F: Future<Output = std::io::Result<T>>>(
    accept: impl Fn() -> F,
    shutdown: &CancellationToken,
    server: &'static str,
    failures: &mut Repeats,
) -> Option<T> {
    loop {
        tokio::select! {
            _ = shutdown.cancelled() => return None,
            r = accept() => match r {
                Ok(v) => return Some(v),
                Err(e) => {
                    if let Some(suppressed) = failures.check(Instant::now()) {
                        error!(cause = %e, server, suppressed, "failed to accept");
                    }
                    tokio::select! {
                        _ = shutdown.cancelled() => return None,
                        _ = tokio::time::sleep(ACCEPT_BACKOFF) => {}
                    }
                }
            },
        }
    }
}

/// Sets [`CLIENT_SEND_BUFFER`] on an accepted socket (an API client's, over either transport,
/// or an HTTP client's).
pub(crate) fn limit_send_buffer(socket: &impl std::os::fd::AsFd) -> std::io::Result<()> {
    rustix::net::sockopt::set_socket_send_buffer_size(socket, CLIENT_SEND_BUFFER as usize)?;
    Ok(())
}
