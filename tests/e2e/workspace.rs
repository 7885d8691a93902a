//! Guards that the top-level test folder really runs under `cargo test --workspace`.

#[test]
fn top_level_tests_run_and_see_the_fixtures_folder() {
    let root = dockd_tests::workspace_root();
    assert!(root.join("fixtures").join("README.md").is_file());
    assert!(root.join("config").join("dockd.toml").is_file());
}
