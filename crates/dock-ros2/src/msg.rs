//! The ROS 2 message and service types the bridge speaks, as serde structs whose field order is
//! the `.msg` definition's (CDR is the fields in order, so the order is the wire layout). Only
//! the types used are defined; `tests` compares their bytes with a reference encoder's.
//!
//! Layouts are ROS 2 Jazzy's (the distribution `ros2-client` is built for); only
//! `visualization_msgs/Marker` differs from Humble (Humble lacks the texture and mesh-file
//! fields).

use ros2_client::Message;
use serde::{Deserialize, Serialize};

/// `builtin_interfaces/msg/Time`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Time {
    /// Seconds since the Unix epoch.
    pub sec: i32,
    /// Nanoseconds within the second (0..1e9).
    pub nanosec: u32,
}

/// `builtin_interfaces/msg/Duration`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Duration {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds (0..1e9).
    pub nanosec: u32,
}

/// `std_msgs/msg/Header`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// When the data was true.
    pub stamp: Time,
    /// The frame the data is in.
    pub frame_id: String,
}

/// `geometry_msgs/msg/Point`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Point {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// z (m).
    pub z: f64,
}

/// `geometry_msgs/msg/Vector3`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Quaternion {
    /// The rotation by `yaw` (rad) about z, a unit quaternion.
    pub fn from_yaw(yaw: f64) -> Quaternion {
        let (s, c) = (yaw / 2.0).sin_cos();
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: s,
            w: c,
        }
    }
}

/// `geometry_msgs/msg/Pose`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Translation.
    pub position: Point,
    /// Rotation.
    pub orientation: Quaternion,
}

impl Pose {
    /// A planar pose: (x, y) at z = 0, rotated by `yaw` about z.
    pub fn planar(x: f64, y: f64, yaw: f64) -> Pose {
        Pose {
            position: Point { x, y, z: 0.0 },
            orientation: Quaternion::from_yaw(yaw),
        }
    }
}

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoseStamped {
    /// Stamp and frame.
    pub header: Header,
    /// The pose in `header.frame_id`.
    pub pose: Pose,
}
impl Message for PoseStamped {}

/// `geometry_msgs/msg/Twist`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    /// m/s.
    pub linear: Vector3,
    /// rad/s.
    pub angular: Vector3,
}

/// `geometry_msgs/msg/PoseWithCovariance`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    /// The pose.
    pub pose: Pose,
    /// The 6×6 covariance, row by row (ROS's `float64[36]`: a fixed array has no length on
    /// the wire, so rows of 6 give the same bytes, and serde handles arrays of 6).
    pub covariance: [[f64; 6]; 6],
}

/// `geometry_msgs/msg/TwistWithCovariance`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TwistWithCovariance {
    /// The twist.
    pub twist: Twist,
    /// The 6×6 covariance, row by row (ROS's `float64[36]`: a fixed array has no length on
    /// the wire, so rows of 6 give the same bytes, and serde handles arrays of 6).
    pub covariance: [[f64; 6]; 6],
}

/// `nav_msgs/msg/Odometry`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Odometry {
    /// Stamp and the pose's frame (`odom`).
    pub header: Header,
    /// The twist's frame (`base_link`).
    pub child_frame_id: String,
    /// Pose in `header.frame_id`.
    pub pose: PoseWithCovariance,
    /// Twist in `child_frame_id`.
    pub twist: TwistWithCovariance,
}
impl Message for Odometry {}

/// `std_msgs/msg/ColorRGBA`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ColorRgba {
    /// Red, 0..1.
    pub r: f32,
    /// Green, 0..1.
    pub g: f32,
    /// Blue, 0..1.
    pub b: f32,
    /// Opacity, 0..1.
    pub a: f32,
}

/// `sensor_msgs/msg/CompressedImage` (a Marker's texture; always empty here).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CompressedImage {
    /// Stamp and frame.
    pub header: Header,
    /// Image format.
    pub format: String,
    /// Image bytes.
    pub data: Vec<u8>,
}

/// `visualization_msgs/msg/UVCoordinate`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct UvCoordinate {
    /// u.
    pub u: f32,
    /// v.
    pub v: f32,
}

/// `visualization_msgs/msg/MeshFile` (always empty here).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MeshFile {
    /// File name.
    pub filename: String,
    /// File bytes.
    pub data: Vec<u8>,
}

/// `visualization_msgs/msg/Marker` (Jazzy).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Marker {
    /// Stamp and frame.
    pub header: Header,
    /// Namespace.
    pub ns: String,
    /// Id within the namespace.
    pub id: i32,
    /// Shape ([`Marker::ARROW`], …).
    #[serde(rename = "type")]
    pub kind: i32,
    /// [`Marker::ADD`], …
    pub action: i32,
    /// Pose in the header's frame.
    pub pose: Pose,
    /// Size (m).
    pub scale: Vector3,
    /// Colour.
    pub color: ColorRgba,
    /// How long RViz shows it.
    pub lifetime: Duration,
    /// Re-transform every frame.
    pub frame_locked: bool,
    /// Points of list shapes.
    pub points: Vec<Point>,
    /// Colours of list shapes.
    pub colors: Vec<ColorRgba>,
    /// Texture resource.
    pub texture_resource: String,
    /// Texture.
    pub texture: CompressedImage,
    /// Texture coordinates.
    pub uv_coordinates: Vec<UvCoordinate>,
    /// Text of text markers.
    pub text: String,
    /// Mesh resource.
    pub mesh_resource: String,
    /// Mesh file.
    pub mesh_file: MeshFile,
    /// Use the mesh's materials.
    pub mesh_use_embedded_materials: bool,
}

impl Marker {
    /// `type` ARROW.
    pub const ARROW: i32 = 0;
    /// `action` ADD (add or modify).
    pub const ADD: i32 = 0;
}

/// `visualization_msgs/msg/MarkerArray`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MarkerArray {
    /// The markers.
    pub markers: Vec<Marker>,
}
impl Message for MarkerArray {}

/// `std_srvs/srv/Trigger` request (empty; one byte on the wire, as IDL structs cannot be empty).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TriggerRequest {
    /// The placeholder member ROS's IDL generator adds to an empty structure.
    pub structure_needs_at_least_one_member: u8,
}
impl Message for TriggerRequest {}

/// `std_srvs/srv/Trigger` response.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TriggerResponse {
    /// Whether the trigger worked.
    pub success: bool,
    /// What happened.
    pub message: String,
}
impl Message for TriggerResponse {}

/// `sensor_msgs/msg/LaserScan`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LaserScan {
    /// Stamp (the first beam) and frame (the scanner's).
    pub header: Header,
    /// Angle of the first beam (rad, counter-clockwise, 0 = the frame's x axis).
    pub angle_min: f32,
    /// Angle of the last beam (rad).
    pub angle_max: f32,
    /// Angle between beams (rad).
    pub angle_increment: f32,
    /// Time between beams (s).
    pub time_increment: f32,
    /// Time between scans (s).
    pub scan_time: f32,
    /// Shortest range measured (m).
    pub range_min: f32,
    /// Longest range measured (m).
    pub range_max: f32,
    /// Per beam (m); +inf, -inf and NaN as REP 117 says.
    pub ranges: Vec<f32>,
    /// Per beam, the device's reflectivity.
    pub intensities: Vec<f32>,
}
impl Message for LaserScan {}

/// `geometry_msgs/msg/Transform`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    /// Translation (m).
    pub translation: Vector3,
    /// Rotation, a unit quaternion.
    pub rotation: Quaternion,
}

/// `geometry_msgs/msg/TransformStamped`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    /// Stamp and the parent frame.
    pub header: Header,
    /// The child frame.
    pub child_frame_id: String,
    /// The child frame in the parent frame.
    pub transform: Transform,
}

/// `tf2_msgs/msg/TFMessage`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TfMessage {
    /// The transforms.
    pub transforms: Vec<TransformStamped>,
}
impl Message for TfMessage {}

/// `diagnostic_msgs/msg/KeyValue`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct KeyValue {
    /// What is measured.
    pub key: String,
    /// Its value.
    pub value: String,
}

/// `diagnostic_msgs/msg/DiagnosticStatus`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticStatus {
    /// [`DiagnosticStatus::OK`], `WARN`, `ERROR` or `STALE` (ROS's `byte`: an octet).
    pub level: u8,
    /// The component's name.
    pub name: String,
    /// A sentence on its state.
    pub message: String,
    /// Which piece of hardware.
    pub hardware_id: String,
    /// Details.
    pub values: Vec<KeyValue>,
}

impl DiagnosticStatus {
    /// Level OK.
    pub const OK: u8 = 0;
    /// Level WARN.
    pub const WARN: u8 = 1;
    /// Level ERROR.
    pub const ERROR: u8 = 2;
    /// Level STALE.
    pub const STALE: u8 = 3;
}

/// `diagnostic_msgs/msg/DiagnosticArray`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticArray {
    /// Stamp (publishing time) and an empty frame.
    pub header: Header,
    /// One status per component.
    pub status: Vec<DiagnosticStatus>,
}
impl Message for DiagnosticArray {}

#[cfg(test)]
mod tests {
    use super::*;
    use ros2_client::dds::rustdds::cdr_encoding;

    /// rosbags' bytes for each case (see `tests/cdr_reference.py`).
    const REFERENCE: &str = include_str!("../tests/cdr_reference.txt");

    fn reference(case: &str) -> String {
        REFERENCE
            .lines()
            .find_map(|l| l.strip_prefix(case)?.strip_prefix(' '))
            .unwrap_or_else(|| panic!("case {case} missing from cdr_reference.txt"))
            .to_owned()
    }

    fn hex<T: Serialize>(v: &T) -> String {
        let bytes = cdr_encoding::to_vec::<T, byteorder::LittleEndian>(v).unwrap();
        bytes.iter().map(|b| format!("{b:02x}")).collect()
    }

    fn header(sec: i32, nanosec: u32, frame: &str) -> Header {
        Header {
            stamp: Time { sec, nanosec },
            frame_id: frame.into(),
        }
    }

    #[test]
    fn pose_stamped_bytes_are_rosbags_bytes() {
        let ps = PoseStamped {
            header: header(1_797_156_000, 593_127_000, "base_link"),
            pose: Pose::planar(1.503422, -0.002469, -0.034691),
        };
        assert_eq!(hex(&ps), reference("pose_stamped"));
    }

    #[test]
    fn odometry_bytes_are_rosbags_bytes_and_read_back() {
        let cov: [[f64; 6]; 6] =
            std::array::from_fn(|r| std::array::from_fn(|c| (6 * r + c) as f64));
        let odo = Odometry {
            header: header(1_797_156_001, 5, "odom"),
            child_frame_id: "base_link".into(),
            pose: PoseWithCovariance {
                pose: Pose::planar(1.0, 2.0, 0.5),
                covariance: cov,
            },
            twist: TwistWithCovariance {
                twist: Twist {
                    linear: Vector3 {
                        x: 0.25,
                        y: -0.01,
                        z: 0.0,
                    },
                    angular: Vector3 {
                        x: 0.0,
                        y: 0.0,
                        z: 0.1,
                    },
                },
                covariance: cov.map(|row| row.map(|c| c * 2.0)),
            },
        };
        let text = reference("odometry");
        assert_eq!(hex(&odo), text);
        let bytes: Vec<u8> = (0..text.len() / 2)
            .map(|i| u8::from_str_radix(&text[2 * i..2 * i + 2], 16).unwrap())
            .collect();
        let (back, _) =
            cdr_encoding::from_bytes::<Odometry, byteorder::LittleEndian>(&bytes).unwrap();
        assert_eq!(back, odo);
    }

    #[test]
    fn marker_array_bytes_are_rosbags_bytes() {
        let m = Marker {
            header: header(1_797_156_000, 593_127_000, "base_link"),
            ns: "dock".into(),
            id: 0,
            kind: Marker::ARROW,
            action: Marker::ADD,
            pose: Pose::planar(1.5, 0.0, 0.25),
            scale: Vector3 {
                x: 0.3,
                y: 0.04,
                z: 0.04,
            },
            color: ColorRgba {
                r: 0.1,
                g: 0.9,
                b: 0.2,
                a: 1.0,
            },
            lifetime: Duration {
                sec: 0,
                nanosec: 200_000_000,
            },
            frame_locked: false,
            points: vec![],
            colors: vec![],
            texture_resource: String::new(),
            texture: CompressedImage::default(),
            uv_coordinates: vec![],
            text: String::new(),
            mesh_resource: String::new(),
            mesh_file: MeshFile::default(),
            mesh_use_embedded_materials: false,
        };
        assert_eq!(
            hex(&MarkerArray { markers: vec![m] }),
            reference("marker_array")
        );
    }

    #[test]
    fn trigger_bytes_are_rosbags_bytes() {
        let r = TriggerResponse {
            success: true,
            message: "detection started".into(),
        };
        assert_eq!(hex(&r), reference("trigger_response"));
        assert_eq!(
            hex(&TriggerRequest::default()),
            reference("trigger_request")
        );
    }

    #[test]
    fn laser_scan_bytes_are_rosbags_bytes() {
        let scan = LaserScan {
            header: header(1_797_156_000, 562_877_000, "front_laser"),
            angle_min: -2.399_827_7,
            angle_max: 2.399_827_7,
            angle_increment: 0.001_745_329_3,
            time_increment: 1.1e-5,
            scan_time: 0.03,
            range_min: 0.1,
            range_max: 40.0,
            ranges: vec![1.5, f32::INFINITY, f32::NAN, f32::NEG_INFINITY, 12.345],
            intensities: vec![0.0, 255.0, 17.0, 3.0, 200.0],
        };
        assert_eq!(hex(&scan), reference("laser_scan"));
    }

    #[test]
    fn tf_message_bytes_are_rosbags_bytes() {
        let t = |child: &str, x, y, rotation| TransformStamped {
            header: header(1_797_156_000, 562_877_000, "base_link"),
            child_frame_id: child.into(),
            transform: Transform {
                translation: Vector3 { x, y, z: 0.0 },
                rotation,
            },
        };
        let msg = TfMessage {
            transforms: vec![
                t("front_laser", 0.3, 0.0, Quaternion::from_yaw(0.25)),
                t(
                    "rear_laser",
                    -0.3,
                    0.1,
                    Quaternion {
                        x: 0.0,
                        y: 1.0,
                        z: 0.0,
                        w: 0.0,
                    },
                ),
            ],
        };
        assert_eq!(hex(&msg), reference("tf_message"));
    }

    #[test]
    fn diagnostic_array_bytes_are_rosbags_bytes() {
        let kv = |k: &str, v: &str| KeyValue {
            key: k.into(),
            value: v.into(),
        };
        let msg = DiagnosticArray {
            header: header(1_797_156_001, 0, ""),
            status: vec![
                DiagnosticStatus {
                    level: DiagnosticStatus::WARN,
                    name: "dockd: scanner front".into(),
                    message: "contamination warning".into(),
                    hardware_id: "front".into(),
                    values: vec![kv("state", "streaming"), kv("scans", "1234")],
                },
                DiagnosticStatus {
                    level: DiagnosticStatus::OK,
                    name: "dockd: station AS1".into(),
                    message: "markers ok".into(),
                    hardware_id: String::new(),
                    values: vec![],
                },
            ],
        };
        assert_eq!(hex(&msg), reference("diagnostic_array"));
    }
}
