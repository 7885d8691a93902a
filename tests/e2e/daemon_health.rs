//! Scanner health end to end: a scene whose scanner reports a contamination warning (and flags
//! a sector of beams) from a known scan on and clears it later. `status` shows the warning
//! exactly from that scan to the clearing one, `/metrics` has the condition at 1 and then 0,
//! the log has one line each way, and `status` subscribers hear of both changes.

use std::io::Write;
use std::path::Path;
use std::sync::{Mutex, OnceLock};
use std::time::Duration;

use fake_scanner::scene::Scene;
use serde_json::{Value, json};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

use crate::daemon::{Client, PATIENCE, cycled, frames, loopback, send_scans, start, wait_status};

/// The scan (0-based, as the scene counts them) that first reports the warning.
const FROM: usize = 6;
/// The first scan that no longer does.
const TO: usize = 14;
/// Scans sent.
const SCANS: usize = 20;
/// The flagged sector of beams.
const BEAMS: [usize; 2] = [100, 220];

/// Everything the daemons of this test process log (a global subscriber, installed once).
static LOGS: Mutex<Vec<u8>> = Mutex::new(Vec::new());

struct LogWriter;

impl Write for LogWriter {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        LOGS.lock()
            .unwrap_or_else(|p| p.into_inner())
            .extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

fn capture_logs() {
    static ONCE: OnceLock<()> = OnceLock::new();
    ONCE.get_or_init(|| {
        let sub = tracing_subscriber::fmt()
            .with_ansi(false)
            .with_writer(|| LogWriter)
            .finish();
        // Another test of this binary may have installed one first: then the lines go there and
        // the count below fails loudly instead of passing quietly.
        let _ = tracing::subscriber::set_global_default(sub);
    });
}

fn logged() -> String {
    String::from_utf8_lossy(&LOGS.lock().unwrap_or_else(|p| p.into_inner())).into_owned()
}

/// `fixtures/scenes/both-legs.toml` with the warning from [`FROM`] to [`TO`].
fn scene() -> Scene {
    let dir = dockd_tests::fixture("scenes");
    let text = std::fs::read_to_string(Path::new(&dir).join("both-legs.toml")).unwrap();
    let text = format!(
        "{text}\n[[condition]]\nname = \"contamination_warning\"\nfrom_scan = {FROM}\n\
         to_scan = {TO}\nbeams = [{}, {}]\n",
        BEAMS[0], BEAMS[1]
    );
    Scene::parse(&text, "both-legs+warning", Path::new(&dir)).expect("scene parses")
}

async fn metrics(http: &str) -> String {
    let mut s = TcpStream::connect(http).await.unwrap();
    s.write_all(b"GET /metrics HTTP/1.1\r\nhost: localhost\r\nconnection: close\r\n\r\n")
        .await
        .unwrap();
    let mut out = Vec::new();
    tokio::time::timeout(PATIENCE, s.read_to_end(&mut out))
        .await
        .expect("metrics answered")
        .unwrap();
    String::from_utf8_lossy(&out).into_owned()
}

fn health(s: &Value) -> &Value {
    &s["scanners"][0]["health"]
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_contamination_warning_shows_from_its_scan_to_the_clearing_one() {
    capture_logs();
    let sc = scene();
    let fr = frames(&sc, SCANS);
    let first = fr[0].truth.scan_number;
    let scans = cycled(&fr, SCANS, 70_000);
    let config = loopback(&sc.config_text).replacen(
        "[codes]",
        "[http]\nlisten = \"127.0.0.1:0\"\n\n[codes]",
        1,
    );
    let d = start(&config).await;
    let mut c = Client::connect(d.api).await;
    let mut notes = Client::connect(d.api).await;
    notes
        .result("subscribe", json!({"topics": ["status"]}))
        .await;
    let s = c.result("status", json!({})).await;
    let http = s["http"]["listen"]
        .as_str()
        .expect("[http] runs")
        .to_string();

    let mut seen_metrics = Vec::new();
    for (k, scan) in scans.chunks(1).enumerate() {
        send_scans(&d.udp, scan, Duration::from_millis(1)).await;
        let want = first + k as u32;
        let s = wait_status(&mut c, "the scan's health", |s| {
            health(s)["scan_number"].as_u64() == Some(u64::from(want))
        })
        .await;
        let h = health(&s);
        let on = (FROM..TO).contains(&k);
        assert_eq!(h["general_system_state"], json!(true), "{h}");
        assert_eq!(h["contamination_warning"], json!(on), "scan {k}: {h}");
        assert_eq!(h["contamination_error"], json!(false), "scan {k}: {h}");
        assert_eq!(h["run_mode"], json!(true), "scan {k}: {h}");
        let flagged = if on { BEAMS[1] - BEAMS[0] } else { 0 };
        assert_eq!(
            h["beams_contamination_warning"],
            json!(flagged),
            "scan {k}: {h}"
        );
        assert_eq!(h["monitoring_case"], json!([1, 0, 0, 0]), "{h}");
        if k == FROM + 2 || k == TO + 2 {
            let m = metrics(&http).await;
            let line =
                "dockd_scanner_condition{scanner=\"front\",condition=\"contamination_warning\"}";
            let value = m
                .lines()
                .find_map(|l| l.strip_prefix(line))
                .unwrap_or_else(|| panic!("{line} missing: {m}"))
                .trim()
                .to_string();
            seen_metrics.push(value);
            assert!(
                m.contains(&format!(
                    "dockd_scanner_beams_flagged{{scanner=\"front\",flag=\"contamination_warning\"}} {flagged}"
                )),
                "{m}"
            );
            assert!(
                m.contains("dockd_scanner_monitoring_case{scanner=\"front\",table=\"1\"} 1"),
                "{m}"
            );
        }
    }
    assert_eq!(seen_metrics, ["1", "0"]);

    // The subscriber heard the warning set and cleared (in order), among the periodic ones.
    let mut states = Vec::new();
    let deadline = tokio::time::Instant::now() + PATIENCE;
    while states.last() != Some(&false) || !states.contains(&true) {
        assert!(
            tokio::time::Instant::now() < deadline,
            "notifications {states:?}"
        );
        let n = tokio::time::timeout(PATIENCE, notes.line())
            .await
            .expect("a notification");
        if n["method"] != "status" {
            continue;
        }
        if let Some(w) = health(&n["params"])["contamination_warning"].as_bool()
            && states.last() != Some(&w)
        {
            states.push(w);
        }
    }
    // A periodic notification before the warning shows it off first, when one came that early.
    if states.first() == Some(&false) {
        states.remove(0);
    }
    assert_eq!(states, [true, false], "{states:?}");
    d.stop().await;

    let logs = logged();
    let lines = |what: &str| {
        logs.lines()
            .filter(|l| l.contains(what) && l.contains("condition=\"contamination_warning\""))
            .count()
    };
    assert_eq!(lines("scanner condition set"), 1, "{logs}");
    assert_eq!(lines("scanner condition cleared"), 1, "{logs}");
}
