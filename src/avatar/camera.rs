//! The camera avatars are decoded and lit for.

use bevy::prelude::*;

/// Marks the camera avatars are decoded for (their view direction) and lit
/// from (its skybox). Without one, the active 3D camera of the highest
/// `order` is the main camera.
#[derive(Component, Clone, Copy, Debug, Default)]
pub struct AvatarCamera;

/// The main camera among `(entity, camera, marked)`: an active marked one,
/// else the active one of the highest order (the earliest entity on ties).
pub fn main_camera<'a>(
    cameras: impl Iterator<Item = (Entity, &'a Camera, bool)>,
) -> Option<Entity> {
    cameras
        .filter(|(_, c, _)| c.is_active)
        .max_by_key(|(e, c, marked)| (*marked, c.order, std::cmp::Reverse(*e)))
        .map(|(e, ..)| e)
}
