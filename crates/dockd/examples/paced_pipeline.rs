//! What the same pipeline costs in a hot loop and at the scanner's pace: the reference for
//! the daemon's CPU per scan against `dockctl detect` offline.
//!
//! Reads a capture, reassembles it and keeps the completed instances in memory; then runs every
//! scan through one `dock_api::Pipeline` and serializes its detect line, as the daemon's
//! pipeline thread does (no sockets, no runtime), twice: back to back (what `dockctl detect`
//! measures offline), and one scan every `--period-us` (default 30 303 µs, the microScan3's
//! 33 Hz), sleeping in between (what the daemon's pipeline thread does). For each it prints the
//! thread's CPU time per scan from `/proc/thread-self/schedstat` (ns, the scheduler's own
//! account), so the difference is what sleeping between scans costs the same instructions:
//! cold caches and branch predictors, and on a virtual machine the wake-up of an idle vCPU.
//!
//! Two variants tell those apart (docs/performance.md, "the paced penalty"):
//! - `--spin` waits for each scan's turn by spinning instead of sleeping, so the thread never
//!   sleeps; it reports the work's own wall time, since spinning is CPU too;
//! - `--evict-mb N` runs back to back but writes N MB through between scans (not counted), so
//!   every scan meets caches that hold none of its data or code.
//!
//! ```sh
//! cargo run --release -p fake-scanner -- synth fixtures/scenes/both-legs.toml --scans 1000 --out /tmp/bl1000
//! cargo run --release -p dockd --example paced_pipeline -- /tmp/bl1000/dockd.toml /tmp/bl1000/capture.pcap
//! ```

use std::time::{Duration, Instant};

use sick_proto::Instance;
use sick_proto::reassembly::{Outcome, Reassembler};

/// A completed instance: its bytes, the receipt of its last datagram, its destination port and
/// its sender.
type Scan = (Vec<u8>, Duration, u16, std::net::SocketAddr);

/// Most scans kept in memory (a capture of an hour would not fit; this is a bench).
const MAX_SCANS: usize = 100_000;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (Some(config), Some(capture)) = (args.first(), args.get(1)) else {
        anyhow::bail!(
            "usage: paced_pipeline CONFIG CAPTURE [--period-us N] [--spin] [--evict-mb N]"
        );
    };
    let period = match args.iter().position(|a| a == "--period-us") {
        Some(i) => Duration::from_micros(args.get(i + 1).map_or(Ok(30_303), |v| v.parse())?),
        None => Duration::from_micros(30_303),
    };
    let config = dock_config::load(std::path::Path::new(config))?;
    let scans = load(std::path::Path::new(capture))?;
    anyhow::ensure!(!scans.is_empty(), "{capture}: no complete scan");
    let spin = args.iter().any(|a| a == "--spin");
    let evict_mb = match args.iter().position(|a| a == "--evict-mb") {
        Some(i) => args.get(i + 1).map_or(Ok(0), |v| v.parse())?,
        None => 0usize,
    };
    if evict_mb > 0 {
        let mut junk = vec![0u8; evict_mb << 20];
        let hot = run_evicting(&config, &scans, &mut junk)?;
        println!(
            "{} scans back to back, {evict_mb} MB written between them: {hot:.1} us CPU per scan",
            scans.len()
        );
        return Ok(());
    }
    let hot = run(&config, &scans, None, false)?;
    let paced = run(&config, &scans, Some(period), spin)?;
    println!(
        "{} scans: hot loop {:.1} us CPU per scan; paced every {} us {:.1} us CPU per scan ({:.2}x)",
        scans.len(),
        hot,
        period.as_micros(),
        paced,
        paced / hot
    );
    Ok(())
}

/// The capture's completed instances.
fn load(path: &std::path::Path) -> anyhow::Result<Vec<Scan>> {
    let mut reader = capture::CaptureReader::open(path)?;
    let mut r: Reassembler<(std::net::SocketAddrV4, u16)> = Reassembler::default();
    let mut out = Vec::new();
    while let Some(d) = reader.next_datagram() {
        let d = d?;
        if let Outcome::Complete(s) = r.push((d.src, d.dst.port()), &d.payload, d.timestamp) {
            out.push((s.bytes.to_vec(), d.timestamp, d.dst.port(), d.src.into()));
            if out.len() == MAX_SCANS {
                break;
            }
        }
    }
    Ok(out)
}

/// Runs every scan once, each `pace` after the last (`None`: back to back); the thread's CPU
/// time per scan in µs.
fn run(
    config: &dock_config::Config,
    scans: &[Scan],
    pace: Option<Duration>,
    spin: bool,
) -> anyhow::Result<f64> {
    let mut pipeline = dock_api::Pipeline::new(config)?;
    let mut buf = Vec::with_capacity(8192);
    let start = Instant::now();
    let mut busy = Duration::ZERO;
    let cpu0 = thread_cpu_ns()?;
    for (k, scan) in scans.iter().enumerate() {
        if let Some(p) = pace {
            let due = start + p * u32::try_from(k)?;
            if spin {
                while Instant::now() < due {
                    std::hint::spin_loop();
                }
            } else if let Some(wait) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
        }
        let t0 = Instant::now();
        one(&mut pipeline, &mut buf, scan)?;
        busy += t0.elapsed();
    }
    let cpu = thread_cpu_ns()? - cpu0;
    let n = scans.len() as f64;
    eprintln!(
        "  {}: CPU {:.1} us/scan, wall time of the work {:.1} us/scan",
        match (pace, spin) {
            (None, _) => "hot",
            (Some(_), false) => "paced, sleeping",
            (Some(_), true) => "paced, spinning",
        },
        cpu as f64 * 1e-3 / n,
        busy.as_secs_f64() * 1e6 / n
    );
    // Spinning counts as CPU: then the work's own wall time is its cost.
    Ok(if spin {
        busy.as_secs_f64() * 1e6 / n
    } else {
        cpu as f64 * 1e-3 / n
    })
}

/// What the daemon's pipeline thread does with one scan: parse, run the pipeline, serialize
/// the line.
fn one(pipeline: &mut dock_api::Pipeline, buf: &mut Vec<u8>, scan: &Scan) -> anyhow::Result<()> {
    let (bytes, at, port, src) = scan;
    let inst = Instance::parse(bytes)?;
    let Some(scanner) = pipeline.scanner_for(*port, *src) else {
        return Ok(());
    };
    let line = pipeline.on_instance(scanner, &inst, *at)?;
    buf.clear();
    serde_json::to_writer(&mut *buf, &line)?;
    std::hint::black_box(&buf);
    Ok(())
}

/// This thread's CPU time so far (ns), the first field of `/proc/thread-self/schedstat`.
fn thread_cpu_ns() -> anyhow::Result<u64> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat")?;
    let first = text.split_whitespace().next().unwrap_or("");
    Ok(first.parse()?)
}

/// Back to back, but writing `junk` through between scans (not counted), so that every scan
/// meets caches that hold none of the pipeline's data or code: the work's wall time per scan.
fn run_evicting(
    config: &dock_config::Config,
    scans: &[Scan],
    junk: &mut [u8],
) -> anyhow::Result<f64> {
    let mut pipeline = dock_api::Pipeline::new(config)?;
    let mut buf = Vec::with_capacity(8192);
    let mut busy = Duration::ZERO;
    for (k, scan) in scans.iter().enumerate() {
        for line in junk.chunks_mut(64) {
            line[0] = line[0].wrapping_add(k as u8);
        }
        std::hint::black_box(&junk);
        let t0 = Instant::now();
        one(&mut pipeline, &mut buf, scan)?;
        busy += t0.elapsed();
    }
    Ok(busy.as_secs_f64() * 1e6 / scans.len() as f64)
}
