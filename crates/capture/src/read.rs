//! Reading pcap and pcapng files into UDP datagrams.

use std::borrow::Cow;
use std::fs::File;
use std::io::{BufRead, BufReader, Read};
use std::net::SocketAddrV4;
use std::path::Path;
use std::time::Duration;

use pcap_file::pcap::PcapReader;
use pcap_file::pcapng::{
    Block, PcapNgReader, blocks::interface_description::InterfaceDescriptionOption,
};
use pcap_file::{PcapError, TsResolution};
use thiserror::Error;

use crate::frame::{LinkType, Skip, decode_frame};

/// One IPv4/UDP datagram from a capture.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UdpDatagram {
    /// Capture time since the Unix epoch.
    pub timestamp: Duration,
    /// Source address and port.
    pub src: SocketAddrV4,
    /// Destination address and port.
    pub dst: SocketAddrV4,
    /// The UDP payload.
    pub payload: Vec<u8>,
}

/// Frames read and frames skipped, by reason.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SkipCounts {
    /// Packet records read (yielded or skipped).
    pub frames: u64,
    /// Link types we do not decode.
    pub unsupported_link: u64,
    /// Not IPv4.
    pub not_ipv4: u64,
    /// IPv4 but not UDP.
    pub not_udp: u64,
    /// IPv4 fragments.
    pub ip_fragments: u64,
    /// Cut short (snap length) or impossible headers.
    pub truncated: u64,
}

impl SkipCounts {
    /// All skipped frames.
    pub fn total(&self) -> u64 {
        self.unsupported_link + self.not_ipv4 + self.not_udp + self.ip_fragments + self.truncated
    }
    fn count(&mut self, skip: Skip) {
        match skip {
            Skip::UnsupportedLink(_) => self.unsupported_link += 1,
            Skip::NotIpv4 => self.not_ipv4 += 1,
            Skip::NotUdp => self.not_udp += 1,
            Skip::IpFragment => self.ip_fragments += 1,
            Skip::Truncated | Skip::BadIpHeader => self.truncated += 1,
        }
    }
}

/// Why a capture cannot be read.
///
/// Each message says the cause once, in its own text: no variant also reports its cause as
/// `source()`, so `{}` and an error-chain printer (`{:#}` of anyhow) print the same single line.
#[derive(Debug, Error)]
pub enum CaptureError {
    /// The file does not start with a pcap or pcapng magic number.
    #[error("not a pcap or pcapng file: first bytes {}", hex(.first_bytes))]
    NotACapture {
        /// Up to 8 leading bytes.
        first_bytes: Vec<u8>,
    },
    /// Opening or reading the file failed.
    #[error("cannot read the file: {}{}", .0, io_hint(.0))]
    Io(std::io::Error),
    /// The file ends inside its file header (it has a pcap or pcapng magic number, then stops).
    #[error(
        "the file ends inside its {format} file header: the capture was cut off at its start \
         (record it again)"
    )]
    ShortHeader {
        /// "pcap" or "pcapng".
        format: &'static str,
    },
    /// The file header is invalid.
    #[error("invalid capture header: {}", describe(.0))]
    BadHeader(PcapError),
    /// The file ends in the middle of a record (e.g. a capture that was cut off).
    #[error("capture ends inside a record after {records} complete records")]
    Truncated {
        /// Records read before.
        records: u64,
    },
    /// A record is corrupt.
    #[error("corrupt record after {records} records: {}", describe(.error))]
    Corrupt {
        /// Records read before.
        records: u64,
        /// What pcap-file found.
        error: PcapError,
    },
    /// A pcapng packet names an interface that was never described.
    #[error("pcapng packet refers to undefined interface {interface}")]
    UnknownInterface {
        /// The interface id.
        interface: u32,
    },
}

impl From<std::io::Error> for CaptureError {
    fn from(e: std::io::Error) -> Self {
        CaptureError::Io(e)
    }
}

/// What to do about an I/O error, when there is something to say.
fn io_hint(e: &std::io::Error) -> &'static str {
    match e.kind() {
        std::io::ErrorKind::NotFound => " (check the path)",
        std::io::ErrorKind::PermissionDenied => " (check the file's permissions)",
        _ => "",
    }
}

/// A pcap-file error with its cause: pcap-file's own message for an I/O error is only
/// "Error reading bytes", its cause hidden in `source()`.
fn describe(e: &PcapError) -> String {
    match e {
        PcapError::IoError(io) => format!("reading failed: {io}"),
        other => other.to_string(),
    }
}

/// Maps a failure to read the file header: the file stopping early is a cut-off capture.
fn header_error(format: &'static str) -> impl Fn(PcapError) -> CaptureError {
    move |e| match e {
        PcapError::IncompleteBuffer => CaptureError::ShortHeader { format },
        PcapError::IoError(io) if io.kind() == std::io::ErrorKind::UnexpectedEof => {
            CaptureError::ShortHeader { format }
        }
        other => CaptureError::BadHeader(other),
    }
}

fn hex(b: &[u8]) -> String {
    if b.is_empty() {
        return "(empty file)".into();
    }
    b.iter()
        .map(|x| format!("{x:02X}"))
        .collect::<Vec<_>>()
        .join(" ")
}

const PCAP_MAGICS: [[u8; 4]; 4] = [
    [0xD4, 0xC3, 0xB2, 0xA1],
    [0xA1, 0xB2, 0xC3, 0xD4],
    [0x4D, 0x3C, 0xB2, 0xA1],
    [0xA1, 0xB2, 0x3C, 0x4D],
];
const PCAPNG_MAGIC: [u8; 4] = [0x0A, 0x0D, 0x0D, 0x0A];

/// A pcapng interface: its link type and timestamp unit.
#[derive(Debug, Clone, Copy)]
struct Interface {
    link: LinkType,
    /// Timestamp units per second.
    units_per_sec: u128,
}

enum Inner<R: Read> {
    Pcap {
        reader: PcapReader<R>,
        link: LinkType,
        /// Record timestamps count nanoseconds (else microseconds).
        nanos: bool,
    },
    PcapNg {
        reader: PcapNgReader<R>,
        interfaces: Vec<Interface>,
    },
}

/// Reads UDP datagrams from a pcap or pcapng stream, counting what it skips.
pub struct CaptureReader<R: Read> {
    inner: Inner<R>,
    skipped: SkipCounts,
    done: bool,
}

impl<R: Read> std::fmt::Debug for CaptureReader<R> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CaptureReader")
            .field("skipped", &self.skipped)
            .finish_non_exhaustive()
    }
}

impl CaptureReader<BufReader<File>> {
    /// Opens a capture file.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, CaptureError> {
        Self::new(BufReader::new(File::open(path)?))
    }
}

fn units_per_sec(resol: u8) -> u128 {
    let exp = u32::from(resol & 0x7F).min(30);
    if resol & 0x80 == 0 {
        10u128.pow(exp)
    } else {
        1u128 << exp
    }
}

impl<R: BufRead> CaptureReader<R> {
    /// Detects the format from the first bytes and reads the file header.
    pub fn new(mut reader: R) -> Result<Self, CaptureError> {
        let head = reader.fill_buf()?;
        let first: Vec<u8> = head.iter().take(8).copied().collect();
        let magic: Option<[u8; 4]> = first.get(..4).map(|m| [m[0], m[1], m[2], m[3]]);
        let inner = match magic {
            Some(m) if PCAP_MAGICS.contains(&m) => {
                let reader = PcapReader::new(reader).map_err(header_error("pcap"))?;
                let link = LinkType::from_linktype(u32::from(reader.header().datalink));
                let nanos = reader.header().ts_resolution == TsResolution::NanoSecond;
                Inner::Pcap {
                    reader,
                    link,
                    nanos,
                }
            }
            Some(PCAPNG_MAGIC) => {
                let reader = PcapNgReader::new(reader).map_err(header_error("pcapng"))?;
                Inner::PcapNg {
                    reader,
                    interfaces: Vec::new(),
                }
            }
            _ => return Err(CaptureError::NotACapture { first_bytes: first }),
        };
        Ok(CaptureReader {
            inner,
            skipped: SkipCounts::default(),
            done: false,
        })
    }
}

impl<R: Read> CaptureReader<R> {
    /// What was skipped so far.
    pub fn skipped(&self) -> &SkipCounts {
        &self.skipped
    }

    /// The next UDP datagram, `None` at the end, or an error (after which the reader is done).
    pub fn next_datagram(&mut self) -> Option<Result<UdpDatagram, CaptureError>> {
        while !self.done {
            let records = self.skipped.frames;
            let fail = |e: PcapError| match e {
                PcapError::IncompleteBuffer => CaptureError::Truncated { records },
                PcapError::IoError(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => {
                    CaptureError::Truncated { records }
                }
                error => CaptureError::Corrupt { records, error },
            };
            let (ts, link, data) = match &mut self.inner {
                // Raw records: pcap-file's checked `next_packet` refuses any record whose
                // original length exceeds the snap length, i.e. every long packet of a
                // `tcpdump -s N` capture; such a record is only cut short, and the frame
                // decoder counts it as truncated.
                Inner::Pcap {
                    reader,
                    link,
                    nanos,
                } => match reader.next_raw_packet() {
                    None => break,
                    Some(Err(e)) => {
                        self.done = true;
                        return Some(Err(fail(e)));
                    }
                    Some(Ok(p)) => {
                        let frac = if *nanos {
                            Duration::from_nanos(u64::from(p.ts_frac))
                        } else {
                            Duration::from_micros(u64::from(p.ts_frac))
                        };
                        let ts = Duration::from_secs(u64::from(p.ts_sec)) + frac;
                        (ts, *link, p.data)
                    }
                },
                Inner::PcapNg { reader, interfaces } => {
                    let block = match reader.next_block() {
                        None => break,
                        Some(Err(e)) => {
                            self.done = true;
                            return Some(Err(fail(e)));
                        }
                        Some(Ok(b)) => b,
                    };
                    match ng_packet(block, interfaces) {
                        None => continue,
                        Some(Err(e)) => {
                            self.done = true;
                            return Some(Err(e));
                        }
                        Some(Ok(packet)) => packet,
                    }
                }
            };
            self.skipped.frames += 1;
            match decode_frame(link, &data) {
                Ok(d) => {
                    return Some(Ok(UdpDatagram {
                        timestamp: ts,
                        src: d.src,
                        dst: d.dst,
                        payload: d.payload.to_vec(),
                    }));
                }
                Err(skip) => self.skipped.count(skip),
            }
        }
        self.done = true;
        None
    }
}

/// A captured packet: its time, its link type and its frame's bytes.
type Packet<'a> = (Duration, LinkType, Cow<'a, [u8]>);

/// A pcapng block as a packet: its time, link type and data; `None` for a block that is not
/// a packet (a section header or interface description, recorded in `interfaces`, or any
/// other block).
fn ng_packet<'a>(
    block: Block<'a>,
    interfaces: &mut Vec<Interface>,
) -> Option<Result<Packet<'a>, CaptureError>> {
    let iface = |interfaces: &Vec<Interface>, id: u32| {
        interfaces
            .get(id as usize)
            .copied()
            .ok_or(CaptureError::UnknownInterface { interface: id })
    };
    let found = match block {
        Block::SectionHeader(_) => {
            interfaces.clear();
            return None;
        }
        Block::InterfaceDescription(idb) => {
            let resol = idb.options.iter().find_map(|o| match o {
                InterfaceDescriptionOption::IfTsResol(r) => Some(*r),
                _ => None,
            });
            interfaces.push(Interface {
                link: LinkType::from_linktype(u32::from(idb.linktype)),
                units_per_sec: units_per_sec(resol.unwrap_or(6)),
            });
            return None;
        }
        Block::EnhancedPacket(epb) => {
            // pcap-file stores the raw count of units as nanoseconds.
            let units = epb.timestamp.as_nanos();
            iface(interfaces, epb.interface_id).map(|i| (units, i, epb.data))
        }
        Block::Packet(pb) => iface(interfaces, u32::from(pb.interface_id))
            .map(|i| (u128::from(pb.timestamp), i, pb.data)),
        Block::SimplePacket(spb) => iface(interfaces, 0).map(|i| (0, i, spb.data)),
        _ => return None,
    };
    Some(found.map(|(units, i, data)| {
        let nanos = units.saturating_mul(1_000_000_000) / i.units_per_sec.max(1);
        let ts = Duration::from_nanos(u64::try_from(nanos).unwrap_or(u64::MAX));
        (ts, i.link, data)
    }))
}

impl<R: Read> Iterator for CaptureReader<R> {
    type Item = Result<UdpDatagram, CaptureError>;
    fn next(&mut self) -> Option<Self::Item> {
        self.next_datagram()
    }
}
