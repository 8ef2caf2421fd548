//! A run's training state: set up for a new run (template placed, config
//! from the preset and overrides, `nl-ts` teacher checked), loaded for an
//! exact resume, and saved as a checkpoint.

use anyhow::{Context, Result, bail};
use burn::module::Module;
use burn::optim::{AdamConfig, ModuleOptimizer};
use burn::prelude::*;
use travatar_core::config::{AvatarConfig, LossWeights};
use travatar_core::dataset::Dataset;
use travatar_core::mesh::{Mesh, load_gltf, save_mesh};
use travatar_core::primitives::{PrimitiveLayout, spacing_factors};

use super::model_init::{
    init_base_scale, init_opacity, materialised_on, template_tensor, zero_pose_head,
};
use super::objective::POSITIVITY_LIGHTS;
use super::teacher;
use super::{
    CREATED_BY, DEFAULT_BASE_SCALE, DEFAULT_ENCODER_CROP, DEFAULT_WARMUP, FitOptions, Variant, init,
};
use crate::checkpoint::{Checkpoint, CheckpointMeta, RngState};
use crate::data;
use crate::encoder_crop::{EncoderCrop, head_points};
use crate::model::{AvatarModel, AvatarModelConfig, BaseScale};
use crate::run::{
    AmbientFade, LrSchedule, RUN_VERSION, RaySampling, RunInfo, RunLock, ScheduleKind, TwoStage,
    files, load_checkpoint, remove_stale_temp_files,
};

fn avatar_for(opts: &FitOptions, ds: &Dataset, n_mesh: usize) -> Result<AvatarConfig> {
    let preset = AvatarConfig::preset(&opts.preset)?;
    let mut c = data::config_for(preset, ds, n_mesh);
    c.appearance = opts.variant.appearance();
    if let Some(lr) = opts.lr {
        c.lr = lr;
    }
    if let Some(res) = opts.encoder_res {
        c.encoder_res = res;
    }
    for w in &opts.weights {
        set_weight(&mut c.loss, w)?;
    }
    c.validate()?;
    Ok(c)
}

/// The ambient fade a new run asks for (`--ambient-fade`), checked.
fn ambient_fade(opts: &FitOptions, warmup: u64) -> Result<Option<AmbientFade>> {
    let f = opts.ambient_fade;
    if !(f.is_finite() && (0.0..=1.0).contains(&f)) {
        bail!("--ambient-fade {f}: expected a fraction of --iters in [0, 1] (0: keep the term)");
    }
    if f == 0.0 {
        return Ok(None);
    }
    let to = ((f * opts.iters as f64).round() as u64).max(warmup.saturating_add(1));
    Ok(Some(AmbientFade { from: warmup, to }))
}

/// The encoder crop a new run asks for (`--encoder-crop`): the head's
/// squares come from `placed` (the template on the first frame)
/// projected into the encoder cameras.
fn new_encoder_crop(
    opts: &FitOptions,
    ds: &Dataset,
    encoder: &[String; 3],
    placed: &init::PlacedTemplate,
) -> Result<EncoderCrop> {
    let camera = |name: &String| {
        ds.rig()
            .camera(name)
            .with_context(|| format!("encoder camera {name} is not in the rig"))
    };
    let cams = [
        camera(&encoder[0])?,
        camera(&encoder[1])?,
        camera(&encoder[2])?,
    ];
    // The template's +y in the world (the rotation is stored row major).
    let up = glam::DMat3::from_cols_array_2d(&placed.fit.rotation).transpose() * glam::DVec3::Y;
    let head = head_points(&placed.mesh, up);
    EncoderCrop::new(
        opts.encoder_crop.unwrap_or(DEFAULT_ENCODER_CROP),
        cams,
        &head,
    )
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
        "positivity" => &mut w.positivity,
        other => bail!(
            "--weight {spec:?}: unknown loss {other:?} (expected l1, vgg, gan, laplacian, prim_rt, volume, kld, pose or positivity)"
        ),
    };
    *slot = v;
    Ok(())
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
    /// The run folder's lock, held while the state lives.
    pub lock: RunLock,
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

/// Sets up a new run in `opts.out` (refusing one that holds a run), holding
/// the folder's lock ([`crate::run::lock`]) in the returned state until
/// it is dropped.
pub fn new_run(opts: &FitOptions, ds: &Dataset, device: &Device) -> Result<RunState> {
    let out = &opts.out;
    if out.join(files::CHECKPOINT).exists() || out.join(files::RUN).exists() {
        bail!(
            "{} already holds a run; pass --resume to continue it, or choose another --out",
            out.display()
        );
    }
    if out.exists() {
        remove_stale_temp_files(out)?;
        let mut entries =
            std::fs::read_dir(out).with_context(|| format!("reading {}", out.display()))?;
        // A lock (of a fit in progress or a stale one) is dealt with below.
        if let Some(first) =
            entries.find(|e| !e.as_ref().is_ok_and(|e| e.file_name() == files::LOCK))
        {
            let first = first.with_context(|| format!("reading {}", out.display()))?;
            bail!(
                "refusing to start a run in {}: the folder is not empty (it has {:?}) and is not a run (it has no {}), so its files could be overwritten; pass an empty or new folder as --out, or --resume for a run",
                out.display(),
                first.file_name(),
                files::RUN
            );
        }
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let lock = RunLock::acquire(out)?;
    // Under the lock: a fit that ended since the check above may have left a run.
    if out.join(files::RUN).exists() {
        bail!(
            "{} already holds a run; pass --resume to continue it, or choose another --out",
            out.display()
        );
    }
    let preset = AvatarConfig::preset(&opts.preset)?;
    if !(0.0..1.0).contains(&opts.ray_focus) {
        bail!(
            "--ray-focus {} is not a share in [0, 1) (0.8: four rays in five on the head)",
            opts.ray_focus
        );
    }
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
    let views_per_frame = opts.views_per_frame.unwrap_or(1);
    if !crate::run::valid_views_per_frame(views_per_frame, train.len()) {
        bail!(
            "--views-per-frame {views_per_frame}: expected 1 to {} (the dataset's training cameras)",
            train.len()
        );
    }
    let warmup = opts.warmup.unwrap_or(DEFAULT_WARMUP);
    let positivity_lights = opts.positivity_lights.unwrap_or(POSITIVITY_LIGHTS);
    if !crate::run::valid_positivity_lights(positivity_lights, config.n_lights) {
        bail!(
            "--positivity-lights {positivity_lights}: expected 1 to {} (the dataset's lights)",
            config.n_lights
        );
    }
    let front = ds.rig().camera(&encoder[0]).unwrap();
    let placed = init::place_template(ds, mesh, source, front)?;
    let encoder_crop = new_encoder_crop(opts, ds, &encoder, &placed)?;
    config.radiance_per_light = init::radiance_per_light(ds, &train)?;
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
        devices: Vec::new(),
        lr_schedule: match opts.lr_schedule {
            ScheduleKind::Constant => LrSchedule::Constant,
            ScheduleKind::Cosine => LrSchedule::cosine(opts.lr_decay_iters.unwrap_or(opts.iters)),
        },
        sampling: RaySampling::new(opts.ray_focus, opts.l1_rays),
        view_frame: opts.view_frame,
        base_scale: opts.base_scale.unwrap_or(DEFAULT_BASE_SCALE),
        views_per_frame,
        encoder_crop,
        warmup: Some(warmup),
        positivity_lights,
        ambient_fade: ambient_fade(opts, warmup)?,
    };
    let (info, teacher) = with_teacher(opts, info, ds, device)?;
    // The model before the run's files: a run that cannot start leaves none.
    let mc = AvatarModelConfig::from_avatar(&config, ds.rig().cameras.len())?;
    let tv = init::model_units(&placed.mesh, placed.origin, config.volradius_mm);
    let model = initial_model(&mc, &info, &placed.mesh, &tv, device)?;
    save_mesh(&placed.mesh, &out.join(files::TEMPLATE))?;
    info.save(out)?;

    Ok(RunState {
        info,
        template: placed.mesh,
        model,
        optim: AdamConfig::new().init(),
        iteration: 0,
        teacher,
        lock,
    })
}

/// A new run's model: initialised on the CPU (flex) from the run's seed,
/// then moved to `device`, so that a run starts from the same weights on
/// every device (each backend draws its own random numbers). The CPU's
/// random stream goes on to the GAN's discriminator
/// ([`Objective::new`](super::objective::Objective::new)). `mesh` is the
/// placed template and `template` its vertices in model units.
fn initial_model(
    mc: &AvatarModelConfig,
    info: &RunInfo,
    mesh: &Mesh,
    template: &[glam::Vec3],
    device: &Device,
) -> Result<AvatarModel> {
    let cpu = Device::flex().autodiff();
    cpu.seed(info.seed);
    let n_prim = info.config.n_prim;
    let mut model = init_opacity(zero_pose_head(mc.init(&cpu)), n_prim)
        .with_template(template_tensor(template, &cpu));
    if info.base_scale == BaseScale::Spacing {
        let layout = PrimitiveLayout::new(mesh, info.config.prim_grid())?;
        let factors = spacing_factors(&layout, template)?;
        model = init_base_scale(model, &factors)?;
    }
    Ok(materialised_on(model, device))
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

/// A run folder with `run.json` and `template.glb` but no checkpoint (the
/// fit was stopped before its first one): the model initialised as
/// [`new_run`] initialised it, at iteration 0, holding `lock`.
fn restart_run(
    opts: &FitOptions,
    ds: &Dataset,
    device: &Device,
    info: RunInfo,
    lock: RunLock,
) -> Result<RunState> {
    let out = &opts.out;
    let template_path = out.join(files::TEMPLATE);
    let template = load_gltf(&template_path).with_context(|| {
        format!(
            "{} has {} but no {}: restarting it from iteration 0 needs its template",
            out.display(),
            files::RUN,
            files::CHECKPOINT
        )
    })?;
    let teacher = match &info.two_stage {
        Some(stage) => Some(teacher::Teacher::open(stage, &info, ds, device)?),
        None => None,
    };
    let mc = AvatarModelConfig::from_avatar(&info.config, ds.rig().cameras.len())?;
    let origin = glam::DVec3::from_array(info.template.origin);
    let tv = init::model_units(&template, origin, info.config.volradius_mm);
    let model = initial_model(&mc, &info, &template, &tv, device)?;
    Ok(RunState {
        info,
        template,
        model,
        optim: AdamConfig::new().init(),
        iteration: 0,
        teacher,
        lock,
    })
}

/// Loads the run in `opts.out` for a resume, refusing a dataset that differs;
/// a run without a checkpoint yet starts again from iteration 0. Refuses a
/// run another fit holds the lock of ([`crate::run::lock`]); the returned
/// state holds it until dropped.
pub fn resume_run(opts: &FitOptions, ds: &Dataset, device: &Device) -> Result<RunState> {
    let out = &opts.out;
    let info = RunInfo::load(out)?;
    let lock = RunLock::acquire(out)?;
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
    if let Some(res) = opts.encoder_res
        && res != info.config.encoder_res
    {
        bail!(
            "the run in {} encodes {}-pixel views, not {res}: a resume keeps the model (leave --encoder-res out)",
            out.display(),
            info.config.encoder_res
        );
    }
    if let Some(k) = opts.encoder_crop
        && k != info.encoder_crop.kind()
    {
        bail!(
            "the run in {} cuts its encoder views as `{}`, not `{}`: a resume keeps the model (leave --encoder-crop out)",
            out.display(),
            info.encoder_crop.kind().name(),
            k.name()
        );
    }
    if let Some(b) = opts.base_scale
        && b != info.base_scale
    {
        bail!(
            "the run in {} started from the {} base scale, not {}: a resume keeps the model (leave --base-scale out)",
            out.display(),
            info.base_scale.name(),
            b.name()
        );
    }
    if let Some(v) = opts.views_per_frame
        && v != info.views_per_frame
    {
        bail!(
            "the run in {} renders {} views per decoded frame, not {v}: an exact resume keeps its batches (leave --views-per-frame out)",
            out.display(),
            info.views_per_frame
        );
    }
    if let (Some(w), Some(r)) = (opts.warmup, info.warmup)
        && w != r
    {
        bail!(
            "the run in {} warms up for {r} iterations, not {w}: an exact resume keeps its warm-up (leave --warmup out)",
            out.display()
        );
    }
    if let Some(n) = opts.positivity_lights
        && n != info.positivity_lights
    {
        bail!(
            "the run in {} draws {} positivity lights a step, not {n}: an exact resume keeps its loss (leave --positivity-lights out)",
            out.display(),
            info.positivity_lights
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
    if opts.teacher.is_some() || opts.env_dir.is_some() {
        bail!(
            "--teacher and --env-dir start an nl-ts run; a resume uses the run's own (leave them out)"
        );
    }
    remove_stale_temp_files(out)?;
    let path = out.join(files::CHECKPOINT);
    if !path.exists() {
        // Stopped before its first checkpoint: start the run over from
        // iteration 0 exactly as `new_run` did (same seed, same template).
        return restart_run(opts, ds, device, info, lock);
    }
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
        lock,
    })
}
