//! Volumetric primitives: the posed boxes that carry the avatar's voxels.

use glam::{Mat3, Vec3};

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
