//! The `status` blocks made from the pipeline's and the clock filter's state: what the
//! contract's DTOs ([`dock_contract::method::status`]) cannot make without them.

use dock_contract::json::{length, round_to};
use dock_contract::method::status::{ClockStatus, TapeBinJson, TapeStatusJson};

use crate::clock::ClockState;
use crate::pipeline::TapeStatus;

/// [`ClockStatus`] from the clock filter's state.
pub trait ClockStatusExt {
    /// The filter's state as `status` shows it, rounded.
    fn from_clock(c: ClockState) -> ClockStatus;
}

/// [`TapeStatusJson`] from the pipeline's tape bias of a scanner.
pub trait TapeStatusJsonExt {
    /// The tape bias as `status` shows it, rounded.
    fn from_tape(t: TapeStatus) -> TapeStatusJson;
}

impl ClockStatusExt for ClockStatus {
    fn from_clock(c: ClockState) -> ClockStatus {
        ClockStatus {
            locked: c.locked,
            offset_s: round_to(c.offset_s, 1e-6),
            drift_ppm: round_to(c.drift_ppm, 1e-3),
            error_bound_us: c.bound_s.map(|b| round_to(b * 1e6, 0.1)),
            samples: c.samples,
            relocks: c.relocks,
            outliers: c.outliers,
        }
    }
}

impl TapeStatusJsonExt for TapeStatusJson {
    fn from_tape(t: TapeStatus) -> TapeStatusJson {
        use dock_detect::tape::INCIDENCE_BINS_DEG;
        let std = |e: &dock_detect::TapeEstimate| e.std.is_finite().then(|| length(e.std));
        match t {
            TapeStatus::Configured(v) => TapeStatusJson {
                source: "configured".into(),
                bias_m: length(v),
                std_m: None,
                faces: 0,
                applied: v != 0.0,
                converged: false,
                bins: Vec::new(),
            },
            TapeStatus::SelfCalibrated(r) => TapeStatusJson {
                source: "self".into(),
                bias_m: length(r.overall.bias),
                std_m: std(&r.overall),
                faces: r.overall.faces,
                applied: r.overall.significant(),
                converged: r.overall.converged(),
                bins: r
                    .bins
                    .iter()
                    .enumerate()
                    .map(|(i, e)| TapeBinJson {
                        incidence_deg: [INCIDENCE_BINS_DEG[i], INCIDENCE_BINS_DEG[i + 1]],
                        bias_m: length(e.bias),
                        std_m: std(e),
                        faces: e.faces,
                    })
                    .collect(),
            },
        }
    }
}
