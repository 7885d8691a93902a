//! Coded faces → markers: two faces whose codes, corner angle and corner position match a
//! marker of a station model make a marker observation, with the station pose that marker
//! alone gives.

use nalgebra::{Point2, Vector2};

use crate::code::{CodedFace, FaceAssignment};
use crate::geometry::{Line, direction, yaw_of};
use crate::model::{FaceModel, Pose, StationModel};
use crate::params::DetectorParams;
use crate::validate::MAX_FACES_PER_MARKER;

/// One observed face of a marker observation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ObservedFace {
    /// Index into `ScanFeatures::faces`.
    pub face: usize,
    /// Face index within the marker model.
    pub model_face: usize,
}

/// A marker found in one scan.
#[derive(Clone, Debug, PartialEq)]
pub struct MarkerObservation {
    /// Station index.
    pub station: usize,
    /// Marker index in the station.
    pub marker: usize,
    /// The marker's `centre` in base_link.
    pub centre: Point2<f64>,
    /// The station's x axis in base_link as this marker alone shows it (rad, (−π, π]).
    pub yaw: f64,
    /// The station frame in base_link as this marker alone shows it.
    pub pose: Pose,
    /// The faces it was made of (at least two).
    pub faces: Vec<ObservedFace>,
    /// Sum of squared normalised misfits of the face ends (smaller is better).
    pub score: f64,
}

/// Model face as a line plus length.
fn model_line(f: &FaceModel) -> Option<(Line, f64)> {
    let d = direction(f.to - f.from)?;
    Some((
        Line {
            point: f.from,
            direction: d,
        },
        f.length(),
    ))
}

/// Orientation of observed face `f` that reads `code` (false: as stored, true: flipped).
fn orientations(f: &CodedFace, code: u32) -> impl Iterator<Item = bool> {
    let a = (f.code == code).then_some(false);
    // A palindrome reads the same both ways: both orientations are candidates.
    let b = (f.reversed_code == code).then_some(true);
    a.into_iter().chain(b)
}

/// Observed face directed as its model face: (from, to, line).
fn oriented(f: &CodedFace, flipped: bool) -> (Point2<f64>, Point2<f64>, Line) {
    if flipped {
        let mut l = f.line;
        l.direction = -l.direction;
        (f.to, f.from, l)
    } else {
        (f.from, f.to, f.line)
    }
}

/// Misfit of observed face `f` (oriented) against model face `m` under station pose `t`:
/// `None` if the face is off the model's line or its ends are outside the allowance.
fn face_misfit(
    p: &DetectorParams,
    t: &Pose,
    f: &CodedFace,
    flipped: bool,
    m: &FaceModel,
) -> Option<f64> {
    face_misfit_tol(
        t,
        f,
        flipped,
        m,
        p.corner_tol_m,
        p.angle_tol_deg.to_radians(),
    )
}

/// [`face_misfit`] with explicit tolerances (m, rad), for poses less certain than a pair's.
pub(crate) fn face_misfit_tol(
    t: &Pose,
    f: &CodedFace,
    flipped: bool,
    m: &FaceModel,
    tol: f64,
    angle_tol: f64,
) -> Option<f64> {
    let (from, to, line) = oriented(f, flipped);
    let (ml, len) = model_line(m)?;
    // The model face's direction under `t` against the observed one's (both unit): the angle
    // between them is within `angle_tol` when its cosine is at least `angle_tol`'s, with no
    // atan2 for either direction.
    let cos = (t.rotation * ml.direction.into_inner()).dot(&line.direction);
    if angle_tol < std::f64::consts::PI && cos < angle_tol.cos() {
        return None;
    }
    let inv = t.inverse();
    let (qa, qb) = (inv * from, inv * to);
    let (ta, tb) = (ml.along(&qa), ml.along(&qb));
    let (da, db) = (ml.signed_distance(&qa), ml.signed_distance(&qb));
    // Each observed end lies inside the face by at most one beam spacing.
    let outside = |t: f64, lo: f64, hi: f64| (lo - t).max(t - hi).max(0.0);
    let ea = outside(ta, 0.0, f.spacing);
    let eb = outside(tb, len - f.spacing, len);
    if da.abs() > tol || db.abs() > tol || ea > tol || eb > tol {
        return None;
    }
    Some((da * da + db * db + ea * ea + eb * eb) / (tol * tol))
}

/// The station pose from observed faces `fa`, `fb` taken as model faces `ma`, `mb`.
fn pair_pose(
    fa: (&CodedFace, bool),
    fb: (&CodedFace, bool),
    ma: &FaceModel,
    mb: &FaceModel,
) -> Option<Pose> {
    let (afrom, ato, al) = oriented(fa.0, fa.1);
    let (bfrom, bto, bl) = oriented(fb.0, fb.1);
    let (mla, _) = model_line(ma)?;
    let (mlb, _) = model_line(mb)?;
    // Each face's turn from model to observed as a unit complex (cos, sin), their resultant
    // weighted by length: the circular mean of the two yaws (`geometry::circular_mean`,
    // undefined when they cancel out) without an atan2, sine or cosine per face.
    let turn = |o: &Line, m: &Line| {
        let (o, m) = (o.direction.into_inner(), m.direction.into_inner());
        (m.dot(&o), m.perp(&o))
    };
    let (c, s) = crate::geometry::resultant([
        (turn(&al, &mla), fa.0.length),
        (turn(&bl, &mlb), fb.0.length),
    ])?;
    let rot = nalgebra::UnitComplex::new_normalize(nalgebra::Complex::new(c, s));
    let t: Vector2<f64> = match (al.intersect(&bl), mla.intersect(&mlb)) {
        (Some(xo), Some(xm)) => xo.coords - rot * xm.coords,
        // Parallel faces: the midpoints fix the translation.
        _ => {
            let mo = (afrom.coords + ato.coords + bfrom.coords + bto.coords) / 4.0;
            let mm = (ma.from.coords + ma.to.coords + mb.from.coords + mb.to.coords) / 4.0;
            mo - rot * mm
        }
    };
    Some(Pose::from_parts(t.into(), rot))
}

/// Pairing counts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct MarkerCounts {
    /// Coded faces that ended up in no marker.
    pub unpaired: usize,
    /// Markers found.
    pub markers: usize,
}

/// A pairing candidate: a marker of a station and the faces that make it.
#[derive(Clone, Copy, Debug)]
struct Cand {
    station: usize,
    marker: usize,
    pose: Pose,
    /// (face index, flipped, model face); the first `n` are used.
    faces: [(usize, bool, usize); MAX_FACES_PER_MARKER],
    n: usize,
    score: f64,
    /// Position in the order the candidates were found: ties of `score` keep it.
    order: usize,
}

impl Cand {
    fn faces(&self) -> &[(usize, bool, usize)] {
        &self.faces[..self.n]
    }
}

/// Work buffers of [`find_markers_with`], kept from scan to scan by the caller.
#[derive(Debug, Default)]
pub struct MarkerScratch {
    cands: Vec<Cand>,
    used: Vec<bool>,
    seen: Vec<(usize, usize)>,
    /// Face lists of earlier observations, for the next ones.
    spare: Vec<Vec<ObservedFace>>,
}

/// Pairs `faces` into marker observations and records each used face's assignment (and turns
/// it to read from the model face's `from`).
pub fn find_markers(
    p: &DetectorParams,
    stations: &[StationModel],
    faces: &mut [CodedFace],
) -> (Vec<MarkerObservation>, MarkerCounts) {
    let mut out = Vec::new();
    let counts = find_markers_with(p, stations, faces, &mut MarkerScratch::default(), &mut out);
    (out, counts)
}

/// [`find_markers`] into `out` (replacing what it held, whose face lists are reused), with
/// its work buffers in `scratch`.
pub fn find_markers_with(
    p: &DetectorParams,
    stations: &[StationModel],
    faces: &mut [CodedFace],
    scratch: &mut MarkerScratch,
    out: &mut Vec<MarkerObservation>,
) -> MarkerCounts {
    let MarkerScratch {
        cands,
        used,
        seen,
        spare,
    } = scratch;
    spare.extend(out.drain(..).map(|m| m.faces));
    cands.clear();
    for (si, s) in stations.iter().enumerate() {
        for (mi, m) in s.markers.iter().enumerate() {
            for (ia, ma) in m.faces.iter().enumerate() {
                for (ib, mb) in m.faces.iter().enumerate().skip(ia + 1) {
                    for (fi, fa) in faces.iter().enumerate() {
                        if (fa.model_length - ma.length()).abs() > 1e-9 {
                            continue;
                        }
                        for oa in orientations(fa, ma.code) {
                            for (fj, fb) in faces.iter().enumerate() {
                                if fj == fi || (fb.model_length - mb.length()).abs() > 1e-9 {
                                    continue;
                                }
                                for ob in orientations(fb, mb.code) {
                                    let Some(pose) = pair_pose((fa, oa), (fb, ob), ma, mb) else {
                                        continue;
                                    };
                                    let (Some(ea), Some(eb)) = (
                                        face_misfit(p, &pose, fa, oa, ma),
                                        face_misfit(p, &pose, fb, ob, mb),
                                    ) else {
                                        continue;
                                    };
                                    let mut pair = [(0, false, 0); MAX_FACES_PER_MARKER];
                                    pair[0] = (fi, oa, ia);
                                    pair[1] = (fj, ob, ib);
                                    cands.push(Cand {
                                        station: si,
                                        marker: mi,
                                        pose,
                                        faces: pair,
                                        n: 2,
                                        score: ea + eb,
                                        order: cands.len(),
                                    });
                                }
                            }
                        }
                    }
                }
            }
        }
    }
    // By score, ties in the order found (what a stable sort gives, without its buffer).
    cands.sort_unstable_by(|a, b| a.score.total_cmp(&b.score).then(a.order.cmp(&b.order)));
    used.clear();
    used.resize(faces.len(), false);
    seen.clear();
    for c in cands.iter_mut() {
        if c.faces().iter().any(|f| used[f.0]) || seen.contains(&(c.station, c.marker)) {
            continue;
        }
        let model = &stations[c.station].markers[c.marker];
        // Grow: further faces of the same marker that sit where this pose puts them.
        for (mk, mf) in model.faces.iter().enumerate() {
            if c.faces().iter().any(|f| f.2 == mk) {
                continue;
            }
            let mut best: Option<(usize, bool, f64)> = None;
            for (fk, f) in faces.iter().enumerate() {
                if used[fk] || c.faces().iter().any(|x| x.0 == fk) {
                    continue;
                }
                if (f.model_length - mf.length()).abs() > 1e-9 {
                    continue;
                }
                for o in orientations(f, mf.code) {
                    if let Some(e) = face_misfit(p, &c.pose, f, o, mf)
                        && best.is_none_or(|b| e < b.2)
                    {
                        best = Some((fk, o, e));
                    }
                }
            }
            // A model face joins at most once and a validated marker has at most
            // MAX_FACES_PER_MARKER faces, so there is room; the check keeps an unvalidated
            // model from indexing out of bounds.
            if let Some((fk, o, e)) = best
                && c.n < MAX_FACES_PER_MARKER
            {
                c.faces[c.n] = (fk, o, mk);
                c.n += 1;
                c.score += e;
            }
        }
        for &(fi, flipped, mk) in c.faces() {
            used[fi] = true;
            if flipped {
                faces[fi].flip();
            }
            faces[fi].assignment = Some(FaceAssignment {
                station: c.station,
                marker: c.marker,
                face: mk,
            });
        }
        seen.push((c.station, c.marker));
        let mut observed = spare.pop().unwrap_or_default();
        observed.clear();
        observed.extend(
            c.faces()
                .iter()
                .map(|&(face, _, model_face)| ObservedFace { face, model_face }),
        );
        out.push(MarkerObservation {
            station: c.station,
            marker: c.marker,
            centre: c.pose * model.centre,
            yaw: yaw_of(&c.pose),
            pose: c.pose,
            faces: observed,
            score: c.score,
        });
    }
    MarkerCounts {
        unpaired: used.iter().filter(|u| !**u).count(),
        markers: out.len(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{pose, wrap_angle};

    /// Model face `from` → `to` seen under station pose `t`, as the segmenter would give it.
    fn seen(t: &Pose, m: &FaceModel) -> CodedFace {
        let (from, to) = (t * m.from, t * m.to);
        CodedFace {
            segment: 0,
            code: m.code,
            reversed_code: m.code,
            from,
            to,
            points: 50,
            point_range: 0..50,
            length: (to - from).norm(),
            bits: 3,
            model_length: m.length(),
            line: Line {
                point: nalgebra::center(&from, &to),
                direction: direction(to - from).unwrap(),
            },
            spacing: 0.002,
            margin: 100.0,
            split: f64::INFINITY,
            weakest_bits: [0, 0],
            assignment: None,
        }
    }

    fn face(code: u32, from: (f64, f64), to: (f64, f64)) -> FaceModel {
        FaceModel {
            code,
            from: Point2::new(from.0, from.1),
            to: Point2::new(to.0, to.1),
        }
    }

    #[test]
    fn a_pair_of_faces_gives_the_station_pose_and_fits_it() {
        // An L: a front face and a side face meeting at the origin.
        let (front, side) = (
            face(5, (0.0, 0.2), (0.0, 0.0)),
            face(3, (0.0, 0.0), (-0.1, 0.0)),
        );
        for yaw in [-3.0, -1.6, -0.3, 0.0, 0.7, 2.9] {
            let t = pose(1.2, -0.4, yaw);
            let (a, b) = (seen(&t, &front), seen(&t, &side));
            let got = pair_pose((&a, false), (&b, false), &front, &side).unwrap();
            assert!((got.translation.vector - t.translation.vector).norm() < 1e-12);
            assert!(
                wrap_angle(yaw_of(&got) - yaw).abs() < 1e-12,
                "yaw {yaw}: {got:?}"
            );
            let p = DetectorParams::default();
            assert!(face_misfit(&p, &got, &a, false, &front).is_some_and(|m| m < 1e-20));
            // Turned by more than the angle tolerance, the face no longer fits.
            let turned = pose(1.2, -0.4, yaw + 2.0 * p.angle_tol_deg.to_radians());
            assert_eq!(face_misfit(&p, &turned, &a, false, &front), None);
            // With the tolerance at π, any angle fits (the ends then decide).
            let mut flipped = a.clone();
            flipped.line.direction = -flipped.line.direction;
            let f = face_misfit_tol(&t, &flipped, false, &front, 0.01, std::f64::consts::PI);
            assert!(f.is_some_and(|m| m < 1e-20));
            assert_eq!(face_misfit(&p, &t, &flipped, false, &front), None);
            // Ends in place, the line turned by twice the tolerance: only the angle is wrong.
            let mut askew = a.clone();
            let turn = nalgebra::UnitComplex::new(2.0 * p.angle_tol_deg.to_radians());
            askew.line.direction = turn * askew.line.direction;
            assert_eq!(face_misfit(&p, &t, &askew, false, &front), None);
            askew.line.direction = turn.inverse() * a.line.direction;
            assert_eq!(face_misfit(&p, &t, &askew, false, &front), None);
            let within = nalgebra::UnitComplex::new(0.5 * p.angle_tol_deg.to_radians());
            askew.line.direction = within * a.line.direction;
            assert!(face_misfit(&p, &t, &askew, false, &front).is_some());
        }
    }

    #[test]
    fn turns_that_cancel_give_no_pose() {
        // The same face seen once as modelled and once reversed (turned by π), equal lengths.
        let m = face(5, (0.0, 0.2), (0.0, 0.0));
        let t = pose(1.0, 0.0, 0.3);
        let a = seen(&t, &m);
        let mut b = a.clone();
        b.line.direction = -b.line.direction;
        assert_eq!(pair_pose((&a, false), (&b, false), &m, &m), None);
    }
}
