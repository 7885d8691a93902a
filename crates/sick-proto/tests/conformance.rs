//! Conformance against sources no one on the team wrote: every byte here is written out by hand
//! from the protocol notes (sick-protocol.md) and the public code they cite, never produced by
//! our own encoder, so a shared misreading in encoder and parser cannot hide.
//!
//! Sources (facts only; see docs/protocol.md "Conformance"):
//! - SICK's `sick_safetyscanners_base` (`CreateSessionCommand`, `ParseTCPPacket`, `TypeCode`):
//!   the 23-byte CreateSession frame, reply offsets 10/14/16/18/20.
//! - `emanueltay/nanoScan_lidar_CoLa2` `SICK_cola2.py` (PyCola): the Length-13 CreateSession,
//!   read-variable, ChangeCommSettings and CloseSession templates; the session id read from
//!   reply bytes 10..14; strings as u16 length + characters from reply byte 20.
//! - Wireshark `packet-cola2.c` and SICK's Visionary `CoLaError.h`: the 'F','A' error codes.
//! - `kookoo9999/NanoScan3` and `joelevander10/amrslam`: the real nanoScan3 telegram layout.
//! - sick_safetyscanners PR #83: a logged device timestamp and the host clock beside it.

use std::net::Ipv4Addr;
use std::time::Duration;

use proptest::prelude::*;
use sick_proto::cola2::{
    CHANGE_COMM_SETTINGS, CommSettings, DEFAULT_MAX_FRAME_LEN, ErrorCode, Features, FrameError,
    InterfaceType, Reply, ReplyError, ReplyFrame, Request, RequestFrame, TypeCodeInterface,
    VariableIndex, VariableValue, frame_len,
};
use sick_proto::datagram::parse_datagram;
use sick_proto::reassembly::{Limits, Outcome, Reassembler};
use sick_proto::{BlockKind, Instance};

/// Hex text (spaces and `|` allowed) to bytes.
fn hex(s: &str) -> Vec<u8> {
    let s: String = s.chars().filter(|c| c.is_ascii_hexdigit()).collect();
    assert_eq!(s.len() % 2, 0, "odd hex digits in {s}");
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

// ---------------------------------------------------------------------------------------------
// CoLa2 requests: what we send must be what SICK's driver and PyCola send.

#[test]
fn create_session_is_sick_drivers_23_byte_frame() {
    // base: heartbeat timeout 60 s (0x3C), u32 BE client id 1, request id 1, session 0.
    let base = hex("02020202 0000000F 00 00 00000000 0001 4F 58 3C 00000001");
    assert_eq!(base.len(), 23);
    assert_eq!(Request::open_session().encode(0, 1), base);
}

#[test]
fn pycola_create_session_is_understood_by_a_server() {
    // PyCola's literal "020202020000000d00000000000000014f581e0000": Length 13, timeout 30 s,
    // a two-byte zero client id. A real nanoScan3 accepts it, so our server side must too.
    let py = hex("020202020000000d00000000000000014f581e0000");
    assert_eq!(py.len(), 21);
    assert_eq!(frame_len(&py, DEFAULT_MAX_FRAME_LEN), Ok(Some(21)));
    let req = RequestFrame::decode(&py).expect("PyCola's CreateSession decodes");
    assert_eq!(req.session_id, 0);
    assert_eq!(req.request_id, 1);
    assert!(
        matches!(req.request, Request::OpenSession { .. }),
        "{:?}",
        req.request
    );
}

#[test]
fn read_variable_frames_match_the_notes_and_pycola() {
    // Notes §6.3 / PyCola "020202020000000c0000" + sid + "00015249" + index LE.
    for (index, lo) in [
        (VariableIndex::SERIAL_NUMBER, "03"),
        (VariableIndex::FIRMWARE_VERSION, "04"),
        (VariableIndex::TYPE_CODE, "0D"),
        (VariableIndex::DEVICE_STATUS, "0F"),
        (VariableIndex::DEVICE_NAME, "11"),
    ] {
        let want = hex(&format!(
            "02020202 0000000C 00 00 A1B2C3D4 0001 52 49 {lo} 00"
        ));
        assert_eq!(want.len(), 20);
        assert_eq!(
            Request::ReadVariable { index }.encode(0xA1B2_C3D4, 1),
            want,
            "variable {}",
            index.0
        );
    }
}

#[test]
fn close_session_matches_pycola() {
    // PyCola "020202020000000a0000" + sid + "00054358": Length 10, request id 5, 'C','X'.
    let want = hex("02020202 0000000A 00 00 0BADF00D 0005 43 58");
    assert_eq!(Request::CloseSession.encode(0x0BAD_F00D, 5), want);
}

/// The illustrative frame of notes §6.4, byte for byte.
const CHANGE_COMM_SETTINGS_FRAME: &str = "02020202 00000028 00 00 12345678 0003 4D 49 B0 00 | \
     00 000000 01 00 0000 0901A8C0 AC17 0100 00000000 00000000 1F00 0000";

#[test]
fn change_comm_settings_matches_the_notes_byte_for_byte() {
    let want = hex(CHANGE_COMM_SETTINGS_FRAME);
    assert_eq!(want.len(), 48);
    let settings = CommSettings {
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
    let got = Request::ChangeCommSettings(settings).encode(0x1234_5678, 3);
    assert_eq!(got, want);
    // PyCola's template has the same prefix: Length 0x28, request id 3, 'M','I', B0 00, channel
    // 0, three zero bytes, enabled 1.
    let py_prefix = hex("02020202000000280000");
    let py_after_sid = hex("00034d49b0000000000001");
    assert_eq!(&got[..10], &py_prefix[..]);
    assert_eq!(&got[14..25], &py_after_sid[..]);
    // And a server reads the same fields back out of the literal bytes.
    let req = RequestFrame::decode(&want).unwrap();
    assert_eq!(req.request, Request::ChangeCommSettings(settings));
}

#[test]
fn change_comm_settings_field_positions_are_the_notes() {
    // Odd values in every field, so a swapped or shifted field shows.
    let settings = CommSettings {
        channel: 2,
        enabled: true,
        interface_type: InterfaceType::NON_SAFE_ETHERNET,
        host: Ipv4Addr::new(10, 20, 30, 40),
        port: 0x1234,
        publishing_frequency: 7,
        start_angle: -199_229_440, // −47.5° × 2^22
        end_angle: 954_204_160,    // 227.5° × 2^22
        features: Features(0x3F),
    };
    let f = Request::ChangeCommSettings(settings).encode(9, 10);
    let args = &f[20..];
    assert_eq!(args.len(), 28);
    assert_eq!(args[0], 2, "channel");
    assert_eq!(&args[1..4], &[0, 0, 0]);
    assert_eq!(args[4], 1, "enabled");
    assert_eq!(args[5], 4, "interface type");
    assert_eq!(&args[8..12], &[40, 30, 20, 10], "host, octets reversed");
    assert_eq!(&args[12..14], &[0x34, 0x12], "port LE");
    assert_eq!(&args[14..16], &[7, 0], "publishing frequency");
    assert_eq!(&args[16..20], &(-199_229_440i32).to_le_bytes());
    assert_eq!(&args[20..24], &hex("00 00 E0 38")[..], "227.5° LE");
    assert_eq!(&args[24..26], &[0x3F, 0x00], "features (PyCola 3f00)");
}

// ---------------------------------------------------------------------------------------------
// CoLa2 replies as a device sends them, written out by hand.

/// A reply frame: STX, u32 BE length, hub 0, NoC 0, session, request id, type/mode, payload.
fn reply(session: u32, request_id: u16, cmd: &[u8; 2], payload: &[u8]) -> Vec<u8> {
    let mut f = hex("02020202");
    f.extend_from_slice(&(10 + payload.len() as u32).to_be_bytes());
    f.extend_from_slice(&[0, 0]);
    f.extend_from_slice(&session.to_be_bytes());
    f.extend_from_slice(&request_id.to_be_bytes());
    f.extend_from_slice(cmd);
    f.extend_from_slice(payload);
    f
}

#[test]
fn session_opened_takes_the_session_id_from_bytes_10_to_14() {
    let f = hex("02020202 0000000A 00 00 DEADBEEF 0001 4F 41");
    assert_eq!(f, reply(0xDEAD_BEEF, 1, b"OA", &[]));
    let r = ReplyFrame::decode(&f).unwrap();
    assert_eq!(r.session_opened(), Ok(0xDEAD_BEEF));
    // PyCola: sessionID = response.hex()[20:28], i.e. bytes 10..14.
    assert_eq!(&f[10..14], &hex("DEADBEEF")[..]);
}

#[test]
fn string_variables_read_from_byte_20_as_u16_length_and_chars() {
    // 'R','A', index echo 0D 00 at 18..20, then u16 LE length 18 and the type code.
    let tc = b"MICS3-CBAZ55ZA1P01";
    let mut payload = hex("0D 00 12 00");
    payload.extend_from_slice(tc);
    let f = reply(0x0102_0304, 2, b"RA", &payload);
    assert_eq!(&f[16..18], b"RA");
    assert_eq!(&f[18..20], &[0x0D, 0x00]);
    assert_eq!(&f[20..22], &[18, 0]);
    assert_eq!(&f[22..], tc);
    let v = ReplyFrame::decode(&f)
        .unwrap()
        .check(2)
        .unwrap()
        .variable(VariableIndex::TYPE_CODE)
        .unwrap();
    let VariableValue::TypeCode(t) = v else {
        panic!("{v:?}")
    };
    assert_eq!(t.0, "MICS3-CBAZ55ZA1P01");
    // base: chars 10–11 "55" → 40 m, chars 12–13 "ZA" → EFI-pro.
    assert_eq!(t.range_max_m(), Some(40.0));
    assert_eq!(t.interface(), Some(TypeCodeInterface::EfiPro));

    // PyCola prints the serial number as chars 22..30 and 31..42 of one string: device serial,
    // a separator, system-plug serial.
    let serial = b"21470000 21470001XYZ";
    let mut payload = hex("03 00 14 00");
    payload.extend_from_slice(serial);
    let f = reply(0x0102_0304, 3, b"RA", &payload);
    assert_eq!(&f[22..30], b"21470000");
    let v = ReplyFrame::decode(&f)
        .unwrap()
        .variable(VariableIndex::SERIAL_NUMBER)
        .unwrap();
    assert_eq!(
        v,
        VariableValue::SerialNumber("21470000 21470001XYZ".into())
    );

    // Device status is one byte at 20 (PyCola: 3 = normal operation).
    let f = reply(1, 4, b"RA", &hex("0F 00 03"));
    let v = ReplyFrame::decode(&f)
        .unwrap()
        .variable(VariableIndex::DEVICE_STATUS)
        .unwrap();
    assert_eq!(
        v,
        VariableValue::DeviceStatus(sick_proto::cola2::DeviceStatus::NORMAL_OPERATION)
    );
}

#[test]
fn method_return_echoes_the_method_index() {
    // 'A','I' + B0 00 + a u16 return value (Wireshark).
    let f = hex("02020202 0000000E 00 00 12345678 0003 41 49 B0 00 00 00");
    let data = ReplyFrame::decode(&f)
        .unwrap()
        .check(3)
        .unwrap()
        .method_return(CHANGE_COMM_SETTINGS)
        .unwrap();
    assert_eq!(data, vec![0, 0]);
    // The echo of another method is not ours.
    let other = hex("02020202 0000000C 00 00 12345678 0003 41 49 0E 00");
    let err = ReplyFrame::decode(&other)
        .unwrap()
        .method_return(CHANGE_COMM_SETTINGS)
        .unwrap_err();
    assert!(matches!(err, ReplyError::Unexpected { .. }), "{err:?}");
}

#[test]
fn error_replies_carry_the_code_and_its_meaning() {
    // (code, meaning) from Wireshark's table, which agrees with SICK's CoLaError.h; the last
    // rows are named only by SICK's list.
    let table: [(u16, &str); 16] = [
        (0x01, "method access denied"),
        (0x02, "unknown method index"),
        (0x03, "unknown variable index"),
        (0x04, "local condition failed"),
        (0x05, "invalid data"),
        (0x06, "unknown error"),
        (0x07, "buffer overflow"),
        (0x08, "buffer underflow"),
        (0x0A, "write access denied"),
        (0x0C, "unknown CoLa command"),
        (0x0D, "method server busy"),
        (0x21, "session: no resources"),
        (0x22, "session: unknown id"),
        (0x0E, "array index out of bounds"),
        (0x27, "write mode not enabled (device in RUN mode)"),
        (0x7FFF, "unknown error (unknown command)"),
    ];
    for (code, meaning) in table {
        // The code is read big-endian at 18..20 (base, Wireshark).
        let f = reply(0x1234_5678, 3, b"FA", &code.to_be_bytes());
        assert_eq!(f.len(), 20);
        let err = ReplyFrame::decode(&f).unwrap().check(3).unwrap_err();
        assert_eq!(err, ReplyError::Device(ErrorCode(code)));
        assert_eq!(
            err.to_string(),
            format!("device refused the request: {meaning} (CoLa2 error 0x{code:04X})")
        );
    }
    // An 'F','A' where a session, variable or method reply was expected is the device's refusal,
    // not a protocol error.
    let fa = reply(0, 1, b"FA", &hex("00 21"));
    assert_eq!(
        ReplyFrame::decode(&fa).unwrap().session_opened(),
        Err(ReplyError::Device(ErrorCode::SESSION_NO_RESOURCES))
    );
    let fa = reply(9, 2, b"FA", &hex("00 03"));
    assert_eq!(
        ReplyFrame::decode(&fa)
            .unwrap()
            .variable(VariableIndex::TYPE_CODE),
        Err(ReplyError::Device(ErrorCode::UNKNOWN_VARIABLE))
    );
    let fa = reply(9, 2, b"FA", &hex("00 04"));
    assert_eq!(
        ReplyFrame::decode(&fa)
            .unwrap()
            .method_return(CHANGE_COMM_SETTINGS),
        Err(ReplyError::Device(ErrorCode::LOCAL_CONDITION_FAILED))
    );
    // A code nobody documents is kept as data.
    let f = reply(1, 1, b"FA", &hex("0F FF"));
    assert_eq!(
        ReplyFrame::decode(&f)
            .unwrap()
            .check(1)
            .unwrap_err()
            .to_string(),
        "device refused the request: unknown CoLa2 error 0x0FFF"
    );
}

/// Device replies of every kind, as literal bytes.
fn device_replies() -> Vec<Vec<u8>> {
    let mut tc = hex("0D 00 12 00");
    tc.extend_from_slice(b"MICS3-CBAZ55ZA1P01");
    vec![
        hex("02020202 0000000A 00 00 DEADBEEF 0001 4F 41"),
        hex("02020202 0000000A 00 00 DEADBEEF 0005 43 41"),
        reply(0xDEAD_BEEF, 2, b"RA", &tc),
        reply(0xDEAD_BEEF, 4, b"RA", &hex("0F 00 03")),
        hex("02020202 0000000E 00 00 12345678 0003 41 49 B0 00 00 00"),
        hex("02020202 0000000C 00 00 12345678 0003 46 41 00 04"),
    ]
}

#[test]
fn every_truncation_of_every_device_reply_fails_exactly() {
    for full in device_replies() {
        assert!(ReplyFrame::decode(&full).is_ok());
        assert_eq!(
            frame_len(&full, DEFAULT_MAX_FRAME_LEN),
            Ok(Some(full.len()))
        );
        for cut in 0..full.len() {
            let part = &full[..cut];
            // A stream splitter waits for more ...
            assert_eq!(
                frame_len(part, DEFAULT_MAX_FRAME_LEN),
                Ok(None),
                "cut {cut}"
            );
            // ... and a decoder given the short frame names both lengths: below the 18-byte
            // header what the header needs, past it the length the frame declares.
            let err = ReplyFrame::decode(part).unwrap_err();
            let want = if cut < 18 {
                FrameError::Truncated {
                    needed: 18,
                    found: cut,
                }
            } else {
                FrameError::LengthMismatch {
                    declared: full.len() as u64,
                    found: cut,
                }
            };
            assert_eq!(err, ReplyError::Frame(want), "cut {cut} of {}", full.len());
        }
    }
}

// ---------------------------------------------------------------------------------------------
// A real-layout nanoScan3 telegram, hand-assembled.

const TOTAL: usize = 6812;
const BEAMS: usize = 1651;
const START: i32 = -199_229_440;
const RESOLUTION: i32 = 699_050;

fn put_u16(b: &mut [u8], at: usize, v: u16) {
    b[at..at + 2].copy_from_slice(&v.to_le_bytes());
}
fn put_u32(b: &mut [u8], at: usize, v: u32) {
    b[at..at + 4].copy_from_slice(&v.to_le_bytes());
}

/// Beam `i`'s (distance, reflectivity, status) in the hand-made telegram.
fn beam(i: usize) -> (u16, u8, u8) {
    match i {
        // amrslam: no-echo beams carry 40 000 mm and no valid bit.
        0 => (40_000, 0, 0x02),
        // A retro-reflector hit with high RSSI.
        800 => (2_345, 250, 0x01 | 0x08),
        _ => ((500 + 3 * i) as u16, (i % 200) as u8, 0x01),
    }
}

/// The 6812-byte instance: GSS@76/16, derived@96/24, measurement@124/6608, local I/O@6744/64,
/// with the observed gaps (56–75, 4 after GSS, 4 after derived, 12 after measurement, 4 at the
/// end) filled with 0xEE so a parser that reads them shows.
fn nanoscan3_instance() -> Vec<u8> {
    let mut b = vec![0xEEu8; TOTAL];
    b[0..4].copy_from_slice(&[b'R', 1, 3, 0]);
    put_u32(&mut b, 4, 21_470_000);
    put_u32(&mut b, 8, 21_470_001);
    b[12] = 0; // channel
    b[13..16].fill(0);
    put_u32(&mut b, 16, 123_456); // sequence
    put_u32(&mut b, 20, 654_321); // scan number
    put_u16(&mut b, 24, 18_071); // PR #83 date
    b[26..28].fill(0);
    put_u32(&mut b, 28, 81_588_594); // PR #83 time
    let table: [(u16, u16); 6] = [(76, 16), (96, 24), (124, 6608), (0, 0), (0, 0), (6744, 64)];
    for (k, (off, size)) in table.iter().enumerate() {
        put_u16(&mut b, 32 + 4 * k, *off);
        put_u16(&mut b, 34 + 4 * k, *size);
    }
    // GSS: run mode; safe cut-off path 1, non-safe 2, reset-required 20; cases 1..4; device error.
    b[76..92].copy_from_slice(&hex("01 010000 020000 000008 01 02 03 04 00 02"));
    // Derived values.
    put_u16(&mut b, 96, 1);
    put_u16(&mut b, 98, BEAMS as u16);
    put_u16(&mut b, 100, 30);
    put_u16(&mut b, 102, 0);
    put_u32(&mut b, 104, START as u32);
    put_u32(&mut b, 108, RESOLUTION as u32);
    put_u32(&mut b, 112, 14);
    put_u32(&mut b, 116, 0);
    // Measurement: u32 count, then 4 bytes per beam from 128.
    put_u32(&mut b, 124, BEAMS as u32);
    for i in 0..BEAMS {
        let (d, r, s) = beam(i);
        let at = 128 + 4 * i;
        put_u16(&mut b, at, d);
        b[at + 2] = r;
        b[at + 3] = s;
    }
    assert_eq!(128 + 4 * BEAMS, 6732);
    // Local I/O: 64 bytes of a recognisable pattern.
    for k in 0..64 {
        b[6744 + k] = k as u8;
    }
    b
}

/// The five datagrams: 24-byte header ("MS3 ", "MD", 1.0, total, identification, offset,
/// reserved) + up to 1436 payload bytes.
fn datagrams(instance: &[u8], identification: u32) -> Vec<Vec<u8>> {
    instance
        .chunks(1436)
        .enumerate()
        .map(|(k, chunk)| {
            let mut d = hex("4D533320 4D44 01 00");
            d.extend_from_slice(&(instance.len() as u32).to_le_bytes());
            d.extend_from_slice(&identification.to_le_bytes());
            d.extend_from_slice(&((k * 1436) as u32).to_le_bytes());
            d.extend_from_slice(&[0; 4]);
            d.extend_from_slice(chunk);
            d
        })
        .collect()
}

#[test]
fn hand_made_nanoscan3_telegram_parses_to_the_documented_values() {
    let b = nanoscan3_instance();
    let inst = Instance::parse(&b).expect("a real-layout telegram parses");
    let h = inst.header();
    assert_eq!(
        (h.version_indicator, h.version_major, h.version_minor),
        (b'R', 1, 3)
    );
    assert_eq!(
        (h.serial_number, h.system_plug_serial),
        (21_470_000, 21_470_001)
    );
    assert_eq!((h.sequence, h.scan_number), (123_456, 654_321));
    assert_eq!((h.date_days, h.time_ms), (18_071, 81_588_594));
    let t = &h.blocks;
    for (kind, off, size) in [
        (BlockKind::GeneralSystemState, 76, 16),
        (BlockKind::DerivedValues, 96, 24),
        (BlockKind::MeasurementData, 124, 6608),
        (BlockKind::IntrusionData, 0, 0),
        (BlockKind::ApplicationData, 0, 0),
        (BlockKind::LocalIo, 6744, 64),
    ] {
        assert_eq!(
            (t.get(kind).offset, t.get(kind).size),
            (off, size),
            "{kind:?}"
        );
    }
    let d = inst.derived().unwrap();
    assert_eq!(d.multiplication_factor, 1);
    assert_eq!(d.num_beams, 1651);
    assert_eq!(d.scan_time_ms, 30);
    assert_eq!(d.start_angle, -199_229_440);
    assert_eq!(d.angular_resolution, 699_050);
    assert_eq!(d.interbeam_period_us, 14);
    // −47.5° device = −137.5° from the front; 0.16667° per beam; last beam ≈ +137.5°.
    assert!((d.beam_angle_rad(0).to_degrees() + 137.5).abs() < 1e-9);
    let last = d.beam_angle_rad(BEAMS - 1).to_degrees();
    let expect = -137.5 + 1650.0 * 699_050.0 / 4_194_304.0;
    assert!((last - expect).abs() < 1e-9, "{last}");
    assert!((last - 137.5).abs() < 0.01, "{last}");

    let m = inst.measurement().unwrap();
    assert_eq!(m.len(), 1651);
    for i in [0, 1, 2, 799, 800, 801, 1649, 1650] {
        let r = m.get(i).unwrap();
        assert_eq!(
            (r.distance, r.reflectivity, r.status.0),
            beam(i),
            "beam {i}"
        );
    }
    assert!(
        m.get(1651).is_none(),
        "the 4 padding bytes are no 1652nd beam"
    );
    let zero = m.get(0).unwrap().status;
    assert!(!zero.valid() && zero.infinite());
    let hit = m.get(800).unwrap().status;
    assert!(hit.valid() && hit.reflector() && !hit.glare());
    assert_eq!(m.iter().filter(|r| r.status.valid()).count(), 1650);

    let s = inst.system_state().unwrap();
    assert!(s.run_mode_active() && !s.standby());
    assert!(s.safe_cut_off_paths.path(1) && !s.safe_cut_off_paths.path(2));
    assert!(s.non_safe_cut_off_paths.path(2));
    assert!(s.device_error() && !s.application_error());
    assert!(inst.intrusion().is_none() && inst.application().is_none());
    let lio = inst.local_io().unwrap().as_bytes();
    assert_eq!(lio.len(), 64);
    assert_eq!((lio[0], lio[63]), (0, 63));
}

#[test]
fn hand_made_telegram_fragments_like_the_real_one_and_reassembles_in_any_order() {
    let b = nanoscan3_instance();
    let ds = datagrams(&b, 0x0102_0304);
    let sizes: Vec<usize> = ds.iter().map(Vec::len).collect();
    assert_eq!(sizes, vec![1460, 1460, 1460, 1460, 1092]);
    for (k, d) in ds.iter().enumerate() {
        let (h, payload) = parse_datagram(d).unwrap();
        assert_eq!(h.total_length, 6812);
        assert_eq!(h.identification, 0x0102_0304);
        assert_eq!(h.fragment_offset as usize, [0, 1436, 2872, 4308, 5744][k]);
        assert_eq!((h.major, h.minor), (1, 0));
        assert_eq!(payload.len(), sizes[k] - 24);
    }
    for order in [[0, 1, 2, 3, 4], [4, 3, 2, 1, 0], [2, 4, 0, 3, 1]] {
        let mut r: Reassembler<u8> = Reassembler::new(Limits::default());
        let mut out = None;
        for (n, &k) in order.iter().enumerate() {
            let now = Duration::from_micros(100 * n as u64);
            match r.push(7, &ds[k], now) {
                Outcome::Pending {
                    received,
                    total_length,
                    ..
                } => {
                    assert!(n < 4, "{order:?}");
                    assert_eq!(total_length, 6812);
                    let want: usize = order[..=n].iter().map(|&j| sizes[j] - 24).sum();
                    assert_eq!(received as usize, want);
                }
                Outcome::Complete(scan) => {
                    assert_eq!(n, 4, "{order:?}");
                    out = Some(scan);
                }
                other => panic!("{order:?}: {other:?}"),
            }
        }
        let scan = out.expect("complete after the fifth datagram");
        assert_eq!(scan.datagrams, 5);
        assert_eq!(scan.identification, 0x0102_0304);
        assert_eq!(&scan.bytes[..], &b[..], "{order:?}");
        assert_eq!(r.in_flight(), 0);
    }
}

#[test]
fn kookoo_layout_without_local_io_is_6748_bytes_and_five_datagrams() {
    // kookoo: total 6748, last chunk 1004 bytes — the same telegram without the local I/O block.
    let mut b = nanoscan3_instance();
    b.truncate(6748);
    put_u16(&mut b, 52, 0);
    put_u16(&mut b, 54, 0);
    let inst = Instance::parse(&b).unwrap();
    assert!(inst.local_io().is_none());
    assert_eq!(inst.measurement().unwrap().len(), 1651);
    let ds = datagrams(&b, 1);
    assert_eq!(ds.len(), 5);
    assert_eq!(ds[4].len() - 24, 1004);
}

#[test]
fn identification_counts_up_by_one_per_telegram() {
    // amrslam saw exactly +1 per telegram; consecutive telegrams are separate scans even when
    // their fragments interleave.
    let b = nanoscan3_instance();
    let a = datagrams(&b, 100);
    let c = datagrams(&b, 101);
    let mut r: Reassembler<()> = Reassembler::new(Limits::default());
    let mut done = Vec::new();
    for k in 0..5 {
        for d in [&a[k], &c[k]] {
            if let Outcome::Complete(s) = r.push((), d, Duration::ZERO) {
                done.push(s.identification);
            }
        }
    }
    assert_eq!(done, vec![100, 101]);
}

#[test]
fn all_blocks_telegram_decodes_intrusion_and_application_as_the_drivers_read_them() {
    // The nanoScan3 telegram with the intrusion block (base & Rust port: 24 records of u32 byte
    // count + per-beam flags, LSB first; 4 + 207 bytes each for 1651 beams) and a 264-byte
    // application block (base's field offsets) added after the measurement, with gaps.
    let mut b = nanoscan3_instance();
    b.truncate(6744); // drop local I/O and the end padding; re-add below
    let intrusion_at = b.len();
    for path in 0..24u32 {
        let mut flags = [0u8; 207];
        match path {
            0 => flags[0] = 0x01,      // beam 0
            5 => flags[1] = 0xFF,      // beams 8..=15
            19 => flags[206] = 1 << 2, // beam 8 × 206 + 2 = 1650
            _ => {}
        }
        b.extend_from_slice(&207u32.to_le_bytes());
        b.extend_from_slice(&flags);
    }
    assert_eq!(b.len() - intrusion_at, 24 * 211);
    b.extend_from_slice(&[0xEE; 4]);
    let app_at = b.len();
    let mut app = vec![0u8; 264];
    app[0..4].copy_from_slice(&0x0000_0005u32.to_le_bytes()); // unsafe input sources
    app[4..8].copy_from_slice(&0x0000_0007u32.to_le_bytes()); // their flags
    for k in 0..20u16 {
        app[12 + 2 * k as usize..14 + 2 * k as usize].copy_from_slice(&(k + 1).to_le_bytes());
        app[152 + 2 * k as usize..154 + 2 * k as usize].copy_from_slice(&(100 + k).to_le_bytes());
    }
    app[52..56].copy_from_slice(&0x000F_FFFFu32.to_le_bytes()); // 20 case flags
    app[140..144].copy_from_slice(&0x0000_0003u32.to_le_bytes()); // eval out: paths 1, 2
    app[144..148].copy_from_slice(&0x0000_0001u32.to_le_bytes());
    app[148..152].copy_from_slice(&0x0000_0003u32.to_le_bytes());
    b.extend_from_slice(&app);
    b.extend_from_slice(&[0xEE; 4]);
    let lio_at = b.len();
    b.extend_from_slice(&[0x5A; 64]);
    b.extend_from_slice(&[0xEE; 4]);
    for (slot, off, size) in [
        (3usize, intrusion_at, 24 * 211),
        (4, app_at, 264),
        (5, lio_at, 64),
    ] {
        put_u16(&mut b, 32 + 4 * slot, off as u16);
        put_u16(&mut b, 34 + 4 * slot, size as u16);
    }
    assert_eq!(b.len(), 12_148);

    let inst = Instance::parse(&b).unwrap();
    assert_eq!(inst.measurement().unwrap().len(), 1651);
    let paths: Vec<_> = inst
        .intrusion()
        .unwrap()
        .paths()
        .map(Result::unwrap)
        .collect();
    assert_eq!(paths.len(), 24);
    assert!(paths.iter().all(|p| p.flags.len() == 207));
    let set: Vec<(usize, usize)> = paths
        .iter()
        .flat_map(|p| (0..1651).filter(|&i| p.beam(i)).map(move |i| (p.index, i)))
        .collect();
    let mut want = vec![(0, 0)];
    want.extend((8..16).map(|i| (5, i)));
    want.push((19, 1650));
    assert_eq!(set, want);

    let a = inst.application().unwrap();
    assert_eq!(a.as_bytes().len(), 264);
    assert_eq!(a.unsafe_input_sources(), Some(5));
    assert_eq!(a.unsafe_input_flags(), Some(7));
    let cases: Vec<u16> = (1..=20).collect();
    assert_eq!(a.input_monitoring_cases().unwrap().to_vec(), cases);
    assert_eq!(a.input_monitoring_case_flags(), Some(0x000F_FFFF));
    assert_eq!(a.eval_out(), Some(3));
    assert_eq!(a.eval_out_is_safe(), Some(1));
    assert_eq!(a.eval_out_valid(), Some(3));
    let out_cases: Vec<u16> = (100..120).collect();
    assert_eq!(a.output_monitoring_cases().unwrap().to_vec(), out_cases);
    assert_eq!(inst.local_io().unwrap().as_bytes(), &[0x5A; 64][..]);
}

// ---------------------------------------------------------------------------------------------
// Properties the other test files do not cover.

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// Any byte stream, cut anywhere, never panics the splitter, and whatever it reports as a
    /// frame is within the buffer and at least a header long.
    #[test]
    fn frame_splitter_never_panics_on_arbitrary_streams(
        bytes in prop::collection::vec(any::<u8>(), 0..96),
        stx_prefix in any::<bool>(),
        max in 0usize..200,
    ) {
        let mut buf = if stx_prefix { vec![2u8; 4] } else { Vec::new() };
        buf.extend_from_slice(&bytes);
        for cut in 0..=buf.len() {
            if let Ok(Some(n)) = frame_len(&buf[..cut], max) {
                prop_assert!(n <= cut && n >= 18 && n <= max);
                // A cut frame always decodes or fails with an error, never panics.
                let _ = ReplyFrame::decode(&buf[..n]);
                let _ = RequestFrame::decode(&buf[..n]);
            }
        }
    }

    /// A device's string variable (u16 LE length + Latin-1 bytes, any bytes at all) decodes to
    /// exactly those characters, whatever follows it; cutting its data anywhere names the bytes
    /// needed and found.
    #[test]
    fn device_string_replies_decode_exactly_and_cut_ones_fail_exactly(
        chars in prop::collection::vec(any::<u8>(), 0..60),
        trailer in prop::collection::vec(any::<u8>(), 0..6),
        index in prop::sample::select(vec![3u16, 4, 13, 14, 17, 18]),
        cut_frac in 0.0f64..1.0,
    ) {
        let mut data = (chars.len() as u16).to_le_bytes().to_vec();
        data.extend_from_slice(&chars);
        let whole = data.len();
        data.extend_from_slice(&trailer);
        let mut payload = index.to_le_bytes().to_vec();
        payload.extend_from_slice(&data);
        let f = reply(0x0102_0304, 2, b"RA", &payload);
        let v = ReplyFrame::decode(&f).unwrap().variable(VariableIndex(index)).unwrap();
        let want: String = chars.iter().map(|&c| char::from(c)).collect();
        prop_assert_eq!(v.as_str(), Some(want.as_str()));

        let cut = (whole as f64 * cut_frac) as usize;
        let mut payload = index.to_le_bytes().to_vec();
        payload.extend_from_slice(&data[..cut]);
        let f = reply(0x0102_0304, 2, b"RA", &payload);
        let err = ReplyFrame::decode(&f).unwrap().variable(VariableIndex(index)).unwrap_err();
        let needed = if cut < 2 { 2 } else { whole };
        prop_assert_eq!(
            err,
            ReplyError::Variable(sick_proto::cola2::variables::VariableError::Truncated {
                index: VariableIndex(index),
                needed,
                found: cut,
            })
        );
    }

    /// A device reply with any payload, cut at any byte, is a typed truncation error.
    #[test]
    fn any_reply_cut_anywhere_fails_with_both_lengths(
        cmd in prop::sample::select(vec![*b"OA", *b"CA", *b"RA", *b"AI", *b"FA"]),
        payload in prop::collection::vec(any::<u8>(), 2..40),
        sid in any::<u32>(), rid in any::<u16>(), cut_frac in 0.0f64..1.0,
    ) {
        let full = reply(sid, rid, &cmd, &payload);
        let cut = (full.len() as f64 * cut_frac) as usize;
        prop_assert!(cut < full.len());
        let want = if cut < 18 {
            FrameError::Truncated { needed: 18, found: cut }
        } else {
            FrameError::LengthMismatch { declared: full.len() as u64, found: cut }
        };
        prop_assert_eq!(ReplyFrame::decode(&full[..cut]), Err(ReplyError::Frame(want)));
        prop_assert_eq!(frame_len(&full[..cut], DEFAULT_MAX_FRAME_LEN), Ok(None));
        let ok = ReplyFrame::decode(&full).unwrap();
        prop_assert_eq!((ok.session_id, ok.request_id), (sid, rid));
        let decoded_cmd = ok.reply.command().0;
        prop_assert_eq!(decoded_cmd, cmd);
        if cmd == *b"FA" {
            prop_assert_eq!(ok.reply, Reply::Error(ErrorCode(u16::from_be_bytes([payload[0], payload[1]]))));
        }
    }
}
