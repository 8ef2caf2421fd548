//! The regularisers of the transform decoder's output `[B, 9, n_prim]`
//! (channel-major: `dpos` 0..3, `drot` 3..6, `dscale` 6..9, the raw deltas
//! before MVP's 0.01 factors, as `AvatarOutputs::transforms` holds them):
//!
//! - `L_pR`, weight 10: the paper's `(1/N_prim) ||(T)_{R,t}||` "regularizes
//!   the predicted rotation and translation to be small", with the face mask
//!   giving facial primitives a higher weight. [`RtForm::MeanSquared`] (the
//!   default, MVP-style): `mean_batch (1/N) sum_k w_k (|dpos_k|^2 + |drot_k|^2)`;
//!   [`RtForm::Norm`] (the formula read literally, an unsquared norm):
//!   `mean_batch (1/N) sqrt(sum_k w_k (|dpos_k|^2 + |drot_k|^2))`.
//!   `w_k` is the face weight at the primitive's anchor on the template
//!   ([`primitive_face_weight`]) mapped by [`mask_weights`]; all 1 without one.
//! - `L_vol`, weight 0.01: MVP's volume prior `sum_k prod_i 1 / scale_{k,i}`
//!   with `scale = 2 floor(cbrt N) exp(0.01 dscale)`
//!   (`travatar_core::primitives::base_scale`), summed over the primitives as
//!   written ([`VolumeReduction::Sum`], the default) or averaged
//!   ([`VolumeReduction::Mean`]); the mean over the batch either way.

use burn::prelude::*;
use serde::{Deserialize, Serialize};
use travatar_core::primitives::compose::SCALE_DELTA_SCALE;
use travatar_core::primitives::{PrimitiveLayout, base_scale};
use travatar_core::{Error, Result};

/// The form of the primitive R/t regulariser.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RtForm {
    /// Mean over primitives of the squared norm of `(dpos, drot)`.
    #[default]
    MeanSquared,
    /// The norm of all `(dpos, drot)` divided by the primitive count.
    Norm,
}

/// How the volume prior reduces over the primitives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum VolumeReduction {
    /// `sum_k` (MVP's formula).
    #[default]
    Sum,
    /// `mean_k`.
    Mean,
}

/// Configuration of the primitive R/t regulariser.
#[derive(Config, Debug)]
pub struct PrimitiveRtConfig {
    /// Its form.
    #[config(default = "RtForm::MeanSquared")]
    pub form: RtForm,
    /// Weight of a primitive on the face (face weight 1).
    #[config(default = 1.0)]
    pub face_weight: f64,
    /// Weight of the other primitives (face weight 0).
    #[config(default = 0.1)]
    pub rest_weight: f64,
}

/// Per-vertex (or per-primitive) loss weights from a face weight `m` in
/// `[0, 1]`: `rest + (face - rest) m` (the paper: "higher weights ... on
/// facial regions compared to non-facial parts").
pub fn mask_weights(mask: &[f32], face: f32, rest: f32) -> Vec<f32> {
    mask.iter().map(|m| rest + (face - rest) * m).collect()
}

/// The template's per-vertex face weight at each primitive's anchor
/// (barycentric interpolation on its triangle), `n_prim` values.
pub fn primitive_face_weight(layout: &PrimitiveLayout, vertex_mask: &[f32]) -> Result<Vec<f32>> {
    if vertex_mask.len() != layout.n_vertices() {
        return Err(Error::invalid(format!(
            "primitive face weight: {} values, the layout's mesh has {} vertices",
            vertex_mask.len(),
            layout.n_vertices()
        )));
    }
    Ok(layout
        .anchors()
        .iter()
        .map(|a| {
            let [i, j, k] = a.vertices.map(|v| vertex_mask[v as usize]);
            a.barycentric.x * i + a.barycentric.y * j + a.barycentric.z * k
        })
        .collect())
}

fn check(transforms: &Tensor<3>) -> [usize; 3] {
    let dims = transforms.dims();
    assert_eq!(
        dims[1], 9,
        "transforms must be [B, 9, n_prim], got {dims:?}"
    );
    dims
}

/// `L_pR` of transforms `[B, 9, n_prim]` with optional per-primitive
/// weights `[n_prim]`, a scalar `[1]`; see the module docs.
pub fn primitive_rt_loss(
    transforms: Tensor<3>,
    weight: Option<Tensor<1>>,
    form: RtForm,
) -> Tensor<1> {
    let [b, _, n] = check(&transforms);
    // [B, n]: |dpos_k|^2 + |drot_k|^2.
    let sq = transforms.narrow(1, 0, 6).powi_scalar(2).sum_dim(1).reshape([b, n]);
    let sq = match weight {
        Some(w) => {
            assert_eq!(w.dims(), [n], "primitive_rt_loss: one weight per primitive");
            sq * w.reshape([1, n])
        }
        None => sq,
    };
    let per_item = sq.sum_dim(1); // [B, 1]
    let per_item = match form {
        RtForm::MeanSquared => per_item,
        // The epsilon keeps the gradient finite at zero deltas.
        RtForm::Norm => per_item.add_scalar(1e-12).sqrt(),
    };
    per_item.mean().div_scalar(n as f64)
}

/// `L_vol` of transforms `[B, 9, n_prim]`, a scalar `[1]`:
/// `prod_i 1 / scale_{k,i} = base^-3 exp(-0.01 sum_i dscale_{k,i})`.
pub fn volume_loss(transforms: Tensor<3>, reduction: VolumeReduction) -> Tensor<1> {
    let [b, _, n] = check(&transforms);
    let s0 = base_scale(n) as f64;
    let inv_vol = transforms
        .narrow(1, 6, 3)
        .sum_dim(1)
        .mul_scalar(-(SCALE_DELTA_SCALE as f64))
        .exp()
        .mul_scalar(s0.powi(-3)); // [B, 1, n]
    match reduction {
        VolumeReduction::Sum => inv_vol.sum().div_scalar(b as f64),
        VolumeReduction::Mean => inv_vol.mean(),
    }
}
