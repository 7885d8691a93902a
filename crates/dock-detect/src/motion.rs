//! The vehicle's motion during a sweep: a constant twist in base_link, its exponential (the
//! pose change over a time), its logarithm (the twist from two poses), and per-beam motion
//! compensation of a scan's points.
//!
//! A sweep of a microScan3 takes 22–28 ms; at 0.5 m/s the vehicle moves 11–14 mm meanwhile.
//! Every beam i is taken at `interbeam × i` after beam 0; [`compensate`] moves each point from
//! base_link at its own instant into base_link at one reference instant, so that the whole scan
//! looks as if it had been taken from one vehicle pose.

use nalgebra::{Point2, Vector2};

use crate::model::Pose;
use crate::points::ScanPoint;

/// The vehicle's velocity in its own frame (base_link): m/s and rad/s.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Twist {
    /// Forward speed (m/s).
    pub vx: f64,
    /// Leftward speed (m/s).
    pub vy: f64,
    /// Turn rate, counter-clockwise (rad/s).
    pub wz: f64,
}

/// Below this turn angle (rad) [`Twist::integrate`] uses the Taylor series of sin and cos; at
/// 0.05 rad the first term left out is below 2e-13 of the result, and a sweep at 90°/s turns
/// only 0.04 rad, so the per-beam path never calls `sin_cos`.
const SERIES_MAX_RAD: f64 = 0.05;

impl Twist {
    /// Standing still.
    pub const ZERO: Twist = Twist {
        vx: 0.0,
        vy: 0.0,
        wz: 0.0,
    };

    /// Whether all three components are exactly zero (then nothing is moved: the standing-
    /// still code path runs unchanged, bit for bit).
    pub fn is_zero(&self) -> bool {
        self.vx == 0.0 && self.vy == 0.0 && self.wz == 0.0
    }

    /// Whether all three components are finite.
    pub fn is_finite(&self) -> bool {
        self.vx.is_finite() && self.vy.is_finite() && self.wz.is_finite()
    }

    /// The pose of base_link `dt` seconds later, in base_link now, when driving this twist
    /// the whole time (the exponential map of SE(2)); `dt` may be negative.
    pub fn integrate(&self, dt: f64) -> Pose {
        let th = self.wz * dt;
        let (s, c, a, b) = if th.abs() < SERIES_MAX_RAD {
            // sin θ, cos θ, sin θ / θ, (1 − cos θ) / θ.
            let t2 = th * th;
            let s = th * (1.0 - t2 / 6.0 * (1.0 - t2 / 20.0 * (1.0 - t2 / 42.0)));
            let c = 1.0 - t2 / 2.0 * (1.0 - t2 / 12.0 * (1.0 - t2 / 30.0));
            let a = 1.0 - t2 / 6.0 * (1.0 - t2 / 20.0 * (1.0 - t2 / 42.0));
            let b = th / 2.0 * (1.0 - t2 / 12.0 * (1.0 - t2 / 30.0 * (1.0 - t2 / 56.0)));
            (s, c, a, b)
        } else {
            let (s, c) = th.sin_cos();
            (s, c, s / th, (1.0 - c) / th)
        };
        let (ux, uy) = (self.vx * dt, self.vy * dt);
        let t = Vector2::new(a * ux - b * uy, b * ux + a * uy);
        Pose::from_parts(
            t.into(),
            nalgebra::UnitComplex::from_cos_sin_unchecked(c, s),
        )
    }

    /// The constant twist that moves base_link by `delta` (the later pose in the earlier
    /// frame) in `dt` seconds (the logarithm of SE(2)); `None` for `dt` ≤ 0 or not finite.
    pub fn from_motion(delta: &Pose, dt: f64) -> Option<Twist> {
        if !(dt.is_finite() && dt > 0.0) {
            return None;
        }
        let th = delta.rotation.angle();
        let (a, b) = if th.abs() < 1e-9 {
            (1.0, th / 2.0)
        } else {
            (th.sin() / th, (1.0 - th.cos()) / th)
        };
        // Invert [[a, −b], [b, a]]: its determinant a² + b² is near 1 for any turn below π.
        let det = a * a + b * b;
        let (x, y) = (delta.translation.x, delta.translation.y);
        let ux = (a * x + b * y) / det;
        let uy = (-b * x + a * y) / det;
        let t = Twist {
            vx: ux / dt,
            vy: uy / dt,
            wz: th / dt,
        };
        t.is_finite().then_some(t)
    }
}

/// When each beam of a scan was taken, relative to the scan's reference instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SweepTiming {
    /// Time between two beams (s): the derived values' interbeam period.
    pub interbeam_s: f64,
    /// The reference instant, seconds after beam 0 (the pose offset of the detect line).
    pub reference_s: f64,
}

impl SweepTiming {
    /// The reference instant of a sweep of `beams` beams: its last beam. That is the latest
    /// instant the scan describes and the one closest to the moment its data arrive, so a
    /// controller extrapolates least from it.
    pub fn last_beam(beams: usize, interbeam_s: f64) -> SweepTiming {
        SweepTiming {
            interbeam_s,
            reference_s: beams.saturating_sub(1) as f64 * interbeam_s,
        }
    }

    /// Time of beam `i` relative to the reference instant (s, negative before it).
    pub fn beam_offset(&self, i: u32) -> f64 {
        f64::from(i) * self.interbeam_s - self.reference_s
    }
}

/// [`compensate`] splits a sweep into blocks of this many beams, from beam 0 on, and moves a
/// point by the exact motion ([`Twist::integrate`]) of its block's first beam composed with the
/// motion of the beams after it within the block, `exp((k+d)·h) = exp(k·h)·exp(d·h)` (a
/// constant twist's motions form a one-parameter group). The in-block motions, d = 0..63 beams,
/// are made once per scan by stepping from the identity: about 1e-16 of the rotation and
/// 2e-16 m of the translation per step, and at most 63 steps stay below 1e-14 rad, under
/// 1e-12 m on a point 64 m away (the longest range of a microScan3), far below the micrometre
/// the detect lines are written to.
pub const BLOCK_BEAMS: u32 = 64;

/// A rigid motion in the plane as plain numbers (cos, sin, translation), for [`compensate`]'s
/// table without nalgebra's wrappers.
#[derive(Clone, Copy, Debug)]
struct Motion {
    c: f64,
    s: f64,
    x: f64,
    y: f64,
}

impl Motion {
    const IDENTITY: Motion = Motion {
        c: 1.0,
        s: 0.0,
        x: 0.0,
        y: 0.0,
    };

    fn of(p: &Pose) -> Motion {
        Motion {
            c: p.rotation.cos_angle(),
            s: p.rotation.sin_angle(),
            x: p.translation.x,
            y: p.translation.y,
        }
    }

    /// `self · step`: this motion followed by `step` (in the moved frame).
    #[inline(always)]
    fn then(&self, step: &Motion) -> Motion {
        Motion {
            c: self.c * step.c - self.s * step.s,
            s: self.s * step.c + self.c * step.s,
            x: self.x + self.c * step.x - self.s * step.y,
            y: self.y + self.s * step.x + self.c * step.y,
        }
    }
}

/// A [`Motion`] as the images of the two axes and of the origin, the form one applies to a
/// point with paired multiplies: `p' = x·[c, s] + y·[−s, c] + [t_x, t_y]` (the same products
/// and sums as `c·x − s·y + t_x`, the negation being exact).
#[derive(Clone, Copy, Debug)]
struct Columns {
    x_axis: [f64; 2],
    y_axis: [f64; 2],
    origin: [f64; 2],
}

impl Columns {
    fn of(m: &Motion) -> Columns {
        Columns {
            x_axis: [m.c, m.s],
            y_axis: [-m.s, m.c],
            origin: [m.x, m.y],
        }
    }

    #[inline(always)]
    fn apply(&self, p: &mut Point2<f64>) {
        let (x, y) = (p.x, p.y);
        p.x = self.x_axis[0] * x + self.y_axis[0] * y + self.origin[0];
        p.y = self.x_axis[1] * x + self.y_axis[1] * y + self.origin[1];
    }
}

/// Moves every point from base_link at its beam's instant into base_link at the reference
/// instant of `timing`, with the vehicle driving `twist`. A zero twist moves nothing.
///
/// The motion of beam `i` is `twist.integrate(timing.beam_offset(i))`, taken as the exact
/// motion of the first beam of `i`'s block of [`BLOCK_BEAMS`] beams followed by that of the
/// `i mod BLOCK_BEAMS` beams after it, stepped once per scan: equal to the exact formula within
/// 1e-12 m (see [`BLOCK_BEAMS`]). Each point's motion depends on its beam only, not on which
/// other beams gave points.
pub fn compensate(points: &mut [ScanPoint], twist: &Twist, timing: &SweepTiming) {
    if twist.is_zero() {
        return;
    }
    let step = Motion::of(&twist.integrate(timing.interbeam_s));
    let mut within = [Columns::of(&Motion::IDENTITY); BLOCK_BEAMS as usize];
    let mut m = Motion::IDENTITY;
    for w in within.iter_mut().skip(1) {
        m = m.then(&step);
        *w = Columns::of(&m);
    }
    // The block the last point was in (none yet: a beam's block is at most u32::MAX / 64) and the
    // exact motion of its first beam.
    let mut block = u32::MAX;
    let mut first = Columns::of(&Motion::IDENTITY);
    for p in points {
        let b = p.beam / BLOCK_BEAMS;
        if b != block {
            block = b;
            first = Columns::of(&Motion::of(
                &twist.integrate(timing.beam_offset(b * BLOCK_BEAMS)),
            ));
        }
        within[(p.beam % BLOCK_BEAMS) as usize].apply(&mut p.position);
        first.apply(&mut p.position);
    }
}

/// `p` seen from base_link after driving `twist` for `dt` seconds: the pose of something fixed
/// to the ground, carried from then to now. A zero twist or `dt` returns `p` unchanged.
pub fn carry(p: &Pose, twist: &Twist, dt: f64) -> Pose {
    if twist.is_zero() || dt == 0.0 {
        return *p;
    }
    twist.integrate(dt).inverse() * p
}

/// The point `q` in base_link `dt` seconds later (see [`carry`]).
pub fn carry_point(q: &Point2<f64>, twist: &Twist, dt: f64) -> Point2<f64> {
    if twist.is_zero() || dt == 0.0 {
        return *q;
    }
    twist.integrate(dt).inverse_transform_point(q)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::pose;

    /// Integrates the twist by 100 000 small Euler steps.
    fn euler(t: &Twist, dt: f64) -> Pose {
        let n = 100_000;
        let h = dt / f64::from(n);
        let (mut x, mut y, mut yaw) = (0.0f64, 0.0f64, 0.0f64);
        for _ in 0..n {
            let m = yaw + t.wz * h / 2.0;
            x += (t.vx * m.cos() - t.vy * m.sin()) * h;
            y += (t.vx * m.sin() + t.vy * m.cos()) * h;
            yaw += t.wz * h;
        }
        pose(x, y, yaw)
    }

    #[test]
    fn integrate_matches_a_fine_euler_integration_on_both_branches() {
        for t in [
            Twist {
                vx: 0.5,
                vy: 0.0,
                wz: 0.0,
            },
            Twist {
                vx: 0.25,
                vy: -0.1,
                wz: 5f64.to_radians(),
            },
            Twist {
                vx: 0.1,
                vy: 0.0,
                wz: 3.0,
            },
        ] {
            for dt in [-0.03, 0.0123, 0.5] {
                let a = t.integrate(dt);
                let b = euler(&t, dt);
                assert!(
                    (a.translation.vector - b.translation.vector).norm() < 1e-9,
                    "{t:?} {dt}"
                );
                assert!((a.rotation.angle() - b.rotation.angle()).abs() < 1e-10);
            }
        }
    }

    #[test]
    fn from_motion_inverts_integrate() {
        let t = Twist {
            vx: 0.3,
            vy: 0.05,
            wz: -0.7,
        };
        for dt in [0.001, 0.03, 1.0] {
            let back = Twist::from_motion(&t.integrate(dt), dt).unwrap();
            assert!((back.vx - t.vx).abs() < 1e-9 && (back.vy - t.vy).abs() < 1e-9);
            assert!((back.wz - t.wz).abs() < 1e-9);
        }
        assert!(Twist::from_motion(&Pose::identity(), 0.0).is_none());
    }

    #[test]
    fn compensation_puts_a_smeared_wall_back_in_place() {
        // Driving at 0.5 m/s towards a wall 2 m ahead: beam i, 10 µs apart, sees it nearer.
        let twist = Twist {
            vx: 0.5,
            vy: 0.0,
            wz: 0.0,
        };
        let timing = SweepTiming::last_beam(1000, 10e-6);
        let mut pts: Vec<ScanPoint> = (0..1000u32)
            .map(|i| {
                let travelled = 0.5 * f64::from(i) * 10e-6;
                ScanPoint {
                    beam: i,
                    position: Point2::new(2.0 - travelled, f64::from(i) * 1e-3),
                    range: 2.0,
                    reflectivity: 0,
                    reflector: false,
                }
            })
            .collect();
        compensate(&mut pts, &twist, &timing);
        let at_end = 2.0 - 0.5 * 999.0 * 10e-6;
        for p in &pts {
            assert!((p.position.x - at_end).abs() < 1e-12, "{p:?}");
        }
        // Standing still nothing moves, bit for bit.
        let before = pts.clone();
        compensate(&mut pts, &Twist::ZERO, &timing);
        assert_eq!(pts, before);
    }

    /// The block-wise compensation against the exact motion of every beam
    /// (`twist.integrate(beam_offset)`), over a full 2751-beam microScan3 sweep (10 µs a beam,
    /// reference at the last beam) with points out to 64 m, some beams missing (a run of 150
    /// invalid beams, so whole blocks without a point, and every 7th beam of 400): within
    /// 1e-10 m, a hundred times the rounding bound of [`BLOCK_BEAMS`] and ten thousand times
    /// below the micrometre the lines are written to. Straight (wz = 0), the fixtures' turns,
    /// and 3 rad/s, whose far beams take the `sin_cos` branch of `integrate`. And a point's
    /// result is the same, to the bit, whichever other beams gave points.
    #[test]
    fn compensation_equals_the_exact_motion_of_every_beam_whichever_beams_gave_points() {
        let timing = SweepTiming::last_beam(2751, 10e-6);
        let full: Vec<ScanPoint> = (0..2751u32)
            // Gaps: beams 100..250 and every 7th beam of 1000..1400 are missing.
            .filter(|i| !((100..250).contains(i) || (1000..1400).contains(i) && i % 7 == 0))
            .map(|i| {
                let a = -2.4 + f64::from(i) * 4.8 / 2750.0;
                let r = 0.5 + 63.5 * f64::from(i % 97) / 96.0;
                ScanPoint {
                    beam: i,
                    position: Point2::new(r * a.cos(), r * a.sin()),
                    range: r,
                    reflectivity: 0,
                    reflector: false,
                }
            })
            .collect();
        for t in [
            Twist {
                vx: 0.5,
                vy: 0.0,
                wz: 0.0,
            },
            Twist {
                vx: 0.25,
                vy: 0.0,
                wz: 5f64.to_radians(),
            },
            Twist {
                vx: 0.1,
                vy: 0.02,
                wz: -2f64.to_radians(),
            },
            Twist {
                vx: 1.5,
                vy: -0.3,
                wz: 3.0,
            },
        ] {
            let mut pts = full.clone();
            compensate(&mut pts, &t, &timing);
            for (p, q) in pts.iter().zip(&full) {
                let exact = t.integrate(timing.beam_offset(q.beam)) * q.position;
                assert!(
                    (p.position - exact).norm() < 1e-10,
                    "{t:?} beam {}: {} vs {}",
                    q.beam,
                    p.position,
                    exact
                );
            }
            // A point is moved by its beam's motion, whichever other beams gave points: every
            // third point alone, or the points from beam 70 on, move exactly as in the full scan.
            for part in [
                full.iter().step_by(3).copied().collect::<Vec<_>>(),
                full.iter().filter(|q| q.beam >= 70).copied().collect(),
            ] {
                let mut moved = part.clone();
                compensate(&mut moved, &t, &timing);
                for (m, q) in moved.iter().zip(&part) {
                    let whole = pts
                        .iter()
                        .find(|p| p.beam == q.beam)
                        .expect("in the full scan");
                    assert_eq!(m.position, whole.position, "{t:?} beam {}", q.beam);
                }
            }
        }
    }

    #[test]
    fn carrying_a_ground_fixed_pose_follows_the_vehicle() {
        let station = pose(1.0, 0.2, 0.1);
        let t = Twist {
            vx: 0.5,
            vy: 0.0,
            wz: 0.0,
        };
        let later = carry(&station, &t, 0.1);
        assert!((later.translation.x - 0.95).abs() < 1e-12);
        assert_eq!(carry(&station, &Twist::ZERO, 0.1), station);
        let q = carry_point(&Point2::new(1.0, 0.0), &t, 0.1);
        assert!((q.x - 0.95).abs() < 1e-12);
    }
}
