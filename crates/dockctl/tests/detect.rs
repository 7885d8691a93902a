//! `dockctl detect` end to end on the fake scanner's fixtures, against their truth files.
//!
//! Tolerances come from each fixture's sensor model (`fixtures/README.md`): range noise
//! σ(r) = σ0 + k·r and a tape range bias β. Per scan, a face seen by n beams fixes its line's
//! normal offset to σ/√n, so no face is off by more than δ = β + 5σ/√n_min (n_min: the fewest
//! beams on any face of a visible marker, r: the farthest visible marker). The station's yaw
//! then errs by at most 2δ/b over the baseline b that fixes it (the distance between two visible
//! markers' centres, or one face's length when only one marker is visible); its origin, a lever
//! l from the visible markers, by δ + l·yaw; the docking pose another |dock|·yaw.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn dockctl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dockctl"))
        .args(args)
        .current_dir(repo())
        .output()
        .expect("dockctl runs")
}

/// Runs `dockctl detect` on a fixture folder: (detect lines, stderr).
fn detect(fixture: &str) -> (Vec<Value>, String) {
    let dir = format!("fixtures/{fixture}");
    let out = dockctl(&[
        "detect",
        "--config",
        &format!("{dir}/dockd.toml"),
        &format!("{dir}/capture.pcap"),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{fixture}: {stderr}");
    let lines = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).expect("each line is one JSON object"))
        .collect();
    (lines, stderr)
}

fn truth(fixture: &str) -> Vec<Value> {
    std::fs::read_to_string(repo().join(format!("fixtures/{fixture}/truth.jsonl")))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// A fixture's sensor model, from `fixtures/README.md`.
#[derive(Clone, Copy)]
struct Noise {
    sigma0: f64,
    per_m: f64,
    tape_bias: f64,
}

/// The default model: σ = 2.5 mm + 0.5 mm/m, tape reads 3 mm long.
const DEFAULT: Noise = Noise {
    sigma0: 0.0025,
    per_m: 0.0005,
    tape_bias: 0.003,
};

fn f(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} missing in {v}"))
}

fn wrap(a: f64) -> f64 {
    let w = a.rem_euclid(std::f64::consts::TAU);
    if w > std::f64::consts::PI {
        w - std::f64::consts::TAU
    } else {
        w
    }
}

/// Tolerances for one truth station as seen through the markers `used` (all visible markers
/// when empty): (position, yaw, dock position).
fn tolerances(
    config: &dock_config::Config,
    scanner: &str,
    t: &Value,
    noise: Noise,
    used: &[&str],
) -> (f64, f64, f64) {
    let model = &config.stations[0];
    let mount = &config
        .scanners
        .iter()
        .find(|s| s.name == scanner)
        .unwrap()
        .mount
        .pose;
    let visible: Vec<&Value> = t["markers"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|m| {
            m["faces"]
                .as_array()
                .unwrap()
                .iter()
                .all(|f| f["beams"].as_u64().unwrap() > 0)
        })
        .filter(|m| used.is_empty() || used.iter().any(|u| m["marker"] == *u))
        .collect();
    assert!(!visible.is_empty(), "truth shows no marker: {t}");
    let n_min = visible
        .iter()
        .flat_map(|m| m["faces"].as_array().unwrap())
        .map(|f| f["beams"].as_u64().unwrap())
        .min()
        .unwrap() as f64;
    let r = visible
        .iter()
        .map(|m| {
            ((f(m, "x") - mount.translation.x).powi(2) + (f(m, "y") - mount.translation.y).powi(2))
                .sqrt()
        })
        .fold(0.0, f64::max);
    let sigma = noise.sigma0 + noise.per_m * r;
    let delta = noise.tape_bias + 5.0 * sigma / n_min.sqrt();
    let centres: Vec<_> = visible
        .iter()
        .map(|m| {
            let name = m["marker"].as_str().unwrap();
            model
                .markers
                .iter()
                .find(|x| x.name == name)
                .unwrap()
                .centre
        })
        .collect();
    let baseline = if centres.len() >= 2 {
        (centres[0] - centres[1]).norm()
    } else {
        model.markers[0]
            .faces
            .iter()
            .map(|f| f.length())
            .fold(f64::INFINITY, f64::min)
    };
    let yaw = 2.0 * delta / baseline;
    let mid = centres
        .iter()
        .fold((0.0, 0.0), |acc, c| (acc.0 + c.x, acc.1 + c.y));
    let lever = (mid.0.powi(2) + mid.1.powi(2)).sqrt() / centres.len() as f64;
    let pos = delta + lever * yaw;
    let dock = pos + model.dock.translation.vector.norm() * yaw;
    (pos, yaw, dock)
}

/// How the markers a detection used must relate to the expected ones.
#[derive(Clone, Copy, PartialEq)]
enum Markers {
    /// Exactly these, in every detection.
    All,
    /// A non-empty subset (faults or heavy noise may cost a leg in some scans).
    Some,
}

/// Checks every line against its truth scan; returns how many lines had the station.
fn check_against_truth(fixture: &str, noise: Noise, markers: &[&str], rule: Markers) -> usize {
    let config = dock_config::load(repo().join(format!("fixtures/{fixture}/dockd.toml"))).unwrap();
    let (lines, _) = detect(fixture);
    let truth = truth(fixture);
    let mut found = 0;
    // Largest absolute pose errors (x, y in m; yaw in rad), reported for docs/configuration.md.
    let mut worst = [0.0f64; 3];
    for line in &lines {
        let scanner = line["scanner"].as_str().unwrap();
        let n = line["scan_number"].as_u64().unwrap();
        let t = truth
            .iter()
            .find(|t| t["scanner"] == scanner && t["scan_number"].as_u64() == Some(n))
            .unwrap_or_else(|| panic!("{fixture}: no truth for {scanner} scan {n}"));
        assert_eq!(line["timestamp"], t["timestamp"], "{fixture}: scan {n}");
        for s in line["stations"].as_array().unwrap() {
            assert_eq!(s["station"], "AS1", "{fixture}: only AS1 exists");
            let ts = t["stations"]
                .as_array()
                .unwrap()
                .iter()
                .find(|x| x["station"] == "AS1")
                .expect("truth has the station");
            let used: Vec<&str> = s["markers"]
                .as_array()
                .unwrap()
                .iter()
                .map(|m| m.as_str().unwrap())
                .collect();
            match rule {
                Markers::All => assert_eq!(used, markers, "{fixture}: scan {n} markers"),
                Markers::Some => assert!(
                    !used.is_empty() && used.iter().all(|u| markers.contains(u)),
                    "{fixture}: scan {n} markers {used:?}"
                ),
            }
            let (pos_tol, yaw_tol, dock_tol) = tolerances(&config, scanner, ts, noise, &used);
            let (p, tp) = (&s["pose"], &ts["pose"]);
            let (d, td) = (&s["dock"], &ts["dock"]);
            let errs = [
                (f(p, "x") - f(tp, "x")).abs() / pos_tol,
                (f(p, "y") - f(tp, "y")).abs() / pos_tol,
                wrap(f(p, "yaw") - f(tp, "yaw")).abs() / yaw_tol,
                (f(d, "x") - f(td, "x")).abs() / dock_tol,
                (f(d, "y") - f(td, "y")).abs() / dock_tol,
                wrap(f(d, "yaw") - f(td, "yaw")).abs() / yaw_tol,
            ];
            assert!(
                errs.iter().all(|e| *e <= 1.0),
                "{fixture}: scan {n}: errors / tolerance {errs:.2?} (tolerances {pos_tol:.4} m, \
                 {yaw_tol:.4} rad, dock {dock_tol:.4} m)\n got {s}\n truth {ts}"
            );
            let abs = [
                (f(p, "x") - f(tp, "x")).abs(),
                (f(p, "y") - f(tp, "y")).abs(),
                wrap(f(p, "yaw") - f(tp, "yaw")).abs(),
            ];
            for (w, a) in worst.iter_mut().zip(abs) {
                *w = w.max(a);
            }
            found += 1;
        }
    }
    eprintln!(
        "{fixture}: {found} detections, max |dx| {:.2} mm, |dy| {:.2} mm, |dyaw| {:.3} deg",
        worst[0] * 1e3,
        worst[1] * 1e3,
        worst[2].to_degrees()
    );
    found
}

#[test]
fn both_legs_every_scan_matches_truth() {
    assert_eq!(
        check_against_truth("both-legs", DEFAULT, &["left", "right"], Markers::All),
        20
    );
}

#[test]
fn one_leg_every_scan_from_the_left_marker_alone() {
    assert_eq!(
        check_against_truth("one-leg", DEFAULT, &["left"], Markers::All),
        20
    );
}

#[test]
fn clutter_bait_gives_the_station_and_never_a_bait_marker() {
    assert_eq!(
        check_against_truth("clutter-bait", DEFAULT, &["left", "right"], Markers::All),
        20
    );
    let (lines, _) = detect("clutter-bait");
    for line in &lines {
        for m in line["markers"].as_array().unwrap() {
            assert!(
                m["marker"] == "left" || m["marker"] == "right",
                "bait read as a marker: {m}"
            );
        }
    }
}

#[test]
fn far_oblique_matches_truth_in_most_scans() {
    let found = check_against_truth("far-oblique", DEFAULT, &["right"], Markers::All);
    assert!(found > 10, "station in {found} of 20 scans");
}

#[test]
fn bias_mixed_nanoscan3_matches_truth_within_its_noisier_model() {
    // σ = 4 mm + 1 mm/m, tape bias 8 mm (fixtures/README.md).
    let noise = Noise {
        sigma0: 0.004,
        per_m: 0.001,
        tape_bias: 0.008,
    };
    assert_eq!(
        check_against_truth("bias-mixed", noise, &["left", "right"], Markers::Some),
        30
    );
}

#[test]
fn two_scanners_front_lines_carry_the_station_rear_lines_do_not() {
    assert_eq!(
        check_against_truth("two-scanners", DEFAULT, &["left", "right"], Markers::All),
        20
    );
    let (lines, stderr) = detect("two-scanners");
    assert_eq!(lines.len(), 40);
    for line in &lines {
        let has = !line["stations"].as_array().unwrap().is_empty();
        assert_eq!(has, line["scanner"] == "front", "{line}");
    }
    assert!(
        stderr.contains("scanner rear: scans=20 with_station=0"),
        "{stderr}"
    );
}

#[test]
fn faulted_capture_gives_the_station_in_every_complete_scan_and_counts_the_faults() {
    assert_eq!(
        check_against_truth("faulted", DEFAULT, &["left", "right"], Markers::Some),
        10
    );
    let (lines, stderr) = detect("faulted");
    assert_eq!(lines.len(), 10);
    // The counts fixtures/README.md promises for inspect hold for detect too.
    for part in [
        "scans=10",
        "incomplete=10",
        "malformed=4",
        "rejected=4",
        "duplicates=4",
        "invalid=0",
    ] {
        assert!(stderr.contains(part), "{part} not in {stderr}");
    }
}

#[test]
fn approach_ends_docked_with_zero_correction() {
    let config = dock_config::load(repo().join("fixtures/approach/dockd.toml")).unwrap();
    let (lines, _) = detect("approach");
    let truth = truth("approach");
    assert_eq!(lines.len(), 90);
    assert!(
        lines
            .iter()
            .all(|l| l["stations"].as_array().unwrap().len() == 1)
    );
    let last = lines.last().unwrap();
    let t = truth.last().unwrap();
    let ts = &t["stations"][0];
    assert!(
        f(&ts["correction"], "dx").abs() < 1e-9,
        "the truth ends docked"
    );
    let (_, yaw_tol, dock_tol) = tolerances(&config, "front", ts, DEFAULT, &[]);
    let c = &last["stations"][0]["correction"];
    assert!(
        f(c, "dx").abs() <= dock_tol
            && f(c, "dy").abs() <= dock_tol
            && f(c, "dyaw").abs() <= yaw_tol,
        "docked vehicle reads {c} (tolerances {dock_tol:.4} m, {yaw_tol:.4} rad)"
    );
}

#[test]
fn a_bad_config_or_a_non_capture_fails_with_a_message_naming_it() {
    let dir = std::env::temp_dir().join(format!("dockctl-detect-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.toml");
    let text = std::fs::read_to_string(repo().join("config/dockd.toml"))
        .unwrap()
        .replace("{ code = 2,", "{ code = 9,");
    std::fs::write(&bad, text).unwrap();
    let out = dockctl(&[
        "detect",
        "--config",
        bad.to_str().unwrap(),
        "fixtures/both-legs/capture.pcap",
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr.contains("bad.toml:") && stderr.contains("code 9 does not fit in 3 bits"),
        "{stderr}"
    );
    assert!(out.stdout.is_empty());

    let out = dockctl(&[
        "detect",
        "--config",
        "config/dockd.toml",
        "config/dockd.toml",
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr.contains("not a pcap or pcapng file"), "{stderr}");

    let out = dockctl(&[
        "detect",
        "--config",
        "config/dockd.toml",
        "/nonexistent.pcap",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent.pcap"));
    std::fs::remove_dir_all(Path::new(&dir)).ok();
}

#[test]
fn datagrams_for_unconfigured_ports_are_counted_not_detected() {
    // The shipped config listens on 6060 only; the faults capture also sends to 6061.
    let out = dockctl(&[
        "detect",
        "--config",
        "config/dockd.toml",
        "fixtures/faults.pcap",
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("unassigned=5"), "{stderr}");
    assert!(
        stderr.contains("no configured scanner listens on port 6061"),
        "{stderr}"
    );
}

/// (bias, spread) of `key` against the truth's docking pose after the first 5 scans, per axis:
/// x and y in m, yaw in rad.
fn moving_stats(fixture: &str, key: &str) -> ([f64; 3], [f64; 3]) {
    let (lines, _) = detect(fixture);
    bias_and_spread(fixture, &lines, key, "track")
}

/// (bias, spread) of `key` in `lines` against the truth of `fixture` after the first 5 scans;
/// every station object must say `motion`.
fn bias_and_spread(
    fixture: &str,
    lines: &[Value],
    key: &str,
    motion: &str,
) -> ([f64; 3], [f64; 3]) {
    let truth = truth(fixture);
    let mut errs: Vec<[f64; 3]> = Vec::new();
    for line in lines.iter().skip(5) {
        let sn = line["scan_number"].as_u64().unwrap();
        let t = truth
            .iter()
            .find(|t| t["scan_number"].as_u64() == Some(sn))
            .unwrap();
        let td = &t["stations"][0]["dock"];
        let s = &line["stations"][0];
        assert_eq!(s["motion"], motion, "{fixture} scan {sn}: {s}");
        let d = &s[key];
        errs.push([
            f(d, "x") - f(td, "x"),
            f(d, "y") - f(td, "y"),
            wrap(f(d, "yaw") - f(td, "yaw")),
        ]);
    }
    assert!(errs.len() >= 30, "{fixture}: {} scans", errs.len());
    let n = errs.len() as f64;
    let mut bias = [0.0; 3];
    let mut spread = [0.0; 3];
    for k in 0..3 {
        bias[k] = errs.iter().map(|e| e[k]).sum::<f64>() / n;
        spread[k] = (errs.iter().map(|e| (e[k] - bias[k]).powi(2)).sum::<f64>() / n).sqrt();
    }
    (bias, spread)
}

/// On the moving fixtures (no tape bias, so the truth is the only reference), without
/// odometry (the track estimate), after the first 5 scans: the bounds. Why they are
/// fair: standing still at 1.7 m the raw docking pose spreads 0.2–0.3 mm per axis and yaw
/// 0.023° (both-legs); its bias is the tape's alone. Motion compensation with a twist known to
/// σ_v ≈ 1.1 mm/s (pipeline::TRACK_WINDOW) moves a station's beams, 11 ms on average before the
/// reference instant, by σ_v × 11 ms ≈ 0.01 mm: the raw spread stays within 1.5× the static
/// one (0.45 mm), and a bias beyond 0.5 mm (the smear at 0.1 m/s is 1.1 mm) or 0.03° means the
/// compensation is wrong. The mean of 5, carried with that twist over its mean age of 60 ms,
/// gains noise from the turn-rate estimate (0.1°/s over ten poses, at the lever arm between
/// the station and the docking pose) against the raw σ/√5 ≈ 0.13 mm: up to 0.3 mm.
#[test]
fn moving_fixtures_without_odometry_have_no_bias_from_the_motion() {
    for fixture in ["moving-slow", "moving-turn", "moving-fast"] {
        let (bias, spread) = moving_stats(fixture, "dock");
        let msg = format!("{fixture} dock: bias {bias:?} spread {spread:?}");
        eprintln!("{msg}");
        assert!(bias[0].abs() <= 0.5e-3 && bias[1].abs() <= 0.5e-3, "{msg}");
        assert!(bias[2].abs() <= 0.03f64.to_radians(), "{msg}");
        assert!(spread[0] <= 0.45e-3 && spread[1] <= 0.45e-3, "{msg}");
        let (bias, spread) = moving_stats(fixture, "dock_filtered");
        let msg = format!("{fixture} dock_filtered: bias {bias:?} spread {spread:?}");
        eprintln!("{msg}");
        assert!(bias[0].abs() <= 0.5e-3 && bias[1].abs() <= 0.5e-3, "{msg}");
        assert!(bias[2].abs() <= 0.03f64.to_radians(), "{msg}");
        // The bound (the largest today: moving-slow's y, 0.29 mm, docs/accuracy.md).
        assert!(spread[0] <= 0.3e-3 && spread[1] <= 0.3e-3, "{msg}");
    }
}

/// The true twist of a moving fixture, from its scene.
fn scene_twist(fixture: &str) -> dock_detect::Twist {
    let path = repo().join(format!("fixtures/scenes/{fixture}.toml"));
    let scene = fake_scanner::scene::Scene::load(&path).unwrap();
    match scene.vehicle {
        fake_scanner::scene::Vehicle::Twist { twist, .. } => twist,
        other => panic!("{fixture} does not drive a twist: {other:?}"),
    }
}

/// An odometry file for `fixture`: its true twist at 50 Hz on the capture's clock, from 0.2 s
/// before its first datagram to its last.
fn odometry_file(fixture: &str, dir: &Path) -> PathBuf {
    let capture = repo().join(format!("fixtures/{fixture}/capture.pcap"));
    let reader = capture::CaptureReader::open(&capture).unwrap();
    let stamps: Vec<f64> = reader.map(|d| d.unwrap().timestamp.as_secs_f64()).collect();
    let (first, last) = (stamps[0], stamps[stamps.len() - 1]);
    let tw = scene_twist(fixture);
    let mut text = String::new();
    let mut t = first - 0.2;
    while t <= last {
        text.push_str(&format!(
            "{{\"time\": {t:.6}, \"vx\": {}, \"vy\": {}, \"wz\": {}}}\n",
            tw.vx, tw.vy, tw.wz
        ));
        t += 0.02;
    }
    let path = dir.join(format!("{fixture}.odometry.ndjson"));
    std::fs::write(&path, text).unwrap();
    path
}

/// With recorded odometry of the true twist (`--odometry`), every station object says
/// `motion: "odometry"` from the first scan, and after the first 5 scans the docking poses meet
/// the bounds the track estimate is held to (see the test above for why they are fair; with the
/// exact twist the compensation adds no noise at all, so the raw spread is the static one).
#[test]
fn recorded_odometry_drives_the_compensation_offline() {
    let dir = std::env::temp_dir().join(format!("dockctl-odometry-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for fixture in ["moving-slow", "moving-turn", "moving-fast"] {
        let odo = odometry_file(fixture, &dir);
        let d = format!("fixtures/{fixture}");
        let out = dockctl(&[
            "detect",
            "--config",
            &format!("{d}/dockd.toml"),
            "--odometry",
            odo.to_str().unwrap(),
            &format!("{d}/capture.pcap"),
        ]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{fixture}: {stderr}");
        let lines: Vec<Value> = String::from_utf8(out.stdout)
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        let tw = scene_twist(fixture);
        let first = &lines[0]["stations"][0];
        assert_eq!(first["motion"], "odometry", "{fixture}: {first}");
        assert!((f(&first["twist"], "vx") - tw.vx).abs() < 1e-6, "{first}");
        assert!((f(&first["twist"], "wz") - tw.wz).abs() < 1e-6, "{first}");
        for key in ["dock", "dock_filtered"] {
            let (bias, spread) = bias_and_spread(fixture, &lines, key, "odometry");
            let msg = format!("{fixture} {key} with odometry: bias {bias:?} spread {spread:?}");
            assert!(bias[0].abs() <= 0.5e-3 && bias[1].abs() <= 0.5e-3, "{msg}");
            assert!(bias[2].abs() <= 0.03f64.to_radians(), "{msg}");
            // The bounds: 0.45 mm raw, 0.3 mm filtered (the mean of 5 carried with
            // the exact twist: σ/√5 ≈ 0.13 mm of the raw spread).
            let bound = if key == "dock" { 0.45e-3 } else { 0.3e-3 };
            assert!(spread[0] <= bound && spread[1] <= bound, "{msg}");
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_bad_odometry_file_is_refused_naming_the_line_and_the_field() {
    let dir = std::env::temp_dir().join(format!("dockctl-bad-odometry-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("bad.ndjson");
    std::fs::write(
        &path,
        "{\"time\": 1797156000.0, \"vx\": 0.1, \"vy\": 0.0, \"wz\": 0.0}\n\
         {\"time\": 1797156000.02, \"vx\": 0.1, \"vy\": 12.0, \"wz\": 0.0}\n",
    )
    .unwrap();
    let out = dockctl(&[
        "detect",
        "--config",
        "fixtures/moving-fast/dockd.toml",
        "--odometry",
        path.to_str().unwrap(),
        "fixtures/moving-fast/capture.pcap",
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("bad.ndjson line 2") && stderr.contains("|vy| = 12 m/s"),
        "{stderr}"
    );
    assert!(out.stdout.is_empty());
    std::fs::remove_dir_all(&dir).ok();
}
