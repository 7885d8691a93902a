//! Configurations made safe for tests and benches: every `listen` address on 127.0.0.1 with a
//! port the OS chooses, so that nothing is sent off the machine and parallel runs never collide.

/// `text` (a dockd TOML configuration) with every `listen = …` line replaced by
/// `listen = "127.0.0.1:0"`.
pub fn loopback(text: &str) -> String {
    text.lines()
        .map(|l| {
            if l.trim_start().starts_with("listen") {
                "listen = \"127.0.0.1:0\""
            } else {
                l
            }
        })
        .collect::<Vec<_>>()
        .join("\n")
}
