//! Images in the units the renderer records: the ground truth in a camera's
//! normalised units and the background plates.

use std::sync::Arc;

use anyhow::{Context, Result};
use travatar_core::dataset::{Backgrounds, Dataset};
use travatar_core::imageio::LinearImage;

/// A linear image as 3 floats per pixel (grey replicated).
pub fn grey_to_rgb(img: &LinearImage) -> Vec<f32> {
    if img.channels == 1 {
        img.data.iter().flat_map(|v| [*v; 3]).collect()
    } else {
        img.data.clone()
    }
}

/// The ground truth in the camera's units (`clamp(g x, 0, 1)`, 3 per pixel).
pub fn target_units(img: &LinearImage, gain: f32) -> Vec<f32> {
    grey_to_rgb(img)
        .into_iter()
        .map(|v| (v * gain).clamp(0.0, 1.0))
        .collect()
}

/// The background plate of a training or test frame, if the dataset has plates.
pub fn plate(
    ds: &Dataset,
    camera: &str,
    frame: u64,
    test: bool,
) -> Result<Option<Arc<LinearImage>>> {
    if ds.manifest().backgrounds == Backgrounds::None {
        return Ok(None);
    }
    let p = if test {
        ds.test_background(camera, frame)
    } else {
        ds.background(camera, frame)
    };
    Ok(Some(p.with_context(|| {
        format!("background of camera {camera}, frame {frame}")
    })?))
}
