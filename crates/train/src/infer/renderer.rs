//! Rendering a trained model with the reference marcher.
//!
//! A view is decoded by the model (`z = mu`, no noise), its primitives are
//! composed on the host with `travatar_core::primitives` exactly as the
//! trainer's tensor composition does (mesh unposed by the encoder's pose,
//! MVP's composition in the head frame, pose folded back in), the voxels'
//! RGB is clamped at 0, and `travatar_core::raymarch::render` marches every
//! pixel. The image is formed as in training: `gain_c rgb + A bias_c +
//! (1 - A) bg` over the plate (or the learned background), grey for
//! monochrome cameras, in the camera's normalised units `clamp(g x, 0, 1)`.

use anyhow::Result;
use burn::prelude::*;
use glam::{Mat3, Vec3};
use travatar_core::imageio::LinearImage;
use travatar_core::metrics::LUMA_WEIGHTS;
use travatar_core::primitives::{DposFrame, PrimitiveLayout, compose_channels};
use travatar_core::raymarch::{self, HeadPose, MarchOptions, Volume};
use travatar_core::rig::Camera;

use super::images::grey_to_rgb;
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
    Grey(&'a [f32]),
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
            ViewLight::Grey(l) => LightInput::Grey(Tensor::from_data(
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
