//! The scan the motion bench and its profiling example both use: the sixth scan of
//! `fixtures/scenes/moving-turn.toml` (microScan3, 2751 beams, the vehicle at 0.25 m/s turning
//! 5°/s, each beam cast from its own pose), decoded as the pipeline decodes it, with the
//! pipeline's detector, the scanner's mount, the scene's twist and its points in range.

use std::path::PathBuf;

use dock_detect::{Detector, Mount, Scan, ScanPoint, SweepTiming, Twist, points};
use fake_scanner::scene::Scene;
use sick_proto::Instance;

/// See the module documentation.
pub struct MovingScan {
    pub scan: Scan,
    pub timing: SweepTiming,
    pub det: std::sync::Arc<Detector>,
    pub mount: Mount,
    /// The scene's twist (0.25 m/s, 5°/s), as odometry or the track would give it.
    pub twist: Twist,
    /// The scan's points in range, before compensation.
    pub points: Vec<ScanPoint>,
}

/// Renders and decodes the scan.
pub fn moving_turn() -> MovingScan {
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/scenes/moving-turn.toml");
    let scene = Scene::load(&path).expect("the moving scene loads");
    let config = dock_config::parse(&scene.config_text, "moving-turn").expect("its config");
    let frame = fake_scanner::synth::render(&scene, scene.seed, 6)
        .last()
        .expect("six scans");
    let inst = Instance::parse(&frame.instance).expect("parses");
    let (scan, timing) = dock_api::pipeline::to_scan_timed("front", &inst).expect("a usable scan");
    let pipeline = dock_api::Pipeline::new(&config).expect("a pipeline");
    let det = pipeline.detector().clone();
    let mount = config.scanners[0].mount.clone();
    let mut pts = Vec::with_capacity(scan.beams.len());
    points::scan_points(
        det.params(),
        &mount,
        &scan,
        &mut points::Directions::default(),
        &mut pts,
    );
    MovingScan {
        scan,
        timing,
        det,
        mount,
        twist: Twist {
            vx: 0.25,
            vy: 0.0,
            wz: 5f64.to_radians(),
        },
        points: pts,
    }
}
