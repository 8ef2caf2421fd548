//! The tracker: per frame, landmarks from the last frame's face region, or
//! a new detection when there is none or the face was lost; then the head
//! pose and the next frame's region (from the face mesh), the eyes refined
//! by the eye model, the expression weights (against the neutral face calibrated over
//! the first frames) and their smoothing.

use crate::FaceError;
use crate::anchors::{Anchor, AnchorOptions, anchors};
use crate::detect::{DecodeOptions, Detection, LEFT_EYE, RIGHT_EYE, decode};
use crate::expression::{Measures, Neutral, weights};
use crate::eyes::{Eye, read_eye, refine_eyes};
use crate::filter::{OneEuro, OneEuroState};
use crate::frame::Frame;
use crate::mesh;
use crate::models::{DETECTOR_SIZE, FaceModels, LANDMARK_SIZE};
use crate::pose::{HeadPose, head_aligned, head_pose};
use crate::roi::{Roi, line_rotation};
use glam::{Vec2, Vec3};
use travatar_core::drive::arkit;

/// Which face to track when a frame has several.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum FacePick {
    /// The largest box (the default: the face nearest the camera).
    #[default]
    Largest,
    /// The highest score.
    Best,
    /// The one whose box centre is nearest this image point.
    Nearest(Vec2),
}

impl FacePick {
    /// The detection of `faces` this rule picks.
    pub fn pick<'a>(&self, faces: &'a [Detection]) -> Option<&'a Detection> {
        let by = |f: &dyn Fn(&Detection) -> f32| faces.iter().max_by(|a, b| f(a).total_cmp(&f(b)));
        match *self {
            FacePick::Largest => by(&|d| d.area()),
            FacePick::Best => by(&|d| d.score),
            FacePick::Nearest(p) => by(&|d| -(d.centre - p).length()),
        }
    }
}

/// The tracker's settings.
#[derive(Clone, Debug, PartialEq)]
pub struct TrackerOptions {
    /// Detection decoding and suppression.
    pub detection: DecodeOptions,
    /// Landmarks count as a face above this presence (`0..1`).
    pub min_presence: f32,
    /// The face region is this many times the face's extent.
    pub roi_scale: f32,
    /// Which face to track.
    pub pick: FacePick,
    /// Smoothing of the weights and the head angles; `None`: raw.
    pub smoothing: Option<OneEuro>,
    /// Tracked frames averaged into the neutral face before weights are
    /// given (until then they are 0).
    pub calibration_frames: u32,
    /// Focal length in pixels for the head translation; `None`: the
    /// frame's longer side (a field of view of about 53 degrees).
    pub focal_px: Option<f32>,
    /// Refine the eyes' openings with the eye model ([`crate::eyes`]): the
    /// blinks read from them. `false` keeps the face mesh's eyes (two
    /// model runs a frame fewer).
    pub refine_eyes: bool,
}

impl Default for TrackerOptions {
    fn default() -> Self {
        TrackerOptions {
            detection: DecodeOptions::default(),
            min_presence: 0.5,
            roi_scale: 1.5,
            pick: FacePick::Largest,
            smoothing: Some(OneEuro::default()),
            calibration_frames: 30,
            focal_px: None,
            refine_eyes: true,
        }
    }
}

/// Why a frame has no tracked face.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NoFace {
    /// The frame is black or nearly (mean luma below 8 of 255, hardly any
    /// spread).
    Dark,
    /// The frame is blown out (mean luma above 247, hardly any spread).
    Overexposed,
    /// The detector found no face.
    NotFound,
    /// A face was detected but the landmark model does not see one in it
    /// (a profile, a face too small or hidden).
    NotConfirmed,
}

impl std::fmt::Display for NoFace {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            NoFace::Dark => "the frame is too dark",
            NoFace::Overexposed => "the frame is overexposed",
            NoFace::NotFound => "no face found",
            NoFace::NotConfirmed => "a face was detected but its landmarks were not",
        })
    }
}

/// One tracked face.
#[derive(Clone, Debug, PartialEq)]
pub struct TrackedFace {
    /// The face region the landmarks came from.
    pub roi: Roi,
    /// True when this frame's region came from a new detection (not from
    /// the last frame's landmarks).
    pub detected: bool,
    /// [`mesh::COUNT`] landmarks: image pixels and depth (z away from the
    /// camera, x's scale); the eyes' openings are the eye model's when
    /// [`TrackerOptions::refine_eyes`] is set.
    pub landmarks: Vec<Vec3>,
    /// The landmark model's face presence, `0..1`.
    pub presence: f32,
    /// The head pose (unsmoothed).
    pub pose: HeadPose,
    /// `[yaw, pitch, roll]`, radians, smoothed.
    pub angles: [f32; 3],
    /// ARKit weights ([`arkit::NAMES`] order), smoothed; 0 while the
    /// neutral face is calibrated.
    pub weights: [f32; arkit::COUNT],
    /// True once the neutral face is calibrated.
    pub calibrated: bool,
}

impl TrackedFace {
    /// The landmark descriptor: the landmarks in the head's frame, centred
    /// and scaled by the outer eye corners ([`head_aligned`]), flattened
    /// (x, y, z per landmark).
    pub fn descriptor(&self) -> Vec<f32> {
        head_aligned(&self.landmarks, &self.pose)
            .iter()
            .flat_map(|v| v.to_array())
            .collect()
    }
}

/// A frame's result: a face, or why there is none.
pub type Tracked = Result<TrackedFace, NoFace>;

/// The landmark region of a detection: turned by the eye line, centred on
/// the box, `scale` times its longer side.
pub fn roi_of_detection(d: &Detection, scale: f32) -> Roi {
    Roi {
        centre: d.centre,
        side: d.size.max_element() * scale,
        rotation: line_rotation(d.keypoints[RIGHT_EYE], d.keypoints[LEFT_EYE]),
    }
}

/// The next frame's region from this frame's landmarks: turned by the outer
/// eye corners, the landmarks' bounding box in that turned frame, `scale`
/// times its longer side.
pub fn roi_of_landmarks(landmarks: &[Vec3], scale: f32) -> Roi {
    let p = |i: usize| landmarks[i].truncate();
    let rotation = line_rotation(p(mesh::RIGHT_EYE_OUTER), p(mesh::LEFT_EYE_OUTER));
    let unit = Roi {
        centre: Vec2::ZERO,
        side: 1.0,
        rotation,
    };
    let (mut lo, mut hi) = (Vec2::splat(f32::MAX), Vec2::splat(f32::MIN));
    for l in landmarks {
        let q = unit.from_image(l.truncate());
        lo = lo.min(q);
        hi = hi.max(q);
    }
    let size = hi - lo;
    Roi {
        centre: unit.to_image((lo + hi) * 0.5),
        side: size.max_element() * scale,
        rotation,
    }
}

/// Follows one face through frames.
pub struct Tracker {
    models: FaceModels,
    anchors: Vec<Anchor>,
    /// The settings (changes apply from the next frame).
    pub options: TrackerOptions,
    roi: Option<Roi>,
    neutral: Neutral,
    filters: Vec<OneEuroState>,
    last_time: Option<f64>,
}

impl Tracker {
    /// A tracker over `models`.
    pub fn new(models: FaceModels, options: TrackerOptions) -> Tracker {
        Tracker {
            models,
            anchors: anchors(&AnchorOptions::short_range()),
            options,
            roi: None,
            neutral: Neutral::default(),
            filters: vec![OneEuroState::default(); arkit::COUNT + 3],
            last_time: None,
        }
    }

    /// A tracker over the shipped models with the default settings.
    pub fn shipped() -> Result<Tracker, FaceError> {
        Ok(Tracker::new(
            FaceModels::shipped()?,
            TrackerOptions::default(),
        ))
    }

    /// Every face the detector finds in `frame`, best first.
    pub fn detect(&mut self, frame: &Frame) -> Result<Vec<Detection>, FaceError> {
        let roi = Roi::letterbox(frame.width(), frame.height());
        let out = self
            .models
            .detect(frame.crop(&roi, DETECTOR_SIZE, [-1.0, 1.0]))?;
        Ok(decode(
            &out.regressors,
            &out.scores,
            &self.anchors,
            &roi,
            &self.options.detection,
        ))
    }

    /// The landmarks (image pixels and depth) and presence in `roi`.
    pub fn landmarks(&mut self, frame: &Frame, roi: &Roi) -> Result<(Vec<Vec3>, f32), FaceError> {
        let out = self
            .models
            .landmarks(frame.crop(roi, LANDMARK_SIZE, [0.0, 1.0]))?;
        let n = LANDMARK_SIZE as f32;
        let points = out
            .points
            .chunks_exact(3)
            .map(|p| {
                let q = roi.to_image(Vec2::new(p[0] / n, p[1] / n));
                q.extend(p[2] / n * roi.side)
            })
            .collect();
        Ok((points, 1.0 / (1.0 + (-out.presence).exp())))
    }

    /// The opening of `eye` in `frame` (image pixels, in [`Eye::ring`]'s
    /// order), read by the eye model from the crop the face mesh's
    /// `landmarks` give ([`read_eye`]; `None` for a degenerate crop).
    pub fn eye(
        &mut self,
        frame: &Frame,
        landmarks: &[Vec3],
        eye: &Eye,
    ) -> Result<Option<[Vec2; 16]>, FaceError> {
        read_eye(&mut self.models, frame, landmarks, eye)
    }

    /// Forgets the face (the next frame detects again) and the neutral
    /// calibration.
    pub fn reset(&mut self) {
        self.roi = None;
        self.neutral = Neutral::default();
        self.filters.iter_mut().for_each(OneEuroState::reset);
        self.last_time = None;
    }

    /// Starts the next frame from `detection` (one of [`Tracker::detect`]'s,
    /// to follow a face other than [`TrackerOptions::pick`]'s).
    pub fn follow(&mut self, detection: &Detection) {
        self.roi = Some(roi_of_detection(detection, self.options.roi_scale));
    }

    /// Starts the next frame's landmarks from `roi` (a region known without
    /// the detector, e.g. a rig's projection of the head); as after a
    /// detection, a region in which no face is confirmed is dropped.
    pub fn follow_region(&mut self, roi: Roi) {
        self.roi = Some(roi);
    }

    /// Tracks `frame`, taken at `time` seconds (for the smoothing).
    pub fn track(&mut self, frame: &Frame, time: f64) -> Result<Tracked, FaceError> {
        let (mean, spread) = frame.luma_stats();
        if spread < 4.0 && !(8.0..=247.0).contains(&mean) {
            self.roi = None;
            return Ok(Err(if mean < 8.0 {
                NoFace::Dark
            } else {
                NoFace::Overexposed
            }));
        }
        let mut found = None;
        if let Some(roi) = self.roi.filter(Roi::is_valid) {
            let (points, presence) = self.landmarks(frame, &roi)?;
            if presence >= self.options.min_presence {
                found = Some((roi, false, points, presence));
            }
        }
        if found.is_none() {
            let faces = self.detect(frame)?;
            let Some(d) = self.options.pick.pick(&faces) else {
                self.roi = None;
                return Ok(Err(NoFace::NotFound));
            };
            let roi = roi_of_detection(d, self.options.roi_scale);
            let (points, presence) = self.landmarks(frame, &roi)?;
            if presence < self.options.min_presence {
                self.roi = None;
                return Ok(Err(NoFace::NotConfirmed));
            }
            found = Some((roi, true, points, presence));
        }
        let (roi, detected, mut landmarks, presence) = found.expect("set above");
        let focal = self
            .options
            .focal_px
            .unwrap_or(frame.width().max(frame.height()) as f32);
        let Some(pose) = head_pose(&landmarks, frame.width(), frame.height(), focal) else {
            self.roi = None;
            return Ok(Err(NoFace::NotConfirmed));
        };
        self.roi = Some(roi_of_landmarks(&landmarks, self.options.roi_scale));
        if self.options.refine_eyes {
            refine_eyes(&mut self.models, frame, &mut landmarks)?;
        }
        let measures = Measures::of(&head_aligned(&landmarks, &pose));
        let calibrated = self.neutral.frames() >= self.options.calibration_frames.max(1);
        let mut w = [0.0; arkit::COUNT];
        if calibrated {
            if let Some(n) = self.neutral.measures() {
                w = weights(&measures, &n);
            }
        } else {
            self.neutral.add(&measures);
        }
        let dt = self.last_time.map_or(0.0, |t| (time - t) as f32);
        self.last_time = Some(time);
        let mut angles = pose.angles;
        if let Some(o) = self.options.smoothing {
            for (v, f) in w.iter_mut().chain(angles.iter_mut()).zip(&mut self.filters) {
                *v = f.filter(&o, *v, dt);
            }
        }
        Ok(Ok(TrackedFace {
            roi,
            detected,
            landmarks,
            presence,
            pose,
            angles,
            weights: w,
            calibrated,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_level_eye_line_gives_an_unturned_region_and_a_tilted_one_turns_it() {
        assert_eq!(
            line_rotation(Vec2::new(0.0, 5.0), Vec2::new(10.0, 5.0)),
            0.0
        );
        // The left eye lower in the image (y down): the crop's x axis must
        // point down-right, along the eyes.
        let r = line_rotation(Vec2::ZERO, Vec2::new(10.0, 10.0));
        let roi = Roi {
            centre: Vec2::ZERO,
            side: 1.0,
            rotation: r,
        };
        let x_axis = roi.to_image(Vec2::new(1.0, 0.5)) - roi.to_image(Vec2::new(0.0, 0.5));
        assert!((x_axis.normalize() - Vec2::new(1.0, 1.0).normalize()).length() < 1e-6);
    }

    #[test]
    fn the_largest_the_best_or_the_nearest_face_is_picked() {
        let d = |x: f32, side: f32, score: f32| Detection {
            centre: Vec2::new(x, 0.0),
            size: Vec2::splat(side),
            keypoints: [Vec2::ZERO; 6],
            score,
        };
        let faces = [d(0.0, 10.0, 0.9), d(100.0, 30.0, 0.6)];
        assert_eq!(FacePick::Largest.pick(&faces).unwrap().centre.x, 100.0);
        assert_eq!(FacePick::Best.pick(&faces).unwrap().centre.x, 0.0);
        let near = FacePick::Nearest(Vec2::new(20.0, 0.0));
        assert_eq!(near.pick(&faces).unwrap().centre.x, 0.0);
        assert!(FacePick::Largest.pick(&[]).is_none());
    }
}
