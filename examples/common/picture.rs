//! One picture, two renderers: a held-out test frame of a dataset as
//! `travatar-train eval --package` renders it (ONNX Runtime and the
//! reference marcher, `travatar_train::eval::package`) and as the plugin
//! shows it (its decode, composition and WGSL marcher in a Bevy camera at
//! the rig camera), with the ground truth, and how far apart they are on
//! the head.
//!
//! Both get the same inputs: the code `expression.onnx` makes of the
//! frame's blendshape weights (the plugin is given that code), the frame's
//! environment light vector as it is recorded in the dataset (the plugin's
//! [`AvatarLighting::vector`], no automatic exposure), the dataset's head
//! pose relative to the package's origin, and the camera's gain: eval
//! multiplies the marched radiance by the camera's gain, the plugin by the
//! package's `light_scale.display_gain` times `2^exposure_ev`, so the
//! avatar's exposure is set to `log2(gain / display_gain)`. Both render over
//! black (eval is handed a black plate), and the plugin's camera has no
//! tonemapping, so both pictures are the camera's linear recorded units.

use bevy::camera::Hdr;
use bevy::core_pipeline::tonemapping::{DebandDither, Tonemapping};
use bevy::prelude::*;
use bevy::render::render_resource::{TextureFormat, TextureUsages};
use bevy::render::view::Msaa;
use std::path::Path;
use std::time::{Duration, Instant};
use travatar::DecodeBackend;
use travatar::coords::{MM_TO_M, opencv_camera};
use travatar::core::dataset::Dataset;
use travatar::core::envmap::LightVector;
use travatar::core::imageio::LinearImage;
use travatar::headless::{
    CaptureSink, SETTLED_UPDATES, finish_plugins, headless_app_with, render_to_image,
};
use travatar::{Avatar, AvatarCamera, AvatarDrive, AvatarLighting, AvatarPackage, DecodeState};
use travatar_train::eval::avatar::{FrameRef, Scored};
use travatar_train::eval::metrics::foreground;
use travatar_train::eval::package::PackageAvatar;
use travatar_train::eval::truth;
use travatar_train::infer::ViewLight;

/// Longest wait for the plugin's decoded frame.
const TIMEOUT: Duration = Duration::from_secs(300);

/// The three pictures of one test frame at one camera, 3 linear floats
/// per pixel in the camera's recorded units (`[0, 1]`).
pub struct Picture {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// The camera's name.
    pub camera: String,
    /// The test frame's environment map.
    pub env: String,
    /// The ground truth.
    pub truth: Vec<f32>,
    /// `eval --package`'s render, over black.
    pub eval: Vec<f32>,
    /// The plugin's frame, over black.
    pub plugin: Vec<f32>,
    /// The head: the ground-truth mask united with eval's alpha > 0.01
    /// (eval's foreground).
    pub head: Vec<bool>,
}

impl Picture {
    /// Mean and largest absolute difference of `a` and `b` over the head's
    /// pixels and channels.
    pub fn head_difference(&self, a: &[f32], b: &[f32]) -> (f32, f32) {
        let (mut sum, mut max, mut n) = (0f64, 0f32, 0usize);
        for (p, _) in self.head.iter().enumerate().filter(|(_, h)| **h) {
            for c in 0..3 {
                let d = (a[3 * p + c].clamp(0.0, 1.0) - b[3 * p + c].clamp(0.0, 1.0)).abs();
                sum += d as f64;
                max = max.max(d);
                n += 1;
            }
        }
        ((sum / n.max(1) as f64) as f32, max)
    }

    /// The mean colour of `image` on the head.
    pub fn head_mean(&self, image: &[f32]) -> [f32; 3] {
        let mut s = [0f64; 3];
        let n = self.head.iter().filter(|h| **h).count().max(1);
        for (p, _) in self.head.iter().enumerate().filter(|(_, h)| **h) {
            for c in 0..3 {
                s[c] += image[3 * p + c] as f64;
            }
        }
        s.map(|v| (v / n as f64) as f32)
    }

    /// The head's pixel count.
    pub fn head_pixels(&self) -> usize {
        self.head.iter().filter(|h| **h).count()
    }
}

/// Renders test frame `test` (position in `test/frames.jsonl`) of `data` at
/// rig camera `camera` through eval and through the plugin (module docs).
pub fn one_picture(
    package: &Path,
    data: &Path,
    test: usize,
    camera: &str,
    decode: DecodeBackend,
) -> Result<Picture, String> {
    let ds = Dataset::open(data).map_err(|e| e.to_string())?;
    let t = ds.test_frames().get(test).ok_or_else(|| {
        format!(
            "dataset {}: no test frame {test} (it has {})",
            data.display(),
            ds.test_frames().len()
        )
    })?;
    let (ci, cam) = ds
        .rig()
        .cameras
        .iter()
        .enumerate()
        .find(|(_, c)| c.name == camera)
        .ok_or_else(|| format!("dataset {}: no camera {camera}", data.display()))?;
    let avatar = PackageAvatar::open(package, &ds, 2).map_err(|e| format!("{e:#}"))?;
    let frame = avatar
        .frame(
            &ds,
            &FrameRef {
                index: t.index,
                test: true,
                head_pose: t.head_pose.as_ref(),
                blendshapes: t.blendshapes.as_deref(),
            },
        )
        .map_err(|e| format!("{e:#}"))?;
    let gain = ds.manifest().gain_of(&cam.name);
    let (w, h) = (cam.width as usize, cam.height as usize);
    let black = LinearImage::new(cam.width, cam.height, 3, vec![0.0; 3 * w * h])
        .map_err(|e| e.to_string())?;
    let l = &t.light;
    let eval = avatar
        .render(
            &frame,
            ViewLight::Rgb(&l.r, &l.g, &l.b),
            cam,
            ci,
            gain,
            Some(&black),
        )
        .map_err(|e| format!("{e:#}"))?;
    let (truth, mask, _) = truth(&ds, cam, t.index, true, gain).map_err(|e| format!("{e:#}"))?;

    // The plugin (Bevy resolves a relative asset folder against the
    // executable's, so the package's is made absolute).
    let package =
        &std::fs::canonicalize(package).map_err(|e| format!("{}: {e}", package.display()))?;
    let dir = package.parent().unwrap_or(Path::new("."));
    let file = package
        .file_name()
        .ok_or_else(|| format!("{}: not a file", package.display()))?
        .to_string_lossy()
        .into_owned();
    let mut app = headless_app_with(Some(dir), false);
    app.insert_resource(decode);
    let image = {
        let mut img =
            Image::new_target_texture(cam.width, cam.height, TextureFormat::Rgba32Float, None);
        img.texture_descriptor.usage |= TextureUsages::COPY_SRC;
        app.world_mut().resource_mut::<Assets<Image>>().add(img)
    };
    let sink = CaptureSink::default();
    let (transform, projection) = opencv_camera(cam);
    let pose = frame.pose();
    let pkg: Handle<AvatarPackage> = app.world().resource::<AssetServer>().load(file);
    let world = app.world_mut();
    world.spawn((
        Camera3d::default(),
        Camera {
            clear_color: ClearColorConfig::Custom(Color::BLACK),
            ..default()
        },
        Hdr,
        Tonemapping::None,
        DebandDither::Disabled,
        Msaa::Off,
        AvatarCamera,
        transform,
        projection,
        render_to_image(image, sink.clone()),
    ));
    let (volradius_mm, display_gain) = (avatar.volradius_mm(), avatar.display_gain());
    let avatar_entity = world
        .spawn((
            Avatar {
                package: pkg,
                drive: AvatarDrive::ExpressionCode(frame.code().to_vec()),
                head_pose: Transform {
                    translation: pose.translation * volradius_mm * MM_TO_M,
                    rotation: Quat::from_mat3(&pose.rotation).normalize(),
                    scale: Vec3::ONE,
                },
            },
            Transform::from_translation(avatar.origin() * MM_TO_M),
            AvatarLighting {
                exposure_ev: (gain / display_gain).log2(),
                ..AvatarLighting::vector(LightVector {
                    r: l.r.clone(),
                    g: l.g.clone(),
                    b: l.b.clone(),
                })
            },
        ))
        .id();
    finish_plugins(&mut app);
    let t0 = Instant::now();
    // Updates in a row that show the decode.
    let mut settled = 0u32;
    let captured = loop {
        app.update();
        let got = sink.take();
        let state = app.world().get::<DecodeState>(avatar_entity);
        if let Some(e) = state.and_then(DecodeState::error) {
            return Err(format!("the plugin did not decode the avatar: {e}"));
        }
        settled = if state.is_some_and(DecodeState::is_current) {
            settled + 1
        } else {
            0
        };
        if let Some(f) = got
            && settled >= SETTLED_UPDATES
            && f.avatar_draws > 0
        {
            break f;
        }
        if t0.elapsed() > TIMEOUT {
            return Err(format!("no decoded plugin frame after {TIMEOUT:?}"));
        }
    };
    let plugin = captured
        .to_linear_rgb()
        .ok_or_else(|| format!("cannot read a {:?} frame", captured.format))?;
    Ok(Picture {
        width: w,
        height: h,
        camera: cam.name.clone(),
        env: t.env.clone(),
        head: foreground(&mask, &eval.alpha),
        truth,
        eval: eval.image,
        plugin,
    })
}
