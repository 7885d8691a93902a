//! The API's methods as types: each method's parameters (checked with `deny_unknown_fields`)
//! and its typed result, one module per method. [`Method::parse`] turns a request's method name
//! and params into a [`Method`]; the daemon executes it and answers with a [`Reply`], which is
//! serialized once, when the response line is written. `dockctl` deserializes the same result
//! types. The wire format with examples is in `docs/api.md`.

use serde::Serialize;
use serde::de::DeserializeOwned;
use serde_json::Value;

use crate::picture::ScanPicture;
use crate::rpc::{ErrorData, RpcError, code};

pub mod auth;
pub mod markers;
pub mod odometry;
pub mod reset;
pub mod scan;
pub mod stations;
pub mod status;
pub mod subscribe;
pub mod teach;
pub mod verify;

/// The method names, for the "unknown method" message.
pub const METHODS: &[&str] = &[
    "status",
    "stations",
    "markers",
    "scan",
    "verify",
    "reset",
    "teach",
    "subscribe",
    "unsubscribe",
    "auth",
    "odometry",
];

/// A parsed request: the method and its checked parameters.
#[derive(Debug)]
pub enum Method {
    /// `status`.
    Status(status::Params),
    /// `stations`.
    Stations(stations::Params),
    /// `markers`.
    Markers(markers::Params),
    /// `scan`.
    Scan(scan::Params),
    /// `verify`.
    Verify(verify::Params),
    /// `reset`.
    Reset(reset::Params),
    /// `teach`.
    Teach(teach::Params),
    /// `subscribe`.
    Subscribe(subscribe::Params),
    /// `unsubscribe`.
    Unsubscribe(subscribe::UnsubscribeParams),
    /// `auth`.
    Auth(auth::Params),
    /// `odometry`.
    Odometry(odometry::Params),
}

impl Method {
    /// Parses `method` and its `params` (absent means `{}`).
    pub fn parse(method: &str, params: Option<Value>) -> Result<Method, RpcError> {
        Ok(match method {
            "status" => Method::Status(params_of(method, params)?),
            "stations" => Method::Stations(params_of(method, params)?),
            "markers" => Method::Markers(params_of(method, params)?),
            "scan" => Method::Scan(params_of(method, params)?),
            "verify" => Method::Verify(params_of(method, params)?),
            "reset" => Method::Reset(params_of(method, params)?),
            "teach" => Method::Teach(params_of(method, params)?),
            "subscribe" => Method::Subscribe(params_of(method, params)?),
            "unsubscribe" => Method::Unsubscribe(params_of(method, params)?),
            "auth" => Method::Auth(params_of(method, params)?),
            "odometry" => Method::Odometry(params_of(method, params)?),
            other => {
                return Err(RpcError::new(
                    code::METHOD_NOT_FOUND,
                    format!(
                        "unknown method {other:?}; methods are: {}",
                        METHODS.join(", ")
                    ),
                ));
            }
        })
    }

    /// Whether the method waits for scans (and so runs beside the connection's other work).
    pub fn waits(&self) -> bool {
        matches!(self, Method::Verify(_) | Method::Teach(_))
    }

    /// Whether the method changes what the daemon computes, and so needs a connection that
    /// passed `auth` first. A new control method is one more arm here; the read-only methods
    /// (and `auth` itself) stay open to every client.
    pub fn needs_auth(&self) -> bool {
        match self {
            Method::Reset(_) | Method::Odometry(_) => true,
            Method::Status(_)
            | Method::Stations(_)
            | Method::Markers(_)
            | Method::Scan(_)
            | Method::Verify(_)
            | Method::Teach(_)
            | Method::Subscribe(_)
            | Method::Unsubscribe(_)
            | Method::Auth(_) => false,
        }
    }

    /// The method's name, as the request spelled it.
    pub fn name(&self) -> &'static str {
        match self {
            Method::Status(_) => "status",
            Method::Stations(_) => "stations",
            Method::Markers(_) => "markers",
            Method::Scan(_) => "scan",
            Method::Verify(_) => "verify",
            Method::Reset(_) => "reset",
            Method::Teach(_) => "teach",
            Method::Subscribe(_) => "subscribe",
            Method::Unsubscribe(_) => "unsubscribe",
            Method::Auth(_) => "auth",
            Method::Odometry(_) => "odometry",
        }
    }
}

/// A method's result, typed until the response line is written. Serializes as the result
/// itself (no tag).
#[derive(Clone, Debug, Serialize)]
#[serde(untagged)]
pub enum Reply {
    /// `status`.
    Status(Box<status::Status>),
    /// `stations`.
    Stations(stations::Stations),
    /// `markers`.
    Markers(markers::Markers),
    /// `scan`.
    Scan(Box<ScanPicture>),
    /// `verify`.
    Verify(verify::Verify),
    /// `reset`.
    Reset(reset::Reset),
    /// `teach`.
    Teach(teach::Teach),
    /// `subscribe` and `unsubscribe`.
    Subscribed(subscribe::Subscribed),
    /// `auth`.
    Auth(auth::Auth),
    /// `odometry`.
    Odometry(odometry::Accepted),
}

fn params_of<T: DeserializeOwned>(method: &str, params: Option<Value>) -> Result<T, RpcError> {
    let value = match params {
        None | Some(Value::Null) => Value::Object(Default::default()),
        Some(v @ Value::Object(_)) => v,
        Some(other) => {
            return Err(RpcError::invalid_params(
                method,
                format!("params must be an object of named values, found {other}"),
            ));
        }
    };
    serde_json::from_value(value).map_err(|e| RpcError::invalid_params(method, e))
}

/// The error for a station name that is not configured, listing those that are.
pub fn unknown_station(names: &[String], station: &str) -> RpcError {
    RpcError::new(
        code::UNKNOWN_STATION,
        format!(
            "unknown station {station:?}; configured stations: {}",
            if names.is_empty() {
                "none".to_string()
            } else {
                names.join(", ")
            }
        ),
    )
    .with_data(ErrorData::Stations {
        stations: names.to_vec(),
    })
}

/// Milliseconds as an integer, for `age_ms` fields.
pub fn millis(d: std::time::Duration) -> u64 {
    u64::try_from(d.as_millis()).unwrap_or(u64::MAX)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reset_needs_auth_and_the_read_only_methods_do_not() {
        let reset = Method::parse("reset", Some(serde_json::json!({"station": "AS1"}))).unwrap();
        assert!(reset.needs_auth());
        let odometry = serde_json::json!({"vx": 0.1, "vy": 0.0, "wz": 0.0, "time": 1.0e9});
        let odometry = Method::parse("odometry", Some(odometry)).unwrap();
        assert!(odometry.needs_auth());
        assert_eq!(odometry.name(), "odometry");
        for name in ["status", "stations", "markers", "subscribe", "unsubscribe"] {
            let params = (name == "subscribe").then(|| serde_json::json!({"topics": ["scans"]}));
            let m = Method::parse(name, params).unwrap();
            assert!(!m.needs_auth(), "{name}");
            assert_eq!(m.name(), name);
        }
    }

    #[test]
    fn auth_takes_a_token_and_never_prints_it() {
        let m = Method::parse("auth", Some(serde_json::json!({"token": "s3cret"}))).unwrap();
        assert!(!m.needs_auth());
        assert!(!format!("{m:?}").contains("s3cret"), "{m:?}");
        let e = Method::parse("auth", None).unwrap_err();
        assert_eq!(e.code, code::INVALID_PARAMS);
        assert!(e.message.contains("token"), "{}", e.message);
        assert!(METHODS.contains(&"auth"));
    }
}
