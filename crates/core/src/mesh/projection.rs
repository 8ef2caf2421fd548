//! The paper's blendshape projection `v_base = B (B^T B)^-1 B^T v`: the
//! least-squares nearest shape in the span of the neutral mesh and the
//! blendshapes, the target of the Laplacian regulariser.
//!
//! `B`'s columns are the flattened (`3n` rows: x0 y0 z0 x1 ...) neutral shape
//! and the shapes `neutral + delta_i`. Their span is the span of the neutral
//! and the deltas, which is what is orthonormalised here (better conditioned,
//! same projector). The projector is built once per template by a thin QR
//! (modified Gram-Schmidt, each column orthogonalised twice, in f64), so
//! `v_base = Q (Q^T v)` costs `2 * 3n * rank` multiply-adds and no inverse is
//! ever formed.
//!
//! Rank deficiency is **reported, not regularised**: a column whose component
//! orthogonal to the columns before it is below `tolerance` times its own norm
//! is dropped (its shape is, to that tolerance, a combination of the earlier
//! ones) and listed in [`BlendshapeProjector::dropped`]. The projector is then
//! onto the span of the kept columns. The neutral must be non-zero.
//!
//! Inputs are positions in the template's frame (before the head pose), in
//! the same units as the template (millimetres).

use super::Mesh;
use crate::{Error, Result};
use glam::Vec3;

/// A blendshape left out of the basis because it is (nearly) a linear
/// combination of the neutral and the blendshapes before it.
#[derive(Clone, Debug, PartialEq)]
pub struct DroppedShape {
    /// Index of the morph target in the mesh.
    pub index: usize,
    /// Its name.
    pub name: String,
    /// Norm of its part orthogonal to the earlier columns, relative to its
    /// own norm (0 for an exact combination or a zero delta).
    pub relative_residual: f64,
}

/// Orthogonal projector onto the span of the neutral shape and the
/// blendshapes of a template (see the module docs).
#[derive(Clone, Debug)]
pub struct BlendshapeProjector {
    n_vertices: usize,
    /// Orthonormal columns, each `3n` long.
    q: Vec<Vec<f64>>,
    /// Upper-triangular `R` of the kept columns: `A_kept = Q R`.
    r: Vec<Vec<f64>>,
    /// Column (0 = neutral, i + 1 = morph target i) of each kept basis vector.
    kept: Vec<usize>,
    n_targets: usize,
    dropped: Vec<DroppedShape>,
}

impl BlendshapeProjector {
    /// Default relative tolerance of the rank check.
    pub const DEFAULT_TOLERANCE: f64 = 1e-6;

    /// The projector of `mesh`'s neutral positions and morph targets, with
    /// [`Self::DEFAULT_TOLERANCE`].
    pub fn new(mesh: &Mesh) -> Result<Self> {
        Self::with_tolerance(mesh, Self::DEFAULT_TOLERANCE)
    }

    /// As [`Self::new`] with a relative rank tolerance (`0 < tolerance < 1`).
    pub fn with_tolerance(mesh: &Mesh, tolerance: f64) -> Result<Self> {
        let deltas: Vec<(&str, &[Vec3])> = mesh
            .morph_targets
            .iter()
            .map(|m| (m.name.as_str(), m.deltas.as_slice()))
            .collect();
        Self::from_shapes(&mesh.positions, &deltas, tolerance)
    }

    /// The projector onto the span of `neutral` and the named `deltas`.
    pub fn from_shapes(
        neutral: &[Vec3],
        deltas: &[(&str, &[Vec3])],
        tolerance: f64,
    ) -> Result<Self> {
        let n = neutral.len();
        if !(tolerance > 0.0 && tolerance < 1.0) {
            return Err(Error::invalid(format!(
                "blendshape projection: tolerance {tolerance} is not in (0, 1)"
            )));
        }
        for (k, (name, d)) in deltas.iter().enumerate() {
            if d.len() != n {
                return Err(Error::invalid(format!(
                    "blendshape projection: morph target {k} ({name:?}) has {} deltas for {n} vertices",
                    d.len()
                )));
            }
        }
        let flat = |v: &[Vec3]| -> Vec<f64> {
            v.iter()
                .flat_map(|p| [p.x as f64, p.y as f64, p.z as f64])
                .collect()
        };
        let mut columns = Vec::with_capacity(deltas.len() + 1);
        columns.push(flat(neutral));
        columns.extend(deltas.iter().map(|(_, d)| flat(d)));
        if let Some(j) = columns
            .iter()
            .position(|c| c.iter().any(|x| !x.is_finite()))
        {
            return Err(Error::invalid(if j == 0 {
                "blendshape projection: the neutral shape is not finite".to_string()
            } else {
                format!(
                    "blendshape projection: morph target {} ({:?}) is not finite",
                    j - 1,
                    deltas[j - 1].0
                )
            }));
        }

        let mut q: Vec<Vec<f64>> = Vec::new();
        let mut r: Vec<Vec<f64>> = Vec::new();
        let mut kept = Vec::new();
        let mut dropped = Vec::new();
        for (j, mut w) in columns.into_iter().enumerate() {
            let norm0 = norm(&w);
            let mut coef = vec![0.0; q.len()];
            // "Twice is enough": a second pass removes what rounding left.
            for _ in 0..2 {
                for (i, qi) in q.iter().enumerate() {
                    let c = dot(qi, &w);
                    axpy(-c, qi, &mut w);
                    coef[i] += c;
                }
            }
            let rest = norm(&w);
            if norm0 == 0.0 || rest <= tolerance * norm0 {
                if j == 0 {
                    return Err(Error::invalid(
                        "blendshape projection: the neutral shape is all zeros",
                    ));
                }
                dropped.push(DroppedShape {
                    index: j - 1,
                    name: deltas[j - 1].0.to_string(),
                    relative_residual: if norm0 == 0.0 { 0.0 } else { rest / norm0 },
                });
                continue;
            }
            w.iter_mut().for_each(|x| *x /= rest);
            coef.push(rest);
            // Row i of R gets entry (i, kept.len()).
            for (i, c) in coef.iter().enumerate() {
                if i == r.len() {
                    r.push(Vec::new());
                }
                r[i].resize(kept.len() + 1, 0.0);
                r[i][kept.len()] = *c;
            }
            q.push(w);
            kept.push(j);
        }
        Ok(BlendshapeProjector {
            n_vertices: n,
            q,
            r,
            kept,
            n_targets: deltas.len(),
            dropped,
        })
    }

    /// Number of vertices the projector expects.
    pub fn n_vertices(&self) -> usize {
        self.n_vertices
    }

    /// Dimension of the span (1 + the number of kept blendshapes).
    pub fn rank(&self) -> usize {
        self.q.len()
    }

    /// Blendshapes left out as linearly dependent (empty when full rank).
    pub fn dropped(&self) -> &[DroppedShape] {
        &self.dropped
    }

    fn check_len(&self, v: &[Vec3]) -> Result<()> {
        if v.len() != self.n_vertices {
            return Err(Error::invalid(format!(
                "blendshape projection: {} vertices, the template has {}",
                v.len(),
                self.n_vertices
            )));
        }
        Ok(())
    }

    /// `Q^T v`.
    fn coords(&self, v: &[Vec3]) -> Vec<f64> {
        self.q
            .iter()
            .map(|qi| {
                qi.chunks_exact(3)
                    .zip(v)
                    .map(|(q, p)| q[0] * p.x as f64 + q[1] * p.y as f64 + q[2] * p.z as f64)
                    .sum()
            })
            .collect()
    }

    /// `v_base = B (B^T B)^-1 B^T v`, the nearest shape (least squares over
    /// all coordinates) in the span.
    pub fn project(&self, v: &[Vec3]) -> Result<Vec<Vec3>> {
        self.check_len(v)?;
        let c = self.coords(v);
        let mut out = vec![0.0f64; 3 * self.n_vertices];
        for (qi, ci) in self.q.iter().zip(&c) {
            axpy(*ci, qi, &mut out);
        }
        Ok(out
            .chunks_exact(3)
            .map(|p| Vec3::new(p[0] as f32, p[1] as f32, p[2] as f32))
            .collect())
    }

    /// The least-squares weights of `v = a * neutral + sum_i w_i delta_i`:
    /// returns `(a, w)` with one `w_i` per morph target (0 for dropped ones).
    /// For a shape `neutral + sum_i w_i delta_i`, `a = 1`.
    pub fn fit_weights(&self, v: &[Vec3]) -> Result<(f32, Vec<f32>)> {
        self.check_len(v)?;
        let c = self.coords(v);
        // Back-substitute R x = c.
        let k = self.q.len();
        let mut x = vec![0.0f64; k];
        for i in (0..k).rev() {
            let s: f64 = ((i + 1)..k).map(|j| self.r[i][j] * x[j]).sum();
            x[i] = (c[i] - s) / self.r[i][i];
        }
        let mut w = vec![0.0f32; self.n_targets];
        let mut a = 0.0;
        for (col, xi) in self.kept.iter().zip(x) {
            if *col == 0 {
                a = xi as f32;
            } else {
                w[col - 1] = xi as f32;
            }
        }
        Ok((a, w))
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn norm(a: &[f64]) -> f64 {
    dot(a, a).sqrt()
}

fn axpy(alpha: f64, x: &[f64], y: &mut [f64]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += alpha * xi;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::procedural;

    /// A head with three smooth, independent blendshapes.
    fn template() -> Mesh {
        let mut m = procedural::head(10, 14);
        let jaw: Vec<Vec3> = m
            .positions
            .iter()
            .map(|p| Vec3::new(0.0, -0.2 * (-p.y).max(0.0), 0.05 * p.z))
            .collect();
        let smile: Vec<Vec3> = m
            .positions
            .iter()
            .map(|p| Vec3::new(0.1 * p.x, 0.02 * p.x * p.x / 80.0, 0.0))
            .collect();
        let blink: Vec<Vec3> = m
            .positions
            .iter()
            .map(|p| Vec3::new(0.0, (p.y * 0.05).sin() * 3.0, (p.x * 0.07).cos()))
            .collect();
        m.add_morph_target("jawOpen", jaw).unwrap();
        m.add_morph_target("mouthSmile", smile).unwrap();
        m.add_morph_target("eyeBlink", blink).unwrap();
        m
    }

    fn max_dist(a: &[Vec3], b: &[Vec3]) -> f32 {
        a.iter()
            .zip(b)
            .map(|(x, y)| x.distance(*y))
            .fold(0.0, f32::max)
    }

    #[test]
    fn shapes_in_the_span_project_to_themselves() {
        let m = template();
        let p = BlendshapeProjector::new(&m).unwrap();
        assert_eq!(p.rank(), 4);
        assert!(p.dropped().is_empty());
        let w = [0.7, -0.3, 1.2];
        let v = m.blend(&w).unwrap();
        let vb = p.project(&v).unwrap();
        assert!(max_dist(&v, &vb) < 1e-3, "{}", max_dist(&v, &vb));
        let (a, fit) = p.fit_weights(&v).unwrap();
        assert!((a - 1.0).abs() < 1e-5, "{a}");
        for (x, y) in fit.iter().zip(w) {
            assert!((x - y).abs() < 1e-4, "{fit:?}");
        }
        // A scaled neutral too (the neutral is a column).
        let s: Vec<Vec3> = m.positions.iter().map(|p| 1.1 * *p).collect();
        assert!(max_dist(&s, &p.project(&s).unwrap()) < 1e-3);
    }

    #[test]
    fn residual_is_orthogonal_to_the_span() {
        let m = template();
        let p = BlendshapeProjector::new(&m).unwrap();
        let v: Vec<Vec3> = m
            .positions
            .iter()
            .enumerate()
            .map(|(i, x)| *x + Vec3::new((i as f32).sin(), (i as f32 * 0.3).cos(), 0.5))
            .collect();
        let vb = p.project(&v).unwrap();
        let res: Vec<Vec3> = v.iter().zip(&vb).map(|(a, b)| *a - *b).collect();
        let res_norm: f64 = res
            .iter()
            .map(|r| r.length_squared() as f64)
            .sum::<f64>()
            .sqrt();
        assert!(res_norm > 1.0);
        let mut cols: Vec<&[Vec3]> = vec![&m.positions];
        cols.extend(m.morph_targets.iter().map(|t| t.deltas.as_slice()));
        for c in cols {
            let d: f64 = c.iter().zip(&res).map(|(a, b)| a.dot(*b) as f64).sum();
            let cn: f64 = c
                .iter()
                .map(|a| a.length_squared() as f64)
                .sum::<f64>()
                .sqrt();
            assert!(
                d.abs() / (cn * res_norm) < 1e-5,
                "cosine {}",
                d / (cn * res_norm)
            );
        }
        // Idempotent.
        assert!(max_dist(&vb, &p.project(&vb).unwrap()) < 1e-3);
    }

    #[test]
    fn dependent_blendshapes_are_dropped_and_reported() {
        let mut m = template();
        let a = m.morph_targets[0].deltas.clone();
        let b = m.morph_targets[1].deltas.clone();
        // Exactly dependent, nearly collinear (1e-9 off) and a zero delta.
        let comb: Vec<Vec3> = a.iter().zip(&b).map(|(x, y)| 2.0 * *x - *y).collect();
        let near: Vec<Vec3> = a
            .iter()
            .enumerate()
            .map(|(i, x)| *x * 1.5 + Vec3::splat(if i == 3 { 1e-9 } else { 0.0 }))
            .collect();
        m.add_morph_target("combo", comb).unwrap();
        m.add_morph_target("nearJaw", near).unwrap();
        m.add_morph_target("nothing", vec![Vec3::ZERO; m.n_vertices()])
            .unwrap();
        let p = BlendshapeProjector::new(&m).unwrap();
        assert_eq!(p.rank(), 4);
        let names: Vec<_> = p.dropped().iter().map(|d| d.name.as_str()).collect();
        assert_eq!(names, ["combo", "nearJaw", "nothing"]);
        assert_eq!(p.dropped()[0].index, 3);
        // The span is unchanged: in-span shapes still project to themselves.
        let v = m.blend(&[0.2, 0.4, -0.5, 0.3, 0.1, 5.0]).unwrap();
        assert!(max_dist(&v, &p.project(&v).unwrap()) < 1e-3);
    }

    #[test]
    fn bad_input() {
        let m = template();
        let p = BlendshapeProjector::new(&m).unwrap();
        assert!(p.project(&m.positions[1..]).is_err());
        let z = vec![Vec3::ZERO; 4];
        let e = BlendshapeProjector::from_shapes(&z, &[], 1e-6).unwrap_err();
        assert!(e.to_string().contains("all zeros"), "{e}");
        let short = vec![Vec3::ONE; 3];
        let e = BlendshapeProjector::from_shapes(&m.positions[..4], &[("x", &short)], 1e-6)
            .unwrap_err();
        assert!(e.to_string().contains("\"x\""), "{e}");
        assert!(BlendshapeProjector::with_tolerance(&m, 0.0).is_err());
    }
}
