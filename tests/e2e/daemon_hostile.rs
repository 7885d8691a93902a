//! A hostile network: another sender injecting scans of another scene, stray first fragments
//! from the scanner's own address and port, replayed scans, and the lock that decides whom to
//! believe (dock_api::source_lock, sick_proto::reassembly's eviction). Loopback only; every
//! loop is bounded by a scan count and every wait by `PATIENCE`.

use std::net::SocketAddr;
use std::time::Duration;

use serde_json::{Value, json};
use sick_proto::datagram::HEADER_LEN;
use sick_proto::wire::data_header::field::SCAN_NUMBER;
use tokio::net::UdpSocket;
use tokio::time::{Instant, sleep_until};

use crate::daemon::{Client, PACE, both_legs, cycled, frames, loopback, scene, start, wait_status};

/// [`cycled`] with the scan number in each scan's data header rewritten to `first_scan + k`,
/// so that the stream counts forward like a device's, however few frames were rendered.
fn numbered(n: usize, first_id: u32, first_scan: u32) -> Vec<Vec<Vec<u8>>> {
    cycled(&both_legs().1, n, first_id)
        .into_iter()
        .enumerate()
        .map(|(k, (_, mut ds))| {
            let at = HEADER_LEN + SCAN_NUMBER;
            let n = first_scan.wrapping_add(k as u32).to_le_bytes();
            // The data header opens the instance, so it is in the first fragment.
            ds[0][at..at + 4].copy_from_slice(&n);
            ds
        })
        .collect()
}

async fn send(sock: &UdpSocket, ds: &[Vec<u8>], to: SocketAddr) {
    for d in ds {
        sock.send_to(d, to).await.expect("udp send");
    }
}

fn front(s: &Value) -> &Value {
    &s["scanners"][0]
}

fn count(s: &Value, key: &str) -> u64 {
    front(s)[key]
        .as_u64()
        .unwrap_or_else(|| panic!("{key} in {s}"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn scans_injected_from_another_port_of_the_scanners_address_never_reach_a_station() {
    // The injected scene: the vehicle far off and oblique, so its station pose differs.
    let far = scene("far-oblique.toml");
    let injected: Vec<Vec<Vec<u8>>> = frames(&far, 2)
        .into_iter()
        .map(|f| f.datagrams.into_iter().map(|d| d.payload).collect())
        .collect();
    let d = start(&loopback(&both_legs().0.config_text)).await;
    let mut c = Client::connect(d.api).await;
    let mut watcher = Client::connect(d.api).await;
    watcher
        .result("subscribe", json!({"topics": ["scans"]}))
        .await;
    let real = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let attacker = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    const SCANS: usize = 75; // 3 s at PACE
    let stream = numbered(SCANS, 100, 5000);
    let start_at = Instant::now();
    let mut next_injection = start_at + Duration::from_millis(200);
    let mut injected_datagrams = 0u64;
    for (k, ds) in stream.iter().enumerate() {
        sleep_until(start_at + PACE * k as u32).await;
        send(&real, ds, d.udp[0]).await;
        if Instant::now() >= next_injection {
            // Two scans of the other scene 1 ms apart, once a second.
            for (i, ds) in injected.iter().enumerate() {
                if i > 0 {
                    tokio::time::sleep(Duration::from_millis(1)).await;
                }
                send(&attacker, ds, d.udp[0]).await;
                injected_datagrams += ds.len() as u64;
            }
            next_injection += Duration::from_secs(1);
        }
    }
    assert!(injected_datagrams > 0);
    let s = wait_status(&mut c, "the injection counted", |s| {
        count(s, "rejected_source") == injected_datagrams
    })
    .await;
    let scans = count(&s, "scans");
    assert!(
        scans * 100 >= SCANS as u64 * 95,
        "{scans} of {SCANS} real scans through: {s}"
    );
    assert_eq!(
        front(&s)["source"]["addr"],
        json!(real.local_addr().unwrap().to_string()),
        "{s}"
    );
    assert_eq!(count(&s, "replayed"), 0, "{s}");
    let checked =
        crate::daemon::check_stations("a station from the injected scene", &mut watcher).await;
    assert!(
        checked >= 5,
        "the real stream still gave stations ({checked})"
    );
    d.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stray_first_fragments_from_the_scanner_itself_do_not_starve_the_stream() {
    let d = start(&loopback(&both_legs().0.config_text)).await;
    let mut c = Client::connect(d.api).await;
    let sock = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    const SCANS: usize = 75;
    let stream = numbered(SCANS, 200, 7000);
    // A first fragment of a real scan (a large total length, so it never completes alone).
    let template = stream[0][0].clone();
    let mut rng = 0x9E37_79B9_7F4A_7C15u64;
    let mut random_id = move || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        rng as u32
    };
    let start_at = Instant::now();
    let stray_period = Duration::from_millis(45);
    let (mut k, mut bursts) = (0usize, 0u32);
    let end = start_at + PACE * SCANS as u32;
    // Real scans every PACE and 16 strays every 45 ms, interleaved by time; bounded by both
    // counts.
    while k < SCANS || Instant::now() < end {
        let next_scan = start_at + PACE * k as u32;
        let next_burst = start_at + stray_period * bursts;
        if k < SCANS && next_scan <= next_burst {
            sleep_until(next_scan).await;
            send(&sock, &stream[k], d.udp[0]).await;
            k += 1;
        } else {
            if next_burst >= end {
                break;
            }
            sleep_until(next_burst).await;
            for _ in 0..16 {
                let mut p = template.clone();
                p[12..16].copy_from_slice(&random_id().to_le_bytes());
                sock.send_to(&p, d.udp[0]).await.unwrap();
            }
            bursts += 1;
        }
    }
    assert!(bursts >= 50, "{bursts} bursts");
    let s = wait_status(&mut c, "the strays evicted", |s| count(s, "evicted") > 0).await;
    let scans = count(&s, "scans");
    assert!(
        scans * 100 >= SCANS as u64 * 90,
        "{scans} of {SCANS} real scans through: {s}"
    );
    d.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn old_scans_replayed_by_the_same_sender_are_refused_and_counted() {
    let d = start(&loopback(&both_legs().0.config_text)).await;
    let mut c = Client::connect(d.api).await;
    let sock = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let live = numbered(40, 300, 100);
    for ds in &live[..30] {
        send(&sock, ds, d.udp[0]).await;
        tokio::time::sleep(PACE).await;
    }
    // Scans 100..110 again (fresh identifications, so not duplicates), each followed by a live
    // one: a replay interleaved with the stream.
    let old = numbered(10, 900, 100);
    for (o, l) in old.iter().zip(&live[30..]) {
        send(&sock, o, d.udp[0]).await;
        send(&sock, l, d.udp[0]).await;
        tokio::time::sleep(PACE).await;
    }
    let s = wait_status(&mut c, "every scan counted", |s| {
        count(s, "scans") + count(s, "replayed") == 50
    })
    .await;
    assert_eq!((count(&s, "scans"), count(&s, "replayed")), (40, 10), "{s}");
    d.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_lock_is_released_after_silence_and_a_new_sender_accepted() {
    let text = loopback(&both_legs().0.config_text).replacen(
        "name = \"front\"",
        "name = \"front\"\nsource_release_ms = 300",
        1,
    );
    let d = start(&text).await;
    let mut c = Client::connect(d.api).await;
    let a = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let b = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let (a_addr, b_addr) = (a.local_addr().unwrap(), b.local_addr().unwrap());
    let stream = numbered(16, 400, 1000);
    for ds in &stream[..5] {
        send(&a, ds, d.udp[0]).await;
        tokio::time::sleep(PACE).await;
    }
    let a_last = Instant::now() - PACE;
    let s = wait_status(&mut c, "locked onto a", |s| count(s, "scans") == 5).await;
    assert_eq!(
        front(&s)["source"]["addr"],
        json!(a_addr.to_string()),
        "{s}"
    );
    assert!(front(&s)["source"]["serial"].is_u64(), "{s}");
    // b while a is live: refused.
    let per_scan = stream[5].len() as u64;
    send(&b, &stream[5], d.udp[0]).await;
    let s = wait_status(&mut c, "b refused", |s| {
        count(s, "rejected_source") == per_scan
    })
    .await;
    assert_eq!(count(&s, "scans"), 5, "{s}");
    // a falls silent: the lock goes by itself (the expiry tick) after 300 ms.
    let s = wait_status(&mut c, "lock released", |s| front(s)["source"].is_null()).await;
    assert!(a_last.elapsed() >= Duration::from_millis(300), "{s}");
    // Now b takes the lock, and a is the stranger.
    for ds in &stream[6..11] {
        send(&b, ds, d.udp[0]).await;
        tokio::time::sleep(PACE).await;
    }
    let s = wait_status(&mut c, "locked onto b", |s| count(s, "scans") == 10).await;
    assert_eq!(
        front(&s)["source"]["addr"],
        json!(b_addr.to_string()),
        "{s}"
    );
    send(&a, &stream[11], d.udp[0]).await;
    wait_status(&mut c, "a refused", |s| {
        count(s, "rejected_source") == 2 * per_scan
    })
    .await;
    d.stop().await;
}
