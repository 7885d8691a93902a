//! CoLa2 requests: what a client sends and a server decodes.

use std::net::Ipv4Addr;

use thiserror::Error;

use super::frame::{CommandCode, Frame, FrameError, parse_frame};
use super::variables::VariableIndex;
use crate::wire::le32;

/// Method index of ChangeCommSettings.
pub const CHANGE_COMM_SETTINGS: u16 = 0x00B0;
/// Method index of FindMe (blink the display).
pub const FIND_ME: u16 = 14;
/// Bytes of ChangeCommSettings arguments after the method index.
pub const COMM_SETTINGS_LEN: usize = 28;
/// Heartbeat timeout SICK's driver sends when opening a session, in seconds.
pub const DEFAULT_SESSION_TIMEOUT_S: u8 = 60;

/// Interface type of a data-output channel (unknown values kept as data).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct InterfaceType(pub u8);

impl InterfaceType {
    /// EFI-pro.
    pub const EFI_PRO: InterfaceType = InterfaceType(0);
    /// EtherNet/IP.
    pub const ETHERNET_IP: InterfaceType = InterfaceType(1);
    /// PROFINET.
    pub const PROFINET: InterfaceType = InterfaceType(3);
    /// Non-safe Ethernet.
    pub const NON_SAFE_ETHERNET: InterfaceType = InterfaceType(4);
}

/// Which blocks the data output carries (bit per block).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Features(pub u16);

impl Features {
    /// Bit 0.
    pub const GENERAL_SYSTEM_STATE: Features = Features(0x01);
    /// Bit 1.
    pub const DERIVED_VALUES: Features = Features(0x02);
    /// Bit 2.
    pub const MEASUREMENT_DATA: Features = Features(0x04);
    /// Bit 3.
    pub const INTRUSION_DATA: Features = Features(0x08);
    /// Bit 4.
    pub const APPLICATION_DATA: Features = Features(0x10);
    /// Bit 5 (SICK's driver never sets it).
    pub const LOCAL_IO: Features = Features(0x20);
    /// Bits 0–4, what SICK's driver calls "all".
    pub const DRIVER_ALL: Features = Features(0x1F);

    /// Whether every bit of `other` is set.
    pub fn contains(self, other: Features) -> bool {
        self.0 & other.0 == other.0
    }
}

/// Arguments of ChangeCommSettings: where and what the scanner should send.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CommSettings {
    /// Data-output channel, 0–3.
    pub channel: u8,
    /// Whether the channel sends.
    pub enabled: bool,
    /// Interface type (must match the device's, see the type code).
    pub interface_type: InterfaceType,
    /// Host to send to.
    pub host: Ipv4Addr,
    /// UDP port to send to.
    pub port: u16,
    /// Send every n-th scan (1 = every scan).
    pub publishing_frequency: u16,
    /// Start angle, raw SICK units; start = end = 0 means the whole field of view.
    pub start_angle: i32,
    /// End angle, raw SICK units.
    pub end_angle: i32,
    /// Blocks to send.
    pub features: Features,
}

impl CommSettings {
    /// Appends the 28 argument bytes to `out`.
    pub fn encode(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&[self.channel, 0, 0, 0]);
        out.extend_from_slice(&[u8::from(self.enabled), self.interface_type.0, 0, 0]);
        // The IPv4 address is a little-endian number: octets reversed on the wire.
        out.extend_from_slice(&u32::from(self.host).to_le_bytes());
        out.extend_from_slice(&self.port.to_le_bytes());
        out.extend_from_slice(&self.publishing_frequency.to_le_bytes());
        out.extend_from_slice(&self.start_angle.to_le_bytes());
        out.extend_from_slice(&self.end_angle.to_le_bytes());
        out.extend_from_slice(&self.features.0.to_le_bytes());
        out.extend_from_slice(&[0, 0]);
    }

    /// Decodes the argument bytes (the method index already removed).
    pub fn decode(args: &[u8]) -> Result<Self, RequestError> {
        if args.len() < COMM_SETTINGS_LEN {
            return Err(RequestError::PayloadTooShort {
                command: CommandCode::INVOKE_METHOD,
                needed: 2 + COMM_SETTINGS_LEN,
                found: 2 + args.len(),
            });
        }
        let u16_at = |at: usize| u16::from_le_bytes([args[at], args[at + 1]]);
        Ok(CommSettings {
            channel: args[0],
            enabled: args[4] != 0,
            interface_type: InterfaceType(args[5]),
            host: Ipv4Addr::from(le32(args, 8)),
            port: u16_at(12),
            publishing_frequency: u16_at(14),
            start_angle: le32(args, 16) as i32,
            end_angle: le32(args, 20) as i32,
            features: Features(u16_at(24)),
        })
    }
}

/// A request, as a client builds it and a server understands it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Request {
    /// 'O','X': heartbeat timeout in seconds, then the client id bytes. SICK's driver sends a
    /// u32 BE 1, PyCola two zero bytes; both are accepted by devices, so we keep them raw.
    OpenSession {
        /// Heartbeat timeout in seconds.
        timeout_s: u8,
        /// Client id bytes as sent.
        client_id: Vec<u8>,
    },
    /// 'C','X'.
    CloseSession,
    /// 'R','I' + u16 LE index.
    ReadVariable {
        /// Which variable.
        index: VariableIndex,
    },
    /// 'M','I' + 0x00B0 + 28 bytes.
    ChangeCommSettings(CommSettings),
    /// 'M','I' + any other method index and its raw arguments.
    InvokeMethod {
        /// Method index.
        index: u16,
        /// Raw arguments.
        args: Vec<u8>,
    },
}

impl Request {
    /// The open-session request SICK's driver sends (timeout 60 s, client id u32 BE 1).
    pub fn open_session() -> Self {
        Request::OpenSession {
            timeout_s: DEFAULT_SESSION_TIMEOUT_S,
            client_id: 1u32.to_be_bytes().to_vec(),
        }
    }

    /// The command code this request is sent with.
    pub fn command(&self) -> CommandCode {
        match self {
            Request::OpenSession { .. } => CommandCode::OPEN_SESSION,
            Request::CloseSession => CommandCode::CLOSE_SESSION,
            Request::ReadVariable { .. } => CommandCode::READ_VARIABLE,
            Request::ChangeCommSettings(_) | Request::InvokeMethod { .. } => {
                CommandCode::INVOKE_METHOD
            }
        }
    }

    /// The payload bytes.
    pub fn payload(&self) -> Vec<u8> {
        let mut p = Vec::new();
        match self {
            Request::OpenSession {
                timeout_s,
                client_id,
            } => {
                p.push(*timeout_s);
                p.extend_from_slice(client_id);
            }
            Request::CloseSession => {}
            Request::ReadVariable { index } => p.extend_from_slice(&index.0.to_le_bytes()),
            Request::ChangeCommSettings(s) => {
                p.extend_from_slice(&CHANGE_COMM_SETTINGS.to_le_bytes());
                s.encode(&mut p);
            }
            Request::InvokeMethod { index, args } => {
                p.extend_from_slice(&index.to_le_bytes());
                p.extend_from_slice(args);
            }
        }
        p
    }

    /// The whole frame; `session_id` is 0 for [`Request::OpenSession`].
    pub fn encode(&self, session_id: u32, request_id: u16) -> Vec<u8> {
        let payload = self.payload();
        Frame {
            hub_cntr: 0,
            noc: 0,
            session_id,
            request_id,
            command: self.command(),
            payload: &payload,
        }
        .to_vec()
    }
}

/// A decoded request frame (server side).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RequestFrame {
    /// Session id from the frame.
    pub session_id: u32,
    /// Request id, to echo in the reply.
    pub request_id: u16,
    /// What is asked.
    pub request: Request,
}

/// Why a frame is not a request we understand.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum RequestError {
    /// Not a frame at all.
    #[error(transparent)]
    Frame(#[from] FrameError),
    /// A command type/mode we do not know.
    #[error("unknown CoLa2 command {0}")]
    UnknownCommand(CommandCode),
    /// The payload is shorter than the command needs.
    #[error("CoLa2 {command} payload is {found} bytes, needs {needed}")]
    PayloadTooShort {
        /// The command.
        command: CommandCode,
        /// Bytes needed.
        needed: usize,
        /// Bytes present.
        found: usize,
    },
}

impl RequestFrame {
    /// Decodes one request frame (as cut by [`super::frame_len`]).
    pub fn decode(bytes: &[u8]) -> Result<Self, RequestError> {
        let f = parse_frame(bytes)?;
        let p = f.payload;
        let short = |needed| RequestError::PayloadTooShort {
            command: f.command,
            needed,
            found: p.len(),
        };
        let u16_at0 = || u16::from_le_bytes([p[0], p[1]]);
        let request = match f.command {
            CommandCode::OPEN_SESSION => match p.split_first() {
                Some((t, rest)) => Request::OpenSession {
                    timeout_s: *t,
                    client_id: rest.to_vec(),
                },
                None => return Err(short(1)),
            },
            CommandCode::CLOSE_SESSION => Request::CloseSession,
            CommandCode::READ_VARIABLE if p.len() >= 2 => Request::ReadVariable {
                index: VariableIndex(u16_at0()),
            },
            CommandCode::READ_VARIABLE => return Err(short(2)),
            CommandCode::INVOKE_METHOD if p.len() >= 2 => match u16_at0() {
                CHANGE_COMM_SETTINGS => Request::ChangeCommSettings(
                    CommSettings::decode(&p[2..]).map_err(|_| short(2 + COMM_SETTINGS_LEN))?,
                ),
                index => Request::InvokeMethod {
                    index,
                    args: p[2..].to_vec(),
                },
            },
            CommandCode::INVOKE_METHOD => return Err(short(2)),
            other => return Err(RequestError::UnknownCommand(other)),
        };
        Ok(RequestFrame {
            session_id: f.session_id,
            request_id: f.request_id,
            request,
        })
    }
}
