//! How `dockctl` prints what the daemon answers: a scanner of `status`, a station of
//! `stations` (and `watch`), a `scan` picture.

use dock_api::ScanPicture;
use dock_api::method::stations::StationEntry;
use dock_api::method::status::Status;

use crate::out::Out;

/// A station result older than this is marked stale in the text output: the scanner delivers a
/// scan every 30 ms, so half a second is more than fifteen scans without the station (Nav2's
/// docking server refuses detections older than a second).
pub const STALE_MS: u64 = 500;

/// The HTTP server's and the MQTT bridge's lines of `status` (each only when configured).
pub(super) fn print_bridges(out: &mut Out, s: &Status) -> anyhow::Result<()> {
    match &s.http {
        Some(h) => out.line(&format!(
            "http {}  {} client(s)  {} live page(s)  {} requests  {} errors  {} refused  {} stalled",
            h.listen, h.clients, h.live_clients, h.requests, h.errors, h.refused, h.stalled
        ))?,
        None => out.line("http off (no [http] table)")?,
    }
    let Some(m) = &s.mqtt else {
        out.line("mqtt off (no [mqtt] table)")?;
        return Ok(());
    };
    out.line(&format!(
        "mqtt {}  vehicle {}  {}  published {}  dropped {}  reconnects {}",
        m.broker,
        m.vehicle,
        if m.connected {
            "connected"
        } else {
            "NOT CONNECTED"
        },
        m.published,
        m.dropped,
        m.reconnects
    ))?;
    if let Some(e) = &m.last_error {
        let when = m.last_error_age_ms.map_or(String::new(), |ms| {
            format!(" {:.1} s ago", ms as f64 / 1000.0)
        });
        let past = if m.connected {
            ", before the current connection"
        } else {
            ""
        };
        out.line(&format!("  last mqtt error{when}{past}: {e}"))?;
    }
    Ok(())
}

pub(super) fn print_scanner(
    out: &mut Out,
    sc: &dock_api::method::status::ScannerStatus,
) -> anyhow::Result<()> {
    let age = sc.last_scan_age_ms.map_or("no scan yet".to_string(), |ms| {
        format!("last scan {ms} ms ago")
    });
    out.line(&format!(
        "scanner {}  udp {}  {}  {:.1} Hz  {}",
        sc.name, sc.listen, sc.state, sc.scan_rate_hz, age
    ))?;
    out.line(&format!(
        "  datagrams {}  scans {}  incomplete {}  malformed {}  rejected {}  rejected_source {}  replayed {}  evicted {}  duplicates {}  dropped {}  pipeline_errors {}  detections {}",
        sc.datagrams,
        sc.scans,
        sc.incomplete,
        sc.malformed,
        sc.rejected,
        sc.rejected_source,
        sc.replayed,
        sc.evicted,
        sc.duplicates,
        sc.dropped,
        sc.pipeline_errors,
        sc.detections
    ))?;
    match &sc.source {
        Some(l) => out.line(&format!(
            "  source {}  serial {}  locked {:.1} s  last datagram {} ms ago",
            l.addr,
            l.serial,
            l.locked_ms as f64 / 1000.0,
            l.last_seen_ms
        ))?,
        None => out.line("  source not locked (no scan yet, or the last sender fell silent)")?,
    }
    if let Some(line) = crate::health::scanner_line(sc) {
        out.line(&line)?;
    }
    if let Some(l) = &sc.latency_us {
        out.line(&format!(
            "  latency datagram -> notification  p50 {} us  p99 {} us  max {} us",
            l.p50, l.p99, l.max
        ))?;
    }
    if let Some(c) = &sc.cola2 {
        let mut line = format!(
            "  cola2 {}  {} for {:.1} s  attempts {}  rearms {}",
            c.address,
            c.state,
            c.since_ms as f64 / 1000.0,
            c.attempts,
            c.rearms
        );
        if let Some(d) = &c.device {
            line += &format!(
                "  device {} serial {} firmware {}",
                d.type_code.as_deref().unwrap_or("?"),
                d.serial.as_deref().unwrap_or("?"),
                d.firmware.as_deref().unwrap_or("?")
            );
        }
        out.line(&line)?;
        if let Some(e) = &c.last_error {
            out.line(&format!("  last cola2 error: {e}"))?;
        }
    }
    Ok(())
}

pub(super) fn print_station(out: &mut Out, s: &StationEntry) -> anyhow::Result<()> {
    let stale = if s.age_ms > STALE_MS {
        "  STALE (not seen for over 0.5 s)"
    } else {
        ""
    };
    let held = if s.held {
        "  HELD (a jump from the mean, waiting for confirmation)"
    } else {
        ""
    };
    out.line(&format!(
        "{}  markers {}  scanners {}  age {} ms{stale}{held}",
        s.station,
        s.markers.join(","),
        s.scanners.join(","),
        s.age_ms
    ))?;
    for (label, p) in [
        ("pose", &s.pose),
        ("dock", &s.dock),
        ("dock_filtered", &s.dock_filtered),
    ] {
        out.line(&format!(
            "  {label:<14} x {:>8.4} m  y {:>8.4} m  yaw {:>8.3} deg",
            p.x,
            p.y,
            p.yaw.to_degrees()
        ))?;
    }
    out.line(&format!(
        "  {:<14} dx {:>7.4} m  dy {:>7.4} m  dyaw {:>7.3} deg   rms {:.2} mm, {} points",
        "correction",
        s.correction.dx,
        s.correction.dy,
        s.correction.dyaw.to_degrees(),
        s.rms * 1000.0,
        s.points
    ))
}

pub(super) fn print_picture(out: &mut Out, p: &ScanPicture) -> anyhow::Result<()> {
    let d = &p.detect;
    out.line(&format!(
        "scanner {}  scan {}  {}  age {} ms",
        d.scanner,
        d.scan_number,
        d.timestamp,
        p.age_ms.unwrap_or(0)
    ))?;
    let c = &p.counts;
    out.line(&format!(
        "  {} beams: {} points ({} dropped for status, {} for range), {} straight segments",
        p.beams,
        p.points.len(),
        c.beams_status,
        c.beams_range,
        p.straight_segments.len()
    ))?;
    out.line(&match &p.threshold {
        Some(t) => format!(
            "  threshold {} ({}, {}{})",
            t.value.map_or("-".to_string(), |v| format!("{v:.1}")),
            t.kind,
            t.statistic,
            t.separability
                .map_or(String::new(), |s| format!(", separability {s:.3}"))
        ),
        None => "  no segment of a model face's length (no threshold)".to_string(),
    })?;
    out.line(&format!(
        "  dropped faces: {} length, {} undecodable, {} unknown code, {} low margin, {} low contrast, {} over limit, {} unpaired",
        c.length_mismatch,
        c.undecodable,
        c.unknown_code,
        c.low_margin,
        c.low_contrast,
        c.over_limit,
        c.unpaired
    ))?;
    for f in &p.coded_faces {
        let at = f.assignment.as_ref().map_or("unpaired".to_string(), |a| {
            format!("{}/{} face {}", a.station, a.marker, a.face)
        });
        out.line(&format!(
            "  face {} = {}  from ({:.3}, {:.3}) to ({:.3}, {:.3})  {} points  margin {:.1}  {at}",
            f.bits, f.code, f.from[0], f.from[1], f.to[0], f.to[1], f.points, f.margin
        ))?;
    }
    for m in &d.markers {
        out.line(&format!(
            "  marker {}/{}  x {:>8.4} m  y {:>8.4} m  yaw {:>8.3} deg",
            m.station,
            m.marker,
            m.x,
            m.y,
            m.yaw.to_degrees()
        ))?;
    }
    for s in &d.stations {
        out.line(&format!(
            "  station {}  pose x {:.4} y {:.4} yaw {:.3} deg  correction dx {:.4} dy {:.4} dyaw {:.3} deg",
            s.station,
            s.pose.x,
            s.pose.y,
            s.pose.yaw.to_degrees(),
            s.correction.dx,
            s.correction.dy,
            s.correction.dyaw.to_degrees()
        ))?;
    }
    Ok(())
}
