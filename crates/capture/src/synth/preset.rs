//! The three sizes of synthetic capture and everything they fix.

use std::path::PathBuf;

/// A named size of synthetic capture.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Preset {
    /// 8 cameras (one of them monochrome) at 64 px, 48 frames: seconds, for CI.
    Tiny,
    /// 24 cameras at 256 px, 600 frames: the demo avatar's data.
    Small,
    /// 24 cameras at 1280 x 960-class sizes, 10,200 frames: the paper's capture.
    Paper,
}

/// The cameras of the tiny preset: front, left and right of front, above,
/// both sides and two monochrome cameras.
pub const TINY_CAMERAS: [&str; 8] = [
    "400001", "400002", "400003", "400103", "400111", "400112", "400201", "400204",
];

/// Everything a synthetic capture is made from.
#[derive(Clone, Debug, PartialEq)]
pub struct SynthConfig {
    /// The preset it came from (for provenance).
    pub preset: Preset,
    /// Rig cameras to render (names of the stage's cameras); empty = all.
    pub cameras: Vec<String>,
    /// Long side of every image in pixels (the short side keeps the
    /// sensor's aspect ratio and the field of view is kept).
    pub long_side: u32,
    /// Number of training frames.
    pub frames: usize,
    /// Samples per pixel along each axis (anti-aliasing).
    pub supersample: usize,
    /// Bust grid: rings (crown to bottom).
    pub rings: usize,
    /// Bust grid: segments (around).
    pub segments: usize,
    /// Texels per side of the albedo and specular maps.
    pub texture_size: usize,
    /// Texels per side of the per-light shadow maps.
    pub shadow_res: usize,
    /// Long side of each camera's per-light wall basis.
    pub wall_long_side: usize,
    /// Number of held-out test expressions (each under every environment map).
    pub test_expressions: usize,
    /// Environment maps of the test frames (name, file).
    pub env_maps: Vec<(String, PathBuf)>,
    /// How the training frames are lit.
    pub train_light: TrainLight,
    /// Seed of everything random (subject detail, performance, light order).
    pub seed: u64,
}

/// How the training frames of a synthetic capture are lit.
#[derive(Clone, Debug, PartialEq)]
pub enum TrainLight {
    /// The paper's group-light patterns (`travatar_core::pattern`).
    Groups,
    /// The light stage playing back environment maps (the NL + ENV
    /// baseline's training data): each frame one map of the folder at one
    /// of `travatar_core::envmap::bank::YAWS` yaws, grey (a white stage plays luminance), scaled
    /// to a group frame's total intensity and clipped at a unit's full
    /// power (1.0), as real hardware clips.
    Env {
        /// Folder of `.exr` / `.hdr` maps (none of the test maps).
        dir: PathBuf,
    },
}

/// The folder of the environment maps for [`TrainLight::Env`]
/// (`assets/env/train`: maps other than the test frames').
pub fn default_train_env_dir() -> PathBuf {
    default_env_dir().join("train")
}

/// The folder of the shipped environment maps (`assets/env` of the
/// workspace this binary was built in).
pub fn default_env_dir() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/env"))
}

impl SynthConfig {
    /// The configuration of `preset` with `seed`, environment maps from
    /// `env_dir` (`studio.exr`, `sunset.exr`, `forest.exr`).
    pub fn new(preset: Preset, seed: u64, env_dir: &std::path::Path) -> SynthConfig {
        let env_maps = ["studio", "sunset", "forest"]
            .iter()
            .map(|n| (n.to_string(), env_dir.join(format!("{n}.exr"))))
            .collect();
        let base = SynthConfig {
            preset,
            cameras: Vec::new(),
            long_side: 256,
            frames: 600,
            supersample: 2,
            rings: 80,
            segments: 112,
            texture_size: 1024,
            shadow_res: 256,
            wall_long_side: 64,
            test_expressions: 4,
            env_maps,
            train_light: TrainLight::Groups,
            seed,
        };
        match preset {
            Preset::Tiny => SynthConfig {
                cameras: TINY_CAMERAS.iter().map(|s| s.to_string()).collect(),
                long_side: 64,
                frames: 48,
                rings: 40,
                segments: 56,
                texture_size: 256,
                shadow_res: 128,
                wall_long_side: 32,
                test_expressions: 1,
                ..base
            },
            Preset::Small => base,
            Preset::Paper => SynthConfig {
                long_side: 1280,
                frames: 10_200,
                supersample: 1,
                rings: 128,
                segments: 176,
                texture_size: 2048,
                shadow_res: 512,
                wall_long_side: 128,
                test_expressions: 8,
                ..base
            },
        }
    }
}
