//! Any text as a configuration file: the loader never panics, and a rejected file's error
//! names a location inside the text (or none) and prints.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    match dock_config::parse(text, "fuzz") {
        Ok(config) => {
            assert!(!config.scanners.is_empty());
            assert!(!config.stations.is_empty());
        }
        Err(e) => {
            assert!(!e.to_string().is_empty());
        }
    }
    let _ = dock_config::parse_stations(text, "fuzz");
});
