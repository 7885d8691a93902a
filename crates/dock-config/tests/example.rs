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
