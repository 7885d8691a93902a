//! `dockd-ros2`: publishes dockd's docking pose to ROS 2 for Nav2's docking server, and
//! forwards wheel odometry to dockd. See docs/ros2.md.

use std::path::PathBuf;

use anyhow::Context as _;
use clap::Parser;
use tokio::sync::{mpsc, watch};
use tokio_util::sync::CancellationToken;
use tracing::{error, info};

mod beams;
mod bridge;
mod client;
mod convert;
mod diagnostics;
mod limit;
mod msg;
mod scan;
mod sensors;
mod tf;

/// Detect lines waiting for the ROS side: a few scans (30 ms each); older ones are dropped
/// rather than published late.
const LINE_QUEUE: usize = 8;

/// Scans (`beams` notifications, 30 ms each) waiting for the ROS side; older ones are dropped
/// rather than published late.
const BEAMS_QUEUE: usize = 4;

/// `status` notifications waiting for the ROS side (one a second, or on a change).
const STATUS_QUEUE: usize = 4;

/// Odometry messages waiting for dockd (odometry comes at 20–100 Hz; a second's worth).
const ODOMETRY_QUEUE: usize = 64;

/// Log filter without RUST_LOG: RustDDS narrates discovery at info level; its warnings stay,
/// but for its UDP sender's, which warns of every datagram over 1500 bytes: a LaserScan (22 kB
/// for 2751 beams) goes out whole where the interface's MTU allows (loopback), fragmented
/// (DATA_FRAG) to the MTU elsewhere.
const DEFAULT_LOG: &str = "info,rustdds=warn,rustdds::network::udp_sender=error,ros2_client=warn";

/// Publishes dockd's docking pose on ROS 2 (`detected_dock_pose` for Nav2's docking server).
#[derive(Debug, Parser)]
#[command(name = "dockd-ros2", version)]
struct Args {
    /// dockd's JSON-RPC API: IP:PORT (`[api] listen`), or the path of its Unix socket
    /// (`[api] socket`, e.g. /run/dockd/api.sock; a path starts with '/' or '.').
    #[arg(long, default_value = "127.0.0.1:7070", value_name = "HOST:PORT|PATH")]
    dockd: client::Endpoint,
    /// File holding dockd's API token, sent with `auth` after each connection (odometry
    /// forwarding needs it). Default: `token` in $RUNTIME_DIRECTORY, else /run/dockd/token,
    /// where dockd keeps it and dockctl reads it. Read at every connection.
    #[arg(long, value_name = "FILE")]
    token_file: Option<PathBuf>,
    /// The odometry topic (`nav_msgs/msg/Odometry`, relative to the namespace) whose twists
    /// are forwarded to dockd's `odometry` method.
    #[arg(long, default_value = "odom", value_name = "TOPIC")]
    odom_topic: String,
    /// Do not subscribe to odometry nor forward it (dockd then estimates the motion itself).
    #[arg(long)]
    no_odometry: bool,
    /// ROS domain id: the flag, else $ROS_DOMAIN_ID, else 0 (as ROS 2 nodes choose theirs).
    #[arg(long, env = "ROS_DOMAIN_ID", default_value_t = 0, value_name = "N")]
    domain_id: u16,
    /// Node namespace; topics and services are relative to it.
    #[arg(long, default_value = "/")]
    namespace: String,
    /// Node name.
    #[arg(long, default_value = "dockd_ros2")]
    node_name: String,
    /// Frame of `detected_dock_pose` and the markers (dockd's base_link).
    #[arg(long, default_value = "base_link")]
    frame_id: String,
    /// Station published on `detected_dock_pose` (default: the only one, or the most
    /// recently seen).
    #[arg(long, value_name = "NAME")]
    station: Option<String>,
    /// This scan's docking pose (`dock`) or dockd's filtered one (`dock_filtered`).
    #[arg(long, value_enum, default_value_t = convert::PoseKind::Dock)]
    pose: convert::PoseKind,
    /// How services map onto DDS: as the robot's RMW does (`enhanced`: rmw_fastrtps, the
    /// default RMW; `cyclone`: rmw_cyclonedds).
    #[arg(long, value_enum, default_value_t = Mapping::Enhanced)]
    service_mapping: Mapping,
    /// Start with detection stopped (until the start service is called).
    #[arg(long)]
    stopped: bool,
    /// Write the man page and the bash, zsh and fish completions into DIR and exit (for
    /// packaging: scripts/package.sh).
    #[arg(long, value_name = "DIR", hide = true, exclusive = true)]
    generate_assets: Option<PathBuf>,
    /// Do not publish the scanners' scans (`<scanner>/scan`) nor their mounts (`tf_static`);
    /// dockd then sends no beams.
    #[arg(long)]
    no_scans: bool,
    /// Do not publish `diagnostics`.
    #[arg(long)]
    no_diagnostics: bool,
    /// The scans' `range_min` (m): valid beams nearer than this are -inf (REP 117).
    #[arg(long, default_value_t = 0.1, value_name = "M")]
    range_min: f32,
    /// The scans' `range_max` (m): valid beams farther than this are +inf. The scanner's
    /// range: 40 m for microScan3, nanoScan3 and outdoorScan3 up to type code 55, 64 m for 90.
    #[arg(long, default_value_t = 40.0, value_name = "M")]
    range_max: f32,
    /// The scans' QoS: `reliable` (keep last 1, as SICK's driver) or `best-effort`.
    #[arg(long, value_enum, default_value_t = sensors::ScanReliability::Reliable)]
    scan_reliability: sensors::ScanReliability,
}

/// The service mappings ROS 2's RMWs use.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum Mapping {
    /// rmw_fastrtps (and rmw_connextdds with the extended mapping).
    Enhanced,
    /// rmw_cyclonedds.
    Cyclone,
    /// The DDS-RPC basic mapping.
    Basic,
}

impl From<Mapping> for ros2_client::ServiceMapping {
    fn from(m: Mapping) -> Self {
        match m {
            Mapping::Enhanced => ros2_client::ServiceMapping::Enhanced,
            Mapping::Cyclone => ros2_client::ServiceMapping::Cyclone,
            Mapping::Basic => ros2_client::ServiceMapping::Basic,
        }
    }
}

fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| DEFAULT_LOG.into()),
        )
        .init();
    let args = Args::parse();
    if let Some(dir) = &args.generate_assets {
        return match cli_assets::write(<Args as clap::CommandFactory>::command(), dir) {
            Ok(_) => std::process::ExitCode::SUCCESS,
            Err(e) => {
                error!("cannot write into {}: {e}", dir.display());
                std::process::ExitCode::FAILURE
            }
        };
    }
    match run(args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            error!("{e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(args: Args) -> anyhow::Result<()> {
    let (min, max) = (args.range_min, args.range_max);
    anyhow::ensure!(
        min.is_finite() && max.is_finite() && 0.0 <= min && min < max,
        "--range-min {min} and --range-max {max}: need 0 <= range-min < range-max, both finite"
    );
    let token_file = args.token_file.clone().unwrap_or_else(|| {
        dock_contract::endpoint::token_file(std::env::var_os("RUNTIME_DIRECTORY").as_deref())
    });
    let rt = tokio::runtime::Runtime::new().context("tokio runtime")?;
    rt.block_on(async move {
        let shutdown = CancellationToken::new();
        let (lines_tx, lines_rx) = mpsc::channel(LINE_QUEUE);
        let (odo_tx, odo_rx) = mpsc::channel(ODOMETRY_QUEUE);
        let (active_tx, active_rx) = watch::channel(!args.stopped);
        let (beams_tx, beams_rx) = mpsc::channel(BEAMS_QUEUE);
        let (status_tx, status_rx) = mpsc::channel(STATUS_QUEUE);
        let mut topics = Vec::new();
        if !args.no_scans {
            topics.push("beams");
        }
        if !args.no_diagnostics {
            topics.push("status");
        }
        let client = client::Client {
            addr: args.dockd,
            token_file: Some(token_file),
            lines: lines_tx,
            odometry: odo_rx,
            active: active_rx,
            topics,
            beams: beams_tx,
            status: status_tx,
        };
        let c = tokio::spawn(client.run(shutdown.clone()));
        let namespace = format!("/{}", args.namespace.trim_start_matches('/'));
        let opts = bridge::Options {
            domain: args.domain_id,
            namespace,
            node: args.node_name,
            frame: args.frame_id.clone(),
            station: args.station,
            pose: args.pose,
            services: args.service_mapping.into(),
            odom_topic: (!args.no_odometry).then(|| args.odom_topic.clone()),
            sensors: sensors::SensorOptions {
                scans: !args.no_scans,
                diagnostics: !args.no_diagnostics,
                frame: args.frame_id,
                ranges: scan::Ranges {
                    min: args.range_min,
                    max: args.range_max,
                },
                reliability: args.scan_reliability,
            },
        };
        let links = bridge::Links {
            lines: lines_rx,
            odometry: odo_tx,
            active: active_tx,
            beams: beams_rx,
            status: status_rx,
        };
        let s = shutdown.clone();
        tokio::spawn(async move {
            let mut term =
                tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
            let terminated = async {
                match term.as_mut() {
                    Some(t) => t.recv().await,
                    None => std::future::pending().await,
                }
            };
            tokio::select! {
                _ = tokio::signal::ctrl_c() => info!("SIGINT; stopping"),
                _ = terminated => info!("SIGTERM; stopping"),
            }
            s.cancel();
        });
        let r = bridge::run(opts, links, shutdown.clone()).await;
        shutdown.cancel();
        let _ = c.await;
        r
    })
}
