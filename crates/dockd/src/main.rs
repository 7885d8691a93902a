//! `dockd --config FILE`: the daemon.

fn main() {
    eprintln!("dockd: the daemon is being built (issue 5)");
    std::process::exit(2);
}
