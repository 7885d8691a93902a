//! Writing a synthesized scene to a folder: `capture.pcap`, `truth.jsonl`, `faults.json`
//! (when faults are enabled) and `dockd.toml` (the configuration that fits the capture).

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::faults::{self, FaultConfig, FaultCounts};
use crate::scene::Scene;
use crate::synth;

/// File name of the capture.
pub const CAPTURE_FILE: &str = "capture.pcap";
/// File name of the ground truth.
pub const TRUTH_FILE: &str = "truth.jsonl";
/// File name of the fault counts.
pub const FAULTS_FILE: &str = "faults.json";
/// File name of the matching configuration.
pub const CONFIG_FILE: &str = "dockd.toml";

/// Why writing the output failed.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// A file could not be written.
    #[error("cannot write {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The pcap writer failed.
    #[error("cannot write pcap {path}: {message}")]
    Pcap {
        /// The file.
        path: PathBuf,
        /// What the capture crate said.
        message: String,
    },
    /// The configuration of the scene could not be turned into a matching `dockd.toml`.
    #[error("cannot derive {CONFIG_FILE} from {path}: {message}")]
    Config {
        /// The scene's configuration.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

/// What was written.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Summary {
    /// Scans rendered (all scanners).
    pub scans: usize,
    /// Datagrams in the capture (after faults).
    pub datagrams: usize,
    /// Faults injected, when any were enabled.
    pub faults: Option<FaultCounts>,
}

/// Options of one synthesis run.
#[derive(Clone, Debug)]
pub struct Options {
    /// Noise seed (faults use their own stream of the same seed).
    pub seed: u64,
    /// Scans per scanner.
    pub scans: usize,
    /// Faults to inject (the scene's, possibly overridden on the command line).
    pub faults: FaultConfig,
    /// Also write `dockd.toml`.
    pub write_config: bool,
}

/// Renders `scene` and writes the files into `dir` (created if missing).
pub fn write(scene: &Scene, opts: &Options, dir: &Path) -> Result<Summary, OutputError> {
    let io = |path: &Path| {
        let path = path.to_owned();
        move |source| OutputError::Io { path, source }
    };
    std::fs::create_dir_all(dir).map_err(io(dir))?;

    let mut truth = Vec::new();
    let mut datagrams = Vec::new();
    let mut scans = 0;
    for frame in synth::render(scene, opts.seed, opts.scans) {
        serde_json::to_writer(&mut truth, &frame.truth).map_err(|e| OutputError::Io {
            path: dir.join(TRUTH_FILE),
            source: e.into(),
        })?;
        truth.push(b'\n');
        datagrams.extend(frame.datagrams);
        scans += 1;
    }
    // Scanners send independently; the capture holds their datagrams in time order.
    datagrams.sort_by_key(|d| d.time);
    let fault_counts = if opts.faults.any() {
        let (out, counts) = faults::apply(datagrams, &opts.faults, opts.seed);
        datagrams = out;
        Some(counts)
    } else {
        None
    };

    let truth_path = dir.join(TRUTH_FILE);
    std::fs::write(&truth_path, &truth).map_err(io(&truth_path))?;
    let pcap_path = dir.join(CAPTURE_FILE);
    write_pcap(&pcap_path, &datagrams)?;
    let faults_path = dir.join(FAULTS_FILE);
    match &fault_counts {
        Some(c) => {
            let mut text = serde_json::to_string_pretty(c).unwrap_or_default();
            text.push('\n');
            std::fs::write(&faults_path, text).map_err(io(&faults_path))?;
        }
        // A stale faults.json from an earlier run would lie about this capture.
        None => match std::fs::remove_file(&faults_path) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                return Err(OutputError::Io {
                    path: faults_path,
                    source: e,
                });
            }
            _ => {}
        },
    }
    if opts.write_config {
        let text = matching_config(scene)?;
        let p = dir.join(CONFIG_FILE);
        std::fs::write(&p, text).map_err(io(&p))?;
    }
    Ok(Summary {
        scans,
        datagrams: datagrams.len(),
        faults: fault_counts,
    })
}

/// Writes datagrams as an Ethernet/IPv4/UDP pcap through the capture crate.
pub fn write_pcap(path: &Path, datagrams: &[crate::Datagram]) -> Result<(), OutputError> {
    let pcap_err = |message: String| OutputError::Pcap {
        path: path.to_owned(),
        message,
    };
    let file = std::fs::File::create(path).map_err(|source| OutputError::Io {
        path: path.to_owned(),
        source,
    })?;
    let mut w = capture::PcapUdpWriter::new(std::io::BufWriter::new(file))
        .map_err(|e| pcap_err(e.to_string()))?;
    for d in datagrams {
        w.write(d.time, d.src, d.dst, &d.payload)
            .map_err(|e| pcap_err(e.to_string()))?;
    }
    let mut inner = w.into_inner();
    inner.flush().map_err(|source| OutputError::Io {
        path: path.to_owned(),
        source,
    })
}

/// The scene's configuration, with each scanner listening on 127.0.0.1 at the port its
/// datagrams go to in the capture, without `source` or `cola2`, and without the scanners the
/// scene does not use; checked by parsing it back with `dock_config`.
pub fn matching_config(scene: &Scene) -> Result<String, OutputError> {
    let err = |message: String| OutputError::Config {
        path: scene.config_path.clone(),
        message,
    };
    let mut table: toml::Table = scene
        .config_text
        .parse()
        .map_err(|e: toml::de::Error| err(e.to_string()))?;
    let scanners = table
        .get_mut("scanner")
        .and_then(|v| v.as_array_mut())
        .ok_or_else(|| err("no [[scanner]] array".into()))?;
    scanners.retain(|s| {
        let name = s.get("name").and_then(|n| n.as_str());
        scene.scanners.iter().any(|x| Some(x.name.as_str()) == name)
    });
    for s in scanners.iter_mut() {
        let Some(t) = s.as_table_mut() else { continue };
        let name = t.get("name").and_then(|n| n.as_str()).unwrap_or_default();
        if let Some(sc) = scene.scanners.iter().find(|x| x.name == name) {
            t.insert(
                "listen".into(),
                toml::Value::String(format!("127.0.0.1:{}", sc.dst.port())),
            );
            t.remove("source");
            t.remove("cola2");
        }
    }
    let body = toml::to_string(&table).map_err(|e| err(e.to_string()))?;
    let text = format!(
        "# Made by `fake-scanner synth` from {}: each scanner listens on the UDP port its\n\
         # datagrams go to in capture.pcap, on loopback, without source filter or CoLa2.\n\n{body}",
        Path::new(&scene.origin).file_name().map_or_else(
            || scene.origin.clone(),
            |n| n.to_string_lossy().into_owned()
        )
    );
    dock_config::parse(&text, CONFIG_FILE).map_err(|e| err(e.to_string()))?;
    Ok(text)
}
