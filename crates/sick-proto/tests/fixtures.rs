//! The shipped fixtures (`fixtures/*.pcap`) and fuzz seeds (`fuzz/seeds/`): how they are made,
//! that the committed files are exactly what this generator makes, and what a reader must find
//! in them (the counts written in `fixtures/README.md`).
//!
//! Regenerate with:
//! `cargo test -p sick-proto --test fixtures -- --ignored regenerate_fixtures`

use std::net::{Ipv4Addr, SocketAddrV4};
use std::path::{Path, PathBuf};
use std::time::Duration;

use capture::{CaptureReader, PcapUdpWriter};
use sick_proto::cola2::{ErrorCode, Reply, ReplyFrame, TypeCode, VariableValue};
use sick_proto::encode::{Layout, OwnedInstance, fragment};
use sick_proto::reassembly::{Outcome, Reassembler};
use sick_proto::{BeamRecord, BeamStatus, DataHeader, DerivedValues, GeneralSystemState, Instance};

const SCANNER: Ipv4Addr = Ipv4Addr::new(192, 168, 1, 10);
const SCANNER2: Ipv4Addr = Ipv4Addr::new(192, 168, 1, 11);
const HOST: Ipv4Addr = Ipv4Addr::new(192, 168, 1, 9);
const OTHER: Ipv4Addr = Ipv4Addr::new(192, 168, 1, 77);
/// 2026-12-13 10:00:00 UTC, the capture clock of every fixture.
const T0: Duration = Duration::from_secs(1_797_156_000);
const FRAGMENT_GAP: Duration = Duration::from_micros(100);
const SCAN_PERIOD: Duration = Duration::from_millis(30);

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Beams of a scanner at the centre of a 8 m × 6 m room, with one strip of reflective tape on
/// the wall ahead (the tape returns reflectivity 250 and the reflector bit).
fn room_beams(n: u16, start: i32, res: i32) -> Vec<BeamRecord> {
    (0..n)
        .map(|i| {
            let a = sick_proto::angle::beam_angle_rad(start, res, usize::from(i));
            let (c, s) = (a.cos(), a.sin());
            let tx = if c.abs() > 1e-9 {
                4.0 / c.abs()
            } else {
                f64::INFINITY
            };
            let ty = if s.abs() > 1e-9 {
                3.0 / s.abs()
            } else {
                f64::INFINITY
            };
            let d = tx.min(ty);
            let (x, y) = (d * c, d * s);
            let tape = x > 3.99 && (-0.3..0.3).contains(&y);
            BeamRecord {
                distance: (d * 1000.0).round() as u16,
                reflectivity: if tape { 250 } else { 40 + (i % 7) as u8 },
                status: if tape {
                    BeamStatus::VALID | BeamStatus::REFLECTOR
                } else {
                    BeamStatus::VALID
                },
            }
        })
        .collect()
}

fn scan(beams: u16, res: i32, scan: u32, layout: Layout, local_io: bool) -> OwnedInstance {
    let start = -199_229_440; // −47.5° in device coordinates.
    OwnedInstance {
        header: DataHeader {
            version_indicator: b'R',
            version_major: 1,
            version_minor: 0,
            version_release: 0,
            serial_number: 21_380_042,
            system_plug_serial: 21_380_043,
            channel: 0,
            sequence: scan,
            scan_number: 10_000 + scan,
            date_days: 20_070, // 2026-12-13, the day of T0.
            time_ms: 36_000_000 + 30 * scan,
            blocks: Default::default(),
        },
        system_state: Some(GeneralSystemState {
            state_flags: 0x01,
            monitoring_cases: [1, 0, 0, 0],
            ..Default::default()
        }),
        derived: Some(DerivedValues {
            multiplication_factor: 1,
            num_beams: beams,
            scan_time_ms: 30,
            start_angle: start,
            angular_resolution: res,
            interbeam_period_us: if beams == 1651 { 14 } else { 10 },
        }),
        beams: Some(room_beams(beams, start, res)),
        intrusion: None,
        application: None,
        local_io: local_io.then(|| vec![0; 64]),
        layout,
    }
}

/// nanoScan3: 1651 beams at 0.1667°, real block layout with local I/O (6812 bytes, 5 datagrams).
fn nanoscan3(n: u32) -> Vec<u8> {
    scan(1651, 699_050, n, Layout::NanoScan3, true).encode()
}

/// microScan3: 2751 beams at 0.1°, contiguous blocks (11 104 bytes, 8 datagrams).
fn microscan3(n: u32) -> Vec<u8> {
    scan(2751, 419_430, n, Layout::Contiguous, false).encode()
}

struct Pcap {
    w: PcapUdpWriter<Vec<u8>>,
    t: Duration,
}

impl Pcap {
    fn new() -> Self {
        Pcap {
            w: PcapUdpWriter::new(Vec::new()).unwrap(),
            t: T0,
        }
    }
    fn send(&mut self, from: Ipv4Addr, port: u16, d: &[u8]) {
        let src = SocketAddrV4::new(from, 50_000);
        self.w
            .write(self.t, src, SocketAddrV4::new(HOST, port), d)
            .unwrap();
        self.t += FRAGMENT_GAP;
    }
    fn next_scan(&mut self) {
        self.t += SCAN_PERIOD;
    }
    fn bytes(self) -> Vec<u8> {
        self.w.into_inner()
    }
}

fn clean(make: fn(u32) -> Vec<u8>, scans: u32) -> Vec<u8> {
    let mut p = Pcap::new();
    for n in 0..scans {
        for d in fragment(&make(n), 1000 + n, 1436) {
            p.send(SCANNER, 6060, &d);
        }
        p.next_scan();
    }
    p.bytes()
}

/// The fault fixture; its expected counts are in fixtures/README.md.
fn faults() -> Vec<u8> {
    let mut p = Pcap::new();
    let frags = |n: u32| fragment(&nanoscan3(n), 100 + n, 1436);
    // A (id 100): reordered, completes.
    let a = frags(0);
    for k in [3, 1, 0, 4, 2] {
        p.send(SCANNER, 6060, &a[k]);
    }
    p.next_scan();
    // B (id 101): fragment 2 lost, expires incomplete.
    for (k, d) in frags(1).iter().enumerate() {
        if k != 2 {
            p.send(SCANNER, 6060, d);
        }
    }
    p.next_scan();
    // C (id 102): fragment 1 duplicated, and fragment 0 repeated after completion; completes.
    let c = frags(2);
    for k in [0, 1, 1, 2, 3, 4, 0] {
        p.send(SCANNER, 6060, &c[k]);
    }
    p.next_scan();
    // D (id 103): fragment 3 cut to 10 bytes (malformed), expires incomplete.
    for (k, d) in frags(3).iter().enumerate() {
        p.send(SCANNER, 6060, if k == 3 { &d[..10] } else { d });
    }
    p.next_scan();
    // E (id 104): intact, followed by a copy of its fragment 1 with a bad marker (malformed).
    let e = frags(4);
    for d in &e {
        p.send(SCANNER, 6060, d);
    }
    let mut bad = e[1].clone();
    bad[..4].copy_from_slice(b"MS4 ");
    p.send(SCANNER, 6060, &bad);
    // Garbage from another device on the same port (3 malformed), and one ARP frame (skipped).
    for g in [&b"hello from another device"[..], &[0xFF; 40], b"MS3 "] {
        p.send(OTHER, 6060, g);
    }
    let mut arp = vec![0xFF; 6];
    arp.extend_from_slice(&[0x02, 0, 192, 168, 1, 77, 0x08, 0x06]);
    arp.extend_from_slice(&[0, 1, 8, 0, 6, 4, 0, 1]);
    arp.extend_from_slice(&[
        0x02, 0, 192, 168, 1, 77, 192, 168, 1, 77, 0, 0, 0, 0, 0, 0, 192, 168, 1, 9,
    ]);
    p.w.write_raw_frame(p.t, &arp).unwrap();
    p.next_scan();
    // F (id 105): a fragment re-cut at offset 700 overlaps fragment 0; rejected with 3 followers.
    let f_bytes = nanoscan3(5);
    let f = fragment(&f_bytes, 105, 1436);
    p.send(SCANNER, 6060, &f[0]);
    p.send(SCANNER, 6060, &f[1]);
    let mut overlap = Vec::new();
    sick_proto::datagram::DatagramHeader {
        major: 1,
        minor: 0,
        total_length: f_bytes.len() as u32,
        identification: 105,
        fragment_offset: 700,
    }
    .encode(&mut overlap);
    overlap.extend_from_slice(&f_bytes[700..700 + 1436]);
    p.send(SCANNER, 6060, &overlap);
    for d in &f[2..] {
        p.send(SCANNER, 6060, d);
    }
    p.next_scan();
    // G (id 106): intact. H: a second scanner on port 6061 reusing identification 100; intact.
    for d in frags(6) {
        p.send(SCANNER, 6060, &d);
    }
    for d in fragment(&nanoscan3(7), 100, 1436) {
        p.send(SCANNER2, 6061, &d);
    }
    p.bytes()
}

fn seeds() -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let nano = nanoscan3(0);
    let micro = microscan3(0);
    for (k, d) in fragment(&nano, 1, 1436).iter().enumerate() {
        out.push((format!("datagram/nanoscan3-{k}.bin"), d.clone()));
    }
    out.push((
        "datagram/microscan3-0.bin".into(),
        fragment(&micro, 2, 1436).remove(0),
    ));
    out.push(("instance/nanoscan3.bin".into(), nano.clone()));
    out.push(("instance/microscan3.bin".into(), micro));
    out.push((
        "instance/small-contiguous.bin".into(),
        scan(16, 699_050, 1, Layout::Contiguous, true).encode(),
    ));
    let replies = [
        ReplyFrame {
            session_id: 0x1234_5678,
            request_id: 1,
            reply: Reply::SessionOpened,
        },
        ReplyFrame {
            session_id: 0x1234_5678,
            request_id: 2,
            reply: Reply::variable(&VariableValue::TypeCode(TypeCode("NANS3-AAAZ30AN1".into()))),
        },
        ReplyFrame {
            session_id: 0x1234_5678,
            request_id: 3,
            reply: Reply::variable(&VariableValue::FirmwareVersion("V1.2.0".into())),
        },
        ReplyFrame {
            session_id: 0x1234_5678,
            request_id: 4,
            reply: Reply::Error(ErrorCode::INVALID_DATA),
        },
        ReplyFrame {
            session_id: 0x1234_5678,
            request_id: 5,
            reply: Reply::MethodReturn {
                index: 0xB0,
                data: vec![0, 0],
            },
        },
    ];
    for (k, r) in replies.iter().enumerate() {
        out.push((format!("cola2_reply/reply-{k}.bin"), r.encode()));
    }
    // The reassembler target reads a stream of u16-length-prefixed datagrams.
    let mut stream = Vec::new();
    for d in fragment(&nano, 9, 1436).iter().rev() {
        stream.extend_from_slice(&(d.len() as u16).to_le_bytes());
        stream.extend_from_slice(d);
    }
    out.push(("reassembler/nanoscan3-reversed.bin".into(), stream));
    out
}

fn all_files() -> Vec<(PathBuf, Vec<u8>)> {
    let mut v = vec![
        (
            PathBuf::from("fixtures/nanoscan3-layout.pcap"),
            clean(nanoscan3, 3),
        ),
        (
            PathBuf::from("fixtures/microscan3-2751.pcap"),
            clean(microscan3, 2),
        ),
        (PathBuf::from("fixtures/faults.pcap"), faults()),
    ];
    for (name, bytes) in seeds() {
        v.push((PathBuf::from("fuzz/seeds").join(name), bytes));
    }
    v
}

#[test]
#[ignore = "writes fixtures/ and fuzz/seeds/; run by hand after changing the generator"]
fn regenerate_fixtures() {
    for (rel, bytes) in all_files() {
        let path = root().join(&rel);
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, bytes).unwrap();
    }
}

#[test]
fn committed_fixtures_are_what_the_generator_makes() {
    for (rel, bytes) in all_files() {
        let found = std::fs::read(root().join(&rel))
            .unwrap_or_else(|e| panic!("{}: {e}; run regenerate_fixtures", rel.display()));
        assert!(
            found == bytes,
            "{} differs from the generator; run regenerate_fixtures",
            rel.display()
        );
    }
}

#[derive(Debug, Default, PartialEq, Eq)]
struct Counts {
    datagrams: u32,
    scans: u32,
    incomplete: u32,
    malformed: u32,
    rejected: u32,
    duplicates: u32,
    skipped: u64,
}

fn count(file: &str) -> (Counts, Vec<Vec<u8>>) {
    let mut r = Reassembler::default();
    let mut c = Counts::default();
    let mut scans = Vec::new();
    let mut reader = CaptureReader::open(root().join(file)).unwrap();
    for d in reader.by_ref() {
        let d = d.unwrap();
        c.incomplete += r.expire(d.timestamp).len() as u32;
        c.datagrams += 1;
        match r.push((d.src, d.dst.port()), &d.payload, d.timestamp) {
            Outcome::Complete(s) => {
                c.scans += 1;
                scans.push(s.bytes.to_vec());
            }
            Outcome::Pending { .. } => {}
            Outcome::Evicted { evicted, .. } => {
                panic!("a recorded stream needs no eviction, evicted {evicted:?}")
            }
            Outcome::Duplicate { .. } => c.duplicates += 1,
            Outcome::Rejected { .. } => c.rejected += 1,
            Outcome::Malformed { .. } => c.malformed += 1,
        }
    }
    c.incomplete += r.expire(Duration::MAX).len() as u32;
    c.skipped = reader.skipped().total();
    (c, scans)
}

#[test]
fn nanoscan3_fixture_holds_three_scans_of_five_datagrams_in_the_real_layout() {
    let (c, scans) = count("fixtures/nanoscan3-layout.pcap");
    assert_eq!(
        c,
        Counts {
            datagrams: 15,
            scans: 3,
            ..Counts::default()
        }
    );
    for s in &scans {
        assert_eq!(s.len(), 6812);
        let i = Instance::parse(s).unwrap();
        assert_eq!(i.header().blocks.measurement_data.offset, 124);
        assert_eq!(i.measurement().unwrap().len(), 1651);
        assert!(
            i.measurement()
                .unwrap()
                .iter()
                .any(|b| b.status.reflector())
        );
    }
}

#[test]
fn microscan3_fixture_holds_two_scans_of_2751_beams_in_eight_datagrams() {
    let (c, scans) = count("fixtures/microscan3-2751.pcap");
    assert_eq!(
        c,
        Counts {
            datagrams: 16,
            scans: 2,
            ..Counts::default()
        }
    );
    assert_eq!(
        Instance::parse(&scans[0])
            .unwrap()
            .measurement()
            .unwrap()
            .len(),
        2751
    );
}

#[test]
fn faults_fixture_gives_the_counts_in_the_readme() {
    let (c, scans) = count("fixtures/faults.pcap");
    assert_eq!(
        c,
        Counts {
            datagrams: 46,
            scans: 5,
            incomplete: 2,
            malformed: 5,
            rejected: 4,
            duplicates: 2,
            skipped: 1
        }
    );
    let ids: Vec<u32> = scans
        .iter()
        .map(|s| Instance::parse(s).unwrap().header().sequence)
        .collect();
    assert_eq!(ids, vec![0, 2, 4, 6, 7]);
}
