//! The detector's output on every fixture capture, against the committed record of it
//! (`tests/golden/fixtures.txt`): a guard for speed work on `dock-detect`, which must not
//! change what the detector finds.
//!
//! Each capture runs through reassembly and [`Pipeline::on_instance`] as `dockctl detect` runs
//! it (motion compensation with the track's twist, tape self-calibration, fusion), and each
//! scan writes one record: the detect line's stations as JSON, and at full precision (`{:?}` of
//! `f64` prints the shortest string that reads back to the same bits) the drop counts,
//! threshold, tape correction, sums over all points and segments, every coded face and marker,
//! the tape samples and the station fit of the scan's own features.
//!
//! Compared token by token: words and integers exactly, other numbers within 1e-12 relative
//! (a different libm may round a sine differently in the last bit; this build reproduces the
//! record to the bit, see docs/performance.md). When the detector's results change on purpose,
//! rewrite the record and review its diff:
//! `DOCKD_WRITE_GOLDEN=1 cargo test -p dock-api --test fixture_golden`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use capture::CaptureReader;
use dock_api::Pipeline;
use dock_detect::{Detector, ScanFeatures};
use sick_proto::Instance;
use sick_proto::reassembly::{Limits, Outcome, Reassembler};

/// Relative tolerance of numbers that are not integers.
const REL_TOL: f64 = 1e-12;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn golden_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden/fixtures.txt")
}

/// The fixture folders with a capture and its configuration, sorted.
fn fixtures() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(root().join("fixtures"))
        .expect("fixtures/ exists")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.join("capture.pcap").is_file() && p.join("dockd.toml").is_file())
        .collect();
    v.sort();
    v
}

/// One scan's full-precision record (one line).
fn record(det: &Detector, f: &ScanFeatures) -> String {
    let mut s = String::new();
    let (mut px, mut py, mut pr) = (0.0, 0.0, 0.0);
    for q in &f.points {
        px += q.position.x;
        py += q.position.y;
        pr += q.range;
    }
    let c = &f.counts;
    let _ = write!(
        s,
        " counts {} {} {} {} {} {} {} {} {} {} {} {} {}",
        c.beams,
        c.beams_status,
        c.beams_range,
        c.segments,
        c.short_runs,
        c.length_mismatch,
        c.undecodable,
        c.unknown_code,
        c.low_margin,
        c.low_contrast,
        c.over_limit,
        c.unpaired,
        c.markers
    );
    let _ = write!(s, " threshold {:?} tape {:?}", f.threshold, f.tape);
    let _ = write!(s, " points {} {px:?} {py:?} {pr:?}", f.points.len());
    let mut seg = [0.0f64; 6];
    for g in &f.segments {
        for (acc, v) in seg.iter_mut().zip([
            g.length,
            g.rms,
            g.from.x + g.from.y,
            g.to.x + g.to.y,
            g.line.direction.x + 2.0 * g.line.direction.y,
            g.covariance[(0, 0)] + g.covariance[(0, 1)] + g.covariance[(1, 1)] + g.mean_range,
        ]) {
            *acc += v;
        }
    }
    let _ = write!(s, " segments {} {seg:?}", f.segments.len());
    for x in &f.faces {
        let a = x.assignment.map(|a| (a.station, a.marker, a.face));
        let _ = write!(
            s,
            " face {} {} {} {:?} {:?} {:?} {:?} {:?} {:?} {:?}",
            x.segment,
            x.code,
            x.points,
            x.point_range,
            [x.from.x, x.from.y, x.to.x, x.to.y],
            [x.line.direction.x, x.line.direction.y],
            x.spacing,
            x.length,
            x.margin,
            a
        );
    }
    for m in &f.markers {
        let faces: Vec<(usize, usize)> = m.faces.iter().map(|o| (o.face, o.model_face)).collect();
        let _ = write!(
            s,
            " marker {} {} {:?} {:?} {faces:?}",
            m.station,
            m.marker,
            [m.centre.x, m.centre.y, m.yaw],
            m.score
        );
    }
    for t in det.tape_samples(f) {
        let _ = write!(s, " tape_sample {t:?}");
    }
    let report = det.fit_report(&[f]);
    for x in &report.fits {
        let (p, d, v) = (&x.pose, &x.dock, &x.covariance);
        let _ = write!(
            s,
            " fit {} {:?} {:?} {:?} {} {:?} {:?} {:?} {:?}",
            x.station,
            x.markers,
            [p.translation.x, p.translation.y, p.rotation.angle()],
            [d.translation.x, d.translation.y, d.rotation.angle()],
            x.points,
            x.rms,
            [
                v[(0, 0)],
                v[(0, 1)],
                v[(0, 2)],
                v[(1, 1)],
                v[(1, 2)],
                v[(2, 2)]
            ],
            x.extra_faces,
            x.faces
        );
    }
    let _ = write!(s, " rejected {:?}", report.rejected);
    s
}

/// Every record of one fixture.
fn run_fixture(dir: &Path) -> Vec<String> {
    let cfg = dock_config::load(dir.join("dockd.toml")).expect("the fixture's config loads");
    let mut p = Pipeline::new(&cfg).expect("pipeline");
    let limits = Limits {
        timeout: cfg.daemon.reassembly_timeout,
        ..Limits::default()
    };
    let mut r = Reassembler::new(limits);
    let mut reader = CaptureReader::open(dir.join("capture.pcap")).expect("capture opens");
    let name = dir.file_name().unwrap().to_string_lossy().to_string();
    let mut out = Vec::new();
    while let Some(d) = reader.next_datagram() {
        let d = d.expect("the capture reads");
        let _ = r.expire(d.timestamp);
        let Some(scanner) = p.scanner_for(d.dst.port(), std::net::SocketAddr::V4(d.src)) else {
            continue;
        };
        let Outcome::Complete(scan) = r.push((d.src, d.dst.port()), &d.payload, d.timestamp) else {
            continue;
        };
        let Ok(inst) = Instance::parse(&scan.bytes) else {
            continue;
        };
        // The stations of the detect line (fused over the scanners, filtered), as written.
        let line = match p.on_instance(scanner, &inst, d.timestamp) {
            Ok(l) => serde_json::to_string(&l.stations).expect("serializes"),
            Err(e) => format!("refused {e}"),
        };
        let features = p.features(scanner).map(|f| record(p.detector(), f));
        out.push(format!(
            "{name} {} scanner {scanner} line {line}{}",
            out.len(),
            features.unwrap_or_default()
        ));
    }
    out
}

fn tokens(s: &str) -> impl Iterator<Item = &str> {
    s.split(|c: char| c.is_whitespace() || ",()[]{}:=\"".contains(c))
        .filter(|t| !t.is_empty())
}

/// Whether two tokens agree: equal, or both non-integer numbers within [`REL_TOL`].
fn same(a: &str, b: &str) -> bool {
    if a == b {
        return true;
    }
    match (a.parse::<f64>(), b.parse::<f64>()) {
        (Ok(x), Ok(y)) if a.parse::<i64>().is_err() || b.parse::<i64>().is_err() => {
            (x - y).abs() <= REL_TOL * x.abs().max(y.abs()).max(1.0)
        }
        _ => false,
    }
}

#[test]
fn the_detector_finds_on_every_fixture_what_the_record_says() {
    let dirs = fixtures();
    assert!(dirs.len() >= 10, "fixtures found: {dirs:?}");
    let got: Vec<String> = dirs.iter().flat_map(|d| run_fixture(d)).collect();
    if std::env::var_os("DOCKD_WRITE_GOLDEN").is_some() {
        let path = golden_path();
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, got.join("\n") + "\n").unwrap();
        return;
    }
    let want = std::fs::read_to_string(golden_path()).expect(
        "tests/golden/fixtures.txt exists (write it with DOCKD_WRITE_GOLDEN=1, see the module docs)",
    );
    let want: Vec<&str> = want.lines().collect();
    assert_eq!(got.len(), want.len(), "number of scans over all fixtures");
    let mut exact = 0;
    for (g, w) in got.iter().zip(&want) {
        if g == w {
            exact += 1;
            continue;
        }
        let (tg, tw): (Vec<&str>, Vec<&str>) = (tokens(g).collect(), tokens(w).collect());
        assert_eq!(
            tg.len(),
            tw.len(),
            "record shape differs:\n got {g}\nwant {w}"
        );
        for (a, b) in tg.iter().zip(&tw) {
            assert!(same(a, b), "{a} != {b} in\n got {g}\nwant {w}");
        }
    }
    eprintln!("{exact} of {} records identical to the bit", got.len());
}
