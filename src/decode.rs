//! Decoding: every frame, per [`Avatar`], the decoders' inputs (the code
//! from its drive, its light vector, the view direction of the main camera
//! in the head's frame) are compared with those of its last decode; when
//! they differ a decode is started on the `AsyncComputeTaskPool` (one in
//! flight per avatar, never waited for), and each finished decode becomes
//! the entity's [`AvatarPrimitives`]: the newest finished one is what is
//! shown, while the next decode takes the newest inputs.
//!
//! The session is the model's ([`crate::asset::AvatarPackage::decoder`], one
//! per loaded package). Without ONNX Runtime, with a package that failed to
//! load, or with a decode that fails, an error is logged once and the app
//! goes on without that avatar.

use crate::asset::AvatarPackage;
use crate::avatar::{
    Avatar, AvatarCamera, AvatarFrame, AvatarPrimitives, ExpressionInput, ResolvedLight,
    TravatarSystems, configure_sets, main_camera,
};
use crate::coords::MM_TO_M;
use crate::error::report;
use crate::runtime::{DecodeInput, DecodeOutput, RuntimeError};
use bevy::asset::LoadState;
use bevy::math::{Mat3, Vec3};
use bevy::prelude::*;
use bevy::tasks::{AsyncComputeTaskPool, Task, futures::check_ready};
use std::sync::Arc;
use std::time::{Duration, Instant};
use travatar_core::primitives::{PrimitiveLayout, compose_posed};

/// Why a decode failed.
#[derive(Debug, thiserror::Error)]
pub enum DecodeError {
    /// ONNX Runtime refused the inputs or failed to run.
    #[error("the decoders did not run")]
    Runtime(#[source] RuntimeError),
    /// The decoded tensors do not make a frame (degenerate mesh frames,
    /// non-finite primitives).
    #[error("the decoded primitives are refused")]
    Compose(#[source] travatar_core::Error),
}

/// What a decode was made from.
#[derive(Clone, Debug, PartialEq)]
struct Request {
    model: AssetId<AvatarPackage>,
    /// The session's address: a reloaded package has a new one.
    session: usize,
    input: DecodeInput,
    head_rotation: Mat3,
    head_translation_m: Vec3,
}

/// An avatar's decoding state.
#[derive(Component, Default)]
pub struct DecodeState {
    task: Option<Task<Result<(AvatarFrame, Duration), DecodeError>>>,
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

    /// The expression code of the newest decode started (in flight or
    /// shown).
    pub fn requested_code(&self) -> Option<&[f32]> {
        self.last.as_ref().map(|r| r.input.z.as_slice())
    }

    /// The error this avatar reported last (its package failed to load, it
    /// cannot be decoded, its last decode failed), until a decode succeeds.
    pub fn error(&self) -> Option<&str> {
        self.reported.as_deref()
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
    display_gain: f32,
}

/// The frame of one decode: the mesh frames of the decoded vertices
/// composed with the primitive deltas (MVP's model-frame `dpos`), posed by
/// the head pose (rotation, translation in metres), and the voxels
/// interleaved `[p][z][y][x][rgba]` with colour and density clipped at 0,
/// the colour times `display_gain` (the package's
/// `light_scale.display_gain`: radiance as the capture's cameras recorded
/// it; the marcher is linear in voxel colour, so this scales the picture).
pub fn compose_frame(
    layout: &PrimitiveLayout,
    m: usize,
    volradius_mm: f32,
    display_gain: f32,
    out: &DecodeOutput,
    head_rotation: Mat3,
    head_translation_m: Vec3,
) -> travatar_core::Result<AvatarFrame> {
    let vertices: Vec<Vec3> = out
        .vertices
        .chunks_exact(3)
        .map(|v| Vec3::new(v[0], v[1], v[2]))
        .collect();
    let t = head_translation_m / (volradius_mm * MM_TO_M);
    let prims = compose_posed(layout, &vertices, &out.transforms, head_rotation, t)?;
    AvatarFrame::new(prims, out.voxels_rgba_scaled(display_gain), m, volradius_mm)
}

/// Applies finished decodes and starts new ones (see the module docs).
#[allow(
    clippy::type_complexity,
    reason = "one query of the avatar's inputs and decode state"
)]
pub fn decode_avatars(
    mut commands: Commands,
    models: Res<Assets<AvatarPackage>>,
    server: Res<AssetServer>,
    cameras: Query<(Entity, &Camera, &GlobalTransform, Has<AvatarCamera>), With<Camera3d>>,
    mut avatars: Query<(
        Entity,
        &Avatar,
        &GlobalTransform,
        Option<&ExpressionInput>,
        Option<&ResolvedLight>,
        &mut DecodeState,
    )>,
) {
    let main = main_camera(cameras.iter().map(|(e, c, _, m)| (e, c, m)));
    let eye = main
        .and_then(|e| cameras.get(e).ok())
        .map(|(_, _, t, _)| t.translation());
    for (entity, avatar, transform, code, light, mut state) in &mut avatars {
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
                        Err(e) => state.report(entity, format!("decode failed: {}", report(&e))),
                    }
                }
            }
        }
        let Some(model) = models.get(&avatar.package) else {
            if let Some(LoadState::Failed(e)) = server.get_load_state(&avatar.package) {
                state.report(entity, format!("its package failed to load: {e}"));
            }
            continue;
        };
        let decoder = match &model.decoder {
            Ok(d) => d.clone(),
            Err(why) => {
                state.report(entity, format!("cannot decode: {}", report(why)));
                continue;
            }
        };
        let (Some(ExpressionInput(Ok(z))), Some(ResolvedLight(Ok(light)))) = (code, light) else {
            continue;
        };
        // As in training: the direction from the model's origin (the
        // entity, without scale) to the eye, turned into the head's frame
        // by the head pose's rotation (`infer::view_direction` and
        // `ViewFrame::Head` of the trainer).
        let entity = Transform {
            scale: Vec3::ONE,
            ..transform.compute_transform()
        };
        let head_rotation = Mat3::from_quat(avatar.head_pose.rotation.normalize());
        let view = eye
            .map(|e| head_rotation.transpose() * entity.to_matrix().inverse().transform_point3(e))
            .and_then(|v| v.try_normalize())
            .unwrap_or(Vec3::Z);
        let request = Request {
            model: avatar.package.id(),
            session: Arc::as_ptr(&decoder) as usize,
            input: DecodeInput {
                z: z.clone(),
                light: light.clone(),
                view_dir: view.to_array(),
            },
            head_rotation,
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
            display_gain: model.manifest.light_scale.display_gain_or_one(),
        };
        let job = request.clone();
        state.task = Some(AsyncComputeTaskPool::get().spawn(async move {
            let t0 = Instant::now();
            let out = decoder.run(&job.input).map_err(DecodeError::Runtime)?;
            let frame = compose_frame(
                &composer.layout,
                composer.m,
                composer.volradius_mm,
                composer.display_gain,
                &out,
                job.head_rotation,
                job.head_translation_m,
            )
            .map_err(DecodeError::Compose)?;
            Ok((frame, t0.elapsed()))
        }));
        state.last = Some(request);
    }
}

/// Decodes avatars ([`decode_avatars`], in [`TravatarSystems::Decode`]);
/// makes [`DecodeState`] a required component of [`Avatar`].
pub struct AvatarDecodePlugin;

impl Plugin for AvatarDecodePlugin {
    fn build(&self, app: &mut App) {
        configure_sets(app);
        app.register_required_components::<Avatar, DecodeState>()
            .add_systems(PostUpdate, decode_avatars.in_set(TravatarSystems::Decode));
    }
}
