//! Every fixture made by fake-scanner reads back with the capture and sick-proto crates,
//! every scan reassembles and agrees with its truth line, tshark (when installed) sees UDP,
//! and regenerating a fixture with the command in fixtures/README.md gives the same bytes.

use std::collections::BTreeMap;
use std::io::Write;
use std::net::SocketAddrV4;
use std::path::{Path, PathBuf};
use std::process::Command;

use fake_scanner::faults::FaultCounts;
use fake_scanner::replay::load_capture;
use fake_scanner::truth::ScanTruth;
use sick_proto::Instance;
use sick_proto::reassembly::{Limits, Outcome, Reassembler};

/// The fixtures this crate makes (folder under fixtures/, scene under fixtures/scenes/).
const FIXTURES: [&str; 11] = [
    "both-legs",
    "one-leg",
    "far-oblique",
    "clutter-bait",
    "bias-mixed",
    "approach",
    "two-scanners",
    "faulted",
    "moving-slow",
    "moving-turn",
    "moving-fast",
];

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn truth(name: &str) -> Vec<ScanTruth> {
    std::fs::read_to_string(root().join("fixtures").join(name).join("truth.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// (source, identification) → the instance bytes, for every scan that reassembles; plus the
/// number of datagrams.
fn reassemble(name: &str) -> (BTreeMap<(SocketAddrV4, u32), Vec<u8>>, usize) {
    let path = root().join("fixtures").join(name).join("capture.pcap");
    let (datagrams, skipped) = load_capture(&path).unwrap();
    assert_eq!(skipped, 0, "{name}: frames that are not UDP");
    let mut r: Reassembler<SocketAddrV4> = Reassembler::new(Limits::default());
    let mut out = BTreeMap::new();
    let t0 = datagrams[0].time;
    for d in &datagrams {
        if let Outcome::Complete(c) = r.push(d.src, &d.payload, d.time - t0) {
            out.insert((c.source, c.identification), c.bytes.to_vec());
        }
    }
    (out, datagrams.len())
}

#[test]
fn every_fixture_reassembles_into_the_scans_of_its_truth() {
    for name in FIXTURES {
        let truth = truth(name);
        let (scans, _) = reassemble(name);
        let faulted = name == "faulted";
        if !faulted {
            assert_eq!(scans.len(), truth.len(), "{name}: scans");
        }
        let mut matched = 0;
        for ((_, id), bytes) in &scans {
            let parsed = Instance::parse(bytes);
            let found = parsed.as_ref().ok().and_then(|inst| {
                truth
                    .iter()
                    .find(|t| t.identification == *id && t.scan_number == inst.header().scan_number)
            });
            let (Ok(inst), Some(t)) = (parsed, found) else {
                // Bit flips can survive reassembly; only the faulted capture may hold those.
                assert!(
                    faulted,
                    "{name}: scan id {id} does not parse or is not in the truth"
                );
                continue;
            };
            matched += 1;
            assert_eq!(inst.header().sequence, t.sequence, "{name}");
            let d = inst.derived().unwrap();
            assert_eq!(usize::from(d.num_beams), inst.measurement().unwrap().len());
            assert!(
                matches!(d.num_beams, 1651 | 2751),
                "{name}: {} beams",
                d.num_beams
            );
        }
        if faulted {
            // 8 datagrams a scan, 3 % each of drop, truncate and corrupt: about half survive.
            assert!(
                matched >= truth.len() / 4 && matched < truth.len(),
                "{name}: {matched} scans"
            );
        }
    }
}

#[test]
fn faulted_fixture_counts_agree_with_the_capture() {
    let text = std::fs::read_to_string(root().join("fixtures/faulted/faults.json")).unwrap();
    let counts: FaultCounts = serde_json::from_str(&text).unwrap();
    let (_, datagrams) = reassemble("faulted");
    assert_eq!(counts.datagrams_out as usize, datagrams);
    assert_eq!(counts.datagrams_in, 160);
    assert_eq!(
        counts.datagrams_out,
        counts.datagrams_in - counts.dropped + counts.duplicated + counts.garbage
    );
    for (k, v) in [
        ("dropped", counts.dropped),
        ("duplicated", counts.duplicated),
        ("reordered", counts.reordered),
        ("corrupted", counts.corrupted),
        ("truncated", counts.truncated),
        ("garbage", counts.garbage),
    ] {
        assert!(v > 0, "faulted fixture injects no {k}");
    }
}

#[test]
fn approach_ends_docked_with_zero_correction() {
    let t = truth("approach");
    let last = &t.last().unwrap().stations[0].correction;
    assert!(
        last.dx.abs() < 1e-9 && last.dy.abs() < 1e-9 && last.dyaw.abs() < 1e-9,
        "{last:?}"
    );
    let first = &t[0].stations[0].correction;
    assert!(first.dx > 0.5, "{first:?}");
}

#[test]
fn pcaps_open_in_tshark_as_udp() {
    if Command::new("tshark").arg("--version").output().is_err() {
        // Written past the test harness's capture, so the skip shows in every run.
        let _ = writeln!(
            std::io::stderr(),
            "SKIPPED pcaps_open_in_tshark_as_udp: tshark is not on PATH"
        );
        return;
    }
    for name in FIXTURES {
        let path = root().join("fixtures").join(name).join("capture.pcap");
        let out = Command::new("tshark")
            .arg("-r")
            .arg(&path)
            .args(["-T", "fields", "-e", "udp.length"])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let lengths: Vec<usize> = String::from_utf8(out.stdout)
            .unwrap()
            .lines()
            .map(|l| l.trim().parse().unwrap_or(0))
            .collect();
        let (datagrams, _) = load_capture(&path).unwrap();
        let expected: Vec<usize> = datagrams.iter().map(|d| d.payload.len() + 8).collect();
        assert_eq!(lengths, expected, "{name}: tshark's UDP lengths");
    }
}

/// Runs the command fixtures/README.md gives for `name` into a scratch folder and compares
/// every file with the committed one.
fn regenerate_and_compare(name: &str) {
    let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("regen-{name}"));
    let _ = std::fs::remove_dir_all(&out);
    let status = Command::new(env!("CARGO_BIN_EXE_fake-scanner"))
        .current_dir(root())
        .args(["synth", &format!("fixtures/scenes/{name}.toml"), "--out"])
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    let committed = root().join("fixtures").join(name);
    let mut files: Vec<_> = std::fs::read_dir(&committed)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    files.sort();
    let mut made: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    made.sort();
    assert_eq!(files, made, "{name}: file list");
    for f in files {
        let (a, b) = (
            std::fs::read(committed.join(&f)).unwrap(),
            std::fs::read(out.join(&f)).unwrap(),
        );
        assert!(
            a == b,
            "{name}/{}: regenerated bytes differ from the committed fixture; rerun the command in fixtures/README.md",
            f.to_string_lossy()
        );
    }
}

#[test]
fn regenerating_both_legs_gives_the_committed_bytes() {
    regenerate_and_compare("both-legs");
}

#[test]
fn regenerating_faulted_gives_the_committed_bytes() {
    regenerate_and_compare("faulted");
}
