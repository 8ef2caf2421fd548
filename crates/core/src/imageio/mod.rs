//! Linear images on disk: the pixels of datasets (camera frames, background
//! plates, test frames).
//!
//! A [`LinearImage`] holds linear radiance as `f32`, row by row from the top,
//! interleaved, with 1 channel (grey, for monochrome cameras) or 3 (RGB).
//! Two file formats hold it:
//!
//! - **16-bit linear PNG** ([`ImageFormat::Png16`]): a sample stores
//!   `round(clamp(x * gain, 0, 1) * 65535)`, where `gain` is the camera's gain
//!   recorded with the data (a dataset's `dataset.json`); reading divides by
//!   `65535 * gain`. No gamma, no colour profile. Grey PNGs are colour type 0,
//!   RGB ones colour type 2.
//! - **OpenEXR** ([`ImageFormat::ExrHalf`], [`ImageFormat::ExrFloat`]): the
//!   radiance itself, no gain. Channels `R`, `G`, `B`, or `Y` for grey.
//!
//! **Size limits.** The readers accept images of at most [`MAX_IMAGE_SIDE`]
//! pixels a side and [`MAX_IMAGE_PIXELS`] pixels in all (16384 x 8192). The
//! size a file's header claims is checked against these limits before any
//! pixel memory is allocated; a larger claim is an error naming the file,
//! the header field and the limit.
//!
//! [`probe`] reads only a file's header (PNG IHDR, EXR header) for fast
//! validation of many files. 8-bit sRGB PNGs (previews, Multiface's frames)
//! are read, and linearised, by [`read_srgb_png`] only: a dataset never stores
//! them.

mod exr_io;
mod png16;
mod probe;

pub use exr_io::{read_exr, write_exr};
pub use png16::{read_png16, read_srgb_png, srgb_to_linear, write_png16};
pub use probe::{ImageInfo, SampleKind, probe};

use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Most pixels an image may have on either side, for the readers.
pub const MAX_IMAGE_SIDE: u64 = 16384;
/// Most pixels an image may have in all, for the readers (16384 x 8192).
pub const MAX_IMAGE_PIXELS: u64 = 16384 * 8192;

/// Checks an image size claimed by header `field` of the file at `path`
/// against [`MAX_IMAGE_SIDE`] and [`MAX_IMAGE_PIXELS`].
pub(crate) fn check_image_size(path: &Path, field: &str, width: u64, height: u64) -> Result<()> {
    if width > MAX_IMAGE_SIDE || height > MAX_IMAGE_SIDE || width * height > MAX_IMAGE_PIXELS {
        return Err(Error::format(
            path,
            format!(
                "{field}: {width}x{height} pixels is larger than the image limit of \
                 {MAX_IMAGE_SIDE} pixels a side and {MAX_IMAGE_PIXELS} pixels (16384x8192) in all"
            ),
        ));
    }
    Ok(())
}

/// An image of linear radiance: `width * height * channels` values, row by
/// row from the top, channels interleaved.
#[derive(Clone, Debug, PartialEq)]
pub struct LinearImage {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// 1 (grey) or 3 (RGB).
    pub channels: u8,
    /// The samples; `len() == width * height * channels`.
    pub data: Vec<f32>,
}

impl LinearImage {
    /// An image of `width x height` pixels with every sample at `value`.
    pub fn filled(width: u32, height: u32, channels: u8, value: f32) -> Result<LinearImage> {
        LinearImage::new(
            width,
            height,
            channels,
            vec![value; width as usize * height as usize * channels as usize],
        )
    }

    /// An image from its samples, after checking the channel count and the
    /// number of samples.
    pub fn new(width: u32, height: u32, channels: u8, data: Vec<f32>) -> Result<LinearImage> {
        let image = LinearImage {
            width,
            height,
            channels,
            data,
        };
        image.validate().map_err(Error::invalid)?;
        Ok(image)
    }

    /// Checks the channel count (1 or 3), a non-empty size and the number
    /// of samples.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if self.channels != 1 && self.channels != 3 {
            return Err(format!(
                "image has {} channels, expected 1 (grey) or 3 (RGB)",
                self.channels
            ));
        }
        if self.width == 0 || self.height == 0 {
            return Err(format!(
                "image has no pixels ({}x{})",
                self.width, self.height
            ));
        }
        let n = self.width as usize * self.height as usize * self.channels as usize;
        if self.data.len() != n {
            return Err(format!(
                "image of {}x{}x{} has {} samples, expected {n}",
                self.width,
                self.height,
                self.channels,
                self.data.len()
            ));
        }
        Ok(())
    }

    /// Number of pixels.
    pub fn n_pixels(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// The samples of pixel `(x, y)` (1 or 3 values); `None` outside.
    pub fn pixel(&self, x: u32, y: u32) -> Option<&[f32]> {
        if x >= self.width || y >= self.height {
            return None;
        }
        let c = self.channels as usize;
        let i = (y as usize * self.width as usize + x as usize) * c;
        self.data.get(i..i + c)
    }

    /// The same image in grey (`0.2126 R + 0.7152 G + 0.0722 B`, Rec. 709
    /// luminance); a grey image is returned as it is.
    pub fn to_grey(&self) -> LinearImage {
        if self.channels == 1 {
            return self.clone();
        }
        LinearImage {
            width: self.width,
            height: self.height,
            channels: 1,
            data: self
                .data
                .chunks_exact(3)
                .map(|p| 0.2126 * p[0] + 0.7152 * p[1] + 0.0722 * p[2])
                .collect(),
        }
    }

    /// Bytes of memory the samples take.
    pub fn size_bytes(&self) -> usize {
        self.data.len() * std::mem::size_of::<f32>()
    }
}

/// How a dataset stores its images.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum ImageFormat {
    /// 16-bit linear PNG with the camera's gain (`.png`).
    #[serde(rename = "png16")]
    Png16,
    /// OpenEXR with half-float samples (`.exr`).
    #[serde(rename = "exr-half")]
    ExrHalf,
    /// OpenEXR with 32-bit float samples (`.exr`).
    #[serde(rename = "exr-float")]
    ExrFloat,
}

impl ImageFormat {
    /// The file extension, without the dot: `png` or `exr`.
    pub fn extension(self) -> &'static str {
        match self {
            ImageFormat::Png16 => "png",
            ImageFormat::ExrHalf | ImageFormat::ExrFloat => "exr",
        }
    }

    /// The name used in `dataset.json`.
    pub fn name(self) -> &'static str {
        match self {
            ImageFormat::Png16 => "png16",
            ImageFormat::ExrHalf => "exr-half",
            ImageFormat::ExrFloat => "exr-float",
        }
    }
}

/// Writes `image` to `path` in `format`, atomically; `gain` scales the
/// radiance into 16-bit PNG samples (ignored by EXR).
pub fn write_image(path: &Path, image: &LinearImage, format: ImageFormat, gain: f32) -> Result<()> {
    match format {
        ImageFormat::Png16 => write_png16(path, image, gain),
        ImageFormat::ExrHalf => write_exr(path, image, false),
        ImageFormat::ExrFloat => write_exr(path, image, true),
    }
}

/// Reads a linear image, picking the format by extension: a 16-bit PNG
/// (divided by `65535 * gain`) or an EXR (`gain` ignored).
pub fn read_image(path: &Path, gain: f32) -> Result<LinearImage> {
    match lower_extension(path).as_deref() {
        Some("png") => read_png16(path, gain),
        Some("exr") => read_exr(path),
        _ => Err(Error::format(
            path,
            "unknown image type: expected a 16-bit linear .png or an .exr",
        )),
    }
}

/// The extension of `path` in lower case.
pub(crate) fn lower_extension(path: &Path) -> Option<String> {
    path.extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
}

/// Checks a gain: finite and > 0.
pub(crate) fn check_gain(gain: f32) -> std::result::Result<(), String> {
    if gain.is_finite() && gain > 0.0 {
        Ok(())
    } else {
        Err(format!("gain must be finite and > 0, got {gain}"))
    }
}
