//! The adversarial loss `L_GAN` (weight 0.005) with a PatchGAN discriminator
//! (Isola et al. 2017) on image patches `[B, C, H, W]`.
//!
//! Discriminator: Conv2d(k4, s2, p1) + LeakyReLU(0.2) with `width`
//! channels, `n_layers - 1` more such strided stages doubling the channels
//! (at most `8 width`), one Conv2d(k4, s1, p1) + LeakyReLU doubling again,
//! and a last Conv2d(k4, s1, p1) to one logit per patch: `[B, 1, h, w]`. With
//! `n_layers = 3` each logit sees 70 x 70 pixels. No normalisation layers
//! (batches of a few patches make batch statistics noisy).
//!
//! The objective is **LSGAN** (Mao et al. 2017) by default, as pix2pixHD uses:
//! `L_D = 0.5 mean (D(real) - 1)^2 + 0.5 mean D(fake)^2`,
//! `L_G = mean (D(fake) - 1)^2`. [`GanKind::NonSaturating`] gives the
//! original GAN's non-saturating form with softplus:
//! `L_D = mean softplus(-D(real)) + mean softplus(D(fake))`,
//! `L_G = mean softplus(-D(fake))`.
//!
//! Training alongside the avatar: each step, the trainer takes
//! [`generator_loss`] into the avatar's total loss (its gradients also reach
//! the discriminator's parameters; `GradientsParams::from_grads(grads,
//! &avatar)` keeps only the avatar's), then steps the discriminator's own
//! optimiser on [`discriminator_loss`], which detaches its inputs.

use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::PaddingConfig2d;
use burn::prelude::*;
use burn::tensor::activation::{leaky_relu, softplus};
use serde::{Deserialize, Serialize};

/// The GAN objective.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GanKind {
    /// Least squares GAN (targets 1 for real, 0 for fake).
    #[default]
    Lsgan,
    /// The non-saturating logistic GAN.
    NonSaturating,
}

/// Configuration of [`PatchDiscriminator`].
#[derive(Config, Debug)]
pub struct PatchDiscriminatorConfig {
    /// Input channels (3 for RGB patches).
    #[config(default = 3)]
    pub in_channels: usize,
    /// Channels of the first convolution.
    #[config(default = 64)]
    pub width: usize,
    /// Strided (downsampling) stages, at least 1.
    #[config(default = 3)]
    pub n_layers: usize,
    /// Negative slope of the LeakyReLUs.
    #[config(default = 0.2)]
    pub slope: f64,
}

/// A PatchGAN discriminator; see the module docs.
#[derive(Module, Debug)]
pub struct PatchDiscriminator {
    /// The convolutions; every one but the last is followed by a LeakyReLU.
    pub convs: Vec<Conv2d>,
    /// Negative slope of the LeakyReLUs.
    pub slope: f64,
}

fn conv(cin: usize, cout: usize, stride: usize, device: &Device) -> Conv2d {
    Conv2dConfig::new([cin, cout], [4, 4])
        .with_stride([stride, stride])
        .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
        .init(device)
}

impl PatchDiscriminatorConfig {
    /// Initialises the discriminator.
    pub fn init(&self, device: &Device) -> PatchDiscriminator {
        assert!(self.n_layers >= 1, "PatchGAN needs at least one strided layer");
        let mut convs = vec![conv(self.in_channels, self.width, 2, device)];
        let mut c = self.width;
        for i in 1..=self.n_layers {
            let next = self.width * (1 << i.min(3));
            let stride = if i < self.n_layers { 2 } else { 1 };
            convs.push(conv(c, next, stride, device));
            c = next;
        }
        convs.push(conv(c, 1, 1, device));
        PatchDiscriminator {
            convs,
            slope: self.slope,
        }
    }
}

impl PatchDiscriminator {
    /// Logits `[B, 1, h, w]` of patches `[B, C, H, W]` (`H, W >=
    /// 2^(n_layers + 1)`, e.g. 32 for 3 layers).
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let last = self.convs.len() - 1;
        let mut x = x;
        for (i, c) in self.convs.iter().enumerate() {
            x = c.forward(x);
            if i < last {
                x = leaky_relu(x, self.slope);
            }
        }
        x
    }
}

/// The generator's adversarial loss on rendered patches `fake` (gradients
/// flow to `fake`), a scalar `[1]`.
pub fn generator_loss(disc: &PatchDiscriminator, fake: Tensor<4>, kind: GanKind) -> Tensor<1> {
    let d = disc.forward(fake);
    match kind {
        GanKind::Lsgan => d.sub_scalar(1.0).powi_scalar(2).mean(),
        GanKind::NonSaturating => softplus(d.neg(), 1.0).mean(),
    }
}

/// The discriminator's loss on captured patches `real` and rendered ones
/// `fake` (both detached here: only the discriminator gets gradients), a
/// scalar `[1]`.
pub fn discriminator_loss(
    disc: &PatchDiscriminator,
    real: Tensor<4>,
    fake: Tensor<4>,
    kind: GanKind,
) -> Tensor<1> {
    let dr = disc.forward(real.detach());
    let df = disc.forward(fake.detach());
    match kind {
        GanKind::Lsgan => (dr.sub_scalar(1.0).powi_scalar(2).mean() + df.powi_scalar(2).mean())
            .mul_scalar(0.5),
        GanKind::NonSaturating => softplus(dr.neg(), 1.0).mean() + softplus(df, 1.0).mean(),
    }
}
