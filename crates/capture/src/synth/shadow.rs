//! Per-light shadow maps: the visibility of every light at every vertex of
//! the posed mesh, in one rasterisation per light.
//!
//! Each light looks at the mesh's bounding sphere through a square depth map
//! of `res x res` texels (perspective from the light's position); the
//! triangles facing the light are rasterised keeping the nearest depth. A
//! vertex facing the light is lit where its depth is within a slope-scaled
//! bias of the map's, tested at the four texels around it and weighted
//! bilinearly (percentage-closer filtering), which gives visibility in
//! `[0, 1]` with soft edges. The exact reference is the ray-cast
//! [`super::bvh::Bvh`]; a test checks that they agree.

use super::lights::Emitters;
use glam::{Vec2, Vec3};
use rayon::prelude::*;

/// Visibility of one light: `(vertex, visibility)` for the vertices that
/// face it and see it at least partly.
pub type LightVisibility = Vec<(u32, f32)>;

#[inline]
fn edge(a: Vec2, b: Vec2, p: Vec2) -> f32 {
    (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x)
}

/// Visibility of every light (rig order) at the vertices, with shadow maps
/// of `res x res` texels.
pub fn visibility(
    positions: &[Vec3],
    normals: &[Vec3],
    triangles: &[[u32; 3]],
    emitters: &Emitters,
    res: usize,
) -> Vec<LightVisibility> {
    let (lo, hi) = positions.iter().fold(
        (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
        |(lo, hi), p| (lo.min(*p), hi.max(*p)),
    );
    let centre = (lo + hi) * 0.5;
    let radius = positions
        .iter()
        .map(|p| (*p - centre).length())
        .fold(0.0f32, f32::max)
        * 1.01;
    (0..emitters.len())
        .into_par_iter()
        .map_init(
            || (vec![0.0f32; res * res], Vec::new()),
            |(depth, proj), i| {
                light_visibility(
                    positions, normals, triangles, emitters, i, centre, radius, res, depth, proj,
                )
            },
        )
        .collect()
}

#[expect(
    clippy::too_many_arguments,
    reason = "the per-light body of `visibility`'s parallel loop: the mesh, the light, the \
              mesh's bounding sphere, the map size and two per-thread scratch buffers"
)]
fn light_visibility(
    positions: &[Vec3],
    normals: &[Vec3],
    triangles: &[[u32; 3]],
    emitters: &Emitters,
    i: usize,
    centre: Vec3,
    radius: f32,
    res: usize,
    depth: &mut [f32],
    proj: &mut Vec<(Vec2, f32)>,
) -> LightVisibility {
    let eye = emitters.position[i];
    let fwd = (centre - eye).normalize();
    let up = if fwd.y.abs() < 0.9 { Vec3::Y } else { Vec3::X };
    let right = fwd.cross(up).normalize();
    let down = fwd.cross(right);
    let dist = (centre - eye).length();
    let tan_half = radius / (dist * dist - radius * radius).max(1.0).sqrt();
    let scale = res as f32 * 0.5 / tan_half;
    let half = res as f32 * 0.5;
    proj.clear();
    proj.extend(positions.iter().map(|&p| {
        let d = p - eye;
        let z = d.dot(fwd);
        let inv = 1.0 / z;
        (
            Vec2::new(
                d.dot(right) * inv * scale + half - 0.5,
                d.dot(down) * inv * scale + half - 0.5,
            ),
            z,
        )
    }));
    depth.fill(f32::INFINITY);
    let texel = 2.0 * radius / res as f32;
    for t in triangles {
        let [a, b, c] = t.map(|k| proj[k as usize]);
        let area = edge(a.0, b.0, c.0);
        // Facing the light: the same orientation test as a camera's.
        if area >= -1e-9 {
            continue;
        }
        let lo = a.0.min(b.0).min(c.0);
        let hi = a.0.max(b.0).max(c.0);
        let x0 = lo.x.ceil().max(0.0) as usize;
        let y0 = lo.y.ceil().max(0.0) as usize;
        let x1 = hi.x.floor().min(res as f32 - 1.0);
        let y1 = hi.y.floor().min(res as f32 - 1.0);
        if x1 < x0 as f32 || y1 < y0 as f32 {
            continue;
        }
        let inv_area = 1.0 / area;
        for y in y0..=y1 as usize {
            for x in x0..=x1 as usize {
                let p = Vec2::new(x as f32, y as f32);
                let wa = edge(b.0, c.0, p) * inv_area;
                let wb = edge(c.0, a.0, p) * inv_area;
                let wc = edge(a.0, b.0, p) * inv_area;
                if wa < 0.0 || wb < 0.0 || wc < 0.0 {
                    continue;
                }
                // Depth along the axis is affine in the pixel only under
                // orthographic projection; 1/z is affine under perspective.
                let iz = wa / a.1 + wb / b.1 + wc / c.1;
                let z = 1.0 / iz;
                let k = y * res + x;
                if z < depth[k] {
                    depth[k] = z;
                }
            }
        }
    }
    let mut out = Vec::new();
    for (v, (&x, &n)) in positions.iter().zip(normals).enumerate() {
        let l = (eye - x).normalize();
        let cos = n.dot(l);
        if cos <= 0.0 {
            continue;
        }
        let (p, z) = proj[v];
        let tan = (1.0 - cos * cos).max(0.0).sqrt() / cos;
        let bias = (0.8 + 1.5 * texel * tan).min(10.0);
        let fx = p.x.clamp(0.0, res as f32 - 1.001);
        let fy = p.y.clamp(0.0, res as f32 - 1.001);
        let (x0, y0) = (fx.floor() as usize, fy.floor() as usize);
        let (tx, ty) = (fx - x0 as f32, fy - y0 as f32);
        let x1 = (x0 + 1).min(res - 1);
        let y1 = (y0 + 1).min(res - 1);
        let lit = |xx: usize, yy: usize| {
            if z <= depth[yy * res + xx] + bias {
                1.0
            } else {
                0.0
            }
        };
        let vis = (lit(x0, y0) * (1.0 - tx) + lit(x1, y0) * tx) * (1.0 - ty)
            + (lit(x0, y1) * (1.0 - tx) + lit(x1, y1) * tx) * ty;
        if vis > 0.0 {
            out.push((v as u32, vis));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::bvh::Bvh;
    use crate::synth::head;
    use travatar_core::rig::stage;

    #[test]
    fn shadow_maps_agree_with_ray_casting() {
        let b = head::bust(48, 64);
        let m = &b.mesh;
        let normals = head::vertex_normals(&m.positions, &m.triangles, &b.weld);
        let rig = stage::lightstage();
        let em = Emitters::new(&rig);
        let vis = visibility(&m.positions, &normals, &m.triangles, &em, 256);
        let bvh = Bvh::new(&m.positions, &m.triangles);
        let (mut agree, mut total, mut shadowed) = (0usize, 0usize, 0usize);
        for i in (0..em.len()).step_by(7) {
            let mut map = vec![0.0f32; m.positions.len()];
            for &(v, s) in &vis[i] {
                map[v as usize] = s;
            }
            for (v, (&x, &n)) in m.positions.iter().zip(&normals).enumerate() {
                let (e, l) = em.irradiance(i, x, n);
                if e <= 0.0 || n.dot(l) < 0.2 {
                    continue;
                }
                let o = x + n * 0.4;
                let far = (em.position[i] - o).length();
                let ray = !bvh.occluded(o, l, 0.05, far);
                shadowed += (!ray) as usize;
                total += 1;
                agree += ((map[v] >= 0.5) == ray) as usize;
            }
        }
        let rate = agree as f64 / total as f64;
        assert!(shadowed > 100, "the bust shadows itself ({shadowed})");
        assert!(rate > 0.97, "agreement {rate}");
    }
}
