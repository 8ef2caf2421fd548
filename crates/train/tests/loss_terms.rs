//! The L1, R/t, volume and KL terms against naive computations, their
//! gradients, the mono (grey) handling and `total_loss`'s weighting.

use burn::prelude::*;
use burn::tensor::Distribution;
use travatar_core::config::{AvatarConfig, LossWeights};
use travatar_core::mesh::procedural;
use travatar_core::primitives::PrimitiveLayout;
use travatar_train::loss::*;
use travatar_train::model::{AvatarOutputs, MotionCode};

fn device() -> Device {
    Device::flex().autodiff()
}

fn randn<const D: usize>(shape: [usize; D], device: &Device) -> Tensor<D> {
    Tensor::random(shape, Distribution::Normal(0.0, 1.0), device)
}

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_to_vec::<f32>().unwrap()
}

fn from_vec<const D: usize>(v: Vec<f32>, shape: [usize; D], device: &Device) -> Tensor<D> {
    Tensor::from_data(TensorData::new(v, shape), device)
}

fn close(a: f32, b: f32, tol: f32) -> bool {
    (a - b).abs() <= tol * (1.0 + b.abs())
}

/// Every value of a gradient is finite, and not all are zero.
fn assert_grad<const D: usize>(name: &str, g: Option<Tensor<D>>) {
    let g = values(g.unwrap_or_else(|| panic!("{name}: no gradient")));
    assert!(
        g.iter().all(|x| x.is_finite()),
        "{name}: non-finite gradient"
    );
    assert!(g.iter().any(|x| *x != 0.0), "{name}: zero gradient");
}

const LUMA: [f32; 3] = [0.2126, 0.7152, 0.0722];

#[test]
fn l1_matches_naive_with_mono_and_weights() {
    let d = device();
    let n = 7;
    let p = randn([n, 3], &d);
    let t = randn([n, 3], &d);
    let mono = [0.0f32, 1.0, 0.0, 1.0, 1.0, 0.0, 0.0];
    let w = [1.0f32, 0.5, 0.0, 2.0, 1.0, 0.25, 1.0];
    let (pv, tv) = (values(p.clone()), values(t.clone()));
    let grey = |v: &[f32], i: usize| (0..3).map(|c| LUMA[c] * v[3 * i + c]).sum::<f32>();
    let mut num = 0.0;
    let mut plain = 0.0;
    for i in 0..n {
        for c in 0..3 {
            let (a, b) = if mono[i] == 1.0 {
                (grey(&pv, i), grey(&tv, i))
            } else {
                (pv[3 * i + c], tv[3 * i + c])
            };
            num += w[i] * (a - b).abs();
            plain += (pv[3 * i + c] - tv[3 * i + c]).abs();
        }
    }
    let naive = num / (3.0 * w.iter().sum::<f32>());
    let got = scalar(l1_loss(
        p.clone(),
        t.clone(),
        Some(from_vec(mono.to_vec(), [n], &d)),
        Some(from_vec(w.to_vec(), [n], &d)),
    ));
    assert!(close(got, naive, 1e-5), "{got} vs {naive}");
    let got = scalar(l1_loss(p.clone(), t.clone(), None, None));
    assert!(close(got, plain / (3 * n) as f32, 1e-5));
    // A zero mask gives zero, not NaN.
    let z = scalar(l1_loss(p, t, None, Some(Tensor::zeros([n], &d))));
    assert_eq!(z, 0.0);
}

#[test]
fn grey_conversion_and_mono_flags() {
    let d = device();
    let g = values(to_grey(from_vec(
        vec![1.0, 0.0, 0.0, 0.0, 2.0, 0.0],
        [2, 3],
        &d,
    )));
    assert!(close(g[0], 0.2126, 1e-6) && close(g[2], 0.2126, 1e-6));
    assert!(close(g[4], 2.0 * 0.7152, 1e-6));
    // A grey target replicated to RGB is its own grey (the weights sum to 1).
    let r = values(to_grey(from_vec(vec![0.3; 3], [1, 3], &d)));
    assert!(r.iter().all(|x| close(*x, 0.3, 1e-6)));
    let cams = Tensor::<1, Int>::from_data(TensorData::new(vec![2i64, 0, 1, 2], [4]), &d);
    assert_eq!(
        values(mono_per_ray(cams, &[false, true, true])),
        [1.0, 0.0, 1.0, 1.0]
    );
    // Images: item 1 grey, item 0 untouched.
    let img = randn([2, 3, 2, 2], &d);
    let out = values(grey_images(img.clone(), from_vec(vec![0.0, 1.0], [2], &d)));
    let iv = values(img);
    assert_eq!(out[..12], iv[..12]);
    for px in 0..4 {
        let y: f32 = (0..3).map(|c| LUMA[c] * iv[12 + c * 4 + px]).sum();
        for c in 0..3 {
            assert!(close(out[12 + c * 4 + px], y, 1e-5));
        }
    }
}

#[test]
fn l1_gradients_and_clipping() {
    let d = device();
    let p = randn([6, 3], &d).require_grad();
    let t = randn([6, 3], &d);
    let mono = Some(from_vec(vec![0.0, 1.0, 0.0, 1.0, 0.0, 1.0], [6], &d));
    let g = l1_loss(p.clone(), t, mono, None).backward();
    assert_grad("l1", p.grad(&g));
    // Clipped values carry no gradient.
    let x = from_vec(vec![-0.5, 0.5, 1.5], [3], &d).require_grad();
    let g = clip_rendered(x.clone(), 1.0).sum().backward();
    assert_eq!(values(x.grad(&g).unwrap()), [0.0, 1.0, 0.0]);
}

/// Sum over primitives of w_k (|dpos|^2 + |drot|^2), per item.
fn naive_rt(tv: &[f32], b: usize, n: usize, w: &[f32]) -> Vec<f32> {
    (0..b)
        .map(|i| {
            (0..n)
                .map(|k| w[k] * (0..6).map(|c| tv[(i * 9 + c) * n + k].powi(2)).sum::<f32>())
                .sum()
        })
        .collect()
}

#[test]
fn primitive_rt_matches_naive() {
    let d = device();
    let (b, n) = (2, 16);
    let t = randn([b, 9, n], &d);
    let tv = values(t.clone());
    let w: Vec<f32> = (0..n).map(|k| 0.1 + 0.05 * k as f32).collect();
    let per = naive_rt(&tv, b, n, &w);
    let ms = per.iter().sum::<f32>() / (b * n) as f32;
    let norm = per.iter().map(|x| x.sqrt()).sum::<f32>() / (b * n) as f32;
    let wt = from_vec(w.clone(), [n], &d);
    let got = scalar(primitive_rt_loss(
        t.clone(),
        Some(wt.clone()),
        RtForm::MeanSquared,
    ));
    assert!(close(got, ms, 1e-5), "{got} vs {ms}");
    let got = scalar(primitive_rt_loss(t.clone(), Some(wt), RtForm::Norm));
    assert!(close(got, norm, 1e-5), "{got} vs {norm}");
    let ones = naive_rt(&tv, b, n, &vec![1.0; n]).iter().sum::<f32>() / (b * n) as f32;
    let got = scalar(primitive_rt_loss(t, None, RtForm::MeanSquared));
    assert!(close(got, ones, 1e-5));
    // Scale deltas are not penalised.
    let mut only_scale = vec![0.0f32; b * 9 * n];
    for i in 0..b {
        for c in 6..9 {
            for k in 0..n {
                only_scale[(i * 9 + c) * n + k] = 3.0;
            }
        }
    }
    let z = scalar(primitive_rt_loss(
        from_vec(only_scale, [b, 9, n], &d),
        None,
        RtForm::MeanSquared,
    ));
    assert_eq!(z, 0.0);
}

#[test]
fn volume_matches_naive_product_of_inverse_scales() {
    let d = device();
    let (b, n) = (2, 64);
    let t = randn([b, 9, n], &d).mul_scalar(10.0);
    let tv = values(t.clone());
    // scale = 2 floor(cbrt 64) exp(0.01 dscale) = 8 exp(0.01 dscale).
    let mut sum = 0.0f64;
    for i in 0..b {
        for k in 0..n {
            let mut prod = 1.0f64;
            for c in 6..9 {
                let s = 8.0 * (0.01 * tv[(i * 9 + c) * n + k] as f64).exp();
                prod *= 1.0 / s;
            }
            sum += prod;
        }
    }
    let got = scalar(volume_loss(t.clone(), VolumeReduction::Sum)) as f64;
    let want = sum / b as f64;
    assert!((got - want).abs() < 1e-5 * want, "{got} vs {want}");
    let got = scalar(volume_loss(t, VolumeReduction::Mean)) as f64;
    let want = sum / (b * n) as f64;
    assert!((got - want).abs() < 1e-5 * want, "{got} vs {want}");
}

#[test]
fn kld_matches_mvp_formula() {
    let d = device();
    let mu = randn([3, 5], &d);
    let ls = randn([3, 5], &d).mul_scalar(0.3);
    let (m, l) = (values(mu.clone()), values(ls.clone()));
    let want: f32 = m
        .iter()
        .zip(&l)
        .map(|(m, l)| -0.5 - l + 0.5 * m * m + 0.5 * (2.0 * l).exp())
        .sum::<f32>()
        / 15.0;
    let got = scalar(kld_loss(mu, ls));
    assert!(close(got, want, 1e-5), "{got} vs {want}");
    // Zero at the prior.
    assert!(
        scalar(kld_loss(
            Tensor::zeros([2, 4], &d),
            Tensor::zeros([2, 4], &d)
        ))
        .abs()
            < 1e-7
    );
}

#[test]
fn regulariser_gradients_are_finite() {
    let d = device();
    let t = randn([2, 9, 16], &d).require_grad();
    let w = Some(from_vec(vec![0.5; 16], [16], &d));
    for form in [RtForm::MeanSquared, RtForm::Norm] {
        let g = primitive_rt_loss(t.clone(), w.clone(), form).backward();
        assert_grad("prim_rt", t.grad(&g));
    }
    // The norm form at exactly zero deltas stays finite.
    let z = Tensor::<3>::zeros([1, 9, 16], &d).require_grad();
    let g = primitive_rt_loss(z.clone(), None, RtForm::Norm).backward();
    assert!(values(z.grad(&g).unwrap()).iter().all(|x| x.is_finite()));
    let g = volume_loss(t.clone(), VolumeReduction::Sum).backward();
    assert_grad("volume", t.grad(&g));
    let mu = randn([2, 4], &d).require_grad();
    let ls = randn([2, 4], &d).require_grad();
    let g = kld_loss(mu.clone(), ls.clone()).backward();
    assert_grad("kld mu", mu.grad(&g));
    assert_grad("kld logstd", ls.grad(&g));
}

#[test]
fn face_weights_of_primitives() {
    let m = procedural::head(12, 16);
    let layout = PrimitiveLayout::new(&m, 8).unwrap();
    let mask = m.face_weight.clone().unwrap();
    let pw = primitive_face_weight(&layout, &mask).unwrap();
    assert_eq!(pw.len(), 64);
    assert!(pw.iter().all(|w| (0.0..=1.0).contains(w)));
    assert!(pw.iter().any(|w| *w > 0.5) && pw.iter().any(|w| *w < 0.5));
    let ones = primitive_face_weight(&layout, &vec![1.0; m.n_vertices()]).unwrap();
    assert!(ones.iter().all(|w| close(*w, 1.0, 1e-6)));
    assert!(primitive_face_weight(&layout, &[1.0]).is_err());
    assert_eq!(mask_weights(&[0.0, 1.0, 0.5], 1.0, 0.1), [0.1, 1.0, 0.55]);
}

fn outputs(cfg: &AvatarConfig, b: usize, d: &Device) -> AvatarOutputs {
    let n = cfg.n_prim;
    AvatarOutputs {
        vertices: randn([b, cfg.n_mesh, 3], d),
        motion: MotionCode {
            rotation: Tensor::<2>::eye(3, d)
                .unsqueeze_dim::<3>(0)
                .repeat_dim(0, b),
            translation: randn([b, 3], d),
            mu: randn([b, cfg.z_dim], d).require_grad(),
            logstd: randn([b, cfg.z_dim], d).mul_scalar(0.1).require_grad(),
        },
        z: randn([b, cfg.z_dim], d),
        transforms: randn([b, 9, n], d).require_grad(),
        opacity: randn([b, cfg.voxels_per_prim(), n], d),
        rgb: randn([b, 3 * cfg.voxels_per_prim(), n], d),
    }
}

#[test]
fn total_applies_the_config_weights_and_skips_zero_ones() {
    let d = device();
    let cfg = AvatarConfig::tiny();
    let out = outputs(&cfg, 2, &d);
    let rays = RayPair {
        pred: randn([10, 3], &d).require_grad(),
        target: randn([10, 3], &d),
        mono: None,
        weight: None,
    };
    let set = LossSet {
        clip_max: None,
        ..LossSet::default()
    };
    let inputs = LossInputs {
        outputs: &out,
        rays: Some(rays.clone()),
        patches: None,
    };
    let w = cfg.loss;
    assert_eq!(w, LossWeights::with_known_poses());
    let terms = total_loss(&w, &set, None, inputs.clone());
    // Computed terms: l1, prim_rt, volume, kld; VGG, GAN and Laplacian lack
    // their inputs.
    let l1 = scalar(l1_loss(rays.pred.clone(), rays.target.clone(), None, None));
    let rt = scalar(primitive_rt_loss(
        out.transforms.clone(),
        None,
        RtForm::MeanSquared,
    ));
    let vol = scalar(volume_loss(out.transforms.clone(), VolumeReduction::Sum));
    let kl = scalar(kld_loss(out.motion.mu.clone(), out.motion.logstd.clone()));
    assert_eq!(terms.l1, Some(l1));
    assert_eq!(terms.prim_rt, Some(rt));
    assert_eq!(terms.volume, Some(vol));
    assert_eq!(terms.kld, Some(kl));
    assert_eq!((terms.vgg, terms.gan, terms.laplacian), (None, None, None));
    let want = l1 + 10.0 * rt + 0.01 * vol + 0.001 * kl;
    assert!(close(terms.total_value, want, 1e-5));
    assert!(close(scalar(terms.total.clone()), want, 1e-5));
    assert_eq!(terms.named().len(), 4);
    // The gradient of the total w.r.t. the transforms is 10 dL_pR + 0.01 dL_vol.
    let g = terms.total.backward();
    let gt = values(out.transforms.grad(&g).unwrap());
    let g_rt = primitive_rt_loss(out.transforms.clone(), None, RtForm::MeanSquared)
        .mul_scalar(10.0)
        + volume_loss(out.transforms.clone(), VolumeReduction::Sum).mul_scalar(0.01);
    let gw = values(out.transforms.grad(&g_rt.backward()).unwrap());
    for (a, b) in gt.iter().zip(&gw) {
        assert!((a - b).abs() < 1e-6);
    }
    assert_grad("total -> rays", rays.pred.grad(&g));

    // Zero weights: not computed.
    let mut w0 = w;
    w0.prim_rt = 0.0;
    w0.kld = 0.0;
    let t0 = total_loss(&w0, &set, None, inputs.clone());
    assert_eq!((t0.prim_rt, t0.kld), (None, None));
    assert!(close(t0.total_value, l1 + 0.01 * vol, 1e-5));
    // Everything off: zero total.
    let off = LossWeights {
        l1: 0.0,
        vgg: 0.0,
        gan: 0.0,
        laplacian: 0.0,
        prim_rt: 0.0,
        volume: 0.0,
        kld: 0.0,
        pose: 0.0,
        positivity: 0.0,
    };
    let t = total_loss(&off, &set, None, inputs);
    assert!(t.named().is_empty() && t.total_value == 0.0);
}

#[test]
fn total_clips_rendered_rays() {
    let d = device();
    let cfg = AvatarConfig::tiny();
    let out = outputs(&cfg, 1, &d);
    let pred = from_vec(vec![2.0, 2.0, 2.0], [1, 3], &d);
    let target = from_vec(vec![1.0, 1.0, 1.0], [1, 3], &d);
    let only_l1 = LossWeights {
        l1: 1.0,
        vgg: 0.0,
        gan: 0.0,
        laplacian: 0.0,
        prim_rt: 0.0,
        volume: 0.0,
        kld: 0.0,
        pose: 0.0,
        positivity: 0.0,
    };
    let inputs = |p: Tensor<2>| LossInputs {
        outputs: &out,
        rays: Some(RayPair {
            pred: p,
            target: target.clone(),
            mono: None,
            weight: None,
        }),
        patches: None,
    };
    let t = total_loss(&only_l1, &LossSet::default(), None, inputs(pred.clone()));
    assert_eq!(t.l1, Some(0.0));
    let no_clip = LossSet {
        clip_max: None,
        ..LossSet::default()
    };
    let t = total_loss(&only_l1, &no_clip, None, inputs(pred));
    assert_eq!(t.l1, Some(1.0));
}
