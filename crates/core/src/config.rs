//! [`AvatarConfig`]: every size of an avatar model in one serde struct, with
//! the paper's values ([`AvatarConfig::paper`]), a CPU-sized model
//! ([`AvatarConfig::small`]) and a test-sized one ([`AvatarConfig::tiny`]).
//! All three go through the same code paths; only the numbers differ.
//!
//! The networks (in `travatar-train`) read their sizes from here:
//!
//! - primitives lie on a `k x k` grid of the template's UV square,
//!   `k = sqrt(n_prim)` ([`AvatarConfig::prim_grid`]), each with `m^3` voxels;
//! - the transform decoder upsamples from 4x4 to the `k x k` grid, the opacity
//!   and appearance decoders to MVP's `(k m) x (k m)` slab
//!   ([`AvatarConfig::slab_size`]), each by stride-2 transposed convolutions,
//!   so `k` and `m` must be powers of two (`k >= 4`, `m >= 2`);
//! - channel widths follow MVP's schedule ([`AvatarConfig::decoder_channels`]):
//!   `decoder_width` halved every second stage, never below
//!   `decoder_min_width` (256, 256, 128, 128, 64, 64, 32, 32 in the paper).
//!
//! Lengths are in millimetres (`volradius_mm`); the model works in
//! `x / volradius_mm`.

use crate::{Error, Result};
use serde::{Deserialize, Serialize};

/// The appearance decoder's architecture.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum AppearanceVariant {
    /// The paper's decoder: the light vector enters a strictly linear branch
    /// (no bias, no activation) modulated by the non-linear branch of `z` and
    /// the view direction, so the colours are linear in the light.
    #[default]
    Ours,
    /// The paper's `NL` ablation: the light vector is concatenated to `z` and
    /// the view direction at the input of one ordinary non-linear decoder.
    Nl,
}

/// Balancing weights of the training loss (paper section 4.4 and appendix
/// table A1). The L1 term has weight [`LossWeights::l1`] (1 in the paper).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LossWeights {
    /// Photometric MAE.
    pub l1: f64,
    /// Perceptual (VGG) loss, `lambda_VGG`.
    pub vgg: f64,
    /// Adversarial loss, `lambda_GAN`.
    pub gan: f64,
    /// Expression-aware Laplacian of the mesh, `lambda_Lap`.
    pub laplacian: f64,
    /// Primitive rotation / translation deltas, `lambda_pR`.
    pub prim_rt: f64,
    /// MVP's volume prior, `lambda_vol`.
    pub volume: f64,
    /// KL divergence of the expression code, `lambda_KLD`.
    pub kld: f64,
    /// Known head poses (not in the paper): where the dataset records a head
    /// pose per frame (the synthetic subject, Multiface's tracked pose), the
    /// encoder's `R_head, t_head` are pulled towards it relative to the first
    /// frame. 0 is the paper's tracking-free training. Measured reason: the
    /// synthetic head moves +-25 mm and turns up to 22 degrees, about two
    /// primitives, and without it the small fit's pose did not follow and
    /// the avatar went transparent within 1000 iterations.
    #[serde(default)]
    pub pose: f64,
    /// Light positivity (not in the paper): the appearance decoder's
    /// response to each single light is pushed to be non-negative
    /// (`travatar_train::loss::positivity`). 0 (every preset) is the
    /// paper's objective; `fit --weight positivity=1` turns it on. Why it
    /// exists: the first demo avatar's single-light responses went negative where
    /// the capture's patterns cancelled them (docs/fidelity.md); why it is
    /// not on by default: it doubles a small-preset step's time.
    #[serde(default)]
    pub positivity: f64,
}

impl LossWeights {
    /// The paper's weights: L1 1, VGG 0.1, GAN 0.005, Laplacian 0.01,
    /// primitive R/t 10, volume 0.01, KLD 0.001, and no known-pose term (the
    /// paper trains without tracking).
    pub fn paper() -> Self {
        LossWeights {
            l1: 1.0,
            vgg: 0.1,
            gan: 0.005,
            laplacian: 0.01,
            prim_rt: 10.0,
            volume: 0.01,
            kld: 0.001,
            pose: 0.0,
            positivity: 0.0,
        }
    }

    /// [`LossWeights::paper`] with the known-pose term at 100, which the
    /// small and tiny presets use (the measured reason is on
    /// [`LossWeights::pose`]); it only acts where the dataset records head
    /// poses.
    pub fn with_known_poses() -> Self {
        LossWeights {
            pose: 100.0,
            ..LossWeights::paper()
        }
    }
}

impl Default for LossWeights {
    fn default() -> Self {
        Self::paper()
    }
}

/// All sizes and hyper-parameters of an avatar model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AvatarConfig {
    /// Template mesh vertex count (7306 for Multiface's topology).
    pub n_mesh: usize,
    /// Number of primitives, a square `k^2` of a power of two `k >= 4`
    /// (128 x 128 = 16384 in the paper).
    pub n_prim: usize,
    /// Voxels per primitive side, a power of two >= 2 (8 in the paper).
    pub m: usize,
    /// Expression code size (256 in the paper).
    pub z_dim: usize,
    /// Light vector length: the rig's light count (356 for the default rig).
    pub n_lights: usize,
    /// Width in pixels of the training images (after any downsampling).
    pub image_width: usize,
    /// Height in pixels of the training images.
    pub image_height: usize,
    /// Side of the square grey views the motion encoder reads (a power of
    /// two >= 8).
    pub encoder_res: usize,
    /// Channels of the motion encoder's first convolution (doubled at every
    /// stride-2 stage up to `8 x encoder_width`).
    pub encoder_width: usize,
    /// Channels at the decoders' 4x4 start.
    pub decoder_width: usize,
    /// Smallest decoder width (the schedule halves every second stage).
    pub decoder_min_width: usize,
    /// Hidden width of the mesh decoder's 3-layer MLP.
    pub mesh_hidden: usize,
    /// MVP's untied biases: one bias per channel *and pixel* after each
    /// transposed convolution of the non-linear layers (`false`: one per
    /// channel).
    pub untied_bias: bool,
    /// Side of the learned per-camera background (low resolution; upsampled
    /// bilinearly to the image size), as `[height, width]`.
    pub background_res: [usize; 2],
    /// The appearance decoder's architecture.
    pub appearance: AppearanceVariant,
    /// Normalisation radius in millimetres (MVP: 256).
    pub volradius_mm: f32,
    /// Loss weights.
    pub loss: LossWeights,
    /// Adam learning rate (1e-4 in the paper).
    pub lr: f64,
    /// Rays sampled per image per step.
    pub rays_per_image: usize,
    /// Frames decoded per step, each rendered from one training camera
    /// (images per step) unless the run renders several views of each
    /// (the trainer's `run.json` `views_per_frame`).
    pub batch_size: usize,
    /// The capture's mean radiance per unit of mean light intensity, which
    /// scales the appearance decoder's output so that its networks work with
    /// values of order one (as MVP's `25 x + 100` in 0..255 units). 1 in the
    /// presets; a new fit measures it from its dataset.
    #[serde(default = "unit_radiance")]
    pub radiance_per_light: f32,
}

fn unit_radiance() -> f32 {
    1.0
}

impl AvatarConfig {
    /// The paper's model (TRAvatar, appendix table A1; network widths from MVP).
    ///
    /// Images are Multiface's 1334 x 2048 halved as MVP does; 384^2 rays per
    /// image and batch 6 are MVP's. The encoder resolution (256) and widths are
    /// our choice where the paper's figure gives no numbers in the text.
    pub fn paper() -> Self {
        AvatarConfig {
            n_mesh: 7306,
            n_prim: 128 * 128,
            m: 8,
            z_dim: 256,
            n_lights: 356,
            image_width: 667,
            image_height: 1024,
            encoder_res: 256,
            encoder_width: 32,
            decoder_width: 256,
            decoder_min_width: 32,
            mesh_hidden: 256,
            untied_bias: true,
            background_res: [64, 42],
            appearance: AppearanceVariant::Ours,
            volradius_mm: 256.0,
            loss: LossWeights::paper(),
            lr: 1e-4,
            rays_per_image: 384 * 384,
            batch_size: 6,
            radiance_per_light: 1.0,
        }
    }

    /// A model that fits in about 90 minutes on 2 CPU cores.
    ///
    /// 32 x 32 = 1024 primitives of 8^3 voxels (a 256 x 256 slab, 6 stride-2
    /// stages), `z_dim` 64, decoders 64 -> 16 channels, a 64^2 encoder, a
    /// 128-wide mesh MLP, 256 x 256 images and 4096 rays per image, batch 1.
    /// Why: the slab decoders' last stages dominate the cost (256^2 pixels x
    /// 16 -> 24 channels); the paper's 128^2 primitives (a 1024^2 slab, 16x the
    /// pixels, 16x the widths) would take minutes per step on a CPU. With these
    /// sizes (4.1 M parameters) one forward + backward + Adam step of the whole
    /// model at batch 1 took 0.44 s (min) to 0.73 s (median) on 2 busy cores
    /// (flex backend, release; `travatar-train`'s `model_timing` example), so a
    /// fit gets about 5000-8000 steps in 90 minutes before the marcher's cost. `n_mesh` is a
    /// default for a coarse template; the trainer sets it from the template it
    /// loads. Adam's lr is 1e-3, not the paper's 1e-4: at 1e-4 the colours of
    /// a small fit had barely moved after 1000 steps, and the demo avatar
    /// (1e-3, 5000 steps) meets the targets recorded in assets/demo/README.md.
    pub fn small() -> Self {
        AvatarConfig {
            n_mesh: 2000,
            n_prim: 32 * 32,
            m: 8,
            z_dim: 64,
            n_lights: 356,
            image_width: 256,
            image_height: 256,
            encoder_res: 64,
            encoder_width: 16,
            decoder_width: 64,
            decoder_min_width: 16,
            mesh_hidden: 128,
            untied_bias: true,
            background_res: [32, 32],
            appearance: AppearanceVariant::Ours,
            volradius_mm: 256.0,
            loss: LossWeights::with_known_poses(),
            lr: 1e-3,
            rays_per_image: 4096,
            batch_size: 1,
            radiance_per_light: 1.0,
        }
    }

    /// A model for tests (seconds on a CPU): 4 x 4 primitives of 4^3 voxels,
    /// `z_dim` 16, 8 -> 4 channels, a 16^2 encoder, 16 lights. Same code paths
    /// as [`AvatarConfig::paper`].
    pub fn tiny() -> Self {
        AvatarConfig {
            n_mesh: 50,
            n_prim: 4 * 4,
            m: 4,
            z_dim: 16,
            n_lights: 16,
            image_width: 32,
            image_height: 24,
            encoder_res: 16,
            encoder_width: 4,
            decoder_width: 8,
            decoder_min_width: 4,
            mesh_hidden: 16,
            untied_bias: true,
            background_res: [6, 8],
            appearance: AppearanceVariant::Ours,
            volradius_mm: 256.0,
            loss: LossWeights::with_known_poses(),
            lr: 1e-4,
            rays_per_image: 64,
            batch_size: 2,
            radiance_per_light: 1.0,
        }
    }

    /// A preset by name: `paper`, `small` or `tiny`.
    pub fn preset(name: &str) -> Result<Self> {
        match name {
            "paper" => Ok(Self::paper()),
            "small" => Ok(Self::small()),
            "tiny" => Ok(Self::tiny()),
            other => Err(Error::invalid(format!(
                "unknown avatar preset {other:?}: expected paper, small or tiny"
            ))),
        }
    }

    /// `k = sqrt(n_prim)`, the side of the primitive grid. Only meaningful for a
    /// valid config.
    pub fn prim_grid(&self) -> usize {
        isqrt(self.n_prim)
    }

    /// `k m`, the side of MVP's slab (the opacity and appearance decoders'
    /// output image).
    pub fn slab_size(&self) -> usize {
        self.prim_grid() * self.m
    }

    /// `m^3`, voxels per primitive.
    pub fn voxels_per_prim(&self) -> usize {
        self.m * self.m * self.m
    }

    /// The channel schedule of a decoder with `stages` stride-2 transposed
    /// convolutions: `stages` widths, entry `i` being the channels entering
    /// stage `i` (entry 0 is the 4x4 start). Width `i` is
    /// `max(decoder_min_width, decoder_width >> (i / 2))`.
    pub fn decoder_channels(&self, stages: usize) -> Vec<usize> {
        decoder_widths(self.decoder_width, self.decoder_min_width, stages)
    }

    /// Checks every field; the error names the field, its value and what is
    /// expected.
    pub fn validate(&self) -> Result<()> {
        let bad = |msg: String| Err(Error::invalid(format!("avatar config: {msg}")));
        let positive = [
            ("n_mesh", self.n_mesh),
            ("n_prim", self.n_prim),
            ("m", self.m),
            ("z_dim", self.z_dim),
            ("n_lights", self.n_lights),
            ("image_width", self.image_width),
            ("image_height", self.image_height),
            ("encoder_res", self.encoder_res),
            ("encoder_width", self.encoder_width),
            ("decoder_width", self.decoder_width),
            ("decoder_min_width", self.decoder_min_width),
            ("mesh_hidden", self.mesh_hidden),
            ("background_res[0]", self.background_res[0]),
            ("background_res[1]", self.background_res[1]),
            ("rays_per_image", self.rays_per_image),
            ("batch_size", self.batch_size),
        ];
        for (name, v) in positive {
            if v == 0 {
                return bad(format!("{name} is 0, it must be at least 1"));
            }
        }
        if !(self.radiance_per_light.is_finite() && self.radiance_per_light > 0.0) {
            return bad(format!(
                "radiance_per_light = {}, it must be a positive number",
                self.radiance_per_light
            ));
        }
        let k = isqrt(self.n_prim);
        if k * k != self.n_prim {
            return bad(format!(
                "n_prim = {} is not a square (the primitives lie on a k x k UV grid; \
                 nearest squares {} and {})",
                self.n_prim,
                k * k,
                (k + 1) * (k + 1)
            ));
        }
        if k < 4 || !k.is_power_of_two() {
            return bad(format!(
                "n_prim = {} = {k}^2: k must be a power of two >= 4 (the decoders \
                 upsample 4x4 by stride-2 transposed convolutions)",
                self.n_prim
            ));
        }
        if self.m < 2 || !self.m.is_power_of_two() {
            return bad(format!(
                "m = {} voxels per side: must be a power of two >= 2",
                self.m
            ));
        }
        if self.encoder_res < 8 || !self.encoder_res.is_power_of_two() {
            return bad(format!(
                "encoder_res = {}: must be a power of two >= 8 (stride-2 convolutions \
                 down to 4x4)",
                self.encoder_res
            ));
        }
        if self.decoder_min_width > self.decoder_width {
            return bad(format!(
                "decoder_min_width = {} exceeds decoder_width = {}",
                self.decoder_min_width, self.decoder_width
            ));
        }
        if !(self.volradius_mm.is_finite() && self.volradius_mm > 0.0) {
            return bad(format!(
                "volradius_mm = {}: must be a positive length in millimetres",
                self.volradius_mm
            ));
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return bad(format!("lr = {}: must be positive and finite", self.lr));
        }
        let w = &self.loss;
        for (name, v) in [
            ("l1", w.l1),
            ("vgg", w.vgg),
            ("gan", w.gan),
            ("laplacian", w.laplacian),
            ("prim_rt", w.prim_rt),
            ("volume", w.volume),
            ("kld", w.kld),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(format!("loss weight {name} = {v}: must be finite and >= 0"));
            }
        }
        Ok(())
    }
}

/// MVP's channel schedule: `stages` widths, entry `i` being
/// `max(min_width, width >> (i / 2))` (halved every second stage).
pub fn decoder_widths(width: usize, min_width: usize, stages: usize) -> Vec<usize> {
    (0..stages)
        .map(|i| {
            let w = width.checked_shr((i / 2) as u32).unwrap_or(0);
            w.max(min_width)
        })
        .collect()
}

/// Integer square root (floor).
fn isqrt(n: usize) -> usize {
    if n < 2 {
        return n;
    }
    let mut x = (n as f64).sqrt() as usize;
    while x * x > n {
        x -= 1;
    }
    while (x + 1) * (x + 1) <= n {
        x += 1;
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(c: &AvatarConfig) -> String {
        c.validate().unwrap_err().to_string()
    }

    #[test]
    fn presets_are_valid() {
        for c in [
            AvatarConfig::paper(),
            AvatarConfig::small(),
            AvatarConfig::tiny(),
        ] {
            c.validate().unwrap();
        }
        let p = AvatarConfig::paper();
        assert_eq!(p.prim_grid(), 128);
        assert_eq!(p.slab_size(), 1024);
        assert_eq!(p.decoder_channels(8), [256, 256, 128, 128, 64, 64, 32, 32]);
        assert_eq!(p.loss, LossWeights::paper());
        // The paper trains without tracking; the small presets pull the
        // encoder's pose to a dataset's known poses.
        assert_eq!(p.loss.pose, 0.0);
        assert_eq!(AvatarConfig::small().loss.pose, 100.0);
        assert_eq!(AvatarConfig::tiny().loss.pose, 100.0);
        assert_eq!(p.lr, 1e-4);
        assert_eq!(AvatarConfig::small().prim_grid(), 32);
        assert_eq!(AvatarConfig::small().lr, 1e-3);
        assert_eq!(AvatarConfig::tiny().slab_size(), 16);
        assert_eq!(
            AvatarConfig::preset("small").unwrap(),
            AvatarConfig::small()
        );
        assert!(
            AvatarConfig::preset("huge")
                .unwrap_err()
                .to_string()
                .contains("paper, small or tiny")
        );
    }

    #[test]
    fn rejects_bad_values_with_clear_messages() {
        let mut c = AvatarConfig::tiny();
        c.n_prim = 20;
        let e = err(&c);
        assert!(e.contains("n_prim = 20 is not a square"), "{e}");
        c.n_prim = 36;
        assert!(err(&c).contains("power of two >= 4"), "{}", err(&c));
        c.n_prim = 4;
        assert!(err(&c).contains("k must be a power of two"));
        let mut c = AvatarConfig::tiny();
        c.z_dim = 0;
        assert_eq!(err(&c), "avatar config: z_dim is 0, it must be at least 1");
        let mut c = AvatarConfig::tiny();
        c.m = 3;
        assert!(err(&c).contains("m = 3 voxels"));
        let mut c = AvatarConfig::tiny();
        c.n_lights = 0;
        assert!(err(&c).contains("n_lights is 0"));
        let mut c = AvatarConfig::tiny();
        c.encoder_res = 12;
        assert!(err(&c).contains("encoder_res = 12"));
        let mut c = AvatarConfig::tiny();
        c.decoder_min_width = 64;
        assert!(err(&c).contains("decoder_min_width = 64 exceeds"));
        let mut c = AvatarConfig::tiny();
        c.volradius_mm = -1.0;
        assert!(err(&c).contains("volradius_mm"));
        let mut c = AvatarConfig::tiny();
        c.lr = f64::NAN;
        assert!(err(&c).contains("lr = NaN"));
        let mut c = AvatarConfig::tiny();
        c.loss.kld = -0.1;
        assert!(err(&c).contains("loss weight kld = -0.1"));
    }

    #[test]
    fn json_round_trip_and_unknown_fields() {
        let c = AvatarConfig::small();
        let s = serde_json::to_string_pretty(&c).unwrap();
        assert!(s.contains("\"appearance\": \"ours\""));
        let back: AvatarConfig = serde_json::from_str(&s).unwrap();
        assert_eq!(back, c);
        let mut v: serde_json::Value = serde_json::from_str(&s).unwrap();
        v["appearance"] = "nl".into();
        let nl: AvatarConfig = serde_json::from_value(v.clone()).unwrap();
        assert_eq!(nl.appearance, AppearanceVariant::Nl);
        v["n_primz"] = 3.into();
        assert!(serde_json::from_value::<AvatarConfig>(v).is_err());
    }

    #[test]
    fn integer_square_roots() {
        for n in 0..5000usize {
            let r = isqrt(n);
            assert!(r * r <= n && (r + 1) * (r + 1) > n);
        }
    }
}
