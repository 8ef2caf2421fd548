//! The ray-march op's [`MarchBackend`] and [`MarchKernels`] on burn's cubecl
//! backend: the forward and backward of [`super::launch`].

use std::sync::Arc;

use burn::backend::ops::FloatTensorOps;
use burn::backend::tensor::FloatTensor;
use burn_cubecl::CubeBackend;

use crate::render::march::{MarchBackend, MarchKernels, MarchScene};

impl MarchBackend for CubeBackend {
    fn march_rays(
        position: FloatTensor<Self>,
        rotation: FloatTensor<Self>,
        scale: FloatTensor<Self>,
        voxels: FloatTensor<Self>,
        scene: Arc<MarchScene>,
    ) -> FloatTensor<Self> {
        use super::launch;
        launch::forward(
            position,
            rotation,
            scale,
            voxels,
            &scene,
            launch::CANDIDATES,
        )
        .out
    }

    fn march_rays_stats(
        position: FloatTensor<Self>,
        rotation: FloatTensor<Self>,
        scale: FloatTensor<Self>,
        voxels: FloatTensor<Self>,
        scene: Arc<MarchScene>,
        cap: usize,
    ) -> FloatTensor<Self> {
        let f = super::launch::forward(position, rotation, scale, voxels, &scene, cap);
        Self::float_cat(vec![f.out, f.stats], 1)
    }
}

impl MarchKernels for CubeBackend {
    type State = super::launch::GpuMarchState;

    fn march_keep(
        position: FloatTensor<Self>,
        rotation: FloatTensor<Self>,
        scale: FloatTensor<Self>,
        voxels: FloatTensor<Self>,
        scene: &MarchScene,
    ) -> (FloatTensor<Self>, Self::State) {
        use super::launch;
        let f = launch::forward(position, rotation, scale, voxels, scene, launch::CANDIDATES);
        (f.out, f.state)
    }

    fn march_grad(
        state: &Self::State,
        grad: FloatTensor<Self>,
        scene: &MarchScene,
    ) -> [FloatTensor<Self>; 4] {
        super::launch::backward(state, grad, scene)
    }
}
