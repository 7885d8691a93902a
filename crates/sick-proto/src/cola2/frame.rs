//! The CoLa2 frame: STX, length, hub counter, NoC, session id, request id, command, payload.

use nom::Parser;
use nom::bytes::complete::take;
use nom::number::complete::{be_u16, be_u32, u8 as byte};
use thiserror::Error;

use crate::wire::NomResult;
use crate::wire::datagram::hex;

/// The four start bytes.
pub const STX: [u8; 4] = [0x02; 4];
/// Bytes from STX through the command mode (payload starts here).
pub const FRAME_HEADER_LEN: usize = 18;
/// Bytes the length field counts beyond the payload (hub counter .. command mode).
const LENGTH_OVERHEAD: usize = 10;
/// Default cap on a frame: a "latest telegram" reply carries a whole instance (the block table
/// can address up to 131 070 bytes), so 256 KiB holds any legitimate reply with room to spare.
pub const DEFAULT_MAX_FRAME_LEN: usize = 262_144;

/// The command type and mode bytes, e.g. `*b"RI"` (read variable by index).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CommandCode(pub [u8; 2]);

impl CommandCode {
    /// Open session request.
    pub const OPEN_SESSION: CommandCode = CommandCode(*b"OX");
    /// Open session reply.
    pub const SESSION_OPENED: CommandCode = CommandCode(*b"OA");
    /// Close session request.
    pub const CLOSE_SESSION: CommandCode = CommandCode(*b"CX");
    /// Close session reply.
    pub const SESSION_CLOSED: CommandCode = CommandCode(*b"CA");
    /// Read variable by index.
    pub const READ_VARIABLE: CommandCode = CommandCode(*b"RI");
    /// Read variable reply.
    pub const VARIABLE: CommandCode = CommandCode(*b"RA");
    /// Invoke method by index.
    pub const INVOKE_METHOD: CommandCode = CommandCode(*b"MI");
    /// Method reply.
    pub const METHOD_RETURN: CommandCode = CommandCode(*b"AI");
    /// Error reply.
    pub const ERROR: CommandCode = CommandCode(*b"FA");
}

impl core::fmt::Display for CommandCode {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let [a, b] = self.0;
        if a.is_ascii_graphic() && b.is_ascii_graphic() {
            write!(f, "'{}','{}'", a as char, b as char)
        } else {
            write!(f, "{a:02X} {b:02X}")
        }
    }
}

/// One frame, borrowing its payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Frame<'a> {
    /// Hub counter (0 from the drivers).
    pub hub_cntr: u8,
    /// NoC (0 from the drivers; Wireshark: non-zero means a socket index starts the payload).
    pub noc: u8,
    /// Session id (0 for open session).
    pub session_id: u32,
    /// Request id, echoed by the reply.
    pub request_id: u16,
    /// Command type and mode.
    pub command: CommandCode,
    /// The command payload.
    pub payload: &'a [u8],
}

/// Why bytes are not a CoLa2 frame.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum FrameError {
    /// Fewer bytes than the fixed header.
    #[error("CoLa2 frame truncated: {found} bytes, needs {needed}")]
    Truncated {
        /// Bytes needed.
        needed: usize,
        /// Bytes present.
        found: usize,
    },
    /// The frame does not start with 02 02 02 02.
    #[error("CoLa2 frame does not start with 02 02 02 02: found {}", hex(found))]
    BadStx {
        /// The first four bytes.
        found: [u8; 4],
    },
    /// The length field is smaller than the fixed fields it must count.
    #[error("CoLa2 length field {length} is below the minimum of 10")]
    LengthTooSmall {
        /// The length field.
        length: u32,
    },
    /// The frame would exceed the configured maximum.
    #[error("CoLa2 frame of {length} bytes exceeds the limit of {max}")]
    TooLong {
        /// Whole frame length (length field + 8).
        length: u64,
        /// The limit.
        max: usize,
    },
    /// The bytes given are not exactly one frame.
    #[error("CoLa2 length field announces a {declared}-byte frame, {found} bytes given")]
    LengthMismatch {
        /// Frame length from the length field.
        declared: u64,
        /// Bytes given.
        found: usize,
    },
}

/// Splits a TCP byte stream: the length of the first frame in `buf` once it is all there,
/// `Ok(None)` while more bytes are needed, or an error when the stream cannot be a CoLa2 stream
/// (the caller should then drop the connection).
pub fn frame_len(buf: &[u8], max_len: usize) -> Result<Option<usize>, FrameError> {
    if let Some(s) = buf.get(..4)
        && s != STX
    {
        return Err(FrameError::BadStx {
            found: [s[0], s[1], s[2], s[3]],
        });
    }
    let Some(l) = buf.get(4..8) else {
        return Ok(None);
    };
    let length = u32::from_be_bytes([l[0], l[1], l[2], l[3]]);
    if (length as usize) < LENGTH_OVERHEAD {
        return Err(FrameError::LengthTooSmall { length });
    }
    let total = u64::from(length) + 8;
    if total > max_len as u64 {
        return Err(FrameError::TooLong {
            length: total,
            max: max_len,
        });
    }
    let total = total as usize;
    Ok((buf.len() >= total).then_some(total))
}

/// STX, length, hub counter, NoC, session id, request id, command bytes.
type RawFrame<'a> = (&'a [u8], u32, u8, u8, u32, u16, &'a [u8]);

fn fields(i: &[u8]) -> NomResult<'_, RawFrame<'_>> {
    (
        take(4usize),
        be_u32,
        byte,
        byte,
        be_u32,
        be_u16,
        take(2usize),
    )
        .parse(i)
}

/// Parses exactly one frame (as cut by [`frame_len`]).
pub fn parse_frame(bytes: &[u8]) -> Result<Frame<'_>, FrameError> {
    let truncated = FrameError::Truncated {
        needed: FRAME_HEADER_LEN,
        found: bytes.len(),
    };
    if bytes.len() < FRAME_HEADER_LEN {
        if let Err(e @ FrameError::BadStx { .. }) = frame_len(bytes, usize::MAX) {
            return Err(e);
        }
        return Err(truncated);
    }
    let (payload, (stx, length, hub_cntr, noc, session_id, request_id, cmd)) =
        fields(bytes).map_err(|_| truncated)?;
    if stx != STX {
        return Err(FrameError::BadStx {
            found: [stx[0], stx[1], stx[2], stx[3]],
        });
    }
    if (length as usize) < LENGTH_OVERHEAD {
        return Err(FrameError::LengthTooSmall { length });
    }
    let declared = u64::from(length) + 8;
    if declared != bytes.len() as u64 {
        return Err(FrameError::LengthMismatch {
            declared,
            found: bytes.len(),
        });
    }
    Ok(Frame {
        hub_cntr,
        noc,
        session_id,
        request_id,
        command: CommandCode([cmd[0], cmd[1]]),
        payload,
    })
}

impl Frame<'_> {
    /// Appends the whole frame to `out`.
    pub fn encode(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&STX);
        out.extend_from_slice(&((LENGTH_OVERHEAD + self.payload.len()) as u32).to_be_bytes());
        out.push(self.hub_cntr);
        out.push(self.noc);
        out.extend_from_slice(&self.session_id.to_be_bytes());
        out.extend_from_slice(&self.request_id.to_be_bytes());
        out.extend_from_slice(&self.command.0);
        out.extend_from_slice(self.payload);
    }

    /// The encoded frame as a new vector.
    pub fn to_vec(&self) -> Vec<u8> {
        let mut v = Vec::with_capacity(FRAME_HEADER_LEN + self.payload.len());
        self.encode(&mut v);
        v
    }
}
