//! Rendering a scene: ray-cast every beam of every scan, apply the sensor model, encode with
//! `sick_proto`, fragment into datagrams, and compute the ground truth.
//!
//! Two timings. Static and path scenes (every committed fixture before moving ones existed):
//! the vehicle stands still during one scan (its pose at the scan's start), the device
//! timestamp is the end of the sweep and the datagrams leave [`SEND_DELAY`] after it. Twist
//! scenes (`Vehicle::Twist`), as a real scanner on a moving vehicle: the data header's time is
//! the first beam (the scan's start), beam i is cast from the vehicle's pose at
//! `start + interbeam × i`, the datagrams leave [`SEND_DELAY`] after the sweep ends, and the
//! truth is the vehicle's pose at the scan's reference instant, its last beam
//! (`ScanTruth::reference_s`), the instant dockd's poses refer to (`pose_offset_s`).

use std::time::Duration;

use dock_detect::Pose;
use nalgebra::{Point2, Vector2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use sick_proto::encode::{Layout, OwnedInstance, fragment};
use sick_proto::wire::data_header::DataHeader;
use sick_proto::wire::derived::DerivedValues;
use sick_proto::wire::measurement::{BeamRecord, BeamStatus};
use sick_proto::wire::system_state::GeneralSystemState;

use crate::Datagram;
use crate::device::Device;
use crate::scene::{Scene, SceneScanner, Vehicle, Waypoint};
use crate::truth::{Correction, FaceTruth, MarkerTruth, PoseJson, ScanTruth, StationTruth};
use crate::world::{FaceTag, World};

/// Largest fragment payload after the 24-byte datagram header, as on real devices
/// (sick-protocol.md §1): sick-proto's.
pub use sick_proto::wire::datagram::MAX_FRAGMENT_PAYLOAD;
/// Delay from the end of the sweep to the first datagram of the scan.
pub const SEND_DELAY: Duration = Duration::from_micros(200);
/// Time between two datagrams of one scan (a 1460-byte datagram at 100 Mbit/s takes 117 µs).
pub const DATAGRAM_GAP: Duration = Duration::from_micros(120);
/// A rotation of this many radians takes as long as driving one metre on a path.
pub const YAW_PER_METRE: f64 = 2.0;

/// One rendered scan of one scanner.
#[derive(Clone, Debug)]
pub struct Frame {
    /// Index into `Scene::scanners`.
    pub scanner: usize,
    /// The beams as encoded.
    pub beams: Vec<BeamRecord>,
    /// The encoded instance, before fragmentation.
    pub instance: Vec<u8>,
    /// The datagrams that carry it, in send order.
    pub datagrams: Vec<Datagram>,
    /// What the scan shows.
    pub truth: ScanTruth,
}

/// Per-scanner counters and noise source.
#[derive(Debug)]
struct ScannerState {
    rng: ChaCha8Rng,
    identification: u32,
    sequence: u32,
    scan_number: u32,
}

/// Iterator over the frames of a scene, in time order (scan by scan, scanners by phase).
#[derive(Debug)]
pub struct Render<'a> {
    scene: &'a Scene,
    world: World,
    states: Vec<ScannerState>,
    order: Vec<usize>,
    scans: usize,
    k: usize,
    j: usize,
}

/// Renders `scans` scans per scanner with noise from `seed`; the same inputs give the same
/// bytes on every machine (ChaCha8, no floating-point reductions that depend on threads).
pub fn render(scene: &Scene, seed: u64, scans: usize) -> Render<'_> {
    let states = scene
        .scanners
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            // One stream per scanner, so adding a scanner leaves the others' noise alone.
            rng.set_stream(i as u64);
            ScannerState {
                rng,
                identification: s.first_identification,
                sequence: s.first_sequence,
                scan_number: s.first_scan_number,
            }
        })
        .collect();
    let mut order: Vec<usize> = (0..scene.scanners.len()).collect();
    order.sort_by_key(|&i| scene.scanners[i].phase);
    Render {
        scene,
        world: World::build(scene),
        states,
        order,
        scans,
        k: 0,
        j: 0,
    }
}

impl Iterator for Render<'_> {
    type Item = Frame;

    fn next(&mut self) -> Option<Frame> {
        if self.k >= self.scans {
            return None;
        }
        let si = self.order[self.j];
        let k = self.k;
        self.j += 1;
        if self.j == self.order.len() {
            self.j = 0;
            self.k += 1;
        }
        Some(render_scan(
            self.scene,
            &self.world,
            si,
            &mut self.states[si],
            k,
        ))
    }
}

/// Start of scan `k` of `scanner`, measured from the scene's start.
pub fn scan_start(scanner: &SceneScanner, k: usize) -> Duration {
    scanner.phase + scanner.device.cycle() * k as u32
}

/// The vehicle's pose (base_link in the world) at time `t` after the start.
pub fn vehicle_pose(vehicle: &Vehicle, t: Duration) -> Pose {
    match vehicle {
        Vehicle::Static(p) => *p,
        Vehicle::Path(wps) => path_pose(wps, t.as_secs_f64()),
        Vehicle::Twist { start, twist } => start * twist.integrate(t.as_secs_f64()),
    }
}

fn path_pose(wps: &[Waypoint], mut t: f64) -> Pose {
    for w in wps.windows(2) {
        let (a, b) = (&w[0].pose, &w[1].pose);
        let dist = (b.translation.vector - a.translation.vector).norm();
        let dyaw = crate::truth::wrap(b.rotation.angle() - a.rotation.angle());
        let dur = dist.max(dyaw.abs() / YAW_PER_METRE) / w[0].speed;
        if t < dur {
            let f = t / dur;
            let p = a.translation.vector.lerp(&b.translation.vector, f);
            return Pose::new(p, a.rotation.angle() + f * dyaw);
        }
        t -= dur;
    }
    wps.last().map_or_else(Pose::identity, |w| w.pose)
}

/// What one ray saw, before noise.
#[derive(Clone, Copy, Debug)]
struct Echo {
    range: f64,
    /// Return strength, fraction of full scale, before noise.
    strength: f64,
    /// Tape range bias applies.
    biased: bool,
    /// Angle between the ray and the surface normal (rad).
    incidence: f64,
    tag: Option<FaceTag>,
}

fn trace(
    scene: &Scene,
    world: &World,
    origin: Point2<f64>,
    angle: f64,
    range_max: f64,
) -> Option<Echo> {
    let dir = Vector2::new(angle.cos(), angle.sin());
    let hit = world.cast(origin, dir, range_max)?;
    let refl = &scene.reflectivity;
    if hit.incidence > refl.max_incidence {
        return None;
    }
    let panel = &world.panels[hit.panel];
    let mat = &world.materials[panel.material];
    let falloff = 1.0 / (1.0 + (hit.range / refl.range_half).powi(2));
    let strength = mat.response(hit.incidence) * falloff * refl.scale;
    if strength < refl.min_echo {
        return None;
    }
    Some(Echo {
        range: hit.range,
        strength,
        biased: mat.biased,
        incidence: hit.incidence,
        tag: panel.tag,
    })
}

/// When a scan happens: the device stamp, the first datagram, the vehicle pose of each beam
/// and of the truth (see the module doc for the two timings).
struct ScanTiming {
    /// Device timestamp (Unix time).
    created: Duration,
    /// When the first datagram leaves (Unix time).
    first_send: Duration,
    /// The instant of the truth, from the scene's start (`None`: the scan's start, old timing).
    reference: Option<Duration>,
    /// Beam 0's instant from the scene's start, and the interbeam period, when the vehicle
    /// moves during the sweep.
    per_beam: Option<(Duration, Duration)>,
}

fn scan_timing(scene: &Scene, sc: &SceneScanner, t_scan: Duration) -> ScanTiming {
    let dev = &sc.device;
    if matches!(scene.vehicle, Vehicle::Twist { .. }) {
        let interbeam = Duration::from_micros(u64::from(dev.interbeam_us));
        let created = scene.start_unix + t_scan;
        ScanTiming {
            created,
            first_send: created + dev.sweep() + SEND_DELAY,
            reference: Some(t_scan + interbeam * u32::from(dev.beams.saturating_sub(1))),
            per_beam: Some((t_scan, interbeam)),
        }
    } else {
        // The instance is created when the sweep ends; that is the device's timestamp.
        let created = scene.start_unix + t_scan + dev.sweep();
        ScanTiming {
            created,
            first_send: created + SEND_DELAY,
            reference: None,
            per_beam: None,
        }
    }
}

fn render_scan(scene: &Scene, world: &World, si: usize, st: &mut ScannerState, k: usize) -> Frame {
    let sc = &scene.scanners[si];
    let t_scan = scan_start(sc, k);
    let timing = scan_timing(scene, sc, t_scan);
    let vehicle = vehicle_pose(&scene.vehicle, timing.reference.unwrap_or(t_scan));
    let at_start = vehicle_pose(&scene.vehicle, t_scan);
    let mut face_hits = no_face_hits(scene);
    let scanner_pose = |i: usize| match timing.per_beam {
        Some((t0, gap)) => {
            vehicle_pose(
                &scene.vehicle,
                t0 + gap * u32::try_from(i).unwrap_or(u32::MAX),
            ) * sc.mount.pose
        }
        None => at_start * sc.mount.pose,
    };
    let tape = |t: FaceTag| scene.health.tape_factor(t.station, t.marker, k);
    let mut beams = sweep(
        scene,
        world,
        sc,
        &scanner_pose,
        &mut st.rng,
        &mut face_hits,
        &tape,
    );
    if scene.health.flags_beams() {
        for (i, b) in beams.iter_mut().enumerate() {
            b.status.0 |= scene.health.beam_flags(si, k, i);
        }
    }
    let system_state = scene.health.general_system_state.then(|| {
        let (state_flags, error_flags) = scene.health.flags(si, k);
        GeneralSystemState {
            state_flags,
            error_flags,
            monitoring_cases: [1, 0, 0, 0],
            ..GeneralSystemState::default()
        }
    });

    let created = timing.created;
    let bytes = encode_scan(sc, st, created, beams.clone(), system_state);
    let datagrams = send_datagrams(sc, st.identification, &bytes, timing.first_send);
    let truth = ScanTruth {
        scanner: sc.name.clone(),
        scan_number: st.scan_number,
        sequence: st.sequence,
        identification: st.identification,
        time_s: t_scan.as_secs_f64(),
        timestamp: rfc3339_ms(created),
        reference_s: timing.reference.map(|r| r.as_secs_f64()),
        vehicle: PoseJson::from(&vehicle),
        stations: station_truths(scene, &vehicle, &face_hits),
    };
    st.identification = st.identification.wrapping_add(1);
    st.sequence = st.sequence.wrapping_add(1);
    st.scan_number = st.scan_number.wrapping_add(1);
    Frame {
        scanner: si,
        beams,
        instance: bytes,
        datagrams,
        truth,
    }
}

/// Beams hitting each face, per station and marker: all zero.
fn no_face_hits(scene: &Scene) -> Vec<Vec<Vec<u32>>> {
    scene
        .stations
        .iter()
        .map(|s| {
            s.model
                .markers
                .iter()
                .map(|m| vec![0; m.faces.len()])
                .collect()
        })
        .collect()
}

/// The random values one beam draws, in draw order.
struct BeamDraws {
    u_mixed: f64,
    w_mixed: f64,
    u_drop: f64,
    n_range: f64,
    n_refl: f64,
}

impl BeamDraws {
    /// Always draws the same number of random values per beam, so that one beam's fate does
    /// not shift the noise of all later beams (keeps fixtures stable under tuning).
    fn sample(rng: &mut ChaCha8Rng) -> BeamDraws {
        let u_mixed: f64 = rng.random();
        let w_mixed: f64 = rng.random();
        let u_drop: f64 = rng.random();
        let n_range: f64 = StandardNormal.sample(rng);
        let n_refl: f64 = StandardNormal.sample(rng);
        BeamDraws {
            u_mixed,
            w_mixed,
            u_drop,
            n_range,
            n_refl,
        }
    }
}

/// Ray-casts every beam `i` of one scan of `sc` from `scanner_pose(i)` (in the world) and
/// applies the sensor model; counts in `face_hits` the beams whose echo comes from each face.
fn sweep(
    scene: &Scene,
    world: &World,
    sc: &SceneScanner,
    scanner_pose: &dyn Fn(usize) -> Pose,
    rng: &mut ChaCha8Rng,
    face_hits: &mut [Vec<Vec<u32>>],
    tape: &dyn Fn(FaceTag) -> f64,
) -> Vec<BeamRecord> {
    let dev = &sc.device;
    let mirror = if sc.mount.upside_down { -1.0 } else { 1.0 };
    let half = dev.resolution_rad() / 2.0;
    let noise = &scene.noise;

    let n = usize::from(dev.beams);
    // Where beam i starts and the world angle of a scanner-frame angle `a` at beam i.
    let poses: Vec<(Point2<f64>, f64)> = (0..n)
        .map(|i| {
            let p = scanner_pose(i);
            (Point2::from(p.translation.vector), p.rotation.angle())
        })
        .collect();
    let world_angle = |i: usize, a: f64| poses[i].1 + mirror * a;
    let centres: Vec<Option<Echo>> = (0..n)
        .map(|i| {
            trace(
                scene,
                world,
                poses[i].0,
                world_angle(i, dev.beam_angle(i)),
                dev.range_max,
            )
        })
        .collect();
    // A footprint can only straddle a depth edge where a neighbouring beam sees another
    // depth; only those beams pay for the two extra rays at the footprint's borders.
    let differs = |a: Option<Echo>, b: Option<Echo>| match (a, b) {
        (Some(a), Some(b)) => (a.range - b.range).abs() > noise.edge_jump,
        (None, None) => false,
        _ => true,
    };
    let mut beams = Vec::with_capacity(n);
    for i in 0..n {
        let a = dev.beam_angle(i);
        let centre = centres[i];
        let near_edge = (i > 0 && differs(centres[i - 1], centre))
            || (i + 1 < n && differs(centres[i + 1], centre));
        let (left, right) = if near_edge {
            let origin = poses[i].0;
            (
                trace(
                    scene,
                    world,
                    origin,
                    world_angle(i, a - half),
                    dev.range_max,
                ),
                trace(
                    scene,
                    world,
                    origin,
                    world_angle(i, a + half),
                    dev.range_max,
                ),
            )
        } else {
            (centre, centre)
        };
        let draws = BeamDraws::sample(rng);
        let echo = match (left, right) {
            (Some(l), Some(r))
                if (l.range - r.range).abs() > noise.edge_jump
                    && draws.u_mixed < noise.mixed_pixel_probability =>
            {
                // The footprint straddles a depth edge: the device reports a blend.
                let w = draws.w_mixed;
                Some(Echo {
                    range: w * l.range + (1.0 - w) * r.range,
                    strength: w * l.strength + (1.0 - w) * r.strength,
                    biased: false,
                    incidence: 0.0,
                    tag: None,
                })
            }
            _ => centre,
        };
        // A worn marker's tape returns less (its paper is not tape: no range bias).
        let echo = echo.map(|mut e| {
            if let Some(t) = e.tag.filter(|_| e.biased) {
                e.strength *= tape(t);
            }
            e
        });
        beams.push(beam_record(scene, dev, echo, &draws, face_hits));
    }
    beams
}

/// What the device reports for `echo` with the sensor's range and reflectivity noise, dropout
/// and limits; counts a reported echo from a face in `face_hits`.
fn beam_record(
    scene: &Scene,
    dev: &Device,
    echo: Option<Echo>,
    draws: &BeamDraws,
    face_hits: &mut [Vec<Vec<u32>>],
) -> BeamRecord {
    let noise = &scene.noise;
    let refl = &scene.reflectivity;
    match echo {
        Some(e) if draws.u_drop >= noise.dropout_probability => {
            let bias = match (e.biased, noise.tape_bias_grazing) {
                (false, _) => 0.0,
                (true, 0.0) => noise.tape_bias,
                (true, g) => noise.tape_bias + g * (1.0 - e.incidence.cos()),
            };
            let r = e.range + bias + draws.n_range * noise.sigma(e.range);
            let mm = (r * 1000.0).round();
            if !(1.0..f64::from(u16::MAX)).contains(&mm) || r > dev.range_max {
                no_echo(dev.no_echo_distance)
            } else {
                if let Some(t) = e.tag {
                    face_hits[t.station][t.marker][t.face] += 1;
                }
                let value = (e.strength * 255.0 + draws.n_refl * refl.noise)
                    .round()
                    .clamp(1.0, 255.0);
                let mut status = BeamStatus::VALID.0;
                if value >= refl.reflector_level * 255.0 {
                    status |= BeamStatus::REFLECTOR.0;
                }
                BeamRecord {
                    distance: mm as u16,
                    reflectivity: value as u8,
                    status: BeamStatus(status),
                }
            }
        }
        _ => no_echo(dev.no_echo_distance),
    }
}

/// The encoded instance of one scan of `sc`, created at `created` (Unix time), with the
/// counters of `st`.
fn encode_scan(
    sc: &SceneScanner,
    st: &ScannerState,
    created: Duration,
    beams: Vec<BeamRecord>,
    system_state: Option<GeneralSystemState>,
) -> Vec<u8> {
    let dev = &sc.device;
    let (date_days, time_ms) = device_stamp(created);
    let header = DataHeader {
        version_indicator: b'R',
        version_major: 1,
        version_minor: 0,
        version_release: 0,
        serial_number: sc.serial_number,
        system_plug_serial: sc.system_plug_serial,
        channel: sc.channel,
        sequence: st.sequence,
        scan_number: st.scan_number,
        date_days,
        time_ms,
        ..DataHeader::default()
    };
    let instance = OwnedInstance {
        header,
        // Run mode active and no errors unless the scene's `[[condition]]`s say otherwise.
        system_state,
        derived: Some(DerivedValues {
            multiplication_factor: 1,
            num_beams: dev.beams,
            scan_time_ms: dev.scan_time_ms,
            start_angle: dev.start_angle,
            angular_resolution: dev.resolution,
            interbeam_period_us: dev.interbeam_us,
        }),
        beams: Some(beams),
        // The real nanoScan3 also sends its 64-byte local I/O block (all zero here).
        local_io: dev.nanoscan_layout.then(|| vec![0; 64]),
        layout: if dev.nanoscan_layout {
            Layout::NanoScan3
        } else {
            Layout::Contiguous
        },
        ..OwnedInstance::default()
    };
    // At most 2751 beams: every block fits the u16 table, so encoding cannot fail.
    instance.encode()
}

/// The datagrams of one instance from `sc`, the first sent at `first_send`.
fn send_datagrams(
    sc: &SceneScanner,
    identification: u32,
    bytes: &[u8],
    first_send: Duration,
) -> Vec<Datagram> {
    fragment(bytes, identification, MAX_FRAGMENT_PAYLOAD)
        .into_iter()
        .enumerate()
        .map(|(j, payload)| Datagram {
            time: first_send + DATAGRAM_GAP * j as u32,
            src: sc.src,
            dst: sc.dst,
            payload,
        })
        .collect()
}

/// Where each station, its markers and its dock are seen from the vehicle at `vehicle`, with
/// the beams that hit each face.
fn station_truths(scene: &Scene, vehicle: &Pose, face_hits: &[Vec<Vec<u32>>]) -> Vec<StationTruth> {
    let base_inv = vehicle.inverse();
    scene
        .stations
        .iter()
        .enumerate()
        .map(|(si, s)| {
            let in_base = base_inv * s.pose;
            let dock = in_base * s.model.dock;
            StationTruth {
                station: s.model.name.clone(),
                pose: PoseJson::from(&in_base),
                markers: s
                    .model
                    .markers
                    .iter()
                    .enumerate()
                    .map(|(mi, m)| {
                        let c = in_base * m.centre;
                        MarkerTruth {
                            marker: m.name.clone(),
                            x: c.x,
                            y: c.y,
                            faces: m
                                .faces
                                .iter()
                                .enumerate()
                                .map(|(fi, f)| FaceTruth {
                                    code: f.code,
                                    beams: face_hits[si][mi][fi],
                                })
                                .collect(),
                        }
                    })
                    .collect(),
                dock: PoseJson::from(&dock),
                correction: Correction::from_dock(&dock),
            }
        })
        .collect()
}

fn no_echo(distance: u16) -> BeamRecord {
    BeamRecord {
        distance,
        reflectivity: 0,
        status: BeamStatus::INFINITE,
    }
}

/// The device's (days since 1972-01-01, milliseconds since midnight) for a Unix time.
/// (sick-proto's epoch and conversion; dates past 2151 wrap, as they would on the device).
pub fn device_stamp(unix: Duration) -> (u16, u32) {
    sick_proto::unix_ms_to_stamp(u64::try_from(unix.as_millis()).unwrap_or(u64::MAX))
}

/// A Unix time as RFC 3339 with milliseconds, e.g. `2026-12-13T10:00:00.023Z`.
pub fn rfc3339_ms(unix: Duration) -> String {
    let t = time::OffsetDateTime::UNIX_EPOCH + unix;
    let fmt = time::macros::format_description!(
        "[year]-[month]-[day]T[hour]:[minute]:[second].[subsecond digits:3]Z"
    );
    t.format(&fmt).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn device_stamp_matches_the_documented_example() {
        // sick-protocol.md §2: date 18071 / time 81588594 ↔ 2021-06-23 22:39:48.594 UTC.
        let unix = Duration::from_millis(1_624_487_988_594);
        assert_eq!(device_stamp(unix), (18071, 81_588_594));
    }

    #[test]
    fn rfc3339_has_milliseconds() {
        assert_eq!(
            rfc3339_ms(Duration::from_millis(1_797_156_000_023)),
            "2026-12-13T10:00:00.023Z"
        );
    }

    #[test]
    fn path_stops_at_the_last_waypoint() {
        let wps = vec![
            Waypoint {
                pose: Pose::new(Vector2::new(0.0, 0.0), 0.0),
                speed: 0.5,
            },
            Waypoint {
                pose: Pose::new(Vector2::new(1.0, 0.0), 0.0),
                speed: 0.5,
            },
        ];
        let mid = path_pose(&wps, 1.0);
        assert!((mid.translation.x - 0.5).abs() < 1e-12);
        let end = path_pose(&wps, 10.0);
        assert!((end.translation.x - 1.0).abs() < 1e-12);
    }
}
