//! Bad scene files fail with a message naming the key; an upside-down mount mirrors the beams.

use std::path::{Path, PathBuf};

use fake_scanner::scene::{Scene, SceneError};
use fake_scanner::synth;
use nalgebra::Point2;

mod common;
use common::world_points;

fn scenes() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/scenes")
}

const GOOD: &str = r#"
config = "as1.dockd.toml"
[[station]]
name = "AS1"
pose = { x = 0.0, y = 0.0 }
[[scanner]]
name = "front"
src = "192.168.1.10:6060"
dst = "192.168.1.100:6060"
[vehicle]
pose = { x = 0.0, y = -2.0, yaw_deg = 90.0 }
"#;

#[test]
fn the_minimal_scene_loads_with_defaults() {
    let s = Scene::parse(GOOD, "good", &scenes()).unwrap();
    assert_eq!((s.seed, s.scans, s.bits), (1, 40, 3));
    assert_eq!(s.scanners[0].device.beams, 2751);
    assert_eq!(s.noise, fake_scanner::scene::Noise::default());
}

/// (what to replace in GOOD, with what, text the error must contain).
const BAD: &[(&str, &str, &str)] = &[
    (
        "config = \"as1.dockd.toml\"",
        "config = \"missing.toml\"",
        "missing.toml",
    ),
    ("name = \"AS1\"", "name = \"AS9\"", "station[0].name"),
    ("name = \"front\"", "name = \"left\"", "scanner[0].name"),
    (
        "dst = \"192.168.1.100:6060\"",
        "dst = \"192.168.1.100\"",
        "scanner[0].dst",
    ),
    (
        "dst = \"192.168.1.100:6060\"",
        "dst = \"192.168.1.100:6060\"\ndevice = \"lms111\"",
        "scanner[0].device",
    ),
    (
        "dst = \"192.168.1.100:6060\"",
        "dst = \"192.168.1.100:6060\"\nphase_ms = 30.0",
        "scanner[0].phase_ms",
    ),
    ("[vehicle]", "[vehicle]\npath = []", "vehicle"),
    (
        "[vehicle]",
        "[noise]\nmixed_pixel_probability = 1.5\n[vehicle]",
        "noise.mixed_pixel_probability",
    ),
    (
        "[vehicle]",
        "[noise]\nsigma0_mm = -1.0\n[vehicle]",
        "noise.sigma0_mm",
    ),
    (
        "[vehicle]",
        "[reflectivity]\nscale = 0.0\n[vehicle]",
        "reflectivity.scale",
    ),
    (
        "[vehicle]",
        "[faults]\ndrop = 2.0\n[vehicle]",
        "drop must be a probability",
    ),
    ("[vehicle]", "[faults]\nexplode = 0.1\n[vehicle]", "explode"),
    (
        "[vehicle]",
        "[[object]]\ntype = \"wall\"\npoints = [[0.0, 0.0]]\n[vehicle]",
        "object[0].points",
    ),
    (
        "[vehicle]",
        "[[object]]\ntype = \"wall\"\npoints = [[0.0, 0.0], [1.0, 0.0]]\nmaterial = \"gold\"\n[vehicle]",
        "object[0].material",
    ),
    (
        "[vehicle]",
        "[[object]]\ntype = \"marker\"\nfaces = [{ code = 9, from = [0.0, 0.0], to = [0.2, 0.0] }]\n[vehicle]",
        "object[0].faces[0].code",
    ),
    (
        "[vehicle]",
        "[[object]]\ntype = \"marker\"\nfaces = [{ code = 1, from = [0.0, 0.0], to = [0.0, 0.0] }]\n[vehicle]",
        "zero length",
    ),
    (
        "[vehicle]",
        "[[object]]\ntype = \"cylinder\"\n[vehicle]",
        "cylinder",
    ),
    (
        "[vehicle]",
        "[materials.foil]\nkind = \"retro\"\nalbedo = 3.0\n[vehicle]",
        "materials.foil",
    ),
    (
        "[vehicle]",
        "start_time = \"yesterday\"\n[vehicle]",
        "start_time",
    ),
    (
        "pose = { x = 0.0, y = -2.0, yaw_deg = 90.0 }",
        "pose = { x = 0.0, y = -2.0, yaw = 90.0 }",
        "yaw",
    ),
    (
        "pose = { x = 0.0, y = -2.0, yaw_deg = 90.0 }",
        "pose = { x = 0.0, y = -2.0, yaw_deg = 90.0 }\n[[vehicle.segment]]\nscans = 5\n[[vehicle.segment]]\nscans = 0",
        "vehicle.segment[1].scans",
    ),
    (
        "pose = { x = 0.0, y = -2.0, yaw_deg = 90.0 }",
        "pose = { x = 0.0, y = -2.0, yaw_deg = 90.0 }\n[[vehicle.segment]]\nscans = 5\nseconds = 0.2",
        "vehicle.segment[0].scans",
    ),
    (
        "pose = { x = 0.0, y = -2.0, yaw_deg = 90.0 }",
        "pose = { x = 0.0, y = -2.0, yaw_deg = 90.0 }\n[[vehicle.segment]]\nscans = 5\ntwist = { vx = 40.0 }",
        "vehicle.segment[0].twist",
    ),
    (
        "pose = { x = 0.0, y = -2.0, yaw_deg = 90.0 }",
        "pose = { x = 0.0, y = -2.0, yaw_deg = 90.0 }\ntwist = { vx = 0.3 }\n[[vehicle.segment]]\nscans = 5",
        "vehicle.segment",
    ),
    (
        "pose = { x = 0.0, y = -2.0, yaw_deg = 90.0 }",
        "pose = { x = 0.0, y = -2.0, yaw_deg = 90.0 }\n[[vehicle.segment]]\nseconds = 700.0",
        "vehicle.segment[0].scans",
    ),
];

#[test]
fn bad_scenes_name_the_key() {
    for (from, to, expect) in BAD {
        assert!(GOOD.contains(from), "test table: {from:?} not in GOOD");
        let text = GOOD.replacen(from, to, 1);
        let err = match Scene::parse(&text, "bad.toml", &scenes()) {
            Ok(_) => panic!("accepted: {to:?}"),
            Err(e) => e,
        };
        let msg = err.to_string();
        assert!(
            msg.contains(expect),
            "{to:?}: message {msg:?} lacks {expect:?}"
        );
        assert!(
            msg.starts_with("scene bad.toml") || matches!(err, SceneError::Read { .. }),
            "{msg}"
        );
    }
}

#[test]
fn dock_waypoint_is_the_stations_docking_pose_in_the_world() {
    let text = GOOD.replace(
        "pose = { x = 0.0, y = -2.0, yaw_deg = 90.0 }",
        "path = [{ x = 0.0, y = -1.0, yaw_deg = 90.0 }, { dock = \"AS1\" }]",
    );
    let s = Scene::parse(&text, "path", &scenes()).unwrap();
    let last = synth::render(&s, 1, 200).last().unwrap();
    let c = last.truth.stations[0].correction;
    assert!(
        c.dx.abs() < 1e-9 && c.dy.abs() < 1e-9 && c.dyaw.abs() < 1e-9,
        "{c:?}"
    );
}

#[test]
fn upside_down_mount_mirrors_the_beam_angles() {
    // A config whose front scanner is mounted head-down, written next to the build's temp files.
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("upside-down");
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = std::fs::read_to_string(scenes().join("as1.dockd.toml"))
        .unwrap()
        .replacen(
            "mount = { x = 0.40, y = 0.0, yaw_deg = 0.0 }",
            "mount = { x = 0.40, y = 0.0, yaw_deg = 0.0 }\nupside_down = true",
            1,
        );
    std::fs::write(dir.join("as1.dockd.toml"), cfg).unwrap();
    // An asymmetric room: a wall only on the vehicle's left.
    let text = GOOD.replace(
        "[vehicle]",
        "[[object]]\ntype = \"wall\"\npoints = [[-1.5, -4.0], [-1.5, 1.0]]\n[vehicle]",
    );
    let s = Scene::parse(&text, "upside", &dir).unwrap();
    assert!(s.scanners[0].mount.upside_down);
    let f = synth::render(&s, 1, 1).next().unwrap();
    let on_wall =
        |pts: &[(Point2<f64>, f64)]| pts.iter().filter(|(p, _)| (p.x + 1.5).abs() < 0.02).count();
    // Read with the mirror, the beams land on the wall; read without it, they would not.
    assert!(on_wall(&world_points(&s, &f, true)) > 200);
    assert!(on_wall(&world_points(&s, &f, false)) < 20);
}

#[test]
fn a_profile_stops_dead_and_jumps_between_scans_with_the_change_in_the_truth() {
    let stop = Scene::load(&scenes().join("stop-dead.toml")).unwrap();
    let truths: Vec<_> = synth::render(&stop, 1, 40).map(|f| f.truth).collect();
    let m: Vec<_> = truths.iter().map(|t| t.motion.unwrap()).collect();
    // Segment 0 drives 20 scans of 30 ms at 0.3 m/s; from scan 20 on the vehicle stands.
    assert!(m[..20].iter().all(|m| m.segment == 0 && m.vx == 0.3));
    assert!(m[20..].iter().all(|m| m.segment == 1 && m.vx == 0.0));
    assert!((m[25].change_s - 0.6).abs() < 1e-9, "{}", m[25].change_s);
    let y = |k: usize| truths[k].vehicle.y;
    // Driving +y (yaw 91°): 9 mm per scan, then not a micrometre.
    assert!(((y(10) - y(9)) - 0.3 * 0.03 * 91f64.to_radians().sin()).abs() < 1e-9);
    assert_eq!(y(39), y(21));
    // The last moving scan's truth is its last beam: 0.6 s − 30 ms + sweep, short of the stop.
    assert!(y(20) > y(19) && y(21) == y(20));

    let jumps = Scene::load(&scenes().join("jumps.toml")).unwrap();
    let truths: Vec<_> = synth::render(&jumps, 1, 20).map(|f| f.truth).collect();
    assert_eq!(truths[4].vehicle, truths[0].vehicle);
    assert!(
        (truths[5].vehicle.x + 0.35).abs() < 1e-12 && (truths[5].vehicle.y + 1.9).abs() < 1e-12
    );
    assert_eq!(truths[5].motion.unwrap().segment, 1);
    assert!((truths[19].vehicle.y + 1.7).abs() < 1e-12);
    // Truth lines of scenes without a profile carry no motion (their files stay as they were).
    let still = Scene::load(&scenes().join("both-legs.toml")).unwrap();
    assert!(synth::render(&still, 1, 1).all(|f| f.truth.motion.is_none()));
}
