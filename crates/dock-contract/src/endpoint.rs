//! Where a client finds the daemon: whether an address names the API's Unix socket, and the
//! token file of the service (what `dockctl` and `dockd-ros2` read to pass `auth`).
//! `dock_config` re-exports these for the daemon's configuration.

/// Whether a client's address of the API (`dockctl --addr`, `dockd-ros2 --dockd`) names the
/// daemon's Unix socket, `api.socket`, rather than HOST:PORT: a path, which starts with `/`
/// or `.`.
pub fn is_socket_path(addr: &str) -> bool {
    addr.starts_with('/') || addr.starts_with('.')
}

/// The token file's name inside the service's runtime directory.
pub const TOKEN_FILE_NAME: &str = "token";
/// The runtime directory when `$RUNTIME_DIRECTORY` is not set: what systemd's
/// `RuntimeDirectory=dockd` makes, so that `dockctl` run from a shell (which has no
/// `$RUNTIME_DIRECTORY`) finds the token of the service.
pub const RUNTIME_DIRECTORY: &str = "/run/dockd";

/// `api.token_file` when the file does not set it: `token` in `runtime_directory` (the
/// value of `$RUNTIME_DIRECTORY`, which systemd sets from `RuntimeDirectory=`; the first
/// entry when it lists several), else in [`RUNTIME_DIRECTORY`]. Pure: the caller reads the
/// environment.
pub fn token_file(runtime_directory: Option<&std::ffi::OsStr>) -> std::path::PathBuf {
    let first = runtime_directory
        .and_then(|v| {
            v.to_str()
                .map(|s| s.split(':').next().unwrap_or("").to_string())
        })
        .filter(|s| !s.is_empty());
    let dir = first.unwrap_or_else(|| RUNTIME_DIRECTORY.to_string());
    std::path::Path::new(&dir).join(TOKEN_FILE_NAME)
}
