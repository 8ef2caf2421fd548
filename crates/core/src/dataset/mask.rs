//! Foreground masks: the exact coverage a synthetic capture records for its
//! test frames (`test/masks/<camera>/<index:06>.png`, 8-bit grey, 255 =
//! fully covered by the subject), and the rule that stands in for it where
//! a dataset has none: where the image differs from its background plate,
//! dilated.

use super::grey8::{read_grey8, write_grey8};
use crate::imageio::LinearImage;
use crate::{Error, Result};
use std::path::Path;

/// Pixels whose coverage exceeds this count as foreground.
pub const COVERAGE_THRESHOLD: f32 = 0.5 / 255.0;

/// Pixels of the plate-difference mask are grown by this many pixels (a
/// disc) to take in the soft edge the threshold misses.
pub const PLATE_MASK_DILATION: usize = 2;

/// Writes `coverage` (`width * height` values in `[0, 1]`, row major) as an
/// 8-bit grey PNG at `path`, atomically.
pub fn write_mask(path: &Path, width: u32, height: u32, coverage: &[f32]) -> Result<()> {
    if let Some(i) = coverage.iter().position(|v| !v.is_finite()) {
        return Err(Error::invalid(format!(
            "refusing to write {}: coverage of pixel {i} is not finite",
            path.display()
        )));
    }
    let bytes: Vec<u8> = coverage
        .iter()
        .map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
        .collect();
    write_grey8(path, width, height, &bytes, "mask")
}

/// Reads the coverage mask at `path`, which must be an 8-bit grey PNG of
/// `width x height` (the camera's size): `width * height` values in `[0, 1]`.
pub fn read_mask(path: &Path, width: u32, height: u32) -> Result<Vec<f32>> {
    let b = read_grey8(path, width, height, "mask", "coverage, 255 = subject")?;
    Ok(b.iter().map(|&v| v as f32 / 255.0).collect())
}

/// The pixels of `coverage` above [`COVERAGE_THRESHOLD`].
pub fn coverage_mask(coverage: &[f32]) -> Vec<bool> {
    coverage.iter().map(|&c| c > COVERAGE_THRESHOLD).collect()
}

/// Where `image` differs from its background `plate` (same size and
/// channels): the per-pixel mean absolute difference over channels above a
/// quarter of its 99th percentile, and above 0.01 (the rule the trainer's
/// visual hull uses). Not dilated; see [`plate_difference_mask`].
pub fn plate_difference(image: &LinearImage, plate: &LinearImage) -> Result<Vec<bool>> {
    if (image.width, image.height, image.channels) != (plate.width, plate.height, plate.channels) {
        return Err(Error::invalid(format!(
            "plate difference: image is {}x{}x{}, plate {}x{}x{}",
            image.width, image.height, image.channels, plate.width, plate.height, plate.channels
        )));
    }
    let ch = image.channels as usize;
    let diff: Vec<f32> = image
        .data
        .chunks(ch)
        .zip(plate.data.chunks(ch))
        .map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).abs()).sum::<f32>() / ch as f32)
        .collect();
    if diff.is_empty() {
        return Ok(Vec::new());
    }
    let mut sorted = diff.clone();
    sorted.sort_by(f32::total_cmp);
    let p99 = sorted[(sorted.len() * 99 / 100).min(sorted.len() - 1)];
    let thr = (0.25 * p99).max(0.01);
    Ok(diff.iter().map(|d| *d > thr).collect())
}

/// The foreground of an image without a recorded mask:
/// [`plate_difference`] dilated by [`PLATE_MASK_DILATION`] pixels.
pub fn plate_difference_mask(image: &LinearImage, plate: &LinearImage) -> Result<Vec<bool>> {
    let m = plate_difference(image, plate)?;
    Ok(dilate(
        &m,
        image.width as usize,
        image.height as usize,
        PLATE_MASK_DILATION,
    ))
}

/// `mask` (`width * height`, row major) grown by a disc of `radius` pixels.
pub fn dilate(mask: &[bool], width: usize, height: usize, radius: usize) -> Vec<bool> {
    let r = radius as isize;
    let offsets: Vec<(isize, isize)> = (-r..=r)
        .flat_map(|dy| (-r..=r).map(move |dx| (dx, dy)))
        .filter(|(dx, dy)| dx * dx + dy * dy <= r * r)
        .collect();
    let mut out = vec![false; mask.len()];
    for y in 0..height {
        for x in 0..width {
            if !mask[y * width + x] {
                continue;
            }
            for &(dx, dy) in &offsets {
                let (nx, ny) = (x as isize + dx, y as isize + dy);
                if nx >= 0 && ny >= 0 && (nx as usize) < width && (ny as usize) < height {
                    out[ny as usize * width + nx as usize] = true;
                }
            }
        }
    }
    out
}

/// The bounding box `(x0, y0, x1, y1)` (exclusive ends) of the set pixels
/// of `mask`, grown by `margin` pixels and clipped to the image; `None`
/// when no pixel is set.
pub fn bounding_box(
    mask: &[bool],
    width: usize,
    height: usize,
    margin: usize,
) -> Option<(usize, usize, usize, usize)> {
    let mut b: Option<(usize, usize, usize, usize)> = None;
    for (i, _) in mask.iter().enumerate().filter(|(_, m)| **m) {
        let (x, y) = (i % width, i / width);
        b = Some(match b {
            None => (x, y, x + 1, y + 1),
            Some((x0, y0, x1, y1)) => (x0.min(x), y0.min(y), x1.max(x + 1), y1.max(y + 1)),
        });
    }
    b.map(|(x0, y0, x1, y1)| {
        (
            x0.saturating_sub(margin),
            y0.saturating_sub(margin),
            (x1 + margin).min(width),
            (y1 + margin).min(height),
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_mask_round_trips_through_its_png_at_8_bits() {
        let dir = std::env::temp_dir().join(format!("travatar-mask-{}", std::process::id()));
        let p = dir.join("m.png");
        let cov: Vec<f32> = (0..12).map(|i| i as f32 / 11.0).collect();
        write_mask(&p, 4, 3, &cov).unwrap();
        let back = read_mask(&p, 4, 3).unwrap();
        for (a, b) in cov.iter().zip(&back) {
            assert!((a - b).abs() <= 0.5 / 255.0 + 1e-6, "{a} vs {b}");
        }
        let e = read_mask(&p, 3, 4).unwrap_err().to_string();
        assert!(e.contains("m.png") && e.contains("4x3"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn dilation_grows_a_pixel_into_a_disc() {
        let (w, h) = (7, 7);
        let mut m = vec![false; w * h];
        m[3 * w + 3] = true;
        let d = dilate(&m, w, h, 2);
        assert_eq!(d.iter().filter(|v| **v).count(), 13);
        assert!(d[3 * w + 1] && d[w + 3] && !d[w + 1]);
        assert_eq!(bounding_box(&d, w, h, 0), Some((1, 1, 6, 6)));
        assert_eq!(bounding_box(&d, w, h, 3), Some((0, 0, 7, 7)));
        assert_eq!(bounding_box(&[false; 4], 2, 2, 1), None);
    }

    #[test]
    fn the_plate_difference_finds_the_subject_and_not_the_noise() {
        let (w, h) = (10usize, 10usize);
        let plate = LinearImage::new(w as u32, h as u32, 1, vec![0.2; w * h]).unwrap();
        let mut data: Vec<f32> = (0..w * h).map(|i| 0.2 + 0.001 * (i % 3) as f32).collect();
        for y in 4..6 {
            for x in 4..6 {
                data[y * w + x] = 0.8;
            }
        }
        let img = LinearImage::new(w as u32, h as u32, 1, data).unwrap();
        let m = plate_difference(&img, &plate).unwrap();
        assert_eq!(m.iter().filter(|v| **v).count(), 4);
        let d = plate_difference_mask(&img, &plate).unwrap();
        assert!(d[2 * w + 4] && !d[w + 4]);
    }
}
