//! The dockd detector: scan → points → segments → coded faces → markers → station pose →
//! docking pose → correction.
//!
//! Pure: nalgebra and arithmetic only. No I/O, no clock, no threads, no serde on its types.

#![forbid(unsafe_code)]

pub mod model;

pub use model::{Beam, FaceModel, MarkerModel, Mount, Pose, Scan, StationModel};
