//! From the raw serde structs to the validated types, with defaults and every check.

use dock_detect::{DetectorParams, ModelError};

use crate::error::ErrorKind;
use crate::raw::{RawConfig, RawDetector, RawStationsOnly};
use crate::{Config, StationSet};

mod ctx;
mod network;
mod stations;

use ctx::*;
use network::*;
use stations::*;

/// Validates a whole configuration.
pub(crate) fn config(text: &str, origin: &str) -> Result<Config> {
    let ctx = Ctx { text, origin };
    let raw: RawConfig = ctx.deserialize()?;
    let api = api(&ctx, raw.api.as_ref())?;
    let http = raw.http.as_ref().map(|h| http(&ctx, h)).transpose()?;
    let daemon = daemon(&ctx, raw.daemon.as_ref())?;
    let scanners = scanners(&ctx, &raw.scanner)?;
    let detector = detector(&ctx, raw.detector.as_ref())?;
    let set = stations(&ctx, raw.codes.as_ref(), &raw.station, &detector)?;
    let mqtt = match &raw.mqtt {
        Some(m) => Some(mqtt(&ctx, m, &raw.station)?),
        None => None,
    };
    let vehicle = crate::vehicle::vehicle(text, origin, raw.vehicle.as_ref())?;
    Ok(Config {
        api,
        http,
        daemon,
        scanners,
        bits: set.bits,
        stations: set.stations,
        detector,
        mqtt,
        vehicle,
    })
}

/// Validates only the station part, ignoring other top-level tables.
pub(crate) fn stations_only(text: &str, origin: &str) -> Result<StationSet> {
    let ctx = Ctx { text, origin };
    let raw: RawStationsOnly = ctx.deserialize()?;
    let detector = detector(&ctx, raw.detector.as_ref())?;
    stations(&ctx, raw.codes.as_ref(), &raw.station, &detector)
}

/// `[detector]`: the defaults with the given keys applied, checked by the detector's own rules.
fn detector(ctx: &Ctx<'_>, raw: Option<&RawDetector>) -> Result<DetectorParams> {
    let (mut params, given) = raw.map(RawDetector::apply).unwrap_or_default();
    // A measured tape correction wins over the self-calibration, unless both are asked for.
    let is_given = |k: &str| given.iter().any(|(g, _)| *g == k);
    if is_given("tape_range_correction_m") && !is_given("tape_self_calibration") {
        params.tape_self_calibration = false;
    }
    if let Err(e) = dock_detect::validate::validate_params(&params) {
        let (key, span) = match &e {
            ModelError::Param { name, .. } => (
                format!("detector.{name}"),
                given
                    .iter()
                    .find(|(k, _)| k == name)
                    .map(|(_, s)| s.clone()),
            ),
            _ => ("detector".to_string(), None),
        };
        return Err(ctx.err(span, key, ErrorKind::Detector(e)));
    }
    Ok(params)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_misspelt_key_gets_a_suggestion_and_a_far_one_does_not() {
        let m = "unknown field `lenght_tol_m`, expected one of `min_range_m`, `length_tol_m`";
        assert!(
            explain(m).ends_with("; did you mean `length_tol_m`?"),
            "{}",
            explain(m)
        );
        let m = "unknown field `colour`, expected one of `code`, `from`, `to`";
        assert!(!explain(m).contains("did you mean"));
        let m = "unknown field `yaw`, expected one of `x`, `y`, `yaw_deg`";
        assert!(
            explain(m).ends_with("did you mean `yaw_deg`?"),
            "{}",
            explain(m)
        );
        assert_eq!(edit_distance("kitten", "sitting"), 3);
        assert_eq!(edit_distance("", "abc"), 3);
    }

    #[test]
    fn rust_type_names_become_toml_words() {
        assert_eq!(
            explain("invalid type: string \"five\", expected u64"),
            "invalid type: string \"five\", expected a whole number, 0 or more"
        );
    }
}
