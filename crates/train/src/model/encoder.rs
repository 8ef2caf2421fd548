//! Motion encoder (paper section 4.1): three grey views (front, left, right)
//! to the head pose `R_head, t_head` and the Gaussian `N(mu, sigma^2)` of the
//! expression code.
//!
//! Each view goes through one shared trunk of Conv2d(k4, s2, p1) +
//! LeakyReLU(0.2) stages from `res x res` down to 4x4 (widths
//! `w, 2w, 4w, 8w, 8w, ...`); the three feature maps are concatenated and a
//! hidden `Linear` + LeakyReLU feeds three heads:
//!
//! - pose: 6 numbers of the continuous 6D rotation (Zhou et al. 2019: the
//!   first two columns of `R`, Gram-Schmidt) offset by the identity's so that
//!   a zero output is no rotation, and 3 of `t_head` (normalised model units);
//! - `mu` scaled by 0.1 and `log sigma` by 0.01 (MVP's constants).

use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{Linear, LinearConfig, PaddingConfig2d};
use burn::prelude::*;
use burn::tensor::activation::leaky_relu;

use super::layers::LEAKY_SLOPE;

/// MVP's scale of the encoder's `mu` output.
pub const MU_SCALE: f64 = 0.1;
/// MVP's scale of the encoder's `log sigma` output.
pub const LOGSTD_SCALE: f64 = 0.01;
/// Number of input views (front, left, right).
pub const N_VIEWS: usize = 3;

/// Configuration of [`MotionEncoder`].
#[derive(Config, Debug)]
pub struct MotionEncoderConfig {
    /// Expression code size.
    pub z_dim: usize,
    /// Side of the square grey input views, a power of two >= 8.
    pub res: usize,
    /// Channels of the first convolution.
    pub width: usize,
    /// Hidden width before the heads.
    pub hidden: usize,
}

/// The motion encoder; see the module docs.
#[derive(Module, Debug)]
pub struct MotionEncoder {
    /// Shared per-view convolution trunk.
    pub convs: Vec<Conv2d>,
    /// Concatenated features -> hidden.
    pub fc: Linear,
    /// Hidden -> 6D rotation + translation.
    pub pose: Linear,
    /// Hidden -> mu (before the 0.1 scale).
    pub mu: Linear,
    /// Hidden -> log sigma (before the 0.01 scale).
    pub logstd: Linear,
}

/// What [`MotionEncoder::forward`] gives.
#[derive(Debug, Clone)]
pub struct MotionCode {
    /// Head rotation `[B, 3, 3]` (a proper rotation).
    pub rotation: Tensor<3>,
    /// Head translation `[B, 3]`, normalised model units.
    pub translation: Tensor<2>,
    /// Mean of the expression code `[B, z_dim]`.
    pub mu: Tensor<2>,
    /// Log standard deviation `[B, z_dim]`.
    pub logstd: Tensor<2>,
}

impl MotionEncoderConfig {
    /// Initialises the encoder.
    pub fn init(&self, device: &Device) -> MotionEncoder {
        assert!(
            self.res >= 8 && self.res.is_power_of_two(),
            "encoder resolution {} is not a power of two >= 8",
            self.res
        );
        let stages = (self.res / 4).trailing_zeros() as usize;
        let mut c_in = 1;
        let mut convs = Vec::with_capacity(stages);
        for i in 0..stages {
            let c_out = self.width << i.min(3);
            convs.push(
                Conv2dConfig::new([c_in, c_out], [4, 4])
                    .with_stride([2, 2])
                    .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                    .init(device),
            );
            c_in = c_out;
        }
        MotionEncoder {
            convs,
            fc: LinearConfig::new(N_VIEWS * c_in * 16, self.hidden).init(device),
            pose: LinearConfig::new(self.hidden, 9).init(device),
            mu: LinearConfig::new(self.hidden, self.z_dim).init(device),
            logstd: LinearConfig::new(self.hidden, self.z_dim).init(device),
        }
    }
}

impl MotionEncoder {
    /// `views [B, 3, res, res]` (front, left, right; grey, normalised) to the
    /// pose and the expression code's Gaussian.
    pub fn forward(&self, views: Tensor<4>) -> MotionCode {
        let [b, v, h, w] = views.dims();
        assert_eq!(
            v, N_VIEWS,
            "the motion encoder takes {N_VIEWS} views, got {v}"
        );
        let mut x = views.reshape([b * v, 1, h, w]);
        for conv in &self.convs {
            x = leaky_relu(conv.forward(x), LEAKY_SLOPE);
        }
        let [_, c, fh, fw] = x.dims();
        let x = x.reshape([b, v * c * fh * fw]);
        let hid = leaky_relu(self.fc.forward(x), LEAKY_SLOPE);
        let pose = self.pose.forward(hid.clone());
        let rotation = rotation_from_6d(pose.clone().narrow(1, 0, 6));
        let translation = pose.narrow(1, 6, 3);
        MotionCode {
            rotation,
            translation,
            mu: self.mu.forward(hid.clone()).mul_scalar(MU_SCALE),
            logstd: self.logstd.forward(hid).mul_scalar(LOGSTD_SCALE),
        }
    }
}

/// `z = mu + exp(logstd) eps` (training, `eps ~ N(0, 1)` given by the caller so
/// that runs are reproducible) or `z = mu` (inference, `eps = None`).
pub fn reparameterize(mu: Tensor<2>, logstd: Tensor<2>, eps: Option<Tensor<2>>) -> Tensor<2> {
    match eps {
        Some(eps) => mu + logstd.exp() * eps,
        None => mu,
    }
}

/// MVP's KL divergence to `N(0, 1)`:
/// `mean(-0.5 - logstd + 0.5 mu^2 + 0.5 exp(2 logstd))`, a scalar `[1]`.
pub fn kl_divergence(mu: Tensor<2>, logstd: Tensor<2>) -> Tensor<1> {
    let e = logstd.clone().mul_scalar(2.0).exp().mul_scalar(0.5);
    (mu.powf_scalar(2.0).mul_scalar(0.5) - logstd + e)
        .add_scalar(-0.5)
        .mean()
}

/// Rotation `[B, 3, 3]` from the 6D representation `[B, 6]` (Zhou et al.):
/// the two 3-vectors are the identity's first two columns plus `x`, then
/// Gram-Schmidt: `c1 = a / |a|`, `c2 = normalise(b - (c1.b) c1)`,
/// `c3 = c1 x c2`; `R = [c1 c2 c3]` (columns). `x = 0` gives the identity.
pub fn rotation_from_6d(x: Tensor<2>) -> Tensor<3> {
    let [b, six] = x.dims();
    assert_eq!(six, 6, "6D rotation input must be [B, 6], got [{b}, {six}]");
    let device = x.device();
    let offset = Tensor::<2>::from_floats([[1.0, 0.0, 0.0, 0.0, 1.0, 0.0]], &device);
    let x = x + offset;
    let a = x.clone().narrow(1, 0, 3);
    let bv = x.narrow(1, 3, 3);
    let c1 = normalize(a);
    let dot = (c1.clone() * bv.clone()).sum_dim(1);
    let c2 = normalize(bv - c1.clone() * dot);
    let c3 = cross(c1.clone(), c2.clone());
    // Columns: R[:, i, j] = c_j[i].
    Tensor::stack::<3>(vec![c1, c2, c3], 2)
}

fn normalize(v: Tensor<2>) -> Tensor<2> {
    let n = v
        .clone()
        .powf_scalar(2.0)
        .sum_dim(1)
        .add_scalar(1e-12)
        .sqrt();
    v / n
}

/// Row-wise cross product of `[B, 3]` vectors.
pub fn cross(a: Tensor<2>, b: Tensor<2>) -> Tensor<2> {
    let c = |t: &Tensor<2>, i: usize| t.clone().narrow(1, i, 1);
    Tensor::cat(
        vec![
            c(&a, 1) * c(&b, 2) - c(&a, 2) * c(&b, 1),
            c(&a, 2) * c(&b, 0) - c(&a, 0) * c(&b, 2),
            c(&a, 0) * c(&b, 1) - c(&a, 1) * c(&b, 0),
        ],
        1,
    )
}
