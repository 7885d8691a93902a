//! `dockctl detect --config FILE CAPTURE.pcap`: the daemon's pipeline, offline.
//!
//! Output (JSON Lines on stdout): one detect line (see `dockd::json`) per completed scan, in
//! capture order, produced by the very `dock_api::pipeline::Pipeline` the daemon runs, with the
//! capture timestamps as its clock (so fusion of several scanners sees the same timing the
//! daemon saw when the capture was taken). `host_time` is the capture's clock: each scanner's
//! `dock_api::clock::ClockSync` takes the capture stamp of every scan's last datagram as its
//! receipt, as the daemon's filter takes the wall clock, and the lines carry `host_time` from
//! a scanner's first scan on (until the filter is locked, from the 32nd scan, the estimate
//! before the lock with its larger bound, `dock_api::clock::ClockSync::estimate`).
//!
//! Datagrams are assigned to the configured scanners by UDP destination port and, when a
//! scanner has `source`, by sender address; datagrams no scanner takes are counted as
//! `unassigned`. They are reassembled per (sender, destination port) with the configuration's
//! `daemon.reassembly_timeout_ms`, measured in capture time.
//!
//! With `--odometry FILE` (see `crate::odometry`), recorded odometry moves the beams as pushed
//! odometry does in the daemon: before each scan the pipeline gets every sample up to the
//! scan's timestamp.
//!
//! A capture that holds no scan of a configured scanner is said in at most three lines (the
//! ports its datagrams went to and those the configuration expects, the summary, the first
//! problem met), exit status 1 ("nothing to show"), instead of a warning per datagram.
//!
//! On stderr: warnings naming what was wrong (capped), then one summary line
//! `summary: datagrams=… unassigned=… scans=… with_station=… incomplete=… malformed=…
//! rejected=… duplicates=… evicted=… invalid=… refused=… skipped=…` and one line per scanner.

use std::cell::RefCell;
use std::collections::HashSet;
use std::fmt;
use std::io::{BufWriter, Read, Write};
use std::net::SocketAddr;
use std::ops::ControlFlow;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use capture::{CaptureError, CaptureReader};
use dock_api::clock::{self, ClockSync};
use dock_api::pipeline::Pipeline;
use dock_detect::Twist;
use sick_proto::reassembly::Limits;

use crate::scans::{Channel, Counts, Key, NoScans, Ports, Warnings, for_each_scan};

/// Arguments of `dockctl detect`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The dockd configuration (scanners, stations, detector tuning).
    #[arg(long, short = 'c', value_name = "FILE")]
    pub config: PathBuf,
    /// The capture file (pcap or pcapng) of the scanners' data output.
    pub capture: PathBuf,
    /// Recorded odometry (NDJSON, one `{"time", "vx", "vy", "wz"}` a line: Unix seconds on
    /// the capture's clock, base_link m/s and rad/s), used for motion compensation as the
    /// daemon uses pushed odometry: a scan takes the newest sample up to its own timestamp
    /// (within 100 ms; else the track estimate).
    #[arg(long, value_name = "FILE")]
    pub odometry: Option<PathBuf>,
}

/// What the capture held and what the pipeline made of it.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct Summary {
    /// Where the capture's datagrams went (every datagram, assigned or not).
    pub ports: Ports,
    /// Datagrams no configured scanner takes (other port, or a `source` mismatch).
    pub unassigned: u64,
    /// Detect lines written (completed scans the pipeline accepted).
    pub scans: u64,
    /// Of those, lines with at least one station.
    pub with_station: u64,
    /// Parsed scans the pipeline refused (missing blocks, inconsistent derived values).
    pub refused: u64,
    /// What reading and reassembly counted.
    pub read: Counts,
}

impl fmt::Display for Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let c = &self.read;
        write!(
            f,
            "summary: datagrams={} unassigned={} scans={} with_station={} incomplete={} \
             malformed={} rejected={} duplicates={} evicted={} invalid={} refused={} skipped={}",
            c.datagrams,
            self.unassigned,
            self.scans,
            self.with_station,
            c.incomplete,
            c.malformed,
            c.rejected,
            c.duplicates,
            c.evicted,
            c.invalid,
            self.refused,
            c.skipped.total()
        )
    }
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let config = dock_config::load(&args.config)?;
    let odometry = match &args.odometry {
        Some(path) => crate::odometry::load(path)?,
        None => Vec::new(),
    };
    let mut pipeline = Pipeline::new(&config)
        .with_context(|| format!("detect: configuration {}", args.config.display()))?;
    let path = args.capture.display().to_string();
    let reader = CaptureReader::open(&args.capture).with_context(|| format!("detect {path}"))?;
    let limits = Limits {
        timeout: config.daemon.reassembly_timeout,
        ..Limits::default()
    };
    let mut out = BufWriter::new(std::io::stdout().lock());
    let mut err = std::io::stderr().lock();
    for s in config.scanners.iter().filter(|s| s.listen.port() == 0) {
        writeln!(
            err,
            "warning: scanner {} listens on port 0 (the daemon picks a port at start); no \
             captured datagram can be assigned to it, give it the port the capture shows",
            s.name
        )?;
    }
    let mut warnings = Warnings::held(&mut err);
    let (summary, read_error) = detect(
        reader,
        &mut pipeline,
        limits,
        &odometry,
        &mut out,
        &mut warnings,
    )?;
    match out.flush() {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => return Err(e.into()),
        _ => {}
    }
    if summary.scans == 0 && summary.refused == 0 {
        let expected = config
            .scanners
            .iter()
            .map(|s| format!("port {} (scanner {})", s.listen.port(), s.name))
            .collect::<Vec<_>>()
            .join(", ");
        let none = NoScans {
            what: format!("detect {path}"),
            ports: &summary.ports,
            expected: Some(expected),
        };
        let mut lines = Vec::new();
        let code = none.report(&warnings, &summary, &mut lines)?;
        err.write_all(&lines)?;
        crate::scans::read_outcome(read_error, "detect", &path, &mut err)?;
        return Ok(code);
    }
    warnings.release()?;
    writeln!(err, "{summary}")?;
    for (i, name) in pipeline.scanner_names().enumerate() {
        if let Some(c) = pipeline.counters(i) {
            writeln!(
                err,
                "scanner {name}: scans={} with_station={} refused={} (no_derived_values={} \
                 no_measurement={} bad_derived_values={})",
                c.scans,
                c.with_station,
                c.refused(),
                c.no_derived_values,
                c.no_measurement,
                c.bad_derived_values
            )?;
        }
    }
    crate::scans::read_outcome(read_error, "detect", &path, &mut err)?;
    Ok(ExitCode::SUCCESS)
}

/// Runs every datagram of `reader` through reassembly and `pipeline`, writing detect lines to
/// `out` and warnings to `warn`; `odometry` (in time order, since the Unix epoch) goes to the
/// pipeline as the scans' timestamps pass it. Returns the counts and the error that ended
/// reading early.
pub fn detect<R: Read, W: Write>(
    reader: CaptureReader<R>,
    pipeline: &mut Pipeline,
    limits: Limits,
    odometry: &[(Duration, Twist)],
    out: &mut impl Write,
    warnings: &mut Warnings<'_, W>,
) -> anyhow::Result<(Summary, Option<CaptureError>)> {
    let mut s = Summary::default();
    // Each (sender, port) no scanner takes is named once; the rest are counted.
    let mut unassigned_seen: HashSet<Key> = HashSet::new();
    let mut out_open = true;
    let mut fed = 0;
    // One clock filter per scanner: host_time on the capture's clock.
    let mut clocks = vec![ClockSync::new(); pipeline.scanner_names().len()];
    // Assignment reads the pipeline and detection changes it, one after the other.
    let pipeline = RefCell::new(pipeline);
    let (c, read_error) = for_each_scan(
        reader,
        limits,
        warnings,
        |d, warn| {
            s.ports.add(d.dst.port());
            let key = (d.src, d.dst.port());
            let scanner = pipeline
                .borrow()
                .scanner_for(d.dst.port(), SocketAddr::V4(d.src));
            if scanner.is_none() {
                s.unassigned += 1;
                if unassigned_seen.len() < MAX_UNASSIGNED_NAMED && unassigned_seen.insert(key) {
                    warn.warn(format_args!(
                        "{}: no configured scanner listens on port {} for this sender; its \
                         datagrams are ignored",
                        Channel(&key),
                        key.1
                    ))?;
                }
            }
            Ok(scanner)
        },
        |scanner, scan, inst, now, warn| {
            // The samples taken by the time this scan was complete, as the daemon has them.
            let due = odometry[fed..].partition_point(|(at, _)| *at <= now);
            for &(at, twist) in &odometry[fed..fed + due] {
                pipeline.borrow_mut().on_odometry(twist, at);
            }
            fed += due;
            match pipeline.borrow_mut().on_instance(scanner, inst, now) {
                Ok(mut line) => {
                    warn.release()?;
                    if let Some(sync) = clocks.get_mut(scanner) {
                        let receipt = i64::try_from(now.as_nanos()).unwrap_or(i64::MAX);
                        let len = inst.as_bytes().len();
                        clock::stamp_line(sync, &mut line, inst.header(), len, receipt);
                    }
                    s.scans += 1;
                    if !line.stations.is_empty() {
                        s.with_station += 1;
                    }
                    if out_open {
                        let text = serde_json::to_string(&line)?;
                        if let Err(e) = writeln!(out, "{text}") {
                            if e.kind() != std::io::ErrorKind::BrokenPipe {
                                return Err(e.into());
                            }
                            // The reader went away (`| head`); keep counting for the summary.
                            out_open = false;
                        }
                    }
                }
                Err(e) => {
                    s.refused += 1;
                    warn.warn(format_args!("{}: {e}", Channel(&scan.source)))?;
                }
            }
            Ok(ControlFlow::Continue(()))
        },
    )?;
    s.read = c;
    Ok((s, read_error))
}

/// Distinct unassigned (sender, port) pairs remembered for naming: a capture of a busy network
/// has many senders, and only the first few are worth a warning each.
const MAX_UNASSIGNED_NAMED: usize = 64;
