//! The three ONNX models, run with ONNX Runtime: the face detector, the
//! face-mesh landmark model and the eye (iris) landmark model (MediaPipe's,
//! converted by
//! `scripts/convert_face_models.py`; interfaces in `assets/face/README.md`).
//! The shipped files are built into the crate, so nothing is installed or
//! looked up at run time; [`FaceModels::from_files`] takes others of the
//! same interfaces.

use crate::FaceError;
use ort::session::Session;
use ort::value::Tensor;
use std::path::Path;

/// The detector's input side, pixels.
pub const DETECTOR_SIZE: u32 = 128;
/// The landmark model's input side, pixels.
pub const LANDMARK_SIZE: u32 = 192;
/// The eye model's input side, pixels.
pub const EYE_SIZE: u32 = 64;
/// Points of the eye model's contour output (eye, lids and brow).
pub const EYE_CONTOUR_POINTS: usize = 71;
/// The detector's anchors (rows of its outputs).
pub const DETECTOR_ANCHORS: usize = 896;

const DETECTOR_INPUT: &str = "input";
const DETECTOR_BOXES: &str = "regressors";
const DETECTOR_SCORES: &str = "classificators";
const LANDMARK_INPUT: &str = "input_1";
const LANDMARK_POINTS: &str = "conv2d_21";
const LANDMARK_PRESENCE: &str = "conv2d_31";
const EYE_INPUT: &str = "input_1";
const EYE_CONTOUR: &str = "output_eyes_contours_and_brows";
const EYE_IRIS: &str = "output_iris";

/// `assets/face/face_detection_short_range.onnx`.
static SHIPPED_DETECTOR: &[u8] =
    include_bytes!("../../../assets/face/face_detection_short_range.onnx");
/// `assets/face/face_landmark.onnx`.
static SHIPPED_LANDMARKS: &[u8] = include_bytes!("../../../assets/face/face_landmark.onnx");
/// `assets/face/iris_landmark.onnx`.
static SHIPPED_EYES: &[u8] = include_bytes!("../../../assets/face/iris_landmark.onnx");

/// One session with the name of its model, for messages.
struct Model {
    name: String,
    session: Session,
}

impl Model {
    fn open(
        name: &str,
        bytes: &[u8],
        inputs: &[&str],
        outputs: &[&str],
    ) -> Result<Model, FaceError> {
        let env = travatar_runtime::environment().map_err(|e| FaceError::Runtime(e.to_string()))?;
        let err = |e: String| FaceError::Model(format!("{name}: {e}"));
        let session = Session::builder(env)
            .map_err(|e| err(format!("session builder: {e}")))?
            .with_intra_threads(1)
            .map_err(|e| err(format!("intra-op threads: {e}")))?
            .commit_from_memory(bytes)
            .map_err(|e| err(format!("ONNX Runtime refuses the model: {e}")))?;
        let has = |names: Vec<String>, want: &[&str], kind: &str| {
            for w in want {
                if !names.iter().any(|n| n == w) {
                    return Err(err(format!("no {kind} `{w}` (it has {names:?})")));
                }
            }
            Ok(())
        };
        has(
            session
                .inputs()
                .iter()
                .map(|i| i.name().to_string())
                .collect(),
            inputs,
            "input",
        )?;
        has(
            session
                .outputs()
                .iter()
                .map(|o| o.name().to_string())
                .collect(),
            outputs,
            "output",
        )?;
        Ok(Model {
            name: name.to_string(),
            session,
        })
    }

    /// Runs the model on one NHWC image of side `size` and returns the
    /// named outputs, each checked for its length.
    fn run(
        &mut self,
        input: &str,
        size: u32,
        image: Vec<f32>,
        outputs: &[(&str, usize)],
    ) -> Result<Vec<Vec<f32>>, FaceError> {
        let name = &self.name;
        let s = size as usize;
        let tensor = Tensor::from_array(([1usize, s, s, 3], image))
            .map_err(|e| FaceError::Model(format!("{name}: input tensor: {e}")))?;
        let out = self
            .session
            .run(ort::inputs![input => tensor])
            .map_err(|e| FaceError::Model(format!("{name}: ONNX Runtime failed: {e}")))?;
        outputs
            .iter()
            .map(|&(o, len)| {
                travatar_runtime::output(&out, o, len)
                    .map(<[f32]>::to_vec)
                    .map_err(|e| FaceError::Model(format!("{name}: {e}")))
            })
            .collect()
    }
}

/// What the detector gives for one image.
pub struct DetectorOutput {
    /// `[DETECTOR_ANCHORS][16]`: box and keypoints, input pixels.
    pub regressors: Vec<f32>,
    /// `[DETECTOR_ANCHORS]`: score logits.
    pub scores: Vec<f32>,
}

/// What the landmark model gives for one crop.
pub struct LandmarkOutput {
    /// `[468][3]`: x, y, z in crop pixels.
    pub points: Vec<f32>,
    /// The face-presence logit.
    pub presence: f32,
}

/// What the eye model gives for one eye crop (the subject's right eye as
/// the model knows it; a left eye's crop is mirrored first).
pub struct EyeOutput {
    /// `[EYE_CONTOUR_POINTS][3]`: x, y, z in crop pixels; the first 16 are
    /// the eye's opening (0 and 8 its corners, 1..8 the lower lid, 9..16 the
    /// upper).
    pub contour: Vec<f32>,
}

/// The detector, the landmark model and the eye model, one ONNX Runtime
/// session each (one intra-op thread: the tracker runs beside the app).
pub struct FaceModels {
    detector: Model,
    landmarks: Model,
    eyes: Model,
}

impl FaceModels {
    /// The models shipped in `assets/face/` (built into the crate).
    pub fn shipped() -> Result<FaceModels, FaceError> {
        FaceModels::from_bytes(SHIPPED_DETECTOR, SHIPPED_LANDMARKS, SHIPPED_EYES)
    }

    /// Models of the same interfaces from files.
    pub fn from_files(
        detector: &Path,
        landmarks: &Path,
        eyes: &Path,
    ) -> Result<FaceModels, FaceError> {
        let read =
            |p: &Path| std::fs::read(p).map_err(|e| FaceError::Io(format!("{}: {e}", p.display())));
        FaceModels::from_bytes(&read(detector)?, &read(landmarks)?, &read(eyes)?)
    }

    /// Models of the same interfaces from their bytes.
    pub fn from_bytes(
        detector: &[u8],
        landmarks: &[u8],
        eyes: &[u8],
    ) -> Result<FaceModels, FaceError> {
        Ok(FaceModels {
            detector: Model::open(
                "the face detector",
                detector,
                &[DETECTOR_INPUT],
                &[DETECTOR_BOXES, DETECTOR_SCORES],
            )?,
            landmarks: Model::open(
                "the face landmark model",
                landmarks,
                &[LANDMARK_INPUT],
                &[LANDMARK_POINTS, LANDMARK_PRESENCE],
            )?,
            eyes: Model::open(
                "the eye landmark model",
                eyes,
                &[EYE_INPUT],
                &[EYE_CONTOUR, EYE_IRIS],
            )?,
        })
    }

    /// Runs the detector on a `DETECTOR_SIZE` square NHWC crop in `[-1, 1]`.
    pub fn detect(&mut self, crop: Vec<f32>) -> Result<DetectorOutput, FaceError> {
        let mut out = self.detector.run(
            DETECTOR_INPUT,
            DETECTOR_SIZE,
            crop,
            &[
                (DETECTOR_BOXES, DETECTOR_ANCHORS * 16),
                (DETECTOR_SCORES, DETECTOR_ANCHORS),
            ],
        )?;
        let scores = out.pop().unwrap_or_default();
        let regressors = out.pop().unwrap_or_default();
        Ok(DetectorOutput { regressors, scores })
    }

    /// Runs the landmark model on a `LANDMARK_SIZE` square NHWC crop in
    /// `[0, 1]`.
    pub fn landmarks(&mut self, crop: Vec<f32>) -> Result<LandmarkOutput, FaceError> {
        let mut out = self.landmarks.run(
            LANDMARK_INPUT,
            LANDMARK_SIZE,
            crop,
            &[
                (LANDMARK_POINTS, crate::mesh::COUNT * 3),
                (LANDMARK_PRESENCE, 1),
            ],
        )?;
        let presence = out
            .pop()
            .and_then(|p| p.first().copied())
            .unwrap_or(f32::NEG_INFINITY);
        let points = out.pop().unwrap_or_default();
        Ok(LandmarkOutput { points, presence })
    }

    /// Runs the eye model on an `EYE_SIZE` square NHWC crop in `[0, 1]`.
    pub fn eye(&mut self, crop: Vec<f32>) -> Result<EyeOutput, FaceError> {
        let mut out = self.eyes.run(
            EYE_INPUT,
            EYE_SIZE,
            crop,
            &[(EYE_CONTOUR, EYE_CONTOUR_POINTS * 3)],
        )?;
        let contour = out.pop().unwrap_or_default();
        Ok(EyeOutput { contour })
    }
}
