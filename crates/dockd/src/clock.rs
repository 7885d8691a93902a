//! Each scanner's clock on the host's: the worker feeds every scan to the scanner's
//! [`dock_api::clock::ClockSync`] (its device instant, `timestamp + pose_offset_s`, and the
//! wall-clock receipt of its last datagram) and writes the filter's mapping of that instant
//! as the detect line's `host_time`, from the first scan on (before the lock with the larger
//! bound of `ClockSync::estimate`; absent for a scan the filter held back). `status` and
//! `/metrics` read the filter's state.

use std::time::SystemTime;

use dock_api::DetectLine;
use dock_api::clock::{self, ClockState};
use dock_api::method::status::ClockStatus;
use sick_proto::Instance;

use crate::state::{ScannerState, lock};

/// Feeds the scan of `line` (its instance, its last datagram's receipt `wall`) to the
/// scanner's filter and sets the line's `host_time`.
pub fn stamp(me: &ScannerState, line: &mut DetectLine, instance: &Instance<'_>, wall: SystemTime) {
    let mut sync = lock(&me.clock);
    let receipt = clock::unix_ns(wall);
    clock::stamp_line(
        &mut sync,
        line,
        instance.header(),
        instance.as_bytes().len(),
        receipt,
    );
}

/// The filter's state now; `None` before the first scan.
pub fn state(me: &ScannerState) -> Option<ClockState> {
    let st = lock(&me.clock).state(clock::unix_ns(SystemTime::now()));
    (st.samples > 0).then_some(st)
}

/// The filter in `status`; `None` before the first scan.
pub fn status(me: &ScannerState) -> Option<ClockStatus> {
    state(me).map(Into::into)
}
