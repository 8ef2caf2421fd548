//! Appearance decoder (paper section 4.2): `(z, l, d) -> [B, 3 m^3, k, k]`,
//! the RGB of every voxel of every primitive, **strictly linear in the light
//! vector `l`**.
//!
//! With `n = log2(k m / 4)` stages and MVP's channel schedule `C_0 .. C_{n-1}`:
//!
//! ```text
//! non-linear branch (z, view direction d; biases, LeakyReLU(0.2)):
//!   F_nlin^0     = lrelu(Linear([z, d]) -> [C_0, 4, 4])
//!   F_nlin^{i+1} = lrelu(UpConv(F_nlin^i))                    i = 0 .. n-2
//! linear branch (l; no bias, no activation):
//!   F_lin^0      = Linear_nobias(l) -> [C_0, 4, 4]
//!   F_lin^{i+1}  = ConvT_nobias(F_lin^i * (F_nlin^i + 1))     i = 0 .. n-1
//! rgb slab       = s (0.25 F_lin^n + w A * mean(l))   [3 m, k m, k m]
//! ```
//!
//! `A` (`base`, one value per slab pixel and channel, starting at 1) is an
//! albedo-like term times the mean light intensity, and `s`
//! (`AvatarConfig::radiance_per_light`, measured from the capture) a
//! constant scale, and `w` the term's weight, which a new run fades to 0
//! (`crate::run::ambient`: the term answers every light vector of the same
//! total alike, an ambient shortcut): all keep the output linear in `l`
//! with no bias. They
//! make the avatar start lit with the capture's brightness rather than
//! black: with the branch's zero-mean initial output alone the render
//! started dark, and the fastest way down the photometric loss was then to
//! make the primitives transparent (measured: the small fit collapsed to an
//! empty render within 200 iterations). MVP's `relu(25 x + 100)` does the
//! same job for its non-linear decoder; the `nl` variant gets the same term
//! and scale so that both start alike.
//!
//! Every operation on the light path is linear in `l` (matrix products and
//! multiplication by features that do not depend on `l`), so
//! `f(z, a l1 + b l2, d) = a f(z, l1, d) + b f(z, l2, d)` for all real `a, b`.
//! For that reason the output has no activation (MVP's `relu(25 x + 100)`
//! would break it); radiance is clipped only where images are compared.
//!
//! The `nl` variant (the paper's NL ablation, [`AppearanceVariant::Nl`])
//! has no linear branch: `[z, d, l]` enters one MVP slab decoder
//! ([`super::layers::GridDecoder`]'s structure, LeakyReLU between stages).
//!
//! The slab `[3 m, k m, k m]` is reshaped by [`slab_to_grid`] (channel
//! `c m^3 + (z m + y) m + x`; the layout is documented in [`super::layers`]).

use burn::module::Param;
use burn::nn::conv::{ConvTranspose2d, ConvTranspose2dConfig};
use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::leaky_relu;
use travatar_core::config::AppearanceVariant;

use super::layers::{
    LEAKY_SLOPE, UpConv, UpConvConfig, slab_to_grid, stages_to, up_conv_initializer,
};

/// Length of the view direction input.
pub const VIEW_DIM: usize = 3;

/// The linear branch's output is scaled by this before `A mean(l)` is
/// added: MVP's `25 x + 100` ratio, so the starting texture is a modest
/// variation on the capture's mean radiance.
pub const LINEAR_BRANCH_SCALE: f32 = 0.25;

/// Configuration of [`AppearanceDecoder`].
#[derive(Config, Debug)]
pub struct AppearanceDecoderConfig {
    /// Expression code size.
    pub z_dim: usize,
    /// Light vector length (the rig's light count).
    pub n_lights: usize,
    /// Primitive grid side `k`, a power of two >= 4.
    pub grid: usize,
    /// Voxels per primitive side, a power of two.
    pub m: usize,
    /// Channels at the 4x4 start.
    pub width: usize,
    /// Smallest width of the schedule.
    pub min_width: usize,
    /// MVP's untied biases (non-linear layers only; the light branch has none).
    #[config(default = true)]
    pub untied_bias: bool,
    /// `Ours` (linear light branch) or `Nl` (light concatenated to the input).
    #[config(default = "AppearanceVariant::Ours")]
    pub variant: AppearanceVariant,
    /// `s`, the output scale (the capture's radiance per unit of mean light).
    #[config(default = 1.0)]
    pub radiance: f32,
}

/// The appearance decoder; see the module docs.
#[derive(Module, Debug)]
pub struct AppearanceDecoder {
    /// Input layer of the non-linear branch: `[z, d]` (ours) or `[z, d, l]` (nl).
    pub fc: Linear,
    /// Upsampling stages of the non-linear branch (`n - 1` for ours, `n` for nl).
    pub ups: Vec<UpConv>,
    /// Input layer of the linear branch (ours only), no bias.
    pub light_fc: Option<Linear>,
    /// Transposed convolutions of the linear branch (ours: `n`), no bias.
    pub light_ups: Vec<ConvTranspose2d>,
    /// Channels at 4x4.
    pub c0: usize,
    /// Voxels per side.
    pub m: usize,
    /// Light vector length.
    pub n_lights: usize,
    /// `A`, `[1, 3 m, k m, k m]`, starting at 1 (see the module docs).
    pub base: Param<Tensor<4>>,
    /// `s`, the constant output scale.
    pub radiance: f32,
    /// The weight of the `A mean(l)` term (1 at the start of a run; a run's
    /// `ambient_fade` sets it per iteration, `crate::run::ambient`).
    pub ambient: f32,
}

impl AppearanceDecoderConfig {
    /// Initialises the decoder.
    pub fn init(&self, device: &Device) -> AppearanceDecoder {
        let slab = self.grid * self.m;
        let n = stages_to(slab);
        assert!(
            n >= 1,
            "appearance slab side {slab} needs at least one stage"
        );
        let mut ch = travatar_core::config::decoder_widths(self.width, self.min_width, n);
        ch.push(3 * self.m);
        let c0 = ch[0];
        let base = Param::from_tensor(Tensor::ones([1, 3 * self.m, slab, slab], device));
        let up = |i: usize| {
            UpConvConfig::new([ch[i], ch[i + 1]], 8 << i)
                .with_untied(self.untied_bias)
                .init(device)
        };
        match self.variant {
            AppearanceVariant::Ours => AppearanceDecoder {
                fc: LinearConfig::new(self.z_dim + VIEW_DIM, c0 * 16).init(device),
                ups: (0..n - 1).map(up).collect(),
                light_fc: Some(
                    LinearConfig::new(self.n_lights, c0 * 16)
                        .with_bias(false)
                        .init(device),
                ),
                light_ups: (0..n)
                    .map(|i| {
                        ConvTranspose2dConfig::new([ch[i], ch[i + 1]], [4, 4])
                            .with_stride([2, 2])
                            .with_padding([1, 1])
                            .with_bias(false)
                            .with_initializer(up_conv_initializer(ch[i], 1.0))
                            .init(device)
                    })
                    .collect(),
                c0,
                m: self.m,
                n_lights: self.n_lights,
                base: base.clone(),
                radiance: self.radiance,
                ambient: 1.0,
            },
            AppearanceVariant::Nl => AppearanceDecoder {
                fc: LinearConfig::new(self.z_dim + VIEW_DIM + self.n_lights, c0 * 16).init(device),
                ups: (0..n).map(up).collect(),
                light_fc: None,
                light_ups: Vec::new(),
                c0,
                m: self.m,
                n_lights: self.n_lights,
                base: base.clone(),
                radiance: self.radiance,
                ambient: 1.0,
            },
        }
    }
}

impl AppearanceDecoder {
    /// Whether this is the paper's decoder (linear in the light).
    pub fn is_linear_in_light(&self) -> bool {
        self.light_fc.is_some()
    }

    /// `ambient * A * mean(l)`, `[B, 3 m, k m, k m]`.
    fn base_term(&self, light: Tensor<2>) -> Tensor<4> {
        let [b, _] = light.dims();
        let mean = light.mean_dim(1).reshape([b, 1, 1, 1]);
        self.base.val().mul_scalar(self.ambient) * mean
    }

    /// The RGB slab `[B, 3 m, k m, k m]` for `z [B, z_dim]`, the light vector
    /// `light [B, n_lights]` and the unit view direction `view [B, 3]`.
    pub fn forward_slab(&self, z: Tensor<2>, light: Tensor<2>, view: Tensor<2>) -> Tensor<4> {
        let [b, _] = z.dims();
        let [bl, nl] = light.dims();
        assert!(
            bl == b && nl == self.n_lights,
            "light vector is [{bl}, {nl}], expected [{b}, {}]",
            self.n_lights
        );
        let base = self.base_term(light.clone());
        let slab = match &self.light_fc {
            Some(light_fc) => {
                let x = Tensor::cat(vec![z, view], 1);
                let mut nlin =
                    leaky_relu(self.fc.forward(x).reshape([b, self.c0, 4, 4]), LEAKY_SLOPE);
                let mut lin = light_fc.forward(light).reshape([b, self.c0, 4, 4]);
                let n = self.light_ups.len();
                for (i, conv) in self.light_ups.iter().enumerate() {
                    lin = conv.forward(lin * nlin.clone().add_scalar(1.0));
                    if i + 1 < n {
                        nlin = leaky_relu(self.ups[i].forward(nlin), LEAKY_SLOPE);
                    }
                }
                lin.mul_scalar(LINEAR_BRANCH_SCALE)
            }
            None => {
                let x = Tensor::cat(vec![z, view, light], 1);
                let mut h = leaky_relu(self.fc.forward(x).reshape([b, self.c0, 4, 4]), LEAKY_SLOPE);
                let n = self.ups.len();
                for (i, up) in self.ups.iter().enumerate() {
                    h = up.forward(h);
                    if i + 1 < n {
                        h = leaky_relu(h, LEAKY_SLOPE);
                    }
                }
                h
            }
        };
        (slab + base).mul_scalar(self.radiance)
    }

    /// `[B, 3 m^3, k, k]`: channel `c m^3 + (z m + y) m + x` at `(row, col)`.
    pub fn forward(&self, z: Tensor<2>, light: Tensor<2>, view: Tensor<2>) -> Tensor<4> {
        slab_to_grid(self.forward_slab(z, light, view), 3, self.m)
    }

    /// Colour lighting (an environment map's `l_R, l_G, l_B`,
    /// `light_rgb [B, 3, n_lights]`): the decoder runs on the batch of 3B
    /// items `(z, l_c, d)` and channel `c` of item `c` is kept, giving
    /// `[B, 3 m^3, k, k]`. For the linear decoder this is exactly the response
    /// to a light whose channel `c` is `l_c`.
    pub fn forward_rgb_light(
        &self,
        z: Tensor<2>,
        light_rgb: Tensor<3>,
        view: Tensor<2>,
    ) -> Tensor<4> {
        let [b, zd] = z.dims();
        let [bl, three, nl] = light_rgb.dims();
        assert!(
            bl == b && three == 3,
            "colour light is [{bl}, {three}, {nl}], expected [{b}, 3, n_lights]"
        );
        let rep =
            |t: Tensor<2>, d: usize| t.unsqueeze_dim::<3>(1).repeat_dim(1, 3).reshape([3 * b, d]);
        let out = self.forward(
            rep(z, zd),
            light_rgb.reshape([3 * b, nl]),
            rep(view, VIEW_DIM),
        );
        take_diagonal_channels(out)
    }
}

/// `[3B, 3 V, k, k]` (item `3 b + c` lit by channel `c`) -> `[B, 3 V, k, k]`
/// keeping channel block `c` of item `3 b + c`.
pub fn take_diagonal_channels(out: Tensor<4>) -> Tensor<4> {
    let [b3, ch, k, k2] = out.dims();
    assert!(
        b3 % 3 == 0 && ch % 3 == 0,
        "take_diagonal_channels of {:?}",
        [b3, ch, k, k2]
    );
    let (b, v) = (b3 / 3, ch / 3);
    let out = out.reshape([b, 3, 3, v * k * k2]);
    let blocks = (0..3)
        .map(|c| out.clone().narrow(1, c, 1).narrow(2, c, 1))
        .collect();
    Tensor::cat(blocks, 2).reshape([b, ch, k, k2])
}
