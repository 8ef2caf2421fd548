//! Grey conversion, so colour renders can be compared with monochrome cameras.

use super::view::ImageView;
use crate::{Error, Result};

/// Luma weights of linear RGB (Rec. 709 / sRGB primaries, the relative
/// luminance Y of CIE XYZ): `Y = 0.2126 R + 0.7152 G + 0.0722 B`.
pub const LUMA_WEIGHTS: [f32; 3] = [0.2126, 0.7152, 0.0722];

/// The grey image of `image`: one value per pixel (row-major), the
/// [`LUMA_WEIGHTS`]-weighted sum of a 3-channel image, or a copy of a
/// 1-channel one. Wrap the result with `ImageView::new(&grey, w, h, 1)`.
///
/// Fails on any other channel count (an alpha channel is not guessed at).
pub fn to_grey(image: &ImageView) -> Result<Vec<f32>> {
    match image.channels() {
        1 => Ok(image.data().to_vec()),
        3 => Ok(image
            .data()
            .chunks_exact(3)
            .map(|p| LUMA_WEIGHTS[0] * p[0] + LUMA_WEIGHTS[1] * p[1] + LUMA_WEIGHTS[2] * p[2])
            .collect()),
        c => Err(Error::invalid(format!(
            "grey conversion: needs 1 or 3 channels, got {c}"
        ))),
    }
}
