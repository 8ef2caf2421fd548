//! 8-bit grey PNGs of a camera's size, the form of the per-pixel maps of
//! test frames (coverage masks, region maps): written atomically, read
//! with their size and kind checked, errors naming the file.

use crate::{Error, Result, io};
use image::codecs::png::{CompressionType, FilterType, PngDecoder, PngEncoder};
use image::{DynamicImage, ExtendedColorType, ImageEncoder};
use std::path::Path;

/// Writes `bytes` (`width * height`, row major) as an 8-bit grey PNG at
/// `path`, atomically; `what` names the map in errors.
pub(crate) fn write_grey8(
    path: &Path,
    width: u32,
    height: u32,
    bytes: &[u8],
    what: &str,
) -> Result<()> {
    let refuse = |m: String| Error::invalid(format!("refusing to write {}: {m}", path.display()));
    if bytes.len() as u64 != u64::from(width) * u64::from(height) {
        return Err(refuse(format!(
            "{} values for a {width}x{height} {what}",
            bytes.len()
        )));
    }
    let mut out = Vec::with_capacity(bytes.len() / 4 + 1024);
    PngEncoder::new_with_quality(&mut out, CompressionType::Fast, FilterType::Adaptive)
        .write_image(bytes, width, height, ExtendedColorType::L8)
        .map_err(|e| refuse(format!("cannot encode PNG: {e}")))?;
    io::write_atomic(path, &out)
}

/// Reads the 8-bit grey PNG at `path`, which must be `width x height` (the
/// camera's size); `what` names the map and `expected` says what its
/// values are in errors.
pub(crate) fn read_grey8(
    path: &Path,
    width: u32,
    height: u32,
    what: &str,
    expected: &str,
) -> Result<Vec<u8>> {
    let bytes = io::read(path)?;
    let decoder = PngDecoder::new(std::io::Cursor::new(bytes))
        .map_err(|e| Error::format(path, format!("not a readable PNG file: {e}")))?;
    let (w, h) = image::ImageDecoder::dimensions(&decoder);
    if (w, h) != (width, height) {
        return Err(Error::format(
            path,
            format!("{what} is {w}x{h}, the camera is {width}x{height}"),
        ));
    }
    let image = DynamicImage::from_decoder(decoder)
        .map_err(|e| Error::format(path, format!("cannot decode PNG pixels: {e}")))?;
    match image {
        DynamicImage::ImageLuma8(b) => Ok(b.into_raw()),
        other => Err(Error::format(
            path,
            format!(
                "{what} PNG is {:?}; expected 8-bit grey ({expected})",
                other.color()
            ),
        )),
    }
}
