//! What the scene and synth tests share: reading a rendered frame back as world points.

use fake_scanner::scene::Scene;
use fake_scanner::synth::Frame;
use nalgebra::{Point2, Vector2};
use sick_proto::Instance;

/// A frame's valid beams decoded into world points, with their range; `mirror` reads the beam
/// angles as an upside-down mount turns them.
pub fn world_points(scene: &Scene, f: &Frame, mirror: bool) -> Vec<(Point2<f64>, f64)> {
    let inst = Instance::parse(&f.instance).unwrap();
    let d = inst.derived().unwrap();
    let v = f.truth.vehicle;
    let sp = dock_detect::Pose::new(Vector2::new(v.x, v.y), v.yaw)
        * scene.scanners[f.scanner].mount.pose;
    inst.measurement()
        .unwrap()
        .iter()
        .enumerate()
        .filter(|(_, b)| b.status.valid())
        .map(|(i, b)| {
            let r = f64::from(b.distance) / 1000.0;
            let a = d.beam_angle_rad(i);
            let y = if mirror { -r * a.sin() } else { r * a.sin() };
            (sp * Point2::new(r * a.cos(), y), r)
        })
        .collect()
}
