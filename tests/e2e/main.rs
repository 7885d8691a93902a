//! End-to-end tests, all on loopback. One module per area.

mod conformance;
mod daemon;
mod daemon_access;
mod daemon_api;
mod daemon_clients;
mod daemon_clock;
mod daemon_cola2;
mod daemon_faults;
mod daemon_health;
mod daemon_hostile;
mod daemon_http;
mod daemon_odometry;
mod daemon_reload;
mod daemon_scan;
mod daemon_socket;
mod daemon_verify_moving;
mod workspace;
