//! A webcam source (the `webcam` cargo feature): frames from a camera
//! (`nokhwa`, V4L2 on Linux) through a face-blendshape ONNX model the user
//! gives, run with ONNX Runtime, drive the avatar on the same entity
//! ([`WebcamDrive`]).
//!
//! No such model ships with the project or can be downloaded by it: bring
//! one. What it must look like:
//!
//! - one float32 input, the camera image as RGB in `0..1`, either NCHW
//!   `[1, 3, H, W]` or NHWC `[1, H, W, 3]` (told apart by where the 3 is;
//!   `H` and `W` fixed in the model, the frame is resized to them, nearest
//!   pixel; a face-crop stage, if the model needs one, is part of the
//!   model);
//! - its first output, float32, `[1, N]` or `[N]`: blendshape weights in
//!   `0..1`, in [`WebcamDrive::names`] order (ARKit's 52 in Live Link CSV
//!   order, [`travatar_core::drive::arkit::NAMES`], when `names` is empty;
//!   MediaPipe's 52 names, with or without its `_neutral`, work when given
//!   as `names`: matched case-insensitively, others ignored).
//!
//! The camera and the model run on a background thread, one inference per
//! frame; each Bevy frame takes the newest result without waiting. A camera
//! or model that cannot be opened is logged once; the app keeps running.

use crate::asset::AvatarPackage;
use crate::avatar::{Avatar, TravatarSystems, configure_sets};
use crate::drive::livelink::LiveLinkFrame;
use crate::runtime::environment;
use bevy::prelude::*;
use nokhwa::Camera;
use nokhwa::pixel_format::RgbFormat;
use nokhwa::utils::{CameraIndex, RequestedFormat, RequestedFormatType};
use ort::session::Session;
use ort::value::{Tensor, ValueType};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use travatar_core::drive::{BlendshapeFrame, arkit};

/// Drives the avatar on the same entity from a webcam through a
/// face-blendshape model (module docs).
#[derive(Component, Clone, Debug, PartialEq)]
pub struct WebcamDrive {
    /// The camera's index (0: the first, `/dev/video0` on Linux).
    pub camera: u32,
    /// The face-blendshape ONNX model.
    pub model: PathBuf,
    /// The names of the model's outputs, in order; empty for ARKit's 52 in
    /// Live Link CSV order.
    pub names: Vec<String>,
}

impl WebcamDrive {
    /// Camera `camera` through `model`, whose output is ARKit's 52 in Live
    /// Link CSV order.
    pub fn new(camera: u32, model: impl Into<PathBuf>) -> Self {
        WebcamDrive {
            camera,
            model: model.into(),
            names: Vec::new(),
        }
    }
}

#[derive(Default)]
struct Shared {
    latest: Option<BlendshapeFrame>,
    error: Option<String>,
}

/// The capture thread of a [`WebcamDrive`] (inserted by
/// [`capture_webcam_drives`]); it stops when this is dropped.
#[derive(Component)]
pub struct WebcamState {
    drive: WebcamDrive,
    shared: Arc<Mutex<Shared>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    reported: bool,
}

impl Drop for WebcamState {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The model's input layout and size.
struct Input {
    name: String,
    nchw: bool,
    height: usize,
    width: usize,
}

fn open_model(drive: &WebcamDrive) -> Result<(Session, Input), String> {
    let env = environment().map_err(|e| e.to_string())?;
    let path = drive.model.display();
    let model = |e: ort::Error| format!("face-blendshape model {path}: {e}");
    let session = Session::builder(env)
        .map_err(model)?
        .commit_from_file(&drive.model)
        .map_err(model)?;
    let input = session
        .inputs()
        .first()
        .ok_or_else(|| format!("face-blendshape model {path}: no input"))?;
    let ValueType::Tensor { shape, .. } = input.dtype() else {
        return Err(format!(
            "face-blendshape model {path}: the input is not a tensor"
        ));
    };
    let dims: Vec<i64> = shape.iter().copied().collect();
    let input = match dims[..] {
        [_, 3, h, w] if h > 0 && w > 0 => (true, h, w),
        [_, h, w, 3] if h > 0 && w > 0 => (false, h, w),
        _ => {
            return Err(format!(
                "face-blendshape model {path}: input shape {dims:?}, expected [1, 3, H, W] or \
                 [1, H, W, 3] with H and W fixed"
            ));
        }
    };
    let name = session.inputs()[0].name().to_string();
    Ok((
        session,
        Input {
            name,
            nchw: input.0,
            height: input.1 as usize,
            width: input.2 as usize,
        },
    ))
}

/// The frame's pixels resized (nearest) to the model's input, RGB in `0..1`.
fn to_input(rgb: &[u8], width: usize, height: usize, input: &Input) -> Vec<f32> {
    let (h, w) = (input.height, input.width);
    let mut out = vec![0.0; 3 * h * w];
    for y in 0..h {
        let sy = (y * height / h).min(height.saturating_sub(1));
        for x in 0..w {
            let sx = (x * width / w).min(width.saturating_sub(1));
            for c in 0..3 {
                let v = rgb.get((sy * width + sx) * 3 + c).copied().unwrap_or(0) as f32 / 255.0;
                let i = if input.nchw {
                    (c * h + y) * w + x
                } else {
                    (y * w + x) * 3 + c
                };
                out[i] = v;
            }
        }
    }
    out
}

/// The model's outputs as a frame (by [`WebcamDrive::names`]).
fn to_frame(values: &[f32], names: &[String]) -> BlendshapeFrame {
    let mut f = BlendshapeFrame::default();
    if names.is_empty() {
        for (w, v) in f.weights.iter_mut().zip(values) {
            *w = if v.is_finite() { *v } else { 0.0 };
        }
    } else {
        for (n, v) in names.iter().zip(values) {
            if v.is_finite() {
                f.set_weight(n, *v);
            }
        }
    }
    f
}

fn capture(drive: &WebcamDrive, shared: &Mutex<Shared>, stop: &AtomicBool) -> Result<(), String> {
    let (mut session, input) = open_model(drive)?;
    let format = RequestedFormat::new::<RgbFormat>(RequestedFormatType::AbsoluteHighestFrameRate);
    let mut camera = Camera::new(CameraIndex::Index(drive.camera), format)
        .map_err(|e| format!("camera {}: {e}", drive.camera))?;
    camera
        .open_stream()
        .map_err(|e| format!("camera {}: {e}", drive.camera))?;
    let expected = if drive.names.is_empty() {
        arkit::COUNT
    } else {
        drive.names.len()
    };
    while !stop.load(Ordering::Relaxed) {
        let image = camera
            .frame()
            .and_then(|b| b.decode_image::<RgbFormat>())
            .map_err(|e| format!("camera {}: {e}", drive.camera))?;
        let (w, h) = (image.width() as usize, image.height() as usize);
        let data = to_input(image.as_raw(), w, h, &input);
        let shape = if input.nchw {
            [1, 3, input.height, input.width]
        } else {
            [1, input.height, input.width, 3]
        };
        let tensor = Tensor::from_array((shape, data)).map_err(|e| e.to_string())?;
        let out = session
            .run(ort::inputs![input.name.as_str() => tensor])
            .map_err(|e| format!("face-blendshape model: {e}"))?;
        let (_, values) = out[0]
            .try_extract_tensor::<f32>()
            .map_err(|e| format!("face-blendshape model output: {e}"))?;
        if values.len() != expected {
            return Err(format!(
                "face-blendshape model: {} outputs, expected {expected} (set WebcamDrive::names \
                 to the model's output names)",
                values.len()
            ));
        }
        let frame = to_frame(values, &drive.names);
        shared.lock().unwrap_or_else(|e| e.into_inner()).latest = Some(frame);
    }
    Ok(())
}

impl WebcamState {
    fn start(drive: &WebcamDrive) -> WebcamState {
        let shared = Arc::new(Mutex::new(Shared::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (drive, shared, stop) = (drive.clone(), shared.clone(), stop.clone());
            std::thread::Builder::new()
                .name(format!("webcam-{}", drive.camera))
                .spawn(move || {
                    if let Err(e) = capture(&drive, &shared, &stop) {
                        shared.lock().unwrap_or_else(|e| e.into_inner()).error = Some(e);
                    }
                })
        };
        let (thread, error) = match thread {
            Ok(t) => (Some(t), None),
            Err(e) => (None, Some(format!("cannot start the webcam thread: {e}"))),
        };
        shared.lock().unwrap_or_else(|e| e.into_inner()).error = error;
        WebcamState {
            drive: drive.clone(),
            shared,
            stop,
            thread,
            reported: false,
        }
    }
}

/// Starts the capture thread of each new (or changed) [`WebcamDrive`],
/// logs its error once, and applies its newest frame.
pub fn capture_webcam_drives(
    mut commands: Commands,
    models: Res<Assets<AvatarPackage>>,
    mut drives: Query<(Entity, &WebcamDrive, &mut Avatar, Option<&mut WebcamState>)>,
) {
    for (entity, drive, mut avatar, state) in &mut drives {
        let Some(mut state) = state.filter(|s| &s.drive == drive) else {
            commands.entity(entity).insert(WebcamState::start(drive));
            continue;
        };
        let (latest, error) = {
            let mut s = state.shared.lock().unwrap_or_else(|e| e.into_inner());
            (s.latest.take(), s.error.clone())
        };
        if let Some(e) = error
            && !state.reported
        {
            error!("avatar {entity}: webcam drive: {e}");
            state.reported = true;
        }
        if let Some(frame) = latest {
            let model = models.get(&avatar.package);
            super::livelink::apply_frame(&mut avatar, &frame, model, false);
            commands.entity(entity).insert(LiveLinkFrame(frame));
        }
    }
}

/// Runs [`WebcamDrive`]s (with the Live Link sources, before the drive is
/// resolved).
pub struct WebcamDrivePlugin;

impl Plugin for WebcamDrivePlugin {
    fn build(&self, app: &mut App) {
        configure_sets(app);
        app.add_systems(
            PostUpdate,
            capture_webcam_drives.in_set(TravatarSystems::Drive),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outputs_map_by_name_and_pixels_by_layout() {
        let names: Vec<String> = ["_neutral", "jawOpen", "notAName"]
            .map(String::from)
            .to_vec();
        let f = to_frame(&[0.9, 0.5, 0.7], &names);
        assert_eq!(f.weight("JawOpen"), Some(0.5));
        assert_eq!(f.weights.iter().sum::<f32>(), 0.5);
        let f = to_frame(&[0.25; arkit::COUNT], &[]);
        assert!(f.weights.iter().all(|&w| w == 0.25));

        // A 2x1 image (red, green) into 1x2 NCHW and NHWC inputs.
        let rgb = [255, 0, 0, 0, 255, 0];
        let input = |nchw| Input {
            name: "image".into(),
            nchw,
            height: 1,
            width: 2,
        };
        assert_eq!(
            to_input(&rgb, 2, 1, &input(true)),
            [1.0, 0.0, 0.0, 1.0, 0.0, 0.0]
        );
        assert_eq!(
            to_input(&rgb, 2, 1, &input(false)),
            [1.0, 0.0, 0.0, 0.0, 1.0, 0.0]
        );
    }
}
