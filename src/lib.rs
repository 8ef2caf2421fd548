//! travatar: relightable, animatable volumetric head avatars after TRAvatar
//! (SIGGRAPH Asia 2023).
//!
//! This crate will become the Bevy plugin that plays avatar packages. For now it
//! re-exports [`travatar_core`], the engine-free core that the capture tool, the
//! trainer and the plugin share: the light-stage rig, light patterns,
//! environment lighting and image metrics.

pub use travatar_core as core;
pub use travatar_core::{Error, Result};
