//! The API's methods: the contract's params and results ([`dock_contract::method`],
//! re-exported here), with the checks and measurements that need the detector or the pipeline
//! in `odometry`, `verify` and `teach`.

pub use dock_contract::method::*;

pub mod odometry;
pub mod teach;
pub mod verify;

/// `status`: the contract's DTOs and the blocks made from the pipeline's state.
pub mod status {
    pub use crate::status_build::{ClockStatusExt, TapeStatusJsonExt};
    pub use dock_contract::method::status::*;
}
