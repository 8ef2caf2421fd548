//! CPU reference ray marcher of the mixture of volumetric primitives (MVP),
//! forward and backward. It is the oracle the trainer's differentiable op and
//! the plugin's WGSL marcher are tested against, so the rules live here once:
//!
//! - **Spaces.** Cameras and rays are in world millimetres (OpenCV cameras,
//!   [`camera`]). The avatar lives in normalised model space; its head pose
//!   maps model to world: `x_world = R_head (volradius x_model) + t_head`
//!   ([`HeadPose`], volradius 256 mm by default). Rays are taken into model
//!   space with unit directions, so `t` and `dt` are model units.
//! - **Bounds and steps.** Only the cube `[-1, 1]^3` of model space is marched
//!   (slab test, `t >= 0`); samples sit at `t = k dt`, integer `k`,
//!   `dt = 1/256` ([`DEFAULT_DT`]): a grid of multiples of `dt` from the ray's
//!   origin.
//! - **Primitives.** [`Primitive`]: local `y = diag(scale) R^T (x - position)`,
//!   inside when every `|y_i| < 1`.
//! - **Voxels.** `[n_prim][z][y][x][rgba]`, trilinear, clamp-to-edge; see
//!   [`sample`] for the exact index mapping.
//! - **Density.** `alpha = voxel_alpha(y) * exp(-8 sum_i |y_i|^8)` (MVP's boundary
//!   fade, [`sample::fade`]), a density per model unit.
//! - **Accumulation.** [`Accum::step`]: `new = A + alpha dt; c = min(new, 1) - A;
//!   rgb += rgb_sample c; A += c`, ray ends when `A = 1`. Where boxes overlap,
//!   the samples at one point are accumulated in increasing primitive index.
//! - **Compositing.** The accumulated `rgb` is premultiplied (each alpha
//!   increment carries its colour), so the image over a background is
//!   `I = rgb + (1 - A) bg` ([`composite`]). DESIGN.md's and the paper's
//!   `I = A I_fg + (1 - A) bg` is the same formula with the straight
//!   (un-premultiplied) foreground colour `I_fg = rgb / A`.
//!
//! Entry points: [`render`] (a camera's image) and [`render_rays`] (any list of
//! world rays, e.g. a trainer's sampled pixels), [`backward`] and
//! [`backward_rays`] for their gradients, [`composite_backward`] to turn an
//! image gradient into the gradients `backward` takes.

pub mod backward;
pub mod bvh;
pub mod camera;
pub mod forward;
pub mod sample;
#[cfg(test)]
mod tests;

pub use camera::{ModelRay, Ray, camera_rays, look_at, pixel_ray};
pub use forward::Accum;
pub use sample::{try_voxels_len, voxel_offset, voxels_len};

use crate::primitives::Primitive;
use crate::rig::Camera;
use crate::{Error, Result};
use glam::{Mat3, Vec3};
use rayon::prelude::*;

pub use crate::primitives::DEFAULT_VOLRADIUS_MM;

/// MVP's step, in model units.
pub const DEFAULT_DT: f32 = 1.0 / 256.0;

/// The avatar's head pose: model -> world is
/// `x_world = rotation (volradius x_model) + translation`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HeadPose {
    /// `R_head`, a rotation.
    pub rotation: Mat3,
    /// `t_head`, millimetres.
    pub translation: Vec3,
}

impl HeadPose {
    /// The identity pose: model space is world space scaled by volradius.
    pub const IDENTITY: HeadPose = HeadPose {
        rotation: Mat3::IDENTITY,
        translation: Vec3::ZERO,
    };
}

impl Default for HeadPose {
    fn default() -> Self {
        HeadPose::IDENTITY
    }
}

/// Marching options.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MarchOptions {
    /// Millimetres per model unit ([`DEFAULT_VOLRADIUS_MM`]).
    pub volradius: f32,
    /// Step in model units ([`DEFAULT_DT`]).
    pub dt: f32,
}

impl Default for MarchOptions {
    fn default() -> Self {
        MarchOptions {
            volradius: DEFAULT_VOLRADIUS_MM,
            dt: DEFAULT_DT,
        }
    }
}

/// Most pixels a camera may have for [`render`] and [`backward`]
/// (16384 x 8192): the ray, colour and alpha buffers are sized by the
/// camera, whose size comes from a rig file.
pub const MAX_CAMERA_PIXELS: u64 = 1 << 27;

/// Checks a camera's pixel count against [`MAX_CAMERA_PIXELS`] before any
/// per-pixel buffer is allocated.
fn check_camera(camera: &Camera) -> Result<()> {
    let n = camera.width as u64 * camera.height as u64;
    if n > MAX_CAMERA_PIXELS {
        return Err(Error::invalid(format!(
            "camera {:?}: {}x{} = {n} pixels, more than the marcher's limit of {MAX_CAMERA_PIXELS} (16384x8192)",
            camera.name, camera.width, camera.height
        )));
    }
    Ok(())
}

/// One frame's primitives and voxels (layout in [`sample`]).
#[derive(Clone, Copy, Debug)]
pub struct Volume<'a> {
    /// Posed primitives in model space.
    pub primitives: &'a [Primitive],
    /// `n_prim * m^3 * 4` floats, `[n_prim][z][y][x][rgba]`.
    pub voxels: &'a [f32],
    /// Voxels per side.
    pub m: usize,
}

/// What an image is composited over.
#[derive(Clone, Copy, Debug, Default)]
pub enum Background<'a> {
    /// Black: the image is the premultiplied RGB.
    #[default]
    Black,
    /// One linear RGB colour everywhere.
    Color([f32; 3]),
    /// A linear RGB image, row-major, 3 floats per pixel, the camera's size.
    Image(&'a [f32]),
}

/// Counters of one march (summed over rays).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Stats {
    /// Rays marched.
    pub rays: u64,
    /// Rays that crossed at least one primitive's box.
    pub rays_hit: u64,
    /// Rays that reached alpha 1 (and stopped early).
    pub rays_saturated: u64,
    /// Primitive boxes gathered from the BVH, over all rays.
    pub hits: u64,
    /// Most boxes gathered by one ray.
    pub max_hits: u64,
    /// Sample points visited with at least one box around them.
    pub steps: u64,
    /// Primitive inside-tests at those points.
    pub candidates: u64,
    /// Samples accumulated: inside-tests passed, each one trilinear RGBA lookup.
    pub samples: u64,
}

impl Stats {
    /// The sum of two counters (`max_hits`: the larger).
    pub fn merged(&self, o: &Stats) -> Stats {
        Stats {
            rays: self.rays + o.rays,
            rays_hit: self.rays_hit + o.rays_hit,
            rays_saturated: self.rays_saturated + o.rays_saturated,
            hits: self.hits + o.hits,
            max_hits: self.max_hits.max(o.max_hits),
            steps: self.steps + o.steps,
            candidates: self.candidates + o.candidates,
            samples: self.samples + o.samples,
        }
    }
}

/// The marched rays.
#[derive(Clone, Debug, PartialEq)]
pub struct RaysOutput {
    /// Premultiplied linear RGB, 3 per ray.
    pub rgb: Vec<f32>,
    /// Accumulated alpha, one per ray.
    pub alpha: Vec<f32>,
    /// Counters.
    pub stats: Stats,
}

/// A rendered camera image (row-major, top row first).
#[derive(Clone, Debug, PartialEq)]
pub struct Rendered {
    /// Image width.
    pub width: usize,
    /// Image height.
    pub height: usize,
    /// Premultiplied linear RGB, 3 per pixel.
    pub rgb: Vec<f32>,
    /// Accumulated alpha per pixel.
    pub alpha: Vec<f32>,
    /// `rgb + (1 - alpha) * background`, 3 per pixel.
    pub image: Vec<f32>,
    /// Counters.
    pub stats: Stats,
}

/// Gradients of a loss with respect to the inputs of a march.
#[derive(Clone, Debug, PartialEq)]
pub struct Gradients {
    /// Same layout as the voxels.
    pub voxels: Vec<f32>,
    /// Per primitive, model units.
    pub position: Vec<Vec3>,
    /// Per primitive, with respect to each entry of the rotation matrix
    /// (same layout as [`Primitive::rotation`]); chain to a rotation vector
    /// with [`crate::primitives::rodrigues_backward`].
    pub rotation: Vec<Mat3>,
    /// Per primitive.
    pub scale: Vec<Vec3>,
    /// Counters of the re-march.
    pub stats: Stats,
}

fn finite3(v: Vec3) -> bool {
    v.is_finite()
}

/// Checks options, pose and volume; messages name the offending input.
pub fn validate(pose: &HeadPose, volume: &Volume, opts: &MarchOptions) -> Result<()> {
    if !(opts.dt.is_finite() && opts.dt > 0.0) {
        return Err(Error::invalid(format!(
            "march options: dt must be positive, got {}",
            opts.dt
        )));
    }
    if !(opts.volradius.is_finite() && opts.volradius > 0.0) {
        return Err(Error::invalid(format!(
            "march options: volradius must be positive, got {}",
            opts.volradius
        )));
    }
    let r = pose.rotation;
    if !(r.is_finite() && finite3(pose.translation)) {
        return Err(Error::invalid(format!(
            "head pose: rotation and translation must be finite, got {:?}, {:?}",
            r.to_cols_array(),
            pose.translation
        )));
    }
    let err = (r.transpose() * r - Mat3::IDENTITY)
        .to_cols_array()
        .iter()
        .fold(0.0f32, |m, v| m.max(v.abs()));
    if err > 1e-3 || r.determinant() <= 0.0 {
        return Err(Error::invalid(format!(
            "head pose: rotation is not a rotation (|R^T R - I| = {err:.2e}, det = {:.4})",
            r.determinant()
        )));
    }
    if volume.m == 0 {
        return Err(Error::invalid(
            "volume: m (voxels per side) must be at least 1",
        ));
    }
    let n = volume.primitives.len();
    let want = try_voxels_len(n, volume.m).map_err(|e| Error::invalid(format!("volume: {e}")))?;
    if volume.voxels.len() != want {
        return Err(Error::invalid(format!(
            "volume: {} voxel floats, expected n_prim * m^3 * 4 = {n} * {}^3 * 4 = {want}",
            volume.voxels.len(),
            volume.m
        )));
    }
    for (i, p) in volume.primitives.iter().enumerate() {
        if !(finite3(p.position) && p.rotation.is_finite() && finite3(p.scale)) {
            return Err(Error::invalid(format!(
                "primitive {i}: position, rotation and scale must be finite, got {p:?}"
            )));
        }
        if p.scale.min_element() <= 0.0 {
            return Err(Error::invalid(format!(
                "primitive {i}: scale must be positive on every axis, got {:?}",
                p.scale
            )));
        }
        if p.rotation.determinant().abs() < 1e-9 {
            return Err(Error::invalid(format!(
                "primitive {i}: rotation is singular, got {:?}",
                p.rotation
            )));
        }
    }
    // Fits: `want` (a multiple of it) was computed with checked arithmetic.
    let per = volume.m * volume.m * volume.m * 4;
    // Blocks checked without branching (so the check vectorises), then the
    // first bad block searched for the value to report.
    const BLOCK: usize = 1 << 16;
    let ok = |v: &f32| *v >= 0.0 && *v <= f32::MAX;
    let bad = volume
        .voxels
        .par_chunks(BLOCK)
        .position_first(|c| !c.iter().fold(true, |all, v| all & ok(v)))
        .map(|b| {
            b * BLOCK
                + volume.voxels[b * BLOCK..]
                    .iter()
                    .position(|v| !ok(v))
                    .unwrap()
        });
    if let Some(at) = bad {
        let (prim, rest) = (at / per, at % per);
        return Err(Error::invalid(format!(
            "volume: voxel value {} (primitive {prim}, voxel {}, channel {}) must be finite and non-negative",
            volume.voxels[at],
            rest / 4,
            ["r", "g", "b", "alpha"][rest % 4]
        )));
    }
    Ok(())
}

/// World rays (millimetres) in model space through `pose`, each checked to be
/// finite with a non-zero direction (an error names the first that is not).
pub fn model_rays(rays: &[Ray], pose: &HeadPose, opts: &MarchOptions) -> Result<Vec<ModelRay>> {
    rays.iter()
        .enumerate()
        .map(|(i, r)| {
            if !(finite3(r.origin) && finite3(r.direction)) || r.direction.length_squared() == 0.0 {
                return Err(Error::invalid(format!(
                    "ray {i}: origin and direction must be finite and the direction non-zero, got {r:?}"
                )));
            }
            Ok(camera::to_model(r, pose, opts.volradius))
        })
        .collect()
}

/// Marches world rays (millimetres): premultiplied RGB and alpha per ray.
pub fn render_rays(
    rays: &[Ray],
    pose: &HeadPose,
    volume: &Volume,
    opts: &MarchOptions,
) -> Result<RaysOutput> {
    validate(pose, volume, opts)?;
    let model = model_rays(rays, pose, opts)?;
    let s = forward::Prepared::new(volume.primitives, volume.voxels, volume.m, opts.dt);
    let (rgb, alpha, stats) = forward::forward(&model, &s);
    Ok(RaysOutput { rgb, alpha, stats })
}

/// `rgb + (1 - alpha) * bg` per pixel; `rgb` premultiplied, 3 per pixel.
pub fn composite(rgb: &[f32], alpha: &[f32], background: &Background) -> Result<Vec<f32>> {
    let n = alpha.len();
    if rgb.len() != 3 * n {
        return Err(Error::invalid(format!(
            "composite: {} rgb floats for {n} alphas (expected {})",
            rgb.len(),
            3 * n
        )));
    }
    let bg = |i: usize, c: usize| match background {
        Background::Black => 0.0,
        Background::Color(col) => col[c],
        Background::Image(img) => img[3 * i + c],
    };
    match background {
        Background::Image(img) if img.len() != 3 * n => {
            return Err(Error::invalid(format!(
                "background image: {} floats, expected 3 per pixel = {}",
                img.len(),
                3 * n
            )));
        }
        Background::Color(c) if !c.iter().all(|v| v.is_finite()) => {
            return Err(Error::invalid(format!(
                "background colour must be finite, got {c:?}"
            )));
        }
        _ => {}
    }
    Ok((0..3 * n)
        .map(|k| rgb[k] + (1.0 - alpha[k / 3]) * bg(k / 3, k % 3))
        .collect())
}

/// The adjoint of [`composite`]: from `dL/dI` (3 per pixel) returns
/// `(dL/drgb, dL/dalpha) = (dL/dI, -dL/dI . bg)`, to pass to [`backward`]
/// (add any direct alpha loss to the second). `dL/dbg = (1 - alpha) dL/dI`.
pub fn composite_backward(
    grad_image: &[f32],
    background: &Background,
) -> Result<(Vec<f32>, Vec<f32>)> {
    let n = grad_image.len() / 3;
    if grad_image.len() != 3 * n {
        return Err(Error::invalid(
            "composite_backward: image gradient length is not a multiple of 3",
        ));
    }
    if let Background::Image(img) = background
        && img.len() != grad_image.len()
    {
        return Err(Error::invalid(format!(
            "background image: {} floats, expected {}",
            img.len(),
            grad_image.len()
        )));
    }
    let ga = (0..n)
        .map(|i| {
            (0..3)
                .map(|c| {
                    let bg = match background {
                        Background::Black => 0.0,
                        Background::Color(col) => col[c],
                        Background::Image(img) => img[3 * i + c],
                    };
                    -grad_image[3 * i + c] * bg
                })
                .sum()
        })
        .collect();
    Ok((grad_image.to_vec(), ga))
}

/// Renders a camera's image of the volume over `background`. Cameras of
/// more than [`MAX_CAMERA_PIXELS`] pixels are refused before allocating.
pub fn render(
    camera: &Camera,
    pose: &HeadPose,
    volume: &Volume,
    background: &Background,
    opts: &MarchOptions,
) -> Result<Rendered> {
    check_camera(camera)?;
    let (w, h) = (camera.width as usize, camera.height as usize);
    if let Background::Image(img) = background
        && img.len() != 3 * w * h
    {
        return Err(Error::invalid(format!(
            "background image: {} floats, expected 3 * {w} * {h} = {} for camera {:?}",
            img.len(),
            3 * w * h,
            camera.name
        )));
    }
    let out = render_rays(&camera_rays(camera), pose, volume, opts)?;
    let image = composite(&out.rgb, &out.alpha, background)?;
    Ok(Rendered {
        width: w,
        height: h,
        rgb: out.rgb,
        alpha: out.alpha,
        image,
        stats: out.stats,
    })
}

/// Gradients for world rays, given `dL/drgb` (3 per ray, premultiplied RGB)
/// and `dL/dalpha` (one per ray). Rays with zero gradient are skipped.
pub fn backward_rays(
    rays: &[Ray],
    pose: &HeadPose,
    volume: &Volume,
    opts: &MarchOptions,
    grad_rgb: &[f32],
    grad_alpha: &[f32],
) -> Result<Gradients> {
    validate(pose, volume, opts)?;
    if grad_rgb.len() != 3 * rays.len() || grad_alpha.len() != rays.len() {
        return Err(Error::invalid(format!(
            "backward: {} rays need {} rgb and {} alpha gradients, got {} and {}",
            rays.len(),
            3 * rays.len(),
            rays.len(),
            grad_rgb.len(),
            grad_alpha.len()
        )));
    }
    if let Some(i) = grad_rgb
        .iter()
        .chain(grad_alpha)
        .position(|g| !g.is_finite())
    {
        return Err(Error::invalid(format!(
            "backward: gradient entry {i} is not finite"
        )));
    }
    let model = model_rays(rays, pose, opts)?;
    let s = forward::Prepared::new(volume.primitives, volume.voxels, volume.m, opts.dt);
    let buf = backward::backward(&model, &s, grad_rgb, grad_alpha);
    let v3 = |g: &[f64]| Vec3::new(g[0] as f32, g[1] as f32, g[2] as f32);
    Ok(Gradients {
        position: buf.prims.iter().map(|g| v3(&g[0..3])).collect(),
        rotation: buf
            .prims
            .iter()
            .map(|g| Mat3::from_cols(v3(&g[3..6]), v3(&g[6..9]), v3(&g[9..12])))
            .collect(),
        scale: buf.prims.iter().map(|g| v3(&g[12..15])).collect(),
        voxels: buf.voxels,
        stats: buf.stats,
    })
}

/// Gradients for a camera's image: `grad_rgb` (3 per pixel) and `grad_alpha`
/// (one per pixel) are the loss's gradients with respect to
/// [`Rendered::rgb`] and [`Rendered::alpha`]; for a loss on the composited
/// image use [`composite_backward`] first.
pub fn backward(
    camera: &Camera,
    pose: &HeadPose,
    volume: &Volume,
    opts: &MarchOptions,
    grad_rgb: &[f32],
    grad_alpha: &[f32],
) -> Result<Gradients> {
    check_camera(camera)?;
    backward_rays(
        &camera_rays(camera),
        pose,
        volume,
        opts,
        grad_rgb,
        grad_alpha,
    )
}
