//! Any bytes as a reassembled instance of the front scanner, through the whole pipeline of the
//! shipped configuration (config/dockd.toml): `Pipeline::on_instance` never panics, a line it
//! returns serializes to one JSON line, and feeding the same scan again 30 ms later (filter
//! windows, fusion, hold) keeps both true. Whatever any UDP sender can make complete takes this
//! path in dockd.
#![no_main]

use std::sync::OnceLock;
use std::time::Duration;

use dock_api::Pipeline;
use dock_config::Config;
use libfuzzer_sys::fuzz_target;
use sick_proto::Instance;

fn config() -> &'static Config {
    static CONFIG: OnceLock<Config> = OnceLock::new();
    CONFIG.get_or_init(|| {
        dock_config::parse(include_str!("../../config/dockd.toml"), "config/dockd.toml")
            .expect("the shipped configuration is valid")
    })
}

fuzz_target!(|data: &[u8]| {
    let Ok(inst) = Instance::parse(data) else { return };
    let mut p = Pipeline::new(config()).expect("the shipped configuration makes a pipeline");
    for k in 0..2u32 {
        if let Ok(line) = p.on_instance(0, &inst, Duration::from_millis(30) * (k + 1)) {
            let text = serde_json::to_string(&line).expect("a detect line serializes");
            assert!(!text.contains('\n'), "one line: {text}");
        }
    }
});
