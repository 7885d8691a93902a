//! Named limits on everything a client or a scanner can make grow.
//!
//! Each value says why it is that number. The caps a deployment may want to change (clients,
//! line length, subscriber queue, measurement size) are `[api]` keys of the configuration
//! instead (see `dock_config::ApiConfig`).

use std::time::Duration;

/// After a wrong token, how long a connection must wait before its next `auth` is checked:
/// one guess a second per connection, `api.max_clients` a second at most, against a token of
/// at least 128 bits. A person who mistyped waits one second.
pub const AUTH_RETRY_PAUSE: Duration = Duration::from_secs(1);

/// Requests one client may have in flight at once (only `verify` and `teach` wait). A client that
/// needs more is pipelining without reading its answers.
pub const MAX_PENDING_PER_CLIENT: usize = 16;

/// Completed scans waiting for the pipeline. One scanner delivers a scan every 30 ms; eight
/// queued scans is a quarter second of backlog, after which new scans are dropped (counted)
/// rather than delivered late.
pub const PIPELINE_QUEUE: usize = 8;

/// How long one write to a client may block before the client is dropped. A client that has
/// not read for this long is gone or stuck, and its socket buffer is already full.
pub const WRITE_TIMEOUT: Duration = Duration::from_secs(5);

/// At shutdown, how long a connection may take to hand its waiting `verify` / `teach` their
/// -32004 answers: a tenth of the one second a stop may take (`TimeoutStopSec=` and the
/// docs promise well within one), since the answers go out while the other tasks wind down.
pub const SHUTDOWN_WRITE_GRACE: Duration = Duration::from_millis(100);

/// Largest UDP payload the intake reads; a datagram cannot be larger.
pub const MAX_DATAGRAM: usize = 65_535;

/// Datagrams the intake reads from its socket per wake-up before it lets the runtime run
/// other tasks: a whole microScan3 scan is 8 datagrams, so one wake-up usually takes a scan or
/// more; the bound keeps a flood from holding a runtime thread.
pub const DATAGRAMS_PER_WAKE: usize = 64;

/// Notifications of one topic a subscriber's task writes at once when its queue holds several
/// (one vectored write); at most `api.subscriber_queue` are ever queued anyway.
pub const WRITE_BATCH: usize = 16;

/// How often a `status` notification goes out to subscribers when nothing changed.
pub const STATUS_PERIOD: Duration = Duration::from_secs(1);

/// How often a repeated error of the same kind is logged (once, then a summary at most this
/// often), so that a flood of bad datagrams cannot flood the journal.
pub const LOG_REPEAT_PERIOD: Duration = Duration::from_secs(10);

/// Scans older than this before the latest do not count towards the scan rate, so that a
/// scanner that paused and resumed shows its current rate.
pub const RATE_HORIZON: Duration = Duration::from_secs(2);

/// Scans whose in-daemon latency is kept per scanner for `status` (ten seconds at 33 Hz).
pub const LATENCY_WINDOW: usize = 330;

/// Scan arrival times kept per scanner for the scan rate in `status`.
pub const RATE_WINDOW: usize = 33;

/// Messages waiting in the MQTT client's request queue (rumqttc's bounded channel): one tick's
/// worth (a message per station and a status). Anything that waits longer than a tick is old
/// news: beyond it messages are dropped and counted, never queued for a broker that stalls.
pub const MQTT_QUEUE: usize = 8;

/// QoS 1 publishes written to the broker and not yet acknowledged. Every message written after
/// a broker (or the link) stalls reaches subscribers late, when it resumes: with one in flight,
/// at most one message per stall can, and its `host_time` says how old it is. On loopback or a
/// LAN a round trip is well under a millisecond, so one in flight carries hundreds of messages
/// a second; over a 20 ms link, 50.
pub const MQTT_INFLIGHT: u16 = 1;

/// A publish not acknowledged this long means the broker or the link has stalled: the
/// connection is dropped and reported (`connected: false`), whatever `mqtt.keep_alive_s` says.
/// Two seconds is a hundred round trips of a slow wireless link.
pub const MQTT_ACK_TIMEOUT: Duration = Duration::from_secs(2);

/// Largest `mqtt.ca_file` read: a PEM bundle of the public CAs is about 200 kB.
pub const MAX_CA_FILE: u64 = 1024 * 1024;

/// Largest MQTT message dockd publishes (a `status` of 16 scanners with CoLa2 is about 12 kB;
/// rumqttc's default of 10 kB would refuse it).
pub const MQTT_MAX_PAYLOAD: usize = 256 * 1024;

/// Largest MQTT packet accepted from the broker: dockd subscribes to nothing, so only
/// acknowledgements and pings come back.
pub const MQTT_MAX_INCOMING: usize = 16 * 1024;

/// First wait before reconnecting to the broker after a failure; it doubles up to
/// [`MQTT_BACKOFF_MAX`].
pub const MQTT_BACKOFF_INITIAL: Duration = Duration::from_millis(100);

/// Longest wait between reconnection attempts: a broker back from a restart has every vehicle
/// again within 2 s (and a connection attempt costs the broker little).
pub const MQTT_BACKOFF_MAX: Duration = Duration::from_secs(2);

/// How often the retained `status` topic is refreshed when no scanner changed state.
pub const MQTT_STATUS_PERIOD: Duration = Duration::from_secs(5);

/// How long a stopping daemon gives the bridge to publish `online = false` and disconnect.
pub const MQTT_GOODBYE: Duration = Duration::from_millis(500);

/// Largest `mqtt.password_file` read: a password is a line, not a file.
pub const MAX_PASSWORD_FILE: usize = 4096;
