//! `markers`: the latest markers each scanner saw, with `scanner` and `age_ms`.

use serde::{Deserialize, Serialize};
use serde_json::Value;
use tokio::time::Instant;

use super::millis;
use crate::state::{Shared, lock};

/// `markers` takes no parameters.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {}

/// The `markers` result.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Markers {
    /// Marker objects as in a detect line, plus `scanner` and `age_ms`.
    pub markers: Vec<Value>,
}

/// The markers of each scanner's latest scan.
pub fn execute(_: Params, shared: &Shared) -> Markers {
    let now = Instant::now();
    let latest = lock(&shared.latest);
    let mut markers = Vec::new();
    for (i, rec) in latest.markers.iter().enumerate() {
        let Some(rec) = rec else { continue };
        let age = millis(now.saturating_duration_since(rec.at));
        for m in &rec.markers {
            let mut m = m.clone();
            if let Value::Object(o) = &mut m {
                o.insert("scanner".into(), shared.scanners[i].name.clone().into());
                o.insert("age_ms".into(), age.into());
            }
            markers.push(m);
        }
    }
    Markers { markers }
}
