//! The weighted training loss: every term of [`super`] with
//! [`LossWeights`] (`AvatarConfig::loss`; the paper's `L_1 + 0.1 L_VGG +
//! 0.005 L_GAN + 0.01 L_Lap + 10 L_pR + 0.01 L_vol + 0.001 L_KLD`).
//!
//! A term is computed only when its weight is non-zero **and** its inputs
//! are there (rays for L1; patches and a loaded VGG for L_VGG; patches and a
//! discriminator for L_GAN; a [`LaplacianLoss`] for L_Lap); otherwise its
//! value in [`LossTerms`] is `None`. Rendered values are clipped first
//! ([`LossSet::clip_max`], the paper's truncation).

use burn::prelude::*;
use travatar_core::config::LossWeights;

use super::gan::{GanKind, PatchDiscriminator, generator_loss};
use super::kld::kld_loss;
use super::laplacian::{LaplacianLoss, unpose};
use super::photometric::{clip_rendered, l1_loss};
use super::primitive::{RtForm, VolumeReduction, primitive_rt_loss, volume_loss};
use super::vgg::VggLoss;
use crate::model::AvatarOutputs;

/// Rendered and captured colours of sampled rays, for L1.
#[derive(Debug, Clone)]
pub struct RayPair {
    /// Rendered `[N, 3]` (after colour calibration and the background).
    pub pred: Tensor<2>,
    /// Captured `[N, 3]`.
    pub target: Tensor<2>,
    /// Per-ray mono flag `[N]` (see `photometric::mono_per_ray`).
    pub mono: Option<Tensor<1>>,
    /// Per-ray weight or mask `[N]`.
    pub weight: Option<Tensor<1>>,
}

/// Rendered and captured image patches `[B, 3, H, W]`, for VGG and GAN
/// (monochrome cameras already in grey: `photometric::grey_images`).
#[derive(Debug, Clone)]
pub struct PatchPair {
    /// Rendered patches.
    pub pred: Tensor<4>,
    /// Captured patches.
    pub target: Tensor<4>,
}

/// What one training step gives the losses.
#[derive(Debug, Clone)]
pub struct LossInputs<'a> {
    /// The model's outputs (mesh, pose, code, transforms).
    pub outputs: &'a AvatarOutputs,
    /// Sampled rays.
    pub rays: Option<RayPair>,
    /// Sampled patches.
    pub patches: Option<PatchPair>,
}

/// The constant parts of the losses, built once per run.
#[derive(Debug, Clone)]
pub struct LossSet {
    /// Clip rendered values to `[0, clip_max]` before the image losses
    /// (`None`: no clipping).
    pub clip_max: Option<f32>,
    /// L1 is measured on colours times this: the paper's (MVP's) weights are
    /// for errors in 0..255 image units, and the rays are in a camera's
    /// recorded units (`[0, 1]`), so a run sets it to 255.
    pub image_scale: f32,
    /// The perceptual loss (`None` when no weight file was given).
    pub vgg: Option<VggLoss>,
    /// The GAN objective.
    pub gan: GanKind,
    /// The Laplacian regulariser (`None`: skipped, e.g. no template yet).
    pub laplacian: Option<LaplacianLoss>,
    /// Per-primitive weights `[n_prim]` of L_pR (`None`: all 1).
    pub prim_weight: Option<Tensor<1>>,
    /// Form of L_pR.
    pub rt_form: RtForm,
    /// Reduction of L_vol over the primitives.
    pub volume: VolumeReduction,
}

impl Default for LossSet {
    /// Clipping at 1, an image scale of 1, LSGAN, the default forms, and
    /// no VGG, Laplacian or primitive weights.
    fn default() -> Self {
        LossSet {
            clip_max: Some(1.0),
            image_scale: 1.0,
            vgg: None,
            gan: GanKind::default(),
            laplacian: None,
            prim_weight: None,
            rt_form: RtForm::default(),
            volume: VolumeReduction::default(),
        }
    }
}

/// The loss of one step: each term's unweighted value for logging (`None`
/// when skipped) and the weighted total to call `backward` on.
#[derive(Debug, Clone)]
pub struct LossTerms {
    /// L1 (MAE).
    pub l1: Option<f32>,
    /// Perceptual.
    pub vgg: Option<f32>,
    /// Generator's adversarial loss.
    pub gan: Option<f32>,
    /// Expression-aware Laplacian.
    pub laplacian: Option<f32>,
    /// Primitive R/t.
    pub prim_rt: Option<f32>,
    /// Volume prior.
    pub volume: Option<f32>,
    /// KL divergence.
    pub kld: Option<f32>,
    /// `sum_t lambda_t L_t`, a scalar `[1]` (zero and untracked when every
    /// term was skipped).
    pub total: Tensor<1>,
    /// The total's value.
    pub total_value: f32,
}

impl LossTerms {
    /// `(name, value)` of the computed terms, for logs.
    pub fn named(&self) -> Vec<(&'static str, f32)> {
        [
            ("l1", self.l1),
            ("vgg", self.vgg),
            ("gan", self.gan),
            ("laplacian", self.laplacian),
            ("prim_rt", self.prim_rt),
            ("volume", self.volume),
            ("kld", self.kld),
        ]
        .into_iter()
        .filter_map(|(n, v)| v.map(|v| (n, v)))
        .collect()
    }
}

/// Index of each term in the order of [`LossTerms`].
#[derive(Clone, Copy)]
enum Term {
    L1,
    Vgg,
    Gan,
    Laplacian,
    PrimRt,
    Volume,
    Kld,
}

/// The weighted total loss of a step; see the module docs. `weights` is
/// `AvatarConfig::loss`; `disc` the current discriminator (for L_GAN).
pub fn total_loss(
    weights: &LossWeights,
    set: &LossSet,
    disc: Option<&PatchDiscriminator>,
    inputs: LossInputs<'_>,
) -> LossTerms {
    let out = inputs.outputs;
    let device = out.z.device();
    let clip = |t: Tensor<2>| match set.clip_max {
        Some(m) => clip_rendered(t, m),
        None => t,
    };
    let clip4 = |t: Tensor<4>| match set.clip_max {
        Some(m) => clip_rendered(t, m),
        None => t,
    };
    let mut terms: Vec<(Term, f64, Tensor<1>)> = Vec::new();
    if weights.l1 != 0.0
        && let Some(r) = inputs.rays
    {
        let s = set.image_scale;
        let l = l1_loss(
            clip(r.pred).mul_scalar(s),
            r.target.mul_scalar(s),
            r.mono,
            r.weight,
        );
        terms.push((Term::L1, weights.l1, l));
    }
    if let Some(p) = inputs.patches {
        let pred = clip4(p.pred);
        if weights.vgg != 0.0
            && let Some(vgg) = &set.vgg
        {
            let l = vgg.forward(pred.clone(), p.target.clone());
            terms.push((Term::Vgg, weights.vgg, l));
        }
        if weights.gan != 0.0
            && let Some(d) = disc
        {
            terms.push((Term::Gan, weights.gan, generator_loss(d, pred, set.gan)));
        }
    }
    if weights.laplacian != 0.0
        && let Some(lap) = &set.laplacian
    {
        let local = unpose(
            out.vertices.clone(),
            out.motion.rotation.clone(),
            out.motion.translation.clone(),
        );
        terms.push((Term::Laplacian, weights.laplacian, lap.forward(local)));
    }
    if weights.prim_rt != 0.0 {
        let l = primitive_rt_loss(out.transforms.clone(), set.prim_weight.clone(), set.rt_form);
        terms.push((Term::PrimRt, weights.prim_rt, l));
    }
    if weights.volume != 0.0 {
        let l = volume_loss(out.transforms.clone(), set.volume);
        terms.push((Term::Volume, weights.volume, l));
    }
    if weights.kld != 0.0 {
        let l = kld_loss(out.motion.mu.clone(), out.motion.logstd.clone());
        terms.push((Term::Kld, weights.kld, l));
    }

    let mut lt = LossTerms {
        l1: None,
        vgg: None,
        gan: None,
        laplacian: None,
        prim_rt: None,
        volume: None,
        kld: None,
        total: Tensor::zeros([1], &device),
        total_value: 0.0,
    };
    if terms.is_empty() {
        return lt;
    }
    // One read-back for every logged value (one device sync).
    let values = Tensor::cat(
        terms.iter().map(|(_, _, t)| t.clone().detach()).collect(),
        0,
    )
    .into_data()
    .convert::<f32>()
    .try_to_vec::<f32>()
    .unwrap_or_else(|_| vec![f32::NAN; terms.len()]);
    let mut total: Option<Tensor<1>> = None;
    for ((term, w, t), v) in terms.into_iter().zip(values) {
        lt.total_value += (w as f32) * v;
        let slot = match term {
            Term::L1 => &mut lt.l1,
            Term::Vgg => &mut lt.vgg,
            Term::Gan => &mut lt.gan,
            Term::Laplacian => &mut lt.laplacian,
            Term::PrimRt => &mut lt.prim_rt,
            Term::Volume => &mut lt.volume,
            Term::Kld => &mut lt.kld,
        };
        *slot = Some(v);
        let wt = t.mul_scalar(w);
        total = Some(match total {
            Some(s) => s + wt,
            None => wt,
        });
    }
    lt.total = total.expect("at least one term");
    lt
}
