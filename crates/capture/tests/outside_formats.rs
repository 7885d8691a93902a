//! Captures as outside tools write them, assembled byte by byte here (not with our writer):
//! pcap in both byte orders and both timestamp resolutions, pcapng with several interfaces,
//! several sections, options with comments and blocks we do not know, Linux cooked v1/v2 (what
//! `tcpdump -i any` writes), 802.1Q, IPv4 options, IP fragments, a snap-length cut, a file cut
//! off mid-record, and files that are no capture at all.
//!
//! Formats: pcap (tcpdump.org "pcap savefile format", draft-ietf-opsawg-pcap), pcapng
//! (draft-ietf-opsawg-pcapng), LINKTYPE_LINUX_SLL (113) and LINKTYPE_LINUX_SLL2 (276) from
//! tcpdump.org's link-layer header types. When `tshark` is installed, every file here is also
//! read by it and the UDP payloads compared; without it those checks say so and skip.

use std::io::Cursor;
use std::net::{Ipv4Addr, SocketAddrV4};
use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

use capture::{CaptureError, CaptureReader, SkipCounts, UdpDatagram};

const SCANNER: SocketAddrV4 = SocketAddrV4::new(Ipv4Addr::new(192, 168, 1, 10), 6060);
const HOST: SocketAddrV4 = SocketAddrV4::new(Ipv4Addr::new(192, 168, 1, 100), 6060);

// ---------------------------------------------------------------------------------------------
// Packets by hand.

fn checksum(bytes: &[u8]) -> u16 {
    let mut sum: u32 = bytes
        .chunks(2)
        .map(|c| u32::from(u16::from_be_bytes([c[0], *c.get(1).unwrap_or(&0)])))
        .sum();
    while sum > 0xFFFF {
        sum = (sum & 0xFFFF) + (sum >> 16);
    }
    !(sum as u16)
}

/// An IPv4 packet carrying UDP `payload`, with `options` (a multiple of 4 bytes) in the IP
/// header and the given flags/fragment-offset word. UDP checksum 0 (not computed, allowed).
fn ipv4_udp(payload: &[u8], options: &[u8], flags_frag: u16) -> Vec<u8> {
    assert_eq!(options.len() % 4, 0);
    let ihl = 20 + options.len();
    let udp_len = 8 + payload.len();
    let total = ihl + udp_len;
    let mut p = vec![0x40 | (ihl / 4) as u8, 0x00];
    p.extend_from_slice(&(total as u16).to_be_bytes());
    p.extend_from_slice(&[0x12, 0x34]); // identification
    p.extend_from_slice(&flags_frag.to_be_bytes());
    p.extend_from_slice(&[64, 17, 0, 0]); // TTL, UDP, checksum placeholder
    p.extend_from_slice(&SCANNER.ip().octets());
    p.extend_from_slice(&HOST.ip().octets());
    p.extend_from_slice(options);
    let c = checksum(&p);
    p[10..12].copy_from_slice(&c.to_be_bytes());
    p.extend_from_slice(&SCANNER.port().to_be_bytes());
    p.extend_from_slice(&HOST.port().to_be_bytes());
    p.extend_from_slice(&(udp_len as u16).to_be_bytes());
    p.extend_from_slice(&[0, 0]);
    p.extend_from_slice(payload);
    p
}

fn ethernet(ip: &[u8]) -> Vec<u8> {
    let mut f = vec![
        0x00, 0x1B, 0x21, 0x01, 0x02, 0x03, 0x00, 0x06, 0x77, 0x0A, 0x0B, 0x0C,
    ];
    f.extend_from_slice(&[0x08, 0x00]);
    f.extend_from_slice(ip);
    f
}

/// Ethernet with one 802.1Q tag (priority 5, VLAN 42).
fn ethernet_vlan(ip: &[u8]) -> Vec<u8> {
    let mut f = vec![
        0x00, 0x1B, 0x21, 0x01, 0x02, 0x03, 0x00, 0x06, 0x77, 0x0A, 0x0B, 0x0C,
    ];
    f.extend_from_slice(&[0x81, 0x00, 0xA0, 0x2A, 0x08, 0x00]);
    f.extend_from_slice(ip);
    f
}

/// Linux cooked v1: packet type (0 = to us), ARPHRD_ETHER, address length 6, address padded
/// to 8, protocol.
fn sll(ip: &[u8]) -> Vec<u8> {
    let mut f = vec![0x00, 0x00, 0x00, 0x01, 0x00, 0x06];
    f.extend_from_slice(&[0x00, 0x06, 0x77, 0x0A, 0x0B, 0x0C, 0x00, 0x00]);
    f.extend_from_slice(&[0x08, 0x00]);
    f.extend_from_slice(ip);
    f
}

/// Linux cooked v2: protocol, reserved, interface index, ARPHRD_ETHER, packet type, address
/// length, address padded to 8.
fn sll2(ip: &[u8]) -> Vec<u8> {
    let mut f = vec![
        0x08, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x03, 0x00, 0x01, 0x00, 0x06,
    ];
    f.extend_from_slice(&[0x00, 0x06, 0x77, 0x0A, 0x0B, 0x0C, 0x00, 0x00]);
    f.extend_from_slice(ip);
    f
}

// ---------------------------------------------------------------------------------------------
// pcap by hand.

#[derive(Clone, Copy)]
struct PcapFormat {
    big_endian: bool,
    nanos: bool,
    linktype: u32,
}

fn u16b(v: u16, be: bool) -> [u8; 2] {
    if be { v.to_be_bytes() } else { v.to_le_bytes() }
}
fn u32b(v: u32, be: bool) -> [u8; 4] {
    if be { v.to_be_bytes() } else { v.to_le_bytes() }
}

/// A pcap file. Each record: (seconds, fraction in the file's unit, bytes kept, original
/// length).
fn pcap(fmt: PcapFormat, snaplen: u32, records: &[(u32, u32, &[u8], u32)]) -> Vec<u8> {
    let be = fmt.big_endian;
    let magic: u32 = if fmt.nanos { 0xA1B2_3C4D } else { 0xA1B2_C3D4 };
    let mut f = u32b(magic, be).to_vec();
    f.extend_from_slice(&u16b(2, be));
    f.extend_from_slice(&u16b(4, be));
    f.extend_from_slice(&u32b(0, be)); // thiszone
    f.extend_from_slice(&u32b(0, be)); // sigfigs
    f.extend_from_slice(&u32b(snaplen, be));
    f.extend_from_slice(&u32b(fmt.linktype, be));
    for (sec, frac, data, orig) in records {
        f.extend_from_slice(&u32b(*sec, be));
        f.extend_from_slice(&u32b(*frac, be));
        f.extend_from_slice(&u32b(data.len() as u32, be));
        f.extend_from_slice(&u32b(*orig, be));
        f.extend_from_slice(data);
    }
    f
}

fn read(bytes: &[u8]) -> (Vec<UdpDatagram>, SkipCounts, Option<CaptureError>) {
    let mut r = CaptureReader::new(Cursor::new(bytes.to_vec())).expect("a capture");
    let mut out = Vec::new();
    let mut err = None;
    for d in r.by_ref() {
        match d {
            Ok(d) => out.push(d),
            Err(e) => err = Some(e),
        }
    }
    (out, *r.skipped(), err)
}

fn payloads(v: &[UdpDatagram]) -> Vec<&[u8]> {
    v.iter().map(|d| d.payload.as_slice()).collect()
}

// ---------------------------------------------------------------------------------------------
// tshark cross-check (local only).

fn tshark() -> Option<&'static str> {
    let ok = Command::new("tshark")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    ok.then_some("tshark")
}

fn temp_file(name: &str, bytes: &[u8]) -> PathBuf {
    let p = std::env::temp_dir().join(format!("capture-outside-{}-{name}", std::process::id()));
    std::fs::write(&p, bytes).unwrap();
    p
}

/// The UDP payloads tshark finds in `bytes` (IP reassembly off, so fragments stay fragments),
/// one per frame captured whole (tshark shows the partial payload of a snap-cut frame; we
/// skip such a datagram rather than hand on half of it).
fn tshark_payloads(name: &str, bytes: &[u8]) -> Option<Vec<Vec<u8>>> {
    let Some(t) = tshark() else {
        eprintln!("tshark not installed: skipping the cross-check of {name}");
        return None;
    };
    let path = temp_file(name, bytes);
    let out = Command::new(t)
        .args(["-n", "-o", "ip.defragment:FALSE", "-r"])
        .arg(&path)
        .args([
            "-Y",
            "udp && !_ws.malformed && ip.frag_offset == 0 && ip.flags.mf == 0 \
             && frame.len == frame.cap_len",
        ])
        .args(["-T", "fields", "-e", "udp.payload"])
        .output()
        .expect("tshark runs");
    let _ = std::fs::remove_file(&path);
    let text = String::from_utf8_lossy(&out.stdout);
    Some(
        text.lines()
            .map(|l| {
                let h: String = l.chars().filter(char::is_ascii_hexdigit).collect();
                (0..h.len())
                    .step_by(2)
                    .map(|i| u8::from_str_radix(&h[i..i + 2], 16).unwrap())
                    .collect()
            })
            .collect(),
    )
}

fn cross_check(name: &str, bytes: &[u8], ours: &[UdpDatagram]) {
    if let Some(theirs) = tshark_payloads(name, bytes) {
        let ours: Vec<Vec<u8>> = ours.iter().map(|d| d.payload.clone()).collect();
        assert_eq!(ours, theirs, "{name}: we and tshark disagree");
    }
}

// ---------------------------------------------------------------------------------------------
// pcap variants.

#[test]
fn pcap_in_both_byte_orders_and_resolutions_reads_the_same_datagrams() {
    let a = ethernet(&ipv4_udp(b"MS3 first", &[], 0x4000)); // DF set: not a fragment
    let b = ethernet(&ipv4_udp(b"MS3 second", &[], 0));
    for big_endian in [false, true] {
        for nanos in [false, true] {
            let fmt = PcapFormat {
                big_endian,
                nanos,
                linktype: 1,
            };
            let frac = if nanos { 123_456_789 } else { 123_456 };
            let file = pcap(
                fmt,
                65_535,
                &[
                    (1_700_000_000, frac, &a, a.len() as u32),
                    (1_700_000_001, 0, &b, b.len() as u32),
                ],
            );
            let (v, skipped, err) = read(&file);
            assert!(err.is_none(), "{err:?}");
            assert_eq!(payloads(&v), [&b"MS3 first"[..], b"MS3 second"]);
            assert_eq!((v[0].src, v[0].dst), (SCANNER, HOST));
            let want = Duration::new(1_700_000_000, if nanos { 123_456_789 } else { 123_456_000 });
            assert_eq!(v[0].timestamp, want, "be {big_endian} ns {nanos}");
            assert_eq!(v[1].timestamp, Duration::from_secs(1_700_000_001));
            assert_eq!((skipped.frames, skipped.total()), (2, 0));
            cross_check(&format!("pcap-be{big_endian}-ns{nanos}"), &file, &v);
        }
    }
}

#[test]
fn linux_cooked_v1_and_v2_as_tcpdump_any_writes_them() {
    for (linktype, frame) in [
        (113, sll(&ipv4_udp(b"cooked v1", &[], 0))),
        (276, sll2(&ipv4_udp(b"cooked v2", &[], 0))),
    ] {
        let fmt = PcapFormat {
            big_endian: false,
            nanos: false,
            linktype,
        };
        let file = pcap(fmt, 262_144, &[(1, 2, &frame, frame.len() as u32)]);
        let (v, skipped, err) = read(&file);
        assert!(err.is_none(), "{err:?}");
        assert_eq!(v.len(), 1, "linktype {linktype}: {skipped:?}");
        assert_eq!((v[0].src, v[0].dst), (SCANNER, HOST));
        assert!(v[0].payload.starts_with(b"cooked v"));
        cross_check(&format!("sll-{linktype}"), &file, &v);
    }
}

#[test]
fn vlan_tag_and_ip_options_are_stepped_over() {
    // Router alert (94, 4 bytes) and a NOP-padded timestamp-like option: IHL 7.
    let options = [0x94, 0x04, 0x00, 0x00, 0x01, 0x01, 0x01, 0x00];
    let frames = [
        ethernet_vlan(&ipv4_udp(b"tagged", &[], 0)),
        ethernet(&ipv4_udp(b"with options", &options, 0)),
        ethernet_vlan(&ipv4_udp(b"both", &options[..4], 0)),
    ];
    let fmt = PcapFormat {
        big_endian: false,
        nanos: false,
        linktype: 1,
    };
    let recs: Vec<_> = frames
        .iter()
        .map(|f| (5u32, 0u32, f.as_slice(), f.len() as u32))
        .collect();
    let file = pcap(fmt, 65_535, &recs);
    let (v, skipped, err) = read(&file);
    assert!(err.is_none(), "{err:?}");
    assert_eq!(payloads(&v), [&b"tagged"[..], b"with options", b"both"]);
    assert_eq!(skipped.total(), 0);
    cross_check("vlan-options", &file, &v);
}

#[test]
fn ip_fragments_are_skipped_and_counted_and_lose_nothing_else() {
    let whole = ethernet(&ipv4_udp(b"whole", &[], 0));
    // First fragment: MF set, offset 0. A later fragment: offset 185 (× 8 bytes), no MF.
    let first = ethernet(&ipv4_udp(b"first fragment", &[], 0x2000));
    let mut later = ethernet(&ipv4_udp(b"later fragment", &[], 0x00B9));
    // A later fragment has no UDP header of its own; mark the protocol as UDP anyway.
    later.truncate(14 + 20 + 4);
    let total = (later.len() - 14) as u16;
    later[16..18].copy_from_slice(&total.to_be_bytes());
    let fmt = PcapFormat {
        big_endian: true,
        nanos: false,
        linktype: 1,
    };
    let file = pcap(
        fmt,
        65_535,
        &[
            (1, 0, &first, first.len() as u32),
            (1, 1, &later, later.len() as u32),
            (1, 2, &whole, whole.len() as u32),
        ],
    );
    let (v, skipped, err) = read(&file);
    assert!(err.is_none(), "{err:?}");
    assert_eq!(payloads(&v), [&b"whole"[..]]);
    assert_eq!(skipped.ip_fragments, 2, "{skipped:?}");
    assert_eq!((skipped.frames, skipped.total()), (3, 2));
    cross_check("fragments", &file, &v);
}

#[test]
fn snap_length_cut_last_packet_is_skipped_as_truncated() {
    let a = ethernet(&ipv4_udp(&[0xAA; 300], &[], 0));
    let b = ethernet(&ipv4_udp(&[0xBB; 300], &[], 0));
    // tcpdump -s 128: the record keeps 128 bytes of a longer frame.
    let fmt = PcapFormat {
        big_endian: false,
        nanos: false,
        linktype: 1,
    };
    let file = pcap(
        fmt,
        128,
        &[
            (1, 0, &a[..128], a.len() as u32),
            (2, 0, &b[..128], b.len() as u32),
        ],
    );
    let (v, skipped, err) = read(&file);
    assert!(err.is_none(), "{err:?}");
    assert!(v.is_empty());
    assert_eq!((skipped.frames, skipped.truncated), (2, 2), "{skipped:?}");

    // Only the last one cut: the first is read in full.
    let file = pcap(
        fmt,
        400,
        &[
            (1, 0, &a, a.len() as u32),
            (2, 0, &b[..128], b.len() as u32),
        ],
    );
    let (v, skipped, err) = read(&file);
    assert!(err.is_none(), "{err:?}");
    assert_eq!(payloads(&v), [&[0xAA; 300][..]]);
    assert_eq!(skipped.truncated, 1);
    cross_check("snaplen", &file, &v);
}

#[test]
fn file_cut_off_inside_the_last_record_yields_the_rest_then_says_so() {
    let a = ethernet(&ipv4_udp(b"complete", &[], 0));
    let b = ethernet(&ipv4_udp(b"cut off", &[], 0));
    let fmt = PcapFormat {
        big_endian: false,
        nanos: true,
        linktype: 1,
    };
    let full = pcap(
        fmt,
        65_535,
        &[(1, 0, &a, a.len() as u32), (2, 0, &b, b.len() as u32)],
    );
    // Cut inside the second record's data, and inside its 16-byte record header.
    let second = 24 + 16 + a.len();
    for cut in [full.len() - 3, second + 7] {
        let (v, _, err) = read(&full[..cut]);
        assert_eq!(payloads(&v), [&b"complete"[..]], "cut {cut}");
        let err = err.expect("an error after the good record");
        assert!(
            matches!(err, CaptureError::Truncated { records: 1 }),
            "cut {cut}: {err:?}"
        );
        assert_eq!(
            err.to_string(),
            "capture ends inside a record after 1 complete records"
        );
    }
}

#[test]
fn not_a_capture_and_empty_files_are_refused_with_the_bytes_found() {
    let cases: [(&[u8], &str); 4] = [
        (b"", "(empty file)"),
        (b"{\"scanner\":1}", "7B 22 73 63 61 6E 6E 65"),
        (b"\x7FELF\x02\x01\x01\x00rest", "7F 45 4C 46 02 01 01 00"),
        (b"\xA1\xB2", "A1 B2"),
    ];
    for (bytes, shown) in cases {
        let err = CaptureReader::new(Cursor::new(bytes.to_vec())).unwrap_err();
        assert!(
            matches!(err, CaptureError::NotACapture { .. }),
            "{bytes:?}: {err:?}"
        );
        assert_eq!(
            err.to_string(),
            format!("not a pcap or pcapng file: first bytes {shown}")
        );
    }
    // A pcap magic with a header cut short is a capture cut off at its start, not a panic.
    let fmt = PcapFormat {
        big_endian: false,
        nanos: false,
        linktype: 1,
    };
    let file = pcap(fmt, 65_535, &[]);
    let err = CaptureReader::new(Cursor::new(file[..10].to_vec())).unwrap_err();
    assert!(
        matches!(err, CaptureError::ShortHeader { format: "pcap" }),
        "{err:?}"
    );
    // A header alone is an empty capture.
    let (v, skipped, err) = read(&file);
    assert!(v.is_empty() && err.is_none() && skipped.frames == 0);
}

// ---------------------------------------------------------------------------------------------
// pcapng by hand.

/// A pcapng option: code, length, value padded to 4.
fn opt(code: u16, value: &[u8], be: bool) -> Vec<u8> {
    let mut o = u16b(code, be).to_vec();
    o.extend_from_slice(&u16b(value.len() as u16, be));
    o.extend_from_slice(value);
    while !o.len().is_multiple_of(4) {
        o.push(0);
    }
    o
}

fn end_of_options(be: bool) -> Vec<u8> {
    let mut o = u16b(0, be).to_vec();
    o.extend_from_slice(&u16b(0, be));
    o
}

/// A block: type, total length, body padded to 4, total length again.
fn block(ty: u32, body: &[u8], be: bool) -> Vec<u8> {
    let mut body = body.to_vec();
    while !body.len().is_multiple_of(4) {
        body.push(0);
    }
    let total = 12 + body.len() as u32;
    let mut b = u32b(ty, be).to_vec();
    b.extend_from_slice(&u32b(total, be));
    b.extend_from_slice(&body);
    b.extend_from_slice(&u32b(total, be));
    b
}

fn shb(be: bool, comment: &str) -> Vec<u8> {
    let mut body = u32b(0x1A2B_3C4D, be).to_vec(); // byte-order magic
    body.extend_from_slice(&u16b(1, be));
    body.extend_from_slice(&u16b(0, be));
    body.extend_from_slice(&[0xFF; 8]); // section length unknown (-1)
    body.extend_from_slice(&opt(1, comment.as_bytes(), be)); // opt_comment
    body.extend_from_slice(&opt(2, b"x86_64", be)); // shb_hardware
    body.extend_from_slice(&opt(4, b"hand-written", be)); // shb_userappl
    body.extend_from_slice(&end_of_options(be));
    block(0x0A0D_0D0A, &body, be)
}

fn idb(be: bool, linktype: u16, name: &str, tsresol: Option<u8>) -> Vec<u8> {
    let mut body = u16b(linktype, be).to_vec();
    body.extend_from_slice(&u16b(0, be));
    body.extend_from_slice(&u32b(262_144, be)); // snaplen
    body.extend_from_slice(&opt(2, name.as_bytes(), be)); // if_name
    body.extend_from_slice(&opt(1, b"a comment on the interface", be));
    if let Some(r) = tsresol {
        body.extend_from_slice(&opt(9, &[r], be)); // if_tsresol
    }
    body.extend_from_slice(&end_of_options(be));
    block(1, &body, be)
}

fn epb(be: bool, interface: u32, units: u64, data: &[u8], comment: Option<&str>) -> Vec<u8> {
    let mut body = u32b(interface, be).to_vec();
    body.extend_from_slice(&u32b((units >> 32) as u32, be));
    body.extend_from_slice(&u32b(units as u32, be));
    body.extend_from_slice(&u32b(data.len() as u32, be));
    body.extend_from_slice(&u32b(data.len() as u32, be));
    body.extend_from_slice(data);
    while !body.len().is_multiple_of(4) {
        body.push(0);
    }
    if let Some(c) = comment {
        body.extend_from_slice(&opt(1, c.as_bytes(), be));
        body.extend_from_slice(&opt(2, &u32b(1, be), be)); // epb_flags: inbound
        body.extend_from_slice(&end_of_options(be));
    }
    block(6, &body, be)
}

fn simple_packet(be: bool, data: &[u8]) -> Vec<u8> {
    let mut body = u32b(data.len() as u32, be).to_vec();
    body.extend_from_slice(data);
    block(3, &body, be)
}

/// Name resolution block: one IPv4 record, then end of records.
fn nrb(be: bool) -> Vec<u8> {
    let mut rec = SCANNER.ip().octets().to_vec();
    rec.extend_from_slice(b"scanner\0");
    let mut body = u16b(1, be).to_vec();
    body.extend_from_slice(&u16b(rec.len() as u16, be));
    body.extend_from_slice(&rec);
    while !body.len().is_multiple_of(4) {
        body.push(0);
    }
    body.extend_from_slice(&[0, 0, 0, 0]);
    block(4, &body, be)
}

/// Interface statistics block with only an isb_ifdrop option.
fn isb(be: bool, interface: u32) -> Vec<u8> {
    let mut body = u32b(interface, be).to_vec();
    body.extend_from_slice(&u32b(0, be));
    body.extend_from_slice(&u32b(1_000, be));
    let drops: u64 = 3;
    let mut v = u32b((drops >> 32) as u32, be).to_vec();
    v.extend_from_slice(&u32b(drops as u32, be));
    body.extend_from_slice(&opt(5, &v, be));
    body.extend_from_slice(&end_of_options(be));
    block(5, &body, be)
}

/// A pcapng file a multi-interface capture tool could write: comments everywhere, two
/// interfaces with different link types and clocks, name resolution, statistics, a custom
/// block and a block type nobody knows, then a second section in the other byte order.
fn multi_interface_pcapng() -> Vec<u8> {
    let mut f = Vec::new();
    let le = false;
    f.extend(shb(le, "capture on the AGV, both ports"));
    f.extend(idb(le, 1, "eth0", None)); // Ethernet, microseconds
    f.extend(idb(le, 276, "any", Some(9))); // cooked v2, nanoseconds
    f.extend(nrb(le));
    f.extend(epb(
        le,
        0,
        1_700_000_000_250_000,
        &ethernet(&ipv4_udp(b"eth0 one", &[], 0)),
        Some("first"),
    ));
    // Custom block (0x00000BAD) with a private enterprise number and data.
    f.extend(block(0x0000_0BAD, &[0, 0, 0x7F, 0xFF, 1, 2, 3, 4], le));
    f.extend(epb(
        le,
        1,
        1_700_000_000_500_000_001,
        &sll2(&ipv4_udp(b"any two", &[], 0)),
        None,
    ));
    f.extend(block(0x1234_5678, b"from the future", le));
    f.extend(isb(le, 0));
    // The decryption-secrets block (0x0A) is unknown to the pcap crate too.
    f.extend(block(0x0A, &[0x54, 0x4C, 0x53, 0x4B, 0, 0, 0, 0], le));
    // A second section, big-endian, with one interface and a simple packet block.
    let be = true;
    f.extend(shb(be, "second section"));
    f.extend(idb(be, 113, "lo", Some(3))); // cooked v1, milliseconds
    f.extend(epb(
        be,
        0,
        1_700_000_002_000,
        &sll(&ipv4_udp(b"be three", &[], 0)),
        Some("big-endian"),
    ));
    f.extend(simple_packet(be, &sll(&ipv4_udp(b"be simple", &[], 0))));
    f
}

#[test]
fn pcapng_with_sections_interfaces_comments_and_unknown_blocks() {
    let file = multi_interface_pcapng();
    let (v, skipped, err) = read(&file);
    assert!(err.is_none(), "{err:?}");
    assert_eq!(
        payloads(&v),
        [&b"eth0 one"[..], b"any two", b"be three", b"be simple"]
    );
    assert_eq!(v[0].timestamp, Duration::from_micros(1_700_000_000_250_000));
    assert_eq!(
        v[1].timestamp,
        Duration::from_nanos(1_700_000_000_500_000_001)
    );
    assert_eq!(v[2].timestamp, Duration::from_millis(1_700_000_002_000));
    for d in &v {
        assert_eq!((d.src, d.dst), (SCANNER, HOST));
    }
    assert_eq!((skipped.frames, skipped.total()), (4, 0));
    cross_check("multi.pcapng", &file, &v);
}

#[test]
fn pcapng_packet_on_an_undescribed_interface_is_an_error_after_the_good_ones() {
    let mut f = shb(false, "x");
    f.extend(idb(false, 1, "eth0", None));
    f.extend(epb(false, 0, 1, &ethernet(&ipv4_udp(b"ok", &[], 0)), None));
    f.extend(epb(
        false,
        3,
        2,
        &ethernet(&ipv4_udp(b"where", &[], 0)),
        None,
    ));
    let (v, _, err) = read(&f);
    assert_eq!(payloads(&v), [&b"ok"[..]]);
    let err = err.expect("interface 3 was never described");
    assert_eq!(
        err.to_string(),
        "pcapng packet refers to undefined interface 3"
    );
}

#[test]
fn pcapng_cut_off_inside_a_block_yields_the_rest_then_says_so() {
    let file = multi_interface_pcapng();
    // Cut in the middle of the first EPB's packet data.
    let head = shb(false, "capture on the AGV, both ports").len()
        + idb(false, 1, "eth0", None).len()
        + idb(false, 276, "any", Some(9)).len()
        + nrb(false).len();
    let (v, _, err) = read(&file[..head + 40]);
    assert!(v.is_empty());
    assert!(
        matches!(err, Some(CaptureError::Truncated { records: 0 })),
        "{err:?}"
    );
}

#[test]
fn files_we_write_are_read_by_tshark_with_good_checksums() {
    // The other direction: what `PcapUdpWriter` (fixtures, the fake's recordings) writes must
    // be a capture an outside tool reads, with IPv4 and UDP checksums it accepts.
    let Some(t) = tshark() else {
        eprintln!("tshark not installed: skipping the check of our writer's output");
        return;
    };
    let mut w = capture::PcapUdpWriter::new(Vec::new()).unwrap();
    let payloads: [&[u8]; 3] = [b"odd length", b"even len", &[0xFF; 1460]];
    for (k, p) in payloads.iter().enumerate() {
        w.write(Duration::from_millis(30 * k as u64), SCANNER, HOST, p)
            .unwrap();
    }
    let path = temp_file("ours.pcap", &w.into_inner());
    let out = Command::new(t)
        .args([
            "-n",
            "-o",
            "ip.check_checksum:TRUE",
            "-o",
            "udp.check_checksum:TRUE",
            "-r",
        ])
        .arg(&path)
        .args([
            "-T",
            "fields",
            "-e",
            "ip.checksum.status",
            "-e",
            "udp.checksum.status",
        ])
        .args(["-e", "udp.srcport", "-e", "udp.dstport", "-e", "udp.length"])
        .output()
        .expect("tshark runs");
    let _ = std::fs::remove_file(&path);
    let text = String::from_utf8_lossy(&out.stdout);
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 3, "{text}");
    for (line, p) in lines.iter().zip(payloads) {
        // Wireshark's checksum status: 0 bad, 1 good, 2 unverified.
        let f: Vec<&str> = line.split('\t').collect();
        assert_eq!(f[..2], ["1", "1"], "checksums not good: {line}");
        assert_eq!(f[2..4], ["6060", "6060"], "{line}");
        assert_eq!(f[4], (8 + p.len()).to_string(), "{line}");
    }
}

#[test]
fn other_traffic_on_the_wire_is_counted_by_reason() {
    // What else a capture on the AGV holds: ARP, IPv6, TCP (the CoLa2 session), a snap-cut
    // pcapng packet; and a file of a link type we do not decode (802.11 radiotap, 127).
    let arp = {
        let mut f = ethernet(&[0; 28]);
        f[12..14].copy_from_slice(&[0x08, 0x06]);
        f
    };
    let ipv6 = {
        let mut f = ethernet(&[0x60; 40]);
        f[12..14].copy_from_slice(&[0x86, 0xDD]);
        f
    };
    let tcp = {
        let mut ip = ipv4_udp(&[0; 12], &[], 0x4000);
        ip[9] = 6;
        ethernet(&ip)
    };
    let udp = ethernet(&ipv4_udp(b"scan", &[], 0));
    let fmt = PcapFormat {
        big_endian: false,
        nanos: false,
        linktype: 1,
    };
    let recs: Vec<_> = [&arp, &ipv6, &tcp, &udp]
        .iter()
        .map(|f| (1u32, 0u32, f.as_slice(), f.len() as u32))
        .collect();
    let file = pcap(fmt, 65_535, &recs);
    let (v, skipped, err) = read(&file);
    assert!(err.is_none(), "{err:?}");
    assert_eq!(payloads(&v), [&b"scan"[..]]);
    assert_eq!(
        (skipped.not_ipv4, skipped.not_udp, skipped.frames),
        (2, 1, 4),
        "{skipped:?}"
    );
    cross_check("other-traffic", &file, &v);

    let radiotap = PcapFormat {
        big_endian: false,
        nanos: false,
        linktype: 127,
    };
    let file = pcap(radiotap, 65_535, &[(1, 0, &udp, udp.len() as u32)]);
    let (v, skipped, err) = read(&file);
    assert!(v.is_empty() && err.is_none());
    assert_eq!(skipped.unsupported_link, 1, "{skipped:?}");

    // pcapng: an EPB keeping 60 of 300 bytes (captured length < original length).
    let long = ethernet(&ipv4_udp(&[0x55; 258], &[], 0));
    let mut f = shb(false, "snap");
    f.extend(idb(false, 1, "eth0", None));
    let mut body = 0u32.to_le_bytes().to_vec();
    body.extend_from_slice(&[0; 8]);
    body.extend_from_slice(&60u32.to_le_bytes());
    body.extend_from_slice(&(long.len() as u32).to_le_bytes());
    body.extend_from_slice(&long[..60]);
    f.extend(block(6, &body, false));
    f.extend(epb(false, 0, 5, &udp, None));
    let (v, skipped, err) = read(&f);
    assert!(err.is_none(), "{err:?}");
    assert_eq!(payloads(&v), [&b"scan"[..]]);
    assert_eq!((skipped.truncated, skipped.frames), (1, 2), "{skipped:?}");
}
