//! Ray sampling: stratified random pixels of a batch of (frame, camera)
//! images, the world rays through them and the colours they are compared
//! with.
//!
//! Each image's pixels are cut into `rays_per_image` strata, a `gx x gy` grid
//! of near-equal cells (`gx` the divisor of the ray count closest to
//! `sqrt(R W / H)`, so cells are about square; when no divisor fits the
//! image, contiguous runs of the image in raster order), and one pixel is
//! drawn uniformly in each cell. The ray goes through the pixel's centre,
//! OpenCV's integer coordinates `(i, j)`
//! ([`travatar_core::raymarch::pixel_ray`], undistorted with the camera's
//! distortion), or, with `jitter`, through a uniform point of the pixel
//! `(i + u, j + v)`, `u, v` in `[-0.5, 0.5)`; the target is pixel `(i, j)`
//! either way. The draws come from one ChaCha8 stream seeded with `seed`,
//! image after image, so a batch is reproducible.
//!
//! With a focus mask (where the head is: the image against its plate,
//! dilated), [`SampleOptions::focus_fraction`] of an image's rays are drawn
//! among the mask's pixels (stratified over them in raster order) and the
//! rest stratified over the whole image as above. Each ray then carries the
//! importance weight that keeps the weighted mean an unbiased estimate of
//! the image's mean: `(1/N) / q(x)` with `q(x) = f 1_M(x) / |M| + (1 - f) /
//! N` (`N` pixels, mask `M`, fraction `f`); without a mask (or an empty
//! one) every weight is 1.
//!
//! Grey images (1 channel; monochrome cameras) are gathered as three equal
//! channels.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use travatar_core::imageio::LinearImage;
use travatar_core::raymarch::{Ray, pixel_ray};
use travatar_core::rig::Camera;
use travatar_core::{Error, Result};

/// One image of a batch: a camera's frame.
#[derive(Clone, Copy, Debug)]
pub struct ImageSample<'a> {
    /// The camera (its size is the image's).
    pub camera: &'a Camera,
    /// The camera's index in the rig (selects its colour calibration and
    /// learned background).
    pub camera_index: usize,
    /// The captured frame, linear radiance.
    pub image: &'a LinearImage,
    /// The camera's background plate, if captured (else the model's learned
    /// background is used).
    pub background: Option<&'a LinearImage>,
    /// The camera's gain: `x * gain` is the sensor's normalised value, which
    /// saturates at 1 ([`travatar_core::imageio`]).
    pub gain: f32,
    /// Where the head is (`width * height`, row major), to draw most rays
    /// from; `None`: uniform.
    pub focus: Option<&'a [bool]>,
}

/// The sampled rays of a batch of `B` images, `R` per image.
#[derive(Clone, Debug, PartialEq)]
pub struct RayBatch {
    /// Rays per image.
    pub rays_per_image: usize,
    /// World rays (mm), `R` per image, image after image.
    pub rays: Vec<Vec<Ray>>,
    /// The sampled pixel `(i, j)` (column, row) of each ray.
    pub pixels: Vec<Vec<[u32; 2]>>,
    /// Image size `[width, height]` per image.
    pub sizes: Vec<[u32; 2]>,
    /// Target linear RGB `[B][R][3]` flattened (grey replicated).
    pub target: Vec<f32>,
    /// Background plate colours `[B][R][3]` flattened, when every image has
    /// a plate; `None`: use the learned background.
    pub background: Option<Vec<f32>>,
    /// Rig index of each image's camera.
    pub cameras: Vec<usize>,
    /// Whether each image's camera is monochrome.
    pub mono: Vec<bool>,
    /// Each image's camera gain.
    pub gain: Vec<f32>,
    /// Importance weight of each ray `[B][R]` flattened (module docs).
    pub weight: Vec<f32>,
}

impl RayBatch {
    /// Number of images.
    pub fn batch_size(&self) -> usize {
        self.rays.len()
    }
}

/// Options of [`sample_rays`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SampleOptions {
    /// Rays per image.
    pub rays_per_image: usize,
    /// Seed of the draws.
    pub seed: u64,
    /// Jitter the ray within its pixel.
    pub jitter: bool,
    /// The share of an image's rays drawn inside its focus mask (0: none).
    pub focus_fraction: f32,
}

/// The strata: `(gx, gy)` cells, or `None` for raster runs.
fn grid(r: usize, w: usize, h: usize) -> Option<(usize, usize)> {
    let ideal = (r as f64 * w as f64 / h as f64).sqrt();
    (1..=r)
        .filter(|gx| r.is_multiple_of(*gx) && *gx <= w && r / gx <= h)
        .min_by(|a, b| {
            let d = |g: usize| (g as f64 / ideal).ln().abs();
            d(*a).total_cmp(&d(*b))
        })
        .map(|gx| (gx, r / gx))
}

/// Pixel `(i, j)` of stratum `k` of `r`, drawn uniformly.
fn draw(
    rng: &mut ChaCha8Rng,
    k: usize,
    r: usize,
    w: usize,
    h: usize,
    g: Option<(usize, usize)>,
) -> [u32; 2] {
    match g {
        Some((gx, gy)) => {
            let (cx, cy) = (k % gx, k / gx);
            let (x0, x1) = (cx * w / gx, (cx + 1) * w / gx);
            let (y0, y1) = (cy * h / gy, (cy + 1) * h / gy);
            [
                rng.random_range(x0..x1) as u32,
                rng.random_range(y0..y1) as u32,
            ]
        }
        None => {
            let n = w * h;
            let p = rng.random_range(k * n / r..(k + 1) * n / r);
            [(p % w) as u32, (p / w) as u32]
        }
    }
}

fn gather(img: &LinearImage, [i, j]: [u32; 2], out: &mut Vec<f32>) {
    let p = img.pixel(i, j).expect("pixel inside the image");
    match p.len() {
        1 => out.extend_from_slice(&[p[0]; 3]),
        _ => out.extend_from_slice(&p[..3]),
    }
}

/// Samples `opts.rays_per_image` stratified rays in each image (module docs).
///
/// # Errors
/// When an image or plate does not have its camera's size, a gain is not
/// positive, or an image has fewer pixels than rays.
pub fn sample_rays(images: &[ImageSample], opts: &SampleOptions) -> Result<RayBatch> {
    let r = opts.rays_per_image;
    if r == 0 {
        return Err(Error::invalid(
            "ray sampling: rays_per_image must be at least 1",
        ));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let with_bg = !images.is_empty() && images.iter().all(|s| s.background.is_some());
    let mut batch = RayBatch {
        rays_per_image: r,
        rays: Vec::with_capacity(images.len()),
        pixels: Vec::with_capacity(images.len()),
        sizes: Vec::with_capacity(images.len()),
        target: Vec::with_capacity(images.len() * r * 3),
        background: with_bg.then(|| Vec::with_capacity(images.len() * r * 3)),
        cameras: Vec::with_capacity(images.len()),
        mono: Vec::with_capacity(images.len()),
        gain: Vec::with_capacity(images.len()),
        weight: Vec::with_capacity(images.len() * r),
    };
    for (b, s) in images.iter().enumerate() {
        let (w, h) = (s.camera.width as usize, s.camera.height as usize);
        let name = &s.camera.name;
        for (what, img) in [("image", Some(s.image)), ("background plate", s.background)] {
            if let Some(img) = img
                && (img.width as usize != w || img.height as usize != h)
            {
                return Err(Error::invalid(format!(
                    "ray sampling: {what} {b} is {}x{}, camera {name:?} is {w}x{h}",
                    img.width, img.height
                )));
            }
        }
        if !(s.gain.is_finite() && s.gain > 0.0) {
            return Err(Error::invalid(format!(
                "ray sampling: gain of camera {name:?} must be positive, got {}",
                s.gain
            )));
        }
        if r > w * h {
            return Err(Error::invalid(format!(
                "ray sampling: {r} rays per image, but camera {name:?} has {} pixels",
                w * h
            )));
        }
        let focus: Vec<u32> = match s.focus {
            Some(m) if m.len() == w * h => m
                .iter()
                .enumerate()
                .filter(|(_, v)| **v)
                .map(|(i, _)| i as u32)
                .collect(),
            Some(m) => {
                return Err(Error::invalid(format!(
                    "ray sampling: focus mask {b} has {} pixels, camera {name:?} has {}",
                    m.len(),
                    w * h
                )));
            }
            None => Vec::new(),
        };
        let f = opts.focus_fraction.clamp(0.0, 1.0);
        let n_in = if focus.is_empty() {
            0
        } else {
            ((f * r as f32).round() as usize)
                .min(r - 1)
                .min(focus.len())
        };
        let (w_in, w_out) = if n_in == 0 {
            (1.0, 1.0)
        } else {
            let f = n_in as f64 / r as f64;
            let (n, m) = ((w * h) as f64, focus.len() as f64);
            (
                (1.0 / (f * n / m + (1.0 - f))) as f32,
                (1.0 / (1.0 - f)) as f32,
            )
        };
        let r_out = r - n_in;
        let g = grid(r_out, w, h);
        let mut rays = Vec::with_capacity(r);
        let mut pixels = Vec::with_capacity(r);
        let in_focus = |px: [u32; 2]| {
            s.focus
                .is_some_and(|m| n_in > 0 && m[px[1] as usize * w + px[0] as usize])
        };
        for k in 0..r {
            let px = if k < n_in {
                let n = focus.len();
                let p = focus[rng.random_range(k * n / n_in..(k + 1) * n / n_in)] as usize;
                [(p % w) as u32, (p / w) as u32]
            } else {
                draw(&mut rng, k - n_in, r_out, w, h, g)
            };
            let (mut u, mut v) = (px[0] as f64, px[1] as f64);
            if opts.jitter {
                u += rng.random::<f64>() - 0.5;
                v += rng.random::<f64>() - 0.5;
            }
            rays.push(pixel_ray(s.camera, u, v));
            gather(s.image, px, &mut batch.target);
            if let (Some(bg), Some(out)) = (s.background, batch.background.as_mut()) {
                gather(bg, px, out);
            }
            batch.weight.push(if in_focus(px) { w_in } else { w_out });
            pixels.push(px);
        }
        batch.rays.push(rays);
        batch.pixels.push(pixels);
        batch.sizes.push([w as u32, h as u32]);
        batch.cameras.push(s.camera_index);
        batch.mono.push(s.camera.mono);
        batch.gain.push(s.gain);
    }
    Ok(batch)
}

/// The rays of a batch with no images: `rays` per item, for tests and
/// renders of novel views (targets black, no plates, colour cameras, gain 1,
/// image size 1 x R).
pub fn bare_rays(rays: Vec<Vec<Ray>>, cameras: Vec<usize>) -> RayBatch {
    let r = rays.first().map_or(0, Vec::len);
    assert!(
        rays.iter().all(|v| v.len() == r),
        "bare rays: items differ in ray count"
    );
    assert_eq!(rays.len(), cameras.len(), "bare rays: one camera per item");
    let b = rays.len();
    RayBatch {
        rays_per_image: r,
        pixels: (0..b)
            .map(|_| (0..r as u32).map(|i| [i, 0]).collect())
            .collect(),
        sizes: vec![[r as u32, 1]; b],
        target: vec![0.0; b * r * 3],
        background: None,
        mono: vec![false; b],
        gain: vec![1.0; b],
        weight: vec![1.0; b * r],
        rays,
        cameras,
    }
}
