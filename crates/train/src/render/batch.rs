//! [`render_batch`]: the model's outputs to the recorded colour of every
//! sampled ray, end to end differentiable (decoders -> composition ->
//! marcher -> image formation).

use std::sync::Arc;

use burn::prelude::*;
use travatar_core::config::AvatarConfig;
use travatar_core::primitives::DposFrame;
use travatar_core::raymarch::{DEFAULT_DT, HeadPose, MarchOptions};

use super::compose::{LayoutTensors, Primitives, compose_posed};
use super::image::{ImageParams, form_image, normalise_target};
use super::march::{MarchScene, march};
use super::rays::RayBatch;
use crate::model::{AvatarModel, AvatarOutputs};

/// Options of [`render_batch`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderOptions {
    /// Step and volradius of the marcher.
    pub march: MarchOptions,
    /// The frame of the decoder's position deltas (MVP: the model's).
    pub dpos_frame: DposFrame,
}

impl RenderOptions {
    /// The options of `avatar`: its volradius, MVP's step, `dpos` in the
    /// model frame.
    pub fn from_avatar(avatar: &AvatarConfig) -> Self {
        RenderOptions {
            march: MarchOptions {
                volradius: avatar.volradius_mm,
                dt: DEFAULT_DT,
            },
            dpos_frame: DposFrame::Model,
        }
    }
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            march: MarchOptions::default(),
            dpos_frame: DposFrame::Model,
        }
    }
}

/// What [`render_batch`] gives, per image `b` and ray `r`.
#[derive(Clone, Debug)]
pub struct RenderedBatch {
    /// The predicted recorded value `[B, R, 3]`, the camera's normalised
    /// units, clamped to `[0, 1]` (see [`super::image`]).
    pub color: Tensor<3>,
    /// The targets in the same units `[B, R, 3]` (constants).
    pub target: Tensor<3>,
    /// Premultiplied avatar radiance `[B, R, 3]` as marched.
    pub rgb: Tensor<3>,
    /// Accumulated alpha `[B, R, 1]`.
    pub alpha: Tensor<3>,
    /// The posed primitives that were marched (for the priors).
    pub primitives: Primitives,
}

impl RenderedBatch {
    /// Mean absolute error between [`color`](Self::color) and
    /// [`target`](Self::target) (the paper's L1 term, unweighted).
    pub fn l1(&self) -> Tensor<1> {
        (self.color.clone() - self.target.clone()).abs().mean()
    }
}

/// Renders the sampled rays of `rays` (image `b` with item `b` of `out`):
/// composes the primitives from the posed mesh and the transform deltas with
/// the pose folded in ([`compose_posed`]), marches each item's rays with the
/// ray-march op under the identity pose (voxel RGB clamped at 0 first: the
/// appearance decoder has no output activation and the marcher takes only
/// non-negative radiance), and forms the images ([`form_image`]) over the
/// plates, or the model's learned background when the batch has none.
///
/// # Panics
/// If the batch sizes disagree, or the marcher rejects the volume.
pub fn render_batch(
    model: &AvatarModel,
    out: &AvatarOutputs,
    layout: &LayoutTensors,
    rays: &RayBatch,
    opts: &RenderOptions,
) -> RenderedBatch {
    let [b, n_mesh, _] = out.vertices.dims();
    assert_eq!(
        rays.batch_size(),
        b,
        "render batch: {} images for {b} model items",
        rays.batch_size()
    );
    assert_eq!(
        n_mesh, layout.n_vertices,
        "render batch: mesh and layout disagree"
    );
    let r = rays.rays_per_image;
    let device = out.vertices.device();
    let m = model.opacity.m;
    let prims = compose_posed(
        layout,
        out.vertices.clone(),
        out.motion.rotation.clone(),
        out.motion.translation.clone(),
        out.transforms.clone(),
        opts.dpos_frame,
    );
    let n = layout.n_prim;
    let voxels = out.voxels().clamp_min(0.0);
    let mut rgb = Vec::with_capacity(b);
    let mut alpha = Vec::with_capacity(b);
    for item in 0..b {
        let (p, q, s) = prims.item(item);
        let v = voxels.clone().narrow(0, item, 1).reshape([n, m * m * m, 4]);
        let scene = Arc::new(MarchScene {
            rays: rays.rays[item].clone(),
            pose: HeadPose::IDENTITY,
            opts: opts.march,
            m,
        });
        let o = crate::profile::timed("march forward", &device, || march(p, q, s, v, scene));
        rgb.push(o.rgb);
        alpha.push(o.alpha);
    }
    let rgb = Tensor::stack::<3>(rgb, 0);
    let alpha = Tensor::stack::<3>(alpha, 0);
    let background = match &rays.background {
        Some(bg) => Tensor::<3>::from_data(TensorData::new(bg.clone(), [b, r, 3]), &device),
        None => learned_background(model, rays, &device),
    };
    let params = ImageParams::new(
        model.calibration.effective(),
        &rays.cameras,
        &rays.gain,
        &rays.mono,
    );
    let target = Tensor::<3>::from_data(TensorData::new(rays.target.clone(), [b, r, 3]), &device);
    RenderedBatch {
        color: form_image(rgb.clone(), alpha.clone(), background, &params),
        target: normalise_target(target, &params),
        rgb,
        alpha,
        primitives: prims,
    }
}

/// The model's learned background at the sampled pixels, `[B, R, 3]`.
fn learned_background(model: &AvatarModel, rays: &RayBatch, device: &Device) -> Tensor<3> {
    let r = rays.rays_per_image;
    let items = (0..rays.batch_size())
        .map(|b| {
            let [w, h] = rays.sizes[b];
            let cam = Tensor::<1, Int>::from_data(
                TensorData::new(vec![rays.cameras[b] as i64], [1]),
                device,
            );
            let img = model
                .background
                .forward(cam, [h as usize, w as usize])
                .reshape([3, (w * h) as usize]);
            let idx: Vec<i64> = rays.pixels[b]
                .iter()
                .map(|&[i, j]| (j * w + i) as i64)
                .collect();
            let idx = Tensor::<1, Int>::from_data(TensorData::new(idx, [r]), device);
            img.select(1, idx).swap_dims(0, 1) // [R, 3]
        })
        .collect();
    Tensor::stack::<3>(items, 0)
}
