//! Headless test harness: a Bevy app on lavapipe (or any adapter) that renders
//! into `Rgba32Float` image targets and reads them back.

#![allow(
    dead_code,
    reason = "each test binary uses only part of the shared harness"
)]

use bevy::camera::Hdr;
use bevy::core_pipeline::tonemapping::{DebandDither, Tonemapping};
use bevy::prelude::*;
use bevy::render::render_resource::{TextureFormat, TextureUsages};
use bevy::render::view::Msaa;
use std::sync::Mutex;
use std::time::{Duration, Instant};
use travatar::coords::opencv_camera;
use travatar::core::rig::Camera as RigCamera;
use travatar::headless::{CaptureSink, CapturedFrame, headless_app_with, render_to_image};

pub use travatar::headless::finish_plugins;

/// Render tests share the CPU's cores (lavapipe): one at a time.
pub static SERIAL: Mutex<()> = Mutex::new(());

/// A headless app with the plugin; pipelines compile synchronously.
pub fn app() -> App {
    app_with_assets(None)
}

/// [`app`] whose asset folder is `assets` (an absolute path) when given;
/// Bevy's logger only when `TRAVATAR_TEST_LOG` is set (it is global: one
/// test at a time).
pub fn app_with_assets(assets: Option<&std::path::Path>) -> App {
    headless_app_with(assets, std::env::var_os("TRAVATAR_TEST_LOG").is_some())
}

/// A linear float render target that can be read back.
pub fn target(app: &mut App, width: u32, height: u32) -> Handle<Image> {
    let mut img = Image::new_target_texture(width, height, TextureFormat::Rgba32Float, None);
    img.texture_descriptor.usage |= TextureUsages::COPY_SRC;
    app.world_mut().resource_mut::<Assets<Image>>().add(img)
}

/// A camera seeing what `rig` sees, into `image`, cleared to `bg` (linear),
/// with no tonemapping, dithering or MSAA, so pixels are linear radiance.
pub fn spawn_camera(
    app: &mut App,
    rig: &RigCamera,
    image: Handle<Image>,
    bg: [f32; 3],
    order: isize,
) -> CaptureSink {
    let (transform, projection) = opencv_camera(rig);
    let sink = CaptureSink::default();
    app.world_mut().spawn((
        Camera3d::default(),
        Camera {
            clear_color: ClearColorConfig::Custom(Color::linear_rgb(bg[0], bg[1], bg[2])),
            order,
            ..default()
        },
        Hdr,
        Tonemapping::None,
        DebandDither::Disabled,
        Msaa::Off,
        transform,
        projection,
        render_to_image(image, sink.clone()),
    ));
    sink
}

/// A `width x height` camera 1 m in front of the model's origin, looking
/// at it (focal length 1.6 x height), into a new target cleared to `bg`.
pub fn spawn_front_camera(app: &mut App, width: u32, height: u32, bg: [f32; 3]) -> CaptureSink {
    let cam = travatar::core::raymarch::look_at(
        "front",
        width,
        height,
        1.6 * height as f64,
        bevy::math::DVec3::new(0.0, 0.0, 1000.0),
        bevy::math::DVec3::ZERO,
        bevy::math::DVec3::Y,
    );
    let image = target(app, width, height);
    spawn_camera(app, &cam, image, bg, 0)
}

/// Updates until every sink has a frame for which `ready` holds; panics
/// after `timeout` (a guard against hangs, not a frame count).
pub fn frames_when(
    app: &mut App,
    sinks: &[CaptureSink],
    timeout: Duration,
    ready: impl Fn(&CapturedFrame) -> bool,
) -> Vec<CapturedFrame> {
    let t0 = Instant::now();
    let mut got: Vec<Option<CapturedFrame>> = vec![None; sinks.len()];
    loop {
        app.update();
        for (g, s) in got.iter_mut().zip(sinks) {
            if let Some(f) = s.take() {
                if std::env::var_os("TRAVATAR_TEST_LOG").is_some() {
                    eprintln!("frame {}: {} avatar draws", f.index, f.avatar_draws);
                }
                if ready(&f) {
                    *g = Some(f);
                }
            }
        }
        if got.iter().all(Option::is_some) {
            return got.into_iter().map(Option::unwrap).collect();
        }
        assert!(
            t0.elapsed() < timeout,
            "no ready frame after {:?} ({} updates)",
            timeout,
            app.world().resource::<bevy::diagnostic::FrameCount>().0
        );
    }
}

/// Mean and max absolute difference over RGB of two 3-per-pixel images.
pub fn diff(a: &[f32], b: &[f32]) -> (f32, f32) {
    assert_eq!(a.len(), b.len());
    let (mut sum, mut max) = (0.0f64, 0.0f32);
    for (x, y) in a.iter().zip(b) {
        let d = (x - y).abs();
        sum += d as f64;
        max = max.max(d);
    }
    ((sum / a.len() as f64) as f32, max)
}

/// True when ONNX Runtime can be used; else prints why (and panics when
/// `TRAVATAR_REQUIRE_ORT=1`).
pub fn have_runtime(test: &str) -> bool {
    travatar_ort_testing::require(
        test,
        travatar::runtime::environment().map_err(|e| e.to_string()),
    )
    .is_some()
}

/// Updates `app` until none of `handles` is loading (at most `timeout`);
/// their final states.
pub fn settle<A: Asset>(
    app: &mut App,
    handles: &[Handle<A>],
    timeout: Duration,
) -> Vec<bevy::asset::LoadState> {
    use bevy::asset::LoadState;
    let t0 = Instant::now();
    loop {
        app.update();
        let server = app.world().resource::<AssetServer>();
        let states: Vec<LoadState> = handles
            .iter()
            .map(|h| server.get_load_state(h).unwrap_or(LoadState::NotLoaded))
            .collect();
        if states
            .iter()
            .all(|s| matches!(s, LoadState::Loaded | LoadState::Failed(_)))
        {
            return states;
        }
        assert!(t0.elapsed() < timeout, "assets still loading: {states:?}");
        std::thread::sleep(Duration::from_millis(5));
    }
}
