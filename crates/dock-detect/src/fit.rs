//! Marker observations (from one or several scans) → one least-squares station pose.
//!
//! The fit minimises Σ w·d² over every point of every face found, d being the point's
//! distance to the model face line it belongs to under the station pose, w = 1/σ(range)².
//! It starts from a closed-form Procrustes of the markers' corners and face midpoints, runs
//! Gauss-Newton with the point→face correspondences refreshed each step, drops points beyond
//! `outlier_sigma_k`·σ and runs again. A fit whose normal matrix is (near) singular — faces
//! along one direction only, which leave a translation free — is rejected as degenerate.

use nalgebra::{Matrix3, Point2, SymmetricEigen, Vector3};

use crate::ScanFeatures;
use crate::geometry::{Line, PARALLEL_EPS, direction, pose, procrustes, wrap_angle, yaw_of};
use crate::marker::{MarkerObservation, face_misfit_tol};
use crate::model::{Pose, StationModel};
use crate::params::DetectorParams;
use crate::tape::TapeCorrection;
use crate::validate::MAX_FACES_PER_MARKER;

/// Smallest eigenvalue of the correlation-scaled normal matrix for a well-posed fit. It is
/// scale-free (1 for independent parameters, 0 for a free direction); an L of two 0.21 m
/// faces gives about 0.3, collinear faces give 0 up to rounding (1e-12).
pub const DEGENERATE_EPS: f64 = 1e-6;

/// Standard deviations of the first-round pose's uncertainty at a face allowed when adding a
/// face that made no marker: 4σ misses one true face in about 16 000.
pub const GROW_SIGMA_K: f64 = 4.0;

/// Gauss-Newton stops when a step moves less than this (m, and rad): 1 µm (and 1 µrad,
/// 1 µm at a metre) is two orders below the best σ the fit reaches (0.1 mm).
pub const STEP_EPS: f64 = 1e-6;

/// A station found in one or more scans.
#[derive(Clone, Debug, PartialEq)]
pub struct StationFit {
    /// Station index.
    pub station: usize,
    /// Markers that contributed (indices into the station's markers, sorted, unique).
    pub markers: Vec<usize>,
    /// The station frame in base_link.
    pub pose: Pose,
    /// RMS point-to-face distance of the points used (m).
    pub rms: f64,
    /// Number of points used.
    pub points: usize,
    /// The docking pose in base_link: `pose * station.dock`.
    pub dock: Pose,
    /// Covariance of (x, y, yaw) of `pose` predicted from the noise model (m², m·rad, rad²):
    /// the inverse of the weighted normal matrix, i.e. the Cramér-Rao bound for this geometry.
    pub covariance: Matrix3<f64>,
    /// Indices into the `features` slice given to `fit` that contributed.
    pub scans: Vec<usize>,
    /// Coded faces in no marker that joined the fit because they lie on a model face.
    pub extra_faces: usize,
    /// Every coded face used: (index into `features`, index into that scan's `faces`,
    /// marker, face in the marker). Faces of marker observations first, then the extra ones.
    pub faces: Vec<(usize, usize, usize, usize)>,
}

/// Why a station seen in the scans gave no fit.
#[derive(Clone, Debug, PartialEq)]
pub enum FitRejection {
    /// Marker observations disagree (leg spacing, yaw or position), and no majority agrees.
    Inconsistent {
        /// Observations of this station.
        observations: usize,
        /// Largest group that agreed.
        agreeing: usize,
    },
    /// The faces leave a direction of the pose free.
    Degenerate {
        /// Smallest scaled eigenvalue found.
        eigenvalue: f64,
    },
    /// Fewer points than `min_fit_points`.
    TooFewPoints {
        /// Points left.
        points: usize,
        /// Needed.
        min: usize,
    },
    /// RMS residual above `max_rms_m`.
    Residual {
        /// The RMS (m).
        rms: f64,
        /// The limit (m).
        max: f64,
    },
}

/// Fits plus the stations that were seen but rejected.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FitReport {
    /// Accepted fits, in station order.
    pub fits: Vec<StationFit>,
    /// (station index, reason) for each station seen but not fitted.
    pub rejected: Vec<(usize, FitRejection)>,
}

/// A point with the marker it belongs to.
#[derive(Debug)]
struct Obs {
    /// The point (base_link).
    p: Point2<f64>,
    /// The scanner that measured it (base_link): the beam runs from here through `p`.
    o: Point2<f64>,
    /// The beam's unit direction (base_link); `None` for a point at the scanner.
    beam: Option<nalgebra::Unit<nalgebra::Vector2<f64>>>,
    /// Range noise σ at its range (m).
    sigma_r: f64,
    /// Marker whose faces it may belong to.
    marker: usize,
    /// Which of the marker's faces it may belong to (bit i = face i): the faces seen in its
    /// scan. A face that was not seen — e.g. the back of a leg — never takes points.
    mask: u8,
}

// A marker's faces must all have a bit in `Obs::mask`.
const _: () = assert!(MAX_FACES_PER_MARKER <= u8::BITS as usize);

/// Gauss-Newton iterations of the first fitting pass (round 0): from the Procrustes start (about 0.5° and a
/// few mm off) two steps leave micrometres, far inside the face-adding allowance.
pub const ROUND0_ITERATIONS: usize = 2;

/// Gauss-Newton iterations (per round) that refresh the point→face correspondences; later
/// iterations keep them fixed, so a point next to a corner cannot make the fit oscillate
/// between two correspondences.
pub const ASSOC_ITERATIONS: usize = 3;

/// A point's ray may miss its face's model extent by this much (m) and still hit it: face
/// ends are cut by hand to a few millimetres, and the pose is not exact during the fit.
pub const RAY_MARGIN_M: f64 = 0.01;

/// Below this |cos| of the incidence angle (75.5°) a point's perpendicular noise is not
/// taken smaller: at grazing incidence the beam footprint and tape bias dominate.
pub const MIN_COS_WEIGHT: f64 = 0.25;

/// Adds the points of coded face `fi` of scan `k` (not yet taken) as belonging to marker `m`,
/// tape points moved back along their beam by the scan's tape correction at their incidence.
fn add_face_points(
    p: &DetectorParams,
    g: &mut Gathered,
    k: usize,
    feat: &ScanFeatures,
    fi: usize,
    marker: usize,
    mask: u8,
) {
    let face = &feat.faces[fi];
    let taken = &mut g.taken[g.offsets[k]..g.offsets[k + 1]];
    g.points.reserve(face.point_range.len());
    for i in face.point_range.clone() {
        if std::mem::replace(&mut taken[i], true) {
            continue;
        }
        let q = &feat.points[i];
        let on_tape = crate::tape::on_tape(feat.threshold, q.reflectivity, q.reflector);
        let beam = direction(q.position - feat.scanner);
        let position = match beam {
            Some(u) if on_tape => {
                // A fixed correction does not depend on the incidence; bins are told apart
                // by the incidence's cosine.
                let correction = match feat.tape {
                    TapeCorrection::Fixed(v) => v,
                    _ => feat.tape.at_cos(face.line.normal().dot(&u).abs().min(1.0)),
                };
                q.position - u.into_inner() * correction
            }
            _ => q.position,
        };
        g.points.push(Obs {
            p: position,
            o: feat.scanner,
            beam,
            sigma_r: p.sigma_at(q.range),
            marker,
            mask,
        });
    }
}

/// Model face lines of every station's markers, `[station][marker][face]`: (line, length),
/// `None` for a face of zero length. They depend on the models only, so the detector builds
/// them once.
pub(crate) type ModelLines = Vec<Vec<Vec<Option<(Line, f64)>>>>;

/// See [`ModelLines`].
pub(crate) fn model_lines(stations: &[StationModel]) -> ModelLines {
    stations
        .iter()
        .map(|s| (0..s.markers.len()).map(|m| marker_lines(s, m)).collect())
        .collect()
}

/// Model face lines of one marker (line, length).
fn marker_lines(s: &StationModel, m: usize) -> Vec<Option<(Line, f64)>> {
    s.markers[m]
        .faces
        .iter()
        .map(|f| {
            direction(f.to - f.from).map(|d| {
                (
                    Line {
                        point: f.from,
                        direction: d,
                    },
                    f.length(),
                )
            })
        })
        .collect()
}

/// Whether two observations of the same station agree.
fn consistent(
    p: &DetectorParams,
    s: &StationModel,
    a: &MarkerObservation,
    b: &MarkerObservation,
) -> bool {
    let yaw_tol = p.marker_yaw_tol_deg.to_radians();
    if wrap_angle(a.yaw - b.yaw).abs() > yaw_tol {
        return false;
    }
    let ca = s.markers[a.marker].centre;
    let cb = s.markers[b.marker].centre;
    let model_spacing = (cb - ca).norm();
    let obs_spacing = (b.centre - a.centre).norm();
    if (model_spacing - obs_spacing).abs() > p.marker_spacing_tol_m {
        return false;
    }
    // Where a's pose puts b's centre (catches swapped legs), with the yaw allowance's lever.
    let predicted = a.pose * cb;
    (predicted - b.centre).norm() <= p.marker_spacing_tol_m + model_spacing * yaw_tol
}

/// Work buffers of the station fit and the report it fills, kept from scan to scan by the
/// caller (see [`crate::Workspace`]): once they have grown to the largest fit seen, fitting
/// allocates nothing.
#[derive(Debug, Default)]
pub struct FitScratch {
    /// The latest report.
    pub(crate) report: FitReport,
    /// The observations of the station being fitted: (scan, marker observation in it).
    obs: Vec<(usize, usize)>,
    /// The consistent group being grown, and the largest so far (indices into `obs`).
    group: Vec<usize>,
    best: Vec<usize>,
    gathered: Gathered,
    keep: Vec<bool>,
    assign: Vec<u8>,
    /// The normal matrix, residuals and σ of the latest iteration.
    last: Normal,
    /// The residual and σ buffers of the iteration being built; swapped with `last`'s.
    work: (Vec<f64>, Vec<f64>),
    /// The vectors of earlier fits, for the next ones.
    spare: Vec<FitVecs>,
}

/// Fits every station seen in `features`.
pub fn fit(p: &DetectorParams, stations: &[StationModel], features: &[&ScanFeatures]) -> FitReport {
    let mut scratch = FitScratch::default();
    fit_with(p, stations, &model_lines(stations), features, &mut scratch);
    std::mem::take(&mut scratch.report)
}

/// [`fit`] with the model lines of `stations` built beforehand and its buffers in `scratch`;
/// the report lives in `scratch` (its previous fits' vectors are reused).
pub(crate) fn fit_with<'s>(
    p: &DetectorParams,
    stations: &[StationModel],
    lines: &ModelLines,
    features: &[&ScanFeatures],
    scratch: &'s mut FitScratch,
) -> &'s FitReport {
    let sc = scratch;
    sc.spare.extend(sc.report.fits.drain(..).map(|f| FitVecs {
        markers: f.markers,
        scans: f.scans,
        faces: f.faces,
    }));
    sc.report.rejected.clear();
    for (si, s) in stations.iter().enumerate() {
        sc.obs.clear();
        sc.obs
            .extend(features.iter().enumerate().flat_map(|(k, f)| {
                f.markers
                    .iter()
                    .enumerate()
                    .filter(|(_, m)| m.station == si)
                    .map(move |(j, _)| (k, j))
            }));
        if sc.obs.is_empty() {
            continue;
        }
        let obs = |i: usize| &features[sc.obs[i].0].markers[sc.obs[i].1];
        // The largest mutually consistent group, seeded from each observation in turn.
        sc.best.clear();
        for seed in 0..sc.obs.len() {
            sc.group.clear();
            sc.group.push(seed);
            for j in 0..sc.obs.len() {
                if j != seed && sc.group.iter().all(|&g| consistent(p, s, obs(g), obs(j))) {
                    sc.group.push(j);
                }
            }
            if sc.group.len() > sc.best.len() {
                std::mem::swap(&mut sc.best, &mut sc.group);
            }
        }
        let n_obs = sc.obs.len();
        if n_obs > 1 && sc.best.len() * 2 <= n_obs {
            sc.report.rejected.push((
                si,
                FitRejection::Inconsistent {
                    observations: n_obs,
                    agreeing: sc.best.len(),
                },
            ));
            continue;
        }
        sc.gathered.out = sc.spare.pop().unwrap_or_default();
        match fit_station(p, s, si, &lines[si], features, sc) {
            Ok(f) => sc.report.fits.push(f),
            Err(r) => {
                sc.report.rejected.push((si, r));
                sc.spare.push(std::mem::take(&mut sc.gathered.out));
            }
        }
    }
    &sc.report
}

/// Fits station `s` (index `si`, model lines `lines`) to the group `sc.best` of the
/// observations `sc.obs`, with `sc.gathered.out` taken for the fit's vectors.
fn fit_station(
    p: &DetectorParams,
    s: &StationModel,
    si: usize,
    lines: &[Vec<Option<(Line, f64)>>],
    features: &[&ScanFeatures],
    sc: &mut FitScratch,
) -> Result<StationFit, FitRejection> {
    let FitScratch {
        obs,
        best: group,
        gathered,
        keep,
        assign,
        last,
        work,
        ..
    } = sc;
    gather(p, s, features, obs, group, gathered);
    let (k0, j0) = obs[group[0]];
    let init = procrustes(&gathered.pairs).unwrap_or(features[k0].markers[j0].pose);
    let mut x = Vector3::new(init.translation.x, init.translation.y, yaw_of(&init));
    keep.clear();
    keep.resize(gathered.points.len(), true);
    assign.clear();
    assign.resize(gathered.points.len(), 0);
    let mut trimmed = false;
    // Normal matrix, residuals and σ of the latest iteration: its step was below STEP_EPS,
    // so they stand for the converged pose without another pass over the points.
    last.0 = Matrix3::zeros();
    last.1.clear();
    last.2.clear();
    for round in 0..3 {
        if round == 2 && !trimmed {
            break;
        }
        // Round 0 only has to bring the pose close enough to pick up further faces; the
        // later rounds converge.
        let iterations = if round == 0 {
            p.max_iterations.min(ROUND0_ITERATIONS)
        } else {
            p.max_iterations
        };
        let step = GaussNewton {
            points: &gathered.points,
            keep,
            lines,
        };
        step.run(iterations, &mut x, assign, last, work)?;
        if round == 0 {
            grow_faces(p, s, features, &x, &last.0, gathered)?;
            keep.resize(gathered.points.len(), true);
            assign.resize(gathered.points.len(), 0);
        }
        if round == 1 {
            trimmed = trim(p, last, keep);
        }
    }
    gathered.out.scans.sort_unstable();
    accept(p, s, si, &x, last, keep, gathered)
}

/// Normal matrix, residuals and perpendicular σ of one Gauss-Newton iteration.
type Normal = (Matrix3<f64>, Vec<f64>, Vec<f64>);

/// Initial-guess correspondences (model point, observed point, weight).
type Pairs = Vec<(Point2<f64>, Point2<f64>, f64)>;

/// The vectors a [`StationFit`] keeps.
#[derive(Debug, Default)]
struct FitVecs {
    /// Markers that contributed (sorted, unique).
    markers: Vec<usize>,
    /// Scans that contributed (sorted, unique until faces are grown).
    scans: Vec<usize>,
    /// Coded faces used: (scan, face in the scan, marker, face in the marker).
    faces: Vec<(usize, usize, usize, usize)>,
}

/// The points of a station fit and where they came from.
#[derive(Debug, Default)]
struct Gathered {
    /// The points, in the order they joined.
    points: Vec<Obs>,
    /// Points already in the fit, over all scans (scan k's point i at `offsets[k] + i`): a
    /// corner point may belong to two coded faces.
    taken: Vec<bool>,
    /// Where each scan's points start in `taken`, and where the last ends.
    offsets: Vec<usize>,
    /// Correspondences for the initial pose.
    pairs: Pairs,
    /// What the fit keeps.
    out: FitVecs,
    /// Coded faces in no marker that joined the fit.
    extra_faces: usize,
}

/// The points of the group's marker observations, with midpoint and corner correspondences
/// for the initial pose, into `g` (all but `g.out`, which the caller supplies empty or not).
fn gather(
    p: &DetectorParams,
    s: &StationModel,
    features: &[&ScanFeatures],
    obs: &[(usize, usize)],
    group: &[usize],
    g: &mut Gathered,
) {
    g.points.clear();
    g.pairs.clear();
    g.extra_faces = 0;
    g.offsets.clear();
    g.offsets.push(0);
    let mut total = 0;
    for f in features {
        total += f.points.len();
        g.offsets.push(total);
    }
    g.taken.clear();
    g.taken.resize(total, false);
    g.out.markers.clear();
    g.out.scans.clear();
    g.out.faces.clear();
    for &gi in group {
        let (k, j) = obs[gi];
        let feat = features[k];
        let o = &feat.markers[j];
        g.out.markers.push(o.marker);
        g.out.scans.push(k);
        let model = &s.markers[o.marker];
        for of in &o.faces {
            let face = &feat.faces[of.face];
            let mf = &model.faces[of.model_face];
            // Initial-guess correspondences: face midpoints (their shortening is symmetric).
            g.pairs.push((
                nalgebra::center(&mf.from, &mf.to),
                nalgebra::center(&face.from, &face.to),
                face.length,
            ));
        }
        corner_pairs(feat, o, model, &mut g.pairs);
        let mask = o.faces.iter().fold(0u8, |m, of| {
            m | (1u8 << of.model_face.min(MAX_FACES_PER_MARKER - 1))
        });
        for of in &o.faces {
            add_face_points(p, g, k, feat, of.face, o.marker, mask);
            g.out.faces.push((k, of.face, o.marker, of.model_face));
        }
    }
    g.out.markers.sort_unstable();
    g.out.markers.dedup();
    g.out.scans.sort_unstable();
    g.out.scans.dedup();
}

/// Corners: observed line intersections against model line intersections, for every pair of
/// (observed line, model face) of marker observation `o` (of `feat`, marker model `model`).
fn corner_pairs(
    feat: &ScanFeatures,
    o: &MarkerObservation,
    model: &crate::model::MarkerModel,
    pairs: &mut Pairs,
) {
    let line_of =
        |of: &crate::marker::ObservedFace| (feat.faces[of.face].line, &model.faces[of.model_face]);
    for (a, ofa) in o.faces.iter().enumerate() {
        let (la, ma) = line_of(ofa);
        for ofb in &o.faces[a + 1..] {
            let (lb, mb) = line_of(ofb);
            let (Some(da), Some(db)) = (direction(ma.to - ma.from), direction(mb.to - mb.from))
            else {
                continue;
            };
            let mla = Line {
                point: ma.from,
                direction: da,
            };
            let mlb = Line {
                point: mb.from,
                direction: db,
            };
            if let (Some(xo), Some(xm)) = (la.intersect(&lb), mla.intersect(&mlb)) {
                pairs.push((xm, xo, 0.5 * (ma.length() + mb.length())));
            }
        }
    }
}

/// The points and model lines of one round of Gauss-Newton.
struct GaussNewton<'a> {
    points: &'a [Obs],
    keep: &'a [bool],
    lines: &'a [Vec<Option<(Line, f64)>>],
}

impl GaussNewton<'_> {
    /// Up to `iterations` steps from `x`; `last` is the normal matrix, residuals and σ of the
    /// latest iteration run (left alone if none is); `work` holds the buffers of the
    /// iteration being built.
    fn run(
        &self,
        iterations: usize,
        x: &mut Vector3<f64>,
        assign: &mut [u8],
        last: &mut Normal,
        (res, sig): &mut (Vec<f64>, Vec<f64>),
    ) -> Result<(), FitRejection> {
        for it in 0..iterations {
            let refresh = it < ASSOC_ITERATIONS;
            let (h, g) = normal_equations(
                self.points,
                self.keep,
                self.lines,
                x,
                assign,
                refresh,
                (res, sig),
            );
            let Some(chol) = h.cholesky() else {
                return Err(FitRejection::Degenerate { eigenvalue: 0.0 });
            };
            let step = -chol.solve(&g);
            *x += step;
            last.0 = h;
            std::mem::swap(&mut last.1, res);
            std::mem::swap(&mut last.2, sig);
            if step.x.hypot(step.y) < STEP_EPS && step.z.abs() < STEP_EPS {
                break;
            }
        }
        Ok(())
    }
}

/// Coded faces that made no marker (e.g. the far leg's front face when its side is hidden)
/// but sit on a model face under the first-round pose `x` join the fit: they carry the
/// longest lever arm. `h` is that round's normal matrix.
fn grow_faces(
    p: &DetectorParams,
    s: &StationModel,
    features: &[&ScanFeatures],
    x: &Vector3<f64>,
    h: &Matrix3<f64>,
    g: &mut Gathered,
) -> Result<(), FitRejection> {
    let t = pose(x.x, x.y, x.z);
    let Some(cov) = h.try_inverse() else {
        return Err(FitRejection::Degenerate { eigenvalue: 0.0 });
    };
    // The allowance grows with how far this pose may be off at the face: GROW_SIGMA_K
    // standard deviations of the model face midpoint under the pose covariance.
    let spread = |mf: &crate::model::FaceModel| {
        let c = nalgebra::center(&mf.from, &mf.to);
        let j = crate::geometry::point_jacobian(x.z, &c);
        let pos = (j * cov * j.transpose()).trace().max(0.0).sqrt();
        let ang = cov[(2, 2)].max(0.0).sqrt();
        (
            p.corner_tol_m + GROW_SIGMA_K * pos,
            p.angle_tol_deg.to_radians() + GROW_SIGMA_K * ang,
        )
    };
    for (k, feat) in features.iter().enumerate() {
        for (fi, f) in feat.faces.iter().enumerate() {
            if f.assignment.is_some() {
                continue;
            }
            let hit = s.markers.iter().enumerate().find_map(|(mi, m)| {
                m.faces.iter().enumerate().find_map(|(fk, mf)| {
                    [false, true]
                        .into_iter()
                        .filter(|&o| if o { f.reversed_code } else { f.code } == mf.code)
                        .find_map(|o| {
                            let (tol, atol) = spread(mf);
                            face_misfit_tol(&t, f, o, mf, tol, atol)
                        })
                        .map(|_| (mi, fk))
                })
            });
            if let Some((mi, fk)) = hit {
                let mask = 1u8 << fk.min(MAX_FACES_PER_MARKER - 1);
                add_face_points(p, g, k, feat, fi, mi, mask);
                g.out.faces.push((k, fi, mi, fk));
                g.extra_faces += 1;
                if !g.out.scans.contains(&k) {
                    g.out.scans.push(k);
                }
            }
        }
    }
    Ok(())
}

/// Drops the kept points whose residual in `last` exceeds `outlier_sigma_k`·σ plus the tape
/// bias; true if any was dropped.
fn trim(p: &DetectorParams, last: &Normal, keep: &mut [bool]) -> bool {
    let (_, res, sig) = last;
    let mut trimmed = false;
    for (i, r) in res.iter().enumerate() {
        if keep[i] && r.abs() > p.outlier_sigma_k * sig[i] + p.tape_bias_m {
            keep[i] = false;
            trimmed = true;
        }
    }
    trimmed
}

/// The fit at the converged pose `x` (with its normal matrix and residuals `last`) if it has
/// enough points, is well conditioned and its RMS residual is small enough; it takes
/// `gathered.out`.
fn accept(
    p: &DetectorParams,
    s: &StationModel,
    si: usize,
    x: &Vector3<f64>,
    last: &Normal,
    keep: &[bool],
    gathered: &mut Gathered,
) -> Result<StationFit, FitRejection> {
    let (h, res, _) = last;
    let h = *h;
    let n = keep.iter().filter(|k| **k).count();
    if n < p.min_fit_points {
        return Err(FitRejection::TooFewPoints {
            points: n,
            min: p.min_fit_points,
        });
    }
    // Scale-free conditioning test on the correlation form of the normal matrix.
    let d = Vector3::new(h[(0, 0)], h[(1, 1)], h[(2, 2)]);
    if d.iter().any(|v| v.is_nan() || *v <= 0.0) {
        return Err(FitRejection::Degenerate { eigenvalue: 0.0 });
    }
    let scale = Matrix3::from_diagonal(&d.map(|v| 1.0 / v.sqrt()));
    let corr = scale * h * scale;
    let min_eig = SymmetricEigen::new(corr).eigenvalues.min();
    if min_eig.is_nan() || min_eig <= DEGENERATE_EPS {
        return Err(FitRejection::Degenerate {
            eigenvalue: min_eig,
        });
    }
    let covariance = h.try_inverse().ok_or(FitRejection::Degenerate {
        eigenvalue: min_eig,
    })?;
    let ss: f64 = res
        .iter()
        .zip(keep)
        .filter(|(_, k)| **k)
        .map(|(r, _)| r * r)
        .sum();
    let rms = (ss / n as f64).sqrt();
    if rms.is_nan() || rms > p.max_rms_m {
        return Err(FitRejection::Residual {
            rms,
            max: p.max_rms_m,
        });
    }
    let station_pose = pose(x.x, x.y, wrap_angle(x.z));
    let out = std::mem::take(&mut gathered.out);
    Ok(StationFit {
        station: si,
        markers: out.markers,
        pose: station_pose,
        rms,
        points: n,
        dock: station_pose * s.dock,
        covariance,
        scans: out.scans,
        extra_faces: gathered.extra_faces,
        faces: out.faces,
    })
}

/// Builds JᵀWJ and JᵀWr at pose `x`. Each point belongs to the face of its marker that its
/// beam hits first under this pose (the beam direction is exact, only the range is noisy),
/// falling back to the nearest face; choosing the nearest face instead would hand the
/// points next to a corner to the wrong face, always on the same side, and bias the fit.
/// Each residual is weighted by its perpendicular noise σ(range)·|cos incidence|.
/// Returns (H, g) and fills `res` and `sig` with the residual and perpendicular σ of every
/// point.
#[allow(clippy::too_many_arguments)] // Private, one caller; the buffers are reused per step.
fn normal_equations(
    points: &[Obs],
    keep: &[bool],
    lines: &[Vec<Option<(Line, f64)>>],
    x: &Vector3<f64>,
    assign: &mut [u8],
    refresh: bool,
    (res, sig): (&mut Vec<f64>, &mut Vec<f64>),
) -> (Matrix3<f64>, Vector3<f64>) {
    let (s, c) = x.z.sin_cos();
    let to_model =
        |v: nalgebra::Vector2<f64>| nalgebra::Vector2::new(c * v.x + s * v.y, -s * v.x + c * v.y);
    // JᵀWJ is symmetric: only its upper triangle is summed (h[(a, b)] and h[(b, a)] would add
    // the same products j_a·j_b·w), and mirrored at the end.
    let mut h = Matrix3::zeros();
    let mut g = Vector3::zeros();
    // Sized once and written by index: no capacity check per point.
    res.clear();
    sig.clear();
    res.resize(points.len(), 0.0);
    sig.resize(points.len(), 0.0);
    // What depends on the face and the pose only, for the face of the previous point (a face's
    // points come one after another): (marker, face) and its terms, `None` without a line.
    let mut face: Option<((usize, u8), Option<FaceTerms>)> = None;
    // The usable faces of the previous point's marker as seen from its scanner (the points
    // of a face, and of a scan, come one after another): marker, face mask, scanner.
    let mut rays = RayFaces::default();
    // Zipped rather than indexed: no bounds checks per point.
    let outs = assign.iter_mut().zip(res.iter_mut().zip(sig.iter_mut()));
    for ((o, &k), (a, (res_i, sig_i))) in points.iter().zip(keep).zip(outs) {
        // A point left out (only after trimming) needs no correspondence, residual or σ: they
        // are read for the kept points only.
        if !k {
            continue;
        }
        // Model-frame position q = Rᵀ (p − t) and beam direction.
        let v = o.p.coords - x.xy();
        let q = Point2::from(to_model(v));
        // Rotating a unit vector keeps it unit: no renormalisation needed.
        let beam = o
            .beam
            .map(|b| nalgebra::Unit::new_unchecked(to_model(b.into_inner())));
        if refresh {
            let faces = rays.for_obs(lines, o, || Point2::from(to_model(o.o.coords - x.xy())));
            if let Some(fi) = correspondence(faces, &q, beam) {
                *a = fi as u8;
            }
        }
        let key = (o.marker, *a);
        let terms = match face {
            Some((at, t)) if at == key => t,
            _ => {
                let t = lines[o.marker]
                    .get(key.1 as usize)
                    .and_then(|f| f.as_ref())
                    .map(|(l, _)| FaceTerms::new(l, s, c));
                face = Some((key, t));
                t
            }
        };
        let Some(t) = terms else {
            *sig_i = o.sigma_r;
            continue;
        };
        let n = t.normal;
        let r = n.dot(&(q - t.point));
        let cos = beam.map(|b| n.dot(&b).abs()).unwrap_or(1.0);
        let sigma = o.sigma_r * cos.clamp(MIN_COS_WEIGHT, 1.0);
        *res_i = r;
        *sig_i = sigma;
        let w = 1.0 / (sigma * sigma);
        // ∂r/∂θ = nᵀ (dRᵀ/dθ) v with dRᵀ/dθ = [[−s, c], [−c, −s]], which is (q.y, −q.x): the
        // same products as q's, so the same bits (negation is exact).
        let dq = nalgebra::Vector2::new(q.y, -q.x);
        let j = Vector3::new(t.j0, t.j1, n.dot(&dq));
        h[(0, 0)] += t.j0 * t.j0 * w;
        h[(0, 1)] += t.j0 * t.j1 * w;
        h[(0, 2)] += j[0] * j[2] * w;
        h[(1, 1)] += t.j1 * t.j1 * w;
        h[(1, 2)] += j[1] * j[2] * w;
        h[(2, 2)] += j[2] * j[2] * w;
        g += j * (w * r);
    }
    h[(1, 0)] = h[(0, 1)];
    h[(2, 0)] = h[(0, 2)];
    h[(2, 1)] = h[(1, 2)];
    (h, g)
}

/// What a point's terms in the normal equations take from its face alone, at one pose.
#[derive(Clone, Copy, Debug)]
struct FaceTerms {
    /// The face line's normal and point (model frame).
    normal: nalgebra::Vector2<f64>,
    point: Point2<f64>,
    /// ∂r/∂t = −(R n)ᵀ, the translation part of the point's Jacobian row.
    j0: f64,
    j1: f64,
}

impl FaceTerms {
    /// The terms of face line `l` at a pose of yaw sin `s`, cos `c`.
    fn new(l: &Line, s: f64, c: f64) -> FaceTerms {
        let n = l.normal();
        let rn = nalgebra::Vector2::new(c * n.x - s * n.y, s * n.x + c * n.y);
        let (j0, j1) = (-rn.x, -rn.y);
        FaceTerms {
            normal: n,
            point: l.point,
            j0,
            j1,
        }
    }
}

/// A usable face of a marker (its bit is in the point's mask and it has a model line) with
/// what the ray test needs of it that depends on the scanner only, not on the point.
#[derive(Clone, Copy, Debug)]
struct FaceRay {
    /// Its index among the marker's faces.
    fi: usize,
    line: Line,
    len: f64,
    /// w = line.point − origin, and w × d.
    w: nalgebra::Vector2<f64>,
    w_cross_d: f64,
}

/// The usable faces of one marker seen from one scanner (model frame), made again when the
/// marker, the face mask or the scanner changes from one point to the next.
#[derive(Debug, Default)]
struct RayFaces {
    /// (marker, mask, scanner in base_link) they were made for.
    key: Option<(usize, u8, Point2<f64>)>,
    faces: [Option<FaceRay>; MAX_FACES_PER_MARKER],
    len: usize,
}

impl RayFaces {
    /// The usable faces of `o`'s marker seen from its scanner, `from()` in the model frame;
    /// made again unless the last call was for the same marker, mask and scanner.
    fn for_obs(
        &mut self,
        lines: &[Vec<Option<(Line, f64)>>],
        o: &Obs,
        from: impl FnOnce() -> Point2<f64>,
    ) -> impl Iterator<Item = &FaceRay> + Clone {
        let key = (o.marker, o.mask, o.o);
        if self.key != Some(key) {
            self.set(&lines[o.marker], o.mask, &from());
            self.key = Some(key);
        }
        self.faces()
    }

    /// The faces of `faces` whose bit is in `mask`, seen from `origin`.
    fn set(&mut self, faces: &[Option<(Line, f64)>], mask: u8, origin: &Point2<f64>) {
        self.len = 0;
        let usable = faces
            .iter()
            .enumerate()
            .filter(|&(fi, _)| fi < MAX_FACES_PER_MARKER && mask & (1u8 << fi) != 0)
            .filter_map(|(fi, face)| face.as_ref().map(|(l, len)| (fi, l, *len)));
        for (fi, l, len) in usable {
            let w = l.point - origin;
            self.faces[self.len] = Some(FaceRay {
                fi,
                line: *l,
                len,
                w,
                w_cross_d: w.perp(&l.direction),
            });
            self.len += 1;
        }
    }

    fn faces(&self) -> impl Iterator<Item = &FaceRay> + Clone {
        self.faces[..self.len].iter().flatten()
    }
}

/// The face (of one marker's usable `faces`, seen from the point's scanner) that a point's
/// beam hits first under the current pose, in the model frame: point `q`, beam `beam`.
/// Without a hit, the face nearest to `q`, computed only then.
fn correspondence<'a>(
    faces: impl Iterator<Item = &'a FaceRay> + Clone,
    q: &Point2<f64>,
    beam: Option<nalgebra::Unit<nalgebra::Vector2<f64>>>,
) -> Option<usize> {
    if let Some(b) = beam {
        let b = b.into_inner();
        let mut hit: Option<(u8, f64, usize)> = None;
        for f in faces.clone() {
            // The ray origin + t·b meets the face's line l.point + u·d where t = (w × d) / c
            // and u = (w × b) / c, with w = l.point − origin and c = b × d (the
            // `Line::intersect` of the ray and the face, solved for both coordinates). Both
            // are tested scaled by |c|, so only a face the ray hits costs a division.
            let d = f.line.direction.into_inner();
            let c = b.perp(&d);
            if c.abs() < PARALLEL_EPS {
                continue;
            }
            let ac = c.abs();
            let (su, st) = (f.w.perp(&b) * c.signum(), f.w_cross_d * c.signum());
            let len = f.len;
            // In front of the scanner, and within the margin of the face's extent.
            if !(st > 0.0 && su >= -RAY_MARGIN_M * ac && su <= (len + RAY_MARGIN_M) * ac) {
                continue;
            }
            // A hit inside the face beats one in the margin: at a corner the beam that just
            // misses one face's end does hit the other face.
            let rank = if su >= 0.0 && su <= len * ac { 0 } else { 1 };
            let range = st / ac;
            if hit.is_none_or(|h| (rank, range) < (h.0, h.1)) {
                hit = Some((rank, range, f.fi));
            }
        }
        if let Some(h) = hit {
            return Some(h.2);
        }
    }
    let mut near: Option<(f64, usize)> = None;
    for f in faces {
        let t = f.line.along(q).clamp(0.0, f.len);
        let dist = (q - f.line.at(t)).norm();
        if near.is_none_or(|b| dist < b.0) {
            near = Some((dist, f.fi));
        }
    }
    near.map(|n| n.1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The correspondence as it was decided before its division-free form: through
    /// `Line::intersect` of the beam's ray with each face, then the hit's coordinates.
    fn by_intersection(
        faces: &[Option<(Line, f64)>],
        b: nalgebra::Unit<nalgebra::Vector2<f64>>,
        origin: &Point2<f64>,
    ) -> (Option<usize>, f64) {
        let ray = Line {
            point: *origin,
            direction: b,
        };
        let mut hit: Option<(u8, f64, usize)> = None;
        // How near any decision of this case is to its boundary (m).
        let mut margin = f64::INFINITY;
        for (fi, (l, len)) in faces
            .iter()
            .enumerate()
            .filter_map(|(i, f)| Some((i, f.as_ref()?)))
        {
            let Some(xp) = ray.intersect(l) else { continue };
            let (along, range) = (l.along(&xp), ray.along(&xp));
            for edge in [0.0, *len, -RAY_MARGIN_M, len + RAY_MARGIN_M] {
                margin = margin.min((along - edge).abs());
            }
            margin = margin.min(range.abs());
            let inside = along >= 0.0 && along <= *len;
            let in_margin = along >= -RAY_MARGIN_M && along <= len + RAY_MARGIN_M;
            let rank = if inside { 0 } else { 1 };
            if range > 0.0 && in_margin {
                if let Some(h) = hit.filter(|h| h.0 == rank) {
                    margin = margin.min((range - h.1).abs());
                }
                if hit.is_none_or(|h| (rank, range) < (h.0, h.1)) {
                    hit = Some((rank, range, fi));
                }
            }
        }
        (hit.map(|h| h.2), margin)
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]

        /// The division-free test picks the face the intersection picks, for beams aimed at
        /// a random point near a random face of an L, except within 1e-9 m of a decision's
        /// edge (where rounding may decide either way).
        #[test]
        fn the_hit_face_is_the_one_the_intersection_gives(
            corner in (-1.0f64..1.0, -1.0f64..1.0),
            yaw in -3.2f64..3.2,
            opening in 1.2f64..2.0,
            lens in (0.05f64..0.4, 0.05f64..0.4),
            from in (-4.0f64..4.0, -4.0f64..4.0),
            aim in (0usize..2, -0.1f64..1.1, -0.05f64..0.05),
        ) {
            let c = Point2::new(corner.0, corner.1);
            let face = |a: f64, len: f64| {
                let d = nalgebra::Unit::new_normalize(nalgebra::Vector2::new(a.cos(), a.sin()));
                Some((Line { point: c, direction: d }, len))
            };
            let faces = vec![face(yaw, lens.0), face(yaw + opening, lens.1)];
            let (l, len) = faces[aim.0].unwrap();
            let target = l.at(aim.1 * len) + l.normal() * aim.2;
            let origin = Point2::new(from.0, from.1);
            let Some(b) = direction(target - origin) else { return Ok(()) };
            let (want, margin) = by_intersection(&faces, b, &origin);
            prop_assume!(margin > 1e-9);
            let mut rays = RayFaces::default();
            rays.set(&faces, 0b11, &origin);
            let got = correspondence(rays.faces(), &target, Some(b));
            // Without a hit both fall back to the nearest face.
            let want = want.or_else(|| correspondence(rays.faces(), &target, None));
            prop_assert_eq!(got, want);
        }
    }
}
