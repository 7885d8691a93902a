//! Writing Ethernet/IPv4/UDP pcap files (microsecond timestamps, little-endian).

use std::io::Write;
use std::net::SocketAddrV4;
use std::time::Duration;

use pcap_file::pcap::{PcapHeader, PcapPacket, PcapWriter};
use pcap_file::{DataLink, Endianness, PcapError, TsResolution};
use thiserror::Error;

use crate::frame::{MAX_UDP_PAYLOAD, encode_udp_frame};

/// Why a datagram could not be written.
#[derive(Debug, Error)]
pub enum WriteError {
    /// Larger than one IPv4/UDP datagram can carry.
    #[error("UDP payload of {len} bytes exceeds the IPv4 maximum of {max}")]
    PayloadTooLarge {
        /// Payload length.
        len: usize,
        /// The maximum.
        max: usize,
    },
    /// The pcap writer failed (usually I/O).
    #[error("writing the pcap failed: {0}")]
    Pcap(#[from] PcapError),
}

/// Writes UDP datagrams as an Ethernet pcap that Wireshark/tshark decode as IPv4/UDP.
pub struct PcapUdpWriter<W: Write> {
    writer: PcapWriter<W>,
    ip_id: u16,
}

impl<W: Write> std::fmt::Debug for PcapUdpWriter<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PcapUdpWriter")
            .field("ip_id", &self.ip_id)
            .finish_non_exhaustive()
    }
}

impl<W: Write> PcapUdpWriter<W> {
    /// Writes the pcap file header.
    pub fn new(out: W) -> Result<Self, WriteError> {
        let header = PcapHeader {
            datalink: DataLink::ETHERNET,
            endianness: Endianness::Little,
            ts_resolution: TsResolution::MicroSecond,
            ..PcapHeader::default()
        };
        Ok(PcapUdpWriter {
            writer: PcapWriter::with_header(out, header)?,
            ip_id: 0,
        })
    }

    /// Appends one datagram captured at `timestamp` (since the Unix epoch).
    pub fn write(
        &mut self,
        timestamp: Duration,
        src: SocketAddrV4,
        dst: SocketAddrV4,
        payload: &[u8],
    ) -> Result<(), WriteError> {
        let frame =
            encode_udp_frame(src, dst, payload, self.ip_id).ok_or(WriteError::PayloadTooLarge {
                len: payload.len(),
                max: MAX_UDP_PAYLOAD,
            })?;
        self.ip_id = self.ip_id.wrapping_add(1);
        self.write_raw_frame(timestamp, &frame)
    }

    /// Appends one ready-made Ethernet frame (e.g. ARP or TCP noise in a test capture).
    pub fn write_raw_frame(&mut self, timestamp: Duration, frame: &[u8]) -> Result<(), WriteError> {
        // Microsecond files hold whole microseconds; round down so reading back is exact.
        let ts = Duration::from_micros(timestamp.as_micros() as u64);
        self.writer
            .write_packet(&PcapPacket::new(ts, frame.len() as u32, frame))?;
        Ok(())
    }

    /// Flushes and returns the underlying writer.
    pub fn into_inner(self) -> W {
        self.writer.into_writer()
    }
}
