//! Backward pass: gradients of the marched RGB and alpha with respect to the
//! voxels and every primitive's position, rotation (matrix entries) and scale.
//!
//! Per ray the forward march is re-run once, recording its samples; the
//! gradient then follows from the clamped accumulation exactly. With
//! `a_e = alpha_e dt` for samples `e = 1..n` and `s` the saturating sample
//! (if the ray saturates):
//! - before saturation `c_e = a_e`; the saturating sample has
//!   `c_s = 1 - sum_{e<s} a_e`, which does not depend on `a_s`; nothing after
//!   it contributes and `A = 1` is constant;
//! - so `dL/da_e = g_rgb . (rgb_e - rgb_s)` for `e < s` when saturated ("the
//!   colour at saturation"), `g_rgb . rgb_e + g_A` when not, and `dL/da_s = 0`;
//! - `dL/drgb_e = g_rgb c_e` for every sample, the saturating one included.
//!
//! Parallel over chunks of rays; each running task takes a gradient buffer from
//! a pool (at most one per thread is ever created) and the buffers are summed
//! at the end. The summation order therefore depends on scheduling: results
//! agree to float rounding between runs, not bit for bit.

use super::Stats;
use super::camera::ModelRay;
use super::forward::{CHUNK, Event, Prepared, Scratch, march};
use super::sample::{Corners, fade_grad};
use glam::{Vec3, Vec4Swizzles};
use rayon::prelude::*;
use std::sync::Mutex;

/// Per-primitive parameter gradients: position (3), rotation column-major
/// (9: entry `(row j, col i)` at `3 + 3 i + j`), scale (3); in f64 because
/// thousands of samples add into each.
pub(crate) type PrimGrad = [f64; 15];

/// One running task's gradients, counters and march buffers (kept with the
/// gradient buffer so that no task allocates per chunk of rays).
pub(crate) struct GradBuf {
    pub voxels: Vec<f32>,
    pub prims: Vec<PrimGrad>,
    pub stats: Stats,
    scratch: Scratch,
    events: Vec<Event>,
}

impl GradBuf {
    fn new(n_voxels: usize, n_prim: usize) -> Self {
        // Written (not calloc'd): pages first read as the shared zero page
        // and then written take a copy-on-write fault with a TLB shootdown
        // each, which cost more than the gradients themselves.
        let mut voxels = Vec::with_capacity(n_voxels);
        voxels.resize(n_voxels, 0.0f32);
        GradBuf {
            voxels,
            prims: vec![[0.0; 15]; n_prim],
            stats: Stats::default(),
            scratch: Scratch::default(),
            events: Vec::new(),
        }
    }
}

/// Adds one ray's gradients to `buf`, given its recorded samples.
fn ray_backward(
    events: &[Event],
    saturated: bool,
    g_rgb: Vec3,
    g_a: f32,
    s: &Prepared,
    buf: &mut GradBuf,
) {
    let Some(last) = events.last() else {
        return;
    };
    let dt = s.dt;
    // g_rgb . rgb_s + g_A, subtracted from every earlier sample's dL/da.
    let base = if saturated {
        g_rgb.dot(last.rgba.xyz()) + g_a
    } else {
        0.0
    };
    let n = events.len();
    for (i, e) in events.iter().enumerate() {
        let p = e.prim as usize;
        let dl_da = if saturated && i + 1 == n {
            0.0
        } else {
            g_rgb.dot(e.rgba.xyz()) + g_a - base
        };
        // a = dt * fade * raw_alpha
        let dl_dalpha = dl_da * dt;
        let corners = Corners::new(p, s.m, e.y);
        let (_, d) = corners.sample_grad(s.voxels);
        corners.scatter(&mut buf.voxels, (g_rgb * e.c).extend(dl_dalpha * e.fade));
        let fg = fade_grad(e.y, e.fade);
        let raw = e.rgba.w;
        let gy = Vec3::new(
            dl_dalpha * (e.fade * d[0].w + raw * fg.x) + e.c * g_rgb.dot(d[0].xyz()),
            dl_dalpha * (e.fade * d[1].w + raw * fg.y) + e.c * g_rgb.dot(d[1].xyz()),
            dl_dalpha * (e.fade * d[2].w + raw * fg.z) + e.c * g_rgb.dot(d[2].xyz()),
        );
        // y = s * u, u = R^T q, q = x - position.
        let prim = &s.prims[p];
        let q = e.x - prim.position;
        let u = prim.rotation.transpose() * q;
        let gu = prim.scale * gy;
        let gp = -(prim.rotation * gu);
        let gs = gy * u;
        let g = &mut buf.prims[p];
        for k in 0..3 {
            g[k] += gp[k] as f64;
            g[12 + k] += gs[k] as f64;
            for j in 0..3 {
                g[3 + 3 * k + j] += (q[j] * gu[k]) as f64;
            }
        }
    }
}

/// Gradients of all rays; `grad_rgb` has 3 entries per ray, `grad_alpha` one.
pub(crate) fn backward(
    rays: &[ModelRay],
    s: &Prepared,
    grad_rgb: &[f32],
    grad_alpha: &[f32],
) -> GradBuf {
    let n_prim = s.prims.len();
    let pool: Mutex<Vec<GradBuf>> = Mutex::new(Vec::new());
    rays.par_chunks(CHUNK)
        .zip(grad_rgb.par_chunks(3 * CHUNK))
        .zip(grad_alpha.par_chunks(CHUNK))
        .for_each(|((rays, g_rgb), g_a)| {
            let mut buf = pool
                .lock()
                .unwrap()
                .pop()
                .unwrap_or_else(|| GradBuf::new(s.voxels.len(), n_prim));
            let mut scratch = std::mem::take(&mut buf.scratch);
            let mut events = std::mem::take(&mut buf.events);
            for (i, ray) in rays.iter().enumerate() {
                let gr = Vec3::from_slice(&g_rgb[3 * i..3 * i + 3]);
                if gr == Vec3::ZERO && g_a[i] == 0.0 {
                    continue;
                }
                events.clear();
                let acc = march(ray, s, &mut scratch, &mut buf.stats, |e| events.push(*e));
                ray_backward(&events, acc.saturated(), gr, g_a[i], s, &mut buf);
            }
            buf.scratch = scratch;
            buf.events = events;
            pool.lock().unwrap().push(buf);
        });
    let mut bufs = pool.into_inner().unwrap();
    let Some(mut total) = bufs.pop() else {
        return GradBuf::new(s.voxels.len(), n_prim);
    };
    for b in &bufs {
        total.stats = total.stats.merged(&b.stats);
        total
            .voxels
            .par_chunks_mut(1 << 16)
            .zip(b.voxels.par_chunks(1 << 16))
            .for_each(|(d, s)| d.iter_mut().zip(s).for_each(|(d, s)| *d += s));
        for (d, s) in total.prims.iter_mut().zip(&b.prims) {
            for k in 0..15 {
                d[k] += s[k];
            }
        }
    }
    total
}
