//! Reading lat-long environment maps from `.exr` (exr crate) and `.hdr`
//! (Radiance RGBE, image crate), with the checks real maps need.

use crate::{Error, Result, io};
use std::path::Path;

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
    /// Channel samples below zero (left by lossy compression) that were
    /// clamped to 0.
    pub clamped_negative: usize,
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

    /// Loads a `.exr` or `.hdr` lat-long map.
    pub fn load(path: &Path) -> Result<(EnvMap, LoadReport)> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        let (w, h, rgb) = match ext.as_deref() {
            Some("exr") => read_exr(path)?,
            Some("hdr") => read_hdr(path)?,
            _ => {
                return Err(Error::format(
                    path,
                    "unknown environment map type: expected a lat-long .exr or .hdr (Radiance RGBE) file",
                ));
            }
        };
        let what = path.display().to_string();
        EnvMap::from_rgb(w, h, rgb, &what).map_err(|e| match e {
            Error::Invalid(m) => {
                Error::format(path, m.trim_start_matches(&format!("{what}: ")).to_string())
            }
            e => e,
        })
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

fn read_exr(path: &Path) -> Result<(usize, usize, Vec<f32>)> {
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
    ))
}

fn read_hdr(path: &Path) -> Result<(usize, usize, Vec<f32>)> {
    let bytes = io::read(path)?;
    let decoder = image::codecs::hdr::HdrDecoder::new(std::io::Cursor::new(bytes))
        .map_err(|e| Error::format(path, format!("not a readable Radiance .hdr file: {e}")))?;
    let image = image::DynamicImage::from_decoder(decoder)
        .map_err(|e| Error::format(path, format!("cannot decode Radiance .hdr pixels: {e}")))?;
    let rgb = image.to_rgb32f();
    Ok((rgb.width() as usize, rgb.height() as usize, rgb.into_raw()))
}
