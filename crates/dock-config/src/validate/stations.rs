//! `[codes]` and the stations: their markers, faces and corners, checked by the detector's rules.

use std::collections::HashMap;
use std::ops::Range;

use dock_detect::{DetectorParams, FaceModel, MarkerModel, ModelError, StationModel};
use toml::Spanned;

use crate::error::ErrorKind;
use crate::geometry::same_arrangement;
use crate::raw::{RawCodes, RawMarker, RawStation};
use crate::{
    AMBIGUITY_TOLERANCE_M, CORNER_TOLERANCE_M, DEFAULT_FILTER_WINDOW, MAX_BITS,
    MAX_FACES_PER_MARKER, MAX_FILTER_WINDOW, MAX_MARKERS_PER_STATION, MAX_STATIONS,
    MIN_CORNER_TURN_DEG, MIN_FACE_LENGTH_M, StationSet,
};

use super::ctx::*;

/// The raw station tables, to place the detector's own errors by the names they report.
pub(super) struct Places<'r>(&'r [Spanned<RawStation>]);

impl Places<'_> {
    /// Key and span of a station (and marker, when named) by name.
    pub(super) fn find(
        &self,
        station: &str,
        marker: Option<&str>,
    ) -> Option<(String, Range<usize>)> {
        let (i, s) = self
            .0
            .iter()
            .enumerate()
            .find(|(_, s)| s.get_ref().name.get_ref() == station)?;
        if let Some(m) = marker
            && let Some((j, ms)) = s
                .get_ref()
                .marker
                .iter()
                .enumerate()
                .find(|(_, ms)| ms.get_ref().name.get_ref() == m)
        {
            return Some((format!("station[{i}].marker[{j}]"), ms.span()));
        }
        Some((format!("station[{i}]"), s.span()))
    }

    /// Key and span for an error of the detector's station checks.
    pub(super) fn of(&self, e: &ModelError) -> Option<(String, Range<usize>)> {
        match e {
            ModelError::DuplicateArrangement { second, .. } => {
                let (s, m) = second.split_once('/')?;
                self.find(s, Some(m))
            }
            ModelError::NoMarkers { station }
            | ModelError::FilterWindow { station }
            | ModelError::NotFinite { station, .. } => self.find(station, None),
            ModelError::Degenerate {
                station, marker, ..
            }
            | ModelError::FaceLength {
                station, marker, ..
            }
            | ModelError::CodeTooWide {
                station, marker, ..
            } => self.find(station, Some(marker)),
            _ => None,
        }
    }
}

pub(super) fn stations(
    ctx: &Ctx<'_>,
    codes: Option<&Spanned<RawCodes>>,
    raw: &[Spanned<RawStation>],
    params: &DetectorParams,
) -> Result<StationSet> {
    let Some(codes) = codes else {
        return Err(ctx.err(
            None,
            "codes.bits",
            ErrorKind::Missing("the [codes] table with `bits` (bits per face code, e.g. 3)"),
        ));
    };
    let bits_v = &codes.get_ref().bits;
    let bits = ctx.int(
        &Some(bits_v.clone()),
        "codes.bits",
        0,
        (1, u64::from(MAX_BITS)),
        "",
    )? as u32;
    ctx.count(
        raw,
        "station",
        None,
        "the file",
        ["[[station]] tables"; 2],
        1..=MAX_STATIONS,
    )?;
    let mut names: HashMap<&str, usize> = HashMap::new();
    let mut out = Vec::with_capacity(raw.len());
    for (i, s) in raw.iter().enumerate() {
        let key = format!("station[{i}]");
        let span = s.span();
        let s = s.get_ref();
        let name = ctx.unique_name(&mut names, &s.name, &format!("{key}.name"), "station name")?;
        let dock = ctx.pose(&s.dock, &format!("{key}.dock"))?;
        let filter_window = ctx.int(
            &s.filter_window,
            &format!("{key}.filter_window"),
            DEFAULT_FILTER_WINDOW as u64,
            (1, MAX_FILTER_WINDOW as u64),
            " detections",
        )? as usize;
        let markers = markers(ctx, &s.marker, &key, span, bits)?;
        out.push(StationModel {
            name,
            dock,
            filter_window,
            markers,
        });
    }
    // The detector's own checks have the last word (they also compare markers across
    // stations); what they refuse is placed by the names it reports.
    if let Err(e) = dock_detect::validate::validate_stations(
        bits,
        &out,
        params.angle_tol_deg,
        params.length_tol_m,
    ) {
        let (key, span) = Places(raw)
            .of(&e)
            .map_or((String::from("station"), None), |(k, s)| (k, Some(s)));
        return Err(ctx.err(span, key, ErrorKind::Detector(e)));
    }
    Ok(StationSet {
        bits,
        stations: out,
    })
}

pub(super) fn markers(
    ctx: &Ctx<'_>,
    raw: &[Spanned<RawMarker>],
    station_key: &str,
    station_span: Range<usize>,
    bits: u32,
) -> Result<Vec<MarkerModel>> {
    ctx.count(
        raw,
        &format!("{station_key}.marker"),
        Some(station_span),
        "a station",
        ["[[station.marker]] tables", "markers"],
        1..=MAX_MARKERS_PER_STATION,
    )?;
    let mut names: HashMap<&str, usize> = HashMap::new();
    let mut out: Vec<MarkerModel> = Vec::with_capacity(raw.len());
    for (i, m) in raw.iter().enumerate() {
        let key = format!("{station_key}.marker[{i}]");
        let span = m.span();
        let m = m.get_ref();
        let name = ctx.unique_name(&mut names, &m.name, &format!("{key}.name"), "marker name")?;
        let centre = ctx.point(&m.centre, &format!("{key}.centre"))?;
        let faces = faces(ctx, &m.faces, &format!("{key}.faces"), bits)?;
        let marker = MarkerModel {
            name,
            centre,
            faces,
        };
        for earlier in &out {
            if let Some(mirrored) = same_arrangement(earlier, &marker, bits, AMBIGUITY_TOLERANCE_M)
            {
                return Err(ctx.err(
                    Some(span),
                    key,
                    ErrorKind::AmbiguousMarkers {
                        a: earlier.name.clone(),
                        b: marker.name.clone(),
                        how: if mirrored { " (mirrored)" } else { "" },
                    },
                ));
            }
        }
        out.push(marker);
    }
    Ok(out)
}

pub(super) fn faces(
    ctx: &Ctx<'_>,
    raw: &Spanned<Vec<Spanned<crate::raw::RawFace>>>,
    key: &str,
    bits: u32,
) -> Result<Vec<FaceModel>> {
    let list = raw.get_ref();
    ctx.count(
        list,
        key,
        Some(raw.span()),
        "a marker",
        ["faces (meeting at corners)", "faces"],
        2..=MAX_FACES_PER_MARKER,
    )?;
    let max_code = (1u64 << bits) - 1;
    let mut out: Vec<FaceModel> = Vec::with_capacity(list.len());
    for (i, f) in list.iter().enumerate() {
        let fkey = format!("{key}[{i}]");
        let span = f.span();
        let f = f.get_ref();
        let code = *f.code.get_ref();
        if code > max_code {
            return Err(ctx.err(
                Some(f.code.span()),
                format!("{fkey}.code"),
                ErrorKind::CodeTooWide {
                    code,
                    bits,
                    max: max_code,
                },
            ));
        }
        if code == 0 {
            return Err(ctx.err(
                Some(f.code.span()),
                format!("{fkey}.code"),
                ErrorKind::CodeZero,
            ));
        }
        let face = FaceModel {
            code: code as u32,
            from: ctx.point(&f.from, &format!("{fkey}.from"))?,
            to: ctx.point(&f.to, &format!("{fkey}.to"))?,
        };
        let length = face.length();
        if length < MIN_FACE_LENGTH_M {
            return Err(ctx.err(
                Some(span),
                fkey,
                ErrorKind::FaceTooShort {
                    length,
                    min: MIN_FACE_LENGTH_M,
                },
            ));
        }
        if i > 0 {
            corner(ctx, &out, &face, i, span, &fkey)?;
        }
        out.push(face);
    }
    Ok(out)
}

/// Checks that face `i` meets an earlier face at a corner with a real turn.
pub(super) fn corner(
    ctx: &Ctx<'_>,
    earlier: &[FaceModel],
    face: &FaceModel,
    i: usize,
    span: Range<usize>,
    key: &str,
) -> Result<()> {
    let ends = |f: &FaceModel| [(f.from, f.to), (f.to, f.from)];
    let mut met = false;
    for (j, other) in earlier.iter().enumerate() {
        for (corner_a, far_a) in ends(other) {
            for (corner_b, far_b) in ends(face) {
                if (corner_a - corner_b).norm() > CORNER_TOLERANCE_M {
                    continue;
                }
                met = true;
                let u = far_a - corner_a;
                let v = far_b - corner_b;
                let cos = (u.dot(&v) / (u.norm() * v.norm())).clamp(-1.0, 1.0);
                let angle_deg = cos.acos().to_degrees();
                let (min_deg, max_deg) = (MIN_CORNER_TURN_DEG, 180.0 - MIN_CORNER_TURN_DEG);
                if !(min_deg..=max_deg).contains(&angle_deg) {
                    return Err(ctx.err(
                        Some(span),
                        key,
                        ErrorKind::BadCorner {
                            a: j,
                            b: i,
                            angle_deg,
                            min_deg,
                            max_deg,
                        },
                    ));
                }
            }
        }
    }
    if met {
        Ok(())
    } else {
        Err(ctx.err(
            Some(span),
            key,
            ErrorKind::NoCorner {
                face: i,
                x0: face.from.x,
                y0: face.from.y,
                x1: face.to.x,
                y1: face.to.y,
                tolerance: CORNER_TOLERANCE_M,
            },
        ))
    }
}
