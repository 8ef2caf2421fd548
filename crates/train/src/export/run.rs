//! `travatar-train export`: a fitted run folder to an avatar package.
//!
//! The package gets the run's checkpoint (decoders), its template (moved to
//! model space: the placed mesh less the run's origin, so `positions /
//! volradius_mm` is the model's template tensor), the rig's light
//! directions, the light scale of the training frames, an expression bank
//! (the encoder's `mu` for frames spread over every segment of the
//! dataset) and, when `travatar-train expression` has added one to the run,
//! the blendshape -> `z` MLP.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use travatar_core::package::{ExpressionCode, LightScale, Lights, Package, Provenance};
use travatar_core::primitives::PrimitiveLayout;

use super::{ExportSpec, ExpressionExport, Mlp, export_package};
use crate::expression::{self, ExpressionRecord};
use crate::infer::{encode_frame, spread};
use crate::run::{FittedRun, files, open_fitted};

/// Options of `travatar-train export`.
#[derive(Clone, Debug)]
pub struct ExportOptions {
    /// Run folder written by `fit`.
    pub run: PathBuf,
    /// The dataset (default: the run's).
    pub data: Option<PathBuf>,
    /// The package to write (`.travatar` zip; a folder when it has no
    /// extension).
    pub out: PathBuf,
    /// Expression codes in the bank, spread over the dataset's frames.
    pub bank: usize,
    /// The device the run's model is loaded on (`--device`).
    pub device: crate::device::TrainDevice,
}

/// Training seconds recorded in the run's `timing.csv` for the iterations
/// before `iterations` (the checkpoint's; an interrupted run may have logged
/// a few more), 0 without the file.
fn train_seconds(run: &Path, iterations: u64) -> f64 {
    let Ok(text) = std::fs::read_to_string(run.join(files::TIMING)) else {
        return 0.0;
    };
    text.lines()
        .skip(1)
        .filter_map(|l| {
            let mut f = l.split(',');
            let it: u64 = f.next()?.parse().ok()?;
            let s: f64 = f.next()?.parse().ok()?;
            (it < iterations).then_some(s)
        })
        .sum()
}

/// Runs `travatar-train export`; returns the package written.
pub fn export_run(opts: &ExportOptions) -> Result<Package> {
    let FittedRun {
        info,
        ds,
        model,
        iteration,
    } = open_fitted(&opts.run, opts.data.as_deref(), &opts.device.open()?)?;
    let placed = travatar_core::mesh::load_gltf(&opts.run.join(files::TEMPLATE))?;
    let origin = glam::DVec3::from(info.template.origin).as_vec3();
    let mut template = placed.clone();
    template.positions.iter_mut().for_each(|p| *p -= origin);
    let layout = PrimitiveLayout::new(&template, info.config.prim_grid())?;
    let frames = ds.frames();
    if frames.is_empty() {
        bail!("dataset {}: no frames", ds.dir().display());
    }
    let light_scale = LightScale::from_light_vectors(frames.iter().map(|f| &f.light[..]))
        .context("the dataset's frames have no light vectors")?
        .with_display_gain(ds.manifest().mean_gain(&info.train_cameras));
    let mut bank = Vec::new();
    for fi in spread(frames.len(), opts.bank.min(frames.len())) {
        let f = &frames[fi];
        let z = encode_frame(&model, &info, &ds, f.index, false)?;
        bank.push(ExpressionCode::new(&f.segment, f.index, z));
    }
    let expression = ExpressionRecord::load_if_present(&opts.run, &model.template.device())?;
    let spec = ExportSpec {
        config: &info.config,
        layout: &layout,
        template: &template,
        lights: Lights::from_rig(ds.rig()),
        light_scale,
        provenance: Provenance {
            dataset: ds.dir().display().to_string(),
            iterations: iteration,
            train_seconds: train_seconds(&opts.run, iteration),
            notes: format!(
                "run {} (preset {}, variant {}, seed {})",
                opts.run.display(),
                info.preset,
                info.variant,
                info.seed
            ),
            ..Provenance::default()
        },
        expression_bank: bank,
        expression: expression.as_ref().map(expression_export),
    };
    Ok(export_package(&model, &spec, &opts.out)?)
}

/// A run's expression network as the exporter takes it.
pub fn expression_export(record: &ExpressionRecord) -> ExpressionExport<'_> {
    ExpressionExport {
        mlp: Mlp {
            layers: &record.mlp.layers,
            leaky_slope: expression::SLOPE,
        },
        blendshapes: record.names.clone(),
        source: record.source,
    }
}
