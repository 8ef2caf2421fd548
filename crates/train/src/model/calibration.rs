//! Per-camera colour calibration (MVP, paper section 4.4): the rendered colour
//! seen by camera `c` is `gain_c * rgb + bias_c`, one gain and one bias per
//! channel per camera, learned with the model. Gains start at 1 and biases at
//! 0; the reference camera's stay there (a constant mask zeroes their
//! gradient), which removes the global gain/bias ambiguity with the
//! appearance decoder.

use burn::module::Param;
use burn::nn::Initializer;
use burn::prelude::*;

/// Configuration of [`ColorCalibration`].
#[derive(Config, Debug)]
pub struct ColorCalibrationConfig {
    /// Number of cameras of the rig.
    pub n_cameras: usize,
    /// Index of the fixed reference camera.
    #[config(default = 0)]
    pub reference: usize,
}

/// Learned per-camera colour gain and bias.
#[derive(Module, Debug)]
pub struct ColorCalibration {
    /// Gains `[n_cameras, 3]`, initialised to 1.
    pub gain: Param<Tensor<2>>,
    /// Biases `[n_cameras, 3]`, initialised to 0.
    pub bias: Param<Tensor<2>>,
    /// Constant mask `[n_cameras, 1]`: 0 for the reference camera, else 1.
    pub free: Tensor<2>,
}

impl ColorCalibrationConfig {
    /// Initialises the calibration (identity for every camera).
    ///
    /// # Panics
    /// If there are no cameras or the reference is out of range.
    pub fn init(&self, device: &Device) -> ColorCalibration {
        assert!(
            self.reference < self.n_cameras,
            "reference camera {} out of range for {} cameras",
            self.reference,
            self.n_cameras
        );
        let mask: Vec<f32> = (0..self.n_cameras)
            .map(|c| if c == self.reference { 0.0 } else { 1.0 })
            .collect();
        ColorCalibration {
            gain: Initializer::Ones.init([self.n_cameras, 3], device),
            bias: Initializer::Zeros.init([self.n_cameras, 3], device),
            free: Tensor::from_data(TensorData::new(mask, [self.n_cameras, 1]), device),
        }
    }
}

impl ColorCalibration {
    /// Effective `(gain, bias)` `[n_cameras, 3]` each, the reference camera's
    /// fixed at `(1, 0)`.
    pub fn effective(&self) -> (Tensor<2>, Tensor<2>) {
        let gain = (self.gain.val().add_scalar(-1.0) * self.free.clone()).add_scalar(1.0);
        let bias = self.bias.val() * self.free.clone();
        (gain, bias)
    }

    /// `rgb [B, N, 3]` (N pixels or rays of image `b`), `cameras [B]` -> `[B, N, 3]`.
    pub fn forward(&self, rgb: Tensor<3>, cameras: Tensor<1, Int>) -> Tensor<3> {
        let (gain, bias) = self.effective();
        let g = gain.select(0, cameras.clone()).unsqueeze_dim::<3>(1);
        let b = bias.select(0, cameras).unsqueeze_dim::<3>(1);
        rgb * g + b
    }

    /// `image [B, 3, H, W]`, `cameras [B]` -> `[B, 3, H, W]`.
    pub fn forward_image(&self, image: Tensor<4>, cameras: Tensor<1, Int>) -> Tensor<4> {
        let (gain, bias) = self.effective();
        let b = cameras.dims()[0];
        let g = gain.select(0, cameras.clone()).reshape([b, 3, 1, 1]);
        let bb = bias.select(0, cameras).reshape([b, 3, 1, 1]);
        image * g + bb
    }
}
