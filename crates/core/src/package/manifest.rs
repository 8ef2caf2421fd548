//! `manifest.json`: the serde types of a package's manifest (format
//! version 1). `docs/package.md` documents every field.

use crate::config::AvatarConfig;
use crate::primitives::PrimitiveLayout;
use crate::rig::Rig;
use serde::{Deserialize, Serialize};

/// The value of [`Manifest::format`].
pub const FORMAT_NAME: &str = "travatar-avatar";
/// The manifest version this crate writes and reads.
pub const FORMAT_VERSION: u32 = 1;
/// The value of [`Units::length`].
pub const LENGTH_UNIT: &str = "mm";

/// The whole manifest (`manifest.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Always [`FORMAT_NAME`].
    pub format: String,
    /// [`FORMAT_VERSION`]; readers refuse any other.
    pub version: u32,
    /// The model's sizes (the trainer's config, verbatim).
    pub config: AvatarConfig,
    /// Length units of the data and of the model.
    pub units: Units,
    /// The capture rig's lights: what the entries of the `light` input are.
    pub lights: Lights,
    /// What 1.0 of a light meant in the training data.
    pub light_scale: LightScale,
    /// `decoders.onnx`.
    pub decoders: OnnxFile,
    /// `expression.onnx` (blendshape weights -> `z`), when the run has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub expression: Option<ExpressionFile>,
    /// `template.glb`.
    pub template: TemplateFile,
    /// Where each primitive sits on the template (MVP's UV grid).
    pub layout: PrimitiveLayout,
    /// Where the avatar came from.
    pub provenance: Provenance,
    /// Expression codes of training frames, to drive `z` without
    /// `expression.onnx`.
    #[serde(default)]
    pub expression_bank: Vec<ExpressionCode>,
}

/// Length units.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Units {
    /// Unit of `template.glb`'s positions and of the rig: [`LENGTH_UNIT`].
    pub length: String,
    /// The model works in `x / volradius_mm` (MVP: 256); equals
    /// `config.volradius_mm`.
    pub volradius_mm: f32,
}

impl Units {
    /// Millimetres with `config`'s volradius.
    pub fn of(config: &AvatarConfig) -> Units {
        Units {
            length: LENGTH_UNIT.to_string(),
            volradius_mm: config.volradius_mm,
        }
    }
}

/// The rig's lights.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Lights {
    /// Number of lights: the length of every light vector (`config.n_lights`).
    pub count: usize,
    /// Unit direction from the stage centre to each light, world frame of
    /// the data (y up), in rig order (= light-vector order).
    pub directions: Vec<[f32; 3]>,
}

impl Lights {
    /// Unit directions (normalised here) in rig order.
    pub fn from_directions(dirs: &[glam::Vec3]) -> Lights {
        Lights {
            count: dirs.len(),
            directions: dirs.iter().map(|d| d.normalize().to_array()).collect(),
        }
    }

    /// The lights of `rig`.
    pub fn from_rig(rig: &Rig) -> Lights {
        let d: Vec<glam::Vec3> = rig.light_directions().iter().map(|d| d.as_vec3()).collect();
        Lights::from_directions(&d)
    }
}

/// Statistics of the training frames' light vectors: what 1.0 meant.
///
/// The primary number is [`LightScale::mean_sum`], the mean over the
/// training frames of `sum_i l_i` (the total light of a frame, in units of
/// "one light at full brightness"). A light vector made from an environment
/// map (per light, the mean radiance of its cell) lights the avatar about as
/// brightly as the average training frame when its sum is `mean_sum`; a
/// uniform environment of radiance [`LightScale::uniform_radiance`] does.
/// The plugin's automatic exposure multiplies an environment's light vector
/// by `mean_sum / sum(l_env)`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LightScale {
    /// Mean over the frames of `sum_i l_i`.
    pub mean_sum: f32,
    /// Mean over the frames of the Euclidean norm `|l|`.
    pub mean_norm: f32,
    /// Largest single intensity of any frame.
    pub max: f32,
    /// Number of frames the statistics were taken over.
    pub n_frames: usize,
    /// What the capture's cameras made of the avatar's radiance: each
    /// recorded `gain x radiance` (clipped to `[0, 1]`; the dataset's
    /// per-camera `gain`), and this is the mean gain of the training
    /// cameras. A player multiplies the marched radiance by it, so that a
    /// light vector of the training frames' brightness shows the avatar as
    /// the capture's cameras recorded it. `None` (packages written before
    /// it existed): 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub display_gain: Option<f32>,
}

impl LightScale {
    /// The statistics of `frames` (one light vector each). `None` when
    /// there is no frame.
    pub fn from_light_vectors<'a>(frames: impl IntoIterator<Item = &'a [f32]>) -> Option<Self> {
        let (mut sum, mut norm, mut max, mut n) = (0f64, 0f64, 0f32, 0usize);
        for l in frames {
            sum += l.iter().map(|&v| v as f64).sum::<f64>();
            norm += l.iter().map(|&v| v as f64 * v as f64).sum::<f64>().sqrt();
            max = l.iter().copied().fold(max, f32::max);
            n += 1;
        }
        (n > 0).then(|| LightScale {
            mean_sum: (sum / n as f64) as f32,
            mean_norm: (norm / n as f64) as f32,
            max,
            n_frames: n,
            display_gain: None,
        })
    }

    /// The same statistics with the capture's display gain
    /// ([`LightScale::display_gain`]).
    pub fn with_display_gain(self, gain: f32) -> Self {
        LightScale {
            display_gain: Some(gain),
            ..self
        }
    }

    /// [`LightScale::display_gain`], 1 where the package records none.
    pub fn display_gain_or_one(&self) -> f32 {
        self.display_gain.unwrap_or(1.0)
    }

    /// `mean_sum / n_lights`: the radiance of a uniform environment whose
    /// light vector has the training frames' mean total.
    pub fn uniform_radiance(&self, n_lights: usize) -> f32 {
        self.mean_sum / n_lights.max(1) as f32
    }
}

/// One dimension of a declared tensor shape: a size, or a symbol (`"B"`,
/// the batch).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum DimSpec {
    /// A known size.
    Fixed(usize),
    /// A symbolic size; equal names are equal sizes.
    Sym(String),
}

impl std::fmt::Display for DimSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            DimSpec::Fixed(n) => write!(f, "{n}"),
            DimSpec::Sym(s) => write!(f, "{s}"),
        }
    }
}

/// A float tensor of an ONNX model's interface.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TensorSpec {
    /// Input or output name in the ONNX graph.
    pub name: String,
    /// Its shape.
    pub shape: Vec<DimSpec>,
}

impl TensorSpec {
    /// `name` with a batch `B` followed by fixed sizes.
    pub fn batched(name: &str, dims: &[usize]) -> TensorSpec {
        let mut shape = vec![DimSpec::Sym(BATCH.to_string())];
        shape.extend(dims.iter().map(|&d| DimSpec::Fixed(d)));
        TensorSpec {
            name: name.to_string(),
            shape,
        }
    }

    /// The shape as `[B, 16, 3]`.
    pub fn shape_string(&self) -> String {
        let d: Vec<String> = self.shape.iter().map(ToString::to_string).collect();
        format!("[{}]", d.join(", "))
    }
}

/// The batch symbol of every tensor's first axis.
pub const BATCH: &str = "B";

/// An ONNX file of the package and its interface.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OnnxFile {
    /// File name inside the package.
    pub file: String,
    /// Graph inputs, in graph order.
    pub inputs: Vec<TensorSpec>,
    /// Graph outputs, in graph order.
    pub outputs: Vec<TensorSpec>,
}

/// `expression.onnx`: blendshape weights -> expression code.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExpressionFile {
    /// The file and its interface (input `blendshapes [B, n]`, output
    /// `z [B, z_dim]`).
    #[serde(flatten)]
    pub onnx: OnnxFile,
    /// Names of the blendshapes, in input order (those of `template.glb`'s
    /// morph targets, ARKit's names where the capture used them).
    pub blendshapes: Vec<String>,
    /// What the weights were read by when the model was fitted, so what
    /// should drive it: the capture's blendshape weights (Live Link Face or
    /// the capture's own), or the face tracker's reading of the capture's
    /// images. Absent in packages written before it existed: blendshapes.
    #[serde(default)]
    pub source: ExpressionSource,
}

/// What read the blendshape weights an expression model was fitted on.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ExpressionSource {
    /// The capture's `blendshapes.csv` (ARKit weights, e.g. Live Link Face
    /// recorded beside the capture, or a synthetic capture's truth).
    #[default]
    Blendshapes,
    /// `travatar-face`'s tracker on the capture's frontal camera: drive the
    /// avatar with the same tracker (a webcam, a video).
    Tracker,
}

impl ExpressionSource {
    /// The name in the manifest and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            ExpressionSource::Blendshapes => "blendshapes",
            ExpressionSource::Tracker => "tracker",
        }
    }
}

/// `template.glb`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TemplateFile {
    /// File name inside the package.
    pub file: String,
    /// Vertex count (`config.n_mesh`).
    pub n_vertices: usize,
    /// Triangle count.
    pub n_triangles: usize,
}

/// Where the avatar came from (free text; no version-control data).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Provenance {
    /// The dataset it was trained on (a name or path, as the user gave it).
    pub dataset: String,
    /// Training iterations (optimiser steps).
    pub iterations: u64,
    /// Wall-clock training time, seconds.
    pub train_seconds: f64,
    /// When the package was written, UTC, `YYYY-MM-DDTHH:MM:SSZ`.
    pub exported_at: String,
    /// The program that wrote it (`travatar-train 0.1.0`).
    pub exporter: String,
    /// Anything else (command line, machine, notes).
    #[serde(default)]
    pub notes: String,
}

/// An expression code of the bank: the `z` of one training frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExpressionCode {
    /// Unique name (by default `<segment>/<frame:06>`).
    pub name: String,
    /// The dataset segment of the frame.
    pub segment: String,
    /// The frame index in the dataset.
    pub frame: u64,
    /// The code, `config.z_dim` values.
    pub z: Vec<f32>,
}

impl ExpressionCode {
    /// A code named `<segment>/<frame:06>`.
    pub fn new(segment: &str, frame: u64, z: Vec<f32>) -> Self {
        ExpressionCode {
            name: format!("{segment}/{frame:06}"),
            segment: segment.to_string(),
            frame,
            z,
        }
    }
}

/// The UTC time `secs` seconds after the Unix epoch as
/// `YYYY-MM-DDTHH:MM:SSZ`.
pub fn utc_timestamp(secs: u64) -> String {
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    // Civil from days (Howard Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem / 60 % 60,
        rem % 60
    )
}

/// [`utc_timestamp`] of now.
pub fn utc_now() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    utc_timestamp(secs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timestamps() {
        assert_eq!(utc_timestamp(0), "1970-01-01T00:00:00Z");
        assert_eq!(utc_timestamp(951_782_400), "2000-02-29T00:00:00Z");
        assert_eq!(utc_timestamp(1_700_000_000), "2023-11-14T22:13:20Z");
    }

    #[test]
    fn light_scale_statistics() {
        let a = [1.0f32, 0.0, 0.0, 0.0];
        let b = [0.5f32, 0.5, 0.5, 0.5];
        let s = LightScale::from_light_vectors([&a[..], &b[..]]).unwrap();
        assert_eq!(s.n_frames, 2);
        assert!((s.mean_sum - 1.5).abs() < 1e-6);
        assert!((s.mean_norm - 1.0).abs() < 1e-6);
        assert_eq!(s.max, 1.0);
        assert!((s.uniform_radiance(4) - 0.375).abs() < 1e-6);
        assert!(LightScale::from_light_vectors(std::iter::empty()).is_none());
    }

    #[test]
    fn dims_serialise_as_numbers_or_symbols() {
        let t = TensorSpec::batched("z", &[16]);
        let s = serde_json::to_string(&t).unwrap();
        assert_eq!(s, r#"{"name":"z","shape":["B",16]}"#);
        assert_eq!(serde_json::from_str::<TensorSpec>(&s).unwrap(), t);
        assert_eq!(t.shape_string(), "[B, 16]");
    }
}
