//! The ray-march op: a burn backend extension whose forward and backward are
//! the MVP accumulation of [`travatar_core::raymarch`]. On the `Flex` CPU
//! backend they are [`travatar_core::raymarch::render_rays`] and
//! [`travatar_core::raymarch::backward_rays`] (the reference marcher is
//! called, never copied); on burn's cubecl backends (features `wgpu`,
//! `cuda`) they are the CubeCL kernels of `render::gpu_march`, tested
//! against the reference.
//!
//! Inputs, for one batch item (all `f32`):
//!
//! | tensor | shape | meaning |
//! |---|---|---|
//! | position | `[N, 3]` | primitive centres, model units |
//! | rotation | `[N, 3, 3]` | `rotation[p, i, j]` = row `i`, column `j` of `R_p` (columns = local axes) |
//! | scale | `[N, 3]` | inverse half-extents (positive) |
//! | voxels | `[N, m^3, 4]` | `[n_prim][z][y][x][rgba]`, as [`travatar_core::raymarch::sample`] |
//!
//! plus a non-differentiable [`MarchScene`]: the world rays (millimetres),
//! the head pose the marcher applies to them, the march options and `m`.
//! The output is `[R, 4]`: premultiplied linear RGB and the accumulated alpha
//! of each ray ([`march`] splits it).
//!
//! The backward pass takes `dL/d out [R, 4]`, re-marches with
//! `backward_rays` and returns the gradients of position, rotation (matrix
//! entries), scale and voxels. Gradients with respect to the pose in the
//! [`MarchScene`] are not computed: to train a pose, fold it into the
//! primitives with tensor ops first (see [`super::compose::fold_pose`]) and
//! march with [`HeadPose::IDENTITY`].
//!
//! On `Flex` the op marches on all cores (rayon); on a cubecl backend it
//! stays on the device but for the rays, uploaded per call. It is
//! implemented for `Flex`, for the cubecl backends and for `Autodiff` over
//! any of them ([`MarchKernels`]); on other backends the dispatch panics.
//! Invalid inputs (non-finite or negative voxels, non-positive scales, ...)
//! panic on `Flex` with the core's message: a march cannot fail half way
//! through a graph.

use std::sync::Arc;

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::ops::FloatTensorOps;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Backend, Dispatch, Flex, TensorMetadata, backend_extension};
use burn::prelude::*;
use glam::{Mat3, Vec3};
use travatar_core::primitives::Primitive;
use travatar_core::raymarch::{self, HeadPose, MarchOptions, Ray, Volume};

/// The non-differentiable part of a march: rays, pose, options, grid size.
#[derive(Clone, Debug)]
pub struct MarchScene {
    /// World rays in millimetres (e.g. one per sampled pixel).
    pub rays: Vec<Ray>,
    /// Model -> world pose the marcher applies to the rays (identity when
    /// the pose is folded into the primitives).
    pub pose: HeadPose,
    /// Step and volradius.
    pub opts: MarchOptions,
    /// Voxels per primitive side.
    pub m: usize,
}

/// The marched rays of [`march`].
#[derive(Clone, Debug)]
pub struct MarchOutput {
    /// Premultiplied linear RGB `[R, 3]`.
    pub rgb: Tensor<2>,
    /// Accumulated alpha `[R, 1]`.
    pub alpha: Tensor<2>,
}

/// The backend extension of the op (see the module docs for the layouts).
#[backend_extension(Flex, Cube: cfg(any(feature = "wgpu", feature = "cuda")), Autodiff)]
pub trait MarchBackend: Backend {
    /// Marches `scene`'s rays through the primitives: `[R, 4]` (RGB, alpha).
    fn march_rays(
        position: FloatTensor<Self>,
        rotation: FloatTensor<Self>,
        scale: FloatTensor<Self>,
        voxels: FloatTensor<Self>,
        scene: Arc<MarchScene>,
    ) -> FloatTensor<Self> {
        let device = position.device();
        let host = HostVolume::read::<Self>(position, rotation, scale, voxels, scene.m);
        Self::float_from_data(host.render(&scene), &device)
    }

    /// The GPU march with `cap` candidate boxes a window (not differentiable),
    /// `[R, 7]`: RGB, alpha, then the ray's candidates gathered, its windows
    /// past the first and 1 where more than `cap` boxes held one point (see
    /// `gpu_march`). The CPU march has no candidate cap: on Flex this panics.
    fn march_rays_stats(
        position: FloatTensor<Self>,
        rotation: FloatTensor<Self>,
        scale: FloatTensor<Self>,
        voxels: FloatTensor<Self>,
        scene: Arc<MarchScene>,
        cap: usize,
    ) -> FloatTensor<Self> {
        let _ = (position, rotation, scale, voxels, scene, cap);
        panic!("march_rays_stats: only the GPU march (a wgpu or cuda device) has candidate windows")
    }
}

impl MarchBackend for Flex {}

/// A backend's march that keeps what its backward pass needs, and that
/// backward pass: the host's core marcher on Flex, the CubeCL kernels on the
/// cubecl backend (`gpu_march::backend`).
pub trait MarchKernels: Backend {
    /// What the forward keeps for the backward.
    type State: Clone + Send + Sync + std::fmt::Debug + 'static;

    /// The forward march (`[R, 4]`) and its state.
    fn march_keep(
        position: FloatTensor<Self>,
        rotation: FloatTensor<Self>,
        scale: FloatTensor<Self>,
        voxels: FloatTensor<Self>,
        scene: &MarchScene,
    ) -> (FloatTensor<Self>, Self::State);

    /// Gradients of position, rotation, scale and voxels given `dL/d out`.
    fn march_grad(
        state: &Self::State,
        grad: FloatTensor<Self>,
        scene: &MarchScene,
    ) -> [FloatTensor<Self>; 4];
}

impl MarchKernels for Flex {
    type State = Arc<HostVolume>;

    fn march_keep(
        position: FloatTensor<Self>,
        rotation: FloatTensor<Self>,
        scale: FloatTensor<Self>,
        voxels: FloatTensor<Self>,
        scene: &MarchScene,
    ) -> (FloatTensor<Self>, Self::State) {
        let device = position.device();
        let host = HostVolume::read::<Self>(position, rotation, scale, voxels, scene.m);
        let out = Self::float_from_data(host.render(scene), &device);
        (out, Arc::new(host))
    }

    fn march_grad(
        host: &Self::State,
        grad: FloatTensor<Self>,
        scene: &MarchScene,
    ) -> [FloatTensor<Self>; 4] {
        host.backward::<Self>(grad, scene)
    }
}

/// `dL/d out` through the backend's [`MarchKernels::march_grad`].
#[derive(Debug)]
struct MarchBackward;

impl<B: MarchKernels> Backward<B, 4> for MarchBackward {
    type State = (B::State, Arc<MarchScene>);

    fn backward(self, ops: Ops<Self::State, 4>, grads: &mut Gradients, _: &mut Checkpointer) {
        let grad = grads.consume::<B>(&ops.node);
        let (state, scene) = &ops.state;
        let r = scene.rays.len();
        assert_eq!(
            grad.shape().to_vec(),
            vec![r, 4],
            "march backward: gradient is not [R, 4]"
        );
        let device = grad.device();
        let gs = crate::profile::timed_with(
            "march backward",
            || {
                let _ = B::sync(&device);
            },
            || B::march_grad(state, grad, scene),
        );
        for (node, g) in ops.parents.into_iter().zip(gs) {
            if let Some(node) = node {
                grads.register::<B>(node.id, g);
            }
        }
    }
}

impl<B: MarchBackend + MarchKernels, C: CheckpointStrategy> MarchBackend for Autodiff<B, C> {
    fn march_rays(
        position: FloatTensor<Self>,
        rotation: FloatTensor<Self>,
        scale: FloatTensor<Self>,
        voxels: FloatTensor<Self>,
        scene: Arc<MarchScene>,
    ) -> FloatTensor<Self> {
        let guards = [
            position.node(),
            rotation.node(),
            scale.node(),
            voxels.node(),
        ];
        match MarchBackward
            .prepare::<C>(guards)
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let (out, state) = B::march_keep(
                    position.into_primitive(),
                    rotation.into_primitive(),
                    scale.into_primitive(),
                    voxels.into_primitive(),
                    &scene,
                );
                prep.finish((state, scene), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::march_rays(
                position.into_primitive(),
                rotation.into_primitive(),
                scale.into_primitive(),
                voxels.into_primitive(),
                scene,
            )),
        }
    }

    fn march_rays_stats(
        position: FloatTensor<Self>,
        rotation: FloatTensor<Self>,
        scale: FloatTensor<Self>,
        voxels: FloatTensor<Self>,
        scene: Arc<MarchScene>,
        cap: usize,
    ) -> FloatTensor<Self> {
        use burn::backend::AutodiffBackend;
        Self::from_inner(B::march_rays_stats(
            Self::inner(position),
            Self::inner(rotation),
            Self::inner(scale),
            Self::inner(voxels),
            scene,
            cap,
        ))
    }
}

/// Marches `scene`'s rays through one batch item's primitives and voxels
/// (layouts in the module docs; `voxels` may also be `[N m^3, 4]`).
/// Differentiable with respect to all four tensors on an autodiff device.
///
/// # Panics
/// If the shapes disagree, or the core rejects the volume (see the module docs).
pub fn march(
    position: Tensor<2>,
    rotation: Tensor<3>,
    scale: Tensor<2>,
    voxels: Tensor<3>,
    scene: Arc<MarchScene>,
) -> MarchOutput {
    let [n, _] = position.dims();
    let m3 = scene.m.pow(3);
    assert_eq!(position.dims(), [n, 3], "march: position is not [N, 3]");
    assert_eq!(
        rotation.dims(),
        [n, 3, 3],
        "march: rotation is not [N, 3, 3]"
    );
    assert_eq!(scale.dims(), [n, 3], "march: scale is not [N, 3]");
    let vd = voxels.dims();
    assert!(
        vd == [n, m3, 4] || vd == [1, n * m3, 4],
        "march: voxels are {vd:?}, expected [{n}, {m3}, 4]"
    );
    let voxels = voxels.reshape([n, m3, 4]);
    let r = scene.rays.len();
    let out = <Dispatch as MarchBackend>::march_rays(
        position.into_dispatch(),
        rotation.into_dispatch(),
        scale.into_dispatch(),
        voxels.into_dispatch(),
        scene,
    );
    let out = Tensor::<2>::from_dispatch(out);
    debug_assert_eq!(out.dims(), [r, 4]);
    MarchOutput {
        rgb: out.clone().slice([0..r, 0..3]),
        alpha: out.slice([0..r, 3..4]),
    }
}

/// The GPU march of [`march`]'s inputs with `cap` candidate boxes a window,
/// and each ray's candidate statistics: `[R, 7]`, RGB, alpha, candidates
/// gathered, windows past the first (the times the ray found more than `cap`
/// boxes and gathered again), 1 where more than `cap` boxes held one point
/// and some were left out. Not differentiable. For tests and benchmarks of the
/// kernels' candidate windows.
///
/// # Panics
/// On a CPU device (its march has no candidate cap), or as [`march`].
pub fn march_with_stats(
    position: Tensor<2>,
    rotation: Tensor<3>,
    scale: Tensor<2>,
    voxels: Tensor<3>,
    scene: Arc<MarchScene>,
    cap: usize,
) -> Tensor<2> {
    let [n, _] = position.dims();
    let voxels = voxels.reshape([n, scene.m.pow(3), 4]);
    Tensor::<2>::from_dispatch(<Dispatch as MarchBackend>::march_rays_stats(
        position.into_dispatch(),
        rotation.into_dispatch(),
        scale.into_dispatch(),
        voxels.into_dispatch(),
        scene,
        cap,
    ))
}

/// A host copy of one item's volume (the Flex backend's march state).
#[derive(Debug)]
pub struct HostVolume {
    prims: Vec<Primitive>,
    voxels: Vec<f32>,
    voxel_shape: Vec<usize>,
}

fn read_f32<B: Backend>(t: FloatTensor<B>) -> Vec<f32> {
    burn::tensor::read_sync(B::float_into_data(t))
        .unwrap_or_else(|e| panic!("march op: cannot read a tensor back: {e:?}"))
        .convert::<f32>()
        .try_into_vec::<f32>()
        .expect("march op: f32 data")
}

/// Row-major entries of `m` (`[i][j]` = row `i`, column `j`).
fn mat_rows(m: Mat3) -> [f32; 9] {
    m.transpose().to_cols_array()
}

impl HostVolume {
    fn read<B: Backend>(
        position: FloatTensor<B>,
        rotation: FloatTensor<B>,
        scale: FloatTensor<B>,
        voxels: FloatTensor<B>,
        m: usize,
    ) -> HostVolume {
        let voxel_shape = voxels.shape().to_vec();
        let n = position.shape()[0];
        let (p, r, s) = (
            read_f32::<B>(position),
            read_f32::<B>(rotation),
            read_f32::<B>(scale),
        );
        assert!(
            p.len() == 3 * n && r.len() == 9 * n && s.len() == 3 * n,
            "march op: primitive tensors disagree on N = {n}"
        );
        let voxels = read_f32::<B>(voxels);
        assert_eq!(
            voxels.len(),
            raymarch::voxels_len(n, m),
            "march op: voxels are not [N, m^3, 4] for N = {n}, m = {m}"
        );
        let prims = (0..n)
            .map(|i| Primitive {
                position: Vec3::from_slice(&p[3 * i..]),
                // Row-major entries -> glam's column-major matrix.
                rotation: Mat3::from_cols_slice(&r[9 * i..9 * i + 9]).transpose(),
                scale: Vec3::from_slice(&s[3 * i..]),
            })
            .collect();
        HostVolume {
            prims,
            voxels,
            voxel_shape,
        }
    }

    /// `dL/d out [R, 4]` through the core's `backward_rays`: the gradients
    /// of position, rotation (matrix entries), scale and voxels.
    fn backward<B: Backend>(
        &self,
        grad: FloatTensor<B>,
        scene: &MarchScene,
    ) -> [FloatTensor<B>; 4] {
        let device = grad.device();
        let g = read_f32::<B>(grad);
        let r = scene.rays.len();
        let mut g_rgb = Vec::with_capacity(3 * r);
        let mut g_a = Vec::with_capacity(r);
        for q in g.chunks_exact(4) {
            g_rgb.extend_from_slice(&q[..3]);
            g_a.push(q[3]);
        }
        let volume = Volume {
            primitives: &self.prims,
            voxels: &self.voxels,
            m: scene.m,
        };
        let gr =
            raymarch::backward_rays(&scene.rays, &scene.pose, &volume, &scene.opts, &g_rgb, &g_a)
                .unwrap_or_else(|e| panic!("march op backward: {e}"));
        let n = self.prims.len();
        let upload = |v: Vec<f32>, shape: &[usize]| {
            B::float_from_data(TensorData::new(v, shape.to_vec()), &device)
        };
        [
            upload(
                gr.position.iter().flat_map(|p| p.to_array()).collect(),
                &[n, 3],
            ),
            upload(
                gr.rotation.iter().flat_map(|m| mat_rows(*m)).collect(),
                &[n, 3, 3],
            ),
            upload(
                gr.scale.iter().flat_map(|p| p.to_array()).collect(),
                &[n, 3],
            ),
            upload(gr.voxels, &self.voxel_shape),
        ]
    }

    /// The core's forward: `[R, 4]` (RGB, alpha) as tensor data.
    fn render(&self, scene: &MarchScene) -> TensorData {
        let volume = Volume {
            primitives: &self.prims,
            voxels: &self.voxels,
            m: scene.m,
        };
        let out = raymarch::render_rays(&scene.rays, &scene.pose, &volume, &scene.opts)
            .unwrap_or_else(|e| panic!("march op: {e}"));
        let r = scene.rays.len();
        let mut v = Vec::with_capacity(4 * r);
        for (rgb, a) in out.rgb.chunks_exact(3).zip(&out.alpha) {
            v.extend_from_slice(rgb);
            v.push(*a);
        }
        TensorData::new(v, [r, 4])
    }
}
