//! Trainer of travatar: the relightable avatar model of TRAvatar on burn
//! (flex backend on CPU; `wgpu` / `cuda` features for GPUs).
//!
//! - [`model`]: the networks and the combined [`model::AvatarModel`].
//! - [`render`]: differentiable rendering: primitive composition, the
//!   ray-march op, image formation, ray sampling, [`render::render_batch`].
//! - [`loss`]: the training losses and their weighted total [`loss::total_loss`].
//! - [`train`]: `travatar-train fit`, the training loop; [`checkpoint`]: its
//!   checkpoints; [`run`]: the run folder; [`eval`]: rendering a run with the
//!   reference marcher and `travatar-train eval`.
//! - [`export`]: the model to an avatar package (`decoders.onnx`,
//!   `expression.onnx`, manifest, template; `docs/package.md`).

pub mod checkpoint;
pub mod eval;
pub mod export;
pub mod expression;
pub mod loss;
pub mod model;
pub mod render;
pub mod run;
pub mod train;
