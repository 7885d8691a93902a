//! What the same pipeline costs in a hot loop and at the scanner's pace: the question behind
//! issue 17's "daemon CPU per scan against `dockctl detect` offline".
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
        anyhow::bail!("usage: paced_pipeline CONFIG CAPTURE [--period-us N]");
    };
    let period = match args.iter().position(|a| a == "--period-us") {
        Some(i) => Duration::from_micros(args.get(i + 1).map_or(Ok(30_303), |v| v.parse())?),
        None => Duration::from_micros(30_303),
    };
    let config = dock_config::load(std::path::Path::new(config))?;
    let scans = load(std::path::Path::new(capture))?;
    anyhow::ensure!(!scans.is_empty(), "{capture}: no complete scan");
    let hot = run(&config, &scans, None)?;
    let paced = run(&config, &scans, Some(period))?;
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
) -> anyhow::Result<f64> {
    let mut pipeline = dock_api::Pipeline::new(config)?;
    let mut buf = Vec::with_capacity(8192);
    let start = Instant::now();
    let cpu0 = thread_cpu_ns()?;
    for (k, (bytes, at, port, src)) in scans.iter().enumerate() {
        if let Some(p) = pace {
            let due = start + p * u32::try_from(k)?;
            if let Some(wait) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
        }
        let inst = Instance::parse(bytes)?;
        let Some(scanner) = pipeline.scanner_for(*port, *src) else {
            continue;
        };
        let line = pipeline.on_instance(scanner, &inst, *at)?;
        buf.clear();
        serde_json::to_writer(&mut buf, &line)?;
        std::hint::black_box(&buf);
    }
    let cpu = thread_cpu_ns()? - cpu0;
    Ok(cpu as f64 * 1e-3 / scans.len() as f64)
}

/// This thread's CPU time so far (ns), the first field of `/proc/thread-self/schedstat`.
fn thread_cpu_ns() -> anyhow::Result<u64> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat")?;
    let first = text.split_whitespace().next().unwrap_or("");
    Ok(first.parse()?)
}
