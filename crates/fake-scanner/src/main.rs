//! `fake-scanner synth | replay | serve`: a stand-in for a SICK safety scanner.

#![forbid(unsafe_code)]

use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use clap::{Args, Parser, Subcommand};
use fake_scanner::faults::FaultConfig;
use fake_scanner::scene::Scene;
use fake_scanner::{output, replay, serve};

#[derive(Parser)]
#[command(
    name = "fake-scanner",
    version,
    about = "Stand-in for a SICK safety scanner"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Ray-cast a scene into capture.pcap + truth.jsonl (+ dockd.toml, faults.json).
    Synth(SynthArgs),
    /// Send a capture's UDP payloads with their recorded timing.
    Replay(ReplayArgs),
    /// Answer CoLa2 like a scanner and stream data output where ChangeCommSettings says.
    Serve(ServeArgs),
}

#[derive(Args)]
struct ServeArgs {
    /// TCP address to serve CoLa2 on (the real device uses port 2122).
    #[arg(long, value_name = "ADDR")]
    cola2: SocketAddr,
    /// Render scans live from this scene.
    #[arg(
        long,
        value_name = "SCENE.toml",
        required_unless_present = "pcap",
        conflicts_with = "pcap"
    )]
    scene: Option<PathBuf>,
    /// Which scanner of the scene this device is (default: the first).
    #[arg(long, requires = "scene")]
    scanner: Option<String>,
    /// Stream this capture's datagrams (looping) instead of a scene.
    #[arg(long, value_name = "CAPTURE")]
    pcap: Option<PathBuf>,
    /// Noise seed (default: the scene's).
    #[arg(long)]
    seed: Option<u64>,
    /// Stream here from the start and after each restart, as if the device's own
    /// configuration named it (loopback only).
    #[arg(long, value_name = "HOST:PORT")]
    persistent: Option<SocketAddrV4>,
    /// Simulate a device restart this many seconds after start.
    #[arg(long, value_name = "SECS")]
    restart_after: Option<f64>,
    /// Fall silent this many seconds after start...
    #[arg(long, value_name = "SECS", requires = "silence_for")]
    silence_after: Option<f64>,
    /// ...for this many seconds.
    #[arg(long, value_name = "SECS", requires = "silence_after")]
    silence_for: Option<f64>,
    /// Dark time after a restart, seconds.
    #[arg(long, value_name = "SECS", default_value_t = 0.5)]
    boot_time: f64,
    /// Device name reported over CoLa2 (variable 17).
    #[arg(long, default_value = "fake-scanner")]
    device_name: String,
    #[command(flatten)]
    faults: FaultArgs,
}

/// Fault probabilities; each overrides the scene's `[faults]` value when given.
#[derive(Args, Clone, Debug, Default)]
struct FaultArgs {
    /// Probability that a datagram is dropped.
    #[arg(long, value_name = "P")]
    drop: Option<f64>,
    /// Probability that a datagram is sent twice.
    #[arg(long, value_name = "P")]
    duplicate: Option<f64>,
    /// Probability that a datagram is sent after its successor.
    #[arg(long, value_name = "P")]
    reorder: Option<f64>,
    /// Probability that bits of a datagram are flipped.
    #[arg(long, value_name = "P")]
    corrupt: Option<f64>,
    /// Probability that a datagram is cut short.
    #[arg(long, value_name = "P")]
    truncate: Option<f64>,
    /// Probability that a garbage datagram from another source follows a datagram.
    #[arg(long, value_name = "P")]
    garbage: Option<f64>,
}

impl FaultArgs {
    fn apply(&self, mut f: FaultConfig) -> anyhow::Result<FaultConfig> {
        let pairs = [
            (self.drop, &mut f.drop),
            (self.duplicate, &mut f.duplicate),
            (self.reorder, &mut f.reorder),
            (self.corrupt, &mut f.corrupt),
            (self.truncate, &mut f.truncate),
            (self.garbage, &mut f.garbage),
        ];
        for (arg, slot) in pairs {
            if let Some(p) = arg {
                *slot = p;
            }
        }
        f.validate().map_err(anyhow::Error::msg)?;
        Ok(f)
    }
}

#[derive(Args)]
struct SynthArgs {
    /// The scene file.
    scene: PathBuf,
    /// Output folder (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// Scans per scanner (default: the scene's `scans`, else 40).
    #[arg(long)]
    scans: Option<usize>,
    /// Noise seed (default: the scene's `seed`, else 1).
    #[arg(long)]
    seed: Option<u64>,
    /// Do not write dockd.toml.
    #[arg(long)]
    no_config: bool,
    #[command(flatten)]
    faults: FaultArgs,
}

#[derive(Args)]
struct ReplayArgs {
    /// The capture (pcap or pcapng).
    capture: PathBuf,
    /// Target for datagrams no --map matches (loopback only).
    #[arg(long, value_name = "HOST:PORT")]
    to: Option<SocketAddr>,
    /// Send datagrams recorded to this destination port to this target (repeatable).
    #[arg(long, value_name = "PORT=HOST:PORT", value_parser = parse_port_map)]
    map: Vec<(u16, SocketAddr)>,
    /// Send datagrams recorded from this source address to this target (repeatable).
    #[arg(long, value_name = "IP=HOST:PORT", value_parser = parse_source_map)]
    map_source: Vec<(Ipv4Addr, SocketAddr)>,
    /// Timing factor: 2 = twice as fast as recorded.
    #[arg(long, default_value_t = 1.0, conflicts_with = "max")]
    speed: f64,
    /// As fast as possible, ignoring the recorded timing.
    #[arg(long)]
    max: bool,
    /// Number of passes over the capture; 0: until stopped (Ctrl-C, SIGTERM), as --forever.
    #[arg(long = "loop", default_value_t = 1, value_name = "N")]
    loops: u32,
    /// Replay the capture again and again until stopped (Ctrl-C, SIGTERM).
    #[arg(long, conflicts_with = "loops")]
    forever: bool,
    /// Seed of the fault injector.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Write the injected fault counts as JSON to this file.
    #[arg(long, value_name = "FILE")]
    faults_out: Option<PathBuf>,
    #[command(flatten)]
    faults: FaultArgs,
}

fn parse_port_map(s: &str) -> Result<(u16, SocketAddr), String> {
    let (k, v) = s.split_once('=').ok_or("expected PORT=HOST:PORT")?;
    let port = k.parse().map_err(|e| format!("port {k:?}: {e}"))?;
    let to = v.parse().map_err(|e| format!("target {v:?}: {e}"))?;
    Ok((port, to))
}

fn parse_source_map(s: &str) -> Result<(Ipv4Addr, SocketAddr), String> {
    let (k, v) = s.split_once('=').ok_or("expected IP=HOST:PORT")?;
    let ip = k.parse().map_err(|e| format!("source {k:?}: {e}"))?;
    let to = v.parse().map_err(|e| format!("target {v:?}: {e}"))?;
    Ok((ip, to))
}

fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Synth(a) => synth(a),
        Command::Replay(a) => runtime().and_then(|rt| rt.block_on(replay(a))),
        Command::Serve(a) => runtime().and_then(|rt| rt.block_on(serve(a))),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            // The cause chain on one line (causes our errors already quote are left out);
            // no backtrace for a user's mistake.
            let mut msg = e.to_string();
            for cause in e.chain().skip(1) {
                let c = cause.to_string();
                if !msg.contains(&c) {
                    msg = format!("{msg}: {c}");
                }
            }
            eprintln!("fake-scanner: {msg}");
            std::process::ExitCode::from(2)
        }
    }
}

fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    Ok(tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?)
}

async fn replay(a: ReplayArgs) -> anyhow::Result<()> {
    let (datagrams, skipped) = replay::load_capture(&a.capture)?;
    if skipped > 0 {
        eprintln!("skipped {skipped} frames that are not IPv4/UDP datagrams");
    }
    let opts = replay::ReplayOptions {
        speed: if a.max {
            replay::Speed::Max
        } else {
            replay::Speed::Factor(a.speed)
        },
        loops: if a.forever { replay::FOREVER } else { a.loops },
        targets: replay::Targets {
            by_source: a.map_source.into_iter().collect(),
            by_port: a.map.into_iter().collect(),
            default: a.to,
        },
        faults: a.faults.apply(FaultConfig::default())?,
        seed: a.seed,
    };
    let stats = replay::replay(&datagrams, &opts).await?;
    eprintln!(
        "fake-scanner replay: {} datagrams sent, {} unmapped, {} send errors, max lateness {:.3} ms",
        stats.sent,
        stats.unmapped,
        stats.send_errors,
        stats.max_late.as_secs_f64() * 1000.0
    );
    if let Some(f) = &stats.faults {
        eprintln!("faults injected: {}", serde_json::to_string(f)?);
        if let Some(p) = &a.faults_out {
            std::fs::write(p, serde_json::to_string_pretty(f)? + "\n")
                .with_context(|| format!("writing {}", p.display()))?;
        }
    }
    Ok(())
}

fn synth(a: SynthArgs) -> anyhow::Result<()> {
    let scene = Scene::load(&a.scene)?;
    let scans = a.scans.unwrap_or(scene.scans);
    anyhow::ensure!(
        (1..=fake_scanner::scene::MAX_SCANS).contains(&scans),
        "--scans {scans}: need 1..={}",
        fake_scanner::scene::MAX_SCANS
    );
    let opts = output::Options {
        seed: a.seed.unwrap_or(scene.seed),
        scans,
        faults: a.faults.apply(scene.faults.clone())?,
        write_config: !a.no_config,
    };
    let summary = output::write(&scene, &opts, &a.out)
        .with_context(|| format!("synthesizing {}", a.scene.display()))?;
    eprintln!(
        "fake-scanner synth: {} scans, {} datagrams -> {}",
        summary.scans,
        summary.datagrams,
        a.out.display()
    );
    if let Some(f) = &summary.faults {
        eprintln!("faults injected: {}", serde_json::to_string(f)?);
    }
    Ok(())
}

fn secs(name: &str, v: f64) -> anyhow::Result<Duration> {
    Duration::try_from_secs_f64(v).map_err(|e| anyhow::anyhow!("--{name} {v}: {e}"))
}

async fn serve(a: ServeArgs) -> anyhow::Result<()> {
    let (source, scene_faults) = match (&a.scene, &a.pcap) {
        (Some(path), _) => {
            let scene = Scene::load(path)?;
            let scanner = match &a.scanner {
                None => 0,
                Some(name) => scene
                    .scanners
                    .iter()
                    .position(|s| &s.name == name)
                    .with_context(|| format!("--scanner {name}: not in {}", path.display()))?,
            };
            let seed = a.seed.unwrap_or(scene.seed);
            let faults = scene.faults.clone();
            (
                serve::Source::Scene {
                    scene: Arc::new(scene),
                    scanner,
                    seed,
                },
                faults,
            )
        }
        (None, Some(path)) => {
            let (d, _) = replay::load_capture(path)?;
            (serve::Source::Capture(Arc::new(d)), FaultConfig::default())
        }
        (None, None) => anyhow::bail!("give --scene or --pcap"),
    };
    let config = serve::ServeConfig {
        cola2: a.cola2,
        source,
        device: serve::DeviceInfo {
            device_name: a.device_name.clone(),
            ..serve::DeviceInfo::default()
        },
        persistent_target: a.persistent,
        boot_time: secs("boot-time", a.boot_time)?,
        faults: a.faults.apply(scene_faults)?,
        fault_seed: a.seed.unwrap_or(1),
    };
    let handle = serve::spawn(config).await?;
    eprintln!("fake-scanner serve: CoLa2 on {}", handle.local_addr());
    let started = tokio::time::Instant::now();
    let restart_at = a
        .restart_after
        .map(|s| secs("restart-after", s))
        .transpose()?;
    let silence = match (a.silence_after, a.silence_for) {
        (Some(after), Some(dur)) => {
            Some((secs("silence-after", after)?, secs("silence-for", dur)?))
        }
        _ => None,
    };
    let mut restart_done = restart_at.is_none();
    let mut silence_done = silence.is_none();
    let mut tick = tokio::time::interval(Duration::from_millis(10));
    loop {
        tokio::select! {
            _ = tokio::signal::ctrl_c() => break,
            _ = tick.tick() => {}
        }
        let t = started.elapsed();
        if !restart_done && restart_at.is_some_and(|r| t >= r) {
            handle.restart();
            restart_done = true;
        }
        if let (false, Some((after, dur))) = (silence_done, silence)
            && t >= after
        {
            handle.silence(dur);
            silence_done = true;
        }
    }
    let stats = handle.stats();
    handle.shutdown().await;
    eprintln!(
        "fake-scanner serve: {} sessions, {} requests ({} refused hosts), {} scans / {} datagrams sent, {} restarts",
        stats.sessions_opened,
        stats.requests,
        stats.refused_hosts,
        stats.scans_sent,
        stats.datagrams_sent,
        stats.restarts
    );
    if stats.faults.datagrams_in > 0 {
        eprintln!("faults injected: {}", serde_json::to_string(&stats.faults)?);
    }
    Ok(())
}
