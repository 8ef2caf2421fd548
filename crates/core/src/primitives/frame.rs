//! The mesh's tangent frame at each primitive (MVP's `compute_tbn`), and the
//! primitive's base position on the posed mesh.
//!
//! For the anchor triangle `(v0, v1, v2)` with UVs `(uv0, uv1, uv2)`:
//! - tangent `t = dp/du = (v01 dv2 - v02 dv1) / (du1 dv2 - dv1 du2)` with
//!   `(du1, dv1) = uv1 - uv0`, `(du2, dv2) = uv2 - uv0`, normalised;
//! - normal `n = normalize(cross(v01, v02))` (outwards for counter-clockwise
//!   triangles);
//! - `t` is re-orthogonalised against `n` (Gram-Schmidt), and
//!   **`b = cross(n, t)`**, so `R_mesh = [t b n]` (columns) is a proper
//!   rotation (det +1).
//!
//! MVP writes `b = cross(t, n)`, which makes `[t b n]` a reflection
//! (det -1). We flip `b` so that [`Primitive::rotation`](super::Primitive) is a
//! rotation as documented (quaternions, GPU upload, Bevy transforms); the only
//! difference is the sign of the local y axis, i.e. which way the voxel
//! grid's y index runs. With glTF UVs (`v` down) `b` points towards *decreasing*
//! `v`, the "up" of the texture image: a quad facing `+z` with an upright
//! texture (`u` along `+x`, image top at `+y`) gets the identity frame.
//!
//! Degenerate cases: a zero-area triangle keeps a frame built from whichever
//! of `t` and `n` is defined (identity if neither); the layout never anchors
//! on a triangle with a degenerate UV image, but if the UV gradient is
//! unusable `t` falls back to the direction of `v01`.

use super::layout::PrimitiveLayout;
use crate::Result;
use glam::{Mat3, Vec2, Vec3};
use rayon::prelude::*;

/// A primitive's place on the posed mesh: its base position and the mesh's
/// tangent frame there (columns `[t b n]`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeshFrame {
    /// Barycentric interpolation of the anchor triangle's vertices, in the
    /// units of the positions given (normalised model units for composing).
    pub position: Vec3,
    /// Tangent frame as columns `[t b n]`, a rotation.
    pub rotation: Mat3,
}

/// Below this squared length a direction is treated as undefined.
const TINY: f32 = 1e-24;

/// The UV Jacobian `(dp/du, dp/dv)` of triangle `(p0, p1, p2)` whose UV
/// edges are `uv01 = uv1 - uv0` and `uv02 = uv2 - uv0`, or `None` where the
/// UV image is degenerate (the module docs' formula for `t`; `dp/dv` is its
/// counterpart).
pub fn uv_jacobian(p0: Vec3, p1: Vec3, p2: Vec3, uv01: Vec2, uv02: Vec2) -> Option<(Vec3, Vec3)> {
    let (v01, v02) = (p1 - p0, p2 - p0);
    let det = uv01.x * uv02.y - uv01.y * uv02.x;
    (det != 0.0 && det.is_finite()).then(|| {
        (
            (v01 * uv02.y - v02 * uv01.y) / det,
            (v02 * uv01.x - v01 * uv02.x) / det,
        )
    })
}

/// The tangent frame `[t b n]` of triangle `(p0, p1, p2)` whose UV edges are
/// `uv01 = uv1 - uv0` and `uv02 = uv2 - uv0` (see the module docs).
pub fn tangent_frame(p0: Vec3, p1: Vec3, p2: Vec3, uv01: Vec2, uv02: Vec2) -> Mat3 {
    let (v01, v02) = (p1 - p0, p2 - p0);
    let mut t = uv_jacobian(p0, p1, p2, uv01, uv02).map_or(Vec3::ZERO, |(du, _)| du);
    if t.length_squared() <= TINY || !t.is_finite() {
        t = v01;
    }
    let n = v01.cross(v02);
    let n_ok = n.length_squared() > TINY && n.is_finite();
    let t_ok = t.length_squared() > TINY;
    match (t_ok, n_ok) {
        (_, true) => {
            let n = n.normalize();
            let mut tt = t - n * n.dot(t);
            if tt.length_squared() <= TINY * t.length_squared().max(1.0) || !tt.is_finite() {
                // t parallel to n (cannot happen for an in-plane gradient,
                // but guard anyway).
                tt = n.any_orthonormal_vector();
            }
            let t = tt.normalize();
            Mat3::from_cols(t, n.cross(t), n)
        }
        (true, false) => {
            let t = t.normalize();
            let n = t.any_orthonormal_vector();
            Mat3::from_cols(t, n.cross(t), n)
        }
        (false, false) => Mat3::IDENTITY,
    }
}

impl PrimitiveLayout {
    /// The base position and tangent frame of every primitive on the posed
    /// mesh `positions` (one per vertex of the layout's topology; pass
    /// normalised model units, see [`super::to_model_units`], to compose).
    pub fn mesh_frames(&self, positions: &[Vec3]) -> Result<Vec<MeshFrame>> {
        self.check_positions(positions)?;
        Ok(self
            .anchors()
            .par_iter()
            .map(|a| {
                let [p0, p1, p2] = a.vertices.map(|i| positions[i as usize]);
                MeshFrame {
                    position: a.barycentric.x * p0 + a.barycentric.y * p1 + a.barycentric.z * p2,
                    rotation: tangent_frame(p0, p1, p2, a.uv_edges[0], a.uv_edges[1]),
                }
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::{Mesh, procedural};

    fn assert_mat(a: Mat3, b: Mat3) {
        assert!(a.abs_diff_eq(b, 1e-5), "{a} vs {b}");
    }

    #[test]
    fn flat_quad_gets_the_expected_axes() {
        // Facing +z, u along +x, image top at +y (v down = -y).
        let m = procedural::grid(2, 2, 200.0, 200.0);
        let l = PrimitiveLayout::new(&m, 4).unwrap();
        for f in l.mesh_frames(&m.positions).unwrap() {
            assert_mat(f.rotation, Mat3::IDENTITY);
        }
        // The same quad turned to face +x (rotate +90 degrees about y):
        // the frame turns with it.
        let r = Mat3::from_rotation_y(std::f32::consts::FRAC_PI_2);
        let p: Vec<Vec3> = m.positions.iter().map(|x| r * *x).collect();
        for f in l.mesh_frames(&p).unwrap() {
            assert_mat(f.rotation, r);
            assert!((f.rotation.x_axis - Vec3::NEG_Z).length() < 1e-5);
            assert!((f.rotation.z_axis - Vec3::X).length() < 1e-5);
        }
    }

    #[test]
    fn mirrored_uvs_and_sheared_triangles_stay_rotations() {
        // Texture mirrored (u along -x): t = -x, n = +z, b = n x t = -y.
        let f = tangent_frame(
            Vec3::ZERO,
            Vec3::X,
            Vec3::Y,
            Vec2::new(-1.0, 0.0),
            Vec2::new(0.0, -1.0),
        );
        assert_mat(f, Mat3::from_cols(Vec3::NEG_X, Vec3::NEG_Y, Vec3::Z));
        // Sheared UVs: t is the in-plane u gradient, still orthonormal.
        let f = tangent_frame(
            Vec3::ZERO,
            Vec3::new(2.0, 0.5, 0.3),
            Vec3::new(0.1, 1.0, -0.2),
            Vec2::new(0.3, 0.1),
            Vec2::new(0.05, -0.4),
        );
        assert!((f.determinant() - 1.0).abs() < 1e-5);
        assert_mat(f.transpose() * f, Mat3::IDENTITY);
    }

    #[test]
    fn degenerate_triangles_give_finite_rotations() {
        let uv = (Vec2::X, Vec2::Y);
        for (p1, p2) in [
            (Vec3::X, Vec3::new(2.0, 0.0, 0.0)), // collinear
            (Vec3::ZERO, Vec3::ZERO),            // a point
        ] {
            let f = tangent_frame(Vec3::ZERO, p1, p2, uv.0, uv.1);
            assert!(f.is_finite());
            assert!((f.determinant() - 1.0).abs() < 1e-5);
        }
        // Degenerate UVs: falls back on v01.
        let f = tangent_frame(Vec3::ZERO, Vec3::Y, Vec3::Z, Vec2::ZERO, Vec2::ZERO);
        assert!((f.x_axis - Vec3::Y).length() < 1e-6);
    }

    #[test]
    fn head_frames_are_rotations_with_outward_normals() {
        let m: Mesh = procedural::head(16, 24);
        let l = PrimitiveLayout::new(&m, 16).unwrap();
        let p = super::super::to_model_units(&m.positions, super::super::DEFAULT_VOLRADIUS_MM);
        for f in l.mesh_frames(&p).unwrap() {
            let r = f.rotation;
            assert!((r.determinant() - 1.0).abs() < 1e-4);
            assert!(r.z_axis.dot(f.position) > 0.0, "normal points inwards");
            assert!(f.position.length() < 0.5, "not in model units");
        }
    }
}
