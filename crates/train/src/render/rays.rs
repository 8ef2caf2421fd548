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
        let g = grid(r, w, h);
        let mut rays = Vec::with_capacity(r);
        let mut pixels = Vec::with_capacity(r);
        for k in 0..r {
            let px = draw(&mut rng, k, r, w, h, g);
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
        rays,
        cameras,
    }
}
