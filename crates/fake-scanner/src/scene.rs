//! Scene files: which stations stand where, what else is in the room, which scanners look at
//! it from which vehicle pose or path, and how the sensor errs.
//!
//! A scene names a dockd configuration (`config = "dockd.toml"`, relative to the scene file);
//! the station models, the code length and the scanner mounts come from it through
//! `dock_config`, so the fake scanner and the daemon can never disagree about the geometry.
//! Lengths are metres, angles in the file are degrees (`_deg`), as in the daemon's file.

use std::collections::BTreeMap;
use std::net::SocketAddrV4;
use std::path::{Path, PathBuf};
use std::time::Duration;

use dock_detect::{Mount, Pose, StationModel};
use nalgebra::{Point2, Vector2};
use serde::Deserialize;

use crate::condition::{ConditionFile, DeviceHealth, WearFile};
use crate::device::Device;
use crate::faults::FaultConfig;
use crate::material::{MaterialSpec, Materials};

/// Most scanners one scene may hold; a vehicle carries one to four.
pub const MAX_SCANNERS: usize = 8;
/// Most objects one scene may hold; each costs ray-cast time for every beam of every scan.
pub const MAX_OBJECTS: usize = 1000;
/// Most scans one scene may ask for; 10 000 microScan3 scans are about 120 MB of pcap (held in
/// memory while writing).
pub const MAX_SCANS: usize = 10_000;
/// Most waypoints in a path.
pub const MAX_WAYPOINTS: usize = 1000;
/// Largest scene file read, in bytes; a scene is a page of TOML.
pub const MAX_SCENE_BYTES: u64 = 1 << 20;

/// Why a scene could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// The scene file could not be read.
    #[error("cannot read scene {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The scene file is larger than [`MAX_SCENE_BYTES`].
    #[error("scene {path} is {size} bytes, more than the limit of {MAX_SCENE_BYTES}")]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// Its size.
        size: u64,
    },
    /// The TOML did not parse or did not match the scene schema (message names key and line).
    #[error("scene {origin}: {message}")]
    Syntax {
        /// File name or other origin of the text.
        origin: String,
        /// What toml/serde said, with the line.
        message: String,
    },
    /// The dockd configuration the scene names failed to load.
    #[error("scene {origin}: config {path}: {message}")]
    Config {
        /// The scene.
        origin: String,
        /// The configuration file.
        path: PathBuf,
        /// What dock_config said.
        message: String,
    },
    /// A value is out of range or refers to something that does not exist.
    #[error("scene {origin}: {key}: {message}")]
    Invalid {
        /// The scene.
        origin: String,
        /// The key (e.g. `scanner[1].device`).
        key: String,
        /// What is wrong and what would be accepted.
        message: String,
    },
}

/// A loaded, validated scene.
#[derive(Clone, Debug)]
pub struct Scene {
    /// Where the scene came from (file name), for messages.
    pub origin: String,
    /// Path of the dockd configuration the scene uses.
    pub config_path: PathBuf,
    /// The configuration's text as read (used to write a matching `dockd.toml`).
    pub config_text: String,
    /// Bits per coded face.
    pub bits: u32,
    /// The stations placed in the world, with their models.
    pub stations: Vec<PlacedStation>,
    /// Walls, boxes and bait.
    pub objects: Vec<Object>,
    /// The scanners that record.
    pub scanners: Vec<SceneScanner>,
    /// Where the vehicle is.
    pub vehicle: Vehicle,
    /// Range noise and edge effects.
    pub noise: Noise,
    /// Reflectivity model.
    pub reflectivity: Reflectivity,
    /// Surface materials by name.
    pub materials: Materials,
    /// Faults to inject into the datagram stream.
    pub faults: FaultConfig,
    /// What the device reports about itself (conditions, beam flags) and its markers' wear
    /// (`[[condition]]`, `[[wear]]`, `general_system_state`; see [`crate::condition`]).
    pub health: DeviceHealth,
    /// Seed used when the command line gives none.
    pub seed: u64,
    /// Number of scans (per scanner) when the command line gives none.
    pub scans: usize,
    /// Wall-clock time of the first scan, seconds since the Unix epoch (pcap and device stamps).
    pub start_unix: Duration,
}

/// A station model placed in the world.
#[derive(Clone, Debug)]
pub struct PlacedStation {
    /// The model from the configuration.
    pub model: StationModel,
    /// Station frame in the world.
    pub pose: Pose,
}

/// An extra object in the world.
#[derive(Clone, Debug)]
pub enum Object {
    /// A polyline of flat panels of one material (a wall, a shelf front, a shiny panel).
    Wall {
        /// Corner points, world frame.
        points: Vec<Point2<f64>>,
        /// Close the polyline back to its first point.
        closed: bool,
        /// Material name.
        material: String,
    },
    /// A rectangular solid.
    Box {
        /// Centre, world frame.
        centre: Point2<f64>,
        /// Width (along its x) and depth (along its y).
        size: Vector2<f64>,
        /// Rotation, radians.
        yaw: f64,
        /// Material name.
        material: String,
    },
    /// Coded faces that belong to no station (bait: lone strips, wrong codes, wrong angles).
    Marker {
        /// Faces in world coordinates.
        faces: Vec<dock_detect::FaceModel>,
        /// Bits per face.
        bits: u32,
        /// Depth of the solid behind a lone face, metres.
        thickness: f64,
    },
}

/// One scanner of the scene.
#[derive(Clone, Debug)]
pub struct SceneScanner {
    /// Name; matches a `[[scanner]]` of the configuration.
    pub name: String,
    /// Device model (beam layout, timing).
    pub device: Device,
    /// Mount from the configuration.
    pub mount: Mount,
    /// Source address of the datagrams (data in the pcap only).
    pub src: SocketAddrV4,
    /// Destination address of the datagrams (data in the pcap only).
    pub dst: SocketAddrV4,
    /// Delay of this scanner's first scan after the start.
    pub phase: Duration,
    /// Data-output channel reported in the header.
    pub channel: u8,
    /// Device serial number reported in the header.
    pub serial_number: u32,
    /// System-plug serial number reported in the header.
    pub system_plug_serial: u32,
    /// Identification of the first instance.
    pub first_identification: u32,
    /// Sequence number of the first instance.
    pub first_sequence: u32,
    /// Scan number of the first scan.
    pub first_scan_number: u32,
}

/// Where the vehicle is during the scans.
#[derive(Clone, Debug)]
pub enum Vehicle {
    /// Standing still at a pose (base_link in the world).
    Static(Pose),
    /// Driving along waypoints at the given speeds, then standing at the last one.
    Path(Vec<Waypoint>),
    /// Driving a constant twist (in base_link) from `start` (base_link in the world at the
    /// scene's start), during the sweeps and between them: every beam is cast from the pose at
    /// its own instant (see `synth`). Static and path scenes keep the older timing, in which
    /// the vehicle stands still during a sweep, so their committed fixtures stay byte-identical.
    Twist {
        /// base_link in the world at time 0.
        start: Pose,
        /// The vehicle's velocity in its own frame.
        twist: dock_detect::Twist,
    },
}

/// One point of a path.
#[derive(Clone, Debug)]
pub struct Waypoint {
    /// base_link in the world at this point.
    pub pose: Pose,
    /// Speed towards the next waypoint, m/s.
    pub speed: f64,
}

/// Range noise and edge effects.
#[derive(Clone, Debug, PartialEq)]
pub struct Noise {
    /// Range-independent part of the standard deviation, metres.
    pub sigma0: f64,
    /// Range-proportional part of the standard deviation, metres per metre.
    pub sigma1: f64,
    /// Range added on retro-reflective tape, metres (real scanners read tape a few mm long).
    pub tape_bias: f64,
    /// Extra tape range at grazing incidence, metres: the tape adds
    /// `tape_bias + tape_bias_grazing · (1 − cos θ)` at incidence θ (0 = the same everywhere).
    pub tape_bias_grazing: f64,
    /// Probability that a beam straddling a depth edge returns a blend of both surfaces.
    pub mixed_pixel_probability: f64,
    /// Range jump across one beam's footprint that counts as a depth edge, metres.
    pub edge_jump: f64,
    /// Probability that a beam that would hit returns no echo anyway.
    pub dropout_probability: f64,
}

impl Default for Noise {
    fn default() -> Self {
        Noise {
            sigma0: 0.0025,
            sigma1: 0.0005,
            tape_bias: 0.003,
            tape_bias_grazing: 0.0,
            mixed_pixel_probability: 0.5,
            edge_jump: 0.05,
            dropout_probability: 0.0005,
        }
    }
}

impl Noise {
    /// Standard deviation of a range at `r` metres.
    pub fn sigma(&self, r: f64) -> f64 {
        self.sigma0 + self.sigma1 * r
    }
}

/// The reflectivity model's global knobs (see `material` for the per-material part).
#[derive(Clone, Debug, PartialEq)]
pub struct Reflectivity {
    /// Multiplies every reflectivity; 1.0 maps an ideal retro-reflector to 255.
    pub scale: f64,
    /// Standard deviation of the reflectivity noise, in counts.
    pub noise: f64,
    /// Fraction of full scale at or above which the reflector status bit is set.
    pub reflector_level: f64,
    /// Range at which the return has dropped to half (1 / (1 + (r/r_half)^2)), metres.
    pub range_half: f64,
    /// Returns weaker than this fraction of full scale give no echo.
    pub min_echo: f64,
    /// Incidence angles beyond this give no echo, radians.
    pub max_incidence: f64,
}

impl Default for Reflectivity {
    fn default() -> Self {
        Reflectivity {
            scale: 1.0,
            noise: 3.0,
            reflector_level: 0.6,
            range_half: 30.0,
            min_echo: 0.01,
            max_incidence: 87f64.to_radians(),
        }
    }
}

// ---- The file schema (serde only here, at the boundary). ----

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SceneFile {
    config: PathBuf,
    seed: Option<u64>,
    scans: Option<usize>,
    /// RFC 3339, e.g. "2026-12-13T10:00:00Z".
    start_time: Option<String>,
    #[serde(default)]
    noise: NoiseFile,
    #[serde(default)]
    reflectivity: ReflectivityFile,
    #[serde(default)]
    materials: BTreeMap<String, MaterialSpec>,
    #[serde(default)]
    faults: FaultConfig,
    general_system_state: Option<bool>,
    #[serde(default)]
    condition: Vec<ConditionFile>,
    #[serde(default)]
    wear: Vec<WearFile>,
    #[serde(default)]
    station: Vec<StationFile>,
    #[serde(default)]
    object: Vec<ObjectFile>,
    #[serde(default)]
    scanner: Vec<ScannerFile>,
    vehicle: VehicleFile,
}

#[derive(Deserialize, Clone, Copy)]
#[serde(deny_unknown_fields)]
struct PoseFile {
    x: f64,
    y: f64,
    #[serde(default)]
    yaw_deg: f64,
}

impl PoseFile {
    fn pose(self) -> Pose {
        Pose::new(Vector2::new(self.x, self.y), self.yaw_deg.to_radians())
    }
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct NoiseFile {
    sigma0_mm: Option<f64>,
    sigma1_mm_per_m: Option<f64>,
    tape_bias_mm: Option<f64>,
    tape_bias_grazing_mm: Option<f64>,
    mixed_pixel_probability: Option<f64>,
    edge_jump_m: Option<f64>,
    dropout_probability: Option<f64>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct ReflectivityFile {
    scale: Option<f64>,
    noise: Option<f64>,
    reflector_level: Option<f64>,
    range_half_m: Option<f64>,
    min_echo: Option<f64>,
    max_incidence_deg: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct StationFile {
    name: String,
    pose: PoseFile,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields, tag = "type", rename_all = "lowercase")]
enum ObjectFile {
    Wall {
        points: Vec<[f64; 2]>,
        #[serde(default)]
        closed: bool,
        #[serde(default = "default_wall_material")]
        material: String,
    },
    Box {
        centre: [f64; 2],
        size: [f64; 2],
        #[serde(default)]
        yaw_deg: f64,
        #[serde(default = "default_wall_material")]
        material: String,
    },
    Marker {
        faces: Vec<FaceFile>,
        bits: Option<u32>,
        #[serde(default = "default_thickness")]
        thickness: f64,
    },
}

fn default_wall_material() -> String {
    "wall".to_owned()
}

fn default_thickness() -> f64 {
    0.01
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FaceFile {
    code: u32,
    from: [f64; 2],
    to: [f64; 2],
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ScannerFile {
    name: String,
    #[serde(default = "default_device")]
    device: String,
    src: String,
    dst: String,
    #[serde(default)]
    phase_ms: f64,
    #[serde(default)]
    channel: u8,
    serial_number: Option<u32>,
    system_plug_serial: Option<u32>,
    first_identification: Option<u32>,
    first_sequence: Option<u32>,
    first_scan_number: Option<u32>,
}

fn default_device() -> String {
    "microScan3".to_owned()
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct VehicleFile {
    pose: Option<PoseFile>,
    path: Option<Vec<WaypointFile>>,
    twist: Option<TwistFile>,
}

/// `[vehicle] twist = { vx, vy, wz_deg }`: m/s and degrees per second, in base_link.
#[derive(Deserialize, Clone, Copy)]
#[serde(deny_unknown_fields)]
struct TwistFile {
    #[serde(default)]
    vx: f64,
    #[serde(default)]
    vy: f64,
    #[serde(default)]
    wz_deg: f64,
}

/// Fastest scene twist: 10 m/s and 360°/s, far beyond an AGV, so that a typo is caught.
pub const MAX_SCENE_SPEED: f64 = 10.0;
/// See [`MAX_SCENE_SPEED`] (degrees per second).
pub const MAX_SCENE_TURN_DEG: f64 = 360.0;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct WaypointFile {
    x: Option<f64>,
    y: Option<f64>,
    yaw_deg: Option<f64>,
    /// The docking pose of this station (in the world) instead of x/y/yaw_deg.
    dock: Option<String>,
    #[serde(default = "default_speed")]
    speed: f64,
}

fn default_speed() -> f64 {
    0.3
}

/// Default start time: 2026-12-13T10:00:00Z, seconds since the Unix epoch.
pub const DEFAULT_START_UNIX: u64 = 1_797_156_000;

impl Scene {
    /// Reads and validates a scene file; its `config` is resolved relative to the file.
    pub fn load(path: &Path) -> Result<Scene, SceneError> {
        let read_err = |source| SceneError::Read {
            path: path.to_owned(),
            source,
        };
        let size = std::fs::metadata(path).map_err(read_err)?.len();
        if size > MAX_SCENE_BYTES {
            return Err(SceneError::TooLarge {
                path: path.to_owned(),
                size,
            });
        }
        let text = std::fs::read_to_string(path).map_err(read_err)?;
        let base = path.parent().unwrap_or(Path::new("."));
        Scene::parse(&text, &path.display().to_string(), base)
    }

    /// Parses a scene from text; `base` is the folder relative paths are resolved against.
    ///
    /// One step per table, checked in file order (the first error found is the one reported):
    /// stations, materials, objects, scanners, vehicle, noise, reflectivity, faults, scans,
    /// start time.
    pub fn parse(text: &str, origin: &str, base: &Path) -> Result<Scene, SceneError> {
        let file: SceneFile = toml::from_str(text).map_err(|e| SceneError::Syntax {
            origin: origin.to_owned(),
            message: e.to_string(),
        })?;
        let at = Origin(origin);
        let (config_path, config_text, config) = load_config(origin, &base.join(&file.config))?;
        let bits = config.bits;
        let stations = parse_stations(at, &file.station, &config, &config_path)?;
        let materials = parse_materials(at, file.materials)?;
        let objects = parse_objects(at, file.object, &materials, bits)?;
        let scanners = parse_scanners(at, &file.scanner, &config, &config_path)?;
        let vehicle = parse_vehicle(at, file.vehicle, &stations)?;
        let noise = parse_noise(at, &file.noise)?;
        let reflectivity = parse_reflectivity(at, &file.reflectivity)?;
        file.faults
            .validate()
            .map_err(|m| at.invalid("faults", m))?;
        let names: Vec<String> = scanners.iter().map(|s| s.name.clone()).collect();
        let health = DeviceHealth::parse(
            file.general_system_state,
            &file.condition,
            &file.wear,
            &names,
            &stations,
        )
        .map_err(|(key, m)| at.invalid(&key, m))?;
        let scans = parse_scans(at, file.scans)?;
        let start_unix = parse_start_time(at, file.start_time.as_deref())?;

        Ok(Scene {
            origin: origin.to_owned(),
            config_path,
            config_text,
            bits,
            stations,
            objects,
            scanners,
            vehicle,
            noise,
            reflectivity,
            materials,
            faults: file.faults,
            health,
            seed: file.seed.unwrap_or(1),
            scans,
            start_unix,
        })
    }
}

/// The scene's origin, for building [`SceneError::Invalid`].
#[derive(Clone, Copy)]
struct Origin<'a>(&'a str);

impl Origin<'_> {
    fn invalid(self, key: &str, message: String) -> SceneError {
        SceneError::Invalid {
            origin: self.0.to_owned(),
            key: key.to_owned(),
            message,
        }
    }
}

/// Reads and parses the dockd configuration the scene names: its path, text and content.
fn load_config(
    origin: &str,
    config_path: &Path,
) -> Result<(PathBuf, String, dock_config::Config), SceneError> {
    let config_err = |message: String| SceneError::Config {
        origin: origin.to_owned(),
        path: config_path.to_owned(),
        message,
    };
    let config_text =
        std::fs::read_to_string(config_path).map_err(|e| config_err(e.to_string()))?;
    let config = dock_config::parse(&config_text, &config_path.display().to_string())
        .map_err(|e| config_err(e.to_string()))?;
    Ok((config_path.to_owned(), config_text, config))
}

/// `[[station]]`: each names a station model of the configuration, placed once.
fn parse_stations(
    at: Origin<'_>,
    placed: &[StationFile],
    config: &dock_config::Config,
    config_path: &Path,
) -> Result<Vec<PlacedStation>, SceneError> {
    let mut stations = Vec::new();
    for (i, s) in placed.iter().enumerate() {
        let model = config
            .stations
            .iter()
            .find(|m| m.name == s.name)
            .cloned()
            .ok_or_else(|| {
                at.invalid(
                    &format!("station[{i}].name"),
                    format!("no station {:?} in {}", s.name, config_path.display()),
                )
            })?;
        if stations
            .iter()
            .any(|p: &PlacedStation| p.model.name == s.name)
        {
            return Err(at.invalid(
                &format!("station[{i}].name"),
                format!("station {:?} placed twice", s.name),
            ));
        }
        stations.push(PlacedStation {
            model,
            pose: s.pose.pose(),
        });
    }
    Ok(stations)
}

/// `[materials]`: the file's materials added to the built-in ones.
fn parse_materials(
    at: Origin<'_>,
    specs: BTreeMap<String, MaterialSpec>,
) -> Result<Materials, SceneError> {
    let mut materials = Materials::default();
    for (name, spec) in specs {
        spec.validate()
            .map_err(|m| at.invalid(&format!("materials.{name}"), m))?;
        materials.insert(name, spec);
    }
    Ok(materials)
}

/// `[[object]]`: walls, boxes and bait markers (`bits` is the configuration's code length,
/// the default of a marker's).
fn parse_objects(
    at: Origin<'_>,
    objects: Vec<ObjectFile>,
    materials: &Materials,
    bits: u32,
) -> Result<Vec<Object>, SceneError> {
    if objects.len() > MAX_OBJECTS {
        return Err(at.invalid(
            "object",
            format!("{} objects, at most {MAX_OBJECTS}", objects.len()),
        ));
    }
    let mut out = Vec::new();
    for (i, o) in objects.into_iter().enumerate() {
        let key = format!("object[{i}]");
        let check_material = |m: &str| {
            if materials.get(m).is_some() {
                Ok(())
            } else {
                Err(at.invalid(
                    &format!("{key}.material"),
                    format!("unknown material {m:?}; known: {}", materials.names()),
                ))
            }
        };
        out.push(match o {
            ObjectFile::Wall {
                points,
                closed,
                material,
            } => {
                check_material(&material)?;
                if points.len() < 2 {
                    return Err(at.invalid(
                        &format!("{key}.points"),
                        "a wall needs at least 2 points".into(),
                    ));
                }
                Object::Wall {
                    points: points.iter().map(|p| Point2::new(p[0], p[1])).collect(),
                    closed,
                    material,
                }
            }
            ObjectFile::Box {
                centre,
                size,
                yaw_deg,
                material,
            } => {
                check_material(&material)?;
                if !(size[0] > 0.0 && size[1] > 0.0) {
                    return Err(at.invalid(
                        &format!("{key}.size"),
                        format!("both sides must be > 0, found {size:?}"),
                    ));
                }
                Object::Box {
                    centre: Point2::new(centre[0], centre[1]),
                    size: Vector2::new(size[0], size[1]),
                    yaw: yaw_deg.to_radians(),
                    material,
                }
            }
            ObjectFile::Marker {
                faces,
                bits: obits,
                thickness,
            } => parse_marker(at, &key, &faces, obits.unwrap_or(bits), thickness)?,
        });
    }
    Ok(out)
}

/// One `type = "marker"` object: coded faces of `bits` bits on a solid `thickness` deep.
fn parse_marker(
    at: Origin<'_>,
    key: &str,
    faces: &[FaceFile],
    bits: u32,
    thickness: f64,
) -> Result<Object, SceneError> {
    if !(1..=dock_config::MAX_BITS).contains(&bits) {
        return Err(at.invalid(
            &format!("{key}.bits"),
            format!("must be 1..={}, found {bits}", dock_config::MAX_BITS),
        ));
    }
    if faces.is_empty() {
        return Err(at.invalid(&format!("{key}.faces"), "no faces".into()));
    }
    if !(thickness.is_finite() && thickness > 0.0) {
        return Err(at.invalid(
            &format!("{key}.thickness"),
            format!("must be > 0, found {thickness}"),
        ));
    }
    let mut out = Vec::new();
    for (j, f) in faces.iter().enumerate() {
        if f.code >= 1 << bits {
            return Err(at.invalid(
                &format!("{key}.faces[{j}].code"),
                format!("{} does not fit in {bits} bits", f.code),
            ));
        }
        let face = dock_detect::FaceModel {
            code: f.code,
            from: Point2::new(f.from[0], f.from[1]),
            to: Point2::new(f.to[0], f.to[1]),
        };
        if face.length() < 1e-6 {
            return Err(at.invalid(&format!("{key}.faces[{j}]"), "face of zero length".into()));
        }
        out.push(face);
    }
    Ok(Object::Marker {
        faces: out,
        bits,
        thickness,
    })
}

/// `[[scanner]]`: one to [`MAX_SCANNERS`], each a scanner of the configuration, listed once.
fn parse_scanners(
    at: Origin<'_>,
    listed: &[ScannerFile],
    config: &dock_config::Config,
    config_path: &Path,
) -> Result<Vec<SceneScanner>, SceneError> {
    if listed.is_empty() || listed.len() > MAX_SCANNERS {
        return Err(at.invalid(
            "scanner",
            format!("{} scanners, need 1..={MAX_SCANNERS}", listed.len()),
        ));
    }
    let mut scanners = Vec::new();
    for (i, s) in listed.iter().enumerate() {
        let key = format!("scanner[{i}]");
        let mount = config
            .scanners
            .iter()
            .find(|m| m.name == s.name)
            .map(|m| m.mount.clone())
            .ok_or_else(|| {
                at.invalid(
                    &format!("{key}.name"),
                    format!(
                        "no scanner {:?} in {} (its mount comes from there)",
                        s.name,
                        config_path.display()
                    ),
                )
            })?;
        if scanners.iter().any(|x: &SceneScanner| x.name == s.name) {
            return Err(at.invalid(
                &format!("{key}.name"),
                format!("scanner {:?} listed twice", s.name),
            ));
        }
        scanners.push(parse_scanner(at, &key, i as u32, s, mount)?);
    }
    Ok(scanners)
}

/// The device, addresses, phase and header numbers of the `n`-th scanner (`key`).
fn parse_scanner(
    at: Origin<'_>,
    key: &str,
    n: u32,
    s: &ScannerFile,
    mount: Mount,
) -> Result<SceneScanner, SceneError> {
    let device = Device::by_name(&s.device).ok_or_else(|| {
        at.invalid(
            &format!("{key}.device"),
            format!(
                "unknown device {:?}; known: {}",
                s.device,
                Device::NAMES.join(", ")
            ),
        )
    })?;
    let addr = |k: &str, v: &str| {
        v.parse::<SocketAddrV4>().map_err(|e| {
            at.invalid(
                &format!("{key}.{k}"),
                format!("{v:?} is not an IPv4 address:port ({e})"),
            )
        })
    };
    let cycle_ms = f64::from(device.scan_time_ms);
    if !(0.0..cycle_ms).contains(&s.phase_ms) {
        return Err(at.invalid(
            &format!("{key}.phase_ms"),
            format!(
                "must be in 0..{cycle_ms} (one scan cycle), found {}",
                s.phase_ms
            ),
        ));
    }
    Ok(SceneScanner {
        name: s.name.clone(),
        device,
        mount,
        src: addr("src", &s.src)?,
        dst: addr("dst", &s.dst)?,
        phase: Duration::from_secs_f64(s.phase_ms / 1000.0),
        channel: s.channel,
        serial_number: s.serial_number.unwrap_or(21_470_000 + n),
        system_plug_serial: s.system_plug_serial.unwrap_or(21_480_000 + n),
        first_identification: s.first_identification.unwrap_or(1),
        first_sequence: s.first_sequence.unwrap_or(1),
        first_scan_number: s.first_scan_number.unwrap_or(1),
    })
}

/// `[vehicle]`: a pose or a path of waypoints (a waypoint may be a placed station's dock).
fn parse_vehicle(
    at: Origin<'_>,
    vehicle: VehicleFile,
    stations: &[PlacedStation],
) -> Result<Vehicle, SceneError> {
    if let Some(t) = vehicle.twist {
        let Some(p) = vehicle.pose.filter(|_| vehicle.path.is_none()) else {
            return Err(at.invalid(
                "vehicle.twist",
                "needs pose = { x, y, yaw_deg } (the start) and no path".into(),
            ));
        };
        let speed_ok = |v: f64| v.is_finite() && v.abs() <= MAX_SCENE_SPEED;
        let turn_ok = t.wz_deg.is_finite() && t.wz_deg.abs() <= MAX_SCENE_TURN_DEG;
        if !(speed_ok(t.vx) && speed_ok(t.vy) && turn_ok) {
            return Err(at.invalid(
                "vehicle.twist",
                format!(
                    "vx, vy must be within ±{MAX_SCENE_SPEED} m/s and wz_deg within \
                     ±{MAX_SCENE_TURN_DEG}°/s, found ({}, {}, {})",
                    t.vx, t.vy, t.wz_deg
                ),
            ));
        }
        return Ok(Vehicle::Twist {
            start: p.pose(),
            twist: dock_detect::Twist {
                vx: t.vx,
                vy: t.vy,
                wz: t.wz_deg.to_radians(),
            },
        });
    }
    match (vehicle.pose, vehicle.path) {
        (Some(p), None) => Ok(Vehicle::Static(p.pose())),
        (None, Some(path)) => {
            if path.is_empty() || path.len() > MAX_WAYPOINTS {
                return Err(at.invalid(
                    "vehicle.path",
                    format!("{} waypoints, need 1..={MAX_WAYPOINTS}", path.len()),
                ));
            }
            let mut wps = Vec::new();
            for (i, w) in path.iter().enumerate() {
                wps.push(parse_waypoint(
                    at,
                    &format!("vehicle.path[{i}]"),
                    w,
                    stations,
                )?);
            }
            Ok(Vehicle::Path(wps))
        }
        _ => Err(at.invalid(
            "vehicle",
            "give exactly one of pose = { x, y, yaw_deg } or path = [...]".into(),
        )),
    }
}

/// One waypoint (`key`) of the vehicle's path.
fn parse_waypoint(
    at: Origin<'_>,
    key: &str,
    w: &WaypointFile,
    stations: &[PlacedStation],
) -> Result<Waypoint, SceneError> {
    let pose = match (&w.dock, w.x, w.y) {
        (Some(name), None, None) if w.yaw_deg.is_none() => {
            let st = stations
                .iter()
                .find(|s| &s.model.name == name)
                .ok_or_else(|| {
                    at.invalid(
                        &format!("{key}.dock"),
                        format!("station {name:?} is not placed in this scene"),
                    )
                })?;
            st.pose * st.model.dock
        }
        (None, Some(x), Some(y)) => {
            Pose::new(Vector2::new(x, y), w.yaw_deg.unwrap_or(0.0).to_radians())
        }
        _ => {
            return Err(at.invalid(
                key,
                "give either x, y (and yaw_deg) or dock = \"STATION\"".into(),
            ));
        }
    };
    if !(w.speed > 0.0 && w.speed <= 10.0) {
        return Err(at.invalid(
            &format!("{key}.speed"),
            format!("must be in (0, 10] m/s, found {}", w.speed),
        ));
    }
    Ok(Waypoint {
        pose,
        speed: w.speed,
    })
}

/// `[noise]`: the file's values (millimetres where named `_mm`) over [`Noise::default`].
fn parse_noise(at: Origin<'_>, nf: &NoiseFile) -> Result<Noise, SceneError> {
    let d = Noise::default();
    let noise = Noise {
        sigma0: nf.sigma0_mm.map_or(d.sigma0, |v| v / 1000.0),
        sigma1: nf.sigma1_mm_per_m.map_or(d.sigma1, |v| v / 1000.0),
        tape_bias: nf.tape_bias_mm.map_or(d.tape_bias, |v| v / 1000.0),
        tape_bias_grazing: nf
            .tape_bias_grazing_mm
            .map_or(d.tape_bias_grazing, |v| v / 1000.0),
        mixed_pixel_probability: nf
            .mixed_pixel_probability
            .unwrap_or(d.mixed_pixel_probability),
        edge_jump: nf.edge_jump_m.unwrap_or(d.edge_jump),
        dropout_probability: nf.dropout_probability.unwrap_or(d.dropout_probability),
    };
    for (k, v) in [
        ("noise.sigma0_mm", noise.sigma0),
        ("noise.sigma1_mm_per_m", noise.sigma1),
        ("noise.edge_jump_m", noise.edge_jump),
    ] {
        if !(v >= 0.0 && v.is_finite()) {
            return Err(at.invalid(k, format!("must be >= 0, found {v}")));
        }
    }
    for (k, v) in [
        (
            "noise.mixed_pixel_probability",
            noise.mixed_pixel_probability,
        ),
        ("noise.dropout_probability", noise.dropout_probability),
    ] {
        if !(0.0..=1.0).contains(&v) {
            return Err(at.invalid(k, format!("must be a probability 0..=1, found {v}")));
        }
    }
    for (k, v) in [
        ("noise.tape_bias_mm", noise.tape_bias),
        ("noise.tape_bias_grazing_mm", noise.tape_bias_grazing),
    ] {
        if !(-1.0..=1.0).contains(&v) {
            return Err(at.invalid(k, format!("must be within ±1000 mm, found {}", v * 1000.0)));
        }
    }
    Ok(noise)
}

/// `[reflectivity]`: the file's values over [`Reflectivity::default`].
fn parse_reflectivity(at: Origin<'_>, rf: &ReflectivityFile) -> Result<Reflectivity, SceneError> {
    let r = Reflectivity::default();
    let reflectivity = Reflectivity {
        scale: rf.scale.unwrap_or(r.scale),
        noise: rf.noise.unwrap_or(r.noise),
        reflector_level: rf.reflector_level.unwrap_or(r.reflector_level),
        range_half: rf.range_half_m.unwrap_or(r.range_half),
        min_echo: rf.min_echo.unwrap_or(r.min_echo),
        max_incidence: rf
            .max_incidence_deg
            .map_or(r.max_incidence, f64::to_radians),
    };
    if !(reflectivity.scale > 0.0 && reflectivity.scale <= 10.0) {
        return Err(at.invalid(
            "reflectivity.scale",
            format!("must be in (0, 10], found {}", reflectivity.scale),
        ));
    }
    if !(reflectivity.noise >= 0.0 && reflectivity.range_half > 0.0) {
        return Err(at.invalid(
            "reflectivity",
            "noise must be >= 0 and range_half_m > 0".into(),
        ));
    }
    if !(0.0..=1.0).contains(&reflectivity.reflector_level)
        || !(0.0..1.0).contains(&reflectivity.min_echo)
    {
        return Err(at.invalid(
            "reflectivity",
            "reflector_level must be in 0..=1 and min_echo in 0..1".into(),
        ));
    }
    Ok(reflectivity)
}

/// `scans`: 1 to [`MAX_SCANS`], 40 when not given.
fn parse_scans(at: Origin<'_>, scans: Option<usize>) -> Result<usize, SceneError> {
    let scans = scans.unwrap_or(40);
    if scans == 0 || scans > MAX_SCANS {
        return Err(at.invalid("scans", format!("{scans} scans, need 1..={MAX_SCANS}")));
    }
    Ok(scans)
}

/// `start_time` (RFC 3339, after 1970) as time since the Unix epoch; [`DEFAULT_START_UNIX`]
/// when not given.
fn parse_start_time(at: Origin<'_>, start_time: Option<&str>) -> Result<Duration, SceneError> {
    let Some(s) = start_time else {
        return Ok(Duration::from_secs(DEFAULT_START_UNIX));
    };
    let t = time::OffsetDateTime::parse(s, &time::format_description::well_known::Rfc3339)
        .map_err(|e| {
            at.invalid(
                "start_time",
                format!("{s:?} is not RFC 3339 (e.g. 2026-12-13T10:00:00Z): {e}"),
            )
        })?;
    let ns = t.unix_timestamp_nanos();
    if ns < 0 {
        return Err(at.invalid("start_time", "must be after 1970".into()));
    }
    Ok(Duration::from_nanos(ns as u64))
}
