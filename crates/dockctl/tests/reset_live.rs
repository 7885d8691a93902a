//! `dockctl reset` against a dockd running in this process: it reads the daemon's token from
//! the default path (under `$RUNTIME_DIRECTORY`, as the systemd unit sets it) or from
//! `--token-file`, calls `auth` and then `reset`; a wrong token is the daemon's -32007.

mod common;

use common::{dockctl_in as dockctl, loopback_config};

#[test]
fn reset_authenticates_with_the_default_token_file_and_refuses_a_wrong_one() {
    let dir = std::env::temp_dir().join(format!("dockctl-reset-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut config = loopback_config();
    // Where the daemon under systemd puts it: `token` in its runtime directory.
    config.api.token_file = Some(dir.join("token"));
    let rt = tokio::runtime::Runtime::new().unwrap();
    let bound = rt.block_on(dockd::Bound::bind(config)).expect("bind");
    let api = bound.api_addr().to_string();
    let stop = dockd::CancellationToken::new();
    let task = rt.spawn(bound.run(stop.clone()));
    // A panic before the end cancels the daemon, so the test fails instead of hanging.
    let _stop_on_drop = stop.clone().drop_guard();

    let o = dockctl(&["reset", "--addr", &api, "AS1"], &dir);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        String::from_utf8_lossy(&o.stdout).trim(),
        "AS1: filter reset"
    );

    let wrong = dir.join("wrong");
    std::fs::write(&wrong, "not-the-token\n").unwrap();
    let o = dockctl(
        &[
            "reset",
            "--addr",
            &api,
            "--token-file",
            wrong.to_str().unwrap(),
            "AS1",
        ],
        &dir,
    );
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("-32007") && err.contains("wrong token"),
        "{err}"
    );

    let o = dockctl(&["reset", "--addr", &api, "AS1"], &dir.join("nowhere"));
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("nowhere/token") && err.contains("--token-file"),
        "{err}"
    );

    stop.cancel();
    rt.block_on(task).unwrap();
    std::fs::remove_dir_all(&dir).ok();
}
