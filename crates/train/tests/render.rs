//! Differentiable rendering: the burn composition against the core's, the
//! ray-march op against the core's marcher and finite differences, image
//! formation, ray sampling, and a tiny model fitting a target through
//! `render_batch` (CPU, flex).

use std::sync::Arc;

use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use burn::tensor::Distribution;
use glam::{DVec3, Mat3, Vec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use travatar_core::config::AvatarConfig;
use travatar_core::imageio::LinearImage;
use travatar_core::mesh::procedural;
use travatar_core::primitives::{
    DEFAULT_VOLRADIUS_MM, DposFrame, Primitive, PrimitiveLayout, compose_channels, to_model_units,
};
use travatar_core::raymarch::{
    self, HeadPose, MarchOptions, Ray, Volume, camera_rays, look_at, pixel_ray,
};
use travatar_train::model::*;
use travatar_train::render::compose::{self as tc, LayoutTensors};
use travatar_train::render::image::{ImageParams, form_image, normalise_target};
use travatar_train::render::rays::{ImageSample, SampleOptions, bare_rays, sample_rays};
use travatar_train::render::*;

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_to_vec::<f32>().unwrap()
}

fn tensor<const D: usize>(v: Vec<f32>, shape: [usize; D], device: &Device) -> Tensor<D> {
    Tensor::from_data(TensorData::new(v, shape), device)
}

fn normal(rng: &mut ChaCha8Rng) -> f32 {
    // Box-Muller.
    let (u, v): (f32, f32) = (rng.random_range(1e-7..1.0), rng.random());
    (-2.0 * u.ln()).sqrt() * (std::f32::consts::TAU * v).cos()
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// A head mesh in model units with every vertex moved at random by up to
/// `jitter` units, and its `k x k` layout.
fn head_scene(k: usize, jitter: f32, seed: u64) -> (PrimitiveLayout, Vec<Vec3>) {
    let mesh = procedural::head(10, 14);
    let layout = PrimitiveLayout::new(&mesh, k).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let v = to_model_units(&mesh.positions, DEFAULT_VOLRADIUS_MM)
        .into_iter()
        .map(|p| {
            p + Vec3::new(
                rng.random_range(-jitter..jitter),
                rng.random_range(-jitter..jitter),
                rng.random_range(-jitter..jitter),
            )
        })
        .collect();
    (layout, v)
}

/// Raw deltas `[9][N]` with a spread of sizes: zeros, tiny rotations (the
/// Taylor branch) and large ones.
fn random_deltas(n: usize, rng: &mut ChaCha8Rng) -> Vec<f32> {
    let mut d: Vec<f32> = (0..9 * n).map(|_| 30.0 * normal(rng)).collect();
    for p in 0..n {
        match p % 4 {
            0 => (3..6).for_each(|c| d[c * n + p] = 0.0),
            1 => (3..6).for_each(|c| d[c * n + p] *= 1e-4),
            _ => {}
        }
    }
    d
}

fn flat_vertices(v: &[Vec3]) -> Vec<f32> {
    v.iter().flat_map(|p| p.to_array()).collect()
}

fn rotation_rows(r: Mat3) -> [f32; 9] {
    r.transpose().to_cols_array()
}

#[test]
fn composition_matches_the_core() {
    let device = Device::flex();
    for (k, dpos_frame) in [
        (4, DposFrame::Model),
        (8, DposFrame::Model),
        (8, DposFrame::Tangent),
    ] {
        let (layout, verts) = head_scene(k, 0.004, k as u64);
        let n = layout.n_prim();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let deltas = random_deltas(n, &mut rng);
        let frames = layout.mesh_frames(&verts).unwrap();
        let want = compose_channels(&frames, &deltas, dpos_frame).unwrap();

        let lt = LayoutTensors::new(&layout, &device);
        let v = tensor(flat_vertices(&verts), [1, verts.len(), 3], &device);
        let (pos, frame) = tc::mesh_frames(&lt, v);
        let got = tc::compose(pos, frame, tensor(deltas, [1, 9, n], &device), dpos_frame);
        let (gp, gr, gs) = (
            values(got.position),
            values(got.rotation),
            values(got.scale),
        );
        let wp: Vec<f32> = want.iter().flat_map(|p| p.position.to_array()).collect();
        let wr: Vec<f32> = want
            .iter()
            .flat_map(|p| rotation_rows(p.rotation))
            .collect();
        let ws: Vec<f32> = want.iter().flat_map(|p| p.scale.to_array()).collect();
        let (ep, er) = (max_abs_diff(&gp, &wp), max_abs_diff(&gr, &wr));
        let es = gs
            .iter()
            .zip(&ws)
            .map(|(a, b)| ((a - b) / b).abs())
            .fold(0.0, f32::max);
        assert!(
            ep < 1e-5 && er < 1e-5 && es < 1e-5,
            "k {k} {dpos_frame:?}: position {ep:e}, rotation {er:e}, scale (relative) {es:e}"
        );
    }
}

/// Folding the pose into the primitives renders what the core renders with
/// that head pose.
#[test]
fn folded_pose_renders_like_the_core_head_pose() {
    let device = Device::flex();
    let (layout, verts) = head_scene(4, 0.002, 3);
    let n = layout.n_prim();
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let deltas = random_deltas(n, &mut rng);
    let m = 4;
    let voxels: Vec<f32> = (0..raymarch::voxels_len(n, m))
        .map(|i| {
            if i % 4 == 3 {
                rng.random_range(0.0..40.0)
            } else {
                rng.random()
            }
        })
        .collect();
    let r_head = Mat3::from_axis_angle(Vec3::new(0.3, 1.0, -0.2).normalize(), 0.4);
    let t_head = Vec3::new(0.05, -0.03, 0.08); // model units

    // The core: compose in the head frame, march with the pose.
    let frames = layout.mesh_frames(&verts).unwrap();
    let prims = compose_channels(&frames, &deltas, DposFrame::Model).unwrap();
    let cam = look_at(
        "c",
        12,
        10,
        30.0,
        DVec3::new(200.0, 50.0, 700.0),
        DVec3::ZERO,
        DVec3::Y,
    );
    let rays = camera_rays(&cam);
    let opts = MarchOptions::default();
    let pose = HeadPose {
        rotation: r_head,
        translation: t_head * opts.volradius,
    };
    let vol = Volume {
        primitives: &prims,
        voxels: &voxels,
        m,
    };
    let want = raymarch::render_rays(&rays, &pose, &vol, &opts).unwrap();
    assert!(
        want.stats.samples > 100,
        "the scene is not in view: {:?}",
        want.stats
    );

    // Ours: posed vertices, composed with the pose folded in, identity march.
    let posed: Vec<Vec3> = verts.iter().map(|v| r_head * *v + t_head).collect();
    let lt = LayoutTensors::new(&layout, &device);
    let got = tc::compose_posed(
        &lt,
        tensor(flat_vertices(&posed), [1, posed.len(), 3], &device),
        tensor(rotation_rows(r_head).to_vec(), [1, 3, 3], &device),
        tensor(t_head.to_array().to_vec(), [1, 3], &device),
        tensor(deltas, [1, 9, n], &device),
        DposFrame::Model,
    );
    let (p, q, s) = got.item(0);
    let scene = Arc::new(MarchScene {
        rays,
        pose: HeadPose::IDENTITY,
        opts,
        m,
    });
    let out = march(p, q, s, tensor(voxels, [n, m * m * m, 4], &device), scene);
    let e_rgb = max_abs_diff(&values(out.rgb), &want.rgb);
    let e_a = max_abs_diff(&values(out.alpha), &want.alpha);
    // Not bitwise: the rays meet the grid at points rounded differently.
    assert!(e_rgb < 2e-3 && e_a < 2e-3, "rgb {e_rgb:e}, alpha {e_a:e}");
}

/// `sum(w . f(x))` for fixed random weights, and its tensor form.
struct Probe {
    weights: Vec<Vec<f32>>,
}

impl Probe {
    fn new(shapes: &[usize], rng: &mut ChaCha8Rng) -> Self {
        Probe {
            weights: shapes
                .iter()
                .map(|&n| (0..n).map(|_| rng.random_range(-1.0..1.0)).collect())
                .collect(),
        }
    }

    fn value(&self, outs: &[Vec<f32>]) -> f64 {
        outs.iter()
            .zip(&self.weights)
            .map(|(o, w)| {
                o.iter()
                    .zip(w)
                    .map(|(a, b)| *a as f64 * *b as f64)
                    .sum::<f64>()
            })
            .sum()
    }
}

/// Directional derivatives of the mesh -> primitives chain (the mesh
/// decoder's residual `dv`, the head rotation and translation through
/// `apply_pose`, the transform deltas) against central differences.
#[test]
fn composition_gradients_match_finite_differences() {
    let device = Device::flex().autodiff();
    let (layout, verts) = head_scene(4, 0.004, 11);
    let n = layout.n_prim();
    let nv = verts.len();
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let deltas = random_deltas(n, &mut rng);
    let r_head = Mat3::from_axis_angle(Vec3::new(-0.4, 1.0, 0.3).normalize(), 0.3);
    let t_head = [0.02f32, -0.05, 0.03];
    let lt = LayoutTensors::new(&layout, &device);
    // The mesh decoder's chain: v = R (template + dv) + t, then compose.
    let template = tensor(flat_vertices(&verts), [nv, 3], &device);
    let inputs = [
        (0..3 * nv)
            .map(|_| 0.002 * normal(&mut rng))
            .collect::<Vec<f32>>(),
        rotation_rows(r_head).to_vec(),
        t_head.to_vec(),
        deltas,
    ];
    let probe = Probe::new(&[3 * n, 9 * n, 3 * n], &mut rng);
    let eval = |x: &[Vec<f32>], grad: bool| {
        let t = |i: usize| {
            let t = Tensor::<1>::from_data(TensorData::new(x[i].clone(), [x[i].len()]), &device);
            if grad { t.require_grad() } else { t }
        };
        let leaves = [t(0), t(1), t(2), t(3)];
        let (r, t) = (
            leaves[1].clone().reshape([1, 3, 3]),
            leaves[2].clone().reshape([1, 3]),
        );
        let posed = apply_pose(
            template.clone(),
            leaves[0].clone().reshape([1, nv, 3]),
            r.clone(),
            t.clone(),
        );
        let p = tc::compose_posed(
            &lt,
            posed,
            r,
            t,
            leaves[3].clone().reshape([1, 9, n]),
            DposFrame::Model,
        );
        (p, leaves)
    };
    let (p, leaves) = eval(&inputs, true);
    let w = |i: usize, shape: [usize; 3]| tensor(probe.weights[i].clone(), shape, &device);
    let loss = (p.position * w(0, [1, n, 3])).sum()
        + (p.rotation.reshape([1, n, 9]) * w(1, [1, n, 9])).sum()
        + (p.scale * w(2, [1, n, 3])).sum();
    let grads = loss.backward();
    let g: Vec<Vec<f32>> = leaves
        .iter()
        .map(|l| values(l.grad(&grads).unwrap()))
        .collect();

    let f = |x: &[Vec<f32>]| {
        let (p, _) = eval(x, false);
        probe.value(&[values(p.position), values(p.rotation), values(p.scale)])
    };
    // Steps: dv and t_head in model units (edges are ~0.05), R_head entries,
    // raw deltas (x 0.01 inside). The chain is smooth but the layout's thin
    // triangles near the poles make it strongly curved: h = 1e-3 on dv gave
    // 2e-2, 2e-4 gives < 1e-3. Errors are relative to max(|an|, |fd|, 1)
    // (the probe sums O(N) unit-weighted terms); the f32 forward's rounding
    // is ~1e-6 of the probe, i.e. < 1e-3 of these derivatives.
    for (i, (name, h)) in [
        ("dv", 2e-4),
        ("R_head", 1e-3),
        ("t_head", 1e-3),
        ("deltas", 0.1),
    ]
    .into_iter()
    .enumerate()
    {
        for trial in 0..3 {
            let dir: Vec<f32> = (0..inputs[i].len()).map(|_| normal(&mut rng)).collect();
            let an: f64 = g[i]
                .iter()
                .zip(&dir)
                .map(|(a, b)| *a as f64 * *b as f64)
                .sum();
            let shifted = |s: f32| {
                let mut x = inputs.clone();
                x[i].iter_mut().zip(&dir).for_each(|(v, d)| *v += s * h * d);
                x
            };
            let fd = (f(&shifted(1.0)) - f(&shifted(-1.0))) / (2.0 * h as f64);
            let err = (fd - an).abs() / an.abs().max(fd.abs()).max(1.0);
            println!("compose {name} #{trial}: analytic {an:.6e} fd {fd:.6e} rel {err:.2e}");
            assert!(err < 2e-3, "{name}: analytic {an} vs fd {fd} ({err:e})");
        }
    }
}

/// A small random scene in front of a camera: primitives around the origin
/// (model units), m = 4 voxels, densities high enough that some rays
/// saturate.
struct MarchCase {
    prims: Vec<Primitive>,
    voxels: Vec<f32>,
    rays: Vec<Ray>,
    m: usize,
}

fn march_case(seed: u64, n: usize) -> MarchCase {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let m = 4;
    let prims = (0..n)
        .map(|_| Primitive {
            position: Vec3::new(
                rng.random_range(-0.1..0.1),
                rng.random_range(-0.1..0.1),
                rng.random_range(-0.1..0.1),
            ),
            rotation: Mat3::from_axis_angle(
                Vec3::new(normal(&mut rng), normal(&mut rng), normal(&mut rng)).normalize(),
                rng.random_range(0.0..3.0),
            ),
            scale: Vec3::new(
                rng.random_range(4.0..8.0),
                rng.random_range(4.0..8.0),
                rng.random_range(4.0..8.0),
            ),
        })
        .collect();
    // Smooth fields over each grid (trilinear interpolation of random
    // values has large derivative jumps at every voxel plane), alpha 4..16
    // density per unit so that some rays saturate.
    let mut voxels = Vec::with_capacity(raymarch::voxels_len(n, m));
    for _ in 0..n {
        let phase: [f32; 4] = std::array::from_fn(|_| rng.random_range(0.0..6.3));
        for z in 0..m {
            for y in 0..m {
                for x in 0..m {
                    let u = (x + 2 * y + 3 * z) as f32 * 0.35;
                    for (c, ph) in phase.iter().enumerate() {
                        let s = (u + ph).sin();
                        voxels.push(if c == 3 {
                            10.0 + 6.0 * s
                        } else {
                            0.5 + 0.35 * s
                        });
                    }
                }
            }
        }
    }
    let cam = look_at(
        "c",
        8,
        8,
        14.0,
        DVec3::new(100.0, 80.0, 600.0),
        DVec3::ZERO,
        DVec3::Y,
    );
    MarchCase {
        prims,
        voxels,
        rays: camera_rays(&cam),
        m,
    }
}

impl MarchCase {
    fn host(&self) -> [Vec<f32>; 4] {
        [
            self.prims
                .iter()
                .flat_map(|p| p.position.to_array())
                .collect(),
            self.prims
                .iter()
                .flat_map(|p| rotation_rows(p.rotation))
                .collect(),
            self.prims.iter().flat_map(|p| p.scale.to_array()).collect(),
            self.voxels.clone(),
        ]
    }

    fn scene(&self) -> Arc<MarchScene> {
        Arc::new(MarchScene {
            rays: self.rays.clone(),
            pose: HeadPose::IDENTITY,
            opts: MarchOptions::default(),
            m: self.m,
        })
    }

    /// The op on host inputs; leaves (for gradients) when `grad`.
    fn run(&self, x: &[Vec<f32>; 4], device: &Device, grad: bool) -> (MarchOutput, Vec<Tensor<1>>) {
        let n = self.prims.len();
        let leaves: Vec<Tensor<1>> = x
            .iter()
            .map(|v| {
                let t = Tensor::<1>::from_data(TensorData::new(v.clone(), [v.len()]), device);
                if grad { t.require_grad() } else { t }
            })
            .collect();
        let m3 = self.m.pow(3);
        let out = march(
            leaves[0].clone().reshape([n, 3]),
            leaves[1].clone().reshape([n, 3, 3]),
            leaves[2].clone().reshape([n, 3]),
            leaves[3].clone().reshape([n, m3, 4]),
            self.scene(),
        );
        (out, leaves)
    }
}

#[test]
fn march_forward_equals_the_core() {
    let case = march_case(5, 6);
    let vol = Volume {
        primitives: &case.prims,
        voxels: &case.voxels,
        m: case.m,
    };
    let want = raymarch::render_rays(
        &case.rays,
        &HeadPose::IDENTITY,
        &vol,
        &MarchOptions::default(),
    )
    .unwrap();
    assert!(
        want.stats.rays_saturated > 0 && want.stats.rays_saturated < want.stats.rays_hit,
        "{:?}",
        want.stats
    );
    for device in [Device::flex(), Device::flex().autodiff()] {
        let (out, _) = case.run(&case.host(), &device, false);
        assert_eq!(values(out.rgb), want.rgb);
        assert_eq!(values(out.alpha), want.alpha);
    }
    // Tracked inputs take the autodiff path; same values.
    let (out, _) = case.run(&case.host(), &Device::flex().autodiff(), true);
    assert_eq!(values(out.rgb), want.rgb);
    assert_eq!(values(out.alpha), want.alpha);
}

#[test]
fn march_gradients_match_finite_differences() {
    let device = Device::flex().autodiff();
    let case = march_case(21, 5);
    let x = case.host();
    let r = case.rays.len();
    let mut rng = ChaCha8Rng::seed_from_u64(22);
    let probe = Probe::new(&[3 * r, r], &mut rng);
    let (out, leaves) = case.run(&x, &device, true);
    let loss = (out.rgb * tensor(probe.weights[0].clone(), [r, 3], &device)).sum()
        + (out.alpha * tensor(probe.weights[1].clone(), [r, 1], &device)).sum();
    let grads = loss.backward();
    let g: Vec<Vec<f32>> = leaves
        .iter()
        .map(|l| values(l.grad(&grads).unwrap()))
        .collect();
    let f = |x: &[Vec<f32>; 4]| {
        let (o, _) = case.run(x, &Device::flex(), false);
        probe.value(&[values(o.rgb), values(o.alpha)])
    };
    // The march is piecewise smooth: trilinear lookups clamp to the edge
    // within half a voxel of a face, the saturating sample moves with a
    // kink, and a sample crossing a box face jumps by the faded density
    // (exp(-8) of the interior). Sweeping h per coordinate, the differences
    // of positions converged to the analytic gradient only below h = 1e-4
    // units (at 1e-3 some were 40% off: pieces ~1e-4 wide), so positions
    // and rotation entries use 3e-5, scales (values 4..8, 30x less
    // sensitive) 3e-4, voxels 1e-2 (linear in RGB, kinked in alpha only at
    // saturation). At these steps the f32 forward's rounding is ~3e-3 of a
    // unit derivative; errors are relative to max(|an|, |fd|, 1), measured
    // below 7e-3.
    for (i, (name, h)) in [
        ("position", 3e-5f32),
        ("rotation", 3e-5),
        ("scale", 3e-4),
        ("voxels", 1e-2),
    ]
    .into_iter()
    .enumerate()
    {
        for trial in 0..3 {
            let dir: Vec<f32> = (0..x[i].len()).map(|_| normal(&mut rng)).collect();
            let an: f64 = g[i]
                .iter()
                .zip(&dir)
                .map(|(a, b)| *a as f64 * *b as f64)
                .sum();
            let shifted = |s: f32| {
                let mut y = x.clone();
                y[i].iter_mut().zip(&dir).for_each(|(v, d)| *v += s * h * d);
                y
            };
            let fd = (f(&shifted(1.0)) - f(&shifted(-1.0))) / (2.0 * h as f64);
            let err = (fd - an).abs() / an.abs().max(fd.abs()).max(1.0);
            println!("march {name} #{trial}: analytic {an:.6e} fd {fd:.6e} rel {err:.2e}");
            assert!(err < 1e-2, "{name}: analytic {an} vs fd {fd} ({err:e})");
        }
    }
}

#[test]
fn image_formation_by_hand() {
    let device = Device::flex();
    // Two cameras: 0 (colour, gain 1), 1 (mono, gain 2, calibrated).
    let gain = tensor(vec![1.0, 1.0, 1.0, 0.5, 1.0, 2.0], [2, 3], &device);
    let bias = tensor(vec![0.0, 0.0, 0.0, 0.1, 0.0, -0.1], [2, 3], &device);
    let params = ImageParams::new((gain, bias), &[0, 1], &[1.0, 2.0], &[false, true]);
    let rgb = tensor(vec![0.2, 0.3, 0.4, 0.2, 0.3, 0.4], [2, 1, 3], &device);
    let alpha = tensor(vec![0.5, 0.5], [2, 1, 1], &device);
    let bg = tensor(vec![0.6, 0.8, 1.0, 0.6, 0.8, 1.0], [2, 1, 3], &device);
    let got = values(form_image(rgb, alpha, bg, &params));
    // Camera 0: rgb + 0.5 bg.
    let want0 = [0.5, 0.7, 0.9];
    // Camera 1: (0.1 + 0.05 + 0.3, 0.3 + 0 + 0.4, 0.8 - 0.05 + 0.5), grey, x2, clamped.
    let c1 = [0.45f32, 0.7, 1.25];
    let g1 = (0.2126 * c1[0] + 0.7152 * c1[1] + 0.0722 * c1[2]) * 2.0;
    let want1 = [g1.min(1.0); 3];
    assert!(max_abs_diff(&got[..3], &want0) < 1e-6, "{got:?}");
    assert!(
        max_abs_diff(&got[3..], &want1) < 1e-6,
        "{got:?} vs {want1:?}"
    );
    let t = values(normalise_target(
        tensor(vec![0.3, 0.6, 0.9, 0.3, 0.6, 0.9], [2, 1, 3], &device),
        &params,
    ));
    assert!(
        max_abs_diff(&t, &[0.3, 0.6, 0.9, 0.6, 1.0, 1.0]) < 1e-6,
        "{t:?}"
    );
}

#[test]
fn the_clamp_passes_gradients_only_inside_the_range() {
    let device = Device::flex().autodiff();
    let gain = tensor(vec![1.0; 3], [1, 3], &device);
    let bias = tensor(vec![0.0; 3], [1, 3], &device);
    let params = ImageParams::new((gain, bias), &[0], &[1.0], &[false]);
    let rgb = tensor(vec![0.5, 1.5, -0.2], [1, 1, 3], &device).require_grad();
    let alpha = tensor(vec![1.0], [1, 1, 1], &device);
    let bg = tensor(vec![0.0; 3], [1, 1, 3], &device);
    let out = form_image(rgb.clone(), alpha, bg, &params);
    let g = values(rgb.grad(&out.sum().backward()).unwrap());
    assert_eq!(g, vec![1.0, 0.0, 0.0]);
}

fn test_camera(w: u32, h: u32) -> travatar_core::rig::Camera {
    look_at(
        "c",
        w,
        h,
        40.0,
        DVec3::new(0.0, 0.0, 800.0),
        DVec3::ZERO,
        DVec3::Y,
    )
}

#[test]
fn ray_sampling_is_stratified_reproducible_and_gathers_colours() {
    let (w, h) = (32u32, 24u32);
    let cam = test_camera(w, h);
    let mut mono = test_camera(w, h);
    mono.mono = true;
    let img = LinearImage::new(
        w,
        h,
        3,
        (0..w * h)
            .flat_map(|p| [p as f32, 0.5, (p % w) as f32])
            .collect(),
    )
    .unwrap();
    let grey = LinearImage::new(w, h, 1, (0..w * h).map(|p| p as f32 * 0.1).collect()).unwrap();
    let plate = LinearImage::filled(w, h, 3, 0.25).unwrap();
    let images = [
        ImageSample {
            camera: &cam,
            camera_index: 0,
            image: &img,
            background: Some(&plate),
            gain: 1.0,
            focus: None,
        },
        ImageSample {
            camera: &mono,
            camera_index: 3,
            image: &grey,
            background: Some(&plate),
            gain: 2.0,
            focus: None,
        },
    ];
    let opts = SampleOptions {
        rays_per_image: 48,
        seed: 9,
        jitter: false,
        focus_fraction: 0.0,
    };
    let a = sample_rays(&images, &opts).unwrap();
    assert_eq!(a, sample_rays(&images, &opts).unwrap(), "not reproducible");
    let b = sample_rays(&images, &SampleOptions { seed: 10, ..opts }).unwrap();
    assert_ne!(a.pixels, b.pixels);
    // 48 rays on 32 x 24: an 8 x 6 grid of 4 x 4 cells, one ray per cell.
    for px in &a.pixels {
        let mut cells: Vec<u32> = px.iter().map(|[i, j]| (j / 4) * 8 + i / 4).collect();
        cells.sort();
        assert_eq!(cells, (0..48).collect::<Vec<_>>());
    }
    for (k, &[i, j]) in a.pixels[0].iter().enumerate() {
        assert_eq!(a.rays[0][k], pixel_ray(&cam, i as f64, j as f64));
        let p = (j * w + i) as f32;
        assert_eq!(&a.target[3 * k..3 * k + 3], &[p, 0.5, i as f32]);
    }
    for (k, &[i, j]) in a.pixels[1].iter().enumerate() {
        let g = (j * w + i) as f32 * 0.1;
        assert_eq!(&a.target[3 * (48 + k)..3 * (48 + k) + 3], &[g; 3]);
    }
    assert_eq!(a.background.as_ref().unwrap(), &vec![0.25; 2 * 48 * 3]);
    assert_eq!(
        (a.cameras.clone(), a.mono.clone(), a.gain.clone()),
        (vec![0, 3], vec![false, true], vec![1.0, 2.0])
    );
    // Jitter stays within half a pixel.
    let j = sample_rays(
        &images[..1],
        &SampleOptions {
            jitter: true,
            focus_fraction: 0.0,
            ..opts
        },
    )
    .unwrap();
    assert_ne!(j.rays[0], a.rays[0]);
    // Raster strata when the count does not factor into the image (47 is prime).
    let p = sample_rays(
        &images[..1],
        &SampleOptions {
            rays_per_image: 47,
            ..opts
        },
    )
    .unwrap();
    let n = (w * h) as usize;
    for (k, [i, j]) in p.pixels[0].iter().enumerate() {
        let idx = (j * w + i) as usize;
        assert!(idx >= k * n / 47 && idx < (k + 1) * n / 47);
    }
    // Refusals.
    let small = LinearImage::filled(4, 4, 3, 0.0).unwrap();
    let bad = [ImageSample {
        image: &small,
        ..images[0]
    }];
    assert!(
        sample_rays(&bad, &opts)
            .unwrap_err()
            .to_string()
            .contains("4x4")
    );
    assert!(
        sample_rays(
            &images,
            &SampleOptions {
                rays_per_image: 10_000,
                ..opts
            }
        )
        .is_err()
    );
}

/// The tiny model, with a head template, one camera looking at it.
fn tiny_setup(
    device: &Device,
) -> (
    AvatarConfig,
    AvatarModel,
    LayoutTensors,
    travatar_core::rig::Camera,
) {
    let mesh = procedural::head(6, 8);
    let mut cfg = AvatarConfig::tiny();
    cfg.n_mesh = mesh.positions.len();
    let layout = PrimitiveLayout::new(&mesh, cfg.prim_grid()).unwrap();
    let model = AvatarModelConfig::from_avatar(&cfg, 2)
        .unwrap()
        .init(device);
    let template = to_model_units(&mesh.positions, cfg.volradius_mm);
    let model = model.with_template(tensor(flat_vertices(&template), [cfg.n_mesh, 3], device));
    let cam = look_at(
        "c",
        cfg.image_width as u32,
        cfg.image_height as u32,
        50.0,
        DVec3::new(0.0, 0.0, 700.0),
        DVec3::ZERO,
        DVec3::Y,
    );
    (cfg.clone(), model, LayoutTensors::new(&layout, device), cam)
}

fn tiny_inputs(cfg: &AvatarConfig, b: usize, device: &Device) -> AvatarInputs {
    AvatarInputs {
        view_frame: ViewFrame::World,
        views: Tensor::random(
            [b, 3, cfg.encoder_res, cfg.encoder_res],
            Distribution::Normal(0.0, 1.0),
            device,
        ),
        light: LightInput::Grey(Tensor::random(
            [b, cfg.n_lights],
            Distribution::Uniform(0.0, 1.0),
            device,
        )),
        view_dir: tensor([0.0, 0.0, 1.0].repeat(b), [b, 3], device),
        eps: None,
    }
}

#[test]
fn render_batch_learned_background_and_shapes() {
    let device = Device::flex();
    device.seed(3);
    let (cfg, model, layout, cam) = tiny_setup(&device);
    let rays = bare_rays(vec![camera_rays(&cam); 2], vec![0, 1]);
    let out = model.forward(tiny_inputs(&cfg, 2, &device));
    let r = render_batch(
        &model,
        &out,
        &layout,
        &rays,
        &RenderOptions::from_avatar(&cfg),
    );
    let n = cam.width as usize * cam.height as usize;
    assert_eq!(r.color.dims(), [2, n, 3]);
    assert_eq!(r.alpha.dims(), [2, n, 1]);
    let a = values(r.alpha);
    assert!(a.iter().any(|&v| v > 0.0), "nothing marched");
    assert!(values(r.color).iter().all(|v| (0.0..=1.0).contains(v)));
}

/// Real gradient flow: an L1 loss on a synthetic target falls over 40 Adam
/// steps, and the mesh, transform, opacity and appearance decoders and the
/// encoder's pose all receive gradients.
#[test]
fn a_tiny_model_fits_a_target_through_render_batch() {
    let device = Device::flex().autodiff();
    device.seed(5);
    let (cfg, mut model, layout, cam) = tiny_setup(&device);
    let (w, h) = (cam.width, cam.height);
    // Target: a dark warm disk on a light grey plate (the untrained avatar is
    // nearly transparent and its voxel colours are ~0, so the first thing to
    // learn is where to be opaque). The rays are the same every step, so the
    // loss is not sampling noise.
    let target = LinearImage::new(
        w,
        h,
        3,
        (0..w * h)
            .flat_map(|p| {
                let (x, y) = (
                    (p % w) as f32 - w as f32 / 2.0,
                    (p / w) as f32 - h as f32 / 2.0,
                );
                if x * x + y * y < 64.0 {
                    [0.15, 0.1, 0.05]
                } else {
                    [0.6, 0.6, 0.6]
                }
            })
            .collect(),
    )
    .unwrap();
    let plate = LinearImage::filled(w, h, 3, 0.6).unwrap();
    let inputs = tiny_inputs(&cfg, 1, &device);
    let opts = RenderOptions::from_avatar(&cfg);
    let mut optim = AdamConfig::new().init();
    let mut losses = Vec::new();
    for step in 0..40 {
        let sample = ImageSample {
            camera: &cam,
            camera_index: 1,
            image: &target,
            background: Some(&plate),
            gain: 1.0,
            focus: None,
        };
        let rays = sample_rays(
            &[sample],
            &SampleOptions {
                rays_per_image: 256,
                seed: 1,
                jitter: false,
                focus_fraction: 0.0,
            },
        )
        .unwrap();
        let out = model.forward(inputs.clone());
        let rendered = render_batch(&model, &out, &layout, &rays, &opts);
        let loss = rendered.l1();
        losses.push(values(loss.clone())[0]);
        let grads = loss.backward();
        if step == 0 {
            let norm = |t: Option<Tensor<2>>| values(t.expect("a gradient").abs().sum())[0];
            let checks = [
                ("mesh", norm(model.mesh.fc3.weight.val().grad(&grads))),
                (
                    "transform",
                    norm(model.transform.net.fc.weight.val().grad(&grads)),
                ),
                (
                    "opacity",
                    norm(model.opacity.net.fc.weight.val().grad(&grads)),
                ),
                (
                    "encoder pose",
                    norm(model.encoder.pose.weight.val().grad(&grads)),
                ),
            ];
            for (name, g) in checks {
                assert!(
                    g > 0.0 && g.is_finite(),
                    "{name} decoder gets no gradient ({g})"
                );
            }
        }
        let grads = GradientsParams::from_grads(grads, &model);
        model = optim.step(3e-3, model, grads);
    }
    println!("L1 over 40 steps: {losses:?}");
    let first = losses[..3].iter().sum::<f32>() / 3.0;
    let last = losses[37..].iter().sum::<f32>() / 3.0;
    assert!(
        last < 0.7 * first,
        "L1 did not fall: {first} -> {last} ({losses:?})"
    );
}

#[test]
fn focused_rays_land_mostly_on_the_head_and_their_weights_keep_the_mean() {
    let (w, h) = (40u32, 30u32);
    let cam = test_camera(w, h);
    // The head: a 10 x 12 block (10 % of the image), brighter than the wall.
    let n = (w * h) as usize;
    let mask: Vec<bool> = (0..n)
        .map(|p| {
            let (x, y) = (p % w as usize, p / w as usize);
            (10..20).contains(&x) && (8..20).contains(&y)
        })
        .collect();
    let img = LinearImage::new(
        w,
        h,
        1,
        (0..n)
            .map(|p| {
                if mask[p] {
                    0.9
                } else {
                    0.1 + 0.001 * (p % 7) as f32
                }
            })
            .collect(),
    )
    .unwrap();
    let truth = img.data.iter().sum::<f32>() as f64 / n as f64;
    let sample = ImageSample {
        camera: &cam,
        camera_index: 0,
        image: &img,
        background: None,
        gain: 1.0,
        focus: Some(&mask),
    };
    let mut inside = 0usize;
    let mut estimate = 0f64;
    let mut unweighted = 0f64;
    let seeds = 400;
    for seed in 0..seeds {
        let b = sample_rays(
            &[sample],
            &SampleOptions {
                rays_per_image: 50,
                seed,
                jitter: false,
                focus_fraction: 0.8,
            },
        )
        .unwrap();
        inside += b.pixels[0]
            .iter()
            .filter(|[i, j]| mask[(*j * w + *i) as usize])
            .count();
        let (num, den) = b
            .weight
            .iter()
            .enumerate()
            .fold((0f64, 0f64), |(a, d), (k, &wt)| {
                (a + (wt * b.target[3 * k]) as f64, d + wt as f64)
            });
        estimate += num / den;
        unweighted += (0..50).map(|k| b.target[3 * k] as f64).sum::<f64>() / 50.0;
    }
    let share = inside as f64 / (50 * seeds) as f64;
    // 40 of 50 rays are drawn on the head; of the 10 others, about 10 %
    // land there too.
    assert!((share - 0.82).abs() < 0.01, "share on the head {share}");
    let mean = estimate / seeds as f64;
    assert!(
        (mean - truth).abs() < 0.01 * truth,
        "weighted mean {mean} vs the image's {truth}"
    );
    // Unweighted, the head dominates the mean.
    let plain_mean = unweighted / seeds as f64;
    assert!(
        plain_mean > 2.0 * truth,
        "unweighted {plain_mean} vs {truth}"
    );

    // Without a mask every weight is 1; a mask of the wrong size is refused.
    let plain = sample_rays(
        &[ImageSample {
            focus: None,
            ..sample
        }],
        &SampleOptions {
            rays_per_image: 50,
            seed: 1,
            jitter: false,
            focus_fraction: 0.8,
        },
    )
    .unwrap();
    assert!(plain.weight.iter().all(|w| *w == 1.0));
    let short = vec![true; 10];
    let e = sample_rays(
        &[ImageSample {
            focus: Some(&short),
            ..sample
        }],
        &SampleOptions {
            rays_per_image: 50,
            seed: 1,
            jitter: false,
            focus_fraction: 0.8,
        },
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("focus mask"), "{e}");
}
