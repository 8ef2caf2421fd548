//! Volumetric primitives: the posed boxes that carry the avatar's voxels.
//!
//! The pipeline, per template and per frame:
//! 1. [`PrimitiveLayout::new`] (once per topology): the `k x k` UV-grid
//!    anchors of MVP ([`layout`]: texel centres, no UV flip, glTF orientation);
//! 2. [`to_model_units`] (mm / `volradius`, 256 mm by default), then
//!    [`PrimitiveLayout::mesh_frames`] (per posed mesh): base position and
//!    tangent frame `[t b n]` ([`frame`]: a proper rotation, `b = n x t`);
//! 3. [`compose`] / [`compose_channels`] with the decoder's deltas and MVP's
//!    constants ([`compose`](mod@compose): `dpos` in the model frame like MVP);
//!    MVP's base scale is one for all primitives; [`spacing`] shares it out
//!    by the anchors' spacing (a trainer's initial `dscale`);
//! 4. [`Primitive::corners`], [`Primitive::aabb`] for the marcher's culling
//!    ([`bounds`]).

pub mod bounds;
pub mod compose;
pub mod frame;
pub mod layout;
pub mod spacing;
mod uv_grid;

pub use bounds::{Aabb, aabb_of};
pub use compose::{
    DposFrame, base_scale, compose, compose_channels, compose_posed, integer_cbrt, rodrigues,
    rodrigues_backward,
};
pub use frame::{MeshFrame, tangent_frame, uv_jacobian};
pub use layout::{Anchor, PrimitiveLayout, texel_centre};
pub use spacing::spacing_factors;

use glam::{Mat3, Vec3};

/// MVP's `volradius`: model units are millimetres divided by this.
pub const DEFAULT_VOLRADIUS_MM: f32 = 256.0;

/// Millimetres to normalised model units: `p / volradius_mm`.
pub fn to_model_units(positions_mm: &[Vec3], volradius_mm: f32) -> Vec<Vec3> {
    let s = 1.0 / volradius_mm;
    positions_mm.iter().map(|p| *p * s).collect()
}

/// One posed primitive in normalised model space (millimetres / volradius).
///
/// MVP's convention: a model-space point `x` has local coordinates
/// `y = scale * (R^T (x - position))` (MVP writes `((x - pos) R) * scale` with
/// row vectors), and lies inside the primitive when every `|y_i| < 1`. So the
/// columns of `rotation` are the primitive's local axes in model space and
/// `scale` is the inverse half-extent along each of them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Primitive {
    /// Centre of the box.
    pub position: Vec3,
    /// Local axes as columns (a rotation matrix).
    pub rotation: Mat3,
    /// Inverse half-extent per local axis (positive).
    pub scale: Vec3,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::procedural;

    /// The whole chain on a head: layout, frames, zero-delta composition.
    #[test]
    fn head_pipeline() {
        let m = procedural::head(24, 32);
        let l = PrimitiveLayout::new(&m, 16).unwrap();
        let p = to_model_units(&m.positions, DEFAULT_VOLRADIUS_MM);
        let f = l.mesh_frames(&p).unwrap();
        let z = vec![Vec3::ZERO; f.len()];
        let prims = compose(&f, &z, &z, &z, DposFrame::Model).unwrap();
        assert_eq!(prims.len(), 256);
        for (q, f) in prims.iter().zip(&f) {
            assert_eq!(q.scale, Vec3::splat(2.0 * 6.0)); // floor(cbrt 256) = 6
            assert_eq!(q.position, f.position);
        }
        let b = aabb_of(&prims);
        // Head 160 x 230 x 200 mm -> about 0.63 x 0.9 x 0.78 units.
        assert!(b.size().y > 0.8 && b.size().y < 1.2, "{:?}", b.size());
        let e = to_model_units(&[Vec3::splat(256.0)], DEFAULT_VOLRADIUS_MM);
        assert_eq!(e[0], Vec3::ONE);
    }
}
