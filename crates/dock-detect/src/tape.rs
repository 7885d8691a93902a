//! Tape range bias, measured from the coded faces themselves.
//!
//! Reflective tape reads a few millimetres long on SICK safety scanners (device- and
//! incidence-dependent). A coded face whose code has both 0 and 1 bits (5 = 101 and 2 = 010 on
//! the paper's station) holds the measurement: its tape and paper sub-faces lie on one plane,
//! so the tape points' offset along their beams from the line through the paper points is the
//! bias. [`face_sample`] measures it on one face (one joint least-squares fit: one line for all
//! points, the tape points shifted back along their beams by the unknown bias); a
//! [`TapeBiasEstimator`] combines the faces of many scans robustly, in bins of incidence, and
//! gives the [`TapeCorrection`] the station fit subtracts from tape points.
//!
//! Pure: no clock, no state beyond the estimator's bounded windows.

use std::collections::VecDeque;

use nalgebra::{Point2, Vector2};

use crate::code::CodedFace;
use crate::geometry::{Moments, direction};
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
/// error of the face samples (+0.1 mm on the fake scanner at 2 m, below) stays unapplied until
/// the window's error is a third of it, which [`WINDOW`] does not reach. 2σ applied it in
/// about half the runs at 2 m and moved the station by −0.16 ± 0.24 mm there.
pub const SIGNIFICANCE: f64 = 3.0;

/// Estimates smaller than this (m) are not applied, however precise: the face samples carry a
/// systematic error of about +0.1 mm on the fake scanner at 2 m (whose cause was not found;
/// 4 and 8 mm tape are found within it), which a window of 512 faces would otherwise make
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
struct FacePoint {
    p: Point2<f64>,
    u: Vector2<f64>,
    tape: bool,
    range: f64,
    /// Range noise of the point (m, along the beam), from the detector's noise model.
    sigma: f64,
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
    let all = (1u32 << bits) - 1;
    if bits == 0 || face.code == 0 || face.code == all {
        return None;
    }
    let pts = face_points(feat, face, bits, sigma)?;
    let (bias, std, normal, pts) = robust_fit(pts)?;
    let (pts, tape) = (pts.kept, pts.tape);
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
/// sub-face's bit.
fn face_points(
    feat: &ScanFeatures,
    face: &CodedFace,
    bits: u32,
    sigma: &dyn Fn(f64) -> f64,
) -> Option<Vec<FacePoint>> {
    let mid = Point2::from(0.5 * (face.from.coords + face.to.coords));
    let dir = face.line.direction.into_inner();
    let len = face.model_length;
    let w = len / f64::from(bits);
    if w.is_nan() || w <= 0.0 {
        return None;
    }
    // The same margin at sub-face boundaries and at the face's ends: a point on the wrong side
    // of a misplaced boundary is caught by its reflectivity below, and a mixed pixel at a face
    // end (a blend of the face and what lies behind its edge) by the robust fit's residual cut.
    let margin = BOUNDARY_MARGIN_M + LAYOUT_MARGIN_SPACINGS * face.spacing;
    let mut out = Vec::with_capacity(face.points);
    for q in feat.points.get(face.point_range.clone())? {
        // Position along the face from its `from` end of the laid-out model length.
        let s = dir.dot(&(q.position - mid)) + 0.5 * len;
        let k = (s / w).floor();
        if !(0.0..f64::from(bits)).contains(&k) {
            continue;
        }
        let into = s - k * w;
        if into < margin || w - into < margin {
            continue;
        }
        let Some(u) = direction(q.position - feat.scanner) else {
            continue;
        };
        // The point's own reflectivity must agree with its sub-face's bit: where the laid-out
        // sub-faces are a little off the tape's real edges, the point is left out rather than
        // counted on the wrong side.
        let tape = (face.code >> (bits - 1 - k as u32)) & 1 == 1;
        if on_tape(feat.threshold, q.reflectivity, q.reflector) != tape {
            continue;
        }
        out.push(FacePoint {
            p: q.position,
            u: u.into_inner(),
            tape,
            range: q.range,
            sigma: sigma(q.range),
        });
    }
    Some(out)
}

/// The points a robust fit kept, and how many of them are tape.
struct Kept {
    kept: Vec<FacePoint>,
    tape: usize,
}

/// Enough points of each kind?
fn enough(pts: &[FacePoint]) -> Option<usize> {
    let tape = pts.iter().filter(|q| q.tape).count();
    (tape >= MIN_POINTS_PER_KIND && pts.len() - tape >= MIN_POINTS_PER_KIND).then_some(tape)
}

/// [`joint_fit`], then again without the points whose residual exceeds three robust σ (a
/// mixed pixel that joined the face, a speckle): returns the bias, its standard error, the
/// normal, and the points kept.
fn robust_fit(mut pts: Vec<FacePoint>) -> Option<(f64, f64, Vector2<f64>, Kept)> {
    enough(&pts)?;
    let (b, _, n) = joint_fit(&pts)?;
    let residual = |q: &FacePoint, c: f64| {
        let w = if q.tape { n.dot(&q.u) } else { 0.0 };
        n.dot(&q.p.coords) - c - b * w
    };
    let mut r: Vec<f64> = pts.iter().map(|q| residual(q, 0.0)).collect();
    let mut sorted = r.clone();
    sorted.sort_by(f64::total_cmp);
    let c = sorted[sorted.len() / 2];
    r.iter_mut().for_each(|x| *x -= c);
    let mut dev: Vec<f64> = r.iter().map(|x| x.abs()).collect();
    dev.sort_by(f64::total_cmp);
    let cut = (3.0 * 1.4826 * dev[dev.len() / 2]).max(0.001);
    let mut k = 0;
    pts.retain(|_| {
        let keep = r[k].abs() <= cut;
        k += 1;
        keep
    });
    let tape = enough(&pts)?;
    let (bias, std, normal) = joint_fit(&pts)?;
    Some((bias, std, normal, Kept { kept: pts, tape }))
}

/// One line through all points with the tape points moved back along their beams by `b`,
/// and `b` itself: alternately the TLS line of the corrected points, then the least-squares
/// `b` of the perpendicular offsets `n·p = c + b (n·u)` (tape points; 0 for paper) about it.
/// Returns the bias, its standard error and the line's normal.
fn joint_fit(pts: &[FacePoint]) -> Option<(f64, f64, Vector2<f64>)> {
    let mut b = 0.0;
    let mut std = f64::INFINITY;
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
        // The standard error the noise model predicts (each point's range noise projected on
        // the normal), not the residuals': with a dozen points those scatter by a third, and
        // weights taken from them favour the faces whose noise happened to be small.
        let mut var = 0.0;
        for q in pts {
            let w = if q.tape { normal.dot(&q.u) } else { 0.0 } - mw;
            var += (w * q.sigma * normal.dot(&q.u)).powi(2);
        }
        std = var.sqrt() / sww;
    }
    Some((b, std, normal))
}

/// The samples of every face of a scan that shows the bias: only faces paired with a model
/// face (so bait and clutter never feed the estimate) whose code has both bits.
pub fn scan_samples(feat: &ScanFeatures, bits: u32, sigma: &dyn Fn(f64) -> f64) -> Vec<TapeSample> {
    feat.faces
        .iter()
        .filter(|f| f.assignment.is_some())
        .filter_map(|f| face_sample(feat, f, bits, sigma))
        .collect()
}

/// A combined estimate of the tape bias.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TapeEstimate {
    /// Range the tape adds (m).
    pub bias: f64,
    /// Standard error of `bias` (m); infinite with fewer than two faces.
    pub std: f64,
    /// Face samples that fed it.
    pub faces: usize,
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

/// Robust combination: the median, then the mean of the samples within three robust σ of it
/// (at least 1 mm), each weighted by the inverse of its predicted variance; its standard error
/// is the weighted mean's, scaled up when the samples scatter more than predicted.
fn combine<'a>(samples: impl Iterator<Item = &'a TapeSample>) -> TapeEstimate {
    let mut v: Vec<(f64, f64)> = samples
        .filter(|s| s.std.is_finite() && s.std > 0.0)
        .map(|s| (s.bias, s.std))
        .collect();
    if v.is_empty() {
        return TapeEstimate {
            bias: 0.0,
            std: f64::INFINITY,
            faces: 0,
        };
    }
    v.sort_by(|a, b| a.0.total_cmp(&b.0));
    let median = v[v.len() / 2].0;
    let mut dev: Vec<f64> = v.iter().map(|x| (x.0 - median).abs()).collect();
    dev.sort_by(f64::total_cmp);
    let sigma = 1.4826 * dev[dev.len() / 2];
    let cut = (3.0 * sigma).max(0.001);
    v.retain(|x| (x.0 - median).abs() <= cut);
    let (mut sw, mut swx) = (0.0, 0.0);
    for &(x, s) in &v {
        sw += 1.0 / (s * s);
        swx += x / (s * s);
    }
    let mean = swx / sw;
    let std = if v.len() < 2 {
        f64::INFINITY
    } else {
        let chi2 = v
            .iter()
            .map(|&(x, s)| ((x - mean) / s).powi(2))
            .sum::<f64>();
        (1.0 / sw).sqrt() * (chi2 / (v.len() - 1) as f64).sqrt().max(1.0)
    };
    TapeEstimate {
        bias: mean,
        std,
        faces: v.len(),
    }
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
    bins: [VecDeque<TapeSample>; BINS],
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
    /// Adds the samples of one scan (each bin keeps its latest [`WINDOW`]).
    pub fn push(&mut self, samples: &[TapeSample]) {
        for s in samples {
            if let Some(b) = bin_of(s.incidence) {
                let q = &mut self.bins[b];
                if q.len() == WINDOW {
                    q.pop_front();
                }
                q.push_back(*s);
            }
        }
    }

    /// The estimate overall and per bin.
    pub fn report(&self) -> TapeReport {
        TapeReport {
            overall: combine(self.bins.iter().flatten()),
            bins: std::array::from_fn(|b| combine(self.bins[b].iter())),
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

    #[test]
    fn the_window_is_bounded() {
        let mut e = TapeBiasEstimator::default();
        for _ in 0..3 * WINDOW {
            e.push(&[sample(0.003, 40.0)]);
        }
        assert_eq!(e.report().bins[1].faces, WINDOW);
    }
}
