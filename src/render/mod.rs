//! The render half of the plugin: avatars are extracted to the render world
//! ([`extract`]), uploaded and prepared per view ([`prepare`]), and
//! ray-marched in the `Core3d` schedule ([`pass`]).
//!
//! Schedule placement:
//! - `ExtractSchedule`: [`extract::extract_avatars`], [`extract::extract_limits`];
//! - `Render`: [`prepare::enable_depth_sampling`] (`PrepareViews`),
//!   [`prepare::reset_stats`] (`Prepare`), [`prepare::upload_avatars`]
//!   (`PrepareResources`), [`prepare::prepare_views`] (`PrepareBindGroups`);
//! - `Core3d`: [`pass::march_pass`] in `Core3dSystems::MainPass`, after
//!   `main_opaque_pass_3d` (so the opaque depth is final) and before
//!   `main_transparent_pass_3d`.
//!
//! Several avatars in one view are drawn one after the other, far to near
//! (distance from the camera to each avatar's bounds centre), each blended
//! over what is already there: exact for avatars that do not overlap on
//! screen in depth, an approximation where their volumes interpenetrate.
//! Several cameras each run the pass for their own view.

pub mod extract;
pub mod pass;
pub mod prepare;

use bevy::asset::io::embedded::EmbeddedAssetRegistry;
use bevy::core_pipeline::core_3d::{main_opaque_pass_3d, main_transparent_pass_3d};
use bevy::core_pipeline::{Core3d, Core3dSystems};
use bevy::prelude::*;
use bevy::render::render_resource::SpecializedRenderPipelines;
use bevy::render::{ExtractSchedule, Render, RenderApp, RenderStartup, RenderSystems};
use std::path::{Path, PathBuf};

/// Asset path of the marcher (embedded in the crate).
pub const MARCH_SHADER_PATH: &str = "embedded://travatar/shaders/raymarch.wgsl";
/// Asset path of the tile binning (embedded in the crate).
pub const BIN_SHADER_PATH: &str = "embedded://travatar/shaders/bin.wgsl";

/// Limits of the marcher's per-ray work, a main-world resource (extracted
/// every frame; absent: the defaults). The defaults are what to ship;
/// lowering them changes only the speed, never the image: tests lower them
/// to drive every ray through the windowed paths that otherwise only rays
/// crossing many primitives take.
#[derive(Resource, Clone, Copy, Debug, PartialEq, Eq)]
pub struct MarchLimits {
    /// Most candidates one window of a ray holds, clamped to
    /// `1..=`[`prepare::MAX_HITS`]; a ray with more is marched in several
    /// windows.
    pub max_hits: u32,
    /// Entries of each (view, avatar) tile list; `None`:
    /// [`prepare::tile_capacity`] of the primitive count. The rays of a tile
    /// whose list does not fit take every primitive as a candidate.
    pub tile_capacity: Option<u32>,
}

impl Default for MarchLimits {
    fn default() -> Self {
        MarchLimits {
            max_hits: prepare::MAX_HITS,
            tile_capacity: None,
        }
    }
}

/// Ray-marches every [`crate::AvatarPrimitives`] entity in every 3D camera.
#[derive(Default)]
pub struct TravatarRenderPlugin;

impl Plugin for TravatarRenderPlugin {
    fn build(&self, app: &mut App) {
        {
            let registry = app.world_mut().resource_mut::<EmbeddedAssetRegistry>();
            for (path, bytes) in [
                (
                    "travatar/shaders/raymarch.wgsl",
                    include_bytes!("../../shaders/raymarch.wgsl").as_slice(),
                ),
                (
                    "travatar/shaders/bin.wgsl",
                    include_bytes!("../../shaders/bin.wgsl").as_slice(),
                ),
            ] {
                registry.insert_asset(PathBuf::new(), Path::new(path), bytes);
            }
        }
        let Some(render_app) = app.get_sub_app_mut(RenderApp) else {
            return;
        };
        render_app
            .init_resource::<extract::ExtractedAvatars>()
            .init_resource::<prepare::GpuAvatars>()
            .init_resource::<prepare::MarchUniforms>()
            .init_resource::<prepare::TileBuffers>()
            .init_resource::<prepare::MarchStats>()
            .init_resource::<MarchLimits>()
            .init_resource::<SpecializedRenderPipelines<prepare::MarchPipelines>>()
            .add_systems(RenderStartup, prepare::init_pipelines)
            .add_systems(
                ExtractSchedule,
                (extract::extract_avatars, extract::extract_limits),
            )
            .add_systems(
                Render,
                (
                    prepare::enable_depth_sampling.in_set(RenderSystems::PrepareViews),
                    prepare::reset_stats.in_set(RenderSystems::Prepare),
                    prepare::upload_avatars.in_set(RenderSystems::PrepareResources),
                    prepare::prepare_views.in_set(RenderSystems::PrepareBindGroups),
                ),
            )
            .add_systems(
                Core3d,
                pass::march_pass
                    .in_set(Core3dSystems::MainPass)
                    .after(main_opaque_pass_3d)
                    .before(main_transparent_pass_3d),
            );
    }
}
