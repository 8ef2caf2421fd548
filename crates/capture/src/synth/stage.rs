//! The synthetic light stage, set up once: the rig at the preset's image
//! size, the subject (bust, blendshapes, textures), the emitters and the
//! wall's per-light basis for every camera. [`Stage::pose`] puts the subject
//! in an expression and head pose and computes its light transport;
//! [`Stage::shoot`] takes every camera's picture and background plate under
//! a light vector.

use super::blendshapes;
use super::camera::{View, scale_camera};
use super::head::{self, vertex_normals};
use super::lights::Emitters;
use super::performance::Pose;
use super::preset::SynthConfig;
use super::raster::{Foreground, Surface, rasterise};
use super::texture::{Closure, Textures, material};
use super::transport::Transport;
use super::wall::WallBasis;
use anyhow::{Result, bail};
use glam::Vec3;
use rayon::prelude::*;
use travatar_core::envmap::LightVector;
use travatar_core::imageio::LinearImage;
use travatar_core::mesh::Mesh;
use travatar_core::rig::Rig;
#[cfg(doc)]
use travatar_core::rig::stage;

/// The subject in one expression and pose, with its light transport.
#[derive(Clone, Debug)]
pub struct Posed {
    /// World positions (mm).
    pub positions: Vec<Vec3>,
    /// Unit vertex normals.
    pub normals: Vec<Vec3>,
    /// Visible irradiance of every light at every vertex.
    pub transport: Transport,
    /// How far the lids are closed over the painted eyes: the pose's
    /// `eyeBlinkLeft` and `eyeBlinkRight` weights.
    pub closure: Closure,
}

/// One exposure of every camera: the picture and the empty stage.
#[derive(Clone, Debug, PartialEq)]
pub struct Shot {
    /// Per camera (rig order): the subject over the background.
    pub images: Vec<LinearImage>,
    /// Per camera: the background plate (the stage without the subject).
    pub backgrounds: Vec<LinearImage>,
    /// Per camera: the subject's coverage of each pixel (the rasteriser's
    /// alpha, `width * height` values in `[0, 1]`).
    pub coverage: Vec<Vec<f32>>,
    /// Per camera: the region label of each pixel (the rasteriser's
    /// `region`: 1 skin, 2 hair, 3 lips, brows and eyes, 0 elsewhere).
    pub regions: Vec<Vec<u8>>,
}

/// The prepared stage.
#[derive(Clone, Debug)]
pub struct Stage {
    /// The rig written with the data: all lights, the chosen cameras at the
    /// preset's size.
    pub rig: Rig,
    /// One view per rig camera.
    pub views: Vec<View>,
    /// The template: rest bust with its blendshapes and face weight.
    pub template: Mesh,
    /// Welded twin of every vertex.
    pub weld: Vec<u32>,
    /// Blinn-Phong exponent per vertex.
    pub shininess: Vec<f32>,
    /// Albedo and specular maps.
    pub textures: Textures,
    /// The template's `eyeBlinkLeft` and `eyeBlinkRight` blendshapes, by
    /// index, which close the eyelids ([`Posed::closure`]).
    pub blinks: [usize; 2],
    /// The lights.
    pub emitters: Emitters,
    /// Per camera, the wall's per-light basis.
    pub walls: Vec<WallBasis>,
    /// Samples per pixel per axis.
    pub supersample: usize,
    /// Texels per side of the per-light shadow maps.
    pub shadow_res: usize,
    eyes: Vec<Vec3>,
}

impl Stage {
    /// Sets up the stage for `config`.
    pub fn new(config: &SynthConfig) -> Result<Stage> {
        let full = stage_rig();
        let mut cameras = Vec::new();
        if config.cameras.is_empty() {
            cameras = full.cameras.clone();
        } else {
            for name in &config.cameras {
                match full.camera(name) {
                    Some(c) => cameras.push(c.clone()),
                    None => bail!("the stage has no camera {name:?}"),
                }
            }
        }
        let rig = Rig {
            cameras: cameras
                .iter()
                .map(|c| scale_camera(c, config.long_side))
                .collect(),
            ..full
        };
        rig.validate().map_err(anyhow::Error::msg)?;
        let views: Vec<View> = rig.cameras.iter().cloned().map(View::new).collect();
        let bust = head::bust(config.rings, config.segments);
        let mut template = bust.mesh;
        blendshapes::add_to(&mut template);
        let seed = config.seed as u32 ^ (config.seed >> 32) as u32;
        let shininess = template
            .positions
            .iter()
            .map(|&p| material(p, seed).shininess)
            .collect();
        let textures = Textures::paint(config.texture_size, seed);
        let blinks = ["eyeBlinkLeft", "eyeBlinkRight"].map(|name| {
            blendshapes::NAMES
                .iter()
                .position(|n| *n == name)
                .expect("the procedural blendshapes blink")
        });
        let emitters = Emitters::new(&rig);
        let walls = views
            .iter()
            .map(|v| WallBasis::new(v, &emitters, config.wall_long_side))
            .collect();
        Ok(Stage {
            eyes: views.iter().map(|v| v.centre).collect(),
            rig,
            views,
            template,
            weld: bust.weld,
            shininess,
            textures,
            blinks,
            emitters,
            walls,
            supersample: config.supersample.max(1),
            shadow_res: config.shadow_res.max(16),
        })
    }

    /// Vertex positions (world mm) for blendshape `weights` (template
    /// order) and head `pose`.
    pub fn positions(&self, weights: &[f32], pose: &Pose) -> Vec<Vec3> {
        let local = self
            .template
            .blend(weights)
            .expect("one weight per blendshape");
        local.into_iter().map(|p| pose.apply(p)).collect()
    }

    /// How far blendshape `weights` close the eyelids, `[left, right]`.
    pub fn closure(&self, weights: &[f32]) -> Closure {
        self.blinks.map(|k| weights[k].clamp(0.0, 1.0))
    }

    /// The subject in an expression and pose, with its light transport.
    pub fn pose(&self, weights: &[f32], pose: &Pose) -> Posed {
        let positions = self.positions(weights, pose);
        let normals = vertex_normals(&positions, &self.template.triangles, &self.weld);
        let transport = Transport::compute(
            &positions,
            &normals,
            &self.template.triangles,
            &self.emitters,
            self.shadow_res,
        );
        Posed {
            positions,
            normals,
            transport,
            closure: self.closure(weights),
        }
    }

    /// Every camera's foreground (premultiplied) under `light`.
    pub fn foregrounds(&self, posed: &Posed, light: &LightVector) -> Vec<Foreground> {
        let rad = posed.transport.shade(
            &posed.positions,
            &posed.normals,
            &self.shininess,
            &self.eyes,
            light,
        );
        (0..self.views.len())
            .into_par_iter()
            .map(|k| {
                let surface = Surface {
                    positions: &posed.positions,
                    triangles: &self.template.triangles,
                    uvs: &self.template.uvs,
                    diffuse: &rad.diffuse,
                    specular: &rad.specular,
                    stride: rad.n_views,
                    offset: k,
                    textures: &self.textures,
                    closure: posed.closure,
                };
                rasterise(&self.views[k], &surface, self.supersample)
            })
            .collect()
    }

    /// Every camera's picture and background plate under `light`.
    pub fn shoot(&self, posed: &Posed, light: &LightVector) -> Shot {
        let fgs = self.foregrounds(posed, light);
        let mut images = Vec::with_capacity(fgs.len());
        let mut backgrounds = Vec::with_capacity(fgs.len());
        let mut coverage = Vec::with_capacity(fgs.len());
        let mut regions = Vec::with_capacity(fgs.len());
        let shots: Vec<_> = fgs
            .into_par_iter()
            .enumerate()
            .map(|(k, fg)| {
                let bg = self.walls[k].render(light);
                let img: Vec<[f32; 3]> = fg
                    .rgb
                    .iter()
                    .zip(&fg.alpha)
                    .zip(&bg)
                    .map(|((f, &a), b)| [0, 1, 2].map(|c| f[c] + (1.0 - a) * b[c]))
                    .collect();
                let cam = &self.rig.cameras[k];
                (
                    to_image(cam.width, cam.height, cam.mono, &img),
                    to_image(cam.width, cam.height, cam.mono, &bg),
                    fg.alpha,
                    fg.region,
                )
            })
            .collect();
        for (i, b, a, r) in shots {
            images.push(i);
            backgrounds.push(b);
            coverage.push(a);
            regions.push(r);
        }
        Shot {
            images,
            backgrounds,
            coverage,
            regions,
        }
    }
}

/// The paper's stage ([`stage::lightstage`]), read from the shipped
/// `assets/rigs/lightstage-356.json` (generating it takes a second).
pub fn stage_rig() -> Rig {
    let text = include_str!("../../../../assets/rigs/lightstage-356.json");
    Rig::from_json(
        text,
        std::path::Path::new("assets/rigs/lightstage-356.json"),
    )
    .expect("the shipped stage rig is valid")
}

/// An RGB buffer as a linear image: grey (Rec. 709 luminance, one channel)
/// for a monochrome camera.
pub fn to_image(width: u32, height: u32, mono: bool, rgb: &[[f32; 3]]) -> LinearImage {
    let data: Vec<f32> = if mono {
        rgb.iter()
            .map(|p| 0.2126 * p[0] + 0.7152 * p[1] + 0.0722 * p[2])
            .collect()
    } else {
        rgb.iter().flatten().copied().collect()
    };
    LinearImage::new(width, height, if mono { 1 } else { 3 }, data).expect("sizes match")
}

/// A light vector with the same intensities in every channel.
pub fn white(light: &[f32]) -> LightVector {
    LightVector {
        r: light.to_vec(),
        g: light.to_vec(),
        b: light.to_vec(),
    }
}

#[cfg(test)]
mod rig_tests {
    #[test]
    fn shipped_rig_is_the_generated_stage() {
        assert_eq!(super::stage_rig(), travatar_core::rig::stage::lightstage());
    }
}
