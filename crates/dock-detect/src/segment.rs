//! Points → straight segments: adaptive breakpoints, iterative end-point fit (IEPF), merging
//! of collinear neighbours, total-least-squares refit.
//!
//! Every threshold that decides "still one straight surface" grows with the range noise
//! σ(r) and allows for [`DetectorParams::tape_bias_m`], so the few millimetres reflective tape
//! adds to the range (sick_safetyscanners #67) do not cut a coded face at a tape/paper edge.

use std::ops::Range;

use nalgebra::{Matrix2, Point2};

use crate::geometry::{Line, RunSums, direction};
use crate::params::DetectorParams;
use crate::points::ScanPoint;

/// A straight run of neighbouring points.
#[derive(Clone, Debug, PartialEq)]
pub struct Segment {
    /// The points, as indices into `ScanFeatures::points` (contiguous, in scan order; the
    /// point at a corner goes to the side it lies closer to).
    pub points: Range<usize>,
    /// TLS line through the points; the direction runs in scan order.
    pub line: Line,
    /// Projection of the first point in scan order onto the line (base_link).
    pub from: Point2<f64>,
    /// Projection of the last point.
    pub to: Point2<f64>,
    /// Extent of the projections (m).
    pub length: f64,
    /// Scatter (covariance) of the points, m².
    pub covariance: Matrix2<f64>,
    /// RMS distance of the points from the line (m).
    pub rms: f64,
    /// Mean range of the points (m).
    pub mean_range: f64,
}

impl Segment {
    /// The segment's points.
    pub fn points<'a>(&self, all: &'a [ScanPoint]) -> &'a [ScanPoint] {
        &all[self.points.clone()]
    }

    /// The reflectivities of its points, in scan order.
    pub fn reflectivities<'a>(&self, all: &'a [ScanPoint]) -> impl Iterator<Item = u8> + 'a {
        all[self.points.clone()].iter().map(|p| p.reflectivity)
    }
}

/// Counts of the segmentation stage.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SegmentCounts {
    /// Runs between breakpoints.
    pub clusters: usize,
    /// Segments kept.
    pub segments: usize,
    /// Pieces dropped for having fewer than `min_segment_points` points.
    pub short: usize,
}

/// Threshold for "this point is off the line" at range `r` (m).
fn split_threshold(p: &DetectorParams, r: f64) -> f64 {
    p.split_min_m
        .max(p.split_sigma_k * p.sigma_at(r) + p.tape_bias_m)
}

/// Work buffers of [`segment_with`], kept from scan to scan by the caller: once they have
/// grown to the largest scan seen, segmenting allocates nothing.
#[derive(Debug, Default)]
pub struct SegmentScratch {
    /// sin Δφ / sin(λ − Δφ) per beam gap.
    ratio: Vec<f64>,
    bufs: Buffers,
}

/// Segments `points` (in scan order) taken with angular resolution `resolution` (rad).
pub fn segment(
    p: &DetectorParams,
    points: &[ScanPoint],
    resolution: f64,
    out: &mut Vec<Segment>,
) -> SegmentCounts {
    segment_with(p, points, resolution, out, &mut SegmentScratch::default())
}

/// [`segment`] with its work buffers in `scratch` (the result does not depend on what they
/// held before).
pub fn segment_with(
    p: &DetectorParams,
    points: &[ScanPoint],
    resolution: f64,
    out: &mut Vec<Segment>,
    scratch: &mut SegmentScratch,
) -> SegmentCounts {
    out.clear();
    let mut counts = SegmentCounts::default();
    if points.is_empty() {
        return counts;
    }
    let lambda = p.break_lambda_deg.to_radians();
    let res = resolution.abs();
    // sin Δφ / sin(λ − Δφ) per beam gap, computed once per scan rather than per point.
    let SegmentScratch { ratio, bufs } = scratch;
    ratio.clear();
    ratio.extend((0..=p.max_gap_beams + 1).map(|g| {
        let dphi = g as f64 * res;
        let q = dphi.sin() / (lambda - dphi).sin();
        // NaN marks a gap that always breaks (see `is_break`).
        if g == 0 || dphi >= lambda || !q.is_finite() {
            f64::NAN
        } else {
            q
        }
    }));
    let ratio = &ratio[..];
    // Buffers shared by all clusters of the scan: one allocation each, not one per cluster.
    bufs.prefix.sums.reserve(points.len() + 1);
    // The allowance k·σ(r) + tape bias, with σ(r) = σ0 + σ1·max(r, 0) (`sigma_at`), as one
    // constant and one slope, made once per scan.
    let ks = p.break_sigma_k;
    let (c0, c1) = (
        ks * p.noise_sigma_m + p.tape_bias_m,
        ks * p.noise_sigma_per_m,
    );
    // Beams in reverse order wrap to a gap beyond the table: a break. A repeated beam (gap
    // 0) and a gap too wide for λ have a NaN ratio, which no distance passes: a break too.
    let is_break = |a: &ScanPoint, b: &ScanPoint| {
        let gap = b.beam.wrapping_sub(a.beam) as usize;
        match ratio.get(gap) {
            Some(&q) => {
                // A scan's points have finite ranges: the plain comparison is `f64::min`.
                let r = if b.range < a.range { b.range } else { a.range };
                let dmax = r * q + c1 * r.max(0.0) + c0;
                // With a NaN ratio `<=` is false: no gap is bridged.
                let bridged = (b.position - a.position).norm_squared() <= dmax * dmax;
                !bridged
            }
            None => true,
        }
    };
    let mut start = 0;
    for (k, w) in points.windows(2).enumerate() {
        if is_break(&w[0], &w[1]) {
            cluster(p, points, start..k + 1, bufs, &mut counts, out);
            start = k + 1;
        }
    }
    cluster(p, points, start..points.len(), bufs, &mut counts, out);
    counts.segments = out.len();
    counts
}

/// Work buffers shared by the clusters of one scan.
#[derive(Debug, Default)]
struct Buffers {
    pieces: Vec<(usize, usize)>,
    spare: Vec<(usize, usize)>,
    stack: Vec<(usize, usize)>,
    prefix: Prefix,
}

/// The segments of one cluster (a run between breakpoints), appended to `out`.
fn cluster(
    p: &DetectorParams,
    points: &[ScanPoint],
    run: Range<usize>,
    b: &mut Buffers,
    counts: &mut SegmentCounts,
    out: &mut Vec<Segment>,
) {
    counts.clusters += 1;
    if run.len() < p.min_segment_points {
        counts.short += 1;
        return;
    }
    let Buffers {
        pieces,
        spare,
        stack,
        prefix,
    } = b;
    pieces.clear();
    prefix.build(points, run.start, run.end);
    iepf(p, points, run.start, run.end - 1, stack, pieces);
    merge(p, points, prefix, pieces);
    if peel_ends(p, points, prefix, pieces, spare) {
        merge(p, points, prefix, pieces);
    }
    refine_boundaries(points, prefix, pieces);
    for &(s, e) in pieces.iter() {
        if e + 1 - s < p.min_segment_points {
            counts.short += 1;
            continue;
        }
        if let Some(seg) = make_segment(points, prefix, s, e) {
            out.push(seg);
        } else {
            counts.short += 1;
        }
    }
}

/// Iterative end-point fit of the inclusive run `s..=e`, without recursion (an outsider's
/// scan cannot overflow the stack). Pieces come out in scan order; `stack` is a work buffer.
fn iepf(
    p: &DetectorParams,
    pts: &[ScanPoint],
    s: usize,
    e: usize,
    stack: &mut Vec<(usize, usize)>,
    out: &mut Vec<(usize, usize)>,
) {
    stack.clear();
    stack.push((s, e));
    while let Some((s, e)) = stack.pop() {
        if e < s + 2 {
            if e >= s {
                out.push((s, e));
            }
            continue;
        }
        let a = pts[s].position;
        let b = pts[e].position;
        let dir = direction(b - a);
        let inner = &pts[s + 1..e];
        let best = match dir {
            Some(u) => farthest(inner, s + 1, |q| (q.position - a).perp(&u).abs()),
            // Coincident end points: distance from the start instead.
            None => farthest(inner, s + 1, |q| (q.position - a).norm()),
        };
        let (k, d) = best.unwrap_or((s, -1.0));
        if d > split_threshold(p, pts[k].range) {
            // The split point goes to the side whose chord it lies closer to: it is the point
            // nearest the corner, but on one of the two surfaces only.
            let chord_distance = |i: usize, j: usize| {
                direction(pts[j].position - pts[i].position)
                    .map(|u| (pts[k].position - pts[i].position).perp(&u).abs())
                    .unwrap_or(f64::INFINITY)
            };
            let left = if k >= s + 2 {
                chord_distance(s, k - 1)
            } else {
                f64::INFINITY
            };
            let right = if e >= k + 2 {
                chord_distance(k + 1, e)
            } else {
                f64::INFINITY
            };
            let (l, r) = if left <= right {
                ((s, k), (k + 1, e))
            } else {
                ((s, k - 1), (k, e))
            };
            // Right half first on the stack, so the left half is handled (and output) first.
            stack.push(r);
            stack.push(l);
        } else {
            out.push((s, e));
        }
    }
}

/// The first of `pts` with the largest `dist`, as (its index plus `offset`, its distance);
/// `None` for no points. Two running maxima, over the points at even and at odd positions,
/// are merged at the end (the larger, the earlier on a tie): the same point as one running
/// maximum gives, with half the chain of comparisons.
fn farthest(
    pts: &[ScanPoint],
    offset: usize,
    dist: impl Fn(&ScanPoint) -> f64,
) -> Option<(usize, f64)> {
    if pts.is_empty() {
        return None;
    }
    let (mut even, mut odd) = ((0, -1.0), (1, -1.0));
    let (pairs, rest) = pts.as_chunks::<2>();
    for (k, [p0, p1]) in pairs.iter().enumerate() {
        let (d0, d1) = (dist(p0), dist(p1));
        if d0 > even.1 {
            even = (2 * k, d0);
        }
        if d1 > odd.1 {
            odd = (2 * k + 1, d1);
        }
    }
    if let [last] = rest {
        let d = dist(last);
        if d > even.1 {
            even = (pts.len() - 1, d);
        }
    }
    let best = if odd.1 > even.1 || (odd.1 == even.1 && odd.0 < even.0) {
        odd
    } else {
        even
    };
    Some((best.0 + offset, best.1))
}

/// Prefix sums of point moments over one cluster, relative to its first point (small
/// coordinates keep the sums' rounding far below a segment's scatter), so that the TLS line
/// of any run costs O(1).
#[derive(Debug, Default)]
struct Prefix {
    start: usize,
    origin: Point2<f64>,
    sums: Vec<RunSums>,
}

impl Prefix {
    /// Sums over the cluster `pts[start..end]`.
    fn build(&mut self, pts: &[ScanPoint], start: usize, end: usize) {
        self.start = start;
        self.origin = pts[start].position;
        self.sums.clear();
        // `segment` reserves for the whole scan once: no reallocation per cluster.
        self.sums.reserve(end - start + 1);
        let mut m = RunSums::default();
        self.sums.push(m);
        let origin = self.origin;
        // `extend` of a mapped slice iterator writes without a capacity check per point.
        self.sums.extend(pts[start..end].iter().map(|q| {
            m.push(&Point2::from(q.position - origin));
            m
        }));
    }

    /// The TLS line and scatter of the inclusive run `s..=e` (indices into the points).
    fn line(&self, s: usize, e: usize) -> Option<(Line, Matrix2<f64>)> {
        let m = self.sums[e + 1 - self.start].since(&self.sums[s - self.start], e + 1 - s);
        let (mut line, cov) = m.line()?;
        line.point += self.origin.coords;
        Some((line, cov))
    }
}

/// Merges neighbouring pieces while their union is still straight.
fn merge(p: &DetectorParams, pts: &[ScanPoint], prefix: &Prefix, pieces: &mut Vec<(usize, usize)>) {
    let mut i = 0;
    while i + 1 < pieces.len() {
        let (s, _) = pieces[i];
        let (_, e) = pieces[i + 1];
        let Some((l, _)) = prefix.line(s, e) else {
            i += 1;
            continue;
        };
        let on = |k: usize| {
            l.signed_distance(&pts[k].position).abs() <= split_threshold(p, pts[k].range)
        };
        // Up to MAX_END_TRIM stray beams at the union's outer ends (a grazing neighbour
        // surface) are split off rather than stopping the merge.
        let mut s2 = s;
        while s2 < e && s2 - s < MAX_END_TRIM && !on(s2) {
            s2 += 1;
        }
        let mut e2 = e;
        while e2 > s2 && e - e2 < MAX_END_TRIM && !on(e2) {
            e2 -= 1;
        }
        // Each point against the threshold at its own range; stops at the first point off.
        let ok = e2 >= s2 + 2 && (s2..=e2).all(on);
        if ok {
            let mut merged = [(s2, e2); 3];
            let mut n = 0;
            if s2 > s {
                merged[n] = (s, s2 - 1);
                n += 1;
            }
            merged[n] = (s2, e2);
            n += 1;
            if e2 < e {
                merged[n] = (e2 + 1, e);
                n += 1;
            }
            // Continue with the merged piece; past a split-off tail, which must not be
            // merged back in (that would split it off again, for ever).
            let at = i + usize::from(s2 > s) + usize::from(e2 < e);
            pieces.splice(i..i + 2, merged[..n].iter().copied());
            i = at;
        } else {
            i += 1;
        }
    }
}

/// Splits off the end points of each piece that lie off its TLS line: a few beams on a
/// grazing surface next to a face (a leg's plain side) can end up in a piece of the face, and
/// keep that piece from merging with the rest of the face. Returns whether anything moved.
/// `out` is a work buffer (it ends up holding the old pieces).
fn peel_ends(
    p: &DetectorParams,
    pts: &[ScanPoint],
    prefix: &Prefix,
    pieces: &mut Vec<(usize, usize)>,
    out: &mut Vec<(usize, usize)>,
) -> bool {
    out.clear();
    let mut moved = false;
    for &(s0, e0) in pieces.iter() {
        let (mut s, mut e) = (s0, e0);
        for _ in 0..MAX_BOUNDARY_MOVES {
            if e < s + p.min_segment_points {
                break;
            }
            // Each end against the line of the rest (leave-one-out): an outlying end point
            // pulls a short piece's own line toward itself and would hide.
            let off = |k: usize, s: usize, e: usize| {
                prefix.line(s, e).is_some_and(|(l, _)| {
                    l.signed_distance(&pts[k].position).abs() > split_threshold(p, pts[k].range)
                })
            };
            if off(s, s + 1, e) {
                s += 1;
            } else if off(e, s, e - 1) {
                e -= 1;
            } else {
                break;
            }
        }
        if s > s0 {
            out.push((s0, s - 1));
            moved = true;
        }
        out.push((s, e));
        if e < e0 {
            out.push((e + 1, e0));
            moved = true;
        }
    }
    std::mem::swap(pieces, out);
    moved
}

/// Most stray beams split off each outer end of two pieces being merged: next to a face, a
/// grazing surface contributes one to three beams that lie off the face's line.
const MAX_END_TRIM: usize = 3;

/// Most points moved across one boundary: IEPF misplaces the points within the split
/// threshold of a corner — a few beams, up to about 20 next to a grazing face; the cap keeps
/// a pathological scan linear.
const MAX_BOUNDARY_MOVES: usize = 32;

/// Moves the points next to each boundary between neighbouring pieces to the piece whose TLS
/// line they are closer to: IEPF splits at the point farthest from the chord, which may sit a
/// beam or two beside the true corner.
fn refine_boundaries(pts: &[ScanPoint], prefix: &Prefix, pieces: &mut [(usize, usize)]) {
    for i in 0..pieces.len().saturating_sub(1) {
        for _ in 0..MAX_BOUNDARY_MOVES {
            let (a, b) = (pieces[i], pieces[i + 1]);
            // Lines refitted after every move (O(1) from the prefix sums).
            let (Some((la, _)), Some((lb, _))) = (prefix.line(a.0, a.1), prefix.line(b.0, b.1))
            else {
                break;
            };
            let d = |l: &Line, k: usize| l.signed_distance(&pts[k].position).abs();
            if a.1 > a.0 + 2 && d(&lb, a.1) < d(&la, a.1) {
                pieces[i].1 -= 1;
                pieces[i + 1].0 -= 1;
            } else if b.1 > b.0 + 2 && d(&la, b.0) < d(&lb, b.0) {
                pieces[i].1 += 1;
                pieces[i + 1].0 += 1;
            } else {
                break;
            }
        }
    }
}

fn make_segment(pts: &[ScanPoint], prefix: &Prefix, s: usize, e: usize) -> Option<Segment> {
    let (mut line, covariance) = prefix.line(s, e)?;
    let run = &pts[s..=e];
    // Direction in scan order.
    if line.along(&run[run.len() - 1].position) < line.along(&run[0].position) {
        line.direction = -line.direction;
    }
    let (mut tmin, mut tmax) = (f64::INFINITY, f64::NEG_INFINITY);
    // Two partial sums each, of the even and the odd points: each addition waits for the one
    // before it, and two chains run side by side.
    let (mut ss, mut rsum) = ([0.0; 2], [0.0; 2]);
    let (u, n) = (line.direction.into_inner(), line.normal());
    let mut add = |q: &ScanPoint, k: usize| {
        let v = q.position - line.point;
        // Plain comparisons give what `f64::min`/`max` give from these starting values (a
        // NaN never replaces the running extent), without their NaN handling.
        let t = u.dot(&v);
        if t < tmin {
            tmin = t;
        }
        if t > tmax {
            tmax = t;
        }
        let d = n.dot(&v);
        ss[k] += d * d;
        rsum[k] += q.range;
    };
    let (pairs, rest) = run.as_chunks::<2>();
    for [q0, q1] in pairs {
        add(q0, 0);
        add(q1, 1);
    }
    if let [q] = rest {
        add(q, 0);
    }
    let (ss, rsum) = (ss[0] + ss[1], rsum[0] + rsum[1]);
    let n = run.len() as f64;
    Some(Segment {
        points: s..e + 1,
        line,
        from: line.at(tmin),
        to: line.at(tmax),
        length: tmax - tmin,
        covariance,
        rms: (ss / n).sqrt(),
        mean_range: rsum / n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pt(beam: u32, x: f64, y: f64) -> ScanPoint {
        ScanPoint {
            beam,
            position: Point2::new(x, y),
            range: (x * x + y * y).sqrt(),
            reflectivity: 0,
            reflector: false,
        }
    }

    /// Points of an ideal L seen from the origin: a wall at x = 1 then a wall at y = 0.3.
    fn l_shape() -> Vec<ScanPoint> {
        let mut v = Vec::new();
        let mut beam = 0;
        let res = 0.2f64.to_radians();
        let mut a: f64 = -0.2;
        while a < 0.6 {
            let (s, c) = a.sin_cos();
            // Ray hits x = 1 or y = 0.3, whichever is nearer.
            let t1 = 1.0 / c;
            let t2 = if s > 0.0 { 0.3 / s } else { f64::INFINITY };
            let t = t1.min(t2);
            v.push(pt(beam, t * c, t * s));
            beam += 1;
            a += res;
        }
        v
    }

    #[test]
    fn an_l_splits_into_two_straight_segments() {
        let pts = l_shape();
        let mut out = Vec::new();
        let c = segment(
            &DetectorParams::default(),
            &pts,
            0.2f64.to_radians(),
            &mut out,
        );
        assert_eq!(c.segments, 2, "{out:?}");
        assert!(out[0].line.direction.x.abs() < 1e-9);
        assert!(out[1].line.direction.y.abs() < 1e-9);
        // The runs are contiguous and every point is on its own segment's line.
        assert_eq!(out[0].points.end, out[1].points.start);
        assert!(out[0].rms < 1e-9 && out[1].rms < 1e-9);
    }

    #[test]
    fn a_jump_breaks_and_collinear_runs_stay_whole() {
        let mut pts: Vec<_> = (0..50)
            .map(|i| pt(i, 1.0, -0.25 + i as f64 * 0.005))
            .collect();
        pts.extend((50..100).map(|i| pt(i, 2.0, -0.25 + i as f64 * 0.01)));
        let mut out = Vec::new();
        segment(&DetectorParams::default(), &pts, 0.005, &mut out);
        assert_eq!(out.len(), 2);
        assert_eq!(out[0].points, 0..50);
        assert!((out[0].length - 49.0 * 0.005).abs() < 1e-9);
    }

    /// Regression: a grazing beam at a face's end pulled a short IEPF piece's line off the
    /// face, the piece could not merge back, and the face came out 3 cm short.
    #[test]
    fn an_outlying_end_point_does_not_keep_a_face_cut() {
        let mut pts = vec![pt(0, 1.0 - 0.022, -0.002)];
        // A face at x = 1 with ±2.5 mm alternating noise, 1.75 mm spacing.
        pts.extend((1..121).map(|i| {
            let noise = if i % 2 == 0 { 0.0025 } else { -0.0025 };
            pt(i, 1.0 + noise, i as f64 * 0.00175)
        }));
        let mut out = Vec::new();
        segment(&DetectorParams::default(), &pts, 0.00175, &mut out);
        let longest = out.iter().map(|s| s.length).fold(0.0, f64::max);
        // Within a few beams of the full face (the outlier and its neighbours may go).
        assert!((longest - 119.0 * 0.00175).abs() < 4.0 * 0.00175, "{out:?}");
    }

    /// Regression (fixtures/both-legs scan 12): a sparse face seen at grazing incidence lost
    /// its points next to the corner to the dense neighbour face, came out short and was not
    /// read. Points near a corner stay with the face whose line they are closer to.
    #[test]
    fn a_sparse_grazing_face_keeps_its_corner_points() {
        let mut pts: Vec<_> = (0..120).map(|i| pt(i, 1.0, i as f64 * 0.00175)).collect();
        let y = 119.0 * 0.00175;
        pts.extend((0..17).map(|k| pt(120 + k, 1.004 + 0.012 * k as f64, y)));
        let mut out = Vec::new();
        segment(&DetectorParams::default(), &pts, 0.00175, &mut out);
        assert_eq!(out.len(), 2, "{out:?}");
        assert_eq!(out[1].points.len(), 17, "{out:?}");
    }

    /// Points whose beam indices repeat or run backwards (`segment` takes any points) break
    /// the run there, as a gap too wide to bridge does.
    #[test]
    fn repeated_or_reversed_beams_break() {
        let p = DetectorParams::default();
        let line = |beams: &[u32]| -> Vec<ScanPoint> {
            let mut v: Vec<_> = (0..40).map(|i| pt(i, 1.0, i as f64 * 0.002)).collect();
            v.extend(
                beams
                    .iter()
                    .enumerate()
                    .map(|(k, &b)| pt(b, 1.0, (40 + k) as f64 * 0.002)),
            );
            v
        };
        let mut out = Vec::new();
        let next: Vec<u32> = (40..80).collect();
        assert_eq!(segment(&p, &line(&next), 0.002, &mut out).clusters, 1);
        let repeated: Vec<u32> = (39..79).collect();
        assert_eq!(segment(&p, &line(&repeated), 0.002, &mut out).clusters, 2);
        let backwards: Vec<u32> = (0..40).collect();
        assert_eq!(segment(&p, &line(&backwards), 0.002, &mut out).clusters, 2);
    }

    proptest::proptest! {
        /// The two running maxima pick what one running maximum picks: the first of the
        /// farthest points, also among ties (coordinates on a coarse grid make many).
        #[test]
        fn the_farthest_point_is_the_first_of_the_farthest(
            ys in proptest::collection::vec(-4i32..=4, 0..40),
        ) {
            let pts: Vec<_> = ys
                .iter()
                .enumerate()
                .map(|(i, &y)| pt(i as u32, i as f64 * 0.01, f64::from(y) * 0.001))
                .collect();
            let (a, u) = (Point2::new(0.0, 0.0), nalgebra::Vector2::new(1.0, 0.0));
            let mut want: Option<(usize, f64)> = None;
            for (k, q) in pts.iter().enumerate() {
                let d = (q.position - a).perp(&u).abs();
                if want.is_none_or(|w| d > w.1) {
                    want = Some((k + 7, d));
                }
            }
            let dist = |q: &ScanPoint| (q.position - a).perp(&u).abs();
            proptest::prop_assert_eq!(farthest(&pts, 7, dist), want);
        }
    }

    #[test]
    fn one_point_coincident_points_and_empty_input() {
        let mut out = Vec::new();
        let p = DetectorParams::default();
        assert_eq!(segment(&p, &[], 0.01, &mut out).segments, 0);
        assert_eq!(segment(&p, &[pt(0, 1.0, 0.0)], 0.01, &mut out).segments, 0);
        let same: Vec<_> = (0..20).map(|i| pt(i, 1.0, 0.0)).collect();
        assert_eq!(segment(&p, &same, 0.01, &mut out).segments, 0);
    }
}
