//! Each scanner's clock on the host's: the worker feeds every scan to the scanner's
//! [`dock_api::clock::ClockSync`] (its device instant, `timestamp + pose_offset_s`, and the
//! wall-clock receipt of its last datagram) and writes the filter's mapping of that instant
//! as the detect line's `host_time`, from the first scan on (before the lock with the larger
//! bound of `ClockSync::estimate`; absent for a scan the filter held back). The filters belong
//! to the pipeline thread; `status` and `/metrics` read the snapshot it publishes with each scan
//! ([`crate::state::ScanRecord::clock`]).

use std::time::SystemTime;

use dock_api::DetectLine;
use dock_api::clock::{self, ClockSnapshot, ClockState, ClockSync};
use dock_api::method::status::ClockStatus;
use dock_api::prelude::ClockStatusExt;
use sick_proto::Instance;

/// Feeds the scan of `line` (its instance, its last datagram's receipt `wall`) to the
/// scanner's filter `sync` and sets the line's `host_time`.
pub fn stamp(
    sync: &mut ClockSync,
    line: &mut DetectLine,
    instance: &Instance<'_>,
    wall: SystemTime,
) {
    let receipt = clock::unix_ns(wall);
    clock::stamp_line(
        sync,
        line,
        instance.header(),
        instance.as_bytes().len(),
        receipt,
    );
}

/// The filter's state now, from its latest snapshot; `None` before the first scan.
pub fn state(snapshot: &ClockSnapshot) -> Option<ClockState> {
    let st = snapshot.at(clock::unix_ns(SystemTime::now()));
    (st.samples > 0).then_some(st)
}

/// The filter in `status`; `None` before the first scan.
pub fn status(snapshot: &ClockSnapshot) -> Option<ClockStatus> {
    state(snapshot).map(ClockStatus::from_clock)
}
