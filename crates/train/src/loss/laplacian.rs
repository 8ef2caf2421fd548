//! The expression-aware Laplacian regulariser (paper section 4.4):
//!
//! `L_Lap = || L (v - v_base) ||^2`, `v_base = B (B^T B)^-1 B^T v`,
//!
//! with `L` the template's sparse Laplacian and `B` the neutral shape and
//! the blendshapes of the template, so the mesh is pulled towards the
//! smoothness of the nearest blendshape expression rather than towards a flat
//! surface. The paper "appl[ies] a predefined mask on the base mesh to assign
//! higher weights of `L_Lap` and `L_pR` on facial regions": our reading is a
//! per-vertex weight `w_i` on the squared norm of each vertex's Laplacian
//! residual,
//!
//! `L_Lap = mean_batch sum_i w_i |(L (s v - s v_base))_i|^2`,
//!
//! `w_i = rest + (face - rest) m_i` from the template's face weight `m_i` in
//! `[0, 1]` ([`super::primitive::mask_weights`]; all 1 without one), and `s`
//! [`LaplacianConfig::vertex_scale`], which measures the mesh in millimetres
//! (model units times `volradius`, 256) as the paper's template is; the sum
//! over vertices is the paper's squared norm.
//!
//! Both linear maps are tensor ops so gradients flow:
//! - `L` as padded neighbour lists ([`SparseRows`]: per row its column
//!   indices and weights, padded with weight 0 to the longest row), applied by
//!   one gather: O(n * max row length), i.e. O(nnz) for a mesh;
//! - the projection as `Q (Q^T v)` with an orthonormal basis `Q` (`3n x r`) of
//!   the span of the neutral and the blendshapes ([`ProjectionBasis`], built
//!   once in f64 by modified Gram-Schmidt twice with
//!   `travatar_core::mesh::BlendshapeProjector`'s rank rule, so it is the same
//!   projector; that type keeps its basis private).
//!
//! The loss is taken on the mesh in the template's frame (before the head
//! pose: [`unpose`]); the model's template must be the mesh's positions
//! scaled (`travatar_core::primitives::to_model_units`), not shifted, for the
//! span of the basis to hold it.

use burn::prelude::*;
use glam::Vec3;
use travatar_core::mesh::{BlendshapeProjector, CsrMatrix, Mesh};
use travatar_core::{Error, Result};

use super::primitive::mask_weights;

/// A sparse `n x n` matrix as padded rows for gather-based products.
#[derive(Debug, Clone)]
pub struct SparseRows {
    /// Column index of each slot, `[n * k]` (row-major: row `i` owns slots
    /// `i k .. (i + 1) k`); padding slots point at column 0.
    pub index: Tensor<1, Int>,
    /// Weight of each slot `[n, k]`; 0 in padding.
    pub weight: Tensor<2>,
    /// Rows.
    pub n: usize,
    /// Slots per row (the longest row).
    pub k: usize,
}

impl SparseRows {
    /// The rows of a square CSR matrix.
    pub fn from_csr(m: &CsrMatrix, device: &Device) -> Self {
        assert_eq!(m.n_rows(), m.n_cols(), "SparseRows: the matrix must be square");
        let n = m.n_rows();
        let k = (0..n).map(|i| m.row(i).count()).max().unwrap_or(0).max(1);
        let mut index = vec![0i64; n * k];
        let mut weight = vec![0f32; n * k];
        for i in 0..n {
            for (s, (j, v)) in m.row(i).enumerate() {
                index[i * k + s] = j as i64;
                weight[i * k + s] = v;
            }
        }
        SparseRows {
            index: Tensor::from_data(TensorData::new(index, [n * k]), device),
            weight: Tensor::from_data(TensorData::new(weight, [n, k]), device),
            n,
            k,
        }
    }

    /// `M v` per item and coordinate: `[B, n, C] -> [B, n, C]`.
    pub fn apply(&self, v: Tensor<3>) -> Tensor<3> {
        let [b, n, c] = v.dims();
        assert_eq!(n, self.n, "SparseRows::apply: {n} rows given, {} expected", self.n);
        let g = v.select(1, self.index.clone()).reshape([b, n, self.k, c]);
        let w = self.weight.clone().reshape([1, n, self.k, 1]);
        (g * w).sum_dim(2).reshape([b, n, c])
    }
}

/// An orthonormal basis `Q [3n, r]` (flattened `x0 y0 z0 x1 ...`) of the
/// span of a neutral shape and blendshape deltas.
#[derive(Debug, Clone)]
pub struct ProjectionBasis {
    /// The basis, one column per kept shape.
    pub q: Tensor<2>,
    /// Vertices.
    pub n: usize,
    /// Indices (into the deltas) of blendshapes left out as dependent.
    pub dropped: Vec<usize>,
}

impl ProjectionBasis {
    /// The basis of `mesh`'s neutral positions and morph targets with
    /// [`BlendshapeProjector::DEFAULT_TOLERANCE`].
    pub fn from_mesh(mesh: &Mesh, device: &Device) -> Result<Self> {
        let deltas: Vec<&[Vec3]> = mesh
            .morph_targets
            .iter()
            .map(|m| m.deltas.as_slice())
            .collect();
        Self::from_shapes(
            &mesh.positions,
            &deltas,
            BlendshapeProjector::DEFAULT_TOLERANCE,
            device,
        )
    }

    /// The basis of `neutral` and `deltas`: modified Gram-Schmidt, each column
    /// orthogonalised twice, in f64; a column whose remainder is at most
    /// `tolerance` times its norm is dropped (as `BlendshapeProjector` does).
    pub fn from_shapes(
        neutral: &[Vec3],
        deltas: &[&[Vec3]],
        tolerance: f64,
        device: &Device,
    ) -> Result<Self> {
        let n = neutral.len();
        let flat = |v: &[Vec3]| -> Vec<f64> {
            v.iter()
                .flat_map(|p| [p.x as f64, p.y as f64, p.z as f64])
                .collect()
        };
        let mut cols = vec![flat(neutral)];
        for (k, d) in deltas.iter().enumerate() {
            if d.len() != n {
                return Err(Error::invalid(format!(
                    "projection basis: blendshape {k} has {} deltas for {n} vertices",
                    d.len()
                )));
            }
            cols.push(flat(d));
        }
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
        let mut q: Vec<Vec<f64>> = Vec::new();
        let mut dropped = Vec::new();
        for (j, mut w) in cols.into_iter().enumerate() {
            if w.iter().any(|x| !x.is_finite()) {
                return Err(Error::invalid(format!(
                    "projection basis: shape {j} (0 = neutral) is not finite"
                )));
            }
            let norm0 = dot(&w, &w).sqrt();
            for _ in 0..2 {
                for qi in &q {
                    let c = dot(qi, &w);
                    w.iter_mut().zip(qi).for_each(|(x, y)| *x -= c * y);
                }
            }
            let rest = dot(&w, &w).sqrt();
            if norm0 == 0.0 || rest <= tolerance * norm0 {
                if j == 0 {
                    return Err(Error::invalid("projection basis: the neutral shape is all zeros"));
                }
                dropped.push(j - 1);
                continue;
            }
            w.iter_mut().for_each(|x| *x /= rest);
            q.push(w);
        }
        let r = q.len();
        let mut data = vec![0f32; 3 * n * r];
        for (c, col) in q.iter().enumerate() {
            for (i, v) in col.iter().enumerate() {
                data[i * r + c] = *v as f32;
            }
        }
        Ok(ProjectionBasis {
            q: Tensor::from_data(TensorData::new(data, [3 * n, r]), device),
            n,
            dropped,
        })
    }

    /// Dimension of the span.
    pub fn rank(&self) -> usize {
        self.q.dims()[1]
    }

    /// `v_base = Q (Q^T v)` per item: `[B, n, 3] -> [B, n, 3]`.
    pub fn project(&self, v: Tensor<3>) -> Tensor<3> {
        let [b, n, c] = v.dims();
        assert_eq!(
            (n, c),
            (self.n, 3),
            "projection: vertices must be [B, {}, 3]",
            self.n
        );
        let flat = v.reshape([b, 3 * n]);
        let coords = flat.matmul(self.q.clone());
        coords
            .matmul(self.q.clone().transpose())
            .reshape([b, n, 3])
    }
}

/// The template-frame vertices of posed ones: `v = R local + t` inverted,
/// `local = R^T (v - t)` (row vectors `(v - t) R`); `vertices [B, n, 3]`,
/// `rotation [B, 3, 3]`, `translation [B, 3]`.
pub fn unpose(vertices: Tensor<3>, rotation: Tensor<3>, translation: Tensor<2>) -> Tensor<3> {
    (vertices - translation.unsqueeze_dim::<3>(1)).matmul(rotation)
}

/// Configuration of [`LaplacianLoss`].
#[derive(Config, Debug)]
pub struct LaplacianConfig {
    /// Cotangent Laplacian of the template (true) or the uniform one.
    #[config(default = false)]
    pub cotangent: bool,
    /// Factor from the vertices' units to the loss's: 256 (MVP's
    /// `volradius`) measures model units in millimetres.
    #[config(default = 256.0)]
    pub vertex_scale: f64,
    /// Weight of face vertices (face weight 1).
    #[config(default = 1.0)]
    pub face_weight: f64,
    /// Weight of the other vertices (face weight 0).
    #[config(default = 0.1)]
    pub rest_weight: f64,
}

/// The expression-aware Laplacian loss; see the module docs.
#[derive(Debug, Clone)]
pub struct LaplacianLoss {
    /// The Laplacian.
    pub laplacian: SparseRows,
    /// The blendshape span.
    pub basis: ProjectionBasis,
    /// Per-vertex weight `[1, n, 1]`.
    pub vertex_weight: Tensor<3>,
    /// Units factor `s`.
    pub vertex_scale: f64,
}

impl LaplacianLoss {
    /// The loss of a template: its Laplacian (uniform or cotangent at the
    /// neutral), its blendshape basis and its face weight.
    pub fn from_mesh(mesh: &Mesh, config: &LaplacianConfig, device: &Device) -> Result<Self> {
        let n = mesh.n_vertices();
        let l = if config.cotangent {
            travatar_core::mesh::cotangent_laplacian(&mesh.positions, &mesh.triangles)?
        } else {
            travatar_core::mesh::uniform_laplacian(n, &mesh.triangles)?
        };
        let w = match &mesh.face_weight {
            Some(m) => mask_weights(m, config.face_weight as f32, config.rest_weight as f32),
            None => vec![1.0; n],
        };
        Self::new(&l, ProjectionBasis::from_mesh(mesh, device)?, &w, config, device)
    }

    /// The loss from its parts: `laplacian` `n x n`, `basis` of `n` vertices,
    /// `vertex_weight` (`n` values).
    pub fn new(
        laplacian: &CsrMatrix,
        basis: ProjectionBasis,
        vertex_weight: &[f32],
        config: &LaplacianConfig,
        device: &Device,
    ) -> Result<Self> {
        let n = basis.n;
        if laplacian.n_rows() != n || laplacian.n_cols() != n || vertex_weight.len() != n {
            return Err(Error::invalid(format!(
                "Laplacian loss: the Laplacian is {}x{}, the weights {}, the basis {n} vertices",
                laplacian.n_rows(),
                laplacian.n_cols(),
                vertex_weight.len()
            )));
        }
        Ok(LaplacianLoss {
            laplacian: SparseRows::from_csr(laplacian, device),
            basis,
            vertex_weight: Tensor::from_data(
                TensorData::new(vertex_weight.to_vec(), [1, n, 1]),
                device,
            ),
            vertex_scale: config.vertex_scale,
        })
    }

    /// The per-vertex residual `L (s v - s v_base)` of template-frame
    /// vertices `[B, n, 3]`.
    pub fn residual(&self, local: Tensor<3>) -> Tensor<3> {
        let v = local.mul_scalar(self.vertex_scale);
        let d = v.clone() - self.basis.project(v);
        self.laplacian.apply(d)
    }

    /// `L_Lap` of template-frame vertices `[B, n, 3]` (see [`unpose`]), a
    /// scalar `[1]`.
    pub fn forward(&self, local: Tensor<3>) -> Tensor<1> {
        let [b, _, _] = local.dims();
        let r = self.residual(local);
        (r.powi_scalar(2) * self.vertex_weight.clone())
            .sum()
            .div_scalar(b as f64)
    }
}
