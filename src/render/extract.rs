//! Extract: the main world's avatars into the render world, every frame.
//!
//! Only an `Arc` of the frame and the placement are copied; whether the frame
//! changed (a new `Arc`) is decided at upload time
//! ([`super::upload::upload_avatars`]), so a frame is uploaded once per change.
//! An avatar decoded on the GPU has no frame: its [`GpuDecodeRequest`] is
//! copied instead ([`ExtractedGpuDecodes`], decoded by
//! [`super::gpu_decode::decode_on_gpu`]), and its head pose becomes part of
//! its placement.

use super::MarchLimits;
use crate::avatar::{AvatarFrame, AvatarPrimitives, GpuDecodeRequest};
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
    /// Its current frame; `None` for an avatar decoded on the GPU (its
    /// buffers are the decoder's).
    pub frame: Option<Arc<AvatarFrame>>,
    /// Bevy world (metres) from model space (transform and volradius).
    pub world_from_model: Affine3A,
}

/// The visible avatars of this frame, in main-world entity order.
#[derive(Resource, Default, Debug)]
pub struct ExtractedAvatars(pub Vec<ExtractedAvatar>);

/// The GPU decode requests of this frame's visible avatars.
#[derive(Resource, Default, Debug)]
pub struct ExtractedGpuDecodes(pub Vec<(Entity, GpuDecodeRequest)>);

/// Copies every visible avatar's frame handle (or GPU decode request) and
/// placement.
#[allow(clippy::type_complexity, reason = "two queries of what is drawn")]
pub fn extract_avatars(
    mut out: ResMut<ExtractedAvatars>,
    mut requests: ResMut<ExtractedGpuDecodes>,
    avatars: Extract<
        Query<
            (
                Entity,
                &AvatarPrimitives,
                &GlobalTransform,
                &InheritedVisibility,
            ),
            Without<GpuDecodeRequest>,
        >,
    >,
    decoded: Extract<
        Query<(
            Entity,
            &GpuDecodeRequest,
            &GlobalTransform,
            &InheritedVisibility,
        )>,
    >,
) {
    out.0.clear();
    requests.0.clear();
    for (entity, prims, transform, visible) in &avatars {
        if !visible.get() || prims.0.primitives().is_empty() {
            continue;
        }
        out.0.push(ExtractedAvatar {
            entity,
            frame: Some(prims.0.clone()),
            world_from_model: world_from_model(transform, prims.0.volradius()),
        });
    }
    for (entity, request, transform, visible) in &decoded {
        if !visible.get() {
            continue;
        }
        out.0.push(ExtractedAvatar {
            entity,
            frame: None,
            world_from_model: world_from_model(transform, request.package.volradius_mm)
                * request.head_pose,
        });
        requests.0.push((entity, request.clone()));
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
