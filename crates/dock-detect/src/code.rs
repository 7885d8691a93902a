//! Segments of a model face length → coded faces: the face is cut into `bits` equal sub-faces
//! and each sub-face's reflectivity statistic becomes a bit.
//!
//! The threshold adapts per scan (Otsu's method over the candidate faces' reflectivities,
//! accepted only with enough contrast, then over the whole scan, then the device's reflector
//! bit), so a device with another reflectivity scale or offset reads the same codes.

use std::ops::Range;

use nalgebra::Point2;

use crate::geometry::Line;
use crate::params::{DetectorParams, ReflectivityStatistic, ThresholdMode};
use crate::points::ScanPoint;
use crate::segment::Segment;
use crate::validate::reverse_bits;

/// Most candidate faces read per scan. A station shows 2–8 faces; a scan with more segments of
/// a face length is a cluttered hall, and pairing is quadratic in the count. Extra candidates
/// are counted in `DropCounts::over_limit`.
pub const MAX_CANDIDATE_FACES: usize = 64;

/// Smallest cosine of the incidence angle used in the beam-spacing allowance (85°): spacing
/// grows as 1/cos and would make every length match at grazing incidence.
pub const MIN_COS_INCIDENCE: f64 = 0.087;

/// Which model face an observed face stands for (set by pairing).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FaceAssignment {
    /// Station index.
    pub station: usize,
    /// Marker index in the station.
    pub marker: usize,
    /// Face index in the marker.
    pub face: usize,
}

/// A segment whose length matched a model face and whose code is a model code, in base_link.
#[derive(Clone, Debug, PartialEq)]
pub struct CodedFace {
    /// Index into `ScanFeatures::segments`.
    pub segment: usize,
    /// The code read most significant bit first from `from` to `to`.
    pub code: u32,
    /// The code read from `to` to `from`.
    pub reversed_code: u32,
    /// The end the code is read from (base_link). Once paired, this is the model face's `from`.
    pub from: Point2<f64>,
    /// The other end.
    pub to: Point2<f64>,
    /// Number of points on the face.
    pub points: usize,
    /// The points, indices into `ScanFeatures::points`.
    pub point_range: Range<usize>,
    /// Observed length (m).
    pub length: f64,
    /// Bits in the code.
    pub bits: u32,
    /// The model face length it matched (m).
    pub model_length: f64,
    /// The fitted line, directed from `from` to `to`.
    pub line: Line,
    /// Beam spacing on the face (m), the along-face uncertainty of its ends.
    pub spacing: f64,
    /// Smallest |statistic − threshold| over the sub-faces (raw units; for the reflector bit,
    /// |fraction − 0.5| × 255): how clearly the code was read.
    pub margin: f64,
    /// Dimmest 1 sub-face's statistic minus the brightest 0 sub-face's (same units as
    /// `margin`), or infinity when every bit reads the same ([`Reading::split`]).
    pub split: f64,
    /// The bit whose statistic lies nearest the threshold (the one `margin` comes from), and
    /// the dimmest 1 bit (the one `split` starts from; 0 when no bit reads 1): bit 0 is the
    /// most significant, at `from`.
    pub weakest_bits: [u32; 2],
    /// The model face it was paired with; `None` if it fits no marker.
    pub assignment: Option<FaceAssignment>,
}

impl CodedFace {
    /// Swaps the reading direction.
    pub(crate) fn flip(&mut self) {
        std::mem::swap(&mut self.from, &mut self.to);
        std::mem::swap(&mut self.code, &mut self.reversed_code);
        self.line.direction = -self.line.direction;
        let last = self.bits.saturating_sub(1);
        self.weakest_bits = self.weakest_bits.map(|b| last.saturating_sub(b));
    }
}

/// Counts of the face-code stage.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CodeCounts {
    /// Segments whose length matched no model face.
    pub length_mismatch: usize,
    /// Faces whose sub-faces had too few points to read.
    pub undecodable: usize,
    /// Faces whose code (either reading) is not a model code of that length.
    pub unknown_code: usize,
    /// Candidates beyond [`MAX_CANDIDATE_FACES`].
    pub over_limit: usize,
}

/// Which threshold decided the bits of a scan.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Threshold {
    /// A reflectivity threshold (raw units; above reads 1), and where it came from.
    Value {
        /// The threshold.
        value: f64,
        /// Otsu's separability η, or `None` for the fixed threshold.
        separability: Option<f64>,
        /// Difference of the two classes' means (raw units), `None` for the fixed threshold.
        contrast: Option<f64>,
    },
    /// The reflector status bit.
    ReflectorBit,
}

/// Result of Otsu's method on a histogram of raw reflectivities.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Otsu {
    /// Values ≤ this go to the dark class (the threshold is `cut + 0.5`).
    pub cut: u8,
    /// σ²_between / σ²_total, in [0, 1].
    pub separability: f64,
    /// Dark class mean.
    pub mean0: f64,
    /// Bright class mean.
    pub mean1: f64,
}

/// Otsu's threshold; `None` for fewer than two distinct values.
pub fn otsu(hist: &[u32; 256]) -> Option<Otsu> {
    let total: f64 = hist.iter().map(|&c| c as f64).sum();
    if total < 2.0 {
        return None;
    }
    let sum: f64 = hist
        .iter()
        .enumerate()
        .map(|(v, &c)| v as f64 * c as f64)
        .sum();
    let mean = sum / total;
    let var: f64 = hist
        .iter()
        .enumerate()
        .map(|(v, &c)| c as f64 * (v as f64 - mean).powi(2))
        .sum::<f64>()
        / total;
    if var <= 0.0 {
        return None;
    }
    let (mut w0, mut s0) = (0.0, 0.0);
    let mut best: Option<(f64, usize, f64, f64)> = None;
    for (v, &c) in hist.iter().enumerate().take(255) {
        // An empty bin leaves w0 and s0, and so the separation, as at the bin before, which
        // cannot beat the best so far (strict `>`): skipping it saves its three divisions.
        if c == 0 {
            continue;
        }
        w0 += c as f64;
        s0 += v as f64 * c as f64;
        let w1 = total - w0;
        if w0 == 0.0 || w1 == 0.0 {
            continue;
        }
        let m0 = s0 / w0;
        let m1 = (sum - s0) / w1;
        let between = w0 * w1 * (m0 - m1).powi(2) / (total * total);
        if best.is_none_or(|b| between > b.0) {
            best = Some((between, v, m0, m1));
        }
    }
    let (between, cut, mean0, mean1) = best?;
    Some(Otsu {
        cut: cut as u8,
        separability: (between / var).clamp(0.0, 1.0),
        mean0,
        mean1,
    })
}

/// The per-scan threshold for the adaptive mode (see module docs): Otsu's cut. It sits nearer
/// the paper class than the midpoint of the class means, which keeps tape seen at grazing
/// incidence (whose reflectivity falls) reading 1.
pub fn scan_threshold(
    p: &DetectorParams,
    points: &[ScanPoint],
    candidates: &[(usize, f64)],
    segments: &[Segment],
) -> Threshold {
    match p.threshold_mode {
        ThresholdMode::Fixed => Threshold::Value {
            value: p.reflectivity_threshold,
            separability: None,
            contrast: None,
        },
        ThresholdMode::ReflectorBit => Threshold::ReflectorBit,
        ThresholdMode::Adaptive => {
            let accept = |h: &[u32; 256]| {
                otsu(h).filter(|o| {
                    o.separability >= p.min_separability && o.mean1 - o.mean0 >= p.min_contrast
                })
            };
            let mut hist = [0u32; 256];
            for (s, _) in candidates {
                for q in segments[*s].points(points) {
                    hist[q.reflectivity as usize] += 1;
                }
            }
            if let Some(o) = accept(&hist) {
                return Threshold::Value {
                    value: o.cut as f64 + 0.5,
                    separability: Some(o.separability),
                    contrast: Some(o.mean1 - o.mean0),
                };
            }
            let mut hist = [0u32; 256];
            for q in points {
                hist[q.reflectivity as usize] += 1;
            }
            match accept(&hist) {
                Some(o) => Threshold::Value {
                    value: o.cut as f64 + 0.5,
                    separability: Some(o.separability),
                    contrast: Some(o.mean1 - o.mean0),
                },
                None => Threshold::ReflectorBit,
            }
        }
    }
}

/// The paper's statistic: mean of the three most frequent values (ties: the lower value first).
pub fn mode_mean(values: &[u8]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mut hist = [0u16; 256];
    for &v in values {
        hist[v as usize] = hist[v as usize].saturating_add(1);
    }
    let mut top: [(u16, u8); 3] = [(0, 0); 3];
    for (v, &c) in hist.iter().enumerate() {
        if c == 0 {
            continue;
        }
        // Insert keeping the three largest counts; strict > keeps the lower value on ties.
        let mut item = (c, v as u8);
        for slot in top.iter_mut() {
            if item.0 > slot.0 {
                std::mem::swap(slot, &mut item);
            }
        }
    }
    let used = top.iter().filter(|t| t.0 > 0);
    Some(used.clone().map(|t| t.1 as f64).sum::<f64>() / used.count() as f64)
}

/// The median (mean of the middle two for an even count).
pub fn median(values: &mut [u8]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    values.sort_unstable();
    let n = values.len();
    Some(if n % 2 == 1 {
        values[n / 2] as f64
    } else {
        (values[n / 2 - 1] as f64 + values[n / 2] as f64) / 2.0
    })
}

/// What reading one face's sub-faces gave.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reading {
    /// The code, most significant bit at the segment's `from`.
    pub code: u32,
    /// Smallest |statistic − threshold| over the sub-faces (raw units; for the reflector bit,
    /// |fraction − 0.5| × 255).
    pub margin: f64,
    /// Dimmest 1 sub-face's statistic minus the brightest 0 sub-face's (same units), or
    /// infinity when every bit reads the same.
    pub split: f64,
    /// The bit (0 = the first read, at the segment's `from`) nearest the threshold, and the
    /// dimmest 1 bit (0 when no bit reads 1).
    pub weakest_bits: [u32; 2],
}

/// Collects into `values` the reflectivities of the points on sub-face `k` of `seg` (0 at
/// `seg.from`; the face taken `model_length` long, centred on the observed extent, cut into
/// `bits` equal sub-faces less `subface_guard` at each side) and returns how many of them
/// carry the reflector bit.
pub fn subface_values(
    p: &DetectorParams,
    points: &[ScanPoint],
    seg: &Segment,
    model_length: f64,
    bits: u32,
    k: u32,
    values: &mut Vec<u8>,
) -> usize {
    let t0 = seg.line.along(&seg.from);
    let t1 = seg.line.along(&seg.to);
    let start = 0.5 * (t0 + t1) - 0.5 * model_length;
    let w = model_length / bits as f64;
    let guard = p.subface_guard * w;
    let lo = start + k as f64 * w + guard;
    let hi = start + (k + 1) as f64 * w - guard;
    values.clear();
    let mut reflectors = 0usize;
    for q in seg.points(points) {
        let t = seg.line.along(&q.position);
        if t >= lo && t <= hi {
            values.push(q.reflectivity);
            reflectors += q.reflector as usize;
        }
    }
    reflectors
}

/// Reads the `bits` sub-faces of `seg` in scan order (bit `bits-1` at `seg.from`, see
/// [`subface_values`]); `None` when a sub-face has too few points. `values` is a work buffer the
/// caller keeps (its contents on entry do not matter), so that reading allocates nothing.
pub fn read_code(
    p: &DetectorParams,
    points: &[ScanPoint],
    seg: &Segment,
    model_length: f64,
    bits: u32,
    threshold: Threshold,
    values: &mut Vec<u8>,
) -> Option<Reading> {
    let mut code = 0u32;
    let mut margin = f64::INFINITY;
    let mut dimmest_one = f64::INFINITY;
    let mut brightest_zero = f64::NEG_INFINITY;
    let mut weakest_bits = [0u32; 2];
    for k in 0..bits {
        let reflectors = subface_values(p, points, seg, model_length, bits, k, values);
        if values.len() < p.min_subface_points {
            return None;
        }
        // The statistic and the threshold on one scale (the reflector fraction × 255).
        let (stat, value) = match threshold {
            Threshold::ReflectorBit => {
                let f = reflectors as f64 / values.len() as f64;
                (f * 255.0, 127.5)
            }
            Threshold::Value { value, .. } => {
                let stat = match p.statistic {
                    ReflectivityStatistic::Median => median(values)?,
                    ReflectivityStatistic::ModeMean => mode_mean(values)?,
                };
                (stat, value)
            }
        };
        let bit = match threshold {
            Threshold::ReflectorBit => stat >= value,
            Threshold::Value { .. } => stat > value,
        };
        if bit {
            if stat < dimmest_one {
                dimmest_one = stat;
                weakest_bits[1] = k;
            }
        } else {
            brightest_zero = brightest_zero.max(stat);
        }
        code = (code << 1) | bit as u32;
        let m = (stat - value).abs();
        if m < margin {
            margin = m;
            weakest_bits[0] = k;
        }
    }
    let split = if dimmest_one.is_finite() && brightest_zero.is_finite() {
        dimmest_one - brightest_zero
    } else {
        f64::INFINITY
    };
    Some(Reading {
        code,
        margin,
        split,
        weakest_bits,
    })
}

/// Beam spacing (m) along a segment seen from `scanner` with angular resolution `res`.
pub fn beam_spacing(seg: &Segment, scanner: &Point2<f64>, res: f64) -> f64 {
    let mid = nalgebra::center(&seg.from, &seg.to);
    let v = mid - scanner;
    let r = v.norm();
    let cos = if r > 0.0 {
        (seg.line.normal().dot(&v) / r).abs()
    } else {
        1.0
    };
    r * res.abs() / cos.max(MIN_COS_INCIDENCE)
}

/// The smallest reading margin a face needs to count as coded: `min_code_margin` of half the
/// class separation (raw units), or of half the reflector-bit scale (127.5); no floor for a
/// fixed threshold, whose classes are unknown.
pub fn required_margin(p: &DetectorParams, threshold: Threshold) -> f64 {
    match threshold {
        Threshold::Value {
            contrast: Some(c), ..
        } => p.min_code_margin * 0.5 * c,
        Threshold::Value { contrast: None, .. } => 0.0,
        Threshold::ReflectorBit => p.min_code_margin * 127.5,
    }
}

/// The smallest split between a face's 1 and 0 sub-faces for it to count as coded:
/// `min_bit_contrast` of the tape/paper separation (raw units), or of the reflector-bit scale
/// (255); no floor for a fixed threshold, whose classes are unknown.
pub fn required_split(p: &DetectorParams, threshold: Threshold) -> f64 {
    match threshold {
        Threshold::Value {
            contrast: Some(c), ..
        } => p.min_bit_contrast * c,
        Threshold::Value { contrast: None, .. } => 0.0,
        Threshold::ReflectorBit => p.min_bit_contrast * 255.0,
    }
}

/// Builds the coded face of segment `index` read as `reading` in scan order.
pub fn coded_face(
    index: usize,
    seg: &Segment,
    reading: &Reading,
    bits: u32,
    model_length: f64,
    spacing: f64,
) -> CodedFace {
    CodedFace {
        segment: index,
        code: reading.code,
        reversed_code: reverse_bits(reading.code, bits),
        from: seg.from,
        to: seg.to,
        points: seg.points.len(),
        point_range: seg.points.clone(),
        length: seg.length,
        bits,
        model_length,
        line: seg.line,
        spacing,
        margin: reading.margin,
        split: reading.split,
        weakest_bits: reading.weakest_bits,
        assignment: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn otsu_separates_two_classes_and_refuses_one() {
        let mut h = [0u32; 256];
        h[40] = 30;
        h[45] = 30;
        h[200] = 20;
        h[210] = 20;
        let o = otsu(&h).unwrap();
        assert!((45..200).contains(&o.cut));
        assert!(o.separability > 0.95);
        let mut one = [0u32; 256];
        one[100] = 50;
        assert!(otsu(&one).is_none());
        assert!(otsu(&[0u32; 256]).is_none());
    }

    #[test]
    fn statistics() {
        assert_eq!(mode_mean(&[10, 10, 20, 20, 30, 40]), Some(20.0));
        assert_eq!(mode_mean(&[7]), Some(7.0));
        assert_eq!(mode_mean(&[]), None);
        assert_eq!(median(&mut [5, 1, 3]), Some(3.0));
        assert_eq!(median(&mut [5, 1, 3, 7]), Some(4.0));
        assert_eq!(median(&mut []), None);
    }
}
