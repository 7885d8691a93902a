//! Filling a detect line's objects in place: their strings and lists keep their buffers, and
//! objects a line no longer needs wait in a [`Spare`] for the next line that needs more.

use dock_detect::{Pose, ScanFeatures, StationFit, correction};

use crate::json::{self, CorrectionJson, DetectLine, FaceJson, MarkerJson, PoseJson, StationJson};
use crate::prelude::PoseJsonExt;

/// Objects of detect lines that a refilled line no longer needed, with their buffers, for the
/// next line that needs more (a line reused for another scanner has more or fewer stations
/// and markers): at most [`SPARE_OBJECTS`] of each kind, reserved up front.
#[derive(Debug)]
pub(super) struct Spare {
    pub(super) stations: Vec<StationJson>,
    pub(super) markers: Vec<MarkerJson>,
    /// Marker and scanner names of station objects.
    pub(super) names: Vec<String>,
}

/// Spare objects of each kind a pipeline keeps for refilled lines; those beyond are dropped.
pub const SPARE_OBJECTS: usize = 64;

impl Spare {
    pub(super) fn new() -> Spare {
        Spare {
            stations: Vec::with_capacity(SPARE_OBJECTS),
            markers: Vec::with_capacity(SPARE_OBJECTS),
            names: Vec::with_capacity(SPARE_OBJECTS),
        }
    }
}

/// The coded faces and markers of a scan's own features, into `line` (its lists and their
/// strings keep their buffers).
pub(super) fn fill_faces_and_markers(
    line: &mut DetectLine,
    own: &ScanFeatures,
    stations: &[dock_detect::StationModel],
    spare: &mut Vec<MarkerJson>,
) {
    line.segments.clear();
    line.segments.extend(own.faces.iter().map(|f| FaceJson {
        code: f.code,
        from: json::point(f.from.x, f.from.y),
        to: json::point(f.to.x, f.to.y),
        points: f.points,
    }));
    let markers = own.markers.iter().filter_map(|m| {
        let station = stations.get(m.station)?;
        Some((station, station.markers.get(m.marker)?, m))
    });
    refill(
        &mut line.markers,
        spare,
        markers,
        |j, (station, model, m)| {
            set(&mut j.station, &station.name);
            set(&mut j.marker, &model.name);
            j.x = json::length(m.centre.x);
            j.y = json::length(m.centre.y);
            j.yaw = json::angle(m.yaw);
        },
    );
}

/// Fills the station object `st` of a detect line in place (its strings and lists keep their
/// buffers): `held`, `motion`, `twist` and the tape fields are the caller's.
pub(super) fn fill_station<'a>(
    st: &mut StationJson,
    model: &dock_detect::StationModel,
    fit: &StationFit,
    filtered: &Pose,
    scanners: impl Iterator<Item = &'a str>,
    spare: &mut Vec<String>,
) {
    let c = correction(filtered);
    set(&mut st.station, &model.name);
    let markers = fit
        .markers
        .iter()
        .filter_map(|&m| model.markers.get(m).map(|m| m.name.as_str()));
    refill(&mut st.markers, spare, markers, set);
    st.pose = PoseJson::from_pose(&fit.pose);
    st.rms = json::rms(fit.rms);
    st.points = fit.points;
    st.dock = PoseJson::from_pose(&fit.dock);
    st.dock_filtered = PoseJson::from_pose(filtered);
    st.correction = CorrectionJson::new(c.dx, c.dy, c.dyaw);
    refill(&mut st.scanners, spare, scanners, set);
}

/// Sets `s` to `v`, keeping its buffer.
pub(super) fn set(s: &mut String, v: &str) {
    s.clear();
    s.push_str(v);
}

/// Overwrites `v` with one element per item, each filled in place by `fill`: the elements
/// already there are reused with their buffers, new ones come from `spare` (else the
/// default), and those left over go to `spare` ([`retire`]).
pub(super) fn refill<T: Default, I>(
    v: &mut Vec<T>,
    spare: &mut Vec<T>,
    items: impl IntoIterator<Item = I>,
    mut fill: impl FnMut(&mut T, I),
) {
    let mut n = 0;
    for item in items {
        if n == v.len() {
            v.push(spare.pop().unwrap_or_default());
        }
        if let Some(slot) = v.get_mut(n) {
            fill(slot, item);
        }
        n += 1;
    }
    retire(v, n, spare);
}

/// Keeps the first `n` elements of `v`; the others go to `spare` while it holds fewer than
/// [`SPARE_OBJECTS`] (within the capacity reserved for it), the rest are dropped.
pub(super) fn retire<T>(v: &mut Vec<T>, n: usize, spare: &mut Vec<T>) {
    if n >= v.len() {
        return;
    }
    for x in v.drain(n..) {
        if spare.len() < SPARE_OBJECTS {
            spare.push(x);
        }
    }
}
