//! The motion study: captures whose vehicle changes its motion (stops dead, moves off at
//! once, ramps, changes its turn rate, jumps between poses), run through the whole pipeline
//! the daemon runs (`dock_api::Pipeline::on_instance`, the scene's configuration as it is,
//! no odometry), and the errors of the station objects against the truth counted by scans
//! since the last change.
//!
//! Every capture is rendered by the fake scanner from a [`fake_scanner::profile::Profile`]:
//! every beam is cast from the vehicle's pose at its own instant and the truth is the
//! vehicle's pose at each scan's last beam, the instant dockd's poses refer to. The sensor
//! model is the scene's (`both-legs.toml` and `clutter-bait.toml`: the default noise, tape
//! bias and mixed pixels); start poses and seeds are drawn from the capture's index.

use std::time::Duration;

use dock_api::Pipeline;
use dock_api::json::{DetectLine, MotionSource, PoseJson, StationJson, TwistJson};
use dock_detect::Twist;
use dock_detect::geometry::{pose, wrap_angle};
use fake_scanner::profile::{Profile, Segment};
use fake_scanner::scene::{Scene, Vehicle};
use fake_scanner::synth::render;
use fake_scanner::truth::ScanTruth;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sick_proto::Instance;

use crate::accuracy::{GROSS_DEG, GROSS_M, IDENTITY_TOL_M};
use crate::{Setup, StudyError, mix_seed};

/// Base seed of the study; profiles and captures derive theirs from it.
pub const SEED: u64 = 0x0d0c_4a11;
/// Scan period of the scenes' microScan3 (s), the unit of the profiles' lengths.
pub const CYCLE_S: f64 = 0.03;

/// What a profile does.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Kind {
    /// Standing at `poses` poses, `per_pose` scans each, jumping from one to the next between
    /// two scans; with `speed` > 0 the vehicle drives forward at up to that speed (and up to
    /// 5°/s) at each pose instead of standing.
    Jumps {
        /// Poses in one capture.
        poses: usize,
        /// Scans at each.
        per_pose: u32,
        /// Largest speed at a pose (m/s); 0: standing.
        speed: f64,
    },
    /// `lead` scans of `before`, then `after` at once (a stop, a start, a new turn rate) or,
    /// with `ramp_s` > 0, ramping linearly from one to the other over `ramp_s` seconds; then
    /// `tail` scans of `after`.
    Change {
        /// The twist before the change.
        before: Twist,
        /// The twist after it.
        after: Twist,
        /// Length of the ramp (s); 0: at once.
        ramp_s: f64,
        /// Scans before the change.
        lead: u32,
        /// Scans of `after` (after the ramp, if any).
        tail: u32,
    },
    /// One twist for `scans` scans (zero: standing).
    Steady {
        /// The twist.
        twist: Twist,
        /// Scans per capture.
        scans: u32,
    },
}

/// One profile of the study.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotionProfile {
    /// Name in tables.
    pub name: &'static str,
    /// The motion.
    pub kind: Kind,
    /// The clutter-and-bait scene (`clutter-bait.toml`) instead of `both-legs.toml`.
    pub bait: bool,
    /// Tape range bias (m) instead of the scene's (the default noise's 3 mm).
    pub tape_bias: Option<f64>,
    /// Independent captures (seeds and start poses).
    pub captures: usize,
    /// Index of the first capture: captures are drawn from their index, so another range is
    /// an independent sample (the study uses 0, the tests others).
    pub first_capture: usize,
}

/// A twist from m/s and °/s.
pub fn twist(vx: f64, wz_deg: f64) -> Twist {
    Twist {
        vx,
        vy: 0.0,
        wz: wz_deg.to_radians(),
    }
}

fn change(name: &'static str, before: Twist, after: Twist, ramp_s: f64) -> MotionProfile {
    MotionProfile {
        name,
        kind: Kind::Change {
            before,
            after,
            ramp_s,
            lead: 30,
            tail: 30,
        },
        bait: false,
        tape_bias: None,
        captures: 1,
        first_capture: 0,
    }
}

fn steady(name: &'static str, t: Twist) -> MotionProfile {
    MotionProfile {
        name,
        kind: Kind::Steady {
            twist: t,
            scans: 60,
        },
        bait: false,
        tape_bias: None,
        captures: 1,
        first_capture: 0,
    }
}

fn jumps(name: &'static str, poses: usize, per_pose: u32, speed: f64) -> MotionProfile {
    MotionProfile {
        name,
        kind: Kind::Jumps {
            poses,
            per_pose,
            speed,
        },
        bait: false,
        tape_bias: None,
        captures: 1,
        first_capture: 0,
    }
}

/// The study's profiles, one capture each (the study and the tests set `captures`).
pub fn profiles() -> Vec<MotionProfile> {
    let z = twist(0.0, 0.0);
    let mut v = vec![
        jumps("jumps, standing (40 poses × 5 scans)", 40, 5, 0.0),
        jumps("jumps, moving ≤ 0.3 m/s (40 poses × 5 scans)", 40, 5, 0.3),
        MotionProfile {
            bait: true,
            ..jumps(
                "jumps, standing, clutter and bait (40 poses × 5 scans)",
                40,
                5,
                0.0,
            )
        },
        change("stop dead from 0.3 m/s", twist(0.3, 0.0), z, 0.0),
        change("stop dead from 0.5 m/s", twist(0.5, 0.0), z, 0.0),
        change(
            "stop dead from 0.3 m/s turning 6°/s",
            twist(0.3, 6.0),
            z,
            0.0,
        ),
        change("move off at once at 0.3 m/s", z, twist(0.3, 0.0), 0.0),
        change("move off at once at 0.5 m/s", z, twist(0.5, 0.0), 0.0),
        change("accelerate 0 → 0.5 m/s in 1 s", z, twist(0.5, 0.0), 1.0),
        change("decelerate 0.5 → 0 m/s in 1 s", twist(0.5, 0.0), z, 1.0),
        change(
            "turn rate 0 → 10°/s at once, 0.25 m/s",
            twist(0.25, 0.0),
            twist(0.25, 10.0),
            0.0,
        ),
        steady("steady 0.5 m/s", twist(0.5, 0.0)),
        steady("steady 0.25 m/s, 5°/s", twist(0.25, 5.0)),
        steady("steady 0.1 m/s, 2°/s", twist(0.1, 2.0)),
        MotionProfile {
            kind: Kind::Steady {
                twist: z,
                scans: 100,
            },
            ..steady("standing", z)
        },
    ];
    v.push(MotionProfile {
        tape_bias: Some(0.008),
        ..jumps("tape 8 mm long, jumps (10 poses × 30 scans)", 10, 30, 0.0)
    });
    v
}

/// The profile named `name` and its index in [`profiles`] (which seeds it).
pub fn profile(name: &str) -> Option<(usize, MotionProfile)> {
    profiles()
        .into_iter()
        .enumerate()
        .find(|(_, p)| p.name == name)
}

/// A start pose of base_link (world, the station at the origin facing −y) from which the
/// front scanner sees both legs from `range` metres, off-centre by up to 0.1 m and turned by
/// up to ±3° from facing the station.
fn start_pose(rng: &mut ChaCha8Rng, range: f64, mount_x: f64) -> dock_detect::Pose {
    let x = rng.random_range(-0.1..=0.1);
    let yaw = 90f64.to_radians() + rng.random_range(-3f64..=3.0).to_radians();
    // base_link's x axis points along `yaw`; the scanner sits `mount_x` ahead of it.
    let (s, c) = yaw.sin_cos();
    let scanner = nalgebra::Vector2::new(x, -range);
    pose(scanner.x - c * mount_x, scanner.y - s * mount_x, yaw)
}

/// A pose for a jump: the front scanner 1.2–2.2 m from the station, up to 25° off its
/// normal, turned up to ±8° from facing it.
fn jump_pose(rng: &mut ChaCha8Rng, mount_x: f64) -> dock_detect::Pose {
    let range = rng.random_range(1.2..=2.2);
    let phi: f64 = rng.random_range(-25f64..=25.0).to_radians();
    let at = nalgebra::Vector2::new(phi.sin() * range, -phi.cos() * range);
    let yaw = (-at.y).atan2(-at.x) + rng.random_range(-8f64..=8.0).to_radians();
    let (s, c) = yaw.sin_cos();
    pose(at.x - c * mount_x, at.y - s * mount_x, yaw)
}

fn segment(scans: u32, twist: Twist, ramp: bool, jump: Option<dock_detect::Pose>) -> Segment {
    Segment {
        duration: Duration::from_secs_f64(CYCLE_S) * scans,
        twist,
        ramp,
        jump,
    }
}

/// The vehicle of one capture of `p` (start poses from `rng`), and its number of scans.
fn vehicle(p: &MotionProfile, mount_x: f64, rng: &mut ChaCha8Rng) -> (Vehicle, usize) {
    match p.kind {
        Kind::Jumps {
            poses,
            per_pose,
            speed,
        } => {
            let segs: Vec<Segment> = (0..poses)
                .map(|_| {
                    let t = if speed > 0.0 {
                        twist(rng.random_range(0.0..=speed), rng.random_range(-5.0..=5.0))
                    } else {
                        twist(0.0, 0.0)
                    };
                    segment(per_pose, t, false, Some(jump_pose(rng, mount_x)))
                })
                .collect();
            let first = segs[0].jump.unwrap_or_else(dock_detect::Pose::identity);
            let n = poses * per_pose as usize;
            (Vehicle::Profile(Profile::new(first, segs)), n)
        }
        Kind::Change {
            before,
            after,
            ramp_s,
            lead,
            tail,
        } => {
            let start = start_pose(rng, 2.3, mount_x);
            let mut segs = vec![segment(lead, before, false, None)];
            let mut scans = (lead + tail) as usize;
            if ramp_s > 0.0 {
                segs.push(Segment {
                    duration: Duration::from_secs_f64(ramp_s),
                    twist: after,
                    ramp: true,
                    jump: None,
                });
                scans += (ramp_s / CYCLE_S).ceil() as usize;
            }
            segs.push(segment(tail, after, false, None));
            (Vehicle::Profile(Profile::new(start, segs)), scans)
        }
        Kind::Steady { twist: t, scans } => {
            let start = start_pose(rng, if t.vx > 0.0 { 2.3 } else { 1.6 }, mount_x);
            let segs = vec![segment(scans, t, false, None)];
            (Vehicle::Profile(Profile::new(start, segs)), scans as usize)
        }
    }
}

/// The scene of capture `capture` of profile `index` (`p`), its seed and scan count.
pub fn capture_scene(
    setup: &Setup,
    p: &MotionProfile,
    index: usize,
    capture: usize,
) -> Result<(Scene, u64, usize), StudyError> {
    let mut scene = setup.scene.clone();
    let mount_x = setup.mount("front")?.pose.translation.x;
    let mut rng = ChaCha8Rng::seed_from_u64(mix_seed(SEED ^ index as u64, capture as u64));
    let (v, scans) = vehicle(p, mount_x, &mut rng);
    scene.vehicle = v;
    if let Some(b) = p.tape_bias {
        scene.noise.tape_bias = b;
    }
    let seed = mix_seed(SEED.wrapping_add(index as u64), 1000 + capture as u64);
    Ok((scene, seed, scans))
}

/// Errors of one station object against the truth, in base_link: x, y (m), yaw (rad).
pub type Error3 = [f64; 3];

fn error(got: &PoseJson, want: &fake_scanner::truth::PoseJson) -> Error3 {
    [
        got.x - want.x,
        got.y - want.y,
        wrap_angle(got.yaw - want.yaw),
    ]
}

/// What one scan of a capture showed.
#[derive(Clone, Debug, PartialEq)]
pub struct ScanRecord {
    /// Capture index.
    pub capture: usize,
    /// The profile's segment at the scan's last beam.
    pub segment: usize,
    /// Scans since the last change: 1 for the first scan whose last beam is at or after it.
    pub since: usize,
    /// The placed station's object, when the line holds it: errors of `pose`, `dock`,
    /// `dock_filtered`.
    pub station: Option<StationErrors>,
    /// Marker observations not within `IDENTITY_TOL_M` of the marker they claim to be.
    pub wrong_markers: usize,
    /// Station objects of stations not placed, or off the truth by more than `GROSS_M` /
    /// `GROSS_DEG`.
    pub false_stations: usize,
    /// The true twist at the scan's last beam.
    pub true_twist: Twist,
}

/// One station object's errors and what it said about the motion.
#[derive(Clone, Debug, PartialEq)]
pub struct StationErrors {
    /// The station pose's error.
    pub pose: Error3,
    /// The raw docking pose's error.
    pub dock: Error3,
    /// `dock_filtered`'s error.
    pub filtered: Error3,
    /// Where the twist came from.
    pub motion: MotionSource,
    /// The twist the scan was compensated with.
    pub twist: TwistJson,
    /// `held`.
    pub held: bool,
}

impl StationErrors {
    /// The station says the vehicle moves: a motion source other than none with a twist that
    /// is not zero.
    pub fn reports_moving(&self) -> bool {
        self.motion != MotionSource::None
            && (self.twist.vx != 0.0 || self.twist.vy != 0.0 || self.twist.wz != 0.0)
    }
}

/// Compares one line with its scan's truth.
fn record(truth: &ScanTruth, line: &DetectLine, capture: usize, since: usize) -> ScanRecord {
    let wrong_markers = line
        .markers
        .iter()
        .filter(|m| {
            !truth.stations.iter().any(|s| {
                s.station == m.station
                    && s.markers.iter().any(|t| {
                        t.marker == m.marker && (t.x - m.x).hypot(t.y - m.y) <= IDENTITY_TOL_M
                    })
            })
        })
        .count();
    let mut false_stations = 0;
    let mut station = None;
    for s in &line.stations {
        let Some(t) = truth.stations.iter().find(|t| t.station == s.station) else {
            false_stations += 1;
            continue;
        };
        let e = error(&s.pose, &t.pose);
        if e[0].hypot(e[1]) > GROSS_M || e[2].abs() > GROSS_DEG.to_radians() {
            false_stations += 1;
        }
        station = Some(errors(s, t));
    }
    let m = truth.motion;
    ScanRecord {
        capture,
        segment: m.map_or(0, |m| m.segment),
        since,
        station,
        wrong_markers,
        false_stations,
        true_twist: Twist {
            vx: m.map_or(0.0, |m| m.vx),
            vy: m.map_or(0.0, |m| m.vy),
            wz: m.map_or(0.0, |m| m.wz),
        },
    }
}

fn errors(s: &StationJson, t: &fake_scanner::truth::StationTruth) -> StationErrors {
    StationErrors {
        pose: error(&s.pose, &t.pose),
        dock: error(&s.dock, &t.dock),
        filtered: error(&s.dock_filtered, &t.dock),
        motion: s.motion,
        twist: s.twist,
        held: s.held,
    }
}

/// Runs capture `capture` of profile `index` (`p`) through a fresh pipeline built from the
/// setup's configuration; one record per scan.
pub fn run_capture(
    setup: &Setup,
    p: &MotionProfile,
    index: usize,
    capture: usize,
) -> Result<Vec<ScanRecord>, StudyError> {
    let (scene, seed, scans) = capture_scene(setup, p, index, capture)?;
    let mut pipeline = Pipeline::new(&setup.config)?;
    let names: Vec<String> = pipeline.scanner_names().map(str::to_owned).collect();
    let mut line = DetectLine::default();
    let mut out = Vec::with_capacity(scans);
    let (mut since, mut segment) = (0, None);
    for (k, frame) in render(&scene, seed, scans).enumerate() {
        let instance = Instance::parse(&frame.instance)
            .map_err(|source| StudyError::Instance { scan: k, source })?;
        let si = names
            .iter()
            .position(|n| *n == frame.truth.scanner)
            .ok_or_else(|| StudyError::NoScanner {
                scene: scene.origin.clone(),
                name: frame.truth.scanner.clone(),
            })?;
        // Received when its last datagram arrives, on the capture's clock.
        let now = frame.datagrams.last().map_or(Duration::ZERO, |d| d.time);
        pipeline.on_instance_into(si, &instance, now, &mut line)?;
        let seg = frame.truth.motion.map(|m| m.segment);
        if seg != segment {
            (since, segment) = (0, seg);
        }
        since += 1;
        out.push(record(&frame.truth, &line, capture, since));
    }
    Ok(out)
}

/// The setups the profiles use: `both-legs.toml` and `clutter-bait.toml`.
#[derive(Debug, Clone)]
pub struct Setups {
    /// Both legs of AS1 in an empty cell.
    pub plain: Setup,
    /// AS1 among clutter and bait.
    pub bait: Setup,
}

impl Setups {
    /// Loads both scenes.
    pub fn load() -> Result<Setups, StudyError> {
        Ok(Setups {
            plain: Setup::both_legs()?,
            bait: Setup::load(&crate::scenes_dir().join("clutter-bait.toml"))?,
        })
    }

    /// The setup of `p`.
    pub fn of(&self, p: &MotionProfile) -> &Setup {
        if p.bait { &self.bait } else { &self.plain }
    }
}

/// Runs every capture of profile `index` (`p`) on `threads` threads; records in capture order.
pub fn run_profile(
    setups: &Setups,
    p: &MotionProfile,
    index: usize,
    threads: usize,
) -> Result<Vec<ScanRecord>, StudyError> {
    let setup = setups.of(p);
    let parts = crate::par::map(p.captures, threads, |c| {
        run_capture(setup, p, index, p.first_capture + c)
    });
    let mut out = Vec::new();
    for part in parts {
        out.extend(part?);
    }
    Ok(out)
}

/// Scans at a pose after which the tape self-calibration is judged (its bias must hold from
/// the next scan on).
pub const TAPE_SETTLE_SCANS: usize = 20;

/// Bias, spread and worst error of one kind of pose over a set of scans.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ErrorStats {
    /// Scans with the pose.
    pub n: usize,
    /// Mean error (m, m, rad).
    pub bias: Error3,
    /// Standard deviation of the error, pooled within captures (m, m, rad; 0 without two
    /// scans of one capture).
    pub sigma: Error3,
    /// Largest position error (m).
    pub worst_m: f64,
    /// Largest |yaw error| (rad).
    pub worst_rad: f64,
}

impl ErrorStats {
    /// Over `errors`, each with its capture: the spread is pooled within captures (each about
    /// its own mean, as the accuracy study pools within runs), so that the beam pattern's bias,
    /// which differs from one start pose to the next, does not count as spread.
    pub fn of<'a>(errors: impl Iterator<Item = (usize, &'a Error3)>) -> ErrorStats {
        use crate::stats::{Pooled, Running};
        let mut pooled = [Pooled::default(); 3];
        let mut group = [Running::default(); 3];
        let mut current = None;
        let mut out = ErrorStats::default();
        for (capture, e) in errors {
            if current.is_some_and(|c| c != capture) {
                for (p, g) in pooled.iter_mut().zip(&group) {
                    p.add_group(g);
                }
                group = [Running::default(); 3];
            }
            current = Some(capture);
            for a in 0..3 {
                group[a].push(e[a]);
                pooled[a].push_value(e[a]);
            }
            out.worst_m = out.worst_m.max(e[0].hypot(e[1]));
            out.worst_rad = out.worst_rad.max(e[2].abs());
        }
        for (p, g) in pooled.iter_mut().zip(&group) {
            p.add_group(g);
        }
        out.n = pooled[0].count() as usize;
        for (a, p) in pooled.iter().enumerate() {
            out.bias[a] = p.mean().unwrap_or(0.0);
            out.sigma[a] = p.sigma().unwrap_or(0.0);
        }
        out
    }
}

/// What a set of scans showed.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Summary {
    /// Scans.
    pub scans: usize,
    /// The station pose.
    pub pose: ErrorStats,
    /// The raw docking pose.
    pub dock: ErrorStats,
    /// `dock_filtered`.
    pub filtered: ErrorStats,
    /// Scans whose station object said the vehicle moves.
    pub moving: usize,
    /// Largest speed a station object reported (m/s).
    pub max_speed: f64,
    /// Largest |turn rate| a station object reported (rad/s).
    pub max_turn: f64,
    /// Wrong markers.
    pub wrong_markers: usize,
    /// False stations.
    pub false_stations: usize,
}

impl Summary {
    /// Over `records`.
    pub fn of<'a>(records: impl Iterator<Item = &'a ScanRecord> + Clone) -> Summary {
        let st = || records.clone().filter_map(|r| r.station.as_ref());
        let by = || {
            records
                .clone()
                .filter_map(|r| Some((r.capture, r.station.as_ref()?)))
        };
        Summary {
            scans: records.clone().count(),
            pose: ErrorStats::of(by().map(|(c, s)| (c, &s.pose))),
            dock: ErrorStats::of(by().map(|(c, s)| (c, &s.dock))),
            filtered: ErrorStats::of(by().map(|(c, s)| (c, &s.filtered))),
            moving: st().filter(|s| s.reports_moving()).count(),
            max_speed: st()
                .map(|s| s.twist.vx.hypot(s.twist.vy))
                .fold(0.0, f64::max),
            max_turn: st().map(|s| s.twist.wz.abs()).fold(0.0, f64::max),
            wrong_markers: records.clone().map(|r| r.wrong_markers).sum(),
            false_stations: records.map(|r| r.false_stations).sum(),
        }
    }
}

/// The rows of a profile's table: scans since the change 1 to 10 one by one, then 11–20 and
/// the rest.
pub const BUCKETS: [(usize, usize); 12] = [
    (1, 1),
    (2, 2),
    (3, 3),
    (4, 4),
    (5, 5),
    (6, 6),
    (7, 7),
    (8, 8),
    (9, 9),
    (10, 10),
    (11, 20),
    (21, usize::MAX),
];

/// The phase of a profile a segment belongs to, for the table: before or after the change
/// (during and after a ramp), or all of it (jumps: every pose's scans; steady).
pub fn phase(kind: &Kind, segment: usize) -> &'static str {
    match (kind, segment) {
        (Kind::Change { .. }, 0) => "before",
        (Kind::Change { ramp_s, .. }, 1) if *ramp_s > 0.0 => "ramp",
        (Kind::Change { ramp_s, .. }, _) if *ramp_s > 0.0 => "after the ramp",
        (Kind::Change { .. }, _) => "after",
        (Kind::Jumps { .. }, _) => "at each pose",
        (Kind::Steady { .. }, _) => "all",
    }
}

fn mm2(v: [f64; 3]) -> String {
    format!("{:+.2} / {:+.2}", v[0] * 1e3, v[1] * 1e3)
}

fn sd2(v: [f64; 3]) -> String {
    format!("{:.2} / {:.2}", v[0] * 1e3, v[1] * 1e3)
}

/// One profile's table (markdown).
pub fn profile_markdown(p: &MotionProfile, records: &[ScanRecord]) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let all = Summary::of(records.iter());
    let _ = writeln!(
        s,
        "#### {}\n\n{} captures, {} scans; wrong markers {}, false stations {}, scans reported \
         moving {}, fastest twist reported {:.2} m/s, {:.1}°/s.\n",
        p.name,
        p.captures,
        all.scans,
        all.wrong_markers,
        all.false_stations,
        all.moving,
        all.max_speed,
        all.max_turn.to_degrees()
    );
    if let Kind::Jumps { per_pose, .. } = p.kind
        && per_pose > TAPE_SETTLE_SCANS as u32
    {
        let late = Summary::of(records.iter().filter(|r| r.since > TAPE_SETTLE_SCANS));
        let _ = writeln!(
            s,
            "Station pose bias from scan {} at each pose on: x {:+.3} mm, y {:+.3} mm, \
             yaw {:+.4}° (σ {:.2} / {:.2} mm, {} scans).\n",
            TAPE_SETTLE_SCANS + 1,
            late.pose.bias[0] * 1e3,
            late.pose.bias[1] * 1e3,
            late.pose.bias[2].to_degrees(),
            late.pose.sigma[0] * 1e3,
            late.pose.sigma[1] * 1e3,
            late.pose.n
        );
    }
    let _ = writeln!(
        s,
        "| phase | scans since | n | `dock` bias x / y mm | yaw ° | σ x / y mm | worst mm | \
         `dock_filtered` bias x / y mm | yaw ° | σ x / y mm | worst mm | moving |"
    );
    let _ = writeln!(
        s,
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
    );
    let mut phases: Vec<&str> = Vec::new();
    for r in records {
        let ph = phase(&p.kind, r.segment);
        if !phases.contains(&ph) {
            phases.push(ph);
        }
    }
    for ph in phases {
        for (lo, hi) in BUCKETS {
            let rows = records
                .iter()
                .filter(|r| phase(&p.kind, r.segment) == ph && (lo..=hi).contains(&r.since));
            let m = Summary::of(rows);
            if m.scans == 0 {
                continue;
            }
            let label = match (lo, hi) {
                (a, b) if a == b => a.to_string(),
                (a, usize::MAX) => format!("≥ {a}"),
                (a, b) => format!("{a}–{b}"),
            };
            let (d, f) = (&m.dock, &m.filtered);
            let _ = writeln!(
                s,
                "| {ph} | {label} | {} | {} | {:+.3} | {} | {:.2} | {} | {:+.3} | {} | {:.2} | {} |",
                d.n,
                mm2(d.bias),
                d.bias[2].to_degrees(),
                sd2(d.sigma),
                d.worst_m * 1e3,
                mm2(f.bias),
                f.bias[2].to_degrees(),
                sd2(f.sigma),
                f.worst_m * 1e3,
                m.moving,
            );
        }
    }
    s
}

/// Captures per profile of the documented study: 50 of each 5-scan jump profile (10 000
/// scans, the count the jumps must hold in), 10 of every other profile.
pub fn full_captures(p: &MotionProfile) -> usize {
    match p.kind {
        Kind::Jumps { per_pose: 5, .. } => 50,
        _ => 10,
    }
}

/// Runs every profile of [`profiles`] with `captures(p)` captures on `threads` threads.
pub fn run_all(
    setups: &Setups,
    captures: &dyn Fn(&MotionProfile) -> usize,
    threads: usize,
) -> Result<Vec<(MotionProfile, Vec<ScanRecord>)>, StudyError> {
    let mut out = Vec::new();
    for (i, mut p) in profiles().into_iter().enumerate() {
        p.captures = captures(&p);
        let records = run_profile(setups, &p, i, threads)?;
        out.push((p, records));
    }
    Ok(out)
}

/// The generated part of the document: how the tables were made, then one per profile.
pub fn markdown(
    results: &[(MotionProfile, Vec<ScanRecord>)],
    seconds: f64,
    threads: usize,
) -> String {
    use std::fmt::Write;
    let scans: usize = results.iter().map(|(_, r)| r.len()).sum();
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{} profiles, {scans} scans (microScan3, the scenes' default noise: σ = 2.5 mm + \
         0.5 mm/m, tape 3 mm long, mixed pixels), seed {SEED:#x}, {seconds:.0} s on {threads} \
         threads. Each capture runs through a fresh `dock_api::Pipeline` built from \
         `fixtures/scenes/as1.dockd.toml` as it is (no odometry). Errors are the station \
         objects' `dock` and `dock_filtered` minus the truth at the scan's last beam, in \
         base_link; \"scans since\" counts from the first scan whose last beam is at or after \
         the change (1 = that scan); `moving` counts station objects whose motion is not \
         `none` with a twist that is not zero; σ is pooled within captures (each about its own \
         mean), bias is the mean over all. Changes come after 30 scans (0.9 s) of the \
         motion before; ramps last 1 s; steady captures last 60 scans (standing 100) from a \
         start 2.3 m (standing 1.6 m) from the station; jump poses are 1.2–2.2 m from it, up to \
         25° off its normal.\n",
        results.len()
    );
    for (p, records) in results {
        s.push_str(&profile_markdown(p, records));
        s.push('\n');
    }
    s
}
