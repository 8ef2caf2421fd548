//! Image metrics of an evaluation split: per-image MAE, PSNR and SSIM
//! (`travatar_core::metrics::compare`) accumulated into their means.

use std::collections::BTreeSet;

use anyhow::Result;
use serde::Serialize;
use travatar_core::metrics::{ImageView, compare};
use travatar_core::rig::Camera;

/// Metrics of one split.
#[derive(Clone, Debug, Default, Serialize)]
pub struct SplitMetrics {
    /// Mean absolute error, 0..255 scale (mean over images).
    pub mae: f64,
    /// PSNR in dB (mean over images; identical images count as 100 dB).
    pub psnr: f64,
    /// SSIM (mean over images).
    pub ssim: f64,
    /// Distinct frames counted.
    pub frames: usize,
    /// Images (frame x camera) counted.
    pub images: usize,
    /// Cameras used.
    pub cameras: Vec<String>,
}

/// Accumulates per-image metrics.
#[derive(Default)]
pub struct Accum {
    sum: [f64; 3],
    images: usize,
    frames: BTreeSet<u64>,
    cameras: BTreeSet<String>,
}

impl Accum {
    /// Adds one image pair.
    pub fn add(&mut self, frame: u64, camera: &Camera, pred: &[f32], target: &[f32]) -> Result<()> {
        let (w, h) = (camera.width as usize, camera.height as usize);
        let a = ImageView::new(pred, w, h, 3)?;
        let b = ImageView::new(target, w, h, 3)?;
        let m = compare(&a, &b, None)?;
        self.sum[0] += m.mae;
        self.sum[1] += if m.psnr.is_finite() {
            m.psnr.min(100.0)
        } else {
            100.0
        };
        self.sum[2] += m.ssim;
        self.images += 1;
        self.frames.insert(frame);
        self.cameras.insert(camera.name.clone());
        Ok(())
    }

    /// The means.
    pub fn finish(&self) -> Option<SplitMetrics> {
        (self.images > 0).then(|| {
            let n = self.images as f64;
            SplitMetrics {
                mae: self.sum[0] / n,
                psnr: self.sum[1] / n,
                ssim: self.sum[2] / n,
                frames: self.frames.len(),
                images: self.images,
                cameras: self.cameras.iter().cloned().collect(),
            }
        })
    }
}
