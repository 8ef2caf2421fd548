//! The model's shapes, layouts, the appearance decoder's linearity in the
//! light, the pose application and the configs' validation (CPU, flex).

use burn::prelude::*;
use burn::tensor::Distribution;
use travatar_core::config::{AppearanceVariant, AvatarConfig};
use travatar_train::model::appearance::take_diagonal_channels;
use travatar_train::model::encoder::{cross, kl_divergence, rotation_from_6d};
use travatar_train::model::layers::{grid_to_slab, slab_to_grid, voxels_rgba};
use travatar_train::model::*;

fn device() -> Device {
    Device::flex()
}

fn randn<const D: usize>(shape: [usize; D], device: &Device) -> Tensor<D> {
    Tensor::random(shape, Distribution::Normal(0.0, 1.0), device)
}

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_to_vec::<f32>().unwrap()
}

/// max |a - b| / max |b|.
fn rel_err(a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len());
    let num = a
        .iter()
        .zip(b)
        .map(|(x, y)| (*x as f64 - *y as f64).abs())
        .fold(0.0, f64::max);
    let den = b.iter().map(|y| (*y as f64).abs()).fold(0.0, f64::max);
    num / den
}

fn inputs(cfg: &AvatarConfig, b: usize, device: &Device) -> AvatarInputs {
    AvatarInputs {
        view_frame: ViewFrame::World,
        views: randn([b, 3, cfg.encoder_res, cfg.encoder_res], device),
        light: LightInput::Grey(Tensor::random(
            [b, cfg.n_lights],
            Distribution::Uniform(0.0, 1.0),
            device,
        )),
        view_dir: randn([b, 3], device),
        eps: Some(randn([b, cfg.z_dim], device)),
    }
}

fn appearance(cfg: &AvatarConfig, device: &Device) -> AppearanceDecoder {
    AvatarModelConfig::from_avatar(cfg, 1)
        .unwrap()
        .appearance
        .init(device)
}

/// `f(z, a l1 + b l2, d)` against `a f(z, l1, d) + b f(z, l2, d)`.
fn linearity_error(dec: &AppearanceDecoder, cfg: &AvatarConfig, device: &Device) -> f64 {
    let bsz = 2;
    let z = randn([bsz, cfg.z_dim], device);
    let d = randn([bsz, 3], device);
    let l1 = Tensor::random([bsz, cfg.n_lights], Distribution::Uniform(0.0, 1.0), device);
    let l2 = Tensor::random([bsz, cfg.n_lights], Distribution::Uniform(0.0, 1.0), device);
    let (a, b) = (0.7, -1.3);
    let lhs = dec.forward(
        z.clone(),
        l1.clone().mul_scalar(a) + l2.clone().mul_scalar(b),
        d.clone(),
    );
    let rhs =
        dec.forward(z.clone(), l1, d.clone()).mul_scalar(a) + dec.forward(z, l2, d).mul_scalar(b);
    rel_err(&values(lhs), &values(rhs))
}

#[test]
fn appearance_decoder_is_linear_in_light() {
    let device = device();
    device.seed(1);
    for cfg in [AvatarConfig::tiny(), {
        let mut c = AvatarConfig::tiny();
        c.untied_bias = false;
        c.n_prim = 64;
        c
    }] {
        let dec = appearance(&cfg, &device);
        assert!(dec.is_linear_in_light());
        let err = linearity_error(&dec, &cfg, &device);
        eprintln!("linearity: relative error {err:.2e}");
        assert!(err < 1e-5, "relative error {err}");
        // Zero light gives exactly zero colour (no bias anywhere on the light path).
        let z = randn([1, cfg.z_dim], &device);
        let zero = dec.forward(
            z,
            Tensor::zeros([1, cfg.n_lights], &device),
            randn([1, 3], &device),
        );
        assert!(values(zero).iter().all(|v| *v == 0.0));
    }
}

#[test]
fn nl_variant_is_not_linear_in_light() {
    let device = device();
    device.seed(2);
    let mut cfg = AvatarConfig::tiny();
    cfg.appearance = AppearanceVariant::Nl;
    let dec = appearance(&cfg, &device);
    assert!(!dec.is_linear_in_light());
    let err = linearity_error(&dec, &cfg, &device);
    eprintln!("nl linearity: relative error {err:.2e}");
    assert!(
        err > 1e-2,
        "the nl decoder looks linear: relative error {err}"
    );
}

#[test]
fn colour_light_takes_channel_c_of_item_c() {
    let device = device();
    device.seed(3);
    let cfg = AvatarConfig::tiny();
    let dec = appearance(&cfg, &device);
    let v = cfg.voxels_per_prim();
    let z = randn([2, cfg.z_dim], &device);
    let d = randn([2, 3], &device);
    let l = Tensor::<3>::random(
        [2, 3, cfg.n_lights],
        Distribution::Uniform(0.0, 1.0),
        &device,
    );
    let got = values(dec.forward_rgb_light(z.clone(), l.clone(), d.clone()));
    for b in 0..2 {
        for c in 0..3 {
            let lc = l
                .clone()
                .narrow(0, b, 1)
                .narrow(1, c, 1)
                .reshape([1, cfg.n_lights]);
            let one = dec.forward(z.clone().narrow(0, b, 1), lc, d.clone().narrow(0, b, 1));
            let want = values(one.narrow(1, c * v, v));
            let per_item = 3 * v * cfg.n_prim;
            let start = b * per_item + c * v * cfg.n_prim;
            let err = rel_err(&got[start..start + v * cfg.n_prim], &want);
            assert!(err < 1e-6, "item {b} channel {c}: {err}");
        }
    }
    // The helper on a hand-made tensor: item 3b + c has value 10 (3b + c) + channel block.
    let data: Vec<f32> = (0..6 * 3).map(|i| (10 * (i / 3) + i % 3) as f32).collect();
    let t = Tensor::<4>::from_data(TensorData::new(data, [6, 3, 1, 1]), &device);
    assert_eq!(
        values(take_diagonal_channels(t)),
        [0.0, 11.0, 22.0, 30.0, 41.0, 52.0]
    );
}

#[test]
fn slab_layout_maps_to_voxels() {
    let device = device();
    let (c, m, k) = (3usize, 4usize, 2usize);
    let s = k * m;
    // slab value encodes (channel, row, col).
    let data: Vec<f32> = (0..c * m * s * s).map(|i| i as f32).collect();
    let slab = Tensor::<4>::from_data(TensorData::new(data, [1, c * m, s, s]), &device);
    let grid = slab_to_grid(slab.clone(), c, m);
    assert_eq!(grid.dims(), [1, c * m * m * m, k, k]);
    assert_eq!(values(grid_to_slab(grid.clone(), c, m)), values(slab));
    let g = values(grid);
    let v = m * m * m;
    for ch in 0..c {
        for z in 0..m {
            for y in 0..m {
                for x in 0..m {
                    for row in 0..k {
                        for col in 0..k {
                            let gi = (((ch * v + (z * m + y) * m + x) * k) + row) * k + col;
                            let (sc, sr, scol) = (ch * m + z, row * m + (m - 1 - y), col * m + x);
                            assert_eq!(g[gi], ((sc * s + sr) * s + scol) as f32);
                        }
                    }
                }
            }
        }
    }
    // Grid -> marcher voxels [n_prim][z][y][x][rgba].
    let n = k * k;
    let alpha = Tensor::<3>::from_data(
        TensorData::new((0..v * n).map(|i| 1000.0 + i as f32).collect(), [1, v, n]),
        &device,
    );
    let rgb = Tensor::<3>::from_data(
        TensorData::new((0..3 * v * n).map(|i| i as f32).collect(), [1, 3 * v, n]),
        &device,
    );
    let vox = values(voxels_rgba(alpha, rgb));
    assert_eq!(vox.len(), n * v * 4);
    for p in 0..n {
        for vi in 0..v {
            let o = (p * v + vi) * 4;
            for ch in 0..3 {
                assert_eq!(vox[o + ch], ((ch * v + vi) * n + p) as f32);
            }
            assert_eq!(vox[o + 3], 1000.0 + (vi * n + p) as f32);
        }
    }
}

fn check_shapes(cfg: &AvatarConfig, n_cameras: usize, b: usize) {
    let device = device();
    device.seed(4);
    let model = AvatarModelConfig::from_avatar(cfg, n_cameras)
        .unwrap()
        .init(&device);
    let out = model.forward(inputs(cfg, b, &device));
    let (n, v) = (cfg.n_prim, cfg.voxels_per_prim());
    assert_eq!(out.vertices.dims(), [b, cfg.n_mesh, 3]);
    assert_eq!(out.motion.rotation.dims(), [b, 3, 3]);
    assert_eq!(out.motion.translation.dims(), [b, 3]);
    assert_eq!(out.motion.mu.dims(), [b, cfg.z_dim]);
    assert_eq!(out.motion.logstd.dims(), [b, cfg.z_dim]);
    assert_eq!(out.z.dims(), [b, cfg.z_dim]);
    assert_eq!(out.transforms.dims(), [b, 9, n]);
    assert_eq!(out.opacity.dims(), [b, v, n]);
    assert_eq!(out.rgb.dims(), [b, 3 * v, n]);
    assert_eq!(out.voxels().dims(), [b, n * v, 4]);
    assert!(values(out.opacity.clone()).iter().all(|a| *a >= 0.0));
    assert!(values(out.rgb.clone()).iter().all(|a| a.is_finite()));
    // Decoder outputs in grid form.
    let k = cfg.prim_grid();
    assert_eq!(model.transform.forward(out.z.clone()).dims(), [b, 9, k, k]);
    assert_eq!(
        model.opacity.forward_slab(out.z.clone()).dims(),
        [b, cfg.m, k * cfg.m, k * cfg.m]
    );
    // Colour light, calibration and background.
    let l = Tensor::<3>::random(
        [b, 3, cfg.n_lights],
        Distribution::Uniform(0.0, 1.0),
        &device,
    );
    let (_, _, rgb) = model.decode(out.z, LightInput::Rgb(l), randn([b, 3], &device));
    assert_eq!(rgb.dims(), [b, 3 * v, n]);
    let cams = Tensor::<1, Int>::from_data(
        TensorData::new((0..b as i64).map(|i| i % n_cameras as i64).collect(), [b]),
        &device,
    );
    let px = randn([b, 7, 3], &device);
    assert_eq!(
        model.calibration.forward(px.clone(), cams.clone()).dims(),
        [b, 7, 3]
    );
    // Identity at initialisation.
    assert_eq!(
        values(model.calibration.forward(px.clone(), cams.clone())),
        values(px)
    );
    let bg = model
        .background
        .forward(cams, [cfg.image_height, cfg.image_width]);
    assert_eq!(bg.dims(), [b, 3, cfg.image_height, cfg.image_width]);
}

#[test]
fn shapes_tiny() {
    check_shapes(&AvatarConfig::tiny(), 3, 2);
    let mut nl = AvatarConfig::tiny();
    nl.appearance = AppearanceVariant::Nl;
    nl.untied_bias = false;
    check_shapes(&nl, 1, 1);
}

#[test]
fn shapes_small_forward_runs() {
    check_shapes(&AvatarConfig::small(), 4, 1);
}

#[test]
fn pose_application_with_a_known_rotation() {
    let device = device();
    // 90 degrees about z: x -> y, y -> -x.
    let r = Tensor::<3>::from_floats(
        [[[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]],
        &device,
    );
    let t = Tensor::<2>::from_floats([[0.5, -0.25, 2.0]], &device);
    let template =
        Tensor::<2>::from_floats([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 3.0]], &device);
    let dv = Tensor::<3>::from_floats(
        [[[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]],
        &device,
    );
    let v = values(apply_pose(template, dv, r, t));
    // (1,1,0) -> (-1,1,0); (0,2,0) -> (-2,0,0); (1,0,3) -> (0,1,3); plus t.
    let want = [-0.5, 0.75, 2.0, -1.5, -0.25, 2.0, 0.5, 0.75, 5.0];
    for (a, b) in v.iter().zip(want) {
        assert!((a - b).abs() < 1e-6, "{v:?}");
    }
    // Batched: a second item with the identity and no translation.
    let r2 = Tensor::<3>::from_floats(
        [
            [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
            [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        ],
        &device,
    );
    let tmpl = Tensor::<2>::from_floats([[1.0, 2.0, 3.0]], &device);
    let v = values(apply_pose(
        tmpl,
        Tensor::zeros([2, 1, 3], &device),
        r2,
        Tensor::zeros([2, 3], &device),
    ));
    assert_eq!(v, [-2.0, 1.0, 3.0, 1.0, 2.0, 3.0]);
}

#[test]
fn six_d_rotations_are_rotations() {
    let device = device();
    device.seed(5);
    let id = values(rotation_from_6d(Tensor::zeros([1, 6], &device)));
    assert_eq!(id, [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
    let r = rotation_from_6d(randn([8, 6], &device).mul_scalar(0.5));
    let rtr = values(r.clone().swap_dims(1, 2).matmul(r.clone()));
    for b in 0..8 {
        for i in 0..3 {
            for j in 0..3 {
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((rtr[b * 9 + i * 3 + j] - want).abs() < 1e-5);
            }
        }
    }
    // det = +1: c3 = c1 x c2 (columns).
    let rv = values(r);
    for b in 0..8 {
        let m = &rv[b * 9..b * 9 + 9];
        let det = m[0] * (m[4] * m[8] - m[5] * m[7]) - m[1] * (m[3] * m[8] - m[5] * m[6])
            + m[2] * (m[3] * m[7] - m[4] * m[6]);
        assert!((det - 1.0).abs() < 1e-5, "{det}");
    }
    let x = Tensor::<2>::from_floats([[1.0, 0.0, 0.0]], &device);
    let y = Tensor::<2>::from_floats([[0.0, 1.0, 0.0]], &device);
    assert_eq!(values(cross(x, y)), [0.0, 0.0, 1.0]);
}

#[test]
fn encoder_scaling_and_kl() {
    let device = device();
    device.seed(6);
    let cfg = AvatarConfig::tiny();
    let model = AvatarModelConfig::from_avatar(&cfg, 1)
        .unwrap()
        .init(&device);
    let mut inp = inputs(&cfg, 2, &device);
    inp.eps = None;
    let out = model.forward(inp);
    // Inference: z = mu.
    assert_eq!(values(out.z.clone()), values(out.motion.mu.clone()));
    // KL of N(0, 1) is 0; of mu = 1, sigma = 1 it is 0.5.
    let zeros = Tensor::<2>::zeros([2, 4], &device);
    assert!(values(kl_divergence(zeros.clone(), zeros.clone()))[0].abs() < 1e-7);
    let kl = values(kl_divergence(Tensor::ones([2, 4], &device), zeros))[0];
    assert!((kl - 0.5).abs() < 1e-6);
}

#[test]
fn calibration_keeps_the_reference_camera_fixed() {
    let device = Device::flex().autodiff();
    let cal = ColorCalibrationConfig::new(3)
        .with_reference(1)
        .init(&device);
    let cams = Tensor::<1, Int>::from_data(TensorData::new(vec![0i64, 1, 2], [3]), &device);
    let px = Tensor::<3>::ones([3, 2, 3], &device);
    let loss = cal.forward(px, cams).sum();
    let grads = loss.backward();
    let g = values(cal.gain.grad(&grads).unwrap());
    let gb = values(cal.bias.grad(&grads).unwrap());
    assert_eq!(&g[3..6], [0.0, 0.0, 0.0]);
    assert_eq!(&gb[3..6], [0.0, 0.0, 0.0]);
    assert_eq!(&g[0..3], [2.0, 2.0, 2.0]);
    assert_eq!(&gb[6..9], [2.0, 2.0, 2.0]);
}

#[test]
fn model_config_rejects_bad_values() {
    let mut c = AvatarConfig::tiny();
    c.n_prim = 15;
    let e = AvatarModelConfig::from_avatar(&c, 2)
        .unwrap_err()
        .to_string();
    assert!(e.contains("n_prim = 15 is not a square"), "{e}");
    let e = AvatarModelConfig::from_avatar(&AvatarConfig::tiny(), 0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("no cameras"), "{e}");
    // The paper's sizes map onto the networks (config only: not initialised).
    let paper = AvatarModelConfig::from_avatar(&AvatarConfig::paper(), 24).unwrap();
    assert_eq!(paper.appearance.grid * paper.appearance.m, 1024);
    assert_eq!(paper.transform.grid, 128);
    assert_eq!(paper.appearance.n_lights, 356);
    assert_eq!(paper.encoder.z_dim, 256);
    // The burn configs serialise (burn's Config derive) and round-trip.
    let cfg = AvatarModelConfig::from_avatar(&AvatarConfig::tiny(), 2).unwrap();
    let s = serde_json::to_string(&cfg).unwrap();
    let back: AvatarModelConfig = serde_json::from_str(&s).unwrap();
    assert_eq!(back.appearance.n_lights, cfg.appearance.n_lights);
}

#[test]
fn a_head_frame_view_is_the_world_view_turned_by_the_encoders_rotation() {
    let device = device();
    let cfg = AvatarConfig::tiny();
    let model = AvatarModelConfig::from_avatar(&cfg, 1)
        .unwrap()
        .init(&device);
    let x = AvatarInputs {
        eps: None,
        ..inputs(&cfg, 2, &device)
    };
    let head = model.forward(AvatarInputs {
        view_frame: ViewFrame::Head,
        ..x.clone()
    });
    // R^T d per item, by hand, then given as a world-axes direction.
    let r = values(head.motion.rotation.clone());
    let d = values(x.view_dir.clone());
    let mut turned = Vec::new();
    for b in 0..2 {
        for j in 0..3 {
            turned.push(
                (0..3)
                    .map(|i| r[9 * b + 3 * i + j] * d[3 * b + i])
                    .sum::<f32>(),
            );
        }
    }
    let world = model.forward(AvatarInputs {
        view_frame: ViewFrame::World,
        view_dir: Tensor::from_data(TensorData::new(turned, [2, 3]), &device),
        ..x.clone()
    });
    let (a, b) = (values(head.rgb), values(world.rgb));
    assert!(rel_err(&a, &b) < 1e-5, "{}", rel_err(&a, &b));
    // The encoder's rotation is not the identity, so the frame matters.
    let plain = model.forward(x);
    assert!(rel_err(&values(plain.rgb), &b) > 1e-4);
}

/// The transform decoder's output of every `z` starts at the base-scale
/// factors it is given (channels 6..9 = ln f / 0.01, the others 0), through
/// the last stage's untied bias (8 x 8 grid) or the linear layer's (4 x 4);
/// tied biases cannot hold them.
#[test]
fn the_base_scale_factors_start_in_the_transform_decoders_bias() {
    use travatar_train::train::model_init::{init_base_scale, zero_pose_head};
    let device = device().autodiff();
    device.seed(9);
    for k in [4, 8] {
        let mut cfg = AvatarConfig::tiny();
        cfg.n_prim = k * k;
        let n = cfg.n_prim;
        let model = zero_pose_head(
            AvatarModelConfig::from_avatar(&cfg, 1)
                .unwrap()
                .init(&device),
        );
        let factors: Vec<glam::Vec3> = (0..n)
            .map(|p| {
                let t = p as f32 / n as f32;
                glam::Vec3::new(0.25 + 3.75 * t, 1.0 / (0.5 + t), 1.3)
            })
            .collect();
        let model = init_base_scale(model, &factors).unwrap();
        let out = values(model.transform.forward(randn([2, cfg.z_dim], &device)));
        for item in 0..2 {
            let o = &out[item * 9 * n..(item + 1) * 9 * n];
            assert!(o[..6 * n].iter().all(|v| *v == 0.0), "k = {k}");
            for (p, f) in factors.iter().enumerate() {
                for axis in 0..3 {
                    let got = o[(6 + axis) * n + p];
                    let want = 100.0 * f[axis].ln();
                    assert!(
                        (got - want).abs() < 1e-3,
                        "k = {k}, {p}, {axis}: {got} vs {want}"
                    );
                }
            }
        }
        // The factors must be one per primitive.
        let again = zero_pose_head(
            AvatarModelConfig::from_avatar(&cfg, 1)
                .unwrap()
                .init(&device),
        );
        let e = init_base_scale(again, &factors[1..])
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains(&format!("expected 9 x {}", n - 1)), "{e}");
    }
    let mut tied = AvatarConfig::tiny();
    tied.n_prim = 64;
    tied.untied_bias = false;
    let model = AvatarModelConfig::from_avatar(&tied, 1)
        .unwrap()
        .init(&device);
    let e = init_base_scale(model, &[glam::Vec3::ONE; 64])
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("untied"), "{e}");
}

/// `forward_views` decodes each frame once and renders it for each of its
/// views: its outputs and the gradients they send back to the frame's
/// encoder views are those of `forward` on the frame's inputs repeated per
/// image.
#[test]
fn several_views_of_a_frame_share_its_decode() {
    let device = device().autodiff();
    device.seed(4);
    let cfg = AvatarConfig::tiny();
    let model = AvatarModelConfig::from_avatar(&cfg, 1)
        .unwrap()
        .init(&device);
    let (f, v) = (2, 3);
    let res = cfg.encoder_res;
    let per_image = inputs(&cfg, f * v, &device);
    let views = randn([f, 3, res, res], &device).require_grad();
    let eps = randn([f, cfg.z_dim], &device);
    let rows =
        || Tensor::<1, Int>::from_data(TensorData::new(vec![0i64, 0, 0, 1, 1, 1], [6]), &device);
    let shared = model.forward_views(
        AvatarInputs {
            view_frame: ViewFrame::Head,
            views: views.clone(),
            eps: Some(eps.clone()),
            ..per_image.clone()
        },
        v,
    );
    let each = model.forward(AvatarInputs {
        view_frame: ViewFrame::Head,
        views: views.clone().select(0, rows()),
        eps: Some(eps.select(0, rows())),
        ..per_image
    });
    let pairs = [
        (
            shared.vertices.clone().flatten::<1>(0, 2),
            each.vertices.clone().flatten::<1>(0, 2),
        ),
        (
            shared.transforms.clone().flatten(0, 2),
            each.transforms.clone().flatten(0, 2),
        ),
        (
            shared.opacity.clone().flatten(0, 2),
            each.opacity.clone().flatten(0, 2),
        ),
        (
            shared.rgb.clone().flatten(0, 2),
            each.rgb.clone().flatten(0, 2),
        ),
        (
            shared.motion.rotation.clone().flatten(0, 2),
            each.motion.rotation.clone().flatten(0, 2),
        ),
        (shared.z.clone().flatten(0, 1), each.z.clone().flatten(0, 1)),
        (
            shared.motion.mu.clone().flatten(0, 1),
            each.motion.mu.clone().flatten(0, 1),
        ),
    ];
    for (k, (a, b)) in pairs.into_iter().enumerate() {
        let (a, b) = (values(a), values(b));
        assert_eq!(a.len(), b.len(), "output {k}");
        assert!(rel_err(&a, &b) < 1e-6, "output {k}: {}", rel_err(&a, &b));
    }
    // The views of a frame share its geometry, not its colour.
    let opacity = values(shared.opacity.clone());
    let rgb = values(shared.rgb.clone());
    let (no, nc) = (opacity.len() / 6, rgb.len() / 6);
    assert_eq!(opacity[..no], opacity[no..2 * no]);
    assert_ne!(rgb[..nc], rgb[nc..2 * nc]);
    let loss = |o: &AvatarOutputs| {
        o.rgb.clone().sum() + o.opacity.clone().sum() + o.vertices.clone().sum()
    };
    let ga = values(views.grad(&loss(&shared).backward()).unwrap());
    let gb = values(views.grad(&loss(&each).backward()).unwrap());
    assert!(ga.iter().any(|g| *g != 0.0));
    assert!(rel_err(&ga, &gb) < 1e-5, "{}", rel_err(&ga, &gb));
}
