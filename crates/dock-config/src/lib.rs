//! The dockd TOML configuration: parse with serde + toml into validated types, errors naming key and line.

#![forbid(unsafe_code)]
