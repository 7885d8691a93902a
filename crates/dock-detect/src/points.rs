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

/// How many direction tables a [`Directions`] keeps: one per scanner of a vehicle (a
/// configuration has at most 16), whose scans take turns through one detector workspace.
pub const MAX_DIRECTION_TABLES: usize = 16;

/// The beams' directions in base_link (unit vectors: the mount's rotation applied to each
/// beam's angle), kept from scan to scan: a scanner's start angle, resolution, beam count and
/// mount stay the same, so its directions are made once and each of its scans only reads
/// them. A table is kept per such geometry, up to [`MAX_DIRECTION_TABLES`] (then the oldest
/// made is replaced), and made with the same arithmetic for a geometry not kept, so what the
/// tables held before never changes a point.
#[derive(Clone, Debug, Default)]
pub struct Directions {
    tables: Vec<(DirectionKey, Vec<Vector2<f64>>)>,
    /// The table a new geometry replaces once all are in use (they are replaced in turn).
    next: usize,
}

/// What a table is made from, as bits: the same bits make the same table.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct DirectionKey {
    start_angle: u64,
    resolution: u64,
    upside_down: bool,
    rotation: [u64; 2],
    beams: usize,
}

impl Directions {
    /// The directions of the beams of `scan` seen through `mount`, made unless a table for
    /// this geometry is kept. A table has one entry per beam of its scan.
    fn of(&mut self, mount: &Mount, scan: &Scan) -> &[Vector2<f64>] {
        let rot = mount.pose.rotation;
        let key = DirectionKey {
            start_angle: scan.start_angle.to_bits(),
            resolution: scan.resolution.to_bits(),
            upside_down: mount.upside_down,
            rotation: [rot.re.to_bits(), rot.im.to_bits()],
            beams: scan.beams.len(),
        };
        let i = match self.tables.iter().position(|(k, _)| *k == key) {
            Some(i) => i,
            None => {
                let i = if self.tables.len() < MAX_DIRECTION_TABLES {
                    self.tables.push((key, Vec::new()));
                    self.tables.len() - 1
                } else {
                    let i = self.next;
                    self.next = (i + 1) % MAX_DIRECTION_TABLES;
                    i
                };
                let (k, dirs) = &mut self.tables[i];
                *k = key;
                make_directions(mount, scan, dirs);
                i
            }
        };
        &self.tables[i].1
    }
}

/// Every [`TRIG_REFRESH`] beams the exact sin/cos of the beam's angle, rotated by the mount;
/// between, each direction is the last one rotated by the resolution (rotations in the plane
/// commute, so the mount's rotation is applied once per chunk).
fn make_directions(mount: &Mount, scan: &Scan, dirs: &mut Vec<Vector2<f64>>) {
    let mirror = if mount.upside_down { -1.0 } else { 1.0 };
    let (rs, rc) = (mirror * scan.resolution).sin_cos();
    let mount_rot = mount.pose.rotation;
    dirs.clear();
    dirs.reserve(scan.beams.len());
    for c in 0..scan.beams.len().div_ceil(TRIG_REFRESH) {
        let a = mirror * (scan.start_angle + (c * TRIG_REFRESH) as f64 * scan.resolution);
        let (s, co) = a.sin_cos();
        let mut dir = mount_rot * Vector2::new(co, s);
        let beams = TRIG_REFRESH.min(scan.beams.len() - c * TRIG_REFRESH);
        // `extend` of a mapped range writes without a capacity check per beam.
        dirs.extend((0..beams).map(|_| {
            let this = dir;
            dir = Vector2::new(dir.x * rc - dir.y * rs, dir.x * rs + dir.y * rc);
            this
        }));
    }
}

/// Converts the valid beams of `scan` into points in base_link; the scanner sits at
/// `mount.pose`, with its angles mirrored when mounted upside down. The beams' directions
/// come from `dirs`, which makes them for a geometry (scan and mount) it does not keep.
pub fn scan_points(
    params: &DetectorParams,
    mount: &Mount,
    scan: &Scan,
    dirs: &mut Directions,
    out: &mut Vec<ScanPoint>,
) -> BeamCounts {
    let beams = scan.beams.len();
    if !(scan.start_angle.is_finite() && scan.resolution.is_finite()) {
        out.clear();
        return BeamCounts {
            beams,
            range: beams,
            ..BeamCounts::default()
        };
    }
    // Every beam may become a point: the buffer holds at least one slot per beam and is
    // written by index, then cut to the points kept. Slots left from the previous scan are
    // overwritten, not cleared first: only a buffer shorter than this scan is filled up.
    if out.len() < beams {
        out.resize(beams, UNSET);
    }
    let origin = mount.pose.translation.vector;
    // The bounds of the ranges kept, made finite (a range in them is then finite too, no test
    // of its own per beam); a NaN bound keeps no range, as comparing with it would.
    let (min, max) = (params.min_range_m, params.max_range_m);
    let (lo, hi) = if min.is_nan() || max.is_nan() {
        (f64::INFINITY, f64::NEG_INFINITY)
    } else {
        (min.max(f64::MIN), max.min(f64::MAX))
    };
    let (mut n, mut status) = (0, 0);
    let slots = &mut out[..];
    for (i, (b, dir)) in scan.beams.iter().zip(dirs.of(mount, scan)).enumerate() {
        // `|` rather than `||`: the three bits are tested together, without a branch each.
        if !b.valid | b.infinite | b.glare {
            status += 1;
            continue;
        }
        if !(b.range >= lo && b.range <= hi) {
            continue;
        }
        slots[n] = ScanPoint {
            // Beyond u32::MAX beams (no scanner has them) indices saturate; gaps then break.
            beam: u32::try_from(i).unwrap_or(u32::MAX),
            position: Point2::from(origin + dir * b.range),
            range: b.range,
            reflectivity: b.reflectivity,
            reflector: b.reflector,
        };
        n += 1;
    }
    out.truncate(n);
    BeamCounts {
        beams,
        points: n,
        status,
        // The beams neither kept nor skipped for their status were skipped for their range.
        range: beams - n - status,
    }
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
        // One table for the three mounts: each call finds the mount changed.
        let (mut dirs, mut out) = (Directions::default(), Vec::new());
        scan_points(&p, &Mount::default(), &scan, &mut dirs, &mut out);
        let expect = [(0.0, -1.0), (1.0, 0.0), (0.0, 1.0)];
        for (q, e) in out.iter().zip(expect) {
            assert!((q.position - Point2::new(e.0, e.1)).norm() < 1e-12, "{q:?}");
        }
        // Upside down: y mirrored.
        let m = Mount {
            pose: pose(0.0, 0.0, 0.0),
            upside_down: true,
        };
        scan_points(&p, &m, &scan, &mut dirs, &mut out);
        for (q, e) in out.iter().zip(expect) {
            assert!((q.position - Point2::new(e.0, -e.1)).norm() < 1e-12);
        }
        // Rear mount: yaw 180° at x = -0.4.
        let m = Mount {
            pose: pose(-0.4, 0.0, std::f64::consts::PI),
            upside_down: false,
        };
        scan_points(&p, &m, &scan, &mut dirs, &mut out);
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
            &mut Directions::default(),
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

    /// Only finite ranges become points, whatever the bounds (the detector validates them,
    /// this function takes them as given): unbounded bounds keep every finite range and no
    /// infinite or NaN one, a NaN bound keeps none.
    #[test]
    fn only_finite_ranges_are_kept_whatever_the_bounds() {
        let ranges = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, -3.0, 0.0, 1e300];
        let scan = Scan {
            start_angle: 0.0,
            resolution: 0.01,
            beams: ranges.iter().map(|&r| beam(r)).collect(),
        };
        let kept = |min_range_m: f64, max_range_m: f64| {
            let p = DetectorParams {
                min_range_m,
                max_range_m,
                ..DetectorParams::default()
            };
            let (mut dirs, mut out) = (Directions::default(), Vec::new());
            let c = scan_points(&p, &Mount::default(), &scan, &mut dirs, &mut out);
            assert_eq!(c.points + c.range, ranges.len());
            out.iter().map(|q| q.beam).collect::<Vec<_>>()
        };
        assert_eq!(kept(f64::NEG_INFINITY, f64::INFINITY), [3, 4, 5]);
        assert_eq!(kept(0.0, f64::INFINITY), [4, 5]);
        assert_eq!(kept(f64::NEG_INFINITY, 0.0), [3, 4]);
        assert_eq!(kept(f64::NAN, 10.0), [0u32; 0]);
        assert_eq!(kept(0.0, f64::NAN), [0u32; 0]);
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
        let (mut dirs, mut reused) = (Directions::default(), Vec::new());
        for s in [
            scan(300, 7),
            scan(100, 2),
            scan(500, 3),
            scan(0, 1),
            scan(200, 1000),
        ] {
            let mut fresh = Vec::new();
            let want = scan_points(&p, &m, &s, &mut Directions::default(), &mut fresh);
            assert_eq!(scan_points(&p, &m, &s, &mut dirs, &mut reused), want);
            assert_eq!(reused, fresh);
        }
    }

    /// The directions kept from the last scan are made again when the start angle, the
    /// resolution, the beam count or the mount changes: a table carried through changing
    /// geometry gives, bit for bit, what a fresh table gives, and so does the same geometry
    /// again after others.
    #[test]
    fn kept_directions_give_what_fresh_ones_give_whatever_changed() {
        let scan = |start_angle: f64, resolution: f64, n: usize| Scan {
            start_angle,
            resolution,
            beams: vec![beam(2.0); n],
        };
        let mount = |x: f64, yaw: f64, upside_down: bool| Mount {
            pose: pose(x, 0.0, yaw),
            upside_down,
        };
        let p = DetectorParams::default();
        let (a, m) = (scan(-1.0, 0.01, 150), mount(0.3, 0.0, false));
        // Each case differs from the one before it in one thing only.
        let cases = [
            (a.clone(), m.clone()),
            (a.clone(), m.clone()),
            (scan(-0.5, 0.01, 150), m.clone()),
            (a.clone(), m.clone()),
            (scan(-1.0, 0.02, 150), m.clone()),
            (a.clone(), m.clone()),
            (scan(-1.0, 0.01, 149), m.clone()),
            (scan(-1.0, 0.01, 149), mount(0.3, 0.5, false)),
            // A longer scan after a table made for a shorter one.
            (a.clone(), mount(0.3, 0.5, false)),
            (a.clone(), m.clone()),
            (a.clone(), mount(0.3, 0.0, true)),
            (a.clone(), m.clone()),
            // Only the translation differs: the directions stay, the points move.
            (a.clone(), mount(-0.2, 0.0, false)),
            (a, m),
        ];
        let (mut dirs, mut kept) = (Directions::default(), Vec::new());
        for (s, m) in &cases {
            let mut fresh = Vec::new();
            let want = scan_points(&p, m, s, &mut Directions::default(), &mut fresh);
            assert_eq!(scan_points(&p, m, s, &mut dirs, &mut kept), want);
            assert_eq!(
                kept, fresh,
                "start {} res {} mount {m:?}",
                s.start_angle, s.resolution
            );
        }
    }

    /// Scanners taking turns through one table set, more of them than it keeps: each scan
    /// gives what a fresh table gives, on the first pass over the scanners, on the second (tables kept for the
    /// first MAX_DIRECTION_TABLES geometries were replaced in turn) and alternating two.
    #[test]
    fn more_scanners_than_tables_give_what_fresh_tables_give() {
        let p = DetectorParams::default();
        let scanners: Vec<(Scan, Mount)> = (0..MAX_DIRECTION_TABLES + 3)
            .map(|k| {
                let scan = Scan {
                    start_angle: -1.0 + 0.01 * k as f64,
                    resolution: 0.01,
                    beams: vec![beam(1.5); 70 + k],
                };
                let mount = Mount {
                    pose: pose(0.1 * k as f64, 0.0, 0.3 * k as f64),
                    upside_down: k % 2 == 1,
                };
                (scan, mount)
            })
            .collect();
        let order = (0..scanners.len())
            .chain(0..scanners.len())
            .chain([0, 5, 0, 5, 1, 0]);
        let (mut dirs, mut kept) = (Directions::default(), Vec::new());
        for k in order {
            let (s, m) = &scanners[k];
            let mut fresh = Vec::new();
            let want = scan_points(&p, m, s, &mut Directions::default(), &mut fresh);
            assert_eq!(scan_points(&p, m, s, &mut dirs, &mut kept), want);
            assert_eq!(kept, fresh, "scanner {k}");
            assert!(dirs.tables.len() <= MAX_DIRECTION_TABLES);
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
            &mut Directions::default(),
            &mut out,
        );
        for q in &out {
            let a = scan.start_angle + q.beam as f64 * scan.resolution;
            let e = Point2::new(10.0 * a.cos(), 10.0 * a.sin());
            assert!((q.position - e).norm() < 1e-11);
        }
    }
}
