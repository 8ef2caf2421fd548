//! Primitive composition in burn tensor ops, so that gradients reach the mesh
//! decoder, the head pose and the transform decoder. It is
//! `travatar_core::primitives` (`PrimitiveLayout::mesh_frames` + `compose`),
//! the oracle of its tests, written with tensors:
//!
//! - base position: the barycentric combination of the anchor triangle's
//!   vertices (indices and weights fixed per topology, uploaded once as
//!   [`LayoutTensors`]);
//! - tangent frame: `t = (v01 dv2 - v02 dv1) / det` from the UV edges,
//!   `n = normalize(v01 x v02)`, `t` Gram-Schmidt against `n` and normalised,
//!   `b = n x t`, `R_mesh = [t b n]` (columns; a proper rotation);
//! - composition with MVP's constants: `position = base + 0.01 dpos`
//!   ([`DposFrame::Model`], or `R_mesh 0.01 dpos` for `Tangent`),
//!   `rotation = R_mesh rodrigues(0.01 drot)`,
//!   `scale = base_scale(N) exp(0.01 dscale)`.
//!
//! The core's fallbacks for degenerate geometry (a zero-area triangle, a
//! tangent parallel to the normal) are not reproduced: here the lengths are
//! floored at `1e-24` so the result stays finite, but the frame of such a
//! triangle is arbitrary. The layout never anchors on a triangle with a
//! degenerate UV image, and a trained mesh has no zero-area triangles.
//!
//! # The head pose
//!
//! The model's vertices are posed, `v = R_head (v_template + dv) + t_head`
//! (normalised units). MVP composes the primitives in the head's own frame
//! (its `dpos` are head axes) and the plugin composes them from the
//! unposed mesh too, so [`compose_posed`] takes the vertices back to the head
//! frame (`(v - t) R`, row vectors), composes there, and folds the pose into
//! the primitives ([`fold_pose`]: `position' = R position + t`,
//! `rotation' = R rotation`). The marcher then runs with the identity pose
//! (model space = world / volradius), and the gradients with respect to
//! `R_head` and `t_head` flow through these tensor ops (the core's marcher
//! gives none for its `HeadPose`).

use burn::prelude::*;
use travatar_core::primitives::compose::{
    POSITION_DELTA_SCALE, ROTATION_DELTA_SCALE, SCALE_DELTA_SCALE,
};
use travatar_core::primitives::{DposFrame, PrimitiveLayout, base_scale};

/// Squared lengths are floored here before normalising (the core's `TINY`).
const TINY: f64 = 1e-24;
/// Below this squared angle Rodrigues' coefficients use their Taylor series
/// (the core's threshold).
const RODRIGUES_SMALL: f64 = 1e-6;

/// A [`PrimitiveLayout`] as constant tensors (uploaded once per topology).
#[derive(Clone, Debug)]
pub struct LayoutTensors {
    /// Vertex index `k` of each primitive's anchor triangle, `[N]` each.
    pub vertices: [Tensor<1, Int>; 3],
    /// Barycentric weight `k` of each primitive, `[1, N, 1]` each.
    pub barycentric: [Tensor<3>; 3],
    /// `dv2 / det` and `-dv1 / det` of the UV edges, `[1, N, 1]` each: the
    /// tangent is `coef[0] v01 + coef[1] v02`.
    pub tangent_coef: [Tensor<3>; 2],
    /// Number of primitives.
    pub n_prim: usize,
    /// Vertices of the topology.
    pub n_vertices: usize,
}

impl LayoutTensors {
    /// Uploads `layout` to `device`.
    pub fn new(layout: &PrimitiveLayout, device: &Device) -> Self {
        let a = layout.anchors();
        let n = a.len();
        let idx = |k: usize| {
            let v: Vec<i64> = a.iter().map(|a| a.vertices[k] as i64).collect();
            Tensor::<1, Int>::from_data(TensorData::new(v, [n]), device)
        };
        let col = |v: Vec<f32>| Tensor::<3>::from_data(TensorData::new(v, [1, n, 1]), device);
        let bary = |k: usize| col(a.iter().map(|a| a.barycentric[k]).collect());
        // The core's t = (v01 * uv02.y - v02 * uv01.y) / det, with its
        // fallback t = v01 where det is zero or not finite.
        let coef: Vec<[f32; 2]> = a
            .iter()
            .map(|a| {
                let [e1, e2] = a.uv_edges;
                let det = e1.x * e2.y - e1.y * e2.x;
                if det != 0.0 && det.is_finite() {
                    [e2.y / det, -e1.y / det]
                } else {
                    [1.0, 0.0]
                }
            })
            .collect();
        LayoutTensors {
            vertices: [idx(0), idx(1), idx(2)],
            barycentric: [bary(0), bary(1), bary(2)],
            tangent_coef: [
                col(coef.iter().map(|c| c[0]).collect()),
                col(coef.iter().map(|c| c[1]).collect()),
            ],
            n_prim: n,
            n_vertices: layout.n_vertices(),
        }
    }
}

/// Posed primitives of a batch.
#[derive(Clone, Debug)]
pub struct Primitives {
    /// Centres `[B, N, 3]`, model units.
    pub position: Tensor<3>,
    /// Rotations `[B, N, 3, 3]`, `[.., i, j]` = row `i`, column `j`
    /// (columns = local axes).
    pub rotation: Tensor<4>,
    /// Inverse half-extents `[B, N, 3]`.
    pub scale: Tensor<3>,
}

impl Primitives {
    /// Batch item `b`: `([N, 3], [N, 3, 3], [N, 3])`.
    pub fn item(&self, b: usize) -> (Tensor<2>, Tensor<3>, Tensor<2>) {
        let [_, n, _] = self.position.dims();
        (
            self.position.clone().narrow(0, b, 1).reshape([n, 3]),
            self.rotation.clone().narrow(0, b, 1).reshape([n, 3, 3]),
            self.scale.clone().narrow(0, b, 1).reshape([n, 3]),
        )
    }
}

/// The mesh frames: base position `[B, N, 3]` and `R_mesh = [t b n]`
/// `[B, N, 3, 3]` of every primitive on `vertices [B, n_mesh, 3]`.
pub fn mesh_frames(layout: &LayoutTensors, vertices: Tensor<3>) -> (Tensor<3>, Tensor<4>) {
    let [b, nv, c] = vertices.dims();
    assert!(
        nv == layout.n_vertices && c == 3,
        "mesh frames: vertices are {:?}, the layout's mesh has {} vertices",
        [b, nv, c],
        layout.n_vertices
    );
    let [p0, p1, p2] = layout
        .vertices
        .clone()
        .map(|i| vertices.clone().select(1, i));
    let [w0, w1, w2] = layout.barycentric.clone();
    let position = p0.clone() * w0 + p1.clone() * w1 + p2.clone() * w2;
    let (v01, v02) = (p1 - p0.clone(), p2 - p0);
    let [c1, c2] = layout.tangent_coef.clone();
    let t = v01.clone() * c1 + v02.clone() * c2;
    let n = normalize(cross(v01, v02));
    let t = normalize(t.clone() - n.clone() * dot(n.clone(), t));
    let bt = cross(n.clone(), t.clone());
    (position, columns(t, bt, n))
}

/// Composes the frames with the transform decoder's raw deltas
/// `[B, 9, N]` (channels dpos, drot, dscale; primitive fastest, as
/// `travatar_core::primitives::compose_channels` reads them).
pub fn compose(
    position: Tensor<3>,
    frame: Tensor<4>,
    deltas: Tensor<3>,
    dpos_frame: DposFrame,
) -> Primitives {
    let [b, n, _] = position.dims();
    assert_eq!(
        deltas.dims(),
        [b, 9, n],
        "compose: deltas are not [B, 9, N]"
    );
    let ch = |c: usize| deltas.clone().narrow(1, c, 3).swap_dims(1, 2); // [B, N, 3]
    let dpos = ch(0).mul_scalar(POSITION_DELTA_SCALE);
    let position = match dpos_frame {
        DposFrame::Model => position + dpos,
        DposFrame::Tangent => position + apply(frame.clone(), dpos),
    };
    let rotation = frame.matmul(rodrigues(ch(3).mul_scalar(ROTATION_DELTA_SCALE)));
    let scale = ch(6)
        .mul_scalar(SCALE_DELTA_SCALE)
        .exp()
        .mul_scalar(base_scale(n));
    Primitives {
        position,
        rotation,
        scale,
    }
}

/// Posed vertices `[B, n_mesh, 3]` back to the head frame:
/// `(v - t) R` (row vectors; `rotation [B, 3, 3]`, `translation [B, 3]`).
pub fn unpose_vertices(
    vertices: Tensor<3>,
    rotation: Tensor<3>,
    translation: Tensor<2>,
) -> Tensor<3> {
    (vertices - translation.unsqueeze_dim::<3>(1)).matmul(rotation)
}

/// The head pose folded into primitives composed in the head frame:
/// `position' = R position + t`, `rotation' = R rotation`, scale unchanged.
pub fn fold_pose(prims: Primitives, rotation: Tensor<3>, translation: Tensor<2>) -> Primitives {
    let [b, n, _] = prims.position.dims();
    let position =
        prims.position.matmul(rotation.clone().swap_dims(1, 2)) + translation.unsqueeze_dim::<3>(1);
    let r = rotation.unsqueeze_dim::<4>(1).expand([b, n, 3, 3]);
    Primitives {
        position,
        rotation: r.matmul(prims.rotation),
        scale: prims.scale,
    }
}

/// The whole chain for the model's posed vertices (see the module docs):
/// unpose, mesh frames, composition with `deltas [B, 9, N]` in the head
/// frame, pose folded in.
pub fn compose_posed(
    layout: &LayoutTensors,
    vertices: Tensor<3>,
    head_rotation: Tensor<3>,
    head_translation: Tensor<2>,
    deltas: Tensor<3>,
    dpos_frame: DposFrame,
) -> Primitives {
    let local = unpose_vertices(vertices, head_rotation.clone(), head_translation.clone());
    let (position, frame) = mesh_frames(layout, local);
    let prims = compose(position, frame, deltas, dpos_frame);
    fold_pose(prims, head_rotation, head_translation)
}

/// Rotation matrices `[B, N, 3, 3]` of axis-angle vectors `r [B, N, 3]`:
/// `R = I + (sin a / a) K + ((1 - cos a) / a^2) K^2`, `K = [r]x`, with the
/// core's Taylor series below `a^2 = 1e-6`. The exact branch is evaluated
/// at `max(a^2, 1e-6)`, so neither branch ever divides by zero and the
/// gradient is finite at `r = 0`.
pub fn rodrigues(r: Tensor<3>) -> Tensor<4> {
    let [b, n, _] = r.dims();
    let comp = |k: usize| r.clone().narrow(2, k, 1); // [B, N, 1]
    let (x, y, z) = (comp(0), comp(1), comp(2));
    let (xx, yy, zz) = (
        x.clone() * x.clone(),
        y.clone() * y.clone(),
        z.clone() * z.clone(),
    );
    let a2 = xx.clone() + yy.clone() + zz.clone();
    let small = a2.clone().lower_elem(RODRIGUES_SMALL);
    let a2s = a2.clone().clamp_min(RODRIGUES_SMALL);
    let a = a2s.clone().sqrt();
    let s_exact = a.clone().sin() / a.clone();
    let c_exact = (a.cos().neg().add_scalar(1.0)) / a2s;
    let a4 = a2.clone() * a2.clone();
    let s_taylor = a2.clone().div_scalar(-6.0).add_scalar(1.0) + a4.clone().div_scalar(120.0);
    let c_taylor = a2.div_scalar(-24.0).add_scalar(0.5) + a4.div_scalar(720.0);
    let s = s_exact.mask_where(small.clone(), s_taylor);
    let c = c_exact.mask_where(small, c_taylor);
    let (sx, sy, sz) = (s.clone() * x.clone(), s.clone() * y.clone(), s * z.clone());
    let (cxy, cxz, cyz) = (
        c.clone() * x.clone() * y.clone(),
        c.clone() * x * z.clone(),
        c.clone() * y * z,
    );
    let one = |sq: Tensor<3>| (c.clone() * sq).neg().add_scalar(1.0);
    Tensor::cat(
        vec![
            one(yy.clone() + zz.clone()),
            cxy.clone() - sz.clone(),
            cxz.clone() + sy.clone(),
            cxy + sz,
            one(xx.clone() + zz),
            cyz.clone() - sx.clone(),
            cxz - sy,
            cyz + sx,
            one(xx + yy),
        ],
        2,
    )
    .reshape([b, n, 3, 3])
}

/// `a x b` over the last axis of `[B, N, 3]` tensors.
pub fn cross(a: Tensor<3>, b: Tensor<3>) -> Tensor<3> {
    let c = |t: &Tensor<3>, k: usize| t.clone().narrow(2, k, 1);
    let (a0, a1, a2) = (c(&a, 0), c(&a, 1), c(&a, 2));
    let (b0, b1, b2) = (c(&b, 0), c(&b, 1), c(&b, 2));
    Tensor::cat(
        vec![
            a1.clone() * b2.clone() - a2.clone() * b1.clone(),
            a2 * b0.clone() - a0.clone() * b2,
            a0 * b1 - a1 * b0,
        ],
        2,
    )
}

/// `a . b` over the last axis: `[B, N, 1]`.
fn dot(a: Tensor<3>, b: Tensor<3>) -> Tensor<3> {
    (a * b).sum_dim(2)
}

/// `v / |v|` over the last axis, the squared length floored at [`TINY`].
fn normalize(v: Tensor<3>) -> Tensor<3> {
    let len = dot(v.clone(), v.clone()).clamp_min(TINY).sqrt();
    v / len
}

/// `[B, N, 3, 3]` with columns `c0, c1, c2` (`[B, N, 3]` each).
fn columns(c0: Tensor<3>, c1: Tensor<3>, c2: Tensor<3>) -> Tensor<4> {
    Tensor::stack::<4>(vec![c0, c1, c2], 3)
}

/// `R v` for `R [B, N, 3, 3]`, `v [B, N, 3]`.
fn apply(r: Tensor<4>, v: Tensor<3>) -> Tensor<3> {
    let [b, n, _] = v.dims();
    r.matmul(v.unsqueeze_dim::<4>(3)).reshape([b, n, 3])
}
