//! `travatar-train eval`: MAE, PSNR and SSIM, on the whole image and on the
//! head, on held-out cameras (novel views), on training cameras, and under
//! the environment lighting of the dataset's test frames (relighting).
//!
//! What is scored is a run's model ([`avatar::RunAvatar`], through
//! [`crate::infer::Renderer`]) or an exported package
//! ([`package::PackageAvatar`], through ONNX Runtime); both march with the
//! reference marcher. The ground truth is brought to the camera's units
//! ([`crate::infer::target_units`]), its foreground mask is the capture's
//! coverage where the dataset has one (`test/masks/`) and the plate
//! difference otherwise ([`travatar_core::dataset::mask`]), and
//! [`metrics`] compares the two; where the dataset has region maps
//! (`test/regions/`), [`colour`] compares the mean colour of the skin and
//! the hair (CIEDE2000) per relight split.

pub mod avatar;
pub mod colour;
pub mod metrics;
pub mod package;
pub mod sheet;

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use travatar_core::dataset::Dataset;
use travatar_core::dataset::mask::{coverage_mask, plate_difference_mask};
use travatar_core::primitives::PrimitiveLayout;
use travatar_core::raymarch::{self, MarchOptions};
use travatar_core::rig::Camera;

use crate::data::{encoder_cameras, split_cameras};
use crate::expression::ExpressionRecord;
use crate::infer::{Placement, Renderer, ViewLight, plate, spread, target_units};
use crate::run::{FittedRun, files, open_fitted};
use avatar::{FrameRef, RunAvatar, RunDrive, Scored};
use metrics::Pair;
use package::PackageAvatar;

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

/// What [`evaluate`] scores.
#[derive(Clone, Debug)]
pub enum Subject {
    /// A run folder written by `fit`.
    Run {
        /// The folder.
        run: PathBuf,
        /// Score it as its exported package would be scored (`z` from the
        /// run's expression model, the dataset's head poses, no colour
        /// calibration) instead of as training sees it.
        as_package: bool,
    },
    /// An exported `.travatar` package.
    Package(PathBuf),
}

/// Options of [`evaluate`].
#[derive(Clone, Debug)]
pub struct EvalOptions {
    /// What is scored.
    pub subject: Subject,
    /// Dataset folder.
    pub data: PathBuf,
    /// At most this many training frames for the view splits (spread evenly).
    pub max_frames: usize,
    /// ONNX Runtime intra-op threads (packages).
    pub threads: usize,
    /// Show a progress bar.
    pub progress: bool,
    /// The device a run's model decodes on (`--device`; packages decode in
    /// ONNX Runtime on the CPU).
    pub device: crate::device::TrainDevice,
}

/// Runs `travatar-train eval`: a JSON object with one entry per split
/// (`novel_view`, `train_view`, `relight`, `relight:<env>`), each with
/// whole-image mae, psnr, ssim, the `foreground` ones, `foreground_fraction`,
/// `head_crop_ssim`, `mask_sources`, frames, images and cameras.
pub fn evaluate(opts: &EvalOptions) -> Result<serde_json::Value> {
    let mut top = serde_json::Map::new();
    let splits = match &opts.subject {
        Subject::Run { run, as_package } => {
            let FittedRun {
                info,
                ds,
                model,
                iteration,
            } = open_fitted(run, Some(&opts.data), &opts.device.open()?)?;
            let template = travatar_core::mesh::load_gltf(&run.join(files::TEMPLATE))?;
            let layout = PrimitiveLayout::new(&template, info.config.prim_grid())?;
            let origin = glam::DVec3::from(info.template.origin);
            let drive = if *as_package {
                let expression = ExpressionRecord::load_if_present(run, &model.template.device())?
                    .with_context(|| {
                        format!(
                            "run {} has no expression model (run `travatar-train expression` first): --as-package drives the run from blendshape weights",
                            run.display()
                        )
                    })?;
                RunDrive::AsPackage {
                    expression,
                    placement: Placement::new(&ds, origin, f64::from(info.config.volradius_mm)),
                }
            } else {
                RunDrive::Encoder
            };
            let avatar = RunAvatar {
                renderer: Renderer {
                    model: &model,
                    layout: &layout,
                    origin: origin.as_vec3(),
                    opts: MarchOptions {
                        volradius: info.config.volradius_mm,
                        dt: raymarch::DEFAULT_DT,
                    },
                    encoder_res: info.config.encoder_res,
                    view_frame: info.view_frame,
                },
                encoder: info.encoder_input(),
                drive,
            };
            top.insert("run".into(), run.display().to_string().into());
            top.insert("iteration".into(), iteration.into());
            top.insert(
                "drive".into(),
                if *as_package { "as_package" } else { "encoder" }.into(),
            );
            let held = if info.held_out_cameras.is_empty() {
                Vec::new()
            } else {
                cameras_by_name(&ds, &info.held_out_cameras)?
            };
            let train = cameras_by_name(&ds, &info.train_cameras)?;
            score(&avatar, &ds, &held, &train, opts)?
        }
        Subject::Package(path) => {
            let ds = Dataset::open(&opts.data)?;
            let avatar = PackageAvatar::open(path, &ds, opts.threads)?;
            let candidates: Vec<String> = match &ds.manifest().split {
                Some(s) => s.train.clone(),
                None => ds.rig().cameras.iter().map(|c| c.name.clone()).collect(),
            };
            let enc = encoder_cameras(ds.rig(), &candidates)?;
            let (train, held, _) = split_cameras(&ds, &enc);
            let held = if held.is_empty() {
                Vec::new()
            } else {
                cameras_by_name(&ds, &held)?
            };
            let train = cameras_by_name(&ds, &train)?;
            top.insert("package".into(), path.display().to_string().into());
            top.insert("drive".into(), "package".into());
            score(&avatar, &ds, &held, &train, opts)?
        }
    };
    top.insert("dataset".into(), opts.data.display().to_string().into());
    top.insert("splits".into(), serde_json::Value::Object(splits));
    Ok(serde_json::Value::Object(top))
}

/// The ground truth of one image in camera units (`[0, 1]`, 3 floats per
/// pixel) and its foreground mask, with the mask's source (`coverage` or
/// `plate_difference`): what eval compares a render with.
pub fn truth(
    ds: &Dataset,
    cam: &Camera,
    index: u64,
    test: bool,
    gain: f32,
) -> Result<(Vec<f32>, Vec<bool>, &'static str)> {
    let img = if test {
        ds.test_image(&cam.name, index)?
    } else {
        ds.image(&cam.name, index)?
    };
    let gt = target_units(&img, gain);
    if test && let Some(cov) = ds.test_mask(&cam.name, index)? {
        return Ok((gt, coverage_mask(&cov), "coverage"));
    }
    let mask = match plate(ds, &cam.name, index, test)? {
        Some(p) => plate_difference_mask(&img, &p)?,
        None => bail!(
            "dataset {}: camera {}, {} frame {index}: no mask and no background plate to find the head by",
            ds.dir().display(),
            cam.name,
            if test { "test" } else { "training" }
        ),
    };
    Ok((gt, mask, "plate_difference"))
}

/// One image eval scores: a camera of a training or test frame.
struct View<'a> {
    camera: &'a Camera,
    cam_index: usize,
    index: u64,
    test: bool,
}

/// Renders `view` of the prepared frame under `light` and adds it to every
/// accumulator of `into`.
fn score_view<A: Scored>(
    avatar: &A,
    ds: &Dataset,
    prepared: &A::Frame,
    light: ViewLight,
    view: &View,
    into: &mut [&mut Accum],
) -> Result<()> {
    let cam = view.camera;
    let gain = ds.manifest().gain_of(&cam.name);
    let bg = plate(ds, &cam.name, view.index, view.test)?;
    let pred = avatar.render(prepared, light, cam, view.cam_index, gain, bg.as_deref())?;
    let (gt, mask, source) = truth(ds, cam, view.index, view.test, gain)?;
    let regions = if view.test {
        ds.test_regions(&cam.name, view.index)?
    } else {
        None
    };
    let pair = Pair {
        frame: view.index,
        camera: cam,
        pred: &pred.image,
        alpha: &pred.alpha,
        target: &gt,
        mask: &mask,
        mask_source: source,
        regions: regions.as_deref(),
    };
    for acc in into {
        acc.add(&pair)?;
    }
    Ok(())
}

/// Scores `avatar` on `ds`: the view splits on `held` and (the first four
/// of) `train` cameras, the relight splits on every camera.
fn score<A: Scored>(
    avatar: &A,
    ds: &Dataset,
    held: &[(usize, &Camera)],
    train: &[(usize, &Camera)],
    opts: &EvalOptions,
) -> Result<serde_json::Map<String, serde_json::Value>> {
    let train: Vec<(usize, &Camera)> = train.iter().take(4).copied().collect();
    let frames = spread(ds.frames().len(), opts.max_frames);
    let all: Vec<(usize, &Camera)> = ds.rig().cameras.iter().enumerate().collect();
    let n_work = frames.len() * (held.len() + train.len()) + ds.test_frames().len() * all.len();
    let bar = if opts.progress {
        let b = indicatif::ProgressBar::new(n_work as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:30} {pos}/{len} images [{elapsed_precise} < {eta_precise}]",
            )
            .expect("a valid template"),
        );
        b
    } else {
        indicatif::ProgressBar::hidden()
    };
    let weights_of = |index: u64| {
        ds.blendshapes().and_then(|b| {
            b.rows
                .iter()
                .find(|(i, _)| *i == index)
                .map(|(_, w)| w.as_slice())
        })
    };
    let mut novel = Accum::default();
    let mut trainv = Accum::default();
    for &fi in &frames {
        let f = &ds.frames()[fi];
        let prepared = avatar.frame(
            ds,
            &FrameRef {
                index: f.index,
                test: false,
                head_pose: f.head_pose.as_ref(),
                blendshapes: weights_of(f.index),
            },
        )?;
        for (acc, cams) in [(&mut novel, held), (&mut trainv, &train[..])] {
            for &(ci, cam) in cams {
                let view = View {
                    camera: cam,
                    cam_index: ci,
                    index: f.index,
                    test: false,
                };
                score_view(
                    avatar,
                    ds,
                    &prepared,
                    ViewLight::Grey(&f.light),
                    &view,
                    &mut [acc],
                )?;
                bar.inc(1);
            }
        }
    }
    let mut relight = Accum::default();
    let mut per_env: BTreeMap<String, Accum> = Default::default();
    for t in ds.test_frames() {
        let prepared = avatar.frame(
            ds,
            &FrameRef {
                index: t.index,
                test: true,
                head_pose: t.head_pose.as_ref(),
                blendshapes: t.blendshapes.as_deref(),
            },
        )?;
        let l = &t.light;
        for &(ci, cam) in &all {
            let view = View {
                camera: cam,
                cam_index: ci,
                index: t.index,
                test: true,
            };
            let env = per_env.entry(t.env.clone()).or_default();
            score_view(
                avatar,
                ds,
                &prepared,
                ViewLight::Rgb(&l.r, &l.g, &l.b),
                &view,
                &mut [&mut relight, env],
            )?;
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
            "nothing to evaluate: there are no held-out cameras and the dataset has no test frames"
        );
    }
    Ok(out)
}
