//! Any bytes as a CoLa2 reply (and request): the stream splitter and decoders never panic, typed
//! accessors never panic, and a decoded frame re-encodes to bytes that decode to the same value.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sick_proto::cola2::{DEFAULT_MAX_FRAME_LEN, ReplyFrame, RequestFrame, VariableIndex, frame_len};

fuzz_target!(|data: &[u8]| {
    if let Ok(Some(n)) = frame_len(data, DEFAULT_MAX_FRAME_LEN) {
        assert!(n <= data.len());
    }
    if let Ok(r) = ReplyFrame::decode(data) {
        assert_eq!(ReplyFrame::decode(&r.encode()).as_ref(), Ok(&r));
        for i in [3, 4, 13, 14, 15, 17, 18, 999] {
            let _ = r.clone().variable(VariableIndex(i));
        }
        let _ = r.clone().session_opened();
        let _ = r.method_return(0xB0);
    }
    if let Ok(q) = RequestFrame::decode(data) {
        let again = RequestFrame::decode(&q.request.encode(q.session_id, q.request_id));
        assert_eq!(again.as_ref(), Ok(&q));
    }
});
