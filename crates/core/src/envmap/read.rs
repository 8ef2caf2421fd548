//! Reading lat-long environment maps from `.exr` (exr crate) and `.hdr`
//! (Radiance RGBE, image crate), with the checks real maps need.
//!
//! **Size limits.** A map is at most [`MAX_MAP_WIDTH`] x [`MAX_MAP_HEIGHT`]
//! pixels (16384 x 8192, a "16k" lat-long map). The size a file claims (an
//! EXR's data window, a Radiance resolution line) is checked against these
//! limits and against the bytes the file holds *before* any pixel memory is
//! allocated, so a corrupt or hostile header is an error naming the file, the
//! field and the limit, never a multi-gigabyte allocation.

use crate::{Error, Result, io};
use std::path::Path;

/// Widest map the readers accept, in pixels.
pub const MAX_MAP_WIDTH: usize = 16384;
/// Highest map the readers accept, in pixels.
pub const MAX_MAP_HEIGHT: usize = 8192;

/// Checks a map size claimed by `field` of the file at `path` against
/// [`MAX_MAP_WIDTH`] x [`MAX_MAP_HEIGHT`].
fn check_map_size(path: &Path, field: &str, width: usize, height: usize) -> Result<()> {
    if width == 0 || height == 0 {
        return Err(Error::format(
            path,
            format!("{field}: the map has no pixels ({width}x{height})"),
        ));
    }
    if width > MAX_MAP_WIDTH || height > MAX_MAP_HEIGHT {
        return Err(Error::format(
            path,
            format!(
                "{field}: {width}x{height} pixels is larger than the environment map limit of \
                 {MAX_MAP_WIDTH}x{MAX_MAP_HEIGHT}"
            ),
        ));
    }
    Ok(())
}

/// A lat-long environment map in memory: linear RGB radiance, interleaved,
/// row by row from the top row (straight up) down.
#[derive(Clone, Debug, PartialEq)]
pub struct EnvMap {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `3 * width * height` non-negative finite values.
    pub rgb: Vec<f32>,
}

/// What loading had to fix in a map.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LoadReport {
    /// Channel samples below zero that were clamped to 0.
    pub clamped_negative: usize,
    /// The file's lossy compression (e.g. `"DWAA"`), which can leave small
    /// negative samples; `None` for an uncompressed or losslessly compressed
    /// file, whose negative samples are in the data itself.
    pub lossy_compression: Option<&'static str>,
}

impl LoadReport {
    /// A warning about the clamped samples of the file `what`, saying where
    /// they come from (lossy compression, or the file's own data); `None`
    /// when nothing was clamped.
    pub fn negative_warning(&self, what: &str) -> Option<String> {
        if self.clamped_negative == 0 {
            return None;
        }
        let n = self.clamped_negative;
        Some(match self.lossy_compression {
            Some(c) => format!(
                "{what}: {n} negative samples (left by its lossy {c} compression) clamped to 0"
            ),
            None => format!(
                "{what}: {n} negative samples in a file without lossy compression \
                 (the data itself is negative) clamped to 0"
            ),
        })
    }
}

impl EnvMap {
    /// A map of one constant colour (for tests and defaults).
    pub fn constant(width: usize, height: usize, rgb: [f32; 3]) -> EnvMap {
        EnvMap {
            width,
            height,
            rgb: rgb
                .iter()
                .copied()
                .cycle()
                .take(3 * width * height)
                .collect(),
        }
    }

    /// Builds a map from interleaved RGB data, clamping negative samples to 0
    /// and refusing non-finite ones; `what` names the source in messages.
    pub fn from_rgb(
        width: usize,
        height: usize,
        mut rgb: Vec<f32>,
        what: &str,
    ) -> Result<(EnvMap, LoadReport)> {
        if width == 0 || height == 0 {
            return Err(Error::invalid(format!(
                "{what}: the map has no pixels ({width}x{height})"
            )));
        }
        if rgb.len() != 3 * width * height {
            return Err(Error::invalid(format!(
                "{what}: {} samples for a {width}x{height} RGB map (expected {})",
                rgb.len(),
                3 * width * height
            )));
        }
        let bad = rgb.iter().filter(|v| !v.is_finite()).count();
        if bad > 0 {
            let first = rgb.iter().position(|v| !v.is_finite()).unwrap_or(0);
            let px = first / 3;
            return Err(Error::invalid(format!(
                "{what}: {bad} samples are NaN or infinite (first at pixel x={}, y={}, channel {}); \
                 an environment map must hold finite radiance",
                px % width,
                px / width,
                ["R", "G", "B"][first % 3]
            )));
        }
        let mut report = LoadReport::default();
        for v in &mut rgb {
            if *v < 0.0 {
                *v = 0.0;
                report.clamped_negative += 1;
            }
        }
        Ok((EnvMap { width, height, rgb }, report))
    }

    /// Loads a `.exr` or `.hdr` lat-long map of at most [`MAX_MAP_WIDTH`] x
    /// [`MAX_MAP_HEIGHT`] pixels; a larger size, or one the file's bytes
    /// cannot hold, is refused before the pixels are allocated.
    pub fn load(path: &Path) -> Result<(EnvMap, LoadReport)> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        let (w, h, rgb, lossy) = match ext.as_deref() {
            Some("exr") => read_exr(path)?,
            Some("hdr") => {
                let (w, h, rgb) = read_hdr(path)?;
                (w, h, rgb, None)
            }
            _ => {
                return Err(Error::format(
                    path,
                    "unknown environment map type: expected a lat-long .exr or .hdr (Radiance RGBE) file",
                ));
            }
        };
        let what = path.display().to_string();
        let (map, mut report) = EnvMap::from_rgb(w, h, rgb, &what).map_err(|e| match e {
            Error::Invalid(m) => {
                Error::format(path, m.trim_start_matches(&format!("{what}: ")).to_string())
            }
            e => e,
        })?;
        report.lossy_compression = lossy;
        Ok((map, report))
    }

    /// Mean radiance per channel over the sphere (solid-angle weighted).
    pub fn mean_radiance(&self) -> [f64; 3] {
        let mut acc = [0.0f64; 3];
        let mut total = 0.0;
        for (j, row) in self.rgb.chunks_exact(3 * self.width).enumerate() {
            let w = super::direction::row_solid_angle(j, self.width, self.height);
            total += w * self.width as f64;
            for px in row.chunks_exact(3) {
                for c in 0..3 {
                    acc[c] += w * px[c] as f64;
                }
            }
        }
        acc.map(|a| a / total)
    }
}

/// The name of a lossy EXR compression; `None` for lossless ones.
fn lossy_name(c: exr::prelude::Compression) -> Option<&'static str> {
    use exr::prelude::Compression as C;
    match c {
        C::PXR24 => Some("PXR24"),
        C::B44 => Some("B44"),
        C::B44A => Some("B44A"),
        C::DWAA(_) => Some("DWAA"),
        C::DWAB(_) => Some("DWAB"),
        _ => None,
    }
}

type ExrPixels = (usize, usize, Vec<f32>, Option<&'static str>);

fn read_exr(path: &Path) -> Result<ExrPixels> {
    use exr::prelude::{Compression, read_first_rgba_layer_from_file};
    let bytes = io::read(path)?;
    let meta = exr::meta::MetaData::read_from_buffered(std::io::Cursor::new(&bytes), false)
        .map_err(|e| Error::format(path, format!("not a readable OpenEXR file: {e}")))?;
    let header = meta
        .headers
        .first()
        .ok_or_else(|| Error::format(path, "OpenEXR file has no image part"))?;
    if matches!(
        header.compression,
        Compression::HTJ2K32 | Compression::HTJ2K256
    ) {
        return Err(Error::format(
            path,
            format!(
                "uses {}, which this reader cannot decode; convert it to a lossless compression first, \
                 e.g. `oiiotool IN.exr --compression zip -o OUT.exr` or scripts/convert_hdri.py",
                header.compression
            ),
        ));
    }
    for (k, h) in meta.headers.iter().enumerate() {
        let size = h.layer_size;
        check_map_size(
            path,
            &format!("dataWindow of part {k}"),
            size.width(),
            size.height(),
        )?;
        // Every pixel chunk needs an 8-byte entry in the offset table, and an
        // uncompressed part all its samples: a file shorter than that cannot
        // hold the size it claims.
        let chunks = h.chunk_count as u64;
        let mut need = chunks.saturating_mul(8);
        if h.compression == Compression::Uncompressed {
            let per_pixel: u64 = h
                .channels
                .list
                .iter()
                .map(|c| c.sample_type.bytes_per_sample() as u64)
                .sum();
            need = need.saturating_add(
                (size.width() as u64 * size.height() as u64).saturating_mul(per_pixel),
            );
        }
        if (bytes.len() as u64) < need {
            return Err(Error::format(
                path,
                format!(
                    "dataWindow of part {k}: {}x{} pixels need at least {need} bytes, the file has {}",
                    size.width(),
                    size.height(),
                    bytes.len()
                ),
            ));
        }
    }
    let lossy = lossy_name(header.compression);
    let names: Vec<String> = header
        .channels
        .list
        .iter()
        .map(|c| c.name.to_string())
        .collect();
    for c in ["R", "G", "B"] {
        if !names.iter().any(|n| n == c) {
            return Err(Error::format(
                path,
                format!(
                    "OpenEXR file has no {c} channel (channels: {names:?}); expected an RGB lat-long map"
                ),
            ));
        }
    }
    let image = read_first_rgba_layer_from_file(
        path,
        |size, _| (size.width(), vec![0.0f32; 3 * size.area()]),
        |(w, px): &mut (usize, Vec<f32>), pos, (r, g, b, _a): (f32, f32, f32, f32)| {
            let k = 3 * (pos.y() * *w + pos.x());
            px[k] = r;
            px[k + 1] = g;
            px[k + 2] = b;
        },
    )
    .map_err(|e| Error::format(path, format!("cannot decode OpenEXR pixels: {e}")))?;
    let size = image.layer_data.size;
    Ok((
        size.width(),
        size.height(),
        image.layer_data.channel_data.pixels.1,
        lossy,
    ))
}

/// Parses a Radiance header (the lines up to the blank line, then the
/// resolution line, e.g. `-Y 512 +X 1024`): `(width, height, bytes)` where
/// `bytes` is the offset of the first scanline.
fn hdr_size(path: &Path, bytes: &[u8]) -> Result<(usize, usize, usize)> {
    let bad = |m: String| Error::format(path, m);
    let mut at = 0;
    let mut line = || -> Option<&[u8]> {
        let rest = bytes.get(at..)?;
        let end = rest.iter().position(|&b| b == b'\n')?;
        at += end + 1;
        Some(&rest[..end])
    };
    // Header lines end with an empty one; a header is a few hundred bytes.
    loop {
        match line() {
            Some([]) => break,
            Some(_) => {}
            None => {
                return Err(bad(
                    "not a readable Radiance .hdr file: the header has no end (no empty line)"
                        .into(),
                ));
            }
        }
    }
    let res = line()
        .ok_or_else(|| bad("not a readable Radiance .hdr file: no resolution line".into()))?;
    let text = String::from_utf8_lossy(res);
    let words: Vec<&str> = text.split_whitespace().collect();
    let (height, width) = match words.as_slice() {
        ["-Y", h, "+X", w] => (h.parse::<u64>().ok(), w.parse::<u64>().ok()),
        _ => (None, None),
    };
    let (Some(height), Some(width)) = (height, width) else {
        return Err(bad(format!(
            "resolution line {text:?}: expected \"-Y HEIGHT +X WIDTH\" (a top-down lat-long map)"
        )));
    };
    let (w, h) = (
        usize::try_from(width).unwrap_or(usize::MAX),
        usize::try_from(height).unwrap_or(usize::MAX),
    );
    check_map_size(path, &format!("resolution line {text:?}"), w, h)?;
    // Every scanline takes at least 4 bytes (a pixel, or a run-length header).
    let left = bytes.len() - at;
    if left / 4 < h {
        return Err(bad(format!(
            "resolution line {text:?}: {h} scanlines need at least {} bytes, the file has {left} after its header",
            4 * h
        )));
    }
    Ok((w, h, at))
}

fn read_hdr(path: &Path) -> Result<(usize, usize, Vec<f32>)> {
    let bytes = io::read(path)?;
    hdr_size(path, &bytes)?;
    let decoder = image::codecs::hdr::HdrDecoder::new(std::io::Cursor::new(bytes))
        .map_err(|e| Error::format(path, format!("not a readable Radiance .hdr file: {e}")))?;
    let image = image::DynamicImage::from_decoder(decoder)
        .map_err(|e| Error::format(path, format!("cannot decode Radiance .hdr pixels: {e}")))?;
    let rgb = image.to_rgb32f();
    Ok((rgb.width() as usize, rgb.height() as usize, rgb.into_raw()))
}
