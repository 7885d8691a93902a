//! A realistic scan stream for the allocation test and its profiling examples: the fixture
//! captures `both-legs` (standing), `moving-turn` (0.25 m/s turning 5°/s, the track's twist)
//! and `two-scanners` (fusion of a fresh scan of the other scanner), reassembled as
//! `dockctl detect` reassembles them, each with the pipeline its `dockd.toml` builds. The
//! capture repeats as often as asked, each repetition later by the capture's length on both
//! clocks (the receipts and the scanner's stamps in the data header), so the pipeline, its
//! track and a clock filter see one continuous stream.

#![allow(dead_code)]

use std::path::PathBuf;
use std::time::Duration;

use bytes::Bytes;
use capture::CaptureReader;
use dock_api::Pipeline;
use sick_proto::reassembly::{Limits, Outcome, Reassembler};

/// The fixtures of the stream (folders under `fixtures/`).
pub const FIXTURES: [&str; 3] = ["both-legs", "moving-turn", "two-scanners"];

/// One complete scan: its scanner, its reassembled instance and the capture time of its last
/// datagram (the pipeline's `now`).
#[derive(Debug)]
pub struct Scan {
    pub scanner: usize,
    pub bytes: Bytes,
    pub at: Duration,
}

/// A fixture's pipeline and its scans, in capture order.
#[derive(Debug)]
pub struct Stream {
    pub name: &'static str,
    pub pipeline: Pipeline,
    pub scans: Vec<Scan>,
    /// The capture's length (from its first scan to one cycle after its last, in whole
    /// milliseconds): repetition `k` is `k` times this later.
    pub span: Duration,
}

/// Loads one fixture.
pub fn load(name: &'static str) -> Stream {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures")
        .join(name);
    let cfg = dock_config::load(dir.join("dockd.toml")).expect("the fixture's config loads");
    let pipeline = Pipeline::new(&cfg).expect("pipeline");
    let mut r = Reassembler::new(Limits {
        timeout: cfg.daemon.reassembly_timeout,
        ..Limits::default()
    });
    let mut reader = CaptureReader::open(dir.join("capture.pcap")).expect("capture opens");
    let mut scans = Vec::new();
    while let Some(d) = reader.next_datagram() {
        let d = d.expect("the capture reads");
        let _ = r.expire(d.timestamp);
        let Some(scanner) = pipeline.scanner_for(d.dst.port(), std::net::SocketAddr::V4(d.src))
        else {
            continue;
        };
        if let Outcome::Complete(scan) = r.push((d.src, d.dst.port()), &d.payload, d.timestamp) {
            scans.push(Scan {
                scanner,
                bytes: scan.bytes,
                at: d.timestamp,
            });
        }
    }
    let first = scans.first().map_or(Duration::ZERO, |s| s.at);
    let last = scans.last().map_or(Duration::ZERO, |s| s.at);
    let span = Duration::from_millis((last - first).as_millis() as u64 + CYCLE_MS);
    Stream {
        name,
        pipeline,
        scans,
        span,
    }
}

/// The scan cycle of the fixtures' scanners (ms).
const CYCLE_MS: u64 = 30;

impl Stream {
    /// The scans of repetition `k` (0: the capture itself): stamps, scan numbers and sequence
    /// numbers moved on by `k` times the capture's span and scan count.
    pub fn repetition(&self, k: u32) -> Vec<Scan> {
        use sick_proto::wire::data_header::field;
        let span_ms = self.span.as_millis() as u64 * u64::from(k);
        let count = self.scans.len() as u32 * k;
        self.scans
            .iter()
            .map(|s| {
                let mut b = s.bytes.to_vec();
                let inst = sick_proto::Instance::parse(&s.bytes).expect("the capture parses");
                let h = inst.header();
                let unix = sick_proto::stamp_to_unix_ms(h.date_days, h.time_ms) + span_ms;
                let (days, ms) = sick_proto::unix_ms_to_stamp(unix);
                let put =
                    |b: &mut [u8], at: usize, v: &[u8]| b[at..at + v.len()].copy_from_slice(v);
                put(&mut b, field::DATE_DAYS, &days.to_le_bytes());
                put(&mut b, field::TIME_MS, &ms.to_le_bytes());
                put(
                    &mut b,
                    field::SCAN_NUMBER,
                    &(h.scan_number + count).to_le_bytes(),
                );
                put(&mut b, field::SEQUENCE, &(h.sequence + count).to_le_bytes());
                Scan {
                    scanner: s.scanner,
                    bytes: Bytes::from(b),
                    at: s.at + self.span * k,
                }
            })
            .collect()
    }
}

/// Every fixture of [`FIXTURES`].
pub fn all() -> Vec<Stream> {
    FIXTURES.iter().map(|&n| load(n)).collect()
}
