//! Any bytes as one UDP datagram: parsing never panics, and an accepted datagram re-encodes to
//! the same bytes (apart from the reserved header bytes, which we write as zero).
#![no_main]

use libfuzzer_sys::fuzz_target;
use sick_proto::datagram::{HEADER_LEN, parse_datagram};

fuzz_target!(|data: &[u8]| {
    if let Ok((header, payload)) = parse_datagram(data) {
        let mut again = Vec::with_capacity(data.len());
        header.encode(&mut again);
        again.extend_from_slice(payload);
        assert_eq!(&again[..20], &data[..20]);
        assert_eq!(&again[HEADER_LEN..], &data[HEADER_LEN..]);
    }
});
