//! `dockctl --addr PATH` talks to a dockd's Unix socket (`[api] socket`): the same commands as
//! over TCP, the control ones with the token; a path nobody listens on is said plainly.

mod common;

use std::path::PathBuf;

use common::{dockctl_in as dockctl, loopback_config};

/// A fresh directory of the test's own (`name`), and the both-legs configuration on loopback
/// with its API also on the socket `api.sock` there and its token file there.
fn with_socket(name: &str) -> (PathBuf, PathBuf, dock_config::Config) {
    let dir = std::env::temp_dir().join(format!("dockctl-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let socket = dir.join("api.sock");
    let mut config = loopback_config();
    config.api.socket = Some(socket.clone());
    config.api.token_file = Some(dir.join("token"));
    (dir, socket, config)
}

#[test]
fn status_and_reset_over_the_unix_socket() {
    let (dir, socket, config) = with_socket("sock");
    let rt = tokio::runtime::Runtime::new().unwrap();
    let bound = rt.block_on(dockd::Bound::bind(config)).expect("bind");
    let stop = dockd::CancellationToken::new();
    let task = rt.spawn(bound.run(stop.clone()));
    // A panic before the end cancels the daemon, so the test fails instead of hanging.
    let _stop_on_drop = stop.clone().drop_guard();
    let path = socket.to_str().unwrap();

    let o = dockctl(&["status", "--json", "--addr", path], &dir);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("status JSON");
    assert_eq!(v["stations"], serde_json::json!(["AS1"]), "{v}");

    let o = dockctl(&["reset", "--addr", path, "AS1"], &dir);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        String::from_utf8_lossy(&o.stdout).trim(),
        "AS1: filter reset"
    );

    stop.cancel();
    rt.block_on(task).unwrap();
    let o = dockctl(&["status", "--addr", path], &dir);
    assert_eq!(
        o.status.code(),
        Some(2),
        "not reaching the daemon is exit 2"
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("Unix socket") && err.contains(path) && err.contains("[api] socket"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// Whether this test runs as root (the effective UID in `/proc/self/status`).
fn is_root() -> bool {
    std::fs::read_to_string("/proc/self/status")
        .unwrap()
        .lines()
        .find_map(|l| l.strip_prefix("Uid:"))
        .and_then(|ids| ids.split_whitespace().nth(1).map(|e| e == "0"))
        .unwrap()
}

#[test]
fn a_member_of_socket_group_connects_and_other_users_cannot() {
    // A GID in no group database: only root may give a file to it, and only a process whose
    // groups include it may then connect.
    const GROUP: u32 = 4242;
    const NOBODY: u32 = 65534;
    let (dir, socket, mut config) = with_socket("group");
    config.api.socket_group = Some(dock_config::SocketGroup::Gid(GROUP));
    let rt = tokio::runtime::Runtime::new().unwrap();
    let bound = rt.block_on(dockd::Bound::bind(config));
    if !is_root() {
        // Not root: the daemon cannot give its socket away, and says so before it starts.
        let Err(err) = bound else {
            panic!("only root may give a file to a foreign GID");
        };
        let err = format!("{err:#}");
        assert!(
            err.contains("api.socket_group") && err.contains("4242"),
            "{err}"
        );
        assert!(!socket.exists(), "no socket left behind");
        std::fs::remove_dir_all(&dir).ok();
        return;
    }
    let bound = bound.expect("bind");
    let stop = dockd::CancellationToken::new();
    let task = rt.spawn(bound.run(stop.clone()));
    // A panic before the end cancels the daemon, so the test fails instead of hanging.
    let _stop_on_drop = stop.clone().drop_guard();
    let m = std::fs::metadata(&socket).unwrap();
    assert_eq!(std::os::unix::fs::MetadataExt::gid(&m), GROUP);
    // The client is not root: the directory lets it through (as `RuntimeDirectoryMode=0711`),
    // and it runs a copy of dockctl it may execute.
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o711)).unwrap();
    let exe = dir.join("dockctl");
    std::fs::copy(env!("CARGO_BIN_EXE_dockctl"), &exe).unwrap();
    let path = socket.to_str().unwrap();
    let run_as = |gid: u32| {
        use std::os::unix::process::CommandExt;
        std::process::Command::new(&exe)
            .args(["status", "--json", "--addr", path])
            .uid(NOBODY)
            .gid(gid)
            .output()
            .expect("dockctl runs")
    };
    let o = run_as(GROUP);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("status JSON");
    assert_eq!(v["stations"], serde_json::json!(["AS1"]), "{v}");
    let o = run_as(NOBODY);
    assert_eq!(o.status.code(), Some(2), "not in the group: cannot connect");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("Permission denied") && err.contains(path),
        "{err}"
    );
    assert!(err.contains("socket_group"), "the way in is named: {err}");
    stop.cancel();
    rt.block_on(task).unwrap();
    std::fs::remove_dir_all(&dir).ok();
}
