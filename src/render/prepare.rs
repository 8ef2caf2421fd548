//! Prepare: pipelines, the avatars' GPU buffers, and per view the uniforms,
//! tile buffers and bind groups the pass ([`super::pass`]) draws with.

use super::MarchLimits;
use super::extract::ExtractedAvatars;
use super::{BIN_SHADER_PATH, MARCH_SHADER_PATH};
use crate::avatar::AvatarFrame;
use bevy::camera::Camera3d;
use bevy::math::{Mat4, Vec3, Vec4};
use bevy::platform::collections::{HashMap, HashSet};
use bevy::prelude::*;
use bevy::render::render_resource::binding_types::{
    storage_buffer_read_only_sized, storage_buffer_sized, texture_depth_2d,
    texture_depth_2d_multisampled, uniform_buffer,
};
use bevy::render::render_resource::*;
use bevy::render::renderer::{RenderDevice, RenderQueue};
use bevy::render::view::{ExtractedView, Msaa, ViewDepthTexture, ViewTarget};
use bevy::shader::ShaderDefVal;
use std::borrow::Cow;
use std::sync::Arc;
use travatar_core::raymarch::DEFAULT_DT;
use travatar_core::raymarch::bvh::aabb;
use travatar_core::raymarch::sample::LocalMap;

/// Screen tile side of the binning, pixels (`TILE` in the shaders).
pub const TILE: u32 = 16;
/// Capacity of a ray's candidate window in the marcher (its private arrays;
/// the shader def `MAX_HITS`); [`MarchLimits::max_hits`] may lower the limit.
pub const MAX_HITS: u32 = 64;
/// Workgroup size of the per-primitive binning passes.
pub const BIN_WORKGROUP: u32 = 64;

/// What one (view, avatar) draw needs; one entry of a dynamic uniform buffer
/// (the `March` struct of the shaders).
#[derive(ShaderType, Clone, Copy, Debug, Default)]
pub struct MarchUniform {
    /// Clip from model space (binning).
    pub clip_from_model: Mat4,
    /// Model space from Bevy view space.
    pub model_from_view: Mat4,
    /// Inverse projection.
    pub view_from_clip: Mat4,
    /// Camera centre in model space.
    pub origin: Vec4,
    /// Viewport origin and size, target pixels.
    pub viewport: Vec4,
    /// Primitives.
    pub n_prim: u32,
    /// Voxels per side.
    pub m: u32,
    /// Tiles per row.
    pub tiles_x: u32,
    /// Tile rows.
    pub tiles_y: u32,
    /// Step, model units.
    pub dt: f32,
    /// Entries of the tile list.
    pub capacity: u32,
    /// Most candidates one window of a ray holds, `1..=MAX_HITS`.
    pub max_hits: u32,
    /// Padding.
    pub _pad1: u32,
}

/// Floats per primitive in the storage buffer: the local map's three rows
/// `(a_i, b_i)` and the padded model-space box (lo, hi), one vec4 each.
pub const PRIM_FLOATS: usize = 20;

/// The primitives as the shaders read them (the reference's `LocalMap` and
/// the BVH's padded boxes, so both marchers test the same numbers).
pub fn gpu_primitives(frame: &AvatarFrame) -> Vec<f32> {
    let mut out = Vec::with_capacity(frame.primitives().len() * PRIM_FLOATS);
    for p in frame.primitives() {
        let map = LocalMap::new(p);
        let rows = map.a.transpose();
        for (r, b) in [
            (rows.x_axis, map.b.x),
            (rows.y_axis, map.b.y),
            (rows.z_axis, map.b.z),
        ] {
            out.extend_from_slice(&[r.x, r.y, r.z, b]);
        }
        let (lo, hi) = aabb(&map);
        out.extend_from_slice(&[lo.x, lo.y, lo.z, 0.0, hi.x, hi.y, hi.z, 0.0]);
    }
    out
}

/// Layouts, shaders and the binning pipelines; the marcher's render pipeline
/// is specialised per view target format and MSAA sample count.
#[derive(Resource)]
pub struct MarchPipelines {
    /// Group 0 of the marcher: uniform + depth (single-sampled, multisampled).
    pub view_layout: [BindGroupLayoutDescriptor; 2],
    /// Group 1 of both shaders: primitives and voxels.
    pub avatar_layout: BindGroupLayoutDescriptor,
    /// Group 2 of the marcher: tile offsets and list.
    pub tiles_layout: BindGroupLayoutDescriptor,
    /// Group 0 of the binning: uniform, counts, offsets, list, rects.
    pub bin_layout: BindGroupLayoutDescriptor,
    /// raymarch.wgsl.
    pub shader: Handle<Shader>,
    /// bin.wgsl's three entry points.
    pub bin_count: CachedComputePipelineId,
    /// Prefix sum.
    pub bin_scan: CachedComputePipelineId,
    /// Fill.
    pub bin_fill: CachedComputePipelineId,
}

/// The marcher's render pipeline variant.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct MarchKey {
    /// The view's main texture format.
    pub format: TextureFormat,
    /// MSAA samples of the view.
    pub samples: u32,
}

impl SpecializedRenderPipeline for MarchPipelines {
    type Key = MarchKey;

    fn specialize(&self, key: MarchKey) -> RenderPipelineDescriptor {
        let ms = key.samples > 1;
        let mut shader_defs = vec![ShaderDefVal::UInt("MAX_HITS".into(), MAX_HITS)];
        if ms {
            shader_defs.push("MULTISAMPLED".into());
        }
        // Premultiplied "over": out = src + (1 - src_alpha) dst.
        let over = BlendComponent {
            src_factor: BlendFactor::One,
            dst_factor: BlendFactor::OneMinusSrcAlpha,
            operation: BlendOperation::Add,
        };
        RenderPipelineDescriptor {
            label: Some("travatar_march_pipeline".into()),
            layout: vec![
                self.view_layout[ms as usize].clone(),
                self.avatar_layout.clone(),
                self.tiles_layout.clone(),
            ],
            vertex: VertexState {
                shader: self.shader.clone(),
                shader_defs: shader_defs.clone(),
                entry_point: Some(Cow::Borrowed("vertex")),
                buffers: vec![],
            },
            fragment: Some(FragmentState {
                shader: self.shader.clone(),
                shader_defs,
                entry_point: Some(Cow::Borrowed("fragment")),
                targets: vec![Some(ColorTargetState {
                    format: key.format,
                    blend: Some(BlendState {
                        color: over,
                        alpha: over,
                    }),
                    write_mask: ColorWrites::ALL,
                })],
            }),
            multisample: MultisampleState {
                count: key.samples,
                ..default()
            },
            ..default()
        }
    }
}

/// Creates the layouts and queues the pipelines (render-world startup).
pub fn init_pipelines(
    mut commands: Commands,
    asset_server: Res<AssetServer>,
    cache: Res<PipelineCache>,
) {
    let storage_ro = || storage_buffer_read_only_sized(false, None);
    let storage_rw = || storage_buffer_sized(false, None);
    let view_layout = [false, true].map(|ms| {
        BindGroupLayoutDescriptor::new(
            "travatar_march_view_layout",
            &BindGroupLayoutEntries::sequential(
                ShaderStages::FRAGMENT,
                (
                    uniform_buffer::<MarchUniform>(true),
                    if ms {
                        texture_depth_2d_multisampled()
                    } else {
                        texture_depth_2d()
                    },
                ),
            ),
        )
    });
    let avatar_layout = BindGroupLayoutDescriptor::new(
        "travatar_avatar_layout",
        &BindGroupLayoutEntries::sequential(
            ShaderStages::FRAGMENT | ShaderStages::COMPUTE,
            (storage_ro(), storage_ro()),
        ),
    );
    let tiles_layout = BindGroupLayoutDescriptor::new(
        "travatar_tiles_layout",
        &BindGroupLayoutEntries::sequential(ShaderStages::FRAGMENT, (storage_ro(), storage_ro())),
    );
    let bin_layout = BindGroupLayoutDescriptor::new(
        "travatar_bin_layout",
        &BindGroupLayoutEntries::sequential(
            ShaderStages::COMPUTE,
            (
                uniform_buffer::<MarchUniform>(true),
                storage_rw(),
                storage_rw(),
                storage_rw(),
                storage_rw(),
            ),
        ),
    );
    let shader = asset_server.load(MARCH_SHADER_PATH);
    let bin_shader: Handle<Shader> = asset_server.load(BIN_SHADER_PATH);
    let bin = |entry: &'static str| {
        cache.queue_compute_pipeline(ComputePipelineDescriptor {
            label: Some(format!("travatar_bin_{entry}").into()),
            layout: vec![bin_layout.clone(), avatar_layout.clone()],
            shader: bin_shader.clone(),
            entry_point: Some(Cow::Borrowed(entry)),
            zero_initialize_workgroup_memory: true,
            ..default()
        })
    };
    let (bin_count, bin_scan, bin_fill) = (bin("count"), bin("scan"), bin("fill"));
    commands.insert_resource(MarchPipelines {
        view_layout,
        avatar_layout,
        tiles_layout,
        bin_layout,
        shader,
        bin_count,
        bin_scan,
        bin_fill,
    });
}

/// One avatar's frame on the GPU.
pub struct GpuAvatar {
    frame: Arc<AvatarFrame>,
    _prims: Buffer,
    _voxels: Buffer,
    /// Group 1 of both shaders.
    pub bind_group: BindGroup,
    /// Primitives.
    pub n_prim: u32,
    /// Voxels per side.
    pub m: u32,
    /// Centre of the primitives' bounds, model space (draw order).
    pub centre: Vec3,
}

/// The GPU frames, by main-world avatar entity.
#[derive(Resource, Default)]
pub struct GpuAvatars(pub HashMap<Entity, GpuAvatar>);

/// Uploads new and changed frames (a different `Arc` than last upload) and
/// drops the buffers of avatars that are gone.
pub fn upload_avatars(
    extracted: Res<ExtractedAvatars>,
    mut gpu: ResMut<GpuAvatars>,
    device: Res<RenderDevice>,
    pipelines: Res<MarchPipelines>,
    cache: Res<PipelineCache>,
) {
    let live: HashSet<Entity> = extracted.0.iter().map(|a| a.entity).collect();
    gpu.0.retain(|e, _| live.contains(e));
    for a in &extracted.0 {
        if gpu
            .0
            .get(&a.entity)
            .is_some_and(|g| Arc::ptr_eq(&g.frame, &a.frame))
        {
            continue;
        }
        let f = &a.frame;
        let prims = device.create_buffer_with_data(&BufferInitDescriptor {
            label: Some("travatar_primitives"),
            contents: bytemuck::cast_slice(&gpu_primitives(f)),
            usage: BufferUsages::STORAGE,
        });
        let voxels = device.create_buffer_with_data(&BufferInitDescriptor {
            label: Some("travatar_voxels"),
            contents: bytemuck::cast_slice(f.voxels()),
            usage: BufferUsages::STORAGE,
        });
        let bind_group = device.create_bind_group(
            "travatar_avatar_bind_group",
            &cache.get_bind_group_layout(&pipelines.avatar_layout),
            &BindGroupEntries::sequential((prims.as_entire_binding(), voxels.as_entire_binding())),
        );
        let b = travatar_core::primitives::aabb_of(f.primitives());
        gpu.0.insert(
            a.entity,
            GpuAvatar {
                frame: f.clone(),
                _prims: prims,
                _voxels: voxels,
                bind_group,
                n_prim: f.primitives().len() as u32,
                m: f.m() as u32,
                centre: b.center(),
            },
        );
    }
}

/// Lets the marcher read every 3D view's depth buffer (adds
/// `TEXTURE_BINDING` to the depth texture's usages, before the depth
/// textures are made).
pub fn enable_depth_sampling(mut cameras: Query<&mut Camera3d>) {
    for mut c in &mut cameras {
        let usage = TextureUsages::from(c.depth_texture_usages);
        if !usage.contains(TextureUsages::TEXTURE_BINDING) {
            c.depth_texture_usages = (usage | TextureUsages::TEXTURE_BINDING).into();
        }
    }
}

/// Counters of the current frame, for tests and diagnostics.
#[derive(Resource, Default, Clone, Copy, Debug)]
pub struct MarchStats {
    /// Avatar draws encoded this frame, over all views.
    pub draws: u32,
}

/// Resets [`MarchStats`] at the start of each frame's preparation.
pub fn reset_stats(mut stats: ResMut<MarchStats>) {
    *stats = MarchStats::default();
}

/// The per-draw uniforms of this frame.
#[derive(Resource, Default)]
pub struct MarchUniforms(pub DynamicUniformBuffer<MarchUniform>);

/// Tile buffers of one (view, avatar) pair, kept across frames.
pub struct TileSet {
    counts: Buffer,
    offsets: Buffer,
    list: Buffer,
    rects: Buffer,
    n_tiles: u32,
    capacity: u32,
    n_prim: u32,
}

/// Tile buffers by (view, avatar).
#[derive(Resource, Default)]
pub struct TileBuffers(HashMap<(Entity, Entity), TileSet>);

/// Entries of a tile list for `n_prim` primitives.
pub fn tile_capacity(n_prim: u32) -> u32 {
    (n_prim.saturating_mul(32)).clamp(1 << 14, 1 << 24)
}

/// One avatar drawn in one view.
pub struct AvatarDraw {
    /// Main-world avatar entity.
    pub avatar: Entity,
    /// Dynamic offset of its [`MarchUniform`].
    pub offset: u32,
    /// Group 0 of the binning.
    pub bin_group: BindGroup,
    /// Group 2 of the marcher.
    pub tiles_group: BindGroup,
    /// Cleared before binning.
    pub counts: Buffer,
    /// Primitives.
    pub n_prim: u32,
}

/// What the pass draws in a view: avatars far to near.
#[derive(Component)]
pub struct ViewAvatarDraws {
    /// The marcher for this view's format and samples.
    pub pipeline: CachedRenderPipelineId,
    /// Group 0 of the marcher (uniform, depth).
    pub view_group: BindGroup,
    /// Far to near.
    pub draws: Vec<AvatarDraw>,
}

/// Per view: the draws of the visible avatars, sorted far to near by the
/// distance from the camera to each avatar's centre, with their uniforms,
/// tile buffers and bind groups.
#[allow(clippy::too_many_arguments)]
pub fn prepare_views(
    mut commands: Commands,
    views: Query<(Entity, &ExtractedView, &ViewDepthTexture, &Msaa), With<ViewTarget>>,
    extracted: Res<ExtractedAvatars>,
    gpu: Res<GpuAvatars>,
    pipelines: Res<MarchPipelines>,
    mut specialized: ResMut<SpecializedRenderPipelines<MarchPipelines>>,
    cache: Res<PipelineCache>,
    mut uniforms: ResMut<MarchUniforms>,
    mut tiles: ResMut<TileBuffers>,
    limits: Res<MarchLimits>,
    device: Res<RenderDevice>,
    queue: Res<RenderQueue>,
) {
    uniforms.0.clear();
    let mut used = HashSet::new();
    let mut per_view = Vec::new();
    for (view_entity, view, depth, msaa) in &views {
        if extracted.0.is_empty() {
            commands.entity(view_entity).remove::<ViewAvatarDraws>();
            continue;
        }
        let world_from_view = view.world_from_view.affine();
        let view_from_world = world_from_view.inverse();
        let cam = world_from_view.translation;
        let vp = view.viewport;
        let (tiles_x, tiles_y) = (vp.z.div_ceil(TILE).max(1), vp.w.div_ceil(TILE).max(1));
        let mut draws = Vec::new();
        for a in &extracted.0 {
            let Some(g) = gpu.0.get(&a.entity) else {
                continue;
            };
            let model_from_world = a.world_from_model.inverse();
            let u = MarchUniform {
                clip_from_model: view.clip_from_view
                    * Mat4::from(view_from_world * a.world_from_model),
                model_from_view: Mat4::from(model_from_world * world_from_view),
                view_from_clip: view.clip_from_view.inverse(),
                origin: model_from_world.transform_point3a(cam).extend(1.0),
                viewport: vp.as_vec4(),
                n_prim: g.n_prim,
                m: g.m,
                tiles_x,
                tiles_y,
                dt: DEFAULT_DT,
                capacity: limits
                    .tile_capacity
                    .unwrap_or_else(|| tile_capacity(g.n_prim)),
                max_hits: limits.max_hits.clamp(1, MAX_HITS),
                _pad1: 0,
            };
            let dist = (a.world_from_model.transform_point3(g.centre) - Vec3::from(cam)).length();
            let key = (view_entity, a.entity);
            used.insert(key);
            let n_tiles = tiles_x * tiles_y;
            let fits = tiles.0.get(&key).is_some_and(|t| {
                t.n_tiles == n_tiles && t.n_prim == g.n_prim && t.capacity == u.capacity
            });
            if !fits {
                let buf = |label: &'static str, words: u32| {
                    device.create_buffer(&BufferDescriptor {
                        label: Some(label),
                        size: 4 * words.max(1) as u64,
                        usage: BufferUsages::STORAGE | BufferUsages::COPY_DST,
                        mapped_at_creation: false,
                    })
                };
                tiles.0.insert(
                    key,
                    TileSet {
                        counts: buf("travatar_tile_counts", n_tiles),
                        offsets: buf("travatar_tile_offsets", n_tiles + 1),
                        list: buf("travatar_tile_list", u.capacity),
                        rects: buf("travatar_tile_rects", 4 * g.n_prim),
                        n_tiles,
                        capacity: u.capacity,
                        n_prim: g.n_prim,
                    },
                );
            }
            let offset = uniforms.0.push(&u);
            draws.push((dist, a.entity, offset, g.n_prim));
        }
        draws.sort_by(|a, b| b.0.total_cmp(&a.0));
        let key = MarchKey {
            format: view.target_format,
            samples: msaa.samples(),
        };
        let pipeline = specialized.specialize(&cache, &pipelines, key);
        per_view.push((view_entity, depth, key.samples > 1, pipeline, draws));
    }
    tiles.0.retain(|k, _| used.contains(k));
    uniforms.0.write_buffer(&device, &queue);
    let Some(binding) = uniforms.0.binding() else {
        for (v, ..) in per_view {
            commands.entity(v).remove::<ViewAvatarDraws>();
        }
        return;
    };
    for (view_entity, depth, ms, pipeline, draws) in per_view {
        if draws.is_empty() {
            commands.entity(view_entity).remove::<ViewAvatarDraws>();
            continue;
        }
        let view_group = device.create_bind_group(
            "travatar_march_view_bind_group",
            &cache.get_bind_group_layout(&pipelines.view_layout[ms as usize]),
            &BindGroupEntries::sequential((binding.clone(), depth.view())),
        );
        let draws = draws
            .into_iter()
            .map(|(_, avatar, offset, n_prim)| {
                let t = &tiles.0[&(view_entity, avatar)];
                let bin_group = device.create_bind_group(
                    "travatar_bin_bind_group",
                    &cache.get_bind_group_layout(&pipelines.bin_layout),
                    &BindGroupEntries::sequential((
                        binding.clone(),
                        t.counts.as_entire_binding(),
                        t.offsets.as_entire_binding(),
                        t.list.as_entire_binding(),
                        t.rects.as_entire_binding(),
                    )),
                );
                let tiles_group = device.create_bind_group(
                    "travatar_tiles_bind_group",
                    &cache.get_bind_group_layout(&pipelines.tiles_layout),
                    &BindGroupEntries::sequential((
                        t.offsets.as_entire_binding(),
                        t.list.as_entire_binding(),
                    )),
                );
                AvatarDraw {
                    avatar,
                    offset,
                    bin_group,
                    tiles_group,
                    counts: t.counts.clone(),
                    n_prim,
                }
            })
            .collect();
        commands.entity(view_entity).insert(ViewAvatarDraws {
            pipeline,
            view_group,
            draws,
        });
    }
}
