//! `travatar-capture plan --rig RIG.json --frames N [--group 7] [--base 0.05]
//! [--seed S] --out SCHEDULE.jsonl`: a capture schedule of group-light frames
//! (the paper's protocol, see `travatar_core::pattern::schedule`), streamed
//! as JSON Lines to a temporary file and renamed into place.
//!
//! Limits: at most [`pattern::MAX_FRAMES`] frames and
//! [`pattern::MAX_SCHEDULE_VALUES`] light values (frames times lights), rigs
//! of at most [`pattern::MAX_LIGHTS`] lights; larger requests are refused
//! before anything is generated.

use anyhow::Context;
use std::path::PathBuf;
use travatar_core::pattern::{self, CAPTURE_FPS, Neighbours, PlanParams, Planner};
use travatar_core::rig::Rig;

/// Frames from which generation shows a progress bar (normal captures are
/// ~10k frames and take milliseconds).
const PROGRESS_FROM: usize = 50_000;

/// Arguments of `travatar-capture plan`.
#[derive(clap::Args)]
pub struct PlanArgs {
    /// The rig (rig.json): its lights, in order, are the light vector.
    #[arg(long, value_name = "RIG.json")]
    pub rig: PathBuf,
    /// Number of frames to plan (at 20 fps; the paper captures 10200; at most
    /// 100000).
    #[arg(long, value_name = "N")]
    pub frames: usize,
    /// Lights per group frame: a centre and its nearest neighbours at full power.
    #[arg(long, value_name = "K", default_value_t = pattern::DEFAULT_GROUP)]
    pub group: usize,
    /// Intensity in [0, 1] of every light outside the group.
    #[arg(long, value_name = "B", default_value_t = pattern::DEFAULT_BASE)]
    pub base: f32,
    /// Seed of the (shuffled, every-light-once-per-cycle) order of group centres.
    #[arg(long, value_name = "S", default_value_t = 0)]
    pub seed: u64,
    /// Output schedule, JSON Lines (one frame a line).
    #[arg(long, value_name = "SCHEDULE.jsonl")]
    pub out: PathBuf,
}

/// Runs `travatar-capture plan`.
pub fn run(args: PlanArgs) -> anyhow::Result<()> {
    let rig = Rig::load(&args.rig).context("cannot read the rig")?;
    if rig.n_lights() > pattern::MAX_LIGHTS {
        anyhow::bail!(
            "rig {}: {} lights, more than the {} that `plan` supports",
            args.rig.display(),
            rig.n_lights(),
            pattern::MAX_LIGHTS
        );
    }
    let neighbours =
        Neighbours::new(&rig).with_context(|| format!("rig {}", args.rig.display()))?;
    let params = PlanParams {
        frames: args.frames,
        group: args.group,
        base: args.base,
        seed: args.seed,
        full_every: None,
    };
    let planner = Planner::new(&neighbours, params).context("cannot plan the capture")?;
    let bar = if args.frames >= PROGRESS_FROM {
        let bar = indicatif::ProgressBar::new(args.frames as u64);
        bar.set_style(
            indicatif::ProgressStyle::with_template("planning {bar:40} {pos}/{len} frames ({eta})")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        Some(bar)
    } else {
        None
    };
    // Streamed to a temporary file and renamed into place: memory stays at
    // one frame's line whatever the plan's size.
    let mut out = travatar_core::io::AtomicWriter::create(&args.out)?;
    let mut line = Vec::new();
    for frame in planner {
        line.clear();
        frame.write_line(&mut line)?;
        out.write(&line)?;
        if let Some(bar) = &bar
            && frame.frame % 1024 == 0
        {
            bar.set_position(frame.frame);
        }
    }
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    out.commit()?;
    let n = rig.n_lights();
    eprintln!(
        "plan: {} frames ({:.2} s at {CAPTURE_FPS} fps), {} of {n} lights per group, base {}, seed {}, {:.2} cycles of centres -> {}",
        args.frames,
        args.frames as f64 / CAPTURE_FPS,
        args.group,
        args.base,
        args.seed,
        args.frames as f64 / n as f64,
        args.out.display()
    );
    Ok(())
}
