//! Any bytes as one JSON-RPC request line: the envelope parser and the method parser never
//! panic, an error keeps a valid id (number, string or null), and every error serializes.
#![no_main]

use dock_api::method::Method;
use dock_api::rpc::{self, parse_request};
use libfuzzer_sys::fuzz_target;
use serde_json::Value;

fuzz_target!(|data: &[u8]| {
    let Ok(line) = std::str::from_utf8(data) else { return };
    match parse_request(line) {
        Err((err, id)) => {
            assert!(matches!(id, Value::Null | Value::Number(_) | Value::String(_)));
            assert!(rpc::error_response(&id, &err).ends_with(b"\n"));
        }
        Ok(request) => {
            let name = request.method.clone();
            match Method::parse(&request.method, request.params) {
                Ok(m) => {
                    assert_eq!(m.name(), name);
                    let _ = (m.needs_auth(), m.waits());
                }
                Err(err) => {
                    assert!(!err.message.is_empty());
                    let _ = rpc::error_response(&Value::Null, &err);
                }
            }
        }
    }
});
