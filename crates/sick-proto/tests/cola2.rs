//! CoLa2 frames against the literal vectors in sick-protocol.md §6, round trips, no panics.

use std::net::Ipv4Addr;

use proptest::prelude::*;
use sick_proto::cola2::{
    CommSettings, DEFAULT_MAX_FRAME_LEN, ErrorCode, Features, FrameError, InterfaceType, Reply,
    ReplyError, ReplyFrame, Request, RequestFrame, TypeCode, TypeCodeInterface, VariableIndex,
    VariableValue, frame_len,
};

fn hex(s: &str) -> Vec<u8> {
    let s: String = s.chars().filter(|c| c.is_ascii_hexdigit()).collect();
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

#[test]
fn open_session_matches_the_sick_driver_bytes() {
    let want = hex("02020202 0000000F 00 00 00000000 0001 4F 58 3C 00000001");
    assert_eq!(Request::open_session().encode(0, 1), want);
    let f = RequestFrame::decode(&want).unwrap();
    assert_eq!(f.request, Request::open_session());
    // PyCola's variant with a two-byte client id is understood too.
    let py = hex("02020202 0000000D 00 00 00000000 0001 4F 58 1E 0000");
    assert!(matches!(
        RequestFrame::decode(&py).unwrap().request,
        Request::OpenSession { timeout_s: 30, ref client_id } if client_id == &[0, 0]
    ));
}

#[test]
fn read_type_code_and_close_session_match_the_notes() {
    let want = hex("02020202 0000000C 00 00 12345678 0002 52 49 0D 00");
    let req = Request::ReadVariable {
        index: VariableIndex::TYPE_CODE,
    };
    assert_eq!(req.encode(0x1234_5678, 2), want);
    assert_eq!(Request::CloseSession.encode(0x1234_5678, 9).len(), 18);
}

#[test]
fn change_comm_settings_matches_the_illustrative_frame() {
    let want = hex(
        "02020202 00000028 00 00 12345678 0003 4D 49 B0 00 00 000000 01 00 0000 0901A8C0 AC17 \
         0100 00000000 00000000 1F00 0000",
    );
    let s = CommSettings {
        channel: 0,
        enabled: true,
        interface_type: InterfaceType::EFI_PRO,
        host: Ipv4Addr::new(192, 168, 1, 9),
        port: 6060,
        publishing_frequency: 1,
        start_angle: 0,
        end_angle: 0,
        features: Features::DRIVER_ALL,
    };
    let frame = Request::ChangeCommSettings(s).encode(0x1234_5678, 3);
    assert_eq!(frame, want);
    assert_eq!(frame.len(), 48);
    assert_eq!(
        RequestFrame::decode(&want).unwrap().request,
        Request::ChangeCommSettings(s)
    );
}

#[test]
fn error_reply_decodes_into_a_typed_error_with_its_meaning() {
    let bytes = hex("02020202 0000000C 00 00 12345678 0003 46 41 00 05");
    let r = ReplyFrame::decode(&bytes).unwrap();
    assert_eq!(r.reply, Reply::Error(ErrorCode::INVALID_DATA));
    let err = r.check(3).unwrap_err();
    assert_eq!(err, ReplyError::Device(ErrorCode(5)));
    assert_eq!(
        err.to_string(),
        "device refused the request: invalid data (CoLa2 error 0x0005)"
    );
    assert_eq!(ErrorCode(0x99).to_string(), "unknown CoLa2 error 0x0099");
}

#[test]
fn variable_replies_decode_into_typed_values() {
    let tc = VariableValue::TypeCode(TypeCode("NANS3-AAAZ30AN1".into()));
    let frame = ReplyFrame {
        session_id: 7,
        request_id: 2,
        reply: Reply::variable(&tc),
    }
    .encode();
    // The data starts at frame offset 20, after the echoed index.
    assert_eq!(&frame[18..22], &[13, 0, 15, 0]);
    let v = ReplyFrame::decode(&frame)
        .unwrap()
        .check(2)
        .unwrap()
        .variable(VariableIndex::TYPE_CODE);
    let VariableValue::TypeCode(t) = v.unwrap() else {
        panic!()
    };
    assert_eq!(t.range_max_m(), Some(40.0));
    assert_eq!(t.interface(), Some(TypeCodeInterface::NonSafeEthernet));

    let status = ReplyFrame {
        session_id: 7,
        request_id: 3,
        reply: Reply::Variable {
            index: VariableIndex::DEVICE_STATUS,
            data: vec![3],
        },
    };
    let v = ReplyFrame::decode(&status.encode())
        .unwrap()
        .variable(VariableIndex::DEVICE_STATUS);
    assert_eq!(
        v.unwrap(),
        VariableValue::DeviceStatus(sick_proto::cola2::DeviceStatus::NORMAL_OPERATION)
    );

    let wrong = ReplyFrame::decode(&status.encode())
        .unwrap()
        .variable(VariableIndex::DEVICE_NAME);
    assert_eq!(
        wrong.unwrap_err(),
        ReplyError::WrongVariable {
            expected: 17,
            found: 15
        }
    );

    let short = ReplyFrame {
        session_id: 7,
        request_id: 3,
        reply: Reply::Variable {
            index: VariableIndex::DEVICE_NAME,
            data: vec![5, 0, b'a'],
        },
    };
    let err = ReplyFrame::decode(&short.encode())
        .unwrap()
        .variable(VariableIndex::DEVICE_NAME);
    assert_eq!(
        err.unwrap_err().to_string(),
        "variable 17: data is 3 bytes, needs 7"
    );
}

#[test]
fn frame_splitter_cuts_a_stream_and_caps_lengths() {
    let a = Request::open_session().encode(0, 1);
    let b = Request::CloseSession.encode(5, 2);
    let mut stream = a.clone();
    stream.extend_from_slice(&b);
    for n in 0..a.len() {
        assert_eq!(
            frame_len(&stream[..n], DEFAULT_MAX_FRAME_LEN),
            Ok(None),
            "prefix {n}"
        );
    }
    assert_eq!(frame_len(&stream, DEFAULT_MAX_FRAME_LEN), Ok(Some(a.len())));
    assert_eq!(
        frame_len(&stream[a.len()..], DEFAULT_MAX_FRAME_LEN),
        Ok(Some(b.len()))
    );
    assert_eq!(
        frame_len(&a, 20),
        Err(FrameError::TooLong {
            length: 23,
            max: 20
        })
    );
    assert_eq!(
        frame_len(b"HTTP/1.1", 100),
        Err(FrameError::BadStx { found: *b"HTTP" })
    );
    assert_eq!(
        frame_len(&hex("02020202 00000003"), 100),
        Err(FrameError::LengthTooSmall { length: 3 })
    );
}

#[test]
fn every_truncation_of_a_reply_fails_exactly() {
    let frame = ReplyFrame {
        session_id: 1,
        request_id: 1,
        reply: Reply::SessionOpened,
    }
    .encode();
    for n in 0..frame.len() {
        let err = ReplyFrame::decode(&frame[..n]).unwrap_err();
        let want = if n < 18 {
            FrameError::Truncated {
                needed: 18,
                found: n,
            }
        } else {
            FrameError::LengthMismatch {
                declared: 18,
                found: n,
            }
        };
        assert_eq!(err, ReplyError::Frame(want), "cut at {n}");
    }
}

fn arb_request() -> impl Strategy<Value = Request> {
    prop_oneof![
        (any::<u8>(), prop::collection::vec(any::<u8>(), 0..8)).prop_map(
            |(timeout_s, client_id)| Request::OpenSession {
                timeout_s,
                client_id
            }
        ),
        Just(Request::CloseSession),
        any::<u16>().prop_map(|i| Request::ReadVariable {
            index: VariableIndex(i)
        }),
        (
            any::<u8>(),
            any::<bool>(),
            any::<u8>(),
            any::<u32>(),
            any::<u16>(),
            any::<u16>(),
            any::<i32>(),
            any::<i32>(),
            any::<u16>()
        )
            .prop_map(|(channel, enabled, it, ip, port, f, s, e, feat)| {
                Request::ChangeCommSettings(CommSettings {
                    channel,
                    enabled,
                    interface_type: InterfaceType(it),
                    host: Ipv4Addr::from(ip),
                    port,
                    publishing_frequency: f,
                    start_angle: s,
                    end_angle: e,
                    features: Features(feat),
                })
            }),
        (
            any::<u16>().prop_filter("not ChangeCommSettings", |i| *i != 0xB0),
            prop::collection::vec(any::<u8>(), 0..40)
        )
            .prop_map(|(index, args)| Request::InvokeMethod { index, args }),
    ]
}

fn arb_reply() -> impl Strategy<Value = Reply> {
    prop_oneof![
        Just(Reply::SessionOpened),
        Just(Reply::SessionClosed),
        (any::<u16>(), prop::collection::vec(any::<u8>(), 0..40)).prop_map(|(i, data)| {
            Reply::Variable {
                index: VariableIndex(i),
                data,
            }
        }),
        (any::<u16>(), prop::collection::vec(any::<u8>(), 0..40))
            .prop_map(|(index, data)| Reply::MethodReturn { index, data }),
        any::<u16>().prop_map(|c| Reply::Error(ErrorCode(c))),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn requests_round_trip(req in arb_request(), sid in any::<u32>(), rid in any::<u16>()) {
        let bytes = req.encode(sid, rid);
        prop_assert_eq!(frame_len(&bytes, DEFAULT_MAX_FRAME_LEN), Ok(Some(bytes.len())));
        let f = RequestFrame::decode(&bytes).unwrap();
        prop_assert_eq!((f.session_id, f.request_id, f.request), (sid, rid, req));
    }

    #[test]
    fn replies_round_trip(reply in arb_reply(), sid in any::<u32>(), rid in any::<u16>()) {
        let frame = ReplyFrame { session_id: sid, request_id: rid, reply };
        prop_assert_eq!(ReplyFrame::decode(&frame.encode()).unwrap(), frame);
    }

    #[test]
    fn string_variables_round_trip(s in "[ -~]{0,40}") {
        for v in [VariableValue::DeviceName(s.clone()), VariableValue::SerialNumber(s.clone()),
                  VariableValue::FirmwareVersion(s.clone())] {
            let (index, data) = v.encode();
            prop_assert_eq!(VariableValue::decode(index, &data).unwrap(), v);
        }
    }

    #[test]
    fn arbitrary_bytes_never_panic(mut bytes in prop::collection::vec(any::<u8>(), 0..64), stx in any::<bool>()) {
        if stx && bytes.len() >= 8 {
            bytes[..4].copy_from_slice(&[2; 4]);
            let len = (bytes.len() - 8) as u32;
            bytes[4..8].copy_from_slice(&len.to_be_bytes());
        }
        let _ = frame_len(&bytes, DEFAULT_MAX_FRAME_LEN);
        if let Ok(r) = ReplyFrame::decode(&bytes) {
            for i in [3u16, 4, 13, 15, 17] {
                let _ = r.clone().variable(VariableIndex(i));
            }
        }
        let _ = RequestFrame::decode(&bytes);
    }
}
