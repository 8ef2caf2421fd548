//! Trainer of travatar: the relightable avatar model of TRAvatar on burn
//! (flex backend on CPU; `wgpu` / `cuda` features for GPUs).
//!
//! - [`model`]: the networks and the combined [`model::AvatarModel`];
//! - [`export`]: the model to an avatar package (`decoders.onnx`,
//!   `expression.onnx`, manifest, template).

pub mod export;
pub mod model;
