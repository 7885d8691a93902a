//! The pipeline worker: owns the detector state (filter windows, fusion), runs the pipeline on
//! each complete scan off the I/O tasks (on the blocking pool), records the results and
//! publishes them to subscribers and waiters. It also carries out `reset` and reloads.
//!
//! Results are serialized once per scan; every subscriber gets the same bytes.

use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;
use std::time::Duration;

use dock_config::Config;
use dock_detect::{Detector, Mount};
use serde_json::Value;
use tokio::sync::mpsc;
use tokio::time::{Instant, MissedTickBehavior};
use tokio_util::sync::CancellationToken;
use tracing::{error, info, warn};

use crate::intake::Job;
use crate::pipeline::Pipeline;
use crate::rpc;
use crate::state::{
    Control, Detection, MarkersRecord, Repeats, ScanRecord, ScannerCounters, Shared, StationRecord,
    StationSample, lock,
};

/// How often the worker proves it is alive when no scans come (for the watchdog).
pub const HEARTBEAT: Duration = Duration::from_millis(250);

/// Runs until `shutdown` or until every intake task is gone.
pub async fn run(
    shared: Arc<Shared>,
    pipeline: Pipeline,
    config: Config,
    mut jobs: mpsc::Receiver<Job>,
    mut control: mpsc::Receiver<Control>,
    shutdown: CancellationToken,
) {
    // The `scan` method reruns the detector on stored scans; it shares this copy, which is
    // replaced whenever the pipeline's detector is (reload, rebuild).
    let mut detector = Arc::new(pipeline.detector().clone());
    let mut pipeline = Some(pipeline);
    let mut config = config;
    let mut heartbeat = tokio::time::interval(HEARTBEAT);
    heartbeat.set_missed_tick_behavior(MissedTickBehavior::Delay);
    let mut errors = Repeats::default();
    loop {
        tokio::select! {
            biased;
            _ = shutdown.cancelled() => return,
            Some(c) = control.recv() => match c {
                Control::Reset { station, reply } => {
                    let ok = pipeline.as_mut().is_some_and(|p| p.reset(&station));
                    if ok {
                        info!(%station, "station filter reset");
                    }
                    let _ = reply.send(ok);
                }
                Control::Reload { config: new, reply } => {
                    // In place: stations whose model did not change keep their filter window.
                    let r = match pipeline.as_mut() {
                        Some(p) => p.reload(&new),
                        None => Pipeline::new(&new).map(|p| pipeline = Some(p)),
                    };
                    match r {
                        Ok(()) => {
                            if let Some(p) = &pipeline {
                                detector = Arc::new(p.detector().clone());
                            }
                            let names: Vec<&str> =
                                new.stations.iter().map(|s| s.name.as_str()).collect();
                            lock(&shared.latest)
                                .stations
                                .retain(|k, _| names.contains(&k.as_str()));
                            config = *new;
                            let _ = reply.send(Ok(()));
                        }
                        Err(e) => {
                            let _ = reply.send(Err(e.to_string()));
                        }
                    }
                }
            },
            job = jobs.recv() => {
                let Some(job) = job else { return };
                let Some(p) = pipeline.take() else { return };
                let s = shared.clone();
                let used = config
                    .scanners
                    .get(job.scanner)
                    .map(|c| (detector.clone(), c.mount.clone()));
                match tokio::task::spawn_blocking(move || {
                    let mut p = p;
                    let r = process(&s, &mut p, &job, used);
                    (p, r)
                })
                .await
                {
                    Ok((p, r)) => {
                        pipeline = Some(p);
                        if let Err((scanner, cause)) = r
                            && let Some(suppressed) = errors.check(Instant::now())
                        {
                            warn!(scanner = %shared.scanners[scanner].name, %cause, suppressed,
                                "scan not usable");
                        }
                    }
                    Err(e) => {
                        // A panic in the detector is a bug; keep serving with fresh state.
                        error!(cause = %e, "pipeline panicked, state rebuilt");
                        match Pipeline::new(&config) {
                            Ok(p) => {
                                detector = Arc::new(p.detector().clone());
                                pipeline = Some(p);
                            }
                            Err(e) => {
                                error!(cause = %e, "cannot rebuild pipeline");
                                return;
                            }
                        }
                    }
                }
            }
            _ = heartbeat.tick() => {}
        }
        shared
            .worker_heartbeat_ns
            .store(shared.since_start_ns(Instant::now()), Relaxed);
    }
}

/// Runs the pipeline on one scan and publishes the result; `used` is the detector and mount
/// it runs with, recorded with the scan for the `scan` method. Errors carry the scanner index
/// and a sentence for the log.
fn process(
    shared: &Shared,
    pipeline: &mut Pipeline,
    job: &Job,
    used: Option<(Arc<Detector>, Mount)>,
) -> Result<(), (usize, String)> {
    let me = &shared.scanners[job.scanner];
    let fail = |cause: String| {
        ScannerCounters::bump(&me.counters.pipeline_errors);
        (job.scanner, cause)
    };
    let instance =
        sick_proto::Instance::parse(&job.bytes).map_err(|e| fail(format!("instance: {e}")))?;
    let now = job.received.saturating_duration_since(shared.started);
    let line = pipeline
        .on_instance(job.scanner, &instance, now)
        .map_err(|e| fail(e.to_string()))?;
    // Scans go out first: they are the latency-critical notification. The line is serialized
    // straight from the DTO (the field order of `dockctl detect`), once; every subscriber's
    // queue shares these bytes. The `Value`s for `latest` are built only after, and only for
    // the parts `latest` keeps (not the segments).
    if shared.topics.scans.receiver_count() > 0 {
        let _ = shared.topics.scans.send(rpc::notification("scan", &line));
    }
    me.record_latency(job.received.elapsed());
    let at = job.received;
    // The `stations` topic's entries are built only when someone listens.
    let notify_stations = shared.topics.stations.receiver_count() > 0;
    let mut samples = Vec::with_capacity(line.stations.len());
    let mut records = Vec::with_capacity(line.stations.len());
    let mut entries = Vec::new();
    for s in &line.stations {
        let Value::Object(object) =
            serde_json::to_value(s).map_err(|e| fail(format!("serialize: {e}")))?
        else {
            continue;
        };
        let record = StationRecord {
            object,
            scanners: s.scanners.clone(),
            at,
        };
        if notify_stations {
            entries.push(crate::cmd::stations::entry(&record, at));
        }
        records.push((s.station.clone(), record));
        samples.push(StationSample {
            station: s.station.clone(),
            markers: s.markers.clone(),
            pose: s.pose,
            dock: s.dock,
            held: s.held,
        });
    }
    let markers =
        match serde_json::to_value(&line.markers).map_err(|e| fail(format!("serialize: {e}")))? {
            Value::Array(a) => a,
            _ => Vec::new(),
        };
    {
        let mut latest = lock(&shared.latest);
        latest.markers[job.scanner] = Some(MarkersRecord { markers, at });
        latest.stations.extend(records);
    }
    // After `latest`: once `scan` shows this scan, `stations` and `markers` show it too.
    if let Some((detector, mount)) = used {
        let record = Arc::new(ScanRecord {
            bytes: job.bytes.clone(),
            line,
            detector,
            mount,
            at: job.received,
        });
        // The previous record is dropped after the lock is released.
        let previous = lock(&me.latest_scan).replace(record);
        drop(previous);
    }
    if !samples.is_empty() {
        ScannerCounters::bump(&me.counters.detections);
        if notify_stations {
            let _ = shared.topics.stations.send(rpc::notification(
                "stations",
                &serde_json::json!({ "stations": entries }),
            ));
        }
    }
    if shared.detections.receiver_count() > 0 {
        let _ = shared.detections.send(Arc::new(Detection {
            scanner: me.name.clone(),
            stations: samples,
        }));
    }
    Ok(())
}
