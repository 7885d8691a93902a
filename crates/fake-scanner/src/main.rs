//! `fake-scanner synth | replay | serve`: a stand-in for a SICK safety scanner.

#![forbid(unsafe_code)]

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Parser, Subcommand};
use fake_scanner::faults::FaultConfig;
use fake_scanner::output;
use fake_scanner::scene::Scene;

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

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    match cli.command {
        Command::Synth(a) => synth(a),
    }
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
