//! The scanners' mounts on `tf_static`: pure, no I/O.
//!
//! Each scanner's frame `<scanner>_laser` is its mount in base_link as dockd's configuration
//! has it (the `mount` of its `beams` notifications): the translation (x, y, 0), the yaw about
//! z, and for a scanner mounted head-down a roll of π about its x axis (its y axis and beam
//! angles mirrored, as dockd sees them), so that its LaserScan keeps the device's angles.

use std::collections::BTreeMap;

use dock_contract::beams::MountJson;

use crate::msg::{Header, Quaternion, TfMessage, Time, Transform, TransformStamped, Vector3};
use crate::scan::laser_frame;

/// The rotation of a mount: yaw about z, then for a head-down scanner π about its own x axis.
pub fn mount_rotation(m: &MountJson) -> Quaternion {
    let (s, c) = (m.yaw / 2.0).sin_cos();
    if m.upside_down {
        // (w c, z s) × (x 1): the yaw's quaternion times a half turn about x.
        Quaternion {
            x: c,
            y: s,
            z: 0.0,
            w: 0.0,
        }
    } else {
        Quaternion::from_yaw(m.yaw)
    }
}

/// The whole `tf_static` message: one transform per scanner from `parent` (base_link), in
/// name order, stamped `at`. tf_static keeps the last message of each publisher for late
/// subscribers, so every message carries every scanner seen.
pub fn static_transforms(
    mounts: &BTreeMap<String, MountJson>,
    parent: &str,
    at: Time,
) -> TfMessage {
    TfMessage {
        transforms: mounts
            .iter()
            .map(|(scanner, m)| TransformStamped {
                header: Header {
                    stamp: at,
                    frame_id: parent.to_owned(),
                },
                child_frame_id: laser_frame(scanner),
                transform: Transform {
                    translation: Vector3 {
                        x: m.x,
                        y: m.y,
                        z: 0.0,
                    },
                    rotation: mount_rotation(m),
                },
            })
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A beam at `a` in the laser frame, seen in base_link through the quaternion's rotation.
    fn rotate(q: &Quaternion, v: [f64; 3]) -> [f64; 3] {
        let (w, x, y, z) = (q.w, q.x, q.y, q.z);
        let m = [
            [
                1.0 - 2.0 * (y * y + z * z),
                2.0 * (x * y - w * z),
                2.0 * (x * z + w * y),
            ],
            [
                2.0 * (x * y + w * z),
                1.0 - 2.0 * (x * x + z * z),
                2.0 * (y * z - w * x),
            ],
            [
                2.0 * (x * z - w * y),
                2.0 * (y * z + w * x),
                1.0 - 2.0 * (x * x + y * y),
            ],
        ];
        std::array::from_fn(|r| (0..3).map(|c| m[r][c] * v[c]).sum())
    }

    /// The frame's rotation turns a beam at angle `a` to where dockd's detector puts it:
    /// `yaw + a`, or `yaw − a` for a head-down scanner.
    #[test]
    fn a_beam_points_where_dockd_sees_it() {
        for upside_down in [false, true] {
            let m = MountJson {
                x: 0.3,
                y: -0.2,
                yaw: 0.7,
                upside_down,
            };
            let q = mount_rotation(&m);
            let norm = q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w;
            assert!((norm - 1.0).abs() < 1e-12);
            for a in [-2.3f64, -0.5, 0.0, 1.0, 2.3] {
                let v = rotate(&q, [a.cos(), a.sin(), 0.0]);
                let want = if upside_down { m.yaw - a } else { m.yaw + a };
                assert!((v[0] - want.cos()).abs() < 1e-12, "{upside_down} {a}");
                assert!((v[1] - want.sin()).abs() < 1e-12, "{upside_down} {a}");
                assert!(v[2].abs() < 1e-12);
            }
        }
    }

    #[test]
    fn every_scanner_in_one_message_from_the_parent_frame() {
        let mut mounts = BTreeMap::new();
        let front = MountJson {
            x: 0.3,
            y: 0.0,
            yaw: 0.0,
            upside_down: false,
        };
        mounts.insert(
            "rear".to_string(),
            MountJson {
                x: -0.3,
                yaw: 3.1,
                ..front
            },
        );
        mounts.insert("front".to_string(), front);
        let at = Time { sec: 5, nanosec: 6 };
        let tf = static_transforms(&mounts, "base_link", at);
        let children: Vec<&str> = tf
            .transforms
            .iter()
            .map(|t| t.child_frame_id.as_str())
            .collect();
        assert_eq!(children, ["front_laser", "rear_laser"]);
        let t = &tf.transforms[1];
        assert_eq!(
            (t.header.frame_id.as_str(), t.header.stamp),
            ("base_link", at)
        );
        assert_eq!(t.transform.translation.x, -0.3);
        assert!((2.0 * t.transform.rotation.z.atan2(t.transform.rotation.w) - 3.1).abs() < 1e-12);
    }
}
