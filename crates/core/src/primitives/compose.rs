//! Composition of the mesh frames with the transform decoder's deltas, with
//! MVP's constants:
//!
//! ```text
//! position = position_mesh + 0.01 * dpos            (model frame, as MVP)
//! rotation = R_mesh * rodrigues(0.01 * drot)        (delta in the tangent frame)
//! scale    = 2 * floor(cbrt(N)) * exp(0.01 * dscale) (per local axis; 50 for N = 16384)
//! ```
//!
//! MVP adds `dpos` in the **model frame** (`primpos = primposmesh +
//! primposdelta * 0.01`, not rotated by `R_mesh`); that is the default here
//! ([`DposFrame::Model`]). [`DposFrame::Tangent`] adds `R_mesh * (0.01 * dpos)`
//! instead, for models that want translations along the surface.
//!
//! `floor(cbrt(N))` is the exact integer cube root (the largest `c` with
//! `c^3 <= N`). MVP computes `int(N ** (1/3))` in floating point, which is one
//! less for some perfect cubes (64 gives 3 there, 4 here); for `N = 16384`
//! both give 25.

use super::Primitive;
use super::frame::MeshFrame;
use crate::{Error, Result};
use glam::{Mat3, Vec3};

/// Factor on the decoder's position deltas.
pub const POSITION_DELTA_SCALE: f32 = 0.01;
/// Factor on the decoder's rotation deltas (axis-angle, radians).
pub const ROTATION_DELTA_SCALE: f32 = 0.01;
/// Factor on the decoder's log-scale deltas.
pub const SCALE_DELTA_SCALE: f32 = 0.01;
/// MVP's `scalemult`.
pub const SCALE_MULTIPLIER: f32 = 2.0;

/// The frame in which the position deltas are expressed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum DposFrame {
    /// Model axes, as MVP.
    #[default]
    Model,
    /// The mesh's tangent frame `[t b n]` at the primitive.
    Tangent,
}

/// The largest `c` with `c^3 <= n`.
pub fn integer_cbrt(n: usize) -> usize {
    let mut c = (n as f64).cbrt().round() as usize;
    while c > 0 && c.pow(3) > n {
        c -= 1;
    }
    while (c + 1).pow(3) <= n {
        c += 1;
    }
    c
}

/// The scale of a primitive with zero delta, `2 * floor(cbrt(n_prim))`
/// (inverse half-extent in normalised units; 50 for 16384).
pub fn base_scale(n_prim: usize) -> f32 {
    SCALE_MULTIPLIER * integer_cbrt(n_prim) as f32
}

/// Rotation matrix of the axis-angle vector `r` (angle `|r|` radians about
/// `r / |r|`), by Rodrigues' formula
/// `R = I + (sin a / a) K + ((1 - cos a) / a^2) K^2` with `K = [r]_x`.
/// Near zero the two coefficients use their Taylor series, so small and zero
/// vectors are exact and smooth.
pub fn rodrigues(r: Vec3) -> Mat3 {
    let a2 = r.length_squared();
    let (s, c) = if a2 < 1e-6 {
        // sin(a)/a and (1 - cos a)/a^2 to O(a^4): error below 1e-14.
        (
            1.0 - a2 / 6.0 + a2 * a2 / 120.0,
            0.5 - a2 / 24.0 + a2 * a2 / 720.0,
        )
    } else {
        let a = a2.sqrt();
        (a.sin() / a, (1.0 - a.cos()) / a2)
    };
    let k = Mat3::from_cols(
        Vec3::new(0.0, r.z, -r.y),
        Vec3::new(-r.z, 0.0, r.x),
        Vec3::new(r.y, -r.x, 0.0),
    );
    Mat3::IDENTITY + k * s + k * k * c
}

/// Chains a gradient with respect to the entries of `R = rodrigues(v)` to `v`:
/// returns `dL/dv_k = sum_ij grad_r_ij dR_ij/dv_k`, using
/// `dR/dv_k = (v_k [v]x + [v x ((I - R) e_k)]x) R / |v|^2` (Gallego and
/// Yezzi 2015), and `[e_k]x` at `v = 0`.
pub fn rodrigues_backward(v: Vec3, grad_r: Mat3) -> Vec3 {
    let theta2 = v.length_squared();
    let mut out = Vec3::ZERO;
    let r = rodrigues(v);
    for k in 0..3 {
        let e = Vec3::AXES[k];
        let dr = if theta2 < 1e-12 {
            skew(e)
        } else {
            (skew(v) * v[k] + skew(v.cross((Mat3::IDENTITY - r) * e))) * r / theta2
        };
        out[k] = dot_mat(dr, grad_r);
    }
    out
}

fn skew(v: Vec3) -> Mat3 {
    Mat3::from_cols(
        Vec3::new(0.0, v.z, -v.y),
        Vec3::new(-v.z, 0.0, v.x),
        Vec3::new(v.y, -v.x, 0.0),
    )
}

fn dot_mat(a: Mat3, b: Mat3) -> f32 {
    a.x_axis.dot(b.x_axis) + a.y_axis.dot(b.y_axis) + a.z_axis.dot(b.z_axis)
}

/// Composes the mesh frames with the per-primitive deltas `dpos`, `drot`
/// (axis-angle) and `dscale` (log scale per local axis), raw decoder outputs
/// before MVP's 0.01 factors. All slices must have one entry per frame and be
/// finite.
pub fn compose(
    frames: &[MeshFrame],
    dpos: &[Vec3],
    drot: &[Vec3],
    dscale: &[Vec3],
    dpos_frame: DposFrame,
) -> Result<Vec<Primitive>> {
    let n = frames.len();
    for (name, d) in [("dpos", dpos), ("drot", drot), ("dscale", dscale)] {
        if d.len() != n {
            return Err(Error::invalid(format!(
                "primitive composition: {} {name} deltas for {n} primitives",
                d.len()
            )));
        }
        if let Some(i) = d.iter().position(|v| !v.is_finite()) {
            return Err(Error::invalid(format!(
                "primitive composition: {name} of primitive {i} is not finite ({:?})",
                d[i]
            )));
        }
    }
    let s0 = base_scale(n);
    Ok(frames
        .iter()
        .zip(dpos.iter().zip(drot).zip(dscale))
        .map(|(f, ((dp, dr), ds))| {
            let dp = POSITION_DELTA_SCALE * *dp;
            let position = f.position
                + match dpos_frame {
                    DposFrame::Model => dp,
                    DposFrame::Tangent => f.rotation * dp,
                };
            Primitive {
                position,
                rotation: f.rotation * rodrigues(ROTATION_DELTA_SCALE * *dr),
                scale: s0 * (SCALE_DELTA_SCALE * *ds).exp(),
            }
        })
        .collect())
}

/// [`compose`] from the transform decoder's flat output, channel-major
/// `[9][N]` (MVP's `[9, k, k]` image): channels 0..3 are `dpos` x, y, z,
/// 3..6 `drot`, 6..9 `dscale`, each `N = frames.len()` values in primitive
/// order.
pub fn compose_channels(
    frames: &[MeshFrame],
    deltas: &[f32],
    dpos_frame: DposFrame,
) -> Result<Vec<Primitive>> {
    let n = frames.len();
    if deltas.len() != 9 * n {
        return Err(Error::invalid(format!(
            "primitive composition: {} transform values, expected 9 x {n}",
            deltas.len()
        )));
    }
    let ch = |c: usize| -> Vec<Vec3> {
        (0..n)
            .map(|p| {
                Vec3::new(
                    deltas[c * n + p],
                    deltas[(c + 1) * n + p],
                    deltas[(c + 2) * n + p],
                )
            })
            .collect()
    };
    compose(frames, &ch(0), &ch(3), &ch(6), dpos_frame)
}

/// The primitives of a decoded frame: the mesh frames of `vertices` (model
/// units, before the head pose) on `layout`, composed with the decoder's
/// flat `deltas` ([`compose_channels`], model-frame `dpos` as MVP), then
/// posed rigidly: `position = R position + t`, `rotation = R rotation`
/// (`translation` in model units). What a player and the trainer's eval do
/// with a decode.
pub fn compose_posed(
    layout: &super::PrimitiveLayout,
    vertices: &[Vec3],
    deltas: &[f32],
    rotation: Mat3,
    translation: Vec3,
) -> Result<Vec<Primitive>> {
    let frames = layout.mesh_frames(vertices)?;
    let mut prims = compose_channels(&frames, deltas, DposFrame::Model)?;
    for p in &mut prims {
        p.position = rotation * p.position + translation;
        p.rotation = rotation * p.rotation;
    }
    Ok(prims)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::procedural;
    use crate::primitives::{DEFAULT_VOLRADIUS_MM, PrimitiveLayout, to_model_units};
    use std::f32::consts::FRAC_PI_2;

    #[test]
    fn cube_roots_and_base_scale() {
        assert_eq!(base_scale(16384), 50.0);
        assert_eq!(integer_cbrt(64), 4);
        assert_eq!(integer_cbrt(63), 3);
        assert_eq!(integer_cbrt(0), 0);
        assert_eq!(integer_cbrt(1), 1);
        for n in 1..2000usize {
            let c = integer_cbrt(n);
            assert!(c.pow(3) <= n && (c + 1).pow(3) > n);
        }
    }

    #[test]
    fn rodrigues_matches_known_rotations() {
        let r = rodrigues(Vec3::new(0.0, 0.0, FRAC_PI_2));
        assert!(r.abs_diff_eq(Mat3::from_rotation_z(FRAC_PI_2), 1e-6));
        assert!((r * Vec3::X - Vec3::Y).length() < 1e-6);
        let axis = Vec3::new(1.0, -2.0, 0.5).normalize();
        let r = rodrigues(axis * 2.5);
        assert!(r.abs_diff_eq(Mat3::from_axis_angle(axis, 2.5), 1e-5));
        // Zero and tiny angles: identity, smooth, orthonormal.
        assert_eq!(rodrigues(Vec3::ZERO), Mat3::IDENTITY);
        for a in [1e-8f32, 1e-5, 1e-3, 0.00099, 0.00101] {
            let v = Vec3::new(0.3, -0.2, 0.9).normalize() * a;
            let r = rodrigues(v);
            let want = Mat3::from_axis_angle(v.normalize(), a);
            assert!(r.abs_diff_eq(want, 3e-7), "{a}");
            assert!((r.transpose() * r).abs_diff_eq(Mat3::IDENTITY, 1e-6));
        }
    }

    fn frames() -> Vec<MeshFrame> {
        let m = procedural::head(12, 16);
        let l = PrimitiveLayout::new(&m, 8).unwrap();
        l.mesh_frames(&to_model_units(&m.positions, DEFAULT_VOLRADIUS_MM))
            .unwrap()
    }

    #[test]
    fn zero_deltas_give_the_mesh_frame() {
        let f = frames();
        let z = vec![Vec3::ZERO; f.len()];
        let prims = compose(&f, &z, &z, &z, DposFrame::Model).unwrap();
        for (p, f) in prims.iter().zip(&f) {
            assert_eq!(p.position, f.position);
            assert!(p.rotation.abs_diff_eq(f.rotation, 1e-7));
            assert_eq!(p.scale, Vec3::splat(2.0 * 4.0)); // N = 64
        }
        let flat = vec![0.0; 9 * f.len()];
        assert_eq!(
            compose_channels(&f, &flat, DposFrame::Model).unwrap(),
            prims
        );
    }

    #[test]
    fn deltas_use_the_documented_frames() {
        let f = frames();
        let n = f.len();
        let mut d = vec![0.0f32; 9 * n];
        // Primitive 5: dpos = (100, 0, 0) -> +1 unit along x; drot = 100 *
        // pi/2 about local z; dscale = 100 * ln 2 on local y.
        d[5] = 100.0;
        d[5 * n + 5] = 100.0 * FRAC_PI_2;
        d[7 * n + 5] = 100.0 * std::f32::consts::LN_2;
        let p = compose_channels(&f, &d, DposFrame::Model).unwrap();
        assert!((p[5].position - (f[5].position + Vec3::X)).length() < 1e-5);
        let want = f[5].rotation * Mat3::from_rotation_z(FRAC_PI_2);
        assert!(p[5].rotation.abs_diff_eq(want, 1e-5));
        // Local x of the primitive is the mesh's b (t rotated about n).
        assert!((p[5].rotation.x_axis - f[5].rotation.y_axis).length() < 1e-5);
        assert!((p[5].scale - Vec3::new(8.0, 16.0, 8.0)).length() < 1e-3);
        let q = compose_channels(&f, &d, DposFrame::Tangent).unwrap();
        assert!((q[5].position - (f[5].position + f[5].rotation.x_axis)).length() < 1e-5);
    }

    #[test]
    fn bad_deltas() {
        let f = frames();
        let z = vec![Vec3::ZERO; f.len()];
        let e = compose(&f, &z[1..], &z, &z, DposFrame::Model).unwrap_err();
        assert!(e.to_string().contains("dpos"), "{e}");
        let mut bad = z.clone();
        bad[3].y = f32::INFINITY;
        let e = compose(&f, &z, &z, &bad, DposFrame::Model).unwrap_err();
        assert!(e.to_string().contains("dscale of primitive 3"), "{e}");
        assert!(compose_channels(&f, &[0.0; 5], DposFrame::Model).is_err());
    }
}
