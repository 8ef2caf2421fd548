//! Loading what a run folder holds: a checkpoint into a model and its
//! optimizer, and a whole fitted run for inference.

use std::path::Path;

use anyhow::{Context, Result};
use burn::module::Module;
use burn::optim::{AdamConfig, ModuleOptimizer};
use burn::prelude::*;
use burn::store::ModuleRecord;
use travatar_core::dataset::Dataset;

use super::{AmbientFade, RunInfo, files};
use crate::checkpoint::Checkpoint;
use crate::data;
use crate::model::{AvatarModel, AvatarModelConfig};

/// A fitted run opened for inference (`eval`, `expression`, `export`).
pub struct FittedRun {
    /// run.json.
    pub info: RunInfo,
    /// The dataset, checked against the run's config and cameras.
    pub ds: Dataset,
    /// The model of the checkpoint, on the device it was opened on.
    pub model: AvatarModel,
    /// Iterations the checkpoint had done.
    pub iteration: u64,
}

/// Opens the run in `run` with the dataset `data` (default: the run's) and
/// its checkpoint's model on `device`, refusing a dataset that does not
/// match and a broken checkpoint.
pub fn open_fitted(run: &Path, data: Option<&Path>, device: &Device) -> Result<FittedRun> {
    let info = RunInfo::load(run)?;
    let data = data.map_or_else(|| info.dataset.clone(), Path::to_path_buf);
    let ds =
        Dataset::open(&data).with_context(|| format!("opening the dataset {}", data.display()))?;
    data::check_matches(
        &info.config,
        &info.fingerprint.cameras,
        &ds,
        &format!("the run in {}", run.display()),
    )?;
    let path = run.join(files::CHECKPOINT);
    let ckpt = Checkpoint::load(&path)?;
    let (model, _) = load_checkpoint(&ckpt, &info, device, &path)?;
    Ok(FittedRun {
        info,
        ds,
        model,
        iteration: ckpt.meta.iteration,
    })
}

/// Loads a checkpoint into a freshly built model and optimizer.
pub fn load_checkpoint(
    ckpt: &Checkpoint,
    info: &RunInfo,
    device: &Device,
    path: &Path,
) -> Result<(AvatarModel, ModuleOptimizer)> {
    let n_cams = info.fingerprint.cameras.len();
    let cfg = AvatarModelConfig::from_avatar(&ckpt.meta.config, n_cams)?;
    let bad = |m: String| anyhow::anyhow!("{}: not a usable checkpoint: {m}", path.display());
    let model_bytes = ckpt
        .blob("model")
        .ok_or_else(|| bad("no model record".into()))?;
    let record =
        ModuleRecord::from_bytes(burn::tensor::Bytes::from_bytes_vec(model_bytes.to_vec()))
            .map_err(|e| bad(format!("model record: {e}")))?;
    let model = cfg.init(device).try_load_record(record).map_err(|e| {
        bad(format!(
            "model record does not fit the run's configuration: {e}"
        ))
    })?;
    let tb = ckpt
        .blob("template")
        .ok_or_else(|| bad("no template".into()))?;
    let n = ckpt.meta.config.n_mesh;
    if tb.len() != n * 12 {
        return Err(bad(format!(
            "template blob has {} bytes, expected {} for {n} vertices",
            tb.len(),
            n * 12
        )));
    }
    let tv: Vec<f32> = tb
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    let mut model = model.with_template(Tensor::from_data(TensorData::new(tv, [n, 3]), device));
    // The ambient term's weight is not a parameter: it is the run's fade at
    // the checkpoint's iteration.
    model.appearance.ambient =
        AmbientFade::weight_of(info.ambient_fade.as_ref(), ckpt.meta.iteration);
    let optim = AdamConfig::new().init();
    let optim = match ckpt.blob("optimizer") {
        Some(b) => {
            let rec = burn::optim::OptimizerRecord::from_bytes(
                burn::tensor::Bytes::from_bytes_vec(b.to_vec()),
            )
            .map_err(|e| bad(format!("optimizer record: {e}")))?;
            optim.load_record(rec)
        }
        None => return Err(bad("no optimizer state".into())),
    };
    Ok((model, optim))
}
