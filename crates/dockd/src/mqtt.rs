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
//! positions as new ones.

use std::collections::HashMap;
use std::path::Path;
use std::sync::atomic::Ordering::Relaxed;
use std::sync::atomic::{AtomicBool, AtomicU64};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use dock_api::method::millis;
use dock_api::method::stations::StationEntry;
use dock_api::method::status::MqttStatus;
use dock_config::MqttConfig;
use rumqttc::{
    AsyncClient, ConnectReturnCode, ConnectionError, Event, EventLoop, LastWill, MqttOptions,
    Outgoing, Packet, QoS, TlsConfiguration, Transport,
};
use tokio::sync::Notify;
use tokio::sync::broadcast::error::RecvError;
use tokio::time::{Instant, MissedTickBehavior};
use tokio_util::sync::CancellationToken;
use tracing::{error, info, warn};

use crate::cmd::status::{scanner_state, snapshot};
use crate::limits;
use crate::state::{Shared, lock};

/// The first topic segment of everything dockd publishes.
pub const TOPIC_ROOT: &str = "dockd";

/// The payloads of `online`.
const ONLINE: &[u8] = b"true";
const OFFLINE: &[u8] = b"false";

/// What the bridge reports in `status`, written by its two tasks.
#[derive(Debug)]
pub struct MqttState {
    /// `HOST:PORT`.
    pub broker: String,
    /// The vehicle name.
    pub vehicle: String,
    /// CONNACK received and no failure since.
    pub connected: AtomicBool,
    /// Publish packets written to the broker connection.
    pub published: AtomicU64,
    /// Messages not sent (queue full, not connected, a `verify` result missed).
    pub dropped: AtomicU64,
    /// CONNACKs after the first.
    pub reconnects: AtomicU64,
    /// The last failure, as a sentence.
    pub last_error: Mutex<Option<String>>,
}

impl MqttState {
    /// The state of a bridge that has not connected yet.
    pub fn new(config: &MqttConfig) -> Self {
        MqttState {
            broker: config.broker(),
            vehicle: config.vehicle.clone(),
            connected: AtomicBool::new(false),
            published: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
            reconnects: AtomicU64::new(0),
            last_error: Mutex::new(None),
        }
    }

    /// The `mqtt` block of `status`.
    pub fn report(&self) -> MqttStatus {
        MqttStatus {
            broker: self.broker.clone(),
            vehicle: self.vehicle.clone(),
            connected: self.connected.load(Relaxed),
            last_error: lock(&self.last_error).clone(),
            published: self.published.load(Relaxed),
            dropped: self.dropped.load(Relaxed),
            reconnects: self.reconnects.load(Relaxed),
        }
    }

    fn fail(&self, why: String) {
        self.connected.store(false, Relaxed);
        *lock(&self.last_error) = Some(why);
    }
}

/// `dockd/<vehicle>/<rest>`.
pub fn topic(vehicle: &str, rest: &str) -> String {
    format!("{TOPIC_ROOT}/{vehicle}/{rest}")
}

/// Why the bridge cannot start: a file named in `[mqtt]` cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    /// `mqtt.password_file` cannot be read, or is too long to be a password.
    #[error("cannot use mqtt.password_file {path}: {why}")]
    Password {
        /// The path as configured.
        path: String,
        /// The reason.
        why: String,
    },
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
pub async fn run(shared: Arc<Shared>, config: MqttConfig, shutdown: CancellationToken) {
    let Some(state) = shared.mqtt.as_ref() else {
        return;
    };
    let options = match options(&config) {
        Ok(o) => o,
        Err(e) => {
            error!(cause = %e, "mqtt bridge not started");
            state.fail(e.to_string());
            return;
        }
    };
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
    };
    bridge
        .publish_loop(config.rate_hz, &connected, &shutdown)
        .await;
    if state.connected.load(Relaxed) {
        bridge.send("online", QoS::AtLeastOnce, true, OFFLINE.to_vec());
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
fn options(config: &MqttConfig) -> Result<MqttOptions, SetupError> {
    let mut o = MqttOptions::new(&config.vehicle, &config.host, config.port);
    o.set_keep_alive(config.keep_alive)
        .set_clean_session(true)
        .set_max_packet_size(limits::MQTT_MAX_INCOMING, limits::MQTT_MAX_PAYLOAD)
        .set_last_will(LastWill::new(
            topic(&config.vehicle, "online"),
            OFFLINE,
            QoS::AtLeastOnce,
            true,
        ));
    if let (Some(user), password) = (&config.username, &config.password_file) {
        let password = match password {
            Some(p) => read_password(p)?,
            None => String::new(),
        };
        o.set_credentials(user, password);
    }
    if let Some(ca) = &config.ca_file {
        let tls = tls_config(ca)?;
        o.set_transport(Transport::Tls(TlsConfiguration::Rustls(Arc::new(tls))));
    }
    Ok(o)
}

/// The first line of the password file.
fn read_password(path: &Path) -> Result<String, SetupError> {
    let fail = |why: String| SetupError::Password {
        path: path.display().to_string(),
        why,
    };
    let bytes = std::fs::read(path).map_err(|e| fail(e.to_string()))?;
    if bytes.len() > limits::MAX_PASSWORD_FILE {
        return Err(fail(format!(
            "{} bytes, more than the {} a password file may have",
            bytes.len(),
            limits::MAX_PASSWORD_FILE
        )));
    }
    let text = String::from_utf8(bytes).map_err(|_| fail("not UTF-8".into()))?;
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
    let certs = CertificateDer::pem_file_iter(ca)
        .map_err(|e| fail(e.to_string()))?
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
/// published again), and after a failure waits with back-off before rumqttc reconnects.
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
    loop {
        let event = tokio::select! {
            biased;
            _ = stop.cancelled() => return,
            e = eventloop.poll() => e,
        };
        match event {
            Ok(Event::Incoming(Packet::ConnAck(_))) => {
                state.connected.store(true, Relaxed);
                if ever_connected {
                    state.reconnects.fetch_add(1, Relaxed);
                }
                ever_connected = true;
                backoff = limits::MQTT_BACKOFF_INITIAL;
                last_logged = None;
                info!(broker = %state.broker, vehicle = %state.vehicle, "mqtt connected");
                connected.notify_one();
                shared.changed.notify_one();
            }
            Ok(Event::Outgoing(Outgoing::Publish(_))) => {
                state.published.fetch_add(1, Relaxed);
            }
            Ok(Event::Outgoing(Outgoing::Disconnect)) => return,
            Ok(_) => {}
            Err(e) => {
                let why = describe(&e, &state.broker);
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
}

impl Bridge<'_> {
    /// Queues one message without waiting; counts it as dropped when the broker is not
    /// connected or the queue is full.
    fn send(&self, rest: &str, qos: QoS, retain: bool, payload: Vec<u8>) {
        let Some(state) = self.shared.mqtt.as_ref() else {
            return;
        };
        if !state.connected.load(Relaxed)
            || self
                .client
                .try_publish(topic(self.vehicle, rest), qos, retain, payload)
                .is_err()
        {
            state.dropped.fetch_add(1, Relaxed);
        }
    }

    /// The retained topics: `online` and the status now.
    fn retained(&self) {
        self.send("online", QoS::AtLeastOnce, true, ONLINE.to_vec());
        self.status();
    }

    fn status(&self) {
        let status = snapshot(self.shared, Instant::now());
        // Serializing a tree of plain numbers and strings cannot fail.
        if let Ok(bytes) = serde_json::to_vec(&status) {
            self.send("status", QoS::AtLeastOnce, true, bytes);
        }
    }

    /// Every station whose latest detection came after the one last sent.
    fn stations(&self, sent: &mut HashMap<String, Instant>) {
        let now = Instant::now();
        let mut fresh: Vec<(String, Vec<u8>)> = Vec::new();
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
                if let Ok(bytes) = serde_json::to_vec(&StationEntry::new(station, age)) {
                    fresh.push((name.clone(), bytes));
                }
            }
        }
        for (name, bytes) in fresh {
            self.send(&format!("stations/{name}"), QoS::AtMostOnce, false, bytes);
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
        let mut states: Vec<&'static str> = vec!["waiting"; self.shared.scanners.len()];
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
                        if let Ok(bytes) = serde_json::to_vec(&*v) {
                            self.send(&format!("verify/{}", v.station), QoS::AtLeastOnce, false, bytes);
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
                    changed |= crate::health::changed_since(&self.shared, &mut health_changes);
                    if changed || now.saturating_duration_since(last_status) >= limits::MQTT_STATUS_PERIOD {
                        self.status();
                        last_status = now;
                    }
                }
            }
        }
    }
}
