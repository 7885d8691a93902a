//! The scanner side of the bridge: per scanner its `LaserScan` on `<scanner>/scan` (from
//! dockd's `beams` notifications), the scanners' mounts on `tf_static`, and `diagnostics` once
//! a second and at once when a level changes (from dockd's `status` notifications). Fed by the
//! main loop of [`crate::bridge`] (which owns the node: a scanner's publisher is made when its
//! first scan comes).

use std::collections::{BTreeMap, HashMap, HashSet};
use std::time::{Duration, SystemTime};

use dock_contract::beams::{Beams, BeamsNote, MountJson};
use ros2_client::{
    MessageTypeName, Node, Publisher, QosProfile,
    qos::{Durability, History, WhenFull},
};
use tokio::time::Instant;
use tracing::{info, warn};

use crate::diagnostics::{Counters, StatusView, diagnostic_array};
use crate::limit::Every;
use crate::msg::{DiagnosticArray, LaserScan, TfMessage, Time};
use crate::scan::{Ranges, laser_scan};

/// Scanners with a `<scanner>/scan` publisher, at most: each costs a DDS writer; a vehicle
/// has a few scanners.
pub const MAX_SCANNERS: usize = 16;

/// How a scanner's LaserScan is sent (`--scan-reliability`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ScanReliability {
    /// Reliable, keep last 1, as SICK's own driver (sick_safetyscanners2) publishes `scan`:
    /// matches reliable and best-effort subscribers alike.
    Reliable,
    /// Best effort, keep last 5: ROS's sensor-data profile (no retransmission).
    BestEffort,
}

/// What the scanner side is configured with.
#[derive(Clone, Debug)]
pub struct SensorOptions {
    /// Publish LaserScan and tf_static (dockd-ros2 subscribes to `beams`).
    pub scans: bool,
    /// Publish diagnostics (dockd-ros2 subscribes to `status`).
    pub diagnostics: bool,
    /// The parent frame of the scanners' frames (base_link).
    pub frame: String,
    /// `range_min`, `range_max` of the scans.
    pub ranges: Ranges,
    /// The scans' QoS.
    pub reliability: ScanReliability,
}

/// The scans' QoS.
pub fn scan_qos(r: ScanReliability) -> QosProfile {
    let q = QosProfile::publisher_default().durability(Durability::Volatile);
    match r {
        ScanReliability::Reliable => q
            .reliability_reliable(WhenFull::Wait(crate::bridge::PUBLISH_WAIT))
            .history(History::KeepLast { depth: 1 }),
        ScanReliability::BestEffort => q
            .reliability_best_effort()
            .history(History::KeepLast { depth: 5 }),
    }
}

/// tf_static's QoS, as tf2_ros's static broadcaster and listener have it: reliable,
/// transient local, keep last 1 (a late subscriber gets the last message).
pub fn tf_static_qos() -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::Wait(crate::bridge::PUBLISH_WAIT))
        .durability(Durability::TransientLocal)
        .history(History::KeepLast { depth: 1 })
}

fn create<T: serde::Serialize>(
    node: &mut Node,
    topic: &str,
    ty: MessageTypeName,
    qos: QosProfile,
) -> anyhow::Result<Publisher<T>> {
    let t = node
        .create_topic(&crate::bridge::name(node.namespace(), topic)?, ty, &qos)
        .map_err(|e| anyhow::anyhow!("topic {topic}: {e:?}"))?;
    node.create_publisher(&t, Some(qos))
        .map_err(|e| anyhow::anyhow!("publisher {topic}: {e:?}"))
}

struct Logs {
    scan: Every,
    publish: Every,
    scanners: Every,
}

/// The publishers and what they publish from.
pub struct Sensors {
    opts: SensorOptions,
    scans: HashMap<String, Publisher<LaserScan>>,
    /// Scanners whose topic could not be made (not a ROS name): not tried again per scan.
    refused: HashSet<String>,
    tf: Option<Publisher<TfMessage>>,
    diagnostics: Option<Publisher<DiagnosticArray>>,
    /// Each scanner's mount as its latest scan gave it.
    mounts: BTreeMap<String, MountJson>,
    /// The latest `status` and when it came.
    status: Option<(StatusView, Instant)>,
    /// Each scanner's counters at the last diagnostics.
    counters: BTreeMap<String, Counters>,
    /// The levels of the latest `status` ([`crate::diagnostics::levels`]).
    levels: Vec<(String, u8)>,
    beams: Beams,
    scratch: Vec<u8>,
    logs: Logs,
    /// LaserScans published since start.
    pub published: u64,
}

impl std::fmt::Debug for Sensors {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Sensors")
            .field("opts", &self.opts)
            .field("published", &self.published)
            .finish_non_exhaustive()
    }
}

impl Sensors {
    /// Makes the tf_static and diagnostics publishers (the scans' come with their scanners).
    pub fn new(node: &mut Node, opts: SensorOptions) -> anyhow::Result<Sensors> {
        let tf = opts
            .scans
            .then(|| {
                let ty = MessageTypeName::new("tf2_msgs", "TFMessage");
                create(node, "tf_static", ty, tf_static_qos())
            })
            .transpose()?;
        let diagnostics = opts
            .diagnostics
            .then(|| {
                let ty = MessageTypeName::new("diagnostic_msgs", "DiagnosticArray");
                create(node, "diagnostics", ty, crate::bridge::publish_qos())
            })
            .transpose()?;
        let every = |s| Every::new(Duration::from_secs(s));
        Ok(Sensors {
            opts,
            scans: HashMap::new(),
            refused: HashSet::new(),
            tf,
            diagnostics,
            mounts: BTreeMap::new(),
            status: None,
            counters: BTreeMap::new(),
            levels: Vec::new(),
            beams: Beams::default(),
            scratch: Vec::new(),
            logs: Logs {
                scan: every(10),
                publish: every(10),
                scanners: every(60),
            },
            published: 0,
        })
    }

    /// Publishes the LaserScan of one `beams` notification, and tf_static when the scanner's
    /// mount is new or changed.
    pub async fn on_beams(&mut self, node: &mut Node, note: BeamsNote) {
        let now = Instant::now();
        let scan = match laser_scan(&note, self.opts.ranges, &mut self.beams, &mut self.scratch) {
            Ok(s) => s,
            Err(e) => {
                if let Some(suppressed) = self.logs.scan.check(now) {
                    warn!(cause = %e, suppressed, "scan not published");
                }
                return;
            }
        };
        let stamp = scan.header.stamp;
        if !self.ensure_publisher(node, &note.scanner, now) {
            return;
        }
        if let Some(p) = self.scans.get(&note.scanner) {
            match p.async_publish(scan).await {
                Ok(()) => self.published += 1,
                Err(e) => {
                    if let Some(suppressed) = self.logs.publish.check(now) {
                        warn!(cause = ?e, scanner = %note.scanner, suppressed, "publish scan failed");
                    }
                }
            }
        }
        if self.mounts.get(&note.scanner) != Some(&note.mount) {
            self.mounts.insert(note.scanner.clone(), note.mount);
            self.publish_tf(stamp).await;
        }
    }

    /// Makes the scanner's `<scanner>/scan` publisher on its first scan; false when it has
    /// none (too many scanners, or its name is no ROS name).
    fn ensure_publisher(&mut self, node: &mut Node, scanner: &str, now: Instant) -> bool {
        if self.scans.contains_key(scanner) {
            return true;
        }
        if self.refused.contains(scanner) {
            return false;
        }
        if self.scans.len() + self.refused.len() >= MAX_SCANNERS {
            if let Some(suppressed) = self.logs.scanners.check(now) {
                warn!(%scanner, suppressed, limit = MAX_SCANNERS, "too many scanners; no scan topic for this one");
            }
            return false;
        }
        let topic = format!("{scanner}/scan");
        let ty = MessageTypeName::new("sensor_msgs", "LaserScan");
        match create(node, &topic, ty, scan_qos(self.opts.reliability)) {
            Ok(p) => {
                info!(%topic, frame = %crate::scan::laser_frame(scanner), "LaserScan: publishing scanner");
                self.scans.insert(scanner.to_owned(), p);
                true
            }
            Err(e) => {
                warn!(%scanner, cause = %e, "no scan topic for this scanner (not a valid ROS name?)");
                self.refused.insert(scanner.to_owned());
                false
            }
        }
    }

    async fn publish_tf(&mut self, at: Time) {
        let Some(p) = &self.tf else { return };
        let msg = crate::tf::static_transforms(&self.mounts, &self.opts.frame, at);
        info!(
            scanners = msg.transforms.len(),
            "tf_static: publishing the scanners' mounts"
        );
        if let Err(e) = p.async_publish(msg).await {
            warn!(cause = ?e, "publish tf_static failed");
        }
    }

    /// Keeps the latest `status`; publishes `diagnostics` at once when it changes a level (a
    /// condition set or cleared, a scanner silent or back).
    pub async fn on_status(&mut self, s: StatusView) {
        let levels = crate::diagnostics::levels(&s);
        self.status = Some((s, Instant::now()));
        if levels != self.levels {
            self.levels = levels;
            self.tick().await;
        }
    }

    /// Publishes `diagnostics` from the latest `status` (once a second, and on a change).
    pub async fn tick(&mut self) {
        let Some(p) = &self.diagnostics else { return };
        let now = Instant::now();
        let latest = self
            .status
            .as_ref()
            .map(|(s, at)| (s, now.saturating_duration_since(*at)));
        let msg = diagnostic_array(latest, &mut self.counters, wall_time());
        if let Err(e) = p.async_publish(msg).await
            && let Some(suppressed) = self.logs.publish.check(now)
        {
            warn!(cause = ?e, suppressed, "publish diagnostics failed");
        }
    }
}

/// The host's wall clock as a ROS stamp (diagnostics are stamped when published).
fn wall_time() -> Time {
    let d = SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .unwrap_or_default();
    Time {
        sec: i32::try_from(d.as_secs()).unwrap_or(i32::MAX),
        nanosec: d.subsec_nanos(),
    }
}
