//! An avatar package under the shipped HDR maps (`assets/env/`), each shown
//! as the camera's skybox and lighting the avatar through it
//! (`LightSource::CameraEnvironment`, automatic exposure).
//!
//! ```text
//! cargo run --example relight --features window -- [PACKAGE]
//! cargo run --example relight -- [PACKAGE] --headless [--frames N] [--out DIR] [--size WxH]
//! ```
//!
//! `PACKAGE` defaults to `assets/demo/avatar.travatar` (what `cargo xtask
//! demo` exports). In a window: `1` `2` `3` or `Space` switch maps, the
//! arrow keys orbit, `W`/`S` zoom, `E`/`Q` change the exposure by half a
//! stop, `A` toggles automatic exposure, `R` turns the map by 15 degrees.
//! Headless (no window, works on lavapipe): renders `N` frames (default 6)
//! orbiting the avatar, going through the three maps, into
//! `DIR/relight_0000.png`, ... (default `target/relight`).

mod common;
#[path = "common/sky.rs"]
mod sky;

use bevy::light::Skybox;
use bevy::prelude::*;
use common::{Args, Orbit, run_headless};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use travatar::DecodeBackend;
use travatar::headless::{CaptureSink, capture_target, headless_app};
use travatar::lighting::LightingCache;
use travatar::{Avatar, AvatarLighting, AvatarPackage, LightSource};

const MAPS: [&str; 3] = ["studio", "sunset", "forest"];

/// The maps, as skybox cubemaps, and which one is shown.
#[derive(Resource)]
struct Environments {
    files: Vec<PathBuf>,
    cubes: Vec<Handle<Image>>,
    /// Automatic-exposure gain of each map for the loaded package.
    gains: Vec<Option<f32>>,
    current: usize,
    /// The maps' turn about +y, degrees.
    rotation_deg: f32,
}

fn load_environments(images: &mut Assets<Image>) -> Result<Environments, String> {
    let mut files = Vec::new();
    let mut cubes = Vec::new();
    for name in MAPS {
        let path = sky::root().join(format!("assets/env/{name}.exr"));
        cubes.push(sky::load_cube(&path, images)?);
        files.push(path);
    }
    Ok(Environments {
        gains: vec![None; files.len()],
        files,
        cubes,
        current: 0,
        rotation_deg: 0.0,
    })
}

/// The skybox shows the current map with the avatar's exposure, in the
/// radiance units the marcher writes (so sky and avatar agree).
fn sync_skybox(
    mut envs: ResMut<Environments>,
    models: Res<Assets<AvatarPackage>>,
    mut cache: Local<LightingCache>,
    avatars: Query<(&Avatar, &AvatarLighting)>,
    mut cameras: Query<(&mut Skybox, &bevy::camera::Exposure, &Orbit, &mut Transform)>,
) {
    let Ok((avatar, lighting)) = avatars.single() else {
        return;
    };
    let k = envs.current;
    if envs.gains[k].is_none()
        && let Some(model) = models.get(&avatar.package)
    {
        envs.gains[k] = sky::map_gain(&envs.files[k], model, &mut cache);
    }
    let display_gain = models
        .get(&avatar.package)
        .map_or(1.0, |m| m.manifest.light_scale.display_gain_or_one());
    for (mut skybox, exposure, orbit, mut transform) in &mut cameras {
        sky::show(
            &mut skybox,
            &envs.cubes[k],
            exposure,
            envs.gains[k],
            display_gain,
            lighting,
        );
        // The avatar's lighting follows the skybox's turn.
        skybox.rotation = Quat::from_rotation_y(envs.rotation_deg.to_radians());
        *transform = orbit.transform();
    }
}

#[cfg(feature = "window")]
fn keys(
    input: Res<ButtonInput<KeyCode>>,
    mut envs: ResMut<Environments>,
    mut lightings: Query<&mut AvatarLighting>,
) {
    let n = envs.files.len();
    for (key, k) in [
        (KeyCode::Digit1, 0),
        (KeyCode::Digit2, 1),
        (KeyCode::Digit3, 2),
    ] {
        if input.just_pressed(key) && k < n {
            envs.current = k;
        }
    }
    if input.just_pressed(KeyCode::Space) {
        envs.current = (envs.current + 1) % n;
    }
    if input.just_pressed(KeyCode::KeyR) {
        envs.rotation_deg = (envs.rotation_deg + 15.0) % 360.0;
    }
    for mut l in &mut lightings {
        if input.just_pressed(KeyCode::KeyE) {
            l.exposure_ev += 0.5;
        }
        if input.just_pressed(KeyCode::KeyQ) {
            l.exposure_ev -= 0.5;
        }
        if input.just_pressed(KeyCode::KeyA) {
            l.auto_exposure = !l.auto_exposure;
        }
    }
}

fn spawn_scene(app: &mut App, package_file: &str, target: Option<(Handle<Image>, CaptureSink)>) {
    let world = app.world_mut();
    let model: Handle<AvatarPackage> = world
        .resource::<AssetServer>()
        .load(package_file.to_string());
    world.spawn((
        Avatar::new(model),
        AvatarLighting::new(LightSource::CameraEnvironment),
    ));
    sky::spawn_camera(world, target);
}

fn main() -> ExitCode {
    let result = Args::parse("relight").and_then(|args| {
        let (dir, file) = args.asset_location()?;
        if !args.headless {
            return run_window(&dir, &file, args.decode);
        }
        let mut app = headless_app(Some(&dir));
        let (w, h) = args.size;
        let mut images = app.world_mut().resource_mut::<Assets<Image>>();
        let image = capture_target(&mut images, w, h);
        let envs = load_environments(&mut images)?;
        app.insert_resource(envs)
            .add_systems(Update, (sky::frame_on_package, sync_skybox).chain());
        let sink = CaptureSink::default();
        spawn_scene(&mut app, &file, Some((image, sink.clone())));
        let frames = args.frames.max(1);
        run_headless(app, &args, sink, "relight", |world, k| {
            let n = MAPS.len() as u32;
            let map = (k * n / frames).min(n - 1) as usize;
            world.resource_mut::<Environments>().current = map;
            let yaw = 0.6 * (k as f32 / frames as f32 * std::f32::consts::TAU).sin();
            for mut o in world.query::<&mut Orbit>().iter_mut(world) {
                o.yaw = yaw;
            }
            format!("{}, yaw {:.0} degrees", MAPS[map], yaw.to_degrees())
        })
    });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("relight: {e}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(feature = "window")]
fn run_window(dir: &Path, file: &str, decode: DecodeBackend) -> Result<(), String> {
    let mut app = App::new();
    app.insert_resource(decode);
    app.add_plugins(DefaultPlugins.set(AssetPlugin {
        file_path: dir.to_string_lossy().into_owned(),
        ..default()
    }))
    .add_plugins(travatar::TravatarPlugin);
    let envs = load_environments(&mut app.world_mut().resource_mut::<Assets<Image>>())?;
    app.insert_resource(envs).add_systems(
        Update,
        (keys, sky::frame_on_package, common::orbit_keys, sync_skybox).chain(),
    );
    spawn_scene(&mut app, file, None);
    app.run();
    Ok(())
}

#[cfg(not(feature = "window"))]
fn run_window(_dir: &Path, _file: &str, _decode: DecodeBackend) -> Result<(), String> {
    Err(
        "this build has no window: run with `--headless`, or build with `--features window` \
         (winit, X11)"
            .into(),
    )
}
