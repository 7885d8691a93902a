//! The world as flat panels, and ray casting against them.
//!
//! Every object becomes straight panels with one material each. A marker leg is a solid: for
//! two faces meeting at a corner, the parallelogram completing the L (so its back sides are
//! hidden behind its front); any other face becomes a thin slab behind the face (on the side of
//! the marker's centre). Each coded face is cut into `bits` sub-faces of tape (bit 1) or paper
//! (bit 0), most significant bit at `from`.

use dock_detect::{FaceModel, Pose};
use nalgebra::{Point2, Vector2};

use crate::material::{LEG, Materials, PAPER, TAPE};
use crate::scene::{Object, Scene};

/// Corner points closer than this are the same corner (m).
pub const CORNER_EPS: f64 = 1e-3;
/// Depth of the slab behind a face that is not part of an L (m).
pub const SLAB_DEPTH: f64 = 0.02;
/// Hits nearer than this to the ray origin are ignored (m): the scanner's own window.
pub const MIN_HIT: f64 = 1e-4;

/// Which marker face a panel belongs to, for the truth file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FaceTag {
    /// Index into `Scene::stations`.
    pub station: usize,
    /// Index into the station model's markers.
    pub marker: usize,
    /// Index into the marker's faces.
    pub face: usize,
}

/// One flat panel.
#[derive(Clone, Debug)]
pub struct Panel {
    /// One end, world frame.
    pub a: Point2<f64>,
    /// Other end.
    pub b: Point2<f64>,
    /// Index into [`World::materials`].
    pub material: usize,
    /// Set for sub-faces of a station's coded faces.
    pub tag: Option<FaceTag>,
}

/// The nearest hit of a ray.
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    /// Distance along the ray (m).
    pub range: f64,
    /// Angle between the ray and the panel normal (rad, 0 = head-on).
    pub incidence: f64,
    /// Index of the panel hit.
    pub panel: usize,
}

/// All panels of a scene.
#[derive(Clone, Debug)]
pub struct World {
    /// The panels.
    pub panels: Vec<Panel>,
    /// Material specs in index order.
    pub materials: Vec<crate::material::MaterialSpec>,
}

impl World {
    /// Builds the panels of a scene.
    pub fn build(scene: &Scene) -> World {
        let mats = &scene.materials;
        let mut w = World {
            panels: Vec::new(),
            materials: mats.specs().into_iter().cloned().collect(),
        };
        for (si, st) in scene.stations.iter().enumerate() {
            for (mi, m) in st.model.markers.iter().enumerate() {
                let faces: Vec<FaceModel> = m
                    .faces
                    .iter()
                    .map(|f| FaceModel {
                        code: f.code,
                        from: st.pose * f.from,
                        to: st.pose * f.to,
                    })
                    .collect();
                let centre = st.pose * m.centre;
                w.add_marker(mats, &faces, scene.bits, Some(centre), SLAB_DEPTH, |fi| {
                    Some(FaceTag {
                        station: si,
                        marker: mi,
                        face: fi,
                    })
                });
            }
        }
        for o in &scene.objects {
            match o {
                Object::Wall {
                    points,
                    closed,
                    material,
                } => {
                    let mat = mats.index(material).unwrap_or(0);
                    for p in points.windows(2) {
                        w.push(p[0], p[1], mat, None);
                    }
                    if *closed && points.len() > 2 {
                        w.push(points[points.len() - 1], points[0], mat, None);
                    }
                }
                Object::Box {
                    centre,
                    size,
                    yaw,
                    material,
                } => {
                    let mat = mats.index(material).unwrap_or(0);
                    let pose = Pose::new(centre.coords, *yaw);
                    let (hx, hy) = (size.x / 2.0, size.y / 2.0);
                    let c = [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)]
                        .map(|(x, y)| pose * Point2::new(x, y));
                    for i in 0..4 {
                        w.push(c[i], c[(i + 1) % 4], mat, None);
                    }
                }
                Object::Marker {
                    faces,
                    bits,
                    thickness,
                } => w.add_marker(mats, faces, *bits, None, *thickness, |_| None),
            }
        }
        w
    }

    fn push(&mut self, a: Point2<f64>, b: Point2<f64>, material: usize, tag: Option<FaceTag>) {
        if (b - a).norm() > 1e-9 {
            self.panels.push(Panel {
                a,
                b,
                material,
                tag,
            });
        }
    }

    /// Adds a marker's coded faces and the plain sides of its solid.
    fn add_marker(
        &mut self,
        mats: &Materials,
        faces: &[FaceModel],
        bits: u32,
        centre: Option<Point2<f64>>,
        depth: f64,
        tag: impl Fn(usize) -> Option<FaceTag>,
    ) {
        let tape = mats.index(TAPE).unwrap_or(0);
        let paper = mats.index(PAPER).unwrap_or(0);
        let leg = mats.index(LEG).unwrap_or(0);
        for (fi, f) in faces.iter().enumerate() {
            let d = (f.to - f.from) / f64::from(bits);
            for k in 0..bits {
                let bit = (f.code >> (bits - 1 - k)) & 1;
                let a = f.from + d * f64::from(k);
                self.push(a, a + d, if bit == 1 { tape } else { paper }, tag(fi));
            }
        }
        if let [f, g] = faces
            && let Some((corner, p, q)) = l_corner(f, g)
        {
            // The parallelogram C, P, P + Q − C, Q: its two other sides are plain.
            let far = p + (q - corner);
            self.push(p, far, leg, None);
            self.push(far, q, leg, None);
            return;
        }
        // Otherwise each face is a slab, extruded away from the outside.
        for f in faces {
            let dir = f.to - f.from;
            let mut n = Vector2::new(-dir.y, dir.x).normalize();
            let mid = nalgebra::center(&f.from, &f.to);
            // Without a centre, the face's right-hand side (from → to) looks out.
            let inward_left = centre.is_none_or(|c| (c - mid).dot(&n) >= 0.0);
            if !inward_left {
                n = -n;
            }
            let (a2, b2) = (f.from + n * depth, f.to + n * depth);
            self.push(f.to, b2, leg, None);
            self.push(b2, a2, leg, None);
            self.push(a2, f.from, leg, None);
        }
    }

    /// The nearest panel along the ray from `origin` in direction `dir` (unit), up to `max`.
    pub fn cast(&self, origin: Point2<f64>, dir: Vector2<f64>, max: f64) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        for (i, p) in self.panels.iter().enumerate() {
            let e = p.b - p.a;
            let denom = cross(dir, e);
            if denom.abs() < 1e-12 {
                continue; // Parallel: a grazing ray sees no area.
            }
            let ao = p.a - origin;
            let t = cross(ao, e) / denom;
            let s = cross(ao, dir) / denom;
            if t < MIN_HIT || t > max || !(0.0..=1.0).contains(&s) {
                continue;
            }
            if best.is_none_or(|b| t < b.range) {
                let cos_inc = (denom / e.norm()).abs().min(1.0);
                best = Some(Hit {
                    range: t,
                    incidence: cos_inc.acos(),
                    panel: i,
                });
            }
        }
        best
    }
}

/// If two faces share an end point: (corner, far end of the first, far end of the second).
fn l_corner(f: &FaceModel, g: &FaceModel) -> Option<(Point2<f64>, Point2<f64>, Point2<f64>)> {
    for (c1, p) in [(f.from, f.to), (f.to, f.from)] {
        for (c2, q) in [(g.from, g.to), (g.to, g.from)] {
            if (c1 - c2).norm() < CORNER_EPS {
                let (u, v) = (p - c1, q - c2);
                // Collinear faces make no L; fall back to slabs.
                if cross(u, v).abs() > 1e-6 * u.norm() * v.norm() {
                    return Some((c1, p, q));
                }
            }
        }
    }
    None
}

fn cross(a: Vector2<f64>, b: Vector2<f64>) -> f64 {
    a.x * b.y - a.y * b.x
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wall_world() -> World {
        wall(1.0)
    }

    fn wall(half: f64) -> World {
        World {
            panels: vec![Panel {
                a: Point2::new(2.0, -half),
                b: Point2::new(2.0, half),
                material: 0,
                tag: None,
            }],
            materials: vec![],
        }
    }

    #[test]
    fn head_on_hit_has_zero_incidence() {
        let h = wall_world()
            .cast(Point2::origin(), Vector2::new(1.0, 0.0), 10.0)
            .unwrap();
        assert!((h.range - 2.0).abs() < 1e-12);
        assert!(h.incidence.abs() < 1e-9);
    }

    #[test]
    fn oblique_hit_reports_incidence() {
        let d = Vector2::new(1.0, 1.0).normalize();
        let h = wall(3.0).cast(Point2::origin(), d, 10.0).unwrap();
        assert!((h.range - 2.0 * 2f64.sqrt()).abs() < 1e-12);
        assert!((h.incidence - std::f64::consts::FRAC_PI_4).abs() < 1e-9);
    }

    #[test]
    fn ray_past_the_end_or_behind_misses() {
        let w = wall_world();
        assert!(
            w.cast(Point2::origin(), Vector2::new(1.0, 0.6).normalize(), 10.0)
                .is_none()
        );
        assert!(
            w.cast(Point2::origin(), Vector2::new(-1.0, 0.0), 10.0)
                .is_none()
        );
        assert!(
            w.cast(Point2::origin(), Vector2::new(1.0, 0.0), 1.5)
                .is_none()
        );
    }

    #[test]
    fn parallel_ray_misses() {
        assert!(
            wall_world()
                .cast(Point2::new(2.0, -5.0), Vector2::new(0.0, 1.0), 10.0)
                .is_none()
        );
    }

    #[test]
    fn l_corner_found_in_any_orientation() {
        let f = FaceModel {
            code: 7,
            from: Point2::new(-0.75, 0.0),
            to: Point2::new(-0.54, 0.0),
        };
        let g = FaceModel {
            code: 5,
            from: Point2::new(-0.54, 0.0),
            to: Point2::new(-0.54, 0.21),
        };
        let (c, p, q) = l_corner(&f, &g).unwrap();
        assert_eq!(c, Point2::new(-0.54, 0.0));
        assert_eq!(p, Point2::new(-0.75, 0.0));
        assert_eq!(q, Point2::new(-0.54, 0.21));
        let g2 = FaceModel {
            code: 5,
            from: g.to,
            to: g.from,
        };
        assert!(l_corner(&f, &g2).is_some());
        let collinear = FaceModel {
            code: 1,
            from: f.to,
            to: Point2::new(-0.3, 0.0),
        };
        assert!(l_corner(&f, &collinear).is_none());
    }
}
