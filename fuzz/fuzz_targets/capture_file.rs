//! Any bytes as a capture file (pcap or pcapng): the reader never panics, reading ends (every
//! call either yields a datagram, an error, or the end), and each datagram's payload lies
//! within the input.
#![no_main]

use std::io::Cursor;

use capture::CaptureReader;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(mut r) = CaptureReader::new(Cursor::new(data)) else { return };
    // Each datagram needs at least a record (12 bytes or more) of input, so this many calls end any file.
    for _ in 0..=data.len() / 12 + 1 {
        match r.next_datagram() {
            None => return,
            Some(Ok(d)) => assert!(d.payload.len() <= data.len()),
            Some(Err(_)) => {}
        }
    }
    assert!(r.next_datagram().is_none(), "reading must end within the input's records");
});
