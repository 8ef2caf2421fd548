//! Mesh decoder (paper section 4.1): a 3-layer MLP with LeakyReLU(0.2),
//! `z -> dv` (residual vertex positions, normalised model units), and the
//! pose application `v = R_head (v_template + dv) + t_head`.

use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::leaky_relu;

use super::layers::LEAKY_SLOPE;

/// The output layer's values are scaled by this to give `dv` (as MVP scales
/// its primitive deltas by 0.01). Measured reason: Adam's first steps move
/// every weight by about the learning rate, so an unscaled output layer of
/// `hidden` inputs moved vertices by up to `hidden x lr` model units a step
/// (33 mm at lr 1e-3) and the mesh tore apart when it started to learn.
pub const DV_SCALE: f32 = 0.01;

/// Configuration of [`MeshDecoder`].
#[derive(Config, Debug)]
pub struct MeshDecoderConfig {
    /// Expression code size.
    pub z_dim: usize,
    /// Hidden width of both hidden layers.
    pub hidden: usize,
    /// Template vertex count.
    pub n_mesh: usize,
}

/// `Linear(z, h) -> LeakyReLU -> Linear(h, h) -> LeakyReLU -> Linear(h, 3 n_mesh)`,
/// times [`DV_SCALE`].
#[derive(Module, Debug)]
pub struct MeshDecoder {
    /// First layer.
    pub fc1: Linear,
    /// Second layer.
    pub fc2: Linear,
    /// Output layer.
    pub fc3: Linear,
    /// Template vertex count.
    pub n_mesh: usize,
}

impl MeshDecoderConfig {
    /// Initialises the decoder.
    pub fn init(&self, device: &Device) -> MeshDecoder {
        MeshDecoder {
            fc1: LinearConfig::new(self.z_dim, self.hidden).init(device),
            fc2: LinearConfig::new(self.hidden, self.hidden).init(device),
            fc3: LinearConfig::new(self.hidden, 3 * self.n_mesh).init(device),
            n_mesh: self.n_mesh,
        }
    }
}

impl MeshDecoder {
    /// `z [B, z_dim] -> dv [B, n_mesh, 3]`.
    pub fn forward(&self, z: Tensor<2>) -> Tensor<3> {
        let [b, _] = z.dims();
        let h = leaky_relu(self.fc1.forward(z), LEAKY_SLOPE);
        let h = leaky_relu(self.fc2.forward(h), LEAKY_SLOPE);
        self.fc3
            .forward(h)
            .mul_scalar(DV_SCALE)
            .reshape([b, self.n_mesh, 3])
    }
}

/// `v = R (v_template + dv) + t` per batch item: `template [n, 3]`,
/// `dv [B, n, 3]`, `rotation [B, 3, 3]`, `translation [B, 3]` -> `[B, n, 3]`.
/// (Row vectors: `v^T = (v_template + dv)^T R^T + t^T`.)
pub fn apply_pose(
    template: Tensor<2>,
    dv: Tensor<3>,
    rotation: Tensor<3>,
    translation: Tensor<2>,
) -> Tensor<3> {
    let local = dv + template.unsqueeze_dim::<3>(0);
    local.matmul(rotation.swap_dims(1, 2)) + translation.unsqueeze_dim::<3>(1)
}
