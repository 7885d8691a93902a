//! Why was a marker found (or not)? Prints every marker of every scan with the statistics of
//! its faces' sub-faces, so false markers can be told from true ones by what the detector saw.
//!
//! ```sh
//! cargo run --release -p dock-study --example fp_faces -- 1444 1445   # false-positive scenes
//! cargo run --release -p dock-study --example fp_faces -- --scene fixtures/scenes/approach.toml
//! cargo run --release -p dock-study --example fp_faces -- --objects 4004   # what scene 4004 holds
//! ```
//!
//! One line per marker: TRUE or FALSE (against the scene's truth; scenes given with `--scene`
//! print TRUE), the threshold and the scan's tape/paper contrast, the least split of its faces,
//! then per face its code, its split (dimmest 1 minus brightest 0 sub-face as a fraction of the
//! contrast: what `min_bit_contrast` bounds; `inf` when all bits read the same), points,
//! incidence (deg), range (m) and each sub-face's (median, points).

use std::path::PathBuf;

use anyhow::Context;
use clap::Parser;
use dock_detect::code::{Threshold, median, subface_values};
use dock_detect::{Detector, Pose, ScanFeatures};
use dock_study::false_positives::{FpSize, SEED, bait_scene};
use dock_study::{Setup, frame_features, mix_seed};
use fake_scanner::synth::render;

#[derive(Parser, Debug)]
struct Args {
    /// First scene index of the false-positive study.
    first: Option<usize>,
    /// One past the last scene index.
    last: Option<usize>,
    /// Render this fake-scanner scene file instead (its own seed and scan count).
    #[arg(long, conflicts_with_all = ["first", "last", "objects"])]
    scene: Option<PathBuf>,
    /// Print the objects and vehicle pose of this false-positive scene and stop.
    #[arg(long, conflicts_with_all = ["first", "last"])]
    objects: Option<usize>,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    if let Some(path) = &args.scene {
        let setup = Setup::load(path).with_context(|| format!("loading {}", path.display()))?;
        let mount = setup.mount("front")?;
        let scene = &setup.scene;
        for (k, frame) in render(scene, scene.seed, scene.scans).enumerate() {
            let f = frame_features(&setup.detector, &mount, &frame, k)?;
            dump(&setup.detector, &f, Truth::Unknown, &format!("scan {k}"));
        }
        return Ok(());
    }
    let setup = Setup::both_legs()?;
    if let Some(index) = args.objects {
        let bs = bait_scene(&setup, index)?;
        for o in &bs.scene.objects {
            println!("{o:?}");
        }
        println!("vehicle {:?}", bs.scene.vehicle);
        return Ok(());
    }
    let first = args
        .first
        .context("give FIRST LAST, --scene FILE or --objects N")?;
    let last = args.last.unwrap_or(first + 1);
    let mount = setup.mount("front")?;
    let size = FpSize::full();
    for index in first..last {
        let bs = bait_scene(&setup, index)?;
        let seed = mix_seed(SEED ^ 0x5eed, index as u64);
        for (k, frame) in render(&bs.scene, seed, size.scans_per_scene).enumerate() {
            let f = frame_features(&setup.detector, &mount, &frame, k)?;
            let truth = Truth::Known(bs.truth);
            dump(
                &setup.detector,
                &f,
                truth,
                &format!("scene {index} scan {k}"),
            );
        }
    }
    Ok(())
}

/// What the scan is known to show.
#[derive(Clone, Copy)]
enum Truth {
    /// Nothing: every marker counts as true.
    Unknown,
    /// The station frame in base_link, or no station at all.
    Known(Option<Pose>),
}

/// Prints one line per marker of `f`.
fn dump(det: &Detector, f: &ScanFeatures, truth: Truth, label: &str) {
    let p = det.params();
    let (thr, contrast) = match f.threshold {
        Some(Threshold::Value {
            value, contrast, ..
        }) => (value, contrast.unwrap_or(f64::NAN)),
        _ => (f64::NAN, f64::NAN),
    };
    for m in &f.markers {
        let model = &det.stations()[m.station];
        let claimed = &model.markers[m.marker];
        let ok = match truth {
            Truth::Unknown => true,
            Truth::Known(t) => t.is_some_and(|t| {
                (m.centre - t * claimed.centre).norm() <= dock_study::accuracy::IDENTITY_TOL_M
            }),
        };
        let mut least = f64::INFINITY;
        let mut desc = String::new();
        for of in &m.faces {
            let face = &f.faces[of.face];
            let seg = &f.segments[face.segment];
            let mut subs = Vec::new();
            let mut dimmest_one = f64::INFINITY;
            let mut brightest_zero = f64::NEG_INFINITY;
            let mut v = Vec::new();
            for b in 0..det.bits() {
                subface_values(p, &f.points, seg, face.model_length, det.bits(), b, &mut v);
                let med = median(&mut v).unwrap_or(f64::NAN);
                if med > thr {
                    dimmest_one = dimmest_one.min(med);
                } else {
                    brightest_zero = brightest_zero.max(med);
                }
                subs.push(format!("({med:.1}, {})", v.len()));
            }
            let mid = nalgebra::center(&seg.from, &seg.to);
            let v = mid - f.scanner;
            let inc = (seg.line.normal().dot(&v) / v.norm())
                .abs()
                .acos()
                .to_degrees();
            // Faces that read one value only have no split (infinite), as in the detector.
            let norm = (dimmest_one - brightest_zero) / contrast;
            least = least.min(norm);
            desc += &format!(
                " face code {} split {norm:.3} pts {} inc {inc:.0} r {:.2} sub [{}];",
                face.code,
                face.points,
                v.norm(),
                subs.join(", ")
            );
        }
        println!(
            "{} {label} {}/{} thr {thr:.1} contrast {contrast:.1} least split {least:.3}{desc}",
            if ok { "TRUE" } else { "FALSE" },
            model.name,
            claimed.name,
        );
    }
}
