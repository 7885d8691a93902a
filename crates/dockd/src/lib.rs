//! The dockd daemon's I/O as a library, so that tests can start the very same daemon.
//!
//! The pure pipeline, the API's types and the JSON-RPC envelope are `dock_api`'s (which is what
//! `dockctl detect` runs offline); this crate is the I/O around them, laid out like mini-redis:
//! [`server`]
//! (bind, run, accept), [`connection`] (one client), [`fanout`] (one writer of notifications for all clients), [`cmd`] (one file per API method),
//! [`shutdown`] (signals), plus the UDP [`intake`], the pipeline [`worker`], the [`cola2`]
//! start-up and re-arm, the scanners' [`clock`] filters (`host_time`), the status [`monitor`],
//! [`systemd`] notification, the [`http`] server
//! (commissioning page, `/metrics`) and the [`mqtt`] bridge to the fleet's broker.

#![forbid(unsafe_code)]

pub mod accept;
pub mod access;
pub mod beams;
pub mod check;
pub mod clock;
pub mod cmd;
pub mod codec;
pub mod cola2;
pub mod connection;
pub mod fanout;
pub mod health;
pub mod http;
pub mod intake;
pub mod limits;
pub mod monitor;
pub mod mqtt;
pub mod odometry;
pub mod secret;
pub mod server;
pub mod shutdown;
pub mod state;
pub mod stream;
pub mod systemd;
pub mod util;
pub mod worker;

pub use server::{BindError, Bound, Reloader, run};
/// Re-exported so that tests and embedders can stop [`run`] without naming `tokio-util`.
pub use tokio_util::sync::CancellationToken;
