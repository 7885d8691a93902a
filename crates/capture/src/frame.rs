//! Link-layer, IPv4 and UDP header decoding of one captured frame, and encoding of one
//! Ethernet/IPv4/UDP frame.

use std::net::{Ipv4Addr, SocketAddrV4};

/// The link types we decode; anything else is [`LinkType::Other`] and counted as skipped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum LinkType {
    /// DLT_EN10MB.
    Ethernet,
    /// DLT_LINUX_SLL (Linux cooked v1, 16-byte header).
    LinuxSll,
    /// DLT_LINUX_SLL2 (Linux cooked v2, 20-byte header).
    LinuxSll2,
    /// DLT_RAW / LINKTYPE_IPV4: the frame starts with the IP header.
    RawIp,
    /// DLT_NULL (host byte order family) or DLT_LOOP (network byte order family).
    Loopback {
        /// Whether the 4-byte family is big-endian (DLT_LOOP).
        big_endian: bool,
    },
    /// Any other link type, by its number.
    Other(u32),
}

impl LinkType {
    /// From the number in a pcap header or pcapng interface block.
    pub fn from_linktype(n: u32) -> Self {
        match n {
            1 => LinkType::Ethernet,
            113 => LinkType::LinuxSll,
            276 => LinkType::LinuxSll2,
            101 | 228 | 12 | 14 => LinkType::RawIp,
            0 => LinkType::Loopback { big_endian: false },
            108 => LinkType::Loopback { big_endian: true },
            other => LinkType::Other(other),
        }
    }
}

/// Why a frame yields no datagram.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Skip {
    /// A link type we do not decode.
    UnsupportedLink(u32),
    /// Not IPv4 (ARP, IPv6, ...).
    NotIpv4,
    /// IPv4 but not UDP.
    NotUdp,
    /// An IPv4 fragment (we do not reassemble IP fragments; the scanner never sends them).
    IpFragment,
    /// Shorter than its headers claim (snap length, corruption).
    Truncated,
    /// An IPv4 header with an impossible header length.
    BadIpHeader,
}

/// A decoded UDP datagram, borrowing its payload from the frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Decoded<'a> {
    /// Source address and port.
    pub src: SocketAddrV4,
    /// Destination address and port.
    pub dst: SocketAddrV4,
    /// The UDP payload.
    pub payload: &'a [u8],
}

const ETHERTYPE_IPV4: u16 = 0x0800;
const ETHERTYPE_VLAN: u16 = 0x8100;
const ETHERTYPE_QINQ: u16 = 0x88A8;
const IPPROTO_UDP: u8 = 17;

fn be16(b: &[u8], at: usize) -> Option<u16> {
    b.get(at..at + 2).map(|s| u16::from_be_bytes([s[0], s[1]]))
}

/// Decodes one frame of the given link type down to its UDP payload.
pub fn decode_frame(link: LinkType, frame: &[u8]) -> Result<Decoded<'_>, Skip> {
    let ip = match link {
        LinkType::Ethernet => {
            let mut at = 12;
            let mut ty = be16(frame, at).ok_or(Skip::Truncated)?;
            // One 802.1Q tag, or an 802.1ad outer tag plus an inner 802.1Q tag.
            for _ in 0..2 {
                if ty == ETHERTYPE_VLAN || ty == ETHERTYPE_QINQ {
                    at += 4;
                    ty = be16(frame, at).ok_or(Skip::Truncated)?;
                }
            }
            if ty != ETHERTYPE_IPV4 {
                return Err(Skip::NotIpv4);
            }
            &frame[at + 2..]
        }
        LinkType::LinuxSll => {
            if be16(frame, 14).ok_or(Skip::Truncated)? != ETHERTYPE_IPV4 {
                return Err(Skip::NotIpv4);
            }
            frame.get(16..).ok_or(Skip::Truncated)?
        }
        LinkType::LinuxSll2 => {
            if be16(frame, 0).ok_or(Skip::Truncated)? != ETHERTYPE_IPV4 {
                return Err(Skip::NotIpv4);
            }
            frame.get(20..).ok_or(Skip::Truncated)?
        }
        LinkType::RawIp => frame,
        LinkType::Loopback { big_endian } => {
            let fam = frame.get(0..4).ok_or(Skip::Truncated)?;
            let fam = [fam[0], fam[1], fam[2], fam[3]];
            let family = if big_endian {
                u32::from_be_bytes(fam)
            } else {
                // DLT_NULL is in the capturing host's byte order; accept either.
                u32::from_le_bytes(fam).min(u32::from_be_bytes(fam))
            };
            if family != 2 {
                return Err(Skip::NotIpv4);
            }
            &frame[4..]
        }
        LinkType::Other(n) => return Err(Skip::UnsupportedLink(n)),
    };
    decode_ipv4_udp(ip)
}

fn decode_ipv4_udp(ip: &[u8]) -> Result<Decoded<'_>, Skip> {
    let first = *ip.first().ok_or(Skip::Truncated)?;
    if first >> 4 != 4 {
        return Err(Skip::NotIpv4);
    }
    let ihl = usize::from(first & 0x0F) * 4;
    if ihl < 20 {
        return Err(Skip::BadIpHeader);
    }
    if ip.len() < ihl {
        return Err(Skip::Truncated);
    }
    let total = usize::from(be16(ip, 2).ok_or(Skip::Truncated)?);
    if total < ihl {
        return Err(Skip::BadIpHeader);
    }
    // Ethernet pads short frames, so the frame may be longer than the IP total length.
    let ip = ip.get(..total).ok_or(Skip::Truncated)?;
    let flags_frag = be16(ip, 6).ok_or(Skip::Truncated)?;
    let more_fragments = flags_frag & 0x2000 != 0;
    let frag_offset = flags_frag & 0x1FFF;
    if more_fragments || frag_offset != 0 {
        return Err(Skip::IpFragment);
    }
    if ip[9] != IPPROTO_UDP {
        return Err(Skip::NotUdp);
    }
    let src_ip = Ipv4Addr::new(ip[12], ip[13], ip[14], ip[15]);
    let dst_ip = Ipv4Addr::new(ip[16], ip[17], ip[18], ip[19]);
    let udp = &ip[ihl..];
    let (Some(sp), Some(dp), Some(len)) = (be16(udp, 0), be16(udp, 2), be16(udp, 4)) else {
        return Err(Skip::Truncated);
    };
    let len = usize::from(len);
    if len < 8 {
        return Err(Skip::BadIpHeader);
    }
    let payload = udp.get(8..len).ok_or(Skip::Truncated)?;
    Ok(Decoded {
        src: SocketAddrV4::new(src_ip, sp),
        dst: SocketAddrV4::new(dst_ip, dp),
        payload,
    })
}

/// Ones'-complement sum of 16-bit words, as used by the IPv4 and UDP checksums.
fn ones_sum(mut acc: u32, data: &[u8]) -> u32 {
    let mut chunks = data.chunks_exact(2);
    for c in &mut chunks {
        acc += u32::from(u16::from_be_bytes([c[0], c[1]]));
    }
    if let [last] = chunks.remainder() {
        acc += u32::from(*last) << 8;
    }
    acc
}

fn fold(mut acc: u32) -> u16 {
    while acc > 0xFFFF {
        acc = (acc & 0xFFFF) + (acc >> 16);
    }
    !(acc as u16)
}

/// Largest UDP payload an IPv4 datagram can carry (65 535 − 20 − 8).
pub const MAX_UDP_PAYLOAD: usize = 65_507;

/// Builds an Ethernet/IPv4/UDP frame with correct lengths and IPv4 and UDP checksums, or `None`
/// when the payload exceeds [`MAX_UDP_PAYLOAD`]. MAC addresses are locally administered ones
/// derived from the IPv4 addresses.
pub fn encode_udp_frame(
    src: SocketAddrV4,
    dst: SocketAddrV4,
    payload: &[u8],
    ip_id: u16,
) -> Option<Vec<u8>> {
    if payload.len() > MAX_UDP_PAYLOAD {
        return None;
    }
    let udp_len = 8 + payload.len();
    let ip_len = 20 + udp_len;
    let mut f = Vec::with_capacity(14 + ip_len);
    let mac = |ip: Ipv4Addr| {
        let o = ip.octets();
        [0x02, 0x00, o[0], o[1], o[2], o[3]]
    };
    f.extend_from_slice(&mac(*dst.ip()));
    f.extend_from_slice(&mac(*src.ip()));
    f.extend_from_slice(&ETHERTYPE_IPV4.to_be_bytes());
    let ip_start = f.len();
    f.extend_from_slice(&[0x45, 0]);
    f.extend_from_slice(&(ip_len as u16).to_be_bytes());
    f.extend_from_slice(&ip_id.to_be_bytes());
    f.extend_from_slice(&0x4000u16.to_be_bytes()); // Don't fragment.
    f.extend_from_slice(&[64, IPPROTO_UDP, 0, 0]);
    f.extend_from_slice(&src.ip().octets());
    f.extend_from_slice(&dst.ip().octets());
    let csum = fold(ones_sum(0, &f[ip_start..ip_start + 20]));
    f[ip_start + 10..ip_start + 12].copy_from_slice(&csum.to_be_bytes());

    let udp_start = f.len();
    f.extend_from_slice(&src.port().to_be_bytes());
    f.extend_from_slice(&dst.port().to_be_bytes());
    f.extend_from_slice(&(udp_len as u16).to_be_bytes());
    f.extend_from_slice(&[0, 0]);
    f.extend_from_slice(payload);
    let mut pseudo = Vec::with_capacity(12);
    pseudo.extend_from_slice(&src.ip().octets());
    pseudo.extend_from_slice(&dst.ip().octets());
    pseudo.extend_from_slice(&[0, IPPROTO_UDP]);
    pseudo.extend_from_slice(&(udp_len as u16).to_be_bytes());
    let mut csum = fold(ones_sum(ones_sum(0, &pseudo), &f[udp_start..]));
    if csum == 0 {
        // A computed zero is sent as all ones; zero means "no checksum".
        csum = 0xFFFF;
    }
    f[udp_start + 6..udp_start + 8].copy_from_slice(&csum.to_be_bytes());
    Some(f)
}

/// Verifies an IPv4 header checksum (used by the tests).
pub fn ipv4_header_checksum_ok(ip_header: &[u8]) -> bool {
    fold(ones_sum(0, ip_header)) == 0
}
