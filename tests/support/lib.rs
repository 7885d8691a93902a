//! Helpers shared by the end-to-end tests in `tests/e2e/`: paths to the built binaries and
//! fixtures. This package exists so that `cargo test --workspace` runs the top-level tests.

use std::path::PathBuf;

/// The workspace root (where `Cargo.toml`, `fixtures/` and `config/` live).
pub fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A file under `fixtures/`.
pub fn fixture(name: &str) -> PathBuf {
    workspace_root().join("fixtures").join(name)
}
