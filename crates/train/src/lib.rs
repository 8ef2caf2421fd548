//! Trainer of travatar: the relightable avatar model of TRAvatar on burn,
//! running on burn's flex CPU backend (`Device::flex()`) or, with the
//! features `wgpu` and `cuda`, on burn's cubecl GPU backends ([`device`]).
//!
//! The modules are layered; none imports a module above it:
//!
//! - bottom: [`model`], the networks and the combined [`model::AvatarModel`];
//!   [`checkpoint`], the checkpoint file; [`io`], the tensor file; [`data`],
//!   the dataset as the model's inputs; [`run`], the run folder (run.json,
//!   loading a fitted run and its checkpoint).
//! - middle: [`render`], differentiable rendering (primitive composition,
//!   the ray-march op, image formation, ray sampling,
//!   [`render::render_batch`]); [`loss`], the training losses and their
//!   weighted total [`loss::total_loss`]; [`infer`], a trained model's
//!   views through the reference marcher and its expression codes.
//! - commands: [`train`] (`travatar-train fit`, the training loop);
//!   [`eval`] (`travatar-train eval`); [`export`] (the model to an avatar
//!   package: `decoders.onnx`, `expression.onnx`, manifest, template;
//!   `docs/package.md`); [`expression`] (`travatar-train expression`, the
//!   blendshape -> `z` MLP).

pub mod checkpoint;
pub mod data;
pub mod device;
pub mod encoder_crop;
pub mod eval;
pub mod export;
pub mod expression;
pub mod infer;
pub mod io;
pub mod loss;
pub mod model;
pub mod profile;
pub mod render;
pub mod run;
pub mod train;
