//! `travatar-train fit`: the training loop (paper section 4.4).
//!
//! One iteration: the [`sampler`] picks `batch_size` (frame, camera)
//! training images and the seed of their stratified rays; the three encoder
//! views of each frame ([`crate::data::EncoderInput::views`]), its light vector,
//! the view direction and the noise go through [`AvatarModel::forward`]; the
//! rays are rendered with [`crate::render::render_batch`] (composition,
//! ray-march op, calibration, composite over the plates or the learned
//! background, grey for monochrome cameras, clip) and
//! [`crate::loss::total_loss`] weighs L1,
//! the GAN (patches), the Laplacian, primitive R/t, volume and KLD terms
//! with the run's `AvatarConfig::loss`; Adam (lr from the config) steps the
//! model.
//!
//! Around it: a progress bar (iteration, loss terms, rays/s, ETA), the loss
//! CSV and its plot, preview PNGs, atomic checkpoints every
//! `checkpoint_every` iterations, at the end and on Ctrl-C or SIGTERM, and an
//! exact resume (see [`crate::checkpoint`] and [`sampler`]; a run stopped
//! before its first checkpoint resumes from iteration 0). A new run refuses
//! a non-empty `--out` that is not a run.
//!
//! The run is set up or resumed by [`state`] (the template placed by
//! [`init`], the model started by [`model_init`], the `nl-ts` teacher of
//! [`teacher`]); [`objective`] is one step's loss, [`log`] the CSV logs and
//! plot, [`preview`] the preview images, [`variant`] the `--variant`s.

pub mod bench;
pub mod host_batch;
pub mod init;
pub mod log;
pub mod model_init;
pub mod objective;
pub mod preview;
pub mod sampler;
pub mod state;
pub mod teacher;
pub mod variant;

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::{Context, Result};
use burn::optim::{GradientsParams, ModuleOptimizer};
use travatar_core::dataset::Dataset;

use crate::checkpoint::Checkpoint;
use crate::model::AvatarModel;
use crate::run::{AmbientFade, L1Rays, ScheduleKind, files};

pub use objective::{Objective, StepLog};
pub use state::{RunState, make_checkpoint, new_run, resume_run};
pub use variant::Variant;

/// Created-by string of files the trainer writes.
pub const CREATED_BY: &str = concat!("travatar-train ", env!("CARGO_PKG_VERSION"));

/// The base scale of a new run that does not choose one (`fit --base-scale`).
pub const DEFAULT_BASE_SCALE: crate::model::BaseScale = crate::model::BaseScale::Uniform;

/// Where a new run that does not choose cuts its encoder views
/// (`fit --encoder-crop`): around the head, which helped the held-out
/// cameras with each of three seeds on the small preset (docs/fidelity.md).
pub const DEFAULT_ENCODER_CROP: crate::encoder_crop::CropKind = crate::encoder_crop::CropKind::Head;

/// A new run's appearance warm-up when `fit --warmup` is not given
/// ([`FitOptions::warmup`]).
pub const DEFAULT_WARMUP: u64 = 300;

/// Options of [`fit`].
#[derive(Clone, Debug)]
pub struct FitOptions {
    /// Dataset folder.
    pub data: PathBuf,
    /// Preset name (`tiny`, `small`, `paper`).
    pub preset: String,
    /// Run folder.
    pub out: PathBuf,
    /// Total iterations of the run (a resumed run continues up to it).
    pub iters: u64,
    /// Adam learning rate instead of the preset's (new runs only; a resume
    /// must give the run's or none).
    pub lr: Option<f64>,
    /// `NAME=VALUE` loss-weight overrides (new runs only).
    pub weights: Vec<String>,
    /// For the first `warmup` iterations only the appearance decoder, the
    /// colour calibration and the background learn (geometry frozen): with
    /// the starting grey colours, the photometric gradient of the geometry
    /// is noise, which Adam turns into lr-sized steps that move the head off
    /// the subject and make it transparent (measured on the small preset).
    /// `None`: [`DEFAULT_WARMUP`] for a new run; a resume keeps the run's
    /// (and must give it or none).
    pub warmup: Option<u64>,
    /// The learning-rate schedule of a new run (a resume keeps the run's).
    pub lr_schedule: ScheduleKind,
    /// The iterations a new run's cosine schedule spans (`None`: `iters`).
    pub lr_decay_iters: Option<u64>,
    /// A new run fades the ambient term from `warmup` to 0 at this fraction
    /// of `iters` (0: keeps it; [`crate::run::ambient`]).
    pub ambient_fade: f64,
    /// The share of a new run's rays drawn on the head (0: uniform).
    pub ray_focus: f32,
    /// A new run's encoder view side instead of the preset's.
    pub encoder_res: Option<usize>,
    /// Where a new run's encoder views are cut (`None`:
    /// [`DEFAULT_ENCODER_CROP`]; a resume must give the run's or none).
    pub encoder_crop: Option<crate::encoder_crop::CropKind>,
    /// A new run's primitive base scale instead of the default
    /// ([`DEFAULT_BASE_SCALE`]).
    pub base_scale: Option<crate::model::BaseScale>,
    /// The rays a new run's L1 compares.
    pub l1_rays: L1Rays,
    /// A new run's training cameras per decoded frame (`None`: 1; a resume
    /// must give the run's or none).
    pub views_per_frame: Option<usize>,
    /// Single lights a new run's positivity term draws a step (`None`:
    /// [`objective::POSITIVITY_LIGHTS`]; a resume must give the run's or
    /// none).
    pub positivity_lights: Option<usize>,
    /// The frame of a new run's view direction.
    pub view_frame: crate::model::ViewFrame,
    /// Continue the run in `out`.
    pub resume: bool,
    /// `nl-ts` only: the first-stage run (variant `ours`) whose renders
    /// under environment lighting the second stage learns (new runs; a
    /// resume uses the run's).
    pub teacher: Option<PathBuf>,
    /// `nl-ts` only: the environment maps of the second stage (default
    /// [`teacher::default_env_dir`]).
    pub env_dir: Option<PathBuf>,
    /// Model variant.
    pub variant: Variant,
    /// Seed of everything random.
    pub seed: u64,
    /// Checkpoint every this many iterations (0: only at the end / Ctrl-C).
    pub checkpoint_every: u64,
    /// Preview every this many iterations (0: never).
    pub preview_every: u64,
    /// Plot the losses every this many iterations (0: only at the end).
    pub plot_every: u64,
    /// Show a progress bar.
    pub progress: bool,
    /// VGG-16 weight file for the perceptual loss (none: the term is skipped).
    pub vgg: Option<PathBuf>,
    /// Side of the square image patch per batch image for the VGG and GAN
    /// losses (0: no patches, those terms are skipped).
    pub patch: usize,
    /// Skip a step whose decoded tensors or loss are not finite instead of
    /// stopping the fit ([`objective::NonFiniteStep`]).
    pub skip_non_finite: bool,
    /// Set (e.g. by a Ctrl-C handler) to stop after the current iteration
    /// with a checkpoint.
    pub stop: Arc<AtomicBool>,
    /// The device the fit computes on (`--device`).
    pub device: crate::device::TrainDevice,
}

/// What [`fit`] did.
#[derive(Clone, Debug)]
pub struct FitReport {
    /// First iteration run in this call.
    pub start: u64,
    /// Iterations completed at the end.
    pub end: u64,
    /// Stopped early by the stop flag.
    pub interrupted: bool,
    /// Wall seconds of the iterations.
    pub seconds: f64,
    /// The last logged row (total first).
    pub last: Vec<f64>,
    /// Steps skipped as not finite (`--skip-non-finite`).
    pub skipped: u64,
}

/// What a fit stopped by a non-finite step leaves of the run.
fn kept_checkpoint(out: &Path) -> &'static str {
    if out.join(files::CHECKPOINT).exists() {
        "the last checkpoint is intact"
    } else {
        "no checkpoint was written yet"
    }
}

/// True when every frame's light has at most two levels (lights on and a
/// base or off): group or OLAT patterns, not environment playback.
fn lit_by_patterns(ds: &Dataset) -> bool {
    ds.frames().iter().all(|f| {
        let mut levels: Vec<u32> = f.light.iter().map(|v| v.to_bits()).collect();
        levels.sort_unstable();
        levels.dedup();
        levels.len() <= 2
    })
}

/// Runs `travatar-train fit`.
pub fn fit(opts: &FitOptions) -> Result<FitReport> {
    let ds = Dataset::open(&opts.data)
        .with_context(|| format!("opening the dataset {}", opts.data.display()))?;
    if opts.variant == Variant::NlEnv && lit_by_patterns(&ds) {
        eprintln!(
            "warning: --variant nl-env is NL trained on environment lighting, but every frame of {} is lit by an on/off pattern; make its data with `travatar-capture synth --train-light env` (or a stage playing environment maps)",
            ds.dir().display()
        );
    }
    let device = opts.device.open()?.autodiff();
    let state = if opts.resume {
        resume_run(opts, &ds, &device)?
    } else {
        new_run(opts, &ds, &device)?
    };
    let RunState {
        mut info,
        template,
        mut model,
        mut optim,
        iteration,
        teacher,
        lock: _lock,
    } = state;
    if info.note_device(iteration, &opts.device.to_string()) {
        info.save(&opts.out)?;
    }
    let mut objective = Objective::new(&info, &ds, &template, opts, &device)?.with_teacher(teacher);
    // A resumed run without a checkpoint yet starts from iteration 0.
    let checkpoint = opts.out.join(files::CHECKPOINT);
    if let Some(extra) = (opts.resume && checkpoint.exists()).then(|| Checkpoint::load(&checkpoint))
    {
        objective.load_state(&extra?, &device)?;
    }
    let names = objective.names();
    let mut header = vec!["iteration"];
    header.extend(names.iter().copied());
    let mut csv = log::CsvLog::open(&opts.out.join(files::LOSSES), &header, iteration)?;
    let mut timing = log::CsvLog::open(
        &opts.out.join(files::TIMING),
        &["iteration", "seconds", "rays_per_s"],
        iteration,
    )?;
    let cams: Vec<usize> = info
        .train_cameras
        .iter()
        .map(|n| ds.rig().cameras.iter().position(|c| &c.name == n).unwrap())
        .collect();
    let sampler = sampler::Sampler::with_views(
        info.seed,
        ds.frames().len(),
        cams,
        info.config.batch_size,
        info.views_per_frame,
        info.config.z_dim,
    );
    let total = opts.iters;
    // The steps' images and rays, made on a worker thread ahead of them.
    let mut prefetch = host_batch::Prefetch::start(objective.host(), sampler, iteration, total)?;
    let bar = if opts.progress {
        let b = indicatif::ProgressBar::new(total);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:30} {pos}/{len} it  {msg}  [{elapsed_precise} < {eta_precise}]",
            )
            .unwrap(),
        );
        b.set_position(iteration);
        b
    } else {
        indicatif::ProgressBar::hidden()
    };
    let lr = info.config.lr;
    // Appearance warm-up: only colours, calibration and background learn
    // (a run written before run.json recorded it takes --warmup's).
    let warmup = info.warmup.or(opts.warmup).unwrap_or(DEFAULT_WARMUP);
    let warm_ids: Vec<burn::module::ParamId> = [
        burn::module::list_param_ids(&model.appearance),
        burn::module::list_param_ids(&model.calibration),
        burn::module::list_param_ids(&model.background),
    ]
    .concat();
    let rays_per_it = (info.images_per_step() * info.config.rays_per_image) as f64;
    let t0 = Instant::now();
    let mut last = Vec::new();
    let mut it = iteration;
    let mut interrupted = false;
    let mut skipped = 0u64;
    let save =
        |model: &AvatarModel, optim: &ModuleOptimizer, obj: &Objective, it: u64| -> Result<()> {
            let ck = make_checkpoint(model, optim, &info, it, obj.state_blobs()?)?;
            ck.save(&opts.out.join(files::CHECKPOINT))?;
            Ok(())
        };
    while it < total {
        if opts.stop.load(Ordering::SeqCst) {
            interrupted = true;
            break;
        }
        let ts = Instant::now();
        model.appearance.ambient = AmbientFade::weight_of(info.ambient_fade.as_ref(), it);
        let (batch, host) = crate::profile::timed("data", &device, || prefetch.next(it))?;
        let step = crate::profile::timed("step forward", &device, || {
            objective.loss(&model, &batch, host)
        });
        let (loss, mut row) = match step {
            Err(e) if opts.skip_non_finite && e.is::<objective::NonFiniteStep>() => {
                skipped += 1;
                it += 1;
                bar.set_position(it);
                continue;
            }
            Err(e) if e.is::<objective::NonFiniteStep>() => {
                csv.flush()?;
                return Err(e.context(format!(
                    "iteration {it}: the fit stopped ({}); lower --lr or check the dataset's \
                     light and images, or pass --skip-non-finite to skip such steps",
                    kept_checkpoint(&opts.out)
                )));
            }
            r => r?,
        };
        let grads = crate::profile::timed("backward", &device, || {
            if it < warmup {
                let mut g = loss.backward();
                GradientsParams::from_params(&mut g, &model, &warm_ids)
            } else {
                GradientsParams::from_grads(loss.backward(), &model)
            }
        });
        let before = (model.clone(), optim.clone());
        model = crate::profile::timed("optimizer", &device, || {
            optim.step(info.lr_schedule.lr(lr, it), model, grads)
        });
        if let Err(e) = objective::check_parameters(&model) {
            if opts.skip_non_finite {
                (model, optim) = before;
                skipped += 1;
                it += 1;
                bar.set_position(it);
                continue;
            }
            csv.flush()?;
            return Err(e.context(format!(
                "iteration {it}: the fit stopped before the step was kept ({}); lower --lr or \
                 check the dataset's light and images, or pass --skip-non-finite to skip such \
                 steps",
                kept_checkpoint(&opts.out)
            )));
        }
        if let Some(d) = crate::profile::timed("discriminator", &device, || {
            objective.after_step(&model, &batch)
        })? && names.last() == Some(&"discriminator")
        {
            *row.values.last_mut().unwrap() = d;
        }
        let secs = ts.elapsed().as_secs_f64();
        csv.row(it, &row.values)?;
        timing.row(it, &[secs, rays_per_it / secs.max(1e-9)])?;
        last = row.values.clone();
        it += 1;
        bar.set_position(it);
        bar.set_message(format!(
            "{}  {:.0} rays/s",
            row.summary(&names),
            rays_per_it / secs.max(1e-9)
        ));
        if opts.checkpoint_every > 0 && it % opts.checkpoint_every == 0 && it < total {
            csv.flush()?;
            save(&model, &optim, &objective, it)?;
        }
        if opts.preview_every > 0 && it % opts.preview_every == 0 {
            preview::write(&opts.out, it, &model, &info, &template, &ds)?;
        }
        if opts.plot_every > 0 && it % opts.plot_every == 0 {
            csv.flush()?;
            plot(&opts.out)?;
        }
    }
    csv.flush()?;
    timing.flush()?;
    if it > iteration || interrupted || !opts.out.join(files::CHECKPOINT).exists() {
        save(&model, &optim, &objective, it)?;
    }
    plot(&opts.out)?;
    bar.finish_and_clear();
    Ok(FitReport {
        start: iteration,
        end: it,
        interrupted,
        seconds: t0.elapsed().as_secs_f64(),
        last,
        skipped,
    })
}

fn plot(out: &std::path::Path) -> Result<()> {
    let (h, rows) = log::read_csv(&out.join(files::LOSSES))?;
    log::plot(&h[1..], &rows, &out.join(files::PLOT))
}
