//! fake-scanner: a stand-in for a SICK safety scanner.
//!
//! - [`scene`] + [`synth`]: ray-cast a scene of stations, walls and bait into scans with a
//!   documented noise and reflectivity model, encode them with `sick_proto`, and compute the
//!   ground truth ([`truth`]).
//! - [`output`]: write `capture.pcap`, `truth.jsonl`, `faults.json` and a matching `dockd.toml`.
//! - [`replay`]: send a capture's datagrams with their recorded timing.
//! - [`serve`]: a CoLa2 TCP server that streams data output where ChangeCommSettings says.
//!   ([`serve`], timed replay and the binary need the default feature `net`, which brings
//!   tokio; without it the crate is the pure synthesis.)
//! - [`condition`]: scene keys for the device's health conditions and the markers' tape wear.
//! - [`faults`]: seeded drop / duplicate / reorder / corrupt / truncate / garbage.
//!
//! Every byte it sends comes from `sick_proto`'s encoders, so what the parser is tested
//! against is what the protocol crate writes, never a private copy of the format.

#![forbid(unsafe_code)]

pub mod condition;
pub mod device;
pub mod faults;
pub mod material;
pub mod output;
pub mod replay;
pub mod scene;
#[cfg(feature = "net")]
pub mod serve;
pub mod synth;
pub mod truth;
pub mod world;

use std::net::SocketAddrV4;
use std::time::Duration;

/// One UDP datagram with its send time.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Datagram {
    /// When it is sent: time since the Unix epoch (the pcap timestamp).
    pub time: Duration,
    /// Source address (as recorded; replay sends from its own socket).
    pub src: SocketAddrV4,
    /// Destination address.
    pub dst: SocketAddrV4,
    /// The UDP payload.
    pub payload: Vec<u8>,
}
