//! Differentiable rendering for the trainer (paper sections 4.3-4.4;
//! DESIGN.md "Rendering"), one job per module:
//!
//! | module | job |
//! |---|---|
//! | [`compose`] | posed mesh + transform deltas -> primitives, in burn ops (core's rules) |
//! | [`march`](mod@march) | the ray-march op: core's `render_rays` forward, `backward_rays` backward on `Flex`; dispatch to `gpu_march` on cubecl |
//! | `gpu_march` | the same op as CubeCL kernels on burn's cubecl backend (features `wgpu`, `cuda`) |
//! | [`image`] | calibration, composite over the background, grey, clip |
//! | [`rays`] | stratified seeded pixel sampling, world rays, targets, plates |
//! | [`batch`] | [`render_batch`]: model outputs -> recorded colour per ray |
//!
//! Spaces: the model's vertices are posed, normalised units (mm /
//! volradius); the pose is folded into the primitives in tensor ops and the
//! marcher runs with the identity [`travatar_core::raymarch::HeadPose`], so
//! its model space is world / volradius and the rays stay in world mm.

pub mod batch;
pub mod compose;
#[cfg(any(feature = "wgpu", feature = "cuda"))]
pub mod gpu_march;
pub mod image;
pub mod march;
pub mod rays;

pub use batch::{RenderOptions, RenderedBatch, render_batch};
pub use compose::{LayoutTensors, Primitives, compose_posed};
pub use image::{ImageParams, form_image};
pub use march::{MarchOutput, MarchScene, march};
pub use rays::{ImageSample, RayBatch, SampleOptions, sample_rays};
