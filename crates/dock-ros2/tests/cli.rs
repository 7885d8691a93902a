//! The `dockd-ros2` command line: the ROS domain comes from `ROS_DOMAIN_ID` unless
//! `--domain-id` says otherwise, as for any ROS 2 node (docs/ros2.md).

use std::process::Command;

fn help(domain: Option<&str>) -> String {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_dockd-ros2"));
    cmd.arg("--help").env_remove("ROS_DOMAIN_ID");
    if let Some(d) = domain {
        cmd.env("ROS_DOMAIN_ID", d);
    }
    let out = cmd.output().expect("dockd-ros2 runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn help_shows_the_domain_from_ros_domain_id() {
    let text = help(Some("7"));
    assert!(text.contains("[env: ROS_DOMAIN_ID=7]"), "{text}");
    let text = help(None);
    assert!(text.contains("[default: 0]"), "{text}");
}

#[test]
fn a_domain_that_is_not_a_number_is_refused_naming_the_variable() {
    let out = Command::new(env!("CARGO_BIN_EXE_dockd-ros2"))
        .env("ROS_DOMAIN_ID", "seven")
        .output()
        .expect("dockd-ros2 runs");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--domain-id") && err.contains("seven"),
        "{err}"
    );
}
