//! Steady-state pipeline processing allocates nothing: the scan streams of `tests/stream`
//! (both-legs standing, moving-turn with the track's twist, two-scanners fused), each through
//! its pipeline with one reused detect line (`Pipeline::on_instance_into`), a clock filter
//! stamping its `host_time` (`clock::stamp_line`) and the scanner and marker health trackers
//! (`health`, `marker_health`) writing the station objects' `marker_health`, as dockd's worker
//! runs them: once to warm
//! the buffers up, then once more later by the capture's length, counted. Heap blocks are
//! counted by dhat's allocator (this file is its own test binary with a single test: dhat
//! allows one profiler per process).
//!
//! `cargo test -p dock-api --test allocations -- --nocapture` prints the counts, also those of
//! `Pipeline::on_instance` (a fresh line per scan) for comparison. Where the blocks of a stream
//! come from: `cargo run --release -p dock-api --example alloc_profile` (docs/performance.md).

mod stream;

use std::hint::black_box;

use dock_api::clock::{self, ClockSync};
use dock_api::health::{HealthTracker, ScanHealth};
use dock_api::marker_health::{MarkerHealthParams, MarkerHealthTracker};
use dock_api::{DetectLine, Pipeline};
use sick_proto::Instance;

#[global_allocator]
static ALLOC: dhat::Alloc = dhat::Alloc;

/// Heap blocks a steady-state scan (parse, pipeline, clock stamp, line reused) may allocate.
const MAX_STEADY_ALLOCATIONS: u64 = 0;

fn blocks() -> u64 {
    dhat::HeapStats::get().total_blocks
}

/// What dockd's worker tracks besides the pipeline: each scanner's health, the stations'
/// marker health (`dockd::health`, the same calls).
struct Health {
    scanners: Vec<HealthTracker>,
    markers: MarkerHealthTracker,
}

impl Health {
    fn new(pipeline: &Pipeline) -> Health {
        let d = pipeline.detector();
        Health {
            scanners: vec![HealthTracker::default(); pipeline.scanner_names().len()],
            markers: MarkerHealthTracker::new(d.stations(), MarkerHealthParams::of(d.params())),
        }
    }

    fn on_scan(
        &mut self,
        pipeline: &Pipeline,
        scanner: usize,
        inst: &Instance<'_>,
        now: std::time::Duration,
        line: &mut DetectLine,
    ) {
        black_box(self.scanners[scanner].update(ScanHealth::from_instance(inst), now));
        let d = pipeline.detector();
        let Some(features) = pipeline.features(scanner) else {
            return;
        };
        for st in &mut line.stations {
            let Some(si) = d.stations().iter().position(|m| m.name == st.station) else {
                continue;
            };
            let model = &d.stations()[si];
            let used = |m: usize| {
                model
                    .markers
                    .get(m)
                    .is_some_and(|mm| st.markers.contains(&mm.name))
            };
            let h = self.markers.detected(si, features, used);
            MarkerHealthTracker::write(&h, model, &mut st.marker_health);
        }
    }
}

/// Runs `scans` into the reused `line`; the station objects written.
fn run(
    pipeline: &mut Pipeline,
    clocks: &mut [ClockSync],
    health: &mut Health,
    line: &mut DetectLine,
    scans: &[stream::Scan],
) -> usize {
    let mut stations = 0;
    for scan in scans {
        let inst = Instance::parse(black_box(&scan.bytes)).expect("parses");
        pipeline
            .on_instance_into(scan.scanner, &inst, scan.at, line)
            .expect("the fixture's scans are usable");
        let receipt = i64::try_from(scan.at.as_nanos()).unwrap_or(i64::MAX);
        let len = inst.as_bytes().len();
        clock::stamp_line(&mut clocks[scan.scanner], line, inst.header(), len, receipt);
        health.on_scan(pipeline, scan.scanner, &inst, scan.at, line);
        stations += line.stations.len();
        black_box(&*line);
    }
    stations
}

#[test]
fn steady_state_pipeline_processing_allocates_nothing() {
    let _profiler = dhat::Profiler::builder().testing().build();
    let mut streams = stream::all();
    let (mut steady, mut scans) = (0, 0);
    for s in &mut streams {
        let second = s.repetition(1);
        let mut clocks = vec![ClockSync::new(); s.pipeline.scanner_names().len()];
        let mut line = DetectLine::default();
        let mut health = Health::new(&s.pipeline);
        let warm = run(
            &mut s.pipeline,
            &mut clocks,
            &mut health,
            &mut line,
            &s.scans,
        );
        let before = blocks();
        let stations = run(
            &mut s.pipeline,
            &mut clocks,
            &mut health,
            &mut line,
            &second,
        );
        let n = blocks() - before;
        // The station was found as often as in the first pass (the fixtures show it in every
        // scan of the scanner that sees it), and the clock filter maps the scans.
        assert_eq!(stations, warm, "{}", s.name);
        assert!(stations > 0 && line.host_time.is_some(), "{}", s.name);

        // For comparison: a fresh line per scan.
        let third = s.repetition(2);
        let before = blocks();
        for scan in &third {
            let inst = Instance::parse(&scan.bytes).expect("parses");
            black_box(s.pipeline.on_instance(scan.scanner, &inst, scan.at).ok());
        }
        let fresh = blocks() - before;
        println!(
            "{:<13} {} scans: {:.1} heap blocks per scan with a reused line, {:.1} with \
             on_instance",
            s.name,
            second.len(),
            n as f64 / second.len() as f64,
            fresh as f64 / third.len() as f64
        );
        steady += n;
        scans += second.len() as u64;
    }
    assert!(
        steady <= MAX_STEADY_ALLOCATIONS * scans,
        "{steady} heap blocks in {scans} steady-state scans (at most {MAX_STEADY_ALLOCATIONS} \
         each)"
    );
}
