//! A whole synthetic capture, written as a dataset v1 folder through
//! [`DatasetWriter`]: the schedule a stage would play (the core
//! [`Planner`]) or environment playback ([`TrainLight`]), the performance, gains, every camera's image and
//! background plate per frame, ground truth (blendshapes, head poses, the
//! template) and held-out test frames under environment maps.

use super::blendshapes::NAMES;
use super::performance::{Act, Rng, performance, test_expressions};
use super::preset::{SynthConfig, TrainLight};
use super::preview;
use super::stage::{Shot, Stage, white};
use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;
use travatar_core::dataset::{
    Backgrounds, Blendshapes, DatasetMeta, DatasetWriter, FrameRecord, Lighting, RgbLight,
    TestFrameRecord,
};
use travatar_core::envmap::bank::YAWS;
use travatar_core::envmap::{CellMode, CellTable, EnvLightBank, EnvMap, LightVector};
use travatar_core::pattern::{CAPTURE_FPS, Frame, Neighbours, PlanParams, plan_schedule};

/// The brightest sampled value of a camera maps to this fraction of full
/// scale (headroom for highlights of frames that were not sampled).
pub const GAIN_HEADROOM: f32 = 0.8;
/// Training frames sampled to choose the gains.
pub const GAIN_SAMPLES: usize = 16;

/// Extra outputs of a run.
#[derive(Clone, Debug, Default)]
pub struct Options {
    /// Show a progress bar (frames/s and ETA).
    pub progress: bool,
    /// Write an sRGB contact sheet of one frame from every camera here.
    pub contact_sheet: Option<PathBuf>,
    /// The frame of the contact sheet (default: the middle of the capture).
    pub contact_frame: Option<usize>,
}

/// What a run made.
#[derive(Clone, Debug)]
pub struct Summary {
    /// Training frames.
    pub frames: usize,
    /// Test frames (held-out expressions x environment maps).
    pub test_frames: usize,
    /// Cameras.
    pub cameras: usize,
    /// Gain per camera.
    pub gains: BTreeMap<String, f32>,
    /// Image samples that clipped at full scale, of `samples`.
    pub clipped: u64,
    /// Image samples written (images and backgrounds).
    pub samples: u64,
    /// Wall-clock seconds.
    pub seconds: f64,
    /// Vertices of the template.
    pub vertices: usize,
}

/// One environment's light vector per channel, scaled so that its mean
/// total intensity equals `total`.
fn env_light(stage: &Stage, path: &Path, total: f32) -> Result<(LightVector, f32)> {
    let (map, _) = EnvMap::load(path).with_context(|| {
        format!(
            "cannot read the environment map {} (pass --env-dir with studio.exr, sunset.exr and forest.exr)",
            path.display()
        )
    })?;
    let table = CellTable::build(
        &stage.rig.light_directions(),
        map.width,
        map.height,
        CellMode::Sphere,
        0.0,
    )?;
    let lv = table.convert(&map, 0.0)?;
    let sum: f32 = (0..3)
        .map(|c| lv.channel(c).iter().sum::<f32>())
        .sum::<f32>()
        / 3.0;
    let s = if sum > 0.0 { total / sum } else { 1.0 };
    let scale = |v: &[f32]| v.iter().map(|x| x * s).collect::<Vec<f32>>();
    Ok((
        LightVector {
            r: scale(&lv.r),
            g: scale(&lv.g),
            b: scale(&lv.b),
        },
        s,
    ))
}

/// The training frames' light vectors and the provenance note on them.
struct TrainLights {
    lights: Vec<Vec<f32>>,
    note: String,
}

/// The light of every training frame: the group patterns of `schedule`,
/// or for [`TrainLight::Env`] a map of the bank per frame (drawn with the
/// capture's seed), scaled to `total` and clipped at full power. The
/// cameras' gains stay those of the group patterns, so the test frames of
/// both kinds of capture are the same images.
fn train_lights(
    config: &SynthConfig,
    stage: &Stage,
    schedule: &[Frame],
    total: f32,
) -> Result<TrainLights> {
    let TrainLight::Env { dir } = &config.train_light else {
        return Ok(TrainLights {
            lights: schedule.iter().map(|f| f.light.clone()).collect(),
            note: "training light: the group-light patterns (travatar-capture plan)".into(),
        });
    };
    let bank = EnvLightBank::load_dir(dir, &stage.rig.light_directions(), YAWS)
        .with_context(|| format!("the training environments in {}", dir.display()))?;
    let mut rng = Rng::new(config.seed, 0xe17);
    let (mut kept, mut all) = (0.0f64, 0.0f64);
    let lights = schedule
        .iter()
        .map(|_| {
            let l = bank.scaled(rng.below(bank.len()), total);
            all += l.iter().map(|&v| v as f64).sum::<f64>();
            let l: Vec<f32> = l.into_iter().map(|v| v.min(1.0)).collect();
            kept += l.iter().map(|&v| v as f64).sum::<f64>();
            l
        })
        .collect();
    Ok(TrainLights {
        lights,
        note: format!(
            "training light: the stage playing back environment maps ({}; each at {YAWS} yaws, one drawn per frame), grey luminance of the cell means scaled to a group frame's total {total:.3} and clipped at a unit's full power 1.0 ({:.1}% of the light lost to clipping); camera gains from the group patterns",
            bank.maps().join(", "),
            100.0 * (1.0 - kept / all.max(1e-12))
        ),
    })
}

/// The brightest sample of each camera over `shots`.
fn brightest(shots: &[Shot], n_cameras: usize) -> Vec<f32> {
    (0..n_cameras)
        .map(|k| {
            shots
                .iter()
                .flat_map(|s| s.images[k].data.iter().chain(&s.backgrounds[k].data))
                .fold(0.0f32, |m, &v| m.max(v))
        })
        .collect()
}

/// `x` rounded to three significant digits.
fn round3(x: f32) -> f32 {
    if x <= 0.0 || !x.is_finite() {
        return 1.0;
    }
    let e = 10f32.powi(2 - x.log10().floor() as i32);
    (x * e).round() / e
}

/// A test frame: a held-out expression under one environment.
struct TestShot<'a> {
    act: &'a Act,
    env: &'a str,
    light: &'a LightVector,
}

/// Runs the synthetic capture of `config` into the dataset folder `out`.
pub fn synthesise(config: &SynthConfig, out: &Path, options: &Options) -> Result<Summary> {
    let start = Instant::now();
    let stage = Stage::new(config)?;
    let neighbours = Neighbours::new(&stage.rig)?;
    let schedule: Vec<Frame> = plan_schedule(
        &neighbours,
        PlanParams {
            seed: config.seed,
            ..PlanParams::new(config.frames)
        },
    )?;
    let acts = performance(config.frames, CAPTURE_FPS, config.seed);
    let tests = test_expressions(config.test_expressions, &acts, config.seed);
    let group_total: f32 = schedule[0].light.iter().sum();
    let train = train_lights(config, &stage, &schedule, group_total)?;
    let mut envs = Vec::new();
    for (name, path) in &config.env_maps {
        let (lv, s) = env_light(&stage, path, group_total)?;
        envs.push((name.clone(), lv, s));
    }
    let test_shots: Vec<TestShot> = tests
        .iter()
        .flat_map(|act| {
            envs.iter().map(move |(name, lv, _)| TestShot {
                act,
                env: name,
                light: lv,
            })
        })
        .collect();

    // Gains from a sample of training frames and every test frame.
    let n_cam = stage.rig.cameras.len();
    let sample: Vec<usize> = (0..GAIN_SAMPLES.min(config.frames))
        .map(|k| k * config.frames / GAIN_SAMPLES.min(config.frames))
        .collect();
    let mut shots: Vec<Shot> = sample
        .par_iter()
        .map(|&i| {
            let posed = stage.pose(&acts[i].weights, &acts[i].pose);
            stage.shoot(&posed, &white(&schedule[i].light))
        })
        .collect();
    shots.par_extend(test_shots.par_iter().map(|t| {
        let posed = stage.pose(&t.act.weights, &t.act.pose);
        stage.shoot(&posed, t.light)
    }));
    let gains: Vec<f32> = brightest(&shots, n_cam)
        .into_iter()
        .map(|m| {
            if m > 0.0 {
                round3(GAIN_HEADROOM / m)
            } else {
                1.0
            }
        })
        .collect();
    drop(shots);
    let gain_map: BTreeMap<String, f32> = stage
        .rig
        .cameras
        .iter()
        .zip(&gains)
        .map(|(c, &g)| (c.name.clone(), g))
        .collect();

    let mut meta = DatasetMeta::new("synthetic");
    meta.gain = gain_map.clone();
    meta.lighting = Lighting::Varying;
    meta.backgrounds = Backgrounds::PerFrame;
    meta.provenance.created_by = concat!("travatar-capture ", env!("CARGO_PKG_VERSION")).into();
    let env_flag = match &config.train_light {
        TrainLight::Groups => String::new(),
        TrainLight::Env { .. } => " --train-light env".into(),
    };
    meta.provenance.origin = Some(
        format!(
            "travatar-capture synth --preset {:?} --seed {}{env_flag}",
            config.preset, config.seed
        )
        .to_lowercase(),
    );
    meta.provenance.notes = vec![
        format!(
            "subject: procedural head-and-neck bust, {} vertices, {} ARKit-named blendshapes; blendshapes.csv and head_pose are ground truth",
            stage.template.n_vertices(),
            NAMES.len()
        ),
        "reflectance: Lambert + normalised Blinn-Phong, textured albedo and specular, shadow rays per vertex and light; images exactly linear in the light vector before quantisation".into(),
        format!(
            "cameras: the stage's, scaled to {} px on the long side keeping the field of view; {}x{} supersampling; monochrome cameras store Rec. 709 luminance",
            config.long_side, stage.supersample, stage.supersample
        ),
        format!(
            "gain: per camera {GAIN_HEADROOM} of full scale at the brightest sample of {} training frames and all test frames",
            sample.len()
        ),
        format!(
            "test frames: {} held-out expressions under {}; light = cell means of the map (sphere cells) times a scale matching a group frame's total intensity ({})",
            tests.len(),
            envs.iter().map(|e| e.0.as_str()).collect::<Vec<_>>().join(", "),
            envs.iter().map(|e| format!("{} x{:.4}", e.0, e.2)).collect::<Vec<_>>().join(", ")
        ),
        "background: a grey diffuse wall (sphere of radius 1700 mm) lit by the lights, per frame".into(),
    ];
    meta.provenance.notes.push(train.note.clone());
    let mut writer = DatasetWriter::create(out, &stage.rig, meta)?;
    writer.write_template(&stage.template)?;
    for (i, (f, a)) in schedule.iter().zip(&acts).enumerate() {
        writer.write_frame(FrameRecord {
            index: i as u64,
            time: f.time,
            segment: a.segment.clone(),
            light: train.lights[i].clone(),
            head_pose: Some(a.pose.record()),
        })?;
    }
    writer.set_blendshapes(Blendshapes {
        names: NAMES.iter().map(|s| s.to_string()).collect(),
        rows: acts
            .iter()
            .enumerate()
            .map(|(i, a)| (i as u64, a.weights.clone()))
            .collect(),
    })?;
    for (i, t) in test_shots.iter().enumerate() {
        writer.write_test_frame(TestFrameRecord {
            index: i as u64,
            segment: t.act.segment.clone(),
            env: t.env.to_string(),
            light: RgbLight {
                r: t.light.r.clone(),
                g: t.light.g.clone(),
                b: t.light.b.clone(),
            },
            head_pose: Some(t.act.pose.record()),
            blendshapes: Some(t.act.weights.clone()),
        })?;
    }

    let total = (config.frames + test_shots.len()) as u64;
    let bar = if options.progress {
        let b = ProgressBar::new(total);
        b.set_style(
            ProgressStyle::with_template(
                "{spinner} [{elapsed_precise}] {wide_bar} {pos}/{len} frames, {per_sec}, ETA {eta}",
            )
            .expect("a valid template"),
        );
        b
    } else {
        ProgressBar::hidden()
    };
    let clipped = AtomicU64::new(0);
    let samples = AtomicU64::new(0);
    let count = |shot: &Shot| {
        let (mut c, mut n) = (0u64, 0u64);
        for (k, g) in gains.iter().enumerate() {
            for img in [&shot.images[k], &shot.backgrounds[k]] {
                n += img.data.len() as u64;
                c += img.data.iter().filter(|&&v| v * g > 1.0).count() as u64;
            }
        }
        clipped.fetch_add(c, Ordering::Relaxed);
        samples.fetch_add(n, Ordering::Relaxed);
    };
    let writer_ref = &writer;
    (0..config.frames)
        .into_par_iter()
        .try_for_each(|i| -> Result<()> {
            let posed = stage.pose(&acts[i].weights, &acts[i].pose);
            let shot = stage.shoot(&posed, &white(&train.lights[i]));
            count(&shot);
            for (k, cam) in stage.rig.cameras.iter().enumerate() {
                writer_ref.write_image(&cam.name, i as u64, &shot.images[k])?;
                writer_ref.write_background(&cam.name, i as u64, &shot.backgrounds[k])?;
            }
            bar.inc(1);
            Ok(())
        })?;
    test_shots
        .par_iter()
        .enumerate()
        .try_for_each(|(i, t)| -> Result<()> {
            let posed = stage.pose(&t.act.weights, &t.act.pose);
            let shot = stage.shoot(&posed, t.light);
            count(&shot);
            for (k, cam) in stage.rig.cameras.iter().enumerate() {
                writer_ref.write_test_image(&cam.name, i as u64, &shot.images[k])?;
                writer_ref.write_test_background(&cam.name, i as u64, &shot.backgrounds[k])?;
                writer_ref.write_test_mask(&cam.name, i as u64, &shot.coverage[k])?;
                writer_ref.write_test_regions(&cam.name, i as u64, &shot.regions[k])?;
            }
            bar.inc(1);
            Ok(())
        })?;
    bar.finish_and_clear();
    writer.finish()?;

    if let Some(path) = &options.contact_sheet {
        let i = options
            .contact_frame
            .unwrap_or(config.frames / 2)
            .min(config.frames - 1);
        let posed = stage.pose(&acts[i].weights, &acts[i].pose);
        let shot = stage.shoot(&posed, &white(&train.lights[i]));
        let front = 0;
        let extra: Vec<_> = test_shots
            .iter()
            .take(envs.len())
            .map(|t| {
                let posed = stage.pose(&t.act.weights, &t.act.pose);
                stage.shoot(&posed, t.light).images.swap_remove(front)
            })
            .collect();
        let mut tiles: Vec<(&travatar_core::imageio::LinearImage, f32)> =
            shot.images.iter().zip(gains.iter().copied()).collect();
        tiles.extend(extra.iter().map(|im| (im, gains[front])));
        preview::contact_sheet(&tiles, 6, path)?;
    }
    Ok(Summary {
        frames: config.frames,
        test_frames: test_shots.len(),
        cameras: n_cam,
        gains: gain_map,
        clipped: clipped.into_inner(),
        samples: samples.into_inner(),
        seconds: start.elapsed().as_secs_f64(),
        vertices: stage.template.n_vertices(),
    })
}
