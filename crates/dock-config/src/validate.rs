//! From the raw serde structs to the validated types, with defaults and every check.

use std::collections::HashMap;
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::ops::{Range, RangeInclusive};
use std::path::PathBuf;
use std::time::Duration;

use dock_detect::{DetectorParams, FaceModel, MarkerModel, ModelError, Mount, Pose, StationModel};
use nalgebra::{Point2, Vector2};
use serde::de::DeserializeOwned;
use toml::Spanned;
use toml::de::DeTable;

use crate::error::{ConfigError, ErrorKind};
use crate::geometry::same_arrangement;
use crate::raw::{
    RawApi, RawCodes, RawCola2, RawConfig, RawDaemon, RawDetector, RawHttp, RawMarker, RawMqtt,
    RawPose, RawScanner, RawStation, RawStationsOnly,
};
use crate::{
    AMBIGUITY_TOLERANCE_M, ApiConfig, CORNER_TOLERANCE_M, Cola2Config, Config,
    DEFAULT_FILTER_WINDOW, DaemonConfig, HttpConfig, MAX_BITS, MAX_FACES_PER_MARKER,
    MAX_FILTER_WINDOW, MAX_MARKERS_PER_STATION, MAX_MQTT_RATE_HZ, MAX_SCANNERS, MAX_STATIONS,
    MIN_CORNER_TURN_DEG, MIN_FACE_LENGTH_M, MqttConfig, ScannerConfig, SocketGroup, SourceFilter,
    StationSet, defaults, is_topic_segment, locate,
};

type Result<T> = std::result::Result<T, ConfigError>;

/// Longest timeout or period key (`api.max_verify_timeout_ms`, `scanner.cola2.*_ms`): an hour.
const MAX_TIMEOUT_MS: u64 = 3_600_000;

/// The text being validated and its name, for building errors.
struct Ctx<'a> {
    text: &'a str,
    origin: &'a str,
}

impl Ctx<'_> {
    fn err(
        &self,
        span: Option<Range<usize>>,
        key: impl Into<String>,
        kind: ErrorKind,
    ) -> ConfigError {
        ConfigError {
            origin: self.origin.to_string(),
            location: span.map(|s| locate::location(self.text, s.start)),
            key: key.into(),
            kind: Box::new(kind),
        }
    }

    fn line(&self, span: &Range<usize>) -> usize {
        locate::location(self.text, span.start).line
    }

    /// Parses the text as TOML into `T`, mapping syntax and schema errors to [`ConfigError`].
    fn deserialize<T: DeserializeOwned>(&self) -> Result<T> {
        let (doc, errors) = DeTable::parse_recoverable(self.text);
        if let Some(e) = errors.first() {
            let span = e.span();
            let key = span
                .as_ref()
                .map(|s| {
                    // A broken table header names the table it was meant to open: the
                    // recovered document holds no key there, and the last key before it is
                    // the table above.
                    if let Some(header) = table_header_at(self.text, s.start) {
                        return header;
                    }
                    let key = locate::key_at(doc.get_ref(), s.start);
                    if key.is_empty() {
                        locate::key_before(doc.get_ref(), s.start)
                    } else {
                        key
                    }
                })
                .unwrap_or_default();
            return Err(self.err(span, key, ErrorKind::Syntax(e.message().to_string())));
        }
        toml::from_str(self.text).map_err(|e| {
            let span = e.span();
            let mut key = span
                .as_ref()
                .map(|s| locate::key_at(doc.get_ref(), s.start))
                .unwrap_or_default();
            // A missing key has no span of its own; the error points at the table that lacks
            // it, so name the key inside that table.
            if let Some(field) = missing_field(e.message()) {
                if !key.is_empty() {
                    key.push('.');
                }
                key.push_str(field);
            }
            self.err(span, key, ErrorKind::Schema(explain(e.message())))
        })
    }

    fn finite(&self, v: &Spanned<f64>, key: &str) -> Result<f64> {
        let value = *v.get_ref();
        if value.is_finite() {
            Ok(value)
        } else {
            Err(self.err(Some(v.span()), key, ErrorKind::NotFinite { value }))
        }
    }

    fn point(&self, v: &Spanned<[Spanned<f64>; 2]>, key: &str) -> Result<Point2<f64>> {
        let [x, y] = v.get_ref();
        Ok(Point2::new(
            self.finite(x, &format!("{key}[0]"))?,
            self.finite(y, &format!("{key}[1]"))?,
        ))
    }

    fn pose(&self, v: &Spanned<RawPose>, key: &str) -> Result<Pose> {
        let p = v.get_ref();
        let x = self.finite(&p.x, &format!("{key}.x"))?;
        let y = self.finite(&p.y, &format!("{key}.y"))?;
        let yaw = self.finite(&p.yaw_deg, &format!("{key}.yaw_deg"))?;
        Ok(Pose::new(Vector2::new(x, y), yaw.to_radians()))
    }

    /// An optional integer key within `min..=max`, or `default` when absent; out of range,
    /// the error says `"{min} to {max}{unit}"` (so the words always match the check).
    fn int(
        &self,
        v: &Option<Spanned<u64>>,
        key: &str,
        default: u64,
        (min, max): (u64, u64),
        unit: &'static str,
    ) -> Result<u64> {
        let Some(v) = v else { return Ok(default) };
        let value = *v.get_ref();
        if (min..=max).contains(&value) {
            Ok(value)
        } else {
            Err(self.err(
                Some(v.span()),
                key,
                ErrorKind::OutOfRange {
                    value: value.to_string(),
                    expected: format!("{min} to {max}{unit}"),
                },
            ))
        }
    }

    /// An optional integer key in milliseconds within `range`, or `default` when absent.
    fn millis(
        &self,
        v: &Option<Spanned<u64>>,
        key: &str,
        default: u64,
        range: (u64, u64),
    ) -> Result<Duration> {
        self.int(v, key, default, range, " ms")
            .map(Duration::from_millis)
    }

    fn name(&self, v: &Spanned<String>, key: &str) -> Result<String> {
        if v.get_ref().trim().is_empty() {
            Err(self.err(Some(v.span()), key, ErrorKind::EmptyName))
        } else {
            Ok(v.get_ref().clone())
        }
    }

    /// Checks that the list at `key` holds a number of entries within `bounds`: too few is
    /// placed at `span` (the whole list, when it has one), too many at the first entry past the
    /// limit. `what` owns the list; `[few, many]` name its entries in the two errors.
    fn count<T>(
        &self,
        list: &[Spanned<T>],
        key: &str,
        span: Option<Range<usize>>,
        what: &'static str,
        [few, many]: [&'static str; 2],
        bounds: RangeInclusive<usize>,
    ) -> Result<()> {
        let (min, max) = bounds.into_inner();
        if list.len() < min {
            return Err(self.err(
                span,
                key,
                ErrorKind::TooFew {
                    what,
                    items: few,
                    min,
                    found: list.len(),
                },
            ));
        }
        if list.len() > max {
            return Err(self.err(
                Some(list[max].span()),
                format!("{key}[{max}]"),
                ErrorKind::TooMany {
                    what,
                    items: many,
                    max,
                    found: list.len(),
                },
            ));
        }
        Ok(())
    }

    /// A non-empty name not yet in `seen` (name → line of its first use), which it joins.
    fn unique_name<'n>(
        &self,
        seen: &mut HashMap<&'n str, usize>,
        v: &'n Spanned<String>,
        key: &str,
        what: &'static str,
    ) -> Result<String> {
        let name = self.name(v, key)?;
        match seen.insert(v.get_ref(), self.line(&v.span())) {
            None => Ok(name),
            Some(first_line) => Err(self.err(
                Some(v.span()),
                key,
                ErrorKind::Duplicate {
                    what,
                    name,
                    first_line,
                },
            )),
        }
    }
}

/// serde's message in words a person writing TOML knows, with a suggestion for a misspelt key.
/// The name in the table header (`[codes`, `[[station.marker]`) on the line holding byte `at`,
/// if that line is a header.
fn table_header_at(text: &str, at: usize) -> Option<String> {
    let at = at.min(text.len());
    let start = text[..at].rfind('\n').map_or(0, |i| i + 1);
    let end = text[start..].find('\n').map_or(text.len(), |i| start + i);
    let line = text[start..end].split('#').next()?.trim();
    let name = line.strip_prefix('[')?;
    let name = name.trim_start_matches('[').trim_end_matches(']').trim();
    (!name.is_empty()).then(|| name.to_string())
}

fn explain(message: &str) -> String {
    // serde names Rust types; say what to write instead.
    let mut out = message
        .replace("expected u64", "expected a whole number, 0 or more")
        .replace("expected usize", "expected a whole number, 0 or more")
        .replace("expected f64", "expected a number")
        .replace("expected a sequence", "expected an array")
        .replace("expected a boolean", "expected true or false");
    if message.contains("invalid socket address syntax") || message.contains("invalid IP address") {
        out.push_str(
            "; write \"IP:PORT\" such as \"127.0.0.1:6060\" (an IPv4 address, and a port \
             0–65535)",
        );
    }
    if let Some(rest) = message.strip_prefix("unknown field `")
        && let Some((field, known)) = rest.split_once('`')
        && let Some(best) = closest(field, known.split('`').skip(1).step_by(2))
    {
        out.push_str(&format!("; did you mean `{best}`?"));
    }
    out
}

/// The candidate nearest `word`: the same key with its unit suffix (`yaw` → `yaw_deg`), or one
/// near enough by edit distance to be a typing slip.
fn closest<'a>(word: &str, candidates: impl Iterator<Item = &'a str>) -> Option<&'a str> {
    let candidates: Vec<&str> = candidates.collect();
    let with_unit = candidates.iter().find(|c| {
        c.strip_prefix(word)
            .is_some_and(|unit| ["_deg", "_ms", "_m"].contains(&unit))
    });
    if let Some(c) = with_unit {
        return Some(c);
    }
    let limit = (word.chars().count() / 3).max(1);
    candidates
        .into_iter()
        .map(|c| (edit_distance(word, c), c))
        .filter(|(d, _)| *d <= limit)
        .min_by_key(|(d, _)| *d)
        .map(|(_, c)| c)
}

/// Levenshtein distance (insertions, deletions, substitutions), by characters.
fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut diag = row[0];
        row[0] = i + 1;
        for (j, cb) in b.iter().enumerate() {
            let up = row[j + 1];
            row[j + 1] = (diag + usize::from(ca != *cb)).min(up + 1).min(row[j] + 1);
            diag = up;
        }
    }
    row[b.len()]
}

/// The message of a serde "missing field" error names the field in backticks.
fn missing_field(message: &str) -> Option<&str> {
    message
        .strip_prefix("missing field `")
        .and_then(|rest| rest.split('`').next())
}

/// Validates a whole configuration.
pub(crate) fn config(text: &str, origin: &str) -> Result<Config> {
    let ctx = Ctx { text, origin };
    let raw: RawConfig = ctx.deserialize()?;
    let api = api(&ctx, raw.api.as_ref())?;
    let http = raw.http.as_ref().map(|h| http(&ctx, h)).transpose()?;
    let daemon = daemon(&ctx, raw.daemon.as_ref())?;
    let scanners = scanners(&ctx, &raw.scanner)?;
    let detector = detector(&ctx, raw.detector.as_ref())?;
    let set = stations(&ctx, raw.codes.as_ref(), &raw.station, &detector)?;
    let mqtt = match &raw.mqtt {
        Some(m) => Some(mqtt(&ctx, m, &raw.station)?),
        None => None,
    };
    Ok(Config {
        api,
        http,
        daemon,
        scanners,
        bits: set.bits,
        stations: set.stations,
        detector,
        mqtt,
    })
}

/// Validates only the station part, ignoring other top-level tables.
pub(crate) fn stations_only(text: &str, origin: &str) -> Result<StationSet> {
    let ctx = Ctx { text, origin };
    let raw: RawStationsOnly = ctx.deserialize()?;
    let detector = detector(&ctx, raw.detector.as_ref())?;
    stations(&ctx, raw.codes.as_ref(), &raw.station, &detector)
}

/// `[detector]`: the defaults with the given keys applied, checked by the detector's own rules.
fn detector(ctx: &Ctx<'_>, raw: Option<&RawDetector>) -> Result<DetectorParams> {
    let (mut params, given) = raw.map(RawDetector::apply).unwrap_or_default();
    // A measured tape correction wins over the self-calibration, unless both are asked for.
    let is_given = |k: &str| given.iter().any(|(g, _)| *g == k);
    if is_given("tape_range_correction_m") && !is_given("tape_self_calibration") {
        params.tape_self_calibration = false;
    }
    if let Err(e) = dock_detect::validate::validate_params(&params) {
        let (key, span) = match &e {
            ModelError::Param { name, .. } => (
                format!("detector.{name}"),
                given
                    .iter()
                    .find(|(k, _)| k == name)
                    .map(|(_, s)| s.clone()),
            ),
            _ => ("detector".to_string(), None),
        };
        return Err(ctx.err(span, key, ErrorKind::Detector(e)));
    }
    Ok(params)
}

/// The raw station tables, to place the detector's own errors by the names they report.
struct Places<'r>(&'r [Spanned<RawStation>]);

impl Places<'_> {
    /// Key and span of a station (and marker, when named) by name.
    fn find(&self, station: &str, marker: Option<&str>) -> Option<(String, Range<usize>)> {
        let (i, s) = self
            .0
            .iter()
            .enumerate()
            .find(|(_, s)| s.get_ref().name.get_ref() == station)?;
        if let Some(m) = marker
            && let Some((j, ms)) = s
                .get_ref()
                .marker
                .iter()
                .enumerate()
                .find(|(_, ms)| ms.get_ref().name.get_ref() == m)
        {
            return Some((format!("station[{i}].marker[{j}]"), ms.span()));
        }
        Some((format!("station[{i}]"), s.span()))
    }

    /// Key and span for an error of the detector's station checks.
    fn of(&self, e: &ModelError) -> Option<(String, Range<usize>)> {
        match e {
            ModelError::DuplicateArrangement { second, .. } => {
                let (s, m) = second.split_once('/')?;
                self.find(s, Some(m))
            }
            ModelError::NoMarkers { station }
            | ModelError::FilterWindow { station }
            | ModelError::NotFinite { station, .. } => self.find(station, None),
            ModelError::Degenerate {
                station, marker, ..
            }
            | ModelError::FaceLength {
                station, marker, ..
            }
            | ModelError::CodeTooWide {
                station, marker, ..
            } => self.find(station, Some(marker)),
            _ => None,
        }
    }
}

/// `[mqtt]`: the broker address, the vehicle name and, since they become topic segments, every
/// station name checked; credentials and TLS files are only named here (dockd reads them at
/// start, so that a missing file is reported in `status` like a broker that refuses).
fn mqtt(
    ctx: &Ctx<'_>,
    raw: &Spanned<RawMqtt>,
    stations: &[Spanned<RawStation>],
) -> Result<MqttConfig> {
    let m = raw.get_ref();
    let (host, port) = broker(m.broker.get_ref()).map_err(|reason| {
        ctx.err(
            Some(m.broker.span()),
            "mqtt.broker",
            ErrorKind::BadBroker {
                value: m.broker.get_ref().clone(),
                reason,
            },
        )
    })?;
    let segment = |v: &Spanned<String>, key: String| {
        is_topic_segment(v.get_ref()).map_err(|reason| {
            ctx.err(
                Some(v.span()),
                key,
                ErrorKind::BadTopicSegment {
                    value: v.get_ref().clone(),
                    reason,
                },
            )
        })
    };
    segment(&m.vehicle, "mqtt.vehicle".into())?;
    for (i, s) in stations.iter().enumerate() {
        segment(&s.get_ref().name, format!("station[{i}].name"))?;
    }
    let path = |v: &Option<Spanned<String>>, key: &str| -> Result<Option<PathBuf>> {
        match v {
            Some(p) if p.get_ref().trim().is_empty() => {
                Err(ctx.err(Some(p.span()), key, ErrorKind::EmptyName))
            }
            Some(p) => Ok(Some(PathBuf::from(p.get_ref()))),
            None => Ok(None),
        }
    };
    let password_file = path(&m.password_file, "mqtt.password_file")?;
    if let (Some(p), None) = (&m.password_file, &m.username) {
        return Err(ctx.err(
            Some(p.span()),
            "mqtt.password_file",
            ErrorKind::Inconsistent(
                "a password_file needs a username (MQTT sends no password without one)".into(),
            ),
        ));
    }
    Ok(MqttConfig {
        host,
        port,
        vehicle: m.vehicle.get_ref().clone(),
        ca_file: path(&m.ca_file, "mqtt.ca_file")?,
        username: m.username.as_ref().map(|u| u.get_ref().clone()),
        password_file,
        rate_hz: ctx.int(
            &m.rate_hz,
            "mqtt.rate_hz",
            defaults::MQTT_RATE_HZ,
            (1, MAX_MQTT_RATE_HZ),
            " Hz",
        )? as u32,
        keep_alive: Duration::from_secs(ctx.int(
            &m.keep_alive_s,
            "mqtt.keep_alive_s",
            defaults::MQTT_KEEP_ALIVE_S,
            (1, 65_535),
            " s",
        )?),
        max_age: ctx.millis(
            &m.max_age_ms,
            "mqtt.max_age_ms",
            defaults::MQTT_MAX_AGE_MS,
            (1, 60_000),
        )?,
    })
}

/// `HOST:PORT` (`[V6]:PORT` for IPv6) → host and non-zero port.
fn broker(text: &str) -> std::result::Result<(String, u16), &'static str> {
    let (host, port) = text.rsplit_once(':').ok_or("no ':PORT'")?;
    let port: u16 = port
        .parse()
        .map_err(|_| "the port is not a number from 1 to 65535")?;
    if port == 0 {
        return Err("the port is not a number from 1 to 65535");
    }
    let host = match host.strip_prefix('[') {
        Some(v6) => v6
            .strip_suffix(']')
            .ok_or("an IPv6 host needs its closing ']'")?,
        None if host.contains(':') => return Err("an IPv6 host must be written in brackets"),
        None => host,
    };
    if host.is_empty() || host.chars().any(|c| c.is_whitespace() || c == '/') {
        return Err("the host is empty or has spaces or '/'");
    }
    Ok((host.to_string(), port))
}

fn api(ctx: &Ctx<'_>, raw: Option<&RawApi>) -> Result<ApiConfig> {
    let empty = RawApi::default();
    let raw = raw.unwrap_or(&empty);
    Ok(ApiConfig {
        listen: raw.listen.unwrap_or(defaults::API_LISTEN),
        max_clients: ctx.int(
            &raw.max_clients,
            "api.max_clients",
            defaults::MAX_CLIENTS,
            (1, 100_000),
            "",
        )? as usize,
        max_line_bytes: ctx.int(
            &raw.max_line_bytes,
            "api.max_line_bytes",
            defaults::MAX_LINE_BYTES,
            (256, 16 << 20),
            " bytes",
        )? as usize,
        subscriber_queue: ctx.int(
            &raw.subscriber_queue,
            "api.subscriber_queue",
            defaults::SUBSCRIBER_QUEUE,
            (1, 1_000_000),
            "",
        )? as usize,
        max_verify_scans: ctx.int(
            &raw.max_verify_scans,
            "api.max_verify_scans",
            defaults::MAX_VERIFY_SCANS,
            (1, 1_000_000),
            "",
        )? as usize,
        max_verify_timeout: ctx.millis(
            &raw.max_verify_timeout_ms,
            "api.max_verify_timeout_ms",
            defaults::MAX_VERIFY_TIMEOUT_MS,
            (1, MAX_TIMEOUT_MS),
        )?,
        idle_timeout: ctx.millis(
            &raw.idle_timeout_ms,
            "api.idle_timeout_ms",
            defaults::IDLE_TIMEOUT_MS,
            (100, MAX_TIMEOUT_MS),
        )?,
        token_file: match &raw.token_file {
            None => None,
            Some(v) if v.get_ref().trim().is_empty() => {
                return Err(ctx.err(Some(v.span()), "api.token_file", ErrorKind::EmptyPath));
            }
            Some(v) => Some(std::path::PathBuf::from(v.get_ref())),
        },
        socket: match &raw.socket {
            None => None,
            Some(v) => Some(socket_path(v.get_ref()).map_err(|reason| {
                ctx.err(
                    Some(v.span()),
                    "api.socket",
                    ErrorKind::BadSocketPath {
                        value: v.get_ref().clone(),
                        reason,
                    },
                )
            })?),
        },
        socket_group: socket_group(ctx, raw)?,
    })
}

/// `api.socket_group`, checked: only with `api.socket`, and a group name or a numeric GID.
fn socket_group(ctx: &Ctx<'_>, raw: &RawApi) -> Result<Option<SocketGroup>> {
    let Some(v) = &raw.socket_group else {
        return Ok(None);
    };
    if raw.socket.is_none() {
        return Err(ctx.err(
            Some(v.span()),
            "api.socket_group",
            ErrorKind::Inconsistent(
                "a socket_group needs a socket (api.socket) to give to the group".into(),
            ),
        ));
    }
    group(v.get_ref()).map(Some).map_err(|reason| {
        ctx.err(
            Some(v.span()),
            "api.socket_group",
            ErrorKind::BadGroup {
                value: v.get_ref().clone(),
                reason,
            },
        )
    })
}

/// A group name or numeric GID, or why it is neither. Names follow the portable rule that
/// `groupadd` and systemd share: letters, digits, `_`, `-` and `.`, not starting with a digit
/// or `-`, at most [`MAX_GROUP_NAME`](crate::MAX_GROUP_NAME) bytes.
fn group(v: &str) -> std::result::Result<SocketGroup, &'static str> {
    if v.is_empty() {
        return Err("it is empty");
    }
    if v.bytes().all(|b| b.is_ascii_digit()) {
        return match v.parse::<u32>() {
            // 2^32 - 1 is (gid_t) -1, which chown reads as "leave the group as it is".
            Ok(g) if g != u32::MAX => Ok(SocketGroup::Gid(g)),
            _ => Err("as a GID it is out of range (0 to 4294967294)"),
        };
    }
    if v.len() > crate::MAX_GROUP_NAME {
        return Err("a group name has at most 32 bytes");
    }
    if v.starts_with(|c: char| c.is_ascii_digit() || c == '-') {
        return Err("a group name does not start with a digit or '-'");
    }
    if !v
        .bytes()
        .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'_' | b'-' | b'.'))
    {
        return Err("a group name has only letters, digits, '_', '-' and '.'");
    }
    Ok(SocketGroup::Name(v.to_string()))
}

/// `api.socket` as a path, or why it cannot be one.
fn socket_path(v: &str) -> std::result::Result<std::path::PathBuf, String> {
    if !v.starts_with('/') {
        return Err("it must be absolute (e.g. \"/run/dockd/api.sock\")".into());
    }
    if v.ends_with('/') {
        return Err("it names a directory, not a file".into());
    }
    if v.len() > crate::MAX_SOCKET_PATH {
        return Err(format!(
            "it has {} bytes, more than the {} a Unix socket address holds",
            v.len(),
            crate::MAX_SOCKET_PATH
        ));
    }
    if v.contains('\0') {
        return Err("it contains a NUL byte".into());
    }
    Ok(std::path::PathBuf::from(v))
}

fn http(ctx: &Ctx<'_>, raw: &RawHttp) -> Result<HttpConfig> {
    Ok(HttpConfig {
        listen: raw.listen,
        max_clients: ctx.int(
            &raw.max_clients,
            "http.max_clients",
            defaults::HTTP_MAX_CLIENTS,
            (1, 10_000),
            "",
        )? as usize,
        max_header_bytes: ctx.int(
            &raw.max_header_bytes,
            "http.max_header_bytes",
            defaults::HTTP_MAX_HEADER_BYTES,
            (8192, 1 << 20),
            " bytes",
        )? as usize,
        request_timeout: ctx.millis(
            &raw.request_timeout_ms,
            "http.request_timeout_ms",
            defaults::HTTP_REQUEST_TIMEOUT_MS,
            (1, MAX_TIMEOUT_MS),
        )?,
        allowed_hosts: allowed_hosts(ctx, raw.allowed_hosts.as_deref().unwrap_or_default())?,
    })
}

/// Most `http.allowed_hosts` entries: a host has a few names; more is a mistake.
pub const MAX_ALLOWED_HOSTS: usize = 32;

/// `http.allowed_hosts`: each a host name or address as a `Host` header carries it (`name`,
/// `name:port`, `[v6]:port`): no spaces, `/`, `@` or wildcard; kept lowercase.
fn allowed_hosts(ctx: &Ctx<'_>, raw: &[Spanned<String>]) -> Result<Vec<String>> {
    if let Some(extra) = raw.get(MAX_ALLOWED_HOSTS) {
        return Err(ctx.err(
            Some(extra.span()),
            "http.allowed_hosts",
            ErrorKind::OutOfRange {
                value: raw.len().to_string(),
                expected: format!("at most {MAX_ALLOWED_HOSTS} host names"),
            },
        ));
    }
    raw.iter()
        .enumerate()
        .map(|(i, h)| {
            let v = h.get_ref().trim();
            let bad = v.is_empty()
                || v.len() > 255
                || !v
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || "-._:[]".contains(c));
            if bad {
                return Err(ctx.err(
                    Some(h.span()),
                    format!("http.allowed_hosts[{i}]"),
                    ErrorKind::Inconsistent(format!(
                        "{v:?} is not a host name: letters, digits, `-`, `.`, an optional \
                         `:port`, or an address (`[::1]:7080`)"
                    )),
                ));
            }
            Ok(v.to_ascii_lowercase())
        })
        .collect()
}

fn daemon(ctx: &Ctx<'_>, raw: Option<&RawDaemon>) -> Result<DaemonConfig> {
    let (fusion, reassembly) = match raw {
        Some(r) => (&r.fusion_window_ms, &r.reassembly_timeout_ms),
        None => (&None, &None),
    };
    Ok(DaemonConfig {
        fusion_window: ctx.millis(
            fusion,
            "daemon.fusion_window_ms",
            defaults::FUSION_WINDOW_MS,
            (0, 10_000),
        )?,
        reassembly_timeout: ctx.millis(
            reassembly,
            "daemon.reassembly_timeout_ms",
            defaults::REASSEMBLY_TIMEOUT_MS,
            (1, 10_000),
        )?,
    })
}

fn scanners(ctx: &Ctx<'_>, raw: &[Spanned<RawScanner>]) -> Result<Vec<ScannerConfig>> {
    ctx.count(
        raw,
        "scanner",
        None,
        "the file",
        ["[[scanner]] tables"; 2],
        1..=MAX_SCANNERS,
    )?;
    let mut names: HashMap<&str, usize> = HashMap::new();
    let mut listens: HashMap<SocketAddr, usize> = HashMap::new();
    let mut out = Vec::with_capacity(raw.len());
    for (i, s) in raw.iter().enumerate() {
        let key = format!("scanner[{i}]");
        let s = s.get_ref();
        let name = ctx.unique_name(&mut names, &s.name, &format!("{key}.name"), "scanner name")?;
        let listen = *s.listen.get_ref();
        // Port 0 lets the OS pick a fresh port per socket, so it may repeat.
        if listen.port() != 0
            && let Some(first) = listens.insert(listen, ctx.line(&s.listen.span()))
        {
            return Err(ctx.err(
                Some(s.listen.span()),
                format!("{key}.listen"),
                ErrorKind::Duplicate {
                    what: "listen address",
                    name: listen.to_string(),
                    first_line: first,
                },
            ));
        }
        let mount = Mount {
            pose: ctx.pose(&s.mount, &format!("{key}.mount"))?,
            upside_down: s.upside_down,
        };
        let cola2 = match &s.cola2 {
            Some(c) => Some(cola2(ctx, c, &format!("{key}.cola2"))?),
            None => None,
        };
        let source = match &s.source {
            Some(v) => Some(v.get_ref().parse::<SourceFilter>().map_err(|m| {
                ctx.err(
                    Some(v.span()),
                    format!("{key}.source"),
                    ErrorKind::Inconsistent(m),
                )
            })?),
            None => None,
        };
        let source_release = ctx.millis(
            &s.source_release_ms,
            &format!("{key}.source_release_ms"),
            defaults::SOURCE_RELEASE_MS,
            (100, 600_000),
        )?;
        if let Some(c) = &cola2 {
            reachable(ctx, &s.listen, c, &key)?;
        }
        out.push(ScannerConfig {
            name,
            listen,
            source,
            source_release,
            mount,
            cola2,
        });
    }
    Ok(out)
}

/// The scanner sends to `cola2.host` at `listen`'s port; a socket bound to one address never
/// receives datagrams sent to another, so a specific `listen` address must be `host`
/// (`0.0.0.0` receives on every address of this machine).
fn reachable(
    ctx: &Ctx<'_>,
    listen: &Spanned<SocketAddr>,
    c: &Cola2Config,
    key: &str,
) -> Result<()> {
    let addr = *listen.get_ref();
    if addr.ip().is_unspecified() || addr.ip() == IpAddr::V4(c.host) {
        return Ok(());
    }
    Err(ctx.err(
        Some(listen.span()),
        format!("{key}.listen"),
        ErrorKind::Inconsistent(format!(
            "the scanner is told ({key}.cola2.host) to send to {}:{}, but dockd listens on {addr}, \
             which never receives datagrams sent to {}; set listen = \"{}:{}\" (or \
             \"0.0.0.0:{}\"), or make cola2.host this listen address",
            c.host,
            addr.port(),
            c.host,
            c.host,
            addr.port(),
            addr.port()
        )),
    ))
}

fn cola2(ctx: &Ctx<'_>, raw: &Spanned<RawCola2>, key: &str) -> Result<Cola2Config> {
    let c = raw.get_ref();
    if c.host == Ipv4Addr::UNSPECIFIED {
        return Err(ctx.err(
            Some(raw.span()),
            format!("{key}.host"),
            ErrorKind::Inconsistent(
                "host 0.0.0.0 is not an address the scanner can send to; give this host's \
                 address as the scanner reaches it"
                    .into(),
            ),
        ));
    }
    if c.address.port() == 0 {
        return Err(ctx.err(
            Some(raw.span()),
            format!("{key}.address"),
            ErrorKind::Inconsistent(format!(
                "address {} has port 0, which cannot be connected to; SICK scanners serve \
                 CoLa2 on port 2122",
                c.address
            )),
        ));
    }
    if IpAddr::V4(c.host).is_loopback() != c.address.ip().is_loopback() {
        return Err(ctx.err(
            Some(raw.span()),
            format!("{key}.host"),
            ErrorKind::Inconsistent(format!(
                "host {} and scanner address {} are not on the same kind of network (one is \
                 loopback, the other is not), so the data output could never arrive",
                c.host, c.address
            )),
        ));
    }
    let channel = ctx.int(
        &c.channel,
        &format!("{key}.channel"),
        defaults::CHANNEL,
        (0, 3),
        "",
    )? as u8;
    let every_nth = ctx.int(
        &c.every_nth,
        &format!("{key}.every_nth"),
        defaults::EVERY_NTH,
        (1, u64::from(u16::MAX)),
        "",
    )? as u16;
    let angle_range = match (&c.start_angle_deg, &c.end_angle_deg) {
        (None, None) => None,
        (Some(s), Some(e)) => {
            let start = ctx.finite(s, &format!("{key}.start_angle_deg"))?;
            let end = ctx.finite(e, &format!("{key}.end_angle_deg"))?;
            for (v, span, k) in [(start, s.span(), "start"), (end, e.span(), "end")] {
                if !(-180.0..=180.0).contains(&v) {
                    return Err(ctx.err(
                        Some(span),
                        format!("{key}.{k}_angle_deg"),
                        ErrorKind::OutOfRange {
                            value: v.to_string(),
                            expected: "-180 to 180 deg (scanner frame, 0 = front)".into(),
                        },
                    ));
                }
            }
            if start >= end {
                return Err(ctx.err(
                    Some(e.span()),
                    format!("{key}.end_angle_deg"),
                    ErrorKind::Inconsistent(format!(
                        "end_angle_deg ({end}) must be greater than start_angle_deg ({start})"
                    )),
                ));
            }
            Some((start.to_radians(), end.to_radians()))
        }
        (Some(_), None) | (None, Some(_)) => {
            return Err(ctx.err(
                Some(raw.span()),
                key,
                ErrorKind::Inconsistent(
                    "give both start_angle_deg and end_angle_deg, or neither (whole field of view)"
                        .into(),
                ),
            ));
        }
    };
    let ms = |v: &Option<Spanned<u64>>, k: &str, default| {
        ctx.millis(v, &format!("{key}.{k}"), default, (1, MAX_TIMEOUT_MS))
    };
    let backoff_initial = ms(
        &c.backoff_initial_ms,
        "backoff_initial_ms",
        defaults::BACKOFF_INITIAL_MS,
    )?;
    let backoff_max = ms(
        &c.backoff_max_ms,
        "backoff_max_ms",
        defaults::BACKOFF_MAX_MS,
    )?;
    if backoff_initial > backoff_max {
        return Err(ctx.err(
            c.backoff_max_ms
                .as_ref()
                .map(Spanned::span)
                .or(Some(raw.span())),
            format!("{key}.backoff_max_ms"),
            ErrorKind::Inconsistent(format!(
                "backoff_max_ms ({} ms) is less than backoff_initial_ms ({} ms)",
                backoff_max.as_millis(),
                backoff_initial.as_millis()
            )),
        ));
    }
    Ok(Cola2Config {
        address: c.address,
        host: c.host,
        channel,
        every_nth,
        angle_range,
        silence_timeout: ms(
            &c.silence_timeout_ms,
            "silence_timeout_ms",
            defaults::SILENCE_TIMEOUT_MS,
        )?,
        request_timeout: ms(
            &c.request_timeout_ms,
            "request_timeout_ms",
            defaults::REQUEST_TIMEOUT_MS,
        )?,
        backoff_initial,
        backoff_max,
    })
}

fn stations(
    ctx: &Ctx<'_>,
    codes: Option<&Spanned<RawCodes>>,
    raw: &[Spanned<RawStation>],
    params: &DetectorParams,
) -> Result<StationSet> {
    let Some(codes) = codes else {
        return Err(ctx.err(
            None,
            "codes.bits",
            ErrorKind::Missing("the [codes] table with `bits` (bits per face code, e.g. 3)"),
        ));
    };
    let bits_v = &codes.get_ref().bits;
    let bits = ctx.int(
        &Some(bits_v.clone()),
        "codes.bits",
        0,
        (1, u64::from(MAX_BITS)),
        "",
    )? as u32;
    ctx.count(
        raw,
        "station",
        None,
        "the file",
        ["[[station]] tables"; 2],
        1..=MAX_STATIONS,
    )?;
    let mut names: HashMap<&str, usize> = HashMap::new();
    let mut out = Vec::with_capacity(raw.len());
    for (i, s) in raw.iter().enumerate() {
        let key = format!("station[{i}]");
        let span = s.span();
        let s = s.get_ref();
        let name = ctx.unique_name(&mut names, &s.name, &format!("{key}.name"), "station name")?;
        let dock = ctx.pose(&s.dock, &format!("{key}.dock"))?;
        let filter_window = ctx.int(
            &s.filter_window,
            &format!("{key}.filter_window"),
            DEFAULT_FILTER_WINDOW as u64,
            (1, MAX_FILTER_WINDOW as u64),
            " detections",
        )? as usize;
        let markers = markers(ctx, &s.marker, &key, span, bits)?;
        out.push(StationModel {
            name,
            dock,
            filter_window,
            markers,
        });
    }
    // The detector's own checks have the last word (they also compare markers across
    // stations); what they refuse is placed by the names it reports.
    if let Err(e) = dock_detect::validate::validate_stations(
        bits,
        &out,
        params.angle_tol_deg,
        params.length_tol_m,
    ) {
        let (key, span) = Places(raw)
            .of(&e)
            .map_or((String::from("station"), None), |(k, s)| (k, Some(s)));
        return Err(ctx.err(span, key, ErrorKind::Detector(e)));
    }
    Ok(StationSet {
        bits,
        stations: out,
    })
}

fn markers(
    ctx: &Ctx<'_>,
    raw: &[Spanned<RawMarker>],
    station_key: &str,
    station_span: Range<usize>,
    bits: u32,
) -> Result<Vec<MarkerModel>> {
    ctx.count(
        raw,
        &format!("{station_key}.marker"),
        Some(station_span),
        "a station",
        ["[[station.marker]] tables", "markers"],
        1..=MAX_MARKERS_PER_STATION,
    )?;
    let mut names: HashMap<&str, usize> = HashMap::new();
    let mut out: Vec<MarkerModel> = Vec::with_capacity(raw.len());
    for (i, m) in raw.iter().enumerate() {
        let key = format!("{station_key}.marker[{i}]");
        let span = m.span();
        let m = m.get_ref();
        let name = ctx.unique_name(&mut names, &m.name, &format!("{key}.name"), "marker name")?;
        let centre = ctx.point(&m.centre, &format!("{key}.centre"))?;
        let faces = faces(ctx, &m.faces, &format!("{key}.faces"), bits)?;
        let marker = MarkerModel {
            name,
            centre,
            faces,
        };
        for earlier in &out {
            if let Some(mirrored) = same_arrangement(earlier, &marker, bits, AMBIGUITY_TOLERANCE_M)
            {
                return Err(ctx.err(
                    Some(span),
                    key,
                    ErrorKind::AmbiguousMarkers {
                        a: earlier.name.clone(),
                        b: marker.name.clone(),
                        how: if mirrored { " (mirrored)" } else { "" },
                    },
                ));
            }
        }
        out.push(marker);
    }
    Ok(out)
}

fn faces(
    ctx: &Ctx<'_>,
    raw: &Spanned<Vec<Spanned<crate::raw::RawFace>>>,
    key: &str,
    bits: u32,
) -> Result<Vec<FaceModel>> {
    let list = raw.get_ref();
    ctx.count(
        list,
        key,
        Some(raw.span()),
        "a marker",
        ["faces (meeting at corners)", "faces"],
        2..=MAX_FACES_PER_MARKER,
    )?;
    let max_code = (1u64 << bits) - 1;
    let mut out: Vec<FaceModel> = Vec::with_capacity(list.len());
    for (i, f) in list.iter().enumerate() {
        let fkey = format!("{key}[{i}]");
        let span = f.span();
        let f = f.get_ref();
        let code = *f.code.get_ref();
        if code > max_code {
            return Err(ctx.err(
                Some(f.code.span()),
                format!("{fkey}.code"),
                ErrorKind::CodeTooWide {
                    code,
                    bits,
                    max: max_code,
                },
            ));
        }
        if code == 0 {
            return Err(ctx.err(
                Some(f.code.span()),
                format!("{fkey}.code"),
                ErrorKind::CodeZero,
            ));
        }
        let face = FaceModel {
            code: code as u32,
            from: ctx.point(&f.from, &format!("{fkey}.from"))?,
            to: ctx.point(&f.to, &format!("{fkey}.to"))?,
        };
        let length = face.length();
        if length < MIN_FACE_LENGTH_M {
            return Err(ctx.err(
                Some(span),
                fkey,
                ErrorKind::FaceTooShort {
                    length,
                    min: MIN_FACE_LENGTH_M,
                },
            ));
        }
        if i > 0 {
            corner(ctx, &out, &face, i, span, &fkey)?;
        }
        out.push(face);
    }
    Ok(out)
}

/// Checks that face `i` meets an earlier face at a corner with a real turn.
fn corner(
    ctx: &Ctx<'_>,
    earlier: &[FaceModel],
    face: &FaceModel,
    i: usize,
    span: Range<usize>,
    key: &str,
) -> Result<()> {
    let ends = |f: &FaceModel| [(f.from, f.to), (f.to, f.from)];
    let mut met = false;
    for (j, other) in earlier.iter().enumerate() {
        for (corner_a, far_a) in ends(other) {
            for (corner_b, far_b) in ends(face) {
                if (corner_a - corner_b).norm() > CORNER_TOLERANCE_M {
                    continue;
                }
                met = true;
                let u = far_a - corner_a;
                let v = far_b - corner_b;
                let cos = (u.dot(&v) / (u.norm() * v.norm())).clamp(-1.0, 1.0);
                let angle_deg = cos.acos().to_degrees();
                let (min_deg, max_deg) = (MIN_CORNER_TURN_DEG, 180.0 - MIN_CORNER_TURN_DEG);
                if !(min_deg..=max_deg).contains(&angle_deg) {
                    return Err(ctx.err(
                        Some(span),
                        key,
                        ErrorKind::BadCorner {
                            a: j,
                            b: i,
                            angle_deg,
                            min_deg,
                            max_deg,
                        },
                    ));
                }
            }
        }
    }
    if met {
        Ok(())
    } else {
        Err(ctx.err(
            Some(span),
            key,
            ErrorKind::NoCorner {
                face: i,
                x0: face.from.x,
                y0: face.from.y,
                x1: face.to.x,
                y1: face.to.y,
                tolerance: CORNER_TOLERANCE_M,
            },
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_misspelt_key_gets_a_suggestion_and_a_far_one_does_not() {
        let m = "unknown field `lenght_tol_m`, expected one of `min_range_m`, `length_tol_m`";
        assert!(
            explain(m).ends_with("; did you mean `length_tol_m`?"),
            "{}",
            explain(m)
        );
        let m = "unknown field `colour`, expected one of `code`, `from`, `to`";
        assert!(!explain(m).contains("did you mean"));
        let m = "unknown field `yaw`, expected one of `x`, `y`, `yaw_deg`";
        assert!(
            explain(m).ends_with("did you mean `yaw_deg`?"),
            "{}",
            explain(m)
        );
        assert_eq!(edit_distance("kitten", "sitting"), 3);
        assert_eq!(edit_distance("", "abc"), 3);
    }

    #[test]
    fn rust_type_names_become_toml_words() {
        assert_eq!(
            explain("invalid type: string \"five\", expected u64"),
            "invalid type: string \"five\", expected a whole number, 0 or more"
        );
    }
}
