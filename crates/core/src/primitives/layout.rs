//! MVP's UV-grid layout: where on the template each primitive sits.
//!
//! For `n_prim = k^2` the UV square is cut into a `k x k` grid of texels.
//! Primitive `p = row * k + col` belongs to the texel of image row `row` and
//! column `col`, whose centre is
//! `uv = ((col + 0.5) / k, (row + 0.5) / k)` (MVP's `stride/2 + i*stride`
//! with `stride = 1/k`), in the mesh's glTF UV convention: **no flip**, `v`
//! grows downwards, so row 0 is the top row of the texture image and the
//! primitive grid reads like the decoder's `k x k` output image.
//!
//! Each texel centre is anchored to the UV triangle containing it (on shared
//! edges and where UV islands overlap: the lowest-numbered triangle) with the
//! barycentrics of the centre. A centre outside every triangle takes the
//! nearest triangle in UV and the barycentrics of the nearest point on it
//! (clamped onto the triangle), so such primitives sit on the chart's border.
//! Triangles with a degenerate (zero-area) UV image are never used.
//! The lookups use a bucket grid over the UV square ([`super::uv_grid`]), so
//! building a 128 x 128 layout over a 10k-triangle template is fast.

use super::uv_grid::{UvGrid, UvTriangle};
use crate::mesh::{Mesh, check_uvs};
use crate::{Error, Result};
use glam::{DVec2, Vec2, Vec3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// UV triangles with `|cross(uv1 - uv0, uv2 - uv0)|` below this are
/// degenerate and not used by the layout.
pub const DEGENERATE_UV_AREA: f64 = 1e-14;

/// Where one primitive sits on the template.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Anchor {
    /// Index of the triangle in the mesh.
    pub triangle: u32,
    /// The triangle's vertex indices.
    pub vertices: [u32; 3],
    /// Barycentric weights of the three vertices (non-negative, sum 1).
    pub barycentric: Vec3,
    /// The triangle's UV edges `uv1 - uv0` and `uv2 - uv0` (for the tangent).
    pub uv_edges: [Vec2; 2],
    /// Whether the texel centre lies inside the triangle (false: it was
    /// outside every triangle and took the nearest one).
    pub covered: bool,
}

/// The `k x k` primitive layout of a template topology (see the module docs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PrimitiveLayout {
    k: usize,
    n_vertices: usize,
    anchors: Vec<Anchor>,
}

impl PrimitiveLayout {
    /// The layout of `k x k` primitives over `mesh`'s UV chart.
    pub fn new(mesh: &Mesh, k: usize) -> Result<Self> {
        if mesh.uvs.is_empty() {
            return Err(Error::invalid(
                "primitive layout: the mesh has no UVs (TEXCOORD_0); a UV chart is required",
            ));
        }
        Self::from_uvs(&mesh.uvs, &mesh.triangles, k)
    }

    /// The layout from UVs (one per vertex, `[0, 1]^2`, glTF orientation)
    /// and triangles.
    pub fn from_uvs(uvs: &[Vec2], triangles: &[[u32; 3]], k: usize) -> Result<Self> {
        let err = |m: String| Error::invalid(format!("primitive layout: {m}"));
        if k == 0 {
            return Err(err("k = 0: the grid needs at least 1 x 1 primitives".into()));
        }
        if uvs.is_empty() {
            return Err(err("no UVs (TEXCOORD_0)".into()));
        }
        check_uvs(uvs).map_err(err)?;
        let n = uvs.len();
        let mut tris = Vec::with_capacity(triangles.len());
        for (t, tri) in triangles.iter().enumerate() {
            if let Some(&i) = tri.iter().find(|&&i| i as usize >= n) {
                return Err(err(format!(
                    "triangle {t} uses vertex {i}, but there are only {n} vertices"
                )));
            }
            let [a, b, c] = tri.map(|i| uvs[i as usize].as_dvec2());
            if (b - a).perp_dot(c - a).abs() > DEGENERATE_UV_AREA {
                tris.push(UvTriangle {
                    index: t as u32,
                    a,
                    b,
                    c,
                });
            }
        }
        if tris.is_empty() {
            return Err(err(format!(
                "none of the {} triangles has a non-degenerate UV image",
                triangles.len()
            )));
        }
        let grid = UvGrid::new(tris);
        let anchors = (0..k * k)
            .into_par_iter()
            .map(|p| {
                let uv = texel_centre(k, p).as_dvec2();
                let (triangle, w, covered) = match grid.containing(uv) {
                    Some((t, w)) => (t, w, true),
                    None => {
                        let (t, w) = grid.nearest(uv).expect("the grid is not empty");
                        (t, w, false)
                    }
                };
                let vertices = triangles[triangle as usize];
                let [a, b, c] = vertices.map(|i| uvs[i as usize]);
                Anchor {
                    triangle,
                    vertices,
                    barycentric: Vec3::new(w[0] as f32, w[1] as f32, w[2] as f32),
                    uv_edges: [b - a, c - a],
                    covered,
                }
            })
            .collect();
        Ok(PrimitiveLayout {
            k,
            n_vertices: n,
            anchors,
        })
    }

    /// Primitives per side.
    pub fn k(&self) -> usize {
        self.k
    }

    /// Number of primitives, `k^2`.
    pub fn n_prim(&self) -> usize {
        self.k * self.k
    }

    /// Number of vertices of the topology it was built on.
    pub fn n_vertices(&self) -> usize {
        self.n_vertices
    }

    /// One anchor per primitive, in primitive order (`row * k + col`).
    pub fn anchors(&self) -> &[Anchor] {
        &self.anchors
    }

    /// The UV of primitive `p`'s texel centre.
    pub fn texel_uv(&self, p: usize) -> Vec2 {
        texel_centre(self.k, p)
    }

    /// How many texel centres lay outside every triangle.
    pub fn n_uncovered(&self) -> usize {
        self.anchors.iter().filter(|a| !a.covered).count()
    }

    /// The anchor points: barycentric interpolation of `positions` (any
    /// units; the result is in the same units).
    pub fn interpolate(&self, positions: &[Vec3]) -> Result<Vec<Vec3>> {
        self.check_positions(positions)?;
        Ok(self
            .anchors
            .iter()
            .map(|a| {
                let [p0, p1, p2] = a.vertices.map(|i| positions[i as usize]);
                a.barycentric.x * p0 + a.barycentric.y * p1 + a.barycentric.z * p2
            })
            .collect())
    }

    pub(crate) fn check_positions(&self, positions: &[Vec3]) -> Result<()> {
        if positions.len() != self.n_vertices {
            return Err(Error::invalid(format!(
                "primitive layout: {} positions, the layout's mesh has {} vertices",
                positions.len(),
                self.n_vertices
            )));
        }
        if let Some(i) = positions.iter().position(|p| !p.is_finite()) {
            return Err(Error::invalid(format!(
                "primitive layout: position of vertex {i} is not finite ({:?})",
                positions[i]
            )));
        }
        Ok(())
    }
}

/// Texel centre of primitive `p` on a `k x k` grid: `((col + 0.5) / k,
/// (row + 0.5) / k)` with `p = row * k + col`.
pub fn texel_centre(k: usize, p: usize) -> Vec2 {
    let (row, col) = (p / k, p % k);
    let c = (DVec2::new(col as f64, row as f64) + 0.5) / k as f64;
    c.as_vec2()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::procedural;

    /// Unit quad in the z = 0 plane, u along +x, v down (= -y), split along
    /// the diagonal v0-v2.
    fn quad() -> Mesh {
        Mesh::new(
            vec![
                Vec3::new(0.0, 0.0, 0.0),
                Vec3::new(100.0, 0.0, 0.0),
                Vec3::new(100.0, 100.0, 0.0),
                Vec3::new(0.0, 100.0, 0.0),
            ],
            vec![
                Vec2::new(0.0, 1.0),
                Vec2::new(1.0, 1.0),
                Vec2::new(1.0, 0.0),
                Vec2::new(0.0, 0.0),
            ],
            vec![[0, 1, 2], [0, 2, 3]],
        )
        .unwrap()
    }

    #[test]
    fn quad_layout_by_hand() {
        let m = quad();
        let l = PrimitiveLayout::new(&m, 2).unwrap();
        assert_eq!(l.n_prim(), 4);
        assert_eq!(l.n_uncovered(), 0);
        // p = 0: row 0 (top of the image, v = 0.25), col 0 (u = 0.25):
        // above the diagonal u = 1 - v... in UV the diagonal from uv0 (0,1)
        // to uv2 (1,0) is u + v = 1; (0.25, 0.25) has u + v < 1: triangle 1
        // (0, 2, 3), whose corner uv3 = (0, 0).
        // uv = 0.25 * uv0 + 0.25 * uv2 + 0.5 * uv3 = (0.25, 0.25).
        let a = l.anchors()[0];
        assert_eq!(a.triangle, 1);
        assert!((a.barycentric - Vec3::new(0.25, 0.25, 0.5)).length() < 1e-6);
        // p = 3: (0.75, 0.75), u + v > 1: triangle 0 (0, 1, 2):
        // uv = 0.25 * (0,1) + 0.5 * (1,1) + 0.25 * (1,0).
        let a = l.anchors()[3];
        assert_eq!(a.triangle, 0);
        assert!((a.barycentric - Vec3::new(0.25, 0.5, 0.25)).length() < 1e-6);
        // Positions: u -> x, v -> 100 - y (mm).
        let pos = l.interpolate(&m.positions).unwrap();
        for (p, want) in pos.iter().zip([
            Vec3::new(25.0, 75.0, 0.0),
            Vec3::new(75.0, 75.0, 0.0),
            Vec3::new(25.0, 25.0, 0.0),
            Vec3::new(75.0, 25.0, 0.0),
        ]) {
            assert!(p.distance(want) < 1e-4, "{p} vs {want}");
        }
        assert_eq!(l.texel_uv(1), Vec2::new(0.75, 0.25));
    }

    #[test]
    fn empty_uv_region_takes_the_nearest_triangle() {
        // One triangle covering the lower-left half of the UV square
        // (u + v <= 1 in image terms: corners (0,0), (1,0), (0,1)), and one
        // small triangle in the far corner near (1, 1).
        let m = Mesh::new(
            vec![
                Vec3::ZERO,
                Vec3::X,
                Vec3::Y,
                Vec3::new(1.0, 1.0, 0.0),
                Vec3::new(0.9, 1.0, 0.0),
                Vec3::new(1.0, 0.9, 0.0),
            ],
            vec![
                Vec2::new(0.0, 0.0),
                Vec2::new(1.0, 0.0),
                Vec2::new(0.0, 1.0),
                Vec2::new(1.0, 1.0),
                Vec2::new(0.9, 1.0),
                Vec2::new(1.0, 0.9),
            ],
            vec![[0, 1, 2], [3, 4, 5]],
        )
        .unwrap();
        let l = PrimitiveLayout::new(&m, 4).unwrap();
        // Texel (row 1, col 2): uv (0.625, 0.375): u + v = 1 -> on the
        // hypotenuse, covered by triangle 0.
        // Texel (row 2, col 2): uv (0.625, 0.625), outside both; nearest is
        // the hypotenuse of triangle 0 at (0.5, 0.5): barycentrics (0, .5, .5).
        let a = l.anchors()[2 * 4 + 2];
        assert!(!a.covered);
        assert_eq!(a.triangle, 0);
        assert!(
            (a.barycentric - Vec3::new(0.0, 0.5, 0.5)).length() < 1e-6,
            "{:?}",
            a.barycentric
        );
        // Texel (row 3, col 3): uv (0.875, 0.875): outside; the small
        // triangle's hypotenuse u + v = 1.9 at (0.95, 0.95) is nearer
        // (0.106) than triangle 0's (0.53).
        let a = l.anchors()[15];
        assert!(!a.covered);
        assert_eq!(a.triangle, 1);
        // Nearest point (0.95, 0.95) is the midpoint of edge uv4-uv5.
        assert!(
            (a.barycentric - Vec3::new(0.0, 0.5, 0.5)).length() < 1e-6,
            "{:?}",
            a.barycentric
        );
        // Every barycentric is clamped onto its triangle.
        for a in l.anchors() {
            assert!(a.barycentric.min_element() >= 0.0);
            assert!((a.barycentric.element_sum() - 1.0).abs() < 1e-6);
        }
        // Covered count: texels with u + v <= 1 (row + col <= 3 of a 4x4).
        let covered = l.anchors().iter().filter(|a| a.covered).count();
        assert_eq!(covered, 10);
    }

    #[test]
    fn matches_brute_force_on_a_head() {
        let m = procedural::head(24, 32);
        let k = 20;
        let l = PrimitiveLayout::new(&m, k).unwrap();
        let mut uncovered = 0;
        for p in 0..k * k {
            let uv = texel_centre(k, p).as_dvec2();
            let a = l.anchors()[p];
            let brute = m.triangles.iter().enumerate().find(|(_, t)| {
                let [x, y, z] = t.map(|i| m.uvs[i as usize].as_dvec2());
                if (y - x).perp_dot(z - x).abs() <= DEGENERATE_UV_AREA {
                    return false;
                }
                super::super::uv_grid::barycentric(uv, x, y, z)
                    .iter()
                    .all(|&w| w >= -1e-9)
            });
            match brute {
                Some((t, _)) => {
                    assert!(a.covered);
                    assert_eq!(a.triangle as usize, t, "primitive {p}");
                }
                None => {
                    // Gaps of the pole rows: the nearest triangle.
                    assert!(!a.covered);
                    let dist = |t: &[u32; 3]| {
                        let [x, y, z] = t.map(|i| m.uvs[i as usize].as_dvec2());
                        if (y - x).perp_dot(z - x).abs() <= DEGENERATE_UV_AREA {
                            return f64::INFINITY;
                        }
                        (super::super::uv_grid::closest_point(uv, x, y, z).0 - uv).length()
                    };
                    let best = m.triangles.iter().map(dist).fold(f64::INFINITY, f64::min);
                    let got = dist(&m.triangles[a.triangle as usize]);
                    assert!((got - best).abs() < 1e-12, "primitive {p}");
                    uncovered += 1;
                }
            }
            // The interpolated UV is the texel centre.
            let [u0, u1, u2] = a.vertices.map(|i| m.uvs[i as usize]);
            let uvp = a.barycentric.x * u0 + a.barycentric.y * u1 + a.barycentric.z * u2;
            if a.covered {
                assert!((uvp.as_dvec2() - uv).length() < 1e-5);
            }
        }
        assert!(uncovered > 0 && uncovered == l.n_uncovered());
    }

    #[test]
    fn large_layout_is_fast_enough() {
        // 128 x 128 over ~10k triangles; the grid makes this milliseconds.
        let m = procedural::head(72, 72);
        assert!(m.n_triangles() > 10_000);
        let t = std::time::Instant::now();
        let l = PrimitiveLayout::new(&m, 128).unwrap();
        assert_eq!(l.n_prim(), 16384);
        assert!(t.elapsed().as_secs_f64() < 5.0, "{:?}", t.elapsed());
    }

    #[test]
    fn bad_input() {
        let mut m = quad();
        assert!(
            PrimitiveLayout::new(&m, 0)
                .unwrap_err()
                .to_string()
                .contains("k = 0")
        );
        m.uvs.clear();
        assert!(
            PrimitiveLayout::new(&m, 2)
                .unwrap_err()
                .to_string()
                .contains("no UVs")
        );
        let m = quad();
        let mut uvs = m.uvs.clone();
        uvs[2] = Vec2::new(1.0, -0.5);
        let e = PrimitiveLayout::from_uvs(&uvs, &m.triangles, 2)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("outside [0, 1]") && e.contains("vertex 2"),
            "{e}"
        );
        let e = PrimitiveLayout::from_uvs(&m.uvs, &[[0, 1, 9]], 2)
            .unwrap_err()
            .to_string();
        assert!(e.contains("vertex 9"), "{e}");
        let e = PrimitiveLayout::from_uvs(&m.uvs, &[[0, 0, 1]], 2)
            .unwrap_err()
            .to_string();
        assert!(e.contains("degenerate"), "{e}");
        let l = PrimitiveLayout::new(&m, 2).unwrap();
        let mut p = m.positions.clone();
        p[1].y = f32::NAN;
        let e = l.interpolate(&p).unwrap_err().to_string();
        assert!(e.contains("vertex 1") && e.contains("not finite"), "{e}");
        assert!(l.interpolate(&p[..3]).is_err());
    }
}
