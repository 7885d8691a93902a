//! Records: layout facts, encode → parse identity, exact truncation errors, no panics.

mod common;

use proptest::prelude::*;
use sick_proto::datagram::{DatagramError, DatagramHeader, HEADER_LEN, parse_datagram};
use sick_proto::encode::{Layout, OwnedInstance, fragment};
use sick_proto::wire::intrusion::encode_intrusion;
use sick_proto::wire::system_state::CutOffPaths;
use sick_proto::{BeamRecord, BeamStatus, BlockKind, BlockRef, DataHeader, DerivedValues};
use sick_proto::{GeneralSystemState, Instance, InstanceError};

#[test]
fn nanoscan3_layout_matches_a_real_telegram() {
    let bytes = common::instance(1651, 1, Layout::NanoScan3, true).encode();
    assert_eq!(bytes.len(), 6812);
    let inst = Instance::parse(&bytes).unwrap();
    let t = inst.header().blocks;
    assert_eq!(
        t.general_system_state,
        BlockRef {
            offset: 76,
            size: 16
        }
    );
    assert_eq!(
        t.derived_values,
        BlockRef {
            offset: 96,
            size: 24
        }
    );
    assert_eq!(
        t.measurement_data,
        BlockRef {
            offset: 124,
            size: 6608
        }
    );
    assert_eq!(
        t.local_io,
        BlockRef {
            offset: 6744,
            size: 64
        }
    );
    assert_eq!(t.intrusion_data, BlockRef::ABSENT);
    assert_eq!(inst.measurement().unwrap().len(), 1651);
    let frags = fragment(&bytes, 7, 1436);
    let sizes: Vec<usize> = frags.iter().map(Vec::len).collect();
    assert_eq!(sizes, vec![1460, 1460, 1460, 1460, 1092]);

    let without = common::instance(1651, 1, Layout::NanoScan3, false).encode();
    assert_eq!(without.len(), 6748);
    let last = fragment(&without, 7, 1436).pop().unwrap();
    assert_eq!(last.len() - HEADER_LEN, 1004);
}

#[test]
fn bad_marker_error_names_the_bytes_found() {
    let mut d = fragment(&[1, 2, 3], 1, 1436).remove(0);
    d[0..4].copy_from_slice(b"XYZW");
    let err = parse_datagram(&d).unwrap_err();
    assert_eq!(err, DatagramError::BadMarker { found: *b"XYZW" });
    assert!(err.to_string().contains("found 58 59 5A 57"), "{err}");
    let mut d = fragment(&[1, 2, 3], 1, 1436).remove(0);
    d[4..6].copy_from_slice(b"MX");
    assert_eq!(
        parse_datagram(&d).unwrap_err(),
        DatagramError::BadProtocol { found: *b"MX" }
    );
}

#[test]
fn fragment_past_its_total_length_is_malformed() {
    let mut d = fragment(&[0; 10], 1, 1436).remove(0);
    d[16..20].copy_from_slice(&5u32.to_le_bytes());
    assert_eq!(
        parse_datagram(&d).unwrap_err(),
        DatagramError::FragmentOutOfBounds {
            offset: 5,
            payload_len: 10,
            total_length: 10
        }
    );
}

#[test]
fn every_truncation_of_a_datagram_header_fails_exactly() {
    let d = fragment(&[9; 100], 3, 1436).remove(0);
    for n in 0..HEADER_LEN {
        assert_eq!(
            parse_datagram(&d[..n]).unwrap_err(),
            DatagramError::Truncated {
                needed: HEADER_LEN,
                found: n
            }
        );
    }
    assert_eq!(
        parse_datagram(&d[..HEADER_LEN]).unwrap_err(),
        DatagramError::EmptyPayload { identification: 3 }
    );
}

/// Every cut of a contiguous instance before its end names the block that no longer fits.
#[test]
fn every_truncation_of_an_instance_fails_exactly() {
    let bytes = common::instance(40, 1, Layout::Contiguous, true).encode();
    let inst = Instance::parse(&bytes).unwrap();
    let table = inst.header().blocks;
    for n in 0..bytes.len() {
        let err = Instance::parse(&bytes[..n]).unwrap_err();
        if n < 56 {
            assert_eq!(
                err,
                InstanceError::HeaderTruncated {
                    needed: 56,
                    found: n
                }
            );
            continue;
        }
        let first = BlockKind::ALL
            .into_iter()
            .find(|k| table.get(*k).is_present() && table.get(*k).end() > n)
            .unwrap();
        let r = table.get(first);
        assert_eq!(
            err,
            InstanceError::BlockOutOfBounds {
                block: first,
                offset: r.offset,
                size: r.size,
                instance_len: n
            },
            "cut at {n}"
        );
    }
}

#[test]
fn block_errors_carry_facts() {
    let mut o = common::instance(10, 1, Layout::Contiguous, false);
    o.beams = Some(vec![BeamRecord::default(); 10]);
    let mut bytes = o.encode();
    let m = Instance::parse(&bytes)
        .unwrap()
        .header()
        .blocks
        .measurement_data;
    // Announce 11 beams in a block that holds 10.
    bytes[usize::from(m.offset)..usize::from(m.offset) + 4].copy_from_slice(&11u32.to_le_bytes());
    assert_eq!(
        Instance::parse(&bytes).unwrap_err(),
        InstanceError::MeasurementTruncated {
            beams: 11,
            needed: 48,
            size: 44
        }
    );
    // A derived-values block of 8 bytes.
    let mut bytes = o.encode();
    let size_at = 36 + 2;
    bytes[size_at..size_at + 2].copy_from_slice(&8u16.to_le_bytes());
    assert_eq!(
        Instance::parse(&bytes).unwrap_err(),
        InstanceError::BlockTooShort {
            block: BlockKind::DerivedValues,
            size: 8,
            needed: 20
        }
    );
    // A block pointing into the header.
    let mut bytes = o.encode();
    bytes[32..34].copy_from_slice(&10u16.to_le_bytes());
    assert_eq!(
        Instance::parse(&bytes).unwrap_err(),
        InstanceError::BlockInHeader {
            block: BlockKind::GeneralSystemState,
            offset: 10,
            size: 16
        }
    );
}

#[test]
fn blocks_are_found_through_the_table_not_by_position() {
    // Put the measurement block first and derived values last, with a gap.
    let o = common::instance(5, 1, Layout::Contiguous, false);
    let bytes = o.encode();
    let inst = Instance::parse(&bytes).unwrap();
    let t = inst.header().blocks;
    let mut moved = bytes[..56].to_vec();
    moved.resize(100, 0xEE);
    let meas = &bytes[usize::from(t.measurement_data.offset)..t.measurement_data.end()];
    let der = &bytes[usize::from(t.derived_values.offset)..t.derived_values.end()];
    let meas_at = moved.len() as u16;
    moved.extend_from_slice(meas);
    moved.extend_from_slice(&[0xEE; 7]);
    let der_at = moved.len() as u16;
    moved.extend_from_slice(der);
    moved[36..38].copy_from_slice(&der_at.to_le_bytes());
    moved[40..42].copy_from_slice(&meas_at.to_le_bytes());
    moved[32..36].copy_from_slice(&[0; 4]);
    let again = Instance::parse(&moved).unwrap();
    assert_eq!(again.derived(), inst.derived());
    assert!(again.system_state().is_none());
    assert!(
        again
            .measurement()
            .unwrap()
            .iter()
            .eq(inst.measurement().unwrap().iter())
    );
}

#[test]
fn intrusion_records_decode_and_a_short_record_is_reported() {
    let mut o = common::instance(16, 1, Layout::Contiguous, false);
    let mut raw = Vec::new();
    encode_intrusion(&[&[0b0000_0101, 0x80], &[0xFF, 0x00]], &mut raw);
    o.intrusion = Some(raw.clone());
    let bytes = o.encode();
    let inst = Instance::parse(&bytes).unwrap();
    let paths: Vec<_> = inst
        .intrusion()
        .unwrap()
        .paths()
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(paths.len(), 2);
    assert!(paths[0].beam(0) && !paths[0].beam(1) && paths[0].beam(2) && paths[0].beam(15));
    assert!(paths[1].beam(7) && !paths[1].beam(8));
    raw.extend_from_slice(&100u32.to_le_bytes());
    o.intrusion = Some(raw);
    let bytes = o.encode();
    let inst = Instance::parse(&bytes).unwrap();
    let last = inst
        .intrusion()
        .unwrap()
        .paths()
        .last()
        .unwrap()
        .unwrap_err();
    assert_eq!(
        (last.index, last.offset, last.needed, last.block_len),
        (2, 12, 104, 16)
    );
}

fn arb_beams() -> impl Strategy<Value = Vec<BeamRecord>> {
    prop::collection::vec(
        (any::<u16>(), any::<u8>(), any::<u8>()).prop_map(|(distance, reflectivity, s)| {
            BeamRecord {
                distance,
                reflectivity,
                status: BeamStatus(s),
            }
        }),
        0..300,
    )
}

prop_compose! {
    fn arb_header()(v in any::<[u8; 4]>(), serial in any::<u32>(), plug in any::<u32>(), channel in any::<u8>(),
        sequence in any::<u32>(), scan_number in any::<u32>(), date_days in any::<u16>(), time_ms in any::<u32>())
        -> DataHeader {
        DataHeader { version_indicator: v[0], version_major: v[1], version_minor: v[2], version_release: v[3],
            serial_number: serial, system_plug_serial: plug, channel, sequence, scan_number, date_days, time_ms,
            blocks: Default::default() }
    }
}

prop_compose! {
    fn arb_derived()(f in any::<u16>(), n in any::<u16>(), t in any::<u16>(), s in any::<i32>(), r in any::<i32>(),
        p in any::<u32>()) -> DerivedValues {
        DerivedValues { multiplication_factor: f, num_beams: n, scan_time_ms: t, start_angle: s,
            angular_resolution: r, interbeam_period_us: p }
    }
}

prop_compose! {
    fn arb_state()(flags in any::<u8>(), a in 0u32..1 << 24, b in 0u32..1 << 24, c in 0u32..1 << 24,
        cases in any::<[u8; 4]>(), err in any::<u8>()) -> GeneralSystemState {
        GeneralSystemState { state_flags: flags, safe_cut_off_paths: CutOffPaths(a),
            non_safe_cut_off_paths: CutOffPaths(b), reset_required_cut_off_paths: CutOffPaths(c),
            monitoring_cases: cases, error_flags: err }
    }
}

fn arb_raw() -> impl Strategy<Value = Option<Vec<u8>>> {
    prop::option::of(prop::collection::vec(any::<u8>(), 1..200))
}

prop_compose! {
    fn arb_instance()(header in arb_header(), system_state in prop::option::of(arb_state()),
        derived in prop::option::of(arb_derived()), beams in prop::option::of(arb_beams()),
        intrusion in arb_raw(), application in arb_raw(), local_io in arb_raw(), nano in any::<bool>())
        -> OwnedInstance {
        OwnedInstance { header, system_state, derived, beams, intrusion, application, local_io,
            layout: if nano { Layout::NanoScan3 } else { Layout::Contiguous } }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    #[test]
    fn datagram_header_round_trips(major in any::<u8>(), minor in any::<u8>(), id in any::<u32>(),
        payload in prop::collection::vec(any::<u8>(), 1..1500), off in 0u32..100_000, extra in 0u32..100_000) {
        let h = DatagramHeader { major, minor, total_length: off + payload.len() as u32 + extra,
            identification: id, fragment_offset: off };
        let mut d = Vec::new();
        h.encode(&mut d);
        d.extend_from_slice(&payload);
        let (back, p) = parse_datagram(&d).unwrap();
        prop_assert_eq!(back, h);
        prop_assert_eq!(p, &payload[..]);
    }

    #[test]
    fn instance_round_trips(o in arb_instance()) {
        let bytes = o.encode();
        let inst = Instance::parse(&bytes).unwrap();
        let mut h = *inst.header();
        h.blocks = Default::default();
        prop_assert_eq!(h, o.header);
        prop_assert_eq!(inst.system_state(), o.system_state);
        prop_assert_eq!(inst.derived(), o.derived);
        prop_assert_eq!(inst.measurement().map(|m| m.iter().collect::<Vec<_>>()), o.beams.clone());
        prop_assert_eq!(inst.intrusion().map(|b| b.as_bytes().to_vec()), o.intrusion.clone());
        prop_assert_eq!(inst.application().map(|b| b.as_bytes().to_vec()), o.application.clone());
        prop_assert_eq!(inst.local_io().map(|b| b.as_bytes().to_vec()), o.local_io.clone());
        // Re-encoding the parsed instance in the same layout gives the same bytes.
        prop_assert_eq!(OwnedInstance::from_instance(&inst, o.layout).encode(), bytes);
    }

    #[test]
    fn a_layout_gives_the_same_view_again(o in arb_instance(), other in prop::collection::vec(any::<u8>(), 0..400)) {
        let bytes = o.encode();
        let inst = Instance::parse(&bytes).unwrap();
        let layout = inst.layout();
        let again = Instance::with_layout(&bytes, &layout).unwrap();
        prop_assert_eq!(format!("{again:?}"), format!("{inst:?}"));
        // Bytes of another length than the layout's are parsed afresh, as `parse` would.
        if other.len() != bytes.len() {
            prop_assert_eq!(
                Instance::with_layout(&other, &layout).map(|i| format!("{i:?}")),
                Instance::parse(&other).map(|i| format!("{i:?}"))
            );
        }
    }

    #[test]
    fn arbitrary_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..400)) {
        let _ = parse_datagram(&bytes);
        if let Ok(inst) = Instance::parse(&bytes) {
            if let Some(m) = inst.measurement() {
                prop_assert_eq!(m.iter().count(), m.len());
            }
            if let Some(i) = inst.intrusion() {
                for _ in i.paths() {}
            }
            if let Some(a) = inst.application() {
                let _ = (a.eval_out(), a.output_monitoring_cases());
            }
        }
    }

    #[test]
    fn arbitrary_block_tables_never_panic(mut bytes in prop::collection::vec(any::<u8>(), 56..600),
        table in prop::collection::vec(0u16..700, 12)) {
        for (k, v) in table.iter().enumerate() {
            bytes[32 + 2 * k..34 + 2 * k].copy_from_slice(&v.to_le_bytes());
        }
        let _ = Instance::parse(&bytes);
    }
}

/// sick_safetyscanners #58/#107/#115 crashed on empty scan vectors: zero beams is a valid scan.
#[test]
fn empty_measurement_block_is_zero_beams_not_a_crash() {
    let mut o = common::instance(10, 1, Layout::NanoScan3, false);
    o.beams = Some(Vec::new());
    let bytes = o.encode();
    let inst = Instance::parse(&bytes).unwrap();
    let m = inst.measurement().unwrap();
    assert!(m.is_empty() && m.get(0).is_none() && m.iter().next().is_none());
}

/// SICK's driver silently zeroes every block when the sizes do not add up ("Skipping data, sizes
/// do not match"); we reject the instance and name the block that does not fit.
#[test]
fn block_sizes_that_do_not_fit_name_the_block() {
    let bytes = common::instance(1651, 1, Layout::NanoScan3, true).encode();
    let cut = &bytes[..5060];
    assert_eq!(
        Instance::parse(cut).unwrap_err(),
        InstanceError::BlockOutOfBounds {
            block: BlockKind::MeasurementData,
            offset: 124,
            size: 6608,
            instance_len: 5060
        }
    );
}

#[test]
fn beam_index_near_usize_max_is_none_not_an_overflow() {
    let bytes = common::instance(3, 1, Layout::Contiguous, false).encode();
    let m = Instance::parse(&bytes).unwrap().measurement().unwrap();
    assert_eq!(m.get(usize::MAX / 4), None);
    assert_eq!(m.get(usize::MAX), None);
    assert_eq!(m.get(3), None);
    assert!(m.get(2).is_some());
}
