//! dockd against a CoLa2 peer that behaves like a real scanner rather than like our fake: a
//! minimal TCP responder written here from the literal frames of the protocol notes (§6) and
//! PyCola (`emanueltay/nanoScan_lidar_CoLa2`), using none of our encoders. It
//! - splits every reply over several TCP segments (PyCola reads "fragmented data responses"),
//! - hands out a session id in bytes 10..14 of a bare 'O','A' reply, echoing the request id,
//! - refuses commands that carry another session id ('F','A' 0x22, session unknown id),
//! - closes the connection after the one command of each connection (SICK's drivers open a new
//!   connection per command, so a device need not keep one open for a CloseSession),
//! - answers the first ChangeCommSettings with 'F','A' code 4 (local condition failed, as in
//!   sick_safetyscanners #23/#123) and accepts the next.
//!
//! dockd must report the refusal in `status`, retry, arm, and the data it asked for must flow.
//!
//! Also: real-layout nanoScan3 telegrams through dockd, and the fake scanner answering an
//! outside client (PyCola's literal frames), so the fake is held to the same sources.

use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use fake_scanner::Datagram;
use fake_scanner::serve::{ServeConfig, Source, spawn};
use serde_json::{Value, json};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream, UdpSocket};

use crate::daemon::{Client, PACE, both_legs, cycled, loopback, start, wait_status, with_cola2};

/// Hex text (spaces allowed) to bytes.
fn hex(s: &str) -> Vec<u8> {
    let s: String = s.chars().filter(|c| c.is_ascii_hexdigit()).collect();
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

/// A reply as a device writes it: STX, u32 BE length, hub 0, NoC 0, session, request id,
/// type/mode, payload.
fn reply(session: u32, request_id: u16, cmd: &[u8; 2], payload: &[u8]) -> Vec<u8> {
    let mut f = hex("02020202");
    f.extend_from_slice(&(10 + payload.len() as u32).to_be_bytes());
    f.extend_from_slice(&[0, 0]);
    f.extend_from_slice(&session.to_be_bytes());
    f.extend_from_slice(&request_id.to_be_bytes());
    f.extend_from_slice(cmd);
    f.extend_from_slice(payload);
    f
}

/// 'R','A' with the index echo and a u16 LE length + characters string.
fn string_reply(session: u32, request_id: u16, index: u16, s: &str) -> Vec<u8> {
    let mut p = index.to_le_bytes().to_vec();
    p.extend_from_slice(&(s.len() as u16).to_le_bytes());
    p.extend_from_slice(s.as_bytes());
    reply(session, request_id, b"RA", &p)
}

const TYPE_CODE: &str = "MICS3-CBAZ55ZA1P01";
const SERIAL: &str = "21470000 21470001";
const FIRMWARE: &str = "V1.2.0";

/// One request the responder received.
#[derive(Debug, Clone, PartialEq, Eq)]
struct Seen {
    /// Connection number, from 1.
    conn: u32,
    /// Type and mode, e.g. `*b"RI"`.
    cmd: [u8; 2],
    /// Session id in the request.
    session: u32,
    /// Variable or method index (u16 LE at 18), if any.
    index: Option<u16>,
    /// The whole frame.
    frame: Vec<u8>,
}

#[derive(Default)]
struct PeerState {
    conns: AtomicU32,
    refusals_left: AtomicU32,
    /// Variables answered with 'F','A' 3 (unknown variable index), as a device without them.
    unknown_variables: Mutex<Vec<u16>>,
    log: Mutex<Vec<Seen>>,
    /// Where ChangeCommSettings told us to send, read by hand from the argument bytes.
    told: Mutex<Option<SocketAddrV4>>,
}

/// Reads one request frame, or `None` when the client hung up.
async fn read_frame(s: &mut TcpStream) -> Option<Vec<u8>> {
    let mut head = [0u8; 8];
    s.read_exact(&mut head).await.ok()?;
    assert_eq!(&head[..4], &[2, 2, 2, 2], "dockd sent a frame without STX");
    let len = u32::from_be_bytes([head[4], head[5], head[6], head[7]]) as usize;
    assert!((10..1024).contains(&len), "implausible length {len}");
    let mut rest = vec![0u8; len];
    s.read_exact(&mut rest).await.ok()?;
    let mut f = head.to_vec();
    f.extend_from_slice(&rest);
    Some(f)
}

/// Writes `bytes` in pieces with pauses, so the client sees several TCP segments (with
/// TCP_NODELAY each write leaves at once).
async fn write_segmented(s: &mut TcpStream, bytes: &[u8]) {
    let mut at = 0;
    for cut in [3usize, 9, 17, 21] {
        let cut = cut.min(bytes.len());
        if cut > at {
            let _ = s.write_all(&bytes[at..cut]).await;
            let _ = s.flush().await;
            tokio::time::sleep(Duration::from_millis(3)).await;
            at = cut;
        }
    }
    let _ = s.write_all(&bytes[at..]).await;
    let _ = s.flush().await;
}

async fn serve_connection(mut s: TcpStream, state: Arc<PeerState>) {
    let _ = s.set_nodelay(true);
    let conn = state.conns.fetch_add(1, Ordering::SeqCst) + 1;
    let session = 0x5C00_0000 | conn;
    while let Some(f) = read_frame(&mut s).await {
        let sid = u32::from_be_bytes([f[10], f[11], f[12], f[13]]);
        let rid = u16::from_be_bytes([f[14], f[15]]);
        let cmd = [f[16], f[17]];
        let index = (f.len() >= 20).then(|| u16::from_le_bytes([f[18], f[19]]));
        state.log.lock().unwrap().push(Seen {
            conn,
            cmd,
            session: sid,
            index,
            frame: f.clone(),
        });
        if &cmd == b"OX" {
            write_segmented(&mut s, &reply(session, rid, b"OA", &[])).await;
            continue;
        }
        let answer = if sid != session {
            reply(sid, rid, b"FA", &hex("00 22"))
        } else {
            let unknown =
                index.is_some_and(|i| state.unknown_variables.lock().unwrap().contains(&i));
            match (&cmd, index) {
                (b"RI", _) if unknown => reply(session, rid, b"FA", &hex("00 03")),
                (b"RI", Some(13)) => string_reply(session, rid, 13, TYPE_CODE),
                (b"RI", Some(3)) => string_reply(session, rid, 3, SERIAL),
                (b"RI", Some(4)) => string_reply(session, rid, 4, FIRMWARE),
                (b"RI", _) => reply(session, rid, b"FA", &hex("00 03")),
                (b"MI", Some(0xB0)) if f.len() == 48 => {
                    let refuse = state
                        .refusals_left
                        .fetch_update(Ordering::SeqCst, Ordering::SeqCst, |n| n.checked_sub(1))
                        .is_ok();
                    if refuse {
                        reply(session, rid, b"FA", &hex("00 04"))
                    } else {
                        // Arguments from frame byte 20: host at 8..12 (LE number), port at 12..14.
                        let a = &f[20..];
                        let host = Ipv4Addr::new(a[11], a[10], a[9], a[8]);
                        let port = u16::from_le_bytes([a[12], a[13]]);
                        *state.told.lock().unwrap() = Some(SocketAddrV4::new(host, port));
                        reply(session, rid, b"AI", &hex("B0 00 00 00"))
                    }
                }
                (b"MI", _) => reply(session, rid, b"FA", &hex("00 05")),
                (b"CX", _) => reply(session, rid, b"CA", &[]),
                _ => reply(session, rid, b"FA", &hex("00 0C")),
            }
        };
        write_segmented(&mut s, &answer).await;
        // One command per connection: hang up, as the drivers' devices are used.
        return;
    }
}

async fn spawn_peer(refusals: u32) -> (SocketAddr, Arc<PeerState>, tokio::task::JoinHandle<()>) {
    let listener = TcpListener::bind("127.0.0.1:0").await.expect("bind peer");
    let addr = listener.local_addr().unwrap();
    let state = Arc::new(PeerState::default());
    state.refusals_left.store(refusals, Ordering::SeqCst);
    let st = state.clone();
    let task = tokio::spawn(async move {
        while let Ok((s, _)) = listener.accept().await {
            tokio::spawn(serve_connection(s, st.clone()));
        }
    });
    (addr, state, task)
}

fn cola2(s: &Value) -> &Value {
    &s["scanners"][0]["cola2"]
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dockd_arms_a_scanner_that_refuses_once_and_hangs_up_after_every_command() {
    let (peer, state, peer_task) = spawn_peer(1).await;
    let (sc, _) = both_legs();
    let config = with_cola2(
        &sc.config_text,
        peer,
        "silence_timeout_ms = 5000\nrequest_timeout_ms = 2000\nbackoff_initial_ms = 400\nbackoff_max_ms = 800",
    );
    assert!(config.contains("[scanner.cola2]"), "{config}");
    let d = start(&config).await;
    let mut c = Client::connect(d.api).await;

    // The refusal is in status, as a sentence with the code's meaning, while dockd backs off.
    let s = wait_status(&mut c, "the refusal reported", |s| {
        cola2(s)["state"] == "backing_off" && !cola2(s)["last_error"].is_null()
    })
    .await;
    let err = cola2(&s)["last_error"].as_str().unwrap().to_string();
    assert!(
        err.contains("change comm settings") && err.contains("local condition failed"),
        "{err}"
    );
    assert!(err.contains("0x0004"), "{err}");

    // Then it retries and arms.
    let s = wait_status(&mut c, "armed after the retry", |s| {
        matches!(cola2(s)["state"].as_str(), Some("armed" | "streaming"))
    })
    .await;
    assert_eq!(cola2(&s)["attempts"], json!(2), "{s}");
    assert!(cola2(&s)["last_error"].is_null(), "{s}");
    let dev = &cola2(&s)["device"];
    assert_eq!(dev["type_code"], TYPE_CODE, "{s}");
    assert_eq!(dev["serial"], SERIAL);
    assert_eq!(dev["firmware"], FIRMWARE);
    let told = state.told.lock().unwrap().expect("settings accepted");
    assert_eq!(
        told,
        SocketAddrV4::new(Ipv4Addr::LOCALHOST, d.udp[0].port()),
        "dockd names its bound UDP port"
    );

    // What dockd sent, connection by connection: a session, then one command in it.
    let log = state.log.lock().unwrap().clone();
    let conns = state.conns.load(Ordering::SeqCst);
    assert_eq!(conns, 16, "two attempts of eight commands: {log:#?}");
    let mut commands = Vec::new();
    for conn in 1..=conns {
        let seen: Vec<&Seen> = log.iter().filter(|s| s.conn == conn).collect();
        assert_eq!(seen.len(), 2, "conn {conn}: {seen:#?}");
        // CreateSession: SICK's driver's 23 bytes, request id aside.
        let open = &seen[0].frame;
        let base = hex("02020202 0000000F 00 00 00000000 0001 4F 58 3C 00000001");
        assert_eq!(open.len(), 23, "conn {conn}");
        assert_eq!((&open[..14], &open[16..]), (&base[..14], &base[16..]));
        assert_eq!(
            seen[1].session,
            0x5C00_0000 | conn,
            "session id of conn {conn}"
        );
        commands.push((seen[1].cmd, seen[1].index));
    }
    let attempt = [
        (*b"RI", Some(13)),
        (*b"RI", Some(3)),
        (*b"RI", Some(4)),
        // The rest of the identity: part number, device name, project name, configuration
        // metadata (best effort: an unknown variable is no error).
        (*b"RI", Some(14)),
        (*b"RI", Some(17)),
        (*b"RI", Some(18)),
        (*b"RI", Some(28)),
        (*b"MI", Some(0xB0)),
    ];
    assert_eq!(commands, [attempt, attempt].concat());
    // The accepted ChangeCommSettings: channel 0, enabled, EFI-pro ("ZA" in the type code),
    // host 127.0.0.1 as 01 00 00 7F, every scan, full range, features 0x07.
    let cs = &log.iter().rev().find(|s| s.cmd == *b"MI").unwrap().frame;
    let mut want = hex("02020202 00000028 00 00");
    want.extend_from_slice(&cs[10..16]);
    want.extend_from_slice(&hex("4D 49 B0 00 00 000000 01 00 0000 0100007F"));
    want.extend_from_slice(&d.udp[0].port().to_le_bytes());
    want.extend_from_slice(&hex("0100 00000000 00000000 0700 0000"));
    assert_eq!(cs, &want);

    // The device now sends where it was told; dockd sees the data flow.
    let scans = cycled(&both_legs().1, 40, 7_000);
    let target = SocketAddr::V4(told);
    let sender = tokio::spawn(async move {
        let sock = UdpSocket::bind("127.0.0.1:0").await.expect("udp bind");
        let mut tick = tokio::time::interval(PACE);
        for (_, ds) in &scans {
            tick.tick().await;
            for dgram in ds {
                let _ = sock.send_to(dgram, target).await;
            }
        }
    });
    let s = wait_status(&mut c, "streaming", |s| {
        cola2(s)["state"] == "streaming" && s["scanners"][0]["scans"].as_u64() >= Some(3)
    })
    .await;
    assert_eq!(cola2(&s)["attempts"], json!(2), "{s}");
    sender.abort();
    d.stop().await;
    peer_task.abort();
}

#[test]
fn pr83_device_timestamp_is_formatted_as_the_host_clock_saw_it() {
    // sick_safetyscanners PR #83: date 18071, time 81 588 594 ms, host clock 1624487988.688 s.
    assert_eq!(
        dock_api::json::device_timestamp(18_071, 81_588_594),
        "2021-06-23T22:39:48.594Z"
    );
    // The same instant in Unix milliseconds (1970 → 1972 is 730 days) is 94 ms before the
    // host's stamp: the device stamps when the instance is created, before it is sent.
    let unix_ms = (18_071u64 + 730) * 86_400_000 + 81_588_594;
    assert_eq!(1_624_487_988_688 - unix_ms, 94);
}

/// A real-layout nanoScan3 telegram (kookoo9999/NanoScan3, joelevander10/amrslam): 6812 bytes,
/// GSS@76/16, derived@96/24, measurement@124/6608 (1651 beams), local I/O@6744/64, the gaps
/// filled with 0xEE; PR #83's date and time; beams on a 2 m circle, no tape.
fn nanoscan3_telegram(scan_number: u32) -> Vec<u8> {
    let mut b = vec![0xEEu8; 6812];
    let put16 =
        |b: &mut Vec<u8>, at: usize, v: u16| b[at..at + 2].copy_from_slice(&v.to_le_bytes());
    let put32 =
        |b: &mut Vec<u8>, at: usize, v: u32| b[at..at + 4].copy_from_slice(&v.to_le_bytes());
    b[0..4].copy_from_slice(&[b'R', 1, 3, 0]);
    put32(&mut b, 4, 21_470_000);
    put32(&mut b, 8, 21_470_001);
    b[12..16].fill(0);
    put32(&mut b, 16, scan_number);
    put32(&mut b, 20, scan_number);
    put16(&mut b, 24, 18_071);
    b[26..28].fill(0);
    put32(&mut b, 28, 81_588_594);
    for (k, (off, size)) in [(76, 16), (96, 24), (124, 6608), (0, 0), (0, 0), (6744, 64)]
        .into_iter()
        .enumerate()
    {
        put16(&mut b, 32 + 4 * k, off);
        put16(&mut b, 34 + 4 * k, size);
    }
    b[76..92].copy_from_slice(&[1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0]);
    put16(&mut b, 96, 1);
    put16(&mut b, 98, 1651);
    put16(&mut b, 100, 30);
    put16(&mut b, 102, 0);
    put32(&mut b, 104, (-199_229_440i32) as u32);
    put32(&mut b, 108, 699_050);
    put32(&mut b, 112, 14);
    put32(&mut b, 116, 0);
    put32(&mut b, 124, 1651);
    for i in 0..1651 {
        put16(&mut b, 128 + 4 * i, 2_000);
        b[130 + 4 * i] = 40; // dull wall, far below tape
        b[131 + 4 * i] = 0x01;
    }
    b[6744..6808].fill(0);
    b
}

/// The telegram as the device sends it: ≤ 1436 payload bytes per datagram.
fn nanoscan3_datagrams(identification: u32, telegram: &[u8]) -> Vec<Vec<u8>> {
    telegram
        .chunks(1436)
        .enumerate()
        .map(|(k, chunk)| {
            let mut d = b"MS3 MD\x01\x00".to_vec();
            d.extend_from_slice(&(telegram.len() as u32).to_le_bytes());
            d.extend_from_slice(&identification.to_le_bytes());
            d.extend_from_slice(&((k * 1436) as u32).to_le_bytes());
            d.extend_from_slice(&[0; 4]);
            d.extend_from_slice(chunk);
            d
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dockd_takes_real_layout_nanoscan3_telegrams_out_of_order() {
    let (sc, _) = both_legs();
    let d = start(&loopback(&sc.config_text)).await;
    let mut c = Client::connect(d.api).await;
    c.result("subscribe", json!({"topics": ["scans"]})).await;
    let sock = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    for n in 0..3u32 {
        let ds = nanoscan3_datagrams(500 + n, &nanoscan3_telegram(9_000 + n));
        assert_eq!(
            ds.iter().map(Vec::len).collect::<Vec<_>>(),
            [1460, 1460, 1460, 1460, 1092]
        );
        for k in [3usize, 0, 4, 1, 2] {
            sock.send_to(&ds[k], d.udp[0]).await.unwrap();
        }
        tokio::time::sleep(PACE).await;
    }
    // The scan notifications carry the device's header and its timestamp.
    let mut seen = Vec::new();
    while seen.len() < 3 {
        let v = c.line().await;
        if v["method"] == "scan" {
            let p = &v["params"];
            assert_eq!(p["scanner"], "front", "{v}");
            assert_eq!(p["timestamp"], "2021-06-23T22:39:48.594Z", "{v}");
            assert_eq!(p["stations"], json!([]), "no tape, no station: {v}");
            seen.push(p["scan_number"].as_u64().unwrap());
        }
    }
    assert_eq!(seen, [9_000, 9_001, 9_002]);
    let s = wait_status(&mut c, "three scans counted", |s| {
        s["scanners"][0]["scans"].as_u64() == Some(3)
    })
    .await;
    let front = &s["scanners"][0];
    assert_eq!(front["malformed"], json!(0), "{s}");
    assert_eq!(front["pipeline_errors"], json!(0), "{s}");
    d.stop().await;
}

/// Sends `frame` and reads one reply frame (length from bytes 4..8), as PyCola does.
async fn pycola_exchange(s: &mut TcpStream, frame: &[u8]) -> Vec<u8> {
    s.write_all(frame).await.unwrap();
    let mut head = [0u8; 8];
    tokio::time::timeout(Duration::from_secs(5), s.read_exact(&mut head))
        .await
        .expect("reply in time")
        .expect("reply header");
    assert_eq!(&head[..4], &[2, 2, 2, 2]);
    let len = u32::from_be_bytes([head[4], head[5], head[6], head[7]]) as usize;
    let mut rest = vec![0u8; len];
    s.read_exact(&mut rest).await.unwrap();
    [head.to_vec(), rest].concat()
}

/// One PyCola `make_request`: connect, its 21-byte CreateSession, the command (with the
/// session id read from reply bytes 10..14 spliced in at 10..14), CloseSession with request id
/// 5; returns the command's reply.
async fn pycola_request(addr: SocketAddr, command: &[u8]) -> Vec<u8> {
    let mut s = TcpStream::connect(addr).await.expect("connect");
    let open = pycola_exchange(&mut s, &hex("020202020000000d00000000000000014f581e0000")).await;
    assert_eq!(&open[16..18], b"OA", "{open:02X?}");
    let sid = &open[10..14];
    let mut cmd = command.to_vec();
    cmd[10..14].copy_from_slice(sid);
    let reply = pycola_exchange(&mut s, &cmd).await;
    let mut close = hex("020202020000000a0000");
    close.extend_from_slice(sid);
    close.extend_from_slice(&hex("00054358"));
    let _ = s.write_all(&close).await;
    reply
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn fake_scanner_answers_pycolas_literal_frames() {
    let any = SocketAddrV4::new(Ipv4Addr::LOCALHOST, 1);
    let capture: Vec<Datagram> = (0..50u32)
        .flat_map(|n| {
            nanoscan3_datagrams(n, &nanoscan3_telegram(n))
                .into_iter()
                .map(move |payload| Datagram {
                    time: PACE * n,
                    src: any,
                    dst: any,
                    payload,
                })
        })
        .collect();
    let (sc, _) = both_legs();
    let mut cfg = ServeConfig::new("127.0.0.1:0".parse().unwrap(), Arc::new(sc.clone()));
    cfg.source = Source::Capture(Arc::new(capture));
    let fake = spawn(cfg).await.expect("fake scanner starts");
    let addr = fake.local_addr();

    // Read type code: "020202020000000c0000" + sid + "00015249" + "0d00" (request id 1 again).
    let r = pycola_request(addr, &hex("020202020000000c0000 00000000 00015249 0d00")).await;
    assert_eq!(&r[16..18], b"RA", "{r:02X?}");
    assert_eq!(&r[14..16], &[0, 1], "request id echoed");
    assert_eq!(&r[18..20], &[0x0D, 0x00], "index echoed");
    let n = u16::from_le_bytes([r[20], r[21]]) as usize;
    assert_eq!(r.len(), 22 + n, "{r:02X?}");
    assert!(r[22..].iter().all(|c| c.is_ascii_graphic()), "{r:02X?}");
    // Device status (0x0F): one byte at 20.
    let r = pycola_request(addr, &hex("020202020000000c0000 00000000 00015249 0f00")).await;
    assert_eq!((&r[16..18], r.len()), (&b"RA"[..], 21), "{r:02X?}");
    // An unknown variable: 'F','A' with code 3 at 18..20.
    let r = pycola_request(addr, &hex("020202020000000c0000 00000000 00015249 fefe")).await;
    assert_eq!(&r[16..20], &[b'F', b'A', 0, 3], "{r:02X?}");

    // ChangeCommSettings with PyCola's template and its "3f00" feature mask, to a local socket.
    let rx = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let port = rx.local_addr().unwrap().port();
    let mut cs = hex("02020202000000280000 00000000 00034d49b0000000000001");
    cs.extend_from_slice(&hex("00 0000 0100007F"));
    cs.extend_from_slice(&port.to_le_bytes());
    cs.extend_from_slice(&hex("0100 00000000 00000000 3f00 0000"));
    assert_eq!(cs.len(), 48);
    let r = pycola_request(addr, &cs).await;
    assert_eq!(&r[16..20], &[b'A', b'I', 0xB0, 0x00], "{r:02X?}");
    assert_eq!(
        fake.stats().target,
        Some(SocketAddrV4::new(Ipv4Addr::LOCALHOST, port))
    );
    // Data arrives where PyCola asked.
    let mut buf = vec![0u8; 2048];
    let (n, _) = tokio::time::timeout(Duration::from_secs(5), rx.recv_from(&mut buf))
        .await
        .expect("data output after ChangeCommSettings")
        .unwrap();
    assert_eq!(&buf[..6], b"MS3 MD");
    assert!(n <= 1460, "{n}");
    fake.shutdown().await;
}

/// SICK's drivers never read variable 3 (notes §6.6); a device that does not have it must
/// still be configured, its serial number left unknown.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dockd_arms_a_device_without_a_serial_number_variable() {
    let (peer, state, peer_task) = spawn_peer(0).await;
    state.unknown_variables.lock().unwrap().push(3);
    let (sc, _) = both_legs();
    let config = with_cola2(
        &sc.config_text,
        peer,
        "silence_timeout_ms = 5000\nrequest_timeout_ms = 2000\nbackoff_initial_ms = 100\nbackoff_max_ms = 200",
    );
    let d = start(&config).await;
    let mut c = Client::connect(d.api).await;
    let s = wait_status(&mut c, "armed without a serial number", |s| {
        matches!(cola2(s)["state"].as_str(), Some("armed" | "streaming"))
    })
    .await;
    let dev = &cola2(&s)["device"];
    assert_eq!(dev["type_code"], TYPE_CODE, "{s}");
    assert!(dev["serial"].is_null(), "{s}");
    assert_eq!(dev["firmware"], FIRMWARE, "{s}");
    assert_eq!(
        *state.told.lock().unwrap(),
        Some(SocketAddrV4::new(Ipv4Addr::LOCALHOST, d.udp[0].port()))
    );
    d.stop().await;
    peer_task.abort();
}
