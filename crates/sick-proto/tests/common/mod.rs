//! Instances shared by the integration tests.

#![allow(dead_code)] // Each test binary uses a different subset of these helpers.

use sick_proto::encode::{Layout, OwnedInstance};
use sick_proto::{BeamRecord, BeamStatus, DataHeader, DerivedValues, GeneralSystemState};

/// A nanoScan3-like instance with `beams` beams and deterministic beam values.
pub fn instance(beams: u16, scan: u32, layout: Layout, local_io: bool) -> OwnedInstance {
    let resolution = (275.0 / f64::from(beams.max(2) - 1) * 4_194_304.0).round() as i32;
    OwnedInstance {
        header: DataHeader {
            version_indicator: b'R',
            version_major: 1,
            version_minor: 2,
            version_release: 3,
            serial_number: 0x1122_3344,
            system_plug_serial: 0x5566_7788,
            channel: 0,
            sequence: scan,
            scan_number: scan,
            date_days: 19_000,
            time_ms: 36_000_000 + scan * 30,
            blocks: Default::default(),
        },
        system_state: Some(GeneralSystemState {
            state_flags: 0x01,
            monitoring_cases: [1, 0, 0, 0],
            ..Default::default()
        }),
        derived: Some(DerivedValues {
            multiplication_factor: 1,
            num_beams: beams,
            scan_time_ms: 30,
            start_angle: -199_229_440,
            angular_resolution: resolution,
            interbeam_period_us: 14,
        }),
        beams: Some(
            (0..beams)
                .map(|i| BeamRecord {
                    distance: 500 + (u32::from(i).wrapping_mul(37) % 20_000) as u16,
                    reflectivity: (i % 251) as u8,
                    status: if i % 7 == 0 {
                        BeamStatus::VALID | BeamStatus::REFLECTOR
                    } else {
                        BeamStatus::VALID
                    },
                })
                .collect(),
        ),
        intrusion: None,
        application: None,
        local_io: local_io.then(|| (0..64u8).collect()),
        layout,
    }
}
