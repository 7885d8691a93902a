//! Signals: SIGTERM and SIGINT end the daemon (through the cancellation token every task
//! watches), SIGHUP reloads the station models.
//!
//! The handlers are registered in [`Signals::register`], before the daemon reports ready, so
//! that a SIGTERM arriving at any point after READY leads to a clean exit.

use std::path::PathBuf;

use tokio::signal::unix::{Signal, SignalKind, signal};
use tokio_util::sync::CancellationToken;
use tracing::info;

use crate::server::Reloader;
use crate::systemd;

/// The registered signal streams.
#[derive(Debug)]
pub struct Signals {
    term: Signal,
    int: Signal,
    hup: Signal,
}

impl Signals {
    /// Installs the handlers (replacing the default "terminate" action).
    pub fn register() -> std::io::Result<Signals> {
        Ok(Signals {
            term: signal(SignalKind::terminate())?,
            int: signal(SignalKind::interrupt())?,
            hup: signal(SignalKind::hangup())?,
        })
    }

    /// Handles signals until `shutdown` fires; SIGTERM and SIGINT fire it, SIGHUP reloads the
    /// file at `config_path`.
    pub async fn run(
        mut self,
        shutdown: CancellationToken,
        reloader: Reloader,
        config_path: PathBuf,
    ) {
        loop {
            let name = tokio::select! {
                _ = shutdown.cancelled() => return,
                _ = self.term.recv() => "SIGTERM",
                _ = self.int.recv() => "SIGINT",
                _ = self.hup.recv() => {
                    info!(signal = "SIGHUP", path = %config_path.display(), "reloading stations");
                    systemd::reloading();
                    // The reloader logs the outcome; a bad file keeps the old models.
                    let _ = reloader.reload_from(&config_path).await;
                    systemd::reloaded();
                    continue;
                }
            };
            info!(signal = name, "shutting down");
            systemd::stopping();
            shutdown.cancel();
        }
    }
}
