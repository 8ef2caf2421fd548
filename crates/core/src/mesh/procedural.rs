//! Procedural meshes for tests and benchmarks, with proper UV charts in the
//! project's convention (glTF: origin top-left, `v` down).

use super::Mesh;
use glam::{Vec2, Vec3};
use std::f32::consts::PI;

/// Radii (mm) of a head-sized ellipsoid: 160 x 230 x 200 mm.
pub const HEAD_RADII_MM: Vec3 = Vec3::new(80.0, 115.0, 100.0);

/// A flat `nx x ny`-cell grid in the `z = 0` plane, `width x height` (mm),
/// centred on the origin, normal `+z`. Vertex `(i, j)` (column `i` along `+x`,
/// row `j` along `+y`) has index `j * (nx + 1) + i` and UV
/// `(i / nx, 1 - j / ny)`: the top of the texture is `+y`. Each cell is split
/// along its `(i, j) - (i + 1, j + 1)` diagonal.
///
/// Panics when `nx` or `ny` is 0.
pub fn grid(nx: usize, ny: usize, width: f32, height: f32) -> Mesh {
    assert!(nx > 0 && ny > 0, "grid: nx and ny must be positive");
    let mut positions = Vec::with_capacity((nx + 1) * (ny + 1));
    let mut uvs = Vec::with_capacity(positions.capacity());
    for j in 0..=ny {
        for i in 0..=nx {
            let (u, t) = (i as f32 / nx as f32, j as f32 / ny as f32);
            positions.push(Vec3::new((u - 0.5) * width, (t - 0.5) * height, 0.0));
            uvs.push(Vec2::new(u, 1.0 - t));
        }
    }
    let id = |i: usize, j: usize| (j * (nx + 1) + i) as u32;
    let mut triangles = Vec::with_capacity(2 * nx * ny);
    for j in 0..ny {
        for i in 0..nx {
            triangles.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
            triangles.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
        }
    }
    Mesh::new(positions, uvs, triangles).expect("the grid is valid")
}

/// An ellipsoid with semi-axes `radii` (mm) along x, y, z, centred on the
/// origin, as a UV sphere of `rings` latitude bands and `segments` longitude
/// bands. UV: `u` runs around the y axis with `u = 0.5` facing `+z` (the
/// seam, with duplicated vertices, is at the back, `-z`); `v = 0` is the top
/// pole (`+y`), `v = 1` the bottom. Triangles face outwards; the pole rows
/// have one triangle per band (their pole vertices are duplicated per band).
///
/// Panics when `rings < 2` or `segments < 3`.
pub fn ellipsoid(radii: Vec3, rings: usize, segments: usize) -> Mesh {
    assert!(
        rings >= 2 && segments >= 3,
        "ellipsoid: need rings >= 2, segments >= 3"
    );
    let cols = segments + 1;
    let mut positions = Vec::with_capacity((rings + 1) * cols);
    let mut uvs = Vec::with_capacity(positions.capacity());
    for r in 0..=rings {
        let v = r as f32 / rings as f32;
        let theta = PI * v;
        for s in 0..=segments {
            let u = s as f32 / segments as f32;
            let phi = 2.0 * PI * (u - 0.5);
            let d = Vec3::new(
                theta.sin() * phi.sin(),
                theta.cos(),
                theta.sin() * phi.cos(),
            );
            positions.push(d * radii);
            uvs.push(Vec2::new(u, v));
        }
    }
    let id = |r: usize, s: usize| (r * cols + s) as u32;
    let mut triangles = Vec::with_capacity(2 * rings * segments);
    for r in 0..rings {
        for s in 0..segments {
            if r > 0 {
                triangles.push([id(r, s), id(r + 1, s), id(r, s + 1)]);
            }
            if r + 1 < rings {
                triangles.push([id(r, s + 1), id(r + 1, s), id(r + 1, s + 1)]);
            }
        }
    }
    Mesh::new(positions, uvs, triangles).expect("the ellipsoid is valid")
}

/// A head-sized ellipsoid ([`HEAD_RADII_MM`]) with a face weight: 1 on the
/// front (`z > 0.3 * r_z` and `|y| < 0.7 * r_y`), 0 elsewhere.
pub fn head(rings: usize, segments: usize) -> Mesh {
    let mut m = ellipsoid(HEAD_RADII_MM, rings, segments);
    let w = m
        .positions
        .iter()
        .map(|p| {
            if p.z > 0.3 * HEAD_RADII_MM.z && p.y.abs() < 0.7 * HEAD_RADII_MM.y {
                1.0
            } else {
                0.0
            }
        })
        .collect();
    m.face_weight = Some(w);
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ellipsoid_faces_outwards_and_is_head_sized() {
        let m = head(16, 24);
        let (lo, hi) = m.positions.iter().fold(
            (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
            |(lo, hi), p| (lo.min(*p), hi.max(*p)),
        );
        let size = hi - lo;
        assert!(
            (size - Vec3::new(160.0, 230.0, 200.0)).abs().max_element() < 1.0,
            "{size}"
        );
        for t in &m.triangles {
            let p = t.map(|i| m.positions[i as usize]);
            let n = (p[1] - p[0]).cross(p[2] - p[0]);
            let c = (p[0] + p[1] + p[2]) / 3.0;
            assert!(
                n.length() > 0.0 && n.dot(c) > 0.0,
                "triangle {t:?} faces inwards"
            );
        }
        assert!(m.face_weight.as_ref().unwrap().contains(&1.0));
        m.validate().unwrap();
    }

    #[test]
    fn grid_faces_plus_z() {
        let m = grid(3, 2, 30.0, 20.0);
        assert_eq!(m.n_vertices(), 12);
        assert_eq!(m.n_triangles(), 12);
        for t in &m.triangles {
            let p = t.map(|i| m.positions[i as usize]);
            assert!((p[1] - p[0]).cross(p[2] - p[0]).z > 0.0);
        }
    }
}
