//! `travatar-train eval`: MAE, PSNR and SSIM on held-out cameras (novel
//! views), on training cameras, and under the environment lighting of the
//! dataset's test frames (relighting).
//!
//! Every view is rendered with [`crate::infer::Renderer`] (the reference
//! marcher); the ground truth is brought to the camera's units
//! ([`crate::infer::target_units`]), and [`metrics`] compares the two.

pub mod metrics;

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use travatar_core::dataset::Dataset;
use travatar_core::primitives::PrimitiveLayout;
use travatar_core::raymarch::{self, MarchOptions};
use travatar_core::rig::Camera;

use crate::data::encoder_views;
use crate::infer::{Renderer, ViewLight, plate, spread, target_units};
use crate::run::{FittedRun, files, open_fitted};

pub use metrics::{Accum, SplitMetrics};

/// Checks a split's camera list is usable.
pub fn cameras_by_name<'a>(ds: &'a Dataset, names: &[String]) -> Result<Vec<(usize, &'a Camera)>> {
    names
        .iter()
        .map(|n| {
            ds.rig()
                .cameras
                .iter()
                .position(|c| &c.name == n)
                .map(|i| (i, &ds.rig().cameras[i]))
                .with_context(|| format!("camera {n:?} is not in the dataset's rig"))
        })
        .collect::<Result<Vec<_>>>()
        .and_then(|v| {
            if v.is_empty() {
                bail!("no cameras")
            } else {
                Ok(v)
            }
        })
}

/// Options of [`evaluate`].
#[derive(Clone, Debug)]
pub struct EvalOptions {
    /// Run folder.
    pub run: PathBuf,
    /// Dataset folder.
    pub data: PathBuf,
    /// At most this many training frames for the view splits (spread evenly).
    pub max_frames: usize,
    /// Show a progress bar.
    pub progress: bool,
}

/// Runs `travatar-train eval`: a JSON object with one entry per split
/// (`novel_view`, `train_view`, `relight`, `relight:<env>`), each with
/// mae, psnr, ssim, frames, images and cameras.
pub fn evaluate(opts: &EvalOptions) -> Result<serde_json::Value> {
    let FittedRun {
        info,
        ds,
        model,
        iteration,
    } = open_fitted(&opts.run, Some(&opts.data))?;
    let template = travatar_core::mesh::load_gltf(&opts.run.join(files::TEMPLATE))?;
    let layout = PrimitiveLayout::new(&template, info.config.prim_grid())?;
    let r = Renderer {
        model: &model,
        layout: &layout,
        origin: glam::DVec3::from(info.template.origin).as_vec3(),
        opts: MarchOptions {
            volradius: info.config.volradius_mm,
            dt: raymarch::DEFAULT_DT,
        },
        encoder_res: info.config.encoder_res,
    };
    let res = info.config.encoder_res;
    let enc = &info.encoder_cameras;
    let frames = spread(ds.frames().len(), opts.max_frames);
    let held = if info.held_out_cameras.is_empty() {
        Vec::new()
    } else {
        cameras_by_name(&ds, &info.held_out_cameras)?
    };
    let train: Vec<(usize, &Camera)> = cameras_by_name(&ds, &info.train_cameras)?
        .into_iter()
        .take(4)
        .collect();
    let all: Vec<(usize, &Camera)> = ds.rig().cameras.iter().enumerate().collect();
    let n_work = frames.len() * (held.len() + train.len()) + ds.test_frames().len() * all.len();
    let bar = if opts.progress {
        let b = indicatif::ProgressBar::new(n_work as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:30} {pos}/{len} images [{elapsed_precise} < {eta_precise}]",
            )
            .unwrap(),
        );
        b
    } else {
        indicatif::ProgressBar::hidden()
    };
    let mut novel = Accum::default();
    let mut trainv = Accum::default();
    for &fi in &frames {
        let f = &ds.frames()[fi];
        let views = encoder_views(&ds, enc, f.index, res, false)?;
        for (acc, cams) in [(&mut novel, &held), (&mut trainv, &train)] {
            for &(ci, cam) in cams {
                let gain = ds.manifest().gain_of(&cam.name);
                let bg = plate(&ds, &cam.name, f.index, false)?;
                let pred = r.render(
                    &views,
                    ViewLight::Grey(&f.light),
                    cam,
                    ci,
                    gain,
                    bg.as_deref(),
                )?;
                let gt = target_units(&*ds.image(&cam.name, f.index)?, gain);
                acc.add(f.index, cam, &pred, &gt)?;
                bar.inc(1);
            }
        }
    }
    let mut relight = Accum::default();
    let mut per_env: BTreeMap<String, Accum> = Default::default();
    for t in ds.test_frames() {
        let views = encoder_views(&ds, enc, t.index, res, true)?;
        let l = &t.light;
        for &(ci, cam) in &all {
            let gain = ds.manifest().gain_of(&cam.name);
            let bg = plate(&ds, &cam.name, t.index, true)?;
            let pred = r.render(
                &views,
                ViewLight::Rgb(&l.r, &l.g, &l.b),
                cam,
                ci,
                gain,
                bg.as_deref(),
            )?;
            let gt = target_units(&*ds.test_image(&cam.name, t.index)?, gain);
            relight.add(t.index, cam, &pred, &gt)?;
            per_env
                .entry(t.env.clone())
                .or_default()
                .add(t.index, cam, &pred, &gt)?;
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    let mut out = serde_json::Map::new();
    let mut put = |name: String, a: &Accum| {
        if let Some(m) = a.finish() {
            out.insert(name, serde_json::to_value(m).expect("metrics serialise"));
        }
    };
    put("novel_view".into(), &novel);
    put("train_view".into(), &trainv);
    put("relight".into(), &relight);
    for (env, a) in &per_env {
        put(format!("relight:{env}"), a);
    }
    if out.is_empty() {
        bail!(
            "nothing to evaluate: the run has no held-out cameras and the dataset no test frames"
        );
    }
    let mut top = serde_json::Map::new();
    top.insert("run".into(), opts.run.display().to_string().into());
    top.insert("dataset".into(), opts.data.display().to_string().into());
    top.insert("iteration".into(), iteration.into());
    top.insert("splits".into(), serde_json::Value::Object(out));
    Ok(serde_json::Value::Object(top))
}
