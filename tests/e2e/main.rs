//! End-to-end tests, all on loopback. One module per area.

mod daemon;
mod daemon_api;
mod daemon_clients;
mod daemon_reload;
mod workspace;
