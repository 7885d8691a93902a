//! What the daemon knows at run time, shared between its tasks: per-scanner counters and state,
//! the latest detections, the CoLa2 state, the notification topics.
//!
//! Counters are atomics written by one task each and read by `status`; the rest sits behind
//! short `std::sync::Mutex` sections that never span an `.await`.

use std::collections::{BTreeMap, VecDeque};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering::Relaxed};
use std::sync::{Arc, Mutex, RwLock};
use std::time::Duration;

use bytes::Bytes;
use dock_api::json::{DetectLine, StationJson};
use dock_api::method::subscribe::Topic;
use dock_api::source_lock::Locked;
use dock_config::SourceFilter;
use tokio::sync::{Notify, broadcast, mpsc, oneshot};
use tokio::time::Instant;

pub use dock_api::method::status::{Cola2State, DeviceInfo};

use crate::fanout::TopicChannel;
use crate::limits;
pub use crate::util::{Repeats, lock, log_now};

/// Per-scanner counters, written by the intake and the pipeline worker.
#[derive(Debug, Default)]
pub struct ScannerCounters {
    /// UDP datagrams received on the scanner's socket (from any source).
    pub datagrams: AtomicU64,
    /// Datagrams from an address other than the configured `source` or the sender locked onto,
    /// and complete scans with another device's serial number.
    pub rejected_source: AtomicU64,
    /// Complete scans refused as replays (scan number or time far behind the newest).
    pub replayed: AtomicU64,
    /// Partial scans the reassembler dropped to make room for a new identification.
    pub evicted: AtomicU64,
    /// Datagrams the reassembler refused (bad header, inconsistent fragment, limits).
    pub rejected: AtomicU64,
    /// Datagrams the reassembler could not parse at all.
    pub malformed: AtomicU64,
    /// Fragments received twice.
    pub duplicates: AtomicU64,
    /// Scans reassembled completely.
    pub scans: AtomicU64,
    /// Scans dropped incomplete (a fragment never came).
    pub incomplete: AtomicU64,
    /// Complete scans dropped because the pipeline was behind.
    pub dropped: AtomicU64,
    /// Complete scans the pipeline rejected (instance not parseable, missing blocks, ...).
    pub pipeline_errors: AtomicU64,
    /// Scans in which at least one station was found.
    pub detections: AtomicU64,
    /// Changes of the scanner's health or of the marker health of stations its scans showed
    /// (`crate::health`): the MQTT bridge republishes `status` on each.
    pub health_changes: AtomicU64,
}

impl ScannerCounters {
    /// Adds one to a counter.
    pub fn bump(c: &AtomicU64) {
        c.fetch_add(1, Relaxed);
    }
}

/// The CoLa2 part of a scanner's status.
#[derive(Clone, Debug)]
pub struct Cola2Status {
    /// Where the scanner's CoLa2 server is.
    pub address: SocketAddr,
    /// Current state.
    pub state: Cola2State,
    /// When the state was entered.
    pub since: Instant,
    /// Start-up attempts so far (successful or not).
    pub attempts: u64,
    /// Times the scanner was re-armed after going silent.
    pub rearms: u64,
    /// The last failure, as a sentence.
    pub last_error: Option<String>,
    /// Device identity, once read.
    pub device: Option<DeviceInfo>,
}

/// One scanner as the daemon runs it.
#[derive(Debug)]
pub struct ScannerState {
    /// Configured name.
    pub name: String,
    /// The bound UDP address (with the OS-chosen port when the configuration said 0).
    pub listen: SocketAddr,
    /// Accept datagrams from this address (and port) only.
    pub source: Option<SourceFilter>,
    /// The sender the intake is locked onto (see [`dock_api::source_lock`]); the intake writes
    /// it when the lock is taken or released.
    pub locked: Mutex<Option<Locked>>,
    /// No scan for this long makes the scanner "silent".
    pub silence: Duration,
    /// Counters.
    pub counters: ScannerCounters,
    /// Arrival times of the last completed scans, for the rate.
    pub recent_scans: Mutex<VecDeque<Instant>>,
    /// CoLa2 state, when `[scanner.cola2]` is configured.
    pub cola2: Mutex<Option<Cola2Status>>,
    /// Time from a scan's last datagram to its `scan` notification being serialized, ready for
    /// the fan-out ([`crate::fanout`]) to every subscriber that follows in the same thread, in
    /// microseconds, for the last [`limits::LATENCY_WINDOW`] scans.
    pub latency_us: Mutex<VecDeque<u32>>,
    /// The latest scan the pipeline used, for the `scan` method.
    pub latest_scan: Mutex<Option<Arc<ScanRecord>>>,
    /// Every scan's in-daemon latency since start, bucketed (the `/metrics` histogram).
    pub latency_histogram: LatencyHistogram,
}

/// Upper bounds (s) of the pipeline latency histogram's buckets: the detector takes about a
/// millisecond, so the buckets resolve 0.25–5 ms finely and then reach the 30 ms scan period
/// and beyond (a latency over a scan period means the pipeline is falling behind).
pub const LATENCY_BUCKETS_S: [f64; 12] = [
    0.000_25, 0.000_5, 0.001, 0.0015, 0.002, 0.003, 0.005, 0.01, 0.02, 0.03, 0.05, 0.1,
];

/// A cumulative latency histogram kept in atomics, written by the pipeline worker only.
#[derive(Debug, Default)]
pub struct LatencyHistogram {
    /// Observations at or below each bound of [`LATENCY_BUCKETS_S`] (not cumulative).
    buckets: [AtomicU64; LATENCY_BUCKETS_S.len()],
    /// All observations (those above the last bound are only here).
    count: AtomicU64,
    /// Sum of the observations in nanoseconds.
    sum_ns: AtomicU64,
}

impl LatencyHistogram {
    /// Adds one observation.
    pub fn observe(&self, latency: Duration) {
        let s = latency.as_secs_f64();
        if let Some(i) = LATENCY_BUCKETS_S.iter().position(|b| s <= *b) {
            self.buckets[i].fetch_add(1, Relaxed);
        }
        self.count.fetch_add(1, Relaxed);
        let ns = u64::try_from(latency.as_nanos()).unwrap_or(u64::MAX);
        self.sum_ns.fetch_add(ns, Relaxed);
    }

    /// (sum in s, count, buckets as (upper bound s, observations in that bucket alone)) as
    /// prometheus-client's encoder takes them (it accumulates); the last bucket, bound
    /// `f64::MAX`, is the encoder's `+Inf` and holds what is above the last bound.
    pub fn snapshot(&self) -> (f64, u64, Vec<(f64, u64)>) {
        let mut buckets: Vec<(f64, u64)> = LATENCY_BUCKETS_S
            .iter()
            .zip(&self.buckets)
            .map(|(b, c)| (*b, c.load(Relaxed)))
            .collect();
        let within: u64 = buckets.iter().map(|b| b.1).sum();
        let count = self.count.load(Relaxed).max(within);
        buckets.push((f64::MAX, count - within));
        let sum = self.sum_ns.load(Relaxed) as f64 * 1e-9;
        (sum, count, buckets)
    }
}

impl ScannerState {
    /// A scanner with zeroed counters.
    pub fn new(
        name: String,
        listen: SocketAddr,
        source: Option<SourceFilter>,
        silence: Duration,
    ) -> Self {
        ScannerState {
            name,
            listen,
            source,
            locked: Mutex::new(None),
            silence,
            counters: ScannerCounters::default(),
            recent_scans: Mutex::new(VecDeque::with_capacity(limits::RATE_WINDOW)),
            cola2: Mutex::new(None),
            latency_us: Mutex::new(VecDeque::with_capacity(limits::LATENCY_WINDOW)),
            latest_scan: Mutex::new(None),
            latency_histogram: LatencyHistogram::default(),
        }
    }

    /// Records one scan's in-daemon latency.
    pub fn record_latency(&self, latency: Duration) {
        self.latency_histogram.observe(latency);
        let us = u32::try_from(latency.as_micros()).unwrap_or(u32::MAX);
        let mut q = lock(&self.latency_us);
        if q.len() == limits::LATENCY_WINDOW {
            q.pop_front();
        }
        q.push_back(us);
    }

    /// (p50, p99, max) of the recorded latencies in microseconds, if any.
    pub fn latency_percentiles(&self) -> Option<(u32, u32, u32)> {
        let mut v: Vec<u32> = lock(&self.latency_us).iter().copied().collect();
        if v.is_empty() {
            return None;
        }
        v.sort_unstable();
        let at = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
        Some((at(0.5), at(0.99), v[v.len() - 1]))
    }

    /// Records a completed scan's arrival for the rate.
    pub fn record_scan(&self, at: Instant) {
        let mut q = lock(&self.recent_scans);
        if q.len() == limits::RATE_WINDOW {
            q.pop_front();
        }
        q.push_back(at);
    }

    /// Age of the last completed scan, if any.
    pub fn last_scan_age(&self, now: Instant) -> Option<Duration> {
        lock(&self.recent_scans)
            .back()
            .map(|t| now.saturating_duration_since(*t))
    }

    /// Scans per second over the recent window (at most [`limits::RATE_WINDOW`] scans, none
    /// older than [`limits::RATE_HORIZON`] before the last); 0 when the scanner is silent.
    pub fn scan_rate(&self, now: Instant) -> f64 {
        let q = lock(&self.recent_scans);
        let Some(last) = q.back().copied() else {
            return 0.0;
        };
        if now.saturating_duration_since(last) > self.silence {
            return 0.0;
        }
        let recent: Vec<Instant> = q
            .iter()
            .copied()
            .filter(|t| last.saturating_duration_since(*t) <= limits::RATE_HORIZON)
            .collect();
        let span = last.saturating_duration_since(recent[0]).as_secs_f64();
        if recent.len() >= 2 && span > 0.0 {
            (recent.len() - 1) as f64 / span
        } else {
            0.0
        }
    }
}

/// A scan the pipeline used, kept as cheaply as the pipeline can: the reassembled bytes (shared
/// with the intake's buffer, not copied), its detect line (shared with [`Latest`]) and the
/// detector and mount that processed it (shared). The `scan` method decodes it again and reruns
/// the (pure) detector on it in the request's own time, so the pipeline never builds the big
/// reply. It also carries what `status` shows of the pipeline thread's state after the scan
/// (the scanner's tape bias and clock filter), so that no lock of their own is taken per scan.
#[derive(Debug)]
pub struct ScanRecord {
    /// The reassembled data-output instance.
    pub bytes: Bytes,
    /// Its detect line, as the `scans` topic sent it.
    pub line: Arc<DetectLine>,
    /// The detector that processed it (a reload swaps in a new one for later scans).
    pub detector: Arc<dock_detect::Detector>,
    /// The scanner's mount at the time.
    pub mount: dock_detect::Mount,
    /// When its last datagram arrived.
    pub at: Instant,
    /// The pipeline's tape bias of this scanner after this scan.
    pub tape: Option<dock_api::pipeline::TapeStatus>,
    /// The scanner's clock filter after this scan (`crate::clock`).
    pub clock: dock_api::clock::ClockSnapshot,
    /// The scanner's health after this scan (`crate::health`), on the clock of `Shared::started`.
    pub health: dock_api::health::HealthTracker,
}

/// A detect line and when its scan came in.
#[derive(Clone, Debug)]
pub struct LineRecord {
    /// The line, shared with the scan record, the station records and the waiters.
    pub line: Arc<DetectLine>,
    /// When the scan's last datagram arrived.
    pub at: Instant,
}

/// The latest detection of one station: the line that carried it.
#[derive(Clone, Debug)]
pub struct StationRecord {
    /// The line and its time.
    pub record: LineRecord,
    /// Index of the station's object in `line.stations`.
    pub index: usize,
    /// Scans in which the station was found since start (or since the reload that added it).
    pub detections: u64,
}

impl StationRecord {
    /// The station object.
    pub fn station(&self) -> Option<&StationJson> {
        self.record.line.stations.get(self.index)
    }
}

/// The latest results, replaced by each scan: the daemon's one store of them. Every entry is an
/// `Arc` of the typed detect line it came in, serialized only when a request asks.
#[derive(Debug, Default)]
pub struct Latest {
    /// By station name.
    pub stations: BTreeMap<String, StationRecord>,
    /// By scanner index: the scanner's latest line (for its markers).
    pub scans: Vec<Option<LineRecord>>,
}

/// The notification topics. Publishers never wait: publishing ([`crate::fanout`]) writes each
/// notification to every subscriber's socket without waiting, and a slow subscriber only loses
/// its own oldest notifications.
#[derive(Debug, Default)]
pub struct Topics {
    /// Every processed scan (`scan` notifications, a detect line each).
    pub scans: TopicChannel,
    /// Stations as they are detected (`stations` notifications).
    pub stations: TopicChannel,
    /// Daemon status, on change and periodically (`status` notifications).
    pub status: TopicChannel,
    /// Every beam of every scan (`beams` notifications, [`crate::beams`]).
    pub beams: TopicChannel,
}

impl Topics {
    /// Publishes `line` to topic `t`'s subscribers ([`TopicChannel::publish`]).
    pub fn publish(&self, t: Topic, line: &Bytes) {
        self.get(t).publish(t, line);
    }

    /// One topic.
    pub fn get(&self, t: Topic) -> &TopicChannel {
        match t {
            Topic::Scans => &self.scans,
            Topic::Stations => &self.stations,
            Topic::Status => &self.status,
            Topic::Beams => &self.beams,
        }
    }
}

/// A request to the pipeline worker, which owns the detector state.
#[derive(Debug)]
pub enum Control {
    /// Clear a station's filter window; the answer is false for an unknown station.
    Reset {
        /// Station name.
        station: String,
        /// Answer.
        reply: oneshot::Sender<bool>,
    },
    /// Replace the station models (SIGHUP). Already validated.
    Reload {
        /// The new configuration.
        config: Box<dock_config::Config>,
        /// Answer: the pipeline's error, if it rejected the configuration.
        reply: oneshot::Sender<Result<(), dock_api::PipelineError>>,
    },
}

/// API-side counters.
#[derive(Debug, Default)]
pub struct ApiCounters {
    /// Clients connected now.
    pub clients: AtomicUsize,
    /// Clients accepted since start.
    pub accepted: AtomicU64,
    /// Connections refused because of the client cap.
    pub refused: AtomicU64,
    /// Requests answered.
    pub requests: AtomicU64,
    /// Requests answered with an error.
    pub errors: AtomicU64,
    /// Notifications lost by slow subscribers, all clients together.
    pub lost: AtomicU64,
    /// Configuration reloads that succeeded.
    pub reloads: AtomicU64,
    /// Configuration reloads rejected (the old one was kept).
    pub reload_failures: AtomicU64,
    /// Connections closed after `api.idle_timeout_ms` idle.
    pub idle_closed: AtomicU64,
    /// Idle connections closed at `api.max_clients` to make room for a new client.
    pub evicted: AtomicU64,
    /// `auth` requests with a wrong token.
    pub auth_failures: AtomicU64,
    /// Control requests refused on a connection that had not passed `auth`.
    pub unauthenticated: AtomicU64,
}

/// [`ClientSlot::idle_since_ns`] of a connection that has a subscription or a request in
/// flight: never idle, never evicted.
pub const BUSY: u64 = u64::MAX;

/// One connected client as the accept loop sees it, to find the longest idle one.
#[derive(Debug, Default)]
pub struct ClientSlot {
    /// Since when the connection has been idle (nanoseconds since start), or [`BUSY`].
    pub idle_since_ns: AtomicU64,
    /// Fired to close the connection so that a new client can have its place.
    pub evict: tokio_util::sync::CancellationToken,
}

/// The connected clients, for eviction at `api.max_clients`, and the rate limits of the log
/// lines that clients can cause per request.
#[derive(Debug, Default)]
pub struct Clients {
    slots: Mutex<BTreeMap<u64, Arc<ClientSlot>>>,
    next_id: AtomicU64,
    /// Per-request log lines (debug `request`), at most one per period.
    pub log_request: Mutex<Repeats>,
    /// `reset` done.
    pub log_reset: Mutex<Repeats>,
    /// `auth` with a wrong token.
    pub log_auth_failed: Mutex<Repeats>,
    /// Control request without `auth`.
    pub log_unauthenticated: Mutex<Repeats>,
    /// A connection dropped for an error.
    pub log_dropped: Mutex<Repeats>,
    /// A connection closed for idling, or evicted.
    pub log_idle: Mutex<Repeats>,
}

impl Clients {
    /// Registers a new connection (idle since `now_ns`); the id removes it again.
    pub fn register(&self, now_ns: u64) -> (u64, Arc<ClientSlot>) {
        let id = self.next_id.fetch_add(1, Relaxed);
        let slot = Arc::new(ClientSlot {
            idle_since_ns: AtomicU64::new(now_ns),
            evict: Default::default(),
        });
        lock(&self.slots).insert(id, slot.clone());
        (id, slot)
    }

    /// Forgets a connection that ended.
    pub fn remove(&self, id: u64) {
        lock(&self.slots).remove(&id);
    }

    /// Closes the connection that has been idle the longest, if any is idle; it is forgotten at
    /// once so that the next call picks another.
    pub fn evict_longest_idle(&self) -> bool {
        let mut slots = lock(&self.slots);
        let oldest = slots
            .iter()
            .map(|(id, s)| (s.idle_since_ns.load(Relaxed), *id))
            .filter(|(since, _)| *since != BUSY)
            .min();
        let Some((_, id)) = oldest else { return false };
        if let Some(slot) = slots.remove(&id) {
            slot.evict.cancel();
        }
        true
    }
}

/// HTTP-server counters (`[http]`).
#[derive(Debug, Default)]
pub struct HttpCounters {
    /// Connections open now (a page holds one for its live stream).
    pub clients: AtomicUsize,
    /// Connections accepted since start.
    pub accepted: AtomicU64,
    /// Connections refused at `http.max_clients` (answered 503).
    pub refused: AtomicU64,
    /// Idle connections closed at `http.max_clients` to make room for a new one.
    pub evicted: AtomicU64,
    /// Requests refused (421) for a `Host` the server does not answer to.
    pub misdirected: AtomicU64,
    /// Requests answered (any status).
    pub requests: AtomicU64,
    /// Requests answered with a 4xx or 5xx status by the router (unknown path, wrong method,
    /// timeout); hyper's own refusals (431, malformed heads) close the connection uncounted
    /// here but are in `connection_errors`.
    pub errors: AtomicU64,
    /// Connections that ended in a protocol error or a header timeout.
    pub connection_errors: AtomicU64,
    /// Of those, connections closed because the client stopped reading (a write made no
    /// progress for `http.request_timeout_ms`).
    pub stalled: AtomicU64,
    /// Live streams (`/events`) open now.
    pub live_clients: AtomicUsize,
    /// Live frames built (shared by every stream).
    pub frames: AtomicU64,
    /// Frames a slow stream skipped (it always gets the latest).
    pub skipped_frames: AtomicU64,
}

/// The API caps in force (from `[api]`).
#[derive(Clone, Copy, Debug)]
pub struct Caps {
    /// Most clients at once.
    pub max_clients: usize,
    /// Longest request line, bytes.
    pub max_line: usize,
    /// Notifications queued per subscriber and topic.
    pub subscriber_queue: usize,
    /// Largest `scans` of `verify` / `teach`.
    pub max_scans: u32,
    /// Largest `timeout_ms` of `verify` / `teach`.
    pub max_timeout: Duration,
    /// An idle connection is closed after this.
    pub idle_timeout: Duration,
}

impl Caps {
    /// The caps of a configuration.
    pub fn of(api: &dock_config::ApiConfig) -> Self {
        Caps {
            max_clients: api.max_clients,
            max_line: api.max_line_bytes,
            subscriber_queue: api.subscriber_queue.max(1),
            max_scans: u32::try_from(api.max_verify_scans).unwrap_or(u32::MAX),
            max_timeout: api.max_verify_timeout,
            idle_timeout: api.idle_timeout,
        }
    }
}

/// Everything the tasks share.
#[derive(Debug)]
pub struct Shared {
    /// When the daemon started.
    pub started: Instant,
    /// API caps.
    pub caps: Caps,
    /// The scanners, in configuration order.
    pub scanners: Vec<ScannerState>,
    /// The latest results.
    pub latest: Mutex<Latest>,
    /// The configuration in force, the daemon's one copy of it (a reload replaces it; the
    /// pipeline keeps its own working state derived from it).
    pub config: RwLock<Arc<dock_config::Config>>,
    /// Notification topics.
    pub topics: Topics,
    /// Processed scans, for `verify` and `teach`.
    pub detections: broadcast::Sender<Arc<DetectLine>>,
    /// Requests to the pipeline worker.
    pub control: mpsc::Sender<Control>,
    /// Woken on every state change worth a `status` notification.
    pub changed: Notify,
    /// API counters.
    pub api: ApiCounters,
    /// The connected clients.
    pub clients: Clients,
    /// The token control methods need.
    pub token: crate::access::Token,
    /// HTTP-server counters (zero when `[http]` is absent).
    pub http: HttpCounters,
    /// The HTTP server's bound address, when `[http]` is configured.
    pub http_listen: Option<SocketAddr>,
    /// Set while the pipeline worker is alive and keeping up (for the systemd watchdog):
    /// nanoseconds since start of its last heartbeat.
    pub worker_heartbeat_ns: AtomicU64,
    /// The MQTT bridge's state, when `[mqtt]` is configured.
    pub mqtt: Option<crate::mqtt::state::MqttState>,
    /// `verify` results, for the MQTT bridge (`verify/<station>`).
    pub verified: broadcast::Sender<Arc<dock_api::method::verify::Verify>>,
    /// Pushed odometry: its checks and the samples waiting for the pipeline worker.
    pub odometry: Mutex<crate::odometry::OdometryInbox>,
}

impl Shared {
    /// Nanoseconds since the daemon started (for the atomics above).
    pub fn since_start_ns(&self, now: Instant) -> u64 {
        u64::try_from(now.saturating_duration_since(self.started).as_nanos()).unwrap_or(u64::MAX)
    }

    /// The configuration in force.
    pub fn config(&self) -> Arc<dock_config::Config> {
        self.config
            .read()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    /// Puts a reloaded configuration in force.
    pub fn set_config(&self, config: dock_config::Config) {
        *self.config.write().unwrap_or_else(|p| p.into_inner()) = Arc::new(config);
    }

    /// Whether `station` is configured.
    pub fn has_station(&self, station: &str) -> bool {
        self.config().stations.iter().any(|s| s.name == station)
    }

    /// The configured station names.
    pub fn station_names(&self) -> Vec<String> {
        self.config()
            .stations
            .iter()
            .map(|s| s.name.clone())
            .collect()
    }
}
