//! An exported package as eval scores it ([`PackageAvatar`]): decoded by
//! ONNX Runtime (`travatar_runtime`, as the plugin does), `z` from the
//! package's `expression.onnx` on the frame's blendshape weights, the head
//! pose from the dataset's records ([`Placement::of_package`]), composed
//! and marched by the same [`Stage`] as a run's model, with no camera
//! calibration (a package carries none) over the dataset's plates.

use std::path::Path;

use anyhow::{Context, Result, bail};
use glam::Vec3;
use travatar_core::dataset::Dataset;
use travatar_core::imageio::LinearImage;
use travatar_core::package::Package;
use travatar_core::primitives::PrimitiveLayout;
use travatar_core::raymarch::{self, MarchOptions};
use travatar_core::rig::Camera;
use travatar_runtime::{DecodeInput, Decoder, ExpressionModel, LightInput, check_package};

use super::avatar::{FrameRef, Scored, frame_weights};
use crate::infer::Placement;
use crate::infer::{Decoded, Look, Pose, Rendered, Stage, ViewLight, grey_to_rgb, view_direction};

/// A package ready to score.
pub struct PackageAvatar {
    decoder: Decoder,
    expression: ExpressionModel,
    names: Vec<String>,
    layout: PrimitiveLayout,
    placement: Placement,
    opts: MarchOptions,
    m: usize,
    display_gain: f32,
}

/// A prepared frame: the code and the pose.
pub struct PackageFrame {
    z: Vec<f32>,
    pose: Pose,
}

impl PackageFrame {
    /// The expression code `expression.onnx` gave for the frame.
    pub fn code(&self) -> &[f32] {
        &self.z
    }

    /// The head pose relative to the package's origin
    /// ([`PackageAvatar::origin`]): rotation, translation in model units.
    pub fn pose(&self) -> &Pose {
        &self.pose
    }
}

impl PackageAvatar {
    /// Reads and checks the package at `path` (the plugin's checks), opens
    /// its ONNX Runtime sessions with `threads` intra-op threads, and places
    /// it on `ds`.
    pub fn open(path: &Path, ds: &Dataset, threads: usize) -> Result<PackageAvatar> {
        let at = || format!("package {}", path.display());
        let package = Package::read(path).with_context(at)?;
        check_package(&package).with_context(at)?;
        let m = &package.manifest;
        let (Some(e), Some(bytes)) = (&m.expression, &package.expression) else {
            bail!(
                "package {} has no expression.onnx: eval drives a package from the dataset's blendshape weights",
                path.display()
            );
        };
        let n_l = ds.rig().lights.len();
        if m.config.n_lights != n_l {
            bail!(
                "package {} takes {} lights, dataset {}'s rig has {n_l}",
                path.display(),
                m.config.n_lights,
                ds.dir().display()
            );
        }
        let decoder = Decoder::new(&package.decoders, m, threads).with_context(at)?;
        let expression = ExpressionModel::new(bytes, m, threads)
            .context("the manifest declares no expression model")?
            .with_context(at)?;
        let template = package.template_mesh(path).with_context(at)?;
        let placement = Placement::of_package(ds, &template, f64::from(m.config.volradius_mm))
            .with_context(at)?;
        Ok(PackageAvatar {
            decoder,
            expression,
            names: e.blendshapes.clone(),
            layout: m.layout.clone(),
            placement,
            opts: MarchOptions {
                volradius: m.config.volradius_mm,
                dt: raymarch::DEFAULT_DT,
            },
            m: m.config.m,
            display_gain: m.light_scale.display_gain_or_one(),
        })
    }

    /// The model's origin in the capture, world mm.
    pub fn origin(&self) -> Vec3 {
        self.placement.origin_f32()
    }

    /// Millimetres per model unit (the package's `volradius_mm`).
    pub fn volradius_mm(&self) -> f32 {
        self.opts.volradius
    }

    /// The package's `light_scale.display_gain` (1 where it records none).
    pub fn display_gain(&self) -> f32 {
        self.display_gain
    }
}

impl Scored for PackageAvatar {
    type Frame = PackageFrame;

    fn frame(&self, ds: &Dataset, f: &FrameRef) -> Result<PackageFrame> {
        let w = frame_weights(ds, f, &self.names)?;
        Ok(PackageFrame {
            z: self.expression.run(&w)?,
            pose: self.placement.pose(f.head_pose),
        })
    }

    fn render(
        &self,
        frame: &PackageFrame,
        light: ViewLight,
        camera: &Camera,
        _cam_index: usize,
        gain: f32,
        plate: Option<&LinearImage>,
    ) -> Result<Rendered> {
        let plate = plate.with_context(|| {
            format!(
                "camera {}: the dataset has no background plates, and a package has no learned background to stand in",
                camera.name
            )
        })?;
        let light = match light {
            ViewLight::Grey(l) => LightInput::Grey(l.to_vec()),
            ViewLight::Rgb(r, g, b) => LightInput::Rgb([r.to_vec(), g.to_vec(), b.to_vec()]),
        };
        let out = self.decoder.run(&DecodeInput {
            z: frame.z.clone(),
            light,
            // A package's view direction is in the head's frame.
            view_dir: (frame.pose.rotation.transpose() * view_direction(camera, self.origin()))
                .to_array(),
        })?;
        let decoded = Decoded {
            vertices: out
                .vertices
                .chunks_exact(3)
                .map(|v| Vec3::new(v[0], v[1], v[2]))
                .collect(),
            voxels: out.voxels_rgba(),
            transforms: out.transforms,
            m: self.m,
        };
        let stage = Stage {
            layout: &self.layout,
            origin: self.origin(),
            opts: self.opts,
        };
        stage.render(
            &decoded,
            &frame.pose,
            camera,
            &Look {
                gain,
                colour_gain: [1.0; 3],
                colour_bias: [0.0; 3],
                background: &grey_to_rgb(plate),
            },
        )
    }
}
