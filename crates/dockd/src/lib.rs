//! The dockd daemon as a library, so that tests and `dockctl` can run the very same code.
//!
//! `pipeline` is pure (no sockets, no clock of its own) and is what `dockctl detect` runs
//! offline; the other modules are the daemon's I/O, laid out like mini-redis: [`server`]
//! (bind, run, accept), [`connection`] (one client), [`cmd`] (one file per API method),
//! [`shutdown`] (signals), plus the UDP [`intake`], the pipeline [`worker`], the [`cola2`]
//! start-up and re-arm, the status [`monitor`] and [`systemd`] notification.

#![forbid(unsafe_code)]

pub mod cmd;
pub mod cola2;
pub mod connection;
pub mod intake;
pub mod json;
pub mod limits;
pub mod monitor;
pub mod pipeline;
pub mod rpc;
pub mod server;
pub mod shutdown;
pub mod state;
pub mod stats;
pub mod systemd;
pub mod worker;

pub use server::{BindError, Bound, Reloader, run};
/// Re-exported so that tests and embedders can stop [`run`] without naming `tokio-util`.
pub use tokio_util::sync::CancellationToken;
