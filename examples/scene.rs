//! An avatar among ordinary meshes: a floor, pillars around it, a ball
//! behind it (hidden by the avatar where they overlap) and a bar in front
//! of it (hiding the avatar): the marcher tests depth against the scene both
//! ways.
//!
//! ```text
//! cargo run --example scene --features window -- [PACKAGE]
//! cargo run --example scene -- [PACKAGE] --headless [--frames N] [--out DIR] [--size WxH]
//! ```
//!
//! `PACKAGE` defaults to `assets/demo/avatar.travatar`. In a window the
//! arrow keys orbit and `W`/`S` zoom; headless, `N` frames (default 6)
//! orbiting the scene go to `DIR/scene_0000.png`, ... (default
//! `target/scene`).

mod common;

use bevy::camera::Exposure;
use bevy::core_pipeline::tonemapping::Tonemapping;
use bevy::prelude::*;
use common::{Args, Orbit, run_headless};
use std::process::ExitCode;
use travatar::DecodeBackend;
use travatar::headless::{CaptureSink, capture_target, headless_app, render_to_image};
use travatar::{Avatar, AvatarCamera, AvatarPackage};

fn spawn_scene(app: &mut App, package_file: &str, target: Option<(Handle<Image>, CaptureSink)>) {
    let world = app.world_mut();
    let model: Handle<AvatarPackage> = world
        .resource::<AssetServer>()
        .load(package_file.to_string());
    world.spawn(Avatar::new(model));
    let shapes: [(Mesh, Color, Vec3); 5] = [
        (
            Plane3d::default().mesh().size(3.0, 3.0).into(),
            Color::srgb(0.35, 0.35, 0.38),
            Vec3::new(0.0, -0.3, 0.0),
        ),
        // In front of the avatar's chin: hides part of it.
        (
            Cuboid::new(0.36, 0.05, 0.05).into(),
            Color::srgb(0.8, 0.25, 0.2),
            Vec3::new(0.0, -0.08, 0.25),
        ),
        // Behind its head: hidden by it where they overlap.
        (
            Sphere::new(0.14).mesh().uv(32, 16),
            Color::srgb(0.2, 0.45, 0.8),
            Vec3::new(0.12, 0.1, -0.3),
        ),
        (
            Cylinder::new(0.04, 0.8).into(),
            Color::srgb(0.75, 0.7, 0.55),
            Vec3::new(-0.4, 0.1, -0.1),
        ),
        (
            Cylinder::new(0.04, 0.8).into(),
            Color::srgb(0.75, 0.7, 0.55),
            Vec3::new(0.4, 0.1, -0.1),
        ),
    ];
    for (mesh, color, at) in shapes {
        let mesh = world.resource_mut::<Assets<Mesh>>().add(mesh);
        let material = world
            .resource_mut::<Assets<StandardMaterial>>()
            .add(StandardMaterial {
                base_color: color,
                perceptual_roughness: 0.7,
                ..default()
            });
        world.spawn((
            Mesh3d(mesh),
            MeshMaterial3d(material),
            Transform::from_translation(at),
        ));
    }
    for (dir, lux) in [
        (Vec3::new(-0.5, -1.0, -0.7), 2.0),
        (Vec3::new(0.8, -0.3, 0.4), 0.7),
    ] {
        world.spawn((
            DirectionalLight {
                illuminance: lux,
                ..default()
            },
            Transform::default().looking_to(dir, Vec3::Y),
        ));
    }
    let orbit = Orbit {
        yaw: 0.3,
        pitch: -0.15,
        distance: 1.2,
        target: Vec3::new(0.0, 0.0, 0.0),
    };
    let mut camera = world.spawn((
        Camera3d::default(),
        Camera {
            clear_color: ClearColorConfig::Custom(Color::srgb(0.05, 0.06, 0.08)),
            ..default()
        },
        // Unit exposure: meshes and the marcher's radiance on one scale.
        Exposure { ev100: 0.0 },
        // Bevy's default ambient light (80) is meant for its default exposure.
        bevy::light::AmbientLight {
            brightness: 0.1,
            ..default()
        },
        // TonyMcMapFace (the default) needs the `tonemapping_luts` feature.
        Tonemapping::AcesFitted,
        AvatarCamera,
        orbit,
        orbit.transform(),
    ));
    if let Some((image, sink)) = target {
        camera.insert(render_to_image(image, sink));
    }
}

fn follow_orbit(mut cameras: Query<(&Orbit, &mut Transform), Changed<Orbit>>) {
    for (orbit, mut t) in &mut cameras {
        *t = orbit.transform();
    }
}

fn main() -> ExitCode {
    let result = Args::parse("scene").and_then(|args| {
        let (dir, file) = args.asset_location()?;
        if !args.headless {
            return run_window(&dir, &file, args.decode);
        }
        let mut app = headless_app(Some(&dir));
        let (w, h) = args.size;
        let image = capture_target(&mut app.world_mut().resource_mut::<Assets<Image>>(), w, h);
        app.add_systems(Update, follow_orbit);
        let sink = CaptureSink::default();
        spawn_scene(&mut app, &file, Some((image, sink.clone())));
        let frames = args.frames.max(1);
        run_headless(app, &args, sink, "scene", |world, k| {
            let yaw = 0.3 + 1.2 * (k as f32 / frames as f32 * std::f32::consts::TAU).sin();
            for mut o in world.query::<&mut Orbit>().iter_mut(world) {
                o.yaw = yaw;
            }
            format!("yaw {:.0} degrees", yaw.to_degrees())
        })
    });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("scene: {e}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(feature = "window")]
fn run_window(dir: &std::path::Path, file: &str, decode: DecodeBackend) -> Result<(), String> {
    let mut app = App::new();
    app.insert_resource(decode);
    app.add_plugins(DefaultPlugins.set(AssetPlugin {
        file_path: dir.to_string_lossy().into_owned(),
        ..default()
    }))
    .add_plugins(travatar::TravatarPlugin)
    .add_systems(Update, (common::orbit_keys, follow_orbit).chain());
    spawn_scene(&mut app, file, None);
    app.run();
    Ok(())
}

#[cfg(not(feature = "window"))]
fn run_window(_dir: &std::path::Path, _file: &str, _decode: DecodeBackend) -> Result<(), String> {
    Err(
        "this build has no window: run with `--headless`, or build with `--features window` \
         (winit, X11)"
            .into(),
    )
}
