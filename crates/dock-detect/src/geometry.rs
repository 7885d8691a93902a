//! Small plane-geometry helpers: total-least-squares lines, angle wrapping, closed-form
//! Procrustes. Degenerate input (one point, coincident points, parallel lines) returns `None`
//! instead of a NaN.

use nalgebra::{Matrix2, Matrix2x3, Point2, Rotation2, Translation2, Unit, UnitComplex, Vector2};

use crate::model::Pose;

/// Below this length (m) a vector has no usable direction: far under any face or beam spacing
/// (0.1° at 0.5 m is 0.9 mm) and far above the 1e-16 relative rounding of f64 coordinates.
pub const DIRECTION_EPS: f64 = 1e-9;

/// Below this |sin| of the angle between two lines (about 0.06°) they count as parallel and
/// have no usable intersection: the intersection's error grows as 1/sin.
pub const PARALLEL_EPS: f64 = 1e-3;

/// Below this spread (m², the larger eigenvalue of a point scatter) the points are one point.
pub const SPREAD_EPS: f64 = 1e-12;

/// Wraps an angle to (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    if !a.is_finite() {
        return a;
    }
    let two_pi = std::f64::consts::TAU;
    let mut w = a.rem_euclid(two_pi); // [0, 2π)
    if w > std::f64::consts::PI {
        w -= two_pi;
    }
    w
}

/// The yaw of a pose wrapped to (−π, π].
pub fn yaw_of(pose: &Pose) -> f64 {
    wrap_angle(pose.rotation.angle())
}

/// Builds a pose from x, y and yaw (radians).
pub fn pose(x: f64, y: f64, yaw: f64) -> Pose {
    Pose::from_parts(Translation2::new(x, y), UnitComplex::new(yaw))
}

/// d(R(yaw) c + t)/d(tx, ty, yaw): how a point `c` of the station frame moves in base_link
/// with the pose, to carry the pose covariance to that point (J Σ Jᵀ).
pub fn point_jacobian(yaw: f64, c: &Point2<f64>) -> Matrix2x3<f64> {
    let (s, co) = yaw.sin_cos();
    Matrix2x3::new(1.0, 0.0, -s * c.x - co * c.y, 0.0, 1.0, co * c.x - s * c.y)
}

/// A direction built without a NaN: `None` when `v` is shorter than [`DIRECTION_EPS`].
pub fn direction(v: Vector2<f64>) -> Option<Unit<Vector2<f64>>> {
    Unit::try_new(v, DIRECTION_EPS)
}

/// An infinite line through `point` along `direction`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Line {
    /// A point on the line (for fitted lines: the centroid of the points).
    pub point: Point2<f64>,
    /// Unit direction.
    pub direction: Unit<Vector2<f64>>,
}

impl Line {
    /// The unit normal, the direction turned +90°.
    pub fn normal(&self) -> Vector2<f64> {
        Vector2::new(-self.direction.y, self.direction.x)
    }

    /// Signed distance of `p` from the line (positive on the normal's side).
    pub fn signed_distance(&self, p: &Point2<f64>) -> f64 {
        self.normal().dot(&(p - self.point))
    }

    /// Coordinate of `p`'s projection along the line, from `point`.
    pub fn along(&self, p: &Point2<f64>) -> f64 {
        self.direction.dot(&(p - self.point))
    }

    /// The point at coordinate `t` along the line.
    pub fn at(&self, t: f64) -> Point2<f64> {
        self.point + self.direction.into_inner() * t
    }

    /// The intersection with `other`, `None` when the lines are parallel ([`PARALLEL_EPS`]).
    pub fn intersect(&self, other: &Line) -> Option<Point2<f64>> {
        let d1 = self.direction.into_inner();
        let d2 = other.direction.into_inner();
        let cross = d1.perp(&d2);
        if cross.abs() < PARALLEL_EPS {
            return None;
        }
        let t = (other.point - self.point).perp(&d2) / cross;
        Some(self.at(t))
    }
}

/// A total-least-squares line fit with the statistics the detector keeps.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LineFit {
    /// The line through the centroid along the principal axis.
    pub line: Line,
    /// The points' scatter (covariance) matrix, m².
    pub covariance: Matrix2<f64>,
    /// RMS perpendicular distance of the points from the line, m.
    pub rms: f64,
    /// Largest perpendicular distance, m.
    pub max_residual: f64,
}

/// Running sums for a TLS fit, so that fits of unions are O(1): the count and the
/// [`RunSums`] of the points.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Moments {
    n: f64,
    s: RunSums,
}

impl Moments {
    /// Adds one point.
    pub fn push(&mut self, p: &Point2<f64>) {
        self.n += 1.0;
        self.s.push(p);
    }

    /// The moments of a set of points.
    pub fn of<'a>(points: impl IntoIterator<Item = &'a Point2<f64>>) -> Moments {
        let mut m = Moments::default();
        for p in points {
            m.push(p);
        }
        m
    }

    /// Centroid and covariance, `None` for no points.
    pub fn centroid_covariance(&self) -> Option<(Point2<f64>, Matrix2<f64>)> {
        if self.n < 1.0 {
            return None;
        }
        let (n, s) = (self.n, &self.s);
        let cx = s.sx / n;
        let cy = s.sy / n;
        let cxx = (s.sxx / n - cx * cx).max(0.0);
        let cyy = (s.syy / n - cy * cy).max(0.0);
        let cxy = s.sxy / n - cx * cy;
        Some((Point2::new(cx, cy), Matrix2::new(cxx, cxy, cxy, cyy)))
    }

    /// The TLS line: `None` for fewer than two points or points that are all one point.
    pub fn line(&self) -> Option<(Line, Matrix2<f64>)> {
        if self.n < 2.0 {
            return None;
        }
        let (c, cov) = self.centroid_covariance()?;
        let (cxx, cxy, cyy) = (cov[(0, 0)], cov[(0, 1)], cov[(1, 1)]);
        if cxx + cyy < SPREAD_EPS {
            return None;
        }
        // Principal axis of a symmetric 2×2 matrix in closed form, without trigonometry:
        // the eigenvector of the larger eigenvalue λ, from whichever row of (C − λI) is
        // better conditioned.
        let half = 0.5 * (cxx - cyy);
        // The square root of the sum of squares rather than `hypot`: both terms are squares of
        // scatters of points within the scanner's range (no overflow or underflow to guard
        // against), and the libm call cost more than the rest of the fit of a short run.
        let lambda = 0.5 * (cxx + cyy) + (half * half + cxy * cxy).sqrt();
        let v1 = Vector2::new(cxy, lambda - cxx);
        let v2 = Vector2::new(lambda - cyy, cxy);
        let v = if v1.norm_squared() >= v2.norm_squared() {
            v1
        } else {
            v2
        };
        // Isotropic scatter (a disc, no line): any direction is as good; take x.
        let dir = direction(v).or_else(|| direction(Vector2::new(1.0, 0.0)))?;
        Some((
            Line {
                point: c,
                direction: dir,
            },
            cov,
        ))
    }
}

/// The sums of the coordinates and their products, [`Moments`] without the count: on their
/// own the prefix sums over a run of points, where the count of any stretch is the difference
/// of its two indices (the same value as a counted `n`, an integer in an `f64`), one sum less
/// to add and to store per point.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RunSums {
    sx: f64,
    sy: f64,
    sxx: f64,
    syy: f64,
    sxy: f64,
}

impl RunSums {
    /// Adds one point.
    pub fn push(&mut self, p: &Point2<f64>) {
        self.sx += p.x;
        self.sy += p.y;
        self.sxx += p.x * p.x;
        self.syy += p.y * p.y;
        self.sxy += p.x * p.y;
    }

    /// The moments of the `n` points summed in `self` but not in `earlier`.
    pub fn since(&self, earlier: &RunSums, n: usize) -> Moments {
        Moments {
            n: n as f64,
            s: RunSums {
                sx: self.sx - earlier.sx,
                sy: self.sy - earlier.sy,
                sxx: self.sxx - earlier.sxx,
                syy: self.syy - earlier.syy,
                sxy: self.sxy - earlier.sxy,
            },
        }
    }
}

/// Fits a TLS line to `points`; `None` when they do not define a direction.
pub fn fit_line(points: &[Point2<f64>]) -> Option<LineFit> {
    fit_line_iter(points.iter())
}

/// [`fit_line`] over an iterator that can be cloned (to compute residuals in a second pass).
pub fn fit_line_iter<'a, I>(points: I) -> Option<LineFit>
where
    I: Iterator<Item = &'a Point2<f64>> + Clone,
{
    let (line, covariance) = Moments::of(points.clone()).line()?;
    let mut ss = 0.0;
    let mut max: f64 = 0.0;
    let mut n = 0usize;
    for p in points {
        let d = line.signed_distance(p).abs();
        ss += d * d;
        max = max.max(d);
        n += 1;
    }
    Some(LineFit {
        line,
        covariance,
        rms: (ss / n as f64).sqrt(),
        max_residual: max,
    })
}

/// Closed-form weighted 2D Procrustes: the rigid pose `T` minimising
/// Σ w ‖T·model − observed‖². `None` when the model points have no spread (no rotation).
pub fn procrustes(pairs: &[(Point2<f64>, Point2<f64>, f64)]) -> Option<Pose> {
    let wsum: f64 = pairs.iter().map(|p| p.2).sum();
    if pairs.len() < 2 || wsum <= 0.0 || !wsum.is_finite() {
        return None;
    }
    let mut cm = Vector2::zeros();
    let mut co = Vector2::zeros();
    for (m, o, w) in pairs {
        cm += m.coords * *w;
        co += o.coords * *w;
    }
    cm /= wsum;
    co /= wsum;
    let (mut dot, mut cross, mut spread) = (0.0, 0.0, 0.0);
    for (m, o, w) in pairs {
        let a = m.coords - cm;
        let b = o.coords - co;
        dot += w * a.dot(&b);
        cross += w * a.perp(&b);
        spread += w * a.norm_squared();
    }
    if spread / wsum < SPREAD_EPS || dot.hypot(cross) < SPREAD_EPS {
        return None;
    }
    let rot = Rotation2::new(cross.atan2(dot));
    let t = co - rot * cm;
    Some(pose(t.x, t.y, rot.angle()))
}

/// Circular mean of angles with weights; `None` when they cancel out (e.g. 0 and π).
pub fn circular_mean(angles: impl IntoIterator<Item = (f64, f64)>) -> Option<f64> {
    let (c, s) = resultant(angles.into_iter().map(|(a, wt)| ((a.cos(), a.sin()), wt)))?;
    Some(wrap_angle(s.atan2(c)))
}

/// The weighted sum (cos, sin) of unit directions given as ((cos, sin), weight): the
/// direction of their circular mean, not normalised; `None` when they cancel out (below
/// [`CIRCULAR_EPS`] of the total weight) or the weights do not add up to more than zero.
pub fn resultant(turns: impl IntoIterator<Item = ((f64, f64), f64)>) -> Option<(f64, f64)> {
    let (mut s, mut c, mut w) = (0.0, 0.0, 0.0);
    for ((tc, ts), wt) in turns {
        s += wt * ts;
        c += wt * tc;
        w += wt;
    }
    if w <= 0.0 || s.hypot(c) < CIRCULAR_EPS * w {
        return None;
    }
    Some((c, s))
}

/// Below this resultant length (relative to the total weight) a circular mean is undefined:
/// the angles point in all directions. 1e-9 still gives atan2 nine good digits.
pub const CIRCULAR_EPS: f64 = 1e-9;

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn wrap_angle_is_half_open_at_minus_pi() {
        assert_eq!(wrap_angle(PI), PI);
        assert_eq!(wrap_angle(-PI), PI);
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-0.5) + 0.5).abs() < 1e-15);
        assert!((wrap_angle(2.0 * PI + 0.25) - 0.25).abs() < 1e-12);
    }

    #[test]
    fn tls_of_one_point_or_coincident_points_is_none() {
        assert!(fit_line(&[Point2::new(1.0, 2.0)]).is_none());
        assert!(fit_line(&[Point2::new(1.0, 2.0); 5]).is_none());
        assert!(fit_line(&[]).is_none());
    }

    #[test]
    fn tls_of_a_vertical_line_is_vertical() {
        let pts: Vec<_> = (0..10).map(|i| Point2::new(2.0, i as f64 * 0.1)).collect();
        let f = fit_line(&pts).unwrap();
        assert!(f.line.direction.x.abs() < 1e-12);
        assert!(f.rms < 1e-12);
    }

    #[test]
    fn parallel_lines_do_not_intersect() {
        let a = Line {
            point: Point2::new(0.0, 0.0),
            direction: direction(Vector2::new(1.0, 0.0)).unwrap(),
        };
        let b = Line {
            point: Point2::new(0.0, 1.0),
            direction: direction(Vector2::new(-1.0, 0.0)).unwrap(),
        };
        assert!(a.intersect(&b).is_none());
        let c = Line {
            point: Point2::new(3.0, 5.0),
            direction: direction(Vector2::new(0.0, 1.0)).unwrap(),
        };
        let x = a.intersect(&c).unwrap();
        assert!((x - Point2::new(3.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn zero_vector_has_no_direction() {
        assert!(direction(Vector2::zeros()).is_none());
        assert!(direction(Vector2::new(1e-12, 0.0)).is_none());
    }

    #[test]
    fn procrustes_recovers_a_pose_and_rejects_one_point() {
        let t = pose(1.0, -2.0, 0.7);
        let model = [
            Point2::new(0.0, 0.0),
            Point2::new(0.21, 0.0),
            Point2::new(0.0, 0.21),
        ];
        let pairs: Vec<_> = model.iter().map(|m| (*m, t * m, 1.0)).collect();
        let e = procrustes(&pairs).unwrap();
        assert!((e.translation.vector - t.translation.vector).norm() < 1e-12);
        assert!((e.rotation.angle() - 0.7).abs() < 1e-12);
        let same: Vec<_> = (0..3).map(|_| (model[0], model[0], 1.0)).collect();
        assert!(procrustes(&same).is_none());
    }

    #[test]
    fn circular_mean_crosses_pi_and_rejects_opposites() {
        let m = circular_mean([(PI - 0.1, 1.0), (-PI + 0.1, 1.0)]).unwrap();
        assert!((m.abs() - PI).abs() < 1e-12);
        assert!(circular_mean([(0.0, 1.0), (PI, 1.0)]).is_none());
        assert!(circular_mean(std::iter::empty()).is_none());
    }
}
