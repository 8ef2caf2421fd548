//! The GPU march (CubeCL kernels on burn's wgpu backend; Mesa's lavapipe in
//! CI) against the core's reference marcher: forward on random overlapping
//! scenes, gradients against the core's backward, rays that cross more boxes
//! than the candidate cap, and points held by more boxes than the cap.

#![cfg(feature = "wgpu")]

use std::sync::Arc;

use burn::prelude::*;
use glam::{Mat3, Vec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use travatar_core::primitives::Primitive;
use travatar_core::raymarch::{self, HeadPose, MarchOptions, Ray, Volume, voxels_len};
use travatar_train::device::TrainDevice;
use travatar_train::render::march::march_with_stats;
use travatar_train::render::{MarchScene, march};

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_to_vec::<f32>().unwrap()
}

fn tensor<const D: usize>(v: Vec<f32>, shape: [usize; D], device: &Device) -> Tensor<D> {
    Tensor::from_data(TensorData::new(v, shape), device)
}

fn gpu() -> Device {
    TrainDevice::Wgpu
        .open()
        .expect("the wgpu device (lavapipe where there is no GPU)")
}

fn rotation(axis_angle: Vec3) -> Mat3 {
    let a = axis_angle.length();
    if a == 0.0 {
        Mat3::IDENTITY
    } else {
        Mat3::from_axis_angle(axis_angle / a, a)
    }
}

/// A scene: primitives, voxels, grid side `m`.
struct Scene {
    prims: Vec<Primitive>,
    voxels: Vec<f32>,
    m: usize,
}

impl Scene {
    /// `n` randomly rotated boxes of half-extent 0.25-0.5 around the origin.
    fn random(seed: u64, n: usize, m: usize, sigma: f32) -> Scene {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let prims = (0..n)
            .map(|_| {
                let mut u = |a: f32, b: f32| rng.random_range(a..b);
                Primitive {
                    position: Vec3::new(u(-0.3, 0.3), u(-0.3, 0.3), u(-0.3, 0.3)),
                    rotation: rotation(Vec3::new(u(-2.0, 2.0), u(-2.0, 2.0), u(-2.0, 2.0))),
                    scale: Vec3::new(u(2.0, 4.0), u(2.0, 4.0), u(2.0, 4.0)),
                }
            })
            .collect();
        Scene::with_voxels(prims, m, sigma, seed)
    }

    fn with_voxels(prims: Vec<Primitive>, m: usize, sigma: f32, seed: u64) -> Scene {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
        let voxels = (0..voxels_len(prims.len(), m))
            .map(|i| {
                if i % 4 == 3 {
                    sigma * rng.random_range(0.2..1.0)
                } else {
                    rng.random_range(0.0..1.0)
                }
            })
            .collect();
        Scene { prims, voxels, m }
    }

    fn volume(&self) -> Volume<'_> {
        Volume {
            primitives: &self.prims,
            voxels: &self.voxels,
            m: self.m,
        }
    }

    /// The primitives and voxels as the op's tensors on `device`.
    fn tensors(&self, device: &Device) -> [Tensor<2>; 3] {
        let n = self.prims.len();
        let pos = self
            .prims
            .iter()
            .flat_map(|p| p.position.to_array())
            .collect();
        let scl = self.prims.iter().flat_map(|p| p.scale.to_array()).collect();
        [
            tensor(pos, [n, 3], device),
            tensor(scl, [n, 3], device),
            tensor(self.voxels.clone(), [n * self.m.pow(3), 4], device),
        ]
    }

    fn rotations(&self, device: &Device) -> Tensor<3> {
        let n = self.prims.len();
        let rot = self
            .prims
            .iter()
            .flat_map(|p| p.rotation.transpose().to_cols_array())
            .collect();
        tensor(rot, [n, 3, 3], device)
    }
}

/// `n` world rays (mm) from a sphere of radius 2.5 model units towards
/// points near the origin.
fn rays(seed: u64, n: usize) -> Vec<Ray> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let vr = MarchOptions::default().volradius;
    (0..n)
        .map(|_| {
            let mut u = |a: f32, b: f32| rng.random_range(a..b);
            let o = Vec3::new(u(-1.0, 1.0), u(-1.0, 1.0), u(-1.0, 1.0)).normalize() * 2.5;
            let target = Vec3::new(u(-0.4, 0.4), u(-0.4, 0.4), u(-0.4, 0.4));
            Ray {
                origin: o * vr,
                direction: (target - o).normalize(),
            }
        })
        .collect()
}

fn scene_of(rays: Vec<Ray>, m: usize) -> Arc<MarchScene> {
    Arc::new(MarchScene {
        rays,
        pose: HeadPose::IDENTITY,
        opts: MarchOptions::default(),
        m,
    })
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// Largest difference relative to the largest reference entry.
fn rel_diff(got: &[f32], want: &[f32]) -> f32 {
    let scale = want.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-12);
    max_abs_diff(got, want) / scale
}

/// Forward on the GPU against the core: the RGB and alpha of every ray.
fn check_forward(s: &Scene, scene: &Arc<MarchScene>) -> (Vec<f32>, Vec<f32>) {
    let d = gpu();
    let want = raymarch::render_rays(&scene.rays, &scene.pose, &s.volume(), &scene.opts).unwrap();
    let [p, sc, v] = s.tensors(&d);
    let n = s.prims.len();
    let out = march(
        p,
        s.rotations(&d),
        sc,
        v.reshape([n, s.m.pow(3), 4]),
        scene.clone(),
    );
    let (rgb, alpha) = (values(out.rgb), values(out.alpha));
    let e_rgb = max_abs_diff(&rgb, &want.rgb);
    let e_a = max_abs_diff(&alpha, &want.alpha);
    assert!(
        e_rgb < 1e-4 && e_a < 1e-4,
        "GPU against core: rgb {e_rgb:e}, alpha {e_a:e}"
    );
    (rgb, alpha)
}

/// Gradients of `sum(w_rgb . rgb) + sum(w_a . alpha)` on the GPU against the
/// core's backward with the same upstream gradients.
fn check_backward(s: &Scene, scene: &Arc<MarchScene>, seed: u64) {
    let d = gpu().autodiff();
    let r = scene.rays.len();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let w_rgb: Vec<f32> = (0..3 * r).map(|_| rng.random_range(-1.0..1.0)).collect();
    let w_a: Vec<f32> = (0..r).map(|_| rng.random_range(-1.0..1.0)).collect();
    let want = raymarch::backward_rays(
        &scene.rays,
        &scene.pose,
        &s.volume(),
        &scene.opts,
        &w_rgb,
        &w_a,
    )
    .unwrap();
    assert!(
        want.stats.samples > 100,
        "too few samples: {:?}",
        want.stats
    );

    let n = s.prims.len();
    let [p, sc, v] = s.tensors(&d);
    let (p, q, sc) = (
        p.require_grad(),
        s.rotations(&d).require_grad(),
        sc.require_grad(),
    );
    let v = v.reshape([n, s.m.pow(3), 4]).require_grad();
    let out = march(p.clone(), q.clone(), sc.clone(), v.clone(), scene.clone());
    let loss =
        (out.rgb * tensor(w_rgb, [r, 3], &d)).sum() + (out.alpha * tensor(w_a, [r, 1], &d)).sum();
    let grads = loss.backward();
    let g = |t: &Tensor<2>| values(t.grad(&grads).unwrap());
    let gq = values(q.grad(&grads).unwrap());
    let gv = values(v.grad(&grads).unwrap());

    let pos: Vec<f32> = want.position.iter().flat_map(|v| v.to_array()).collect();
    let rot: Vec<f32> = want
        .rotation
        .iter()
        .flat_map(|m| m.transpose().to_cols_array())
        .collect();
    let scl: Vec<f32> = want.scale.iter().flat_map(|v| v.to_array()).collect();
    for (name, got, want) in [
        ("position", g(&p), pos),
        ("rotation", gq, rot),
        ("scale", g(&sc), scl),
        ("voxels", gv, want.voxels),
    ] {
        let e = rel_diff(&got, &want);
        assert!(
            e < 1e-4,
            "{name}: GPU gradient against core's, relative {e:e}"
        );
    }
}

#[test]
fn the_gpu_march_renders_what_the_core_renders_on_random_overlapping_scenes() {
    for (seed, n, m, sigma) in [(1, 12, 3, 2.0), (2, 30, 4, 8.0), (3, 7, 2, 60.0)] {
        let s = Scene::random(seed, n, m, sigma);
        let scene = scene_of(rays(seed + 10, 500), m);
        let (_, alpha) = check_forward(&s, &scene);
        let hit = alpha.iter().filter(|a| **a > 0.0).count();
        assert!(hit > 100, "seed {seed}: only {hit} rays hit the scene");
        if sigma >= 60.0 {
            let opaque = alpha.iter().filter(|a| **a >= 1.0).count();
            assert!(opaque > 10, "seed {seed}: no ray saturated ({opaque})");
        }
    }
}

#[test]
fn the_gpu_marchs_gradients_are_the_cores() {
    for (seed, n, m, sigma) in [(4, 12, 3, 2.0), (5, 9, 2, 60.0)] {
        let s = Scene::random(seed, n, m, sigma);
        check_backward(&s, &scene_of(rays(seed + 20, 400), m), seed);
    }
}

/// 64 primitives on an 8 x 8 grid (the trainer's UV layout): the tree's
/// leaves are in Morton order.
#[test]
fn a_square_grid_of_primitives_marches_through_its_morton_tree() {
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let prims = (0..64)
        .map(|i| {
            let (row, col) = ((i / 8) as f32, (i % 8) as f32);
            Primitive {
                position: Vec3::new(
                    col * 0.09 - 0.32,
                    row * 0.09 - 0.32,
                    rng.random_range(-0.05..0.05),
                ),
                rotation: rotation(Vec3::new(0.0, 0.0, rng.random_range(-0.5..0.5))),
                scale: Vec3::splat(16.0),
            }
        })
        .collect();
    let s = Scene::with_voxels(prims, 3, 20.0, 6);
    let scene = scene_of(rays(16, 600), 3);
    check_forward(&s, &scene);
    check_backward(&s, &scene, 26);
}

/// 160 thin boxes in a row along z, each overlapping its neighbours: rays
/// along the row cross all of them, more than the cap, but no point is in
/// more than a few. The march gathers again past each window and stays exact.
fn long_row() -> (Scene, Arc<MarchScene>) {
    let n = 160;
    let prims = (0..n)
        .map(|i| Primitive {
            position: Vec3::new(0.0, 0.0, -0.8 + 1.6 * i as f32 / n as f32),
            rotation: rotation(Vec3::new(0.0, 0.0, 0.3 * i as f32)),
            scale: Vec3::new(4.0, 4.0, 60.0),
        })
        .collect();
    let s = Scene::with_voxels(prims, 2, 0.1, 7);
    let vr = MarchOptions::default().volradius;
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let rays = (0..300)
        .map(|_| {
            let o = Vec3::new(
                rng.random_range(-0.1..0.1),
                rng.random_range(-0.1..0.1),
                -2.0,
            );
            let d = Vec3::new(
                rng.random_range(-0.03..0.03),
                rng.random_range(-0.03..0.03),
                1.0,
            );
            Ray {
                origin: o * vr,
                direction: d.normalize(),
            }
        })
        .collect();
    (s, scene_of(rays, 2))
}

#[test]
fn rays_crossing_more_boxes_than_the_cap_gather_again_and_stay_exact() {
    let (s, scene) = long_row();
    let (_, alpha) = check_forward(&s, &scene);
    assert!(
        alpha.iter().all(|a| *a < 1.0),
        "a ray saturated: the row must be seen whole"
    );
    // The windows are counted: with 8 candidates at a time every ray along
    // the row needs many, and none leaves a candidate out.
    let d = gpu();
    let [p, sc, v] = s.tensors(&d);
    let n = s.prims.len();
    let out = values(march_with_stats(
        p,
        s.rotations(&d),
        sc,
        v.reshape([n, 8, 4]),
        scene.clone(),
        8,
    ));
    let want = raymarch::render_rays(&scene.rays, &scene.pose, &s.volume(), &scene.opts).unwrap();
    let rows: Vec<&[f32]> = out.chunks_exact(7).collect();
    let gathered: Vec<f32> = rows.iter().map(|r| r[4]).collect();
    let windows: Vec<f32> = rows.iter().map(|r| r[5]).collect();
    assert!(
        windows.iter().all(|w| *w >= 10.0),
        "windows per ray: {windows:?}"
    );
    assert!(
        gathered.iter().all(|g| *g >= 150.0),
        "candidates per ray: {gathered:?}"
    );
    assert!(
        rows.iter().all(|r| r[6] == 0.0),
        "a ray left candidates out"
    );
    let alpha8: Vec<f32> = rows.iter().map(|r| r[3]).collect();
    let e = max_abs_diff(&alpha8, &want.alpha);
    assert!(e < 1e-4, "cap 8 against core: alpha {e:e}");
    // And the gradients, through the op's own cap (64 < 160).
    check_backward(&s, &scene, 27);
}

/// Twelve boxes that all hold the origin, with a cap of 4: no window can
/// make progress there, and the rays that pass it are counted as having
/// left candidates out (never silently).
#[test]
fn a_point_inside_more_boxes_than_the_cap_is_counted() {
    let prims = (0..12)
        .map(|i| Primitive {
            position: Vec3::splat(0.01 * i as f32),
            rotation: Mat3::IDENTITY,
            scale: Vec3::splat(3.0),
        })
        .collect();
    let s = Scene::with_voxels(prims, 2, 1.0, 8);
    let scene = scene_of(rays(18, 100), 2);
    let d = gpu();
    let [p, sc, v] = s.tensors(&d);
    let out = values(march_with_stats(
        p,
        s.rotations(&d),
        sc,
        v.reshape([12, 8, 4]),
        scene,
        4,
    ));
    let dropped = out.chunks_exact(7).filter(|r| r[6] == 1.0).count();
    assert!(
        dropped > 50,
        "{dropped} of 100 rays counted as dropping candidates"
    );
}
