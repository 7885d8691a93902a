//! The accuracy study: `cargo run --release -p dock-study --bin accuracy [-- --quick] [--write]`;
//! with `--motion` the motion profiles instead (`-- --motion [--quick] [--write]`).
//!
//! Prints its tables; with `--write` it also writes them into `docs/accuracy.md` (between its
//! markers) and its figures into `docs/img/`. `--quick` runs the CI size.

use std::time::Instant;

use anyhow::Context;
use clap::Parser;
use dock_study::accuracy::{self, Size};
use dock_study::{Setup, WriteFlags, charts, par, workspace_root};

#[derive(Parser, Debug)]
#[command(about = "Monte-Carlo accuracy of the detector against the Cramér-Rao bound")]
struct Args {
    #[command(flatten)]
    out: WriteFlags,
    /// Scans per run (overrides the size).
    #[arg(long)]
    scans: Option<usize>,
    /// Runs per cell (overrides the size).
    #[arg(long)]
    blocks: Option<usize>,
    /// Worker threads (default: the machine's cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Run the motion profiles (stops, starts, ramps, turn-rate changes, pose jumps) through
    /// the whole pipeline instead of the Monte-Carlo cells.
    #[arg(long)]
    motion: bool,
}

/// The motion study: `--motion [--quick] [--write]`.
fn motion(args: &Args) -> anyhow::Result<()> {
    use dock_study::motion;
    let setups = motion::Setups::load().context("loading the both-legs and clutter-bait scenes")?;
    let threads = args.threads.unwrap_or_else(par::threads);
    let quick = args.out.quick;
    let t0 = Instant::now();
    let results = motion::run_all(
        &setups,
        &|p| if quick { 1 } else { motion::full_captures(p) },
        threads,
    )?;
    let secs = t0.elapsed().as_secs_f64();
    let body = motion::markdown(&results, secs, threads);
    println!("{body}");
    if args.out.write {
        let doc_path = accuracy::write_section(
            "dock-study motion",
            "## Motion profiles through the whole pipeline",
            &body,
        )
        .context("writing docs/accuracy.md")?;
        eprintln!("wrote {}", doc_path.display());
    }
    Ok(())
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    if args.motion {
        return motion(&args);
    }
    let mut size = if args.out.quick {
        Size::quick()
    } else {
        Size::full()
    };
    if let Some(n) = args.scans {
        size.scans = n;
    }
    if let Some(n) = args.blocks {
        size.blocks = n;
    }
    let setup = Setup::both_legs().context("loading the both-legs scene")?;
    let threads = args.threads.unwrap_or_else(par::threads);
    let t0 = Instant::now();
    let results = accuracy::run(&setup, &size, threads)?;
    let secs = t0.elapsed().as_secs_f64();
    let body = accuracy::markdown(&results, &size);
    println!("{body}");
    eprintln!(
        "{} cells, {} scans in {secs:.1} s on {threads} threads",
        results.len(),
        results.iter().map(|r| r.scans).sum::<usize>()
    );
    if args.out.write {
        let root = workspace_root();
        let img = root.join("docs/img");
        std::fs::create_dir_all(&img).with_context(|| format!("creating {}", img.display()))?;
        let sigma = img.join("accuracy-sigma-vs-range.svg");
        charts::sigma_vs_range(&results, &sigma)?;
        let det = img.join("accuracy-detection.svg");
        charts::detection_rate(&results, &det)?;
        let doc_path = accuracy::write_section(
            "dock-study accuracy",
            "## Monte-Carlo study (fake scanner)",
            &body,
        )
        .context("writing docs/accuracy.md")?;
        eprintln!(
            "wrote {}, {} and {}",
            doc_path.display(),
            sigma.display(),
            det.display()
        );
    }
    Ok(())
}
