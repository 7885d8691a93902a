//! One CoLa2 start-up over TCP: identify the device, then send ChangeCommSettings.
//!
//! Like SICK's own drivers (sick-protocol.md §6.2), every command gets a fresh TCP connection
//! and session (open session, the command, close session): that is the pattern real devices are
//! known to accept. Every connect and every reply is bounded by `request_timeout`. The frames
//! come from `sick_proto::cola2`; this module only moves them.

use std::net::SocketAddr;
use std::time::Duration;

use dock_config::Cola2Config;
use sick_proto::angle::rad_to_sick;
use sick_proto::cola2::{
    CHANGE_COMM_SETTINGS, CommSettings, DEFAULT_MAX_FRAME_LEN, Features, InterfaceType, ReplyError,
    ReplyFrame, Request, TypeCodeInterface, VariableIndex, VariableValue, frame_len,
};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tracing::warn;

use crate::state::{Cola2State, DeviceInfo};

/// Why a start-up attempt failed.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    /// TCP connect failed.
    #[error("cannot connect to {address}: {source}")]
    Connect {
        /// The scanner's CoLa2 address.
        address: SocketAddr,
        /// The OS error.
        source: std::io::Error,
    },
    /// Reading or writing failed (or the scanner hung up).
    #[error("{step}: {source}")]
    Io {
        /// What was being done.
        step: &'static str,
        /// The OS error.
        source: std::io::Error,
    },
    /// No answer in time.
    #[error("{step}: no answer within {} ms", timeout.as_millis())]
    Timeout {
        /// What was being done.
        step: &'static str,
        /// The limit.
        timeout: Duration,
    },
    /// The scanner answered, but not as the protocol says (or refused).
    #[error("{step}: {source}")]
    Reply {
        /// What was being done.
        step: &'static str,
        /// What was wrong.
        source: ReplyError,
    },
    /// The stream is not CoLa2.
    #[error("{step}: not a CoLa2 stream: {source}")]
    Frame {
        /// What was being done.
        step: &'static str,
        /// What was wrong.
        source: sick_proto::cola2::FrameError,
    },
}

/// A CoLa2 client for one start-up.
struct Client<'a> {
    cfg: &'a Cola2Config,
    request_id: u16,
}

impl Client<'_> {
    async fn timed<T>(
        &self,
        step: &'static str,
        f: impl Future<Output = Result<T, SessionError>>,
    ) -> Result<T, SessionError> {
        tokio::time::timeout(self.cfg.request_timeout, f)
            .await
            .map_err(|_| SessionError::Timeout {
                step,
                timeout: self.cfg.request_timeout,
            })?
    }

    fn next_id(&mut self) -> u16 {
        // Request ids start at 1 and wrap (the drivers do the same).
        self.request_id = self.request_id.wrapping_add(1).max(1);
        self.request_id
    }

    /// Opens a connection and a session, runs `request`, closes both; returns the reply.
    async fn command(
        &mut self,
        step: &'static str,
        request: Request,
    ) -> Result<ReplyFrame, SessionError> {
        let address = self.cfg.address;
        let mut stream = self
            .timed(step, async {
                TcpStream::connect(address)
                    .await
                    .map_err(|source| SessionError::Connect { address, source })
            })
            .await?;
        let _ = stream.set_nodelay(true);
        let open_id = self.next_id();
        let session = self
            .exchange(&mut stream, step, &Request::open_session(), 0, open_id)
            .await?
            .session_opened()
            .map_err(|source| SessionError::Reply { step, source })?;
        let id = self.next_id();
        let reply = self
            .exchange(&mut stream, step, &request, session, id)
            .await?
            .check(id)
            .map_err(|source| SessionError::Reply { step, source })?;
        // Closing is a courtesy: the device drops the session at its heartbeat timeout anyway.
        let close_id = self.next_id();
        let _ = self
            .exchange(&mut stream, step, &Request::CloseSession, session, close_id)
            .await;
        Ok(reply)
    }

    async fn exchange(
        &self,
        stream: &mut TcpStream,
        step: &'static str,
        request: &Request,
        session: u32,
        request_id: u16,
    ) -> Result<ReplyFrame, SessionError> {
        let bytes = request.encode(session, request_id);
        self.timed(step, async {
            stream
                .write_all(&bytes)
                .await
                .map_err(|source| SessionError::Io { step, source })?;
            let mut buf = Vec::with_capacity(64);
            let total = loop {
                match frame_len(&buf, DEFAULT_MAX_FRAME_LEN) {
                    Ok(Some(n)) => break n,
                    Ok(None) => {}
                    Err(source) => return Err(SessionError::Frame { step, source }),
                }
                let mut chunk = [0u8; 1024];
                let n = stream
                    .read(&mut chunk)
                    .await
                    .map_err(|source| SessionError::Io { step, source })?;
                if n == 0 {
                    return Err(SessionError::Io {
                        step,
                        source: std::io::ErrorKind::UnexpectedEof.into(),
                    });
                }
                buf.extend_from_slice(&chunk[..n]);
            };
            let reply = ReplyFrame::decode(&buf[..total])
                .map_err(|source| SessionError::Reply { step, source })?;
            if reply.request_id != request_id {
                return Err(SessionError::Reply {
                    step,
                    source: ReplyError::WrongRequestId {
                        expected: request_id,
                        found: reply.request_id,
                    },
                });
            }
            Ok(reply)
        })
        .await
    }

    async fn read(
        &mut self,
        step: &'static str,
        index: VariableIndex,
    ) -> Result<VariableValue, SessionError> {
        self.command(step, Request::ReadVariable { index })
            .await?
            .variable(index)
            .map_err(|source| SessionError::Reply { step, source })
    }

    /// Like [`Client::read`], but a refusal by the device (or a value that does not decode)
    /// gives `None` and a warning instead of an error.
    async fn read_optional(
        &mut self,
        step: &'static str,
        index: VariableIndex,
    ) -> Result<Option<VariableValue>, SessionError> {
        match self.read(step, index).await {
            Ok(v) => Ok(Some(v)),
            Err(SessionError::Reply {
                source: source @ (ReplyError::Device(_) | ReplyError::Variable(_)),
                ..
            }) => {
                warn!(address = %self.cfg.address, variable = index.0, cause = %source,
                    "{step} refused, continuing without it");
                Ok(None)
            }
            Err(e) => Err(e),
        }
    }
}

/// Reads type code, serial number and firmware version (best effort), then points the scanner's data output
/// at `cfg.host`:`port` with `features`. `step` is told each state as it is entered.
pub async fn arm(
    cfg: &Cola2Config,
    port: u16,
    features: Features,
    step: &impl Fn(Cola2State),
) -> Result<DeviceInfo, SessionError> {
    let mut c = Client { cfg, request_id: 0 };
    step(Cola2State::Connecting);
    // Every request opens its own connection and session, so there is no separate connect
    // step to wait for: the identification reads start at once (and a scanner that cannot be
    // reached fails the first of them, the type code).
    step(Cola2State::Identifying);
    // Identification is best effort: SICK's own drivers never read the serial number, so a
    // device may refuse it ('F','A'); that leaves the field unknown and the start-up goes on.
    // Only a device that cannot be reached or answers garbage fails the attempt here.
    let type_code = match c
        .read_optional("read type code", VariableIndex::TYPE_CODE)
        .await?
    {
        Some(VariableValue::TypeCode(t)) => Some(t),
        _ => None,
    };
    let serial = match c
        .read_optional("read serial number", VariableIndex::SERIAL_NUMBER)
        .await?
    {
        Some(VariableValue::SerialNumber(s)) => Some(s),
        _ => None,
    };
    let firmware = match c
        .read_optional("read firmware version", VariableIndex::FIRMWARE_VERSION)
        .await?
    {
        Some(VariableValue::FirmwareVersion(s)) => Some(s),
        _ => None,
    };
    let identity = identity(&mut c).await?;
    step(Cola2State::Configuring);
    // The interface type follows the type code, as SICK's driver does; EFI-pro (0) otherwise.
    let interface_type = match type_code.as_ref().and_then(|t| t.interface()) {
        Some(TypeCodeInterface::EthernetIp) => InterfaceType::ETHERNET_IP,
        Some(TypeCodeInterface::Profinet) => InterfaceType::PROFINET,
        Some(TypeCodeInterface::NonSafeEthernet) => InterfaceType::NON_SAFE_ETHERNET,
        Some(TypeCodeInterface::EfiPro) | None => InterfaceType::EFI_PRO,
    };
    let (start_angle, end_angle) = cfg
        .angle_range
        .map_or((0, 0), |(a, b)| (rad_to_sick(a), rad_to_sick(b)));
    let settings = CommSettings {
        channel: cfg.channel,
        enabled: true,
        interface_type,
        host: cfg.host,
        port,
        publishing_frequency: cfg.every_nth,
        start_angle,
        end_angle,
        features,
    };
    c.command(
        "change comm settings",
        Request::ChangeCommSettings(settings),
    )
    .await?
    .method_return(CHANGE_COMM_SETTINGS)
    .map_err(|source| SessionError::Reply {
        step: "change comm settings",
        source,
    })?;
    Ok(DeviceInfo {
        type_code: type_code.map(|t| t.0),
        serial,
        firmware,
        ..identity
    })
}

/// Reads the rest of the device's identity (best effort, as the type code): part number, device
/// and project name, the configuration's checksums and transfer time.
async fn identity(c: &mut Client<'_>) -> Result<DeviceInfo, SessionError> {
    let text = |v: Option<VariableValue>| v.and_then(|v| v.as_str().map(str::to_owned));
    let part_number = text(
        c.read_optional("read part number", VariableIndex::ORDER_NUMBER)
            .await?,
    );
    let device_name = text(
        c.read_optional("read device name", VariableIndex::DEVICE_NAME)
            .await?,
    );
    let project_name = text(
        c.read_optional("read project name", VariableIndex::PROJECT_NAME)
            .await?,
    );
    let meta = match c
        .read_optional(
            "read configuration metadata",
            VariableIndex::CONFIG_METADATA,
        )
        .await?
    {
        Some(VariableValue::ConfigMetadata(m)) => Some(m),
        _ => None,
    };
    Ok(DeviceInfo {
        part_number,
        device_name,
        project_name,
        config_checksum: meta.map(|m| format!("{:08X}", m.overall_checksum)),
        application_checksum: meta.map(|m| format!("{:08X}", m.application_checksum)),
        config_transferred: meta
            .map(|m| dock_api::json::device_timestamp(m.transfer_date, m.transfer_time)),
        ..DeviceInfo::default()
    })
}
