//! `dockctl --addr PATH` talks to a dockd's Unix socket (`[api] socket`): the same commands as
//! over TCP, the control ones with the token; a path nobody listens on is said plainly.

mod common;

use common::{dockctl_in as dockctl, loopback_config};

#[test]
fn status_and_reset_over_the_unix_socket() {
    let dir = std::env::temp_dir().join(format!("dockctl-sock-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let socket = dir.join("api.sock");
    let mut config = loopback_config();
    config.api.socket = Some(socket.clone());
    config.api.token_file = Some(dir.join("token"));
    let rt = tokio::runtime::Runtime::new().unwrap();
    let bound = rt.block_on(dockd::Bound::bind(config)).expect("bind");
    let stop = dockd::CancellationToken::new();
    let task = rt.spawn(bound.run(stop.clone()));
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
