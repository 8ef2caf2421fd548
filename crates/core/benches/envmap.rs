//! Environment map -> light vector for a 2048x1024 RGB map and the default
//! 356-light rig: building the cell table, and converting with it (one core).
//!
//! `cargo bench -p travatar-core --bench envmap`

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use std::path::Path;
use travatar_core::envmap::{CellMode, CellTable, EnvMap};
use travatar_core::rig::Rig;

fn bench(c: &mut Criterion) {
    let rig = Rig::load(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/rigs/lightstage-356.json"),
    )
    .unwrap();
    let dirs = rig.light_directions();
    let (w, h) = (2048, 1024);
    let rgb = (0..w * h)
        .flat_map(|p| {
            let (i, j) = ((p % w) as f32, (p / w) as f32);
            [
                1.0 + (i * 0.01).sin(),
                0.5 + j / h as f32,
                (i * j * 1e-5).cos().abs(),
            ]
        })
        .collect();
    let (map, _) = EnvMap::from_rgb(w, h, rgb, "bench").unwrap();
    let mut g = c.benchmark_group("envmap 2048x1024, 356 lights");
    g.sample_size(10);
    g.bench_function("table build (sphere, rayon)", |b| {
        b.iter(|| CellTable::build(black_box(&dirs), w, h, CellMode::Sphere, 0.0).unwrap())
    });
    g.bench_function("table build (equirect)", |b| {
        b.iter(|| CellTable::build(black_box(&dirs), w, h, CellMode::Equirect, 0.0).unwrap())
    });
    let table = CellTable::build(&dirs, w, h, CellMode::Sphere, 0.0).unwrap();
    g.sample_size(50);
    g.bench_function("conversion (one core)", |b| {
        b.iter(|| table.convert(black_box(&map), 0.0).unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
