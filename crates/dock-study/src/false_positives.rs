//! The false-positive study: scans of clutter and bait, with and without the real station.
//!
//! Each scene is drawn from its index (so any scene can be re-run alone): a room of four walls
//! (plain, black, shiny or retro-reflective tape), random boxes (every material, including
//! tape-covered boxes whose corners show two coded-looking faces at 90°), and bait markers
//! made to look almost like the station's: lone coded strips with model codes, Ls with codes
//! no marker has, Ls with model codes at 60° or 120°, with faces of 0.15 or 0.30 m, with a gap
//! at the corner, and mirror images of the model markers. Half of the scenes also hold the
//! real station in front of the vehicle, so bait must not disturb a real detection either.
//! The first scenes run a second time with the vehicle moving ([`run_scene_of`]: forward at
//! up to 0.3 m/s, turning up to 5°/s, every beam cast from the vehicle's pose at its own
//! instant). Every scan goes through the whole
//! pipeline the daemon runs (`dock_api::Pipeline::on_instance`: detector, tape
//! self-calibration, station track and filter, the scene's configuration, no odometry), and
//! the detect line's markers and station objects are judged against the scan's truth.
//!
//! A false marker is a marker observation that is not within `IDENTITY_TOL_M` of the true
//! centre of the marker it claims to be (every observation, in scenes without the station);
//! a false station is a fit off the truth by more than `GROSS_M` / `GROSS_DEG` (every fit, in
//! scenes without the station).

use dock_detect::geometry::{pose, wrap_angle, yaw_of};
use std::time::Duration;

use dock_detect::{FaceModel, Pose};
use fake_scanner::scene::{Noise, Object, Scene, Vehicle};
use fake_scanner::synth::render;
use fake_scanner::truth::ScanTruth;
use nalgebra::{Point2, Vector2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::accuracy::{GROSS_DEG, GROSS_M, IDENTITY_TOL_M, SIGMA0_M, SIGMA1_M_PER_M};
use crate::{Setup, StudyError, mix_seed};

/// Base seed of the study.
pub const SEED: u64 = 0xfa15_e000;
/// Most offending scans listed in the report (the counts cover all of them).
pub const MAX_LISTED: usize = 20;
/// Placement attempts per object before it is left out (the room is rarely that full).
pub const PLACEMENT_TRIES: usize = 50;
/// Footprint radius kept clear around each station leg (m): a leg is 0.21 m square.
pub const LEG_RADIUS_M: f64 = 0.3;
/// Footprint radius of a bait marker (m): faces up to 0.30 m from the corner.
pub const MARKER_RADIUS_M: f64 = 0.32;
/// Gap kept between footprints (m).
pub const CLEARANCE_M: f64 = 0.05;
/// The face length of the paper's markers (m); bait is built around it.
pub const FACE_M: f64 = 0.21;

/// The kinds of bait placed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Bait {
    /// One coded face of a model code (7, 5 or 2), alone.
    LoneStrip,
    /// An L of two 0.21 m faces at 90° whose codes no marker carries.
    WrongCode,
    /// An L with a model marker's codes at 60° or 120°.
    WrongAngle,
    /// An L with a model marker's codes and faces of 0.15 or 0.30 m.
    WrongLength,
    /// An L with a model marker's codes and a 5 cm gap at the corner.
    CornerGap,
    /// The mirror image of a model marker (the side face turns the other way).
    Mirrored,
    /// A box of random size and material (tape and shiny included).
    Box,
    /// A wall panel of shiny or retro-reflective material.
    ShinyWall,
}

impl Bait {
    /// All kinds, in report order.
    pub const ALL: [Bait; 8] = [
        Bait::LoneStrip,
        Bait::WrongCode,
        Bait::WrongAngle,
        Bait::WrongLength,
        Bait::CornerGap,
        Bait::Mirrored,
        Bait::Box,
        Bait::ShinyWall,
    ];

    /// Name in the report.
    pub fn name(self) -> &'static str {
        match self {
            Bait::LoneStrip => "lone coded strip (code 7, 5 or 2)",
            Bait::WrongCode => "L at 90° with codes of no marker",
            Bait::WrongAngle => "L with model codes at 60° or 120°",
            Bait::WrongLength => "L with model codes, faces 0.15 or 0.30 m",
            Bait::CornerGap => "L with model codes, 5 cm corner gap",
            Bait::Mirrored => "mirror image of a model marker",
            Bait::Box => "box (wall, metal, paper, black, shiny or tape)",
            Bait::ShinyWall => "shiny or tape wall panel, 0.5–3 m",
        }
    }
}

/// How big the study is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FpSize {
    /// Scenes, the vehicle standing.
    pub scenes: usize,
    /// Of those, how many run again with the vehicle moving (the first ones).
    pub moving_scenes: usize,
    /// Scans rendered per scene (the vehicle stands still; the noise differs).
    pub scans_per_scene: usize,
    /// Index of the first scene. Scenes are drawn from their index, so another range is an
    /// independent sample (the documented run uses 0; tuning checks use others).
    pub first: usize,
}

impl FpSize {
    /// The full study: 100 000 scans standing, 50 000 moving.
    pub fn full() -> FpSize {
        FpSize {
            scenes: 5000,
            moving_scenes: 2500,
            scans_per_scene: 20,
            first: 0,
        }
    }

    /// The size CI runs.
    pub fn quick() -> FpSize {
        FpSize {
            scenes: 24,
            moving_scenes: 24,
            scans_per_scene: 4,
            first: 0,
        }
    }
}

/// One offending scan, to re-run it.
#[derive(Clone, Debug, PartialEq)]
pub struct Offence {
    /// Scene index.
    pub scene: usize,
    /// Scan index in the scene.
    pub scan: usize,
    /// What was wrong.
    pub what: String,
}

/// What the study counted.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FpResult {
    /// Scenes run.
    pub scenes: usize,
    /// Scans run.
    pub scans: usize,
    /// Scans of scenes in which the vehicle moves.
    pub moving_scans: usize,
    /// Scans of scenes holding the real station.
    pub station_scans: usize,
    /// Of those, scans in which the station was found (correctly).
    pub station_found: usize,
    /// Marker observations that are not the marker they claim.
    pub false_markers: usize,
    /// Station fits where there is no station, or off the truth.
    pub false_stations: usize,
    /// Filtered docking poses (`dock_filtered`, what the correction is computed from) the
    /// daemon's `DockFilter` would have put out where there is no station, or off the truth:
    /// a false fit that got past the filter's gate.
    pub false_filtered: usize,
    /// Correct marker observations (in station scenes).
    pub true_markers: usize,
    /// Coded faces read in all scans (faces of a model length whose code is a model code).
    pub coded_faces: usize,
    /// Bait objects placed, per kind (in [`Bait::ALL`] order), over all scenes.
    pub placed: [usize; 8],
    /// Most face samples the tape self-calibration held in one scene without the station
    /// (from faces a false marker paired: it feeds only on paired faces).
    pub tape_faces_clutter: usize,
    /// Scans without the station whose fit got a tape correction other than none.
    pub tape_applied_clutter: usize,
    /// Scans of station scenes that applied a self-calibrated tape correction.
    pub tape_applied: usize,
    /// Largest |estimate in use − true tape bias| over those scans (m).
    pub tape_worst_error: f64,
    /// The first [`MAX_LISTED`] offending scans.
    pub offences: Vec<Offence>,
}

impl FpResult {
    fn merge(&mut self, o: FpResult) {
        self.scenes += o.scenes;
        self.scans += o.scans;
        self.moving_scans += o.moving_scans;
        self.station_scans += o.station_scans;
        self.station_found += o.station_found;
        self.false_markers += o.false_markers;
        self.false_stations += o.false_stations;
        self.false_filtered += o.false_filtered;
        self.true_markers += o.true_markers;
        self.coded_faces += o.coded_faces;
        self.tape_faces_clutter += o.tape_faces_clutter;
        self.tape_applied_clutter += o.tape_applied_clutter;
        self.tape_applied += o.tape_applied;
        self.tape_worst_error = self.tape_worst_error.max(o.tape_worst_error);
        for (a, b) in self.placed.iter_mut().zip(o.placed) {
            *a += b;
        }
        for off in o.offences {
            if self.offences.len() < MAX_LISTED {
                self.offences.push(off);
            }
        }
    }
}

/// A generated scene: what to render, the station's truth in base_link if it is there, and
/// the bait placed.
#[derive(Debug)]
pub struct BaitScene {
    /// The scene.
    pub scene: Scene,
    /// The station frame in base_link, when the station is in the scene.
    pub truth: Option<Pose>,
    /// Bait placed, by kind.
    pub placed: Vec<Bait>,
}

fn l_faces(
    a: u32,
    b: u32,
    len_a: f64,
    len_b: f64,
    interior_deg: f64,
    mirror: bool,
    gap: f64,
) -> Vec<FaceModel> {
    // Arm A runs towards the corner along +x; arm B leaves it turned by 180° − interior.
    let turn = (180.0 - interior_deg).to_radians();
    let dir_b = Vector2::new(turn.cos(), if mirror { -turn.sin() } else { turn.sin() });
    let corner_b = Point2::new(0.0, 0.0) + dir_b * gap;
    vec![
        FaceModel {
            code: a,
            from: Point2::new(-len_a, 0.0),
            to: Point2::new(0.0, 0.0),
        },
        FaceModel {
            code: b,
            from: corner_b,
            to: corner_b + dir_b * len_b,
        },
    ]
}

/// A model marker reflected across the line x = centre.x (station frame), about its centre:
/// same codes and lengths, the other handedness. For the paper's station that is a left leg
/// with the right leg's side code turned the right leg's way, and vice versa — no marker.
fn mirrored_marker(setup: &Setup, rng: &mut ChaCha8Rng) -> Vec<FaceModel> {
    let markers: Vec<_> = setup
        .detector
        .stations()
        .iter()
        .flat_map(|s| &s.markers)
        .collect();
    let Some(m) = markers.get(rng.random_range(0..markers.len().max(1))) else {
        return Vec::new();
    };
    let c = m.centre;
    let reflect = |p: &Point2<f64>| Point2::new(c.x - p.x, p.y - c.y);
    m.faces
        .iter()
        .map(|f| FaceModel {
            code: f.code,
            from: reflect(&f.from),
            to: reflect(&f.to),
        })
        .collect()
}

/// Builds scene `index` of the study.
pub fn bait_scene(setup: &Setup, index: usize) -> Result<BaitScene, StudyError> {
    let base = &setup.scene;
    let mut rng = ChaCha8Rng::seed_from_u64(mix_seed(SEED, index as u64));
    let mut scene = base.clone();
    let front = base
        .scanners
        .iter()
        .position(|s| s.name == "front")
        .ok_or_else(|| StudyError::NoScanner {
            scene: base.origin.clone(),
            name: "front".into(),
        })?;
    let scanner = base.scanners[front].clone();
    scene.scanners = vec![scanner.clone()];
    scene.noise = Noise {
        sigma0: SIGMA0_M,
        sigma1: SIGMA1_M_PER_M,
        ..Noise::default()
    };
    scene.objects.clear();
    let with_station = index.is_multiple_of(2) && !base.stations.is_empty();
    let station_pose = base.stations.first().map(|s| s.pose);

    // The scanner: in front of the station looking at it ± 20°, or anywhere.
    let scanner_world = match (with_station, station_pose) {
        (true, Some(sp)) => scanner_near_station(&mut rng, sp),
        _ => {
            scene.stations.clear();
            pose(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
            )
        }
    };
    let vehicle = scanner_world * scanner.mount.pose.inverse();
    scene.vehicle = Vehicle::Static(vehicle);
    let origin = Point2::from(scanner_world.translation.vector);
    room_walls(&mut rng, origin, &mut scene.objects);

    // A placement in front of the scanner, away from the station's legs.
    let legs: Vec<Point2<f64>> = if with_station {
        base.stations[0]
            .model
            .markers
            .iter()
            .map(|m| base.stations[0].pose * m.centre)
            .collect()
    } else {
        Vec::new()
    };
    let mut placer = Placer {
        origin,
        heading: yaw_of(&scanner_world),
        taken: legs.iter().map(|l| (*l, LEG_RADIUS_M)).collect(),
    };
    let mut placed = Vec::new();
    add_bait_markers(
        setup,
        &mut rng,
        &mut placer,
        &mut scene.objects,
        &mut placed,
    );
    add_boxes(&mut rng, &mut placer, &mut scene.objects, &mut placed);
    add_shiny_walls(&mut rng, &mut placer, &mut scene.objects, &mut placed);
    let truth = match (with_station, station_pose) {
        (true, Some(sp)) => Some(vehicle.inverse() * sp),
        _ => None,
    };
    Ok(BaitScene {
        scene,
        truth,
        placed,
    })
}

/// The scanner in the world, in front of the station at `sp` and looking at it ± 20°.
fn scanner_near_station(rng: &mut ChaCha8Rng, sp: Pose) -> Pose {
    // Where the accuracy study detects reliably: 0.8–2.5 m, 10–50° either side.
    let r = rng.random_range(0.8..2.5);
    let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
    let phi = side * rng.random_range(10f64..50.0).to_radians();
    let at = Point2::new(r * phi.sin(), -r * phi.cos());
    let heading = (-at.y).atan2(-at.x) + rng.random_range(-20f64..20.0).to_radians();
    sp * pose(at.x, at.y, heading)
}

/// The room: four walls of random materials around the scanner at `origin`.
fn room_walls(rng: &mut ChaCha8Rng, origin: Point2<f64>, objects: &mut Vec<Object>) {
    let room_materials = ["wall", "wall", "black", "shiny", "tape", "paper"];
    let (hx, hy) = (rng.random_range(4.0..7.0), rng.random_range(3.0..5.0));
    let c = [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)].map(|(x, y)| origin + Vector2::new(x, y));
    for i in 0..4 {
        objects.push(Object::Wall {
            points: vec![c[i], c[(i + 1) % 4]],
            closed: false,
            material: room_materials[rng.random_range(0..room_materials.len())].to_owned(),
        });
    }
}

/// Places objects in front of the scanner. Objects do not interpenetrate: each placement keeps
/// its footprint circle clear of the legs and of everything placed before (two overlapping
/// bait objects can otherwise line up into a real-looking L, which no room holds).
struct Placer {
    /// The scanner's position in the world.
    origin: Point2<f64>,
    /// The scanner's heading in the world.
    heading: f64,
    /// Footprint circles (centre, radius) taken so far.
    taken: Vec<(Point2<f64>, f64)>,
}

impl Placer {
    /// A free pose for a footprint of `radius`, or `None` after [`PLACEMENT_TRIES`] tries.
    fn place(&mut self, rng: &mut ChaCha8Rng, radius: f64) -> Option<Pose> {
        for _ in 0..PLACEMENT_TRIES {
            let r = rng.random_range(0.6..4.0);
            let b = self.heading + rng.random_range(-110f64..110.0).to_radians();
            let p = self.origin + Vector2::new(b.cos(), b.sin()) * r;
            if self
                .taken
                .iter()
                .all(|(c, rc)| (c - p).norm() > rc + radius + CLEARANCE_M)
            {
                self.taken.push((p, radius));
                let yaw = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
                return Some(pose(p.x, p.y, yaw));
            }
        }
        None
    }
}

/// Five to ten coded bait markers of random kinds.
fn add_bait_markers(
    setup: &Setup,
    rng: &mut ChaCha8Rng,
    placer: &mut Placer,
    objects: &mut Vec<Object>,
    placed: &mut Vec<Bait>,
) {
    let n_bait = rng.random_range(5..=10);
    for _ in 0..n_bait {
        let kind = Bait::ALL[rng.random_range(0..6)];
        let faces = bait_faces(setup, rng, kind);
        let Some(at) = placer.place(rng, MARKER_RADIUS_M) else {
            continue;
        };
        objects.push(Object::Marker {
            faces: faces
                .into_iter()
                .map(|f| FaceModel {
                    code: f.code,
                    from: at * f.from,
                    to: at * f.to,
                })
                .collect(),
            bits: setup.config.bits,
            thickness: rng.random_range(0.01..0.05),
        });
        placed.push(kind);
    }
}

/// The faces of one bait marker of `kind`, in its own frame.
fn bait_faces(setup: &Setup, rng: &mut ChaCha8Rng, kind: Bait) -> Vec<FaceModel> {
    let model_pairs = [(7u32, 5u32), (7, 2)];
    let (a, b) = model_pairs[rng.random_range(0..2)];
    match kind {
        Bait::LoneStrip => vec![FaceModel {
            code: [7, 5, 2][rng.random_range(0..3)],
            from: Point2::new(0.0, 0.0),
            to: Point2::new(FACE_M, 0.0),
        }],
        Bait::WrongCode => {
            // Any pair but a model marker's ({7,5} or {7,2}, all palindromes).
            let (x, y) = loop {
                let (x, y) = (rng.random_range(0..8u32), rng.random_range(0..8u32));
                let m = |p: u32, q: u32| {
                    (p == 7 && (q == 5 || q == 2)) || (q == 7 && (p == 5 || p == 2))
                };
                if !m(x, y) {
                    break (x, y);
                }
            };
            l_faces(x, y, FACE_M, FACE_M, 90.0, false, 0.0)
        }
        Bait::WrongAngle => {
            let angle = if rng.random_bool(0.5) { 60.0 } else { 120.0 };
            l_faces(a, b, FACE_M, FACE_M, angle, false, 0.0)
        }
        Bait::WrongLength => {
            let len = if rng.random_bool(0.5) { 0.15 } else { 0.30 };
            l_faces(a, b, len, len, 90.0, false, 0.0)
        }
        Bait::CornerGap => l_faces(a, b, FACE_M, FACE_M, 90.0, false, 0.05),
        _ => mirrored_marker(setup, rng),
    }
}

/// Three to eight boxes; a fifth of them 0.21 m square.
fn add_boxes(
    rng: &mut ChaCha8Rng,
    placer: &mut Placer,
    objects: &mut Vec<Object>,
    placed: &mut Vec<Bait>,
) {
    let box_materials = ["wall", "metal", "paper", "black", "shiny", "tape"];
    for _ in 0..rng.random_range(3..=8) {
        // A fifth of the boxes are 0.21 m square: their corners mimic an L of two coded faces.
        let size = if rng.random_bool(0.2) {
            Vector2::new(FACE_M, FACE_M)
        } else {
            Vector2::new(rng.random_range(0.1..0.8), rng.random_range(0.1..0.8))
        };
        let Some(at) = placer.place(rng, size.norm() / 2.0) else {
            continue;
        };
        objects.push(Object::Box {
            centre: Point2::from(at.translation.vector),
            size,
            yaw: yaw_of(&at),
            material: box_materials[rng.random_range(0..box_materials.len())].to_owned(),
        });
        placed.push(Bait::Box);
    }
}

/// Up to two free-standing shiny or taped wall panels.
fn add_shiny_walls(
    rng: &mut ChaCha8Rng,
    placer: &mut Placer,
    objects: &mut Vec<Object>,
    placed: &mut Vec<Bait>,
) {
    for _ in 0..rng.random_range(0..=2) {
        let len = rng.random_range(0.5..3.0);
        let Some(at) = placer.place(rng, len / 2.0) else {
            continue;
        };
        objects.push(Object::Wall {
            points: vec![
                at * Point2::new(-len / 2.0, 0.0),
                at * Point2::new(len / 2.0, 0.0),
            ],
            closed: false,
            material: if rng.random_bool(0.5) {
                "shiny"
            } else {
                "tape"
            }
            .to_owned(),
        });
        placed.push(Bait::ShinyWall);
    }
}

/// Largest speed of a moving scene (m/s): a vehicle creeping up to a station.
pub const MOVING_MAX_M_S: f64 = 0.3;
/// Largest turn rate of a moving scene (deg/s).
pub const MOVING_MAX_DEG_S: f64 = 5.0;

/// The scene of `index` as run: [`bait_scene`], and when `moving` driving forward from the
/// same start pose at up to [`MOVING_MAX_M_S`] and ±[`MOVING_MAX_DEG_S`] (a constant twist
/// drawn from the index, every beam cast at its own instant).
pub fn run_scene_of(setup: &Setup, index: usize, moving: bool) -> Result<BaitScene, StudyError> {
    let mut bs = bait_scene(setup, index)?;
    if let (true, Vehicle::Static(start)) = (moving, &bs.scene.vehicle) {
        let mut rng = ChaCha8Rng::seed_from_u64(mix_seed(SEED ^ 0x0707, index as u64));
        let twist = dock_detect::Twist {
            vx: rng.random_range(0.05..=MOVING_MAX_M_S),
            vy: 0.0,
            wz: rng
                .random_range(-MOVING_MAX_DEG_S..=MOVING_MAX_DEG_S)
                .to_radians(),
        };
        bs.scene.vehicle = Vehicle::Twist {
            start: *start,
            twist,
        };
    }
    Ok(bs)
}

/// Runs scene `index` through the whole pipeline the daemon runs (`dock_api::Pipeline`: the
/// detector, the tape self-calibration, the station track, the filter), fresh per scene; the
/// truth of each scan from the fake scanner (at its last beam when the vehicle moves).
pub fn run_scene(
    setup: &Setup,
    index: usize,
    size: &FpSize,
    moving: bool,
) -> Result<FpResult, StudyError> {
    let bs = run_scene_of(setup, index, moving)?;
    let mut out = FpResult {
        scenes: 1,
        ..FpResult::default()
    };
    for kind in &bs.placed {
        if let Some(k) = Bait::ALL.iter().position(|b| b == kind) {
            out.placed[k] += 1;
        }
    }
    let mut pipeline = dock_api::Pipeline::new(&setup.config)?;
    let scanner = pipeline
        .scanner_names()
        .position(|n| n == "front")
        .ok_or_else(|| StudyError::NoScanner {
            scene: bs.scene.origin.clone(),
            name: "front".into(),
        })?;
    let seed = mix_seed(SEED ^ 0x5eed, index as u64);
    let mut line = dock_api::json::DetectLine::default();
    let listed = out.offences.len();
    for (k, frame) in render(&bs.scene, seed, size.scans_per_scene).enumerate() {
        out.scans += 1;
        out.moving_scans += usize::from(moving);
        let instance = sick_proto::Instance::parse(&frame.instance)
            .map_err(|source| StudyError::Instance { scan: k, source })?;
        let now = frame.datagrams.last().map_or(Duration::ZERO, |d| d.time);
        pipeline.on_instance_into(scanner, &instance, now, &mut line)?;
        out.coded_faces += line.segments.len();
        let tape = pipeline.tape(scanner);
        count_tape(&mut out, &bs, tape.as_ref(), index, k);
        count_line(&mut out, &frame.truth, &line, index, k);
    }
    if moving {
        for o in &mut out.offences[listed..] {
            o.what.push_str(" (moving)");
        }
    }
    Ok(out)
}

/// Counts what the scanner's tape self-calibration holds after scan `k` of scene `index`: any
/// correction in a scene without the station is an offence.
fn count_tape(
    out: &mut FpResult,
    bs: &BaitScene,
    tape: Option<&dock_api::pipeline::TapeStatus>,
    index: usize,
    k: usize,
) {
    let Some(dock_api::pipeline::TapeStatus::SelfCalibrated(report)) = tape else {
        return;
    };
    let o = &report.overall;
    if bs.truth.is_none() {
        out.tape_faces_clutter = out.tape_faces_clutter.max(o.faces);
    }
    if !o.significant() {
        return;
    }
    if bs.truth.is_none() {
        out.tape_applied_clutter += 1;
        offend_tape(out, index, k, o.bias);
    } else {
        out.tape_applied += 1;
        let err = (o.bias - bs.scene.noise.tape_bias).abs();
        out.tape_worst_error = out.tape_worst_error.max(err);
    }
}

fn offend(out: &mut FpResult, scene: usize, scan: usize, what: String) {
    if out.offences.len() < MAX_LISTED {
        out.offences.push(Offence { scene, scan, what });
    }
}

/// Counts the markers and stations of one detect line against its scan's truth.
fn count_line(
    out: &mut FpResult,
    truth: &ScanTruth,
    line: &dock_api::json::DetectLine,
    index: usize,
    k: usize,
) {
    for m in &line.markers {
        let ok = truth.stations.iter().any(|s| {
            s.station == m.station
                && s.markers
                    .iter()
                    .any(|t| t.marker == m.marker && (t.x - m.x).hypot(t.y - m.y) <= IDENTITY_TOL_M)
        });
        if ok {
            out.true_markers += 1;
        } else {
            out.false_markers += 1;
            let what = format!(
                "false marker {}/{} at ({:.3}, {:.3})",
                m.station, m.marker, m.x, m.y
            );
            offend(out, index, k, what);
        }
    }
    if !truth.stations.is_empty() {
        out.station_scans += 1;
    }
    for s in &line.stations {
        let t = truth.stations.iter().find(|t| t.station == s.station);
        let near = |got: &dock_api::json::PoseJson, want: &fake_scanner::truth::PoseJson| {
            (got.x - want.x).hypot(got.y - want.y) <= GROSS_M
                && wrap_angle(got.yaw - want.yaw).abs() <= GROSS_DEG.to_radians()
        };
        if !s.held && !t.is_some_and(|t| near(&s.dock_filtered, &t.dock)) {
            out.false_filtered += 1;
            let (x, y) = (s.dock_filtered.x, s.dock_filtered.y);
            offend(
                out,
                index,
                k,
                format!("false dock_filtered {} at ({x:.3}, {y:.3})", s.station),
            );
        }
        if t.is_some_and(|t| near(&s.pose, &t.pose)) {
            out.station_found += 1;
        } else {
            out.false_stations += 1;
            let p = &s.pose;
            let what = format!(
                "false station {} at ({:.3}, {:.3}, {:.1}°) from markers {:?}",
                s.station,
                p.x,
                p.y,
                p.yaw.to_degrees(),
                s.markers
            );
            offend(out, index, k, what);
        }
    }
}

/// Lists a scan without the station that got a tape correction.
fn offend_tape(out: &mut FpResult, scene: usize, scan: usize, bias: f64) {
    if out.offences.len() < MAX_LISTED {
        out.offences.push(Offence {
            scene,
            scan,
            what: format!("tape correction {:.2} mm without a station", bias * 1e3),
        });
    }
}

/// Runs the whole study on `threads` threads: `size.scenes` scenes standing, then the first
/// `size.moving_scenes` of them again moving.
pub fn run(setup: &Setup, size: &FpSize, threads: usize) -> Result<FpResult, StudyError> {
    let parts = crate::par::map(size.scenes + size.moving_scenes, threads, |i| {
        let moving = i >= size.scenes;
        let k = if moving { i - size.scenes } else { i };
        run_scene(setup, size.first + k, size, moving)
    });
    let mut total = FpResult::default();
    for p in parts {
        total.merge(p?);
    }
    Ok(total)
}

/// The generated part of the document.
pub fn markdown(r: &FpResult, size: &FpSize, seconds: f64, threads: usize) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{} scene runs (from index {}) × {} scans = **{} scans** of 2751 beams (microScan3, \
         σ = {} mm + {} mm/m, tape bias and mixed pixels on), {} of them moving, through the \
         whole pipeline (`dock_api::Pipeline`: detector, tape self-calibration, station track, \
         filter), seed {SEED:#x}, {seconds:.0} s on {threads} threads.\n",
        r.scenes,
        size.first,
        size.scans_per_scene,
        r.scans,
        SIGMA0_M * 1e3,
        SIGMA1_M_PER_M * 1e3,
        r.moving_scans,
    );
    let _ = writeln!(s, "| count | value |");
    let _ = writeln!(s, "|---|---:|");
    let _ = writeln!(s, "| **false markers** | **{}** |", r.false_markers);
    let _ = writeln!(s, "| **false stations** | **{}** |", r.false_stations);
    let _ = writeln!(
        s,
        "| **false `dock_filtered`** (past the daemon's filter) | **{}** |",
        r.false_filtered
    );
    let _ = writeln!(
        s,
        "| coded faces read (bait and real) | {} |",
        r.coded_faces
    );
    let _ = writeln!(
        s,
        "| correct markers (station scenes) | {} |",
        r.true_markers
    );
    let _ = writeln!(
        s,
        "| station found correctly / station scans | {} / {} |",
        r.station_found, r.station_scans
    );
    let _ = writeln!(
        s,
        "| **tape self-calibration: samples held / corrected scans without the station** | **{} / {}** |",
        r.tape_faces_clutter, r.tape_applied_clutter
    );
    let _ = writeln!(
        s,
        "| tape self-calibration: corrected station scans, worst estimate error (true {:.0} mm) | {} scans, {:.2} mm |",
        Noise::default().tape_bias * 1e3,
        r.tape_applied,
        r.tape_worst_error * 1e3
    );
    let _ = writeln!(s, "\nBait placed (objects, over all scenes):\n");
    let _ = writeln!(s, "| bait | placed |");
    let _ = writeln!(s, "|---|---:|");
    for (k, b) in Bait::ALL.iter().enumerate() {
        let _ = writeln!(s, "| {} | {} |", b.name(), r.placed[k]);
    }
    if !r.offences.is_empty() {
        let _ = writeln!(s, "\nFirst offending scans (scene index, scan):\n");
        for o in &r.offences {
            let _ = writeln!(s, "- scene {} scan {}: {}", o.scene, o.scan, o.what);
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrong_angle_and_mirror_bait_have_the_geometry_they_claim() {
        let f = l_faces(7, 5, FACE_M, FACE_M, 120.0, false, 0.0);
        let (da, db) = (f[0].to - f[0].from, f[1].to - f[1].from);
        // Interior angle between the arms at the corner.
        let interior = (-da).angle(&db).to_degrees();
        assert!((interior - 120.0).abs() < 1e-9, "{interior}");
        let m = l_faces(7, 5, FACE_M, FACE_M, 90.0, true, 0.0);
        assert!(m[1].to.y < 0.0, "mirrored arm turns right");
        // The mirror of a model marker is no model marker: the detector must not pair it.
        let setup = Setup::both_legs().expect("scene loads");
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let faces = mirrored_marker(&setup, &mut rng);
        assert_eq!(faces.len(), 2);
        let cross = |f: &FaceModel, g: &FaceModel| (f.to - f.from).perp(&(g.to - g.from));
        let model = &setup.detector.stations()[0].markers;
        let original = model
            .iter()
            .find(|m| {
                m.faces
                    .iter()
                    .map(|f| f.code)
                    .eq(faces.iter().map(|f| f.code))
            })
            .expect("mirrors a model marker");
        assert!(cross(&faces[0], &faces[1]) * cross(&original.faces[0], &original.faces[1]) < 0.0);
        let g = l_faces(7, 5, FACE_M, FACE_M, 90.0, false, 0.05);
        assert!((g[1].from - g[0].to).norm() > 0.049);
        assert!((g[1].to - g[1].from).norm() - FACE_M < 1e-12);
    }
}
