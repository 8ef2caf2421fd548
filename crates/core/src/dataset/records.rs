//! The per-frame records of a dataset: `frames.jsonl` ([`FrameRecord`]) and
//! `test/frames.jsonl` ([`TestFrameRecord`]), one JSON object a line.

use crate::{Error, Result};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A head pose: `x_world = R x_head + t`, millimetres; `R` row major.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HeadPose {
    /// Rotation head -> world, row major.
    #[serde(rename = "R")]
    pub r: [[f64; 3]; 3],
    /// Translation head -> world, millimetres.
    pub t: [f64; 3],
}

/// One captured frame (a line of `frames.jsonl`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameRecord {
    /// Frame index: names the image files (`<index:06>`); unique and
    /// increasing through the file (gaps are allowed: dropped frames).
    pub index: u64,
    /// Capture time in seconds.
    pub time: f64,
    /// Name of the segment (expression, sentence, ...) the frame belongs to.
    pub segment: String,
    /// Light intensities in rig order (one per rig light, each >= 0; 1.0 is
    /// a unit at full brightness).
    pub light: Vec<f32>,
    /// Head pose, where known (ground truth of synthetic data, Multiface's
    /// tracked pose); absent otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub head_pose: Option<HeadPose>,
}

/// A light vector per colour channel (environment lighting of test frames).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RgbLight {
    /// Red intensities, rig order.
    pub r: Vec<f32>,
    /// Green intensities, rig order.
    pub g: Vec<f32>,
    /// Blue intensities, rig order.
    pub b: Vec<f32>,
}

/// One ground-truth test frame under known environment lighting (a line of
/// `test/frames.jsonl`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TestFrameRecord {
    /// Index: names the image files under `test/`; unique and increasing.
    pub index: u64,
    /// Segment (expression) of the frame.
    pub segment: String,
    /// Name of the environment map (e.g. `forest`).
    pub env: String,
    /// The environment's light vector per channel, rig order.
    pub light: RgbLight,
    /// Head pose, where known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub head_pose: Option<HeadPose>,
    /// The held-out expression's blendshape weights, in the column order of
    /// the dataset's `blendshapes.csv`, where known (a synthetic capture
    /// knows them; they drive a package's `expression.onnx` in eval).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub blendshapes: Option<Vec<f32>>,
}

/// Checks a light vector: `n_lights` finite values >= 0.
pub(crate) fn check_light(light: &[f32], n_lights: usize) -> std::result::Result<(), String> {
    if light.len() != n_lights {
        return Err(format!(
            "light has {} values, the rig has {n_lights} lights",
            light.len()
        ));
    }
    if let Some(j) = light.iter().position(|v| !v.is_finite() || *v < 0.0) {
        return Err(format!(
            "light {j} has intensity {}, expected a finite value >= 0",
            light[j]
        ));
    }
    Ok(())
}

fn check_pose(pose: &Option<HeadPose>) -> std::result::Result<(), String> {
    if let Some(p) = pose
        && p.r.iter().flatten().chain(&p.t).any(|v| !v.is_finite())
    {
        return Err("head_pose: R and t must be finite".into());
    }
    Ok(())
}

impl FrameRecord {
    /// Checks the fields against a rig of `n_lights` lights.
    pub fn validate(&self, n_lights: usize) -> std::result::Result<(), String> {
        if !self.time.is_finite() {
            return Err(format!("time {} s is not finite", self.time));
        }
        check_light(&self.light, n_lights)?;
        check_pose(&self.head_pose)
    }
}

impl TestFrameRecord {
    /// Checks the fields against a rig of `n_lights` lights.
    pub fn validate(&self, n_lights: usize) -> std::result::Result<(), String> {
        if self.env.is_empty() {
            return Err("env: empty environment name".into());
        }
        for (c, l) in [
            ("r", &self.light.r),
            ("g", &self.light.g),
            ("b", &self.light.b),
        ] {
            check_light(l, n_lights).map_err(|m| format!("light.{c}: {m}"))?;
        }
        if let Some(j) = self
            .blendshapes
            .iter()
            .flatten()
            .position(|v| !v.is_finite())
        {
            return Err(format!("blendshapes[{j}] is not finite"));
        }
        check_pose(&self.head_pose)
    }
}

/// Records that have an index and can be checked against a rig.
pub(crate) trait Record: Serialize + DeserializeOwned {
    fn index(&self) -> u64;
    fn check(&self, n_lights: usize) -> std::result::Result<(), String>;
}

impl Record for FrameRecord {
    fn index(&self) -> u64 {
        self.index
    }
    fn check(&self, n_lights: usize) -> std::result::Result<(), String> {
        self.validate(n_lights)
    }
}

impl Record for TestFrameRecord {
    fn index(&self) -> u64 {
        self.index
    }
    fn check(&self, n_lights: usize) -> std::result::Result<(), String> {
        self.validate(n_lights)
    }
}

/// Checks that `index` may follow `previous` (strictly increasing).
pub(crate) fn check_order(previous: Option<u64>, index: u64) -> std::result::Result<(), String> {
    match previous {
        Some(p) if index == p => Err(format!("index {index} is a duplicate")),
        Some(p) if index < p => Err(format!(
            "index {index} comes after {p} (indices must increase)"
        )),
        _ => Ok(()),
    }
}

/// Parses JSON Lines of records, checking each against the rig and the
/// order of indices; messages name `path` and the line (from 1).
pub(crate) fn parse_jsonl<R: Record>(text: &str, path: &Path, n_lights: usize) -> Result<Vec<R>> {
    let mut out: Vec<R> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let at = i + 1;
        let fail = |m: String| Error::format(path, format!("line {at}: {m}"));
        if line.trim().is_empty() {
            return Err(fail(
                "empty line (one JSON object per line expected)".into(),
            ));
        }
        let rec: R = serde_json::from_str(line).map_err(|e| {
            let msg = e.to_string();
            let msg = msg.rfind(" at line ").map_or(msg.as_str(), |p| &msg[..p]);
            fail(format!("column {}: not a valid record: {msg}", e.column()))
        })?;
        rec.check(n_lights).map_err(&fail)?;
        check_order(out.last().map(Record::index), rec.index()).map_err(&fail)?;
        out.push(rec);
    }
    Ok(out)
}

/// JSON Lines text of records (one object and a newline each).
pub(crate) fn to_jsonl<R: Record>(records: &[R]) -> Result<String> {
    let mut text = String::new();
    for r in records {
        let line = serde_json::to_string(r).map_err(|e| {
            Error::invalid(format!(
                "record {}: cannot be written as JSON: {e}",
                r.index()
            ))
        })?;
        text.push_str(&line);
        text.push('\n');
    }
    Ok(text)
}
