//! The training data as the loop sees it: the dataset checked against the
//! run's configuration, its fingerprint, the camera split, the encoder's
//! three views and the images turned into the model's inputs.

use std::sync::Arc;

use anyhow::{Context, Result, bail};
use glam::DVec3;
use travatar_core::config::AvatarConfig;
use travatar_core::dataset::Dataset;
use travatar_core::imageio::LinearImage;
use travatar_core::rig::Rig;

use crate::checkpoint::{DatasetFingerprint, fnv1a64};
use crate::encoder_crop::{CropBox, EncoderCrop};

/// The fingerprint of `ds`: counts, cameras and a hash of its rig, frame
/// records and manifest files.
pub fn fingerprint(ds: &Dataset) -> Result<DatasetFingerprint> {
    let mut bytes = Vec::new();
    for name in [
        travatar_core::dataset::layout::RIG,
        travatar_core::dataset::layout::FRAMES,
        travatar_core::dataset::layout::MANIFEST,
    ] {
        let p = ds.dir().join(name);
        bytes.extend(std::fs::read(&p).with_context(|| format!("reading {}", p.display()))?);
        bytes.push(0);
    }
    Ok(DatasetFingerprint {
        frames: ds.frames().len(),
        lights: ds.rig().n_lights(),
        cameras: cameras_of(ds.rig()),
        hash: format!("{:016x}", fnv1a64(&bytes)),
    })
}

/// `(name, width, height)` of every rig camera, rig order.
pub fn cameras_of(rig: &Rig) -> Vec<(String, u32, u32)> {
    rig.cameras
        .iter()
        .map(|c| (c.name.clone(), c.width, c.height))
        .collect()
}

/// The run's configuration for `preset` on `ds`: the preset's network sizes,
/// with `n_mesh` from the template, `n_lights` from the rig and the image
/// size of the largest camera.
pub fn config_for(mut preset: AvatarConfig, ds: &Dataset, n_mesh: usize) -> AvatarConfig {
    preset.n_mesh = n_mesh;
    preset.n_lights = ds.rig().n_lights();
    let (w, h) = ds
        .rig()
        .cameras
        .iter()
        .map(|c| (c.width as usize, c.height as usize))
        .max_by_key(|(w, h)| w * h)
        .unwrap_or((preset.image_width, preset.image_height));
    preset.image_width = w;
    preset.image_height = h;
    preset
}

/// Refuses a dataset that does not match a run's configuration and cameras:
/// the light count, the camera names and the image sizes must be the ones
/// the run was fitted with. `what` names the run in the message.
pub fn check_matches(
    config: &AvatarConfig,
    cameras: &[(String, u32, u32)],
    ds: &Dataset,
    what: &str,
) -> Result<()> {
    let dir = ds.dir().display();
    let n = ds.rig().n_lights();
    if n != config.n_lights {
        bail!(
            "dataset {dir} does not match {what}: its rig has {n} lights, the run was fitted with {} (light vectors must have the same length)",
            config.n_lights
        );
    }
    let have = cameras_of(ds.rig());
    for (name, w, h) in cameras {
        match have.iter().find(|c| &c.0 == name) {
            None => bail!(
                "dataset {dir} does not match {what}: camera {name:?} of the run is not in the dataset's rig (it has {})",
                have.iter()
                    .map(|c| c.0.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            Some((_, dw, dh)) if (dw, dh) != (w, h) => bail!(
                "dataset {dir} does not match {what}: camera {name:?} images are {dw}x{dh}, the run was fitted on {w}x{h}"
            ),
            _ => {}
        }
    }
    if have.len() != cameras.len() {
        bail!(
            "dataset {dir} does not match {what}: its rig has {} cameras, the run was fitted with {}",
            have.len(),
            cameras.len()
        );
    }
    Ok(())
}

/// Train and held-out cameras: the dataset's split when it has one;
/// otherwise every eighth camera of the rig (rig order, starting at the
/// fourth, never an encoder camera) is held out, at least one when the rig
/// has four or more cameras. Returns `(train, held_out, source)`.
pub fn split_cameras(ds: &Dataset, encoder: &[String; 3]) -> (Vec<String>, Vec<String>, String) {
    if let Some(s) = &ds.manifest().split {
        return (s.train.clone(), s.test.clone(), "dataset".into());
    }
    let names: Vec<String> = ds.rig().cameras.iter().map(|c| c.name.clone()).collect();
    let mut held = Vec::new();
    if names.len() >= 4 {
        let mut i = 3;
        while i < names.len() {
            let mut j = i;
            while j < names.len() && encoder.contains(&names[j]) {
                j += 1;
            }
            if j < names.len() {
                held.push(names[j].clone());
            }
            i += 8;
        }
    }
    let train = names.into_iter().filter(|n| !held.contains(n)).collect();
    (train, held, "fit".into())
}

/// The motion encoder's front, left and right cameras among `candidates`:
/// front is the camera whose horizontal direction from the stage centre is
/// nearest the mean direction of all cameras (rigs face the subject), left
/// and right the cameras furthest turned from it to either side (by the
/// sign of the azimuth about +y). With fewer than three cameras, cameras
/// repeat.
pub fn encoder_cameras(rig: &Rig, candidates: &[String]) -> Result<[String; 3]> {
    let cams: Vec<_> = rig
        .cameras
        .iter()
        .filter(|c| candidates.contains(&c.name))
        .collect();
    if cams.is_empty() {
        bail!("no training camera to feed the motion encoder");
    }
    let dir = |c: &travatar_core::rig::Camera| {
        let p = c.centre();
        let h = DVec3::new(p.x, 0.0, p.z);
        if h.length() > 1e-9 {
            h.normalize()
        } else {
            DVec3::Z
        }
    };
    let mean = cams.iter().map(|c| dir(c)).sum::<DVec3>();
    let mean = if mean.length() > 1e-9 {
        mean.normalize()
    } else {
        dir(cams[0])
    };
    let front = cams
        .iter()
        .max_by(|a, b| dir(a).dot(mean).total_cmp(&dir(b).dot(mean)))
        .unwrap();
    let f = dir(front);
    // Signed azimuth from the front direction about +y.
    let az = |c: &travatar_core::rig::Camera| {
        let d = dir(c);
        f.cross(d).y.atan2(f.dot(d))
    };
    let left = cams.iter().max_by(|a, b| az(a).total_cmp(&az(b))).unwrap();
    let right = cams.iter().min_by(|a, b| az(a).total_cmp(&az(b))).unwrap();
    Ok([front.name.clone(), left.name.clone(), right.name.clone()])
}

/// One grey encoder view: the image's square `crop` (which
/// [`EncoderInput::views`] has checked fits it), area-averaged to
/// `res x res`, normalised to zero mean and unit standard deviation (so the
/// light's brightness does not reach the expression code).
fn encoder_view(img: &LinearImage, res: usize, crop: CropBox) -> Vec<f32> {
    let (w, c) = (img.width as usize, img.channels as usize);
    let (x0, y0, side) = (crop.x0 as usize, crop.y0 as usize, crop.side as usize);
    let grey = |x: usize, y: usize| -> f32 {
        let i = (y * w + x) * c;
        if c == 1 {
            img.data[i]
        } else {
            0.2126 * img.data[i] + 0.7152 * img.data[i + 1] + 0.0722 * img.data[i + 2]
        }
    };
    let mut out = vec![0f32; res * res];
    for (j, row) in out.chunks_mut(res).enumerate() {
        let ya = y0 + j * side / res;
        let yb = (y0 + ((j + 1) * side).div_ceil(res)).max(ya + 1);
        for (i, v) in row.iter_mut().enumerate() {
            let xa = x0 + i * side / res;
            let xb = (x0 + ((i + 1) * side).div_ceil(res)).max(xa + 1);
            let mut s = 0.0;
            for y in ya..yb {
                for x in xa..xb {
                    s += grey(x, y);
                }
            }
            *v = s / ((yb - ya) * (xb - xa)) as f32;
        }
    }
    let n = out.len() as f32;
    let mean = out.iter().sum::<f32>() / n;
    let var = out.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / n;
    let inv = 1.0 / (var.sqrt() + 1e-4);
    out.iter_mut().for_each(|v| *v = (*v - mean) * inv);
    out
}

/// What a run's motion encoder reads: its three cameras, the views' side
/// and where each view is cut from its camera's image.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EncoderInput {
    /// The front, left and right encoder cameras.
    pub cameras: [String; 3],
    /// View side in pixels.
    pub res: usize,
    /// Where each view is cut.
    pub crop: EncoderCrop,
}

impl EncoderInput {
    /// The three encoder views of frame `frame` (a test frame when `test`),
    /// `3 * res * res`.
    ///
    /// # Errors
    /// When an image cannot be read, or the run's crop does not fit a
    /// camera's image (a hand-edited run.json, or another dataset).
    pub fn views(&self, ds: &Dataset, frame: u64, test: bool) -> Result<Vec<f32>> {
        let mut out = Vec::with_capacity(3 * self.res * self.res);
        for (i, c) in self.cameras.iter().enumerate() {
            let img: Arc<LinearImage> = if test {
                ds.test_image(c, frame)?
            } else {
                ds.image(c, frame)?
            };
            let crop = self.crop.box_of(i, img.width, img.height);
            if !crop.fits(img.width, img.height) {
                bail!(
                    "run.json's encoder_crop box {} ({crop:?}) does not fit camera {c}'s {}x{} image",
                    i,
                    img.width,
                    img.height
                );
            }
            out.extend(encoder_view(&img, self.res, crop));
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A grey `w x h` image whose sample at (x, y) is `x + 10 y`.
    fn ramp(w: u32, h: u32) -> LinearImage {
        LinearImage {
            width: w,
            height: h,
            channels: 1,
            data: (0..h)
                .flat_map(|y| (0..w).map(move |x| (x + 10 * y) as f32))
                .collect(),
        }
    }

    /// Undoes the view's normalisation with the crop's own mean and spread.
    fn normalised(v: &[f32]) -> Vec<f32> {
        let n = v.len() as f32;
        let mean = v.iter().sum::<f32>() / n;
        let sd = (v.iter().map(|x| (x - mean) * (x - mean)).sum::<f32>() / n).sqrt();
        v.iter().map(|x| (x - mean) / (sd + 1e-4)).collect()
    }

    #[test]
    fn a_view_reads_only_its_crop() {
        let img = ramp(8, 6);
        // The 4-pixel square at (3, 1), at full resolution: its samples.
        let crop = CropBox {
            x0: 3,
            y0: 1,
            side: 4,
        };
        let inside: Vec<f32> = (1..5)
            .flat_map(|y| (3..7).map(move |x| (x + 10 * y) as f32))
            .collect();
        let close = |a: &[f32], b: &[f32]| {
            assert_eq!(a.len(), b.len());
            for (x, y) in a.iter().zip(b) {
                assert!((x - y).abs() < 1e-5, "{a:?} against {b:?}");
            }
        };
        close(&encoder_view(&img, 4, crop), &normalised(&inside));
        // Halved: each view pixel is the mean of a 2 x 2 block of it.
        let half: Vec<f32> = [(3, 1), (5, 1), (3, 3), (5, 3)]
            .iter()
            .map(|&(x, y)| (x + 10 * y) as f32 + 0.5 + 5.0)
            .collect();
        close(&encoder_view(&img, 2, crop), &normalised(&half));
        // The centred square of the 8 x 6 image starts at column 1.
        let centred: Vec<f32> = (0..6)
            .flat_map(|y| (1..7).map(move |x| (x + 10 * y) as f32))
            .collect();
        close(
            &encoder_view(&img, 6, CropBox::centred(8, 6)),
            &normalised(&centred),
        );
    }
}
