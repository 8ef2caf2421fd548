//! The system sets the sub-plugins run in, one chain in `PostUpdate` after
//! transform propagation (as bevy_light's `SimulationLightSystems`): what
//! a system in `Update` changes (a drive, a light, a camera) is decoded in
//! the same frame.

use bevy::prelude::*;
use bevy::transform::TransformSystems;

/// The avatar systems of a frame, in order.
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum TravatarSystems {
    /// Drive sources (Live Link, webcam) write [`crate::Avatar::drive`].
    Drive,
    /// Drives become expression codes ([`crate::ExpressionInput`]).
    Resolve,
    /// Lighting becomes light vectors ([`crate::ResolvedLight`]).
    Light,
    /// Decodes start and finish ([`crate::AvatarPrimitives`]).
    Decode,
}

/// Chains [`TravatarSystems`] in `PostUpdate` after transform propagation.
/// Every sub-plugin calls it, so any subset of them runs in order.
pub fn configure_sets(app: &mut App) {
    app.configure_sets(
        PostUpdate,
        (
            TravatarSystems::Drive,
            TravatarSystems::Resolve,
            TravatarSystems::Light,
            TravatarSystems::Decode,
        )
            .chain()
            .after(TransformSystems::Propagate),
    );
}
