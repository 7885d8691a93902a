//! Reading and writing captures: formats, link types, skip counters, errors.

use std::borrow::Cow;
use std::io::Cursor;
use std::net::{Ipv4Addr, SocketAddrV4};
use std::time::Duration;

use capture::{
    CaptureError, CaptureReader, LinkType, PcapUdpWriter, Skip, decode_frame, encode_udp_frame,
    ipv4_header_checksum_ok,
};
use pcap_file::DataLink;
use pcap_file::pcap::{PcapHeader, PcapPacket, PcapWriter};
use pcap_file::pcapng::PcapNgWriter;
use pcap_file::pcapng::blocks::enhanced_packet::EnhancedPacketBlock;
use pcap_file::pcapng::blocks::interface_description::{
    InterfaceDescriptionBlock, InterfaceDescriptionOption,
};

fn scanner() -> SocketAddrV4 {
    SocketAddrV4::new(Ipv4Addr::new(192, 168, 1, 10), 50_000)
}
fn host() -> SocketAddrV4 {
    SocketAddrV4::new(Ipv4Addr::new(192, 168, 1, 9), 6060)
}

fn read_all(bytes: Vec<u8>) -> (Vec<capture::UdpDatagram>, capture::SkipCounts) {
    let mut r = CaptureReader::new(Cursor::new(bytes)).unwrap();
    let v: Vec<_> = r.by_ref().map(Result::unwrap).collect();
    (v, *r.skipped())
}

#[test]
fn written_pcap_reads_back_identically() {
    let mut w = PcapUdpWriter::new(Vec::new()).unwrap();
    let ts = Duration::new(1_765_620_000, 123_456_000);
    w.write(ts, scanner(), host(), b"hello").unwrap();
    w.write(
        ts + Duration::from_millis(30),
        scanner(),
        host(),
        &[7; 1460],
    )
    .unwrap();
    let (v, skipped) = read_all(w.into_inner());
    assert_eq!(v.len(), 2);
    assert_eq!(
        (v[0].timestamp, v[0].src, v[0].dst),
        (ts, scanner(), host())
    );
    assert_eq!(v[0].payload, b"hello");
    assert_eq!(v[1].payload, vec![7; 1460]);
    assert_eq!(skipped.frames, 2);
    assert_eq!(skipped.total(), 0);
}

#[test]
fn written_frames_have_valid_ipv4_checksum_and_lengths() {
    let f = encode_udp_frame(scanner(), host(), &[1, 2, 3], 42).unwrap();
    assert_eq!(f.len(), 14 + 20 + 8 + 3);
    assert!(ipv4_header_checksum_ok(&f[14..34]));
    assert_eq!(u16::from_be_bytes([f[16], f[17]]), 31);
    assert_eq!(u16::from_be_bytes([f[38], f[39]]), 11);
    let mut bad = f.clone();
    bad[22] ^= 1;
    assert!(!ipv4_header_checksum_ok(&bad[14..34]));
}

#[test]
fn not_a_capture_names_the_first_bytes() {
    let err = CaptureReader::new(Cursor::new(b"{\"jsonrpc\":\"2.0\"}".to_vec())).unwrap_err();
    assert!(matches!(err, CaptureError::NotACapture { .. }));
    assert_eq!(
        err.to_string(),
        "not a pcap or pcapng file: first bytes 7B 22 6A 73 6F 6E 72 70"
    );
    let err = CaptureReader::new(Cursor::new(Vec::new())).unwrap_err();
    assert_eq!(
        err.to_string(),
        "not a pcap or pcapng file: first bytes (empty file)"
    );
}

/// The message as an error-chain printer shows it (anyhow's `{:#}`: each cause after a colon).
fn chain(err: &dyn std::error::Error) -> String {
    let mut text = err.to_string();
    let mut cause = err.source();
    while let Some(c) = cause {
        text = format!("{text}: {c}");
        cause = c.source();
    }
    text
}

#[test]
fn a_missing_file_is_said_once_with_what_to_check() {
    let err = CaptureReader::open("/nonexistent/dir/capture.pcap").unwrap_err();
    assert!(matches!(err, CaptureError::Io(_)), "{err:?}");
    assert_eq!(
        chain(&err),
        "cannot read the file: No such file or directory (os error 2) (check the path)"
    );
    assert_eq!(chain(&err), err.to_string());
}

#[test]
fn a_capture_cut_inside_its_file_header_is_said_once_as_cut_off() {
    let w = PcapUdpWriter::new(Vec::new()).unwrap();
    let header = w.into_inner();
    let err = CaptureReader::new(Cursor::new(header[..10].to_vec())).unwrap_err();
    let text = chain(&err);
    assert_eq!(
        text,
        "the file ends inside its pcap file header: the capture was cut off at its start \
         (record it again)"
    );
    assert_eq!(text.matches("header").count(), 1, "{text}");
}

#[test]
fn truncated_capture_yields_its_records_then_a_truncation_error() {
    let mut w = PcapUdpWriter::new(Vec::new()).unwrap();
    for _ in 0..3 {
        w.write(Duration::ZERO, scanner(), host(), &[0; 100])
            .unwrap();
    }
    let mut bytes = w.into_inner();
    bytes.truncate(bytes.len() - 10);
    let r = CaptureReader::new(Cursor::new(bytes)).unwrap();
    let v: Vec<_> = r.collect();
    assert_eq!(v.len(), 3);
    assert!(v[0].is_ok() && v[1].is_ok());
    assert!(
        matches!(v[2], Err(CaptureError::Truncated { records: 2 })),
        "{:?}",
        v[2]
    );
}

fn udp_ip_packet(payload: &[u8]) -> Vec<u8> {
    encode_udp_frame(scanner(), host(), payload, 1).unwrap()[14..].to_vec()
}

#[test]
fn linux_cooked_v1_and_v2_and_raw_ip_and_vlan_decode() {
    let ip = udp_ip_packet(b"abc");
    let mut sll = vec![0, 0, 0, 1, 0, 6, 1, 2, 3, 4, 5, 6, 0, 0, 0x08, 0x00];
    sll.extend_from_slice(&ip);
    let mut sll2 = vec![
        0x08, 0x00, 0, 0, 0, 0, 0, 2, 0, 1, 0, 6, 1, 2, 3, 4, 5, 6, 0, 0,
    ];
    sll2.extend_from_slice(&ip);
    let eth = encode_udp_frame(scanner(), host(), b"abc", 1).unwrap();
    let mut vlan = eth[..12].to_vec();
    vlan.extend_from_slice(&[0x81, 0x00, 0x00, 0x05]);
    vlan.extend_from_slice(&eth[12..]);
    for (link, frame) in [
        (LinkType::LinuxSll, &sll),
        (LinkType::LinuxSll2, &sll2),
        (LinkType::RawIp, &ip),
        (LinkType::Ethernet, &vlan),
        (LinkType::Ethernet, &eth),
    ] {
        let d = decode_frame(link, frame).unwrap_or_else(|e| panic!("{link:?}: {e:?}"));
        assert_eq!(
            (d.src, d.dst, d.payload),
            (scanner(), host(), &b"abc"[..]),
            "{link:?}"
        );
    }
}

#[test]
fn non_udp_fragments_and_short_frames_are_skipped_with_reasons() {
    let eth = encode_udp_frame(scanner(), host(), b"abcdefgh", 1).unwrap();
    let mut tcp = eth.clone();
    tcp[14 + 9] = 6;
    let mut frag = eth.clone();
    frag[14 + 6] = 0x20; // More fragments.
    let mut arp = eth.clone();
    arp[12..14].copy_from_slice(&[0x08, 0x06]);
    let cut = &eth[..eth.len() - 3];
    assert_eq!(decode_frame(LinkType::Ethernet, &tcp), Err(Skip::NotUdp));
    assert_eq!(
        decode_frame(LinkType::Ethernet, &frag),
        Err(Skip::IpFragment)
    );
    assert_eq!(decode_frame(LinkType::Ethernet, &arp), Err(Skip::NotIpv4));
    assert_eq!(decode_frame(LinkType::Ethernet, cut), Err(Skip::Truncated));
    assert_eq!(
        decode_frame(LinkType::Other(147), &eth),
        Err(Skip::UnsupportedLink(147))
    );

    let mut w = PcapWriter::with_header(Vec::new(), PcapHeader::default()).unwrap();
    for f in [&eth, &tcp, &frag, &arp, &eth] {
        w.write_packet(&PcapPacket::new(Duration::ZERO, f.len() as u32, f))
            .unwrap();
    }
    let (v, s) = read_all(w.into_writer());
    assert_eq!(v.len(), 2);
    assert_eq!(
        (s.frames, s.not_udp, s.ip_fragments, s.not_ipv4, s.total()),
        (5, 1, 1, 1, 3)
    );
}

#[test]
fn ethernet_padding_after_the_ip_packet_is_ignored() {
    let mut eth = encode_udp_frame(scanner(), host(), b"x", 1).unwrap();
    eth.resize(60, 0);
    assert_eq!(
        decode_frame(LinkType::Ethernet, &eth).unwrap().payload,
        b"x"
    );
}

#[test]
fn pcapng_with_nanosecond_resolution_and_cooked_link_reads() {
    let mut w = PcapNgWriter::new(Vec::new()).unwrap();
    let mut idb = InterfaceDescriptionBlock::new(DataLink::ETHERNET, 65535);
    w.write_pcapng_block(idb.clone()).unwrap();
    idb.linktype = DataLink::LINUX_SLL2;
    idb.options = vec![InterfaceDescriptionOption::IfTsResol(9)];
    w.write_pcapng_block(idb).unwrap();
    let eth = encode_udp_frame(scanner(), host(), b"one", 1).unwrap();
    let mut sll2 = vec![
        0x08, 0x00, 0, 0, 0, 0, 0, 2, 0, 1, 0, 6, 1, 2, 3, 4, 5, 6, 0, 0,
    ];
    sll2.extend_from_slice(&eth[14..]);
    // Interface 0 counts microseconds (the default), interface 1 nanoseconds.
    for (id, units, data) in [(0u32, 1_500_000u64, &eth), (1, 2_000_000_123, &sll2)] {
        w.write_pcapng_block(EnhancedPacketBlock {
            interface_id: id,
            timestamp: Duration::from_nanos(units),
            original_len: data.len() as u32,
            data: Cow::Borrowed(data),
            options: vec![],
        })
        .unwrap();
    }
    let (v, _) = read_all(w.into_inner());
    assert_eq!(v.len(), 2);
    assert_eq!(v[0].timestamp, Duration::from_micros(1_500_000));
    assert_eq!(v[1].timestamp, Duration::from_nanos(2_000_000_123));
    assert_eq!(v[1].payload, b"one");
}

mod never_panic {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        #[test]
        fn arbitrary_frames_never_panic(frame in prop::collection::vec(any::<u8>(), 0..120), link in 0u32..300) {
            let _ = decode_frame(LinkType::from_linktype(link), &frame);
            let _ = decode_frame(LinkType::Ethernet, &frame);
        }

        #[test]
        fn arbitrary_files_never_panic(mut bytes in prop::collection::vec(any::<u8>(), 0..300), magic in 0usize..3) {
            let m: [&[u8]; 3] = [&[0xD4, 0xC3, 0xB2, 0xA1], &[0x0A, 0x0D, 0x0D, 0x0A], &[]];
            if bytes.len() >= 4 {
                bytes[..m[magic].len()].copy_from_slice(m[magic]);
            }
            if let Ok(r) = CaptureReader::new(Cursor::new(bytes)) {
                for item in r.take(100) {
                    let _ = item;
                }
            }
        }
    }
}
