//! The plugin's WGSL: embedded in the crate from the top-level `shaders/`
//! folder as `embedded://travatar/shaders/<name>` assets, the way Bevy's
//! crates embed theirs (with the source file's path, so that Bevy's
//! `embedded_watcher` feature hot-reloads them), and the shared
//! `travatar::types` import kept loaded so that both shaders resolve it.

use bevy::asset::io::embedded::EmbeddedAssetRegistry;
use bevy::prelude::*;
use std::path::Path;

/// Asset path of the shared structs and constants (`travatar::types`).
pub const TYPES_SHADER_PATH: &str = "embedded://travatar/shaders/types.wgsl";
/// Asset path of the marcher.
pub const MARCH_SHADER_PATH: &str = "embedded://travatar/shaders/raymarch.wgsl";
/// Asset path of the tile binning.
pub const BIN_SHADER_PATH: &str = "embedded://travatar/shaders/bin.wgsl";

/// The `travatar::types` shader library, held so that it stays loaded
/// (an import is resolved only while its shader asset exists).
#[derive(Resource, Debug, Clone)]
pub struct ShaderLibrary(pub Handle<Shader>);

/// Embeds one file of `shaders/` under `travatar/shaders/`.
macro_rules! embed_shader {
    ($registry:expr, $name:literal) => {
        $registry.insert_asset(
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("shaders")
                .join($name),
            Path::new(concat!("travatar/shaders/", $name)),
            include_bytes!(concat!("../../shaders/", $name)).as_slice(),
        )
    };
}

/// Embeds the shaders and loads the shared library (main world).
pub fn embed_shaders(app: &mut App) {
    {
        let registry = app.world_mut().resource_mut::<EmbeddedAssetRegistry>();
        embed_shader!(registry, "types.wgsl");
        embed_shader!(registry, "raymarch.wgsl");
        embed_shader!(registry, "bin.wgsl");
    }
    let library = app
        .world()
        .resource::<AssetServer>()
        .load::<Shader>(TYPES_SHADER_PATH);
    app.insert_resource(ShaderLibrary(library));
}
