//! `travatar-train fit`: the training loop (paper section 4.4).
//!
//! One iteration: the [`sampler`] picks `batch_size` (frame, camera)
//! training images and the seed of their stratified rays; the three encoder
//! views of each frame ([`crate::data::encoder_views`]), its light vector, the view
//! direction and the noise go through [`AvatarModel::forward`]; the rays are
//! rendered with [`crate::render::render_batch`] (composition, ray-march op,
//! calibration, composite over the plates or the learned background, grey
//! for monochrome cameras, clip) and [`crate::loss::total_loss`] weighs L1,
//! the GAN (patches), the Laplacian, primitive R/t, volume and KLD terms
//! with the run's `AvatarConfig::loss`; Adam (lr from the config) steps the
//! model.
//!
//! Around it: a progress bar (iteration, loss terms, rays/s, ETA), the loss
//! CSV and its plot, preview PNGs, atomic checkpoints every
//! `checkpoint_every` iterations, at the end and on Ctrl-C, and an exact
//! resume (see [`crate::checkpoint`] and [`sampler`]).

pub mod init;
pub mod log;
pub mod objective;
pub mod preview;
pub mod sampler;
pub mod teacher;

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use glam::Vec3;
use travatar_core::config::{AppearanceVariant, AvatarConfig, LossWeights};
use travatar_core::dataset::Dataset;
use travatar_core::mesh::{Mesh, load_gltf, save_mesh};

use crate::checkpoint::{Checkpoint, CheckpointMeta, RngState};
use crate::data;
use crate::model::{AvatarModel, AvatarModelConfig};
use crate::run::{RUN_VERSION, RunInfo, TwoStage, files, load_checkpoint};

pub use objective::{Objective, StepLog};

/// Created-by string of files the trainer writes.
pub const CREATED_BY: &str = concat!("travatar-train ", env!("CARGO_PKG_VERSION"));

/// The paper's model and its ablation baselines (section 5.4). The names on
/// the command line and in run.json are `ours`, `nl`, `nl-env`, `nl-lcl` and
/// `nl-ts`; the variants' docs are also `--variant`'s help (`nl-ts`: see
/// [`FitOptions::teacher`] and [`teacher`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Variant {
    /// The linear light branch.
    Ours,
    /// NL: light concatenated to the input of a non-linear decoder.
    Nl,
    /// NL + ENV: NL trained on environment-map lighting (a property of the
    /// dataset: train it on a capture lit by simulated environments).
    NlEnv,
    /// NL + LCL: NL with a lighting consistency loss.
    NlLcl,
    /// NL + TS: NL trained in two stages: the second on what a first-stage
    /// OLAT model (a finished `ours` run, `--teacher`) renders under
    /// environments.
    NlTs,
}

impl Variant {
    /// The name on the command line and in run.json.
    pub fn name(self) -> String {
        use clap::ValueEnum;
        self.to_possible_value()
            .expect("every variant has a name")
            .get_name()
            .to_string()
    }

    /// The appearance decoder of the variant.
    pub fn appearance(self) -> AppearanceVariant {
        match self {
            Variant::Ours => AppearanceVariant::Ours,
            _ => AppearanceVariant::Nl,
        }
    }
}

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
    pub warmup: u64,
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
    /// Set (e.g. by a Ctrl-C handler) to stop after the current iteration
    /// with a checkpoint.
    pub stop: Arc<AtomicBool>,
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
}

fn avatar_for(opts: &FitOptions, ds: &Dataset, n_mesh: usize) -> Result<AvatarConfig> {
    let preset = AvatarConfig::preset(&opts.preset)?;
    let mut c = data::config_for(preset, ds, n_mesh);
    c.appearance = opts.variant.appearance();
    if let Some(lr) = opts.lr {
        c.lr = lr;
    }
    for w in &opts.weights {
        set_weight(&mut c.loss, w)?;
    }
    c.validate()?;
    Ok(c)
}

/// Applies one `NAME=VALUE` override of `--weight`.
fn set_weight(w: &mut LossWeights, spec: &str) -> Result<()> {
    let (name, value) = spec
        .split_once('=')
        .with_context(|| format!("--weight {spec:?}: expected NAME=VALUE"))?;
    let v: f64 = value
        .trim()
        .parse()
        .ok()
        .filter(|v: &f64| v.is_finite() && *v >= 0.0)
        .with_context(|| format!("--weight {spec:?}: the value must be a non-negative number"))?;
    let slot = match name.trim() {
        "l1" => &mut w.l1,
        "vgg" => &mut w.vgg,
        "gan" => &mut w.gan,
        "laplacian" => &mut w.laplacian,
        "prim_rt" => &mut w.prim_rt,
        "volume" => &mut w.volume,
        "kld" => &mut w.kld,
        "pose" => &mut w.pose,
        other => bail!(
            "--weight {spec:?}: unknown loss {other:?} (expected l1, vgg, gan, laplacian, prim_rt, volume, kld or pose)"
        ),
    };
    *slot = v;
    Ok(())
}

/// The template vertices `[n_mesh, 3]` (model units) as a tensor.
fn template_tensor(v: &[Vec3], device: &Device) -> Tensor<2> {
    let flat: Vec<f32> = v.iter().flat_map(|p| p.to_array()).collect();
    Tensor::from_data(TensorData::new(flat, [v.len(), 3]), device)
}

/// Zeroes a linear layer (weights and bias; still trained).
fn zero_linear(l: &mut burn::nn::Linear) {
    l.weight = l
        .weight
        .clone()
        .map(|w| w.zeros_like().detach().require_grad());
    l.bias = l
        .bias
        .take()
        .map(|b| b.map(|b| b.zeros_like().detach().require_grad()));
}

/// Zeroes the encoder's pose head and the mesh decoder's output layer so the
/// decoded mesh starts exactly on the fitted template (`R_head = I`,
/// `t_head = 0`, `dv = 0` for any input); both layers still train.
fn zero_pose_head(mut model: AvatarModel) -> AvatarModel {
    zero_linear(&mut model.encoder.pose);
    zero_linear(&mut model.mesh.fc3);
    // The primitives start exactly on the template too (their deltas 0).
    if let Some(up) = model.transform.net.ups.last_mut() {
        up.conv.weight = up
            .conv
            .weight
            .clone()
            .map(|t| t.zeros_like().detach().require_grad());
    }
    model
}

/// Starts every voxel at a density of about half a primitive's inverse
/// half-extent (`0.5 base_scale(n_prim)` per model unit), so a ray through
/// one primitive gathers an alpha of about one half: the avatar starts as a
/// visible shell on the template (the opacity decoder's last bias; its
/// ReLU passes it). Transparent primitives would give the photometric loss
/// little to work with at the paper's learning rate.
fn init_opacity(mut model: AvatarModel, n_prim: usize) -> AvatarModel {
    let v = 0.5 * travatar_core::primitives::base_scale(n_prim) as f64;
    let fill = |t: Tensor<3>| t.zeros_like().add_scalar(v).detach().require_grad();
    let fill1 = |t: Tensor<1>| t.zeros_like().add_scalar(v).detach().require_grad();
    match model.opacity.net.ups.last_mut() {
        Some(up) => {
            if let Some(b) = up.untied_bias.take() {
                up.untied_bias = Some(b.map(fill));
            } else if let Some(b) = up.conv.bias.take() {
                up.conv.bias = Some(b.map(fill1));
            }
        }
        None => {
            if let Some(b) = model.opacity.net.fc.bias.take() {
                model.opacity.net.fc.bias = Some(b.map(fill1));
            }
        }
    }
    model
}

/// Everything a run needs, set up for a new run or loaded for a resume.
pub struct RunState {
    /// run.json.
    pub info: RunInfo,
    /// The placed template (world mm).
    pub template: Mesh,
    /// The model.
    pub model: AvatarModel,
    /// The optimizer.
    pub optim: ModuleOptimizer,
    /// Iterations completed.
    pub iteration: u64,
    /// The `nl-ts` first stage.
    pub teacher: Option<teacher::Teacher>,
}

/// Builds the checkpoint of the current state.
pub fn make_checkpoint(
    model: &AvatarModel,
    optim: &ModuleOptimizer,
    info: &RunInfo,
    iteration: u64,
    extra: Vec<(String, Vec<u8>)>,
) -> Result<Checkpoint> {
    let template: Vec<u8> = model
        .template
        .clone()
        .into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .map_err(|e| anyhow::anyhow!("template data: {e:?}"))?
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let model_bytes = model
        .clone()
        .into_record()
        .into_bytes()
        .map_err(|e| anyhow::anyhow!("serialising the model: {e}"))?;
    let optim_bytes = optim
        .into_bytes()
        .map_err(|e| anyhow::anyhow!("serialising the optimizer: {e}"))?;
    let mut blobs = vec![
        ("model".to_string(), model_bytes.to_vec()),
        ("optimizer".to_string(), optim_bytes.to_vec()),
        ("template".to_string(), template),
    ];
    blobs.extend(extra);
    Ok(Checkpoint {
        meta: CheckpointMeta {
            iteration,
            config: info.config.clone(),
            dataset: info.fingerprint.clone(),
            rng: RngState {
                algorithm: "chacha8, stream per iteration and per epoch".into(),
                seed: info.seed,
                next_iteration: iteration,
            },
            blobs: Vec::new(),
            created_by: CREATED_BY.into(),
        },
        blobs,
    })
}

/// Sets up a new run in `opts.out` (refusing one that holds a run).
fn new_run(opts: &FitOptions, ds: &Dataset, device: &Device) -> Result<RunState> {
    let out = &opts.out;
    if out.join(files::CHECKPOINT).exists() || out.join(files::RUN).exists() {
        bail!(
            "{} already holds a run; pass --resume to continue it, or choose another --out",
            out.display()
        );
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let preset = AvatarConfig::preset(&opts.preset)?;
    let (mesh, source) = init::template_mesh(ds, preset.n_mesh)?;
    let mut config = avatar_for(opts, ds, mesh.n_vertices())?;
    let all: Vec<String> = ds.rig().cameras.iter().map(|c| c.name.clone()).collect();
    let candidates = match &ds.manifest().split {
        Some(s) => s.train.clone(),
        None => all,
    };
    let encoder = data::encoder_cameras(ds.rig(), &candidates)?;
    let (train, held, split_source) = data::split_cameras(ds, &encoder);
    if train.is_empty() {
        bail!("dataset {}: no training cameras", ds.dir().display());
    }
    let front = ds.rig().camera(&encoder[0]).unwrap();
    let placed = init::place_template(ds, mesh, source, front)?;
    config.radiance_per_light = init::radiance_per_light(ds, &train)?;
    save_mesh(&placed.mesh, &out.join(files::TEMPLATE))?;
    let info = RunInfo {
        version: RUN_VERSION,
        preset: opts.preset.clone(),
        variant: opts.variant.name(),
        config: config.clone(),
        seed: opts.seed,
        dataset: ds.dir().to_path_buf(),
        fingerprint: data::fingerprint(ds)?,
        train_cameras: train,
        held_out_cameras: held,
        split_source,
        encoder_cameras: encoder,
        template: placed.fit.clone(),
        created_by: CREATED_BY.into(),
        two_stage: None,
    };
    let (info, teacher) = with_teacher(opts, info, ds, device)?;
    info.save(out)?;
    device.seed(opts.seed);
    let mc = AvatarModelConfig::from_avatar(&config, ds.rig().cameras.len())?;
    let tv = init::model_units(&placed.mesh, placed.origin, config.volradius_mm);
    let model = init_opacity(zero_pose_head(mc.init(device)), config.n_prim)
        .with_template(template_tensor(&tv, device));

    Ok(RunState {
        info,
        template: placed.mesh,
        model,
        optim: AdamConfig::new().init(),
        iteration: 0,
        teacher,
    })
}

/// A new run's `nl-ts` second stage: its teacher opened and checked
/// against the run and recorded in `info` (before anything is written, so
/// a bad teacher leaves no half-made run). Refuses `--teacher` /
/// `--env-dir` for other variants and `nl-ts` without a teacher.
fn with_teacher(
    opts: &FitOptions,
    mut info: RunInfo,
    ds: &Dataset,
    device: &Device,
) -> Result<(RunInfo, Option<teacher::Teacher>)> {
    if opts.variant != Variant::NlTs {
        if opts.teacher.is_some() || opts.env_dir.is_some() {
            bail!("--teacher and --env-dir are for --variant nl-ts only");
        }
        return Ok((info, None));
    }
    let Some(t) = &opts.teacher else {
        bail!(
            "--variant nl-ts trains its second stage from a first-stage run: pass --teacher RUN, a finished `travatar-train fit --variant ours` run on the same dataset"
        );
    };
    let env_dir = opts
        .env_dir
        .clone()
        .unwrap_or_else(teacher::default_env_dir);
    let stage = TwoStage::new(t, &env_dir)?;
    let loaded = teacher::Teacher::open(&stage, &info, ds, device)?;
    info.two_stage = Some(stage);
    Ok((info, Some(loaded)))
}

/// Loads the run in `opts.out` for a resume, refusing a dataset that differs.
fn resume_run(opts: &FitOptions, ds: &Dataset, device: &Device) -> Result<RunState> {
    let out = &opts.out;
    let info = RunInfo::load(out)?;
    let fp = data::fingerprint(ds)?;
    data::check_matches(
        &info.config,
        &info.fingerprint.cameras,
        ds,
        &format!("the run in {}", out.display()),
    )?;
    if fp != info.fingerprint {
        bail!(
            "dataset {} is not the one the run in {} was fitted on (fingerprint {} with {} frames, the run's is {} with {} frames); an exact resume needs the same data",
            ds.dir().display(),
            out.display(),
            fp.hash,
            fp.frames,
            info.fingerprint.hash,
            info.fingerprint.frames
        );
    }
    if let Some(lr) = opts.lr
        && lr != info.config.lr
    {
        bail!(
            "the run in {} trains with lr {}, not {lr}: an exact resume keeps the learning rate (leave --lr out)",
            out.display(),
            info.config.lr
        );
    }
    if info.preset != opts.preset || info.variant != opts.variant.name() {
        bail!(
            "the run in {} is preset {} variant {}, not {} {}: resume it with the same --preset and --variant",
            out.display(),
            info.preset,
            info.variant,
            opts.preset,
            opts.variant.name()
        );
    }
    let path = out.join(files::CHECKPOINT);
    let ckpt = Checkpoint::load(&path)?;
    if ckpt.meta.dataset != info.fingerprint || ckpt.meta.config != info.config {
        bail!(
            "{}: the checkpoint does not belong to the run described by {} (config or dataset differ)",
            path.display(),
            out.join(files::RUN).display()
        );
    }
    let (model, optim) = load_checkpoint(&ckpt, &info, device, &path)?;
    let template = load_gltf(&out.join(files::TEMPLATE))?;
    if opts.teacher.is_some() || opts.env_dir.is_some() {
        bail!(
            "--teacher and --env-dir start an nl-ts run; a resume uses the run's own (leave them out)"
        );
    }
    let teacher = match &info.two_stage {
        Some(stage) => Some(teacher::Teacher::open(stage, &info, ds, device)?),
        None => None,
    };
    Ok(RunState {
        info,
        template,
        model,
        optim,
        iteration: ckpt.meta.iteration,
        teacher,
    })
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
    let device = Device::flex().autodiff();
    let state = if opts.resume {
        resume_run(opts, &ds, &device)?
    } else {
        new_run(opts, &ds, &device)?
    };
    let RunState {
        info,
        template,
        mut model,
        mut optim,
        iteration,
        teacher,
    } = state;
    let mut objective = Objective::new(&info, &ds, &template, opts, &device)?.with_teacher(teacher);
    if let Some(extra) = opts
        .resume
        .then(|| Checkpoint::load(&opts.out.join(files::CHECKPOINT)))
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
    let mut sampler = sampler::Sampler::new(
        info.seed,
        ds.frames().len(),
        cams,
        info.config.batch_size,
        info.config.z_dim,
    );
    let total = opts.iters;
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
    // Appearance warm-up: only colours, calibration and background learn.
    let warm_ids: Vec<burn::module::ParamId> = [
        burn::module::list_param_ids(&model.appearance),
        burn::module::list_param_ids(&model.calibration),
        burn::module::list_param_ids(&model.background),
    ]
    .concat();
    let rays_per_it = (info.config.batch_size * info.config.rays_per_image) as f64;
    let t0 = Instant::now();
    let mut last = Vec::new();
    let mut it = iteration;
    let mut interrupted = false;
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
        let batch = sampler.batch(it);
        let (loss, mut row) = objective.loss(&model, &batch)?;
        let grads = if it < opts.warmup {
            let mut g = loss.backward();
            GradientsParams::from_params(&mut g, &model, &warm_ids)
        } else {
            GradientsParams::from_grads(loss.backward(), &model)
        };
        model = optim.step(lr, model, grads);
        if let Some(d) = objective.after_step(&model, &batch)?
            && names.last() == Some(&"discriminator")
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
    })
}

fn plot(out: &std::path::Path) -> Result<()> {
    let (h, rows) = log::read_csv(&out.join(files::LOSSES))?;
    log::plot(&h[1..], &rows, &out.join(files::PLOT))
}
