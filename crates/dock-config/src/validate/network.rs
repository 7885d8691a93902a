//! The daemon's own tables: `[api]`, `[http]`, `[daemon]`, `[mqtt]` and the scanners with their CoLa2.

use std::collections::HashMap;
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::path::PathBuf;
use std::time::Duration;

use dock_detect::Mount;
use toml::Spanned;

use crate::error::ErrorKind;
use crate::raw::{RawApi, RawCola2, RawDaemon, RawHttp, RawMqtt, RawScanner, RawStation};
use crate::{
    ApiConfig, Cola2Config, DaemonConfig, HttpConfig, MAX_MQTT_RATE_HZ, MAX_SCANNERS, MqttConfig,
    ScannerConfig, SocketGroup, SourceFilter, defaults, is_topic_segment,
};

use super::ctx::*;

/// `[mqtt]`: the broker address, the vehicle name and, since they become topic segments, every
/// station name checked; credentials and TLS files are only named here (dockd reads them at
/// start, so that a missing file is reported in `status` like a broker that refuses).
pub(super) fn mqtt(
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
pub(super) fn broker(text: &str) -> std::result::Result<(String, u16), &'static str> {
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

pub(super) fn api(ctx: &Ctx<'_>, raw: Option<&RawApi>) -> Result<ApiConfig> {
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
pub(super) fn socket_group(ctx: &Ctx<'_>, raw: &RawApi) -> Result<Option<SocketGroup>> {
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
pub(super) fn group(v: &str) -> std::result::Result<SocketGroup, &'static str> {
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
pub(super) fn socket_path(v: &str) -> std::result::Result<std::path::PathBuf, String> {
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

pub(super) fn http(ctx: &Ctx<'_>, raw: &RawHttp) -> Result<HttpConfig> {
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

pub(super) fn daemon(ctx: &Ctx<'_>, raw: Option<&RawDaemon>) -> Result<DaemonConfig> {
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

pub(super) fn scanners(ctx: &Ctx<'_>, raw: &[Spanned<RawScanner>]) -> Result<Vec<ScannerConfig>> {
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
pub(super) fn reachable(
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

pub(super) fn cola2(ctx: &Ctx<'_>, raw: &Spanned<RawCola2>, key: &str) -> Result<Cola2Config> {
    let c = raw.get_ref();
    cola2_addresses(ctx, raw, key)?;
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
    let angle_range = cola2_angle_range(ctx, raw, key)?;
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

/// `scanner.cola2`'s two addresses: this host's as the scanner reaches it, and the scanner's.
fn cola2_addresses(ctx: &Ctx<'_>, raw: &Spanned<RawCola2>, key: &str) -> Result<()> {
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
    Ok(())
}

/// `scanner.cola2`'s optional angle range (radians, scanner frame): both ends or neither.
fn cola2_angle_range(
    ctx: &Ctx<'_>,
    raw: &Spanned<RawCola2>,
    key: &str,
) -> Result<Option<(f64, f64)>> {
    let c = raw.get_ref();
    Ok(match (&c.start_angle_deg, &c.end_angle_deg) {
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
    })
}
