//! The shipped example configurations load and mean what their comments say.

use std::path::PathBuf;

fn repo(path: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(path)
}

#[test]
fn shipped_example_loads_with_the_papers_station() {
    let config = dock_config::load(repo("config/dockd.toml")).unwrap();
    assert_eq!(config.bits, 3);
    assert_eq!(config.scanners.len(), 1);
    let s = &config.stations[0];
    assert_eq!(s.name, "AS1");
    assert_eq!(s.filter_window, 5);
    let codes: Vec<Vec<u32>> = s
        .markers
        .iter()
        .map(|m| m.faces.iter().map(|f| f.code).collect())
        .collect();
    assert_eq!(codes, vec![vec![7, 5], vec![7, 2]]);
    for m in &s.markers {
        for f in &m.faces {
            assert!((f.length() - 0.21).abs() < 1e-12);
        }
    }
    assert!((s.dock.rotation.angle() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
}

#[test]
fn two_scanner_example_has_front_and_rear() {
    let config = dock_config::load(repo("config/two-scanners.toml")).unwrap();
    let names: Vec<&str> = config.scanners.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, ["front", "rear"]);
    let rear = &config.scanners[1].mount.pose;
    assert!((rear.rotation.angle().abs() - std::f64::consts::PI).abs() < 1e-12);
    assert_eq!(config.daemon.fusion_window.as_millis(), 60);
}

#[test]
fn shipped_examples_send_nothing_beyond_loopback() {
    for file in ["config/dockd.toml", "config/two-scanners.toml"] {
        let config = dock_config::load(repo(file)).unwrap();
        assert!(config.api.listen.ip().is_loopback(), "{file}");
        for s in &config.scanners {
            assert!(s.listen.ip().is_loopback(), "{file}: {}", s.name);
            assert!(
                s.cola2.is_none(),
                "{file}: {} would talk to a scanner",
                s.name
            );
            assert!(
                s.source.is_none(),
                "{file}: {} filters on a non-loopback source",
                s.name
            );
        }
    }
}

/// The original example configuration (docs/configuration.md's keys), verbatim: a file written
/// to it keeps loading.
const ORIGINAL_EXAMPLE: &str = r#"[api]
listen = "127.0.0.1:7070"          # TCP JSON API

[[scanner]]
name = "front"
listen = "0.0.0.0:6060"            # UDP address the scanner sends its data output to
source = "192.168.1.10"            # optional: accept datagrams from this address only
mount = { x = 0.40, y = 0.0, yaw_deg = 0.0 }

[scanner.cola2]                     # optional: configure the scanner's data output at start
address = "192.168.1.10:2122"
host = "192.168.1.100"             # the address the scanner shall send to
channel = 0

[codes]
bits = 3                            # bits per face

[[station]]
name = "AS1"
dock = { x = 0.0, y = -0.55, yaw_deg = 90.0 }
filter_window = 5

[[station.marker]]
name = "left"
centre = [-0.60, 0.06]
faces = [
  { code = 7, from = [-0.75, 0.0], to = [-0.54, 0.0] },
  { code = 5, from = [-0.54, 0.0], to = [-0.54, 0.21] },
]

[[station.marker]]
name = "right"
centre = [0.60, 0.06]
faces = [
  { code = 7, from = [0.54, 0.0], to = [0.75, 0.0] },
  { code = 2, from = [0.54, 0.0], to = [0.54, 0.21] },
]
"#;

#[test]
fn the_original_example_loads_unchanged() {
    let c = dock_config::parse(ORIGINAL_EXAMPLE, "original-example.toml").unwrap();
    let s = &c.scanners[0];
    assert_eq!(s.listen, "0.0.0.0:6060".parse().unwrap());
    assert_eq!(s.source, Some("192.168.1.10".parse().unwrap()));
    let cola2 = s.cola2.as_ref().unwrap();
    assert_eq!(cola2.address, "192.168.1.10:2122".parse().unwrap());
    assert_eq!(cola2.host, std::net::Ipv4Addr::new(192, 168, 1, 100));
    assert_eq!(c.stations[0].markers.len(), 2);
    assert_eq!(c.detector, dock_detect::DetectorParams::default());
}

/// docs/configuration.md documents every `[detector]` key with the detector's real default.
#[test]
fn the_documented_detector_defaults_are_the_real_ones() {
    let doc = std::fs::read_to_string(repo("docs/configuration.md")).unwrap();
    let section = doc
        .split("## `[detector]`")
        .nth(1)
        .and_then(|s| s.split("\n## ").next())
        .expect("a [detector] section");
    let mut documented = Vec::new();
    for row in section.lines().filter(|l| l.starts_with("| `")) {
        let cells: Vec<&str> = row.split(" | ").collect();
        let key = cells[0].trim_start_matches("| `").trim_end_matches('`');
        let default = cells[2].trim().trim_matches('`');
        documented.push(format!("{key} = {default}"));
    }
    // Each documented default, as TOML, must give the default parameters back.
    let text = format!("[detector]\n{}\n", documented.join("\n"));
    let defaults = dock_detect::DetectorParams::default();
    let config = std::fs::read_to_string(repo("config/dockd.toml"))
        .unwrap()
        .replace("[codes]", &format!("{text}\n[codes]"));
    let parsed = dock_config::parse(&config, "docs").unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(
        parsed.detector, defaults,
        "docs/configuration.md [detector] defaults drifted"
    );
    let debug = format!("{defaults:?}");
    let fields = debug.matches(": ").count();
    assert_eq!(
        documented.len(),
        fields,
        "every field documented once: {documented:?}"
    );
}
