//! The false-positive study: `cargo run --release -p dock-study --bin false-positives
//! [-- --quick]`.
//!
//! Prints its counts; with `--write` it also writes them into `docs/accuracy.md` (between its
//! markers), which should be done only for the documented sample (full size, scene 0). Exits
//! with status 1 when it found a false marker, station or filtered pose, so a script can gate
//! on it.

use std::time::Instant;

use anyhow::Context;
use clap::Parser;
use dock_study::false_positives::{self, FpSize};
use dock_study::{Setup, WriteFlags, accuracy, par};

#[derive(Parser, Debug)]
#[command(about = "Clutter and bait scans: count false markers and false stations")]
struct Args {
    #[command(flatten)]
    out: WriteFlags,
    /// Number of scenes (overrides the size).
    #[arg(long)]
    scenes: Option<usize>,
    /// Scenes run a second time moving (overrides the size; at most --scenes).
    #[arg(long)]
    moving_scenes: Option<usize>,
    /// Scans per scene (overrides the size).
    #[arg(long)]
    scans: Option<usize>,
    /// Index of the first scene: another range is an independent sample.
    #[arg(long, default_value_t = 0)]
    first_scene: usize,
    /// Worker threads (default: the machine's cores).
    #[arg(long)]
    threads: Option<usize>,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let mut size = if args.out.quick {
        FpSize::quick()
    } else {
        FpSize::full()
    };
    if let Some(n) = args.scenes {
        size.scenes = n;
    }
    if let Some(n) = args.moving_scenes {
        size.moving_scenes = n;
    }
    size.moving_scenes = size.moving_scenes.min(size.scenes);
    if let Some(n) = args.scans {
        size.scans_per_scene = n;
    }
    size.first = args.first_scene;
    let setup = Setup::both_legs().context("loading the both-legs scene")?;
    let threads = args.threads.unwrap_or_else(par::threads);
    let t0 = Instant::now();
    let result = false_positives::run(&setup, &size, threads)?;
    let secs = t0.elapsed().as_secs_f64();
    let body = false_positives::markdown(&result, &size, secs, threads);
    println!("{body}");
    // Written only when asked: the documented sample is the full size from scene 0.
    if args.out.write {
        let doc_path =
            accuracy::write_section("dock-study false-positives", "## False positives", &body)
                .context("writing docs/accuracy.md")?;
        eprintln!("wrote {}", doc_path.display());
    }
    if result.false_markers
        + result.false_stations
        + result.false_filtered
        + result.tape_applied_clutter
        > 0
    {
        std::process::exit(1);
    }
    Ok(())
}
