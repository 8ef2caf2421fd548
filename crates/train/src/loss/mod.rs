//! The training losses of TRAvatar (paper section 4.4, appendix table A1;
//! DESIGN.md "Model"), one small module per term:
//!
//! | term | module | weight (paper) | on |
//! |---|---|---|---|
//! | L1 photometric (MAE), grey for monochrome cameras | [`photometric`] | 1 | sampled rays `[N, 3]` |
//! | VGG-16 perceptual | [`vgg`] (weights: [`crate::io`]) | 0.1 | image patches `[B, 3, H, W]` |
//! | adversarial (LSGAN, PatchGAN discriminator) | [`gan`] | 0.005 | image patches |
//! | expression-aware Laplacian | [`laplacian`] | 0.01 | the base mesh |
//! | primitive rotation / translation | [`primitive`] | 10 | transform decoder output |
//! | volume prior | [`primitive`] | 0.01 | transform decoder output |
//! | KL divergence | [`kld`] | 0.001 | encoder `mu`, `log sigma` |
//! | lighting consistency (`nl-lcl` only) | [`consistency`] | 1 | appearance slab |
//! | known head pose (not the paper's; datasets with poses) | `train::objective` | 100 | encoder pose |
//! | light positivity (not the paper's; `--weight positivity=1`) | [`positivity`] | 0 | appearance slab under single lights |
//!
//! Every term is a plain function (or a struct holding the constants it
//! precomputes) returning a scalar tensor `[1]` that gradients flow through.
//! [`total_loss`] applies [`travatar_core::config::LossWeights`] and skips (does
//! not compute) any term whose weight is zero; its [`LossTerms`] carries each
//! term's unweighted value as `f32` for logging and the weighted sum for
//! `backward`.

pub mod consistency;
pub mod gan;
pub mod kld;
pub mod laplacian;
pub mod photometric;
pub mod positivity;
pub mod primitive;
pub mod total;
pub mod vgg;

pub use consistency::lighting_consistency;
pub use gan::{
    GanKind, PatchDiscriminator, PatchDiscriminatorConfig, discriminator_loss, generator_loss,
};
pub use kld::kld_loss;
pub use laplacian::{LaplacianConfig, LaplacianLoss, ProjectionBasis, SparseRows, unpose};
pub use photometric::{clip_rendered, grey_images, l1_loss, mono_per_ray, to_grey};
pub use positivity::light_positivity;
pub use primitive::{
    PrimitiveRtConfig, RtForm, VolumeReduction, mask_weights, primitive_face_weight,
    primitive_rt_loss, volume_loss,
};
pub use total::{LossInputs, LossSet, LossTerms, PatchPair, RayPair, total_loss};
pub use vgg::{Vgg16, VggLoss, VggLossConfig};

use burn::prelude::*;

/// The value of a scalar tensor `[1]` (or the first element of any tensor)
/// as `f32`, for logging. This synchronises with the device.
pub fn scalar<const D: usize>(t: Tensor<D>) -> f32 {
    t.into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .ok()
        .and_then(|v| v.first().copied())
        .unwrap_or(f32::NAN)
}
