//! The markers' own health: how clearly each face's bits read against the scan's threshold,
//! tracked over a station's last detections, so that worn, dirty or painted-over tape is
//! reported `degraded` while its code still reads, before the day it does not.
//!
//! A face's margin ([`face_margin`]) is the smaller of two distances, each as a fraction of half
//! the scan's tape/paper contrast (the two Otsu classes' means; half the reflector-bit scale with
//! that threshold):
//! - the bit nearest the threshold: its statistic's distance from it (at 0 the bit flips), and
//! - the face's split (dimmest 1 minus brightest 0) less the split the detector requires
//!   (`min_bit_contrast` of the contrast; at 0 the detector refuses the face).
//!
//! Per face, the mean margin over its last `marker_health_window` detections is compared with
//! `marker_degraded_margin`. A marker the station showed before that is missing from the last
//! `marker_unreadable_after` detections of its station is `unreadable`. Everything here is sized
//! when the tracker is built (from the station models and the parameters) and allocates nothing
//! per scan; `now` is not needed: the window counts detections.

use dock_detect::code::{CodedFace, Threshold, required_split};
use dock_detect::{DetectorParams, ScanFeatures, StationModel};

use crate::health::{MarkerHealthJson, MarkerHealthState};

/// Most detections a face's window may span (the configuration refuses a larger
/// `marker_health_window`).
pub const MAX_WINDOW: usize = dock_detect::validate::MAX_MARKER_HEALTH_WINDOW;

/// Fewest margins a face needs before its mean is judged: a face seen once or twice at a
/// grazing angle says little.
pub const MIN_SAMPLES: usize = 4;

/// What the tracker needs of the detector's parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MarkerHealthParams {
    /// A face whose mean margin falls below this is degraded.
    pub degraded_margin: f64,
    /// Detections each face's mean runs over (1..=[`MAX_WINDOW`]).
    pub window: usize,
    /// A marker absent from this many consecutive detections of its station is unreadable.
    pub unreadable_after: usize,
}

impl MarkerHealthParams {
    /// From `[detector]`.
    pub fn of(p: &DetectorParams) -> MarkerHealthParams {
        MarkerHealthParams {
            degraded_margin: p.marker_degraded_margin,
            window: p.marker_health_window.clamp(1, MAX_WINDOW),
            unreadable_after: p.marker_unreadable_after.max(1),
        }
    }
}

/// A face's margin in this scan and the bit it comes from (0 = most significant, at the
/// face's `from`); `None` with a fixed threshold (its classes are unknown).
pub fn face_margin(
    p: &DetectorParams,
    threshold: Threshold,
    face: &CodedFace,
) -> Option<(f64, u32)> {
    let half = match threshold {
        Threshold::Value {
            contrast: Some(c), ..
        } => 0.5 * c,
        Threshold::Value { contrast: None, .. } => return None,
        Threshold::ReflectorBit => 127.5,
    };
    if !(half > 0.0) {
        return None;
    }
    let to_threshold = face.margin / half;
    let split = if face.split.is_finite() {
        (face.split - required_split(p, threshold)) / half
    } else {
        f64::INFINITY
    };
    Some(if to_threshold <= split {
        (to_threshold, face.weakest_bits[0])
    } else {
        (split, face.weakest_bits[1])
    })
}

/// One face's last margins (a ring of `window` numbers) and their sum.
#[derive(Clone, Debug)]
struct FaceTrack {
    ring: Vec<f64>,
    next: usize,
    filled: usize,
    sum: f64,
    /// The bit the latest margin came from.
    bit: u32,
}

impl FaceTrack {
    fn new(window: usize) -> FaceTrack {
        FaceTrack {
            ring: vec![0.0; window],
            next: 0,
            filled: 0,
            sum: 0.0,
            bit: 0,
        }
    }

    fn push(&mut self, margin: f64, bit: u32) {
        let window = self.ring.len();
        let Some(slot) = self.ring.get_mut(self.next) else {
            return;
        };
        if self.filled == window {
            self.sum -= *slot;
        } else {
            self.filled += 1;
        }
        *slot = margin;
        self.sum += margin;
        self.next = (self.next + 1) % window;
        self.bit = bit;
    }

    fn mean(&self) -> Option<f64> {
        (self.filled >= MIN_SAMPLES.min(self.ring.len())).then(|| self.sum / self.filled as f64)
    }
}

#[derive(Clone, Debug)]
struct MarkerTrack {
    faces: Vec<FaceTrack>,
    /// Read in at least one detection of its station.
    read: bool,
    /// Consecutive detections of the station without it, since it was last read.
    misses: usize,
}

/// A station's marker health, without names (see [`MarkerHealthTracker::write`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MarkerHealth {
    /// The verdict.
    pub state: MarkerHealthState,
    /// The weakest marker (index in the station model), when degraded or unreadable.
    pub marker: Option<usize>,
    /// Its weakest face (index in the marker model), when degraded.
    pub face: Option<usize>,
    /// The bit of that face nearest to failing.
    pub bit: Option<u32>,
    /// The weakest face's mean margin (of every face with enough detections).
    pub margin: Option<f64>,
}

/// Per station of a detector, its markers' faces' margins over the last detections.
#[derive(Clone, Debug)]
pub struct MarkerHealthTracker {
    params: MarkerHealthParams,
    stations: Vec<(Vec<MarkerTrack>, MarkerHealth)>,
}

impl MarkerHealthTracker {
    /// A tracker for `stations` (the detector's, in its order); all its memory is taken here.
    pub fn new(stations: &[StationModel], params: MarkerHealthParams) -> MarkerHealthTracker {
        let stations = stations
            .iter()
            .map(|s| {
                let markers = s
                    .markers
                    .iter()
                    .map(|m| MarkerTrack {
                        faces: (0..m.faces.len())
                            .map(|_| FaceTrack::new(params.window))
                            .collect(),
                        read: false,
                        misses: 0,
                    })
                    .collect();
                (markers, MarkerHealth::default())
            })
            .collect();
        MarkerHealthTracker { params, stations }
    }

    /// The parameters it was built with.
    pub fn params(&self) -> MarkerHealthParams {
        self.params
    }

    /// Takes in one detection of station `station`: the margins of `features`' faces paired
    /// with its markers for which `used` says true (the markers its fit used), and which of
    /// its markers were used; returns its health after it.
    pub fn detected(
        &mut self,
        p: &DetectorParams,
        station: usize,
        features: &ScanFeatures,
        used: impl Fn(usize) -> bool,
    ) -> MarkerHealth {
        let params = self.params;
        let Some((markers, health)) = self.stations.get_mut(station) else {
            return MarkerHealth::default();
        };
        if let Some(th) = features.threshold {
            for f in &features.faces {
                let Some(a) = f
                    .assignment
                    .filter(|a| a.station == station && used(a.marker))
                else {
                    continue;
                };
                let face = markers
                    .get_mut(a.marker)
                    .and_then(|m| m.faces.get_mut(a.face));
                if let (Some(track), Some((m, bit))) = (face, face_margin(p, th, f)) {
                    track.push(m, bit);
                }
            }
        }
        for (i, m) in markers.iter_mut().enumerate() {
            if used(i) {
                m.read = true;
                m.misses = 0;
            } else if m.read {
                m.misses = m.misses.saturating_add(1);
            }
        }
        *health = judge(markers, params);
        *health
    }

    /// Station `station`'s health after its latest detection (`unknown` before the first).
    pub fn health(&self, station: usize) -> MarkerHealth {
        self.stations
            .get(station)
            .map(|(_, h)| *h)
            .unwrap_or_default()
    }

    /// Writes `h` of a station with model `model` into `out`, keeping the buffer of the
    /// marker's name when there is one (so that a steady state allocates nothing).
    pub fn write(h: &MarkerHealth, model: &StationModel, out: &mut Option<MarkerHealthJson>) {
        let j = out.get_or_insert_with(MarkerHealthJson::default);
        j.state = h.state;
        match h.marker.and_then(|m| model.markers.get(m)) {
            Some(m) => {
                let name = j.marker.get_or_insert_with(String::new);
                name.clear();
                name.push_str(&m.name);
            }
            None => j.marker = None,
        }
        j.face = h.face;
        j.bit = h.bit;
        j.margin = h.margin.map(|m| crate::json::round_to(m, 1e-3));
    }
}

/// The verdict on a station's markers.
fn judge(markers: &[MarkerTrack], params: MarkerHealthParams) -> MarkerHealth {
    if let Some(i) = markers
        .iter()
        .position(|m| m.read && m.misses >= params.unreadable_after)
    {
        return MarkerHealth {
            state: MarkerHealthState::Unreadable,
            marker: Some(i),
            ..MarkerHealth::default()
        };
    }
    let mut weakest: Option<(f64, usize, usize, u32)> = None;
    for (mi, m) in markers.iter().enumerate() {
        for (fi, f) in m.faces.iter().enumerate() {
            if let Some(mean) = f.mean()
                && weakest.is_none_or(|w| mean < w.0)
            {
                weakest = Some((mean, mi, fi, f.bit));
            }
        }
    }
    match weakest {
        None => MarkerHealth::default(),
        Some((mean, m, f, bit)) if mean < params.degraded_margin => MarkerHealth {
            state: MarkerHealthState::Degraded,
            marker: Some(m),
            face: Some(f),
            bit: Some(bit),
            margin: Some(mean),
        },
        Some((mean, ..)) => MarkerHealth {
            state: MarkerHealthState::Ok,
            margin: Some(mean),
            ..MarkerHealth::default()
        },
    }
}
