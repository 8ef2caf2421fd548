//! Counters of the marcher's work, for tests and diagnostics.

use bevy::prelude::*;

/// Counters of the current frame.
#[derive(Resource, Default, Clone, Copy, Debug)]
pub struct MarchStats {
    /// Avatar draws encoded this frame, over all views.
    pub draws: u32,
}

/// Resets [`MarchStats`] at the start of each frame's preparation.
pub fn reset_stats(mut stats: ResMut<MarchStats>) {
    *stats = MarchStats::default();
}
