//! Detect lines to ROS messages: pure, no I/O. The stamp is always the line's `host_time`, the
//! moment the scan arrived on the host; a line without one is refused, never stamped "now".

use dock_contract::json::{DetectLine, PoseJson, StationJson};

use crate::msg::{
    ColorRgba, Duration, Header, Marker, MarkerArray, Pose, PoseStamped, Time, Vector3,
};

/// Which docking pose `detected_dock_pose` carries.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum PoseKind {
    /// This scan's docking pose (`dock`): Nav2 filters detections itself.
    Dock,
    /// dockd's moving average over the station's filter window (`dock_filtered`).
    DockFiltered,
}

/// Why a detect line gave no stamp.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum StampError {
    /// dockd sent no `host_time`: its clock filter held the scan back (the scanner's clock
    /// jumped, `status` `clock`), or an older dockd (which sent lines without `host_time` until the
    /// filter locked, the first second).
    #[error(
        "scan {scan_number} has no host_time (dockd's clock filter held it back: \
         the scanner's clock jumped? see `dockctl status`; or dockd too old); not published"
    )]
    Missing {
        /// The scan.
        scan_number: u32,
    },
    /// `host_time` is not RFC 3339.
    #[error("scan {scan_number}: host_time {text:?} is not RFC 3339: {cause}")]
    Malformed {
        /// The scan.
        scan_number: u32,
        /// What dockd sent.
        text: String,
        /// The parser's complaint.
        cause: String,
    },
    /// Before 1970 or after 2038 (ROS's `Time.sec` is an i32).
    #[error("scan {scan_number}: host_time {text:?} is outside ROS Time's range")]
    OutOfRange {
        /// The scan.
        scan_number: u32,
        /// What dockd sent.
        text: String,
    },
}

/// The ROS stamp of a detect line: its `host_time`.
pub fn stamp(line: &DetectLine) -> Result<Time, StampError> {
    host_stamp(line.host_time.as_deref(), line.scan_number)
}

/// The ROS stamp of a `host_time` dockd sent about scan `scan_number` (a detect line's, or a
/// `beams` notification's first beam).
pub fn host_stamp(host_time: Option<&str>, scan_number: u32) -> Result<Time, StampError> {
    let text = host_time.ok_or(StampError::Missing { scan_number })?;
    let at = time::OffsetDateTime::parse(text, &time::format_description::well_known::Rfc3339)
        .map_err(|e| StampError::Malformed {
            scan_number,
            text: text.to_owned(),
            cause: e.to_string(),
        })?;
    let sec = i32::try_from(at.unix_timestamp())
        .ok()
        .filter(|s| *s >= 0)
        .ok_or_else(|| StampError::OutOfRange {
            scan_number,
            text: text.to_owned(),
        })?;
    Ok(Time {
        sec,
        nanosec: at.nanosecond(),
    })
}

/// A ROS stamp as Unix seconds (what dockd's `odometry` method takes as `time`).
pub fn unix_seconds(t: Time) -> f64 {
    f64::from(t.sec) + f64::from(t.nanosec) * 1e-9
}

/// Picks the station to publish: `wanted` if given, else the one published last if this scan
/// shows it, else the first this scan shows (the most recently seen).
pub fn pick<'a>(
    line: &'a DetectLine,
    wanted: Option<&str>,
    last: Option<&str>,
) -> Option<&'a StationJson> {
    let by_name = |n: &str| line.stations.iter().find(|s| s.station == n);
    match wanted {
        Some(n) => by_name(n),
        None => last.and_then(by_name).or(line.stations.first()),
    }
}

/// The pose a station object gives for `kind`.
pub fn dock_pose(s: &StationJson, kind: PoseKind) -> PoseJson {
    match kind {
        PoseKind::Dock => s.dock,
        PoseKind::DockFiltered => s.dock_filtered,
    }
}

/// `detected_dock_pose`: the docking pose in `frame` (base_link), z = 0.
pub fn detected_dock_pose(s: &StationJson, kind: PoseKind, frame: &str, at: Time) -> PoseStamped {
    let p = dock_pose(s, kind);
    PoseStamped {
        header: Header {
            stamp: at,
            frame_id: frame.to_owned(),
        },
        pose: Pose::planar(p.x, p.y, p.yaw),
    }
}

/// `dockd/<station>/correction`: what the vehicle must still move, in the frame
/// `<station>_dock` (the docking pose's axes).
pub fn correction(s: &StationJson, at: Time) -> PoseStamped {
    let c = s.correction;
    PoseStamped {
        header: Header {
            stamp: at,
            frame_id: format!("{}_dock", s.station),
        },
        pose: Pose::planar(c.dx, c.dy, c.dyaw),
    }
}

/// How long RViz keeps a marker without a newer scan: a few scan periods (30 ms each), so
/// markers vanish soon after the station leaves view.
pub const MARKER_LIFETIME: Duration = Duration {
    sec: 0,
    nanosec: 200_000_000,
};

fn arrow(frame: &str, at: Time, ns: &str, id: i32, pose: Pose, color: ColorRgba) -> Marker {
    Marker {
        header: Header {
            stamp: at,
            frame_id: frame.to_owned(),
        },
        ns: ns.to_owned(),
        id,
        kind: Marker::ARROW,
        action: Marker::ADD,
        pose,
        scale: Vector3 {
            x: 0.3,
            y: 0.04,
            z: 0.04,
        },
        color,
        lifetime: MARKER_LIFETIME,
        frame_locked: false,
        points: Vec::new(),
        colors: Vec::new(),
        texture_resource: String::new(),
        texture: Default::default(),
        uv_coordinates: Vec::new(),
        text: String::new(),
        mesh_resource: String::new(),
        mesh_file: Default::default(),
        mesh_use_embedded_materials: false,
    }
}

const fn rgb(r: f32, g: f32, b: f32) -> ColorRgba {
    ColorRgba { r, g, b, a: 1.0 }
}

/// The markers of a scan for RViz, in `frame`: an arrow per marker found (namespace
/// `markers`, yellow), per station its frame (`station`, blue) and docking pose (`dock`,
/// green). Ids count within a namespace in the line's order.
pub fn marker_array(line: &DetectLine, frame: &str, at: Time) -> MarkerArray {
    let mut markers = Vec::new();
    for (i, m) in line.markers.iter().enumerate() {
        let pose = Pose::planar(m.x, m.y, m.yaw);
        markers.push(arrow(
            frame,
            at,
            "markers",
            i as i32,
            pose,
            rgb(1.0, 0.8, 0.0),
        ));
    }
    for (i, s) in line.stations.iter().enumerate() {
        let p = s.pose;
        let pose = Pose::planar(p.x, p.y, p.yaw);
        markers.push(arrow(
            frame,
            at,
            "station",
            i as i32,
            pose,
            rgb(0.1, 0.4, 1.0),
        ));
        let d = s.dock;
        let pose = Pose::planar(d.x, d.y, d.yaw);
        markers.push(arrow(frame, at, "dock", i as i32, pose, rgb(0.1, 0.9, 0.2)));
    }
    MarkerArray { markers }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(host_time: Option<&str>) -> DetectLine {
        let text = r#"{"scanner":"front","scan_number":7,"sequence":7,"timestamp":"2026-12-13T10:00:00.592Z","segments":[],"markers":[{"station":"AS1","marker":"left","x":2.0,"y":0.5,"yaw":-1.6}],"stations":[{"station":"AS1","markers":["left"],"pose":{"x":2.0,"y":0.0,"yaw":-1.6},"rms":0.002,"points":100,"dock":{"x":1.5,"y":-0.002,"yaw":-0.034},"dock_filtered":{"x":1.49,"y":-0.001,"yaw":-0.03},"correction":{"dx":1.49,"dy":0.05,"dyaw":-0.03},"scanners":["front"]}]}"#;
        let mut l: DetectLine = serde_json::from_str(text).unwrap();
        l.host_time = host_time.map(str::to_owned);
        l
    }

    #[test]
    fn stamp_is_host_time_to_the_nanosecond() {
        let t = stamp(&line(Some("2026-12-13T10:00:00.593127Z"))).unwrap();
        assert_eq!(t.sec, 1_797_156_000);
        assert_eq!(t.nanosec, 593_127_000);
        assert!((unix_seconds(t) - 1_797_156_000.593_127).abs() < 1e-6);
    }

    /// dockd stamps from a scanner's first scan on, before its clock filter locks (with the
    /// larger bound of `ClockSync::estimate`): such a line is stamped and published, not
    /// refused, so the bridge publishes from the start.
    #[test]
    fn the_first_scan_of_a_fresh_clock_filter_is_stamped() {
        use dock_api::clock::{ClockSync, Sample, host_time_ns};
        let mut sync = ClockSync::new();
        let (device_ns, host_ns) = (5_000_000_027_500_000, 1_797_156_000_593_127_000);
        sync.push(Sample { device_ns, host_ns });
        let m = sync
            .estimate(device_ns)
            .expect("mapped from the first scan");
        assert!(!m.locked);
        let t = stamp(&line(Some(&host_time_ns(m.host_ns)))).unwrap();
        assert_eq!((t.sec, t.nanosec), (1_797_156_000, 593_127_000));
    }

    #[test]
    fn a_line_without_a_usable_host_time_is_refused() {
        assert_eq!(
            stamp(&line(None)),
            Err(StampError::Missing { scan_number: 7 })
        );
        let e = stamp(&line(Some("yesterday"))).unwrap_err();
        assert!(
            e.to_string().contains("\"yesterday\" is not RFC 3339"),
            "{e}"
        );
        let e = stamp(&line(Some("2040-01-01T00:00:00Z"))).unwrap_err();
        assert!(matches!(e, StampError::OutOfRange { .. }), "{e}");
    }

    #[test]
    fn docking_pose_is_planar_with_a_unit_quaternion() {
        let l = line(Some("2026-12-13T10:00:00.5Z"));
        let at = stamp(&l).unwrap();
        let s = pick(&l, None, None).unwrap();
        let p = detected_dock_pose(s, PoseKind::Dock, "base_link", at);
        assert_eq!(p.header.frame_id, "base_link");
        assert_eq!(
            (p.pose.position.x, p.pose.position.y, p.pose.position.z),
            (1.5, -0.002, 0.0)
        );
        let q = p.pose.orientation;
        assert!((q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w - 1.0).abs() < 1e-12);
        assert!((2.0 * q.z.atan2(q.w) - -0.034).abs() < 1e-12);
        let f = detected_dock_pose(s, PoseKind::DockFiltered, "base_link", at);
        assert_eq!(f.pose.position.x, 1.49);
        let c = correction(s, at);
        assert_eq!(c.header.frame_id, "AS1_dock");
        assert_eq!(c.pose.position.y, 0.05);
        assert_eq!(marker_array(&l, "base_link", at).markers.len(), 3);
    }

    #[test]
    fn station_choice_follows_the_flag_then_the_last_one_seen() {
        let l = line(Some("2026-12-13T10:00:00.5Z"));
        assert!(pick(&l, Some("AS2"), None).is_none());
        assert_eq!(pick(&l, Some("AS1"), None).unwrap().station, "AS1");
        assert_eq!(pick(&l, None, Some("AS9")).unwrap().station, "AS1");
    }
}
