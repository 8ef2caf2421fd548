//! Extract: the main world's avatars into the render world, every frame.
//!
//! Only an `Arc` of the frame and the placement are copied; whether the frame
//! changed (a new `Arc`) is decided at upload time
//! ([`super::upload::upload_avatars`]), so a frame is uploaded once per change.

use super::MarchLimits;
use crate::avatar::{AvatarFrame, AvatarPrimitives};
use crate::coords::world_from_model;
use bevy::math::Affine3A;
use bevy::prelude::*;
use bevy::render::Extract;
use std::sync::Arc;

/// One avatar as the render world sees it this frame.
#[derive(Clone, Debug)]
pub struct ExtractedAvatar {
    /// The main-world entity (the key of its GPU buffers).
    pub entity: Entity,
    /// Its current frame.
    pub frame: Arc<AvatarFrame>,
    /// Bevy world (metres) from model space (transform and volradius).
    pub world_from_model: Affine3A,
}

/// The visible avatars of this frame, in main-world entity order.
#[derive(Resource, Default, Debug)]
pub struct ExtractedAvatars(pub Vec<ExtractedAvatar>);

/// Copies every visible avatar's frame handle and placement.
pub fn extract_avatars(
    mut out: ResMut<ExtractedAvatars>,
    avatars: Extract<
        Query<(
            Entity,
            &AvatarPrimitives,
            &GlobalTransform,
            &InheritedVisibility,
        )>,
    >,
) {
    out.0.clear();
    for (entity, prims, transform, visible) in &avatars {
        if !visible.get() || prims.0.primitives().is_empty() {
            continue;
        }
        out.0.push(ExtractedAvatar {
            entity,
            frame: prims.0.clone(),
            world_from_model: world_from_model(transform, prims.0.volradius()),
        });
    }
    out.0.sort_by_key(|a| a.entity);
}

/// Copies the main world's [`MarchLimits`] (the defaults where it has none).
pub fn extract_limits(mut out: ResMut<MarchLimits>, limits: Extract<Option<Res<MarchLimits>>>) {
    let want = limits.as_deref().copied().unwrap_or_default();
    if *out != want {
        *out = want;
    }
}
