//! `dockctl calibrate tape --config FILE CAPTURE.pcap`: the tape range bias dockd measures on a
//! capture, per scanner, from the mixed-code faces (codes with both 0 and 1 bits), by running
//! the very pipeline `dockctl detect` runs. For commissioning: record a capture with the
//! station in view (standing still or driving), and read what the daemon will subtract.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use capture::CaptureReader;
use dock_api::Pipeline;
use dock_api::method::status::TapeStatusJson;
use dock_api::prelude::TapeStatusJsonExt;
use sick_proto::reassembly::Limits;

use crate::out::Out;

/// `dockctl calibrate …`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    what: What,
}

#[derive(Debug, clap::Subcommand)]
enum What {
    /// The tape range bias of each scanner, measured on a capture.
    Tape(TapeArgs),
}

/// `dockctl calibrate tape`.
#[derive(Debug, clap::Args)]
struct TapeArgs {
    /// The dockd configuration (scanners, stations, detector tuning).
    #[arg(long, short = 'c', value_name = "FILE")]
    config: PathBuf,
    /// The capture file (pcap or pcapng) of the scanners' data output.
    capture: PathBuf,
    /// One JSON line per scanner (the `tape` object of `status`) instead of text.
    #[arg(long)]
    json: bool,
}

/// Runs `dockctl calibrate`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let What::Tape(a) = args.what;
    let config = dock_config::load(&a.config)
        .with_context(|| format!("calibrate: configuration {}", a.config.display()))?;
    let mut pipeline = Pipeline::new(&config)
        .with_context(|| format!("calibrate: configuration {}", a.config.display()))?;
    let path = a.capture.display().to_string();
    let reader = CaptureReader::open(&a.capture).with_context(|| format!("calibrate {path}"))?;
    let limits = Limits {
        timeout: config.daemon.reassembly_timeout,
        ..Limits::default()
    };
    let mut err = std::io::stderr().lock();
    let (summary, read_error) = crate::detect::detect(
        reader,
        &mut pipeline,
        limits,
        &[],
        &mut std::io::sink(),
        &mut crate::scans::Warnings::new(&mut err),
    )?;
    crate::scans::read_outcome(read_error, "calibrate tape", &path, &mut err)?;
    let mut out = Out::stdout();
    let mut measured = false;
    for (i, name) in pipeline.scanner_names().enumerate() {
        let Some(t) = pipeline.tape(i).map(TapeStatusJson::from_tape) else {
            continue;
        };
        measured |= t.source == "configured" || t.faces > 0;
        if a.json {
            out.line(&format!(
                "{{\"scanner\":{},\"tape\":{}}}",
                serde_json::to_string(name)?,
                serde_json::to_string(&t)?
            ))?;
        } else {
            print_tape(&mut out, name, &t)?;
        }
    }
    if !measured {
        eprintln!(
            "dockctl: no mixed-code face in {} scans: the bias is measured on faces whose code has \
             both 0 and 1 bits (5 = 101, 2 = 010 on the example station), paired to a marker, \
             within about 3 m (see docs/markers.md)",
            summary.scans
        );
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}

fn mm(v: f64) -> f64 {
    v * 1000.0
}

fn print_tape(out: &mut Out, name: &str, t: &TapeStatusJson) -> anyhow::Result<()> {
    if t.source == "configured" {
        return out.line(&format!(
            "scanner {name}: tape bias {:.2} mm as configured ([detector] \
             tape_range_correction_m; self-calibration off)",
            mm(t.bias_m)
        ));
    }
    let std = t.std_m.map_or("?".to_string(), |s| format!("{:.2}", mm(s)));
    out.line(&format!(
        "scanner {name}: tape bias {:.2} mm ± {std} mm from {} faces ({}, {})",
        mm(t.bias_m),
        t.faces,
        if t.converged {
            "converged"
        } else {
            "not converged"
        },
        if t.applied {
            "applied"
        } else {
            "not applied: not told apart from 0"
        }
    ))?;
    for b in t.bins.iter().filter(|b| b.faces > 0) {
        let std = b.std_m.map_or("?".to_string(), |s| format!("{:.2}", mm(s)));
        out.line(&format!(
            "  incidence {:>2}–{:<2}°  {:.2} mm ± {std} mm  ({} faces)",
            b.incidence_deg[0],
            b.incidence_deg[1],
            mm(b.bias_m),
            b.faces
        ))?;
    }
    Ok(())
}
