//! Beams → points in base_link.

use nalgebra::{Point2, Vector2};

use crate::model::{Mount, Scan};
use crate::params::DetectorParams;

/// Recompute the exact sin/cos every this many beams; between, rotate by the resolution. The
/// rotation recurrence drifts by about 1e-16 per step, so 64 steps stay below 1e-14 rad while
/// saving most of the trigonometry (a 2751-beam scan needs 43 sin_cos calls instead of 2751).
const TRIG_REFRESH: usize = 64;

/// One valid beam as a point in base_link.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScanPoint {
    /// Index of the beam in the scan (u32 keeps the point at 32 bytes: a 2751-beam scan's
    /// points stay under glibc's 128 KiB mmap threshold instead of costing page faults).
    pub beam: u32,
    /// Position in base_link (m).
    pub position: Point2<f64>,
    /// Measured range (m), for the range-dependent noise model.
    pub range: f64,
    /// Raw reflectivity.
    pub reflectivity: u8,
    /// The device's reflector status bit.
    pub reflector: bool,
}

/// What fills the point buffer before the beams are written into it.
const UNSET: ScanPoint = ScanPoint {
    beam: 0,
    position: Point2::new(0.0, 0.0),
    range: 0.0,
    reflectivity: 0,
    reflector: false,
};

/// Why beams were skipped.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BeamCounts {
    /// Beams in the scan.
    pub beams: usize,
    /// Beams kept as points.
    pub points: usize,
    /// Skipped: valid bit clear, infinite or glare.
    pub status: usize,
    /// Skipped: range not finite, or outside [min_range_m, max_range_m].
    pub range: usize,
}

/// Converts the valid beams of `scan` into points in base_link; the scanner sits at
/// `mount.pose`, with its angles mirrored when mounted upside down.
pub fn scan_points(
    params: &DetectorParams,
    mount: &Mount,
    scan: &Scan,
    out: &mut Vec<ScanPoint>,
) -> BeamCounts {
    let mut counts = BeamCounts {
        beams: scan.beams.len(),
        ..BeamCounts::default()
    };
    if !(scan.start_angle.is_finite() && scan.resolution.is_finite()) {
        out.clear();
        counts.status = 0;
        counts.range = scan.beams.len();
        return counts;
    }
    let mirror = if mount.upside_down { -1.0 } else { 1.0 };
    let (rs, rc) = (mirror * scan.resolution).sin_cos();
    // Every beam may become a point: the buffer holds at least one slot per beam and is
    // written by index (no capacity check per point), then cut to the points kept. Slots
    // left from the previous scan are overwritten, not cleared first: only a buffer shorter
    // than this scan is filled up.
    if out.len() < scan.beams.len() {
        out.resize(scan.beams.len(), UNSET);
    }
    let mut n = 0;
    // Rotations in the plane commute: the mount's rotation is applied to each chunk's first
    // direction, and each beam's point is the mount's position plus its direction times its
    // range (no rotation per beam).
    let (mount_rot, origin) = (mount.pose.rotation, mount.pose.translation.vector);
    // The beam's index. Beyond u32::MAX beams (no scanner has them) indices saturate; gaps
    // then break.
    let mut beam = 0u32;
    for (c, chunk) in scan.beams.chunks(TRIG_REFRESH).enumerate() {
        let a = mirror * (scan.start_angle + (c * TRIG_REFRESH) as f64 * scan.resolution);
        let (s, co) = a.sin_cos();
        let mut dir = mount_rot * Vector2::new(co, s);
        for b in chunk {
            let (this, this_dir) = (beam, dir);
            // The next beam's: one rotation past the chunk's last beam is computed and unused.
            beam = beam.saturating_add(1);
            dir = Vector2::new(dir.x * rc - dir.y * rs, dir.x * rs + dir.y * rc);
            if !b.valid || b.infinite || b.glare {
                counts.status += 1;
                continue;
            }
            if !(b.range.is_finite()
                && b.range >= params.min_range_m
                && b.range <= params.max_range_m)
            {
                counts.range += 1;
                continue;
            }
            out[n] = ScanPoint {
                beam: this,
                position: Point2::from(origin + this_dir * b.range),
                range: b.range,
                reflectivity: b.reflectivity,
                reflector: b.reflector,
            };
            n += 1;
        }
    }
    out.truncate(n);
    counts.points = out.len();
    counts
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::pose;
    use crate::model::Beam;
    use std::f64::consts::FRAC_PI_2;

    fn beam(range: f64) -> Beam {
        Beam {
            range,
            reflectivity: 10,
            valid: true,
            infinite: false,
            glare: false,
            reflector: false,
        }
    }

    #[test]
    fn angles_mount_and_upside_down() {
        // Three beams at -90°, 0°, +90° in the scanner frame, 1 m each.
        let scan = Scan {
            start_angle: -FRAC_PI_2,
            resolution: FRAC_PI_2,
            beams: vec![beam(1.0); 3],
        };
        let p = DetectorParams::default();
        let mut out = Vec::new();
        scan_points(&p, &Mount::default(), &scan, &mut out);
        let expect = [(0.0, -1.0), (1.0, 0.0), (0.0, 1.0)];
        for (q, e) in out.iter().zip(expect) {
            assert!((q.position - Point2::new(e.0, e.1)).norm() < 1e-12, "{q:?}");
        }
        // Upside down: y mirrored.
        let m = Mount {
            pose: pose(0.0, 0.0, 0.0),
            upside_down: true,
        };
        scan_points(&p, &m, &scan, &mut out);
        for (q, e) in out.iter().zip(expect) {
            assert!((q.position - Point2::new(e.0, -e.1)).norm() < 1e-12);
        }
        // Rear mount: yaw 180° at x = -0.4.
        let m = Mount {
            pose: pose(-0.4, 0.0, std::f64::consts::PI),
            upside_down: false,
        };
        scan_points(&p, &m, &scan, &mut out);
        assert!((out[1].position - Point2::new(-1.4, 0.0)).norm() < 1e-12);
        assert!((out[0].position - Point2::new(-0.4, 1.0)).norm() < 1e-12);
    }

    #[test]
    fn status_bits_and_bad_ranges_are_skipped_and_counted() {
        let mut beams = vec![beam(1.0); 6];
        beams[0].valid = false;
        beams[1].infinite = true;
        beams[2].glare = true;
        beams[3].range = f64::NAN;
        beams[4].range = 0.0;
        let scan = Scan {
            start_angle: 0.0,
            resolution: 0.01,
            beams,
        };
        let mut out = Vec::new();
        let c = scan_points(
            &DetectorParams::default(),
            &Mount::default(),
            &scan,
            &mut out,
        );
        assert_eq!(
            c,
            BeamCounts {
                beams: 6,
                points: 1,
                status: 3,
                range: 2
            }
        );
        assert_eq!(out[0].beam, 5);
    }

    /// The buffer keeps its slots from scan to scan: a scan after a longer or a shorter one,
    /// or after one whose beams were mostly skipped, gives what a fresh buffer gives.
    #[test]
    fn a_reused_buffer_gives_what_a_fresh_one_gives() {
        let scan = |n: usize, skip_every: usize| Scan {
            start_angle: -1.0,
            resolution: 0.01,
            beams: (0..n)
                .map(|i| Beam {
                    valid: i % skip_every != 0,
                    ..beam(1.0 + i as f64 * 0.01)
                })
                .collect(),
        };
        let (p, m) = (DetectorParams::default(), Mount::default());
        let mut reused = Vec::new();
        for s in [
            scan(300, 7),
            scan(100, 2),
            scan(500, 3),
            scan(0, 1),
            scan(200, 1000),
        ] {
            let mut fresh = Vec::new();
            let want = scan_points(&p, &m, &s, &mut fresh);
            assert_eq!(scan_points(&p, &m, &s, &mut reused), want);
            assert_eq!(reused, fresh);
        }
    }

    #[test]
    fn recurrence_matches_exact_trigonometry() {
        let n = 2751;
        let scan = Scan {
            start_angle: (-137.5f64).to_radians(),
            resolution: 0.1f64.to_radians(),
            beams: vec![beam(10.0); n],
        };
        let mut out = Vec::new();
        scan_points(
            &DetectorParams::default(),
            &Mount::default(),
            &scan,
            &mut out,
        );
        for q in &out {
            let a = scan.start_angle + q.beam as f64 * scan.resolution;
            let e = Point2::new(10.0 * a.cos(), 10.0 * a.sin());
            assert!((q.position - e).norm() < 1e-11);
        }
    }
}
