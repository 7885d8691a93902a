//! `dockctl plot` on the fake scanner's fixtures: the picture names what detect found.

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn out_path(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("dockctl-plot-{}-{name}.svg", std::process::id()))
}

fn plot(fixture: &str, extra: &[&str], out: &Path) -> std::process::Output {
    let dir = root().join("fixtures").join(fixture);
    Command::new(env!("CARGO_BIN_EXE_dockctl"))
        .arg("plot")
        .arg("--config")
        .arg(dir.join("dockd.toml"))
        .arg(dir.join("capture.pcap"))
        .args(extra)
        .arg("-o")
        .arg(out)
        .output()
        .expect("dockctl runs")
}

#[test]
fn both_legs_plot_shows_markers_bits_station_and_dock() {
    let out = out_path("both");
    let o = plot("both-legs", &[], &out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let svg = std::fs::read_to_string(&out).expect("svg written");
    std::fs::remove_file(&out).ok();
    assert!(
        svg.starts_with("<svg") || svg.contains("<svg"),
        "not an SVG"
    );
    // The paper's station: both legs named, every face's bits and code, station and dock.
    for needle in [
        "AS1/left",
        "AS1/right",
        "111 = 7",
        "101 = 5",
        "010 = 2",
        "dock",
        "AS1 (rms",
    ] {
        assert!(svg.contains(needle), "missing {needle:?}");
    }
    // Scale bar and legend.
    let bars = [
        "5 cm", "10 cm", "20 cm", "25 cm", "50 cm", "1 m", "2 m", "5 m", "10 m",
    ];
    assert!(bars.iter().any(|b| svg.contains(b)), "no scale bar label");
    assert!(svg.contains("reflectivity (raw)"));
}

#[test]
fn scan_index_selects_a_line_and_a_missing_one_is_an_error() {
    let out = out_path("first");
    let o = plot("both-legs", &["--scan", "0"], &out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("detect line 0"));
    std::fs::remove_file(&out).ok();
    let o = plot("both-legs", &["--scan", "100000"], &out);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("no detect line 100000"), "{err}");
    assert!(!out.exists(), "no file for a failed plot");
}

#[test]
fn clutter_without_station_still_plots() {
    let out = out_path("clutter");
    let o = plot("clutter-bait", &[], &out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let svg = std::fs::read_to_string(&out).expect("svg written");
    std::fs::remove_file(&out).ok();
    assert!(svg.contains("points,"));
}
