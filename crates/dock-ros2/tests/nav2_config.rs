//! `config/nav2_docking.yaml` cannot be used unedited: no dock has a pose until the user sets
//! it (a placeholder at the map's origin would send the robot to stage there).

use std::path::Path;

#[test]
fn no_dock_of_the_shipped_nav2_file_has_a_pose_until_it_is_set() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/nav2_docking.yaml");
    let text = std::fs::read_to_string(path).unwrap();
    let docks = text
        .lines()
        .find_map(|l| l.trim().strip_prefix("docks:"))
        .expect("a docks: list");
    let names: Vec<&str> = docks
        .trim()
        .trim_matches(['[', ']'])
        .split(',')
        .map(|n| n.trim().trim_matches('"'))
        .collect();
    assert!(!names.is_empty() && !names[0].is_empty(), "{docks}");
    for name in names {
        let start = text
            .find(&format!("\n    {name}:"))
            .unwrap_or_else(|| panic!("dock {name} has a block"));
        let block: Vec<&str> = text[start + 1..]
            .lines()
            .skip(1)
            .take_while(|l| l.starts_with("      ") || l.trim().is_empty())
            .collect();
        assert!(
            !block.iter().any(|l| l.trim_start().starts_with("pose:")),
            "dock {name} ships a pose: {block:?}"
        );
        assert!(
            block.iter().any(|l| l.contains("EDIT BEFORE USE")),
            "dock {name} says its pose must be set: {block:?}"
        );
        assert!(
            block.iter().any(|l| l.trim_start().starts_with("# pose:")),
            "dock {name} shows where the pose goes: {block:?}"
        );
    }
}
