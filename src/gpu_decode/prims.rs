//! The marcher's primitive format, defined once: what the CPU path uploads
//! ([`prim_floats`]) and what the GPU decoder's compose kernel writes
//! (`shaders/decode/compose.wgsl`), `Prim` of `shaders/types.wgsl`.

use travatar_core::primitives::Primitive;
use travatar_core::raymarch::bvh::aabb;
use travatar_core::raymarch::sample::LocalMap;

/// Floats per primitive: the local map's three rows `(a_i, b_i)` and the
/// padded model-space box (lo, hi), one vec4 each.
pub const PRIM_FLOATS: usize = 20;

/// `prims` as the shaders read them (the reference's `LocalMap` and the
/// BVH's padded boxes, so both marchers test the same numbers).
pub fn prim_floats(prims: &[Primitive]) -> Vec<f32> {
    let mut out = Vec::with_capacity(prims.len() * PRIM_FLOATS);
    for p in prims {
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
