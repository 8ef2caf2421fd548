//! The model of a new run before its first step: the fitted template as its
//! constant, the pose head and output layers zeroed so the decoded mesh and
//! primitives start exactly on the template, the voxels a visible shell.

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
    // The primitives start exactly on the template too (their deltas 0).
    if let Some(up) = model.transform.net.ups.last_mut() {
        up.conv.weight = up
            .conv
            .weight
            .clone()
            .map(|t| t.zeros_like().detach().require_grad());
    }
    model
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
