//! The CoLa2 server answers like the device, streams where ChangeCommSettings says, stops and
//! restarts as told, refuses non-loopback hosts, and simulates restarts and silence.

use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4};
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use fake_scanner::scene::Scene;
use fake_scanner::serve::{self, Handle, ServeConfig};
use sick_proto::Instance;
use sick_proto::cola2::{
    CommSettings, ErrorCode, Features, InterfaceType, Reply, ReplyFrame, Request, VariableIndex,
    VariableValue, frame_len,
};
use sick_proto::reassembly::{Limits, Outcome, Reassembler};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpStream, UdpSocket};
use tokio::time::Instant;

fn scene() -> Arc<Scene> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/scenes/both-legs.toml");
    Arc::new(Scene::load(&p).unwrap())
}

async fn server() -> Handle {
    let mut c = ServeConfig::new("127.0.0.1:0".parse().unwrap(), scene());
    c.boot_time = Duration::from_millis(100);
    serve::spawn(c).await.unwrap()
}

async fn read_reply(s: &mut TcpStream) -> ReplyFrame {
    let mut buf = Vec::new();
    let mut chunk = [0u8; 512];
    loop {
        if let Some(n) = frame_len(&buf, 65_536).unwrap() {
            return ReplyFrame::decode(&buf[..n]).unwrap();
        }
        let n = tokio::time::timeout(Duration::from_secs(2), s.read(&mut chunk))
            .await
            .expect("reply timed out")
            .unwrap();
        assert!(n > 0, "connection closed before the reply");
        buf.extend_from_slice(&chunk[..n]);
    }
}

/// Like SICK's driver: connect, open a session, one command, close.
async fn command(addr: SocketAddr, req: Request) -> Reply {
    let mut s = TcpStream::connect(addr).await.unwrap();
    s.write_all(&Request::open_session().encode(0, 1))
        .await
        .unwrap();
    let opened = read_reply(&mut s).await;
    assert_eq!(opened.request_id, 1);
    let sid = opened.session_opened().unwrap();
    s.write_all(&req.encode(sid, 2)).await.unwrap();
    let r = read_reply(&mut s).await;
    assert_eq!((r.session_id, r.request_id), (sid, 2));
    s.write_all(&Request::CloseSession.encode(sid, 3))
        .await
        .unwrap();
    assert_eq!(read_reply(&mut s).await.reply, Reply::SessionClosed);
    r.reply
}

fn settings(host: Ipv4Addr, port: u16, enabled: bool) -> CommSettings {
    CommSettings {
        channel: 0,
        enabled,
        interface_type: InterfaceType::EFI_PRO,
        host,
        port,
        publishing_frequency: 1,
        start_angle: 0,
        end_angle: 0,
        features: Features::DRIVER_ALL,
    }
}

/// Reassembled instances received within `window`: (arrival, bytes).
async fn collect(rx: &UdpSocket, window: Duration) -> Vec<(Instant, Vec<u8>)> {
    let mut r: Reassembler<SocketAddr> = Reassembler::new(Limits::default());
    let end = Instant::now() + window;
    let mut buf = vec![0u8; 65_536];
    let mut out = Vec::new();
    let t0 = Instant::now();
    while let Ok(Ok((n, from))) = tokio::time::timeout_at(end, rx.recv_from(&mut buf)).await {
        if let Outcome::Complete(c) = r.push(from, &buf[..n], t0.elapsed()) {
            out.push((Instant::now(), c.bytes.to_vec()));
        }
    }
    out
}

fn header(bytes: &[u8]) -> (u32, u32) {
    let i = Instance::parse(bytes).unwrap();
    (i.header().scan_number, i.header().sequence)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn answers_the_variables_the_daemon_reads() {
    let h = server().await;
    let a = h.local_addr();
    let read = |i: u16| {
        command(
            a,
            Request::ReadVariable {
                index: VariableIndex(i),
            },
        )
    };
    let value = |r: Reply, i: u16| match r {
        Reply::Variable { index, data } => {
            VariableValue::decode(index, &data).map(|v| (index.0, v))
        }
        other => panic!("variable {i}: {other:?}"),
    };
    let (_, v) = value(read(13).await, 13).unwrap();
    assert_eq!(v.as_str(), Some("MICS3-CBAZ55ZA1P01"));
    let VariableValue::TypeCode(t) = v else {
        panic!()
    };
    assert_eq!(t.range_max_m(), Some(40.0));
    assert_eq!(
        value(read(3).await, 3).unwrap().1.as_str(),
        Some("21470000")
    );
    assert_eq!(value(read(4).await, 4).unwrap().1.as_str(), Some("V1.1.0"));
    assert_eq!(
        value(read(17).await, 17).unwrap().1.as_str(),
        Some("fake-scanner")
    );
    assert!(
        matches!(value(read(15).await, 15).unwrap().1, VariableValue::DeviceStatus(s) if s.0 == 3)
    );
    assert_eq!(
        value(read(18).await, 18).unwrap().1.as_str(),
        Some("dockd test cell")
    );
    assert_eq!(
        read(0x2710).await,
        Reply::Error(ErrorCode::UNKNOWN_VARIABLE)
    );
    h.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn requests_need_an_open_session() {
    let h = server().await;
    let mut s = TcpStream::connect(h.local_addr()).await.unwrap();
    let req = Request::ReadVariable {
        index: VariableIndex::TYPE_CODE,
    };
    s.write_all(&req.encode(0x1234, 7)).await.unwrap();
    let r = read_reply(&mut s).await;
    assert_eq!(r.request_id, 7);
    assert_eq!(r.reply, Reply::Error(ErrorCode::SESSION_UNKNOWN_ID));
    h.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn streams_after_change_comm_settings_and_stops_when_disabled() {
    let h = server().await;
    let rx = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let port = rx.local_addr().unwrap().port();
    let r = command(
        h.local_addr(),
        Request::ChangeCommSettings(settings(Ipv4Addr::LOCALHOST, port, true)),
    )
    .await;
    assert!(
        matches!(r, Reply::MethodReturn { index: 0xB0, .. }),
        "{r:?}"
    );
    let scans = collect(&rx, Duration::from_millis(400)).await;
    assert!(scans.len() >= 6, "only {} scans in 400 ms", scans.len());
    let nums: Vec<u32> = scans.iter().map(|(_, b)| header(b).0).collect();
    assert!(nums.windows(2).all(|w| w[1] == w[0] + 1), "{nums:?}");
    let i = Instance::parse(&scans[0].1).unwrap();
    assert_eq!(i.measurement().unwrap().len(), 2751);

    command(
        h.local_addr(),
        Request::ChangeCommSettings(settings(Ipv4Addr::LOCALHOST, port, false)),
    )
    .await;
    // Let a scan already in flight arrive, then expect silence.
    let _ = collect(&rx, Duration::from_millis(60)).await;
    assert!(collect(&rx, Duration::from_millis(200)).await.is_empty());
    assert_eq!(h.stats().target, None);
    h.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn publishing_frequency_and_features_are_honoured() {
    let h = server().await;
    let rx = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let mut s = settings(Ipv4Addr::LOCALHOST, rx.local_addr().unwrap().port(), true);
    s.publishing_frequency = 2;
    s.features = Features(Features::DERIVED_VALUES.0 | Features::MEASUREMENT_DATA.0);
    command(h.local_addr(), Request::ChangeCommSettings(s)).await;
    let scans = collect(&rx, Duration::from_millis(400)).await;
    assert!(scans.len() >= 3);
    let nums: Vec<u32> = scans.iter().map(|(_, b)| header(b).0).collect();
    assert!(nums.windows(2).all(|w| w[1] == w[0] + 2), "{nums:?}");
    let i = Instance::parse(&scans[0].1).unwrap();
    assert!(i.system_state().is_none() && i.derived().is_some() && i.measurement().is_some());
    h.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn non_loopback_hosts_are_refused() {
    let h = server().await;
    let r = command(
        h.local_addr(),
        Request::ChangeCommSettings(settings(Ipv4Addr::new(192, 168, 1, 9), 6060, true)),
    )
    .await;
    assert_eq!(r, Reply::Error(ErrorCode::LOCAL_CONDITION_FAILED));
    let st = h.stats();
    assert_eq!((st.refused_hosts, st.target, st.scans_sent), (1, None, 0));
    h.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn restart_drops_connections_and_resets_the_counters() {
    let h = server().await;
    let rx = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let port = rx.local_addr().unwrap().port();
    command(
        h.local_addr(),
        Request::ChangeCommSettings(settings(Ipv4Addr::LOCALHOST, port, true)),
    )
    .await;
    // Run long enough that the counters are clearly past what a fresh start reaches below.
    let before = collect(&rx, Duration::from_millis(900)).await;
    let last_before = header(&before.last().unwrap().1).1;
    assert!(last_before > 20, "{last_before}");

    let mut idle = TcpStream::connect(h.local_addr()).await.unwrap();
    tokio::time::sleep(Duration::from_millis(50)).await;
    h.restart();
    let mut b = [0u8; 16];
    let n = tokio::time::timeout(Duration::from_secs(1), idle.read(&mut b))
        .await
        .unwrap();
    assert!(
        matches!(n, Ok(0) | Err(_)),
        "connection survived the restart"
    );
    // The run-time settings are gone: silence until configured again.
    let _ = collect(&rx, Duration::from_millis(60)).await;
    assert!(collect(&rx, Duration::from_millis(150)).await.is_empty());
    command(
        h.local_addr(),
        Request::ChangeCommSettings(settings(Ipv4Addr::LOCALHOST, port, true)),
    )
    .await;
    let after = collect(&rx, Duration::from_millis(250)).await;
    // The device scans from the end of its boot whether or not it sends: about 8 scans
    // (≈ 250 ms) pass unseen before the new settings arrive.
    let (scan, seq) = header(&after[0].1);
    assert!(
        scan == seq && scan < 20 && scan < last_before,
        "counters not reset: {scan}"
    );
    assert_eq!(h.stats().restarts, 1);
    h.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn silence_stops_sending_while_the_scans_go_on() {
    let mut c = ServeConfig::new("127.0.0.1:0".parse().unwrap(), scene());
    let rx = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    c.persistent_target = Some(SocketAddrV4::new(
        Ipv4Addr::LOCALHOST,
        rx.local_addr().unwrap().port(),
    ));
    let h = serve::spawn(c).await.unwrap();
    let first = collect(&rx, Duration::from_millis(200)).await;
    assert!(!first.is_empty(), "persistent target gets no data");
    h.silence(Duration::from_millis(300));
    let during = collect(&rx, Duration::from_millis(250)).await;
    // At most the scans already on their way when the silence began (one, or two when this
    // test's reader lagged behind on a loaded machine).
    assert!(during.len() <= 2, "{} scans during silence", during.len());
    let after = collect(&rx, Duration::from_millis(300)).await;
    assert!(!after.is_empty());
    let seen_last = during.last().unwrap_or(first.last().unwrap());
    let (last, next) = (header(&seen_last.1).0, header(&after[0].1).0);
    // About 300 ms / 30 ms = 10 scans happened unseen; a loaded machine renders fewer of them
    // on time, but the numbers must have gone on.
    assert!(next - last >= 3, "scan numbers {last} → {next}");
    h.shutdown().await;
}
