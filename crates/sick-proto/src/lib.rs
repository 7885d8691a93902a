//! SICK safety scanner (microScan3, nanoScan3, outdoorScan3) UDP data output and CoLa2 frames:
//! parse, encode, reassemble.
//!
//! Pure: no sockets, no clock, no threads. Time is an argument (`Reassembler::expire(now)`).
//! This crate may depend on `nom`, `bytes` and `thiserror` only (plus test/bench tools).
//!
//! Entry points:
//! - [`datagram::parse_datagram`] for one UDP payload, [`reassembly::Reassembler`] to turn
//!   datagrams into instances, [`instance::Instance::parse`] for a reassembled instance;
//! - [`encode::OwnedInstance`] and [`encode::fragment`] for the other direction;
//! - [`angle`] for SICK device angles; [`cola2`] for the TCP configuration protocol.
//!
//! The byte layouts are given in `docs/protocol.md`, which also records our choices
//! where the sources disagree.

#![forbid(unsafe_code)]

pub mod angle;
pub mod cola2;
pub mod encode;
pub mod instance;
pub mod reassembly;
pub mod wire;

/// The datagram header (re-exported from [`wire::datagram`]).
pub mod datagram {
    pub use crate::wire::datagram::*;
}

pub use instance::{BeamRecord, BeamStatus, Instance, InstanceError, InstanceLayout};
pub use wire::data_header::{
    BlockKind, BlockRef, BlockTable, DATE_EPOCH_UNIX_SECS, DataHeader, stamp_to_unix_ms,
    unix_ms_to_stamp,
};
pub use wire::derived::DerivedValues;
pub use wire::measurement::Measurement;
pub use wire::system_state::GeneralSystemState;
