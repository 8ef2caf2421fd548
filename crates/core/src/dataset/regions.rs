//! Region maps: which part of the subject each pixel of a test image shows
//! (`test/regions/<camera>/<index:06>.png`, 8-bit grey labels, [`Region`]),
//! so that eval can compare the mean colour of the skin and of the hair
//! with the ground truth. A synthetic capture knows them from its texture
//! maps; other datasets may have none.

use super::grey8::{read_grey8, write_grey8};
use crate::{Error, Result};
use std::path::Path;

/// The labels of a region map (0 is none of them: background, silhouette
/// edges and region borders).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Region {
    /// Skin (freckles and moles included).
    Skin = 1,
    /// Hair.
    Hair = 2,
    /// Lips, brows and eyes.
    Feature = 3,
}

impl Region {
    /// Every region, in label order.
    pub const ALL: [Region; 3] = [Region::Skin, Region::Hair, Region::Feature];

    /// The name eval reports it by.
    pub fn name(self) -> &'static str {
        match self {
            Region::Skin => "skin",
            Region::Hair => "hair",
            Region::Feature => "features",
        }
    }
}

/// The largest label a region map may hold.
pub const MAX_LABEL: u8 = Region::Feature as u8;

/// Writes `labels` (`width * height` values, 0 or a [`Region`] label, row
/// major) as an 8-bit grey PNG at `path`, atomically.
pub fn write_regions(path: &Path, width: u32, height: u32, labels: &[u8]) -> Result<()> {
    if let Some(i) = labels.iter().position(|&v| v > MAX_LABEL) {
        return Err(Error::invalid(format!(
            "refusing to write {}: pixel {i} has label {}; labels are 0..={MAX_LABEL}",
            path.display(),
            labels[i]
        )));
    }
    write_grey8(path, width, height, labels, "region map")
}

/// Reads the region map at `path`: an 8-bit grey PNG of `width x height`
/// (the camera's size) whose values are labels `0..=`[`MAX_LABEL`].
pub fn read_regions(path: &Path, width: u32, height: u32) -> Result<Vec<u8>> {
    let labels = read_grey8(path, width, height, "region map", "labels")?;
    if let Some(i) = labels.iter().position(|&v| v > MAX_LABEL) {
        return Err(Error::format(
            path,
            format!(
                "pixel {i} has label {}; labels are 0 (none), 1 (skin), 2 (hair), 3 (lips, brows, eyes)",
                labels[i]
            ),
        ));
    }
    Ok(labels)
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::codecs::png::PngEncoder;
    use image::{ExtendedColorType, ImageEncoder};

    #[test]
    fn labels_round_trip_and_bad_ones_are_refused() {
        let dir = std::env::temp_dir().join(format!("travatar-regions-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("r.png");
        let labels = [0u8, 1, 2, 3, 1, 2];
        write_regions(&p, 3, 2, &labels).unwrap();
        assert_eq!(read_regions(&p, 3, 2).unwrap(), labels);
        let e = read_regions(&p, 2, 3).unwrap_err().to_string();
        assert!(e.contains("r.png") && e.contains("3x2"), "{e}");
        let e = write_regions(&p, 3, 2, &[0, 1, 2, 3, 4, 0])
            .unwrap_err()
            .to_string();
        assert!(e.contains("label 4"), "{e}");
        // A grey PNG with a label past the last is refused by name.
        let mut out = Vec::new();
        PngEncoder::new(&mut out)
            .write_image(&[0u8, 9, 0, 0, 0, 0], 3, 2, ExtendedColorType::L8)
            .unwrap();
        std::fs::write(&p, out).unwrap();
        let e = read_regions(&p, 3, 2).unwrap_err().to_string();
        assert!(e.contains("r.png") && e.contains("label 9"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
