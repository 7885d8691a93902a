//! The daemon's top level: bind every socket ([`Bound::bind`]), then run the tasks
//! ([`Bound::run`]) until the cancellation token fires: one intake task per scanner, the
//! pipeline worker, one CoLa2 task per scanner with `[scanner.cola2]`, the status monitor, the
//! watchdog under systemd, and one task per API client, all tracked so that shutdown waits for
//! each to finish.
//!
//! Tests bind `127.0.0.1:0` everywhere, read the chosen ports from [`Bound::api_addr`] and
//! [`Bound::scanner_addrs`], and stop the daemon with the token.

use std::net::SocketAddr;
use std::path::Path;
use std::sync::atomic::Ordering::Relaxed;
use std::sync::{Arc, Mutex, RwLock};
use std::time::Duration;

use dock_config::{Config, ConfigError};
use tokio::io::AsyncWriteExt;
use tokio::net::{TcpListener, UdpSocket};
use tokio::sync::{Notify, broadcast, mpsc, oneshot};
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;
use tokio_util::task::TaskTracker;
use tracing::{error, info, warn};

pub use crate::accept::CLIENT_SEND_BUFFER;
use crate::accept::{accept_retrying, limit_send_buffer};
use crate::access::{self, AccessError};
use crate::connection::{self, Connection};
use crate::mqtt::MqttState;
use crate::state::{
    ApiCounters, Caps, Control, HttpCounters, Latest, ScannerState, Shared, Topics,
};
use crate::stream::{Listener, Peer, Stream, UnixEndpoint};
use crate::{cola2, monitor, mqtt, systemd, worker};
use dock_api::rpc::{self, RpcError, code};

/// Capacity of the internal detection channel `verify` and `teach` listen on: a waiter that
/// falls this far behind merely skips detections.
const DETECTION_QUEUE: usize = 64;

/// Control requests (reset, reload) queued for the worker; each is answered within one scan.
const CONTROL_QUEUE: usize = 16;

/// `verify` results waiting for the MQTT bridge: a few clients verifying at once; a result
/// the bridge misses is counted as dropped.
const VERIFIED_QUEUE: usize = 16;

/// How long a refused client gets to receive the "too many clients" line.
const REFUSE_WRITE_TIMEOUT: Duration = Duration::from_millis(100);

/// Why the daemon could not start.
#[derive(Debug, thiserror::Error)]
pub enum BindError {
    /// The API's TCP address.
    #[error("cannot listen for the API on {addr}: {source} (check [api] listen)")]
    Api {
        /// Configured address.
        addr: SocketAddr,
        /// The OS error.
        source: std::io::Error,
    },
    /// The HTTP server's TCP address.
    #[error("cannot listen for HTTP on {addr}: {source} (check [http] listen)")]
    Http {
        /// Configured address.
        addr: SocketAddr,
        /// The OS error.
        source: std::io::Error,
    },
    /// A scanner's UDP address.
    #[error("scanner {name:?}: cannot bind UDP {addr}: {source} (check [[scanner]] listen)")]
    Scanner {
        /// Scanner name.
        name: String,
        /// Configured address.
        addr: SocketAddr,
        /// The OS error.
        source: std::io::Error,
    },
    /// The API's Unix socket (`[api] socket`). Not a `source`: the message says it already.
    #[error("cannot listen for the API on the Unix socket {0} (check [api] {key})", key = .0.key())]
    Socket(crate::stream::SocketError),
    /// The detector rejected the configuration.
    #[error("cannot build the pipeline: {0}")]
    Pipeline(#[source] dock_api::PipelineError),
    /// The token file, or too few file descriptors for `api.max_clients`.
    #[error(transparent)]
    Access(#[from] AccessError),
    /// A file `[mqtt]` names cannot be used.
    #[error(transparent)]
    Mqtt(#[from] mqtt::SetupError),
}

impl BindError {
    /// The exit status `dockd` ends with: 2 when the configuration cannot be used as it is
    /// (a secret file that breaks the rule, more clients than descriptors), 1 when the host
    /// refuses (a port taken, an address not on this machine).
    pub fn exit_code(&self) -> u8 {
        match self {
            BindError::Access(AccessError::Secret(_) | AccessError::FdLimit { .. }) => 2,
            BindError::Mqtt(_) => 2,
            _ => 1,
        }
    }
}

/// Every socket bound and the shared state built: ready to run.
#[derive(Debug)]
pub struct Bound {
    api: TcpListener,
    /// `[api] socket`, when configured.
    unix: Option<UnixEndpoint>,
    http: Option<TcpListener>,
    sockets: Vec<UdpSocket>,
    shared: Arc<Shared>,
    control: mpsc::Receiver<Control>,
    odometry: mpsc::Receiver<crate::worker::OdometrySample>,
    pipeline: dock_api::Pipeline,
    /// What the MQTT bridge reads from files, read before anything is served.
    mqtt_secrets: Option<mqtt::Secrets>,
}

impl Bound {
    /// Binds the API listener and one UDP socket per scanner.
    pub async fn bind(config: Config) -> Result<Bound, BindError> {
        let pipeline = dock_api::Pipeline::new(&config).map_err(BindError::Pipeline)?;
        access::check_fd_limit(&access::Descriptors::of(&config))?;
        let token = access::load_or_create_token(&access::token_path(&config.api))?;
        let mqtt_secrets = config.mqtt.as_ref().map(mqtt::Secrets::read).transpose()?;
        access::warn_if_exposed(config.api.listen);
        let api = TcpListener::bind(config.api.listen)
            .await
            .map_err(|source| BindError::Api {
                addr: config.api.listen,
                source,
            })?;
        let unix = match &config.api.socket {
            Some(path) => Some(
                UnixEndpoint::bind(path, config.api.socket_group.as_ref())
                    .map_err(BindError::Socket)?,
            ),
            None => None,
        };
        let http = match &config.http {
            Some(h) => {
                let fail = |source| BindError::Http {
                    addr: h.listen,
                    source,
                };
                let l = TcpListener::bind(h.listen).await.map_err(fail)?;
                let addr = l.local_addr().map_err(fail)?;
                Some((l, addr))
            }
            None => None,
        };
        let mut sockets = Vec::with_capacity(config.scanners.len());
        let mut scanners = Vec::with_capacity(config.scanners.len());
        for s in &config.scanners {
            let fail = |source| BindError::Scanner {
                name: s.name.clone(),
                addr: s.listen,
                source,
            };
            let socket = UdpSocket::bind(s.listen).await.map_err(fail)?;
            let listen = socket.local_addr().map_err(fail)?;
            let silence = s
                .cola2
                .as_ref()
                .map_or(DEFAULT_SILENCE, |c| c.silence_timeout);
            scanners.push(ScannerState::new(s.name.clone(), listen, s.source, silence));
            sockets.push(socket);
        }
        let caps = Caps::of(&config.api);
        let (control_tx, control) = mpsc::channel(CONTROL_QUEUE);
        let (odometry_intake, odometry) = crate::odometry::OdometryInbox::channel();
        let shared = Arc::new(Shared {
            started: Instant::now(),
            caps,
            latest: Mutex::new(Latest {
                stations: Default::default(),
                scans: vec![None; scanners.len()],
            }),
            scanners,
            topics: Topics::default(),
            detections: broadcast::channel(DETECTION_QUEUE).0,
            control: control_tx,
            changed: Notify::new(),
            api: ApiCounters::default(),
            clients: Default::default(),
            token,
            http: HttpCounters::default(),
            http_listen: http.as_ref().map(|(_, a)| *a),
            worker_heartbeat_ns: Default::default(),
            mqtt: config.mqtt.as_ref().map(MqttState::new),
            verified: broadcast::channel(VERIFIED_QUEUE).0,
            odometry: Mutex::new(odometry_intake),
            config: RwLock::new(Arc::new(config)),
        });
        Ok(Bound {
            api,
            unix,
            http: http.map(|(l, _)| l),
            sockets,
            shared,
            control,
            odometry,
            pipeline,
            mqtt_secrets,
        })
    }

    /// The API's bound address.
    pub fn api_addr(&self) -> SocketAddr {
        self.api
            .local_addr()
            .unwrap_or_else(|_| self.shared.config().api.listen)
    }

    /// The API's Unix socket, when `[api] socket` is configured.
    pub fn socket_path(&self) -> Option<&Path> {
        self.unix.as_ref().map(|u| u.path())
    }

    /// The file the API token was read from (or created in).
    pub fn token_file(&self) -> &Path {
        &self.shared.token.path
    }

    /// The HTTP server's bound address, when `[http]` is configured.
    pub fn http_addr(&self) -> Option<SocketAddr> {
        self.shared.http_listen
    }

    /// Each scanner's bound UDP address, in configuration order.
    pub fn scanner_addrs(&self) -> Vec<SocketAddr> {
        self.shared.scanners.iter().map(|s| s.listen).collect()
    }

    /// A handle that reloads the station models while the daemon runs.
    pub fn reloader(&self) -> Reloader {
        Reloader {
            shared: self.shared.clone(),
        }
    }

    /// Runs until `shutdown` fires, then waits for every task to finish.
    pub async fn run(self, shutdown: CancellationToken) {
        let Bound {
            api,
            unix,
            http,
            sockets,
            shared,
            control,
            odometry,
            pipeline,
            mqtt_secrets,
        } = self;
        let config = shared.config();
        let tracker = TaskTracker::new();
        let intakes = worker::Intakes {
            // Each scanner's socket moves to the pipeline thread's runtime.
            sockets: match sockets.into_iter().map(|s| s.into_std()).collect() {
                Ok(sockets) => sockets,
                Err(e) => {
                    error!(cause = %e, "cannot hand the scanners' sockets to the pipeline thread");
                    shutdown.cancel();
                    Vec::new()
                }
            },
            reassembly: sick_proto::reassembly::Limits {
                timeout: config.daemon.reassembly_timeout,
                ..Default::default()
            },
        };
        let worker = worker::spawn(
            shared.clone(),
            pipeline,
            intakes,
            control,
            odometry,
            shutdown.clone(),
        );
        match worker {
            // Joined on the blocking pool, so that shutdown waits for the worker like a task.
            Ok(worker) => {
                tracker.spawn_blocking(move || {
                    let _ = worker.join();
                });
            }
            Err(e) => {
                error!(cause = %e, "cannot start the pipeline thread");
                shutdown.cancel();
            }
        }
        for (i, s) in config.scanners.iter().enumerate() {
            if let Some(c) = &s.cola2 {
                tracker.spawn(cola2::run(shared.clone(), i, c.clone(), shutdown.clone()));
            }
        }
        tracker.spawn(monitor::run(shared.clone(), shutdown.clone()));
        spawn_mqtt(&tracker, &shared, &config, mqtt_secrets, &shutdown);
        if let Some(interval) = systemd::watchdog_interval() {
            tracker.spawn(systemd::watchdog(
                shared.clone(),
                interval,
                shutdown.clone(),
            ));
        }
        if let (Some(listener), Some(h)) = (http, config.http.clone()) {
            if let Some(addr) = shared.http_listen {
                crate::http::announce(addr);
            }
            tracker.spawn(crate::http::run(
                shared.clone(),
                listener,
                h,
                tracker.clone(),
                shutdown.clone(),
            ));
        }
        let udp: Vec<String> = shared
            .scanners
            .iter()
            .map(|s| s.listen.to_string())
            .collect();
        let socket = unix.as_ref().map(|u| u.path().display().to_string());
        info!(api = %api.local_addr().map_or(config.api.listen, |a| a), udp = %udp.join(","),
            socket = %socket.as_deref().unwrap_or("-"),
            stations = config.stations.len(), "dockd running");
        let tcp = Listener::Tcp(api);
        let unix = unix.map(Listener::Unix);
        let unix_loop = async {
            if let Some(u) = &unix {
                accept_loop(&shared, u, &tracker, &shutdown).await;
            }
        };
        tokio::join!(accept_loop(&shared, &tcp, &tracker, &shutdown), unix_loop);
        // The socket file goes with the listener, before the last clients are waited for.
        drop((tcp, unix));
        tracker.close();
        tracker.wait().await;
        info!("dockd stopped");
    }
}

/// Starts the MQTT bridge when `[mqtt]` is configured.
fn spawn_mqtt(
    tracker: &TaskTracker,
    shared: &Arc<Shared>,
    config: &Config,
    secrets: Option<mqtt::Secrets>,
    shutdown: &CancellationToken,
) {
    if let (Some(m), Some(secrets)) = (&config.mqtt, secrets) {
        let bridge = mqtt::run(shared.clone(), m.clone(), secrets, shutdown.clone());
        tracker.spawn(bridge);
    }
}

/// Silence after which a scanner without CoLa2 is reported "silent": about 30 missed scans.
pub const DEFAULT_SILENCE: Duration = Duration::from_secs(1);

/// Binds and runs in one call.
pub async fn run(config: Config, shutdown: CancellationToken) -> Result<(), BindError> {
    Bound::bind(config).await?.run(shutdown).await;
    Ok(())
}

/// Serves one of the API's listeners (TCP or the Unix socket); both share `api.max_clients`.
async fn accept_loop(
    shared: &Arc<Shared>,
    listener: &Listener,
    tracker: &TaskTracker,
    shutdown: &CancellationToken,
) {
    let mut refusals = crate::util::Repeats::default();
    let mut failures = crate::util::Repeats::default();
    while let Some((socket, peer)) = accept_api(listener, shutdown, &mut failures).await {
        let max = shared.caps.max_clients;
        // At the cap, the longest idle connection makes room; only when every connection is
        // subscribed or waiting for an answer is the new one refused.
        // Counted here, when the room is made, so that the new client's first `status` already
        // shows it (the evicted task notices its token a moment later).
        let full = shared.api.clients.load(Relaxed) >= max;
        if full && shared.clients.evict_longest_idle() {
            shared.api.evicted.fetch_add(1, Relaxed);
        } else if full {
            shared.api.refused.fetch_add(1, Relaxed);
            if let Some(suppressed) = refusals.check(Instant::now()) {
                warn!(%peer, max_clients = max, suppressed, "client refused, too many clients");
            }
            tracker.spawn(refuse(socket, max));
            continue;
        }
        if let Err(e) = limit_send_buffer(&socket) {
            warn!(%peer, cause = %e, "cannot set up client socket");
            continue;
        }
        shared.api.clients.fetch_add(1, Relaxed);
        shared.api.accepted.fetch_add(1, Relaxed);
        let (id, slot) = shared
            .clients
            .register(shared.since_start_ns(Instant::now()));
        let guard = ClientGuard(shared.clone(), id);
        // A child token of its own: each client's task checks it on every notification, which
        // then touches only that client's state, not state shared by all clients.
        let conn = Connection::new(shared.clone(), socket, peer, shutdown.child_token(), slot);
        tracker.spawn(async move {
            let r = conn.run().await;
            connection::log_end(&guard.0, peer, r);
        });
    }
}

/// The next API connection on `listener` (TCP or the Unix socket), as [`crate::accept::accept_next`].
async fn accept_api(
    listener: &Listener,
    shutdown: &CancellationToken,
    failures: &mut crate::util::Repeats,
) -> Option<(Stream, Peer)> {
    accept_retrying(|| listener.accept(), shutdown, "api", failures).await
}

/// Decrements the client count and forgets the connection however its task ends.
struct ClientGuard(Arc<Shared>, u64);

impl Drop for ClientGuard {
    fn drop(&mut self) {
        self.0.clients.remove(self.1);
        self.0.api.clients.fetch_sub(1, Relaxed);
    }
}

async fn refuse(socket: Stream, max: usize) {
    let err = RpcError::new(
        code::TOO_MANY_CLIENTS,
        format!("too many clients (api.max_clients = {max}); try again later"),
    );
    let line = rpc::error_response(&serde_json::Value::Null, &err);
    match socket {
        Stream::Tcp(mut s) => {
            let _ = tokio::time::timeout(REFUSE_WRITE_TIMEOUT, s.write_all(&line)).await;
        }
        // A fresh socket's buffer takes the one line at once.
        Stream::Unix(s) => {
            let _ = crate::stream::WriteHalf::Unix(s).try_write(&line);
        }
    }
}

/// Why a reload was refused.
#[derive(Debug, thiserror::Error)]
pub enum ReloadError {
    /// The new file is not valid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The pipeline rejected the new models.
    #[error("cannot build the pipeline: {0}")]
    Pipeline(#[source] dock_api::PipelineError),
    /// The daemon is stopping.
    #[error("the daemon is shutting down")]
    ShuttingDown,
}

/// Reloads the station models (and detector settings) from the configuration file without
/// touching sockets or clients; `[api]`, `[daemon]` and `[[scanner]]` need a restart.
#[derive(Clone, Debug)]
pub struct Reloader {
    shared: Arc<Shared>,
}

impl Reloader {
    /// Loads `path`; on success the pipeline switches to the new stations, on failure the old
    /// ones stay and the error is logged and returned.
    pub async fn reload_from(&self, path: &Path) -> Result<(), ReloadError> {
        let r = self.try_reload(path).await;
        match &r {
            Ok(()) => {
                self.shared.api.reloads.fetch_add(1, Relaxed);
                info!(path = %path.display(), stations = self.shared.station_names().len(),
                    "stations reloaded");
                systemd::status("running; stations reloaded");
            }
            Err(e) => {
                self.shared.api.reload_failures.fetch_add(1, Relaxed);
                error!(path = %path.display(), cause = %e, "reload rejected, old stations kept");
            }
        }
        self.shared.changed.notify_one();
        r
    }

    async fn try_reload(&self, path: &Path) -> Result<(), ReloadError> {
        let new = dock_config::load(path)?;
        let merged = {
            let old = self.shared.config();
            if new.scanners != old.scanners || new.api != old.api || new.daemon != old.daemon {
                warn!(
                    "changes to [api], [daemon] or [[scanner]] need a restart; only stations reloaded"
                );
            }
            Config {
                api: old.api.clone(),
                daemon: old.daemon.clone(),
                scanners: old.scanners.clone(),
                ..new
            }
        };
        let (reply, answer) = oneshot::channel();
        self.shared
            .control
            .send(Control::Reload {
                config: Box::new(merged.clone()),
                reply,
            })
            .await
            .map_err(|_| ReloadError::ShuttingDown)?;
        answer
            .await
            .map_err(|_| ReloadError::ShuttingDown)?
            .map_err(ReloadError::Pipeline)?;
        self.shared.set_config(merged);
        Ok(())
    }
}
