//! Reference marcher throughput: forward, and forward + backward, at 256x256
//! with 4096 and 16384 primitives of 8^3 laid out on the head-sized procedural
//! mesh (`scene::demo_head`: MVP's UV grid, tangent frames), seen from 1 m. Criterion reports rays/s; the samples
//! per render (trilinear lookups, from the marcher's counters) are printed so
//! that samples/s follows from the time.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use std::hint::black_box;
use travatar_core::raymarch::{self, Background};
use travatar_core::scene::{demo_camera, demo_head};

fn bench(c: &mut Criterion) {
    let camera = demo_camera(256, 256);
    let n_pix = 256 * 256;
    for k in [64usize, 128] {
        let n_prim = k * k;
        let scene = demo_head(k, 8, 1).unwrap();
        let (vol, opts, pose) = (scene.volume(), scene.options(), scene.head_pose);
        let img = raymarch::render(&camera, &pose, &vol, &Background::Black, &opts).unwrap();
        let s = img.stats;
        eprintln!(
            "n_prim {n_prim}: rays {} hit {} saturated {} boxes gathered {} (max {}/ray) \
             sample points {} inside-tests {} samples {} ({:.1} per hit ray)",
            s.rays,
            s.rays_hit,
            s.rays_saturated,
            s.hits,
            s.max_hits,
            s.steps,
            s.candidates,
            s.samples,
            s.samples as f64 / s.rays_hit as f64
        );
        let mut g = c.benchmark_group(format!("raymarch_256x256_{n_prim}prims_m8"));
        g.throughput(Throughput::Elements(n_pix as u64));
        g.sample_size(10);
        g.bench_function("forward", |b| {
            b.iter(|| raymarch::render(&camera, &pose, &vol, &Background::Black, &opts).unwrap())
        });
        let grad_rgb = vec![1.0f32; 3 * n_pix];
        let grad_alpha = vec![0.5f32; n_pix];
        g.bench_function("forward_backward", |b| {
            b.iter(|| {
                let img =
                    raymarch::render(&camera, &pose, &vol, &Background::Black, &opts).unwrap();
                black_box(&img);
                raymarch::backward(&camera, &pose, &vol, &opts, &grad_rgb, &grad_alpha).unwrap()
            })
        });
        g.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
