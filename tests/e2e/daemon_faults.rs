//! Faults: a faulted stream gives no wrong station, and the counters in `status` match what
//! was injected.

use std::net::{Ipv4Addr, SocketAddrV4};

use fake_scanner::Datagram;
use fake_scanner::faults::{FaultConfig, apply};
use serde_json::json;
use tokio::net::UdpSocket;

use crate::daemon::{Client, PACE, both_legs, cycled, loopback, start, wait_status};

/// AS1 with the front scanner accepting only 127.0.0.1 and the rear one only 192.0.2.1 (a
/// documentation address: nothing is ever sent to it, it only filters), so that anything sent
/// to the rear socket from here is "from another source".
fn config() -> String {
    let text = loopback(&both_legs().0.config_text);
    let text = text.replacen(
        "name = \"front\"",
        "name = \"front\"\nsource = \"127.0.0.1\"",
        1,
    );
    text.replacen(
        "name = \"rear\"",
        "name = \"rear\"\nsource = \"192.0.2.1\"",
        1,
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn counters_match_the_faults_injected_one_by_one() {
    let d = start(&config()).await;
    let mut c = Client::connect(d.api).await;
    let sock = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let (front, rear) = (d.udp[0], d.udp[1]);
    let scans = cycled(&both_legs().1, 10, 7000);
    let per_scan = scans[0].1.len();
    assert!(per_scan >= 4, "a microScan3 scan spans several datagrams");
    let mut sent = 0u64;
    for (k, (_, ds)) in scans.iter().enumerate() {
        for (i, dg) in ds.iter().enumerate() {
            if k == 2 && i == 3 {
                continue; // dropped: scan 2 never completes
            }
            sock.send_to(dg, front).await.unwrap();
            sent += 1;
            if k == 4 && i == 1 {
                sock.send_to(dg, front).await.unwrap(); // duplicated
                sent += 1;
            }
        }
        if k == 6 {
            sock.send_to(&ds[0][..10], front).await.unwrap(); // shorter than a header
            sent += 1;
        }
        tokio::time::sleep(PACE).await;
    }
    for _ in 0..5 {
        sock.send_to(&scans[0].1[0], rear).await.unwrap(); // wrong source for "rear"
    }
    let s = wait_status(&mut c, "every scan accounted for", |s| {
        let f = &s["scanners"][0];
        f["detections"].as_u64() == Some(9)
            && f["incomplete"].as_u64() == Some(1)
            && s["scanners"][1]["datagrams"].as_u64() == Some(5)
    })
    .await;
    let f = &s["scanners"][0];
    assert_eq!(f["datagrams"], json!(sent), "{s}");
    assert_eq!(f["scans"], json!(9));
    assert_eq!(f["duplicates"], json!(1));
    assert_eq!(f["malformed"], json!(1));
    assert_eq!(f["rejected"], json!(0));
    assert_eq!(f["rejected_source"], json!(0));
    assert_eq!(f["dropped"], json!(0));
    let r = &s["scanners"][1];
    assert_eq!(
        (&r["datagrams"], &r["rejected_source"], &r["scans"]),
        (&json!(5), &json!(5), &json!(0))
    );
    d.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_randomly_faulted_stream_gives_no_wrong_station() {
    let (_, fr) = both_legs();
    let d = start(&config()).await;
    let mut c = Client::connect(d.api).await;
    let mut watcher = Client::connect(d.api).await;
    watcher
        .result("subscribe", json!({"topics": ["scans"]}))
        .await;
    // The faults of fixtures/scenes/faulted.toml: 3 % of each kind per datagram.
    let faults = FaultConfig {
        drop: 0.03,
        duplicate: 0.03,
        reorder: 0.03,
        corrupt: 0.03,
        truncate: 0.03,
        garbage: 0.03,
        ..FaultConfig::default()
    };
    let any = SocketAddrV4::new(Ipv4Addr::LOCALHOST, 1);
    const SCANS: usize = 40;
    let stream: Vec<Datagram> = cycled(fr, SCANS, 9000)
        .into_iter()
        .enumerate()
        .flat_map(|(k, (_, ds))| {
            ds.into_iter().map(move |payload| Datagram {
                time: PACE * k as u32,
                src: any,
                dst: any,
                payload,
            })
        })
        .collect();
    let (out, counts) = apply(stream, &faults, 8);
    assert!(counts.dropped + counts.corrupted + counts.truncated + counts.garbage > 0);
    let sock = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let start_at = tokio::time::Instant::now();
    let mut garbage = 0u64;
    for dg in &out {
        tokio::time::sleep_until(start_at + dg.time).await;
        // Garbage comes "from another source": the rear scanner's filter rejects it.
        let to = if dg.src == faults.garbage_src {
            garbage += 1;
            d.udp[1]
        } else {
            d.udp[0]
        };
        sock.send_to(&dg.payload, to).await.unwrap();
    }
    assert_eq!(garbage, counts.garbage);
    let s = wait_status(&mut c, "the stream to be counted", |s| {
        let f = &s["scanners"][0];
        f["datagrams"].as_u64() == Some(counts.datagrams_out - counts.garbage)
            && s["scanners"][1]["datagrams"].as_u64() == Some(counts.garbage)
    })
    .await;
    let f = &s["scanners"][0];
    assert_eq!(
        s["scanners"][1]["rejected_source"],
        json!(counts.garbage),
        "{s}"
    );
    let n = |k: &str| f[k].as_u64().unwrap();
    assert!(n("scans") <= SCANS as u64, "no scan counted twice: {s}");
    assert!(n("duplicates") <= counts.duplicated, "{s} vs {counts:?}");
    // No wrong station: every station reported is where the truth says, within tolerance.
    let checked =
        crate::daemon::check_stations("wrong station from a faulted stream", &mut watcher).await;
    // Every detection was seen and checked (the watcher's queue holds them all), and the
    // stream, faulted as it is, still gave some.
    let s = c.result("status", json!({})).await;
    assert_eq!(json!(checked), s["scanners"][0]["detections"], "{s}");
    assert!(
        checked >= 5,
        "intact scans still gave the station ({checked})"
    );
    d.stop().await;
}
