//! Rendering a trained model with the reference marcher, and `travatar-train
//! eval`: MAE, PSNR and SSIM on held-out cameras (novel views), on training
//! cameras, and under the environment lighting of the dataset's test frames
//! (relighting).
//!
//! A view is decoded by the model (`z = mu`, no noise), its primitives are
//! composed on the host with `travatar_core::primitives` exactly as the
//! trainer's tensor composition does (mesh unposed by the encoder's pose,
//! MVP's composition in the head frame, pose folded back in), the voxels'
//! RGB is clamped at 0, and `travatar_core::raymarch::render` marches every
//! pixel. The image is formed as in training: `gain_c rgb + A bias_c +
//! (1 - A) bg` over the plate (or the learned background), grey for
//! monochrome cameras, in the camera's normalised units `clamp(g x, 0, 1)`;
//! the ground truth is brought to the same units, and the metrics compare
//! the two (`travatar_core::metrics::compare`).

use anyhow::{Context, Result, bail};
use burn::prelude::*;
use glam::{Mat3, Vec3};
use serde::Serialize;
use travatar_core::dataset::{Backgrounds, Dataset};
use travatar_core::imageio::LinearImage;
use travatar_core::metrics::{ImageView, LUMA_WEIGHTS, compare};
use travatar_core::primitives::{DposFrame, PrimitiveLayout, compose_channels};
use travatar_core::raymarch::{self, HeadPose, MarchOptions, Volume};
use travatar_core::rig::Camera;

use crate::model::{AvatarInputs, AvatarModel, LightInput};

/// Everything needed to render views of a run's model.
pub struct Renderer<'a> {
    /// The model (any device; run without autodiff for speed).
    pub model: &'a AvatarModel,
    /// The template's primitive layout.
    pub layout: &'a PrimitiveLayout,
    /// Model-space origin in world mm.
    pub origin: Vec3,
    /// Marcher options (volradius of the config).
    pub opts: MarchOptions,
    /// Encoder input side.
    pub encoder_res: usize,
}

/// The light of a view.
pub enum ViewLight<'a> {
    /// One grey light vector (training frames).
    Mono(&'a [f32]),
    /// Per-channel light vectors (environment maps).
    Rgb(&'a [f32], &'a [f32], &'a [f32]),
}

/// Unit direction from the model origin towards the camera, model axes.
pub fn view_direction(camera: &Camera, origin: Vec3) -> Vec3 {
    (camera.centre().as_vec3() - origin).normalize_or(Vec3::Z)
}

fn tensor_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .expect("f32 tensor data")
}

impl Renderer<'_> {
    /// Renders `camera` (rig index `cam_index`): `views` are the three
    /// encoder views (`3 res^2`), `background` the plate if any. Returns the
    /// recorded image (3 floats per pixel, camera units, in `[0, 1]`).
    pub fn render(
        &self,
        views: &[f32],
        light: ViewLight,
        camera: &Camera,
        cam_index: usize,
        gain: f32,
        background: Option<&LinearImage>,
    ) -> Result<Vec<f32>> {
        let device = self.model.template.device();
        let res = self.encoder_res;
        let views =
            Tensor::<4>::from_data(TensorData::new(views.to_vec(), [1, 3, res, res]), &device);
        let n_l = self.model.appearance.n_lights;
        let light = match light {
            ViewLight::Mono(l) => LightInput::Mono(Tensor::from_data(
                TensorData::new(l.to_vec(), [1, n_l]),
                &device,
            )),
            ViewLight::Rgb(r, g, b) => {
                let mut v = r.to_vec();
                v.extend_from_slice(g);
                v.extend_from_slice(b);
                LightInput::Rgb(Tensor::from_data(TensorData::new(v, [1, 3, n_l]), &device))
            }
        };
        let d = view_direction(camera, self.origin);
        let out = self.model.forward(AvatarInputs {
            views,
            light,
            view_dir: Tensor::from_data(TensorData::new(d.to_array().to_vec(), [1, 3]), &device),
            eps: None,
        });
        let m = self.model.opacity.m;
        let rot = tensor_vec(out.motion.rotation.clone());
        let tr = tensor_vec(out.motion.translation.clone());
        // rot is [1, 3, 3] row major: R[i][j] at 3 i + j.
        let r = Mat3::from_cols(
            Vec3::new(rot[0], rot[3], rot[6]),
            Vec3::new(rot[1], rot[4], rot[7]),
            Vec3::new(rot[2], rot[5], rot[8]),
        );
        let t = Vec3::new(tr[0], tr[1], tr[2]);
        let verts = tensor_vec(out.vertices.clone());
        let local: Vec<Vec3> = verts
            .chunks_exact(3)
            .map(|v| r.transpose() * (Vec3::new(v[0], v[1], v[2]) - t))
            .collect();
        let frames = self.layout.mesh_frames(&local)?;
        let deltas = tensor_vec(out.transforms.clone());
        let mut prims = compose_channels(&frames, &deltas, DposFrame::Model)?;
        for p in &mut prims {
            p.position = r * p.position + t;
            p.rotation = r * p.rotation;
        }
        let voxels: Vec<f32> = tensor_vec(out.voxels())
            .into_iter()
            .map(|v| v.max(0.0))
            .collect();
        let volume = Volume {
            primitives: &prims,
            voxels: &voxels,
            m,
        };
        let pose = HeadPose {
            rotation: Mat3::IDENTITY,
            translation: self.origin,
        };
        let img = raymarch::render(
            camera,
            &pose,
            &volume,
            &raymarch::Background::Black,
            &self.opts,
        )?;
        let (w, h) = (camera.width as usize, camera.height as usize);
        let bg: Vec<f32> = match background {
            Some(b) => grey_to_rgb(b),
            None => {
                let cams = Tensor::<1, Int>::from_data(
                    TensorData::new(vec![cam_index as i64], [1]),
                    &device,
                );
                let b = self
                    .model
                    .background
                    .forward(cams, [h, w])
                    .reshape([3, w * h]);
                tensor_vec(b.swap_dims(0, 1))
            }
        };
        let (cg, cb) = self.model.calibration.effective();
        let cg = tensor_vec(cg);
        let cb = tensor_vec(cb);
        let (g3, b3) = (
            &cg[3 * cam_index..3 * cam_index + 3],
            &cb[3 * cam_index..3 * cam_index + 3],
        );
        let mut out = vec![0f32; 3 * w * h];
        for p in 0..w * h {
            let a = img.alpha[p];
            let mut px = [0f32; 3];
            for c in 0..3 {
                px[c] = g3[c] * img.rgb[3 * p + c] + a * b3[c] + (1.0 - a) * bg[3 * p + c];
            }
            if camera.mono {
                let y = LUMA_WEIGHTS[0] * px[0] + LUMA_WEIGHTS[1] * px[1] + LUMA_WEIGHTS[2] * px[2];
                px = [y; 3];
            }
            for c in 0..3 {
                out[3 * p + c] = (px[c] * gain).clamp(0.0, 1.0);
            }
        }
        Ok(out)
    }
}

/// A linear image as 3 floats per pixel (grey replicated).
pub fn grey_to_rgb(img: &LinearImage) -> Vec<f32> {
    if img.channels == 1 {
        img.data.iter().flat_map(|v| [*v; 3]).collect()
    } else {
        img.data.clone()
    }
}

/// The ground truth in the camera's units (`clamp(g x, 0, 1)`, 3 per pixel).
pub fn target_units(img: &LinearImage, gain: f32) -> Vec<f32> {
    grey_to_rgb(img)
        .into_iter()
        .map(|v| (v * gain).clamp(0.0, 1.0))
        .collect()
}

/// Metrics of one split.
#[derive(Clone, Debug, Default, Serialize)]
pub struct SplitMetrics {
    /// Mean absolute error, 0..255 scale (mean over images).
    pub mae: f64,
    /// PSNR in dB (mean over images; identical images count as 100 dB).
    pub psnr: f64,
    /// SSIM (mean over images).
    pub ssim: f64,
    /// Distinct frames counted.
    pub frames: usize,
    /// Images (frame x camera) counted.
    pub images: usize,
    /// Cameras used.
    pub cameras: Vec<String>,
}

/// Accumulates per-image metrics.
#[derive(Default)]
pub struct Accum {
    sum: [f64; 3],
    images: usize,
    frames: std::collections::BTreeSet<u64>,
    cameras: std::collections::BTreeSet<String>,
}

impl Accum {
    /// Adds one image pair.
    pub fn add(&mut self, frame: u64, camera: &Camera, pred: &[f32], target: &[f32]) -> Result<()> {
        let (w, h) = (camera.width as usize, camera.height as usize);
        let a = ImageView::new(pred, w, h, 3)?;
        let b = ImageView::new(target, w, h, 3)?;
        let m = compare(&a, &b, None)?;
        self.sum[0] += m.mae;
        self.sum[1] += if m.psnr.is_finite() {
            m.psnr.min(100.0)
        } else {
            100.0
        };
        self.sum[2] += m.ssim;
        self.images += 1;
        self.frames.insert(frame);
        self.cameras.insert(camera.name.clone());
        Ok(())
    }

    /// The means.
    pub fn finish(&self) -> Option<SplitMetrics> {
        (self.images > 0).then(|| {
            let n = self.images as f64;
            SplitMetrics {
                mae: self.sum[0] / n,
                psnr: self.sum[1] / n,
                ssim: self.sum[2] / n,
                frames: self.frames.len(),
                images: self.images,
                cameras: self.cameras.iter().cloned().collect(),
            }
        })
    }
}

/// `n` frame positions spread evenly over `total` (all when `n >= total`).
pub fn spread(total: usize, n: usize) -> Vec<usize> {
    if n >= total {
        return (0..total).collect();
    }
    let mut v: Vec<usize> = (0..n).map(|i| i * total / n).collect();
    v.dedup();
    v
}

/// The background plate of a training or test frame, if the dataset has plates.
pub fn plate(
    ds: &Dataset,
    camera: &str,
    frame: u64,
    test: bool,
) -> Result<Option<std::sync::Arc<LinearImage>>> {
    if ds.manifest().backgrounds == Backgrounds::None {
        return Ok(None);
    }
    let p = if test {
        ds.test_background(camera, frame)
    } else {
        ds.background(camera, frame)
    };
    Ok(Some(p.with_context(|| {
        format!("background of camera {camera}, frame {frame}")
    })?))
}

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
    pub run: std::path::PathBuf,
    /// Dataset folder.
    pub data: std::path::PathBuf,
    /// At most this many training frames for the view splits (spread evenly).
    pub max_frames: usize,
    /// Show a progress bar.
    pub progress: bool,
}

/// Runs `travatar-train eval`: a JSON object with one entry per split
/// (`novel_view`, `train_view`, `relight`, `relight:<env>`), each with
/// mae, psnr, ssim, frames, images and cameras.
pub fn evaluate(opts: &EvalOptions) -> Result<serde_json::Value> {
    use crate::run::files;
    let crate::train::FittedRun {
        info,
        ds,
        model,
        iteration,
    } = crate::train::open_fitted(&opts.run, Some(&opts.data))?;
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
        let views = crate::train::data::encoder_views(&ds, enc, f.index, res, false)?;
        for (acc, cams) in [(&mut novel, &held), (&mut trainv, &train)] {
            for &(ci, cam) in cams {
                let gain = ds.manifest().gain_of(&cam.name);
                let bg = plate(&ds, &cam.name, f.index, false)?;
                let pred = r.render(
                    &views,
                    ViewLight::Mono(&f.light),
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
    let mut per_env: std::collections::BTreeMap<String, Accum> = Default::default();
    for t in ds.test_frames() {
        let views = crate::train::data::encoder_views(&ds, enc, t.index, res, true)?;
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
