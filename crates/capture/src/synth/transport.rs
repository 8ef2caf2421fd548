//! Light transport at the vertices of the posed mesh, and its shading for a
//! light vector.
//!
//! [`Transport::compute`] finds, once per frame and for every vertex, the
//! lights it sees (per-light shadow maps, [`super::shadow`]) and their
//! irradiance at intensity 1.0. [`Transport::shade`] then weights those by a
//! light vector: the diffuse radiance per unit albedo (`E / pi`, camera
//! independent) and, per camera, the normalised Blinn-Phong radiance per
//! unit specular albedo (`(s + 8) / (8 pi) (n.h)^s E`). Everything after
//! `compute` is a fixed linear map of the light vector, so images are
//! exactly linear in it (up to float rounding): the same per-light transport
//! whatever the pattern.

use super::lights::Emitters;
use super::shadow;
use glam::Vec3;
use rayon::prelude::*;
use std::f32::consts::PI;
use travatar_core::envmap::LightVector;

/// Lights seen by each vertex of one posed mesh.
#[derive(Clone, Debug)]
pub struct Transport {
    /// Entries of vertex `v`: `offsets[v]..offsets[v + 1]`.
    offsets: Vec<u32>,
    /// Light index of each entry.
    light: Vec<u16>,
    /// Irradiance (visible, intensity 1.0) of each entry.
    irradiance: Vec<f32>,
    /// Unit direction to the light of each entry.
    dir: Vec<Vec3>,
}

/// Per-vertex radiance for one light vector.
#[derive(Clone, Debug, PartialEq)]
pub struct Radiance {
    /// Diffuse radiance per unit albedo, RGB, per vertex.
    pub diffuse: Vec<[f32; 3]>,
    /// Specular radiance per unit specular albedo, RGB, vertex-major:
    /// `specular[v * n_views + k]` for view `k`.
    pub specular: Vec<[f32; 3]>,
    /// Number of views in `specular`.
    pub n_views: usize,
}

/// A light vector's channels: one shared vector (white light) or three.
enum Channels<'a> {
    Grey(&'a [f32]),
    Rgb([&'a [f32]; 3]),
}

fn channels(l: &LightVector) -> Channels<'_> {
    if l.r == l.g && l.g == l.b {
        Channels::Grey(&l.r)
    } else {
        Channels::Rgb([&l.r, &l.g, &l.b])
    }
}

impl Transport {
    /// Visibility (shadow maps of `shadow_res` texels, see
    /// [`super::shadow`]) and irradiance of every light at every vertex.
    pub fn compute(
        positions: &[Vec3],
        normals: &[Vec3],
        triangles: &[[u32; 3]],
        emitters: &Emitters,
        shadow_res: usize,
    ) -> Transport {
        assert!(emitters.len() <= u16::MAX as usize + 1, "too many lights");
        let vis = shadow::visibility(positions, normals, triangles, emitters, shadow_res);
        // Light-major to vertex-major (a counting sort; lights stay in rig
        // order within a vertex).
        let n = positions.len();
        let mut offsets = vec![0u32; n + 1];
        for lv in &vis {
            for &(v, _) in lv {
                offsets[v as usize + 1] += 1;
            }
        }
        for v in 0..n {
            offsets[v + 1] += offsets[v];
        }
        let total = offsets[n] as usize;
        let mut next = offsets.clone();
        let mut light = vec![0u16; total];
        let mut irradiance = vec![0.0f32; total];
        let mut dir = vec![Vec3::ZERO; total];
        for (i, lv) in vis.iter().enumerate() {
            for &(v, s) in lv {
                let v = v as usize;
                let (e, l) = emitters.irradiance(i, positions[v], normals[v]);
                let q = next[v] as usize;
                next[v] += 1;
                light[q] = i as u16;
                irradiance[q] = e * s;
                dir[q] = l;
            }
        }
        Transport {
            offsets,
            light,
            irradiance,
            dir,
        }
    }

    /// Number of (vertex, visible light) pairs.
    pub fn len(&self) -> usize {
        self.light.len()
    }

    /// True when no vertex sees any light.
    pub fn is_empty(&self) -> bool {
        self.light.is_empty()
    }

    /// Fraction of light `i`'s irradiance that vertex `v` receives (for
    /// tests): the visible irradiance at intensity 1.0, 0 when shadowed.
    pub fn irradiance_of(&self, v: usize, i: usize) -> f32 {
        let r = self.offsets[v] as usize..self.offsets[v + 1] as usize;
        r.into_iter()
            .find(|&k| self.light[k] as usize == i)
            .map_or(0.0, |k| self.irradiance[k])
    }

    /// Radiance at every vertex under light vector `light` (rig order, per
    /// channel), seen from cameras at `eyes` (world mm).
    pub fn shade(
        &self,
        positions: &[Vec3],
        normals: &[Vec3],
        shininess: &[f32],
        eyes: &[Vec3],
        light: &LightVector,
    ) -> Radiance {
        let nv = eyes.len();
        let mut diffuse = vec![[0.0f32; 3]; positions.len()];
        let mut specular = vec![[0.0f32; 3]; positions.len() * nv];
        let ch = channels(light);
        const CHUNK: usize = 64;
        diffuse
            .par_chunks_mut(CHUNK)
            .zip(specular.par_chunks_mut(CHUNK * nv.max(1)))
            .enumerate()
            .for_each(|(c, (dif, spec))| {
                let mut facing: Vec<(usize, Vec3, f32)> = Vec::with_capacity(nv);
                for (j, d) in dif.iter_mut().enumerate() {
                    let v = c * CHUNK + j;
                    let r = self.offsets[v] as usize..self.offsets[v + 1] as usize;
                    let (x, n) = (positions[v], normals[v]);
                    *d = self.sum(r.clone(), &ch, |_| 1.0 / PI);
                    let s = shininess[v];
                    let norm = (s + 8.0) / (8.0 * PI);
                    // Below this n.h the lobe is under 1e-3 of its peak:
                    // skipped (a fixed property of the geometry, so the
                    // shading stays linear in the light).
                    let cut = (1e-3f32).powf(1.0 / s);
                    facing.clear();
                    for (k, &eye) in eyes.iter().enumerate() {
                        let e = (eye - x).normalize();
                        let ne = n.dot(e);
                        if ne > 0.0 {
                            facing.push((k, e, ne));
                        }
                    }
                    for &(k, e, ne) in &facing {
                        let lobe = |q: usize| {
                            let l = self.dir[q];
                            let nl = n.dot(l);
                            let h2 = 2.0 + 2.0 * l.dot(e);
                            if h2 <= 1e-8 {
                                return 0.0;
                            }
                            let nh = (nl + ne) / h2.sqrt();
                            if nh <= cut { 0.0 } else { norm * nh.powf(s) }
                        };
                        spec[j * nv + k] = self.sum(r.clone(), &ch, lobe);
                    }
                }
            });
        Radiance {
            diffuse,
            specular,
            n_views: nv,
        }
    }

    /// `sum_q l[light_q] E_q f(q)` over entries `r`, per channel.
    #[inline]
    fn sum(&self, r: std::ops::Range<usize>, ch: &Channels, f: impl Fn(usize) -> f32) -> [f32; 3] {
        match ch {
            Channels::Grey(l) => {
                let mut s = 0.0f32;
                for q in r {
                    let w = self.irradiance[q] * f(q);
                    s += l[self.light[q] as usize] * w;
                }
                [s, s, s]
            }
            Channels::Rgb([lr, lg, lb]) => {
                let mut s = [0.0f32; 3];
                for q in r {
                    let i = self.light[q] as usize;
                    let w = self.irradiance[q] * f(q);
                    s[0] += lr[i] * w;
                    s[1] += lg[i] * w;
                    s[2] += lb[i] * w;
                }
                s
            }
        }
    }
}
