//! Trainer of travatar: the relightable avatar model of TRAvatar on burn
//! (flex backend on CPU; `wgpu` / `cuda` features for GPUs).
//!
//! - [`model`]: the networks and the combined [`model::AvatarModel`].
//! - [`loss`]: the training losses and their weighted total [`loss::total_loss`].

pub mod loss;
pub mod model;
