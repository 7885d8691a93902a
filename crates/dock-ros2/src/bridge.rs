//! The ROS 2 side: one node with the publishers, the `odom` subscription and the start/stop
//! services, fed by the dockd client's detect lines.

use std::collections::HashMap;
use std::time::Duration;

use dock_contract::json::DetectLine;
use futures::StreamExt;
use ros2_client::{
    Context, GraphEvent, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher, QosProfile,
    ServiceMapping, ServiceTypeName,
    dds::{ContextOptions, NodeEvent},
    qos::{Durability, History, WhenFull},
};
use tokio::sync::{mpsc, watch};
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;
use tracing::{info, warn};

use crate::client::OdometryParams;
use crate::convert::{self, PoseKind};
use crate::limit::Every;
use crate::msg::{MarkerArray, Odometry, PoseStamped, TriggerRequest, TriggerResponse};

/// Stations with a `dockd/<station>/correction` publisher, at most: each costs a DDS writer
/// and discovery traffic; dockd configurations have a handful of stations.
pub const MAX_STATIONS: usize = 64;

/// How long a reliable publish may wait for a slow reader's acknowledgements before the
/// sample is dropped (a scan comes every 30 ms; waiting longer only delays the next).
pub const PUBLISH_WAIT: Duration = Duration::from_millis(20);

/// What the ROS side is configured with.
#[derive(Clone, Debug)]
pub struct Options {
    /// ROS_DOMAIN_ID.
    pub domain: u16,
    /// Node namespace ("/" or "/robot1"); topics are relative to it.
    pub namespace: String,
    /// Node name.
    pub node: String,
    /// Frame of `detected_dock_pose` and the markers.
    pub frame: String,
    /// Station on `detected_dock_pose` (None: the only one, or the most recently seen).
    pub station: Option<String>,
    /// Raw or filtered pose.
    pub pose: PoseKind,
    /// How the start/stop services map onto DDS (the robot's RMW's way).
    pub services: ServiceMapping,
    /// The odometry topic whose twists go to dockd (relative to the namespace, e.g. `odom`);
    /// `None`: no subscription, nothing forwarded.
    pub odom_topic: Option<String>,
    /// The scanners' LaserScan, tf_static and diagnostics ([`crate::sensors`]).
    pub sensors: crate::sensors::SensorOptions,
}

/// Channels to the dockd client.
#[derive(Debug)]
pub struct Links {
    /// Detect lines from dockd.
    pub lines: mpsc::Receiver<DetectLine>,
    /// Odometry to dockd.
    pub odometry: mpsc::Sender<OdometryParams>,
    /// Detection on/off.
    pub active: watch::Sender<bool>,
    /// `beams` notifications from dockd (the scanners' scans).
    pub beams: mpsc::Receiver<dock_contract::beams::BeamsNote>,
    /// `status` notifications from dockd (for diagnostics).
    pub status: mpsc::Receiver<crate::diagnostics::StatusView>,
}

/// How often `diagnostics` is published (ROS's diagnostic_updater default: 1 Hz).
pub const DIAGNOSTICS_PERIOD: Duration = Duration::from_secs(1);

/// QoS of everything published: what Nav2's docking server subscribes `detected_dock_pose`
/// with (reliable, volatile, keep last 10).
pub fn publish_qos() -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::Wait(PUBLISH_WAIT))
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 10 })
}

/// QoS of the `odom` subscription: best effort, which matches reliable and best-effort
/// odometry publishers alike.
pub fn odom_qos() -> QosProfile {
    QosProfile::subscription_default()
        .reliability_best_effort()
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 10 })
}

/// The absolute name of `rel` (e.g. `dockd/markers`) in the namespace `ns` (e.g. `/` or
/// `/agv1`): `/dockd/markers`, `/agv1/dockd/markers`. Resolved here because ros2-client's
/// relative names in the root namespace come out as `rt//name` on the wire.
pub(crate) fn name(ns: &str, rel: &str) -> anyhow::Result<Name> {
    let (dir, base) = rel.rsplit_once('/').unwrap_or(("", rel));
    let mut space = ns.trim_end_matches('/').to_owned();
    if !dir.is_empty() {
        space.push('/');
        space.push_str(dir);
    }
    if space.is_empty() {
        space.push('/');
    }
    Name::new(&space, base).map_err(|e| anyhow::anyhow!("ROS name {rel:?} in {ns:?}: {e:?}"))
}

struct Publishers {
    pose: Publisher<PoseStamped>,
    markers: Publisher<MarkerArray>,
    corrections: HashMap<String, Publisher<PoseStamped>>,
}

fn pose_type() -> MessageTypeName {
    MessageTypeName::new("geometry_msgs", "PoseStamped")
}

fn publisher<T: serde::Serialize>(
    node: &mut Node,
    topic: &str,
    ty: MessageTypeName,
) -> anyhow::Result<Publisher<T>> {
    let qos = publish_qos();
    let t = node
        .create_topic(&name(node.namespace(), topic)?, ty, &qos)
        .map_err(|e| anyhow::anyhow!("topic {topic}: {e:?}"))?;
    node.create_publisher(&t, None)
        .map_err(|e| anyhow::anyhow!("publisher {topic}: {e:?}"))
}

/// Everything the main loop keeps between lines.
struct State {
    node: Node,
    opts: Options,
    pubs: Publishers,
    last_station: Option<String>,
    last_stamp: Option<crate::msg::Time>,
    logs: Logs,
    published: u64,
    /// Odometry messages handed to the dockd client, and skipped as malformed, since start.
    odom_forwarded: u64,
    odom_skipped: u64,
}

struct Logs {
    stamp: Every,
    publish: Every,
    odom: Every,
    stations: Every,
    missing: Every,
}

impl Publishers {
    fn new(node: &mut Node) -> anyhow::Result<Publishers> {
        Ok(Publishers {
            pose: publisher(node, "detected_dock_pose", pose_type())?,
            markers: publisher(
                node,
                "dockd/markers",
                MessageTypeName::new("visualization_msgs", "MarkerArray"),
            )?,
            corrections: HashMap::new(),
        })
    }
}

/// The subscription of the odometry topic, if one is forwarded.
fn odom_subscription(
    node: &mut Node,
    topic: Option<&str>,
) -> anyhow::Result<Option<ros2_client::Subscription<Odometry>>> {
    let Some(topic) = topic else { return Ok(None) };
    let t = node
        .create_topic(
            &name(node.namespace(), topic)?,
            MessageTypeName::new("nav_msgs", "Odometry"),
            &odom_qos(),
        )
        .map_err(|e| anyhow::anyhow!("topic {topic}: {e:?}"))?;
    let sub = node
        .create_subscription::<Odometry>(&t, None)
        .map_err(|e| anyhow::anyhow!("subscription {topic}: {e:?}"))?;
    Ok(Some(sub))
}

/// Runs the node until `shutdown`.
pub async fn run(
    opts: Options,
    mut links: Links,
    shutdown: CancellationToken,
) -> anyhow::Result<()> {
    let context = Context::with_options(ContextOptions::new().domain_id(opts.domain))
        .map_err(|e| anyhow::anyhow!("DDS participant on domain {}: {e:?}", opts.domain))?;
    let node_name = NodeName::new(&opts.namespace, &opts.node)
        .map_err(|e| anyhow::anyhow!("node name {}/{}: {e:?}", opts.namespace, opts.node))?;
    let mut node = context
        .new_node(node_name, NodeOptions::new().enable_rosout(false))
        .map_err(|e| anyhow::anyhow!("ROS node: {e:?}"))?;
    let spinner = node
        .spinner()
        .map_err(|e| anyhow::anyhow!("ROS spinner: {e:?}"))?;
    let spin = tokio::spawn(spinner.spin());
    let pubs = Publishers::new(&mut node)?;
    let odom = odom_subscription(&mut node, opts.odom_topic.as_deref())?;
    let trigger = ServiceTypeName::new("std_srvs", "Trigger");
    let service = |node: &mut Node, n: &str| {
        node.create_server::<TriggerRequest, TriggerResponse>(
            opts.services,
            &name(node.namespace(), n)?,
            &trigger,
            publish_qos(),
            publish_qos(),
        )
        .map_err(|e| anyhow::anyhow!("service {n}: {e:?}"))
    };
    let mut sensors = crate::sensors::Sensors::new(&mut node, opts.sensors.clone())?;
    let mut diagnostics = tokio::time::interval(DIAGNOSTICS_PERIOD);
    let start = service(&mut node, "dockd/start_detection")?;
    let stop = service(&mut node, "dockd/stop_detection")?;
    info!(domain = opts.domain, namespace = %opts.namespace, frame = %opts.frame,
        station = opts.station.as_deref().unwrap_or("(any)"), pose = ?opts.pose,
        odom = opts.odom_topic.as_deref().unwrap_or("(not forwarded)"), "ROS node up");
    let mut st = State::new(node, opts, pubs);
    let mut odom_stream = match &odom {
        Some(sub) => sub.async_stream().boxed(),
        None => futures::stream::pending().boxed(),
    };
    let mut start_stream = std::pin::pin!(start.receive_request_stream());
    let mut stop_stream = std::pin::pin!(stop.receive_request_stream());
    let mut graph = match st.node.status_receiver() {
        Some(r) => r.boxed(),
        None => futures::stream::pending().boxed(),
    };
    loop {
        tokio::select! {
            _ = shutdown.cancelled() => break,
            line = links.lines.recv() => {
                let Some(line) = line else { break };
                if *links.active.borrow() {
                    st.on_line(&line).await;
                }
            }
            note = links.beams.recv() => {
                let Some(note) = note else { break };
                sensors.on_beams(&mut st.node, note).await;
            }
            s = links.status.recv() => {
                let Some(s) = s else { break };
                sensors.on_status(s).await;
            }
            _ = diagnostics.tick() => sensors.tick().await,
            o = odom_stream.next() => {
                if let Some(o) = o {
                    let odo = o.map(|(m, _)| m).map_err(|e| format!("{e:?}"));
                    st.on_odometry(odo, &links.odometry);
                }
            }
            r = start_stream.next() => {
                if let Some(Ok((id, _))) = r {
                    let _ = links.active.send(true);
                    info!(published = st.published, "detection started (service)");
                    let resp = TriggerResponse { success: true, message: "detection started".into() };
                    let _ = start.async_send_response(id, resp).await;
                }
            }
            r = stop_stream.next() => {
                if let Some(Ok((id, _))) = r {
                    let _ = links.active.send(false);
                    info!(published = st.published, "detection stopped (service)");
                    let resp = TriggerResponse { success: true, message: "detection stopped".into() };
                    let _ = stop.async_send_response(id, resp).await;
                }
            }
            ev = graph.next() => {
                if let Some(NodeEvent::Graph(g)) = ev {
                    log_graph(&g);
                }
            }
        }
    }
    st.node.stop_spinner();
    spin.abort();
    Ok(())
}

/// Logs a DDS peer's reader or writer appearing or vanishing on one of the bridge's topics.
fn log_graph(g: &GraphEvent) {
    let (e, what) = match g {
        GraphEvent::EntityDeclared(e) => (e, "appeared"),
        GraphEvent::EntityUndeclared(e) => (e, "vanished"),
    };
    let Some(topic) = e.name.as_deref() else {
        return;
    };
    let ours = [
        "detected_dock_pose",
        "odom",
        "dockd/",
        "/scan",
        "tf_static",
        "diagnostics",
    ];
    if ours.iter().any(|t| topic.contains(t)) {
        info!(topic, kind = ?e.kind, type_name = e.type_name.as_deref().unwrap_or("?"),
            node = %e.node_name, "DDS peer {what}");
    }
}

impl State {
    fn new(node: Node, opts: Options, pubs: Publishers) -> State {
        let every = |s| Every::new(Duration::from_secs(s));
        State {
            node,
            opts,
            pubs,
            last_station: None,
            last_stamp: None,
            logs: Logs {
                stamp: every(10),
                publish: every(10),
                odom: every(10),
                stations: every(60),
                missing: every(10),
            },
            published: 0,
            odom_forwarded: 0,
            odom_skipped: 0,
        }
    }

    /// Publishes what one detect line shows.
    async fn on_line(&mut self, line: &DetectLine) {
        if line.stations.is_empty() && line.markers.is_empty() {
            return;
        }
        let now = Instant::now();
        let at = match convert::stamp(line) {
            Ok(t) => t,
            Err(e) => {
                if let Some(suppressed) = self.logs.stamp.check(now) {
                    warn!(cause = %e, suppressed, "detect line not published");
                }
                return;
            }
        };
        if self.last_stamp.is_some_and(|l| at < l) {
            warn!(
                scan = line.scan_number,
                "host_time went backwards (host clock stepped?)"
            );
        }
        self.last_stamp = Some(at);
        // The pose first: it is what Nav2 waits for; creating a station's correction
        // publisher (first sight) takes a while.
        self.publish_pose(line, at, now).await;
        let markers = convert::marker_array(line, &self.opts.frame, at);
        if let Err(e) = self.pubs.markers.async_publish(markers).await
            && let Some(suppressed) = self.logs.publish.check(now)
        {
            warn!(cause = ?e, suppressed, "publish dockd/markers failed");
        }
        for s in &line.stations {
            self.publish_correction(s, at, now).await;
        }
    }

    /// `detected_dock_pose` for the chosen station, if this scan shows it.
    async fn publish_pose(&mut self, line: &DetectLine, at: crate::msg::Time, now: Instant) {
        let opts = &self.opts;
        let Some(s) = convert::pick(line, opts.station.as_deref(), self.last_station.as_deref())
        else {
            if let Some(wanted) = &opts.station
                && !line.stations.is_empty()
                && let Some(suppressed) = self.logs.missing.check(now)
            {
                warn!(station = %wanted, suppressed, "scan shows other stations, not --station");
            }
            return;
        };
        if self.last_station.as_deref() != Some(s.station.as_str()) {
            info!(station = %s.station, "detected_dock_pose: publishing station");
            self.last_station = Some(s.station.clone());
        }
        let msg = convert::detected_dock_pose(s, opts.pose, &opts.frame, at);
        match self.pubs.pose.async_publish(msg).await {
            Ok(()) => self.published += 1,
            Err(e) => {
                if let Some(suppressed) = self.logs.publish.check(now) {
                    warn!(cause = ?e, suppressed, "publish detected_dock_pose failed");
                }
            }
        }
    }

    async fn publish_correction(
        &mut self,
        s: &dock_contract::json::StationJson,
        at: crate::msg::Time,
        now: Instant,
    ) {
        if !self.pubs.corrections.contains_key(&s.station) {
            if self.pubs.corrections.len() >= MAX_STATIONS {
                if let Some(suppressed) = self.logs.stations.check(now) {
                    warn!(station = %s.station, suppressed, limit = MAX_STATIONS,
                        "too many stations; no correction topic for this one");
                }
                return;
            }
            let topic = format!("dockd/{}/correction", s.station);
            match publisher(&mut self.node, &topic, pose_type()) {
                Ok(p) => {
                    info!(%topic, "correction topic created");
                    self.pubs.corrections.insert(s.station.clone(), p);
                }
                Err(e) => {
                    if let Some(suppressed) = self.logs.stations.check(now) {
                        warn!(station = %s.station, cause = %e, suppressed,
                            "no correction topic for this station (not a valid ROS name?)");
                    }
                    return;
                }
            }
        }
        let msg = convert::correction(s, at);
        if let Some(p) = self.pubs.corrections.get(&s.station)
            && let Err(e) = p.async_publish(msg).await
            && let Some(suppressed) = self.logs.publish.check(now)
        {
            warn!(cause = ?e, station = %s.station, suppressed, "publish correction failed");
        }
    }

    /// Checks and forwards one odometry message: its twist (`twist.twist`, base_link) and
    /// header stamp. A malformed one (not finite, a stamp before 1970, undecodable) is
    /// counted, logged (rate-limited) and skipped; dockd checks the rest.
    fn on_odometry(&mut self, odo: Result<Odometry, String>, to: &mpsc::Sender<OdometryParams>) {
        let now = Instant::now();
        match odo.and_then(|o| odometry_params(&o)) {
            Ok(p) => {
                self.odom_forwarded += 1;
                // Full: dockd is away or slow; odometry is only useful fresh.
                let _ = to.try_send(p);
            }
            Err(cause) => {
                self.odom_skipped += 1;
                if let Some(suppressed) = self.logs.odom.check(now) {
                    warn!(%cause, suppressed, skipped = self.odom_skipped,
                        forwarded = self.odom_forwarded, "odom message refused");
                }
            }
        }
    }
}

/// The `odometry` params of an `Odometry` message, or why it cannot be forwarded.
pub fn odometry_params(o: &Odometry) -> Result<OdometryParams, String> {
    let t = &o.twist.twist;
    let (vx, vy, wz) = (t.linear.x, t.linear.y, t.angular.z);
    if !(vx.is_finite() && vy.is_finite() && wz.is_finite()) {
        return Err(format!("twist not finite (vx {vx}, vy {vy}, wz {wz})"));
    }
    let stamp = o.header.stamp;
    if stamp.sec < 0 || stamp.nanosec >= 1_000_000_000 {
        return Err(format!("stamp {stamp:?} is not a time since 1970"));
    }
    Ok(OdometryParams {
        vx,
        vy,
        wz,
        time: convert::unix_seconds(stamp),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn odom(vx: f64, wz: f64, sec: i32, nanosec: u32) -> Odometry {
        use crate::msg::{Header, Pose, Time, Twist, TwistWithCovariance, Vector3};
        Odometry {
            header: Header {
                stamp: Time { sec, nanosec },
                frame_id: "odom".into(),
            },
            child_frame_id: "base_link".into(),
            pose: crate::msg::PoseWithCovariance {
                pose: Pose::planar(0.0, 0.0, 0.0),
                covariance: [[0.0; 6]; 6],
            },
            twist: TwistWithCovariance {
                twist: Twist {
                    linear: Vector3 {
                        x: vx,
                        y: 0.0,
                        z: 0.0,
                    },
                    angular: Vector3 {
                        x: 0.0,
                        y: 0.0,
                        z: wz,
                    },
                },
                covariance: [[0.0; 6]; 6],
            },
        }
    }

    #[test]
    fn odometry_forwards_the_twist_with_the_stamp_as_unix_seconds() {
        let p = odometry_params(&odom(0.25, 0.0873, 1_797_156_000, 512_000_000)).unwrap();
        assert_eq!((p.vx, p.vy, p.wz), (0.25, 0.0, 0.0873));
        assert!((p.time - 1_797_156_000.512).abs() < 1e-6, "{p:?}");
        let e = odometry_params(&odom(f64::NAN, 0.0, 1, 0)).unwrap_err();
        assert!(e.contains("not finite"), "{e}");
        let e = odometry_params(&odom(0.1, f64::INFINITY, 1, 0)).unwrap_err();
        assert!(e.contains("not finite"), "{e}");
        let e = odometry_params(&odom(0.1, 0.0, -5, 0)).unwrap_err();
        assert!(e.contains("not a time"), "{e}");
    }

    #[test]
    fn names_resolve_into_the_namespace_without_double_slashes() {
        let dds = |ns, rel| {
            let node = NodeName::new("/", "n").unwrap();
            name(ns, rel).unwrap().to_dds_name("rt", &node, "")
        };
        assert_eq!(dds("/", "detected_dock_pose"), "rt/detected_dock_pose");
        assert_eq!(dds("/", "dockd/markers"), "rt/dockd/markers");
        assert_eq!(
            dds("/agv1", "dockd/AS1/correction"),
            "rt/agv1/dockd/AS1/correction"
        );
        assert_eq!(dds("/agv1/", "odom"), "rt/agv1/odom");
    }
}
