//! Learned background for datasets without background plates: one low
//! resolution RGB image per camera, upsampled bilinearly (half-pixel centres)
//! to the image size. Composited as `I = rgb + (1 - A) bg` (premultiplied
//! foreground, see `travatar_core::raymarch`).

use burn::module::Param;
use burn::nn::Initializer;
use burn::prelude::*;
use burn::tensor::module::interpolate;
use burn::tensor::ops::{InterpolateMode, InterpolateOptions};

/// Configuration of [`Background`].
#[derive(Config, Debug)]
pub struct BackgroundConfig {
    /// Number of cameras.
    pub n_cameras: usize,
    /// Low-resolution size `[height, width]`.
    pub res: [usize; 2],
    /// Initial value of every pixel and channel.
    #[config(default = 0.0)]
    pub init: f64,
}

/// Per-camera learned background images.
#[derive(Module, Debug)]
pub struct Background {
    /// `[n_cameras, 3, h, w]`.
    pub image: Param<Tensor<4>>,
}

impl BackgroundConfig {
    /// Initialises the backgrounds to the constant `init`.
    pub fn init(&self, device: &Device) -> Background {
        Background {
            image: Initializer::Constant { value: self.init }
                .init([self.n_cameras, 3, self.res[0], self.res[1]], device),
        }
    }
}

impl Background {
    /// The backgrounds of `cameras [B]` at `size = [H, W]`: `[B, 3, H, W]`.
    pub fn forward(&self, cameras: Tensor<1, Int>, size: [usize; 2]) -> Tensor<4> {
        let low = self.image.val().select(0, cameras);
        interpolate(
            low,
            InterpolateOptions::new(InterpolateMode::Bilinear)
                .with_align_corners(false)
                .with_output_size(size),
        )
    }
}
