//! Image metrics of an evaluation split, accumulated into their means: per
//! image MAE, PSNR and SSIM (`travatar_core::metrics::compare`) on the
//! whole image and on the foreground, the foreground's share of the image,
//! and SSIM on a crop around the head, and the regions' colour
//! ([`super::colour`]).
//!
//! The foreground of an image is the ground truth's mask united with the
//! pixels where the render's alpha exceeds [`FLOATER_ALPHA`], so a floater
//! off the head counts against the avatar. The head crop is the
//! ground-truth mask's bounding box grown by [`crop_margin`] pixels.

use std::collections::{BTreeMap, BTreeSet};

use anyhow::Result;
use serde::Serialize;
use travatar_core::dataset::mask::bounding_box;
use travatar_core::metrics::{ImageView, SSIM_WINDOW, compare, ssim};
use travatar_core::rig::Camera;

use super::colour::{ColourAccum, RegionColour};

/// Rendered pixels more opaque than this belong to the foreground.
pub const FLOATER_ALPHA: f32 = 0.01;

/// The pixels the foreground metrics are taken on: the ground-truth mask
/// united with the render's alpha above [`FLOATER_ALPHA`].
pub fn foreground(mask: &[bool], alpha: &[f32]) -> Vec<bool> {
    mask.iter()
        .zip(alpha)
        .map(|(&m, &a)| m || a > FLOATER_ALPHA)
        .collect()
}

/// The head crop's margin around the mask's box: a tenth of the box's
/// longer side, at least 4 pixels.
pub fn crop_margin(box_w: usize, box_h: usize) -> usize {
    (box_w.max(box_h) / 10).max(4)
}

/// MAE (0..255), PSNR (dB, capped at 100) and SSIM means.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Means {
    /// Mean absolute error, 0..255 scale.
    pub mae: f64,
    /// PSNR in dB (identical images count as 100 dB).
    pub psnr: f64,
    /// SSIM.
    pub ssim: f64,
}

/// Metrics of one split.
#[derive(Clone, Debug, Default, Serialize)]
pub struct SplitMetrics {
    /// Whole-image mean absolute error, 0..255 scale (mean over images).
    pub mae: f64,
    /// Whole-image PSNR in dB (mean over images; identical images count as
    /// 100 dB).
    pub psnr: f64,
    /// Whole-image SSIM (mean over images).
    pub ssim: f64,
    /// The same metrics on the foreground (module docs), over the images
    /// that have one.
    pub foreground: Means,
    /// Mean share of the image's pixels in the foreground.
    pub foreground_fraction: f64,
    /// SSIM on the head crop (module docs).
    pub head_crop_ssim: f64,
    /// Mean alpha of the render over the ground truth's head mask: 1 for an
    /// opaque head, lower where the plate shows through a ghostly one.
    pub head_alpha: f64,
    /// Images counted per source of the ground-truth mask (`coverage`: the
    /// capture's; `plate_difference`: the image against its plate).
    pub mask_sources: BTreeMap<String, usize>,
    /// Distinct frames counted.
    pub frames: usize,
    /// Images (frame x camera) counted.
    pub images: usize,
    /// Cameras used.
    pub cameras: Vec<String>,
    /// Mean colour of each region against the ground truth (colour
    /// cameras of images with region maps; [`super::colour`]), by region.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub colour: Option<BTreeMap<String, RegionColour>>,
}

/// One image pair and what is known of its foreground.
pub struct Pair<'a> {
    /// Frame index.
    pub frame: u64,
    /// The camera.
    pub camera: &'a Camera,
    /// The render (3 floats per pixel).
    pub pred: &'a [f32],
    /// The render's alpha (1 per pixel).
    pub alpha: &'a [f32],
    /// The ground truth (3 floats per pixel).
    pub target: &'a [f32],
    /// The ground truth's foreground mask (1 per pixel).
    pub mask: &'a [bool],
    /// Where the mask came from.
    pub mask_source: &'a str,
    /// The ground truth's region map (1 label per pixel), where the dataset
    /// has one.
    pub regions: Option<&'a [u8]>,
}

/// Accumulates per-image metrics.
#[derive(Default)]
pub struct Accum {
    whole: [f64; 3],
    fg: [f64; 3],
    fg_images: usize,
    fraction: f64,
    crop: f64,
    crop_images: usize,
    head_alpha: f64,
    head_alpha_images: usize,
    images: usize,
    sources: BTreeMap<String, usize>,
    frames: BTreeSet<u64>,
    cameras: BTreeSet<String>,
    colour: ColourAccum,
}

fn capped(psnr: f64) -> f64 {
    if psnr.is_finite() {
        psnr.min(100.0)
    } else {
        100.0
    }
}

/// The `(x0, y0, x1, y1)` crop of `data` (`channels` per pixel, row `width`).
fn crop(data: &[f32], width: usize, channels: usize, b: (usize, usize, usize, usize)) -> Vec<f32> {
    let (x0, y0, x1, y1) = b;
    (y0..y1)
        .flat_map(|y| data[channels * (y * width + x0)..channels * (y * width + x1)].iter())
        .copied()
        .collect()
}

/// The head crop of a `width x height` image from its mask, widened to
/// SSIM's window where the image allows; `None` without a mask pixel.
fn head_box(mask: &[bool], width: usize, height: usize) -> Option<(usize, usize, usize, usize)> {
    let (x0, y0, x1, y1) = bounding_box(mask, width, height, 0)?;
    let m = crop_margin(x1 - x0, y1 - y0);
    let (mut x0, mut y0, mut x1, mut y1) = (
        x0.saturating_sub(m),
        y0.saturating_sub(m),
        (x1 + m).min(width),
        (y1 + m).min(height),
    );
    while x1 - x0 < SSIM_WINDOW && (x0 > 0 || x1 < width) {
        x0 = x0.saturating_sub(1);
        x1 = (x1 + 1).min(width);
    }
    while y1 - y0 < SSIM_WINDOW && (y0 > 0 || y1 < height) {
        y0 = y0.saturating_sub(1);
        y1 = (y1 + 1).min(height);
    }
    Some((x0, y0, x1, y1))
}

impl Accum {
    /// Adds one image pair.
    pub fn add(&mut self, p: &Pair) -> Result<()> {
        let (w, h) = (p.camera.width as usize, p.camera.height as usize);
        let a = ImageView::new(p.pred, w, h, 3)?;
        let b = ImageView::new(p.target, w, h, 3)?;
        anyhow::ensure!(
            p.alpha.len() == w * h && p.mask.len() == w * h,
            "camera {}: {} alpha and {} mask values for {w}x{h} pixels",
            p.camera.name,
            p.alpha.len(),
            p.mask.len()
        );
        let m = compare(&a, &b, None)?;
        self.whole[0] += m.mae;
        self.whole[1] += capped(m.psnr);
        self.whole[2] += m.ssim;
        let fg = foreground(p.mask, p.alpha);
        let n_fg = fg.iter().filter(|v| **v).count();
        self.fraction += n_fg as f64 / (w * h) as f64;
        if n_fg > 0 {
            let m = compare(&a, &b, Some(&fg))?;
            self.fg[0] += m.mae;
            self.fg[1] += capped(m.psnr);
            self.fg[2] += m.ssim;
            self.fg_images += 1;
        }
        let (sum, n) = p
            .mask
            .iter()
            .zip(p.alpha)
            .filter(|(m, _)| **m)
            .fold((0f64, 0usize), |(s, n), (_, &a)| (s + f64::from(a), n + 1));
        if n > 0 {
            self.head_alpha += sum / n as f64;
            self.head_alpha_images += 1;
        }
        if let Some(bx) = head_box(p.mask, w, h) {
            let (cw, ch) = (bx.2 - bx.0, bx.3 - bx.1);
            if cw >= SSIM_WINDOW && ch >= SSIM_WINDOW {
                let (pa, pb) = (crop(p.pred, w, 3, bx), crop(p.target, w, 3, bx));
                self.crop += ssim(
                    &ImageView::new(&pa, cw, ch, 3)?,
                    &ImageView::new(&pb, cw, ch, 3)?,
                    None,
                )?;
                self.crop_images += 1;
            }
        }
        if let Some(r) = p.regions
            && !p.camera.mono
        {
            anyhow::ensure!(
                r.len() == w * h,
                "camera {}: {} region labels for {w}x{h} pixels",
                p.camera.name,
                r.len()
            );
            self.colour.add(p.pred, p.target, r);
        }
        *self.sources.entry(p.mask_source.to_string()).or_default() += 1;
        self.images += 1;
        self.frames.insert(p.frame);
        self.cameras.insert(p.camera.name.clone());
        Ok(())
    }

    /// The means.
    pub fn finish(&self) -> Option<SplitMetrics> {
        (self.images > 0).then(|| {
            let n = self.images as f64;
            let nf = self.fg_images.max(1) as f64;
            SplitMetrics {
                mae: self.whole[0] / n,
                psnr: self.whole[1] / n,
                ssim: self.whole[2] / n,
                foreground: Means {
                    mae: self.fg[0] / nf,
                    psnr: self.fg[1] / nf,
                    ssim: self.fg[2] / nf,
                },
                foreground_fraction: self.fraction / n,
                head_crop_ssim: self.crop / self.crop_images.max(1) as f64,
                head_alpha: self.head_alpha / self.head_alpha_images.max(1) as f64,
                mask_sources: self.sources.clone(),
                frames: self.frames.len(),
                images: self.images,
                cameras: self.cameras.iter().cloned().collect(),
                colour: self.colour.finish(),
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use travatar_core::rig::Camera;

    fn camera(w: u32, h: u32) -> Camera {
        Camera {
            name: "c".into(),
            width: w,
            height: h,
            k: [
                [50.0, 0.0, w as f64 / 2.0],
                [0.0, 50.0, h as f64 / 2.0],
                [0.0, 0.0, 1.0],
            ],
            dist: [0.0; 5],
            r: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            t: [0.0; 3],
            mono: false,
        }
    }

    #[test]
    fn the_foreground_sees_an_error_the_wall_dilutes() {
        let (w, h) = (40usize, 30usize);
        let cam = camera(w as u32, h as u32);
        let target = vec![0.5f32; 3 * w * h];
        let mut pred = target.clone();
        let mut mask = vec![false; w * h];
        for y in 10..20 {
            for x in 15..25 {
                mask[y * w + x] = true;
                for c in 0..3 {
                    pred[3 * (y * w + x) + c] = 0.6;
                }
            }
        }
        let alpha = vec![0.0; w * h];
        let score = |alpha: &[f32]| {
            let mut acc = Accum::default();
            acc.add(&Pair {
                frame: 0,
                camera: &cam,
                pred: &pred,
                alpha,
                target: &target,
                mask: &mask,
                mask_source: "coverage",
                regions: None,
            })
            .unwrap();
            acc.finish().unwrap()
        };
        let m = score(&alpha);
        // 100 of 1200 pixels are off by 0.1 (25.5 on 0..255).
        assert!((m.foreground.mae - 25.5).abs() < 1e-3, "{m:?}");
        assert!((m.mae - 25.5 * 100.0 / 1200.0).abs() < 1e-3, "{m:?}");
        assert!((m.foreground_fraction - 100.0 / 1200.0).abs() < 1e-9);
        assert!(m.head_crop_ssim < m.ssim, "{m:?}");
        assert_eq!(m.mask_sources["coverage"], 1);
        assert_eq!(m.head_alpha, 0.0);
        let opaque = vec![1.0; w * h];
        assert_eq!(score(&opaque).head_alpha, 1.0);

        // A floater (alpha on the wall) joins the foreground.
        let mut floater = alpha.clone();
        floater[0] = 0.5;
        assert!((score(&floater).foreground_fraction - 101.0 / 1200.0).abs() < 1e-9);
    }

    #[test]
    fn the_head_crop_is_the_box_and_its_margin_at_least_a_window_wide() {
        let (w, h) = (100usize, 80usize);
        let mut mask = vec![false; w * h];
        mask[40 * w + 50] = true;
        // The pixel's box grown by the 4-pixel margin is 9 wide, then
        // widened to SSIM's 11-pixel window.
        assert_eq!(SSIM_WINDOW, 11);
        let b = head_box(&mask, w, h).unwrap();
        assert_eq!(b, (45, 35, 56, 46));
        assert!(b.2 - b.0 >= SSIM_WINDOW && b.3 - b.1 >= SSIM_WINDOW);
        assert_eq!(head_box(&vec![false; w * h], w, h), None);
    }
}
