//! The tape self-calibration measured: static scenes of the example station with tape that
//! reads long by a known amount (optionally more at grazing incidence), run through the very
//! pipeline the daemon runs (`dock_api::Pipeline`, which keeps one tape estimator per scanner),
//! with no `tape_range_correction_m` configured. Reports the station pose's bias against the
//! truth after a warm-up and the estimate the pipeline reports.

use dock_api::Pipeline;
use fake_scanner::scene::Vehicle;
use fake_scanner::synth::render;
use sick_proto::Instance;

use crate::{Setup, StudyError};

/// One static view of the station.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TapeCase {
    /// Range the tape adds (m).
    pub tape_bias: f64,
    /// Extra range at grazing incidence (m; `fake-scanner`'s `tape_bias_grazing_mm`).
    pub grazing: f64,
    /// Vehicle pose in the world (x, y m; yaw deg), the station at the origin facing +y.
    pub vehicle: (f64, f64, f64),
    /// Mixed-pixel probability at depth edges.
    pub mixed: f64,
    /// `[detector] tape_self_calibration` (false: nothing is subtracted).
    pub self_calibration: bool,
}

/// What a run of a case showed.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TapeResult {
    /// Scans with the station, after the warm-up.
    pub scans: usize,
    /// Mean station-pose error in base_link after the warm-up (m).
    pub bias_x: f64,
    /// Same, y (m).
    pub bias_y: f64,
    /// Standard deviation of the x error (m).
    pub spread_x: f64,
    /// The `tape_bias` of the last station object (m).
    pub reported: f64,
    /// Its standard error, when known (m).
    pub reported_std: Option<f64>,
}

/// Runs `case` on the `both-legs` scene for `scans` scans (seed `seed`), measuring after the
/// first `warmup` scans.
pub fn run_case(
    case: &TapeCase,
    scans: usize,
    warmup: usize,
    seed: u64,
) -> Result<TapeResult, StudyError> {
    let mut setup = Setup::both_legs()?;
    let scene = &mut setup.scene;
    scene.noise.tape_bias = case.tape_bias;
    scene.noise.tape_bias_grazing = case.grazing;
    scene.noise.mixed_pixel_probability = case.mixed;
    let (x, y, yaw) = case.vehicle;
    scene.vehicle = Vehicle::Static(dock_detect::geometry::pose(x, y, yaw.to_radians()));
    setup.config.detector.tape_self_calibration = case.self_calibration;
    let mut pipeline = Pipeline::new(&setup.config)?;
    let (mut ex, mut ey) = (Vec::new(), Vec::new());
    let mut last = (0.0, None);
    for (k, frame) in render(&setup.scene, seed, scans).enumerate() {
        let instance = Instance::parse(&frame.instance)
            .map_err(|source| StudyError::Instance { scan: k, source })?;
        let now = std::time::Duration::from_millis(30 * k as u64);
        let line = pipeline.on_instance(frame.scanner, &instance, now)?;
        let (Some(s), Some(t)) = (line.stations.first(), frame.truth.stations.first()) else {
            continue;
        };
        last = (s.tape_bias, s.tape_bias_std);
        if k >= warmup {
            ex.push(s.pose.x - t.pose.x);
            ey.push(s.pose.y - t.pose.y);
        }
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let (mx, my) = (mean(&ex), mean(&ey));
    let var = ex.iter().map(|e| (e - mx).powi(2)).sum::<f64>() / ex.len().max(1) as f64;
    Ok(TapeResult {
        scans: ex.len(),
        bias_x: mx,
        bias_y: my,
        spread_x: var.sqrt(),
        reported: last.0,
        reported_std: last.1,
    })
}
