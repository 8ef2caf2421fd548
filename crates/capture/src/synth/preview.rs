//! sRGB previews of linear images: a contact sheet of tiles.

use anyhow::Result;
use std::path::Path;
use travatar_core::envmap::cells_png::write_srgb_png;
use travatar_core::imageio::LinearImage;

fn srgb(x: f32) -> u8 {
    let x = x.clamp(0.0, 1.0);
    let s = if x <= 0.003_130_8 {
        12.92 * x
    } else {
        1.055 * x.powf(1.0 / 2.4) - 0.055
    };
    (s * 255.0 + 0.5) as u8
}

/// Tiles `images` (each shown at `value * gain`, sRGB-encoded) in rows of
/// `per_row`, every tile in a cell of the largest tile's size, and writes
/// the sheet as an 8-bit PNG.
pub fn contact_sheet(images: &[(&LinearImage, f32)], per_row: usize, path: &Path) -> Result<()> {
    let cw = images.iter().map(|i| i.0.width).max().unwrap_or(1) as usize + 2;
    let ch = images.iter().map(|i| i.0.height).max().unwrap_or(1) as usize + 2;
    let cols = per_row.min(images.len()).max(1);
    let rows = images.len().div_ceil(cols);
    let (w, h) = (cols * cw, rows * ch);
    let mut px = vec![16u8; w * h * 3];
    for (n, (im, gain)) in images.iter().enumerate() {
        let (ox, oy) = ((n % cols) * cw + 1, (n / cols) * ch + 1);
        let c = im.channels as usize;
        for y in 0..im.height as usize {
            for x in 0..im.width as usize {
                let s = &im.data[(y * im.width as usize + x) * c..][..c];
                let o = ((oy + y) * w + ox + x) * 3;
                for k in 0..3 {
                    px[o + k] = srgb(s[if c == 1 { 0 } else { k }] * gain);
                }
            }
        }
    }
    write_srgb_png(&px, w, h, path)?;
    Ok(())
}
