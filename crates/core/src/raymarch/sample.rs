//! Sampling: the voxel layout, a primitive's local coordinates, MVP's
//! boundary fade and trilinear RGBA lookup (with its derivatives).
//!
//! # Voxel layout (every renderer uses this one)
//!
//! All primitives' voxels are one flat `f32` slice indexed
//! `[n_prim][z][y][x][rgba]`: x fastest, then y, z, primitive; four channels
//! per voxel (linear RGB radiance, non-negative; alpha, a non-negative density
//! per normalised model unit). See [`voxel_offset`].
//!
//! Local coordinate `y_i` in `[-1, 1]` maps to the continuous voxel coordinate
//! `f = (y_i + 1) / 2 * M - 0.5` ([`voxel_coord`]): voxel `k`'s centre sits at
//! `y_i = ((k + 0.5) / M) * 2 - 1`. Lookups are trilinear with clamp-to-edge:
//! `f` is clamped to `[0, M - 1]`, so within half a voxel of a face the value is
//! constant along that axis (and its derivative there is zero). Axis `x` of the
//! grid is local axis 0 (the first column of the primitive's rotation), `y` is
//! local axis 1 and `z` local axis 2.

use crate::primitives::Primitive;
use glam::{Mat3, Vec3, Vec4};

/// Channels per voxel: R, G, B, alpha.
pub const CHANNELS: usize = 4;

/// Sharpness of MVP's boundary fade: `alpha *= exp(-FADE_SHARPNESS * sum_i |y_i|^8)`.
pub const FADE_SHARPNESS: f32 = 8.0;

/// Index of channel 0 of voxel `(x, y, z)` of primitive `prim` in a grid of
/// `m` voxels per side: `(((prim * m + z) * m + y) * m + x) * 4`.
#[inline]
pub fn voxel_offset(prim: usize, m: usize, x: usize, y: usize, z: usize) -> usize {
    (((prim * m + z) * m + y) * m + x) * CHANNELS
}

/// Number of `f32`s holding `n_prim` primitives of `m^3` RGBA voxels.
///
/// For sizes the program chose itself. Panics when the count overflows
/// `usize`; sizes read from a file or a flag go through
/// [`try_voxels_len`], which returns an error instead.
pub fn voxels_len(n_prim: usize, m: usize) -> usize {
    match try_voxels_len(n_prim, m) {
        Ok(n) => n,
        Err(e) => panic!("{e}"),
    }
}

/// Number of `f32`s holding `n_prim` primitives of `m^3` RGBA voxels, with
/// checked arithmetic: an error naming `n_prim` and `m` when
/// `n_prim * m^3 * 4` (or its size in bytes) overflows `usize`.
pub fn try_voxels_len(n_prim: usize, m: usize) -> crate::Result<usize> {
    m.checked_mul(m)
        .and_then(|v| v.checked_mul(m))
        .and_then(|v| v.checked_mul(n_prim))
        .and_then(|v| v.checked_mul(CHANNELS))
        .filter(|v| v.checked_mul(std::mem::size_of::<f32>()).is_some())
        .ok_or_else(|| {
            crate::Error::invalid(format!(
                "n_prim * m^3 * 4 = {n_prim} * {m}^3 * 4 voxel floats overflows the address space"
            ))
        })
}

/// Continuous voxel coordinate (before clamping) of local coordinate `y` in a
/// grid of `m` voxels: voxel centres at integers.
#[inline]
pub fn voxel_coord(y: f32, m: usize) -> f32 {
    (y + 1.0) * 0.5 * m as f32 - 0.5
}

/// MVP's boundary fade `exp(-8 * sum_i |y_i|^8)` at local coordinate `y`.
#[inline]
pub fn fade(y: Vec3) -> f32 {
    let y2 = y * y;
    let y4 = y2 * y2;
    let y8 = y4 * y4;
    (-FADE_SHARPNESS * (y8.x + y8.y + y8.z)).exp()
}

/// Derivative of [`fade`] with respect to `y`, given `fade(y)`.
#[inline]
pub fn fade_grad(y: Vec3, fade: f32) -> Vec3 {
    let y2 = y * y;
    let y7 = y2 * y2 * y2 * y;
    y7 * (-8.0 * FADE_SHARPNESS * fade)
}

/// True when `y` is inside the primitive: every `|y_i| < 1`.
#[inline]
pub fn inside(y: Vec3) -> bool {
    y.abs().max_element() < 1.0
}

/// The affine map model space -> local coordinates of one primitive,
/// `y = diag(scale) R^T (x - position) = a x + b`, precomputed.
#[derive(Clone, Copy, Debug)]
pub struct LocalMap {
    /// `diag(scale) R^T`.
    pub a: Mat3,
    /// `-a position`.
    pub b: Vec3,
}

impl LocalMap {
    /// The map of `p` (MVP's convention, see [`Primitive`]).
    pub fn new(p: &Primitive) -> Self {
        let a = Mat3::from_diagonal(p.scale) * p.rotation.transpose();
        LocalMap {
            a,
            b: -(a * p.position),
        }
    }

    /// Local coordinates of model-space point `x`.
    #[inline]
    pub fn apply(&self, x: Vec3) -> Vec3 {
        self.a * x + self.b
    }
}

/// The 8 voxels and weights of one trilinear lookup.
#[derive(Clone, Copy, Debug)]
pub struct Corners {
    /// Offsets of channel 0 of the 8 corners, corner `c` = `x | y << 1 | z << 2`.
    pub offset: [usize; 8],
    /// Fractional position per axis within the cell.
    pub frac: Vec3,
    /// `d f / d y` per axis: `M / 2` inside the clamp range, 0 where clamped.
    pub dfdy: Vec3,
}

impl Corners {
    /// The corners of local coordinate `y` in primitive `prim` (grid of `m`).
    #[inline]
    pub fn new(prim: usize, m: usize, y: Vec3) -> Self {
        let hi = (m - 1) as f32;
        let half = 0.5 * m as f32;
        let mut i0 = [0usize; 3];
        let mut i1 = [0usize; 3];
        let mut frac = Vec3::ZERO;
        let mut dfdy = Vec3::ZERO;
        for k in 0..3 {
            let f = voxel_coord(y[k], m);
            let fc = f.clamp(0.0, hi);
            if f > 0.0 && f < hi {
                dfdy[k] = half;
            }
            // fc >= 0, so truncation is floor (and needs no libm call).
            let lo = (fc as usize).min(m - 1);
            i0[k] = lo;
            i1[k] = (lo + 1).min(m - 1);
            frac[k] = fc - lo as f32;
        }
        let mut offset = [0usize; 8];
        for (c, o) in offset.iter_mut().enumerate() {
            let x = if c & 1 == 0 { i0[0] } else { i1[0] };
            let yy = if c & 2 == 0 { i0[1] } else { i1[1] };
            let z = if c & 4 == 0 { i0[2] } else { i1[2] };
            *o = voxel_offset(prim, m, x, yy, z);
        }
        Corners { offset, frac, dfdy }
    }

    /// Trilinear weight of each corner.
    #[inline]
    pub fn weights(&self) -> [f32; 8] {
        let f = self.frac;
        let g = Vec3::ONE - f;
        let xy = [g.x * g.y, f.x * g.y, g.x * f.y, f.x * f.y];
        [
            xy[0] * g.z,
            xy[1] * g.z,
            xy[2] * g.z,
            xy[3] * g.z,
            xy[0] * f.z,
            xy[1] * f.z,
            xy[2] * f.z,
            xy[3] * f.z,
        ]
    }

    /// The interpolated RGBA.
    #[inline]
    pub fn sample(&self, voxels: &[f32]) -> Vec4 {
        let w = self.weights();
        let mut s = Vec4::ZERO;
        for (&o, &w) in self.offset.iter().zip(&w) {
            s += Vec4::from_slice(&voxels[o..o + 4]) * w;
        }
        s
    }

    /// The interpolated RGBA and its derivatives with respect to local
    /// coordinates `y_0, y_1, y_2` (zero along clamped axes).
    #[inline]
    pub fn sample_grad(&self, voxels: &[f32]) -> (Vec4, [Vec4; 3]) {
        let f = self.frac;
        let g = Vec3::ONE - f;
        let mut s = Vec4::ZERO;
        let mut d = [Vec4::ZERO; 3];
        for c in 0..8 {
            let o = self.offset[c];
            let v = Vec4::from_slice(&voxels[o..o + 4]);
            let (wx, dx) = if c & 1 == 0 { (g.x, -1.0) } else { (f.x, 1.0) };
            let (wy, dy) = if c & 2 == 0 { (g.y, -1.0) } else { (f.y, 1.0) };
            let (wz, dz) = if c & 4 == 0 { (g.z, -1.0) } else { (f.z, 1.0) };
            s += v * (wx * wy * wz);
            d[0] += v * (dx * wy * wz);
            d[1] += v * (wx * dy * wz);
            d[2] += v * (wx * wy * dz);
        }
        for (k, dk) in d.iter_mut().enumerate() {
            *dk *= self.dfdy[k];
        }
        (s, d)
    }

    /// Adds `g * weight` to each corner of `grad` (the adjoint of [`Corners::sample`]).
    #[inline]
    pub fn scatter(&self, grad: &mut [f32], g: Vec4) {
        let w = self.weights();
        for (&o, &w) in self.offset.iter().zip(&w) {
            let dst = &mut grad[o..o + 4];
            let v = Vec4::from_slice(dst) + g * w;
            v.write_to_slice(dst);
        }
    }
}
