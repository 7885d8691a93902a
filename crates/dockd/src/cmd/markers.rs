//! `markers`: the latest markers each scanner saw, with `scanner` and `age_ms`.

use dock_api::method::markers::{MarkerEntry, Markers, Params};
use dock_api::method::millis;
use tokio::time::Instant;

use crate::state::{Shared, lock};

/// The markers of each scanner's latest scan.
pub fn execute(_: Params, shared: &Shared) -> Markers {
    let now = Instant::now();
    let latest = lock(&shared.latest);
    let mut markers = Vec::new();
    for (rec, scanner) in latest.scans.iter().zip(&shared.scanners) {
        let Some(rec) = rec else { continue };
        let age = millis(now.saturating_duration_since(rec.at));
        markers.extend(
            rec.line
                .markers
                .iter()
                .map(|m| MarkerEntry::new(m, &scanner.name, age)),
        );
    }
    Markers { markers }
}
