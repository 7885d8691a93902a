//! Any bytes as a reassembled instance: parsing and every accessor never panic, and an accepted
//! instance survives an encode → parse round trip with the same values.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sick_proto::Instance;
use sick_proto::encode::{Layout, OwnedInstance};

fuzz_target!(|data: &[u8]| {
    let Ok(inst) = Instance::parse(data) else { return };
    if let Some(m) = inst.measurement() {
        assert_eq!(m.iter().count(), m.len());
        let _ = m.get(m.len());
    }
    if let Some(i) = inst.intrusion() {
        for p in i.paths().flatten() {
            let _ = p.beam(4000);
        }
    }
    if let Some(a) = inst.application() {
        let _ = (a.unsafe_input_sources(), a.input_monitoring_cases(), a.output_monitoring_cases());
    }
    let owned = OwnedInstance::from_instance(&inst, Layout::Contiguous);
    if let Ok(bytes) = owned.try_encode() {
        let again = Instance::parse(&bytes).expect("re-encoded instance parses");
        assert_eq!(again.derived(), inst.derived());
        assert_eq!(again.system_state(), inst.system_state());
        assert_eq!(again.measurement().map(|m| m.len()), inst.measurement().map(|m| m.len()));
    }
});
