//! `dockctl inspect CAPTURE.pcap [--beams]`: decode a capture of a scanner's data output.
//!
//! Output (JSON Lines on stdout), one object per reassembled scan, in completion order:
//! `source` ("ip:port" of the sender), `dst_port`, `identification`, `datagrams` (distinct
//! datagrams that made the scan), `length` (instance bytes), `capture_time` (seconds since the
//! Unix epoch of the scan's first datagram), the data-output header fields (`version`,
//! `serial_number`, `system_plug_serial`, `channel`, `sequence`, `scan_number`, `date_days`,
//! `time_ms`), `blocks` (offset/size of each present block), `derived` (or null),
//! `system_state` (or null), `beams` (count), `valid` and `reflector` (beams with those status
//! bits) and, with `--beams`, the arrays `distance_mm` (raw distance × multiplication factor),
//! `reflectivity` and `status`. A scan whose instance does not parse is reported on stderr and
//! counted as `invalid`.
//!
//! A capture that holds no scan is said in at most three lines (the ports its datagrams went
//! to, the summary, the first problem met), exit status 1 ("nothing to show"), instead of a
//! warning per datagram.
//!
//! On stderr: warnings naming what was wrong (capped), then one summary line
//! `summary: datagrams=… scans=… incomplete=… malformed=… rejected=… duplicates=… evicted=… invalid=…
//! skipped=…`. Datagrams are reassembled per (sender, destination port); incomplete scans expire
//! by capture time with the reassembler's default timeout, and at the end of the file.

use std::fmt;
use std::io::{BufWriter, Read, Write};
use std::ops::ControlFlow;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use capture::{CaptureError, CaptureReader};
use serde_json::{Value, json};
use sick_proto::reassembly::{CompletedScan, Limits};
use sick_proto::{BlockKind, Instance};

use crate::scans::{Counts, Key, NoScans, Ports, Warnings, for_each_scan};

/// Arguments of `dockctl inspect`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The capture file (pcap or pcapng).
    pub capture: PathBuf,
    /// Also print the per-beam arrays `distance_mm`, `reflectivity`, `status`.
    #[arg(long)]
    pub beams: bool,
}

/// What the capture held, as counted while decoding it.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct Summary {
    /// Where the capture's datagrams went.
    pub ports: Ports,
    /// Scans reassembled and parsed.
    pub scans: u64,
    /// What reading and reassembly counted.
    pub read: Counts,
}

impl fmt::Display for Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (c, s) = (&self.read, &self.read.skipped);
        write!(
            f,
            "summary: datagrams={} scans={} incomplete={} malformed={} rejected={} duplicates={} \
             evicted={} invalid={} skipped={} (not_ipv4={} not_udp={} ip_fragments={} truncated={} \
             unsupported_link={})",
            c.datagrams,
            self.scans,
            c.incomplete,
            c.malformed,
            c.rejected,
            c.duplicates,
            c.evicted,
            c.invalid,
            s.total(),
            s.not_ipv4,
            s.not_udp,
            s.ip_fragments,
            s.truncated,
            s.unsupported_link
        )
    }
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let path = args.capture.display().to_string();
    let reader = CaptureReader::open(&args.capture).with_context(|| format!("inspect {path}"))?;
    let mut out = BufWriter::new(std::io::stdout().lock());
    let mut err = std::io::stderr().lock();
    let mut warnings = Warnings::held(&mut err);
    let (summary, read_error) = inspect(reader, args.beams, &mut out, &mut warnings)?;
    match out.flush() {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => return Err(e.into()),
        _ => {}
    }
    if summary.scans == 0 {
        let none = NoScans {
            what: format!("inspect {path}"),
            ports: &summary.ports,
            expected: None,
        };
        let mut lines = Vec::new();
        let code = none.report(&warnings, &summary, &mut lines)?;
        err.write_all(&lines)?;
        crate::scans::read_outcome(read_error, "inspect", &path, &mut err)?;
        return Ok(code);
    }
    warnings.release()?;
    writeln!(err, "{summary}")?;
    crate::scans::read_outcome(read_error, "inspect", &path, &mut err)?;
    Ok(ExitCode::SUCCESS)
}

/// Decodes every datagram of `reader`, writing scan lines to `out` and warnings to `warn`.
/// Returns the counts and the error that ended reading early, if any.
pub fn inspect<R: Read, W: Write>(
    reader: CaptureReader<R>,
    beams: bool,
    out: &mut impl Write,
    warnings: &mut Warnings<'_, W>,
) -> anyhow::Result<(Summary, Option<CaptureError>)> {
    let mut scans = 0u64;
    let mut ports = Ports::default();
    let mut out_open = true;
    let (c, read_error) = for_each_scan(
        reader,
        Limits::default(),
        warnings,
        |d, _| {
            ports.add(d.dst.port());
            Ok(Some(()))
        },
        |(), scan, inst, _, warn| {
            warn.release()?;
            scans += 1;
            if out_open {
                let line = scan_json(scan, inst, beams);
                if let Err(e) = writeln!(out, "{line}") {
                    if e.kind() != std::io::ErrorKind::BrokenPipe {
                        return Err(e.into());
                    }
                    // The reader went away (e.g. `| head`); keep counting for the summary.
                    out_open = false;
                }
            }
            Ok(ControlFlow::Continue(()))
        },
    )?;
    let summary = Summary {
        ports,
        scans,
        read: c,
    };
    Ok((summary, read_error))
}

/// The JSON line of one scan.
fn scan_json(scan: &CompletedScan<Key>, inst: &Instance<'_>, with_beams: bool) -> Value {
    let h = inst.header();
    let mut blocks = serde_json::Map::new();
    for kind in BlockKind::ALL {
        let b = h.blocks.get(kind);
        if b.is_present() {
            blocks.insert(
                block_key(kind).into(),
                json!({"offset": b.offset, "size": b.size}),
            );
        }
    }
    let derived = inst.derived();
    let factor = derived.map_or(1, |d| u32::from(d.multiplication_factor));
    let m = inst.measurement();
    let count = |f: fn(sick_proto::BeamStatus) -> bool| {
        m.map_or(0, |m| m.iter().filter(|b| f(b.status)).count())
    };
    let mut v = json!({
        "source": scan.source.0.to_string(),
        "dst_port": scan.source.1,
        "identification": scan.identification,
        "datagrams": scan.datagrams,
        "length": scan.bytes.len(),
        "capture_time": scan.first_seen.as_secs_f64(),
        "version": format!("{}{}.{}.{}", char::from(h.version_indicator), h.version_major,
            h.version_minor, h.version_release),
        "serial_number": h.serial_number,
        "system_plug_serial": h.system_plug_serial,
        "channel": h.channel,
        "sequence": h.sequence,
        "scan_number": h.scan_number,
        "date_days": h.date_days,
        "time_ms": h.time_ms,
        "blocks": blocks,
        "derived": derived.map(|d| json!({
            "multiplication_factor": d.multiplication_factor,
            "num_beams": d.num_beams,
            "scan_time_ms": d.scan_time_ms,
            "start_angle": d.start_angle,
            "start_angle_deg": f64::from(d.start_angle) / sick_proto::angle::UNITS_PER_DEGREE,
            "angular_resolution": d.angular_resolution,
            "angular_resolution_deg": f64::from(d.angular_resolution) / sick_proto::angle::UNITS_PER_DEGREE,
            "interbeam_period_us": d.interbeam_period_us,
        })),
        "system_state": inst.system_state().map(|g| json!({
            "state_flags": g.state_flags,
            "run_mode_active": g.run_mode_active(),
            "contamination_warning": g.contamination_warning(),
            "contamination_error": g.contamination_error(),
            "monitoring_cases": g.monitoring_cases,
            "application_error": g.application_error(),
            "device_error": g.device_error(),
        })),
        "beams": m.map_or(0, |m| m.len()),
        "valid": count(|s| s.valid()),
        "reflector": count(|s| s.reflector()),
    });
    if with_beams && let (Some(m), Some(obj)) = (m, v.as_object_mut()) {
        let distance: Vec<u32> = m.iter().map(|b| u32::from(b.distance) * factor).collect();
        let refl: Vec<u8> = m.iter().map(|b| b.reflectivity).collect();
        let status: Vec<u8> = m.iter().map(|b| b.status.0).collect();
        obj.insert("distance_mm".into(), json!(distance));
        obj.insert("reflectivity".into(), json!(refl));
        obj.insert("status".into(), json!(status));
    }
    v
}

fn block_key(kind: BlockKind) -> &'static str {
    match kind {
        BlockKind::GeneralSystemState => "general_system_state",
        BlockKind::DerivedValues => "derived_values",
        BlockKind::MeasurementData => "measurement_data",
        BlockKind::IntrusionData => "intrusion_data",
        BlockKind::ApplicationData => "application_data",
        BlockKind::LocalIo => "local_io",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fixture(name: &str) -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../../fixtures")
            .join(name)
    }

    fn run_on(name: &str, beams: bool) -> (Summary, Vec<Value>, String) {
        let reader = CaptureReader::open(fixture(name)).unwrap();
        let (mut out, mut err) = (Vec::new(), Vec::new());
        let (s, e) = inspect(reader, beams, &mut out, &mut Warnings::new(&mut err)).unwrap();
        assert!(e.is_none());
        let lines = String::from_utf8(out).unwrap();
        let lines = lines
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        (s, lines, String::from_utf8(err).unwrap())
    }

    #[test]
    fn nanoscan3_fixture_prints_three_scans_with_header_and_counts() {
        let (s, lines, _) = run_on("nanoscan3-layout.pcap", false);
        assert_eq!(
            (
                s.read.datagrams,
                s.scans,
                s.read.incomplete,
                s.read.malformed
            ),
            (15, 3, 0, 0)
        );
        assert_eq!(lines.len(), 3);
        let l = &lines[0];
        assert_eq!(l["source"], "192.168.1.10:50000");
        assert_eq!(l["dst_port"], 6060);
        assert_eq!(l["datagrams"], 5);
        assert_eq!(l["length"], 6812);
        assert_eq!(l["beams"], 1651);
        assert_eq!(l["derived"]["start_angle_deg"], -47.5);
        assert_eq!(l["blocks"]["measurement_data"]["offset"], 124);
        assert_eq!(l["valid"], 1651);
        assert!(l["reflector"].as_u64().unwrap() > 0);
        assert!(l.get("distance_mm").is_none());
    }

    #[test]
    fn beams_flag_adds_the_per_beam_arrays() {
        let (_, lines, _) = run_on("microscan3-2751.pcap", true);
        assert_eq!(lines.len(), 2);
        assert_eq!(lines[0]["distance_mm"].as_array().unwrap().len(), 2751);
        assert_eq!(lines[0]["status"][0], 1);
    }

    #[test]
    fn faults_fixture_counts_match_the_readme() {
        let (s, lines, err) = run_on("faults.pcap", false);
        assert_eq!(
            (
                s.read.datagrams,
                s.scans,
                s.read.incomplete,
                s.read.malformed,
                s.read.rejected,
                s.read.duplicates,
                s.read.invalid
            ),
            (46, 5, 2, 5, 4, 2, 0)
        );
        assert_eq!(s.read.skipped.not_ipv4, 1);
        assert_eq!(lines.len(), 5);
        assert!(
            err.contains("bad datagram marker: expected 4D 53 33 20 (\"MS3 \"), found 4D 53 34 20"),
            "{err}"
        );
        assert!(err.contains("overlaps"), "{err}");
        assert!(err.contains("scan 101 incomplete"), "{err}");
    }

    #[test]
    fn a_cut_off_capture_names_the_channel_of_its_last_scan_readably() {
        let bytes = std::fs::read(fixture("nanoscan3-layout.pcap")).unwrap();
        let reader = CaptureReader::new(std::io::Cursor::new(bytes[..3000].to_vec())).unwrap();
        let (mut out, mut err) = (Vec::new(), Vec::new());
        let (s, e) = inspect(reader, false, &mut out, &mut Warnings::new(&mut err)).unwrap();
        assert!(
            matches!(e, Some(CaptureError::Truncated { records: 1 })),
            "{e:?}"
        );
        assert_eq!((s.read.datagrams, s.scans, s.read.incomplete), (1, 0, 1));
        let err = String::from_utf8(err).unwrap();
        assert_eq!(
            err,
            "warning: 192.168.1.10:50000 to port 6060: scan 1000 incomplete at end of capture: \
             1436 of 6812 bytes in 1 datagrams\n"
        );
    }

    #[test]
    fn not_a_capture_is_a_clear_error() {
        let path = fixture("README.md");
        let err = run(Args {
            capture: path,
            beams: false,
        })
        .unwrap_err();
        let msg = format!("{err:#}");
        assert!(
            msg.contains("not a pcap or pcapng file: first bytes 23 20"),
            "{msg}"
        );
    }
}
