//! The pipeline worker: owns the detector state (filter windows, fusion), each scanner's clock
//! filter and the pushed odometry on its way to the pipeline; runs the pipeline on each complete
//! scan off the I/O tasks, records the results and publishes them to subscribers and waiters.
//! It also carries out `reset` and reloads. What `status` shows of its state (tape bias,
//! clock filter) goes out with each scan's [`ScanRecord`], so a scan takes no lock of its own
//! for it.
//!
//! It runs on one OS thread of its own ([`spawn`]: a current-thread runtime that has the
//! worker's task and the scanners' intake tasks and nothing else), so a scan costs one
//! wake-up of that thread: its datagrams are read, the pipeline runs inline and its
//! notifications are written to the subscribers' sockets ([`crate::fanout`]) before the thread
//! sleeps again, with no hand-off between threads. The API's tasks never run on
//! that thread, so no request delays a scan; a panic in the detector is caught per scan and the
//! state rebuilt.
//!
//! Results are serialized once per scan; every subscriber gets the same bytes. Those buffers
//! are what a scan allocates here in steady state: the line is a past one refilled
//! (`Pipeline::on_instance_into`) and the scan record the one it replaces, once nobody else
//! holds them (docs/performance.md, "allocations outside the detector").

use std::panic::AssertUnwindSafe;
use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;
use std::time::Duration;

use bytes::Bytes;
use dock_api::clock::ClockSync;
use dock_api::method::stations::StationsOf;
use dock_api::method::subscribe::Topic;
use dock_api::rpc;
use dock_api::{DetectLine, Pipeline};
use tokio::sync::mpsc;
use tokio::time::{Instant, MissedTickBehavior};
use tokio_util::sync::CancellationToken;
use tracing::{error, info, warn};

use crate::intake::Job;
use crate::state::{
    Control, LineRecord, Repeats, ScanRecord, ScannerCounters, Shared, StationRecord, lock, log_now,
};

/// How often the worker proves it is alive when no scans come (for the watchdog).
pub const HEARTBEAT: Duration = Duration::from_millis(250);

pub use crate::odometry::OdometrySample;

/// What the pipeline thread alone holds besides the pipeline, kept across a rebuilt pipeline.
struct Own {
    /// Each scanner's clock on the host's, in configuration order.
    clocks: Vec<ClockSync>,
    /// Accepted odometry samples, taken before each scan and at each heartbeat.
    odometry: mpsc::Receiver<OdometrySample>,
    /// The length of the last `scan` notification, so that the next is serialized into one
    /// allocation of about its size.
    scan_note_len: usize,
    /// The same for `stations`.
    stations_note_len: usize,
    /// Lines of past scans, newest last: one nobody else holds any more is refilled for the
    /// next scan (`Pipeline::on_instance_into`), so that a line's strings and lists are not
    /// allocated anew per scan.
    lines: Vec<Arc<DetectLine>>,
    /// The scan record the latest replaced, when nobody else held it: the next is written
    /// into it.
    spare_record: Option<Arc<ScanRecord>>,
    /// Writes `beams` notifications (its scratch buffers reused from scan to scan).
    beams: dock_api::beams::BeamsWriter,
    /// Each scanner's health and the stations' marker health (`crate::health`).
    health: crate::health::HealthWork,
}

/// Past lines the worker keeps for reuse: each scanner's latest and each station's are held by
/// `state::Latest` (and the scan record) until replaced, so a few more than the scanners seen
/// together always include a free one; when none is, a new line is made.
const LINES_KEPT: usize = 8;

/// Room beyond the last notification's length for the next one (a line grows by a marker or
/// a station now and then).
const NOTE_SLACK: usize = 256;

/// A notification, serialized once into one buffer sized after the last of its topic
/// (`last_len`, updated).
fn note(last_len: &mut usize, method: &str, params: &impl serde::Serialize) -> Bytes {
    let note = rpc::notification_sized(method, params, *last_len + NOTE_SLACK);
    *last_len = note.len();
    note
}

impl Own {
    /// A line to fill: a past one nobody else holds (its buffers reused), else a new one.
    fn take_line(&mut self) -> Arc<DetectLine> {
        match self
            .lines
            .iter_mut()
            .position(|l| Arc::get_mut(l).is_some())
        {
            Some(i) => self.lines.remove(i),
            None => Arc::default(),
        }
    }

    /// Keeps `line` for reuse once its holders let go of it.
    fn keep_line(&mut self, line: Arc<DetectLine>) {
        if self.lines.len() >= LINES_KEPT {
            self.lines.remove(0);
        }
        self.lines.push(line);
    }

    /// `record` in the spare record's allocation when there is one, else in a new one.
    fn record(&mut self, record: ScanRecord) -> Arc<ScanRecord> {
        match self.spare_record.take() {
            Some(mut spare) => match Arc::get_mut(&mut spare) {
                Some(r) => {
                    *r = record;
                    spare
                }
                None => Arc::new(record),
            },
            None => Arc::new(record),
        }
    }

    /// The scan's `beams` notification, when someone subscribed ([`crate::beams`]).
    fn publish_beams(
        &mut self,
        shared: &Shared,
        pipeline: &Pipeline,
        scanner: usize,
        line: &DetectLine,
        instance: &sick_proto::Instance<'_>,
    ) {
        let (clock, mount) = (self.clocks.get(scanner), pipeline.mount(scanner));
        crate::beams::publish(shared, &mut self.beams, clock, line, instance, mount);
    }

    /// Hands the waiting odometry samples to the pipeline.
    fn drain_odometry(&mut self, pipeline: &mut Pipeline) {
        while let Ok((at, twist)) = self.odometry.try_recv() {
            pipeline.on_odometry(twist, at);
        }
    }
}

/// What the pipeline thread reads: each scanner's socket, in configuration order, and the
/// reassembly limits of its intake.
#[derive(Debug)]
pub struct Intakes {
    /// The scanners' bound sockets (non-blocking).
    pub sockets: Vec<std::net::UdpSocket>,
    /// The reassembler's limits.
    pub reassembly: sick_proto::reassembly::Limits,
}

/// Runs the worker and every scanner's intake on one thread of its own, with a current-thread
/// runtime for their sockets, timers and channels: a scan's datagrams, its pipeline
/// run and its notifications cost one wake-up of one thread, and no hand-off between threads.
/// The returned handle ends when the worker does.
pub fn spawn(
    shared: Arc<Shared>,
    pipeline: Pipeline,
    intakes: Intakes,
    control: mpsc::Receiver<Control>,
    odometry: mpsc::Receiver<OdometrySample>,
    shutdown: CancellationToken,
) -> std::io::Result<std::thread::JoinHandle<()>> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    std::thread::Builder::new()
        .name("dockd-pipeline".into())
        .spawn(move || {
            rt.block_on(async move {
                let jobs = start_intakes(&shared, intakes, &shutdown);
                run(shared, pipeline, jobs, control, odometry, shutdown).await;
            });
        })
}

/// Spawns each scanner's intake task on the current runtime (the pipeline thread's), all
/// feeding the returned queue; a socket the runtime cannot take cancels `shutdown`.
fn start_intakes(
    shared: &Arc<Shared>,
    intakes: Intakes,
    shutdown: &CancellationToken,
) -> mpsc::Receiver<Job> {
    let (jobs_tx, jobs) = mpsc::channel(crate::limits::PIPELINE_QUEUE);
    for (i, socket) in intakes.sockets.into_iter().enumerate() {
        match tokio::net::UdpSocket::from_std(socket) {
            Ok(socket) => {
                tokio::spawn(crate::intake::run(
                    shared.clone(),
                    i,
                    socket,
                    intakes.reassembly,
                    jobs_tx.clone(),
                    shutdown.clone(),
                ));
            }
            Err(e) => {
                error!(scanner = %shared.scanners[i].name, cause = %e,
                    "cannot read the scanner's socket");
                shutdown.cancel();
            }
        }
    }
    jobs
}

/// Runs until `shutdown` or until every intake task is gone.
pub async fn run(
    shared: Arc<Shared>,
    pipeline: Pipeline,
    mut jobs: mpsc::Receiver<Job>,
    mut control: mpsc::Receiver<Control>,
    odometry: mpsc::Receiver<OdometrySample>,
    shutdown: CancellationToken,
) {
    let mut own = Own {
        clocks: vec![ClockSync::new(); shared.scanners.len()],
        odometry,
        scan_note_len: 0,
        stations_note_len: 0,
        lines: Vec::with_capacity(LINES_KEPT),
        spare_record: None,
        beams: Default::default(),
        health: crate::health::HealthWork::new(shared.scanners.len()),
    };
    let mut pipeline = Some(pipeline);
    let mut heartbeat = tokio::time::interval(HEARTBEAT);
    heartbeat.set_missed_tick_behavior(MissedTickBehavior::Delay);
    let mut errors = Repeats::default();
    loop {
        tokio::select! {
            biased;
            _ = shutdown.cancelled() => return,
            Some(c) = control.recv() => on_control(&shared, &mut pipeline, c),
            job = jobs.recv() => {
                let Some(job) = job else { return };
                let Some(mut p) = pipeline.take() else { return };
                // Inline: this thread is the pipeline's alone.
                match std::panic::catch_unwind(AssertUnwindSafe(|| {
                    let r = process(&shared, &mut p, &mut own, &job);
                    (p, r)
                })) {
                    Ok((p, r)) => {
                        pipeline = Some(p);
                        if let Err(cause) = r {
                            ScannerCounters::bump(&shared.scanners[job.scanner].counters.pipeline_errors);
                            if let Some(suppressed) = errors.check(Instant::now()) {
                                warn!(scanner = %shared.scanners[job.scanner].name, %cause, suppressed,
                                    "scan not usable");
                            }
                        }
                    }
                    Err(panic) => {
                        // A panic in the detector is a bug; keep serving with fresh state.
                        let cause = panic_message(&panic);
                        error!(%cause, "pipeline panicked, state rebuilt");
                        match Pipeline::new(&shared.config()) {
                            Ok(p) => pipeline = Some(p),
                            Err(e) => {
                                error!(cause = %e, "cannot rebuild pipeline");
                                return;
                            }
                        }
                    }
                }
            }
            _ = heartbeat.tick() => {
                // So that samples pushed while no scans come never fill the queue.
                if let Some(p) = pipeline.as_mut() {
                    own.drain_odometry(p);
                }
            }
        }
        shared
            .worker_heartbeat_ns
            .store(shared.since_start_ns(Instant::now()), Relaxed);
    }
}

/// A control request from the API: a station's reset or a reload of the configuration.
fn on_control(shared: &Shared, pipeline: &mut Option<Pipeline>, c: Control) {
    match c {
        Control::Reset { station, reply } => {
            let ok = pipeline.as_mut().is_some_and(|p| p.reset(&station));
            if ok {
                let now = tokio::time::Instant::now();
                if let Some(suppressed) = log_now(&shared.clients.log_reset, now) {
                    info!(%station, suppressed, "station filter reset");
                }
            }
            let _ = reply.send(ok);
        }
        Control::Reload { config: new, reply } => {
            // In place: stations whose model did not change keep their filter window.
            let r = match pipeline.as_mut() {
                Some(p) => p.reload(&new),
                None => Pipeline::new(&new).map(|p| *pipeline = Some(p)),
            };
            match r {
                Ok(()) => {
                    let names: Vec<&str> = new.stations.iter().map(|s| s.name.as_str()).collect();
                    lock(&shared.latest)
                        .stations
                        .retain(|k, _| names.contains(&k.as_str()));
                    let _ = reply.send(Ok(()));
                }
                Err(e) => {
                    let _ = reply.send(Err(e));
                }
            }
        }
    }
}

/// What a caught panic said, for the log.
fn panic_message(panic: &(dyn std::any::Any + Send)) -> String {
    panic
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| panic.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic without a message".to_string())
}

/// Why a complete scan could not be used (counted in the scanner's `pipeline_errors`, logged
/// with its scanner's name).
#[derive(Debug, thiserror::Error)]
pub enum ScanError {
    /// The bytes are not a data-output instance (the intake's layout, or a view of it).
    #[error("instance: {0}")]
    Instance(#[source] sick_proto::InstanceError),
    /// The pipeline refused the instance (no derived values, a missing block, ...).
    #[error(transparent)]
    Pipeline(#[from] dock_api::PipelineError),
    /// The pipeline thread holds no clock filter for the scanner (a bug).
    #[error("scanner {0} has no clock filter")]
    NoClockFilter(usize),
}

/// Runs the pipeline on one scan and publishes the result, recording it with the detector and
/// mount that processed it for the `scan` method.
fn process(
    shared: &Shared,
    pipeline: &mut Pipeline,
    own: &mut Own,
    job: &Job,
) -> Result<(), ScanError> {
    let me = &shared.scanners[job.scanner];
    // The intake parsed it already (for the source lock): its layout gives the view again.
    let instance = match &job.layout {
        Ok(layout) => sick_proto::Instance::with_layout(&job.bytes, layout),
        Err(e) => Err(e.clone()),
    }
    .map_err(ScanError::Instance)?;
    let now = job.received.saturating_duration_since(shared.started);
    own.drain_odometry(pipeline);
    let mut line = own.take_line();
    // Never a copy: a line from `take_line` is held by nobody else.
    let fill = Arc::make_mut(&mut line);
    pipeline.on_instance_into(job.scanner, &instance, now, fill)?;
    let clock = own
        .clocks
        .get_mut(job.scanner)
        .ok_or(ScanError::NoClockFilter(job.scanner))?;
    crate::clock::stamp(clock, fill, &instance, job.wall);
    let clock = clock.snapshot();
    let health = own
        .health
        .on_scan(shared, job.scanner, &instance, now, pipeline, fill);
    // Scans go out first: they are the latency-critical notification. The line is serialized
    // straight from the DTO (the field order of `dockctl detect`), once; every subscriber's
    // queue shares these bytes.
    let scan_note = (shared.topics.scans.receiver_count() > 0)
        .then(|| note(&mut own.scan_note_len, "scan", &*line));
    // Measured up to the notification being ready for the fan-out, as before the fan-out ran
    // in this thread: its walk of the subscribers follows.
    me.record_latency(job.received.elapsed());
    if let Some(n) = scan_note {
        shared.topics.publish(Topic::Scans, &n);
    }
    own.publish_beams(shared, pipeline, job.scanner, &line, &instance);
    let at = job.received;
    let record = LineRecord {
        line: line.clone(),
        at,
    };
    {
        let mut latest = lock(&shared.latest);
        for (index, s) in line.stations.iter().enumerate() {
            let mut station = StationRecord {
                record: record.clone(),
                index,
                detections: 1,
            };
            match latest.stations.get_mut(&s.station) {
                Some(r) => {
                    station.detections = r.detections.saturating_add(1);
                    *r = station;
                }
                None => {
                    latest.stations.insert(s.station.clone(), station);
                }
            }
        }
        if let Some(slot) = latest.scans.get_mut(job.scanner) {
            *slot = Some(record);
        }
    }
    // After `latest`: once `scan` shows this scan, `stations` and `markers` show it too.
    if let Some(mount) = pipeline.mount(job.scanner) {
        let scan = own.record(ScanRecord {
            bytes: job.bytes.clone(),
            line: line.clone(),
            detector: pipeline.detector().clone(),
            mount: mount.clone(),
            at,
            tape: pipeline.tape(job.scanner),
            clock,
            health,
        });
        // The previous record is dropped (or kept for the next) after the lock is released.
        let previous = lock(&me.latest_scan).replace(scan);
        own.spare_record = previous;
    }
    if !line.stations.is_empty() {
        ScannerCounters::bump(&me.counters.detections);
        // Serialized only when someone listens, straight from the line's station objects.
        if shared.topics.stations.receiver_count() > 0 {
            let stations = StationsOf {
                stations: &line.stations,
            };
            let note = note(&mut own.stations_note_len, "stations", &stations);
            shared.topics.publish(Topic::Stations, &note);
        }
    }
    if shared.detections.receiver_count() > 0 {
        let _ = shared.detections.send(line.clone());
    }
    own.keep_line(line);
    Ok(())
}
