//! One training step's loss: the bridge from a [`Batch`] to
//! [`crate::render::render_batch`] and [`crate::loss::total_loss`], and the
//! discriminator of the GAN term with its own Adam.
//!
//! Per batch image the rays are the stratified sample of
//! [`crate::render::sample_rays`] (seeded per iteration) followed, when
//! patches are on, by a `patch x patch` block of pixels at the sampler's
//! position; both are marched in one call. L1 compares the stratified rays,
//! VGG and GAN the patches (monochrome cameras in grey: image formation
//! already makes them grey). Ray origins are moved by `-origin` so the
//! marcher's model space is centred on the subject (see [`super::init`]).

use std::sync::Arc;

use anyhow::Result;
use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use glam::Vec3;
use rand::{Rng, SeedableRng};
use travatar_core::dataset::Dataset;
use travatar_core::mesh::Mesh;
use travatar_core::primitives::PrimitiveLayout;

use super::host_batch::{HostBatch, HostSource};
use super::sampler::Batch;
use super::teacher::Teacher;
use super::{FitOptions, Variant};
use crate::checkpoint::Checkpoint;
use crate::infer::{Placement, view_direction};
use crate::loss::{
    GanKind, LaplacianConfig, LaplacianLoss, LossInputs, LossSet, PatchDiscriminator,
    PatchDiscriminatorConfig, PatchPair, RayPair, VggLoss, VggLossConfig, discriminator_loss,
    light_positivity, lighting_consistency, mask_weights, primitive_face_weight, total_loss,
};
use crate::model::AvatarOutputs;
use crate::model::{AvatarInputs, AvatarModel, LightInput, ViewFrame};
use crate::render::{LayoutTensors, RenderOptions, render_batch};
use crate::run::{RaySampling, RunInfo};

/// The logged values of one step, in [`Objective::names`] order.
#[derive(Clone, Debug)]
pub struct StepLog {
    /// Values (the weighted total first).
    pub values: Vec<f64>,
}

impl StepLog {
    /// `name value` pairs for the progress bar.
    pub fn summary(&self, names: &[&str]) -> String {
        names
            .iter()
            .zip(&self.values)
            .map(|(n, v)| format!("{n} {v:.4}"))
            .collect::<Vec<_>>()
            .join(" ")
    }
}

/// Weight of the `nl-lcl` variant's lighting-consistency term (in L1's
/// units; the paper gives none).
pub const LCL_WEIGHT: f64 = 1.0;

/// Single lights a new run draws per step for the light-positivity term
/// ([`crate::loss::positivity`]; recorded as `RunInfo::positivity_lights`).
/// One, not two: the term's expectation is the same, and a step costs 29 %
/// less (docs/fidelity.md, "Positivity with one light a step").
pub const POSITIVITY_LIGHTS: usize = 1;

/// The default patch side for images of `w x h`: the largest power of two
/// at most half the smaller side, capped at 64; 0 (no patches) below 16.
pub fn default_patch(w: usize, h: usize) -> usize {
    let half = w.min(h) / 2;
    if half < 16 {
        return 0;
    }
    let mut p = 16;
    while p * 2 <= half && p < 64 {
        p *= 2;
    }
    p
}

/// [`default_patch`] for the smallest camera of `ds` (each side the
/// smallest over the rig).
pub fn default_patch_of(ds: &Dataset) -> usize {
    let (w, h) = ds
        .rig()
        .cameras
        .iter()
        .map(|c| (c.width as usize, c.height as usize))
        .fold((usize::MAX, usize::MAX), |a, b| {
            (a.0.min(b.0), a.1.min(b.1))
        });
    default_patch(w, h)
}

/// The loss of a run; see the module docs.
pub struct Objective {
    ds_frames: Vec<(u64, Vec<f32>)>,
    /// Per frame (as `ds_frames`), the known head pose in model space
    /// relative to the first frame (`R` row major, `t` model units), when
    /// the dataset has one for every frame and the pose weight is on.
    poses: Option<Vec<[f32; 12]>>,
    /// The `nl-lcl` variant's lighting-consistency term is on.
    lcl: bool,
    /// How rays are drawn (run.json).
    sampling: RaySampling,
    /// The frame of the view direction (run.json).
    view_frame: ViewFrame,
    /// Consecutive batch items that are views of one decoded frame (run.json).
    views_per_frame: usize,
    /// Single lights drawn per step for the positivity term (run.json).
    positivity_lights: usize,
    /// Raw radiance to the recorded 0..255 units (255 x the training
    /// cameras' mean gain), for the lighting-consistency term.
    radiance_scale: f32,
    /// The `nl-ts` variant's first stage: targets and lights come from it.
    teacher: Option<Teacher>,
    res: usize,
    n_lights: usize,
    z_dim: usize,
    rays: usize,
    patch: usize,
    origin: Vec3,
    layout: LayoutTensors,
    render: RenderOptions,
    set: LossSet,
    weights: travatar_core::config::LossWeights,
    disc: Option<(PatchDiscriminator, ModuleOptimizer)>,
    lr: f64,
    names: Vec<&'static str>,
    /// The host side of the steps (shared with the prefetch thread).
    host: Arc<HostSource>,
    /// Patches of the last step (real, fake) for the discriminator.
    last_patches: Option<(Tensor<4>, Tensor<4>)>,
    /// The dataset (frames, images); kept by path to reopen cheaply.
    ds: Arc<Dataset>,
    device: Device,
}

impl Objective {
    /// Builds the loss of the run `info` on `ds` with the placed `template`.
    pub fn new(
        info: &RunInfo,
        ds: &Dataset,
        template: &Mesh,
        opts: &FitOptions,
        device: &Device,
    ) -> Result<Objective> {
        let c = &info.config;
        let layout = PrimitiveLayout::new(template, c.prim_grid())?;
        let vgg = match &opts.vgg {
            Some(p) if c.loss.vgg > 0.0 => VggLoss::from_config(
                &VggLossConfig::new().with_weights(Some(p.display().to_string())),
                device,
            )?,
            _ => None,
        };
        let origin = glam::DVec3::from(info.template.origin).as_vec3();
        let laplacian = if c.loss.laplacian > 0.0 {
            // The loss measures model units x volradius, so its neutral must
            // be the model's template in mm: the placed mesh less the origin.
            let mut local = template.clone();
            local.positions.iter_mut().for_each(|p| *p -= origin);
            Some(LaplacianLoss::from_mesh(
                &local,
                &LaplacianConfig::new(),
                device,
            )?)
        } else {
            None
        };
        let prim_weight = match &template.face_weight {
            Some(fw) => {
                let w = mask_weights(&primitive_face_weight(&layout, fw)?, 1.0, 0.1);
                let n = w.len();
                Some(Tensor::from_data(TensorData::new(w, [n]), device))
            }
            None => None,
        };
        // The rendered rays and their targets are already in each camera's
        // recorded units (`form_image` and `normalise_target` multiply by
        // the camera's gain and clamp to [0, 1], the paper's truncation), so
        // L1 in the paper's 0..255 units is 255 x their difference. The
        // lighting-consistency term compares raw radiance: 255 x the mean
        // gain brings it to the same units.
        let radiance_scale = 255.0 * ds.manifest().mean_gain(&info.train_cameras);
        let set = LossSet {
            vgg,
            laplacian,
            prim_weight,
            clip_max: Some(1.0),
            image_scale: 255.0,
            ..LossSet::default()
        };
        let patch = opts.patch;
        let disc = (patch > 0 && c.loss.gan > 0.0).then(|| {
            let layers = if patch >= 32 {
                3
            } else if patch >= 16 {
                2
            } else {
                1
            };
            let width = if c.decoder_width >= 256 { 64 } else { 16 };
            // Drawn on the CPU, from the random stream the model's
            // initialisation left (`state::initial_model`), on every device.
            (
                super::model_init::materialised_on(
                    PatchDiscriminatorConfig::new()
                        .with_width(width)
                        .with_n_layers(layers)
                        .init(&Device::flex().autodiff()),
                    device,
                ),
                AdamConfig::new().init(),
            )
        });
        let mut names = vec!["total", "l1"];
        if set.vgg.is_some() && patch > 0 {
            names.push("vgg");
        }
        if disc.is_some() {
            names.push("gan");
        }
        if set.laplacian.is_some() {
            names.push("laplacian");
        }
        for (n, w) in [
            ("prim_rt", c.loss.prim_rt),
            ("volume", c.loss.volume),
            ("kld", c.loss.kld),
        ] {
            if w > 0.0 {
                names.push(n);
            }
        }
        let poses = if c.loss.pose > 0.0 {
            known_poses(ds, origin, c.volradius_mm)
        } else {
            None
        };
        if poses.is_some() {
            names.push("pose");
        }
        let lcl = info.variant == Variant::NlLcl.name();
        if lcl {
            names.push("lcl");
        }
        if c.loss.positivity > 0.0 {
            names.push("positivity");
        }
        if disc.is_some() {
            names.push("discriminator");
        }
        let ds = Arc::new(Dataset::open(ds.dir())?);
        Ok(Objective {
            ds_frames: ds
                .frames()
                .iter()
                .map(|f| (f.index, f.light.clone()))
                .collect(),
            poses,
            lcl,
            sampling: info.sampling,
            view_frame: info.view_frame,
            views_per_frame: info.views_per_frame,
            positivity_lights: info.positivity_lights,
            radiance_scale,
            teacher: None,
            res: c.encoder_res,
            n_lights: c.n_lights,
            z_dim: c.z_dim,
            rays: c.rays_per_image,
            patch,
            origin,
            layout: LayoutTensors::new(&layout, device),
            render: RenderOptions::from_avatar(c),
            set,
            weights: c.loss,
            disc,
            lr: c.lr,
            names,
            host: Arc::new(
                HostSource::new(
                    ds.clone(),
                    info.encoder_input(),
                    c.rays_per_image,
                    patch,
                    origin,
                    info.sampling,
                )
                .with_views_per_frame(info.views_per_frame),
            ),
            last_patches: None,
            ds,
            device: device.clone(),
        })
    }

    /// The objective of an `nl-ts` second stage: every step's light is an
    /// environment from the teacher's bank and its targets the teacher's
    /// render (see [`super::teacher`]).
    pub fn with_teacher(mut self, teacher: Option<Teacher>) -> Objective {
        self.teacher = teacher;
        self
    }

    /// The host side of the steps, for a [`super::host_batch::Prefetch`].
    pub fn host(&self) -> Arc<HostSource> {
        self.host.clone()
    }

    /// Column names of the loss log (the weighted total, then each term's
    /// unweighted value).
    pub fn names(&self) -> Vec<&'static str> {
        self.names.clone()
    }

    /// The weighted loss of `batch` (to call `backward` on) and the logged values.
    /// `host` is the batch's host inputs ([`HostSource::prepare`], made ahead
    /// by [`super::host_batch::Prefetch`]).
    pub fn loss(
        &mut self,
        model: &AvatarModel,
        batch: &Batch,
        host: HostBatch,
    ) -> Result<(Tensor<1>, StepLog)> {
        let b = batch.items.len();
        // Decoded frames: each seen by `views_per_frame` consecutive items.
        let vf = self.views_per_frame;
        let frames = b / vf;
        let (res, nl, zd) = (self.res, self.n_lights, self.z_dim);
        let device = self.device.clone();
        let mut light = Vec::with_capacity(b * nl);
        let mut dirs = Vec::with_capacity(b * 3);
        let mut eps = Vec::with_capacity(frames * zd);
        // nl-ts: one environment of the teacher's bank per image, at the
        // frame's total light, drawn from the step's seed (exact resume).
        let mut env_rng = rand_chacha::ChaCha8Rng::seed_from_u64(batch.ray_seed ^ 0x7e5);
        for it in &batch.items {
            let (_, l) = &self.ds_frames[it.frame];
            match &self.teacher {
                Some(t) => {
                    let k = env_rng.random_range(0..t.bank().len());
                    light.extend(t.bank().scaled(k, l.iter().sum()));
                }
                None => light.extend_from_slice(l),
            }
            let cam = &self.ds.rig().cameras[it.camera];
            dirs.extend(view_direction(cam, self.origin).to_array());
        }
        for it in batch.items.iter().step_by(vf) {
            eps.extend_from_slice(&it.eps);
        }
        let light = Tensor::<2>::from_data(TensorData::new(light, [b, nl]), &device);
        let dirs = Tensor::<2>::from_data(TensorData::new(dirs, [b, 3]), &device);
        let HostBatch { views, rays } = host;
        let views = Tensor::<4>::from_data(TensorData::new(views, [frames, 3, res, res]), &device);
        let step_inputs = (light.clone(), dirs.clone());
        let out = crate::profile::timed("decoders forward", &device, || {
            model.forward_views(
                AvatarInputs {
                    view_frame: self.view_frame,
                    views: views.clone(),
                    light: LightInput::Grey(light),
                    view_dir: dirs,
                    eps: Some(Tensor::from_data(
                        TensorData::new(eps, [frames, zd]),
                        &device,
                    )),
                },
                vf,
            )
        });
        check_finite(&out)?;
        let mut rays = rays;
        if let Some(t) = &self.teacher {
            rays.target = t.targets(
                views,
                vf,
                step_inputs.0.clone(),
                step_inputs.1.clone(),
                &rays,
                &self.render,
            );
        }
        let rendered = render_batch(model, &out, &self.layout, &rays, &self.render);
        let r = self.rays;
        // L1's rays: the sampled ones, and the patch's when the run counts
        // them, each with its importance weight (1 for patch rays).
        let r_l1 = if self.sampling.patches_in_l1 {
            rays.rays_per_image
        } else {
            r
        };
        let pred = rendered
            .color
            .clone()
            .narrow(1, 0, r_l1)
            .reshape([b * r_l1, 3]);
        let target = rendered
            .target
            .clone()
            .narrow(1, 0, r_l1)
            .reshape([b * r_l1, 3]);
        let weights: Vec<f32> = (0..b)
            .flat_map(|i| {
                let row = rays.rays_per_image;
                rays.weight[i * row..i * row + r_l1].iter().copied()
            })
            .collect();
        let ray_weight = (self.sampling.focus_fraction > 0.0)
            .then(|| Tensor::<1>::from_data(TensorData::new(weights, [b * r_l1]), &device));
        let patches = (self.patch > 0).then(|| {
            let p = self.patch;
            let img = |t: Tensor<3>| {
                t.narrow(1, r, p * p)
                    .reshape([b, p, p, 3])
                    .permute([0, 3, 1, 2])
            };
            PatchPair {
                pred: img(rendered.color.clone()),
                target: img(rendered.target.clone()),
            }
        });
        self.last_patches = patches
            .as_ref()
            .map(|pp| (pp.target.clone(), pp.pred.clone().detach()));
        let terms = total_loss(
            &self.weights,
            &self.set,
            self.disc.as_ref().map(|d| &d.0),
            LossInputs {
                outputs: &out,
                rays: Some(RayPair {
                    pred,
                    target,
                    mono: None,
                    weight: ray_weight,
                }),
                patches,
            },
        );
        let mut named = terms.named();
        let mut total = terms.total;
        let mut total_value = terms.total_value as f64;
        if let Some(poses) = &self.poses {
            let target: Vec<f32> = batch.items.iter().flat_map(|it| poses[it.frame]).collect();
            let target = Tensor::<2>::from_data(TensorData::new(target, [b, 12]), &device);
            let r = out.motion.rotation.clone().reshape([b, 9]);
            let t = out.motion.translation.clone().reshape([b, 3]);
            let pred = Tensor::cat(vec![r, t], 1);
            let l = (pred - target).powi_scalar(2).sum_dim(1).mean();
            let v = l.clone().into_scalar::<f32>();
            total = total + l.mul_scalar(self.weights.pose);
            total_value += self.weights.pose * v as f64;
            named.push(("pose", v));
        }
        if self.lcl {
            let (lights, views) = step_inputs.clone();
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(batch.ray_seed ^ 0x1c1);
            let mask: Vec<f32> = (0..b * nl)
                .map(|_| if rng.random::<bool>() { 1.0 } else { 0.0 })
                .collect();
            let mask = Tensor::<2>::from_data(TensorData::new(mask, [b, nl]), &device);
            let l = lighting_consistency(
                &model.appearance,
                out.z.clone(),
                lights,
                views,
                mask,
                self.radiance_scale,
            );
            let v = l.clone().into_scalar::<f32>();
            total = total + l.mul_scalar(LCL_WEIGHT);
            total_value += LCL_WEIGHT * v as f64;
            named.push(("lcl", v));
        }
        if self.weights.positivity > 0.0 {
            // The views as the decoder saw them this step (detached, like z).
            let views = self
                .view_frame
                .decoder_view(step_inputs.1.clone(), out.motion.rotation.clone().detach());
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(batch.ray_seed ^ 0x905);
            let lights: Vec<usize> = (0..self.positivity_lights)
                .map(|_| rng.random_range(0..nl))
                .collect();
            let l = light_positivity(
                &model.appearance,
                out.z.clone(),
                views,
                &lights,
                self.radiance_scale,
            );
            let v = l.clone().into_scalar::<f32>();
            total = total + l.mul_scalar(self.weights.positivity);
            total_value += self.weights.positivity * v as f64;
            named.push(("positivity", v));
        }
        if !total_value.is_finite() {
            let term = named
                .iter()
                .find(|(_, v)| !v.is_finite())
                .map_or("the total".to_string(), |(n, _)| format!("loss term `{n}`"));
            return Err(NonFiniteStep {
                what: format!("the loss ({term})"),
            }
            .into());
        }
        let mut values = vec![total_value];
        for n in &self.names[1..] {
            if *n == "discriminator" {
                values.push(f64::NAN);
                continue;
            }
            values.push(
                named
                    .iter()
                    .find(|(m, _)| m == n)
                    .map_or(f64::NAN, |(_, v)| *v as f64),
            );
        }
        Ok((total, StepLog { values }))
    }

    /// Steps the discriminator on the last step's patches; returns its loss.
    pub fn after_step(&mut self, _model: &AvatarModel, _batch: &Batch) -> Result<Option<f64>> {
        let (Some((disc, optim)), Some((real, fake))) =
            (self.disc.take(), self.last_patches.take())
        else {
            return Ok(None);
        };
        let l = discriminator_loss(&disc, real, fake, GanKind::default());
        let v = crate::loss::scalar(l.clone()) as f64;
        let grads = GradientsParams::from_grads(l.backward(), &disc);
        let mut optim = optim;
        let disc = optim.step(self.lr, disc, grads);
        self.disc = Some((disc, optim));
        Ok(Some(v))
    }

    /// The discriminator and its optimizer as checkpoint blobs.
    pub fn state_blobs(&self) -> Result<Vec<(String, Vec<u8>)>> {
        let Some((disc, optim)) = &self.disc else {
            return Ok(Vec::new());
        };
        let d = disc
            .clone()
            .into_record()
            .into_bytes()
            .map_err(|e| anyhow::anyhow!("serialising the discriminator: {e}"))?;
        let o = optim
            .into_bytes()
            .map_err(|e| anyhow::anyhow!("serialising the discriminator's optimizer: {e}"))?;
        Ok(vec![
            ("discriminator".into(), d.to_vec()),
            ("discriminator_optimizer".into(), o.to_vec()),
        ])
    }

    /// Restores the discriminator from a checkpoint.
    pub fn load_state(&mut self, ckpt: &Checkpoint, _device: &Device) -> Result<()> {
        let Some((disc, optim)) = self.disc.take() else {
            return Ok(());
        };
        let (Some(d), Some(o)) = (
            ckpt.blob("discriminator"),
            ckpt.blob("discriminator_optimizer"),
        ) else {
            anyhow::bail!("the checkpoint has no discriminator state, but the run trains one");
        };
        let rec =
            burn::store::ModuleRecord::from_bytes(burn::tensor::Bytes::from_bytes_vec(d.to_vec()))
                .map_err(|e| anyhow::anyhow!("discriminator record: {e}"))?;
        let disc = disc
            .try_load_record(rec)
            .map_err(|e| anyhow::anyhow!("discriminator record: {e}"))?;
        let rec = burn::optim::OptimizerRecord::from_bytes(burn::tensor::Bytes::from_bytes_vec(
            o.to_vec(),
        ))
        .map_err(|e| anyhow::anyhow!("discriminator optimizer record: {e}"))?;
        self.disc = Some((disc, optim.load_record(rec)));
        Ok(())
    }
}

/// The head pose of every frame in model space relative to the first
/// frame's (on which the template was placed): with `x = R_f x_head + t_f`
/// (mm) and the template at `R_0, t_0`, the model's `v = R v_t + t` has
/// `R = R_f R_0^T` and `t = (R (origin - t_0) + t_f - origin) / volradius`.
/// `None` unless every frame records a pose. The rule is [`Placement::pose`].
fn known_poses(ds: &Dataset, origin: Vec3, volradius: f32) -> Option<Vec<[f32; 12]>> {
    let placement = Placement::new(ds, origin.as_dvec3(), f64::from(volradius));
    placement.first?;
    ds.frames()
        .iter()
        .map(|f| {
            let pose = placement.pose(Some(f.head_pose.as_ref()?));
            let rows = pose.rotation.transpose().to_cols_array();
            let mut v = [0f32; 12];
            for (k, x) in rows
                .iter()
                .chain(pose.translation.to_array().iter())
                .enumerate()
            {
                v[k] = *x;
            }
            Some(v)
        })
        .collect()
}

/// A step whose decoded tensors or loss are not finite (NaN or infinite):
/// [`super::fit`] stops there, with the last checkpoint intact, or skips
/// the step with `--skip-non-finite`.
#[derive(Debug)]
pub struct NonFiniteStep {
    /// The tensor or loss term.
    pub what: String,
}

impl std::fmt::Display for NonFiniteStep {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} is not finite (NaN or infinite)", self.what)
    }
}

impl std::error::Error for NonFiniteStep {}

/// The sum of `t`, `[1]`: NaN or infinite exactly when `t` holds a NaN or
/// an infinity, or values whose sum overflows f32 (far past any fit that
/// has not diverged).
fn sum_of<const D: usize>(t: &Tensor<D>) -> Tensor<1> {
    t.clone().sum()
}

/// The sums, read back to the host in one copy.
fn read_sums(sums: Vec<Tensor<1>>) -> Result<Vec<f32>> {
    Tensor::cat(sums, 0)
        .into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .map_err(|e| anyhow::anyhow!("reading the finiteness sums back: {e:?}"))
}

/// Refuses decoded geometry, transforms or voxels that are not finite,
/// before they reach the marcher (one host read per step).
fn check_finite(out: &AvatarOutputs) -> Result<()> {
    let names = [
        "the decoded mesh",
        "the decoded primitive transforms",
        "the decoded opacity",
        "the decoded colour",
    ];
    let sums = read_sums(vec![
        sum_of(&out.vertices),
        sum_of(&out.transforms),
        sum_of(&out.opacity),
        sum_of(&out.rgb),
    ])?;
    match names.iter().zip(&sums).find(|(_, s)| !s.is_finite()) {
        Some((what, _)) => Err(NonFiniteStep {
            what: (*what).into(),
        }
        .into()),
        None => Ok(()),
    }
}

/// The sums of every float parameter of a module.
struct ParameterSums(Vec<Tensor<1>>);

impl burn::module::ModuleVisitor for ParameterSums {
    fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
        self.0.push(sum_of(&param.val()));
    }
}

/// Refuses a model any of whose parameters is not finite (an optimizer step
/// that diverged), before it is used or saved (one host read per step).
pub fn check_parameters(model: &crate::model::AvatarModel) -> Result<()> {
    let mut v = ParameterSums(Vec::new());
    model.visit(&mut v);
    if v.0.is_empty() || read_sums(v.0)?.iter().all(|s| s.is_finite()) {
        return Ok(());
    }
    Err(NonFiniteStep {
        what: "the model's parameters after the optimizer step".into(),
    }
    .into())
}
