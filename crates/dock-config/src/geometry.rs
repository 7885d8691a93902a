//! Marker geometry checks: when do two markers look the same to a scanner?
//!
//! A scanner sees a marker as a polyline of coded faces. A face `from → to` with code `c` is the
//! same physical face as `to → from` with the bits of `c` reversed. Two markers are ambiguous
//! when a rotation and translation, possibly after a mirroring (the detector pairs faces by
//! codes, corner distance and corner angle, so it cannot tell left-handed from right-handed), maps
//! every face of one onto a face of the other with the same code. The smaller marker is mapped
//! into the larger, so a marker that is part of another is ambiguous too.

use dock_detect::{FaceModel, MarkerModel};
use nalgebra::{Point2, Rotation2, Vector2};

/// How `a` maps onto `b`, if it does: `Some(false)` by a rotation and translation,
/// `Some(true)` only with a mirroring; `None` if the detector can tell them apart.
pub(crate) fn same_arrangement(
    a: &MarkerModel,
    b: &MarkerModel,
    bits: u32,
    tolerance: f64,
) -> Option<bool> {
    let (small, large) = if a.faces.len() <= b.faces.len() {
        (a, b)
    } else {
        (b, a)
    };
    let first = small.faces.first()?;
    for mirrored in [false, true] {
        for target in &large.faces {
            for reversed in [false, true] {
                let code = if reversed {
                    reverse_bits(target.code, bits)
                } else {
                    target.code
                };
                if code != first.code {
                    continue;
                }
                let (p, q) = if reversed {
                    (target.to, target.from)
                } else {
                    (target.from, target.to)
                };
                if let Some(map) = Rigid::onto(first, p, q, mirrored, tolerance)
                    && maps_all(&map, small, large, bits, tolerance)
                {
                    return Some(mirrored);
                }
            }
        }
    }
    None
}

/// Reverses the low `bits` bits of `code` (the code read from the other end of the face).
pub(crate) fn reverse_bits(code: u32, bits: u32) -> u32 {
    if bits == 0 {
        return 0;
    }
    code.reverse_bits() >> (32 - bits)
}

/// A rigid map of the plane, optionally preceded by a mirroring about the x axis.
struct Rigid {
    mirrored: bool,
    rotation: Rotation2<f64>,
    translation: Vector2<f64>,
}

impl Rigid {
    /// The map taking `face.from` to `p` and `face.to` to `q`, if the lengths agree.
    fn onto(
        face: &FaceModel,
        p: Point2<f64>,
        q: Point2<f64>,
        mirrored: bool,
        tolerance: f64,
    ) -> Option<Rigid> {
        if (face.length() - (q - p).norm()).abs() > tolerance {
            return None;
        }
        let d = mirror(face.to - face.from, mirrored);
        let e = q - p;
        let rotation = Rotation2::rotation_between(&d, &e);
        let from = mirror(face.from.coords, mirrored);
        let translation = p.coords - rotation * from;
        Some(Rigid {
            mirrored,
            rotation,
            translation,
        })
    }

    fn apply(&self, point: Point2<f64>) -> Point2<f64> {
        Point2::from(self.rotation * mirror(point.coords, self.mirrored) + self.translation)
    }
}

fn mirror(v: Vector2<f64>, mirrored: bool) -> Vector2<f64> {
    if mirrored { Vector2::new(v.x, -v.y) } else { v }
}

/// True if every face of `small` maps onto a distinct face of `large` with the same code.
fn maps_all(
    map: &Rigid,
    small: &MarkerModel,
    large: &MarkerModel,
    bits: u32,
    tolerance: f64,
) -> bool {
    let mut used = vec![false; large.faces.len()];
    'faces: for face in &small.faces {
        let (f, t) = (map.apply(face.from), map.apply(face.to));
        for (j, other) in large.faces.iter().enumerate() {
            if used[j] {
                continue;
            }
            let near = |a: Point2<f64>, b: Point2<f64>| (a - b).norm() <= tolerance;
            let forward = other.code == face.code && near(f, other.from) && near(t, other.to);
            let backward = reverse_bits(other.code, bits) == face.code
                && near(f, other.to)
                && near(t, other.from);
            if forward || backward {
                used[j] = true;
                continue 'faces;
            }
        }
        return false;
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    fn face(code: u32, from: [f64; 2], to: [f64; 2]) -> FaceModel {
        FaceModel {
            code,
            from: Point2::from(from),
            to: Point2::from(to),
        }
    }

    fn marker(faces: Vec<FaceModel>) -> MarkerModel {
        MarkerModel {
            name: "m".into(),
            centre: Point2::origin(),
            faces,
        }
    }

    fn left(side: u32) -> MarkerModel {
        marker(vec![
            face(7, [-0.75, 0.0], [-0.54, 0.0]),
            face(side, [-0.54, 0.0], [-0.54, 0.21]),
        ])
    }

    fn right(side: u32) -> MarkerModel {
        marker(vec![
            face(7, [0.54, 0.0], [0.75, 0.0]),
            face(side, [0.54, 0.0], [0.54, 0.21]),
        ])
    }

    #[test]
    fn reverse_bits_reads_the_code_from_the_other_end() {
        assert_eq!(reverse_bits(0b110, 3), 0b011);
        assert_eq!(reverse_bits(0b101, 3), 0b101);
        assert_eq!(reverse_bits(0b0001, 4), 0b1000);
        assert_eq!(reverse_bits(1, 1), 1);
    }

    #[test]
    fn the_papers_legs_are_distinguishable() {
        assert_eq!(same_arrangement(&left(5), &right(2), 3, 0.02), None);
    }

    #[test]
    fn mirrored_legs_with_the_same_codes_are_ambiguous() {
        assert_eq!(same_arrangement(&left(5), &right(5), 3, 0.02), Some(true));
    }

    #[test]
    fn a_moved_and_rotated_copy_is_ambiguous_without_mirroring() {
        let a = left(5);
        let rot = Rotation2::new(1.0);
        let shift = Vector2::new(3.0, -2.0);
        let moved = marker(
            a.faces
                .iter()
                .rev()
                .map(|f| FaceModel {
                    code: f.code,
                    from: Point2::from(rot * f.from.coords + shift),
                    to: Point2::from(rot * f.to.coords + shift),
                })
                .collect(),
        );
        assert_eq!(same_arrangement(&a, &moved, 3, 0.02), Some(false));
    }

    #[test]
    fn a_face_written_backwards_with_reversed_code_is_the_same_face() {
        let a = marker(vec![
            face(6, [0.0, 0.0], [0.2, 0.0]),
            face(1, [0.2, 0.0], [0.2, 0.2]),
        ]);
        let b = marker(vec![
            face(3, [5.2, 0.0], [5.0, 0.0]),
            face(4, [5.2, 0.2], [5.2, 0.0]),
        ]);
        assert_eq!(same_arrangement(&a, &b, 3, 0.02), Some(false));
    }

    #[test]
    fn a_different_corner_angle_is_distinguishable() {
        let a = left(5);
        let b = marker(vec![
            face(7, [-0.75, 0.0], [-0.54, 0.0]),
            face(5, [-0.54, 0.0], [-0.645, 0.182]),
        ]);
        assert_eq!(same_arrangement(&a, &b, 3, 0.02), None);
    }

    #[test]
    fn a_marker_inside_a_larger_one_is_ambiguous() {
        let u = marker(vec![
            face(7, [-0.75, 0.0], [-0.54, 0.0]),
            face(5, [-0.54, 0.0], [-0.54, 0.21]),
            face(3, [-0.54, 0.21], [-0.75, 0.21]),
        ]);
        assert_eq!(same_arrangement(&left(5), &u, 3, 0.02), Some(false));
        assert_eq!(same_arrangement(&u, &left(5), 3, 0.02), Some(false));
    }
}
