//! The dockd configuration file (TOML) → validated types.
//!
//! This is the only crate that knows the file's syntax (see `docs/configuration.md` for every
//! key). [`load`] reads a file, [`parse`] parses text; both return a [`Config`] whose station
//! models are `dock_detect` types, or a [`ConfigError`] that names the file, line, column and
//! dotted key: `config/dockd.toml:23:7: station[0].marker[1].faces[0].code: code 9 does not fit
//! in 3 bits (max 7)`.
//!
//! In the file, angles are degrees (keys end in `_deg`); in the types they are radians.
//! [`parse_stations`] reads only `[codes]` and `[[station]]` and ignores other tables, for tools
//! (the fake scanner) that take station models from a dockd configuration.

#![forbid(unsafe_code)]

mod error;
mod geometry;
mod locate;
mod raw;
mod validate;
mod vehicle;

use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::path::{Path, PathBuf};
use std::time::Duration;

pub use dock_detect::{DetectorParams, FaceModel, MarkerModel, Mount, Pose, StationModel};
pub use error::{ConfigError, ErrorKind, Location};
pub use vehicle::{
    MAX_ACCEL_LIMIT_M_S2, MAX_ANGULAR_ACCEL_LIMIT_DEG_S2, MAX_SPEED_LIMIT_M_S,
    MAX_TURN_RATE_LIMIT_DEG_S, VehicleConfig, vehicle_defaults,
};

/// Largest configuration file read, in bytes: a real file is a few kilobytes; this keeps a
/// mistaken path (a capture, a log) from being read whole into memory.
pub const MAX_CONFIG_BYTES: usize = 1 << 20;
/// Largest `codes.bits` (the detector's own cap): at 16 bits a 0.21 m face has 13 mm
/// sub-faces, 1.5 beams each at 2 m and 0.1°.
pub const MAX_BITS: u32 = dock_detect::MAX_BITS;
/// Most scanners one daemon serves (each gets a socket and a task).
pub const MAX_SCANNERS: usize = 16;
/// Most stations in one file (the detector's own cap): it tries every station on every scan.
pub const MAX_STATIONS: usize = dock_detect::validate::MAX_STATIONS;
/// Most markers per station (the detector's own cap): real stations have two to four legs.
pub const MAX_MARKERS_PER_STATION: usize = dock_detect::validate::MAX_MARKERS_PER_STATION;
/// Most faces per marker (the detector's own cap): a leg box has four sides.
pub const MAX_FACES_PER_MARKER: usize = dock_detect::validate::MAX_FACES_PER_MARKER;
/// Largest `filter_window` (the detector's own cap): at 40 scans/s, 1024 detections are 25 s,
/// longer than any sensible docking average.
pub const MAX_FILTER_WINDOW: usize = dock_detect::filter::MAX_FILTER_WINDOW;
/// Shortest face accepted (the detector's own minimum): a face must span several beams to be
/// segmented at all, and 2 cm is far below any readable face.
pub const MIN_FACE_LENGTH_M: f64 = dock_detect::validate::MIN_FACE_LENGTH_M;
/// How close two face ends must be in the model to count as one corner of a marker (as in the
/// detector): coordinates in the file are exact numbers, so a larger gap is a typing mistake.
pub const CORNER_TOLERANCE_M: f64 = dock_detect::validate::CORNER_EPS_M;
/// Smallest angle between two faces meeting at a corner (and 180° minus it the largest):
/// flatter, the scanner sees one straight segment; sharper, the faces lie on each other.
pub const MIN_CORNER_TURN_DEG: f64 = 20.0;
/// Two markers whose faces coincide within this distance after a rotation, translation or
/// mirroring are indistinguishable: it is about the face-length tolerance of the detector at
/// its working range (a few beam spacings of 0.1 deg at 4 m).
pub const AMBIGUITY_TOLERANCE_M: f64 = 0.02;

/// The filter window used when a station gives none: the paper's moving average of five.
pub const DEFAULT_FILTER_WINDOW: usize = 5;

/// The defaults of optional keys (see `docs/configuration.md` for why each value).
pub mod defaults {
    use std::net::SocketAddr;

    /// `api.listen`: loopback, so the API is not on the network unless asked for.
    pub const API_LISTEN: SocketAddr = SocketAddr::V4(std::net::SocketAddrV4::new(
        std::net::Ipv4Addr::LOCALHOST,
        7070,
    ));
    /// `api.max_clients`: a fleet manager, a few tools and a watcher, with room to spare.
    pub const MAX_CLIENTS: u64 = 64;
    /// `api.max_line_bytes`: requests are a few hundred bytes.
    pub const MAX_LINE_BYTES: u64 = 65_536;
    /// `api.subscriber_queue`: about 8 s of scan notifications at 33 Hz.
    pub const SUBSCRIBER_QUEUE: u64 = 256;
    /// `api.max_verify_scans`: 30 s of detections at 33 Hz.
    pub const MAX_VERIFY_SCANS: u64 = 1000;
    /// `api.max_verify_timeout_ms`: a minute; longer belongs to a script, not one request.
    pub const MAX_VERIFY_TIMEOUT_MS: u64 = 60_000;
    /// `api.idle_timeout_ms`: a minute. A client that polls `status` or `stations` does so every
    /// few seconds at most; one silent for a minute with nothing subscribed and nothing in
    /// flight is holding a slot for nothing.
    pub const IDLE_TIMEOUT_MS: u64 = 60_000;
    pub use dock_contract::endpoint::{RUNTIME_DIRECTORY, TOKEN_FILE_NAME, token_file};
    /// `http.max_clients`: a few technicians' laptops and a Prometheus scraper; each open page
    /// holds one connection (its live stream), so 16 leaves room for reloads and tabs.
    pub const HTTP_MAX_CLIENTS: u64 = 16;
    /// `http.max_header_bytes`: a browser's request head is 0.5–2 KB; 16 KiB leaves room for
    /// cookies of other services on the same host. hyper cannot go below 8 KiB.
    pub const HTTP_MAX_HEADER_BYTES: u64 = 16_384;
    /// `http.request_timeout_ms`: a request head must arrive, and a page or scrape be answered,
    /// within this; a client slower than that on a vehicle's network is holding a slot, not
    /// asking.
    pub const HTTP_REQUEST_TIMEOUT_MS: u64 = 5_000;
    /// `daemon.fusion_window_ms`: two 30 ms scan periods, so unsynchronised scanners fuse.
    pub const FUSION_WINDOW_MS: u64 = 60;
    /// `daemon.reassembly_timeout_ms`: three scan periods; a scan's datagrams come within one.
    pub const REASSEMBLY_TIMEOUT_MS: u64 = 100;
    /// `scanner.source_release_ms`: 100 missed scans; a scanner that restarts is dark for
    /// longer, an attacker waiting for the lock to drop must wait this long with the real
    /// scanner silent.
    pub const SOURCE_RELEASE_MS: u64 = 3000;
    /// `scanner.cola2.channel`: the first (on microScan3 the only) data-output channel.
    pub const CHANNEL: u64 = 0;
    /// `scanner.cola2.every_nth`: every scan.
    pub const EVERY_NTH: u64 = 1;
    /// `scanner.cola2.silence_timeout_ms`: about 33 missed scans.
    pub const SILENCE_TIMEOUT_MS: u64 = 1000;
    /// `scanner.cola2.request_timeout_ms`: a CoLa2 reply takes milliseconds on a healthy link.
    pub const REQUEST_TIMEOUT_MS: u64 = 1000;
    /// `scanner.cola2.backoff_initial_ms`: retry soon after a first failure.
    pub const BACKOFF_INITIAL_MS: u64 = 250;
    /// `scanner.cola2.backoff_max_ms`: a scanner back from a restart is armed within 10 s.
    pub const BACKOFF_MAX_MS: u64 = 10_000;
    /// `mqtt.rate_hz`: ten station messages a second per station, a third of the scan rate;
    /// plenty for a dashboard or a fleet manager, and 33 vehicles cost the broker 3300 msg/s
    /// at most, not 10 000.
    pub const MQTT_RATE_HZ: u64 = 10;
    /// `mqtt.keep_alive_s`: the broker declares a silent vehicle offline (its last will) after
    /// 1.5 keep-alives, so about 22 s; shorter costs pings on a wireless link.
    pub const MQTT_KEEP_ALIVE_S: u64 = 15;
    /// `mqtt.max_age_ms`: five scan periods (30 ms each) — a station message older than this
    /// when its turn to be sent comes describes a moment the vehicle has left, and is dropped.
    pub const MQTT_MAX_AGE_MS: u64 = 150;
}

/// Longest `mqtt.vehicle`: it is a topic segment and the MQTT client id, and MQTT 3.1.1
/// brokers must accept client ids of 23 bytes; 64 leaves room for a fleet's naming scheme
/// (mosquitto and EMQX accept it) while keeping topics short.
pub const MAX_VEHICLE_LEN: usize = 64;
/// Largest `mqtt.rate_hz`: above the scan rate (33 Hz) there is nothing new to send.
pub const MAX_MQTT_RATE_HZ: u64 = 40;

/// A validated configuration.
#[derive(Clone, Debug)]
pub struct Config {
    /// `[api]`: the TCP JSON-RPC API.
    pub api: ApiConfig,
    /// `[http]`: the commissioning page and `/metrics`; `None` (no server) when absent.
    pub http: Option<HttpConfig>,
    /// `[daemon]`: pipeline timing.
    pub daemon: DaemonConfig,
    /// `[[scanner]]`, in file order (at least one).
    pub scanners: Vec<ScannerConfig>,
    /// `codes.bits`: bits per face code.
    pub bits: u32,
    /// `[[station]]`, in file order (at least one).
    pub stations: Vec<StationModel>,
    /// `[detector]`: tuning, every key defaulting to `DetectorParams::default()`.
    pub detector: DetectorParams,
    /// `[mqtt]`: publish results to the fleet's MQTT broker; `None` when the table is absent.
    pub mqtt: Option<MqttConfig>,
    /// `[vehicle]`: the vehicle's physical limits (defaults when the table is absent).
    pub vehicle: VehicleConfig,
}

/// `[mqtt]`: where dockd publishes its results for the fleet (see `docs/fleet.md`).
#[derive(Clone, Debug, PartialEq)]
pub struct MqttConfig {
    /// Broker host name or address (also the TLS server name).
    pub host: String,
    /// Broker TCP port.
    pub port: u16,
    /// This vehicle's name: the topic segment in `dockd/<vehicle>/…` and the MQTT client id.
    /// Only ASCII letters, digits, `-`, `_` and `.`; at most [`MAX_VEHICLE_LEN`] characters.
    pub vehicle: String,
    /// When set, TLS (rustls) with this PEM file as the only trusted CA.
    pub ca_file: Option<PathBuf>,
    /// MQTT user name, if the broker wants one.
    pub username: Option<String>,
    /// A file holding the password (its first line); read at start, never logged.
    pub password_file: Option<PathBuf>,
    /// Most station messages per station and second (default 10).
    pub rate_hz: u32,
    /// MQTT keep-alive (default 15 s); the broker publishes the last will after 1.5 of them.
    pub keep_alive: Duration,
    /// A message older than this (since the instant it describes) when its turn to be sent
    /// comes is dropped and counted, never sent late (default 150 ms).
    pub max_age: Duration,
}

impl MqttConfig {
    /// `HOST:PORT`, as written in the file (IPv6 hosts in brackets).
    pub fn broker(&self) -> String {
        if self.host.contains(':') {
            format!("[{}]:{}", self.host, self.port)
        } else {
            format!("{}:{}", self.host, self.port)
        }
    }
}

/// Whether `s` can be one MQTT topic segment as dockd uses them (`vehicle`, station names):
/// non-empty, at most [`MAX_VEHICLE_LEN`] characters, only ASCII letters, digits, `-`, `_` and
/// `.`. That excludes the separator `/`, the wildcards `+` and `#`, the `$` of broker topics,
/// spaces and NUL, which would split, widen or hide a subscription.
pub fn is_topic_segment(s: &str) -> Result<(), &'static str> {
    if s.is_empty() {
        return Err("it is empty");
    }
    if s.chars().count() > MAX_VEHICLE_LEN {
        return Err("it is longer than 64 characters");
    }
    if s.chars()
        .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
    {
        Ok(())
    } else {
        Err("only ASCII letters, digits, '-', '_' and '.' may appear in an MQTT topic segment")
    }
}

/// The station part of a configuration: what [`parse_stations`] returns.
#[derive(Clone, Debug, PartialEq)]
pub struct StationSet {
    /// `codes.bits`: bits per face code.
    pub bits: u32,
    /// `[[station]]`, in file order (at least one).
    pub stations: Vec<StationModel>,
}

/// `[api]`: where the JSON-RPC API listens and the caps on what clients can make grow.
#[derive(Clone, Debug, PartialEq)]
pub struct ApiConfig {
    /// TCP listen address (default `127.0.0.1:7070`).
    pub listen: SocketAddr,
    /// Most clients connected at once (default 64); more are refused.
    pub max_clients: usize,
    /// Longest request line in bytes (default 65 536); a longer one is an error reply.
    pub max_line_bytes: usize,
    /// Notifications queued per subscriber (default 256); beyond it they are dropped and counted.
    pub subscriber_queue: usize,
    /// Largest `scans` a `verify` or `teach` request may ask for (default 1000).
    pub max_verify_scans: usize,
    /// Largest `timeout_ms` a `verify` or `teach` request may ask for (default 60 s).
    pub max_verify_timeout: Duration,
    /// A connection with no subscription and no request in flight for this long is closed,
    /// and at `max_clients` the longest idle one makes room for a new client (default 60 s).
    pub idle_timeout: Duration,
    /// Where the token that control methods (`reset`, ...) need is read from, created with a
    /// random token when absent. `None`: [`defaults::token_file`] of `$RUNTIME_DIRECTORY`.
    pub token_file: Option<std::path::PathBuf>,
    /// `api.socket`: a Unix socket the same API is also served on, for clients on this
    /// host (an absolute path of at most [`MAX_SOCKET_PATH`] bytes); `None`: TCP only.
    pub socket: Option<std::path::PathBuf>,
    /// `api.socket_group`: the group the socket file is given to (a name, or a numeric
    /// GID), so that its members may connect; `None`: the daemon's own group. Only with
    /// `socket`.
    pub socket_group: Option<SocketGroup>,
}

/// `api.socket_group` as written: a group's name, looked up when the daemon makes the
/// socket, or a numeric GID, used as it is.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum SocketGroup {
    /// A group name (looked up in the host's group database at start).
    Name(String),
    /// A numeric group ID.
    Gid(u32),
}

impl std::fmt::Display for SocketGroup {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SocketGroup::Name(n) => write!(f, "{n:?}"),
            SocketGroup::Gid(g) => write!(f, "GID {g}"),
        }
    }
}

/// Longest `api.socket_group` name in bytes (the limit of `groupadd` and systemd).
pub const MAX_GROUP_NAME: usize = 32;

/// Longest `api.socket` path in bytes: a Unix socket address holds 108 bytes, the last a NUL.
pub const MAX_SOCKET_PATH: usize = 107;

pub use dock_contract::endpoint::is_socket_path;

/// `[http]`: where the HTTP server (commissioning page, `/metrics`) listens and its own caps,
/// separate from the API's.
#[derive(Clone, Debug, PartialEq)]
pub struct HttpConfig {
    /// TCP listen address (required in the table; e.g. `127.0.0.1:7080`).
    pub listen: SocketAddr,
    /// Most HTTP connections at once (default 16); more are answered 503 and closed.
    pub max_clients: usize,
    /// Largest request head in bytes (default 16 384, at least 8192); larger gets 431.
    pub max_header_bytes: usize,
    /// Time for a request head to arrive and for a non-streaming answer (default 5 s).
    pub request_timeout: Duration,
    /// Host names (and `name:port`) the server answers besides its listen address,
    /// `localhost`, `127.0.0.1` and `[::1]`; any other `Host` is refused (421), so that a page
    /// from another site cannot read the server through a rebound DNS name. Lowercase.
    pub allowed_hosts: Vec<String>,
}

/// `[daemon]`: timing of the pipeline.
#[derive(Clone, Debug, PartialEq)]
pub struct DaemonConfig {
    /// Other scanners' features are fused into a fit when at most this old (default 60 ms).
    pub fusion_window: Duration,
    /// A scan whose datagrams have not all arrived after this is dropped (default 100 ms).
    pub reassembly_timeout: Duration,
}

/// `[[scanner]]`: one scanner's data output and mounting.
#[derive(Clone, Debug, PartialEq)]
pub struct ScannerConfig {
    /// Unique name (e.g. "front"); it appears in detect lines and the API.
    pub name: String,
    /// UDP address the scanner sends its data output to (port 0: the OS picks one).
    pub listen: SocketAddr,
    /// When set, datagrams from any other address (or port, when given) are rejected (and
    /// counted); within it, the intake still locks onto one sender (see `source_release`).
    pub source: Option<SourceFilter>,
    /// The intake's lock on one sender is released once that sender has been silent this long
    /// (default 3 s).
    pub source_release: Duration,
    /// Scanner frame in base_link, and whether it is mounted head-down.
    pub mount: Mount,
    /// When set, the daemon configures the scanner's data output over CoLa2 at start.
    pub cola2: Option<Cola2Config>,
}

/// `[[scanner]] source`: the scanner's address, with or without its sending port.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SourceFilter {
    /// The scanner's IP address.
    pub ip: IpAddr,
    /// The scanner's sending UDP port, when pinned too.
    pub port: Option<u16>,
}

impl SourceFilter {
    /// Whether a datagram from `from` passes (IPv4-mapped IPv6 addresses compare as IPv4).
    pub fn matches(&self, from: SocketAddr) -> bool {
        from.ip().to_canonical() == self.ip.to_canonical()
            && self.port.is_none_or(|p| p == from.port())
    }
}

impl std::fmt::Display for SourceFilter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.port {
            Some(port) => SocketAddr::new(self.ip, port).fmt(f),
            None => self.ip.fmt(f),
        }
    }
}

impl std::str::FromStr for SourceFilter {
    type Err = String;

    /// `"IP"`, `"IP:PORT"` or `"[IPv6]:PORT"`; port 0 is refused (no sender has it).
    fn from_str(s: &str) -> Result<Self, String> {
        if let Ok(ip) = s.parse::<IpAddr>() {
            return Ok(SourceFilter { ip, port: None });
        }
        match s.parse::<SocketAddr>() {
            Ok(a) if a.port() == 0 => Err(format!(
                "source {s:?} has port 0, which no sender has; give the scanner's sending port \
                 or only its address"
            )),
            Ok(a) => Ok(SourceFilter {
                ip: a.ip(),
                port: Some(a.port()),
            }),
            Err(_) => Err(format!(
                "source {s:?} is neither an IP address (\"192.168.1.10\") nor an address with \
                 a port (\"192.168.1.10:6060\", \"[fd00::10]:6060\")"
            )),
        }
    }
}

/// `[scanner.cola2]`: configure the scanner's data output (ChangeCommSettings) at start and
/// re-arm it when the scanner falls silent.
#[derive(Clone, Debug, PartialEq)]
pub struct Cola2Config {
    /// TCP address of the scanner's CoLa2 service (port 2122 on SICK devices).
    pub address: SocketAddr,
    /// The address the scanner shall send its data output to (this host, as the scanner sees it).
    pub host: Ipv4Addr,
    /// Data-output channel, 0–3 (default 0).
    pub channel: u8,
    /// Publishing frequency: send every n-th scan (default 1, every scan).
    pub every_nth: u16,
    /// Angular range (start, end) in the scanner frame, radians; `None` = whole field of view.
    pub angle_range: Option<(f64, f64)>,
    /// Silence after which the scanner is re-armed (default 1 s).
    pub silence_timeout: Duration,
    /// Time allowed for one CoLa2 connect or request (default 1 s).
    pub request_timeout: Duration,
    /// First delay between re-arm attempts (default 250 ms); it doubles up to `backoff_max`.
    pub backoff_initial: Duration,
    /// Longest delay between re-arm attempts (default 10 s).
    pub backoff_max: Duration,
}

/// Reads and validates the configuration file at `path`; errors name the path as given.
pub fn load(path: impl AsRef<Path>) -> Result<Config, ConfigError> {
    let path = path.as_ref();
    let text = read_capped(path)?;
    parse(&text, &path.display().to_string())
}

/// Parses and validates configuration text; `origin` names it in errors (usually the path).
pub fn parse(text: &str, origin: &str) -> Result<Config, ConfigError> {
    validate::config(text, origin)
}

/// Reads only `[codes]` and `[[station]]` of the file at `path`, validated as [`load`] would,
/// and ignores every other table.
pub fn load_stations(path: impl AsRef<Path>) -> Result<StationSet, ConfigError> {
    let path = path.as_ref();
    let text = read_capped(path)?;
    parse_stations(&text, &path.display().to_string())
}

/// Parses only `[codes]` and `[[station]]` of configuration text (see [`load_stations`]).
pub fn parse_stations(text: &str, origin: &str) -> Result<StationSet, ConfigError> {
    validate::stations_only(text, origin)
}

fn read_capped(path: &Path) -> Result<String, ConfigError> {
    use std::io::Read;
    let fail = |kind| ConfigError {
        origin: path.display().to_string(),
        location: None,
        key: String::new(),
        kind: Box::new(kind),
    };
    let read_err = |source| {
        fail(ErrorKind::Read {
            path: path.to_path_buf(),
            source,
        })
    };
    let file = std::fs::File::open(path).map_err(read_err)?;
    let mut bytes = Vec::new();
    file.take(MAX_CONFIG_BYTES as u64 + 1)
        .read_to_end(&mut bytes)
        .map_err(read_err)?;
    if bytes.len() > MAX_CONFIG_BYTES {
        let size = std::fs::metadata(path).map_or(bytes.len() as u64, |m| m.len());
        return Err(fail(ErrorKind::TooLarge {
            size,
            max: MAX_CONFIG_BYTES,
        }));
    }
    String::from_utf8(bytes).map_err(|e| {
        fail(ErrorKind::Syntax(format!(
            "the file is not UTF-8 (invalid byte at offset {})",
            e.utf8_error().valid_up_to()
        )))
    })
}
