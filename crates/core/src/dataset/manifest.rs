//! `dataset.json`: what a dataset holds and where it came from.

use crate::imageio::ImageFormat;
use crate::rig::Rig;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashSet};

/// The dataset format version this code reads and writes.
pub const DATASET_VERSION: u32 = 1;

/// How the lighting changes over the frames.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Lighting {
    /// Every frame has its own light vector (a light stage playing patterns).
    Varying,
    /// One lighting for all frames (Multiface: fixed studio lighting); the
    /// light vectors are constant and only record that it is on.
    Fixed,
}

/// Which background plates (the stage without the subject) a dataset has.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Backgrounds {
    /// No plates: the trainer learns a background.
    #[default]
    None,
    /// One plate per camera and frame, `backgrounds/<camera>/<frame:06>.<ext>`
    /// (a light stage's background changes with the pattern); test frames
    /// have theirs under `test/backgrounds/`.
    PerFrame,
    /// One plate per camera for all frames, `backgrounds/<camera>.<ext>`
    /// (fixed lighting only).
    Static,
}

/// Where the data came from.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// What made the data: `synthetic`, `ingest` (a real capture),
    /// `multiface`, ...
    pub source: String,
    /// The input it was made from (a folder, a preset and seed), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub origin: Option<String>,
    /// The program and version that wrote the dataset.
    pub created_by: String,
    /// Conversions and remarks, e.g. "8-bit sRGB PNG linearised".
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub notes: Vec<String>,
}

/// Which cameras are for training and which are held out.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct CameraSplit {
    /// Cameras to train on.
    pub train: Vec<String>,
    /// Cameras held out for evaluation.
    pub test: Vec<String>,
}

/// What a dataset writer is told up front (the manifest less what the
/// writer fills in itself).
#[derive(Clone, Debug, PartialEq)]
pub struct DatasetMeta {
    /// How images are stored.
    pub image_format: ImageFormat,
    /// Per-camera gain of 16-bit PNGs (`sample = round(clamp(x * gain, 0,
    /// 1) * 65535)`); cameras not listed have gain 1.0.
    pub gain: BTreeMap<String, f32>,
    /// Varying (light stage) or fixed lighting.
    pub lighting: Lighting,
    /// Which background plates are written.
    pub backgrounds: Backgrounds,
    /// Where the data came from.
    pub provenance: Provenance,
    /// Train / test cameras, if the source has a split.
    pub split: Option<CameraSplit>,
}

impl DatasetMeta {
    /// Metadata for `source` (see [`Provenance::source`]) with 16-bit PNGs,
    /// gain 1 everywhere, varying lighting, no backgrounds and no split;
    /// `created_by` is this crate's name and version.
    pub fn new(source: impl Into<String>) -> DatasetMeta {
        DatasetMeta {
            image_format: ImageFormat::Png16,
            gain: BTreeMap::new(),
            lighting: Lighting::Varying,
            backgrounds: Backgrounds::None,
            provenance: Provenance {
                source: source.into(),
                origin: None,
                created_by: concat!("travatar-core ", env!("CARGO_PKG_VERSION")).into(),
                notes: Vec::new(),
            },
            split: None,
        }
    }
}

/// The content of `dataset.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Format version ([`DATASET_VERSION`]).
    pub version: u32,
    /// How images are stored: `png16`, `exr-half` or `exr-float`.
    pub image_format: ImageFormat,
    /// Gain of every rig camera (16-bit PNG scaling; 1.0 for EXR).
    pub gain: BTreeMap<String, f32>,
    /// `varying` or `fixed`.
    pub lighting: Lighting,
    /// `none`, `per_frame` or `static`.
    #[serde(default)]
    pub backgrounds: Backgrounds,
    /// Number of lines of `frames.jsonl`.
    pub frames: usize,
    /// Number of lines of `test/frames.jsonl` (0: no test frames).
    #[serde(default)]
    pub test_frames: usize,
    /// Template mesh file name (`template.glb`), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub template: Option<String>,
    /// Blendshape file name (`blendshapes.csv`), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub blendshapes: Option<String>,
    /// Train / test cameras, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub split: Option<CameraSplit>,
    /// Where the data came from.
    pub provenance: Provenance,
}

/// Checks per-camera gains against the rig: every name a rig camera, every
/// gain finite and > 0.
pub(crate) fn check_gains(gain: &BTreeMap<String, f32>, rig: &Rig) -> Result<(), String> {
    for (name, &g) in gain {
        if rig.camera(name).is_none() {
            return Err(format!("gain: {name:?} is not a camera of the rig"));
        }
        crate::imageio::check_gain(g).map_err(|m| format!("gain of camera {name:?}: {m}"))?;
    }
    Ok(())
}

/// Checks a camera split: every name a rig camera, none in both lists or
/// twice.
pub(crate) fn check_split(split: &CameraSplit, rig: &Rig) -> Result<(), String> {
    let mut seen = HashSet::new();
    for (list, names) in [("train", &split.train), ("test", &split.test)] {
        for name in names {
            if rig.camera(name).is_none() {
                return Err(format!("split.{list}: {name:?} is not a camera of the rig"));
            }
            if !seen.insert(name.as_str()) {
                return Err(format!("split.{list}: camera {name:?} is listed twice"));
            }
        }
    }
    Ok(())
}

impl Manifest {
    /// Checks the manifest against the rig (not the files); the template and
    /// blendshape file names must be one path component
    /// ([`crate::names::check_path_component`]).
    pub fn validate(&self, rig: &Rig) -> Result<(), String> {
        if self.version != DATASET_VERSION {
            return Err(format!(
                "version {} is not supported (expected {DATASET_VERSION})",
                self.version
            ));
        }
        // Names joined to the dataset folder: one path component each.
        for (field, name) in [
            ("template", &self.template),
            ("blendshapes", &self.blendshapes),
        ] {
            if let Some(name) = name {
                crate::names::check_path_component(field, name)?;
            }
        }
        check_gains(&self.gain, rig)?;
        if let Some(c) = rig
            .cameras
            .iter()
            .find(|c| !self.gain.contains_key(&c.name))
        {
            return Err(format!("gain: no gain for camera {:?} of the rig", c.name));
        }
        if self.backgrounds == Backgrounds::Static && self.lighting == Lighting::Varying {
            return Err(
                "backgrounds \"static\" needs lighting \"fixed\": under varying lighting the background changes with every pattern"
                    .into(),
            );
        }
        if let Some(s) = &self.split {
            check_split(s, rig)?;
        }
        Ok(())
    }

    /// The gain of camera `name` (1.0 when unknown).
    pub fn gain_of(&self, name: &str) -> f32 {
        self.gain.get(name).copied().unwrap_or(1.0)
    }

    /// The mean [`Manifest::gain_of`] over `cameras` (1.0 for none): the
    /// scale from radiance to the recorded units of a typical camera.
    pub fn mean_gain<S: AsRef<str>>(&self, cameras: &[S]) -> f32 {
        if cameras.is_empty() {
            return 1.0;
        }
        cameras
            .iter()
            .map(|n| self.gain_of(n.as_ref()))
            .sum::<f32>()
            / cameras.len() as f32
    }
}
