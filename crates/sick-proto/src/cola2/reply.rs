//! CoLa2 replies: what a server sends and a client decodes.

use thiserror::Error;

use super::frame::{CommandCode, Frame, FrameError, parse_frame};
use super::variables::{VariableError, VariableIndex, VariableValue};

/// The error code of an `'F','A'` reply (unknown codes kept as data).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ErrorCode(pub u16);

impl ErrorCode {
    /// Method access denied.
    pub const METHOD_ACCESS_DENIED: ErrorCode = ErrorCode(0x01);
    /// Unknown method index.
    pub const UNKNOWN_METHOD: ErrorCode = ErrorCode(0x02);
    /// Unknown variable index.
    pub const UNKNOWN_VARIABLE: ErrorCode = ErrorCode(0x03);
    /// Local condition failed.
    pub const LOCAL_CONDITION_FAILED: ErrorCode = ErrorCode(0x04);
    /// Invalid data.
    pub const INVALID_DATA: ErrorCode = ErrorCode(0x05);
    /// Unknown error.
    pub const UNKNOWN_ERROR: ErrorCode = ErrorCode(0x06);
    /// Buffer overflow.
    pub const BUFFER_OVERFLOW: ErrorCode = ErrorCode(0x07);
    /// Buffer underflow.
    pub const BUFFER_UNDERFLOW: ErrorCode = ErrorCode(0x08);
    /// Write access denied.
    pub const WRITE_ACCESS_DENIED: ErrorCode = ErrorCode(0x0A);
    /// Unknown CoLa command.
    pub const UNKNOWN_COMMAND: ErrorCode = ErrorCode(0x0C);
    /// Method server busy.
    pub const SERVER_BUSY: ErrorCode = ErrorCode(0x0D);
    /// No resources for another session.
    pub const SESSION_NO_RESOURCES: ErrorCode = ErrorCode(0x21);
    /// Unknown session id.
    pub const SESSION_UNKNOWN_ID: ErrorCode = ErrorCode(0x22);

    /// What the code means; `None` for codes we do not know. Wireshark's table, completed
    /// from SICK's own CoLa error list (`CoLaError.h` of SICK's Visionary C++ base), which
    /// agrees with Wireshark on every code both name.
    pub fn meaning(self) -> Option<&'static str> {
        Some(match self.0 {
            0x01 => "method access denied",
            0x02 => "unknown method index",
            0x03 => "unknown variable index",
            0x04 => "local condition failed",
            0x05 => "invalid data",
            0x06 => "unknown error",
            0x07 => "buffer overflow",
            0x08 => "buffer underflow",
            0x09 => "unknown variable type",
            0x0A => "write access denied",
            0x0B => "unknown command for the name server",
            0x0C => "unknown CoLa command",
            0x0D => "method server busy",
            0x0E => "array index out of bounds",
            0x0F => "unknown event index",
            0x10 => "value does not fit its field",
            0x11 => "invalid character",
            0x12 => "no OS message",
            0x13 => "no OS answer message",
            0x14 => "internal firmware error",
            0x15 => "hub address corrupted",
            0x16 => "hub address cannot be decoded",
            0x17 => "too many hubs in the address",
            0x18 => "hub address: blank expected",
            0x19 => "asynchronous methods are suppressed",
            0x20 => "complex arrays not supported",
            0x21 => "session: no resources",
            0x22 => "session: unknown id",
            0x23 => "cannot connect",
            0x24 => "invalid port",
            0x25 => "scan already active",
            0x26 => "out of timers",
            0x27 => "write mode not enabled (device in RUN mode)",
            0x28 => "set port failed",
            0x100 => "IO-Link function temporarily not available",
            0x7FFF => "unknown error (unknown command)",
            _ => return None,
        })
    }
}

impl core::fmt::Display for ErrorCode {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self.meaning() {
            Some(m) => write!(f, "{m} (CoLa2 error 0x{:04X})", self.0),
            None => write!(f, "unknown CoLa2 error 0x{:04X}", self.0),
        }
    }
}

impl std::error::Error for ErrorCode {}

/// A reply, as a server builds it and a client understands it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Reply {
    /// 'O','A': the new session id is the frame's session id.
    SessionOpened,
    /// 'C','A'.
    SessionClosed,
    /// 'R','A' + u16 LE index + data.
    Variable {
        /// The variable index echoed.
        index: VariableIndex,
        /// Its data (offset 20 of the frame onward).
        data: Vec<u8>,
    },
    /// 'A','I' + u16 LE method index + data (Wireshark: a u16 return value).
    MethodReturn {
        /// The method index echoed.
        index: u16,
        /// What follows it.
        data: Vec<u8>,
    },
    /// 'F','A' + u16 BE error code.
    Error(ErrorCode),
}

impl Reply {
    /// The command code this reply is sent with.
    pub fn command(&self) -> CommandCode {
        match self {
            Reply::SessionOpened => CommandCode::SESSION_OPENED,
            Reply::SessionClosed => CommandCode::SESSION_CLOSED,
            Reply::Variable { .. } => CommandCode::VARIABLE,
            Reply::MethodReturn { .. } => CommandCode::METHOD_RETURN,
            Reply::Error(_) => CommandCode::ERROR,
        }
    }

    /// The reply to a read of `value`.
    pub fn variable(value: &VariableValue) -> Self {
        let (index, data) = value.encode();
        Reply::Variable { index, data }
    }
}

/// Why a reply is unusable.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum ReplyError {
    /// Not a frame at all.
    #[error(transparent)]
    Frame(#[from] FrameError),
    /// A command type/mode that is not a reply.
    #[error("unknown CoLa2 reply command {0}")]
    UnknownCommand(CommandCode),
    /// The payload is shorter than the reply needs.
    #[error("CoLa2 {command} reply payload is {found} bytes, needs {needed}")]
    PayloadTooShort {
        /// The command.
        command: CommandCode,
        /// Bytes needed.
        needed: usize,
        /// Bytes present.
        found: usize,
    },
    /// The device refused the request.
    #[error("device refused the request: {0}")]
    Device(ErrorCode),
    /// A valid reply, but not the one the request calls for.
    #[error("expected a {expected} reply, got {found}")]
    Unexpected {
        /// What the request calls for.
        expected: &'static str,
        /// The command received.
        found: CommandCode,
    },
    /// The reply to a request with another request id.
    #[error("reply has request id {found}, expected {expected}")]
    WrongRequestId {
        /// Sent.
        expected: u16,
        /// Received.
        found: u16,
    },
    /// The variable index echoed is not the one read.
    #[error("reply carries variable {found}, expected {expected}")]
    WrongVariable {
        /// Read.
        expected: u16,
        /// Received.
        found: u16,
    },
    /// The variable's data does not decode.
    #[error(transparent)]
    Variable(#[from] VariableError),
}

/// A decoded reply frame (client side), or one to encode (server side).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReplyFrame {
    /// Session id (for 'O','A' the new session).
    pub session_id: u32,
    /// Request id echoed.
    pub request_id: u16,
    /// The reply.
    pub reply: Reply,
}

impl ReplyFrame {
    /// Decodes one reply frame (as cut by [`super::frame_len`]).
    pub fn decode(bytes: &[u8]) -> Result<Self, ReplyError> {
        let f = parse_frame(bytes)?;
        let p = f.payload;
        let short = |needed| ReplyError::PayloadTooShort {
            command: f.command,
            needed,
            found: p.len(),
        };
        let reply = match f.command {
            CommandCode::SESSION_OPENED => Reply::SessionOpened,
            CommandCode::SESSION_CLOSED => Reply::SessionClosed,
            CommandCode::VARIABLE if p.len() >= 2 => Reply::Variable {
                index: VariableIndex(u16::from_le_bytes([p[0], p[1]])),
                data: p[2..].to_vec(),
            },
            CommandCode::METHOD_RETURN if p.len() >= 2 => Reply::MethodReturn {
                index: u16::from_le_bytes([p[0], p[1]]),
                data: p[2..].to_vec(),
            },
            CommandCode::VARIABLE | CommandCode::METHOD_RETURN => return Err(short(2)),
            CommandCode::ERROR if p.len() >= 2 => {
                Reply::Error(ErrorCode(u16::from_be_bytes([p[0], p[1]])))
            }
            CommandCode::ERROR => return Err(short(2)),
            other => return Err(ReplyError::UnknownCommand(other)),
        };
        Ok(ReplyFrame {
            session_id: f.session_id,
            request_id: f.request_id,
            reply,
        })
    }

    /// Encodes the frame.
    pub fn encode(&self) -> Vec<u8> {
        let mut payload = Vec::new();
        match &self.reply {
            Reply::SessionOpened | Reply::SessionClosed => {}
            Reply::Variable { index, data } => {
                payload.extend_from_slice(&index.0.to_le_bytes());
                payload.extend_from_slice(data);
            }
            Reply::MethodReturn { index, data } => {
                payload.extend_from_slice(&index.to_le_bytes());
                payload.extend_from_slice(data);
            }
            Reply::Error(code) => payload.extend_from_slice(&code.0.to_be_bytes()),
        }
        Frame {
            hub_cntr: 0,
            noc: 0,
            session_id: self.session_id,
            request_id: self.request_id,
            command: self.reply.command(),
            payload: &payload,
        }
        .to_vec()
    }

    /// Checks the request id and turns an 'F','A' reply into [`ReplyError::Device`].
    pub fn check(self, request_id: u16) -> Result<Self, ReplyError> {
        if self.request_id != request_id {
            return Err(ReplyError::WrongRequestId {
                expected: request_id,
                found: self.request_id,
            });
        }
        if let Reply::Error(code) = self.reply {
            return Err(ReplyError::Device(code));
        }
        Ok(self)
    }

    /// The session id of an 'O','A' reply.
    pub fn session_opened(self) -> Result<u32, ReplyError> {
        match self.reply {
            Reply::SessionOpened => Ok(self.session_id),
            Reply::Error(code) => Err(ReplyError::Device(code)),
            other => Err(ReplyError::Unexpected {
                expected: "session opened ('O','A')",
                found: other.command(),
            }),
        }
    }

    /// The data of an 'R','A' reply for `index`, decoded into a typed value.
    pub fn variable(self, index: VariableIndex) -> Result<VariableValue, ReplyError> {
        match self.reply {
            Reply::Variable { index: got, data } if got == index => {
                Ok(VariableValue::decode(index, &data)?)
            }
            Reply::Variable { index: got, .. } => Err(ReplyError::WrongVariable {
                expected: index.0,
                found: got.0,
            }),
            Reply::Error(code) => Err(ReplyError::Device(code)),
            other => Err(ReplyError::Unexpected {
                expected: "variable ('R','A')",
                found: other.command(),
            }),
        }
    }

    /// Checks that this is the 'A','I' reply of method `index` and returns its data.
    pub fn method_return(self, index: u16) -> Result<Vec<u8>, ReplyError> {
        match self.reply {
            Reply::MethodReturn { index: got, data } if got == index => Ok(data),
            Reply::Error(code) => Err(ReplyError::Device(code)),
            other => Err(ReplyError::Unexpected {
                expected: "method return ('A','I')",
                found: other.command(),
            }),
        }
    }
}
