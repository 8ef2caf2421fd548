//! Mesh Laplacians as sparse matrices, with the sign convention
//! `(L v)_i = sum_j w_ij (v_j - v_i)`: off-diagonal entries are the
//! (non-negative for the uniform one) edge weights, the diagonal is minus
//! their sum, so every row sums to zero and `L` of a constant field is zero.

use super::sparse::CsrMatrix;
use crate::{Error, Result};
use glam::{DVec3, Vec3};

/// Cotangents are clamped to `[-COT_CLAMP, COT_CLAMP]`, which bounds the
/// weight of an edge opposite a needle-thin angle.
pub const COT_CLAMP: f64 = 1e3;

/// Triangles whose area is below this fraction of `|e1| |e2|` are treated as
/// degenerate and give no cotangent weights.
pub const DEGENERATE_SIN: f64 = 1e-9;

/// The uniform ("umbrella") Laplacian: `w_ij = 1 / deg(i)` for every edge
/// neighbour `j` of `i`, so `(L v)_i` is the mean of the neighbours minus
/// `v_i`. A vertex on no triangle gets an empty row.
pub fn uniform_laplacian(n_vertices: usize, triangles: &[[u32; 3]]) -> Result<CsrMatrix> {
    check_indices(n_vertices, triangles)?;
    let mut edges: Vec<(u32, u32)> = Vec::with_capacity(triangles.len() * 6);
    for t in triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            if a != b {
                edges.push((a, b));
                edges.push((b, a));
            }
        }
    }
    edges.sort_unstable();
    edges.dedup();
    let mut deg = vec![0u32; n_vertices];
    for &(a, _) in &edges {
        deg[a as usize] += 1;
    }
    let off = edges
        .iter()
        .map(|&(a, b)| (a, b, 1.0 / deg[a as usize] as f32));
    let diag = (0..n_vertices as u32)
        .filter(|&i| deg[i as usize] > 0)
        .map(|i| (i, i, -1.0));
    CsrMatrix::from_triplets(n_vertices, n_vertices, off.chain(diag))
}

/// The cotangent Laplacian of the mesh with these positions:
/// `w_ij = (cot alpha_ij + cot beta_ij) / 2` over the one or two angles
/// opposite edge `ij` (no area normalisation; cotangents are scale-free so
/// the units of `positions` do not matter). Degenerate triangles (see
/// [`DEGENERATE_SIN`]) are skipped and cotangents clamped to [`COT_CLAMP`].
/// Weights can be negative next to obtuse angles, as usual.
pub fn cotangent_laplacian(positions: &[Vec3], triangles: &[[u32; 3]]) -> Result<CsrMatrix> {
    let n = positions.len();
    check_indices(n, triangles)?;
    if let Some(i) = positions.iter().position(|p| !p.is_finite()) {
        return Err(Error::invalid(format!(
            "cotangent Laplacian: position of vertex {i} is not finite"
        )));
    }
    let mut trip: Vec<(u32, u32, f32)> = Vec::with_capacity(triangles.len() * 12);
    for t in triangles {
        let p = t.map(|i| positions[i as usize].as_dvec3());
        for k in 0..3 {
            // Angle at corner k is opposite edge (k+1, k+2).
            let (i, j) = (t[(k + 1) % 3], t[(k + 2) % 3]);
            if i == j {
                continue;
            }
            let Some(c) = cot(p[k], p[(k + 1) % 3], p[(k + 2) % 3]) else {
                continue;
            };
            let w = (0.5 * c) as f32;
            trip.extend([(i, j, w), (j, i, w), (i, i, -w), (j, j, -w)]);
        }
    }
    CsrMatrix::from_triplets(n, n, trip)
}

/// Cotangent of the angle at `o` between `a - o` and `b - o`, clamped; `None`
/// for a degenerate corner.
fn cot(o: DVec3, a: DVec3, b: DVec3) -> Option<f64> {
    let (u, v) = (a - o, b - o);
    let cross = u.cross(v).length();
    let scale = u.length() * v.length();
    if scale == 0.0 || cross <= DEGENERATE_SIN * scale {
        return None;
    }
    Some((u.dot(v) / cross).clamp(-COT_CLAMP, COT_CLAMP))
}

fn check_indices(n: usize, triangles: &[[u32; 3]]) -> Result<()> {
    for (t, tri) in triangles.iter().enumerate() {
        if let Some(&i) = tri.iter().find(|&&i| i as usize >= n) {
            return Err(Error::invalid(format!(
                "Laplacian: triangle {t} uses vertex {i}, but there are only {n} vertices"
            )));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::procedural;

    fn interior(nx: usize, ny: usize) -> impl Iterator<Item = usize> {
        (1..ny).flat_map(move |j| (1..nx).map(move |i| j * (nx + 1) + i))
    }

    #[test]
    fn rows_sum_to_zero() {
        let m = procedural::ellipsoid(Vec3::new(80.0, 115.0, 100.0), 8, 12);
        for l in [
            uniform_laplacian(m.n_vertices(), &m.triangles).unwrap(),
            cotangent_laplacian(&m.positions, &m.triangles).unwrap(),
        ] {
            for (i, s) in l.row_sums().iter().enumerate() {
                assert!(s.abs() < 1e-4, "row {i} sums to {s}");
            }
            let c = l.mul_vec3(&vec![Vec3::new(3.0, -2.0, 7.0); m.n_vertices()]);
            assert!(c.iter().all(|v| v.length() < 1e-3));
        }
    }

    #[test]
    fn uniform_on_planar_grid_interior_is_zero() {
        let (nx, ny) = (5, 4);
        let m = procedural::grid(nx, ny, 100.0, 80.0);
        let l = uniform_laplacian(m.n_vertices(), &m.triangles).unwrap();
        let lv = l.mul_vec3(&m.positions);
        for i in interior(nx, ny) {
            // Regular triangulated grid: every interior vertex has 6
            // neighbours placed symmetrically.
            assert!(lv[i].length() < 1e-4, "vertex {i}: {:?}", lv[i]);
        }
        // A corner is not balanced.
        assert!(lv[0].length() > 1.0);
        // Umbrella weights: 1/deg.
        let row: Vec<_> = l.row(interior(nx, ny).next().unwrap()).collect();
        assert_eq!(row.len(), 7);
    }

    #[test]
    fn cotangent_has_linear_precision() {
        let (nx, ny) = (6, 5);
        let mut m = procedural::grid(nx, ny, 120.0, 90.0);
        // Jitter the interior vertices inside the plane: still flat, no
        // longer regular.
        for (k, i) in interior(nx, ny).enumerate() {
            let s = (k as f32 * 1.7).sin() * 3.0;
            m.positions[i] += Vec3::new(s, -0.6 * s, 0.0);
        }
        let l = cotangent_laplacian(&m.positions, &m.triangles).unwrap();
        // Any linear field f(p) = A p + b is reproduced: L f = 0 inside.
        let f: Vec<Vec3> = m
            .positions
            .iter()
            .map(|p| Vec3::new(2.0 * p.x - p.y + 1.0, 0.5 * p.y, p.x + 3.0))
            .collect();
        let lf = l.mul_vec3(&f);
        for i in interior(nx, ny) {
            assert!(lf[i].length() < 1e-3, "vertex {i}: {:?}", lf[i]);
        }
        // The uniform one does not have it on the jittered grid.
        let u = uniform_laplacian(m.n_vertices(), &m.triangles).unwrap();
        let uf = u.mul_vec3(&f);
        assert!(interior(nx, ny).any(|i| uf[i].length() > 0.1));
    }

    #[test]
    fn cotangent_weights_of_right_triangle_pair() {
        // Unit square split along its diagonal: the diagonal's opposite
        // angles are both 90 degrees (cot 0), the sides' are 45 (cot 1).
        let p = [Vec3::ZERO, Vec3::X, Vec3::new(1.0, 1.0, 0.0), Vec3::Y];
        let l = cotangent_laplacian(&p, &[[0, 1, 2], [0, 2, 3]]).unwrap();
        assert!(l.get(0, 2).abs() < 1e-6);
        assert!((l.get(0, 1) - 0.5).abs() < 1e-6);
        assert!((l.get(0, 0) + 1.0).abs() < 1e-6);
    }

    #[test]
    fn degenerate_triangles_are_finite() {
        let p = [Vec3::ZERO, Vec3::X, Vec3::new(2.0, 0.0, 0.0), Vec3::Y];
        // Triangle 0 is collinear, triangle 1 repeats a vertex.
        let l = cotangent_laplacian(&p, &[[0, 1, 2], [0, 0, 3], [0, 1, 3]]).unwrap();
        assert!(l.values().iter().all(|v| v.is_finite()));
        assert!(l.row_sums().iter().all(|s| s.abs() < 1e-6));
        assert!(cotangent_laplacian(&p, &[[0, 1, 4]]).is_err());
        let mut q = p;
        q[1].x = f32::NAN;
        assert!(cotangent_laplacian(&q, &[[0, 1, 3]]).is_err());
        assert!(uniform_laplacian(3, &[[0, 1, 3]]).is_err());
    }
}
