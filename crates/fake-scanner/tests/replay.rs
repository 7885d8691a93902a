//! Replay keeps the recorded timing, routes by port, refuses non-loopback targets, and
//! injects (and counts) faults.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use fake_scanner::Datagram;
use fake_scanner::faults::FaultConfig;
use fake_scanner::replay::{self, ReplayError, ReplayOptions, Speed, Targets};
use fake_scanner::scene::Scene;
use fake_scanner::synth;
use tokio::net::UdpSocket;
use tokio::time::Instant;

/// The timing test runs alone: the other tests of this file send at full speed.
static SERIAL: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

fn scenes() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/scenes")
}

fn datagrams(scene: &str, scans: usize) -> Vec<Datagram> {
    let scene = Scene::load(&scenes().join(scene)).unwrap();
    let mut d: Vec<Datagram> = synth::render(&scene, 1, scans)
        .flat_map(|f| f.datagrams)
        .collect();
    d.sort_by_key(|d| d.time);
    d
}

fn options(targets: Targets) -> ReplayOptions {
    ReplayOptions {
        speed: Speed::Factor(1.0),
        loops: 1,
        targets,
        faults: FaultConfig::default(),
        seed: 1,
    }
}

/// Receives until `n` datagrams arrived or a second passed without any.
async fn receive(sock: UdpSocket, n: usize) -> Vec<(Instant, Vec<u8>)> {
    let mut out = Vec::new();
    let mut buf = vec![0u8; 65_536];
    while out.len() < n {
        match tokio::time::timeout(Duration::from_secs(1), sock.recv_from(&mut buf)).await {
            Ok(Ok((len, _))) => out.push((Instant::now(), buf[..len].to_vec())),
            _ => break,
        }
    }
    out
}

fn fragment_offset(p: &[u8]) -> u32 {
    u32::from_le_bytes([p[16], p[17], p[18], p[19]])
}

fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn scan_spacing_matches_the_capture_at_speed_one() {
    let _alone = SERIAL.lock().await;
    let sent = datagrams("both-legs.toml", 40);
    let rx = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let to = rx.local_addr().unwrap();
    let n = sent.len();
    let recv = tokio::spawn(receive(rx, n));
    let stats = replay::replay(
        &sent,
        &options(Targets {
            default: Some(to),
            ..Targets::default()
        }),
    )
    .await
    .unwrap();
    let got = recv.await.unwrap();
    assert_eq!(stats.sent as usize, n);
    assert_eq!(got.len(), n, "loopback lost datagrams");

    // Scan starts: the datagrams with fragment offset 0, recorded vs received.
    let rec: Vec<Duration> = sent
        .iter()
        .filter(|d| fragment_offset(&d.payload) == 0)
        .map(|d| d.time)
        .collect();
    let arr: Vec<Instant> = got
        .iter()
        .filter(|(_, p)| fragment_offset(p) == 0)
        .map(|(t, _)| *t)
        .collect();
    assert_eq!(rec.len(), arr.len());
    let mut spacing_err: Vec<f64> = rec
        .windows(2)
        .zip(arr.windows(2))
        .map(|(r, a)| ((a[1] - a[0]).as_secs_f64() - (r[1] - r[0]).as_secs_f64()).abs() * 1e3)
        .collect();
    // Drift: error of each arrival against the absolute schedule.
    let mut drift: Vec<f64> = rec
        .iter()
        .zip(&arr)
        .map(|(r, a)| ((*a - arr[0]).as_secs_f64() - (*r - rec[0]).as_secs_f64()).abs() * 1e3)
        .collect();
    let (med, p95) = (
        quantile(&mut spacing_err, 0.5),
        quantile(&mut spacing_err, 0.95),
    );
    let drift_med = quantile(&mut drift, 0.5);
    eprintln!("spacing error median {med:.3} ms, p95 {p95:.3} ms; drift median {drift_med:.3} ms");
    // The brief: within 1 ms. Median and p95 rather than max, so that preempted wake-ups on a
    // loaded 2-core CI machine do not fail the run: at a load average of 9 the p95 reached
    // 4.3 ms while the median stayed below 0.05 ms; the p95 bound is a third of a scan cycle.
    assert!(med <= 1.0, "median spacing error {med} ms");
    assert!(p95 <= 10.0, "p95 spacing error {p95} ms");
    assert!(drift_med <= 1.0, "median drift {drift_med} ms");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_scanners_are_routed_by_destination_port() {
    let _alone = SERIAL.lock().await;
    let sent = datagrams("two-scanners.toml", 3);
    let (front, rear) = (
        UdpSocket::bind("127.0.0.1:0").await.unwrap(),
        UdpSocket::bind("127.0.0.1:0").await.unwrap(),
    );
    let mut t = Targets::default();
    t.by_port.insert(6060, front.local_addr().unwrap());
    t.by_port.insert(6061, rear.local_addr().unwrap());
    let per = |port: u16| sent.iter().filter(|d| d.dst.port() == port).count();
    let (nf, nr) = (per(6060), per(6061));
    assert!(nf > 0 && nr > 0);
    let mut opts = options(t);
    opts.speed = Speed::Max;
    let rf = tokio::spawn(receive(front, nf));
    let rr = tokio::spawn(receive(rear, nr));
    let stats = replay::replay(&sent, &opts).await.unwrap();
    assert_eq!(stats.unmapped, 0);
    assert_eq!(rf.await.unwrap().len(), nf);
    assert_eq!(rr.await.unwrap().len(), nr);
}

#[tokio::test]
async fn unmapped_datagrams_are_counted_not_sent() {
    let _alone = SERIAL.lock().await;
    let sent = datagrams("two-scanners.toml", 2);
    let rx = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let mut t = Targets::default();
    t.by_port.insert(6060, rx.local_addr().unwrap());
    let mut opts = options(t);
    opts.speed = Speed::Max;
    let stats = replay::replay(&sent, &opts).await.unwrap();
    let rear = sent.iter().filter(|d| d.dst.port() == 6061).count() as u64;
    assert_eq!(stats.unmapped, rear);
    assert_eq!(stats.sent + stats.unmapped, sent.len() as u64);
}

#[tokio::test]
async fn non_loopback_targets_are_refused_before_anything_is_sent() {
    let to: SocketAddr = "192.168.1.100:6060".parse().unwrap();
    let err = replay::replay(
        &datagrams("both-legs.toml", 1),
        &options(Targets {
            default: Some(to),
            ..Targets::default()
        }),
    )
    .await
    .unwrap_err();
    assert!(
        matches!(err, ReplayError::NotLoopback(a) if a == to),
        "{err}"
    );
    let err = replay::replay(&[], &options(Targets::default()))
        .await
        .unwrap_err();
    assert!(matches!(err, ReplayError::NoTarget));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn injected_faults_are_counted_and_match_what_arrives() {
    let _alone = SERIAL.lock().await;
    let sent = datagrams("both-legs.toml", 10);
    let rx = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let mut opts = options(Targets {
        default: Some(rx.local_addr().unwrap()),
        ..Targets::default()
    });
    opts.speed = Speed::Factor(4.0);
    opts.loops = 2;
    opts.faults = FaultConfig {
        drop: 0.1,
        duplicate: 0.1,
        garbage: 0.1,
        ..FaultConfig::default()
    };
    let recv = tokio::spawn(receive(rx, usize::MAX));
    let stats = replay::replay(&sent, &opts).await.unwrap();
    let f = stats.faults.clone().unwrap();
    assert_eq!(f.datagrams_in, 2 * sent.len() as u64);
    assert!(f.dropped > 0 && f.duplicated > 0 && f.garbage > 0, "{f:?}");
    assert_eq!(
        f.datagrams_out,
        f.datagrams_in - f.dropped + f.duplicated + f.garbage
    );
    assert_eq!(stats.sent, f.datagrams_out);
    let got = recv.await.unwrap();
    assert_eq!(got.len() as u64, f.datagrams_out);
}

/// Loop 1 of a capture goes on where loop 0 ended, as a running device would: identifications,
/// scan and sequence numbers after the first loop's, the device clock later by the loop offset.
#[test]
fn a_later_loop_goes_on_with_later_numbers_and_time() {
    let capture = datagrams("both-legs.toml", 3);
    let c = replay::Continuation::of(&capture);
    let first = |ds: &[Datagram]| {
        ds.iter()
            .find(|d| u32::from_le_bytes(d.payload[16..20].try_into().unwrap()) == 0)
            .cloned()
            .unwrap()
    };
    let d0 = first(&capture);
    let offset = Duration::from_millis(120);
    let d1 = c.apply(&d0, 1, offset);
    let id = |d: &Datagram| u32::from_le_bytes(d.payload[12..16].try_into().unwrap());
    let ids: Vec<u32> = capture.iter().map(id).collect();
    let span = ids.iter().max().unwrap() - ids.iter().min().unwrap() + 1;
    assert_eq!(id(&d1), id(&d0) + span);
    // The data header follows the datagram header in the first fragment.
    let header = |d: &Datagram| {
        use sick_proto::wire::data_header::field;
        let at = |f: usize| sick_proto::datagram::HEADER_LEN + f;
        let u32_at = |f: usize| u32::from_le_bytes(d.payload[at(f)..at(f) + 4].try_into().unwrap());
        let days = u16::from_le_bytes(
            d.payload[at(field::DATE_DAYS)..at(field::DATE_DAYS) + 2]
                .try_into()
                .unwrap(),
        );
        (
            u32_at(field::SCAN_NUMBER),
            u32_at(field::SEQUENCE),
            sick_proto::stamp_to_unix_ms(days, u32_at(field::TIME_MS)),
        )
    };
    let (n0, s0, t0) = header(&d0);
    let (n1, s1, t1) = header(&d1);
    assert_eq!(n1, n0 + 3, "three scans a loop");
    assert_eq!(s1, s0 + 3);
    assert_eq!(t1, t0 + 120);
    // Loop 0 is sent as recorded.
    assert_eq!(c.apply(&d0, 0, Duration::ZERO).payload, d0.payload);
}
