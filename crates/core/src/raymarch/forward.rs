//! Forward march: MVP's accumulation rule ([`Accum::step`]) and the per-ray
//! stepping loop that the forward and the backward pass share.
//!
//! Per ray: clip to the model cube (`t >= 0`), gather the primitives whose
//! boxes the ray crosses (once, from the BVH), then visit the sample points
//! `t_k = k dt` (integer `k`: a grid of multiples of `dt` from the ray origin)
//! between the cube's entry and exit. At each sample point the primitives whose
//! box contains the point (every `|y_i| < 1`) are accumulated one after the
//! other **in increasing primitive index**; the ray ends as soon as the
//! accumulated alpha reaches 1. Empty stretches between boxes are skipped.

use super::Stats;
use super::bvh::{Bvh, Hit};
use super::camera::{ModelRay, cube_bounds, safe_recip};
use super::sample::{Corners, LocalMap, fade, inside};
use crate::primitives::Primitive;
use glam::{Vec3, Vec4, Vec4Swizzles};
use rayon::prelude::*;

/// The colour and opacity accumulated along a ray.
///
/// `rgb` is premultiplied: every increment of alpha carries its sample's
/// colour, so the image over a background `bg` is `rgb + (1 - alpha) * bg`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Accum {
    /// Accumulated (premultiplied) linear RGB.
    pub rgb: Vec3,
    /// Accumulated alpha in `[0, 1]`.
    pub alpha: f32,
}

impl Accum {
    /// MVP's accumulation step, the one definition every renderer follows:
    /// `new = A + alpha * dt; c = min(new, 1) - A; rgb += rgb_sample * c; A += c`.
    /// `alpha` is the sample's density (after the boundary fade). Returns the
    /// increment `c`; when `new >= 1` the ray saturates: `c = 1 - A` and `A = 1`
    /// exactly.
    #[inline]
    pub fn step(&mut self, rgb: Vec3, alpha: f32, dt: f32) -> f32 {
        let new = self.alpha + alpha * dt;
        let c = if new >= 1.0 {
            let c = 1.0 - self.alpha;
            self.alpha = 1.0;
            c
        } else {
            self.alpha = new;
            alpha * dt
        };
        self.rgb += rgb * c;
        c
    }

    /// True once the ray is opaque; nothing after this contributes.
    #[inline]
    pub fn saturated(&self) -> bool {
        self.alpha >= 1.0
    }
}

/// A scene made ready for marching: local maps, the BVH and the voxels.
pub(crate) struct Prepared<'a> {
    pub prims: &'a [Primitive],
    pub maps: Vec<LocalMap>,
    pub bvh: Bvh,
    pub voxels: &'a [f32],
    pub m: usize,
    pub dt: f32,
}

impl<'a> Prepared<'a> {
    pub fn new(prims: &'a [Primitive], voxels: &'a [f32], m: usize, dt: f32) -> Self {
        let maps: Vec<LocalMap> = prims.iter().map(LocalMap::new).collect();
        let bvh = Bvh::build(&maps);
        Prepared {
            prims,
            maps,
            bvh,
            voxels,
            m,
            dt,
        }
    }
}

/// One accumulated sample (one primitive at one sample point).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Event {
    pub prim: u32,
    /// Model-space sample point.
    pub x: Vec3,
    /// Local coordinates in the primitive.
    pub y: Vec3,
    /// Interpolated voxel RGBA (alpha before the fade).
    pub rgba: Vec4,
    /// Boundary fade at `y`.
    pub fade: f32,
    /// Alpha increment `c` of this sample.
    pub c: f32,
}

/// Per-thread buffers of the march.
#[derive(Default)]
pub(crate) struct Scratch {
    hits: Vec<Hit>,
    /// Primitives whose box holds the current `t`: (index, exit), by index.
    active: Vec<(u32, f32)>,
}

/// Marches one ray, calling `visit` for each accumulated sample in order.
#[inline]
pub(crate) fn march<F: FnMut(&Event)>(
    ray: &ModelRay,
    s: &Prepared,
    scratch: &mut Scratch,
    stats: &mut Stats,
    mut visit: F,
) -> Accum {
    let mut acc = Accum::default();
    stats.rays += 1;
    let Some((t0, t1)) = cube_bounds(ray) else {
        return acc;
    };
    let hits = &mut scratch.hits;
    hits.clear();
    s.bvh.gather(ray.origin, safe_recip(ray.dir), t0, t1, hits);
    if hits.is_empty() {
        return acc;
    }
    stats.rays_hit += 1;
    stats.hits += hits.len() as u64;
    stats.max_hits = stats.max_hits.max(hits.len() as u64);
    hits.sort_unstable_by(|a, b| a.t_in.total_cmp(&b.t_in));
    let active = &mut scratch.active;
    active.clear();
    let dt = s.dt;
    let mut next = 0;
    let mut k = (hits[0].t_in / dt).ceil();
    loop {
        let t = k * dt;
        if t > t1 {
            break;
        }
        while next < hits.len() && hits[next].t_in <= t {
            let h = hits[next];
            if h.t_out >= t {
                let at = active.partition_point(|&(q, _)| q < h.prim);
                active.insert(at, (h.prim, h.t_out));
            }
            next += 1;
        }
        active.retain(|&(_, t_out)| t_out >= t);
        if active.is_empty() {
            if next == hits.len() {
                break;
            }
            k = (k + 1.0).max((hits[next].t_in / dt).ceil());
            continue;
        }
        stats.steps += 1;
        let x = ray.origin + ray.dir * t;
        for &(p, _) in active.iter() {
            stats.candidates += 1;
            let y = s.maps[p as usize].apply(x);
            if !inside(y) {
                continue;
            }
            let rgba = Corners::new(p as usize, s.m, y).sample(s.voxels);
            let f = fade(y);
            let c = acc.step(rgba.xyz(), rgba.w * f, dt);
            stats.samples += 1;
            visit(&Event {
                prim: p,
                x,
                y,
                rgba,
                fade: f,
                c,
            });
            if acc.saturated() {
                stats.rays_saturated += 1;
                return acc;
            }
        }
        k += 1.0;
    }
    acc
}

/// Rays per parallel task.
pub(crate) const CHUNK: usize = 64;

/// Marches every ray in parallel: premultiplied RGB (3 per ray), alpha, stats.
pub(crate) fn forward(rays: &[ModelRay], s: &Prepared) -> (Vec<f32>, Vec<f32>, Stats) {
    let mut rgb = vec![0.0f32; rays.len() * 3];
    let mut alpha = vec![0.0f32; rays.len()];
    let stats = rgb
        .par_chunks_mut(3 * CHUNK)
        .zip(alpha.par_chunks_mut(CHUNK))
        .zip(rays.par_chunks(CHUNK))
        .map_init(Scratch::default, |scratch, ((rgb, alpha), rays)| {
            let mut stats = Stats::default();
            for (i, ray) in rays.iter().enumerate() {
                let acc = march(ray, s, scratch, &mut stats, |_| {});
                rgb[3 * i..3 * i + 3].copy_from_slice(&acc.rgb.to_array());
                alpha[i] = acc.alpha;
            }
            stats
        })
        .reduce(Stats::default, |a, b| a.merged(&b));
    (rgb, alpha, stats)
}
