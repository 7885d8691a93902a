//! `host_time` on a live daemon: the test is the scanner. It stamps its scans on a clock of its
//! own (the scene's date, so days away from the host's), one every [`PACE`], and sends each
//! scan's datagrams [`DATAGRAM_GAP`] apart beginning [`SEND_DELAY`] after the scan's last
//! beam, as fake-scanner's schedule does. The last beam's true instant on the host clock is
//! therefore the scheduled first send less [`SEND_DELAY`]. Once the daemon's clock filter is
//! locked, every line's `host_time` lies no earlier than that truth less the reported bound,
//! and no later than the scan's last datagram left plus the bound.

use std::time::{Duration, Instant, SystemTime};

use dock_api::clock::{BLOCK, LOCK_BLOCKS, UNLOCKED_MIN_BOUND_S, host_time_ns, unix_ns};
use fake_scanner::synth::{DATAGRAM_GAP, SEND_DELAY};
use serde_json::json;
use sick_proto::wire::data_header::field;
use sick_proto::wire::datagram::HEADER_LEN;

use crate::daemon::{Client, PACE, PATIENCE, both_legs, loopback, start, wait_status};

/// Scans sent: enough to lock ([`LOCK_BLOCKS`] × [`BLOCK`]), then as many again for the filter
/// to settle, then the scans checked against the bound it reports at the end.
const SCANS: usize = 128;

/// Byte range of the identification in the datagram header (sick-protocol.md §1).
const IDENTIFICATION: std::ops::Range<usize> = 12..16;

/// The datagrams of scan k: the rendered frames in turn, each with identification, sequence
/// and scan number `first + k` and the device stamp `base_ms + k × PACE`.
fn scans(first: u32, base_ms: u64) -> Vec<Vec<Vec<u8>>> {
    let (_, frames) = both_legs();
    (0..SCANS)
        .map(|k| {
            let f = &frames[k % frames.len()];
            let n = first + k as u32;
            let (days, ms) =
                sick_proto::unix_ms_to_stamp(base_ms + k as u64 * PACE.as_millis() as u64);
            f.datagrams
                .iter()
                .enumerate()
                .map(|(i, d)| {
                    let mut p = d.payload.clone();
                    p[IDENTIFICATION].copy_from_slice(&n.to_le_bytes());
                    if i == 0 {
                        let h = HEADER_LEN;
                        p[h + field::SEQUENCE..][..4].copy_from_slice(&n.to_le_bytes());
                        p[h + field::SCAN_NUMBER..][..4].copy_from_slice(&n.to_le_bytes());
                        p[h + field::DATE_DAYS..][..2].copy_from_slice(&days.to_le_bytes());
                        p[h + field::TIME_MS..][..4].copy_from_slice(&ms.to_le_bytes());
                    }
                    p
                })
                .collect()
        })
        .collect()
}

/// Sends the scans on schedule from a blocking thread; per scan, the truth of its last beam and
/// when its last datagram had left, both on the host's wall clock (ns).
fn send(to: std::net::SocketAddr, scans: Vec<Vec<Vec<u8>>>) -> Vec<(i64, i64)> {
    let sock = std::net::UdpSocket::bind("127.0.0.1:0").expect("udp bind");
    let start = Instant::now() + Duration::from_millis(20);
    let mut out = Vec::with_capacity(scans.len());
    for (k, ds) in scans.iter().enumerate() {
        let at = start + PACE * k as u32;
        let mut truth = 0;
        for (i, d) in ds.iter().enumerate() {
            fake_scanner::replay::sleep_until(at + DATAGRAM_GAP * i as u32);
            if i == 0 {
                // The scheduled first send on the wall clock (read together with the monotonic
                // clock, so a slewing wall clock does not matter).
                let (now, wall) = (Instant::now(), SystemTime::now());
                truth = unix_ns(wall - now.saturating_duration_since(at) - SEND_DELAY);
            }
            sock.send_to(d, to).expect("udp send");
        }
        out.push((truth, unix_ns(SystemTime::now())));
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn host_time_lies_within_the_reported_bound_of_the_datagrams_send_times() {
    let (sc, frames) = both_legs();
    let d = start(&loopback(&sc.config_text)).await;
    let mut c = Client::connect(d.api).await;
    c.result("subscribe", json!({"topics": ["scans"]})).await;
    let p = &frames[0].datagrams[0].payload[HEADER_LEN..];
    let days = u16::from_le_bytes([p[field::DATE_DAYS], p[field::DATE_DAYS + 1]]);
    let ms = u32::from_le_bytes(p[field::TIME_MS..][..4].try_into().unwrap());
    let first = 7_000u32;
    let to = d.udp[0];
    let data = scans(first, sick_proto::stamp_to_unix_ms(days, ms));
    let sender = tokio::task::spawn_blocking(move || send(to, data));

    let mut lines = Vec::new();
    let deadline = tokio::time::Instant::now() + PATIENCE;
    while tokio::time::Instant::now() < deadline {
        let v = c.line().await;
        if v["method"] == "scan" {
            let n = v["params"]["scan_number"].as_u64().unwrap() as usize - first as usize;
            lines.push((n, v["params"]["host_time"].as_str().map(String::from)));
            if n + 1 == SCANS {
                break;
            }
        }
    }
    let sent = sender.await.expect("sender");
    let s = wait_status(&mut c, "the clock locked", |s| {
        s["scanners"][0]["clock"]["locked"] == json!(true)
    })
    .await;
    let clock = &s["scanners"][0]["clock"];
    let bound_us = clock["error_bound_us"]
        .as_f64()
        .expect("a bound when locked");
    assert_eq!(clock["relocks"], json!(0), "{clock}");
    assert!(
        clock["samples"].as_u64().unwrap() + clock["outliers"].as_u64().unwrap()
            >= (SCANS - 2) as u64,
        "{clock}"
    );
    // Of use: a few milliseconds at worst, even with the sender's and the daemon's wake-ups
    // late on a loaded machine (tens of microseconds on an idle one).
    assert!(bound_us < 3000.0, "{clock}");
    let bound_ns = (bound_us * 1e3) as i64;
    let lock = LOCK_BLOCKS as usize * BLOCK;
    // `status` reports the bound now; lines stamped just after the lock had a wider one (their
    // drift rested on a few blocks), so the check against this bound starts once the filter has
    // seen as many blocks again.
    let settled = 2 * lock;
    let mut checked = 0;
    // Before the lock the lines carry host_time too (the ROS 2 bridge publishes from the first
    // scan), within the larger bound of the estimate before the lock: at least
    // UNLOCKED_MIN_BOUND_S, which is what is checked here.
    let early_ns = (UNLOCKED_MIN_BOUND_S * 1e9) as i64;
    // A scan held back by the filter has no host_time: on a loaded machine the sender (or the
    // daemon) may stall past MAX_DELAY_NS, and the scans late by more than that are outliers,
    // counted; none may be missing otherwise.
    let outliers = clock["outliers"].as_u64().expect("outliers");
    let mut missing = 0;
    for (n, host_time) in &lines {
        let Some(host_time) = host_time.as_deref() else {
            missing += 1;
            assert!(missing <= outliers, "scan {n} has no host_time: {clock}");
            continue;
        };
        if *n < lock - 1 {
            let (truth, last_sent) = sent[*n];
            let (lo, hi) = (
                host_time_ns(truth - early_ns),
                host_time_ns(last_sent + early_ns),
            );
            assert!(
                lo.as_str() <= host_time && host_time <= hi.as_str(),
                "scan {n} before the lock: host_time {host_time} outside [{lo}, {hi}]"
            );
        }
        if *n < settled {
            continue;
        }
        let (truth, last_sent) = sent[*n];
        // Same format and width: the strings order as the instants do.
        let (lo, hi) = (
            host_time_ns(truth - bound_ns),
            host_time_ns(last_sent + bound_ns),
        );
        assert!(
            lo.as_str() <= host_time && host_time <= hi.as_str(),
            "scan {n}: host_time {host_time} outside [{lo}, {hi}] (truth {}, bound {bound_us} µs)",
            host_time_ns(truth)
        );
        checked += 1;
    }
    assert!(
        checked + missing as usize >= SCANS - settled - 4,
        "only {checked} lines checked, {missing} without host_time"
    );
    d.stop().await;
}
