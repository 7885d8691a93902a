//! The commissioning page's live stream: one task builds a [`LiveFrame`] every
//! [`FRAME_PERIOD`] while at least one page is open, serializes it once, and publishes it on a
//! `watch` channel; every open `/events` stream sends the latest frame and skips what it was
//! too slow for. So ten pages cost one frame a period, not ten, and the pipeline never waits:
//! the frame is built on the blocking pool from what the pipeline already keeps (the latest
//! scan record per scanner, the latest stations, the counters), and a scan's picture is
//! rebuilt only when the scanner has a new scan.

use std::convert::Infallible;
use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;
use std::time::Duration;

use axum::body::Body;
use axum::extract::State;
use axum::http::header;
use axum::response::{IntoResponse, Response};
use bytes::Bytes;
use dock_api::live::{LiveFrame, LiveScan};
use dock_api::method::millis;
use dock_api::method::stations::StationEntry;
use tokio::sync::watch;
use tokio::time::{Instant, MissedTickBehavior};
use tokio_util::sync::CancellationToken;
use tracing::error;

use super::App;
use crate::cmd;
use crate::state::{ScanRecord, Shared, lock};

/// Time between live frames: 6.7 Hz, above the 5 Hz a technician sees as live, and about one
/// scan in five at 33 Hz; a frame (pictures, status, stations) takes well under a millisecond
/// to build, so this is under 0.5 % of a core however many pages are open.
pub const FRAME_PERIOD: Duration = Duration::from_millis(150);

/// A frame as it goes on the wire: its number, when it was built, and its `data:` event,
/// shared by every stream.
type Published = Option<(u64, Instant, Bytes)>;

/// Where the frames are published.
#[derive(Clone, Debug)]
pub struct Hub {
    tx: Arc<watch::Sender<Published>>,
}

impl Default for Hub {
    fn default() -> Self {
        Hub::new()
    }
}

impl Hub {
    /// A hub with no frame yet.
    pub fn new() -> Hub {
        Hub {
            tx: Arc::new(watch::Sender::new(None)),
        }
    }

    /// Whether any stream is open.
    fn watched(&self) -> bool {
        self.tx.receiver_count() > 0
    }
}

/// Per scanner: the record its picture was built from, and the picture.
type Cache = Vec<Option<(Arc<ScanRecord>, LiveScan)>>;

/// Builds and publishes frames until `shutdown` fires.
pub async fn produce(shared: Arc<Shared>, hub: Hub, shutdown: CancellationToken) {
    let mut tick = tokio::time::interval(FRAME_PERIOD);
    tick.set_missed_tick_behavior(MissedTickBehavior::Skip);
    let mut cache: Cache = vec![None; shared.scanners.len()];
    let mut number = 0u64;
    loop {
        tokio::select! {
            _ = shutdown.cancelled() => return,
            _ = tick.tick() => {}
        }
        if !hub.watched() {
            continue;
        }
        number += 1;
        let s = shared.clone();
        let built = tokio::task::spawn_blocking(move || {
            let bytes = frame(&s, &mut cache, number);
            (cache, bytes)
        })
        .await;
        match built {
            Ok((c, bytes)) => {
                cache = c;
                shared.http.frames.fetch_add(1, Relaxed);
                hub.tx.send_replace(Some((number, Instant::now(), bytes)));
            }
            Err(e) => {
                error!(cause = %e, "building a live frame failed");
                return;
            }
        }
    }
}

/// The frame now, as a server-sent event.
fn frame(shared: &Shared, cache: &mut Cache, number: u64) -> Bytes {
    let now = Instant::now();
    for (i, scanner) in shared.scanners.iter().enumerate() {
        let Some(record) = lock(&scanner.latest_scan).clone() else {
            continue;
        };
        let fresh = cache[i]
            .as_ref()
            .is_none_or(|(old, _)| !Arc::ptr_eq(old, &record));
        if fresh && let Ok(picture) = cmd::scan::picture(&record) {
            cache[i] = Some((record, LiveScan::from(picture)));
        }
    }
    let scans = cache
        .iter()
        .map(|c| {
            c.as_ref().map(|(record, scan)| LiveScan {
                age_ms: Some(millis(now.saturating_duration_since(record.at))),
                ..scan.clone()
            })
        })
        .collect();
    let stations = lock(&shared.latest)
        .stations
        .values()
        .filter_map(|r| {
            let age = millis(now.saturating_duration_since(r.record.at));
            Some(StationEntry::new(r.station()?, age))
        })
        .collect();
    let frame = LiveFrame {
        frame: number,
        status: cmd::status::snapshot(shared, now),
        stations,
        scans,
    };
    let mut event = b"data: ".to_vec();
    // Serializing these DTOs cannot fail (no maps with non-string keys, no non-finite floats
    // that serde_json refuses: it writes them as null).
    if serde_json::to_writer(&mut event, &frame).is_err() {
        event.truncate(6);
        event.extend_from_slice(b"null");
    }
    event.extend_from_slice(b"\n\n");
    Bytes::from(event)
}

/// `GET /events`: the live stream, the latest frame at once when it is current (else the next,
/// within a period) and then each new one.
pub(super) async fn events(
    State(app): State<App>,
    activity: Option<axum::Extension<Arc<super::Activity>>>,
) -> Response {
    let mut rx = app.live.tx.subscribe();
    // The frame the hub holds goes out at once only when it is current (built within the last
    // period): one left from a page closed earlier is stale, since nothing is built while no
    // page is open, so a new page waits for the next frame (at most one period).
    if rx
        .borrow()
        .as_ref()
        .is_some_and(|(_, built, _)| built.elapsed() <= FRAME_PERIOD)
    {
        rx.mark_changed();
    }
    let stream = Stream {
        shared: app.shared.clone(),
        last: None,
        // The connection is busy while the stream is open: never evicted for a new one.
        _busy: activity.map(|a| super::Busy::new(&a.0, app.shared.started)),
    };
    stream.shared.http.live_clients.fetch_add(1, Relaxed);
    let body = futures::stream::unfold((rx, stream), |(mut rx, mut stream)| async move {
        // Before the first frame the channel holds none: wait for one.
        let (number, bytes) = loop {
            rx.changed().await.ok()?;
            if let Some((n, _, b)) = rx.borrow_and_update().clone() {
                break (n, b);
            }
        };
        if let Some(last) = stream.last
            && number > last + 1
        {
            stream
                .shared
                .http
                .skipped_frames
                .fetch_add(number - last - 1, Relaxed);
        }
        stream.last = Some(number);
        Some((Ok::<_, Infallible>(bytes), (rx, stream)))
    });
    (
        [
            (header::CONTENT_TYPE, "text/event-stream"),
            (header::CACHE_CONTROL, "no-cache"),
        ],
        Body::from_stream(body),
    )
        .into_response()
}

/// One open stream: counted while it lives.
struct Stream {
    shared: Arc<Shared>,
    _busy: Option<super::Busy>,
    /// The last frame sent.
    last: Option<u64>,
}

impl Drop for Stream {
    fn drop(&mut self) {
        self.shared.http.live_clients.fetch_sub(1, Relaxed);
    }
}
