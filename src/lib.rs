//! travatar: relightable, animatable volumetric head avatars after TRAvatar
//! (SIGGRAPH Asia 2023), as a Bevy 0.19 plugin.
//!
//! [`TravatarPlugin`] is made of one sub-plugin per concern, as
//! bevy_gaussian_splatting does. Today it holds [`TravatarRenderPlugin`]:
//! every entity with an [`AvatarPrimitives`] (one decoded frame in model
//! space) and a `Transform` (the head pose, metres) is ray-marched in every
//! 3D camera, occluding and occluded by the scene's meshes. The package
//! loading, lighting, decoding and driving sub-plugins plug into the same
//! seam: they produce `AvatarPrimitives`.
//!
//! Conventions (millimetres and OpenCV cameras in data, metres and Bevy
//! cameras here) are converted in [`coords`] only. [`travatar_core`], the
//! engine-free core, is re-exported as [`core`].

pub mod avatar;
pub mod coords;
pub mod headless;
pub mod render;

pub use avatar::{AvatarFrame, AvatarPrimitives};
pub use render::{MarchLimits, TravatarRenderPlugin};
pub use travatar_core as core;
pub use travatar_core::{Error, Result};

use bevy::app::{App, Plugin};

/// The whole plugin: add it after Bevy's `DefaultPlugins` (it needs the
/// asset, render and core pipeline plugins).
#[derive(Default)]
pub struct TravatarPlugin;

impl Plugin for TravatarPlugin {
    fn build(&self, app: &mut App) {
        app.add_plugins(TravatarRenderPlugin);
    }
}
