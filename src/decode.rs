//! Decoding: every frame, per [`Avatar`], the decoders' inputs (the code
//! from its drive, its light vector, the view direction of the main camera
//! in the head's frame) are compared with those of its last decode; when
//! they differ a decode is started on the `AsyncComputeTaskPool` (one in
//! flight per avatar, never waited for), and each finished decode becomes
//! the entity's [`AvatarPrimitives`]: the newest finished one is what is
//! shown, while the next decode takes the newest inputs.
//!
//! The session is the model's ([`crate::asset::AvatarModel::decoder`], one
//! per loaded package). Without ONNX Runtime, with a package that failed to
//! load, or with a decode that fails, an error is logged once and the app
//! goes on without that avatar.

use crate::asset::AvatarModel;
use crate::avatar::{AvatarFrame, AvatarPrimitives};
use crate::coords::MM_TO_M;
use crate::drive::{Avatar, ExpressionInput};
use crate::lighting::ResolvedLight;
use crate::runtime::{DecodeInput, DecodeOutput};
use bevy::asset::LoadState;
use bevy::math::{Mat3, Vec3};
use bevy::prelude::*;
use bevy::tasks::{AsyncComputeTaskPool, Task, futures::check_ready};
use bevy::transform::TransformSystems;
use std::sync::Arc;
use std::time::{Duration, Instant};
use travatar_core::primitives::{DposFrame, PrimitiveLayout, compose_channels};

/// Marks the camera avatars are decoded for (their view direction). Without
/// one, the active 3D camera of the highest `order` is the main camera.
#[derive(Component, Clone, Copy, Debug, Default)]
pub struct AvatarCamera;

/// The main camera among `(entity, camera, marked)`: an active marked one,
/// else the active one of the highest order (the earliest entity on ties).
pub fn main_camera<'a>(
    cameras: impl Iterator<Item = (Entity, &'a Camera, bool)>,
) -> Option<Entity> {
    cameras
        .filter(|(_, c, _)| c.is_active)
        .max_by_key(|(e, c, marked)| (*marked, c.order, std::cmp::Reverse(*e)))
        .map(|(e, ..)| e)
}

/// The decoding systems (in `PostUpdate`, after transform propagation).
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct DecodeSystems;

/// What a decode was made from.
#[derive(Clone, Debug, PartialEq)]
struct Request {
    model: AssetId<AvatarModel>,
    /// The session's address: a reloaded package has a new one.
    session: usize,
    input: DecodeInput,
    head_rotation: Mat3,
    head_translation_m: Vec3,
}

/// An avatar's decoding state.
#[derive(Component, Default)]
pub struct DecodeState {
    task: Option<Task<Result<(AvatarFrame, Duration), String>>>,
    last: Option<Request>,
    reported: Option<String>,
    current: bool,
    /// Wall time of the last finished decode (inference and composition).
    pub last_duration: Option<Duration>,
    /// Decodes finished and applied.
    pub decodes: u64,
}

impl DecodeState {
    /// True while a decode runs.
    pub fn in_flight(&self) -> bool {
        self.task.is_some()
    }

    /// True when the avatar shows the decode of this frame's inputs (as of
    /// the last decoding pass): nothing is in flight and nothing changed.
    pub fn is_current(&self) -> bool {
        self.current
    }

    fn report(&mut self, entity: Entity, message: String) {
        if self.reported.as_ref() != Some(&message) {
            error!("avatar {entity}: {message}");
            self.reported = Some(message);
        }
    }
}

/// The parts of a model a decode task needs.
struct Composer {
    layout: Arc<PrimitiveLayout>,
    m: usize,
    volradius_mm: f32,
}

/// The frame of one decode: the mesh frames of the decoded vertices
/// composed with the primitive deltas (MVP's model-frame `dpos`), posed by
/// the head pose (rotation, translation in metres), and the voxels
/// interleaved `[p][z][y][x][rgba]` with colour and density clipped at 0.
pub fn compose_frame(
    layout: &PrimitiveLayout,
    m: usize,
    volradius_mm: f32,
    out: &DecodeOutput,
    head_rotation: Mat3,
    head_translation_m: Vec3,
) -> Result<AvatarFrame, String> {
    let vertices: Vec<Vec3> = out
        .vertices
        .chunks_exact(3)
        .map(|v| Vec3::new(v[0], v[1], v[2]))
        .collect();
    let frames = layout.mesh_frames(&vertices).map_err(|e| e.to_string())?;
    let mut prims =
        compose_channels(&frames, &out.transforms, DposFrame::Model).map_err(|e| e.to_string())?;
    let t = head_translation_m / (volradius_mm * MM_TO_M);
    for p in &mut prims {
        p.position = head_rotation * p.position + t;
        p.rotation = head_rotation * p.rotation;
    }
    let clip = |v: f32| if v.is_finite() { v.max(0.0) } else { 0.0 };
    let voxels: Vec<f32> = out
        .opacity
        .iter()
        .zip(out.rgb.chunks_exact(3))
        .flat_map(|(a, c)| [clip(c[0]), clip(c[1]), clip(c[2]), clip(*a)])
        .collect();
    AvatarFrame::new(prims, voxels, m, volradius_mm).map_err(|e| e.to_string())
}

/// Applies finished decodes and starts new ones (see the module docs).
#[allow(clippy::type_complexity)]
pub fn decode_avatars(
    mut commands: Commands,
    models: Res<Assets<AvatarModel>>,
    server: Res<AssetServer>,
    cameras: Query<(Entity, &Camera, &GlobalTransform, Has<AvatarCamera>), With<Camera3d>>,
    mut avatars: Query<(
        Entity,
        &Avatar,
        &GlobalTransform,
        Option<&ExpressionInput>,
        Option<&ResolvedLight>,
        Option<&mut DecodeState>,
    )>,
) {
    let main = main_camera(cameras.iter().map(|(e, c, _, m)| (e, c, m)));
    let eye = main
        .and_then(|e| cameras.get(e).ok())
        .map(|(_, _, t, _)| t.translation());
    for (entity, avatar, transform, code, light, state) in &mut avatars {
        let Some(mut state) = state else {
            commands.entity(entity).insert(DecodeState::default());
            continue;
        };
        if let Some(task) = &mut state.task {
            match check_ready(task) {
                None => continue,
                Some(result) => {
                    state.task = None;
                    match result {
                        Ok((frame, took)) => {
                            state.last_duration = Some(took);
                            state.decodes += 1;
                            state.reported = None;
                            commands
                                .entity(entity)
                                .insert(AvatarPrimitives(Arc::new(frame)));
                        }
                        Err(e) => state.report(entity, format!("decode failed: {e}")),
                    }
                }
            }
        }
        let Some(model) = models.get(&avatar.model) else {
            if let Some(LoadState::Failed(e)) = server.get_load_state(&avatar.model) {
                state.report(entity, format!("its package failed to load: {e}"));
            }
            continue;
        };
        let decoder = match &model.decoder {
            Ok(d) => d.clone(),
            Err(why) => {
                state.report(entity, format!("cannot decode: {why}"));
                continue;
            }
        };
        let (Some(ExpressionInput(Ok(z))), Some(ResolvedLight(Ok(light)))) = (code, light) else {
            continue;
        };
        // The head's frame in the world (metres), without scale.
        let head = transform.compute_transform() * avatar.head_pose;
        let head_frame = Transform {
            scale: Vec3::ONE,
            ..head
        };
        let view = eye
            .map(|e| head_frame.to_matrix().inverse().transform_point3(e))
            .and_then(|v| v.try_normalize())
            .unwrap_or(Vec3::Z);
        let request = Request {
            model: avatar.model.id(),
            session: Arc::as_ptr(&decoder) as usize,
            input: DecodeInput {
                z: z.clone(),
                light: light.clone(),
                view_dir: view.to_array(),
            },
            head_rotation: Mat3::from_quat(avatar.head_pose.rotation.normalize()),
            head_translation_m: avatar.head_pose.translation,
        };
        if state.last.as_ref() == Some(&request) {
            // The shown frame is this request's unless its decode failed.
            state.current = state.reported.is_none();
            continue;
        }
        state.current = false;
        let composer = Composer {
            layout: model.layout.clone(),
            m: model.manifest.config.m,
            volradius_mm: model.volradius_mm(),
        };
        let job = request.clone();
        state.task = Some(AsyncComputeTaskPool::get().spawn(async move {
            let t0 = Instant::now();
            let out = decoder.run(&job.input)?;
            let frame = compose_frame(
                &composer.layout,
                composer.m,
                composer.volradius_mm,
                &out,
                job.head_rotation,
                job.head_translation_m,
            )?;
            Ok((frame, t0.elapsed()))
        }));
        state.last = Some(request);
    }
}

/// Decodes avatars ([`decode_avatars`], in `PostUpdate` after transform
/// propagation).
pub struct AvatarDecodePlugin;

impl Plugin for AvatarDecodePlugin {
    fn build(&self, app: &mut App) {
        app.configure_sets(PostUpdate, DecodeSystems.after(TransformSystems::Propagate))
            .add_systems(PostUpdate, decode_avatars.in_set(DecodeSystems));
    }
}
