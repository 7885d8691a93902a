//! The loop `inspect`, `detect` and `plot` share: read a capture, reassemble its datagrams per
//! (sender, destination port), parse each completed instance, and count and name (capped)
//! everything that went wrong on the way.

use std::fmt::Display;
use std::io::{Read, Write};
use std::net::SocketAddrV4;
use std::ops::ControlFlow;
use std::time::Duration;

use capture::{CaptureError, CaptureReader, SkipCounts, UdpDatagram};
use sick_proto::Instance;
use sick_proto::reassembly::{CompletedScan, Expired, Limits, Outcome, Reassembler};

/// Warnings printed to stderr before the rest are only counted; a capture full of garbage
/// should not drown the summary.
const MAX_WARNINGS: u64 = 20;

/// Reassembly key: the sender and the destination port (one scanner channel per port).
pub type Key = (SocketAddrV4, u16);

/// A reassembly key as warnings name it: `192.168.1.10:50000 to port 6060` (the sender's address
/// and port, then the destination port; the capture's destination address is not part of it).
pub struct Channel<'a>(pub &'a Key);

impl Display for Channel<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} to port {}", self.0.0, self.0.1)
    }
}

/// What reading and reassembling the capture counted.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Counts {
    /// UDP datagrams read.
    pub datagrams: u64,
    /// Scans that expired with bytes missing.
    pub incomplete: u64,
    /// Datagrams that are not data-output datagrams.
    pub malformed: u64,
    /// Datagrams rejected by the reassembler (overlap, inconsistency, limits).
    pub rejected: u64,
    /// Duplicate datagrams ignored.
    pub duplicates: u64,
    /// Partial scans the reassembler dropped to make room for a new identification.
    pub evicted: u64,
    /// Reassembled scans whose instance failed to parse.
    pub invalid: u64,
    /// Frames that were not IPv4/UDP, by reason.
    pub skipped: SkipCounts,
}

/// Warning lines on stderr: the first `MAX_WARNINGS` are printed, the rest only counted.
///
/// [`Warnings::held`] keeps them back until [`Warnings::release`] (the first scan that
/// counts): a capture that holds no such scan at all gets one sentence saying so
/// ([`NoScans`]) instead of a warning per datagram that all say the same.
#[derive(Debug)]
pub struct Warnings<'w, W: Write> {
    out: &'w mut W,
    count: u64,
    /// Warnings kept back (at most `MAX_WARNINGS`), until released.
    held: Option<Vec<String>>,
}

impl<'w, W: Write> Warnings<'w, W> {
    /// Warnings written to `out`.
    pub fn new(out: &'w mut W) -> Self {
        Warnings {
            out,
            count: 0,
            held: None,
        }
    }

    /// Warnings kept back until [`Warnings::release`], then written to `out`.
    pub fn held(out: &'w mut W) -> Self {
        Warnings {
            held: Some(Vec::new()),
            ..Warnings::new(out)
        }
    }

    /// Prints (or, past the cap, counts) one warning.
    pub fn warn(&mut self, msg: impl Display) -> std::io::Result<()> {
        self.count += 1;
        if let Some(held) = &mut self.held {
            if self.count <= MAX_WARNINGS {
                held.push(msg.to_string());
            }
            return Ok(());
        }
        if self.count <= MAX_WARNINGS {
            writeln!(self.out, "warning: {msg}")?;
        } else if self.count == MAX_WARNINGS + 1 {
            writeln!(self.out, "warning: further warnings are only counted")?;
        }
        Ok(())
    }

    /// Writes the warnings kept back and prints the rest as they come.
    pub fn release(&mut self) -> std::io::Result<()> {
        let Some(held) = self.held.take() else {
            return Ok(());
        };
        for msg in &held {
            writeln!(self.out, "warning: {msg}")?;
        }
        if self.count > MAX_WARNINGS {
            writeln!(self.out, "warning: further warnings are only counted")?;
        }
        Ok(())
    }

    /// The first warning kept back and how many there were in all (`None` when nothing is
    /// held).
    pub fn first_held(&self) -> Option<(&str, u64)> {
        let first = self.held.as_ref()?.first()?;
        Some((first, self.count))
    }
}

/// Distinct destination ports [`Ports`] names; a capture of a busy network has many, and the
/// message about them stays one line.
const MAX_PORTS_NAMED: usize = 8;

/// The UDP destination ports a capture's datagrams went to, each with its datagram count (the
/// first [`MAX_PORTS_NAMED`] distinct ones; datagrams to further ports are counted together).
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct Ports {
    named: Vec<(u16, u64)>,
    others: u64,
}

impl Ports {
    /// Counts a datagram to `port`.
    pub fn add(&mut self, port: u16) {
        if let Some(p) = self.named.iter_mut().find(|p| p.0 == port) {
            p.1 += 1;
        } else if self.named.len() < MAX_PORTS_NAMED {
            self.named.push((port, 1));
        } else {
            self.others += 1;
        }
    }
}

impl Display for Ports {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.named.is_empty() {
            return write!(f, "no UDP datagram");
        }
        let mut named = self.named.clone();
        named.sort_unstable();
        for (i, (port, n)) in named.iter().enumerate() {
            let sep = if i == 0 { "" } else { ", " };
            write!(f, "{sep}port {port} ({n} datagram{})", plural(*n))?;
        }
        if self.others > 0 {
            write!(f, ", {} to other ports", self.others)?;
        }
        Ok(())
    }
}

fn plural(n: u64) -> &'static str {
    if n == 1 { "" } else { "s" }
}

/// A capture that held no scan `dockctl` could use: said in at most three lines on stderr
/// (what the capture holds against what was expected, the summary, the first problem met),
/// and exit status 1, "nothing to show".
#[derive(Debug)]
pub struct NoScans<'a> {
    /// The subcommand and the capture, e.g. `detect fixtures/x.pcap`.
    pub what: String,
    /// Where the capture's datagrams went.
    pub ports: &'a Ports,
    /// What the configuration expects, e.g. `port 6060 (scanner front)`; `None` without one.
    pub expected: Option<String>,
}

impl NoScans<'_> {
    /// Writes the lines (`summary` is the subcommand's summary line) and returns exit status 1.
    pub fn report<W: Write>(
        &self,
        warnings: &Warnings<'_, W>,
        summary: impl Display,
        err: &mut impl Write,
    ) -> std::io::Result<std::process::ExitCode> {
        let expected = match &self.expected {
            Some(e) => format!("; the configuration expects {e}"),
            None => String::new(),
        };
        writeln!(
            err,
            "dockctl {}: no scan to show: the capture holds {}{expected}",
            self.what, self.ports
        )?;
        writeln!(err, "{summary}")?;
        if let Some((first, n)) = warnings.first_held() {
            writeln!(err, "first problem of {n}: {first}")?;
        }
        Ok(std::process::ExitCode::from(1))
    }
}

/// Reads every datagram of `reader`. `accept` sees each datagram after expiry by its
/// timestamp and returns what the caller needs for its scans (or `None` to skip the datagram
/// before reassembly); `on_scan` gets every completed scan whose instance parses, with the
/// value `accept` returned for its last datagram and that datagram's timestamp, and may stop
/// reading (`Break`; the rest of the capture is then neither read nor counted). Returns the
/// counts and the error that ended reading early, if any.
pub fn for_each_scan<R: Read, W: Write, T>(
    mut reader: CaptureReader<R>,
    limits: Limits,
    warn: &mut Warnings<'_, W>,
    mut accept: impl FnMut(&UdpDatagram, &mut Warnings<'_, W>) -> std::io::Result<Option<T>>,
    mut on_scan: impl FnMut(
        T,
        &CompletedScan<Key>,
        &Instance<'_>,
        Duration,
        &mut Warnings<'_, W>,
    ) -> anyhow::Result<ControlFlow<()>>,
) -> anyhow::Result<(Counts, Option<CaptureError>)> {
    let mut c = Counts::default();
    let mut r: Reassembler<Key> = Reassembler::new(limits);
    let mut read_error = None;
    loop {
        let d = match reader.next_datagram() {
            None => break,
            Some(Ok(d)) => d,
            Some(Err(e)) => {
                read_error = Some(e);
                break;
            }
        };
        c.datagrams += 1;
        for e in r.expire(d.timestamp) {
            incomplete(&mut c, warn, &e, "")?;
        }
        let Some(tag) = accept(&d, warn)? else {
            continue;
        };
        let key = (d.src, d.dst.port());
        match r.push(key, &d.payload, d.timestamp) {
            Outcome::Complete(scan) => match Instance::parse(&scan.bytes) {
                Ok(inst) => {
                    if on_scan(tag, &scan, &inst, d.timestamp, warn)?.is_break() {
                        break;
                    }
                }
                Err(e) => {
                    c.invalid += 1;
                    warn.warn(format_args!(
                        "{}: scan {}: {e}",
                        Channel(&key),
                        scan.identification
                    ))?;
                }
            },
            Outcome::Pending { .. } => {}
            Outcome::Evicted {
                identification,
                evicted,
                ..
            } => {
                c.evicted += 1;
                warn.warn(format_args!(
                    "{}->:{}: scan {} ({} bytes) evicted for scan {identification}",
                    key.0, key.1, evicted.identification, evicted.received
                ))?;
            }
            Outcome::Duplicate { .. } => c.duplicates += 1,
            Outcome::Rejected {
                identification,
                reason,
                ..
            } => {
                c.rejected += 1;
                warn.warn(format_args!(
                    "{}: scan {identification} rejected: {reason}",
                    Channel(&key)
                ))?;
            }
            Outcome::Malformed { error, .. } => {
                c.malformed += 1;
                warn.warn(format_args!(
                    "{}: malformed datagram: {error}",
                    Channel(&key)
                ))?;
            }
        }
    }
    for e in r.expire(Duration::MAX) {
        incomplete(&mut c, warn, &e, " at end of capture")?;
    }
    c.skipped = *reader.skipped();
    Ok((c, read_error))
}

/// Counts and names a scan that expired with bytes missing (`when`: "" or " at end of
/// capture").
fn incomplete<W: Write>(
    c: &mut Counts,
    warn: &mut Warnings<'_, W>,
    e: &Expired<Key>,
    when: &str,
) -> std::io::Result<()> {
    c.incomplete += 1;
    warn.warn(format_args!(
        "{}: scan {} incomplete{when}: {} of {} bytes in {} datagrams",
        Channel(&e.source),
        e.identification,
        e.received,
        e.total_length,
        e.datagrams
    ))
}

/// What ended reading a capture early, as every subcommand treats it: a capture cut off
/// mid-record (tcpdump killed) is a warning on `err`, and what came before the cut counts; any
/// other read error fails the subcommand `what` on `path`.
pub fn read_outcome(
    read_error: Option<CaptureError>,
    what: &str,
    path: &str,
    err: &mut impl Write,
) -> anyhow::Result<()> {
    match read_error {
        Some(e @ CaptureError::Truncated { .. }) => {
            writeln!(err, "warning: {path}: {e}")?;
            Ok(())
        }
        Some(e) => Err(anyhow::Error::new(e).context(format!("{what} {path}"))),
        None => Ok(()),
    }
}
