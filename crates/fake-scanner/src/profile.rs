//! Motion profiles: a vehicle that changes its motion during a capture.
//!
//! A profile starts at a pose and runs through segments, each lasting a number of scans or
//! seconds. A segment either holds a constant twist from its first instant (so a segment whose
//! twist differs from the one before is a change at once: a dead stop, a start, a new turn
//! rate), or ramps the twist linearly from the previous segment's last twist to its own (an
//! acceleration or a deceleration); a segment may also put the vehicle at a new pose at its
//! first instant (a jump: several approaches in one capture, or one wrong pose). Every beam is
//! cast from the vehicle's pose at its own instant (the moving timing of `synth`); after the
//! last segment the vehicle keeps that segment's last twist.

use std::time::Duration;

use dock_detect::{Pose, Twist};
use serde::Deserialize;

/// Most segments in a profile.
pub const MAX_SEGMENTS: usize = 1000;
/// Longest profile (s): the longest scene ([`crate::scene::MAX_SCANS`] scans of 30 ms) is
/// 300 s; a ramp keeps one pose per [`RAMP_STEP_S`], so this bounds that table too (600 000).
pub const MAX_PROFILE_S: f64 = 600.0;
/// Step of a ramp's integration (s): the twist is taken at each step's midpoint, exact for a
/// straight ramp and, at 1 ms, within 1e-9 m of the exact path for the scenes' turn rates.
pub const RAMP_STEP_S: f64 = 0.001;

/// One segment of a profile.
#[derive(Clone, Debug, PartialEq)]
pub struct Segment {
    /// How long it lasts.
    pub duration: Duration,
    /// The twist it holds (base_link), or, for a ramp, the twist it ends with.
    pub twist: Twist,
    /// Ramp the twist linearly from the previous segment's last twist (zero before the first).
    pub ramp: bool,
    /// base_link in the world at the segment's first instant, instead of where the motion
    /// before would have brought it.
    pub jump: Option<Pose>,
}

/// A vehicle's motion as segments, with the pose at each segment's start worked out once.
#[derive(Clone, Debug, PartialEq)]
pub struct Profile {
    /// base_link in the world at time 0.
    pub start: Pose,
    /// The segments, in time order.
    pub segments: Vec<Segment>,
    /// Per segment: its start (from the scene's start), the pose there, the twist it starts
    /// with, and for a ramp the pose at every [`RAMP_STEP_S`] from its start.
    spans: Vec<Span>,
}

#[derive(Clone, Debug, PartialEq)]
struct Span {
    start: Duration,
    pose: Pose,
    from: Twist,
    steps: Vec<Pose>,
}

/// The motion in force at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotionAt {
    /// Index of the segment.
    pub segment: usize,
    /// When that segment began, from the scene's start: the last change of the motion.
    pub change: Duration,
    /// The twist at that instant (base_link).
    pub twist: Twist,
}

const ZERO: Twist = Twist {
    vx: 0.0,
    vy: 0.0,
    wz: 0.0,
};

fn lerp(a: &Twist, b: &Twist, f: f64) -> Twist {
    Twist {
        vx: a.vx + (b.vx - a.vx) * f,
        vy: a.vy + (b.vy - a.vy) * f,
        wz: a.wz + (b.wz - a.wz) * f,
    }
}

impl Profile {
    /// The profile from `start` through `segments` (already validated: at most
    /// [`MAX_SEGMENTS`], [`MAX_PROFILE_S`] in all).
    pub fn new(start: Pose, segments: Vec<Segment>) -> Profile {
        let mut spans: Vec<Span> = Vec::with_capacity(segments.len());
        let (mut t, mut pose, mut twist) = (Duration::ZERO, start, ZERO);
        for seg in &segments {
            if let Some(j) = seg.jump {
                pose = j;
            }
            let from = if seg.ramp { twist } else { seg.twist };
            let mut span = Span {
                start: t,
                pose,
                from,
                steps: Vec::new(),
            };
            if seg.ramp {
                span.steps = ramp_steps(&pose, &from, &seg.twist, seg.duration.as_secs_f64());
            }
            pose = span_pose(&span, seg, seg.duration.as_secs_f64());
            twist = seg.twist;
            t += seg.duration;
            spans.push(span);
        }
        Profile {
            start,
            segments,
            spans,
        }
    }

    /// Index of the segment in force at `t` (the last one after the profile's end).
    fn index(&self, t: Duration) -> Option<usize> {
        let n = self.spans.partition_point(|s| s.start <= t);
        n.checked_sub(1)
    }

    /// base_link in the world at `t` after the start.
    pub fn pose(&self, t: Duration) -> Pose {
        match self.index(t) {
            Some(i) => {
                let span = &self.spans[i];
                span_pose(span, &self.segments[i], (t - span.start).as_secs_f64())
            }
            None => self.start,
        }
    }

    /// The segment, the last change and the twist at `t`.
    pub fn motion(&self, t: Duration) -> MotionAt {
        let Some(i) = self.index(t) else {
            return MotionAt {
                segment: 0,
                change: Duration::ZERO,
                twist: ZERO,
            };
        };
        let (span, seg) = (&self.spans[i], &self.segments[i]);
        let dt = (t - span.start).as_secs_f64();
        let twist = if seg.ramp {
            let d = seg.duration.as_secs_f64();
            lerp(&span.from, &seg.twist, (dt / d).min(1.0))
        } else {
            seg.twist
        };
        MotionAt {
            segment: i,
            change: span.start,
            twist,
        }
    }
}

/// The pose `dt` seconds into the segment of `span` (past its end: its last twist held).
fn span_pose(span: &Span, seg: &Segment, dt: f64) -> Pose {
    if !seg.ramp {
        return span.pose * seg.twist.integrate(dt);
    }
    let d = seg.duration.as_secs_f64();
    if dt >= d {
        let end = ramp_pose(span, seg, d);
        return end * seg.twist.integrate(dt - d);
    }
    ramp_pose(span, seg, dt)
}

/// Within a ramp: from the step before `dt`, the twist of the rest's midpoint.
fn ramp_pose(span: &Span, seg: &Segment, dt: f64) -> Pose {
    let d = seg.duration.as_secs_f64();
    let k = ((dt / RAMP_STEP_S).floor() as usize).min(span.steps.len().saturating_sub(1));
    let t0 = k as f64 * RAMP_STEP_S;
    let rest = dt - t0;
    let mid = lerp(
        &span.from,
        &seg.twist,
        ((t0 + rest / 2.0) / d).clamp(0.0, 1.0),
    );
    span.steps[k] * mid.integrate(rest)
}

/// The pose at every [`RAMP_STEP_S`] of a ramp from `from` to `to` over `d` seconds, starting
/// at `pose` (the first entry).
fn ramp_steps(pose: &Pose, from: &Twist, to: &Twist, d: f64) -> Vec<Pose> {
    let n = (d / RAMP_STEP_S).ceil() as usize;
    let mut steps = Vec::with_capacity(n + 1);
    let mut p = *pose;
    steps.push(p);
    for k in 0..n {
        let mid = lerp(from, to, (((k as f64) + 0.5) * RAMP_STEP_S / d).min(1.0));
        p *= mid.integrate(RAMP_STEP_S);
        steps.push(p);
    }
    steps
}

// ---- The file schema: `[[vehicle.segment]]`. ----

/// `[[vehicle.segment]]` as written.
#[derive(Deserialize, Clone, Debug)]
#[serde(deny_unknown_fields)]
pub(crate) struct SegmentFile {
    /// m/s and °/s in base_link; omitted: standing.
    pub twist: Option<crate::scene::TwistFile>,
    /// Length in scans of the scene's first scanner.
    pub scans: Option<u32>,
    /// Length in seconds.
    pub seconds: Option<f64>,
    #[serde(default)]
    pub ramp: bool,
    pub jump: Option<crate::scene::PoseFile>,
}

/// Why a segment is refused: the key (below `vehicle.segment[i]`) and what is wrong.
pub(crate) type SegmentError = (String, String);

impl SegmentFile {
    /// The segment, with `cycle` the first scanner's scan period (the unit of `scans`).
    pub(crate) fn segment(&self, cycle: Duration) -> Result<Segment, SegmentError> {
        let duration = match (self.scans, self.seconds) {
            (Some(n), None) if n > 0 => cycle * n,
            (None, Some(s)) if s.is_finite() && s > 0.0 && s <= MAX_PROFILE_S => {
                Duration::from_secs_f64(s)
            }
            _ => {
                return Err((
                    "scans".into(),
                    format!(
                        "give exactly one of scans (> 0) or seconds (0 < s <= {MAX_PROFILE_S}), \
                         found scans = {:?}, seconds = {:?}",
                        self.scans, self.seconds
                    ),
                ));
            }
        };
        let twist = match self.twist {
            Some(t) => t.twist().map_err(|m| ("twist".to_owned(), m))?,
            None => ZERO,
        };
        Ok(Segment {
            duration,
            twist,
            ramp: self.ramp,
            jump: self.jump.map(crate::scene::PoseFile::pose),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dock_detect::geometry::pose;

    fn seg(s: f64, vx: f64, wz: f64, ramp: bool) -> Segment {
        Segment {
            duration: Duration::from_secs_f64(s),
            twist: Twist { vx, vy: 0.0, wz },
            ramp,
            jump: None,
        }
    }

    #[test]
    fn a_ramp_covers_the_mean_speed_and_a_stop_stands() {
        let p = Profile::new(
            pose(0.0, 0.0, 0.0),
            vec![seg(1.0, 0.5, 0.0, true), seg(1.0, 0.0, 0.0, false)],
        );
        let at = |t: f64| p.pose(Duration::from_secs_f64(t)).translation.x;
        assert!((at(1.0) - 0.25).abs() < 1e-12, "{}", at(1.0));
        // Half-way through the ramp: v = 0.25 m/s, x = 0.5 · 0.5 · 0.5² = 0.0625.
        assert!((at(0.5) - 0.0625).abs() < 1e-12, "{}", at(0.5));
        assert!((at(0.5004) - 0.25 * 0.5004 * 0.5004).abs() < 1e-12);
        assert_eq!(at(1.5), at(1.0));
        assert_eq!(at(50.0), at(1.0));
        let m = p.motion(Duration::from_secs_f64(1.2));
        assert_eq!((m.segment, m.change), (1, Duration::from_secs(1)));
        let r = p.motion(Duration::from_secs_f64(0.25));
        assert!((r.twist.vx - 0.125).abs() < 1e-12);
    }

    #[test]
    fn a_turning_ramp_follows_the_integrated_twist() {
        // Constant speed, turn rate ramping 0 → 0.2 rad/s over 2 s: heading 0.1 t².
        let s = seg(2.0, 0.5, 0.2, true);
        let p = Profile::new(pose(0.0, 0.0, 0.0), vec![seg(0.5, 0.5, 0.0, false), s]);
        let end = p.pose(Duration::from_secs_f64(2.5));
        assert!((end.rotation.angle() - 0.2).abs() < 1e-9);
        // x = 0.25 + ∫0² 0.5 cos(0.05 t²) dt, y = ∫0² 0.5 sin(0.05 t²) dt (Simpson, 2000 steps).
        let (mut x, mut y) = (0.0, 0.0);
        let n = 2000;
        for k in 0..=n {
            let t = 2.0 * k as f64 / n as f64;
            let w = if k == 0 || k == n {
                1.0
            } else if k % 2 == 1 {
                4.0
            } else {
                2.0
            };
            x += w * 0.5 * (0.05 * t * t).cos();
            y += w * 0.5 * (0.05 * t * t).sin();
        }
        let h = 2.0 / n as f64 / 3.0;
        assert!((end.translation.x - (0.25 + x * h)).abs() < 1e-8);
        assert!((end.translation.y - y * h).abs() < 1e-8);
    }

    #[test]
    fn a_jump_puts_the_vehicle_at_its_pose_at_once() {
        let mut j = seg(0.3, 0.0, 0.0, false);
        j.jump = Some(pose(5.0, 1.0, 0.5));
        let p = Profile::new(pose(0.0, 0.0, 0.0), vec![seg(0.3, 0.0, 0.0, false), j]);
        assert_eq!(p.pose(Duration::from_millis(299)), pose(0.0, 0.0, 0.0));
        assert_eq!(p.pose(Duration::from_millis(300)), pose(5.0, 1.0, 0.5));
        assert_eq!(p.motion(Duration::from_millis(300)).segment, 1);
    }
}
