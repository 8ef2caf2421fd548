//! Image metrics for comparing rendered avatars with ground truth.
//!
//! Images are borrowed [`ImageView`]s: interleaved `f32` values, linear, in
//! `[0, 1]` (values outside are not rejected, only measured). Every metric
//! takes an optional mask of `width * height` booleans in row-major order
//! (`true` = the pixel counts); a mask that selects no pixel is an error, as are
//! images of different sizes.
//!
//! - [`mae`]: mean absolute error on the 0..255 scale.
//! - [`mse`] and [`psnr`]: mean squared error and PSNR with data range 1.
//! - [`ssim`]: SSIM exactly as scikit-image's `structural_similarity` with
//!   `gaussian_weights=True, data_range=1.0, channel_axis=-1`.
//! - [`compare`]: all three at once, as evaluation reports them.
//! - [`to_grey`]: luma of a linear RGB image, for monochrome cameras.
//! - [`lab_of_linear_rgb`] and [`delta_e_2000`]: a mean colour in CIE
//!   L*a*b* and the CIEDE2000 difference of two, for colour fidelity.

mod colour;
mod grey;
mod pixel;
mod ssim;
mod view;

#[cfg(test)]
mod tests;

pub use colour::{delta_e_2000, lab_of_linear_rgb};
pub use grey::{LUMA_WEIGHTS, to_grey};
pub use pixel::{mae, mse, psnr};
pub use ssim::{SSIM_WINDOW, ssim};
pub use view::ImageView;

use crate::Result;

/// The metrics evaluation reports for one pair of images.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImageMetrics {
    /// [`mae`]: mean absolute error on the 0..255 scale.
    pub mae: f64,
    /// [`psnr`] in dB (data range 1); `f64::INFINITY` for identical images.
    pub psnr: f64,
    /// [`ssim`] (scikit-image's definition, Gaussian window).
    pub ssim: f64,
}

/// MAE, PSNR and SSIM of `a` against `b` over the same optional mask.
///
/// Fails where any of [`mae`], [`psnr`] or [`ssim`] fails, e.g. on images
/// smaller than [`SSIM_WINDOW`] on a side.
pub fn compare(a: &ImageView, b: &ImageView, mask: Option<&[bool]>) -> Result<ImageMetrics> {
    Ok(ImageMetrics {
        mae: mae(a, b, mask)?,
        psnr: psnr(a, b, mask)?,
        ssim: ssim(a, b, mask)?,
    })
}
