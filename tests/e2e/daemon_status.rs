//! `status` while a scanner streams: what it says of the source lock follows the datagrams.

use std::time::Duration;

use serde_json::json;

use crate::daemon::{Client, both_legs, cycled, loopback, send_scans, start, wait_status};

/// The microScan3's scan period: 33 Hz.
const PERIOD: Duration = Duration::from_millis(30);

/// `source.last_seen_ms` is the age of the locked sender's latest datagram at the time of the
/// request: while scans come every 30 ms it stays under 100 ms however long ago the lock was
/// taken (it is not the time since the lock).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn last_seen_is_the_age_of_the_latest_datagram_while_streaming() {
    let d = start(&loopback(&both_legs().0.config_text)).await;
    let mut c = Client::connect(d.api).await;
    // 80 scans at 33 Hz: 2.4 s of streaming from one sender.
    let scans: Vec<_> = cycled(&both_legs().1, 80, 9000)
        .into_iter()
        .filter(|(scanner, _)| *scanner == 0)
        .collect();
    let udp = d.udp.clone();
    let sender = tokio::spawn(async move { send_scans(&udp, &scans, PERIOD).await });
    let front = |s: &serde_json::Value| s["scanners"][0]["source"].clone();
    wait_status(&mut c, "the front scanner's source lock", |s| {
        front(s)["locked_ms"].is_u64()
    })
    .await;
    // Well after the lock was taken: from 0.5 s on, one request every 100 ms.
    tokio::time::sleep(Duration::from_millis(500)).await;
    let mut seen = Vec::new();
    for _ in 0..8 {
        let s = c.result("status", json!({})).await;
        let src = front(&s);
        assert!(src["locked_ms"].as_u64().unwrap() >= 500, "{src}");
        seen.push(src["last_seen_ms"].as_u64().expect("last_seen_ms"));
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    sender.await.unwrap();
    seen.sort_unstable();
    // The median: a loaded machine may delay one scan of the sender, not most of them.
    assert!(seen[seen.len() / 2] < 100, "last_seen_ms {seen:?}");
    assert!(seen[seen.len() - 1] < 500, "last_seen_ms {seen:?}");
    d.stop().await;
}
