//! The PatchGAN discriminator and the GAN losses: shapes, the formulas
//! against the logits, gradients, and one discriminator step lowering its
//! loss on a fixed real/fake pair.

use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use burn::tensor::Distribution;
use travatar_train::loss::*;

fn device() -> Device {
    Device::flex().autodiff()
}

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_to_vec::<f32>().unwrap()
}

fn softplus(x: f32) -> f32 {
    (1.0 + x.exp()).ln()
}

fn small() -> PatchDiscriminatorConfig {
    PatchDiscriminatorConfig::new().with_width(8)
}

#[test]
fn shapes_and_formulas() {
    let d = device();
    let disc = small().init(&d);
    // 5 convolutions: 3 strided, one s1 stage, one s1 to the logit.
    assert_eq!(disc.convs.len(), 5);
    let x = Tensor::<4>::random([2, 3, 32, 32], Distribution::Uniform(0.0, 1.0), &d);
    let y = Tensor::<4>::random([2, 3, 32, 32], Distribution::Uniform(0.0, 1.0), &d);
    let dx = disc.forward(x.clone());
    assert_eq!(dx.dims(), [2, 1, 2, 2]);
    let (lx, ly) = (values(dx), values(disc.forward(y.clone())));
    let mean = |v: Vec<f32>| v.iter().sum::<f32>() / v.len() as f32;
    let g = scalar(generator_loss(&disc, x.clone(), GanKind::Lsgan));
    let want = mean(lx.iter().map(|l| (l - 1.0).powi(2)).collect());
    assert!((g - want).abs() < 1e-5, "{g} vs {want}");
    let g = scalar(generator_loss(&disc, x.clone(), GanKind::NonSaturating));
    let want = mean(lx.iter().map(|l| softplus(-l)).collect());
    assert!((g - want).abs() < 1e-5, "{g} vs {want}");
    // real = y, fake = x.
    let dl = scalar(discriminator_loss(
        &disc,
        y.clone(),
        x.clone(),
        GanKind::Lsgan,
    ));
    let want = 0.5 * mean(ly.iter().map(|l| (l - 1.0).powi(2)).collect())
        + 0.5 * mean(lx.iter().map(|l| l * l).collect());
    assert!((dl - want).abs() < 1e-5, "{dl} vs {want}");
    let dl = scalar(discriminator_loss(&disc, y, x, GanKind::NonSaturating));
    let want = mean(ly.iter().map(|l| softplus(-l)).collect())
        + mean(lx.iter().map(|l| softplus(*l)).collect());
    assert!((dl - want).abs() < 1e-5, "{dl} vs {want}");
}

#[test]
fn generator_gradients_reach_the_fake_discriminator_ones_do_not() {
    let d = device();
    let disc = small().init(&d);
    let fake =
        Tensor::<4>::random([1, 3, 32, 32], Distribution::Uniform(0.0, 1.0), &d).require_grad();
    let real = Tensor::<4>::random([1, 3, 32, 32], Distribution::Uniform(0.0, 1.0), &d);
    for kind in [GanKind::Lsgan, GanKind::NonSaturating] {
        let g = generator_loss(&disc, fake.clone(), kind).backward();
        let gf = values(fake.grad(&g).expect("gradient to the fake"));
        assert!(gf.iter().all(|x| x.is_finite()) && gf.iter().any(|x| *x != 0.0));
        let g = discriminator_loss(&disc, real.clone(), fake.clone(), kind).backward();
        assert!(
            fake.grad(&g).is_none(),
            "the discriminator loss detaches the fake"
        );
        let gw = values(disc.convs[0].weight.grad(&g).expect("gradient to D"));
        assert!(gw.iter().all(|x| x.is_finite()) && gw.iter().any(|x| *x != 0.0));
    }
}

#[test]
fn one_discriminator_step_lowers_its_loss() {
    let d = device();
    let real = Tensor::<4>::random([2, 3, 32, 32], Distribution::Uniform(0.5, 1.0), &d);
    let fake = Tensor::<4>::random([2, 3, 32, 32], Distribution::Uniform(0.0, 0.5), &d);
    for kind in [GanKind::Lsgan, GanKind::NonSaturating] {
        let mut disc = small().init(&d);
        let mut optim = AdamConfig::new().init();
        let before = discriminator_loss(&disc, real.clone(), fake.clone(), kind);
        let b = scalar(before.clone());
        let grads = GradientsParams::from_grads(before.backward(), &disc);
        disc = optim.step(1e-3, disc, grads);
        let a = scalar(discriminator_loss(&disc, real.clone(), fake.clone(), kind));
        assert!(a < b, "{kind:?}: {b} -> {a}");
    }
}
