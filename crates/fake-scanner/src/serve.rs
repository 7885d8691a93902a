//! A CoLa2 TCP server that behaves like the scanner's configuration service, and the UDP data
//! output it then streams.
//!
//! The server answers open/close session, reads of serial number (3), firmware version (4),
//! type code (13), device status (15) and device name (17) — any other variable gets 'F','A'
//! with code 3 (unknown variable index) — and ChangeCommSettings (method 0xB0). After an
//! enabled ChangeCommSettings it streams scans to the host and port it named, every n-th scan
//! as the publishing frequency says, with the blocks the feature mask asks for; a disabled one
//! stops the stream. The whole field of view is always sent (the angle range is ignored).
//!
//! Only loopback destinations are accepted (a rule of the workplace this was built in): a
//! ChangeCommSettings naming any other host is refused with 'F','A' code 4 and a log line.
//!
//! A restart ([`Handle::restart`]) drops every TCP connection, forgets the run-time settings
//! (back to [`ServeConfig::persistent_target`], like a device whose Safety Designer
//! configuration holds the destination), stays dark for [`ServeConfig::boot_time`] and starts
//! again with identification, sequence and scan number reset. [`Handle::silence`] stops
//! sending for a while without touching the counters (the scans still happen, unseen).

use std::borrow::Cow;
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use sick_proto::cola2::{
    CommSettings, ConfigMetadata, DeviceStatus, ErrorCode, Features, Reply, ReplyFrame, Request,
    RequestError, RequestFrame, TypeCode, VariableIndex, VariableValue, frame_len,
};
use sick_proto::encode::{Layout, OwnedInstance, fragment};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream, UdpSocket};
use tokio::task::JoinHandle;
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;
use tracing::{debug, info, warn};

use crate::Datagram;
use crate::faults::{FaultConfig, FaultCounts, FaultInjector};
use crate::scene::Scene;
use crate::synth::{self, MAX_FRAGMENT_PAYLOAD};

mod cola;
use cola::{answer, select_blocks};

/// Most TCP connections served at once; the drivers use one per command, one at a time.
pub const MAX_CONNECTIONS: usize = 16;
/// Largest request frame accepted: requests are at most 48 bytes (ChangeCommSettings).
pub const MAX_REQUEST_LEN: usize = 4096;
/// A connection that sends nothing for this long is closed (the session heartbeat is 60 s).
pub const IDLE_TIMEOUT: Duration = Duration::from_secs(60);
/// Data-output channels a device offers (nanoScan3: 0–3).
pub const MAX_CHANNEL: u8 = 3;
/// Highest publishing frequency accepted (PyCola allows 1–40).
pub const MAX_PUBLISHING_FREQUENCY: u16 = 40;

/// What the device says about itself over CoLa2.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DeviceInfo {
    /// Variable 3.
    pub serial_number: String,
    /// Variable 4.
    pub firmware_version: String,
    /// Variable 13 (chars 10–11 "55": 40 m; 12–13 "ZA": EFI-pro).
    pub type_code: String,
    /// Variable 15.
    pub status: u8,
    /// Variable 17.
    pub device_name: String,
    /// Variable 14.
    pub part_number: String,
    /// Variable 18.
    pub project_name: String,
    /// Variable 28: the configuration's checksums and modification / transfer times.
    pub config: ConfigMetadata,
}

impl Default for DeviceInfo {
    fn default() -> Self {
        DeviceInfo {
            serial_number: "21470000".into(),
            firmware_version: "V1.1.0".into(),
            type_code: "MICS3-CBAZ55ZA1P01".into(),
            status: DeviceStatus::NORMAL_OPERATION.0,
            device_name: "fake-scanner".into(),
            part_number: "1075843".into(),
            project_name: "dockd test cell".into(),
            config: ConfigMetadata {
                version: *b"R\x01\x00\x00",
                // 2026-12-13 10:00:00 UTC, days since 1972-01-01 and ms of the day.
                modification_date: 20070,
                modification_time: 36_000_000,
                transfer_date: 20070,
                transfer_time: 36_060_000,
                application_checksum: 0x1A2B_3C4D,
                overall_checksum: 0xC0FF_EE42,
                integrity_hash: [0x5A; 16],
            },
        }
    }
}

/// Where the scans come from.
#[derive(Clone, Debug)]
pub enum Source {
    /// Rendered live from a scene, for one of its scanners (index into `Scene::scanners`).
    Scene {
        /// The scene.
        scene: Arc<Scene>,
        /// Which scanner of the scene this device is.
        scanner: usize,
        /// Noise seed.
        seed: u64,
    },
    /// A capture's datagrams, replayed with their recorded timing, looping.
    Capture(Arc<Vec<Datagram>>),
}

/// Everything [`spawn`] needs.
#[derive(Clone, Debug)]
pub struct ServeConfig {
    /// TCP address to listen on for CoLa2 (port 0: the OS picks; see [`Handle::local_addr`]).
    pub cola2: SocketAddr,
    /// Scans to stream.
    pub source: Source,
    /// Variables to answer with.
    pub device: DeviceInfo,
    /// Destination used at start and after each restart, before any ChangeCommSettings
    /// (must be loopback); `None`: silent until configured.
    pub persistent_target: Option<SocketAddrV4>,
    /// Dark time after a restart.
    pub boot_time: Duration,
    /// Faults injected into the stream.
    pub faults: FaultConfig,
    /// Seed of the fault injector.
    pub fault_seed: u64,
}

impl ServeConfig {
    /// A server on `cola2` streaming the first scanner of `scene`, no faults, 0.5 s boot time.
    pub fn new(cola2: SocketAddr, scene: Arc<Scene>) -> ServeConfig {
        let seed = scene.seed;
        ServeConfig {
            cola2,
            source: Source::Scene {
                scene,
                scanner: 0,
                seed,
            },
            device: DeviceInfo::default(),
            persistent_target: None,
            boot_time: Duration::from_millis(500),
            faults: FaultConfig::default(),
            fault_seed: 1,
        }
    }
}

/// Why the server could not start.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// Binding the TCP listener or the UDP socket failed.
    #[error("cannot bind {addr}: {source}")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A configuration value is unusable.
    #[error("{0}")]
    Config(String),
}

/// Counters of a running server, for tests and logs.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ServeStats {
    /// TCP connections accepted.
    pub connections: u64,
    /// Connections refused (over [`MAX_CONNECTIONS`] or while booting).
    pub connections_refused: u64,
    /// Sessions opened.
    pub sessions_opened: u64,
    /// Request frames answered.
    pub requests: u64,
    /// Requests answered with 'F','A'.
    pub error_replies: u64,
    /// ChangeCommSettings accepted.
    pub comm_settings: u64,
    /// ChangeCommSettings refused because the host is not loopback.
    pub refused_hosts: u64,
    /// Scans sent.
    pub scans_sent: u64,
    /// Datagrams sent (after faults).
    pub datagrams_sent: u64,
    /// Restarts simulated.
    pub restarts: u64,
    /// Where the stream goes now.
    pub target: Option<SocketAddrV4>,
    /// Faults injected so far.
    pub faults: FaultCounts,
}

/// The data-output settings in force.
#[derive(Clone, Copy, Debug)]
struct Output {
    target: SocketAddrV4,
    every_nth: u16,
    features: Features,
    channel: u8,
}

#[derive(Debug)]
struct Shared {
    output: Option<Output>,
    silent_until: Option<Instant>,
    booting_until: Option<Instant>,
    generation: u64,
    connections: CancellationToken,
    open_connections: usize,
    next_session: u32,
    stats: ServeStats,
}

#[derive(Debug)]
struct Inner {
    config: ServeConfig,
    shared: Mutex<Shared>,
    /// Wakes the streamer after a restart so it starts over at once.
    restarted: tokio::sync::Notify,
}

impl Inner {
    fn lock(&self) -> MutexGuard<'_, Shared> {
        // A panic elsewhere must not take the fake device down with it.
        self.shared.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// A running server; dropping it does not stop it (call [`Handle::shutdown`]).
#[derive(Debug)]
pub struct Handle {
    local_addr: SocketAddr,
    inner: Arc<Inner>,
    stop: CancellationToken,
    tasks: Vec<JoinHandle<()>>,
}

impl Handle {
    /// The CoLa2 address actually bound.
    pub fn local_addr(&self) -> SocketAddr {
        self.local_addr
    }

    /// Simulates a device restart (see the module docs).
    pub fn restart(&self) {
        restart(&self.inner);
    }

    /// Stops sending for `duration` (the scans continue, unseen).
    pub fn silence(&self, duration: Duration) {
        info!(ms = duration.as_millis() as u64, "silence");
        self.inner.lock().silent_until = Some(Instant::now() + duration);
    }

    /// The counters so far.
    pub fn stats(&self) -> ServeStats {
        self.inner.lock().stats.clone()
    }

    /// Stops the server and waits for its tasks.
    pub async fn shutdown(self) {
        self.stop.cancel();
        self.inner.lock().connections.cancel();
        for t in self.tasks {
            let _ = t.await;
        }
    }
}

fn restart(inner: &Inner) {
    let mut s = inner.lock();
    s.connections.cancel();
    s.connections = CancellationToken::new();
    s.generation += 1;
    s.stats.restarts += 1;
    s.output = inner.config.persistent_target.map(|target| Output {
        target,
        every_nth: 1,
        features: Features::DRIVER_ALL,
        channel: 0,
    });
    s.stats.target = s.output.map(|o| o.target);
    s.booting_until = Some(Instant::now() + inner.config.boot_time);
    drop(s);
    info!("restart: connections dropped, counters reset");
    inner.restarted.notify_one();
}

/// Binds the CoLa2 listener and starts serving and streaming.
pub async fn spawn(config: ServeConfig) -> Result<Handle, ServeError> {
    if let Some(t) = config.persistent_target
        && !t.ip().is_loopback()
    {
        return Err(ServeError::Config(format!(
            "persistent target {t} is not a loopback address; fake-scanner only sends to 127.0.0.0/8"
        )));
    }
    if let Source::Scene { scene, scanner, .. } = &config.source
        && *scanner >= scene.scanners.len()
    {
        return Err(ServeError::Config(format!(
            "scanner index {scanner} but the scene has {}",
            scene.scanners.len()
        )));
    }
    config.faults.validate().map_err(ServeError::Config)?;
    let listener = TcpListener::bind(config.cola2)
        .await
        .map_err(|source| ServeError::Bind {
            addr: config.cola2,
            source,
        })?;
    let local_addr = listener.local_addr().map_err(|source| ServeError::Bind {
        addr: config.cola2,
        source,
    })?;
    let udp_addr = SocketAddr::from((Ipv4Addr::LOCALHOST, 0));
    let udp = UdpSocket::bind(udp_addr)
        .await
        .map_err(|source| ServeError::Bind {
            addr: udp_addr,
            source,
        })?;
    let garbage_udp = UdpSocket::bind(udp_addr)
        .await
        .map_err(|source| ServeError::Bind {
            addr: udp_addr,
            source,
        })?;
    let output = config.persistent_target.map(|target| Output {
        target,
        every_nth: 1,
        features: Features::DRIVER_ALL,
        channel: 0,
    });
    let inner = Arc::new(Inner {
        shared: Mutex::new(Shared {
            output,
            silent_until: None,
            booting_until: None,
            generation: 0,
            connections: CancellationToken::new(),
            open_connections: 0,
            next_session: 0x1000_0001,
            stats: ServeStats {
                target: output.map(|o| o.target),
                ..ServeStats::default()
            },
        }),
        config,
        restarted: tokio::sync::Notify::new(),
    });
    info!(%local_addr, "cola2 listening");
    let stop = CancellationToken::new();
    let tasks = vec![
        tokio::spawn(accept_loop(listener, inner.clone(), stop.clone())),
        tokio::spawn(stream_loop(udp, garbage_udp, inner.clone(), stop.clone())),
    ];
    Ok(Handle {
        local_addr,
        inner,
        stop,
        tasks,
    })
}

async fn accept_loop(listener: TcpListener, inner: Arc<Inner>, stop: CancellationToken) {
    loop {
        let (stream, peer) = tokio::select! {
            _ = stop.cancelled() => return,
            r = listener.accept() => match r {
                Ok(x) => x,
                Err(e) => {
                    warn!(cause = %e, "failed to accept");
                    tokio::time::sleep(Duration::from_millis(10)).await;
                    continue;
                }
            },
        };
        let token = {
            let mut s = inner.lock();
            let booting = s.booting_until.is_some_and(|t| Instant::now() < t);
            if booting || s.open_connections >= MAX_CONNECTIONS {
                s.stats.connections_refused += 1;
                debug!(%peer, booting, "connection refused");
                continue;
            }
            s.open_connections += 1;
            s.stats.connections += 1;
            s.connections.clone()
        };
        let inner = inner.clone();
        tokio::spawn(async move {
            tokio::select! {
                _ = token.cancelled() => debug!(%peer, "connection dropped by restart"),
                r = serve_connection(stream, &inner) => {
                    if let Err(e) = r {
                        debug!(%peer, cause = %e, "connection closed");
                    }
                }
            }
            inner.lock().open_connections -= 1;
        });
    }
}

async fn serve_connection(mut stream: TcpStream, inner: &Inner) -> std::io::Result<()> {
    let mut buf: Vec<u8> = Vec::with_capacity(256);
    let mut chunk = [0u8; 1024];
    let mut session: Option<u32> = None;
    loop {
        // Answer every whole frame in the buffer.
        loop {
            let len = match frame_len(&buf, MAX_REQUEST_LEN) {
                Ok(Some(n)) => n,
                Ok(None) => break,
                Err(e) => {
                    warn!(cause = %e, "not a CoLa2 stream, closing");
                    return Ok(());
                }
            };
            let frame: Vec<u8> = buf.drain(..len).collect();
            let reply = answer(&frame, &mut session, inner);
            stream.write_all(&reply.encode()).await?;
        }
        let n = match tokio::time::timeout(IDLE_TIMEOUT, stream.read(&mut chunk)).await {
            Ok(r) => r?,
            Err(_) => return Ok(()),
        };
        if n == 0 {
            return Ok(());
        }
        buf.extend_from_slice(&chunk[..n]);
    }
}

/// What the streamer should do right now.
fn current(inner: &Inner) -> (u64, Option<Output>, bool) {
    let s = inner.lock();
    let now = Instant::now();
    let dark = s.silent_until.is_some_and(|t| now < t) || s.booting_until.is_some_and(|t| now < t);
    (s.generation, s.output, dark)
}

/// Sends `datagrams` (through the fault injector, when there is one) to `out.target`; only
/// the injector, which keeps datagrams, needs them owned, so borrowed ones are copied only then.
async fn send_all(
    datagrams: Cow<'_, [Datagram]>,
    out: Output,
    udp: &UdpSocket,
    garbage_udp: &UdpSocket,
    injector: &mut Option<FaultInjector>,
    inner: &Inner,
) {
    let garbage_src = inner.config.faults.garbage_src;
    let batch = match injector.as_mut() {
        Some(inj) => {
            let mut batch = Vec::new();
            for d in datagrams.into_owned() {
                inj.push(d, &mut batch);
            }
            Cow::Owned(batch)
        }
        None => datagrams,
    };
    let mut sent = 0;
    for d in batch.iter() {
        let sock = if d.src == garbage_src {
            garbage_udp
        } else {
            udp
        };
        match sock.send_to(&d.payload, out.target).await {
            Ok(_) => sent += 1,
            Err(e) => debug!(cause = %e, "send failed"),
        }
    }
    let mut s = inner.lock();
    s.stats.datagrams_sent += sent;
    if let Some(inj) = injector.as_ref() {
        s.stats.faults = inj.counts().clone();
    }
}

async fn stream_loop(
    udp: UdpSocket,
    garbage_udp: UdpSocket,
    inner: Arc<Inner>,
    stop: CancellationToken,
) {
    let mut injector = inner
        .config
        .faults
        .any()
        .then(|| FaultInjector::new(inner.config.faults.clone(), inner.config.fault_seed));
    loop {
        let (generation, ..) = current(&inner);
        let run = async {
            match &inner.config.source {
                Source::Scene {
                    scene,
                    scanner,
                    seed,
                } => {
                    stream_scene(
                        scene,
                        *scanner,
                        *seed,
                        generation,
                        &udp,
                        &garbage_udp,
                        &mut injector,
                        &inner,
                    )
                    .await
                }
                Source::Capture(d) => {
                    stream_capture(d, generation, &udp, &garbage_udp, &mut injector, &inner).await
                }
            }
        };
        tokio::select! {
            _ = stop.cancelled() => return,
            _ = inner.restarted.notified() => {}
            () = run => {}
        }
    }
}

/// Streams live renders of one scanner until a restart changes the generation.
#[allow(clippy::too_many_arguments)] // One call site; a struct for it would only rename these.
async fn stream_scene(
    scene: &Scene,
    scanner: usize,
    seed: u64,
    generation: u64,
    udp: &UdpSocket,
    garbage_udp: &UdpSocket,
    injector: &mut Option<FaultInjector>,
    inner: &Inner,
) {
    // Render only this scanner: a scene with the others removed keeps its noise stream
    // (index 0) and counters.
    let mut one = scene.clone();
    one.scanners = vec![scene.scanners[scanner].clone()];
    let cycle = one.scanners[0].device.cycle();
    let layout = if one.scanners[0].device.nanoscan_layout {
        Layout::NanoScan3
    } else {
        Layout::Contiguous
    };
    // A restarting device starts scanning (and counting) once it has booted.
    let booting = inner.lock().booting_until;
    if let Some(t) = booting {
        tokio::time::sleep_until(t).await;
    }
    let start = Instant::now();
    let mut frames = synth::render(&one, seed, usize::MAX);
    for k in 0u64.. {
        tokio::time::sleep_until(start + cycle * (k as u32)).await;
        let Some(frame) = frames.next() else { return };
        let (g, out, dark) = current(inner);
        if g != generation {
            return;
        }
        let Some(out) = out else { continue };
        if dark || k % u64::from(out.every_nth) != 0 {
            continue;
        }
        let Some(bytes) = select_blocks(&frame.instance, out.features, out.channel, layout) else {
            continue;
        };
        let now = frame.datagrams.first().map_or(Duration::ZERO, |d| d.time);
        let src = one.scanners[0].src;
        let datagrams = fragment(&bytes, frame.truth.identification, MAX_FRAGMENT_PAYLOAD)
            .into_iter()
            .map(|payload| Datagram {
                time: now,
                src,
                dst: out.target,
                payload,
            })
            .collect();
        send_all(
            Cow::Owned(datagrams),
            out,
            udp,
            garbage_udp,
            injector,
            inner,
        )
        .await;
        inner.lock().stats.scans_sent += 1;
    }
}

/// Streams a capture with its recorded timing, looping, until a restart.
async fn stream_capture(
    datagrams: &[Datagram],
    generation: u64,
    udp: &UdpSocket,
    garbage_udp: &UdpSocket,
    injector: &mut Option<FaultInjector>,
    inner: &Inner,
) {
    let Some(first) = datagrams.first() else {
        // Nothing to send: wait for shutdown or a restart.
        std::future::pending::<()>().await;
        return;
    };
    let t0 = first.time;
    let span = datagrams.iter().map(|d| d.time).max().unwrap_or(t0) - t0;
    let booting = inner.lock().booting_until;
    if let Some(t) = booting {
        tokio::time::sleep_until(t).await;
    }
    let start = Instant::now();
    let continuation = crate::replay::Continuation::of(datagrams);
    for l in 0u32.. {
        let offset = (span + crate::replay::LOOP_GAP) * l;
        for d in datagrams {
            let later;
            let d = if l == 0 {
                d
            } else {
                later = continuation.apply(d, l, offset);
                &later
            };
            tokio::time::sleep_until(start + offset + d.time.saturating_sub(t0)).await;
            let (g, out, dark) = current(inner);
            if g != generation {
                return;
            }
            let (Some(out), false) = (out, dark) else {
                continue;
            };
            if sick_proto::datagram::parse_datagram(&d.payload)
                .is_ok_and(|(h, _)| h.fragment_offset == 0)
            {
                inner.lock().stats.scans_sent += 1;
            }
            send_all(
                Cow::Borrowed(std::slice::from_ref(d)),
                out,
                udp,
                garbage_udp,
                injector,
                inner,
            )
            .await;
        }
    }
}
