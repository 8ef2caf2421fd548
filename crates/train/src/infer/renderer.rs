//! Rendering a trained model with the reference marcher.
//!
//! A view is decoded by the model (`z = mu`, no noise, or a given `z`), the
//! mesh unposed by the encoder's pose, the voxels' RGB clamped at 0, and
//! [`super::view::Stage`] composes, marches and forms it exactly as the
//! trainer's tensor composition does.

use anyhow::Result;
use burn::prelude::*;
use glam::{Mat3, Vec3};
use travatar_core::imageio::LinearImage;
use travatar_core::primitives::PrimitiveLayout;
use travatar_core::raymarch::MarchOptions;
use travatar_core::rig::Camera;

use super::images::grey_to_rgb;
use super::view::{Decoded, Look, Pose, Rendered, Stage};
use crate::model::{AvatarInputs, AvatarModel, LightInput, ViewFrame};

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
    /// The frame of the view direction the run's appearance decoder takes.
    pub view_frame: ViewFrame,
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

fn voxels_of(voxels: Tensor<3>) -> Vec<f32> {
    tensor_vec(voxels).into_iter().map(|v| v.max(0.0)).collect()
}

impl Renderer<'_> {
    fn stage(&self) -> Stage<'_> {
        Stage {
            layout: self.layout,
            origin: self.origin,
            opts: self.opts,
        }
    }

    fn light(&self, light: ViewLight) -> LightInput {
        let device = self.model.template.device();
        let n_l = self.model.appearance.n_lights;
        match light {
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
        }
    }

    fn view_dir(&self, camera: &Camera, rotation: Mat3) -> Tensor<2> {
        let d = rotation.transpose() * view_direction(camera, self.origin);
        Tensor::from_data(
            TensorData::new(d.to_array().to_vec(), [1, 3]),
            &self.model.template.device(),
        )
    }

    /// Decodes the view of `camera` from the three encoder views (`3
    /// res^2`): the primitives before the head pose, and the encoder's pose.
    pub fn decode_views(
        &self,
        views: &[f32],
        light: ViewLight,
        camera: &Camera,
    ) -> Result<(Decoded, Pose)> {
        let device = self.model.template.device();
        let res = self.encoder_res;
        let views =
            Tensor::<4>::from_data(TensorData::new(views.to_vec(), [1, 3, res, res]), &device);
        let out = self.model.forward(AvatarInputs {
            view_frame: self.view_frame,
            views,
            light: self.light(light),
            view_dir: self.view_dir(camera, Mat3::IDENTITY),
            eps: None,
        });
        let rot = tensor_vec(out.motion.rotation.clone());
        let tr = tensor_vec(out.motion.translation.clone());
        // rot is [1, 3, 3] row major: R[i][j] at 3 i + j.
        let r = Mat3::from_cols(
            Vec3::new(rot[0], rot[3], rot[6]),
            Vec3::new(rot[1], rot[4], rot[7]),
            Vec3::new(rot[2], rot[5], rot[8]),
        );
        let t = Vec3::new(tr[0], tr[1], tr[2]);
        let vertices = tensor_vec(out.vertices.clone())
            .chunks_exact(3)
            .map(|v| r.transpose() * (Vec3::new(v[0], v[1], v[2]) - t))
            .collect();
        let decoded = Decoded {
            vertices,
            transforms: tensor_vec(out.transforms.clone()),
            voxels: voxels_of(out.voxels()),
            m: self.model.opacity.m,
        };
        Ok((
            decoded,
            Pose {
                rotation: r,
                translation: t,
            },
        ))
    }

    /// Decodes the view of `camera` from an expression code `z` (no
    /// encoder) for a head at `pose`: the primitives before the head pose.
    /// The view direction is given in the head's frame (`R^T d`), as a
    /// package's `view_dir` is.
    pub fn decode_code(
        &self,
        z: &[f32],
        light: ViewLight,
        camera: &Camera,
        pose: &Pose,
    ) -> Result<Decoded> {
        let device = self.model.template.device();
        let z = Tensor::<2>::from_data(TensorData::new(z.to_vec(), [1, z.len()]), &device);
        let dv = self.model.mesh.forward(z.clone());
        let [_, n, _] = dv.dims();
        let vertices = tensor_vec(self.model.template.clone().reshape([1, n, 3]) + dv)
            .chunks_exact(3)
            .map(|v| Vec3::new(v[0], v[1], v[2]))
            .collect();
        let (transforms, opacity, rgb) =
            self.model
                .decode(z, self.light(light), self.view_dir(camera, pose.rotation));
        Ok(Decoded {
            vertices,
            transforms: tensor_vec(transforms),
            voxels: voxels_of(crate::model::layers::voxels_rgba(opacity, rgb)),
            m: self.model.opacity.m,
        })
    }

    /// The background of `camera` (rig index `cam_index`): the plate, else
    /// the learned background; 3 floats per pixel.
    pub fn background(
        &self,
        camera: &Camera,
        cam_index: usize,
        plate: Option<&LinearImage>,
    ) -> Vec<f32> {
        match plate {
            Some(b) => grey_to_rgb(b),
            None => {
                let (w, h) = (camera.width as usize, camera.height as usize);
                let cams = Tensor::<1, Int>::from_data(
                    TensorData::new(vec![cam_index as i64], [1]),
                    &self.model.template.device(),
                );
                let b = self
                    .model
                    .background
                    .forward(cams, [h, w])
                    .reshape([3, w * h]);
                tensor_vec(b.swap_dims(0, 1))
            }
        }
    }

    /// The learned colour gain and bias of camera `cam_index`.
    pub fn calibration(&self, cam_index: usize) -> ([f32; 3], [f32; 3]) {
        let (cg, cb) = self.model.calibration.effective();
        let (cg, cb) = (tensor_vec(cg), tensor_vec(cb));
        let at = |v: &[f32]| [v[3 * cam_index], v[3 * cam_index + 1], v[3 * cam_index + 2]];
        (at(&cg), at(&cb))
    }

    /// Composes, marches and forms `decoded` under `pose` for `camera`:
    /// with the camera's learned calibration when `calibrated`.
    #[expect(clippy::too_many_arguments, reason = "one view's full description")]
    pub fn render_decoded(
        &self,
        decoded: &Decoded,
        pose: &Pose,
        camera: &Camera,
        cam_index: usize,
        gain: f32,
        plate: Option<&LinearImage>,
        calibrated: bool,
    ) -> Result<Rendered> {
        let background = self.background(camera, cam_index, plate);
        let (colour_gain, colour_bias) = if calibrated {
            self.calibration(cam_index)
        } else {
            ([1.0; 3], [0.0; 3])
        };
        self.stage().render(
            decoded,
            pose,
            camera,
            &Look {
                gain,
                colour_gain,
                colour_bias,
                background: &background,
            },
        )
    }

    /// Renders `camera` (rig index `cam_index`) as training records it:
    /// `views` are the three encoder views (`3 res^2`), `background` the
    /// plate if any, the encoder's pose and the camera's calibration.
    pub fn render(
        &self,
        views: &[f32],
        light: ViewLight,
        camera: &Camera,
        cam_index: usize,
        gain: f32,
        background: Option<&LinearImage>,
    ) -> Result<Rendered> {
        let (decoded, pose) = self.decode_views(views, light, camera)?;
        self.render_decoded(&decoded, &pose, camera, cam_index, gain, background, true)
    }
}
