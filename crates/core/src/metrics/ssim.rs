//! SSIM, exactly as scikit-image computes it with a Gaussian window.
//!
//! scikit-image's `structural_similarity(a, b, gaussian_weights=True,
//! data_range=1.0, channel_axis=-1)` (checked against its 0.26 source) does,
//! per channel, in f64 for f64 input:
//!
//! - local means `ux, uy` and moments `uxx, uyy, uxy` by
//!   `scipy.ndimage.gaussian_filter` with sigma 1.5, truncate 3.5 (radius
//!   `int(3.5 * 1.5 + 0.5) = 5`, an 11-tap kernel `exp(-x^2 / (2 sigma^2))`
//!   normalised to sum 1, applied separably) and mode `'reflect'`;
//! - `vx = cov_norm (uxx - ux^2)`, likewise `vy` and `vxy`, with
//!   `cov_norm = NP / (NP - 1)`, `NP = 11^2 = 121` (`use_sample_covariance`);
//! - `S = (2 ux uy + C1)(2 vxy + C2) / ((ux^2 + uy^2 + C1)(vx + vy + C2))` with
//!   `C1 = (0.01)^2`, `C2 = (0.03)^2`;
//! - the mean of `S` cropped by `pad = 5` pixels on each side;
//!
//! and averages the per-channel means. It refuses images smaller than the
//! window (11x11).
//!
//! The crop equals the filter radius, so every kept value of `S` reads only
//! pixels inside the image: the boundary mode never reaches the result, and
//! this implementation filters only the kept region ("valid" filtering). The
//! tests compare it with a direct 2-D implementation that does use `'reflect'`
//! padding on the whole map and then crops.

use rayon::prelude::*;

use super::view::{ImageView, check_pair};
use crate::{Error, Result};

/// Side of the SSIM window in pixels; images must be at least this large on
/// both sides, and the SSIM map is averaged over the image less a border of
/// `SSIM_WINDOW / 2` pixels.
pub const SSIM_WINDOW: usize = 2 * RADIUS + 1;

/// Standard deviation of the Gaussian window, in pixels.
const SIGMA: f64 = 1.5;
/// `int(truncate * sigma + 0.5)` with scikit-image's `truncate = 3.5`.
const RADIUS: usize = 5;
/// scikit-image's `K1` and `K2`, with data range 1.
const C1: f64 = 0.01 * 0.01;
const C2: f64 = 0.03 * 0.03;

/// The normalised 1-D Gaussian taps, as `scipy.ndimage._gaussian_kernel1d`.
pub(super) fn gaussian_kernel() -> [f64; SSIM_WINDOW] {
    let mut k = [0.0; SSIM_WINDOW];
    for (i, w) in k.iter_mut().enumerate() {
        let x = i as f64 - RADIUS as f64;
        *w = (-0.5 / (SIGMA * SIGMA) * x * x).exp();
    }
    let sum: f64 = k.iter().sum();
    k.map(|w| w / sum)
}

/// One pixel's SSIM from the Gaussian-weighted local sums of `x`, `y`, `x^2`,
/// `y^2` and `x y`, as scikit-image combines them.
fn ssim_from_moments([ux, uy, uxx, uyy, uxy]: [f64; 5]) -> f64 {
    let np = (SSIM_WINDOW * SSIM_WINDOW) as f64;
    let cov_norm = np / (np - 1.0);
    let vx = cov_norm * (uxx - ux * ux);
    let vy = cov_norm * (uyy - uy * uy);
    let vxy = cov_norm * (uxy - ux * uy);
    let a1 = 2.0 * ux * uy + C1;
    let a2 = 2.0 * vxy + C2;
    let b1 = ux * ux + uy * uy + C1;
    let b2 = vx + vy + C2;
    (a1 * a2) / (b1 * b2)
}

/// Structural similarity of `a` and `b`, as scikit-image's
/// `structural_similarity(a, b, gaussian_weights=True, data_range=1.0,
/// channel_axis=-1)` (see the module documentation for its exact definition),
/// computed in f64.
///
/// Without a mask: the mean of each channel's SSIM map over the image less a
/// 5-pixel border, averaged over channels. With a mask: the mean over the
/// masked pixels of that cropped region and all channels (the map itself is
/// computed from all pixels; the mask only chooses where it is averaged).
///
/// Fails on images of different shapes, images smaller than
/// [`SSIM_WINDOW`] x [`SSIM_WINDOW`], a mask of the wrong length, or one that
/// selects no pixel of the cropped region.
pub fn ssim(a: &ImageView, b: &ImageView, mask: Option<&[bool]>) -> Result<f64> {
    check_pair("ssim", a, b, mask)?;
    let (w, h) = (a.width(), a.height());
    if w < SSIM_WINDOW || h < SSIM_WINDOW {
        return Err(Error::invalid(format!(
            "ssim: the images are {w}x{h} but need at least {SSIM_WINDOW}x{SSIM_WINDOW} \
             (the Gaussian window of sigma {SIGMA}, as scikit-image requires)"
        )));
    }
    let (cw, ch) = (w - 2 * RADIUS, h - 2 * RADIUS);
    let selected = match mask {
        None => cw * ch,
        Some(m) => {
            let n = (RADIUS..RADIUS + ch)
                .map(|y| m[y * w + RADIUS..][..cw].iter().filter(|&&s| s).count())
                .sum();
            if n == 0 {
                return Err(Error::invalid(format!(
                    "ssim: the mask selects no pixel at least {RADIUS} pixels away from the \
                     border, the region the SSIM map is averaged over"
                )));
            }
            n
        }
    };
    let kernel = gaussian_kernel();
    let total: f64 = (0..a.channels())
        .map(|c| channel_sum(a, b, c, mask, &kernel))
        .sum();
    Ok(total / (selected * a.channels()) as f64)
}

/// The sum of channel `c`'s SSIM map over the selected pixels of the cropped
/// region. Separable valid filtering: rows first (into `cw` columns), then
/// columns, both parallel over rows; the row sums are added in order so the
/// result does not depend on the thread count.
fn channel_sum(
    a: &ImageView,
    b: &ImageView,
    c: usize,
    mask: Option<&[bool]>,
    kernel: &[f64; SSIM_WINDOW],
) -> f64 {
    let (w, h, nc) = (a.width(), a.height(), a.channels());
    let (cw, ch) = (w - 2 * RADIUS, h - 2 * RADIUS);
    let (da, db) = (a.data(), b.data());

    let mut rows = vec![[0.0f64; 5]; h * cw];
    rows.par_chunks_mut(cw).enumerate().for_each(|(y, out)| {
        for (x, o) in out.iter_mut().enumerate() {
            let mut s = [0.0; 5];
            for (k, &wk) in kernel.iter().enumerate() {
                let i = (y * w + x + k) * nc + c;
                let (va, vb) = (f64::from(da[i]), f64::from(db[i]));
                s[0] += wk * va;
                s[1] += wk * vb;
                s[2] += wk * (va * va);
                s[3] += wk * (vb * vb);
                s[4] += wk * (va * vb);
            }
            *o = s;
        }
    });

    let row_sums: Vec<f64> = (0..ch)
        .into_par_iter()
        .map(|y| {
            let mut acc = vec![[0.0f64; 5]; cw];
            for (k, &wk) in kernel.iter().enumerate() {
                for (s, r) in acc.iter_mut().zip(&rows[(y + k) * cw..][..cw]) {
                    for j in 0..5 {
                        s[j] += wk * r[j];
                    }
                }
            }
            let row_mask = mask.map(|m| &m[(y + RADIUS) * w + RADIUS..][..cw]);
            acc.iter()
                .enumerate()
                .filter(|&(x, _)| row_mask.is_none_or(|m| m[x]))
                .map(|(_, &m)| ssim_from_moments(m))
                .sum()
        })
        .collect();
    row_sums.iter().sum()
}
