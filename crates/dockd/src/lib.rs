//! The dockd daemon as a library, so that tests and `dockctl` can run the very same code.
//!
//! `pipeline` is pure (no sockets, no clock of its own) and is what `dockctl detect` runs
//! offline; the other modules are the daemon's I/O.

#![forbid(unsafe_code)]
