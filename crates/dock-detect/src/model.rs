//! The shared vocabulary of the detector: station models (what the configuration describes),
//! scanner mounts and the scan as the detector receives it.
//!
//! These types are built by `dock-config` from the TOML file and by `fake-scanner` from a scene;
//! the detector only reads them. They carry no serde: serialization lives at the boundary.

use nalgebra::{Isometry2, Point2};

/// A pose in the plane: translation in metres, rotation counter-clockwise in radians.
pub type Pose = Isometry2<f64>;

/// One straight coded face of a marker, in station coordinates.
///
/// The face is cut into `bits` equal sub-faces; bit `bits-1` (the most significant) is the
/// sub-face at `from`, bit 0 the one at `to`. A reflective sub-face reads 1.
#[derive(Clone, Debug, PartialEq)]
pub struct FaceModel {
    /// The n-bit code the face carries.
    pub code: u32,
    /// Start of the face (the end where the most significant bit is).
    pub from: Point2<f64>,
    /// End of the face.
    pub to: Point2<f64>,
}

impl FaceModel {
    /// Length of the face in metres.
    pub fn length(&self) -> f64 {
        (self.to - self.from).norm()
    }
}

/// A marker (the paper's 2DM-RC): two or more coded faces meeting at corners.
#[derive(Clone, Debug, PartialEq)]
pub struct MarkerModel {
    /// Name, unique within its station (e.g. "left").
    pub name: String,
    /// The point that stands for the marker (e.g. the leg's centre), station coordinates.
    pub centre: Point2<f64>,
    /// The faces, in the order the configuration lists them.
    pub faces: Vec<FaceModel>,
}

/// A station: its markers in the station frame and the docking pose.
#[derive(Clone, Debug, PartialEq)]
pub struct StationModel {
    /// Name, unique among stations (e.g. "AS1").
    pub name: String,
    /// Where base_link must stand, in station coordinates, when the vehicle is docked.
    pub dock: Pose,
    /// Number of detections the moving average runs over (at least 1).
    pub filter_window: usize,
    /// The markers, at least one.
    pub markers: Vec<MarkerModel>,
}

/// Where a scanner sits on the vehicle.
#[derive(Clone, Debug, PartialEq)]
pub struct Mount {
    /// Scanner frame in base_link.
    pub pose: Pose,
    /// Mounted head-down: the scanner's y axis and its beam angles are mirrored.
    pub upside_down: bool,
}

impl Default for Mount {
    fn default() -> Self {
        Mount {
            pose: Pose::identity(),
            upside_down: false,
        }
    }
}

/// One beam as the detector sees it (already decoded from the wire).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Beam {
    /// Range in metres (raw distance × multiplication factor × 1e-3).
    pub range: f64,
    /// Reflectivity (RSSI) as the device reports it; its scale differs between devices.
    pub reflectivity: u8,
    /// The device's "valid" status bit.
    pub valid: bool,
    /// The device's "infinite" (no echo) status bit.
    pub infinite: bool,
    /// The device's "glare" (dazzle) status bit.
    pub glare: bool,
    /// The device's "reflector detected" status bit.
    pub reflector: bool,
}

/// One scan of one scanner, in the scanner frame (x = the scanner's front, 0 rad).
#[derive(Clone, Debug, PartialEq)]
pub struct Scan {
    /// Angle of beam 0 in the scanner frame, radians (SICK start angle − 90°).
    pub start_angle: f64,
    /// Angle between neighbouring beams, radians.
    pub resolution: f64,
    /// The beams in order of increasing angle.
    pub beams: Vec<Beam>,
}
