//! CoLa2 over TCP (port 2122): the frames the drivers use to open a session, read variables and
//! invoke ChangeCommSettings (sick-protocol.md §6).
//!
//! Framing fields are big-endian; command payloads (indices and their data) are little-endian,
//! except the u16 error code of an `'F','A'` reply, which SICK's driver and Wireshark read
//! big-endian. Both sides are here: a client encodes [`Request`]s and decodes [`ReplyFrame`]s;
//! a server (the fake scanner) decodes [`RequestFrame`]s and encodes [`Reply`]s.

mod frame;
mod reply;
mod request;
pub mod variables;

pub use frame::{
    CommandCode, DEFAULT_MAX_FRAME_LEN, FRAME_HEADER_LEN, Frame, FrameError, STX, frame_len,
    parse_frame,
};
pub use reply::{ErrorCode, Reply, ReplyError, ReplyFrame};
pub use request::{
    CHANGE_COMM_SETTINGS, CommSettings, FIND_ME, Features, InterfaceType, Request, RequestError,
    RequestFrame,
};
pub use variables::{
    ConfigMetadata, DeviceStatus, TypeCode, TypeCodeInterface, VariableIndex, VariableValue,
};
