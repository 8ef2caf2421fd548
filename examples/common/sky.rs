//! What `relight` and `puppet` share: environment maps as skybox cubemaps
//! with the avatar's exposure, and the orbit camera that shows them.

use super::Orbit;
use bevy::camera::Exposure;
use bevy::light::Skybox;
use bevy::prelude::*;
use std::path::{Path, PathBuf};
use travatar::core::envmap::EnvMap;
use travatar::headless::{CaptureSink, render_to_image};
use travatar::lighting::convert::{auto_exposure_gain, equirect_to_cube};
use travatar::lighting::{LightingCache, light_vector};
use travatar::{Avatar, AvatarCamera, AvatarLighting, AvatarPackage, LightSource};

/// Side of the skybox cubemaps, pixels.
const CUBE_SIZE: usize = 128;

/// The repository root (where `assets/` is).
pub fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The map at `path` as a skybox cubemap.
pub fn load_cube(path: &Path, images: &mut Assets<Image>) -> Result<Handle<Image>, String> {
    let (map, _) = EnvMap::load(path).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(images.add(equirect_to_cube(&map, CUBE_SIZE)))
}

/// The automatic-exposure gain the map at `file` gets for `model` (what
/// the avatar's lighting applies), so the sky can be shown the same way.
pub fn map_gain(file: &Path, model: &AvatarPackage, cache: &mut LightingCache) -> Option<f32> {
    let raw = AvatarLighting {
        auto_exposure: false,
        exposure_ev: 0.0,
        ..AvatarLighting::new(LightSource::EquirectFile(PathBuf::from(file)))
    };
    light_vector(&raw, model, None, cache)
        .ok()
        .map(|l| auto_exposure_gain(&l, model.manifest.light_scale.mean_sum))
}

/// Shows `cube` in `sky` with the avatar's exposure, in the units the
/// marcher writes (radiance times the package's `display_gain`, so sky and
/// avatar agree); `gain` is [`map_gain`].
pub fn show(
    sky: &mut Skybox,
    cube: &Handle<Image>,
    exposure: &Exposure,
    gain: Option<f32>,
    display_gain: f32,
    lighting: &AvatarLighting,
) {
    let image = Some(cube.clone());
    if sky.image != image {
        sky.image = image;
    }
    let auto = if lighting.auto_exposure {
        gain.unwrap_or(1.0)
    } else {
        1.0
    };
    sky.brightness =
        1.2 * exposure.ev100.exp2() * auto * display_gain * lighting.exposure_ev.exp2();
}

/// Spawns the orbit camera with an (empty) skybox, rendering into `target`
/// when headless.
pub fn spawn_camera(world: &mut World, target: Option<(Handle<Image>, CaptureSink)>) {
    let orbit = Orbit {
        yaw: 0.0,
        pitch: 0.0,
        distance: 1.0,
        target: Vec3::ZERO,
    };
    let mut camera = world.spawn((
        Camera3d::default(),
        Exposure::default(),
        // The avatar's values are the capture cameras' recorded units
        // (docs/plugin.md), shown as they are: a tonemapper would shift
        // their hue (ACES turned the demo's skin pale).
        bevy::core_pipeline::tonemapping::Tonemapping::None,
        Skybox::default(),
        AvatarCamera,
        orbit,
        orbit.transform(),
    ));
    if let Some((image, sink)) = target {
        camera.insert(render_to_image(image, sink));
    }
}

/// Marks an orbit already framed on its avatar's package.
#[derive(Component)]
pub struct Framed;

/// Vertical field of view of the examples' cameras (Bevy's default).
pub const FOV_Y: f32 = std::f32::consts::FRAC_PI_4;

/// Frames each orbit not yet [`Framed`] on the avatar once its package is
/// loaded: the target is the middle of the template's box, and the
/// distance makes the box's height fill 85 % of the view (the bust fills
/// most of the frame, whatever the package's size).
pub fn frame_on_package(
    mut commands: Commands,
    packages: Res<Assets<AvatarPackage>>,
    avatars: Query<(&Avatar, &GlobalTransform)>,
    mut orbits: Query<(Entity, &mut Orbit, &mut Transform), Without<Framed>>,
) {
    let Some((lo, hi, at)) = avatars.iter().find_map(|(a, t)| {
        let (lo, hi) = packages.get(&a.package)?.template_bounds_m()?;
        Some((lo, hi, t.translation()))
    }) else {
        return;
    };
    let size = hi - lo;
    for (e, mut orbit, mut transform) in &mut orbits {
        orbit.target = at + (lo + hi) / 2.0;
        orbit.distance = size.y / 2.0 / 0.85 / (FOV_Y / 2.0).tan() + size.z / 2.0;
        *transform = orbit.transform();
        commands.entity(e).insert(Framed);
    }
}
