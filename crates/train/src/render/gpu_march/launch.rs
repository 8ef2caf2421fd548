//! The host side of the GPU march: buffers, the tree's levels and the
//! kernel launches of [`super::kernel`], on burn's cubecl backend.
//!
//! Per forward call the host computes the model-space rays and their cube
//! bounds with the core's own functions (`raymarch::model_rays`,
//! `camera::cube_bounds`) and uploads them: the rays are sampled on the host,
//! so this is the op's one host-to-device copy (`RAY_FLOATS` floats a ray).
//! Everything else stays on the device: the primitives' maps and boxes are
//! written by a kernel, the tree is built level by level on the device, and
//! nothing is read back.

use burn::backend::TensorMetadata;
use burn::backend::ops::FloatTensorOps;
use burn::tensor::{FloatDType, Shape, TensorData};
use burn_cubecl::CubeBackend;
use burn_cubecl::kernel::into_contiguous;
use burn_cubecl::tensor::CubeTensor;
use cubecl::{CubeCount, CubeDim, calculate_cube_count_elemwise};
use travatar_core::raymarch::camera::cube_bounds;

use super::kernel::{
    NODE_FLOATS, PRIM_FLOATS, RAY_FLOATS, STAT_FLOATS, march_kernel, prepare_kernel,
    tree_level_kernel,
};
use crate::render::march::MarchScene;

/// Candidate boxes a ray gathers at a time (a window; more are marched in
/// further windows, see [`super::kernel`]).
pub const CANDIDATES: usize = 64;

/// What the backward pass keeps of a forward march.
#[derive(Clone, Debug)]
pub struct GpuMarchState {
    /// Per ray: model ray, bounds and the saturation record (`RAY_FLOATS`).
    rays: CubeTensor,
    /// Node boxes and primitive parameters.
    scene: CubeTensor,
    /// The voxels marched, `[N, m^3, 4]`.
    voxels: CubeTensor,
    /// Number of primitives.
    n_prim: usize,
    /// Leaves of the tree.
    n_leaves: usize,
    /// Morton grid side (0: index order).
    grid: u32,
    /// Candidates per window.
    cap: usize,
}

/// A forward march's outputs.
#[derive(Debug)]
pub struct GpuForward {
    /// `[R, 4]`: premultiplied RGB and alpha.
    pub out: CubeTensor,
    /// `[R, 3]`: candidates gathered, windows past the first, 1 when
    /// candidates were dropped (see [`super::kernel`]).
    pub stats: CubeTensor,
    /// For the backward pass.
    pub state: GpuMarchState,
}

/// The tree's shape for `n` primitives: the grid side when they are a
/// power-of-two square grid (Morton leaves, no padding), else 0 and the next
/// power of two leaves.
fn tree_shape(n: usize) -> (usize, u32) {
    let k = (n as f64).sqrt().round() as usize;
    if k * k == n && k.is_power_of_two() {
        (n, k as u32)
    } else {
        (n.next_power_of_two().max(1), 0)
    }
}

fn elementwise(client: &cubecl::client::Client, n: usize) -> (CubeCount, CubeDim) {
    let dim = CubeDim::new(client, n.max(1));
    (calculate_cube_count_elemwise(client, n.max(1), dim), dim)
}

fn upload(v: Vec<f32>, shape: Vec<usize>, like: &CubeTensor) -> CubeTensor {
    CubeBackend::float_from_data(TensorData::new(v, shape), &like.device)
}

fn zeros(shape: Vec<usize>, like: &CubeTensor) -> CubeTensor {
    CubeBackend::float_zeros(Shape::from(shape), &like.device, FloatDType::F32)
}

/// The buffers of one [`march_kernel`] launch.
struct MarchBuffers<'a> {
    rays: &'a CubeTensor,
    scene: &'a CubeTensor,
    voxels: &'a CubeTensor,
    out: &'a CubeTensor,
    stats: &'a CubeTensor,
    g_vox: &'a CubeTensor,
    g_prim: &'a CubeTensor,
}

#[allow(clippy::too_many_arguments, reason = "the kernel's own arguments")]
fn launch_march(
    b: &MarchBuffers,
    r: usize,
    n_leaves: usize,
    grid: u32,
    scene: &MarchScene,
    cap: usize,
    grad: bool,
) {
    let client = b.rays.client.clone();
    let (count, dim) = elementwise(&client, r);
    march_kernel::launch(
        &client,
        count,
        dim,
        b.rays.clone().into_tensor_arg(),
        b.scene.clone().into_tensor_arg(),
        b.voxels.clone().into_tensor_arg(),
        b.out.clone().into_tensor_arg(),
        b.stats.clone().into_tensor_arg(),
        b.g_vox.clone().into_tensor_arg(),
        b.g_prim.clone().into_tensor_arg(),
        r as u32,
        n_leaves as u32,
        grid,
        scene.m as u32,
        scene.opts.dt,
        cap,
        grad,
    );
}

/// Marches `scene`'s rays through one item's primitives on the device of
/// `position` (layouts of [`crate::render::march`]); `cap` candidates a
/// window.
///
/// # Panics
/// If a ray is not finite (the core's message), or the tensors disagree.
pub fn forward(
    position: CubeTensor,
    rotation: CubeTensor,
    scale: CubeTensor,
    voxels: CubeTensor,
    scene: &MarchScene,
    cap: usize,
) -> GpuForward {
    let position = into_contiguous(position);
    let rotation = into_contiguous(rotation);
    let scale = into_contiguous(scale);
    let voxels = into_contiguous(voxels);
    let n = position.shape()[0];
    let client = position.client.clone();
    let (n_leaves, grid) = tree_shape(n);

    let model = travatar_core::raymarch::model_rays(&scene.rays, &scene.pose, &scene.opts)
        .unwrap_or_else(|e| panic!("march op: {e}"));
    let r = model.len();
    let mut host = Vec::with_capacity(r * RAY_FLOATS);
    for ray in &model {
        let (t0, t1) = cube_bounds(ray).unwrap_or((1.0, 0.0));
        host.extend_from_slice(&[
            ray.origin.x,
            ray.origin.y,
            ray.origin.z,
            ray.dir.x,
            ray.dir.y,
            ray.dir.z,
            t0,
            t1,
            0.0,
            0.0,
            0.0,
            0.0,
        ]);
    }
    if r == 0 {
        host.resize(RAY_FLOATS, 0.0);
    }
    let rays = upload(host, vec![r.max(1), RAY_FLOATS], &position);

    let scene_len = 2 * n_leaves * NODE_FLOATS + n * PRIM_FLOATS;
    let tree = zeros(vec![scene_len], &position);
    let (count, dim) = elementwise(&client, n_leaves);
    prepare_kernel::launch(
        &client,
        count,
        dim,
        position.clone().into_tensor_arg(),
        rotation.into_tensor_arg(),
        scale.into_tensor_arg(),
        tree.clone().into_tensor_arg(),
        n as u32,
        n_leaves as u32,
        grid,
    );
    let mut first = n_leaves / 2;
    while first >= 1 {
        let (count, dim) = elementwise(&client, first);
        tree_level_kernel::launch(
            &client,
            count,
            dim,
            tree.clone().into_tensor_arg(),
            first as u32,
        );
        first /= 2;
    }

    let out = zeros(vec![r, 4], &position);
    let stats = zeros(vec![r, STAT_FLOATS], &position);
    if r > 0 {
        let dummy = zeros(vec![1], &position);
        let buffers = MarchBuffers {
            rays: &rays,
            scene: &tree,
            voxels: &voxels,
            out: &out,
            stats: &stats,
            g_vox: &dummy,
            g_prim: &dummy,
        };
        launch_march(&buffers, r, n_leaves, grid, scene, cap, false);
    }
    GpuForward {
        out,
        stats,
        state: GpuMarchState {
            rays,
            scene: tree,
            voxels,
            n_prim: n,
            n_leaves,
            grid,
            cap,
        },
    }
}

/// The gradients of a forward march given `dL/d out` (`[R, 4]`): position
/// `[N, 3]`, rotation `[N, 3, 3]` (row-major entries), scale `[N, 3]` and
/// voxels (the voxels' shape).
pub fn backward(state: &GpuMarchState, grad: CubeTensor, scene: &MarchScene) -> [CubeTensor; 4] {
    let grad = into_contiguous(grad);
    let n = state.n_prim;
    let r = scene.rays.len();
    let g_vox = zeros(state.voxels.shape().to_vec(), &grad);
    let g_prim = zeros(vec![n.max(1), 15], &grad);
    if r > 0 {
        // [R, 12] rays and saturation beside [R, 4] upstream gradients.
        let rays = CubeBackend::float_cat(vec![state.rays.clone(), grad.clone()], 1);
        let rays = into_contiguous(rays);
        let dummy = zeros(vec![1], &grad);
        let (l, g) = (state.n_leaves, state.grid);
        let buffers = MarchBuffers {
            rays: &rays,
            scene: &state.scene,
            voxels: &state.voxels,
            out: &dummy,
            stats: &dummy,
            g_vox: &g_vox,
            g_prim: &g_prim,
        };
        launch_march(&buffers, r, l, g, scene, state.cap, true);
    }
    let slice = |t: &CubeTensor, a: usize, b: usize| {
        CubeBackend::float_slice(t.clone(), &[(0..n).into(), (a..b).into()])
    };
    let pos = into_contiguous(slice(&g_prim, 0, 3));
    let rot = CubeBackend::float_reshape(
        into_contiguous(slice(&g_prim, 3, 12)),
        Shape::from(vec![n, 3, 3]),
    );
    let scl = into_contiguous(slice(&g_prim, 12, 15));
    [pos, rot, scl, g_vox]
}
