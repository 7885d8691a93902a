//! Read pcap/pcapng captures into IPv4/UDP datagrams, and write Ethernet/IPv4/UDP pcaps.
//!
//! Knows nothing of SICK scanners. No sockets. May depend on `pcap-file` and `thiserror` only.
//!
//! Link types read: Ethernet (with up to two 802.1Q/802.1ad VLAN tags), Linux cooked capture v1
//! and v2 (`tcpdump -i any`), raw IPv4 (`DLT_RAW`, `LINKTYPE_IPV4`) and BSD loopback. Frames that
//! are not IPv4/UDP, IPv4 fragments and frames cut short by the snap length are skipped and
//! counted in [`SkipCounts`]; UDP checksums are not verified, because captures taken on the
//! sending host carry offloaded (unset) checksums.

#![forbid(unsafe_code)]

mod frame;
mod read;
mod write;

pub use frame::{
    Decoded, LinkType, MAX_UDP_PAYLOAD, Skip, decode_frame, encode_udp_frame,
    ipv4_header_checksum_ok,
};
pub use read::{CaptureError, CaptureReader, SkipCounts, UdpDatagram};
pub use write::{PcapUdpWriter, WriteError};
