//! Tape range bias, measured from the coded faces themselves.
//!
//! Reflective tape reads a few millimetres long on SICK safety scanners (device- and
//! incidence-dependent). A coded face whose code has both 0 and 1 bits (5 = 101 and 2 = 010 on
//! the paper's station) holds the measurement: its tape and paper sub-faces lie on one plane,
//! so the tape points' offset along their beams from the line through the paper points is the
//! bias. [`face_sample`] measures it on one face (the maximum-likelihood fit of the measured
//! ranges: one line for all points, the tape points' ranges longer by the unknown bias; its
//! error is this face's Cramér-Rao bound for a free line, σ·√(1/tape + 1/paper)); a
//! [`TapeBiasEstimator`] combines the faces of many scans robustly, in bins of incidence, and
//! gives the [`TapeCorrection`] the station fit subtracts from tape points.
//!
//! Pure: no clock, no state beyond the estimator's bounded windows.

use std::collections::VecDeque;

use nalgebra::{Point2, Vector2};

use crate::code::CodedFace;
use crate::geometry::{Line, Moments, direction};
use crate::{ScanFeatures, Threshold};

/// Incidence bins (degrees between the beam and the face normal) the estimate is kept in: real
/// tape's bias may grow towards grazing incidence, so each bin has its own estimate.
pub const INCIDENCE_BINS_DEG: [f64; 5] = [0.0, 30.0, 50.0, 65.0, 90.0];

/// Number of incidence bins.
pub const BINS: usize = INCIDENCE_BINS_DEG.len() - 1;

/// Face samples kept per bin: about 8 s of one scanner at 33 Hz with two mixed-code faces in
/// view; older ones drop out, so the estimate follows a change of tape or device. A face's
/// sample scatters by about 2 mm at 2 m, so the window bounds the estimate's standard error at
/// about 0.09 mm (128 samples, as before, left 0.18 mm, the size of the pose noise).
pub const WINDOW: usize = 512;

/// Face samples a bin (or the whole estimate) needs before it is used: with fewer, the robust
/// cut and the scatter-based error are themselves unreliable (at 3.5 m, with 6, one run in 8
/// applied an estimate of tape that had no bias).
pub const MIN_FACES: usize = 10;

/// An estimate whose standard error is below this (m) with at least [`MIN_FACES`] faces is
/// reported as converged: a tenth of the per-scan noise of the station pose.
pub const CONVERGED_STD_M: f64 = 0.0003;

/// Standard errors an estimate must lie from zero before it is applied. With tape that has no
/// bias the estimate's own noise then moves the fit in only 0.3 % of scans, and a systematic
/// error of the face samples (below) stays unapplied until the window's error is a third of
/// it. 2σ applied it in about half the runs at 2 m and moved the station by −0.16 ± 0.24 mm
/// there.
pub const SIGNIFICANCE: f64 = 3.0;

/// Estimates smaller than this (m) are not applied, however precise. The face samples of the
/// fake scanner's example station carry small systematic errors: +0.09 ± 0.04 mm on the left
/// leg's side face (code 5) at 2 m, +0.04 ± 0.02 mm at 1.3 m (40 seeds, `cargo run --release
/// -p dock-study --example tape_faces -- 40`; not the mixed pixels, not the tape bias, not
/// the beams' place on the face), which a window of 512 faces would otherwise make
/// "significant" and subtract from tape that has no bias. Half a millimetre left uncorrected
/// moves the station by less than that.
pub const MIN_APPLIED_M: f64 = 0.0005;

/// Points of each kind (tape, paper) a face needs, away from sub-face boundaries: two, so a
/// 7 cm sub-face at 3.5 m and 77° (2–3 beams) still counts; such a face's sample is noisy
/// (3.4 mm) but its predicted variance weighs it accordingly.
pub const MIN_POINTS_PER_KIND: usize = 2;

/// Points this close to a sub-face boundary or face end (m, plus
/// [`LAYOUT_MARGIN_SPACINGS`] beam spacings) are left out: a beam whose footprint straddles
/// tape and paper returns a blend of both.
pub const BOUNDARY_MARGIN_M: f64 = 0.002;

/// Beam spacings added to [`BOUNDARY_MARGIN_M`]. Every point left out costs precision (at 2 m
/// a face of 0.21 m seen at 73° has 19 beams, and the per-face error goes as
/// √(1/paper + 1/tape)): half a spacing at boundaries and one and a half at the face ends kept
/// 13 of them (per-face σ 2.1 mm on the fake scanner), a quarter everywhere keeps 16 (1.9 mm);
/// the points' reflectivity already rejects those on the wrong side of a misplaced boundary.
pub const LAYOUT_MARGIN_SPACINGS: f64 = 0.25;

/// Faces seen more obliquely than this (deg) are not used: the footprint spreads along the
/// face and the along-beam offset is poorly observed from the perpendicular one. 80° keeps the
/// inner side faces of the example station up to 3.5 m (77° there).
pub const MAX_INCIDENCE_DEG: f64 = 80.0;

/// Samples beyond this (m) are not tape bias but a misread face; they are dropped.
pub const MAX_PLAUSIBLE_BIAS_M: f64 = 0.05;

/// Iterations of the joint fit: each refits the line with the tape points moved back by the
/// current bias; two leave micrometres, three are cheap.
const ITERATIONS: usize = 3;

/// One face's measurement of the tape bias.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TapeSample {
    /// Range the tape adds, along the beam (m; positive = reads long).
    pub bias: f64,
    /// Its standard error as the noise model predicts it (m; the detector's range σ at each
    /// point, projected on the face normal), independent of this face's residuals so that
    /// weighting by it does not favour faces whose noise happened to be small.
    pub std: f64,
    /// Mean incidence of the tape points (rad, 0 = head-on).
    pub incidence: f64,
    /// Mean range of the face's points (m).
    pub range: f64,
    /// Points used (tape and paper).
    pub points: usize,
}

/// A face point with its beam direction and kind.
#[derive(Debug)]
struct FacePoint {
    p: Point2<f64>,
    u: Vector2<f64>,
    tape: bool,
    range: f64,
    /// The point's weight in [`range_fit`], 1/σ² of its range noise (σ in m, along the beam,
    /// from the detector's noise model).
    weight: f64,
    /// The measured range from the scanner along `u` (m).
    rho: f64,
}

/// The tape bias one coded face shows, if its code has both bits and enough points of each
/// kind away from the sub-face boundaries. The sub-faces are those the code was read with: the
/// model face's length laid centred on the observed extent, bit `bits-1` at `from`.
pub fn face_sample(
    feat: &ScanFeatures,
    face: &CodedFace,
    bits: u32,
    sigma: &dyn Fn(f64) -> f64,
) -> Option<TapeSample> {
    face_sample_with(feat, face, bits, sigma, &mut FaceScratch::default())
}

/// The work buffers of one face's sample ([`face_sample`]), reused face after face.
#[derive(Debug, Default)]
struct FaceScratch {
    /// Where each beam crosses the face's line, and its direction.
    along: Vec<Option<(f64, Vector2<f64>)>>,
    /// The face's points, then those the robust fit kept.
    points: Vec<FacePoint>,
    /// The points' residuals about the first fit.
    residuals: Vec<f64>,
    /// Residuals, then their deviations, sorted for their medians.
    sorted: Vec<f64>,
}

/// The work buffers of the tape-bias samples of a scan
/// ([`crate::Detector::tape_samples_with`]), kept in the detector's [`crate::Workspace`]: in
/// steady state neither allocates. What they held before never changes a result.
#[derive(Debug, Default)]
pub struct TapeScratch {
    face: FaceScratch,
    /// The scan's samples ([`crate::Detector::tape_samples_with`]).
    pub(crate) samples: Vec<TapeSample>,
}

/// [`face_sample`] with its buffers in `ws`.
fn face_sample_with(
    feat: &ScanFeatures,
    face: &CodedFace,
    bits: u32,
    sigma: &dyn Fn(f64) -> f64,
    ws: &mut FaceScratch,
) -> Option<TapeSample> {
    let all = (1u32 << bits) - 1;
    if bits == 0 || face.code == 0 || face.code == all {
        return None;
    }
    face_points(feat, face, bits, sigma, &mut ws.along, &mut ws.points)?;
    let (bias, std, normal, tape) = robust_fit(&mut ws.points, &mut ws.residuals, &mut ws.sorted)?;
    let pts = &ws.points;
    let cos = pts
        .iter()
        .filter(|q| q.tape)
        .map(|q| normal.dot(&q.u).abs())
        .sum::<f64>()
        / tape as f64;
    let incidence = cos.clamp(0.0, 1.0).acos();
    if incidence > MAX_INCIDENCE_DEG.to_radians() || bias.abs() > MAX_PLAUSIBLE_BIAS_M {
        return None;
    }
    Some(TapeSample {
        bias,
        std,
        incidence,
        range: pts.iter().map(|q| q.range).sum::<f64>() / pts.len() as f64,
        points: pts.len(),
    })
}

/// The face's points away from sub-face boundaries, each marked tape or paper by its
/// sub-face's bit, into `out` (`along` is a work buffer).
fn face_points(
    feat: &ScanFeatures,
    face: &CodedFace,
    bits: u32,
    sigma: &dyn Fn(f64) -> f64,
    along: &mut Vec<Option<(f64, Vector2<f64>)>>,
    out: &mut Vec<FacePoint>,
) -> Option<()> {
    out.clear();
    let len = face.model_length;
    let w = len / f64::from(bits);
    if w.is_nan() || w <= 0.0 {
        return None;
    }
    let pts = feat.points.get(face.point_range.clone())?;
    // Where each beam crosses the face's line, along the line: a point's place on the face from
    // its beam's direction alone. Its measured range moves it along the face by e·sin θ (at 73°
    // nearly the whole range error e), so selecting points by their measured position (the
    // margins and the sub-face test below) would select on the noise and on the tape bias
    // itself: that left +0.1…+0.3 mm in the samples at 2–3.5 m and 53–77°.
    along.clear();
    along.extend(pts.iter().map(|q| {
        let u = direction(q.position - feat.scanner)?;
        let ray = Line {
            point: feat.scanner,
            direction: u,
        };
        let x = face.line.intersect(&ray)?;
        Some((face.line.along(&x), u.into_inner()))
    }));
    let (lo, hi) = along
        .iter()
        .flatten()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &(t, _)| {
            (lo.min(t), hi.max(t))
        });
    if lo > hi {
        return None;
    }
    // The model length laid centred on the beams' extent, bit `bits-1` at the `from` end (the
    // face line runs from `from` to `to`).
    let start = 0.5 * (lo + hi) - 0.5 * len;
    // The same margin at sub-face boundaries and at the face's ends: a point on the wrong side
    // of a misplaced boundary is caught by its reflectivity below, and a mixed pixel at a face
    // end (a blend of the face and what lies behind its edge) by the robust fit's residual cut.
    let margin = BOUNDARY_MARGIN_M + LAYOUT_MARGIN_SPACINGS * face.spacing;
    // The first and last beam of the face are left out whatever their place: whether the
    // segmenter gave a beam next to a corner or an edge to this face or to its neighbour
    // depends on that beam's noise (at the corner of the example's left leg, where tape meets
    // tape, it kept the ones reading long: +0.11 mm on code 5 at 2 m).
    let inner = 1..pts.len().saturating_sub(1);
    for (q, a) in pts
        .iter()
        .zip(along.iter())
        .take(inner.end)
        .skip(inner.start)
    {
        let Some((t, u)) = *a else {
            continue;
        };
        let s = t - start;
        let k = (s / w).floor();
        if !(0.0..f64::from(bits)).contains(&k) {
            continue;
        }
        let into = s - k * w;
        if into < margin || w - into < margin {
            continue;
        }
        // The point's own reflectivity must agree with its sub-face's bit: where the laid-out
        // sub-faces are a little off the tape's real edges, the point is left out rather than
        // counted on the wrong side.
        let tape = (face.code >> (bits - 1 - k as u32)) & 1 == 1;
        if on_tape(feat.threshold, q.reflectivity, q.reflector) != tape {
            continue;
        }
        out.push(FacePoint {
            p: q.position,
            u,
            tape,
            range: q.range,
            weight: {
                let s = sigma(q.range);
                1.0 / (s * s)
            },
            rho: u.dot(&(q.position - feat.scanner)),
        });
    }
    Some(())
}

/// Enough points of each kind?
fn enough(pts: &[FacePoint]) -> Option<usize> {
    let tape = pts.iter().filter(|q| q.tape).count();
    (tape >= MIN_POINTS_PER_KIND && pts.len() - tape >= MIN_POINTS_PER_KIND).then_some(tape)
}

/// [`joint_fit`], then again without the points whose residual exceeds three robust σ (a
/// mixed pixel that joined the face, a speckle): returns the bias, its standard error, the
/// normal, and how many of the points kept (left in `pts`) are tape. `r` and `sorted` are work
/// buffers.
fn robust_fit(
    pts: &mut Vec<FacePoint>,
    r: &mut Vec<f64>,
    sorted: &mut Vec<f64>,
) -> Option<(f64, f64, Vector2<f64>, usize)> {
    enough(pts)?;
    let (b, n) = joint_fit(pts)?;
    let residual = |q: &FacePoint, c: f64| {
        let w = if q.tape { n.dot(&q.u) } else { 0.0 };
        n.dot(&q.p.coords) - c - b * w
    };
    r.clear();
    r.extend(pts.iter().map(|q| residual(q, 0.0)));
    let c = median(sorted, r.iter().copied());
    r.iter_mut().for_each(|x| *x -= c);
    let cut = (3.0 * 1.4826 * median(sorted, r.iter().map(|x| x.abs()))).max(0.001);
    let mut k = 0;
    pts.retain(|_| {
        let keep = r[k].abs() <= cut;
        k += 1;
        keep
    });
    let tape = enough(pts)?;
    let (b, n) = joint_fit(pts)?;
    let (bias, std, normal) = range_fit(pts, b, n)?;
    Some((bias, std, normal, tape))
}

/// The element at `len / 2` of `values` sorted by `total_cmp` (the upper median), selected in
/// `buf`: equal f64 have the same bits, so this is the very value a sort gives; `values` is
/// not empty.
fn median(buf: &mut Vec<f64>, values: impl Iterator<Item = f64>) -> f64 {
    buf.clear();
    buf.extend(values);
    let mid = buf.len() / 2;
    *buf.select_nth_unstable_by(mid, f64::total_cmp).1
}

/// Gauss-Newton steps of [`range_fit`]: it starts from [`joint_fit`]'s answer, a few
/// micrometres away; two steps leave nanometres.
const RANGE_FIT_STEPS: usize = 3;

/// The maximum-likelihood fit for range noise: the line `n·x = c` (x from the scanner) and `b`
/// minimizing Σ ((ρᵢ − c / (n·uᵢ) − b·tapeᵢ) / σᵢ)², the measured ranges against the ranges the
/// line and the bias predict along each beam. [`joint_fit`]'s total least squares measures
/// perpendicular distances, whose noise σ·(n·u) depends on the normal itself: at 75° it
/// tilts the line towards the beams (an errors-in-variables bias of about σ²·sin θ cos θ /
/// (L²/12), 1 mrad for a 0.21 m face at 2 m), and that tilt, with the unequal point counts of
/// the sub-faces, left +0.1…+0.2 mm in the samples at 2 m. Returns the bias, its standard
/// error from the inverse of the normal matrix (the Cramér-Rao bound of this face for the
/// detector's noise model) and the normal.
fn range_fit(pts: &[FacePoint], b0: f64, n0: Vector2<f64>) -> Option<(f64, f64, Vector2<f64>)> {
    use nalgebra::{Matrix3, Vector3};
    let cos_of = |phi: f64, u: &Vector2<f64>| phi.cos() * u.x + phi.sin() * u.y;
    // Orient the normal away from the scanner so that c > 0 and n·u > 0.
    let n0 = if pts.iter().map(|q| n0.dot(&q.u)).sum::<f64>() < 0.0 {
        -n0
    } else {
        n0
    };
    let mut phi = n0.y.atan2(n0.x);
    let paper = pts.iter().filter(|q| !q.tape);
    let (sc, k) = paper.fold((0.0, 0.0), |(s, k), q| (s + q.rho * n0.dot(&q.u), k + 1.0));
    let (mut c, mut b) = (sc / k, b0);
    let mut cov = Matrix3::zeros();
    for _ in 0..RANGE_FIT_STEPS {
        let (mut h, mut g) = (Matrix3::<f64>::zeros(), Vector3::<f64>::zeros());
        for q in pts {
            let nu = cos_of(phi, &q.u);
            if nu < 1e-3 {
                return None;
            }
            let tu = -phi.sin() * q.u.x + phi.cos() * q.u.y;
            let t = if q.tape { 1.0 } else { 0.0 };
            let r = q.rho - c / nu - b * t;
            // d(model)/d(φ, c, b) of the predicted range c/(n·u) + b·tape.
            let j = Vector3::new(-c * tu / (nu * nu), 1.0 / nu, t);
            let w = q.weight;
            // JᵀWJ is symmetric: its upper triangle is summed (the same products j_a·j_b·w
            // as the lower's) and mirrored after the points.
            for a in 0..3 {
                for b in a..3 {
                    h[(a, b)] += j[a] * j[b] * w;
                }
            }
            g += j * (r * w);
        }
        for a in 1..3 {
            for b in 0..a {
                h[(a, b)] = h[(b, a)];
            }
        }
        cov = h.try_inverse()?;
        let step = cov * g;
        phi += step.x;
        c += step.y;
        b += step.z;
    }
    let std = cov[(2, 2)].max(0.0).sqrt();
    (b.is_finite() && std.is_finite()).then_some((b, std, Vector2::new(phi.cos(), phi.sin())))
}

/// One line through all points with the tape points moved back along their beams by `b`,
/// and `b` itself: alternately the TLS line of the corrected points, then the least-squares
/// `b` of the perpendicular offsets `n·p = c + b (n·u)` (tape points; 0 for paper) about it.
/// Returns the bias and the line's normal: [`range_fit`] starts from them and gives the
/// standard error.
fn joint_fit(pts: &[FacePoint]) -> Option<(f64, Vector2<f64>)> {
    let mut b = 0.0;
    let mut normal = Vector2::zeros();
    for _ in 0..ITERATIONS {
        let mut m = Moments::default();
        for q in pts {
            let shift = if q.tape { q.u * b } else { Vector2::zeros() };
            m.push(&(q.p - shift));
        }
        let (line, _) = m.line()?;
        normal = line.normal();
        let n = pts.len() as f64;
        let (mut sd, mut sw) = (0.0, 0.0);
        for q in pts {
            sd += normal.dot(&q.p.coords);
            sw += if q.tape { normal.dot(&q.u) } else { 0.0 };
        }
        let (md, mw) = (sd / n, sw / n);
        let (mut sww, mut sdw) = (0.0, 0.0);
        for q in pts {
            let w = if q.tape { normal.dot(&q.u) } else { 0.0 } - mw;
            sww += w * w;
            sdw += w * (normal.dot(&q.p.coords) - md);
        }
        if sww < 1e-12 {
            return None;
        }
        b = sdw / sww;
    }
    Some((b, normal))
}

/// The samples of every face of a scan that shows the bias: only faces paired with a model
/// face (so bait and clutter never feed the estimate) whose code has both bits.
pub fn scan_samples(feat: &ScanFeatures, bits: u32, sigma: &dyn Fn(f64) -> f64) -> Vec<TapeSample> {
    let mut ws = TapeScratch::default();
    scan_samples_with(feat, bits, sigma, &mut ws);
    ws.samples
}

/// [`scan_samples`] into `ws.samples`, with the buffers of `ws`.
pub(crate) fn scan_samples_with(
    feat: &ScanFeatures,
    bits: u32,
    sigma: &dyn Fn(f64) -> f64,
    ws: &mut TapeScratch,
) {
    ws.samples.clear();
    for f in feat.faces.iter().filter(|f| f.assignment.is_some()) {
        if let Some(s) = face_sample_with(feat, f, bits, sigma, &mut ws.face) {
            ws.samples.push(s);
        }
    }
}

/// A combined estimate of the tape bias. The default is the estimate of no faces (standard
/// error infinite), as combining none gives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TapeEstimate {
    /// Range the tape adds (m).
    pub bias: f64,
    /// Standard error of `bias` (m); infinite with fewer than two faces.
    pub std: f64,
    /// Face samples that fed it.
    pub faces: usize,
}

impl Default for TapeEstimate {
    fn default() -> Self {
        TapeEstimate {
            bias: 0.0,
            std: f64::INFINITY,
            faces: 0,
        }
    }
}

impl TapeEstimate {
    /// Enough faces to be used.
    pub fn usable(&self) -> bool {
        self.faces >= MIN_FACES && self.std.is_finite()
    }

    /// Usable, told apart from zero ([`SIGNIFICANCE`] standard errors) and at least
    /// [`MIN_APPLIED_M`]: only then is it subtracted, so tape without bias is not "corrected"
    /// by the estimate's own noise.
    pub fn significant(&self) -> bool {
        self.usable() && self.bias.abs() > (SIGNIFICANCE * self.std).max(MIN_APPLIED_M)
    }

    /// Usable and precise ([`CONVERGED_STD_M`]).
    pub fn converged(&self) -> bool {
        self.usable() && self.std <= CONVERGED_STD_M
    }
}

/// Whether a sample can be combined: a finite bias with a finite, positive standard error.
fn combinable(s: &TapeSample) -> bool {
    s.bias.is_finite() && s.std.is_finite() && s.std > 0.0
}

/// The combinable samples of one window (a bin's, or all bins' together) as (bias, weight =
/// 1/std²), kept sorted by bias (then weight) as samples come and go, so that the robust
/// combination needs no selection: the median is the middle entry, the median deviation a
/// bisection of the two sorted runs out from it, the samples kept a range. That makes a report
/// O(window) in additions only, where selecting medians anew took a tenth of the pipeline's
/// CPU.
#[derive(Clone, Debug, Default)]
struct SortedWindow {
    v: Vec<(f64, f64)>,
}

/// The total order of a [`SortedWindow`]'s entries.
fn order(a: &(f64, f64), b: &(f64, f64)) -> std::cmp::Ordering {
    a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1))
}

impl SortedWindow {
    fn entry(s: &TapeSample) -> (f64, f64) {
        (s.bias, 1.0 / (s.std * s.std))
    }

    fn insert(&mut self, s: &TapeSample) {
        let e = Self::entry(s);
        let i = self.v.partition_point(|x| order(x, &e).is_lt());
        self.v.insert(i, e);
    }

    /// Removes the entry of `s` (one of equal ones), inserted before.
    fn remove(&mut self, s: &TapeSample) {
        let e = Self::entry(s);
        if let Ok(i) = self.v.binary_search_by(|x| order(x, &e)) {
            self.v.remove(i);
        }
    }

    /// Robust combination: the median, then the mean of the samples within three robust σ of
    /// it (at least 1 mm), each weighted by the inverse of its predicted variance; its
    /// standard error is the weighted mean's, scaled up when the samples scatter more than
    /// predicted. The medians are the upper ones (the entry at `len / 2`).
    fn combine(&self) -> TapeEstimate {
        let v = &self.v;
        let n = v.len();
        if n == 0 {
            return TapeEstimate::default();
        }
        let mid = n / 2;
        let median = v[mid].0;
        let mad = median_deviation(v, mid);
        let cut = (3.0 * 1.4826 * mad).max(0.001);
        // |x − median| grows away from the middle on either side: the kept ones are a range.
        let lo = v[..mid].partition_point(|x| (x.0 - median).abs() > cut);
        let hi = mid + v[mid..].partition_point(|x| (x.0 - median).abs() <= cut);
        let kept = &v[lo..hi];
        let (mut sw, mut swx) = (0.0, 0.0);
        for &(x, w) in kept {
            sw += w;
            swx += x * w;
        }
        let mean = swx / sw;
        let std = if kept.len() < 2 {
            f64::INFINITY
        } else {
            let chi2 = kept
                .iter()
                .map(|&(x, w)| (x - mean) * (x - mean) * w)
                .sum::<f64>();
            (1.0 / sw).sqrt() * (chi2 / (kept.len() - 1) as f64).sqrt().max(1.0)
        };
        TapeEstimate {
            bias: mean,
            std,
            faces: kept.len(),
        }
    }
}

/// The median deviation of the sorted entries `v` from their upper median `v[mid].0` (`mid` =
/// `v.len() / 2`, `v` not empty). The deviations |x − median| are two sorted runs, leftwards
/// from `mid − 1` (median − x) and rightwards from `mid` (x − median); the median deviation is
/// their element at rank `mid`, the largest of the `mid + 1` smallest. How many of those come
/// from the left run is bisected, O(log n) where walking out from the middle took `mid` steps;
/// the deviations are the same differences, so the result is the walk's to the bit.
fn median_deviation(v: &[(f64, f64)], mid: usize) -> f64 {
    let median = v[mid].0;
    let left = |i: usize| median - v[mid - 1 - i].0;
    let right = |j: usize| v[mid + j].0 - median;
    let want = mid + 1;
    // i taken from the left run and want − i from the right: the least i whose next left
    // deviation is not below the last right one taken (all taken ≤ all left over).
    let (mut lo, mut hi) = (want.saturating_sub(v.len() - mid), want.min(mid));
    while lo < hi {
        let i = lo + (hi - lo) / 2;
        if left(i) < right(want - i - 1) {
            lo = i + 1;
        } else {
            hi = i;
        }
    }
    let (i, j) = (lo, want - lo);
    let last_left = if i > 0 {
        left(i - 1)
    } else {
        f64::NEG_INFINITY
    };
    let last_right = if j > 0 {
        right(j - 1)
    } else {
        f64::NEG_INFINITY
    };
    last_left.max(last_right)
}

/// What the station fit subtracts, along the beam, from each tape point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TapeCorrection {
    /// The same for every tape point (a configured value, or none).
    Fixed(f64),
    /// Self-calibrated: per incidence bin where that bin has enough faces, else the overall.
    Bins {
        /// The overall estimate.
        overall: f64,
        /// Per bin of [`INCIDENCE_BINS_DEG`], when usable.
        bins: [Option<f64>; BINS],
    },
}

impl Default for TapeCorrection {
    fn default() -> Self {
        TapeCorrection::Fixed(0.0)
    }
}

impl TapeCorrection {
    /// The correction for a tape point seen at `incidence` (rad).
    pub fn at(&self, incidence: f64) -> f64 {
        match self {
            TapeCorrection::Fixed(v) => *v,
            TapeCorrection::Bins { overall, bins } => {
                bin_of(incidence).and_then(|b| bins[b]).unwrap_or(*overall)
            }
        }
    }

    /// [`TapeCorrection::at`] for a tape point whose beam meets the face at cosine
    /// `cos_incidence` (|n·u|, in [0, 1]): the same bins, told apart by their bounds' cosines,
    /// so that the fit needs no `acos` per tape point.
    pub fn at_cos(&self, cos_incidence: f64) -> f64 {
        match self {
            TapeCorrection::Fixed(v) => *v,
            TapeCorrection::Bins { overall, bins } => bin_of_cos(cos_incidence)
                .and_then(|b| bins[b])
                .unwrap_or(*overall),
        }
    }
}

/// The cosines of [`INCIDENCE_BINS_DEG`] (decreasing); a test checks them.
const COS_BOUNDS: [f64; BINS + 1] = [
    1.0,
    0.866_025_403_784_438_7,
    0.642_787_609_686_539_4,
    0.422_618_261_740_699_44,
    6.123_233_995_736_766e-17,
];

/// The bin of an incidence given by its cosine: incidence in [from, to) is cosine in
/// (cos to, cos from].
fn bin_of_cos(c: f64) -> Option<usize> {
    COS_BOUNDS.windows(2).position(|w| c <= w[0] && c > w[1])
}

/// The bin of an incidence (rad).
fn bin_of(incidence: f64) -> Option<usize> {
    let deg = incidence.to_degrees();
    INCIDENCE_BINS_DEG
        .windows(2)
        .position(|w| deg >= w[0] && deg < w[1])
}

/// The tape bias of one scanner, combined over the faces of its recent scans.
#[derive(Clone, Debug, Default)]
pub struct TapeBiasEstimator {
    /// Each bin's samples in the order they came (the oldest leaves first).
    bins: [VecDeque<TapeSample>; BINS],
    /// Each bin's combinable samples, sorted.
    sorted: [SortedWindow; BINS],
    /// Every bin's combinable samples together, sorted.
    overall: SortedWindow,
    /// The windows combined, made again whenever a push changes one of them.
    report: TapeReport,
}

/// What an estimator knows, for status reports.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TapeReport {
    /// Over all incidences.
    pub overall: TapeEstimate,
    /// Per bin of [`INCIDENCE_BINS_DEG`].
    pub bins: [TapeEstimate; BINS],
}

impl TapeBiasEstimator {
    /// Adds the samples of one scan (each bin keeps its latest [`WINDOW`]). A bin's windows are
    /// allocated whole with its first sample, so that they never grow scan by scan. Returns
    /// whether a window changed; only then is the report made again (a scan without tape
    /// faces, most scans away from a station, adds nothing up).
    pub fn push(&mut self, samples: &[TapeSample]) -> bool {
        let mut changed = false;
        for s in samples {
            let Some(b) = bin_of(s.incidence) else {
                continue;
            };
            let q = &mut self.bins[b];
            if q.is_empty() {
                q.reserve(WINDOW);
                self.sorted[b].v.reserve(WINDOW);
                let all = &mut self.overall.v;
                all.reserve(WINDOW * BINS - all.len());
            }
            if q.len() == WINDOW
                && let Some(old) = q.pop_front()
                && combinable(&old)
            {
                self.sorted[b].remove(&old);
                self.overall.remove(&old);
            }
            q.push_back(*s);
            changed = true;
            if combinable(s) {
                self.sorted[b].insert(s);
                self.overall.insert(s);
            }
        }
        if changed {
            self.report = self.combine();
        }
        changed
    }

    /// The estimate overall and per bin, from every sample in the windows now (made by the
    /// push that last changed them).
    pub fn report(&self) -> TapeReport {
        self.report
    }

    /// The windows combined: each added up once, nothing allocated.
    fn combine(&self) -> TapeReport {
        TapeReport {
            overall: self.overall.combine(),
            bins: std::array::from_fn(|b| self.sorted[b].combine()),
        }
    }

    /// The correction to apply: none until the overall estimate is significant.
    pub fn correction(&self, report: &TapeReport) -> TapeCorrection {
        if !report.overall.significant() {
            return TapeCorrection::Fixed(0.0);
        }
        TapeCorrection::Bins {
            overall: report.overall.bias,
            bins: std::array::from_fn(|b| {
                let e = &report.bins[b];
                e.significant().then_some(e.bias)
            }),
        }
    }

    /// Forgets every sample.
    pub fn clear(&mut self) {
        self.bins.iter_mut().for_each(VecDeque::clear);
        self.sorted.iter_mut().for_each(|s| s.v.clear());
        self.overall.v.clear();
        self.report = TapeReport::default();
    }
}

/// Whether a point is on tape by the scan's threshold (as the bits were read).
pub fn on_tape(threshold: Option<Threshold>, reflectivity: u8, reflector: bool) -> bool {
    match threshold {
        Some(Threshold::Value { value, .. }) => f64::from(reflectivity) > value,
        Some(Threshold::ReflectorBit) => reflector,
        None => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(bias: f64, incidence_deg: f64) -> TapeSample {
        TapeSample {
            bias,
            std: 0.001,
            incidence: incidence_deg.to_radians(),
            range: 1.5,
            points: 40,
        }
    }

    #[test]
    fn bins_split_by_incidence_and_the_overall_needs_enough_faces() {
        let mut e = TapeBiasEstimator::default();
        e.push(&[sample(0.004, 10.0); MIN_FACES - 4]);
        let r = e.report();
        assert_eq!(r.overall.faces, MIN_FACES - 4);
        assert!(!r.overall.usable());
        assert_eq!(e.correction(&r), TapeCorrection::Fixed(0.0));
        e.push(&[
            sample(0.0041, 12.0),
            sample(0.0039, 20.0),
            sample(0.0040, 25.0),
            sample(0.0040, 26.0),
            sample(0.006, 55.0),
            sample(0.0061, 56.0),
        ]);
        let r = e.report();
        assert_eq!(r.bins[0].faces, MIN_FACES);
        assert_eq!(r.bins[2].faces, 2);
        let c = e.correction(&r);
        // Bin 0 has enough faces, bin 2 not: it falls back to the overall.
        assert!((c.at(10f64.to_radians()) - r.bins[0].bias).abs() < 1e-12);
        assert!((c.at(55f64.to_radians()) - r.overall.bias).abs() < 1e-12);
    }

    #[test]
    fn a_precise_estimate_below_the_floor_is_not_applied() {
        let mut e = TapeBiasEstimator::default();
        let precise = TapeSample {
            std: 0.0002,
            ..sample(0.0003, 10.0)
        };
        e.push(&[precise; 40]);
        let r = e.report();
        assert!(r.overall.converged() && r.overall.bias > SIGNIFICANCE * r.overall.std);
        assert_eq!(e.correction(&r), TapeCorrection::Fixed(0.0));
    }

    #[test]
    fn faces_are_weighted_by_their_predicted_error() {
        let mut e = TapeBiasEstimator::default();
        let precise = TapeSample {
            std: 0.0005,
            ..sample(0.004, 10.0)
        };
        let noisy = TapeSample {
            std: 0.002,
            ..sample(0.0048, 10.0)
        };
        e.push(&[precise; 8]);
        e.push(&[noisy; 8]);
        // Weights 16 : 1, so the mean is 0.004 + 0.0008 / 17.
        let r = e.report();
        assert!(
            (r.overall.bias - (0.004 + 0.0008 / 17.0)).abs() < 1e-9,
            "{r:?}"
        );
    }

    #[test]
    fn an_outlying_face_does_not_move_the_estimate() {
        let mut e = TapeBiasEstimator::default();
        let mut s: Vec<_> = (0..20)
            .map(|i| sample(0.004 + 1e-5 * f64::from(i % 5), 10.0))
            .collect();
        s.push(sample(0.04, 10.0));
        e.push(&s);
        let r = e.report();
        assert_eq!(r.overall.faces, 20, "the outlier is dropped");
        assert!((r.overall.bias - 0.00402).abs() < 1e-6, "{:?}", r.overall);
        assert!(r.overall.converged());
    }

    /// A 0.21 m face coded 101 at 2 m seen at 73°, one beam per 0.1°, tape reading `bias`
    /// long, with range errors `noise(i)`: the points as `face_points` makes them.
    fn oblique_face(bias: f64, noise: &dyn Fn(usize) -> f64) -> Vec<FacePoint> {
        // The face on the line x = c, its centre seen at 73° and 2 m.
        let c = 2.0 * 73f64.to_radians().cos();
        let s0 = c * 73f64.to_radians().tan() - 0.105;
        let mut out = Vec::new();
        for i in 0..120 {
            let a = (70.0 + 0.1 * i as f64).to_radians();
            let u = Vector2::new(a.cos(), a.sin());
            let rho = c / a.cos();
            let s = rho * a.sin() - s0;
            if !(0.0..0.21).contains(&s) {
                continue;
            }
            let tape = !(0.07..0.14).contains(&s);
            let rho = rho + if tape { bias } else { 0.0 } + noise(i);
            out.push(FacePoint {
                p: Point2::from(u * rho),
                u,
                tape,
                range: rho,
                weight: 1.0 / (0.0035 * 0.0035),
                rho,
            });
        }
        out
    }

    #[test]
    fn the_range_fit_recovers_the_bias_of_an_oblique_face() {
        let pts = oblique_face(0.004, &|_| 0.0);
        assert!(pts.len() > 10, "{} points", pts.len());
        let (b, n) = joint_fit(&pts).unwrap();
        let (bias, std, _) = range_fit(&pts, b, n).unwrap();
        assert!((bias - 0.004).abs() < 1e-9, "{bias}");
        // Its error is the bound for a free line: σ √(1/tape + 1/paper) within the spread of
        // the beams' incidences (a few %).
        let tape = pts.iter().filter(|q| q.tape).count() as f64;
        let paper = pts.len() as f64 - tape;
        let bound = 0.0035 * (1.0 / tape + 1.0 / paper).sqrt();
        assert!((std / bound - 1.0).abs() < 0.15, "{std} against {bound}");
    }

    #[test]
    fn the_range_fit_is_unbiased_on_an_oblique_face() {
        // Mean over many noisy copies of the face (deterministic pseudo-noise): the range fit's
        // mean error stays within 3 of its standard errors of the mean.
        const RUNS: usize = 400;
        let (mut sum, mut var, runs) = (0.0, 0.0, RUNS as f64);
        for r in 0..RUNS {
            let noise = |i: usize| {
                let x = ((i * 7919 + r * 104_729) % 1000) as f64 / 1000.0;
                let y = ((i * 6271 + r * 15_485_863) % 997) as f64 / 997.0;
                // Box–Muller from two uniform draws in (0, 1).
                0.0035 * (-2.0 * (x + 5e-4).ln()).sqrt() * (std::f64::consts::TAU * y).cos()
            };
            let pts = oblique_face(0.004, &noise);
            let (b, n) = joint_fit(&pts).unwrap();
            let (bias, std, _) = range_fit(&pts, b, n).unwrap();
            sum += bias - 0.004;
            var += std * std;
        }
        let mean = sum / runs;
        let sem = (var / runs).sqrt() / runs.sqrt();
        assert!(
            mean.abs() < 3.0 * sem + 2e-5,
            "mean error {mean} (sem {sem})"
        );
    }

    /// The combination from scratch, as it was computed before the windows were kept sorted:
    /// medians selected, sums in the order the samples came.
    fn from_scratch<'a>(samples: impl Iterator<Item = &'a TapeSample>) -> TapeEstimate {
        let mut v: Vec<(f64, f64)> = samples
            .filter(|s| combinable(s))
            .map(|s| (s.bias, s.std))
            .collect();
        if v.is_empty() {
            return TapeEstimate::default();
        }
        let mut buf = Vec::new();
        let m = median(&mut buf, v.iter().map(|x| x.0));
        let mad = median(&mut buf, v.iter().map(|x| (x.0 - m).abs()));
        let cut = (3.0 * 1.4826 * mad).max(0.001);
        v.retain(|x| (x.0 - m).abs() <= cut);
        let sw: f64 = v.iter().map(|&(_, s)| 1.0 / (s * s)).sum();
        let mean = v.iter().map(|&(x, s)| x / (s * s)).sum::<f64>() / sw;
        let std = if v.len() < 2 {
            f64::INFINITY
        } else {
            let chi2: f64 = v.iter().map(|&(x, s)| ((x - mean) / s).powi(2)).sum();
            (1.0 / sw).sqrt() * (chi2 / (v.len() - 1) as f64).sqrt().max(1.0)
        };
        TapeEstimate {
            bias: mean,
            std,
            faces: v.len(),
        }
    }

    /// Same faces, and bias and error equal but for the order of the sums.
    fn assert_same(got: &TapeEstimate, want: &TapeEstimate, what: &str) {
        let close = |a: f64, b: f64| a == b || (a - b).abs() <= 1e-12 * a.abs().max(b.abs());
        assert!(
            got.faces == want.faces && close(got.bias, want.bias) && close(got.std, want.std),
            "{what}: {got:?} against {want:?}"
        );
    }

    #[test]
    fn the_sorted_windows_give_the_combination_from_scratch_scan_by_scan() {
        // Two faces a scan for ten windows' worth (so every bin's window fills and turns over
        // many times), scattered by 2 mm with now and then an outlier, a repeated value and an
        // unusable sample, the bias drifting by 1 mm and the incidence sweeping all bins.
        let mut e = TapeBiasEstimator::default();
        let mut state: u64 = 0x2545_f491_4f6c_dd1d;
        let mut uniform = move || {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1);
            ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        let scans = 10 * WINDOW * BINS / 2;
        for k in 0..scans {
            let drift = 0.003 + 0.001 * k as f64 / scans as f64;
            let faces: Vec<TapeSample> = (0..2)
                .map(|i| {
                    let (u1, u2) = (uniform(), uniform());
                    let gauss = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
                    let bias = match (k + i) % 97 {
                        0 => 0.05,
                        1 => 0.003,
                        _ => drift + 0.002 * gauss,
                    };
                    let std = match (k + i) % 211 {
                        0 => f64::INFINITY,
                        1 => 0.0,
                        _ => 0.0015 + 0.001 * uniform(),
                    };
                    TapeSample {
                        std,
                        ..sample(bias, 85.0 * uniform())
                    }
                })
                .collect();
            e.push(&faces);
            if k % 7 != 0 && k > 200 {
                continue;
            }
            let r = e.report();
            assert_same(
                &r.overall,
                &from_scratch(e.bins.iter().flatten()),
                "overall",
            );
            for b in 0..BINS {
                assert_same(&r.bins[b], &from_scratch(e.bins[b].iter()), "bin");
            }
        }
        assert!(e.bins.iter().all(|q| q.len() == WINDOW));
        e.clear();
        assert_eq!(e.report(), TapeReport::default());
        assert!(e.sorted.iter().all(|s| s.v.is_empty()) && e.overall.v.is_empty());
    }

    #[test]
    fn an_odd_and_an_even_window_take_the_upper_median() {
        let mut e = TapeBiasEstimator::default();
        for b in [0.001, 0.002, 0.010, 0.003, 0.0025] {
            e.push(&[sample(b, 40.0)]);
            assert_same(&e.report().bins[1], &from_scratch(e.bins[1].iter()), "step");
        }
        // 1, 2, 2.5, 3, 10 mm: median 2.5, deviations 0, 0.5, 0.5, 1.5, 7.5 (median 0.5),
        // cut max(2.2, 1) mm: 10 mm is left out.
        assert_eq!(e.report().bins[1].faces, 4);
    }

    #[test]
    fn the_bins_by_cosine_are_the_bins_by_angle() {
        for (c, deg) in COS_BOUNDS.iter().zip(INCIDENCE_BINS_DEG) {
            assert_eq!(*c, deg.to_radians().cos(), "{deg}°");
        }
        let bins = TapeCorrection::Bins {
            overall: 9.0,
            bins: [Some(1.0), Some(2.0), None, Some(4.0)],
        };
        // Every 0.01° from 0 to 90°, and a hair either side of each bound.
        let angles = (0..=9000)
            .map(|i| f64::from(i) / 100.0)
            .chain(INCIDENCE_BINS_DEG.iter().flat_map(|d| [d - 1e-9, d + 1e-9]));
        // At a bound itself the two may differ by the rounding of degrees to radians and back
        // (`at` sees 30° as 29.999999999999996°): there `at_cos` takes the upper bin, as the
        // bins' [from, to) say.
        let at_bound = |d: f64| INCIDENCE_BINS_DEG.iter().any(|b| (d - b).abs() < 1e-12);
        for deg in angles.filter(|d| (0.0..=90.0).contains(d) && !at_bound(*d)) {
            let t = deg.to_radians();
            assert_eq!(bins.at_cos(t.cos()), bins.at(t), "{deg}°");
        }
        assert_eq!(bins.at_cos(30f64.to_radians().cos()), 2.0);
        assert_eq!(bins.at_cos(65f64.to_radians().cos()), 4.0);
        assert_eq!(bins.at_cos(1.0), 1.0);
        assert_eq!(bins.at_cos(0.0), 9.0);
        assert_eq!(TapeCorrection::Fixed(0.5).at_cos(0.3), 0.5);
    }

    #[test]
    fn the_window_is_bounded() {
        let mut e = TapeBiasEstimator::default();
        for _ in 0..3 * WINDOW {
            e.push(&[sample(0.003, 40.0)]);
        }
        assert_eq!(e.report().bins[1].faces, WINDOW);
    }

    /// The median deviation as it was found before its bisection: walking out from the
    /// middle, the smaller of the next left and right deviations each step.
    fn median_deviation_by_walk(v: &[(f64, f64)], mid: usize) -> f64 {
        let (n, median) = (v.len(), v[mid].0);
        let (mut l, mut r) = (mid, mid);
        let mut mad = 0.0;
        for _ in 0..=mid {
            let dl = (l > 0).then(|| median - v[l - 1].0);
            let dr = (r < n).then(|| v[r].0 - median);
            match (dl, dr) {
                (Some(a), Some(b)) if a < b => (mad, l) = (a, l - 1),
                (_, Some(b)) => (mad, r) = (b, r + 1),
                (Some(a), None) => (mad, l) = (a, l - 1),
                (None, None) => break,
            }
        }
        mad
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(2000))]
        /// On sorted windows of 1 to 600 entries drawn from a coarse grid (many equal values,
        /// lopsided runs), the bisection gives the walk's median deviation bit for bit.
        #[test]
        fn the_bisected_median_deviation_is_the_walks(
            mut xs in proptest::collection::vec(-40i32..40, 1..600),
            skew in 0.0f64..3.0,
        ) {
            xs.sort_unstable();
            let v: Vec<(f64, f64)> = xs
                .iter()
                .map(|&x| (1e-4 * f64::from(x) * (1.0 + skew * f64::from(x.max(0))), 1.0))
                .collect();
            let mid = v.len() / 2;
            proptest::prop_assert_eq!(
                median_deviation(&v, mid).to_bits(),
                median_deviation_by_walk(&v, mid).to_bits()
            );
        }
    }

    /// What lets a caller keep the report between scans (the pipeline does): an estimator
    /// without samples reports the default, and a push that changes no window says so and
    /// leaves the report as it was.
    #[test]
    fn a_push_that_changes_nothing_says_so() {
        let mut e = TapeBiasEstimator::default();
        assert_eq!(e.report(), TapeReport::default());
        assert!(!e.push(&[]));
        // 95° lies in no incidence bin: the sample is not taken.
        assert!(!e.push(&[sample(0.004, 95.0)]));
        assert_eq!(e.report(), TapeReport::default());
        let mut biases = (0..3 * (WINDOW + 10)).map(|i| 0.002 + 1e-5 * (i % 37) as f64);
        for _ in 0..WINDOW + 10 {
            let scan: Vec<TapeSample> = [10.0, 40.0, 55.0]
                .iter()
                .map(|&a| sample(biases.next().unwrap_or(0.0), a))
                .collect();
            assert!(e.push(&scan));
            let kept = e.report();
            assert!(!e.push(&[]));
            assert!(!e.push(&[sample(0.5, 95.0)]));
            assert_eq!(e.report(), kept);
        }
        // A full window still changes with each sample: the oldest (0.00201 m) leaves.
        let before = e.report();
        assert_eq!(before.bins[1].faces, WINDOW);
        assert!(e.push(&[sample(0.0025, 40.0)]));
        assert_ne!(e.report().bins[1], before.bins[1]);
    }
}
