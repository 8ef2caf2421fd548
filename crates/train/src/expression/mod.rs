//! `travatar-train expression` (paper section 4.5): a 3-layer MLP from a
//! frame's blendshape weights to its expression code `z` (the motion
//! encoder's `mu`), so that a monocular tracker or Live Link Face drives the
//! avatar.
//!
//! Inputs are ARKit's 52 blendshapes in [`travatar_core::drive::arkit::NAMES`]
//! order, read by one of two sources ([`ExpressionSource`]): the dataset's
//! `blendshapes.csv` (whatever its columns are, matched case-insensitively;
//! channels the dataset lacks are 0, so a live drive feeds the same vector),
//! or the face tracker on the capture's frontal camera ([`tracker`]), so that
//! the same tracker on a webcam drives the avatar as it read the capture.
//! Every tenth frame (in index order) is held out; the report gives the
//! held-out mean squared error of the MLP against a zero-`z` and a mean-`z`
//! baseline. The network goes to `expression.safetensors` in the run folder
//! (tensors `layers.<i>.weight [d_in, d_out]`, `layers.<i>.bias [d_out]`)
//! and the report to `expression.json`; `travatar-train export` adds it to
//! the package as `expression.onnx`, recording the source.

pub mod tracker;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use burn::module::{Module, Param};
use burn::nn::{Linear, LinearConfig};
use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use burn::tensor::activation::leaky_relu;
use serde::Serialize;
use travatar_core::dataset::{Dataset, reorder_blendshapes};
use travatar_core::drive::arkit::NAMES;
pub use travatar_core::package::ExpressionSource;

use crate::infer::encode_frame;
use crate::io::{TensorEntry, read_tensor_file_with_metadata, write_tensor_file};
use crate::run::{FittedRun, open_fitted};

/// File of the fitted network in a run folder.
pub const WEIGHTS_FILE: &str = "expression.safetensors";
/// File of the fit's report in a run folder.
pub const REPORT_FILE: &str = "expression.json";
/// Negative slope of the MLP's LeakyReLUs.
pub const SLOPE: f64 = 0.2;

/// Widest hidden layer [`fit_expression`] accepts.
pub const MAX_HIDDEN: usize = 4096;
/// Most Adam steps [`fit_expression`] accepts.
pub const MAX_STEPS: usize = 1_000_000;

/// Options of `travatar-train expression`.
#[derive(Clone, Debug)]
pub struct ExpressionOptions {
    /// Run folder written by `fit`.
    pub run: PathBuf,
    /// Dataset with `blendshapes.csv` (the run's or another take of the subject).
    pub data: PathBuf,
    /// What reads the weights: the dataset's `blendshapes.csv` or the face
    /// tracker on `camera`'s images.
    pub source: ExpressionSource,
    /// The tracker's camera (default: the run's frontal encoder camera).
    pub camera: Option<String>,
    /// The tracker's neutral face where the capture has no `neutral`
    /// segment: its first this many tracked frames (at least 1).
    pub neutral_frames: usize,
    /// Hidden width of the MLP, 1 to [`MAX_HIDDEN`].
    pub hidden: usize,
    /// Adam steps (full batch), 1 to [`MAX_STEPS`].
    pub steps: usize,
    /// Adam learning rate: finite and > 0.
    pub lr: f64,
    /// Seed of the initialisation.
    pub seed: u64,
    /// Progress bar.
    pub progress: bool,
    /// The device the run's encoder and the MLP compute on (`--device`).
    pub device: crate::device::TrainDevice,
}

/// The MLP: `Linear -> LeakyReLU -> Linear -> LeakyReLU -> Linear`.
#[derive(Module, Debug)]
pub struct ExpressionMlp {
    /// The three layers, input first.
    pub layers: Vec<Linear>,
}

impl ExpressionMlp {
    /// A new network `d_in -> hidden -> hidden -> d_out`.
    pub fn init(d_in: usize, hidden: usize, d_out: usize, device: &Device) -> Self {
        let dims = [d_in, hidden, hidden, d_out];
        ExpressionMlp {
            layers: dims
                .windows(2)
                .map(|w| LinearConfig::new(w[0], w[1]).init(device))
                .collect(),
        }
    }

    /// `z [B, d_out]` of blendshape weights `x [B, d_in]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let n = self.layers.len();
        let mut h = x;
        for (i, l) in self.layers.iter().enumerate() {
            h = l.forward(h);
            if i + 1 < n {
                h = leaky_relu(h, SLOPE);
            }
        }
        h
    }
}

/// The network of a run and its input names, for export.
#[derive(Debug)]
pub struct ExpressionRecord {
    /// The network.
    pub mlp: ExpressionMlp,
    /// Input names (ARKit order).
    pub names: Vec<String>,
    /// What read the weights it was fitted on.
    pub source: ExpressionSource,
}

impl ExpressionRecord {
    /// The record in `run`'s `expression.safetensors`, `None` without one.
    pub fn load_if_present(run: &Path, device: &Device) -> Result<Option<Self>> {
        let path = run.join(WEIGHTS_FILE);
        if !path.exists() {
            return Ok(None);
        }
        let (tensors, meta) = read_tensor_file_with_metadata(&path)?;
        let source = match meta.get("source").map(String::as_str) {
            None | Some("blendshapes") => ExpressionSource::Blendshapes,
            Some("tracker") => ExpressionSource::Tracker,
            Some(other) => bail!(
                "{}: metadata source {other:?}, expected \"blendshapes\" or \"tracker\"",
                path.display()
            ),
        };
        let mut layers = Vec::new();
        for i in 0.. {
            let (Some(w), Some(b)) = (
                tensors.get(&format!("layers.{i}.weight")),
                tensors.get(&format!("layers.{i}.bias")),
            ) else {
                break;
            };
            if w.shape.len() != 2 || b.shape != [w.shape[1]] {
                bail!(
                    "{}: layers.{i} has weight {:?} and bias {:?}, expected [d_in, d_out] and [d_out]",
                    path.display(),
                    w.shape,
                    b.shape
                );
            }
            let weight = Tensor::<2>::from_data(
                TensorData::new(w.data.clone(), [w.shape[0], w.shape[1]]),
                device,
            );
            let bias =
                Tensor::<1>::from_data(TensorData::new(b.data.clone(), [b.shape[0]]), device);
            let mut lin = LinearConfig::new(w.shape[0], w.shape[1]).init(device);
            lin.weight = Param::from_tensor(weight);
            lin.bias = Some(Param::from_tensor(bias));
            layers.push(lin);
        }
        if layers.is_empty() {
            bail!("{}: no layers.0.weight / layers.0.bias", path.display());
        }
        if layers[0].weight.dims()[0] != NAMES.len() {
            bail!(
                "{}: the first layer takes {} inputs, expected the {} ARKit blendshapes",
                path.display(),
                layers[0].weight.dims()[0],
                NAMES.len()
            );
        }
        Ok(Some(ExpressionRecord {
            mlp: ExpressionMlp { layers },
            names: NAMES.iter().map(|s| s.to_string()).collect(),
            source,
        }))
    }
}

/// The report of a fit (also `expression.json`).
#[derive(Clone, Debug, Serialize)]
pub struct ExpressionReport {
    /// What read the weights.
    pub source: ExpressionSource,
    /// With the tracker: its camera, the frames it read a face in, the
    /// neutral frames, the frames cropped from the rig and those lost.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tracker: Option<TrackerSummary>,
    /// Frames used for training / held out.
    pub train_frames: usize,
    /// Held-out frames.
    pub held_out_frames: usize,
    /// Input weights that carry a signal: the dataset's blendshape columns
    /// that are ARKit names, or the tracker's weights that are not 0 in
    /// every frame.
    pub matched_blendshapes: usize,
    /// Held-out mean squared error of the MLP's `z`.
    pub held_out_mse: f64,
    /// Held-out MSE of predicting `z = 0`.
    pub zero_z_mse: f64,
    /// Held-out MSE of predicting the training frames' mean `z`.
    pub mean_z_mse: f64,
    /// Training MSE at the end.
    pub train_mse: f64,
}

/// The tracker's part of an [`ExpressionReport`].
#[derive(Clone, Debug, Serialize)]
pub struct TrackerSummary {
    /// The camera whose images were tracked.
    pub camera: String,
    /// Frames in which a face was read.
    pub tracked_frames: usize,
    /// Frames taken as the neutral face.
    pub neutral_frames: usize,
    /// Tracked frames whose region came from the rig's projection of the
    /// head (the detector found no face in them).
    pub cropped_from_rig: usize,
    /// Frames in which no face was read (left out of the fit).
    pub lost_frames: usize,
}

/// The dataset's blendshape rows as 52-vectors in ARKit order, by frame.
fn arkit_rows(ds: &Dataset) -> Result<(BTreeMap<u64, Vec<f32>>, usize)> {
    let bs = ds.blendshapes().with_context(|| {
        format!(
            "dataset {} has no blendshapes.csv: the expression MLP needs per-frame blendshape weights",
            ds.dir().display()
        )
    })?;
    let matched = reorder_blendshapes(&bs.names, &vec![0.0; bs.names.len()], &NAMES).1;
    if matched == 0 {
        bail!(
            "dataset {}: none of the blendshapes.csv columns is an ARKit blendshape name",
            ds.dir().display()
        );
    }
    let rows = bs
        .rows
        .iter()
        .map(|(f, w)| (*f, reorder_blendshapes(&bs.names, w, &NAMES).0))
        .collect();
    Ok((rows, matched))
}

fn mse(a: &[f32], b: &[f32]) -> f64 {
    let n = a.len().max(1) as f64;
    a.iter()
        .zip(b)
        .map(|(x, y)| ((x - y) as f64).powi(2))
        .sum::<f64>()
        / n
}

impl ExpressionOptions {
    /// Checks the sizes and the learning rate: `hidden` in 1..=[`MAX_HIDDEN`],
    /// `steps` in 1..=[`MAX_STEPS`], `lr` finite and > 0.
    pub fn validate(&self) -> Result<()> {
        if !(1..=MAX_HIDDEN).contains(&self.hidden) {
            bail!(
                "--hidden {}: the hidden width must be between 1 and {MAX_HIDDEN}",
                self.hidden
            );
        }
        if !(1..=MAX_STEPS).contains(&self.steps) {
            bail!(
                "--steps {}: the number of Adam steps must be between 1 and {MAX_STEPS}",
                self.steps
            );
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            bail!(
                "--lr {}: the learning rate must be a finite number > 0",
                self.lr
            );
        }
        Ok(())
    }
}

/// Runs `travatar-train expression`. The options are checked first
/// ([`ExpressionOptions::validate`]); a fit whose loss, predictions or
/// weights are not finite fails, naming what diverged, and leaves the run's
/// earlier `expression.safetensors` and `expression.json` as they were.
pub fn fit_expression(opts: &ExpressionOptions) -> Result<ExpressionReport> {
    opts.validate()?;
    let plain = opts.device.open()?;
    let FittedRun {
        info, ds, model, ..
    } = open_fitted(&opts.run, Some(&opts.data), &plain)?;
    let bar = if opts.progress {
        let b = indicatif::ProgressBar::new(0);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:30} {pos}/{len} {msg} [{elapsed_precise} < {eta_precise}]",
            )
            .unwrap(),
        );
        b
    } else {
        indicatif::ProgressBar::hidden()
    };
    let (rows, matched, summary) = match opts.source {
        ExpressionSource::Blendshapes => {
            let (rows, matched) = arkit_rows(&ds)?;
            (rows, matched, None)
        }
        ExpressionSource::Tracker => {
            let camera = opts
                .camera
                .clone()
                .unwrap_or_else(|| info.encoder_cameras[0].clone());
            bar.set_length(ds.frames().len() as u64);
            bar.set_message(format!("tracking camera {camera}"));
            let origin = glam::DVec3::from(info.template.origin);
            let radius = f64::from(info.config.volradius_mm);
            let reading =
                tracker::read_capture(&ds, &camera, origin, radius, opts.neutral_frames, &bar)?;
            if reading.cropped_from_rig > 0 {
                bar.suspend(|| {
                    eprintln!(
                        "note: the detector found no face in {} of camera {camera}'s images; \
                         their face region is the rig's projection of the head",
                        reading.cropped_from_rig
                    )
                });
            }
            let matched = (0..NAMES.len())
                .filter(|&k| reading.rows.values().any(|r| r[k] != 0.0))
                .count();
            let summary = TrackerSummary {
                camera,
                tracked_frames: reading.rows.len(),
                neutral_frames: reading.neutral.len(),
                cropped_from_rig: reading.cropped_from_rig,
                lost_frames: reading.lost.len(),
            };
            (reading.rows, matched, Some(summary))
        }
    };
    let frames: Vec<_> = ds
        .frames()
        .iter()
        .filter(|f| rows.contains_key(&f.index))
        .collect();
    if frames.len() < 10 {
        bail!(
            "dataset {}: {} frames have {}; the expression MLP needs at least 10",
            ds.dir().display(),
            frames.len(),
            match opts.source {
                ExpressionSource::Blendshapes => "blendshape weights",
                ExpressionSource::Tracker => "a face the tracker read",
            }
        );
    }
    bar.set_position(0);
    bar.set_length((frames.len() + opts.steps) as u64);
    bar.set_message("encoding frames");
    let z_dim = info.config.z_dim;
    let (mut xt, mut zt, mut xh, mut zh) = (vec![], vec![], vec![], vec![]);
    for (i, f) in frames.iter().enumerate() {
        let z = encode_frame(&model, &info, &ds, f.index, false)?;
        let x = &rows[&f.index];
        if i % 10 == 9 {
            xh.extend_from_slice(x);
            zh.extend(z);
        } else {
            xt.extend_from_slice(x);
            zt.extend(z);
        }
        bar.inc(1);
    }
    let (nt, nh) = (zt.len() / z_dim, zh.len() / z_dim);
    let device = plain.clone().autodiff();
    device.seed(opts.seed);
    let d = NAMES.len();
    let x_train = Tensor::<2>::from_data(TensorData::new(xt, [nt, d]), &device);
    let z_train = Tensor::<2>::from_data(TensorData::new(zt.clone(), [nt, z_dim]), &device);
    let mut mlp = ExpressionMlp::init(d, opts.hidden, z_dim, &device);
    let mut optim = AdamConfig::new().init();
    bar.set_message("fitting");
    let mut train_mse = f64::NAN;
    for _ in 0..opts.steps {
        let loss = (mlp.forward(x_train.clone()) - z_train.clone())
            .powi_scalar(2)
            .mean();
        train_mse = loss.clone().into_scalar::<f32>() as f64;
        let grads = GradientsParams::from_grads(loss.backward(), &mlp);
        mlp = optim.step(opts.lr, mlp, grads);
        bar.inc(1);
    }
    bar.finish_and_clear();
    if !train_mse.is_finite() {
        bail!(
            "the expression fit diverged: training MSE is {train_mse} after {} steps at --lr {:e}; \
             nothing written (try a smaller --lr)",
            opts.steps,
            opts.lr
        );
    }
    let mlp = mlp.valid();
    let x_held = Tensor::<2>::from_data(TensorData::new(xh, [nh, d]), &plain);
    let pred: Vec<f32> = mlp
        .forward(x_held)
        .into_data()
        .try_to_vec::<f32>()
        .map_err(|e| anyhow::anyhow!("reading predictions: {e:?}"))?;
    let mut mean = vec![0.0f32; z_dim];
    for z in zt.chunks_exact(z_dim) {
        mean.iter_mut()
            .zip(z)
            .for_each(|(m, v)| *m += v / nt as f32);
    }
    let mean_rep: Vec<f32> = (0..nh).flat_map(|_| mean.iter().copied()).collect();
    let report = ExpressionReport {
        source: opts.source,
        tracker: summary,
        train_frames: nt,
        held_out_frames: nh,
        matched_blendshapes: matched,
        held_out_mse: mse(&pred, &zh),
        zero_z_mse: mse(&vec![0.0; zh.len()], &zh),
        mean_z_mse: mse(&mean_rep, &zh),
        train_mse,
    };
    for (what, v) in [
        ("held-out MSE", report.held_out_mse),
        ("zero-z MSE", report.zero_z_mse),
        ("mean-z MSE", report.mean_z_mse),
    ] {
        if !v.is_finite() {
            bail!("the expression fit's {what} is {v}: nothing written");
        }
    }
    save(&mlp, opts.source, &opts.run)?;
    travatar_core::io::write_atomic(
        &opts.run.join(REPORT_FILE),
        serde_json::to_string_pretty(&report)?.as_bytes(),
    )?;
    Ok(report)
}

/// Writes the network to the run's `expression.safetensors`; refuses (and
/// writes nothing) when a weight is not finite.
fn save(mlp: &ExpressionMlp, source: ExpressionSource, run: &Path) -> Result<()> {
    let mut tensors = BTreeMap::new();
    for (i, l) in mlp.layers.iter().enumerate() {
        let w = l.weight.val();
        let shape = w.dims().to_vec();
        let data = w
            .into_data()
            .try_to_vec::<f32>()
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        tensors.insert(format!("layers.{i}.weight"), TensorEntry { shape, data });
        let b = l
            .bias
            .as_ref()
            .context("expression MLP layer without bias")?
            .val();
        let shape = b.dims().to_vec();
        let data = b
            .into_data()
            .try_to_vec::<f32>()
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        tensors.insert(format!("layers.{i}.bias"), TensorEntry { shape, data });
    }
    for (name, t) in &tensors {
        if let Some(k) = t.data.iter().position(|v| !v.is_finite()) {
            bail!(
                "the expression MLP's {name}[{k}] is {} (not finite): nothing written",
                t.data[k]
            );
        }
    }
    let meta = BTreeMap::from([
        ("inputs".to_string(), NAMES.join(",")),
        ("source".to_string(), source.name().to_string()),
    ]);
    write_tensor_file(&run.join(WEIGHTS_FILE), &tensors, &meta)?;
    Ok(())
}
