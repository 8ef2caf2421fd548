//! The empty stage as the cameras see it: a grey diffuse wall (a sphere of
//! [`WALL_RADIUS_MM`] inside the light sphere, centred on the stage centre)
//! lit by the lights. The wall does not move, so each camera gets a
//! low-resolution image per light at intensity 1.0 (a basis, computed once);
//! a frame's background is `sum_i l_i B_i`, bilinearly upsampled: exactly
//! linear in the light vector, and it changes with every pattern as a real
//! capture's does.

use super::camera::View;
use super::lights::Emitters;
use super::noise::fbm;
use glam::Vec3;
use rayon::prelude::*;
use std::f32::consts::PI;
use travatar_core::envmap::LightVector;

/// Radius of the wall (mm).
pub const WALL_RADIUS_MM: f32 = 1700.0;

/// Albedo of the wall at `p`: mid grey with faint panel-like variation.
fn wall_albedo(p: Vec3) -> f32 {
    0.35 * (0.85 + 0.3 * fbm(p, 400.0, 3, 0x5747))
}

/// A camera's per-light images of the wall.
#[derive(Clone, Debug)]
pub struct WallBasis {
    width: usize,
    height: usize,
    bw: usize,
    bh: usize,
    /// `basis[i * bw * bh + p]`: radiance of low-res pixel `p` from light `i`.
    basis: Vec<f32>,
}

impl WallBasis {
    /// The basis of `view` at `long_side` pixels on its longer side (or the
    /// view's own size when smaller).
    pub fn new(view: &View, emitters: &Emitters, long_side: usize) -> WallBasis {
        let (w, h) = view.size();
        let s = (long_side as f64 / w.max(h) as f64).min(1.0);
        let bw = ((w as f64 * s).round() as usize).max(2);
        let bh = ((h as f64 * s).round() as usize).max(2);
        // Wall points and normals of the low-res pixel centres.
        let points: Vec<(Vec3, f32)> = (0..bw * bh)
            .map(|p| {
                let (i, j) = (p % bw, p / bw);
                let x = (i as f64 + 0.5) * w as f64 / bw as f64 - 0.5;
                let y = (j as f64 + 0.5) * h as f64 / bh as f64 - 0.5;
                let d = view.ray(x, y);
                let o = view.centre;
                // |o + t d| = R, the far root (the camera is inside).
                let b = o.dot(d);
                let c = o.length_squared() - WALL_RADIUS_MM * WALL_RADIUS_MM;
                let t = -b + (b * b - c).max(0.0).sqrt();
                let x = o + d * t;
                (x, wall_albedo(x) / PI)
            })
            .collect();
        let n_px = bw * bh;
        let mut basis = vec![0.0f32; emitters.len() * n_px];
        basis.par_chunks_mut(n_px).enumerate().for_each(|(i, row)| {
            for (v, &(x, rho)) in row.iter_mut().zip(&points) {
                let n = -x.normalize();
                *v = rho * emitters.irradiance(i, x, n).0;
            }
        });
        WallBasis {
            width: w,
            height: h,
            bw,
            bh,
            basis,
        }
    }

    fn combine(&self, l: &[f32]) -> Vec<f32> {
        let n = self.bw * self.bh;
        let mut out = vec![0.0f32; n];
        for (i, &li) in l.iter().enumerate() {
            if li == 0.0 {
                continue;
            }
            for (o, b) in out.iter_mut().zip(&self.basis[i * n..(i + 1) * n]) {
                *o += li * b;
            }
        }
        out
    }

    /// The wall under `light`, at the view's size, RGB row major.
    pub fn render(&self, light: &LightVector) -> Vec<[f32; 3]> {
        let grey = light.r == light.g && light.g == light.b;
        let low: [Vec<f32>; 3] = if grey {
            let g = self.combine(&light.r);
            [g.clone(), g.clone(), g]
        } else {
            [
                self.combine(&light.r),
                self.combine(&light.g),
                self.combine(&light.b),
            ]
        };
        let (w, h, bw, bh) = (self.width, self.height, self.bw, self.bh);
        let mut out = vec![[0.0f32; 3]; w * h];
        for y in 0..h {
            let fy = ((y as f32 + 0.5) * bh as f32 / h as f32 - 0.5).clamp(0.0, (bh - 1) as f32);
            let j0 = (fy.floor() as usize).min(bh - 2);
            let ty = fy - j0 as f32;
            for x in 0..w {
                let fx =
                    ((x as f32 + 0.5) * bw as f32 / w as f32 - 0.5).clamp(0.0, (bw - 1) as f32);
                let i0 = (fx.floor() as usize).min(bw - 2);
                let tx = fx - i0 as f32;
                let k = j0 * bw + i0;
                let o = &mut out[y * w + x];
                for c in 0..3 {
                    let b = &low[c];
                    o[c] = (b[k] * (1.0 - tx) + b[k + 1] * tx) * (1.0 - ty)
                        + (b[k + bw] * (1.0 - tx) + b[k + bw + 1] * tx) * ty;
                }
            }
        }
        out
    }
}
