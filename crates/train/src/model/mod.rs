//! The TRAvatar model (paper section 4; DESIGN.md "Model"), one module per
//! network, each with a burn `Config`, `init(&device)` and `forward`:
//!
//! | network | module | in -> out |
//! |---|---|---|
//! | motion encoder | [`encoder`] | 3 grey views -> `R_head, t_head, mu, log sigma` |
//! | mesh decoder | [`mesh`] | `z -> dv [B, n_mesh, 3]`; `v = R (v_tmpl + dv) + t` |
//! | transform decoder | [`transform`] | `z -> [B, 9, k, k]` |
//! | opacity decoder | [`opacity`] | `z -> [B, m^3, k, k]` |
//! | appearance decoder | [`appearance`] | `(z, l, d) -> [B, 3 m^3, k, k]`, linear in `l` |
//! | colour calibration | [`calibration`] | per camera gain and bias |
//! | background | [`background`] | per camera low-res image, upsampled |
//!
//! [`AvatarModel`] combines them. Sizes come from
//! [`travatar_core::config::AvatarConfig`] through
//! [`AvatarModelConfig::from_avatar`]. The voxel layouts (MVP's slab, the
//! `[B, C m^3, k, k]` grid and the marcher's `[n_prim][z][y][x][rgba]`) are in
//! [`layers`].

pub mod appearance;
pub mod background;
pub mod calibration;
pub mod encoder;
pub mod layers;
pub mod mesh;
pub mod opacity;
pub mod transform;

pub use appearance::{AppearanceDecoder, AppearanceDecoderConfig};
pub use background::{Background, BackgroundConfig};
pub use calibration::{ColorCalibration, ColorCalibrationConfig};
pub use encoder::{MotionCode, MotionEncoder, MotionEncoderConfig};
pub use mesh::{MeshDecoder, MeshDecoderConfig, apply_pose};
pub use opacity::{OpacityDecoder, OpacityDecoderConfig};
pub use transform::{BaseScale, TransformDecoder, TransformDecoderConfig};

use burn::prelude::*;
use travatar_core::config::AvatarConfig;

/// Configuration of the whole [`AvatarModel`].
#[derive(Config, Debug)]
pub struct AvatarModelConfig {
    /// Motion encoder.
    pub encoder: MotionEncoderConfig,
    /// Mesh decoder.
    pub mesh: MeshDecoderConfig,
    /// Transform decoder.
    pub transform: TransformDecoderConfig,
    /// Opacity decoder.
    pub opacity: OpacityDecoderConfig,
    /// Appearance decoder.
    pub appearance: AppearanceDecoderConfig,
    /// Colour calibration.
    pub calibration: ColorCalibrationConfig,
    /// Learned background.
    pub background: BackgroundConfig,
}

impl AvatarModelConfig {
    /// The networks of `avatar` (validated first) for a rig of `n_cameras`
    /// cameras, camera 0 being the colour reference.
    pub fn from_avatar(avatar: &AvatarConfig, n_cameras: usize) -> travatar_core::Result<Self> {
        avatar.validate()?;
        if n_cameras == 0 {
            return Err(travatar_core::Error::invalid(
                "avatar model: the rig has no cameras",
            ));
        }
        let k = avatar.prim_grid();
        let (w, wmin, untied) = (
            avatar.decoder_width,
            avatar.decoder_min_width,
            avatar.untied_bias,
        );
        Ok(AvatarModelConfig {
            encoder: MotionEncoderConfig::new(
                avatar.z_dim,
                avatar.encoder_res,
                avatar.encoder_width,
                2 * avatar.z_dim,
            ),
            mesh: MeshDecoderConfig::new(avatar.z_dim, avatar.mesh_hidden, avatar.n_mesh),
            transform: TransformDecoderConfig::new(avatar.z_dim, k, w, wmin)
                .with_untied_bias(untied),
            opacity: OpacityDecoderConfig::new(avatar.z_dim, k, avatar.m, w, wmin)
                .with_untied_bias(untied),
            appearance: AppearanceDecoderConfig::new(
                avatar.z_dim,
                avatar.n_lights,
                k,
                avatar.m,
                w,
                wmin,
            )
            .with_untied_bias(untied)
            .with_variant(avatar.appearance)
            .with_radiance(avatar.radiance_per_light),
            calibration: ColorCalibrationConfig::new(n_cameras),
            background: BackgroundConfig::new(n_cameras, avatar.background_res),
        })
    }

    /// Initialises the model with a zero template (set it with
    /// [`AvatarModel::with_template`]).
    pub fn init(&self, device: &Device) -> AvatarModel {
        AvatarModel {
            encoder: self.encoder.init(device),
            mesh: self.mesh.init(device),
            transform: self.transform.init(device),
            opacity: self.opacity.init(device),
            appearance: self.appearance.init(device),
            calibration: self.calibration.init(device),
            background: self.background.init(device),
            template: Tensor::zeros([self.mesh.n_mesh, 3], device),
        }
    }
}

/// The whole model.
#[derive(Module, Debug)]
pub struct AvatarModel {
    /// Motion encoder.
    pub encoder: MotionEncoder,
    /// Mesh decoder.
    pub mesh: MeshDecoder,
    /// Transform decoder.
    pub transform: TransformDecoder,
    /// Opacity decoder.
    pub opacity: OpacityDecoder,
    /// Appearance decoder.
    pub appearance: AppearanceDecoder,
    /// Per-camera colour calibration (applied by the trainer to rendered pixels).
    pub calibration: ColorCalibration,
    /// Learned per-camera background.
    pub background: Background,
    /// Template vertices `[n_mesh, 3]`, normalised model units (a constant,
    /// not trained).
    pub template: Tensor<2>,
}

/// The light of a forward pass.
#[derive(Debug, Clone)]
pub enum LightInput {
    /// One light vector per item, `[B, n_lights]` (grey light, all channels).
    Grey(Tensor<2>),
    /// An environment map's `l_R, l_G, l_B` per item, `[B, 3, n_lights]`
    /// ([`AppearanceDecoder::forward_rgb_light`]).
    Rgb(Tensor<3>),
}

/// The frame [`AvatarInputs::view_dir`] is given in.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ViewFrame {
    /// Model axes (world axes): the direction reaches the appearance
    /// decoder as given (runs written before view frames existed).
    #[default]
    World,
    /// The direction is given in model axes and turned into the head's frame
    /// by the encoder's rotation (`d_head = R^T d`) before the appearance
    /// decoder, as a package's `view_dir` is (docs/package.md).
    Head,
}

impl ViewFrame {
    /// What the appearance decoder sees of `view_dir [B, 3]` (model axes)
    /// for the encoder's head rotations `rotation [B, 3, 3]`.
    pub fn decoder_view(self, view_dir: Tensor<2>, rotation: Tensor<3>) -> Tensor<2> {
        match self {
            ViewFrame::World => view_dir,
            ViewFrame::Head => {
                // Row vectors: (R^T d)^T = d^T R.
                let [b, _] = view_dir.dims();
                view_dir.reshape([b, 1, 3]).matmul(rotation).reshape([b, 3])
            }
        }
    }
}

/// Inputs of [`AvatarModel::forward`].
#[derive(Debug, Clone)]
pub struct AvatarInputs {
    /// Grey front, left and right views `[B, 3, res, res]`.
    pub views: Tensor<4>,
    /// The light.
    pub light: LightInput,
    /// Unit view direction `[B, 3]` in model axes (from the model origin
    /// towards the camera).
    pub view_dir: Tensor<2>,
    /// What the appearance decoder sees of `view_dir`.
    pub view_frame: ViewFrame,
    /// Standard normal noise `[B, z_dim]` for the reparameterisation
    /// (training); `None` uses `z = mu` (inference).
    pub eps: Option<Tensor<2>>,
}

/// What [`AvatarModel::forward`] decodes.
#[derive(Debug, Clone)]
pub struct AvatarOutputs {
    /// Posed mesh vertices `[B, n_mesh, 3]`, normalised model units.
    pub vertices: Tensor<3>,
    /// The encoder's pose and Gaussian.
    pub motion: MotionCode,
    /// The expression code used `[B, z_dim]`.
    pub z: Tensor<2>,
    /// Raw transform deltas `[B, 9, n_prim]` (dpos, drot, dscale; primitive
    /// fastest), as `travatar_core::primitives::compose_channels` reads them.
    pub transforms: Tensor<3>,
    /// Voxel densities `[B, m^3, n_prim]`, channel `(z m + y) m + x`.
    pub opacity: Tensor<3>,
    /// Voxel RGB `[B, 3 m^3, n_prim]`, channel `c m^3 + (z m + y) m + x`.
    pub rgb: Tensor<3>,
}

impl AvatarOutputs {
    /// The voxels as the marcher reads them: `[B, n_prim m^3, 4]`, i.e.
    /// `[n_prim][z][y][x][rgba]` per item.
    pub fn voxels(&self) -> Tensor<3> {
        layers::voxels_rgba(self.opacity.clone(), self.rgb.clone())
    }
}

impl AvatarModel {
    /// Replaces the template `[n_mesh, 3]` (normalised model units).
    ///
    /// # Panics
    /// If its shape is not the configured `[n_mesh, 3]`.
    pub fn with_template(mut self, template: Tensor<2>) -> Self {
        assert_eq!(
            template.dims(),
            [self.mesh.n_mesh, 3],
            "template shape does not match n_mesh"
        );
        self.template = template;
        self
    }

    /// Encodes the views, samples (or takes the mean of) `z` and decodes.
    pub fn forward(&self, inputs: AvatarInputs) -> AvatarOutputs {
        self.forward_views(inputs, 1)
    }

    /// [`AvatarModel::forward`] for frames each seen by `views_per_frame`
    /// cameras: `inputs.views` and `inputs.eps` hold one row per frame
    /// (`F`), `inputs.light` and `inputs.view_dir` one per image (`B = F
    /// views_per_frame`, a frame's images consecutive). The encoder, mesh,
    /// transform and opacity decoders run once per frame; only the
    /// appearance decoder, the one that sees the view, runs per image. The
    /// outputs hold one row per image (a frame's shared rows repeated), so
    /// the marcher and the losses read them as [`AvatarModel::forward`]'s;
    /// the repeats' gradients sum into the frame's decode.
    ///
    /// # Panics
    /// If `views_per_frame` is 0 or the row counts do not match.
    pub fn forward_views(&self, inputs: AvatarInputs, views_per_frame: usize) -> AvatarOutputs {
        let v = views_per_frame;
        let [f, ..] = inputs.views.dims();
        let [b, _] = inputs.view_dir.dims();
        assert!(
            v > 0 && b == f * v,
            "{b} images are not {f} frames x {v} views"
        );
        let motion = self.encoder.forward(inputs.views);
        let z = encoder::reparameterize(motion.mu.clone(), motion.logstd.clone(), inputs.eps);
        let dv = self.mesh.forward(z.clone());
        let vertices = apply_pose(
            self.template.clone(),
            dv,
            motion.rotation.clone(),
            motion.translation.clone(),
        );
        let transforms = flat(self.transform.forward(z.clone()));
        let opacity = flat(self.opacity.forward(z.clone()));
        // Every shared row once per view of its frame.
        let (motion, z, vertices, transforms, opacity) = (
            MotionCode {
                rotation: repeat_rows(motion.rotation, v),
                translation: repeat_rows(motion.translation, v),
                mu: repeat_rows(motion.mu, v),
                logstd: repeat_rows(motion.logstd, v),
            },
            repeat_rows(z, v),
            repeat_rows(vertices, v),
            repeat_rows(transforms, v),
            repeat_rows(opacity, v),
        );
        let view_dir = inputs
            .view_frame
            .decoder_view(inputs.view_dir, motion.rotation.clone());
        let rgb = self.decode_rgb(z.clone(), inputs.light, view_dir);
        AvatarOutputs {
            vertices,
            motion,
            z,
            transforms,
            opacity,
            rgb,
        }
    }

    /// The primitive decoders alone (no encoder, no mesh): `(transforms
    /// [B, 9, n_prim], opacity [B, m^3, n_prim], rgb [B, 3 m^3, n_prim])`.
    pub fn decode(
        &self,
        z: Tensor<2>,
        light: LightInput,
        view_dir: Tensor<2>,
    ) -> (Tensor<3>, Tensor<3>, Tensor<3>) {
        let transforms = flat(self.transform.forward(z.clone()));
        let opacity = flat(self.opacity.forward(z.clone()));
        let rgb = self.decode_rgb(z, light, view_dir);
        (transforms, opacity, rgb)
    }

    /// The appearance decoder alone: `rgb [B, 3 m^3, n_prim]`.
    fn decode_rgb(&self, z: Tensor<2>, light: LightInput, view_dir: Tensor<2>) -> Tensor<3> {
        flat(match light {
            LightInput::Grey(l) => self.appearance.forward(z, l, view_dir),
            LightInput::Rgb(l) => self.appearance.forward_rgb_light(z, l, view_dir),
        })
    }
}

/// A decoder's `[B, C, k, k]` grid as `[B, C, k k]`.
fn flat(t: Tensor<4>) -> Tensor<3> {
    let [b, c, k, _] = t.dims();
    t.reshape([b, c, k * k])
}

/// Each row (dimension 0) of `t` `times` times in a row: `[F, ..] -> [F
/// times, ..]` (`t` itself when `times` is 1).
fn repeat_rows<const D: usize>(t: Tensor<D>, times: usize) -> Tensor<D> {
    if times == 1 {
        return t;
    }
    let f = t.dims()[0];
    let rows: Vec<i64> = (0..f as i64)
        .flat_map(|r| std::iter::repeat_n(r, times))
        .collect();
    let device = t.device();
    t.select(
        0,
        Tensor::<1, Int>::from_data(TensorData::new(rows, [f * times]), &device),
    )
}
