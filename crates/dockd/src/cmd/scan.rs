//! `scan`: the latest scan of one scanner with everything `dockctl plot` draws — the detect
//! line, the points with their reflectivity and reflector bit, the straight segments, the coded
//! faces with their sub-faces and bits, the threshold, and the station models under the fit.
//!
//! The pipeline only keeps the scan's bytes, its detect line and the detector that ran (see
//! [`crate::state::ScanRecord`]); this request decodes the scan again and reruns the pure
//! detector on it, on the blocking pool and one request at a time, so the reply (about 200 KB
//! for a 2751-beam scan) costs the pipeline nothing.

use dock_api::method::millis;
use dock_api::method::scan::Params;
use dock_api::rpc::{ErrorData, RpcError, code};
use dock_api::{DetectLine, ScanPicture};
use tokio::sync::Semaphore;
use tokio::time::Instant;

use crate::state::{ScanRecord, Shared, lock};

/// Replies built at once, daemon-wide. Building one takes a core for about a millisecond; on a
/// two-core vehicle computer one at a time leaves the other core to the pipeline however many
/// clients ask.
pub const CONCURRENT_REPLIES: usize = 1;

static BUILDING: Semaphore = Semaphore::const_new(CONCURRENT_REPLIES);

/// The latest scan of the scanner, as a [`ScanPicture`] with `age_ms`.
pub async fn execute(p: Params, shared: &Shared) -> Result<ScanPicture, RpcError> {
    let index = scanner_index(&p, shared)?;
    let me = &shared.scanners[index];
    let Some(record) = lock(&me.latest_scan).clone() else {
        let c = &me.counters;
        return Err(RpcError::new(
            code::NO_SCAN,
            format!(
                "scanner {:?} has no scan through the pipeline yet ({} complete scans received, \
                 {} refused by the pipeline); see `status` and the daemon's log",
                me.name,
                c.scans.load(std::sync::atomic::Ordering::Relaxed),
                c.pipeline_errors.load(std::sync::atomic::Ordering::Relaxed),
            ),
        )
        .with_data(ErrorData::Scanner {
            scanner: me.name.clone(),
        }));
    };
    let _permit = BUILDING.acquire().await.map_err(|_| {
        RpcError::new(
            code::INTERNAL_ERROR,
            "internal error: reply semaphore closed",
        )
    })?;
    let age = millis(Instant::now().saturating_duration_since(record.at));
    let built = tokio::task::spawn_blocking(move || picture(&record))
        .await
        .map_err(|e| {
            RpcError::new(
                code::INTERNAL_ERROR,
                format!("internal error: building the scan reply failed: {e}"),
            )
        })??;
    Ok(ScanPicture {
        age_ms: Some(age),
        ..built
    })
}

/// Which scanner `p` names, or the only one.
fn scanner_index(p: &Params, shared: &Shared) -> Result<usize, RpcError> {
    let names: Vec<&str> = shared.scanners.iter().map(|s| s.name.as_str()).collect();
    let known = || ErrorData::Scanners {
        scanners: names.iter().map(|n| n.to_string()).collect(),
    };
    match &p.scanner {
        Some(name) => names.iter().position(|n| n == name).ok_or_else(|| {
            RpcError::invalid_params(
                "scan",
                format!(
                    "unknown scanner {name:?}; configured scanners: {}",
                    names.join(", ")
                ),
            )
            .with_data(known())
        }),
        None if names.len() == 1 => Ok(0),
        None => Err(RpcError::invalid_params(
            "scan",
            format!(
                "{} scanners are configured, name one with {{\"scanner\":\"{}\"}}; configured \
                 scanners: {}",
                names.len(),
                names.first().copied().unwrap_or("NAME"),
                names.join(", ")
            ),
        )
        .with_data(known())),
    }
}

/// Decodes the recorded scan and reruns the detector that processed it.
pub fn picture(record: &ScanRecord) -> Result<ScanPicture, RpcError> {
    ScanPicture::rebuild(
        &record.bytes,
        DetectLine::clone(&record.line),
        &record.detector,
        &record.mount,
    )
    // The pipeline accepted these very bytes, so this cannot fail short of a bug.
    .map_err(|e| RpcError::new(code::INTERNAL_ERROR, format!("internal error: {e}")))
}

#[cfg(test)]
mod tests {
    use std::net::SocketAddr;
    use std::sync::Arc;
    use std::time::Duration;

    use bytes::Bytes;
    use serde_json::json;
    use sick_proto::encode::OwnedInstance;
    use sick_proto::wire::data_header::DataHeader;
    use sick_proto::{BeamRecord, BeamStatus, DerivedValues};

    use super::*;
    use crate::state::ScannerState;
    use dock_api::Pipeline;
    use dock_api::method::Method;

    const CONFIG: &str = r#"
[api]
listen = "127.0.0.1:0"

[[scanner]]
name = "front"
listen = "127.0.0.1:0"
mount = { x = 0.4, y = 0.0, yaw_deg = 0.0 }

[[scanner]]
name = "rear"
listen = "127.0.0.1:0"
mount = { x = -0.4, y = 0.0, yaw_deg = 180.0 }

[codes]
bits = 3

[[station]]
name = "AS1"
dock = { x = 0.0, y = -0.55, yaw_deg = 90.0 }

[[station.marker]]
name = "left"
centre = [-0.60, 0.06]
faces = [
  { code = 7, from = [-0.75, 0.0], to = [-0.54, 0.0] },
  { code = 5, from = [-0.54, 0.0], to = [-0.54, 0.21] },
]

[[station.marker]]
name = "right"
centre = [0.60, 0.06]
faces = [
  { code = 7, from = [0.54, 0.0], to = [0.75, 0.0] },
  { code = 2, from = [0.54, 0.0], to = [0.54, 0.21] },
]
"#;

    fn config() -> dock_config::Config {
        dock_config::parse(CONFIG, "test").unwrap()
    }

    /// A daemon's shared state for `config`, with no scan recorded.
    fn shared(config: &dock_config::Config) -> Shared {
        let addr: SocketAddr = "127.0.0.1:0".parse().unwrap();
        let scanners: Vec<ScannerState> = config
            .scanners
            .iter()
            .map(|s| ScannerState::new(s.name.clone(), addr, None, Duration::from_secs(1)))
            .collect();
        Shared {
            started: Instant::now(),
            caps: crate::state::Caps::of(&config.api),
            latest: std::sync::Mutex::new(crate::state::Latest {
                stations: Default::default(),
                scans: vec![None; scanners.len()],
            }),
            scanners,
            config: std::sync::RwLock::new(Arc::new(config.clone())),
            topics: crate::state::Topics::default(),
            detections: tokio::sync::broadcast::channel(1).0,
            control: tokio::sync::mpsc::channel(1).0,
            changed: tokio::sync::Notify::new(),
            api: Default::default(),
            clients: Default::default(),
            token: crate::access::Token::new("test", "unused".into()),
            http: Default::default(),
            http_listen: None,
            worker_heartbeat_ns: Default::default(),
            mqtt: None,
            verified: tokio::sync::broadcast::channel(1).0,
            odometry: std::sync::Mutex::new(crate::cmd::odometry::Intake::channel().0),
        }
    }

    /// A scan of a flat wall 1 m ahead: `beams` beams over 90°, every fourth one invalid.
    fn wall_instance(beams: u16) -> Vec<u8> {
        let start_deg = 45.0; // SICK coordinates: 90° is the front.
        let res_deg = 90.0 / f64::from(beams);
        let records = (0..beams)
            .map(|i| {
                let a = (start_deg + f64::from(i) * res_deg - 90.0).to_radians();
                BeamRecord {
                    distance: (1000.0 / a.cos()).round() as u16,
                    reflectivity: 40 + (i % 7) as u8,
                    status: if i % 4 == 3 {
                        BeamStatus(0)
                    } else {
                        BeamStatus::VALID
                    },
                }
            })
            .collect();
        let units = f64::from(1u32 << 22);
        OwnedInstance {
            header: DataHeader {
                version_indicator: b'R',
                version_major: 1,
                serial_number: 1,
                sequence: 9,
                scan_number: 9,
                date_days: 20_070,
                time_ms: 36_000_000,
                ..DataHeader::default()
            },
            derived: Some(DerivedValues {
                multiplication_factor: 1,
                num_beams: beams,
                scan_time_ms: 30,
                start_angle: (start_deg * units).round() as i32,
                angular_resolution: (res_deg * units).round() as i32,
                interbeam_period_us: 11,
            }),
            beams: Some(records),
            ..OwnedInstance::default()
        }
        .encode()
    }

    fn record(config: &dock_config::Config, scanner: usize, bytes: Vec<u8>) -> ScanRecord {
        let mut p = Pipeline::new(config).unwrap();
        let inst = sick_proto::Instance::parse(&bytes).unwrap();
        let line = p
            .on_instance(scanner, &inst, Duration::from_millis(5))
            .unwrap();
        ScanRecord {
            bytes: Bytes::from(bytes),
            line: Arc::new(line),
            detector: p.detector().clone(),
            mount: config.scanners[scanner].mount.clone(),
            at: Instant::now(),
            tape: None,
            clock: dock_api::clock::ClockSync::new().snapshot(),
            health: Default::default(),
        }
    }

    fn err(r: Result<ScanPicture, RpcError>) -> RpcError {
        r.expect_err("an error")
    }

    #[test]
    fn params_are_checked() {
        for params in [
            json!({"scanner": 3}),
            json!({"scanner": "front", "beams": true}),
            json!(["front"]),
        ] {
            let e = Method::parse("scan", Some(params.clone())).unwrap_err();
            assert_eq!(e.code, code::INVALID_PARAMS, "{params}: {e}");
            assert!(e.message.contains("`scan`"), "{e}");
        }
        assert!(Method::parse("scan", None).is_ok());
    }

    #[tokio::test]
    async fn unknown_or_missing_scanner_names_the_configured_ones() {
        let cfg = config();
        let s = shared(&cfg);
        let e = err(execute(
            Params {
                scanner: Some("side".into()),
            },
            &s,
        )
        .await);
        assert_eq!(e.code, code::INVALID_PARAMS);
        assert!(e.message.contains("unknown scanner \"side\""), "{e}");
        assert!(e.message.contains("front, rear"), "{e}");
        assert_eq!(
            e.data,
            Some(ErrorData::Scanners {
                scanners: vec!["front".into(), "rear".into()]
            })
        );
        // Two scanners: the name is required.
        let e = err(execute(Params::default(), &s).await);
        assert_eq!(e.code, code::INVALID_PARAMS);
        assert!(e.message.contains("{\"scanner\":\"front\"}"), "{e}");
    }

    #[tokio::test]
    async fn no_scan_yet_is_an_error_with_the_counts() {
        let cfg = config();
        let s = shared(&cfg);
        s.scanners[1]
            .counters
            .scans
            .store(3, std::sync::atomic::Ordering::Relaxed);
        s.scanners[1]
            .counters
            .pipeline_errors
            .store(3, std::sync::atomic::Ordering::Relaxed);
        let e = err(execute(
            Params {
                scanner: Some("rear".into()),
            },
            &s,
        )
        .await);
        assert_eq!(e.code, code::NO_SCAN);
        assert!(e.message.contains("\"rear\""), "{e}");
        assert!(
            e.message.contains("3 complete scans received, 3 refused"),
            "{e}"
        );
    }

    #[tokio::test]
    async fn the_reply_carries_every_valid_beam_and_the_detect_line() {
        let cfg = config();
        let s = shared(&cfg);
        let rec = record(&cfg, 1, wall_instance(400));
        let line = DetectLine::clone(&rec.line);
        *lock(&s.scanners[1].latest_scan) = Some(Arc::new(rec));
        let r = execute(
            Params {
                scanner: Some("rear".into()),
            },
            &s,
        )
        .await
        .unwrap();
        assert_eq!(r.detect, line);
        assert_eq!(r.beams, 400);
        assert_eq!(r.counts.beams_status, 100);
        assert_eq!(r.points.len(), 400 - 100 - r.counts.beams_range);
        assert!(r.points.iter().all(|p| p.beam % 4 != 3));
        // The rear scanner looks backwards from x = -0.4: the wall is at x = -1.4.
        assert!(
            r.points.iter().all(|p| (p.x + 1.4).abs() < 2e-3),
            "{:?}",
            &r.points[..3]
        );
        assert_eq!(r.scanner_origin, [-0.4, 0.0]);
        assert!(!r.straight_segments.is_empty());
        assert!(r.coded_faces.is_empty() && r.models.is_empty());
        assert!(r.age_ms.is_some());
        // The same DTO comes back from JSON (what dockctl reads).
        let v = serde_json::to_value(&r).unwrap();
        assert_eq!(v["detect"]["scanner"], "rear");
        let back: ScanPicture = serde_json::from_value(v).unwrap();
        assert_eq!(back, r);
    }
}
