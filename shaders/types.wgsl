// travatar: the structs and constants the binning (bin.wgsl) and the marcher
// (raymarch.wgsl) share, defined once. `March` is `MarchUniform` and `Prim`
// is `PRIM_FLOATS` floats of src/gpu_decode/prims.rs; the tile
// side comes from the pipeline as the shader def TILE.
#define_import_path travatar::types

// What one (view, avatar) draw needs: one entry of a dynamic uniform buffer.
struct March {
    clip_from_model: mat4x4<f32>,
    model_from_view: mat4x4<f32>,
    view_from_clip: mat4x4<f32>,
    // Camera centre in model space (w unused).
    origin: vec4<f32>,
    // Viewport origin and size in target pixels.
    viewport: vec4<f32>,
    n_prim: u32,
    m: u32,
    tiles_x: u32,
    tiles_y: u32,
    dt: f32,
    capacity: u32,
    // Most candidates a window holds, 1..=MAX_HITS.
    max_hits: u32,
    pad: u32,
}

// One primitive: its local map y = (dot(map_x.xyz, x) + map_x.w, ...) and its
// padded model-space box lo/hi.
struct Prim {
    map_x: vec4<f32>,
    map_y: vec4<f32>,
    map_z: vec4<f32>,
    lo: vec4<f32>,
    hi: vec4<f32>,
}

// Screen tile side of the binning, pixels.
const TILE: u32 = #{TILE}u;
