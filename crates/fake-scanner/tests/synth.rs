//! The synthesized scans decode with the protocol crate and agree with their truth and with
//! the documented noise and reflectivity model.

use std::net::SocketAddrV4;
use std::path::{Path, PathBuf};
use std::time::Duration;

use fake_scanner::scene::Scene;
use fake_scanner::synth::{self, Frame};
use nalgebra::{Point2, Vector2};
use sick_proto::Instance;
use sick_proto::reassembly::{Limits, Outcome, Reassembler};

mod common;
use common::world_points;

fn scenes() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/scenes")
}

fn scene_with(extra: &str) -> Scene {
    let base = std::fs::read_to_string(scenes().join("both-legs.toml")).unwrap();
    Scene::parse(&format!("{base}\n{extra}\n"), "test", &scenes()).unwrap()
}

/// Reassembles every frame's datagrams and returns the instances in order.
fn reassemble(frames: &[Frame]) -> Vec<Vec<u8>> {
    let mut r: Reassembler<SocketAddrV4> = Reassembler::new(Limits::default());
    let mut out = Vec::new();
    for d in frames.iter().flat_map(|f| &f.datagrams) {
        assert!(
            d.payload.len() <= 1460,
            "UDP payload {} > 1460",
            d.payload.len()
        );
        let now = d.time - Duration::from_secs(fake_scanner::scene::DEFAULT_START_UNIX);
        match r.push(d.src, &d.payload, now) {
            Outcome::Complete(c) => out.push(c.bytes.to_vec()),
            Outcome::Pending { .. } => {}
            other => panic!("unexpected outcome {other:?}"),
        }
    }
    out
}

#[test]
fn every_scan_reassembles_with_the_header_the_truth_names() {
    let scene = Scene::load(&scenes().join("both-legs.toml")).unwrap();
    let frames: Vec<Frame> = synth::render(&scene, 7, 4).collect();
    let instances = reassemble(&frames);
    assert_eq!(instances.len(), 4);
    for (bytes, f) in instances.iter().zip(&frames) {
        assert_eq!(bytes, &f.instance);
        let inst = Instance::parse(bytes).unwrap();
        assert_eq!(inst.header().scan_number, f.truth.scan_number);
        assert_eq!(inst.header().sequence, f.truth.sequence);
        let d = inst.derived().unwrap();
        assert_eq!(d.num_beams, 2751);
        assert_eq!(d.scan_time_ms, 30);
        assert_eq!(inst.measurement().unwrap().len(), 2751);
    }
    // 30 ms apart, identification counting up.
    let ids: Vec<u32> = frames.iter().map(|f| f.truth.identification).collect();
    assert_eq!(ids, vec![1, 2, 3, 4]);
    let t: Vec<Duration> = frames.iter().map(|f| f.datagrams[0].time).collect();
    assert!(
        t.windows(2)
            .all(|w| w[1] - w[0] == Duration::from_millis(30))
    );
}

#[test]
fn nanoscan3_uses_the_real_layout_and_five_datagrams() {
    let text = std::fs::read_to_string(scenes().join("both-legs.toml"))
        .unwrap()
        .replace("device = \"microScan3\"", "device = \"nanoScan3\"");
    let scene = Scene::parse(&text, "test", &scenes()).unwrap();
    let frames: Vec<Frame> = synth::render(&scene, 1, 1).collect();
    let sizes: Vec<usize> = frames[0]
        .datagrams
        .iter()
        .map(|d| d.payload.len())
        .collect();
    // amrslam's real capture: 1460/1460/1460/1460/1092 for a 6812-byte instance.
    assert_eq!(sizes, vec![1460, 1460, 1460, 1460, 1092]);
    let inst = Instance::parse(&frames[0].instance).unwrap();
    assert_eq!(inst.measurement().unwrap().len(), 1651);
    assert_eq!(inst.header().blocks.measurement_data.offset, 124);
}

/// Beams that land inside a coded sub-face: (range, perpendicular residual, reflectivity,
/// reflector bit, tape?).
fn face_samples(scene: &Scene, frames: &[Frame]) -> Vec<(f64, f64, u8, bool, bool)> {
    let st = &scene.stations[0];
    let bits = scene.bits;
    let mut out = Vec::new();
    for f in frames {
        let inst = Instance::parse(&f.instance).unwrap();
        let d = inst.derived().unwrap();
        let v = f.truth.vehicle;
        let vehicle = dock_detect::Pose::new(Vector2::new(v.x, v.y), v.yaw);
        let sp = vehicle * scene.scanners[f.scanner].mount.pose;
        for (i, b) in inst.measurement().unwrap().iter().enumerate() {
            if !b.status.valid() {
                continue;
            }
            let r = f64::from(b.distance) / 1000.0;
            let a = d.beam_angle_rad(i);
            let p = sp * Point2::new(r * a.cos(), r * a.sin());
            for m in &st.model.markers {
                for face in &m.faces {
                    let (from, to) = (st.pose * face.from, st.pose * face.to);
                    let len = (to - from).norm();
                    let u = (to - from) / len;
                    let s = (p - from).dot(&u);
                    let perp = (p - from).perp(&u);
                    let sub = len / f64::from(bits);
                    let k = (s / sub).floor();
                    let inside = s - k * sub;
                    if perp.abs() > 0.05 || k < 0.0 || k >= f64::from(bits) {
                        continue;
                    }
                    // Keep clear of sub-face borders and the corners (mixed pixels live there).
                    if inside < 0.015 || inside > sub - 0.015 {
                        continue;
                    }
                    let bit = (face.code >> (bits - 1 - k as u32)) & 1;
                    out.push((r, perp, b.reflectivity, b.status.reflector(), bit == 1));
                }
            }
        }
    }
    out
}

#[test]
fn face_points_lie_on_the_faces_within_the_noise_model() {
    let scene = Scene::load(&scenes().join("both-legs.toml")).unwrap();
    let frames: Vec<Frame> = synth::render(&scene, 3, 10).collect();
    let samples = face_samples(&scene, &frames);
    assert!(samples.len() > 500, "only {} samples", samples.len());
    let n = &scene.noise;
    // 5 σ of the range noise plus the tape bias, plus the 0.5 mm quantisation.
    let outside = samples
        .iter()
        .filter(|(r, perp, ..)| perp.abs() > 5.0 * n.sigma(*r) + n.tape_bias + 0.0005)
        .count();
    assert!(
        outside * 1000 <= samples.len(),
        "{outside} of {} beams further than 5σ from their face",
        samples.len()
    );
}

#[test]
fn tape_reads_bright_with_the_reflector_bit_and_paper_does_not() {
    let scene = Scene::load(&scenes().join("both-legs.toml")).unwrap();
    let frames: Vec<Frame> = synth::render(&scene, 3, 5).collect();
    let s = face_samples(&scene, &frames);
    let (tape, paper): (Vec<_>, Vec<_>) = s.iter().partition(|x| x.4);
    assert!(!tape.is_empty() && !paper.is_empty());
    let mean = |v: &[&(f64, f64, u8, bool, bool)]| {
        v.iter().map(|x| f64::from(x.2)).sum::<f64>() / v.len() as f64
    };
    let (mt, mp) = (mean(&tape), mean(&paper));
    assert!(mt > 2.0 * mp, "tape {mt} vs paper {mp}");
    assert!(tape.iter().filter(|x| x.3).count() * 10 >= tape.len() * 9);
    assert_eq!(paper.iter().filter(|x| x.3).count(), 0);
}

#[test]
fn reflectivity_scale_scales_the_reported_values() {
    let full = scene_with("");
    let half = scene_with("[reflectivity]\nscale = 0.5\nnoise = 0.0");
    let mean_tape = |scene: &Scene| {
        let frames: Vec<Frame> = synth::render(scene, 3, 3).collect();
        let s = face_samples(scene, &frames);
        let t: Vec<f64> = s.iter().filter(|x| x.4).map(|x| f64::from(x.2)).collect();
        t.iter().sum::<f64>() / t.len() as f64
    };
    let ratio = mean_tape(&half) / mean_tape(&full);
    assert!((ratio - 0.5).abs() < 0.03, "ratio {ratio}");
}

#[test]
fn same_seed_same_bytes_other_seed_other_noise() {
    let scene = Scene::load(&scenes().join("both-legs.toml")).unwrap();
    let a: Vec<Frame> = synth::render(&scene, 5, 3).collect();
    let b: Vec<Frame> = synth::render(&scene, 5, 3).collect();
    let c: Vec<Frame> = synth::render(&scene, 6, 3).collect();
    let bytes = |v: &[Frame]| {
        v.iter()
            .flat_map(|f| f.datagrams.clone())
            .collect::<Vec<_>>()
    };
    assert_eq!(bytes(&a), bytes(&b));
    assert_ne!(bytes(&a), bytes(&c));
    assert_eq!(a[0].truth.stations[0].pose, c[0].truth.stations[0].pose);
}

/// Distance from `p` to the nearest panel of the scene.
fn to_nearest_panel(world: &fake_scanner::world::World, p: Point2<f64>) -> f64 {
    world
        .panels
        .iter()
        .map(|s| {
            let e = s.b - s.a;
            let t = ((p - s.a).dot(&e) / e.norm_squared()).clamp(0.0, 1.0);
            (p - (s.a + e * t)).norm()
        })
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn mixed_pixels_float_between_surfaces_only_when_enabled() {
    let count = |p: f64| {
        let scene = scene_with(&format!(
            "[noise]\nmixed_pixel_probability = {p}\ndropout_probability = 0.0"
        ));
        let world = fake_scanner::world::World::build(&scene);
        let frames: Vec<Frame> = synth::render(&scene, 2, 5).collect();
        frames
            .iter()
            .flat_map(|f| world_points(&scene, f, false))
            // Farther from every surface than 6σ of the range noise (plus the tape bias).
            .filter(|(pt, r)| {
                to_nearest_panel(&world, *pt) > 6.0 * scene.noise.sigma(*r) + scene.noise.tape_bias
            })
            .count()
    };
    let (none, all) = (count(0.0), count(1.0));
    assert!(none <= 2, "{none} floating points without mixed pixels");
    // Each scan has about four depth edges (leg ends against the wall 1.2 m behind).
    assert!(all >= 10, "only {all} mixed pixels with probability 1");
}

#[test]
fn beams_into_the_open_report_no_echo_by_the_device_convention() {
    let scene = Scene::load(&scenes().join("both-legs.toml")).unwrap();
    let f = synth::render(&scene, 1, 1).next().unwrap();
    let inst = Instance::parse(&f.instance).unwrap();
    let m = inst.measurement().unwrap();
    let no_echo: Vec<_> = m.iter().filter(|b| !b.status.valid()).collect();
    // The scene is open behind and beside the vehicle: most of the 275° sees nothing.
    assert!(no_echo.len() > 1000, "{}", no_echo.len());
    for b in no_echo {
        assert!(b.status.infinite() && !b.status.reflector());
        assert_eq!((b.distance, b.reflectivity), (40_000, 0));
    }
    assert!(
        m.iter()
            .filter(|b| b.status.valid())
            .all(|b| !b.status.infinite() && b.reflectivity > 0)
    );
}

#[test]
fn tape_reads_long_by_the_configured_bias() {
    let scene = scene_with("[noise]\ntape_bias_mm = 8.0\nmixed_pixel_probability = 0.0");
    let frames: Vec<Frame> = synth::render(&scene, 4, 20).collect();
    let s = face_samples(&scene, &frames);
    // face_samples' residual is positive on the right of from → to, the side the scanner
    // sees on every face of AS1, so a range that reads long is negative.
    let mean = |tape: bool| {
        let v: Vec<f64> = s.iter().filter(|x| x.4 == tape).map(|x| x.1).collect();
        (v.iter().sum::<f64>() / v.len() as f64, v.len())
    };
    let ((mt, nt), (mp, np)) = (mean(true), mean(false));
    // σ ≈ 3.6 mm at 2 m: the means are good to 3σ/√n ≈ 0.5 mm; incidence shortens the
    // perpendicular part of the bias by cos θ (≤ 45° here), hence the lower bound.
    let d = (mp - mt) * 1000.0;
    assert!(nt > 300 && np > 100, "{nt} tape, {np} paper samples");
    assert!((5.0..=9.0).contains(&d), "tape − paper = {d:.2} mm");
}
