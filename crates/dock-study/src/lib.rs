//! Measured, reproducible numbers about the dockd detector, on the fake scanner's scenes.
//!
//! - [`accuracy`]: Monte-Carlo over range, incidence, legs in view and sensor effects; per cell
//!   the detection rate, identity errors, bias and σ of the station pose per scan and after the
//!   moving average, against the Cramér-Rao bound of [`crb`].
//! - [`false_positives`]: clutter and bait scenes (lone coded strips, wrong codes, wrong angles,
//!   wrong lengths, shiny walls, random boxes); counts false markers and false stations.
//! - [`motion`]: stops, starts, ramps, turn-rate changes and pose jumps through the whole
//!   pipeline; errors against scans since the change.
//! - [`charts`]: the SVG figures of `docs/accuracy.md`.
//!
//! Scans are synthesized in-process with `fake_scanner::synth::render` (ray-cast, noise,
//! encoded by `sick_proto`), decoded with `sick_proto::Instance::parse` and turned into the
//! detector's scan by `dock_api::pipeline::to_scan`, so the detector sees exactly the beams
//! `dockctl detect` would see from the same capture.

#![forbid(unsafe_code)]

pub mod accuracy;
pub mod charts;
pub mod crb;
pub mod false_positives;
pub mod motion;
pub mod par;
pub mod stats;
pub mod tape;

use std::path::{Path, PathBuf};

use dock_config::Config;
use dock_detect::{Detector, Mount, ScanFeatures};
use fake_scanner::scene::Scene;
use fake_scanner::synth::Frame;
use sick_proto::Instance;

/// Why a study could not run.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    /// The base scene did not load.
    #[error(transparent)]
    Scene(#[from] fake_scanner::scene::SceneError),
    /// The scene's dockd configuration did not load.
    #[error(transparent)]
    Config(#[from] dock_config::ConfigError),
    /// The detector refused the configuration.
    #[error("the detector refuses the configuration: {0}")]
    Model(#[from] dock_detect::ModelError),
    /// A synthesized instance did not parse (a fake-scanner or sick-proto bug).
    #[error("synthesized scan {scan} does not parse: {source}")]
    Instance {
        /// Index of the scan in its run.
        scan: usize,
        /// The parser's error.
        source: sick_proto::InstanceError,
    },
    /// A synthesized instance was refused by the pipeline (a fake-scanner bug).
    #[error(transparent)]
    Pipeline(#[from] dock_api::pipeline::PipelineError),
    /// The scene has no scanner of this name.
    #[error("scene {scene} has no scanner {name:?}")]
    NoScanner {
        /// The scene.
        scene: String,
        /// The name looked for.
        name: String,
    },
    /// The scene places no station.
    #[error("scene {scene} places no station")]
    NoStation {
        /// The scene.
        scene: String,
    },
}

/// The folder of the fake scanner's scene fixtures (`fixtures/scenes`).
pub fn scenes_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/scenes")
}

/// The workspace root (where `docs/` lives).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A scene with the configuration it names and the detector built from that configuration.
#[derive(Debug, Clone)]
pub struct Setup {
    /// The scene as loaded.
    pub scene: Scene,
    /// The dockd configuration the scene names (station models, mounts, detector tuning).
    pub config: Config,
    /// The detector, exactly as the daemon builds it from `config`.
    pub detector: Detector,
}

impl Setup {
    /// Loads `scene_file` and its configuration.
    pub fn load(scene_file: &Path) -> Result<Setup, StudyError> {
        let scene = Scene::load(scene_file)?;
        let config = dock_config::load(&scene.config_path)?;
        let detector = Detector::new(
            config.detector.clone(),
            config.bits,
            config.stations.clone(),
        )?;
        Ok(Setup {
            scene,
            config,
            detector,
        })
    }

    /// The fake scanner's `both-legs.toml` scene (station AS1, front microScan3).
    pub fn both_legs() -> Result<Setup, StudyError> {
        Setup::load(&scenes_dir().join("both-legs.toml"))
    }

    /// The mount of the configured scanner `name`.
    pub fn mount(&self, name: &str) -> Result<Mount, StudyError> {
        self.config
            .scanners
            .iter()
            .find(|s| s.name == name)
            .map(|s| s.mount.clone())
            .ok_or_else(|| StudyError::NoScanner {
                scene: self.scene.origin.clone(),
                name: name.to_owned(),
            })
    }
}

/// Runs one rendered frame through the same decoding as `dockctl detect` and the detector's
/// per-scan stage.
pub fn frame_features(
    detector: &Detector,
    mount: &Mount,
    frame: &Frame,
    index: usize,
) -> Result<ScanFeatures, StudyError> {
    let instance = Instance::parse(&frame.instance).map_err(|source| StudyError::Instance {
        scan: index,
        source,
    })?;
    let scan = dock_api::pipeline::to_scan(&frame.truth.scanner, &instance)?;
    Ok(detector.scan_features(mount, &scan))
}

/// A 64-bit mix (SplitMix64's finaliser) to derive independent seeds from indices.
pub fn mix_seed(a: u64, b: u64) -> u64 {
    let mut z = a
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(b)
        .wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The write flags both study binaries take: a run only prints unless `--write` asks it to
/// rewrite its section of `docs/accuracy.md` (a run made to look at a number must not change
/// the committed docs).
#[derive(clap::Args, Debug)]
pub struct WriteFlags {
    /// The small size CI runs.
    #[arg(long)]
    pub quick: bool,
    /// Rewrite the study's section of docs/accuracy.md (and its figures in docs/img/); without
    /// it the study only prints. Give it with the documented size (no --quick).
    #[arg(long)]
    pub write: bool,
}
