//! One view of decoded primitives, whoever decoded them (a run's model or a
//! package's `decoders.onnx` through ONNX Runtime): composed on the host
//! with `travatar_core::primitives` (mesh frames from the unposed vertices,
//! MVP's composition in the head frame, the head pose folded in), marched
//! by `travatar_core::raymarch::render`, and formed as in training:
//! `gain_c rgb + A bias_c + (1 - A) bg` over the plate (or a learned
//! background), grey for monochrome cameras, in the camera's normalised
//! units `clamp(g x, 0, 1)`.

use anyhow::Result;
use glam::{Mat3, Vec3};
use travatar_core::metrics::LUMA_WEIGHTS;
use travatar_core::primitives::{PrimitiveLayout, compose_posed};
use travatar_core::raymarch::{self, HeadPose, MarchOptions, Volume};
use travatar_core::rig::Camera;

/// Decoded primitives of one view, before the head pose.
#[derive(Clone, Debug)]
pub struct Decoded {
    /// Mesh vertices, normalised model units, before the head pose.
    pub vertices: Vec<Vec3>,
    /// `9 * n_prim` raw primitive deltas, channel-major
    /// (`compose_channels`' layout).
    pub transforms: Vec<f32>,
    /// `n_prim * m^3 * 4` voxels `[n_prim][z][y][x][rgba]`.
    pub voxels: Vec<f32>,
    /// Voxels per side.
    pub m: usize,
}

/// A rigid head pose in normalised model units: `x_posed = R x + t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Rotation.
    pub rotation: Mat3,
    /// Translation, normalised model units.
    pub translation: Vec3,
}

impl Pose {
    /// No motion.
    pub const IDENTITY: Pose = Pose {
        rotation: Mat3::IDENTITY,
        translation: Vec3::ZERO,
    };
}

/// How the marched avatar becomes a recorded image.
pub struct Look<'a> {
    /// The camera's gain (`clamp(g x, 0, 1)`).
    pub gain: f32,
    /// Per-channel colour gain of the camera (`[1; 3]` without calibration).
    pub colour_gain: [f32; 3],
    /// Per-channel colour bias of the camera (`[0; 3]` without calibration).
    pub colour_bias: [f32; 3],
    /// The background behind the avatar, 3 floats per pixel, linear.
    pub background: &'a [f32],
}

/// A rendered view.
#[derive(Clone, Debug)]
pub struct Rendered {
    /// The recorded image: 3 floats per pixel, camera units, in `[0, 1]`.
    pub image: Vec<f32>,
    /// The avatar's accumulated opacity per pixel.
    pub alpha: Vec<f32>,
}

/// Where the model sits in the capture and how it is marched.
pub struct Stage<'a> {
    /// The template's primitive layout.
    pub layout: &'a PrimitiveLayout,
    /// Model-space origin in world mm.
    pub origin: Vec3,
    /// Marcher options (volradius of the config).
    pub opts: MarchOptions,
}

impl Stage<'_> {
    /// Composes `decoded` under `pose`, marches `camera` and forms the
    /// image with `look`.
    pub fn render(
        &self,
        decoded: &Decoded,
        pose: &Pose,
        camera: &Camera,
        look: &Look,
    ) -> Result<Rendered> {
        let prims = compose_posed(
            self.layout,
            &decoded.vertices,
            &decoded.transforms,
            pose.rotation,
            pose.translation,
        )?;
        let volume = Volume {
            primitives: &prims,
            voxels: &decoded.voxels,
            m: decoded.m,
        };
        let head = HeadPose {
            rotation: Mat3::IDENTITY,
            translation: self.origin,
        };
        let img = raymarch::render(
            camera,
            &head,
            &volume,
            &raymarch::Background::Black,
            &self.opts,
        )?;
        let (w, h) = (camera.width as usize, camera.height as usize);
        anyhow::ensure!(
            look.background.len() == 3 * w * h,
            "background has {} values for a {w}x{h} camera",
            look.background.len()
        );
        let mut out = vec![0f32; 3 * w * h];
        for p in 0..w * h {
            let a = img.alpha[p];
            let mut px: [f32; 3] = std::array::from_fn(|c| {
                look.colour_gain[c] * img.rgb[3 * p + c]
                    + a * look.colour_bias[c]
                    + (1.0 - a) * look.background[3 * p + c]
            });
            if camera.mono {
                let y = LUMA_WEIGHTS[0] * px[0] + LUMA_WEIGHTS[1] * px[1] + LUMA_WEIGHTS[2] * px[2];
                px = [y; 3];
            }
            for c in 0..3 {
                out[3 * p + c] = (px[c] * look.gain).clamp(0.0, 1.0);
            }
        }
        Ok(Rendered {
            image: out,
            alpha: img.alpha,
        })
    }
}
