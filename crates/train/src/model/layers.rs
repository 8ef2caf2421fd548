//! Building blocks shared by the decoders: MVP's upsampling layer
//! (ConvTranspose2d, kernel 4, stride 2, padding 1: exactly doubles the side)
//! with an optional untied (per channel and pixel) bias, the 4x4-to-grid
//! decoder, and MVP's slab <-> voxel reshapes.
//!
//! # Slab layout (opacity and appearance decoders)
//!
//! MVP decodes the voxels of all `n_prim = k^2` primitives as one image, the
//! *slab*, of `C m` channels and `(k m) x (k m)` pixels (`m` voxels per side,
//! `C` = 1 for opacity, 3 for RGB). Here:
//!
//! ```text
//! slab[b, c*m + z, row*m + (m-1-y), col*m + x] = voxel (x, y, z), channel c,
//!                                                 of primitive p = row*k + col
//! ```
//!
//! so each primitive is an `m x m` tile of the slab at its place on the UV grid
//! (primitive `p = row * k + col`, row 0 at the top of the texture image, as
//! `travatar_core::primitives::layout`), and each z slice is one channel. The
//! voxel `y` axis is the tangent frame's `b`, which points up the texture
//! image, so it runs *up* the tile (`m-1-y`); `x` (the tangent `t`, along `u`)
//! runs right. Neighbouring voxels of neighbouring primitives are then
//! neighbours in the slab where the UV chart is continuous.
//!
//! [`slab_to_grid`] turns the slab into the decoders' output layout
//! `[B, C m^3, k, k]`, channel `c m^3 + (z m + y) m + x` at pixel `(row, col)`;
//! [`voxels_rgba`] turns opacity and RGB in that layout into the reference
//! marcher's flat `[n_prim][z][y][x][rgba]` (see
//! `travatar_core::raymarch::sample`).

use burn::module::Param;
use burn::nn::conv::{ConvTranspose2d, ConvTranspose2dConfig};
use burn::nn::{Initializer, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::leaky_relu;

/// MVP's LeakyReLU slope.
pub const LEAKY_SLOPE: f64 = 0.2;

/// Number of stride-2 stages from 4x4 to `size x size` (`size = 4 * 2^n`).
///
/// # Panics
/// If `size` is not 4 times a power of two.
pub fn stages_to(size: usize) -> usize {
    assert!(
        size >= 4 && size.is_multiple_of(4) && (size / 4).is_power_of_two(),
        "decoder output side {size} is not 4 * 2^n"
    );
    (size / 4).trailing_zeros() as usize
}

/// Configuration of [`UpConv`].
#[derive(Config, Debug)]
pub struct UpConvConfig {
    /// Input and output channels.
    pub channels: [usize; 2],
    /// Output side (the input side is half of it); only used by the untied bias.
    pub out_size: usize,
    /// Whether the layer has a bias at all (`false` for the light branch).
    #[config(default = true)]
    pub bias: bool,
    /// MVP's untied bias: one per channel and output pixel (else one per channel).
    #[config(default = false)]
    pub untied: bool,
}

/// Weights of a ConvTranspose2d(kernel 4, stride 2, padding 1) from `c_in`
/// channels that keep the signal's scale times `gain`: each output pixel
/// sums `4 c_in` products (2 x 2 of the 16 taps), so the weights are
/// `N(0, gain^2 / (4 c_in))` (`gain` sqrt(2) before a LeakyReLU, as He; 1 on
/// the appearance decoder's linear branch). burn's default (Kaiming uniform
/// over all 16 taps, gain 1/sqrt(3)) shrinks the signal about 3.5x per
/// stage: through the linear branch's 6 to 8 stages its output started
/// 1e-3 to 1e-4 of its input and the colours did not learn.
pub fn up_conv_initializer(c_in: usize, gain: f64) -> Initializer {
    Initializer::Normal {
        mean: 0.0,
        std: gain / (4.0 * c_in as f64).sqrt(),
    }
}

/// ConvTranspose2d(kernel 4, stride 2, padding 1), `[B, C_in, s, s] ->
/// [B, C_out, 2s, 2s]`, with no, a per-channel or an untied per-pixel bias.
#[derive(Module, Debug)]
pub struct UpConv {
    /// The transposed convolution (with its per-channel bias when tied).
    pub conv: ConvTranspose2d,
    /// Untied bias `[C_out, 2s, 2s]`, zero-initialised.
    pub untied_bias: Option<Param<Tensor<3>>>,
}

impl UpConvConfig {
    /// Initialises the layer.
    pub fn init(&self, device: &Device) -> UpConv {
        let conv = ConvTranspose2dConfig::new(self.channels, [4, 4])
            .with_stride([2, 2])
            .with_padding([1, 1])
            .with_bias(self.bias && !self.untied)
            .with_initializer(up_conv_initializer(
                self.channels[0],
                std::f64::consts::SQRT_2,
            ))
            .init(device);
        let untied_bias = (self.bias && self.untied).then(|| {
            Initializer::Zeros.init([self.channels[1], self.out_size, self.out_size], device)
        });
        UpConv { conv, untied_bias }
    }
}

impl UpConv {
    /// `[B, C_in, s, s] -> [B, C_out, 2s, 2s]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let y = self.conv.forward(x);
        match &self.untied_bias {
            Some(b) => y + b.val().unsqueeze_dim::<4>(0),
            None => y,
        }
    }
}

/// Configuration of [`GridDecoder`].
#[derive(Config, Debug)]
pub struct GridDecoderConfig {
    /// Input vector length.
    pub d_input: usize,
    /// Output channels.
    pub out_channels: usize,
    /// Output side, `4 * 2^n`.
    pub out_size: usize,
    /// Channels at the 4x4 start.
    pub width: usize,
    /// Smallest width of the schedule.
    pub min_width: usize,
    /// Untied biases in the transposed convolutions.
    #[config(default = true)]
    pub untied_bias: bool,
}

/// MVP's decoder: `Linear(d_input -> C0 * 4 * 4)` + LeakyReLU(0.2), then
/// `n = log2(out_size / 4)` [`UpConv`]s with LeakyReLU(0.2) between them and
/// none after the last: `[B, d_input] -> [B, out_channels, out_size, out_size]`.
/// With `n = 0` the linear layer gives the output directly.
#[derive(Module, Debug)]
pub struct GridDecoder {
    /// The input layer.
    pub fc: Linear,
    /// The upsampling stages.
    pub ups: Vec<UpConv>,
    /// Channels of the linear layer's 4x4 output.
    pub c0: usize,
}

impl GridDecoderConfig {
    /// Initialises the decoder.
    pub fn init(&self, device: &Device) -> GridDecoder {
        let n = stages_to(self.out_size);
        let mut ch = travatar_core::config::decoder_widths(self.width, self.min_width, n);
        ch.push(self.out_channels);
        let c0 = ch[0];
        let fc = LinearConfig::new(self.d_input, c0 * 16).init(device);
        let ups = (0..n)
            .map(|i| {
                UpConvConfig::new([ch[i], ch[i + 1]], 8 << i)
                    .with_untied(self.untied_bias)
                    .init(device)
            })
            .collect();
        GridDecoder { fc, ups, c0 }
    }
}

impl GridDecoder {
    /// `[B, d_input] -> [B, out_channels, out_size, out_size]`, no final activation.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<4> {
        let [b, _] = x.dims();
        let h = self.fc.forward(x).reshape([b, self.c0, 4, 4]);
        let n = self.ups.len();
        if n == 0 {
            return h;
        }
        let mut h = leaky_relu(h, LEAKY_SLOPE);
        for (i, up) in self.ups.iter().enumerate() {
            h = up.forward(h);
            if i + 1 < n {
                h = leaky_relu(h, LEAKY_SLOPE);
            }
        }
        h
    }
}

/// MVP's slab `[B, C m, k m, k m]` to the grid layout `[B, C m^3, k, k]`
/// (module docs: channel `c m^3 + (z m + y) m + x` at pixel `(row, col)`).
pub fn slab_to_grid(slab: Tensor<4>, c: usize, m: usize) -> Tensor<4> {
    let [b, ch, h, w] = slab.dims();
    assert!(
        ch == c * m && h == w && h % m == 0,
        "slab {:?} is not [B, {c} x {m}, k {m}, k {m}]",
        [b, ch, h, w]
    );
    let k = h / m;
    slab.reshape([b, c, m, k, m, k, m]) // [b, c, z, row, m-1-y, col, x]
        .flip([4])
        .permute([0, 1, 2, 4, 6, 3, 5]) // [b, c, z, y, x, row, col]
        .reshape([b, c * m * m * m, k, k])
}

/// The inverse of [`slab_to_grid`].
pub fn grid_to_slab(grid: Tensor<4>, c: usize, m: usize) -> Tensor<4> {
    let [b, ch, k, k2] = grid.dims();
    assert!(
        ch == c * m * m * m && k == k2,
        "grid {:?} is not [B, {c} m^3, k, k]",
        [b, ch, k, k2]
    );
    grid.reshape([b, c, m, m, m, k, k]) // [b, c, z, y, x, row, col]
        .permute([0, 1, 2, 5, 3, 6, 4]) // [b, c, z, row, y, col, x]
        .flip([4])
        .reshape([b, c * m, k * m, k * m])
}

/// Opacity `[B, m^3, n_prim]` and RGB `[B, 3 m^3, n_prim]` (the grid layout
/// with the `k x k` pixels flattened, primitive fastest) to the marcher's
/// voxels `[B, n_prim * m^3, 4]`: row `p m^3 + (z m + y) m + x` holds
/// `(r, g, b, alpha)`, i.e. flattened it is `[n_prim][z][y][x][rgba]`.
pub fn voxels_rgba(opacity: Tensor<3>, rgb: Tensor<3>) -> Tensor<3> {
    let [b, v, n] = opacity.dims();
    assert_eq!(rgb.dims(), [b, 3 * v, n], "rgb and opacity disagree");
    let rgb = rgb.reshape([b, 3, v, n]).permute([0, 3, 2, 1]); // [b, p, voxel, c]
    let a = opacity.reshape([b, 1, v, n]).permute([0, 3, 2, 1]);
    Tensor::cat(vec![rgb, a], 3).reshape([b, n * v, 4])
}
