//! End-to-end tests, all on loopback. One module per area.

mod workspace;
