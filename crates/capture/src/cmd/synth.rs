//! `travatar-capture synth --preset tiny|small|paper --out DATASET [--seed S]`:
//! a synthetic light-stage capture written as a dataset v1 folder (see
//! `travatar_capture::synth`).

use anyhow::Context;
use std::path::PathBuf;
use travatar_capture::synth::preset::{TrainLight, default_env_dir, default_train_env_dir};
use travatar_capture::synth::{self, Options, Preset, SynthConfig};

/// Arguments of `travatar-capture synth`.
#[derive(clap::Args)]
pub struct SynthArgs {
    /// Size of the capture: tiny (8 cameras, 64 px, 48 frames), small (24
    /// cameras, 256 px, 600 frames) or paper (24 cameras, 1280 px, 10,200
    /// frames).
    #[arg(long, value_enum)]
    pub preset: Preset,
    /// The dataset folder to write (new, empty, or an earlier dataset).
    #[arg(long, value_name = "DATASET")]
    pub out: PathBuf,
    /// Seed of the subject's skin detail, the performance and the light order.
    #[arg(long, value_name = "S", default_value_t = 0)]
    pub seed: u64,
    /// Number of training frames instead of the preset's (at most 100000).
    #[arg(long, value_name = "N")]
    pub frames: Option<usize>,
    /// Folder with studio.exr, sunset.exr and forest.exr for the test frames.
    #[arg(long, value_name = "DIR")]
    pub env_dir: Option<PathBuf>,
    /// How the training frames are lit: `groups` (the paper's group-light
    /// patterns) or `env` (the stage playing back environment maps from
    /// --train-env-dir, grey and clipped at full power: the NL + ENV
    /// baseline's data). Test frames are the same either way.
    #[arg(long, value_name = "KIND", default_value = "groups", value_parser = ["groups", "env"])]
    pub train_light: String,
    /// Maps for `--train-light env` (default: the shipped assets/env/train,
    /// which holds none of the test maps).
    #[arg(long, value_name = "DIR")]
    pub train_env_dir: Option<PathBuf>,
    /// Also write an sRGB contact sheet (one frame from every camera, then
    /// the front camera under each environment map) to this PNG.
    #[arg(long, value_name = "PNG")]
    pub contact_sheet: Option<PathBuf>,
    /// The frame shown on the contact sheet (default: the middle one).
    #[arg(long, value_name = "N")]
    pub contact_frame: Option<usize>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// Runs `travatar-capture synth`.
pub fn run(args: SynthArgs) -> anyhow::Result<()> {
    let env_dir = args.env_dir.clone().unwrap_or_else(default_env_dir);
    let mut config = SynthConfig::new(args.preset, args.seed, &env_dir);
    if let Some(n) = args.frames {
        anyhow::ensure!(n > 0, "--frames must be at least 1");
        anyhow::ensure!(
            n <= travatar_core::pattern::MAX_FRAMES,
            "--frames {n}: more than the maximum of {} frames per capture",
            travatar_core::pattern::MAX_FRAMES
        );
        config.frames = n;
    }
    match args.train_light.as_str() {
        "env" => {
            config.train_light = TrainLight::Env {
                dir: args
                    .train_env_dir
                    .clone()
                    .unwrap_or_else(default_train_env_dir),
            }
        }
        _ => anyhow::ensure!(
            args.train_env_dir.is_none(),
            "--train-env-dir needs --train-light env"
        ),
    }
    let options = Options {
        progress: !args.quiet,
        contact_sheet: args.contact_sheet.clone(),
        contact_frame: args.contact_frame,
    };
    let s = synth::synthesise(&config, &args.out, &options)
        .with_context(|| format!("synthetic capture into {}", args.out.display()))?;
    eprintln!(
        "wrote {}: {} frames + {} test frames x {} cameras ({} vertices) in {:.1} s ({:.2} frames/s); {} of {} samples clipped",
        args.out.display(),
        s.frames,
        s.test_frames,
        s.cameras,
        s.vertices,
        s.seconds,
        (s.frames + s.test_frames) as f64 / s.seconds,
        s.clipped,
        s.samples
    );
    Ok(())
}
