//! The model of a new run before its first step: the fitted template as its
//! constant, the pose head and output layers zeroed so the decoded mesh and
//! primitives start exactly on the template, the primitives' base scale
//! (one for all, or per primitive), the voxels a visible shell.

use burn::module::{ModuleVisitor, Param};
use burn::prelude::*;
use glam::Vec3;

use crate::model::AvatarModel;

/// The template vertices `[n_mesh, 3]` (model units) as a tensor.
pub fn template_tensor(v: &[Vec3], device: &Device) -> Tensor<2> {
    let flat: Vec<f32> = v.iter().flat_map(|p| p.to_array()).collect();
    Tensor::from_data(TensorData::new(flat, [v.len(), 3]), device)
}

/// Draws every parameter of `module` that is still lazily uninitialised
/// (burn initialises a parameter at its first use, on its device, from that
/// backend's random stream), in the module's order, then forks it onto
/// `device`: a module made on the CPU starts from the same weights on every
/// device.
pub fn materialised_on<M: Module>(module: M, device: &Device) -> M {
    /// Reads every float parameter once.
    struct Materialise;
    impl ModuleVisitor for Materialise {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let _ = param.val();
        }
    }
    module.visit(&mut Materialise);
    module.fork(device)
}

/// Zeroes a linear layer (weights and bias; still trained).
fn zero_linear(l: &mut burn::nn::Linear) {
    l.weight = l
        .weight
        .clone()
        .map(|w| w.zeros_like().detach().require_grad());
    l.bias = l
        .bias
        .take()
        .map(|b| b.map(|b| b.zeros_like().detach().require_grad()));
}

/// Zeroes the encoder's pose head and the mesh decoder's output layer so the
/// decoded mesh starts exactly on the fitted template (`R_head = I`,
/// `t_head = 0`, `dv = 0` for any input); both layers still train.
pub fn zero_pose_head(mut model: AvatarModel) -> AvatarModel {
    zero_linear(&mut model.encoder.pose);
    zero_linear(&mut model.mesh.fc3);
    // The primitives start exactly on the template too (their deltas 0):
    // the last stage's weights (its untied bias starts at zero), or the
    // linear layer that is the whole decoder of a 4 x 4 grid.
    match model.transform.net.ups.last_mut() {
        Some(up) => {
            up.conv.weight = up
                .conv
                .weight
                .clone()
                .map(|t| t.zeros_like().detach().require_grad());
        }
        None => zero_linear(&mut model.transform.net.fc),
    }
    model
}

/// Starts the primitives at the per-axis base scale `factors` (one per
/// primitive, on `base_scale(n_prim)`;
/// `travatar_core::primitives::spacing_factors`): the transform decoder's
/// `dscale` channels (6..9) start at `ln f / 0.01`, in its last layer's
/// untied bias (its weights start at zero, [`zero_pose_head`]), or in the
/// linear layer's bias for a 4 x 4 grid. Still trained. A decoder with
/// tied biases cannot hold a value per primitive: an error.
pub fn init_base_scale(mut model: AvatarModel, factors: &[Vec3]) -> anyhow::Result<AvatarModel> {
    use travatar_core::primitives::compose::SCALE_DELTA_SCALE;
    let n = factors.len();
    let dscale: Vec<f32> = (0..3)
        .flat_map(|axis| {
            factors
                .iter()
                .map(move |f| f[axis].ln() / SCALE_DELTA_SCALE)
        })
        .collect();
    // Writes channels 6..9 of a `[9 x n]` channel-major bias.
    let with_dscale = |t: Tensor<1>| -> anyhow::Result<Tensor<1>> {
        let device = t.device();
        let mut v: Vec<f32> = t
            .into_data()
            .convert::<f32>()
            .try_to_vec::<f32>()
            .map_err(|e| anyhow::anyhow!("the transform decoder's bias: {e:?}"))?;
        anyhow::ensure!(
            v.len() == 9 * n,
            "the transform decoder's bias has {} values, expected 9 x {n} primitives",
            v.len()
        );
        v[6 * n..].copy_from_slice(&dscale);
        Ok(Tensor::from_data(TensorData::new(v, [9 * n]), &device))
    };
    match model.transform.net.ups.last_mut() {
        Some(up) => {
            let Some(b) = up.untied_bias.take() else {
                anyhow::bail!(
                    "a base scale per primitive needs the transform decoder's untied biases (the config's untied_bias)"
                );
            };
            let [c, h, w] = b.dims();
            let flat = with_dscale(b.val().reshape([c * h * w]))?;
            up.untied_bias = Some(b.map(|_| flat.reshape([c, h, w]).detach().require_grad()));
        }
        None => {
            let b = model.transform.net.fc.bias.take().ok_or_else(|| {
                anyhow::anyhow!("a base scale per primitive needs the transform decoder's bias")
            })?;
            let flat = with_dscale(b.val())?;
            model.transform.net.fc.bias = Some(b.map(|_| flat.detach().require_grad()));
        }
    }
    Ok(model)
}

/// Starts every voxel at a density of about half a primitive's inverse
/// half-extent (`0.5 base_scale(n_prim)` per model unit), so a ray through
/// one primitive gathers an alpha of about one half: the avatar starts as a
/// visible shell on the template (the opacity decoder's last bias; its
/// ReLU passes it). Transparent primitives would give the photometric loss
/// little to work with at the paper's learning rate.
pub fn init_opacity(mut model: AvatarModel, n_prim: usize) -> AvatarModel {
    let v = 0.5 * travatar_core::primitives::base_scale(n_prim) as f64;
    let fill = |t: Tensor<3>| t.zeros_like().add_scalar(v).detach().require_grad();
    let fill1 = |t: Tensor<1>| t.zeros_like().add_scalar(v).detach().require_grad();
    match model.opacity.net.ups.last_mut() {
        Some(up) => {
            if let Some(b) = up.untied_bias.take() {
                up.untied_bias = Some(b.map(fill));
            } else if let Some(b) = up.conv.bias.take() {
                up.conv.bias = Some(b.map(fill1));
            }
        }
        None => {
            if let Some(b) = model.opacity.net.fc.bias.take() {
                model.opacity.net.fc.bias = Some(b.map(fill1));
            }
        }
    }
    model
}
