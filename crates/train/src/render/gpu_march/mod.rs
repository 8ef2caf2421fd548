//! The ray-march op on a GPU (features `wgpu`, `cuda`): CubeCL kernels for
//! burn's cubecl backend, tested against the core's reference marcher
//! (`tests/gpu_march.rs`). [`launch`] is the host side; the kernels and their
//! buffers are described in `kernel.rs`; `backend.rs` registers them as the
//! op's forward and backward.

mod backend;
mod kernel;
pub mod launch;
