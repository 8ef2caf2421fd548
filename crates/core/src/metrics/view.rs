//! The borrowed image type the metrics read, and the checks shared by them.

use crate::{Error, Result};

/// A borrowed image: `height` rows of `width` pixels of `channels` interleaved
/// `f32` values (row-major, pixel `(x, y)` channel `c` at
/// `(y * width + x) * channels + c`), linear, nominally in `[0, 1]`.
#[derive(Clone, Copy, Debug)]
pub struct ImageView<'a> {
    data: &'a [f32],
    width: usize,
    height: usize,
    channels: usize,
}

impl<'a> ImageView<'a> {
    /// Wraps `data` as a `width` x `height` image with `channels` channels.
    ///
    /// Fails when a size is zero or `data` does not hold exactly
    /// `width * height * channels` values; the message gives both counts.
    pub fn new(data: &'a [f32], width: usize, height: usize, channels: usize) -> Result<Self> {
        if width == 0 || height == 0 || channels == 0 {
            return Err(Error::invalid(format!(
                "image view: width, height and channels must be non-zero, got \
                 {width}x{height} with {channels} channel(s)"
            )));
        }
        let expected = width
            .checked_mul(height)
            .and_then(|n| n.checked_mul(channels))
            .ok_or_else(|| {
                Error::invalid(format!(
                    "image view: {width}x{height} with {channels} channel(s) is too large"
                ))
            })?;
        if data.len() != expected {
            return Err(Error::invalid(format!(
                "image view: {width}x{height} with {channels} channel(s) needs {expected} \
                 values, got {}",
                data.len()
            )));
        }
        Ok(Self {
            data,
            width,
            height,
            channels,
        })
    }

    /// The interleaved values.
    pub fn data(&self) -> &'a [f32] {
        self.data
    }

    /// Pixels per row.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Rows.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Values per pixel.
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// `width * height`.
    pub fn pixels(&self) -> usize {
        self.width * self.height
    }

    fn shape(&self) -> String {
        format!(
            "{}x{} with {} channel(s)",
            self.width, self.height, self.channels
        )
    }
}

/// Checks that `a` and `b` have the same shape and that `mask`, if any, has one
/// entry per pixel and selects at least one. `metric` names the caller in
/// messages.
pub(super) fn check_pair(
    metric: &str,
    a: &ImageView,
    b: &ImageView,
    mask: Option<&[bool]>,
) -> Result<()> {
    if (a.width, a.height, a.channels) != (b.width, b.height, b.channels) {
        return Err(Error::invalid(format!(
            "{metric}: the images differ in shape: the first is {}, the second {}",
            a.shape(),
            b.shape()
        )));
    }
    if let Some(mask) = mask {
        if mask.len() != a.pixels() {
            return Err(Error::invalid(format!(
                "{metric}: the mask has {} entries but the images have {}x{} = {} pixels",
                mask.len(),
                a.width,
                a.height,
                a.pixels()
            )));
        }
        if !mask.iter().any(|&m| m) {
            return Err(Error::invalid(format!(
                "{metric}: the mask selects no pixel"
            )));
        }
    }
    Ok(())
}
