//! The pipeline on synthetic instances of the example station: truth in, detect line out.
//!
//! Tolerances: the synthetic scans are noiseless except for the wire's 1 mm range quantum, so
//! every point lies within q = 0.5 mm of its true face. A least-squares line through points all
//! within q of the truth is offset by at most q, and turned by at most 2q over the face's
//! visible span; the station fit is at least as good as its best face. Hence position within
//! 2q = 1 mm and yaw within 2q / 0.21 m ≈ 4.8 mrad (one 0.21 m face, the worst case).

mod stream;
mod synth;

use std::f64::consts::FRAC_PI_2;
use std::net::{IpAddr, SocketAddr};
use std::path::PathBuf;
use std::time::Duration;

use dock_api::json::DetectLine;
use dock_api::pipeline::{Pipeline, PipelineError};
use dock_config::Config;
use dock_detect::geometry::pose;
use dock_detect::{Pose, StationModel};
use sick_proto::{BeamRecord, BeamStatus, Instance};

const Q: f64 = synth::RANGE_QUANTUM_M / 2.0;
const POS_TOL: f64 = 2.0 * Q;
const YAW_TOL: f64 = 2.0 * Q / 0.21;

fn config(file: &str) -> Config {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../config")
        .join(file);
    dock_config::load(path).unwrap()
}

fn run(
    p: &mut Pipeline,
    cfg: &Config,
    scanner: usize,
    truth: &Pose,
    n: u32,
    now_ms: u64,
) -> DetectLine {
    let bytes = synth::instance(
        &cfg.stations[0],
        cfg.bits,
        truth,
        &cfg.scanners[scanner].mount,
        n,
    );
    let inst = Instance::parse(&bytes).unwrap();
    p.on_instance(scanner, &inst, Duration::from_millis(now_ms))
        .unwrap()
}

fn wrap(a: f64) -> f64 {
    dock_api::json::wrap_angle(a)
}

fn assert_pose(got: &dock_api::json::PoseJson, want: &Pose, what: &str) {
    let (dx, dy) = (got.x - want.translation.x, got.y - want.translation.y);
    let dyaw = wrap(got.yaw - want.rotation.angle());
    assert!(
        dx.abs() <= POS_TOL && dy.abs() <= POS_TOL && dyaw.abs() <= YAW_TOL,
        "{what}: got {got:?}, want ({}, {}, {}); off by ({dx:.5}, {dy:.5}, {dyaw:.5})",
        want.translation.x,
        want.translation.y,
        want.rotation.angle()
    );
}

fn dock_of(station: &StationModel, truth: &Pose) -> Pose {
    truth * station.dock
}

#[test]
fn a_scan_of_the_example_station_gives_its_pose_dock_and_correction() {
    let cfg = config("dockd.toml");
    let mut p = Pipeline::new(&cfg).unwrap();
    // Station 0.8 m ahead of the scanner, a little to the left, turned by 3 degrees.
    let truth = pose(1.2, 0.05, -FRAC_PI_2 + 3f64.to_radians());
    let line = run(&mut p, &cfg, 0, &truth, 7, 1000);

    assert_eq!(line.scanner, "front");
    assert_eq!(line.scan_number, 7);
    assert_eq!(line.timestamp, "2026-12-13T10:00:00.210Z");
    let mut codes: Vec<u32> = line.segments.iter().map(|s| s.code).collect();
    codes.sort_unstable();
    assert_eq!(codes, [2, 5, 7, 7], "{line:#?}");
    let mut markers: Vec<&str> = line.markers.iter().map(|m| m.marker.as_str()).collect();
    markers.sort_unstable();
    assert_eq!(markers, ["left", "right"]);
    for m in &line.markers {
        let model = cfg.stations[0]
            .markers
            .iter()
            .find(|x| x.name == m.marker)
            .unwrap();
        let (x, y) = synth::apply(&truth, model.centre.x, model.centre.y);
        assert!(
            (m.x - x).abs() < 2.0 * POS_TOL && (m.y - y).abs() < 2.0 * POS_TOL,
            "{m:?}"
        );
    }

    assert_eq!(line.stations.len(), 1, "{line:#?}");
    let s = &line.stations[0];
    assert_eq!(s.station, "AS1");
    assert_eq!(s.markers, ["left", "right"]);
    assert_eq!(s.scanners, ["front"]);
    assert_pose(&s.pose, &truth, "pose");
    let dock = dock_of(&cfg.stations[0], &truth);
    assert_pose(&s.dock, &dock, "dock");
    assert_eq!(
        s.dock, s.dock_filtered,
        "one detection: the average is the detection"
    );
    assert!(s.rms <= Q, "rms {} above the quantisation bound", s.rms);
    assert!(s.points >= 4 * 20, "{} points", s.points);
    // The correction is the docking pose in its own axes.
    let (sn, cs) = s.dock_filtered.yaw.sin_cos();
    let (x, y) = (s.dock_filtered.x, s.dock_filtered.y);
    assert!((s.correction.dx - (cs * x + sn * y)).abs() < 1e-5);
    assert!((s.correction.dy - (-sn * x + cs * y)).abs() < 1e-5);
    assert!((s.correction.dyaw - s.dock_filtered.yaw).abs() < 1e-6);

    let json = serde_json::to_string(&line).unwrap();
    assert!(!json.contains('\n'));
    assert_eq!(p.counters(0).unwrap().with_station, 1);
    assert_eq!(line.markers.len(), 2);
}

#[test]
fn a_docked_vehicle_reads_zero_correction() {
    let cfg = config("dockd.toml");
    let mut p = Pipeline::new(&cfg).unwrap();
    // base_link at the docking pose: the station frame is dock⁻¹ in base_link.
    let truth = cfg.stations[0].dock.inverse();
    let line = run(&mut p, &cfg, 0, &truth, 1, 0);
    let c = &line.stations[0].correction;
    assert!(
        c.dx.abs() <= POS_TOL && c.dy.abs() <= POS_TOL && c.dyaw.abs() <= YAW_TOL,
        "{c:?}"
    );
}

/// The filter alone: poses 10 cm apart scan after scan are no vehicle's motion (with the
/// track estimate on, each would restart the track and wait for confirmation; see
/// `tests/motion.rs`), so the track estimate is off here.
#[test]
fn the_filter_averages_the_window_and_reset_clears_it() {
    let mut cfg = config("dockd.toml");
    cfg.detector.motion_track = false;
    let window = cfg.stations[0].filter_window;
    let mut p = Pipeline::new(&cfg).unwrap();
    let near = pose(1.20, 0.0, -FRAC_PI_2);
    let far = pose(1.30, 0.0, -FRAC_PI_2);
    let mut last = None;
    for k in 0..window as u32 {
        let truth = if k % 2 == 0 { near } else { far };
        last = Some(run(&mut p, &cfg, 0, &truth, k, u64::from(k) * 30));
    }
    let s = &last.unwrap().stations[0];
    // Three at `near`, two at `far`: the mean docking x is 0.04 m beyond `near`'s.
    let near_dock = dock_of(&cfg.stations[0], &near).translation.x;
    let far_dock = dock_of(&cfg.stations[0], &far).translation.x;
    let mean = (3.0 * near_dock + 2.0 * far_dock) / 5.0;
    assert!(
        (s.dock_filtered.x - mean).abs() <= POS_TOL,
        "{} vs {mean}",
        s.dock_filtered.x
    );
    assert!((s.dock.x - near_dock).abs() <= POS_TOL);

    assert!(p.reset("AS1"));
    assert!(!p.reset("AS9"));
    let s = run(&mut p, &cfg, 0, &far, 99, 3000).stations.remove(0);
    assert_eq!(
        s.dock, s.dock_filtered,
        "after a reset the window starts again"
    );
}

#[test]
fn a_jump_is_held_back_one_scan_then_restarts_the_window_or_is_dropped() {
    let cfg = config("dockd.toml");
    let mut p = Pipeline::new(&cfg).unwrap();
    let here = pose(1.20, 0.0, -FRAC_PI_2);
    let there = pose(1.20, 0.5, -FRAC_PI_2);
    for k in 0..5u32 {
        let s = run(&mut p, &cfg, 0, &here, k, u64::from(k) * 30)
            .stations
            .remove(0);
        // The first detection waits for the second to agree with it.
        assert_eq!(s.held, k == 0, "scan {k}");
    }
    let here_dock = dock_of(&cfg.stations[0], &here);
    let there_dock = dock_of(&cfg.stations[0], &there);
    // One scan 0.5 m off: reported as seen, but held out of the average and the correction.
    let s = run(&mut p, &cfg, 0, &there, 5, 150).stations.remove(0);
    assert!(s.held);
    assert_pose(&s.dock, &there_dock, "the held scan's own dock");
    assert_pose(&s.dock_filtered, &here_dock, "the mean before it");
    // Back where it was: the jump was a single wrong fit, dropped.
    let s = run(&mut p, &cfg, 0, &here, 6, 180).stations.remove(0);
    assert!(!s.held);
    assert_pose(&s.dock_filtered, &here_dock, "the outlier never entered");
    // Two agreeing scans elsewhere: the window restarts from them.
    assert!(run(&mut p, &cfg, 0, &there, 7, 210).stations[0].held);
    let s = run(&mut p, &cfg, 0, &there, 8, 240).stations.remove(0);
    assert!(!s.held);
    assert_pose(&s.dock_filtered, &there_dock, "restarted at the new pose");
}

#[test]
fn fresh_scans_of_two_scanners_are_fused_and_stale_ones_are_not() {
    let cfg = config("two-scanners.toml");
    let window = cfg.daemon.fusion_window.as_millis() as u64;
    let mut p = Pipeline::new(&cfg).unwrap();
    // The station on the vehicle's left, faces towards it: front and rear scanner both see it.
    let truth = pose(0.0, 1.0, 0.0);
    let front = run(&mut p, &cfg, 0, &truth, 1, 1000);
    assert_eq!(front.stations[0].scanners, ["front"]);
    let rear = run(&mut p, &cfg, 1, &truth, 1, 1000 + window / 2);
    assert_eq!(rear.stations[0].scanners, ["rear", "front"]);
    assert_pose(&rear.stations[0].pose, &truth, "fused pose");
    let fused_points = rear.stations[0].points;
    assert!(
        fused_points > front.stations[0].points,
        "fusion adds the other scanner's points"
    );

    // Much later, the front's features are stale: the rear fits alone.
    let rear = run(&mut p, &cfg, 1, &truth, 2, 1000 + 10 * window);
    assert_eq!(rear.stations[0].scanners, ["rear"]);
    assert!(rear.stations[0].points < fused_points);
}

#[test]
fn a_station_only_another_scanner_sees_is_not_repeated_on_this_scanners_line() {
    let cfg = config("two-scanners.toml");
    let mut p = Pipeline::new(&cfg).unwrap();
    // Straight ahead of the front scanner, behind the rear scanner's back.
    let truth = pose(1.2, 0.0, -FRAC_PI_2);
    let front = run(&mut p, &cfg, 0, &truth, 1, 1000);
    assert_eq!(front.stations.len(), 1);
    let rear = run(&mut p, &cfg, 1, &truth, 1, 1010);
    assert!(rear.stations.is_empty(), "{rear:#?}");
    assert!(rear.markers.is_empty());
}

#[test]
fn instances_without_the_needed_blocks_are_refused_counted_and_harmless() {
    let cfg = config("dockd.toml");
    let mut p = Pipeline::new(&cfg).unwrap();
    let beams = vec![
        BeamRecord {
            distance: 1000,
            reflectivity: 50,
            status: BeamStatus::VALID,
        };
        usize::from(synth::BEAMS)
    ];
    type Check = fn(&PipelineError) -> bool;
    let cases: [(Vec<u8>, Check); 2] = [
        (synth::encode(beams.clone(), 1, false, true), |e| {
            matches!(e, PipelineError::NoDerivedValues { scan_number: 1, .. })
        }),
        (synth::encode(beams.clone(), 2, true, false), |e| {
            matches!(e, PipelineError::NoMeasurement { scan_number: 2, .. })
        }),
    ];
    for (bytes, expected) in cases {
        let inst = Instance::parse(&bytes).unwrap();
        let err = p.on_instance(0, &inst, Duration::ZERO).unwrap_err();
        assert!(expected(&err), "{err}");
        assert!(err.to_string().contains("front"), "{err}");
    }
    // Fewer beams than the derived values announce.
    let mut short = sick_proto::encode::OwnedInstance::from_instance(
        &Instance::parse(&synth::encode(beams.clone(), 3, true, true)).unwrap(),
        sick_proto::encode::Layout::Contiguous,
    );
    short.beams.as_mut().unwrap().truncate(100);
    let bytes = short.encode();
    let err = p
        .on_instance(0, &Instance::parse(&bytes).unwrap(), Duration::ZERO)
        .unwrap_err();
    assert!(
        matches!(
            err,
            PipelineError::BeamCountMismatch {
                derived: 2751,
                measured: 100,
                ..
            }
        ),
        "{err}"
    );
    // A multiplication factor of zero.
    let mut zero = short.clone();
    zero.beams = Some(beams);
    zero.derived.as_mut().unwrap().multiplication_factor = 0;
    let bytes = zero.encode();
    let err = p
        .on_instance(0, &Instance::parse(&bytes).unwrap(), Duration::ZERO)
        .unwrap_err();
    assert!(
        matches!(
            err,
            PipelineError::BadDerivedValue {
                field: "multiplication_factor",
                ..
            }
        ),
        "{err}"
    );

    let c = p.counters(0).unwrap();
    assert_eq!(
        (c.no_derived_values, c.no_measurement, c.bad_derived_values),
        (1, 1, 2)
    );
    assert_eq!((c.scans, c.refused()), (0, 4));
    let err = p
        .on_instance(5, &Instance::parse(&bytes).unwrap(), Duration::ZERO)
        .unwrap_err();
    assert_eq!(err, PipelineError::UnknownScanner { index: 5, count: 1 });

    // A good scan afterwards is unaffected.
    let line = run(&mut p, &cfg, 0, &pose(1.2, 0.0, -FRAC_PI_2), 9, 100);
    assert_eq!(line.stations.len(), 1);
}

#[test]
fn an_empty_scan_gives_a_line_with_nothing_found() {
    let cfg = config("dockd.toml");
    let mut p = Pipeline::new(&cfg).unwrap();
    let beams = vec![
        BeamRecord {
            distance: 0,
            reflectivity: 0,
            status: BeamStatus::INFINITE,
        };
        usize::from(synth::BEAMS)
    ];
    let bytes = synth::encode(beams, 4, true, true);
    let line = p
        .on_instance(0, &Instance::parse(&bytes).unwrap(), Duration::ZERO)
        .unwrap();
    assert!(line.segments.is_empty() && line.markers.is_empty() && line.stations.is_empty());
    assert_eq!(p.counters(0).unwrap().scans, 1);
}

#[test]
fn datagrams_are_assigned_by_port_and_source() {
    let text = std::fs::read_to_string(
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config/two-scanners.toml"),
    )
    .unwrap()
    .replace(
        "listen = \"127.0.0.1:6061\"",
        "listen = \"127.0.0.1:6060\"\nsource = \"192.168.1.11\"",
    );
    // Two scanners on one port (allowed in a capture only by `source`): the port check in
    // dock-config refuses identical listen addresses, so give the rear another address.
    let text = text.replacen(
        "listen = \"127.0.0.1:6060\"\nsource",
        "listen = \"127.0.0.2:6060\"\nsource",
        1,
    );
    let cfg = dock_config::parse(&text, "t").unwrap();
    let p = Pipeline::new(&cfg).unwrap();
    let ip = |s: &str| SocketAddr::new(s.parse::<IpAddr>().unwrap(), 4000);
    assert_eq!(p.scanner_for(6060, ip("192.168.1.11")), Some(1));
    assert_eq!(p.scanner_for(6060, ip("192.168.1.10")), Some(0));
    assert_eq!(p.scanner_for(6061, ip("192.168.1.11")), None);
    let single = config("dockd.toml");
    let p = Pipeline::new(&single).unwrap();
    assert_eq!(p.scanner_for(6060, ip("10.0.0.1")), Some(0));
    assert_eq!(p.scanner_for(2122, ip("10.0.0.1")), None);
    // A source with a port takes only that port of the address.
    let text = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/dockd.toml"),
    )
    .unwrap()
    .replacen(
        "name = \"front\"",
        "name = \"front\"\nsource = \"10.0.0.1:4000\"",
        1,
    );
    let p = Pipeline::new(&dock_config::parse(&text, "t").unwrap()).unwrap();
    assert_eq!(p.scanner_for(6060, ip("10.0.0.1")), Some(0));
    let other_port = SocketAddr::new(ip("10.0.0.1").ip(), 4001);
    assert_eq!(p.scanner_for(6060, other_port), None);
}

#[test]
fn an_upside_down_scanner_sees_the_station_where_it_is() {
    let text = std::fs::read_to_string(
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config/dockd.toml"),
    )
    .unwrap()
    .replace(
        "mount = { x = 0.40, y = 0.0, yaw_deg = 0.0 }",
        "mount = { x = 0.40, y = 0.10, yaw_deg = 10.0 }\nupside_down = true",
    );
    let cfg = dock_config::parse(&text, "t").unwrap();
    assert!(cfg.scanners[0].mount.upside_down);
    let mut p = Pipeline::new(&cfg).unwrap();
    // Off to the left and turned, so a mirroring mistake would show as a wrong y and yaw.
    let truth = pose(1.3, 0.4, -FRAC_PI_2 + 0.2);
    let line = run(&mut p, &cfg, 0, &truth, 1, 0);
    assert_eq!(line.stations.len(), 1, "{line:#?}");
    assert_pose(&line.stations[0].pose, &truth, "upside-down pose");
}

/// The loader runs the detector's own checks, so whatever it accepts builds a pipeline: swept
/// over edits of the example at every 9th byte (a deterministic stand-in for a fuzzer).
#[test]
fn every_configuration_the_loader_accepts_builds_a_pipeline() {
    let base = std::fs::read_to_string(
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config/dockd.toml"),
    )
    .unwrap();
    let inserts = ["0", "9", "-", ".5", "1", "\n", "]", "0.75"];
    let (mut accepted, mut tried) = (0, 0);
    for at in (0..base.len()).step_by(9) {
        if !base.is_char_boundary(at) {
            continue;
        }
        for insert in inserts {
            let mut end = (at + 1).min(base.len());
            while !base.is_char_boundary(end) {
                end += 1;
            }
            let text = format!("{}{}{}", &base[..at], insert, &base[end..]);
            tried += 1;
            if let Ok(cfg) = dock_config::parse(&text, "t") {
                accepted += 1;
                if let Err(e) = Pipeline::new(&cfg) {
                    panic!("accepted by the loader, refused by the detector: {e}\n{text}");
                }
            }
        }
    }
    assert!(
        accepted > 100 && accepted < tried,
        "{accepted} of {tried} edits accepted"
    );
}

#[test]
fn the_fusion_window_is_inclusive_and_symmetric_in_time() {
    let cfg = config("two-scanners.toml");
    let window = cfg.daemon.fusion_window.as_millis() as u64;
    let truth = pose(0.0, 1.0, 0.0);
    let scanners_of = |line: &DetectLine| line.stations[0].scanners.clone();

    let mut p = Pipeline::new(&cfg).unwrap();
    run(&mut p, &cfg, 0, &truth, 1, 1000);
    let at_edge = run(&mut p, &cfg, 1, &truth, 1, 1000 + window);
    assert_eq!(
        scanners_of(&at_edge),
        ["rear", "front"],
        "exactly `window` old is fresh"
    );

    let mut p = Pipeline::new(&cfg).unwrap();
    run(&mut p, &cfg, 0, &truth, 1, 1000);
    let past = run(&mut p, &cfg, 1, &truth, 1, 1000 + window + 1);
    assert_eq!(scanners_of(&past), ["rear"], "one ms more is stale");

    // A scan processed out of order (older than the other scanner's latest) fuses the same way.
    let mut p = Pipeline::new(&cfg).unwrap();
    run(&mut p, &cfg, 0, &truth, 1, 1000 + window / 2);
    let older = run(&mut p, &cfg, 1, &truth, 1, 1000);
    assert_eq!(scanners_of(&older), ["rear", "front"]);
}

#[test]
fn reload_keeps_unchanged_stations_and_restarts_changed_ones() {
    let cfg = config("dockd.toml");
    let mut p = Pipeline::new(&cfg).unwrap();
    let near = pose(1.20, 0.0, -FRAC_PI_2);
    let far = pose(1.30, 0.0, -FRAC_PI_2);
    run(&mut p, &cfg, 0, &near, 1, 0);

    // The same configuration: the filter window carries over.
    p.reload(&cfg).unwrap();
    let s = run(&mut p, &cfg, 0, &far, 2, 30).stations.remove(0);
    assert_ne!(
        s.dock, s.dock_filtered,
        "the window still holds the first detection"
    );

    // A taught (changed) dock: that station starts afresh.
    let mut taught = cfg.clone();
    taught.stations[0].dock = pose(0.0, -0.60, FRAC_PI_2);
    p.reload(&taught).unwrap();
    let s = run(&mut p, &taught, 0, &far, 3, 60).stations.remove(0);
    assert_eq!(
        s.dock, s.dock_filtered,
        "a changed station's window starts empty"
    );
    assert_eq!(
        p.counters(0).unwrap().scans,
        3,
        "the unchanged scanner keeps its counters"
    );
}

/// A line reused scan after scan (`on_instance_into`, as dockd's worker does) is the line
/// `on_instance` makes afresh, field for field, also when the number of faces, markers and
/// stations changes from one scan to the next: the two scanners' lines alternate between the
/// station and none, and the fixtures run one after the other into the same line.
#[test]
fn a_reused_line_is_the_fresh_line() {
    let mut reused = DetectLine::default();
    for name in [
        "two-scanners",
        "moving-turn",
        "clutter-bait",
        "one-leg",
        "far-oblique",
    ] {
        let mut fresh = stream::load(name);
        let mut into = stream::load(name);
        for scan in &fresh.scans {
            let inst = Instance::parse(&scan.bytes).unwrap();
            let want = fresh.pipeline.on_instance(scan.scanner, &inst, scan.at);
            let got = into
                .pipeline
                .on_instance_into(scan.scanner, &inst, scan.at, &mut reused);
            match want {
                Ok(line) => {
                    assert_eq!(got, Ok(()), "{name}");
                    assert_eq!(reused, line, "{name}");
                }
                Err(e) => assert_eq!(got, Err(e), "{name}"),
            }
        }
    }
}
