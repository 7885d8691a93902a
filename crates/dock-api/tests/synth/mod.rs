//! A tiny ray caster for pipeline tests: the faces of a station model (plus a wall behind it)
//! seen by a scanner, encoded as a data-output instance with sick-proto's encoder.
//!
//! Noiseless on purpose: the only error is the wire's own quantisation (ranges in whole
//! millimetres), so tolerances follow from it: every point lies within `RANGE_QUANTUM_M / 2`
//! of its true face.

#![allow(dead_code)] // Each test binary uses a different part of this helper.

use dock_detect::{Mount, Pose, StationModel};
use sick_proto::encode::OwnedInstance;
use sick_proto::wire::data_header::DataHeader;
use sick_proto::{BeamRecord, BeamStatus, DerivedValues};

/// The wire's range quantum with multiplication factor 1: one millimetre.
pub const RANGE_QUANTUM_M: f64 = 1e-3;
/// Reflectivity of tape (a 1 bit) and of the matt leg paint and wall (a 0 bit).
pub const TAPE: u8 = 220;
/// Reflectivity of matt surfaces.
pub const MATT: u8 = 40;
/// microScan3 data output: 2751 beams over 275°, 0.1° apart, from −47.5° (device coordinates).
pub const START_RAW: i32 = -199_229_440;
/// 0.1° in 2^-22 degree units (rounded as the device does).
pub const RESOLUTION_RAW: i32 = 419_430;
/// Beams in the scan.
pub const BEAMS: u16 = 2751;

/// A straight piece of the world in base_link with a reflectivity per position along it.
struct Surface {
    a: (f64, f64),
    b: (f64, f64),
    /// (code, bits) for a coded face; `None` for a matt surface.
    code: Option<(u32, u32)>,
}

/// `p` applied to the point (x, y).
pub fn apply(p: &Pose, x: f64, y: f64) -> (f64, f64) {
    let (s, c) = p.rotation.angle().sin_cos();
    (
        p.translation.x + c * x - s * y,
        p.translation.y + s * x + c * y,
    )
}

/// The faces of `station` placed at `station_pose` (station frame in base_link), with a matt
/// wall `wall_behind` metres behind the station's front line (None: no wall).
fn surfaces(
    station: &StationModel,
    station_pose: &Pose,
    bits: u32,
    wall_behind: Option<f64>,
) -> Vec<Surface> {
    let mut out = Vec::new();
    for m in &station.markers {
        for f in &m.faces {
            out.push(Surface {
                a: apply(station_pose, f.from.x, f.from.y),
                b: apply(station_pose, f.to.x, f.to.y),
                code: Some((f.code, bits)),
            });
        }
    }
    if let Some(d) = wall_behind {
        out.push(Surface {
            a: apply(station_pose, -5.0, d),
            b: apply(station_pose, 5.0, d),
            code: None,
        });
    }
    out
}

/// Ray (origin o, direction d) against segment a→b: (range, position along a→b in [0, 1]).
fn hit(o: (f64, f64), d: (f64, f64), a: (f64, f64), b: (f64, f64)) -> Option<(f64, f64)> {
    let e = (b.0 - a.0, b.1 - a.1);
    let den = d.0 * (-e.1) - d.1 * (-e.0);
    if den.abs() < 1e-12 {
        return None;
    }
    let r = (a.0 - o.0, a.1 - o.1);
    let t = (r.0 * (-e.1) - r.1 * (-e.0)) / den;
    let s = (d.0 * r.1 - d.1 * r.0) / den;
    (t > 0.0 && (0.0..=1.0).contains(&s)).then_some((t, s))
}

/// One scan of `station` at `station_pose` (base_link) by a scanner mounted at `mount`.
pub fn instance(
    station: &StationModel,
    bits: u32,
    station_pose: &Pose,
    mount: &Mount,
    scan_number: u32,
) -> Vec<u8> {
    let world = surfaces(station, station_pose, bits, Some(1.0));
    let origin = (mount.pose.translation.x, mount.pose.translation.y);
    let mount_yaw = mount.pose.rotation.angle();
    let mut beams = Vec::with_capacity(usize::from(BEAMS));
    for i in 0..usize::from(BEAMS) {
        let local = sick_proto::angle::beam_angle_rad(START_RAW, RESOLUTION_RAW, i);
        let local = if mount.upside_down { -local } else { local };
        let a = mount_yaw + local;
        let d = (a.cos(), a.sin());
        let nearest = world
            .iter()
            .filter_map(|s| hit(origin, d, s.a, s.b).map(|(t, pos)| (t, pos, s)))
            .min_by(|x, y| x.0.total_cmp(&y.0));
        beams.push(match nearest {
            None => BeamRecord {
                distance: 0,
                reflectivity: 0,
                status: BeamStatus::INFINITE,
            },
            Some((t, pos, s)) => {
                let tape = s.code.is_some_and(|(code, bits)| {
                    let k = ((pos * f64::from(bits)).floor() as u32).min(bits - 1);
                    (code >> (bits - 1 - k)) & 1 == 1
                });
                let status = if tape {
                    BeamStatus(BeamStatus::VALID.0 | BeamStatus::REFLECTOR.0)
                } else {
                    BeamStatus::VALID
                };
                BeamRecord {
                    distance: (t / RANGE_QUANTUM_M).round() as u16,
                    reflectivity: if tape { TAPE } else { MATT },
                    status,
                }
            }
        });
    }
    encode(beams, scan_number, true, true)
}

/// An instance with the given beams; `derived` / `measurement` false leave that block out.
pub fn encode(
    beams: Vec<BeamRecord>,
    scan_number: u32,
    derived: bool,
    measurement: bool,
) -> Vec<u8> {
    let n = beams.len() as u16;
    OwnedInstance {
        header: DataHeader {
            version_indicator: b'R',
            version_major: 1,
            serial_number: 12_345,
            sequence: scan_number,
            scan_number,
            date_days: 20_070,
            time_ms: 36_000_000 + 30 * scan_number,
            ..DataHeader::default()
        },
        derived: derived.then_some(DerivedValues {
            multiplication_factor: 1,
            num_beams: n,
            scan_time_ms: 30,
            start_angle: START_RAW,
            angular_resolution: RESOLUTION_RAW,
            interbeam_period_us: 11,
        }),
        beams: measurement.then_some(beams),
        ..OwnedInstance::default()
    }
    .encode()
}
