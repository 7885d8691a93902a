//! A small synthetic scan generator with known truth, shared by the tests, the benchmark and
//! the accuracy example (`#[path]`-included there).
//!
//! A ray caster over straight edges: each station leg is a solid box (hidden sides are not
//! seen), walls close the room, clutter adds boxes. Range noise σ = 2.5 mm + 0.5 mm/m,
//! quantised to 1 mm, plus an optional range bias on tape; reflectivity by material and
//! incidence, with an optional scale and offset (another device) and speckle.

#![allow(dead_code)] // Each including target uses a different part of the generator.

use dock_detect::{Beam, FaceModel, MarkerModel, Mount, Pose, Scan, StationModel};
use nalgebra::{Isometry2, Point2, Vector2};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Surface kinds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Material {
    /// Reflective tape.
    Tape,
    /// White paper (the 0 bits).
    Paper,
    /// Painted wall or clutter.
    Wall,
}

/// What an edge is made of.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pattern {
    /// One material.
    Plain(Material),
    /// `bits` equal sub-faces from `a` to `b`, MSB at `a`; 1 = tape, 0 = paper.
    Coded { code: u32, bits: u32 },
}

/// A straight edge of the scene (base_link).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Edge {
    pub a: Point2<f64>,
    pub b: Point2<f64>,
    pub pattern: Pattern,
}

impl Edge {
    fn material_at(&self, u: f64) -> Material {
        match self.pattern {
            Pattern::Plain(m) => m,
            Pattern::Coded { code, bits } => {
                let k = ((u * bits as f64).floor() as i64).clamp(0, bits as i64 - 1) as u32;
                if (code >> (bits - 1 - k)) & 1 == 1 {
                    Material::Tape
                } else {
                    Material::Paper
                }
            }
        }
    }
}

/// The scanner: mount and beam layout.
#[derive(Clone, Debug, PartialEq)]
pub struct Sensor {
    pub mount: Mount,
    pub start_angle: f64,
    pub resolution: f64,
    pub beams: usize,
    pub max_range: f64,
}

impl Sensor {
    /// A microScan3: 2751 beams of 0.1° from −137.5° to +137.5°.
    pub fn microscan3(mount: Mount) -> Sensor {
        Sensor {
            mount,
            start_angle: (-137.5f64).to_radians(),
            resolution: 0.1f64.to_radians(),
            beams: 2751,
            max_range: 40.0,
        }
    }
}

/// Noise and device model.
#[derive(Clone, Debug, PartialEq)]
pub struct Noise {
    /// σ at zero range (m).
    pub sigma0: f64,
    /// σ growth per metre.
    pub sigma_per_m: f64,
    /// Range quantum (m).
    pub quantum: f64,
    /// Range bias on tape (m).
    pub tape_bias: f64,
    /// Device reflectivity scale.
    pub refl_scale: f64,
    /// Device reflectivity offset.
    pub refl_offset: f64,
    /// Probability that a beam's reflectivity is random (speckle, stray light).
    pub speckle: f64,
    /// Whether the device sets the reflector bit on tape.
    pub reflector_bit: bool,
}

impl Default for Noise {
    fn default() -> Self {
        Noise {
            sigma0: 0.0025,
            sigma_per_m: 0.0005,
            quantum: 0.001,
            tape_bias: 0.0,
            refl_scale: 1.0,
            refl_offset: 0.0,
            speckle: 0.0,
            reflector_bit: true,
        }
    }
}

impl Noise {
    /// σ at range r.
    pub fn sigma(&self, r: f64) -> f64 {
        self.sigma0 + self.sigma_per_m * r
    }
}

/// The documented example station (docs/concepts.md, config/dockd.toml): two legs, L of two 0.21 m faces, codes 7/5 and 7/2.
pub fn paper_station() -> StationModel {
    let f = |code, from: [f64; 2], to: [f64; 2]| FaceModel {
        code,
        from: Point2::new(from[0], from[1]),
        to: Point2::new(to[0], to[1]),
    };
    StationModel {
        name: "AS1".into(),
        dock: pose(0.0, -0.55, 90f64.to_radians()),
        filter_window: 5,
        markers: vec![
            MarkerModel {
                name: "left".into(),
                centre: Point2::new(-0.60, 0.06),
                faces: vec![
                    f(7, [-0.75, 0.0], [-0.54, 0.0]),
                    f(5, [-0.54, 0.0], [-0.54, 0.21]),
                ],
            },
            MarkerModel {
                name: "right".into(),
                centre: Point2::new(0.60, 0.06),
                faces: vec![
                    f(7, [0.54, 0.0], [0.75, 0.0]),
                    f(2, [0.54, 0.0], [0.54, 0.21]),
                ],
            },
        ],
    }
}

/// A pose from x, y, yaw.
pub fn pose(x: f64, y: f64, yaw: f64) -> Pose {
    Isometry2::new(Vector2::new(x, y), yaw)
}

/// The solid leg box of an L marker (faces sharing a corner), placed with `station` (the
/// station frame in base_link): the two coded faces plus two plain sides.
pub fn leg_box(marker: &MarkerModel, station: &Pose, bits: u32) -> Vec<Edge> {
    let mut out = Vec::new();
    for f in &marker.faces {
        out.push(Edge {
            a: station * f.from,
            b: station * f.to,
            pattern: Pattern::Coded { code: f.code, bits },
        });
    }
    if marker.faces.len() == 2 {
        let (fa, fb) = (&marker.faces[0], &marker.faces[1]);
        let ends = [(fa.from, fa.to), (fa.to, fa.from)];
        for (ca, ea) in ends {
            for (cb, eb) in [(fb.from, fb.to), (fb.to, fb.from)] {
                if (ca - cb).norm() < 1e-6 {
                    let fourth = Point2::from(ea.coords + eb.coords - ca.coords);
                    for (a, b) in [(ea, fourth), (fourth, eb)] {
                        out.push(Edge {
                            a: station * a,
                            b: station * b,
                            pattern: Pattern::Plain(Material::Paper),
                        });
                    }
                    return out;
                }
            }
        }
    }
    out
}

/// The station's leg boxes for the listed markers.
pub fn station_edges(
    model: &StationModel,
    station: &Pose,
    markers: &[usize],
    bits: u32,
) -> Vec<Edge> {
    markers
        .iter()
        .flat_map(|&m| leg_box(&model.markers[m], station, bits))
        .collect()
}

/// A closed square room of half-size `h` around the origin.
pub fn room(h: f64) -> Vec<Edge> {
    let c = [(-h, -h), (h, -h), (h, h), (-h, h)];
    (0..4)
        .map(|i| {
            let (a, b) = (c[i], c[(i + 1) % 4]);
            Edge {
                a: Point2::new(a.0, a.1),
                b: Point2::new(b.0, b.1),
                pattern: Pattern::Plain(Material::Wall),
            }
        })
        .collect()
}

/// An axis-aligned box of one material.
pub fn plain_box(centre: Point2<f64>, w: f64, h: f64, yaw: f64, m: Material) -> Vec<Edge> {
    let t = Isometry2::new(centre.coords, yaw);
    let c = [
        (-w / 2.0, -h / 2.0),
        (w / 2.0, -h / 2.0),
        (w / 2.0, h / 2.0),
        (-w / 2.0, h / 2.0),
    ];
    (0..4)
        .map(|i| {
            let (a, b) = (c[i], c[(i + 1) % 4]);
            Edge {
                a: t * Point2::new(a.0, a.1),
                b: t * Point2::new(b.0, b.1),
                pattern: Pattern::Plain(m),
            }
        })
        .collect()
}

/// Random clutter boxes within `radius` of the origin, keeping away from `keep_out` discs.
pub fn clutter(
    rng: &mut ChaCha8Rng,
    n: usize,
    radius: f64,
    keep_out: &[(Point2<f64>, f64)],
) -> Vec<Edge> {
    let mut out = Vec::new();
    let mut placed = 0;
    let mut tries = 0;
    while placed < n && tries < 1000 {
        tries += 1;
        let c = Point2::new(
            rng.random_range(-radius..radius),
            rng.random_range(-radius..radius),
        );
        if c.coords.norm() < 0.6 || keep_out.iter().any(|(k, r)| (c - k).norm() < *r) {
            continue;
        }
        let w = rng.random_range(0.05..0.5);
        let h = rng.random_range(0.05..0.5);
        let m = if rng.random_bool(0.3) {
            Material::Paper
        } else {
            Material::Wall
        };
        out.extend(plain_box(
            c,
            w,
            h,
            rng.random_range(0.0..std::f64::consts::PI),
            m,
        ));
        placed += 1;
    }
    out
}

/// The nearest hit of a ray: (distance, edge index, position along edge 0..1, |cos incidence|).
fn cast(edges: &[Edge], o: Point2<f64>, d: Vector2<f64>) -> Option<(f64, usize, f64, f64)> {
    let mut best: Option<(f64, usize, f64, f64)> = None;
    for (i, e) in edges.iter().enumerate() {
        let s = e.b - e.a;
        let den = d.perp(&s);
        if den.abs() < 1e-15 {
            continue;
        }
        let w = e.a - o;
        let t = w.perp(&s) / den;
        let u = w.perp(&d) / den;
        if t > 1e-9 && (0.0..=1.0).contains(&u) && best.is_none_or(|b| t < b.0) {
            let n = Vector2::new(-s.y, s.x) / s.norm();
            best = Some((t, i, u, n.dot(&d).abs()));
        }
    }
    best
}

/// Renders one scan of `edges` (base_link) by `sensor`.
pub fn render(edges: &[Edge], sensor: &Sensor, noise: &Noise, rng: &mut ChaCha8Rng) -> Scan {
    let o = Point2::from(sensor.mount.pose.translation.vector);
    let mirror = if sensor.mount.upside_down { -1.0 } else { 1.0 };
    let std = Normal::new(0.0, 1.0).expect("unit normal");
    let mut beams = Vec::with_capacity(sensor.beams);
    for i in 0..sensor.beams {
        let a = mirror * (sensor.start_angle + i as f64 * sensor.resolution);
        let d = sensor.mount.pose.rotation * Vector2::new(a.cos(), a.sin());
        let hit = cast(edges, o, d).filter(|h| h.0 <= sensor.max_range);
        let Some((t, ei, u, cos)) = hit else {
            beams.push(Beam {
                range: 0.0,
                reflectivity: 0,
                valid: false,
                infinite: true,
                glare: false,
                reflector: false,
            });
            continue;
        };
        let mat = edges[ei].material_at(u);
        let bias = if mat == Material::Tape {
            noise.tape_bias
        } else {
            0.0
        };
        let r = t + bias + noise.sigma(t) * std.sample(rng);
        let r = (r / noise.quantum).round() * noise.quantum;
        let base = match mat {
            Material::Tape => 230.0 * (0.8 + 0.2 * cos) + 6.0 * std.sample(rng),
            Material::Paper => 40.0 + 50.0 * cos + 5.0 * std.sample(rng),
            Material::Wall => 30.0 + 40.0 * cos + 5.0 * std.sample(rng),
        };
        let mut refl = base * noise.refl_scale + noise.refl_offset;
        if noise.speckle > 0.0 && rng.random_bool(noise.speckle) {
            refl = rng.random_range(0.0..255.0);
        }
        beams.push(Beam {
            range: r.max(0.0),
            reflectivity: refl.round().clamp(0.0, 255.0) as u8,
            valid: true,
            infinite: false,
            glare: false,
            reflector: noise.reflector_bit && mat == Material::Tape,
        });
    }
    Scan {
        start_angle: sensor.start_angle,
        resolution: sensor.resolution,
        beams,
    }
}

/// The station pose seen at `range` (m, scanner to station origin) along bearing `bearing`
/// (rad, in base_link from `from`), its front turned by `incidence` (rad) from facing `from`.
pub fn station_at(from: Point2<f64>, range: f64, bearing: f64, incidence: f64) -> Pose {
    let c = from + Vector2::new(bearing.cos(), bearing.sin()) * range;
    // The station's front normal is its −y axis; yaw = bearing − 90° faces it to `from`.
    pose(c.x, c.y, bearing - std::f64::consts::FRAC_PI_2 + incidence)
}

/// The station pose that puts marker `m`'s centre at `range` straight ahead of the origin,
/// its first (front) face seen at `incidence` (rad) and its second face at 90° − incidence.
pub fn marker_at(model: &StationModel, m: usize, range: f64, incidence: f64) -> Pose {
    let yaw = if m == 0 {
        -std::f64::consts::FRAC_PI_2 - incidence
    } else {
        -std::f64::consts::FRAC_PI_2 + incidence
    };
    let r = nalgebra::Rotation2::new(yaw);
    let t = Vector2::new(range, 0.0) - r * model.markers[m].centre.coords;
    pose(t.x, t.y, yaw)
}

/// A seeded generator.
pub fn rng(seed: u64) -> ChaCha8Rng {
    use rand::SeedableRng;
    ChaCha8Rng::seed_from_u64(seed)
}

/// The detect bench's scene, which its profiling example and the allocation test use too: the
/// paper's station (legs 0 and 1, 3 bits) at 1.5 m, 0.1 m aside, turned 0.3 rad, in an 8 m room
/// with 10 clutter objects kept 1.4 m from it, seen by a microScan3 at the origin. Returns the
/// detector for it, the sensor, the rendered scan and the generator as it is after the render
/// (so that further renders continue its sequence).
pub fn bench_scene() -> (dock_detect::Detector, Sensor, Scan, ChaCha8Rng) {
    let det = dock_detect::Detector::new(
        dock_detect::DetectorParams::default(),
        3,
        vec![paper_station()],
    )
    .expect("model");
    let truth = station_at(Point2::origin(), 1.5, 0.1, 0.3);
    let mut edges = station_edges(&paper_station(), &truth, &[0, 1], 3);
    let mut r = rng(1);
    edges.extend(room(8.0));
    edges.extend(clutter(
        &mut r,
        10,
        6.0,
        &[(Point2::from(truth.translation.vector), 1.4)],
    ));
    let sensor = Sensor::microscan3(Mount::default());
    let scan = render(&edges, &sensor, &Noise::default(), &mut r);
    (det, sensor, scan, r)
}
