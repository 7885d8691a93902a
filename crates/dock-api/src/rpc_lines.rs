//! The lines the daemon writes: success and error responses and notifications, each one JSON
//! object and a newline, as shared [`Bytes`] (one serialization, however many subscribers).
//! The envelope's types are the contract's ([`dock_contract::rpc`]).

use bytes::{BufMut, Bytes, BytesMut};
use dock_contract::rpc::{Id, RpcError};
use serde::Serialize;

/// A success response line, newline included.
pub fn response(id: &Id, result: &impl Serialize) -> Bytes {
    #[derive(Serialize)]
    struct Ok<'a, T> {
        jsonrpc: &'static str,
        result: &'a T,
        id: &'a Id,
    }
    line(&Ok {
        jsonrpc: "2.0",
        result,
        id,
    })
}

/// An error response line, newline included.
pub fn error_response(id: &Id, error: &RpcError) -> Bytes {
    #[derive(Serialize)]
    struct Err<'a> {
        jsonrpc: &'static str,
        error: &'a RpcError,
        id: &'a Id,
    }
    line(&Err {
        jsonrpc: "2.0",
        error,
        id,
    })
}

/// A notification line (`method` with `params`, no id), newline included.
pub fn notification(method: &str, params: &impl Serialize) -> Bytes {
    notification_sized(method, params, 256)
}

/// [`notification`] into a buffer of `capacity` bytes at first: a sender that knows about how
/// long its notifications are (the last one's length) allocates once per line, not once per
/// doubling.
pub fn notification_sized(method: &str, params: &impl Serialize, capacity: usize) -> Bytes {
    #[derive(Serialize)]
    struct Note<'a, T> {
        jsonrpc: &'static str,
        method: &'a str,
        params: &'a T,
    }
    line_sized(
        &Note {
            jsonrpc: "2.0",
            method,
            params,
        },
        capacity,
    )
}

fn line(value: &impl Serialize) -> Bytes {
    line_sized(value, 256)
}

fn line_sized(value: &impl Serialize, capacity: usize) -> Bytes {
    let mut buf = BytesMut::with_capacity(capacity).writer();
    // Our DTOs have string keys and no maps with non-string keys, so this cannot fail; if it
    // ever does the client still gets a well-formed error line.
    if serde_json::to_writer(&mut buf, value).is_err() {
        return Bytes::from_static(
            b"{\"jsonrpc\":\"2.0\",\"error\":{\"code\":-32603,\"message\":\"internal error: response not serializable\"},\"id\":null}\n",
        );
    }
    let mut buf = buf.into_inner();
    buf.put_u8(b'\n');
    buf.freeze()
}

#[cfg(test)]
mod tests {
    use super::*;
    use dock_contract::rpc::code;
    use serde_json::Value;

    #[test]
    fn responses_end_in_one_newline() {
        let r = response(&Value::from(1), &serde_json::json!({"a": 1}));
        assert_eq!(
            &r[..],
            b"{\"jsonrpc\":\"2.0\",\"result\":{\"a\":1},\"id\":1}\n"
        );
        let e = error_response(&Value::Null, &RpcError::new(code::PARSE_ERROR, "x"));
        assert!(e.ends_with(b"}\n"));
    }
}
