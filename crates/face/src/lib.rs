//! travatar-face: the face tracker that drives avatars from a webcam, a
//! video or an image folder, engine-free (the plugin and `travatar-capture
//! track` use it).
//!
//! It runs Google's MediaPipe face detector, face-mesh landmark model and
//! eye (iris) landmark model (Apache-2.0, converted to ONNX and shipped in
//! `assets/face/`, built into this crate; [`models`]) with ONNX Runtime, as
//! MediaPipe's face-mesh graph with refined landmarks does:
//!
//! 1. [`detect`]: the detector on the letterboxed frame, its 896 anchors
//!    ([`anchors`]) decoded, weighted non-maximum suppression;
//! 2. a region turned by the eye line, 1.5 times the face ([`roi`],
//!    [`tracker::roi_of_detection`]), cropped and resampled ([`frame`]);
//! 3. 468 landmarks in it; the next frame's region comes from them
//!    ([`tracker::roi_of_landmarks`]), and the detector runs again only
//!    when the landmark model loses the face;
//! 4. each eye cropped between its corners and its opening read by the eye
//!    model ([`eyes`]);
//! 5. the head pose from the landmarks ([`pose`]), ARKit-named weights from
//!    geometric measures against a calibrated neutral face ([`expression`]),
//!    smoothed by One Euro filters ([`filter`]).

pub mod anchors;
pub mod detect;
pub mod expression;
pub mod eyes;
pub mod filter;
pub mod frame;
pub mod mesh;
pub mod models;
pub mod overlay;
pub mod pose;
pub mod roi;
pub mod source;
pub mod tracker;

pub use detect::Detection;
pub use frame::Frame;
pub use models::FaceModels;
pub use roi::Roi;
pub use source::{FrameSource, SourceFrame};
pub use tracker::{FacePick, NoFace, Tracked, TrackedFace, Tracker, TrackerOptions};

/// Why the tracker cannot run on an input.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FaceError {
    /// ONNX Runtime is not available.
    #[error("{0}")]
    Runtime(String),
    /// A model does not load, or does not have the expected interface.
    #[error("{0}")]
    Model(String),
    /// A file cannot be read.
    #[error("{0}")]
    Io(String),
    /// An input that is not a usable frame (names what is wrong).
    #[error("{0}")]
    Input(String),
}
