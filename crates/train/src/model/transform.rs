//! Transform decoder (paper section 4.1): `z -> [B, 9, k, k]`, per primitive
//! the raw deltas of position (channels 0..3), rotation (axis-angle, 3..6)
//! and log scale (6..9) relative to the mesh's tangent frame, before MVP's
//! 0.01 factors (`travatar_core::primitives::compose_channels` reads this
//! channel-major layout; pixel `(row, col)` is primitive `row * k + col`).
//!
//! MVP's structure ([`GridDecoder`]): `Linear(z -> C0 4 4)`, then
//! `log2(k / 4)` ConvTranspose2d(k4, s2, p1) stages with LeakyReLU(0.2)
//! between them; no activation at the end (the paper's figure A1).

use burn::prelude::*;

use super::layers::{GridDecoder, GridDecoderConfig};

/// Output channels: dpos, drot, dscale.
pub const TRANSFORM_CHANNELS: usize = 9;

/// The primitives' base scale a new run starts from: the `dscale` channels'
/// untied bias at initialisation (the decoder's output is zero otherwise).
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    serde::Serialize,
    serde::Deserialize,
    clap::ValueEnum,
)]
#[serde(rename_all = "snake_case")]
pub enum BaseScale {
    /// MVP's one scale for all, `2 floor(cbrt N)` (runs written before the
    /// choice existed).
    #[default]
    Uniform,
    /// Shared out by the anchors' spacing on the template
    /// (`travatar_core::primitives::spacing`): denser texels, smaller boxes.
    Spacing,
}

impl BaseScale {
    /// The name `fit --base-scale` and run.json spell.
    pub fn name(self) -> &'static str {
        match self {
            BaseScale::Uniform => "uniform",
            BaseScale::Spacing => "spacing",
        }
    }
}

/// Configuration of [`TransformDecoder`].
#[derive(Config, Debug)]
pub struct TransformDecoderConfig {
    /// Expression code size.
    pub z_dim: usize,
    /// Primitive grid side `k` (`n_prim = k^2`), `4 * 2^n`.
    pub grid: usize,
    /// Channels at the 4x4 start.
    pub width: usize,
    /// Smallest width of the schedule.
    pub min_width: usize,
    /// MVP's untied biases.
    #[config(default = true)]
    pub untied_bias: bool,
}

/// The transform decoder; see the module docs.
#[derive(Module, Debug)]
pub struct TransformDecoder {
    /// The decoder network.
    pub net: GridDecoder,
}

impl TransformDecoderConfig {
    /// Initialises the decoder.
    pub fn init(&self, device: &Device) -> TransformDecoder {
        TransformDecoder {
            net: GridDecoderConfig::new(
                self.z_dim,
                TRANSFORM_CHANNELS,
                self.grid,
                self.width,
                self.min_width,
            )
            .with_untied_bias(self.untied_bias)
            .init(device),
        }
    }
}

impl TransformDecoder {
    /// `z [B, z_dim] -> [B, 9, k, k]`.
    pub fn forward(&self, z: Tensor<2>) -> Tensor<4> {
        self.net.forward(z)
    }
}
