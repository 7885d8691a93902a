//! The API methods, one file each. A [`Command`] is parsed from a request's method and params
//! (which are checked here, with `deny_unknown_fields`), then executed against the shared state.
//! `subscribe` and `unsubscribe` change the connection, so the connection applies them itself.

use serde::de::DeserializeOwned;
use serde_json::Value;

use crate::rpc::{RpcError, code};
use crate::state::Shared;

pub mod markers;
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
];

/// A parsed request.
#[derive(Debug)]
pub enum Command {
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
}

impl Command {
    /// Parses `method` and its `params` (absent means `{}`).
    pub fn parse(method: &str, params: Option<Value>) -> Result<Command, RpcError> {
        Ok(match method {
            "status" => Command::Status(params_of(method, params)?),
            "stations" => Command::Stations(params_of(method, params)?),
            "markers" => Command::Markers(params_of(method, params)?),
            "scan" => Command::Scan(params_of(method, params)?),
            "verify" => Command::Verify(params_of(method, params)?),
            "reset" => Command::Reset(params_of(method, params)?),
            "teach" => Command::Teach(params_of(method, params)?),
            "subscribe" => Command::Subscribe(params_of(method, params)?),
            "unsubscribe" => Command::Unsubscribe(params_of(method, params)?),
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
        matches!(self, Command::Verify(_) | Command::Teach(_))
    }

    /// Runs a command that does not touch the connection (everything but (un)subscribe).
    pub async fn execute(self, shared: &Shared) -> Result<Value, RpcError> {
        match self {
            Command::Status(p) => to_value(status::execute(p, shared)),
            Command::Stations(p) => to_value(stations::execute(p, shared)?),
            Command::Markers(p) => to_value(markers::execute(p, shared)),
            Command::Scan(p) => to_value(scan::execute(p, shared).await?),
            Command::Verify(p) => to_value(verify::execute(p, shared).await?),
            Command::Reset(p) => to_value(reset::execute(p, shared).await?),
            Command::Teach(p) => to_value(teach::execute(p, shared).await?),
            Command::Subscribe(_) | Command::Unsubscribe(_) => Err(RpcError::new(
                code::INTERNAL_ERROR,
                "internal error: subscription handled outside the connection",
            )),
        }
    }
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

fn to_value(r: impl serde::Serialize) -> Result<Value, RpcError> {
    serde_json::to_value(r).map_err(|e| {
        RpcError::new(
            code::INTERNAL_ERROR,
            format!("internal error: result not serializable: {e}"),
        )
    })
}

/// The error for a station name that is not configured, listing those that are.
pub fn unknown_station(shared: &Shared, station: &str) -> RpcError {
    let names = shared.station_names();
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
    .with_data(serde_json::json!({ "stations": names }))
}

/// Milliseconds as an integer, for `age_ms` fields.
pub fn millis(d: std::time::Duration) -> u64 {
    u64::try_from(d.as_millis()).unwrap_or(u64::MAX)
}
