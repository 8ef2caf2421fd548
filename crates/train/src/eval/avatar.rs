//! What eval scores: anything that renders a dataset frame at a rig camera
//! ([`Scored`]): a run's model ([`RunAvatar`]) or an exported package
//! ([`super::package::PackageAvatar`]).

use anyhow::{Context, Result};
use burn::prelude::*;
use travatar_core::dataset::{Dataset, HeadPose, reorder_blendshapes};
use travatar_core::drive::arkit::NAMES;
use travatar_core::imageio::LinearImage;
use travatar_core::rig::Camera;

use crate::data::EncoderInput;
use crate::expression::ExpressionRecord;
use crate::infer::Placement;
use crate::infer::{Pose, Rendered, Renderer, ViewLight};

/// A frame of the dataset as eval hands it to an avatar.
pub struct FrameRef<'a> {
    /// The frame's index (training or test numbering).
    pub index: u64,
    /// A test frame (environment-lit) rather than a training frame.
    pub test: bool,
    /// The recorded head pose, where known.
    pub head_pose: Option<&'a HeadPose>,
    /// The frame's blendshape weights in the dataset's column order, where
    /// known.
    pub blendshapes: Option<&'a [f32]>,
}

/// An avatar eval can score.
pub trait Scored {
    /// What the avatar prepares once per frame (its expression code, pose).
    type Frame;

    /// Prepares frame `f` of `ds`.
    fn frame(&self, ds: &Dataset, f: &FrameRef) -> Result<Self::Frame>;

    /// Renders the prepared frame under `light` at `camera` (rig index
    /// `cam_index`, gain `gain`) over `plate`.
    fn render(
        &self,
        frame: &Self::Frame,
        light: ViewLight,
        camera: &Camera,
        cam_index: usize,
        gain: f32,
        plate: Option<&LinearImage>,
    ) -> Result<Rendered>;
}

/// How a run's model is driven in eval.
pub enum RunDrive {
    /// As in training: the encoder reads the frame's three encoder views
    /// (environment-lit for test frames) for `z` and the head pose, and
    /// each camera's learned colour calibration applies.
    Encoder,
    /// As its exported package is scored: `z` from the run's expression
    /// model on the frame's blendshape weights, the dataset's head poses,
    /// no colour calibration.
    AsPackage {
        /// The run's expression model.
        expression: ExpressionRecord,
        /// The model's place in the capture.
        placement: Placement,
    },
}

/// A run's model.
pub struct RunAvatar<'a> {
    /// The renderer over the run's model.
    pub renderer: Renderer<'a>,
    /// What the encoder reads (run.json).
    pub encoder: EncoderInput,
    /// How it is driven.
    pub drive: RunDrive,
}

/// A prepared frame of a [`RunAvatar`].
pub enum RunFrame {
    /// The encoder views.
    Views(Vec<f32>),
    /// An expression code and a pose.
    Code(Vec<f32>, Pose),
}

/// The weights of frame `f` in `names`' order, or an error naming what is
/// missing.
pub fn frame_weights<S: AsRef<str>>(ds: &Dataset, f: &FrameRef, names: &[S]) -> Result<Vec<f32>> {
    let bs = ds.blendshapes().with_context(|| {
        format!(
            "dataset {} has no blendshapes.csv: a package is driven from blendshape weights",
            ds.dir().display()
        )
    })?;
    let w = f.blendshapes.with_context(|| {
        format!(
            "dataset {}: {} frame {} has no blendshape weights",
            ds.dir().display(),
            if f.test { "test" } else { "training" },
            f.index
        )
    })?;
    Ok(reorder_blendshapes(&bs.names, w, names).0)
}

impl Scored for RunAvatar<'_> {
    type Frame = RunFrame;

    fn frame(&self, ds: &Dataset, f: &FrameRef) -> Result<RunFrame> {
        match &self.drive {
            RunDrive::Encoder => Ok(RunFrame::Views(self.encoder.views(ds, f.index, f.test)?)),
            RunDrive::AsPackage {
                expression,
                placement,
            } => {
                let w = frame_weights(ds, f, &NAMES)?;
                let device = self.renderer.model.template.device();
                let x = Tensor::<2>::from_data(TensorData::new(w, [1, NAMES.len()]), &device);
                let z = expression
                    .mlp
                    .forward(x)
                    .into_data()
                    .try_to_vec::<f32>()
                    .map_err(|e| anyhow::anyhow!("reading the expression code: {e:?}"))?;
                Ok(RunFrame::Code(z, placement.pose(f.head_pose)))
            }
        }
    }

    fn render(
        &self,
        frame: &RunFrame,
        light: ViewLight,
        camera: &Camera,
        cam_index: usize,
        gain: f32,
        plate: Option<&LinearImage>,
    ) -> Result<Rendered> {
        match frame {
            RunFrame::Views(v) => self
                .renderer
                .render(v, light, camera, cam_index, gain, plate),
            RunFrame::Code(z, pose) => {
                let d = self.renderer.decode_code(z, light, camera, pose)?;
                self.renderer
                    .render_decoded(&d, pose, camera, cam_index, gain, plate, false)
            }
        }
    }
}
