//! Per-pixel metrics: MAE, MSE and PSNR.

use super::view::{ImageView, check_pair};
use crate::Result;

/// Sum over the selected pixels and all channels of `f(a - b)`, in f64, and
/// the number of values summed.
fn sum_over(
    a: &ImageView,
    b: &ImageView,
    mask: Option<&[bool]>,
    f: impl Fn(f64) -> f64,
) -> (f64, usize) {
    let c = a.channels();
    let pixels = a.data().chunks_exact(c).zip(b.data().chunks_exact(c));
    let mut sum = 0.0;
    let mut count = 0;
    for (i, (pa, pb)) in pixels.enumerate() {
        if mask.is_none_or(|m| m[i]) {
            sum += pa
                .iter()
                .zip(pb)
                .map(|(&x, &y)| f(f64::from(x) - f64::from(y)))
                .sum::<f64>();
            count += c;
        }
    }
    (sum, count)
}

/// Mean absolute error on the 0..255 scale: the mean over the selected pixels
/// and all channels of `|a - b| * 255`.
///
/// Fails on images of different shapes, a mask of the wrong length or one that
/// selects no pixel.
pub fn mae(a: &ImageView, b: &ImageView, mask: Option<&[bool]>) -> Result<f64> {
    check_pair("mae", a, b, mask)?;
    let (sum, count) = sum_over(a, b, mask, f64::abs);
    Ok(sum / count as f64 * 255.0)
}

/// Mean squared error (values in `[0, 1]`): the mean over the selected pixels
/// and all channels of `(a - b)^2`.
///
/// Fails as [`mae`] does.
pub fn mse(a: &ImageView, b: &ImageView, mask: Option<&[bool]>) -> Result<f64> {
    check_pair("mse", a, b, mask)?;
    let (sum, count) = sum_over(a, b, mask, |d| d * d);
    Ok(sum / count as f64)
}

/// Peak signal-to-noise ratio in dB with data range 1: `10 log10(1 / MSE)`
/// over the selected pixels and all channels, as scikit-image's
/// `peak_signal_noise_ratio(a, b, data_range=1.0)` (in f64).
///
/// Identical images (MSE 0) give `f64::INFINITY`. Fails as [`mae`] does.
pub fn psnr(a: &ImageView, b: &ImageView, mask: Option<&[bool]>) -> Result<f64> {
    check_pair("psnr", a, b, mask)?;
    let (sum, count) = sum_over(a, b, mask, |d| d * d);
    if sum == 0.0 {
        return Ok(f64::INFINITY);
    }
    Ok(10.0 * (count as f64 / sum).log10())
}
