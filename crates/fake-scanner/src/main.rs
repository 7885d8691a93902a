//! `fake-scanner synth | replay | serve`.

fn main() {
    eprintln!("fake-scanner: being built (issue 4)");
    std::process::exit(2);
}
