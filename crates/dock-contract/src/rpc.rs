//! JSON-RPC 2.0 envelope: one JSON object per line, the request envelope, responses, errors.
//! (The line framing on the socket is the daemon's.)
//!
//! The wire format is documented with examples in `docs/api.md`. Requests are parsed in two
//! steps: the line must be JSON (else -32700), then a request object (else -32600); the method's
//! own parameters are checked by its command (-32601, -32602).

use serde::{Deserialize, Serialize};
use serde_json::Value;

/// JSON-RPC error codes the daemon answers with.
pub mod code {
    /// The line is not valid JSON.
    pub const PARSE_ERROR: i64 = -32700;
    /// The JSON is not a valid request object (or the line is too long).
    pub const INVALID_REQUEST: i64 = -32600;
    /// No such method.
    pub const METHOD_NOT_FOUND: i64 = -32601;
    /// The method exists but its parameters are wrong.
    pub const INVALID_PARAMS: i64 = -32602;
    /// A bug in the daemon; the message says what failed.
    pub const INTERNAL_ERROR: i64 = -32603;
    /// The named station is not configured.
    pub const UNKNOWN_STATION: i64 = -32000;
    /// A measurement (`verify`, `teach`) did not get enough detections in time.
    pub const TIMEOUT: i64 = -32001;
    /// The daemon serves its maximum number of clients.
    pub const TOO_MANY_CLIENTS: i64 = -32002;
    /// This client has its maximum number of requests in flight.
    pub const TOO_MANY_REQUESTS: i64 = -32003;
    /// The daemon is shutting down.
    pub const SHUTTING_DOWN: i64 = -32004;
    /// `scan`: the scanner has no scan through the pipeline yet.
    pub const NO_SCAN: i64 = -32005;
    /// A control method (`reset`, ...) on a connection that has not passed `auth`.
    pub const AUTH_REQUIRED: i64 = -32006;
    /// `auth` with a token that is not the daemon's.
    pub const AUTH_FAILED: i64 = -32007;
    /// `odometry`: the sample was refused (not finite, too fast, stale, ahead, out of order);
    /// `data` names the field, its value and the limit.
    pub const ODOMETRY_REJECTED: i64 = -32008;
    /// `verify` saw the vehicle move (a twist beyond `method::verify::STILL_M_S` /
    /// `STILL_RAD_S`); `data` has the twist and its source.
    pub const VEHICLE_MOVING: i64 = -32010;
    /// `odometry` from a connection while another one owns the odometry (it sent a sample
    /// less than a second ago and is still connected).
    pub const ODOMETRY_OWNED: i64 = -32011;
}

/// An error as sent to the client: a code from [`code`] and a message a person can act on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RpcError {
    /// One of the [`code`] constants.
    pub code: i64,
    /// What was wrong and what to do about it.
    pub message: String,
    /// Facts that help a program act on the error (e.g. the configured station names).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub data: Option<ErrorData>,
}

/// The `data` of an error: the facts a program needs to act on it, one shape per kind.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum ErrorData {
    /// The configured stations (an unknown station).
    Stations {
        /// Their names.
        stations: Vec<String>,
    },
    /// The configured scanners (an unknown or missing scanner name).
    Scanners {
        /// Their names.
        scanners: Vec<String>,
    },
    /// How many detections came before a measurement timed out.
    Count {
        /// Detections collected.
        count: usize,
    },
    /// The scanner an error is about.
    Scanner {
        /// Its name.
        scanner: String,
    },
    /// Why an `odometry` sample was refused: the field, its value and the limit it broke
    /// (boxed: the other variants are small).
    Odometry(Box<crate::method::odometry::RefusedSample>),
    /// The vehicle's motion (`verify` while moving).
    Motion {
        /// Where the twist came from.
        motion: crate::json::MotionSource,
        /// The twist (base_link, m/s and rad/s).
        twist: crate::json::TwistJson,
    },
    /// Anything else (from a newer daemon): kept as it came.
    Other(Value),
}

impl std::fmt::Display for RpcError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} (code {})", self.message, self.code)
    }
}

impl std::error::Error for RpcError {}

impl RpcError {
    /// An error without data.
    pub fn new(code: i64, message: impl Into<String>) -> Self {
        RpcError {
            code,
            message: message.into(),
            data: None,
        }
    }

    /// Adds machine-readable facts.
    pub fn with_data(mut self, data: ErrorData) -> Self {
        self.data = Some(data);
        self
    }

    /// Wrong parameters for `method`.
    pub fn invalid_params(method: &str, detail: impl std::fmt::Display) -> Self {
        RpcError::new(
            code::INVALID_PARAMS,
            format!("invalid params for `{method}`: {detail} (see docs/api.md)"),
        )
    }
}

/// A request as a client writes it: the envelope around a method's `params` (left out when
/// `None`), with the client's `id`. Every client of the API (`dockctl`, `dockd-ros2`, the
/// end-to-end tests) writes its requests through [`request_line`].
#[derive(Debug, Serialize)]
pub struct OutgoingRequest<'a, P> {
    /// Always "2.0".
    pub jsonrpc: &'static str,
    /// The method name.
    pub method: &'a str,
    /// By-name parameters, or none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub params: Option<&'a P>,
    /// The request id, echoed in the response.
    pub id: u64,
}

/// One request line, newline included: `{"jsonrpc":"2.0","method":…,"params":…,"id":…}`.
/// Fails only if `params` cannot be serialized (a map with non-string keys).
pub fn request_line<P: Serialize>(
    id: u64,
    method: &str,
    params: Option<&P>,
) -> Result<Vec<u8>, serde_json::Error> {
    let mut line = serde_json::to_vec(&OutgoingRequest {
        jsonrpc: "2.0",
        method,
        params,
        id,
    })?;
    line.push(b'\n');
    Ok(line)
}

/// A request id: a number, a string or null, echoed in the response.
pub type Id = Value;

/// The request envelope. Unknown members are an invalid request.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Request {
    /// Must be exactly "2.0".
    pub jsonrpc: String,
    /// The method name.
    pub method: String,
    /// By-name parameters (an object) or absent.
    #[serde(default)]
    pub params: Option<Value>,
    /// Absent for a notification (which gets no response).
    #[serde(default, deserialize_with = "some_value")]
    pub id: Option<Id>,
}

/// Keeps `"id": null` apart from a missing id (a notification).
fn some_value<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<Value>, D::Error> {
    Value::deserialize(d).map(Some)
}

/// A well-formed request, quoted by the error for a line that is not an object.
const EXAMPLE_REQUEST: &str = r#"{"jsonrpc":"2.0","method":"status","id":1}"#;

/// Parses one request line. On failure returns the error and the id to answer with (null when
/// the id itself could not be read).
pub fn parse_request(line: &str) -> Result<Request, (RpcError, Id)> {
    let value: Value = serde_json::from_str(line).map_err(|e| {
        (
            RpcError::new(
                code::PARSE_ERROR,
                format!("not valid JSON: {e}; send one JSON-RPC 2.0 object per line"),
            ),
            Value::Null,
        )
    })?;
    if let Some(member) = duplicate_member(line) {
        let id = match value.get("id") {
            Some(id @ (Value::Number(_) | Value::String(_))) => id.clone(),
            _ => Value::Null,
        };
        return Err((
            RpcError::new(
                code::INVALID_REQUEST,
                format!(
                    "duplicate member \"{member}\": each member may appear once in a request \
                     (which one would count is not defined)"
                ),
            ),
            id,
        ));
    }
    let id = match &value {
        Value::Object(map) => match map.get("id") {
            Some(id @ (Value::Number(_) | Value::String(_))) => id.clone(),
            _ => Value::Null,
        },
        Value::Array(_) => {
            return Err((
                RpcError::new(
                    code::INVALID_REQUEST,
                    "batch requests are not supported; send one request object per line",
                ),
                Value::Null,
            ));
        }
        _ => {
            return Err((
                RpcError::new(
                    code::INVALID_REQUEST,
                    format!("a request must be a JSON object like {EXAMPLE_REQUEST}"),
                ),
                Value::Null,
            ));
        }
    };
    let request: Request = serde_json::from_value(value).map_err(|e| {
        (
            RpcError::new(
                code::INVALID_REQUEST,
                format!("not a JSON-RPC 2.0 request: {e}"),
            ),
            id.clone(),
        )
    })?;
    if request.jsonrpc != "2.0" {
        return Err((
            RpcError::new(
                code::INVALID_REQUEST,
                format!("\"jsonrpc\" must be \"2.0\", found {:?}", request.jsonrpc),
            ),
            id,
        ));
    }
    if let Some(bad) = request
        .id
        .as_ref()
        .filter(|v| !matches!(v, Value::Null | Value::Number(_) | Value::String(_)))
    {
        return Err((
            RpcError::new(
                code::INVALID_REQUEST,
                format!("\"id\" must be a number, a string or null, found {bad}"),
            ),
            Value::Null,
        ));
    }
    Ok(request)
}

/// The dotted path (`params.vx`, `params.topics[1].x`) of the first member name that appears
/// twice in one object of `line`, at any depth; `None` when every object's names are unique.
/// serde_json keeps the last of two equal names, so `{"method":"status","method":"reset"}`
/// would run `reset` while a reader (a log, a proxy) sees `status`: a request with a
/// duplicate is refused instead. `line` is already known to be JSON.
pub fn duplicate_member(line: &str) -> Option<String> {
    use serde::de::DeserializeSeed;
    let found = std::cell::RefCell::new(None);
    let mut de = serde_json::Deserializer::from_str(line);
    let _ = Unique {
        path: "",
        found: &found,
    }
    .deserialize(&mut de);
    found.into_inner()
}

/// Walks a JSON value, noting the first repeated member name in `found`.
struct Unique<'a> {
    path: &'a str,
    found: &'a std::cell::RefCell<Option<String>>,
}

impl<'de> serde::de::DeserializeSeed<'de> for Unique<'_> {
    type Value = ();
    fn deserialize<D: serde::Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        d.deserialize_any(self)
    }
}

impl<'de> serde::de::Visitor<'de> for Unique<'_> {
    type Value = ();
    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("a JSON value")
    }
    fn visit_bool<E>(self, _: bool) -> Result<(), E> {
        Ok(())
    }
    fn visit_i64<E>(self, _: i64) -> Result<(), E> {
        Ok(())
    }
    fn visit_u64<E>(self, _: u64) -> Result<(), E> {
        Ok(())
    }
    fn visit_f64<E>(self, _: f64) -> Result<(), E> {
        Ok(())
    }
    fn visit_str<E>(self, _: &str) -> Result<(), E> {
        Ok(())
    }
    fn visit_unit<E>(self) -> Result<(), E> {
        Ok(())
    }
    fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
        let mut i = 0usize;
        loop {
            let path = format!("{}[{i}]", self.path);
            let next = Unique {
                path: &path,
                found: self.found,
            };
            if seq.next_element_seed(next)?.is_none() {
                return Ok(());
            }
            i += 1;
        }
    }
    fn visit_map<A: serde::de::MapAccess<'de>>(self, mut map: A) -> Result<(), A::Error> {
        let mut seen = std::collections::HashSet::new();
        while let Some(name) = map.next_key::<String>()? {
            let path = if self.path.is_empty() {
                name.clone()
            } else {
                format!("{}.{name}", self.path)
            };
            if !seen.insert(name) {
                *self.found.borrow_mut() = Some(path);
                return Err(serde::de::Error::custom("duplicate member"));
            }
            map.next_value_seed(Unique {
                path: &path,
                found: self.found,
            })?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_request_line_is_the_envelope_the_daemon_parses() {
        let line = request_line(7, "verify", Some(&serde_json::json!({"station": "AS1"}))).unwrap();
        assert_eq!(
            line,
            b"{\"jsonrpc\":\"2.0\",\"method\":\"verify\",\"params\":{\"station\":\"AS1\"},\"id\":7}\n"
        );
        let text = std::str::from_utf8(&line).unwrap();
        let r = parse_request(text.trim_end()).unwrap();
        assert_eq!((r.method.as_str(), r.id), ("verify", Some(Value::from(7))));
        let bare = request_line::<Value>(1, "status", None).unwrap();
        assert_eq!(
            bare,
            b"{\"jsonrpc\":\"2.0\",\"method\":\"status\",\"id\":1}\n"
        );
    }

    #[test]
    fn garbage_is_a_parse_error_with_null_id() {
        let (err, id) = parse_request("{nope").unwrap_err();
        assert_eq!(err.code, code::PARSE_ERROR);
        assert_eq!(id, Value::Null);
    }

    #[test]
    fn unknown_member_is_invalid_request_and_keeps_the_id() {
        let (err, id) =
            parse_request(r#"{"jsonrpc":"2.0","method":"status","id":7,"x":1}"#).unwrap_err();
        assert_eq!(err.code, code::INVALID_REQUEST);
        assert!(err.message.contains("unknown field `x`"), "{}", err.message);
        assert_eq!(id, Value::from(7));
    }

    #[test]
    fn a_duplicate_member_is_invalid_request_naming_it() {
        let (err, id) =
            parse_request(r#"{"jsonrpc":"2.0","method":"status","method":"reset","id":3}"#)
                .unwrap_err();
        assert_eq!(err.code, code::INVALID_REQUEST);
        assert!(
            err.message.contains("duplicate member \"method\""),
            "{}",
            err.message
        );
        assert_eq!(id, Value::from(3));
        let (err, _) = parse_request(
            r#"{"jsonrpc":"2.0","method":"odometry","params":{"vx":0,"vx":1,"vy":0},"id":1}"#,
        )
        .unwrap_err();
        assert!(err.message.contains("\"params.vx\""), "{}", err.message);
        assert_eq!(
            duplicate_member(r#"{"a":[{"b":1},{"b":2,"c":{"d":1,"d":2}}]}"#).as_deref(),
            Some("a[1].c.d")
        );
        // The same name in two objects is no duplicate.
        assert_eq!(
            duplicate_member(r#"{"a":{"x":1},"b":{"x":1},"x":[1,1]}"#),
            None
        );
        parse_request(r#"{"jsonrpc":"2.0","method":"status","params":{},"id":1}"#).unwrap();
    }

    #[test]
    fn wrong_version_and_batch_are_invalid_requests() {
        for line in [
            r#"{"jsonrpc":"1.0","method":"status","id":1}"#,
            r#"[{"jsonrpc":"2.0","method":"status","id":1}]"#,
            r#"42"#,
            r#"{"jsonrpc":"2.0","method":"status","id":[1]}"#,
        ] {
            assert_eq!(
                parse_request(line).unwrap_err().0.code,
                code::INVALID_REQUEST,
                "{line}"
            );
        }
    }

    #[test]
    fn notification_has_no_id_but_null_id_is_kept() {
        let n = parse_request(r#"{"jsonrpc":"2.0","method":"status"}"#).unwrap();
        assert_eq!(n.id, None);
        let r = parse_request(r#"{"jsonrpc":"2.0","method":"status","id":null}"#).unwrap();
        assert_eq!(r.id, Some(Value::Null));
    }
}
