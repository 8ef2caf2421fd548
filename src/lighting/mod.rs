//! Lighting: each avatar's [`AvatarLighting`] (a source, an exposure, a
//! rotation, automatic exposure) becomes the light vector the decoders take
//! ([`ResolvedLight`]), in the package's rig order.
//!
//! Sources ([`LightSource`]): a uniform environment, an explicit light
//! vector, SH coefficients (DPR's convention, [`travatar_core::envmap::sh`]),
//! a lat-long HDR map (a Bevy `Image` or a `.exr`/`.hdr` file read by
//! [`travatar_core::envmap`]), or the main camera's `Skybox` (else its
//! `EnvironmentMapLight`) cubemap, read on the CPU. Maps become light
//! vectors as `travatar-capture lights` does: per light, the solid-angle
//! weighted mean radiance of its cell ([`travatar_core::envmap::CellTable`],
//! cached per map size and rotation).
//!
//! The vector is recomputed only when something it depends on changes: the
//! component, the model (loaded or reloaded), or the source image (loaded or
//! modified; for the camera source, the camera's cubemap handle).
//!
//! The capture lit the head facing +z: map and SH sources are turned by
//! [`AvatarLighting::rotation_deg`] (plus, for the camera source, the yaw of
//! the skybox's own `rotation`) and against the head's yaw (entity and head
//! pose, whole degrees), so the light stays where the world has it as the
//! avatar turns. Pitch and roll of the head are not compensated.

pub mod convert;

use crate::asset::AvatarPackage;
use crate::avatar::{
    Avatar, AvatarCamera, LightingError, ResolvedLight, TravatarSystems, configure_sets,
    main_camera,
};
use crate::error::report;
use crate::runtime::LightInput;
use bevy::asset::UntypedAssetId;
use bevy::light::{EnvironmentMapLight, Skybox};
use bevy::platform::collections::HashMap;
use bevy::prelude::*;
use convert::{auto_exposure_gain, image_to_envmap, scaled};
use std::path::PathBuf;
use std::sync::Arc;
use travatar_core::envmap::sh::sh_to_light_vector;
use travatar_core::envmap::{CellMode, EnvMap, LightVector, TableCache};

/// Size of the lat-long table used for SH sources' cell solid angles.
const SH_TABLE: (usize, usize) = (128, 64);

/// Where an avatar's light comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum LightSource {
    /// A uniform environment of this linear RGB radiance.
    Uniform([f32; 3]),
    /// An explicit light vector (rig order, one entry per light of the
    /// package; not rotated).
    Vector(LightVector),
    /// DPR spherical harmonics, 9 coefficients per colour channel (RGB).
    Sh([[f64; 9]; 3]),
    /// A lat-long HDR map held as a Bevy image (its pixels on the CPU).
    Equirect(Handle<Image>),
    /// A lat-long `.exr` or `.hdr` file, read once.
    EquirectFile(PathBuf),
    /// The main camera's `Skybox` cubemap, else its `EnvironmentMapLight`
    /// specular map (mip 0), read on the CPU.
    CameraEnvironment,
}

/// An avatar's lighting ([`AvatarLightingPlugin`] makes it a required
/// component of [`Avatar`]; the default is a uniform environment at the
/// training frames' mean brightness).
#[derive(Component, Clone, Debug, PartialEq)]
pub struct AvatarLighting {
    /// The source.
    pub source: LightSource,
    /// Exposure in stops: the light vector is multiplied by `2^exposure_ev`
    /// (after the automatic exposure).
    pub exposure_ev: f32,
    /// Turns map and SH sources about +y, degrees (`--rotate` of
    /// `travatar-capture lights`).
    pub rotation_deg: f32,
    /// Scales the vector so that its total is the package's
    /// `light_scale.mean_sum` (docs/package.md), so that maps of any
    /// brightness light the avatar as the average training frame did.
    pub auto_exposure: bool,
}

impl Default for AvatarLighting {
    fn default() -> Self {
        AvatarLighting::new(LightSource::Uniform([1.0; 3]))
    }
}

impl AvatarLighting {
    /// `source` with automatic exposure, 0 EV, no rotation.
    pub fn new(source: LightSource) -> Self {
        AvatarLighting {
            source,
            exposure_ev: 0.0,
            rotation_deg: 0.0,
            auto_exposure: true,
        }
    }

    /// An explicit vector in the training's units (no automatic exposure).
    pub fn vector(light: LightVector) -> Self {
        AvatarLighting {
            auto_exposure: false,
            ..AvatarLighting::new(LightSource::Vector(light))
        }
    }
}

/// What a [`ResolvedLight`] was computed from, beyond the component itself.
#[derive(Component, Clone, Debug, PartialEq)]
pub struct LightingKey {
    model: AssetId<AvatarPackage>,
    model_generation: u64,
    image: Option<(UntypedAssetId, u64, u32)>,
    head_yaw: i32,
}

/// Caches of the lighting system: cell tables and files read.
#[derive(Default)]
pub struct LightingCache {
    tables: TableCache,
    files: HashMap<PathBuf, Result<Arc<EnvMap>, LightingError>>,
    /// Images read as maps, with the generation they were read at.
    images: HashMap<UntypedAssetId, (u64, Result<Arc<EnvMap>, LightingError>)>,
}

impl LightingCache {
    /// `image` (asset `id` at `generation`) as a lat-long map, read once
    /// per generation.
    fn image_map(
        &mut self,
        id: UntypedAssetId,
        generation: u64,
        image: &Image,
        what: &str,
    ) -> Result<Arc<EnvMap>, LightingError> {
        match self.images.get(&id) {
            Some((g, m)) if *g == generation => m.clone(),
            _ => {
                let m = image_to_envmap(image, what)
                    .map(Arc::new)
                    .map_err(LightingError::Image);
                self.images.insert(id, (generation, m.clone()));
                m
            }
        }
    }
}

/// The map a [`LightSource::Equirect`] or [`LightSource::CameraEnvironment`]
/// source reads (its image as a lat-long map, [`convert::image_to_envmap`]).
#[derive(Clone, Copy, Debug)]
pub struct SourceMap<'a> {
    /// The map.
    pub map: &'a EnvMap,
    /// How far it is turned about +y already, degrees (a skybox's
    /// rotation), added to [`AvatarLighting::rotation_deg`].
    pub rotation_deg: f32,
}

/// The light vector of `lighting` for `model`; `image` is the source's map
/// (its image, or the camera's cubemap, read as a map) when the source needs
/// one.
pub fn light_vector(
    lighting: &AvatarLighting,
    model: &AvatarPackage,
    image: Option<SourceMap<'_>>,
    cache: &mut LightingCache,
) -> Result<LightVector, LightingError> {
    let n = model.n_lights();
    let dirs = model.light_directions();
    let rotate = lighting.rotation_deg as f64;
    let image_rotate = rotate + image.map_or(0.0, |i| i.rotation_deg as f64);
    let from_map = |map: &EnvMap, rotate: f64, cache: &mut LightingCache| {
        let table = cache
            .tables
            .get(&dirs, map.width, map.height, CellMode::Sphere, rotate)?;
        Ok::<_, LightingError>(table.convert(map, 0.0)?)
    };
    let raw = match &lighting.source {
        LightSource::Uniform(rgb) => LightVector {
            r: vec![rgb[0]; n],
            g: vec![rgb[1]; n],
            b: vec![rgb[2]; n],
        },
        LightSource::Vector(v) => {
            if v.r.len() != n || v.g.len() != n || v.b.len() != n {
                return Err(LightingError::VectorLength {
                    r: v.r.len(),
                    g: v.g.len(),
                    b: v.b.len(),
                    n,
                });
            }
            if v.r
                .iter()
                .chain(&v.g)
                .chain(&v.b)
                .any(|x| !x.is_finite() || *x < 0.0)
            {
                return Err(LightingError::VectorValues);
            }
            v.clone()
        }
        LightSource::Sh(coeffs) => {
            let table =
                cache
                    .tables
                    .get(&dirs, SH_TABLE.0, SH_TABLE.1, CellMode::Sphere, rotate)?;
            let ch = |c: usize| {
                sh_to_light_vector(&coeffs[c], table.light_directions(), table.solid_angles())
                    .map_err(LightingError::from)
            };
            LightVector {
                r: ch(0)?,
                g: ch(1)?,
                b: ch(2)?,
            }
        }
        LightSource::EquirectFile(path) => {
            let map = cache
                .files
                .entry(path.clone())
                .or_insert_with(|| {
                    EnvMap::load(path)
                        .map(|(m, _)| Arc::new(m))
                        .map_err(LightingError::from)
                })
                .clone()?;
            from_map(&map, rotate, cache)?
        }
        LightSource::Equirect(_) | LightSource::CameraEnvironment => {
            let source = image.ok_or(match lighting.source {
                LightSource::CameraEnvironment => LightingError::NoCameraEnvironment,
                _ => LightingError::ImageNotLoaded,
            })?;
            from_map(source.map, image_rotate, cache)?
        }
    };
    let mut gain = (lighting.exposure_ev as f64).exp2() as f32;
    if lighting.auto_exposure {
        gain *= auto_exposure_gain(&raw, model.manifest.light_scale.mean_sum);
    }
    if !gain.is_finite() {
        return Err(LightingError::Exposure(lighting.exposure_ev));
    }
    Ok(scaled(&raw, gain))
}

/// The turn about +y (degrees) of a cubemap rotation as Bevy applies it
/// (`rotation` maps the map's directions to the world's): only its yaw
/// counts.
fn yaw_deg(rotation: Quat) -> f32 {
    rotation.to_euler(EulerRot::YXZ).0.to_degrees()
}

/// The image a source reads and its turn about +y (degrees): the main
/// camera's skybox, else its environment map light, for
/// [`LightSource::CameraEnvironment`].
fn source_image(
    source: &LightSource,
    camera: Option<(Option<&Skybox>, Option<&EnvironmentMapLight>)>,
) -> Option<(Handle<Image>, f32)> {
    match source {
        LightSource::Equirect(h) => Some((h.clone(), 0.0)),
        LightSource::CameraEnvironment => {
            let (sky, env) = camera?;
            sky.and_then(|s| s.image.clone().map(|i| (i, yaw_deg(s.rotation))))
                .or_else(|| env.map(|e| (e.specular_map.clone(), yaw_deg(e.rotation))))
        }
        _ => None,
    }
}

/// The 3D cameras, as the lighting system reads them.
type CameraQuery<'w, 's> = Query<
    'w,
    's,
    (
        Entity,
        &'static Camera,
        Has<AvatarCamera>,
        Option<&'static Skybox>,
        Option<&'static EnvironmentMapLight>,
    ),
    With<Camera3d>,
>;

/// The avatars, as the lighting system reads them.
type AvatarQuery<'w, 's> = Query<
    'w,
    's,
    (
        Entity,
        &'static Avatar,
        &'static GlobalTransform,
        Ref<'static, AvatarLighting>,
        Option<&'static LightingKey>,
        Option<&'static ResolvedLight>,
    ),
>;

/// True for sources that turn with [`AvatarLighting::rotation_deg`] (and
/// with the head).
fn turns(source: &LightSource) -> bool {
    !matches!(source, LightSource::Uniform(_) | LightSource::Vector(_))
}

/// Recomputes each avatar's [`ResolvedLight`] when its inputs change. Map
/// and SH sources are turned against the head's yaw (to whole degrees) so
/// that the light comes from the same world directions whichever way the
/// avatar faces.
#[allow(
    clippy::too_many_arguments,
    reason = "a Bevy system: each argument is one resource or query it reads"
)]
pub fn update_lighting(
    mut commands: Commands,
    models: Res<Assets<AvatarPackage>>,
    images: Res<Assets<Image>>,
    mut image_events: MessageReader<AssetEvent<Image>>,
    mut model_events: MessageReader<AssetEvent<AvatarPackage>>,
    mut generations: Local<HashMap<UntypedAssetId, u64>>,
    mut cache: Local<LightingCache>,
    cameras: CameraQuery,
    avatars: AvatarQuery,
) {
    for e in image_events.read() {
        if let AssetEvent::Added { id }
        | AssetEvent::Modified { id }
        | AssetEvent::LoadedWithDependencies { id } = e
        {
            *generations.entry(id.untyped()).or_default() += 1;
        }
    }
    for e in model_events.read() {
        if let AssetEvent::LoadedWithDependencies { id } | AssetEvent::Modified { id } = e {
            *generations.entry(id.untyped()).or_default() += 1;
        }
    }
    let main = main_camera(cameras.iter().map(|(e, c, m, ..)| (e, c, m)));
    let camera = main
        .and_then(|e| cameras.get(e).ok())
        .map(|(_, _, _, s, l)| (s, l));
    for (entity, avatar, transform, lighting, key, current) in &avatars {
        let Some(model) = models.get(&avatar.package) else {
            continue;
        };
        let handle = source_image(&lighting.source, camera);
        let head = transform.compute_transform().rotation * avatar.head_pose.rotation;
        let head_yaw = if turns(&lighting.source) {
            yaw_deg(head).round() as i32
        } else {
            0
        };
        let image_generation = |h: &Handle<Image>| {
            let id = h.id().untyped();
            (id, generations.get(&id).copied().unwrap_or(0))
        };
        let new_key = LightingKey {
            model: avatar.package.id(),
            model_generation: generations
                .get(&avatar.package.id().untyped())
                .copied()
                .unwrap_or(0),
            image: handle.as_ref().map(|(h, yaw)| {
                let (id, g) = image_generation(h);
                (id, g, yaw.to_bits())
            }),
            head_yaw,
        };
        if current.is_some() && !lighting.is_changed() && key == Some(&new_key) {
            continue;
        }
        let what = match &lighting.source {
            LightSource::CameraEnvironment => "the main camera's environment cubemap".to_string(),
            _ => handle
                .as_ref()
                .and_then(|(h, _)| h.path().map(|p| p.to_string()))
                .unwrap_or_else(|| "the environment image".to_string()),
        };
        let map = match &handle {
            Some((h, yaw)) => {
                // Still loading: its load event will bring us back.
                let Some(image) = images.get(h) else {
                    continue;
                };
                let (id, g) = image_generation(h);
                Some(cache.image_map(id, g, image, &what).map(|m| (m, *yaw)))
            }
            None => None,
        };
        let turned = AvatarLighting {
            rotation_deg: lighting.rotation_deg - head_yaw as f32,
            ..(*lighting).clone()
        };
        let light = match map.transpose() {
            Ok(map) => light_vector(
                &turned,
                model,
                map.as_ref().map(|(m, yaw)| SourceMap {
                    map: m,
                    rotation_deg: *yaw,
                }),
                &mut cache,
            ),
            Err(e) => Err(e),
        };
        let light = light.map(|v| LightInput::from_channels(v.r, v.g, v.b));
        if let Err(e) = &light {
            error!("avatar {entity}: lighting: {}", report(e));
        }
        commands
            .entity(entity)
            .insert((ResolvedLight(light), new_key));
    }
}

/// Keeps every avatar's [`ResolvedLight`] up to date ([`update_lighting`],
/// in [`TravatarSystems::Light`]); makes [`AvatarLighting`] a required
/// component of [`Avatar`].
pub struct AvatarLightingPlugin;

impl Plugin for AvatarLightingPlugin {
    fn build(&self, app: &mut App) {
        configure_sets(app);
        app.register_required_components::<Avatar, AvatarLighting>()
            .add_systems(PostUpdate, update_lighting.in_set(TravatarSystems::Light));
    }
}
