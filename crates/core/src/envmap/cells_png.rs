//! A picture of the cells over the map, like the paper's appendix figure: the
//! map tone-mapped to sRGB, cell boundaries in white, light positions in red.

use super::direction::direction_pixel;
use super::{CellTable, EnvMap, LightVector};
use crate::{Error, Result, io};
use std::path::Path;

/// Draws `table`'s cells and light positions over `map` as an 8-bit sRGB
/// image (`3 * width * height` bytes).
pub fn draw(map: &EnvMap, table: &CellTable) -> Result<Vec<u8>> {
    let (w, h) = (map.width, map.height);
    if table.width() != w || table.height() != h {
        return Err(Error::invalid(format!(
            "cannot draw cells of a {}x{} table over a {w}x{h} map",
            table.width(),
            table.height()
        )));
    }
    let gain = preview_gain(map);
    let mut out: Vec<u8> = map.rgb.iter().map(|v| tone_map(*v as f64 * gain)).collect();
    for j in 0..h {
        for i in 0..w {
            let c = table.cell_of(i, j);
            let edge = (i + 1 < w && table.cell_of(i + 1, j) != c)
                || (j + 1 < h && table.cell_of(i, j + 1) != c);
            if edge {
                for v in &mut out[3 * (j * w + i)..3 * (j * w + i) + 3] {
                    *v = ((*v as u16 + 3 * 255) / 4) as u8;
                }
            }
        }
    }
    let radius = (w / 512).max(1) as isize;
    for d in table.light_directions() {
        let (ci, cj) = direction_pixel(*d, w, h);
        for dj in -radius..=radius {
            for di in -radius..=radius {
                let (i, j) = (ci as isize + di, cj as isize + dj);
                if i >= 0 && j >= 0 && (i as usize) < w && (j as usize) < h {
                    let k = 3 * (j as usize * w + i as usize);
                    out[k..k + 3].copy_from_slice(&[255, 32, 32]);
                }
            }
        }
    }
    Ok(out)
}

/// The light vector drawn back onto the map: every pixel takes the colour of
/// its cell's light, tone-mapped with `gain` (use [`preview_gain`] of the map
/// to compare it with [`draw`]'s picture). It shows what the light stage
/// plays for the map.
pub fn draw_lights(table: &CellTable, light: &LightVector, gain: f64) -> Result<Vec<u8>> {
    if light.len() != table.n_lights() {
        return Err(Error::invalid(format!(
            "light vector has {} lights, the cell table {}",
            light.len(),
            table.n_lights()
        )));
    }
    let (w, h) = (table.width(), table.height());
    let mut out = Vec::with_capacity(3 * w * h);
    for j in 0..h {
        for i in 0..w {
            let k = table.cell_of(i, j);
            for c in 0..3 {
                out.push(tone_map(light.channel(c)[k] as f64 * gain));
            }
        }
    }
    Ok(out)
}

/// The exposure that maps the map's mean luminance to mid-grey (0.18) in the
/// previews.
pub fn preview_gain(map: &EnvMap) -> f64 {
    let n = (map.width * map.height).max(1) as f64;
    let luma: f64 = map
        .rgb
        .chunks_exact(3)
        .map(|p| 0.2126 * p[0] as f64 + 0.7152 * p[1] as f64 + 0.0722 * p[2] as f64)
        .sum::<f64>()
        / n;
    if luma > 0.0 { 0.18 / luma } else { 1.0 }
}

/// Encodes an 8-bit sRGB image as PNG and writes it atomically.
pub fn write_srgb_png(pixels: &[u8], width: usize, height: usize, path: &Path) -> Result<()> {
    let mut bytes = Vec::new();
    image::codecs::png::PngEncoder::new(&mut bytes)
        .write_image(
            pixels,
            width as u32,
            height as u32,
            image::ExtendedColorType::Rgb8,
        )
        .map_err(|e| Error::format(path, format!("cannot encode PNG: {e}")))?;
    io::write_atomic(path, &bytes)
}

/// Draws the cells (see [`draw`]) and writes them as a PNG, atomically.
pub fn write_png(map: &EnvMap, table: &CellTable, path: &Path) -> Result<()> {
    write_srgb_png(&draw(map, table)?, map.width, map.height, path)
}

/// Reinhard tone mapping of a linear value, then sRGB encoding to a byte.
fn tone_map(x: f64) -> u8 {
    srgb_byte(x / (1.0 + x))
}

/// Linear [0, 1] to an sRGB-encoded byte.
fn srgb_byte(x: f64) -> u8 {
    let x = x.clamp(0.0, 1.0);
    let s = if x <= 0.003_130_8 {
        12.92 * x
    } else {
        1.055 * x.powf(1.0 / 2.4) - 0.055
    };
    (s * 255.0 + 0.5) as u8
}

use image::ImageEncoder;
