//! Image formation: from the marched premultiplied RGB and alpha of each ray
//! to the value the camera records, as the loss compares it.
//!
//! For a ray of camera `c` with accumulated alpha `A`, premultiplied avatar
//! radiance `rgb` and background `bg` (the captured plate, or the learned
//! background, both already in that camera's colour):
//!
//! ```text
//! I = gain_c * rgb + A * bias_c + (1 - A) * bg      colour calibration + composite
//! I = (LUMA . I) (1, 1, 1)                           monochrome cameras only
//! pred = clamp(g_c * I, 0, 1)                        the camera's normalised units
//! ```
//!
//! - The composite is the core's premultiplied rule `I = rgb + (1 - A) bg`
//!   (`travatar_core::raymarch::composite`); the per-camera calibration
//!   (`gain_c`, `bias_c` from [`crate::model::ColorCalibration::effective`])
//!   acts on the avatar's straight colour `rgb / A`, i.e. on `rgb` and `A`
//!   as written, and not on the plate, which is already the camera's.
//! - Monochrome cameras are compared in grey with
//!   [`travatar_core::metrics::LUMA_WEIGHTS`], replicated to three channels
//!   so every image has the same shape; their targets are grey already.
//! - The clip: the sensor saturates where its normalised value `g_c x`
//!   reaches 1 (`g_c` the camera's gain, [`travatar_core::imageio`]), so the
//!   prediction is clamped to `[0, 1]` in those units before the loss, and
//!   targets are brought to the same units ([`normalise_target`], also
//!   clamped so unclipped EXR data compares the same way). The clamp has
//!   zero gradient outside `[0, 1]`: a pixel rendered brighter than
//!   saturation where the capture is saturated costs nothing, and one that
//!   overshoots an unsaturated target gets no gradient from it until other
//!   parameters bring it back; this is the paper's (and MVP's) choice.

use burn::prelude::*;
use travatar_core::metrics::LUMA_WEIGHTS;

/// Per-image constants of image formation, as tensors.
#[derive(Clone, Debug)]
pub struct ImageParams {
    /// Calibration gain `[B, 1, 3]`.
    pub gain: Tensor<3>,
    /// Calibration bias `[B, 1, 3]`.
    pub bias: Tensor<3>,
    /// Camera gain (sensor units per unit radiance) `[B, 1, 1]`.
    pub camera_gain: Tensor<3>,
    /// 1 for monochrome cameras, else 0, `[B, 1, 1]`.
    pub mono: Tensor<3>,
}

impl ImageParams {
    /// From the calibration's effective `(gain, bias)` `[n_cameras, 3]`,
    /// each image's camera, gain and monochrome flag.
    pub fn new(
        calibration: (Tensor<2>, Tensor<2>),
        cameras: &[usize],
        camera_gain: &[f32],
        mono: &[bool],
    ) -> Self {
        let b = cameras.len();
        assert!(
            camera_gain.len() == b && mono.len() == b,
            "image params: one per image"
        );
        let device = calibration.0.device();
        let idx = Tensor::<1, Int>::from_data(
            TensorData::new(cameras.iter().map(|&c| c as i64).collect::<Vec<_>>(), [b]),
            &device,
        );
        let col = |v: Vec<f32>| Tensor::<3>::from_data(TensorData::new(v, [b, 1, 1]), &device);
        ImageParams {
            gain: calibration.0.select(0, idx.clone()).reshape([b, 1, 3]),
            bias: calibration.1.select(0, idx).reshape([b, 1, 3]),
            camera_gain: col(camera_gain.to_vec()),
            mono: col(mono.iter().map(|&m| if m { 1.0 } else { 0.0 }).collect()),
        }
    }
}

/// `LUMA . x` over the last axis, replicated to 3 channels: `[B, R, 3]`.
pub fn grey(x: Tensor<3>) -> Tensor<3> {
    let [b, r, _] = x.dims();
    let w = Tensor::<3>::from_data(
        TensorData::new(LUMA_WEIGHTS.to_vec(), [1, 1, 3]),
        &x.device(),
    );
    (x * w).sum_dim(2).expand([b, r, 3])
}

/// The recorded value of each ray (module docs): `rgb [B, R, 3]`,
/// `alpha [B, R, 1]`, `background [B, R, 3]` -> `[B, R, 3]` in `[0, 1]`.
pub fn form_image(
    rgb: Tensor<3>,
    alpha: Tensor<3>,
    background: Tensor<3>,
    params: &ImageParams,
) -> Tensor<3> {
    let i = rgb * params.gain.clone()
        + alpha.clone() * params.bias.clone()
        + background * alpha.neg().add_scalar(1.0);
    let m = params.mono.clone();
    let i = grey(i.clone()) * m.clone() + i * m.neg().add_scalar(1.0);
    (i * params.camera_gain.clone()).clamp(0.0, 1.0)
}

/// Targets `[B, R, 3]` (linear radiance) in the camera's normalised units,
/// clamped to `[0, 1]` like the prediction.
pub fn normalise_target(target: Tensor<3>, params: &ImageParams) -> Tensor<3> {
    (target * params.camera_gain.clone()).clamp(0.0, 1.0)
}
