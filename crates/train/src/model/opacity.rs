//! Opacity decoder (paper section 4.1): `z -> [B, m^3, k, k]`, the voxel
//! densities of every primitive (non-negative: ReLU at the end, as MVP).
//!
//! MVP's slab decoder ([`GridDecoder`]) to a `[B, m, k m, k m]` slab (one
//! channel per z slice), then [`slab_to_grid`]: channel `(z m + y) m + x` at
//! pixel `(row, col)` is voxel `(x, y, z)` of primitive `row * k + col` (the
//! slab layout is documented in [`super::layers`]). Opacity does not see the
//! view direction or the light.

use burn::prelude::*;
use burn::tensor::activation::relu;

use super::layers::{GridDecoder, GridDecoderConfig, slab_to_grid};

/// Configuration of [`OpacityDecoder`].
#[derive(Config, Debug)]
pub struct OpacityDecoderConfig {
    /// Expression code size.
    pub z_dim: usize,
    /// Primitive grid side `k`, a power of two >= 4.
    pub grid: usize,
    /// Voxels per primitive side, a power of two.
    pub m: usize,
    /// Channels at the 4x4 start.
    pub width: usize,
    /// Smallest width of the schedule.
    pub min_width: usize,
    /// MVP's untied biases.
    #[config(default = true)]
    pub untied_bias: bool,
}

/// The opacity decoder; see the module docs.
#[derive(Module, Debug)]
pub struct OpacityDecoder {
    /// The slab decoder.
    pub net: GridDecoder,
    /// Voxels per side.
    pub m: usize,
}

impl OpacityDecoderConfig {
    /// Initialises the decoder.
    pub fn init(&self, device: &Device) -> OpacityDecoder {
        OpacityDecoder {
            net: GridDecoderConfig::new(
                self.z_dim,
                self.m,
                self.grid * self.m,
                self.width,
                self.min_width,
            )
            .with_untied_bias(self.untied_bias)
            .init(device),
            m: self.m,
        }
    }
}

impl OpacityDecoder {
    /// The raw slab `[B, m, k m, k m]` before the ReLU.
    pub fn forward_slab(&self, z: Tensor<2>) -> Tensor<4> {
        self.net.forward(z)
    }

    /// `z [B, z_dim] -> [B, m^3, k, k]`, non-negative.
    pub fn forward(&self, z: Tensor<2>) -> Tensor<4> {
        slab_to_grid(relu(self.forward_slab(z)), 1, self.m)
    }
}
