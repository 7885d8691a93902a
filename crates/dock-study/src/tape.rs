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

/// A case run over several seeds (independent noise): the systematic part of the bias and how
/// much one run's bias scatters about it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TapeSummary {
    /// Seeds run.
    pub seeds: usize,
    /// Mean over the seeds of the pose x bias (m).
    pub bias_x: f64,
    /// Standard deviation over the seeds of a run's pose x bias (m).
    pub bias_x_sd: f64,
    /// Largest |pose x bias| of one run (m).
    pub worst_x: f64,
    /// Mean over the seeds of the pose y bias (m).
    pub bias_y: f64,
    /// Largest |pose y bias| of one run (m).
    pub worst_y: f64,
    /// Mean per-scan spread of x (m).
    pub spread_x: f64,
    /// Mean reported `tape_bias` (m).
    pub reported: f64,
    /// Largest |reported − true tape bias| of one run (m).
    pub reported_worst: f64,
    /// Mean reported standard error, over the runs that reported one (m).
    pub reported_std: Option<f64>,
}

/// Runs `case` with each of `seeds` (see [`run_case`]) on `threads` threads and summarizes.
pub fn run_seeds(
    case: &TapeCase,
    scans: usize,
    warmup: usize,
    seeds: &[u64],
    threads: usize,
) -> Result<TapeSummary, StudyError> {
    let runs = crate::par::map(seeds.len(), threads, |i| {
        run_case(case, scans, warmup, seeds[i])
    })
    .into_iter()
    .collect::<Result<Vec<_>, _>>()?;
    let n = runs.len().max(1) as f64;
    let mean = |f: &dyn Fn(&TapeResult) -> f64| runs.iter().map(f).sum::<f64>() / n;
    let worst =
        |f: &dyn Fn(&TapeResult) -> f64| runs.iter().map(|r| f(r).abs()).fold(0.0, f64::max);
    let bias_x = mean(&|r| r.bias_x);
    let var_x = runs
        .iter()
        .map(|r| (r.bias_x - bias_x).powi(2))
        .sum::<f64>()
        / (runs.len().max(2) - 1) as f64;
    let stds: Vec<f64> = runs.iter().filter_map(|r| r.reported_std).collect();
    Ok(TapeSummary {
        seeds: runs.len(),
        bias_x,
        bias_x_sd: var_x.sqrt(),
        worst_x: worst(&|r| r.bias_x),
        bias_y: mean(&|r| r.bias_y),
        worst_y: worst(&|r| r.bias_y),
        spread_x: mean(&|r| r.spread_x),
        reported: mean(&|r| r.reported),
        reported_worst: worst(&|r| r.reported - case.tape_bias),
        reported_std: (!stds.is_empty()).then(|| stds.iter().sum::<f64>() / stds.len() as f64),
    })
}
