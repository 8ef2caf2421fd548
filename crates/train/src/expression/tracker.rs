//! `expression --source tracker`: the face tracker's reading of a capture.
//!
//! The tracker of `travatar-face` runs on one camera's training images (the
//! run's frontal encoder camera unless another is named), in frame order,
//! unsmoothed. Each image is made what a camera would give the tracker:
//! its linear values scaled so that the 99.5th percentile is white, then
//! sRGB-encoded to 8 bits. The ARKit weights are the tracker's own measures
//! ([`travatar_face::expression::weights`]) against a neutral face taken
//! from the capture itself: the frames of a segment named `neutral` where
//! the capture has one (the synthetic performance starts with one), else
//! the first `neutral_frames` tracked frames. So the MLP learns `z` from what
//! the tracker sees, and the same tracker, calibrated on the user's neutral
//! face, drives the avatar from a webcam or a video.
//!
//! Where the detector finds no face in an image (a small or oddly lit
//! frame), the region is taken from the rig instead: the head's centre (the
//! run's origin, the placed template's centre) projected into the camera, a
//! square of the head's projected size.
//! Such frames are counted ([`TrackerReading::cropped_from_rig`]); frames in
//! which the landmark model sees no face either way are left out and listed.

use std::collections::BTreeMap;

use anyhow::{Context, Result, bail};
use glam::{DVec3, Vec2};
use travatar_core::dataset::Dataset;
use travatar_core::imageio::LinearImage;
use travatar_core::rig::Camera;
use travatar_core::scene::linear_to_srgb;
use travatar_face::expression::{Measures, Neutral, weights};
use travatar_face::pose::head_aligned;
use travatar_face::{Frame, NoFace, Roi, Tracker, TrackerOptions};

/// The segment whose frames are the neutral face, where a capture has one.
pub const NEUTRAL_SEGMENT: &str = "neutral";

/// What the tracker read in a capture.
#[derive(Debug)]
pub struct TrackerReading {
    /// ARKit weights ([`travatar_core::drive::arkit::NAMES`] order) per
    /// tracked frame (dataset frame index).
    pub rows: BTreeMap<u64, Vec<f32>>,
    /// The frames taken as the neutral face.
    pub neutral: Vec<u64>,
    /// Tracked frames whose region came from the rig's projection of the
    /// head (the detector found no face there).
    pub cropped_from_rig: usize,
    /// Frames in which no face was read, with why.
    pub lost: Vec<(u64, NoFace)>,
}

/// The 8-bit sRGB frame a camera would give of `img`: the 99.5th percentile
/// of its values to white (a grey image to three equal channels).
pub fn camera_frame(img: &LinearImage) -> Result<Frame> {
    let mut values: Vec<f32> = img.data.iter().copied().filter(|v| v.is_finite()).collect();
    let white = if values.is_empty() {
        1.0
    } else {
        let k = ((values.len() as f64 * 0.995) as usize).min(values.len() - 1);
        *values.select_nth_unstable_by(k, f32::total_cmp).1
    }
    .max(1e-6);
    let byte = |v: f32| (linear_to_srgb(v / white) * 255.0).round() as u8;
    let rgb = match img.channels {
        1 => img.data.iter().flat_map(|&v| [byte(v); 3]).collect(),
        _ => img.data.iter().map(|&v| byte(v)).collect(),
    };
    Frame::new(img.width, img.height, rgb).context("making the tracker's frame")
}

/// The face region of a frame from the rig: the head's centre `centre`
/// (world mm) projected by `camera`, a square `2 radius` wide at its depth;
/// `None` when the centre is not in front of the camera.
pub fn rig_region(camera: &Camera, centre: DVec3, radius: f64) -> Option<Roi> {
    let p = camera.project(centre)?;
    let depth = (camera.rotation() * centre + DVec3::from(camera.t)).z;
    let side = 2.0 * radius * camera.k[0][0] / depth;
    let roi = Roi {
        centre: Vec2::new(p.x as f32, p.y as f32),
        side: side as f32,
        rotation: 0.0,
    };
    roi.is_valid().then_some(roi)
}

/// Runs the tracker over `camera`'s training images of `ds` (module docs).
/// `origin` is the head's centre (world mm; a run's model origin) and
/// `radius` its radius (mm), for the rig's region.
///
/// # Errors
/// When `camera` is not in the rig, an image cannot be read, the tracker's
/// models cannot run, or fewer than one neutral frame was tracked.
pub fn read_capture(
    ds: &Dataset,
    camera: &str,
    origin: DVec3,
    radius: f64,
    neutral_frames: usize,
    progress: &indicatif::ProgressBar,
) -> Result<TrackerReading> {
    let Some(cam) = ds.rig().cameras.iter().find(|c| c.name == camera) else {
        let names: Vec<&str> = ds.rig().cameras.iter().map(|c| c.name.as_str()).collect();
        bail!(
            "--camera {camera:?} is not a camera of the dataset {} (it has {})",
            ds.dir().display(),
            names.join(", ")
        );
    };
    let mut tracker = Tracker::new(
        travatar_face::FaceModels::shipped().context("loading the shipped face models")?,
        TrackerOptions {
            smoothing: None,
            // The neutral face is the capture's own (below), not the
            // tracker's first frames.
            calibration_frames: u32::MAX,
            ..TrackerOptions::default()
        },
    );
    let mut measures: Vec<(u64, bool, Measures)> = Vec::new();
    let mut lost = Vec::new();
    let mut cropped_from_rig = 0;
    for f in ds.frames() {
        let img = ds.image(camera, f.index)?;
        let frame =
            camera_frame(&img).with_context(|| format!("camera {camera}, frame {}", f.index))?;
        let mut got = tracker.track(&frame, f.time)?;
        if got == Err(NoFace::NotFound)
            && let Some(roi) = rig_region(cam, origin, radius)
        {
            tracker.follow_region(roi);
            got = tracker.track(&frame, f.time)?;
            if got.is_ok() {
                cropped_from_rig += 1;
            }
        }
        match got {
            Ok(face) => {
                let m = Measures::of(&head_aligned(&face.landmarks, &face.pose));
                measures.push((f.index, f.segment == NEUTRAL_SEGMENT, m));
            }
            Err(why) => lost.push((f.index, why)),
        }
        progress.inc(1);
    }
    let has_segment = measures.iter().any(|(_, n, _)| *n);
    let neutral: Vec<&(u64, bool, Measures)> = if has_segment {
        measures.iter().filter(|(_, n, _)| *n).collect()
    } else {
        measures.iter().take(neutral_frames.max(1)).collect()
    };
    let mut face = Neutral::default();
    neutral.iter().for_each(|(_, _, m)| face.add(m));
    let Some(n) = face.measures() else {
        bail!(
            "the tracker read no face in camera {camera}'s {} training images of {} \
             (first: frame {} {}); try another --camera",
            ds.frames().len(),
            ds.dir().display(),
            lost.first().map_or(0, |l| l.0),
            lost.first().map_or(String::new(), |l| format!("({})", l.1)),
        );
    };
    Ok(TrackerReading {
        rows: measures
            .iter()
            .map(|(f, _, m)| (*f, weights(m, &n).to_vec()))
            .collect(),
        neutral: neutral.iter().map(|(f, _, _)| *f).collect(),
        cropped_from_rig,
        lost,
    })
}
