//! The CoLa2 replies of the fake device: each request frame's answer, its variables, the
//! ChangeCommSettings that points the data output, and the blocks an output selects.

use super::*;

/// The reply to one request frame.
pub(super) fn answer(frame: &[u8], session: &mut Option<u32>, inner: &Inner) -> ReplyFrame {
    let mut s = inner.lock();
    s.stats.requests += 1;
    let (session_id, request_id, reply) = match RequestFrame::decode(frame) {
        Err(e) => {
            warn!(cause = %e, "bad CoLa2 request");
            let code = match e {
                RequestError::UnknownCommand(_) => ErrorCode::UNKNOWN_COMMAND,
                _ => ErrorCode::INVALID_DATA,
            };
            // Echo what can be read of the header so the client can match the reply.
            let (sid, rid) = match sick_proto::cola2::parse_frame(frame) {
                Ok(f) => (f.session_id, f.request_id),
                Err(_) => (0, 0),
            };
            (sid, rid, Reply::Error(code))
        }
        Ok(req) => {
            let rid = req.request_id;
            match req.request {
                Request::OpenSession { .. } => {
                    let id = s.next_session;
                    s.next_session = s.next_session.wrapping_add(1).max(1);
                    s.stats.sessions_opened += 1;
                    *session = Some(id);
                    (id, rid, Reply::SessionOpened)
                }
                _ if *session != Some(req.session_id) => (
                    req.session_id,
                    rid,
                    Reply::Error(ErrorCode::SESSION_UNKNOWN_ID),
                ),
                Request::CloseSession => {
                    *session = None;
                    (req.session_id, rid, Reply::SessionClosed)
                }
                Request::ReadVariable { index } => {
                    let r = match variable(&inner.config.device, index) {
                        Some(v) => Reply::variable(&v),
                        None => Reply::Error(ErrorCode::UNKNOWN_VARIABLE),
                    };
                    (req.session_id, rid, r)
                }
                Request::ChangeCommSettings(cs) => {
                    (req.session_id, rid, change_comm_settings(&mut s, cs))
                }
                Request::InvokeMethod { index, .. } => {
                    debug!(index, "unknown method");
                    (req.session_id, rid, Reply::Error(ErrorCode::UNKNOWN_METHOD))
                }
            }
        }
    };
    if matches!(reply, Reply::Error(_)) {
        s.stats.error_replies += 1;
    }
    ReplyFrame {
        session_id,
        request_id,
        reply,
    }
}

fn variable(d: &DeviceInfo, index: VariableIndex) -> Option<VariableValue> {
    Some(match index {
        VariableIndex::SERIAL_NUMBER => VariableValue::SerialNumber(d.serial_number.clone()),
        VariableIndex::FIRMWARE_VERSION => {
            VariableValue::FirmwareVersion(d.firmware_version.clone())
        }
        VariableIndex::TYPE_CODE => VariableValue::TypeCode(TypeCode(d.type_code.clone())),
        VariableIndex::DEVICE_STATUS => VariableValue::DeviceStatus(DeviceStatus(d.status)),
        VariableIndex::DEVICE_NAME => VariableValue::DeviceName(d.device_name.clone()),
        VariableIndex::ORDER_NUMBER => VariableValue::OrderNumber(d.part_number.clone()),
        VariableIndex::PROJECT_NAME => VariableValue::ProjectName(d.project_name.clone()),
        VariableIndex::CONFIG_METADATA => VariableValue::ConfigMetadata(d.config),
        _ => return None,
    })
}

fn change_comm_settings(s: &mut Shared, cs: CommSettings) -> Reply {
    if cs.channel > MAX_CHANNEL || cs.publishing_frequency > MAX_PUBLISHING_FREQUENCY {
        warn!(
            channel = cs.channel,
            every = cs.publishing_frequency,
            "invalid comm settings"
        );
        return Reply::Error(ErrorCode::INVALID_DATA);
    }
    if cs.enabled && !cs.host.is_loopback() {
        s.stats.refused_hosts += 1;
        warn!(host = %cs.host, port = cs.port, "refusing to send data output to a non-loopback host");
        return Reply::Error(ErrorCode::LOCAL_CONDITION_FAILED);
    }
    s.stats.comm_settings += 1;
    s.output = cs.enabled.then(|| Output {
        target: SocketAddrV4::new(cs.host, cs.port),
        every_nth: cs.publishing_frequency.max(1),
        features: cs.features,
        channel: cs.channel,
    });
    s.stats.target = s.output.map(|o| o.target);
    info!(enabled = cs.enabled, host = %cs.host, port = cs.port, every = cs.publishing_frequency, "comm settings");
    Reply::MethodReturn {
        index: sick_proto::cola2::CHANGE_COMM_SETTINGS,
        data: vec![0, 0],
    }
}

/// Re-encodes an instance with only the blocks `features` asks for, on `channel`.
pub(super) fn select_blocks(
    instance: &[u8],
    features: Features,
    channel: u8,
    layout: Layout,
) -> Option<Vec<u8>> {
    let parsed = sick_proto::Instance::parse(instance).ok()?;
    let mut o = OwnedInstance::from_instance(&parsed, layout);
    o.header.channel = channel;
    let keep = |f: Features| features.contains(f);
    if !keep(Features::GENERAL_SYSTEM_STATE) {
        o.system_state = None;
    }
    if !keep(Features::DERIVED_VALUES) {
        o.derived = None;
    }
    if !keep(Features::MEASUREMENT_DATA) {
        o.beams = None;
    }
    if !keep(Features::INTRUSION_DATA) {
        o.intrusion = None;
    }
    if !keep(Features::APPLICATION_DATA) {
        o.application = None;
    }
    if !keep(Features::LOCAL_IO) {
        o.local_io = None;
    }
    o.try_encode().ok()
}
