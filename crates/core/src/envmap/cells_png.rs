//! A picture of the cells over the map, like the paper's appendix figure: the
//! map tone-mapped to sRGB, cell boundaries in white, light positions in red.

use super::direction::direction_pixel;
use super::{CellTable, EnvMap};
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
    let luma: f64 =
        map.rgb.chunks_exact(3).map(|p| 0.2126 * p[0] as f64 + 0.7152 * p[1] as f64 + 0.0722 * p[2] as f64).sum::<f64>()
            / (w * h) as f64;
    let gain = if luma > 0.0 { 0.18 / luma } else { 1.0 };
    let mut out: Vec<u8> = map
        .rgb
        .iter()
        .map(|v| {
            let x = *v as f64 * gain;
            srgb_byte(x / (1.0 + x))
        })
        .collect();
    for j in 0..h {
        for i in 0..w {
            let c = table.cell_of(i, j);
            let edge = (i + 1 < w && table.cell_of(i + 1, j) != c) || (j + 1 < h && table.cell_of(i, j + 1) != c);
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

/// Draws the cells (see [`draw`]) and writes them as a PNG, atomically.
pub fn write_png(map: &EnvMap, table: &CellTable, path: &Path) -> Result<()> {
    let pixels = draw(map, table)?;
    let mut bytes = Vec::new();
    image::codecs::png::PngEncoder::new(&mut bytes)
        .write_image(&pixels, map.width as u32, map.height as u32, image::ExtendedColorType::Rgb8)
        .map_err(|e| Error::format(path, format!("cannot encode PNG: {e}")))?;
    io::write_atomic(path, &bytes)
}

/// Linear [0, 1] to an sRGB-encoded byte.
fn srgb_byte(x: f64) -> u8 {
    let x = x.clamp(0.0, 1.0);
    let s = if x <= 0.003_130_8 { 12.92 * x } else { 1.055 * x.powf(1.0 / 2.4) - 0.055 };
    (s * 255.0 + 0.5) as u8
}

use image::ImageEncoder;
