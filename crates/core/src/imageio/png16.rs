//! 16-bit linear PNG (with a gain) and 8-bit sRGB PNG (read and linearised).

use super::{LinearImage, check_gain};
use crate::{Error, Result, io};
use image::codecs::png::{CompressionType, FilterType, PngDecoder, PngEncoder};
use image::{DynamicImage, ExtendedColorType, ImageEncoder};
use std::path::Path;

/// Writes `image` as a 16-bit linear PNG, atomically: each sample is
/// `round(clamp(x * gain, 0, 1) * 65535)` (NaN is written as 0). Grey images
/// are colour type 0, RGB ones colour type 2.
pub fn write_png16(path: &Path, image: &LinearImage, gain: f32) -> Result<()> {
    let refuse = |m: String| Error::invalid(format!("refusing to write {}: {m}", path.display()));
    image.validate().map_err(refuse)?;
    check_gain(gain).map_err(refuse)?;
    let samples: Vec<u16> = image
        .data
        .iter()
        .map(|&x| {
            let v = x * gain;
            if v.is_nan() {
                0
            } else {
                (v.clamp(0.0, 1.0) * 65535.0).round() as u16
            }
        })
        .collect();
    let bytes: Vec<u8> = samples.iter().flat_map(|s| s.to_ne_bytes()).collect();
    let colour = if image.channels == 1 {
        ExtendedColorType::L16
    } else {
        ExtendedColorType::Rgb16
    };
    let mut out = Vec::with_capacity(bytes.len() / 2 + 1024);
    PngEncoder::new_with_quality(&mut out, CompressionType::Fast, FilterType::Adaptive)
        .write_image(&bytes, image.width, image.height, colour)
        .map_err(|e| Error::invalid(format!("{}: cannot encode PNG: {e}", path.display())))?;
    io::write_atomic(path, &out)
}

fn decode(path: &Path) -> Result<DynamicImage> {
    let bytes = io::read(path)?;
    let decoder = PngDecoder::new(std::io::Cursor::new(bytes))
        .map_err(|e| Error::format(path, format!("not a readable PNG file: {e}")))?;
    let (w, h) = image::ImageDecoder::dimensions(&decoder);
    super::check_image_size(path, "IHDR", w.into(), h.into())?;
    DynamicImage::from_decoder(decoder)
        .map_err(|e| Error::format(path, format!("cannot decode PNG pixels: {e}")))
}

/// Reads a 16-bit linear PNG (grey or RGB): each sample divided by
/// `65535 * gain`. Any other PNG (8-bit, alpha, palette) is refused with a
/// message saying what it is.
pub fn read_png16(path: &Path, gain: f32) -> Result<LinearImage> {
    check_gain(gain).map_err(|m| Error::format(path, m))?;
    let image = decode(path)?;
    let (width, height) = (image.width(), image.height());
    let (channels, samples) = match image {
        DynamicImage::ImageLuma16(b) => (1, b.into_raw()),
        DynamicImage::ImageRgb16(b) => (3, b.into_raw()),
        other => {
            return Err(Error::format(
                path,
                format!(
                    "PNG is {:?}; expected a 16-bit linear grey or RGB PNG without alpha",
                    other.color()
                ),
            ));
        }
    };
    let scale = 1.0 / (65535.0 * gain);
    let data = samples.iter().map(|&s| s as f32 * scale).collect();
    LinearImage::new(width, height, channels, data).map_err(|e| Error::format(path, e.to_string()))
}

/// The linear value of an sRGB-encoded value in `[0, 1]` (IEC 61966-2-1).
pub fn srgb_to_linear(v: f32) -> f32 {
    if v <= 0.04045 {
        v / 12.92
    } else {
        ((v + 0.055) / 1.055).powf(2.4)
    }
}

/// Reads an 8-bit sRGB PNG (grey, grey + alpha, RGB or RGBA; alpha is
/// dropped) and linearises it: samples in `[0, 1]`, linear. A 16-bit PNG is
/// refused (it is taken to be linear already: read it with [`read_png16`]).
pub fn read_srgb_png(path: &Path) -> Result<LinearImage> {
    let image = decode(path)?;
    let (width, height) = (image.width(), image.height());
    let table: Vec<f32> = (0..256).map(|i| srgb_to_linear(i as f32 / 255.0)).collect();
    let lin = |s: &[u8]| s.iter().map(|&v| table[v as usize]).collect::<Vec<f32>>();
    let (channels, data) = match image {
        DynamicImage::ImageLuma8(b) => (1, lin(b.as_raw())),
        DynamicImage::ImageRgb8(b) => (3, lin(b.as_raw())),
        DynamicImage::ImageLumaA8(b) => {
            let grey: Vec<u8> = b.as_raw().chunks_exact(2).map(|p| p[0]).collect();
            (1, lin(&grey))
        }
        DynamicImage::ImageRgba8(b) => {
            let rgb: Vec<u8> = b
                .as_raw()
                .chunks_exact(4)
                .flat_map(|p| [p[0], p[1], p[2]])
                .collect();
            (3, lin(&rgb))
        }
        other => {
            return Err(Error::format(
                path,
                format!(
                    "PNG is {:?}; expected an 8-bit sRGB PNG (16-bit PNGs are read as linear)",
                    other.color()
                ),
            ));
        }
    };
    LinearImage::new(width, height, channels, data).map_err(|e| Error::format(path, e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp_dir(tag: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("travatar-png16-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn png16_round_trips_within_a_step_and_clamps() {
        let dir = temp_dir("rt");
        let p = dir.join("a.png");
        let data = vec![0.0, 0.25, 0.5, 1.0, 2.0, -1.0];
        let img = LinearImage::new(2, 1, 3, data).unwrap();
        write_png16(&p, &img, 2.0).unwrap();
        let back = read_png16(&p, 2.0).unwrap();
        assert_eq!((back.width, back.height, back.channels), (2, 1, 3));
        let expect = [0.0, 0.25, 0.5, 0.5, 0.5, 0.0];
        for (a, b) in back.data.iter().zip(expect) {
            assert!((a - b).abs() <= 0.5 / 65535.0 / 2.0 + 1e-7, "{a} vs {b}");
        }
        let grey = LinearImage::new(1, 2, 1, vec![0.1, 0.9]).unwrap();
        write_png16(&p, &grey, 1.0).unwrap();
        let back = read_png16(&p, 1.0).unwrap();
        assert_eq!(back.channels, 1);
        assert!((back.data[1] - 0.9).abs() < 1e-5);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn srgb_pngs_are_linearised_and_8_bit_is_not_linear_png() {
        let dir = temp_dir("srgb");
        let p = dir.join("s.png");
        image::RgbImage::from_raw(2, 1, vec![0, 128, 255, 255, 10, 0])
            .unwrap()
            .save(&p)
            .unwrap();
        let img = read_srgb_png(&p).unwrap();
        assert_eq!(img.data[0], 0.0);
        assert!((img.data[1] - 0.21586).abs() < 1e-4, "{}", img.data[1]);
        assert_eq!(img.data[2], 1.0);
        let e = read_png16(&p, 1.0).unwrap_err().to_string();
        assert!(e.contains("s.png") && e.contains("16-bit"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
