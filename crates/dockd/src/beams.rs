//! The `beams` topic ([`dock_api::beams`]): the pipeline thread writes a scan's beams once for
//! all its subscribers, after the scan's detect line, and computes nothing when nobody
//! subscribed. The notification's buffer is the only allocation it makes per scan; the
//! writer's scratch buffers live as long as the pipeline thread.

use dock_api::DetectLine;
use dock_api::beams::{self, BeamsWriter};
use dock_api::clock::ClockSync;
use dock_api::method::subscribe::Topic;
use sick_proto::Instance;

use crate::state::Shared;

/// Publishes the `beams` notification of one scan (`instance`, its detect line `line` already
/// stamped by the scanner's clock filter `clock`, seen through `mount`) when the topic has
/// subscribers.
pub fn publish(
    shared: &Shared,
    writer: &mut BeamsWriter,
    clock: Option<&ClockSync>,
    line: &DetectLine,
    instance: &Instance<'_>,
    mount: Option<&dock_detect::Mount>,
) {
    if shared.topics.beams.receiver_count() == 0 {
        return;
    }
    let Some(mount) = mount else { return };
    let first = clock.and_then(|c| beams::first_beam_host_ns(c, line, instance.header()));
    if let Some(note) = writer.note(line, instance, mount, first) {
        shared.topics.publish(Topic::Beams, &note);
    }
}
