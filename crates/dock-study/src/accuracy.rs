//! The accuracy study: Monte-Carlo over range, incidence, legs in view and sensor effects.
//!
//! Geometry of a cell: the station stands where the base scene puts it and faces −y (the side
//! its docking pose is on). The scanner looks at the *target* — the station origin (both legs)
//! or the left leg's front-face midpoint (one leg) — from `range` metres away, along a line of
//! sight turned `incidence` degrees from the front faces' normal towards +x (so the left leg's
//! inner side face comes into view). Each cell runs `blocks` runs of `scans` consecutive scans;
//! each run stands still at a pose jittered by up to ±[`JITTER_M`] and ±[`JITTER_DEG`] so that
//! the beam pattern on the faces changes from run to run. For "one leg" the right leg is taken
//! out of the world (the detector still knows both).
//!
//! Errors are the detected station pose minus the truth, in base_link (x, y in m; yaw in rad).
//! σ is pooled within runs (see [`crate::stats::Pooled`]), bias is the mean over all scans.
//! After the filter: the same moving average the daemon runs (`DockFilter`, the station's
//! `filter_window`), fed with the station pose, once its window is full.

use std::collections::HashMap;

use dock_detect::geometry::{pose, wrap_angle, yaw_of};
use dock_detect::{DockFilter, Pose, ScanFeatures, StationModel};
use fake_scanner::scene::{Noise, Scene, Vehicle};
use fake_scanner::synth::render;
use fake_scanner::world::World;
use nalgebra::{Matrix3, Point2, Vector2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::crb::{self, RangeNoise};
use crate::stats::{Pooled, Running};
use crate::{Setup, StudyError, mix_seed};

/// Largest position jitter of a run's pose (m): a few beam spacings at 2 m, so that runs see
/// different beam patterns on the faces.
pub const JITTER_M: f64 = 0.01;
/// Largest heading jitter of a run's pose (deg).
pub const JITTER_DEG: f64 = 1.0;
/// A detected marker whose centre is farther than this from the true centre of the marker it
/// claims to be is an identity error (m): far above any position error (mm), far below the
/// 1.29 m between the legs.
pub const IDENTITY_TOL_M: f64 = 0.05;
/// An unpaired coded face whose midpoint lies within this of a model face (under the true
/// pose) and runs along it is taken as that face, as the detector's fit takes such faces (m).
pub const EXTRA_FACE_M: f64 = 0.03;
/// ... and whose direction is within this of the model face's (deg).
pub const EXTRA_FACE_DEG: f64 = 10.0;
/// A station fit farther than this from the truth is a gross error (m), counted and kept out
/// of bias and σ.
pub const GROSS_M: f64 = 0.05;
/// A station fit turned more than this from the truth is a gross error (deg).
pub const GROSS_DEG: f64 = 5.0;
/// The study's noise: σ = 2.5 mm + 0.5 mm/m (microScan3 data sheet; the figure).
pub const SIGMA0_M: f64 = 0.0025;
/// Range-proportional part of σ (m/m).
pub const SIGMA1_M_PER_M: f64 = 0.0005;
/// Base seed of the study; cells and runs derive theirs from it.
pub const SEED: u64 = 0x00d0_c4d5;

/// Which legs are in the world.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Legs {
    /// Both markers.
    Both,
    /// The left marker only.
    One,
}

/// Which sensor effects are on (the range noise always is).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Effects {
    /// No tape bias, no mixed pixels.
    Clean,
    /// The fake scanner's defaults: tape bias (3 mm) and mixed pixels at depth edges (p = 0.5).
    Real,
}

impl Legs {
    /// Name in tables.
    pub fn name(self) -> &'static str {
        match self {
            Legs::Both => "both",
            Legs::One => "one",
        }
    }
}

impl Effects {
    /// Name in tables.
    pub fn name(self) -> &'static str {
        match self {
            Effects::Clean => "clean",
            Effects::Real => "tape+mixed",
        }
    }
}

/// One cell of the study.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cell {
    /// Scanner to target (m).
    pub range: f64,
    /// Line of sight against the front faces' normal (deg).
    pub incidence_deg: f64,
    /// Legs in the world.
    pub legs: Legs,
    /// Sensor effects.
    pub effects: Effects,
}

/// How big the study is.
#[derive(Clone, Debug, PartialEq)]
pub struct Size {
    /// Ranges (m).
    pub ranges: Vec<f64>,
    /// Incidences (deg).
    pub incidences: Vec<f64>,
    /// Runs per cell.
    pub blocks: usize,
    /// Scans per run.
    pub scans: usize,
}

impl Size {
    /// The full study (a few minutes on 2 cores in release).
    pub fn full() -> Size {
        Size {
            ranges: vec![0.5, 1.0, 1.5, 2.0, 3.0, 4.0],
            incidences: vec![0.0, 15.0, 30.0, 45.0, 60.0],
            blocks: 10,
            scans: 60,
        }
    }

    /// The size CI runs (debug build): easy cells only, few scans.
    pub fn quick() -> Size {
        Size {
            ranges: vec![1.0, 2.0],
            incidences: vec![30.0, 45.0],
            blocks: 2,
            scans: 15,
        }
    }

    /// All cells, in table order.
    pub fn cells(&self) -> Vec<Cell> {
        let mut v = Vec::new();
        for legs in [Legs::Both, Legs::One] {
            for effects in [Effects::Clean, Effects::Real] {
                for &range in &self.ranges {
                    for &incidence_deg in &self.incidences {
                        v.push(Cell {
                            range,
                            incidence_deg,
                            legs,
                            effects,
                        });
                    }
                }
            }
        }
        v
    }
}

/// x, y, yaw.
pub type Axes = [Option<f64>; 3];

/// What one cell measured.
#[derive(Clone, Debug, PartialEq)]
pub struct CellResult {
    /// The cell.
    pub cell: Cell,
    /// Scans run.
    pub scans: usize,
    /// Scans with a station fit.
    pub detected: usize,
    /// Markers found that are not where the marker they claim to be stands.
    pub identity_errors: usize,
    /// Fits beyond [`GROSS_M`] / [`GROSS_DEG`].
    pub gross: usize,
    /// Sum over fits of the markers used (for the mean).
    pub markers_used: usize,
    /// Sum over fits (gross ones excepted) of the model faces whose points the fit used.
    pub faces_used: usize,
    /// Bias per scan (m, m, rad).
    pub bias: Axes,
    /// σ per scan, pooled within runs.
    pub sigma: Axes,
    /// √ of the mean Cramér-Rao variance of the scans' geometry.
    pub crb: Axes,
    /// Bias after the filter.
    pub filtered_bias: Axes,
    /// σ after the filter.
    pub filtered_sigma: Axes,
    /// The filter window.
    pub window: usize,
}

impl CellResult {
    /// Fraction of scans with a station fit.
    pub fn detection_rate(&self) -> f64 {
        if self.scans == 0 {
            0.0
        } else {
            self.detected as f64 / self.scans as f64
        }
    }

    /// σ / √CRB per axis.
    pub fn ratio(&self) -> Axes {
        let mut r = [None; 3];
        for (k, v) in r.iter_mut().enumerate() {
            if let (Some(s), Some(b)) = (self.sigma[k], self.crb[k])
                && b > 0.0
            {
                *v = Some(s / b);
            }
        }
        r
    }

    /// Mean number of markers per fit.
    pub fn mean_markers(&self) -> Option<f64> {
        (self.detected > 0).then(|| self.markers_used as f64 / self.detected as f64)
    }

    /// Mean number of model faces per fit (gross fits excepted).
    pub fn mean_faces(&self) -> Option<f64> {
        let n = self.detected - self.gross;
        (n > 0).then(|| self.faces_used as f64 / n as f64)
    }
}

/// The scene of one run: cell geometry plus jitter, and the station's truth in base_link.
#[derive(Debug)]
pub struct RunScene {
    /// The scene to render.
    pub scene: Scene,
    /// The vehicle in the world.
    pub vehicle: Pose,
    /// The station frame in base_link.
    pub truth: Pose,
}

/// Builds the scene of run `block` of cell `index`.
pub fn run_scene(
    setup: &Setup,
    cell: &Cell,
    index: usize,
    block: usize,
) -> Result<RunScene, StudyError> {
    let base = &setup.scene;
    let no_station = || StudyError::NoStation {
        scene: base.origin.clone(),
    };
    let placed = base.stations.first().ok_or_else(no_station)?;
    let mut scene = base.clone();
    let front = base
        .scanners
        .iter()
        .position(|s| s.name == "front")
        .unwrap_or(0);
    let scanner = base
        .scanners
        .get(front)
        .cloned()
        .ok_or_else(|| StudyError::NoScanner {
            scene: base.origin.clone(),
            name: "front".into(),
        })?;
    scene.scanners = vec![scanner.clone()];
    let defaults = Noise::default();
    scene.noise.sigma0 = SIGMA0_M;
    scene.noise.sigma1 = SIGMA1_M_PER_M;
    let real = cell.effects == Effects::Real;
    scene.noise.tape_bias = if real { defaults.tape_bias } else { 0.0 };
    scene.noise.mixed_pixel_probability = if real {
        defaults.mixed_pixel_probability
    } else {
        0.0
    };
    let model = &mut scene.stations[0].model;
    if cell.legs == Legs::One {
        model.markers.truncate(1);
    }
    // Target: the mean of the markers' first-face midpoints (origin for the paper's station).
    let mids: Vec<Vector2<f64>> = model
        .markers
        .iter()
        .filter_map(|m| m.faces.first())
        .map(|f| nalgebra::center(&f.from, &f.to).coords)
        .collect();
    if mids.is_empty() {
        return Err(no_station());
    }
    let target = Point2::from(mids.iter().sum::<Vector2<f64>>() / mids.len() as f64);
    let mut rng = ChaCha8Rng::seed_from_u64(mix_seed(SEED ^ index as u64, block as u64));
    let phi = cell.incidence_deg.to_radians();
    let jitter = Vector2::new(
        rng.random_range(-JITTER_M..=JITTER_M),
        rng.random_range(-JITTER_M..=JITTER_M),
    );
    let at = target + Vector2::new(phi.sin(), -phi.cos()) * cell.range + jitter;
    let look = target - at;
    let heading = look.y.atan2(look.x) + rng.random_range(-JITTER_DEG..=JITTER_DEG).to_radians();
    let scanner_world = placed.pose * pose(at.x, at.y, heading);
    let vehicle = scanner_world * scanner.mount.pose.inverse();
    scene.vehicle = Vehicle::Static(vehicle);
    let truth = vehicle.inverse() * placed.pose;
    Ok(RunScene {
        scene,
        vehicle,
        truth,
    })
}

/// The detector's index of the scene's (first) station, matched by name.
fn study_station(setup: &Setup) -> Result<usize, StudyError> {
    let station_name = &setup
        .scene
        .stations
        .first()
        .ok_or_else(|| StudyError::NoStation {
            scene: setup.scene.origin.clone(),
        })?
        .model
        .name;
    setup
        .detector
        .stations()
        .iter()
        .position(|s| &s.name == station_name)
        .ok_or_else(|| StudyError::NoStation {
            scene: setup.scene.origin.clone(),
        })
}

impl CellResult {
    /// A cell's result before its first scan.
    fn empty(cell: Cell, window: usize) -> CellResult {
        CellResult {
            cell,
            scans: 0,
            detected: 0,
            identity_errors: 0,
            gross: 0,
            markers_used: 0,
            faces_used: 0,
            bias: [None; 3],
            sigma: [None; 3],
            crb: [None; 3],
            filtered_bias: [None; 3],
            filtered_sigma: [None; 3],
            window,
        }
    }
}

/// Face beams with marker indices of the detector's model (matched by name).
fn model_face_beams(
    run: &RunScene,
    world: &World,
    model: &StationModel,
    ds: usize,
) -> Vec<crb::FaceBeam> {
    let world_model = &run.scene.stations[0].model;
    crb::face_beams(&run.scene, world, 0, &run.vehicle)
        .into_iter()
        .filter(|b| b.station == 0)
        .filter_map(|mut b| {
            let name = &world_model.markers.get(b.marker)?.name;
            b.marker = model.markers.iter().position(|m| &m.name == name)?;
            b.station = ds;
            Some(b)
        })
        .collect()
}

/// The markers of a scan that are not the marker they claim (station `ds`, `model` in the
/// detector, `world_model` in the scene, the station at `truth`).
fn identity_errors(
    features: &ScanFeatures,
    model: &StationModel,
    ds: usize,
    world_model: &StationModel,
    truth: &Pose,
) -> usize {
    features
        .markers
        .iter()
        .filter(|m| {
            !(m.station == ds
                && model.markers.get(m.marker).is_some_and(|mm| {
                    world_model.markers.iter().any(|w| w.name == mm.name)
                        && (m.centre - *truth * mm.centre).norm() <= IDENTITY_TOL_M
                }))
        })
        .count()
}

/// Runs one cell (`index` seeds it).
pub fn run_cell(
    setup: &Setup,
    cell: &Cell,
    index: usize,
    size: &Size,
) -> Result<CellResult, StudyError> {
    let detector = &setup.detector;
    let mount = setup.mount("front")?;
    let ds = study_station(setup)?;
    let model = &detector.stations()[ds];
    let window = model.filter_window;
    let mut out = CellResult::empty(*cell, window);
    let mut pooled = [Pooled::default(); 3];
    let mut pooled_f = [Pooled::default(); 3];
    let mut crb_var = [Running::default(); 3];
    for block in 0..size.blocks {
        let run = run_scene(setup, cell, index, block)?;
        let world = World::build(&run.scene);
        let world_model = &run.scene.stations[0].model;
        let beams = model_face_beams(&run, &world, model, ds);
        let noise = RangeNoise::of(&run.scene);
        let mut bounds: HashMap<Vec<(usize, usize)>, Option<Matrix3<f64>>> = HashMap::new();
        let mut filter = DockFilter::new(window);
        let mut group = [Running::default(); 3];
        let mut group_f = [Running::default(); 3];
        let truth_yaw = yaw_of(&run.truth);
        let seed = mix_seed(SEED.wrapping_add(index as u64), 1000 + block as u64);
        for (k, frame) in render(&run.scene, seed, size.scans).enumerate() {
            out.scans += 1;
            let features = crate::frame_features(detector, &mount, &frame, k)?;
            out.identity_errors += identity_errors(&features, model, ds, world_model, &run.truth);
            let fits = detector.fit(&[&features]);
            let Some(fit) = fits.iter().find(|f| f.station == ds) else {
                continue;
            };
            out.detected += 1;
            out.markers_used += fit.markers.len();
            let e = [
                fit.pose.translation.x - run.truth.translation.x,
                fit.pose.translation.y - run.truth.translation.y,
                wrap_angle(yaw_of(&fit.pose) - truth_yaw),
            ];
            if e[0].hypot(e[1]) > GROSS_M || e[2].abs() > GROSS_DEG.to_radians() {
                out.gross += 1;
                continue;
            }
            for a in 0..3 {
                group[a].push(e[a]);
                pooled[a].push_value(e[a]);
            }
            let used = used_faces(model, ds, &run.truth, &features, &fit.markers);
            out.faces_used += used.len();
            let b = bounds.entry(used).or_insert_with_key(|used| {
                crb::bound(&crb::fisher(model, ds, &run.truth, &beams, used, &noise))
            });
            if let Some(b) = b {
                for (a, v) in crb_var.iter_mut().enumerate() {
                    v.push(b[(a, a)]);
                }
            }
            let now = std::time::Duration::from_secs_f64(frame.truth.time_s);
            let filtered = filter.push(fit.pose, now);
            if filter.len() == window {
                let ef = [
                    filtered.translation.x - run.truth.translation.x,
                    filtered.translation.y - run.truth.translation.y,
                    wrap_angle(yaw_of(&filtered) - truth_yaw),
                ];
                for a in 0..3 {
                    group_f[a].push(ef[a]);
                    pooled_f[a].push_value(ef[a]);
                }
            }
        }
        for a in 0..3 {
            pooled[a].add_group(&group[a]);
            pooled_f[a].add_group(&group_f[a]);
        }
    }
    for a in 0..3 {
        out.bias[a] = pooled[a].mean();
        out.sigma[a] = pooled[a].sigma();
        out.crb[a] = crb_var[a].mean().map(f64::sqrt);
        out.filtered_bias[a] = pooled_f[a].mean();
        out.filtered_sigma[a] = pooled_f[a].sigma();
    }
    Ok(out)
}

/// The model faces (marker, face) whose points the fit used: the faces of the markers it
/// used, and unpaired coded faces that lie on a model face (the detector adds those too).
pub fn used_faces(
    model: &dock_detect::StationModel,
    station: usize,
    truth: &Pose,
    features: &dock_detect::ScanFeatures,
    markers: &[usize],
) -> Vec<(usize, usize)> {
    let mut used: Vec<(usize, usize)> = features
        .faces
        .iter()
        .filter_map(|f| f.assignment)
        .filter(|a| a.station == station && markers.contains(&a.marker))
        .map(|a| (a.marker, a.face))
        .collect();
    for f in features.faces.iter().filter(|f| f.assignment.is_none()) {
        let mid = nalgebra::center(&f.from, &f.to);
        let dir = f.to - f.from;
        for (mi, m) in model.markers.iter().enumerate() {
            for (fi, mf) in m.faces.iter().enumerate() {
                if used.contains(&(mi, fi)) || (mf.code != f.code && mf.code != f.reversed_code) {
                    continue;
                }
                let (a, b) = (truth * mf.from, truth * mf.to);
                let ab = b - a;
                let len2 = ab.norm_squared();
                if len2 <= 0.0 {
                    continue;
                }
                let t = ((mid - a).dot(&ab) / len2).clamp(0.0, 1.0);
                let off = (mid - (a + ab * t)).norm();
                let cos = (dir.dot(&ab) / (dir.norm() * len2.sqrt())).abs();
                if off <= EXTRA_FACE_M && cos >= EXTRA_FACE_DEG.to_radians().cos() {
                    used.push((mi, fi));
                }
            }
        }
    }
    used.sort_unstable();
    used.dedup();
    used
}

/// Runs every cell of `size` on `threads` threads; results in [`Size::cells`] order.
pub fn run(setup: &Setup, size: &Size, threads: usize) -> Result<Vec<CellResult>, StudyError> {
    let cells = size.cells();
    crate::par::map(cells.len(), threads, |i| {
        run_cell(setup, &cells[i], i, size)
    })
    .into_iter()
    .collect()
}

/// The paper's Table 4 (Szrek et al.): per-detection standard deviation of the leg pose, mean
/// over 12 verification runs: (leg / scanner, σx m, σy m, σyaw deg).
pub const PAPER_TABLE4: [(&str, f64, f64, f64); 2] = [
    ("left leg, rear scanner", 0.0015, 0.0021, 0.3102),
    ("right leg, front scanner", 0.0017, 0.0030, 0.2745),
];

fn mm(v: Option<f64>) -> String {
    v.map_or_else(|| "–".into(), |v| format!("{:.2}", v * 1e3))
}

fn deg(v: Option<f64>) -> String {
    v.map_or_else(|| "–".into(), |v| format!("{:.3}", v.to_degrees()))
}

fn ratio(v: Option<f64>) -> String {
    v.map_or_else(|| "–".into(), |v| format!("{v:.2}"))
}

/// The generated part of the document: the comparison with the paper and the two tables.
pub fn markdown(results: &[CellResult], size: &Size) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let cells = results.len();
    let _ = writeln!(
        s,
        "Size: {cells} cells × {} runs × {} scans = {} scans (ranges {:?} m, incidences {:?}°), \
         noise σ = {} mm + {} mm/m, seed {SEED:#x}.\n",
        size.blocks,
        size.scans,
        results.iter().map(|r| r.scans).sum::<usize>(),
        size.ranges,
        size.incidences,
        SIGMA0_M * 1e3,
        SIGMA1_M_PER_M * 1e3,
    );
    beside_the_paper(&mut s, results);
    per_scan(&mut s, results);
    after_the_filter(&mut s, results);
    s
}

/// The section beside the paper's Table 4: the cells nearest its conditions.
fn beside_the_paper(s: &mut String, results: &[CellResult]) {
    use std::fmt::Write;
    // Beside the paper: the cells nearest its conditions (1–2 m, sensor effects on).
    let _ = writeln!(s, "### Beside the paper's Table 4 (σ per detection)\n");
    let _ = writeln!(s, "| source | condition | σx (mm) | σy (mm) | σyaw (°) |");
    let _ = writeln!(s, "|---|---|---:|---:|---:|");
    for (what, x, y, yaw) in PAPER_TABLE4 {
        let _ = writeln!(
            s,
            "| paper, Table 4 (mean of 12 runs) | {what} | {:.1} | {:.1} | {:.3} |",
            x * 1e3,
            y * 1e3,
            yaw
        );
    }
    for r in results.iter().filter(|r| {
        r.cell.effects == Effects::Real
            && (r.cell.range == 1.0 || r.cell.range == 2.0)
            && r.cell.incidence_deg == 30.0
    }) {
        let _ = writeln!(
            s,
            "| dockd (this study) | {}, {} m, {}°, tape+mixed | {} | {} | {} |",
            match r.cell.legs {
                Legs::Both => "both legs",
                Legs::One => "one leg",
            },
            r.cell.range,
            r.cell.incidence_deg,
            mm(r.sigma[0]),
            mm(r.sigma[1]),
            deg(r.sigma[2]),
        );
    }
}

/// The per-scan table: one row per cell.
fn per_scan(s: &mut String, results: &[CellResult]) {
    use std::fmt::Write;
    let _ = writeln!(
        s,
        "\n### Per scan\n\n`det` = detection rate, `id` = identity errors (markers found that are \
         not the marker they claim), `gross` = fits off by more than {} mm or {}°, `mk` = mean \
         markers per fit, `fc` = mean model faces whose points the fit used (a lone face on a model face joins the fit); bias and σ of the station pose in base_link; `√CRB` = the bound for the \
         geometry; `σ/√CRB` the largest of the three ratios.\n",
        GROSS_M * 1e3,
        GROSS_DEG
    );
    let _ = writeln!(
        s,
        "| legs | effects | range m | inc ° | det | id | gross | mk | fc | bias x mm | bias y mm | \
         bias yaw ° | σx mm | σy mm | σyaw ° | √CRB x | √CRB y | √CRB yaw ° | σ/√CRB |"
    );
    let _ = writeln!(
        s,
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
    );
    for r in results {
        let worst = r
            .ratio()
            .iter()
            .flatten()
            .fold(None, |m: Option<f64>, v| Some(m.map_or(*v, |m| m.max(*v))));
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {:.2} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | \
             {} | {} | {} |",
            r.cell.legs.name(),
            r.cell.effects.name(),
            r.cell.range,
            r.cell.incidence_deg,
            r.detection_rate(),
            r.identity_errors,
            r.gross,
            r.mean_markers()
                .map_or_else(|| "–".into(), |m| format!("{m:.1}")),
            r.mean_faces()
                .map_or_else(|| "–".into(), |m| format!("{m:.1}")),
            mm(r.bias[0]),
            mm(r.bias[1]),
            deg(r.bias[2]),
            mm(r.sigma[0]),
            mm(r.sigma[1]),
            deg(r.sigma[2]),
            mm(r.crb[0]),
            mm(r.crb[1]),
            deg(r.crb[2]),
            ratio(worst),
        );
    }
}

/// The table after the filter: one row per cell.
fn after_the_filter(s: &mut String, results: &[CellResult]) {
    use std::fmt::Write;
    let window = results.first().map_or(5, |r| r.window);
    let _ = writeln!(
        s,
        "\n### After the filter (moving average of {window})\n\n`√(CRB/{window})` is the bound \
         for the mean of {window} independent scans.\n"
    );
    let _ = writeln!(
        s,
        "| legs | effects | range m | inc ° | bias x mm | bias y mm | bias yaw ° | σx mm | σy mm | \
         σyaw ° | √(CRB/{window}) x | √(CRB/{window}) y | √(CRB/{window}) yaw ° |"
    );
    let _ = writeln!(
        s,
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
    );
    let n = (window as f64).sqrt();
    for r in results {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            r.cell.legs.name(),
            r.cell.effects.name(),
            r.cell.range,
            r.cell.incidence_deg,
            mm(r.filtered_bias[0]),
            mm(r.filtered_bias[1]),
            deg(r.filtered_bias[2]),
            mm(r.filtered_sigma[0]),
            mm(r.filtered_sigma[1]),
            deg(r.filtered_sigma[2]),
            mm(r.crb[0].map(|v| v / n)),
            mm(r.crb[1].map(|v| v / n)),
            deg(r.crb[2].map(|v| v / n)),
        );
    }
}

/// Replaces the text between `<!-- BEGIN {tag} -->` and `<!-- END {tag} -->` in `doc` with
/// `body`, or appends a `heading` section holding the markers when they are missing.
pub fn splice(doc: &str, tag: &str, heading: &str, body: &str) -> String {
    let begin = format!("<!-- BEGIN {tag} (generated; edit the generator, not this text) -->");
    let end = format!("<!-- END {tag} -->");
    let begin_key = format!("<!-- BEGIN {tag} ");
    if let (Some(b), Some(e)) = (doc.find(&begin_key), doc.find(&end))
        && b < e
    {
        let after_begin = doc[b..].find("-->").map_or(b, |i| b + i + 3);
        return format!("{}\n{}{}", &doc[..after_begin], body, &doc[e..]);
    }
    let mut out = doc.trim_end().to_owned();
    out.push_str(&format!("\n\n{heading}\n\n{begin}\n{body}{end}\n"));
    out
}

/// Splices `body` into the project's `docs/accuracy.md` (see [`splice`]) and returns the
/// file's path.
pub fn write_section(tag: &str, heading: &str, body: &str) -> std::io::Result<std::path::PathBuf> {
    let path = crate::workspace_root().join("docs/accuracy.md");
    let doc = std::fs::read_to_string(&path).unwrap_or_default();
    std::fs::write(&path, splice(&doc, tag, heading, body))?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splice_replaces_only_between_the_markers_and_appends_when_missing() {
        let doc = "# A\ntheirs\n";
        let once = splice(doc, "x", "## Mine", "one\n");
        assert!(once.starts_with("# A\ntheirs\n"));
        assert!(once.contains("## Mine") && once.contains("one\n"));
        let twice = splice(&(once.clone() + "\nafter\n"), "x", "## Mine", "two\n");
        assert!(twice.contains("two\n") && !twice.contains("one\n"));
        assert!(twice.ends_with("after\n"));
        assert_eq!(twice.matches("## Mine").count(), 1);
    }

    #[test]
    fn cells_cover_the_grid() {
        let s = Size::full();
        assert_eq!(s.cells().len(), s.ranges.len() * s.incidences.len() * 2 * 2);
    }
}
