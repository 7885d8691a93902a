//! The MQTT bridge: publishes dockd's results under `dockd/<vehicle>/` on the fleet's broker
//! (`[mqtt]`; topics, QoS and retained messages in `docs/fleet.md`).
//!
//! The broker is never on the pipeline's path. The bridge reads the latest results on its own
//! timer (`mqtt.rate_hz`) from [`Shared::latest`], the same store the `stations` method reads,
//! and hands each message to rumqttc's bounded request queue with `try_publish`, which never
//! waits: a full queue or a broker that is not connected drops the message and counts it in
//! `status` (`mqtt.dropped`). A second task drives the connection (rumqttc's event loop),
//! reconnects with back-off and, on every CONNACK, has the retained topics (`online`, `status`)
//! published again, since a broker restarted without persistence has forgotten them.
//!
//! Messages are not queued while the broker is away: a station correction is only true for
//! the moment it was measured, and a backlog flushed after a reconnect would show the fleet old
//! positions as new ones. So every JSON message carries `host_time`, the instant it describes
//! (Unix seconds), and:
//! - a message older than `mqtt.max_age_ms` when its turn comes is dropped (counted as
//!   `expired` and `dropped`);
//! - every message is published with QoS 1, at most [`limits::MQTT_INFLIGHT`] unacknowledged,
//!   behind a request queue of [`limits::MQTT_QUEUE`]: a broker that stops acknowledging stops
//!   the writes at once, and what the bridge produces meanwhile is dropped here rather than
//!   queued in the client or the socket;
//! - a publish not acknowledged within [`limits::MQTT_ACK_TIMEOUT`] ends the connection
//!   (`connected: false`, the reason in `last_error`) and discards what rumqttc still holds;
//!   the clean session on reconnect means nothing of the old one is sent again.

use std::collections::{HashMap, VecDeque};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use dock_api::method::millis;
use dock_api::method::stations::StationEntry;
use dock_config::MqttConfig;
use rumqttc::{
    AsyncClient, ConnectReturnCode, ConnectionError, Event, EventLoop, LastWill, MqttOptions,
    Outgoing, Packet, QoS, TlsConfiguration, Transport,
};
use tokio::sync::Notify;
use tokio::sync::broadcast::error::RecvError;
use tokio::time::{Instant, MissedTickBehavior};
use tokio_util::sync::CancellationToken;
use tracing::{info, warn};

use crate::cmd::status::{scanner_state, snapshot};
use crate::limits;
use crate::state::{Shared, lock};

/// The first topic segment of everything dockd publishes.
pub const TOPIC_ROOT: &str = "dockd";

/// The payloads of `online`.
const ONLINE: &[u8] = b"true";
const OFFLINE: &[u8] = b"false";

pub mod state;
pub use state::MqttState;

/// Unix seconds, to the microsecond.
fn unix(t: SystemTime) -> f64 {
    let s = t
        .duration_since(UNIX_EPOCH)
        .unwrap_or_default()
        .as_secs_f64();
    (s * 1e6).round() / 1e6
}

/// The JSON of `value` with `host_time`: the wall-clock instant (Unix seconds) of `at`, the
/// moment the message describes. `None` for a value that is not a JSON object.
fn stamped(value: &impl serde::Serialize, at: Instant) -> Option<Vec<u8>> {
    let mut v = serde_json::to_value(value).ok()?;
    let age = Instant::now().saturating_duration_since(at);
    let wall = SystemTime::now().checked_sub(age).unwrap_or(UNIX_EPOCH);
    v.as_object_mut()?
        .insert("host_time".into(), serde_json::json!(unix(wall)));
    serde_json::to_vec(&v).ok()
}

/// What the bridge needs from files, read once at start (before the runtime serves anything)
/// so that a file that blocks or breaks the secret-file rule stops the start instead.
pub struct Secrets {
    password: Option<String>,
    tls: Option<Arc<rustls::ClientConfig>>,
}

impl std::fmt::Debug for Secrets {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Secrets")
            .field("password", &self.password.as_ref().map(|_| "…"))
            .field("tls", &self.tls.is_some())
            .finish()
    }
}

impl Secrets {
    /// Reads `mqtt.password_file` (the secret-file rule, `crate::secret`) and `mqtt.ca_file`.
    pub fn read(config: &MqttConfig) -> Result<Secrets, SetupError> {
        let password = match (&config.username, &config.password_file) {
            (Some(_), Some(p)) => Some(read_password(p)?),
            _ => None,
        };
        let tls = match &config.ca_file {
            Some(ca) => Some(Arc::new(tls_config(ca)?)),
            None => None,
        };
        Ok(Secrets { password, tls })
    }
}

/// `dockd/<vehicle>/<rest>`.
pub fn topic(vehicle: &str, rest: &str) -> String {
    format!("{TOPIC_ROOT}/{vehicle}/{rest}")
}

/// Why the bridge cannot start: a file named in `[mqtt]` cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    /// `mqtt.password_file` cannot be read or breaks the secret-file rule.
    #[error("cannot use {0} (see docs/deployment.md \"Secret files\")")]
    Password(#[from] crate::secret::SecretError),
    /// `mqtt.ca_file` cannot be read or holds no usable certificate.
    #[error("cannot use mqtt.ca_file {path}: {why}")]
    Ca {
        /// The path as configured.
        path: String,
        /// The reason.
        why: String,
    },
}

/// Runs the bridge until `shutdown`, then publishes `online = false` (a clean disconnect does
/// not fire the last will) and disconnects, within [`limits::MQTT_GOODBYE`].
pub async fn run(
    shared: Arc<Shared>,
    config: MqttConfig,
    secrets: Secrets,
    shutdown: CancellationToken,
) {
    let Some(state) = shared.mqtt.as_ref() else {
        return;
    };
    let options = options(&config, secrets);
    let (client, eventloop) = AsyncClient::new(options, limits::MQTT_QUEUE);
    let connected = Arc::new(Notify::new());
    let stop = CancellationToken::new();
    let mut driver = tokio::spawn(drive(
        shared.clone(),
        eventloop,
        connected.clone(),
        stop.clone(),
    ));
    let bridge = Bridge {
        shared: &shared,
        client: &client,
        vehicle: &config.vehicle,
        max_age: config.max_age,
    };
    bridge
        .publish_loop(config.rate_hz, &connected, &shutdown)
        .await;
    if state.connected.load(Relaxed) {
        bridge.send("online", true, OFFLINE.to_vec(), Instant::now());
        let _ = client.try_disconnect();
    }
    if tokio::time::timeout(limits::MQTT_GOODBYE, &mut driver)
        .await
        .is_err()
    {
        stop.cancel();
        let _ = driver.await;
    }
}

/// The connection options: client id and topics from the vehicle name, the last will, keep
/// alive, credentials and TLS.
fn options(config: &MqttConfig, secrets: Secrets) -> MqttOptions {
    let mut o = MqttOptions::new(&config.vehicle, &config.host, config.port);
    o.set_keep_alive(config.keep_alive)
        .set_clean_session(true)
        .set_inflight(limits::MQTT_INFLIGHT)
        .set_max_packet_size(limits::MQTT_MAX_INCOMING, limits::MQTT_MAX_PAYLOAD)
        .set_last_will(LastWill::new(
            topic(&config.vehicle, "online"),
            OFFLINE,
            QoS::AtLeastOnce,
            true,
        ));
    if let Some(user) = &config.username {
        o.set_credentials(user, secrets.password.unwrap_or_default());
    }
    if let Some(tls) = secrets.tls {
        o.set_transport(Transport::Tls(TlsConfiguration::Rustls(tls)));
    }
    o
}

/// The first line of the password file, read under the secret-file rule.
fn read_password(path: &Path) -> Result<String, SetupError> {
    let text = crate::secret::read("mqtt.password_file", path, limits::MAX_PASSWORD_FILE as u64)?;
    Ok(text.lines().next().unwrap_or("").to_string())
}

/// A rustls client that trusts only the certificates in `ca` (PEM), with the ring provider.
fn tls_config(ca: &Path) -> Result<rustls::ClientConfig, SetupError> {
    use rustls::pki_types::CertificateDer;
    use rustls::pki_types::pem::PemObject;
    let fail = |why: String| SetupError::Ca {
        path: ca.display().to_string(),
        why,
    };
    let pem = crate::secret::read_public("mqtt.ca_file", ca, limits::MAX_CA_FILE)
        .map_err(|e| fail(e.rule))?;
    let certs = CertificateDer::pem_slice_iter(&pem)
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| fail(e.to_string()))?;
    if certs.is_empty() {
        return Err(fail("it holds no PEM certificate".into()));
    }
    let mut roots = rustls::RootCertStore::empty();
    for c in certs {
        roots.add(c).map_err(|e| fail(e.to_string()))?;
    }
    // ring, not rustls' default aws-lc-rs: it builds with a C compiler alone (no cmake). It
    // lacks the post-quantum key exchange, which a broker on the vehicle's own network does
    // not need yet; rustls marks it deprecated for that reason only.
    #[allow(deprecated)]
    let provider = Arc::new(rustls::crypto::ring::default_provider());
    Ok(rustls::ClientConfig::builder_with_provider(provider)
        .with_safe_default_protocol_versions()
        .map_err(|e| fail(e.to_string()))?
        .with_root_certificates(roots)
        .with_no_client_auth())
}

/// Drives the connection: counts what is written, notes CONNACKs (and has the retained topics
/// published again), ends a connection whose publishes go unacknowledged for
/// [`limits::MQTT_ACK_TIMEOUT`], and after a failure waits with back-off before rumqttc
/// reconnects.
async fn drive(
    shared: Arc<Shared>,
    mut eventloop: EventLoop,
    connected: Arc<Notify>,
    stop: CancellationToken,
) {
    let Some(state) = shared.mqtt.as_ref() else {
        return;
    };
    let mut backoff = limits::MQTT_BACKOFF_INITIAL;
    let mut ever_connected = false;
    let mut last_logged: Option<(String, Instant)> = None;
    // Publishes written and not acknowledged yet, oldest first (at most MQTT_INFLIGHT).
    let mut unacked: VecDeque<(u16, Instant)> = VecDeque::new();
    loop {
        let deadline = unacked.front().map(|(_, t)| *t + limits::MQTT_ACK_TIMEOUT);
        let event = tokio::select! {
            biased;
            _ = stop.cancelled() => return,
            _ = until(deadline) => Err(Failure::Stalled),
            e = eventloop.poll() => e.map_err(Failure::Connection),
        };
        let failure = match event {
            Ok(Event::Incoming(Packet::ConnAck(_))) => {
                state.connected.store(true, Relaxed);
                if ever_connected {
                    state.reconnects.fetch_add(1, Relaxed);
                }
                ever_connected = true;
                backoff = limits::MQTT_BACKOFF_INITIAL;
                last_logged = None;
                unacked.clear();
                info!(broker = %state.broker, vehicle = %state.vehicle, "mqtt connected");
                connected.notify_one();
                shared.changed.notify_one();
                continue;
            }
            Ok(Event::Outgoing(Outgoing::Publish(pkid))) => {
                state.published.fetch_add(1, Relaxed);
                unacked.push_back((pkid, Instant::now()));
                continue;
            }
            Ok(Event::Incoming(Packet::PubAck(ack))) => {
                unacked.retain(|(p, _)| *p != ack.pkid);
                continue;
            }
            Ok(Event::Outgoing(Outgoing::Disconnect)) => return,
            Ok(_) => continue,
            Err(f) => f,
        };
        let why = match failure {
            Failure::Connection(e) => describe(&e, &state.broker),
            Failure::Stalled => format!(
                "broker {} acknowledged no publish for {} ms (a stalled broker or link): \
                 connection dropped, messages dropped until it answers again",
                state.broker,
                limits::MQTT_ACK_TIMEOUT.as_millis()
            ),
        };
        // Nothing of this connection is sent later: not the unacknowledged publishes rumqttc
        // would send again, not the requests still in its queue.
        eventloop.clean();
        eventloop.pending.clear();
        unacked.clear();
        let now = Instant::now();
        let repeat = last_logged.as_ref().is_some_and(|(w, t)| {
            *w == why && now.saturating_duration_since(*t) < limits::LOG_REPEAT_PERIOD
        });
        if !repeat {
            warn!(cause = %why, retry_ms = backoff.as_millis() as u64, "mqtt");
            last_logged = Some((why.clone(), now));
        }
        state.fail(why);
        tokio::select! {
            _ = stop.cancelled() => return,
            _ = tokio::time::sleep(backoff) => {}
        }
        backoff = (backoff * 2).min(limits::MQTT_BACKOFF_MAX);
    }
}

/// Why the connection ended.
enum Failure {
    /// rumqttc's error.
    Connection(ConnectionError),
    /// A publish went unacknowledged for [`limits::MQTT_ACK_TIMEOUT`].
    Stalled,
}

/// Sleeps until `t`; forever without one.
async fn until(t: Option<Instant>) {
    match t {
        Some(t) => tokio::time::sleep_until(t).await,
        None => std::future::pending().await,
    }
}

/// A connection failure in words, with what to check.
pub fn describe(e: &ConnectionError, broker: &str) -> String {
    match e {
        ConnectionError::ConnectionRefused(code) => {
            let why = match code {
                ConnectReturnCode::BadUserNamePassword => {
                    "bad user name or password (check mqtt.username and mqtt.password_file)"
                }
                ConnectReturnCode::NotAuthorized => {
                    "not authorized (check mqtt.username and mqtt.password_file, and the \
                     broker's access rules)"
                }
                ConnectReturnCode::BadClientId => "client id refused (check mqtt.vehicle)",
                ConnectReturnCode::RefusedProtocolVersion => "MQTT 3.1.1 not supported",
                ConnectReturnCode::ServiceUnavailable => "service unavailable",
                ConnectReturnCode::Success => "refused with code success",
            };
            format!("broker {broker} refused the connection: {why}")
        }
        ConnectionError::Io(io) => format!("cannot reach broker {broker}: {io}"),
        ConnectionError::Tls(t) => format!(
            "TLS with broker {broker} failed: {t} (check mqtt.ca_file and that the broker's \
             certificate names the host of mqtt.broker)"
        ),
        ConnectionError::NetworkTimeout => {
            format!("broker {broker} did not answer within the connection timeout")
        }
        other => format!("broker {broker}: {other}"),
    }
}

/// The publishing side: reads the shared state and hands messages to the client's queue.
struct Bridge<'a> {
    shared: &'a Shared,
    client: &'a AsyncClient,
    vehicle: &'a str,
    /// `mqtt.max_age_ms`.
    max_age: Duration,
}

impl Bridge<'_> {
    /// Queues one message (QoS 1) without waiting; counts it as dropped when it describes an
    /// instant `at` older than `mqtt.max_age_ms` (and as expired), when the broker is not
    /// connected, or when the queue is full.
    fn send(&self, rest: &str, retain: bool, payload: Vec<u8>, at: Instant) {
        let Some(state) = self.shared.mqtt.as_ref() else {
            return;
        };
        if Instant::now().saturating_duration_since(at) > self.max_age {
            state.expired.fetch_add(1, Relaxed);
            state.dropped.fetch_add(1, Relaxed);
            return;
        }
        if !state.connected.load(Relaxed)
            || self
                .client
                .try_publish(topic(self.vehicle, rest), QoS::AtLeastOnce, retain, payload)
                .is_err()
        {
            state.dropped.fetch_add(1, Relaxed);
        }
    }

    /// The retained topics: `online` and the status now.
    fn retained(&self) {
        self.send("online", true, ONLINE.to_vec(), Instant::now());
        self.status();
    }

    fn status(&self) {
        let now = Instant::now();
        let status = snapshot(self.shared, now);
        // Serializing a tree of plain numbers and strings cannot fail.
        if let Some(bytes) = stamped(&status, now) {
            self.send("status", true, bytes, now);
        }
    }

    /// Every station whose latest detection came after the one last sent.
    fn stations(&self, sent: &mut HashMap<String, Instant>) {
        let now = Instant::now();
        let mut fresh: Vec<(String, Vec<u8>, Instant)> = Vec::new();
        {
            let latest = lock(&self.shared.latest);
            sent.retain(|name, _| latest.stations.contains_key(name));
            for (name, r) in &latest.stations {
                if sent.get(name) == Some(&r.record.at) {
                    continue;
                }
                let Some(station) = r.station() else { continue };
                let age = millis(now.saturating_duration_since(r.record.at));
                sent.insert(name.clone(), r.record.at);
                if let Some(bytes) = stamped(&StationEntry::new(station, age), r.record.at) {
                    fresh.push((name.clone(), bytes, r.record.at));
                }
            }
        }
        for (name, bytes, at) in fresh {
            self.send(&format!("stations/{name}"), false, bytes, at);
        }
    }

    /// Until `shutdown`: stations at `rate_hz`, the status every [`limits::MQTT_STATUS_PERIOD`]
    /// and when a scanner changes state, `verify` results as they come, and the retained
    /// topics on every CONNACK.
    async fn publish_loop(&self, rate_hz: u32, connected: &Notify, shutdown: &CancellationToken) {
        let mut tick = tokio::time::interval(Duration::from_secs(1) / rate_hz.max(1));
        tick.set_missed_tick_behavior(MissedTickBehavior::Delay);
        let mut verified = self.shared.verified.subscribe();
        let mut sent = HashMap::new();
        let mut states =
            vec![dock_api::method::status::StreamState::Waiting; self.shared.scanners.len()];
        let mut last_status = Instant::now();
        let mut health_changes = 0;
        loop {
            tokio::select! {
                biased;
                _ = shutdown.cancelled() => return,
                _ = connected.notified() => {
                    self.retained();
                    last_status = Instant::now();
                }
                r = verified.recv() => match r {
                    Ok(v) => {
                        let now = Instant::now();
                        if let Some(bytes) = stamped(&*v, now) {
                            self.send(&format!("verify/{}", v.station), false, bytes, now);
                        }
                    }
                    Err(RecvError::Lagged(n)) => {
                        if let Some(s) = self.shared.mqtt.as_ref() {
                            s.dropped.fetch_add(n, Relaxed);
                        }
                    }
                    Err(RecvError::Closed) => return,
                },
                _ = tick.tick() => {
                    self.stations(&mut sent);
                    let now = Instant::now();
                    let mut changed = false;
                    for (s, old) in self.shared.scanners.iter().zip(states.iter_mut()) {
                        let new = scanner_state(s, now);
                        changed |= new != *old;
                        *old = new;
                    }
                    changed |= crate::health::changed_since(self.shared, &mut health_changes);
                    if changed || now.saturating_duration_since(last_status) >= limits::MQTT_STATUS_PERIOD {
                        self.status();
                        last_status = now;
                    }
                }
            }
        }
    }
}
