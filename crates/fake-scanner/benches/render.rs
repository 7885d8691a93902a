//! How long one scan takes to render (ray casting, sensor model, encoding, fragmentation):
//! `serve` must stay well inside the 30 ms scan cycle.

use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use fake_scanner::scene::Scene;
use fake_scanner::synth;

fn render(c: &mut Criterion) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/scenes");
    for name in ["both-legs", "clutter-bait", "bias-mixed"] {
        let scene = Scene::load(&dir.join(format!("{name}.toml"))).unwrap();
        let mut frames = synth::render(&scene, 1, usize::MAX);
        c.bench_function(&format!("render one scan ({name})"), |b| {
            b.iter(|| frames.next())
        });
    }
}

criterion_group!(benches, render);
criterion_main!(benches);
