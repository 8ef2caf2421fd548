//! `travatar-train`: fits a relightable avatar to a dataset and evaluates it.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use clap::{Parser, Subcommand};
use travatar_train::device::TrainDevice;
use travatar_train::encoder_crop::CropKind;
use travatar_train::eval::sheet::{SheetOptions, write_sheet};
use travatar_train::eval::{EvalOptions, Subject, evaluate};
use travatar_train::export::run::{ExportOptions, export_run};
use travatar_train::expression::{ExpressionOptions, ExpressionSource, fit_expression};
use travatar_train::model::{BaseScale, ViewFrame};
use travatar_train::run::{L1Rays, ScheduleKind};

/// `fit --view-frame`.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum ViewFrameArg {
    /// The head's frame.
    Head,
    /// World axes.
    World,
}
use travatar_train::train::bench::{BenchOptions, bench, table};
use travatar_train::train::{FitOptions, Variant, fit};

#[derive(Parser)]
#[command(
    name = "travatar-train",
    version,
    about = "Trains and evaluates relightable volumetric head avatars (TRAvatar)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[expect(
    clippy::large_enum_variant,
    reason = "parsed once at start-up: `Fit`'s many options cost nothing there"
)]
#[derive(Subcommand)]
enum Command {
    /// Fits a model to a dataset; writes the run folder (run.json, template.glb,
    /// checkpoint.bin, losses.csv, losses.png, timing.csv, preview/).
    Fit {
        /// Dataset v1 folder.
        #[arg(long)]
        data: PathBuf,
        /// Model size: tiny, small or paper.
        #[arg(long, value_parser = ["tiny", "small", "paper"])]
        preset: String,
        /// Run folder (created; must not hold a run unless --resume).
        #[arg(long)]
        out: PathBuf,
        /// Total iterations of the run (a resume continues up to it).
        #[arg(long, default_value_t = 1000)]
        iters: u64,
        /// Adam learning rate (default: the preset's: 1e-4 as in the paper for
        /// paper and tiny, 1e-3 for small).
        #[arg(long)]
        lr: Option<f64>,
        /// Override a loss weight of the preset, NAME=VALUE (l1, vgg, gan,
        /// laplacian, prim_rt, volume, kld, pose, positivity); repeatable; new runs only.
        #[arg(long = "weight", value_name = "NAME=VALUE")]
        weights: Vec<String>,
        /// Iterations at the start of a new run in which only the appearance,
        /// colour calibration and background learn (geometry frozen; default
        /// 300; a resume keeps the run's).
        #[arg(long)]
        warmup: Option<u64>,
        /// Learning-rate schedule of a new run: cosine from --lr to a tenth of it
        /// over --iters, or constant (a resume keeps the run's).
        #[arg(long, value_enum, default_value_t = ScheduleKind::Cosine)]
        lr_schedule: ScheduleKind,
        /// The iterations the cosine schedule spans (default: --iters); a run
        /// fitted in parts that should equal one fit gives the final total.
        #[arg(long)]
        lr_decay_iters: Option<u64>,
        /// Share of a new run's rays drawn where the head is (the image against
        /// its plate, dilated; importance-weighted in L1); 0: uniform.
        #[arg(long, default_value_t = travatar_train::run::sampling::DEFAULT_FOCUS_FRACTION)]
        ray_focus: f32,
        /// Side of a new run's motion-encoder views in pixels (a power of two
        /// >= 8; default: the preset's, 64 for small)
        #[arg(long)]
        encoder_res: Option<usize>,
        /// Where a new run's motion-encoder views are cut: each image's centred
        /// square (`centre`) or a square around the head per encoder camera
        /// (`head`: the placed template's projection with a margin for its
        /// motion); default head.
        #[arg(long, value_enum)]
        encoder_crop: Option<CropKind>,
        /// A new run's primitive base scale: one for all (MVP's, `uniform`) or
        /// shared out by the anchors' spacing on the template (`spacing`);
        /// default uniform.
        #[arg(long, value_enum)]
        base_scale: Option<BaseScale>,
        /// The rays a new run's L1 compares: the sampled rays and the VGG/GAN
        /// patch's (all), or the sampled ones only.
        #[arg(long, value_enum, default_value_t = L1Rays::All)]
        l1_rays: L1Rays,
        /// Training cameras a new run renders per decoded frame: the encoder,
        /// mesh, transform and opacity decoders run once per frame, the
        /// appearance decoder per view (default 1; a step then has the
        /// preset's batch size in frames times this many images).
        #[arg(long)]
        views_per_frame: Option<usize>,
        /// The frame of a new run's view direction for the appearance decoder:
        /// the head's (as a package's view_dir, what the plugin gives) or
        /// world axes (runs before this option).
        #[arg(long, value_enum, default_value_t = ViewFrameArg::Head)]
        view_frame: ViewFrameArg,
        /// A new run fades the appearance decoder's ambient term from the end
        /// of --warmup to 0 at this fraction of --iters (0: keep the term, as
        /// runs before this option did).
        #[arg(long, default_value_t = 0.0)]
        ambient_fade: f64,
        /// Single lights a new run's positivity term (--weight positivity=W)
        /// draws a step (default 1; runs before this option drew 2).
        #[arg(long)]
        positivity_lights: Option<usize>,
        /// Continue the run in --out exactly where its checkpoint stopped.
        #[arg(long)]
        resume: bool,
        /// Skip a step whose decoded voxels, geometry or loss are not finite
        /// (NaN or infinite) instead of stopping the fit there.
        #[arg(long)]
        skip_non_finite: bool,
        /// ours, or one of the paper's ablation baselines.
        #[arg(long, value_enum, default_value_t = Variant::Ours)]
        variant: Variant,
        /// nl-ts: the first-stage run (a finished --variant ours run on the
        /// same dataset) whose renders under environment maps the second
        /// stage learns.
        #[arg(long, value_name = "RUN")]
        teacher: Option<PathBuf>,
        /// nl-ts: environment maps of the second stage (default: the
        /// shipped assets/env/train, none of them a test map).
        #[arg(long, value_name = "DIR")]
        env_dir: Option<PathBuf>,
        /// Seed of initialisation, data order, rays and noise.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Checkpoint every N iterations (also at the end and on Ctrl-C or SIGTERM; 0: only then).
        #[arg(long, default_value_t = 500)]
        checkpoint_every: u64,
        /// Write a preview PNG every N iterations (0: never).
        #[arg(long, default_value_t = 500)]
        preview_every: u64,
        /// Redraw losses.png every N iterations (0: only at the end).
        #[arg(long, default_value_t = 100)]
        plot_every: u64,
        /// VGG-16 weights (safetensors layout) for the perceptual loss; without it
        /// the VGG term is skipped.
        #[arg(long)]
        vgg: Option<PathBuf>,
        /// Side of the image patch per batch image for the VGG and GAN terms
        /// (default: from the image size, up to 64; 0: no patches).
        #[arg(long)]
        patch: Option<usize>,
        /// The device to compute on: cpu, wgpu or cuda[:N] (wgpu and cuda need
        /// a build with that feature).
        #[arg(long, default_value = "cpu")]
        device: TrainDevice,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Measures training steps on devices: steps/s, rays/s, peak memory and
    /// where a step's time goes (a Markdown table on stdout).
    Bench {
        /// Dataset v1 folder to train on (e.g. `travatar-capture synth --preset small`).
        #[arg(long)]
        data: PathBuf,
        /// Model size: tiny, small or paper (repeatable: one row each).
        #[arg(long = "preset", required = true, value_parser = ["tiny", "small", "paper"])]
        presets: Vec<String>,
        /// Device: cpu, wgpu or cuda[:N] (repeatable: one row each).
        #[arg(long = "device", default_value = "cpu")]
        devices: Vec<TrainDevice>,
        /// Timed steps (and as many profiled ones after them).
        #[arg(long, default_value_t = 10)]
        steps: u64,
        /// Untimed steps first (kernel compilation, caches).
        #[arg(long, default_value_t = 2)]
        warmup: u64,
        /// Training cameras rendered per decoded frame (`fit --views-per-frame`).
        #[arg(long, default_value_t = 1)]
        views_per_frame: usize,
    },
    /// Writes a run's avatar package (.travatar: decoders.onnx, manifest.json,
    /// template.glb, expression.onnx when `expression` was run).
    Export {
        /// Run folder written by `fit`.
        #[arg(long)]
        run: PathBuf,
        /// The package to write (a folder when the name has no extension).
        #[arg(long)]
        out: PathBuf,
        /// Dataset (default: the run's).
        #[arg(long)]
        data: Option<PathBuf>,
        /// Expression codes in the package's bank, spread over the frames.
        #[arg(long, default_value_t = 16)]
        bank: usize,
        /// The device to compute on: cpu, wgpu or cuda[:N] (wgpu and cuda need
        /// a build with that feature).
        #[arg(long, default_value = "cpu")]
        device: TrainDevice,
    },
    /// Fits the blendshapes -> z MLP of a run (ARKit's 52 names) and adds it
    /// to the run folder; prints the held-out error as JSON.
    Expression {
        /// Run folder written by `fit`.
        #[arg(long)]
        run: PathBuf,
        /// Dataset with blendshapes.csv (or, with --source tracker, images of
        /// the face at --camera).
        #[arg(long)]
        data: PathBuf,
        /// What reads the weights: the dataset's blendshapes.csv, or the face
        /// tracker on the capture's frontal camera (then drive the avatar
        /// with the same tracker: a webcam, a video).
        #[arg(long, default_value = "blendshapes", value_parser = ["blendshapes", "tracker"])]
        source: String,
        /// The tracker's camera (default: the run's frontal encoder camera).
        #[arg(long, value_name = "NAME")]
        camera: Option<String>,
        /// The tracker's neutral face where the capture has no `neutral`
        /// segment: its first N tracked frames.
        #[arg(long, value_name = "N", default_value_t = 30)]
        neutral_frames: usize,
        /// Hidden width of the 3-layer MLP.
        #[arg(long, default_value_t = 128)]
        hidden: usize,
        /// Full-batch Adam steps.
        #[arg(long, default_value_t = 2000)]
        steps: usize,
        /// Adam learning rate.
        #[arg(long, default_value_t = 1e-3)]
        lr: f64,
        /// Seed of the initialisation.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// The device to compute on: cpu, wgpu or cuda[:N] (wgpu and cuda need
        /// a build with that feature).
        #[arg(long, default_value = "cpu")]
        device: TrainDevice,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Writes a contact sheet of held-out test frames at one camera: ground truth
    /// beside each package's render, a row per environment map (sRGB PNG).
    Sheet {
        /// Dataset v1 folder with test frames.
        #[arg(long)]
        data: PathBuf,
        /// A package to render (repeatable: one column each, in order).
        #[arg(long = "package", required = true)]
        packages: Vec<PathBuf>,
        /// The camera (default: the front camera fit would choose).
        #[arg(long)]
        camera: Option<String>,
        /// The first this many held-out expressions.
        #[arg(long, default_value_t = 3)]
        expressions: usize,
        /// ONNX Runtime intra-op threads.
        #[arg(long, default_value_t = 2)]
        threads: usize,
        /// The PNG to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// Writes the package of an untrained model (the preset's sizes, random
    /// weights, a procedural head, the rig's lights): the paper-size model
    /// for benchmarks of decoding and playback, without training.
    Untrained {
        /// Model size: tiny, small or paper.
        #[arg(long, default_value = "paper")]
        preset: String,
        /// The light stage whose lights the package takes.
        #[arg(long, default_value = "assets/rigs/lightstage-356.json")]
        rig: PathBuf,
        /// Seed of the random initialisation.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// The package to write (`.travatar`).
        #[arg(long)]
        out: PathBuf,
    },
    /// Evaluates a run or an exported package: prints JSON with whole-image and
    /// foreground mae, psnr, ssim per split (novel_view on held-out cameras,
    /// train_view, relight under the test frames' environment maps).
    #[command(group(clap::ArgGroup::new("subject").required(true).args(["run", "package"])))]
    Eval {
        /// Run folder written by `fit`.
        #[arg(long)]
        run: Option<PathBuf>,
        /// An exported package (`.travatar`), decoded by ONNX Runtime
        /// (ORT_DYLIB_PATH), driven by its expression.onnx from the dataset's
        /// blendshape weights and placed by the dataset's head poses.
        #[arg(long)]
        package: Option<PathBuf>,
        /// With --run: score the run as its exported package is scored (z from
        /// the run's expression model, the dataset's head poses, no colour
        /// calibration), to compare with `eval --package`.
        #[arg(long, requires = "run")]
        as_package: bool,
        /// Dataset v1 folder (the run's, or another capture of the same rig).
        #[arg(long)]
        data: PathBuf,
        /// At most this many frames for the view splits, spread over the capture.
        #[arg(long, default_value_t = 8)]
        max_frames: usize,
        /// ONNX Runtime intra-op threads (--package).
        #[arg(long, default_value_t = 2)]
        threads: usize,
        /// The device to compute on: cpu, wgpu or cuda[:N] (wgpu and cuda need
        /// a build with that feature).
        #[arg(long, default_value = "cpu")]
        device: TrainDevice,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
}

fn run() -> anyhow::Result<i32> {
    let cli = Cli::parse();
    match cli.command {
        Command::Fit {
            data,
            preset,
            out,
            iters,
            lr,
            weights,
            warmup,
            lr_schedule,
            lr_decay_iters,
            ambient_fade,
            positivity_lights,
            ray_focus,
            encoder_res,
            encoder_crop,
            base_scale,
            l1_rays,
            views_per_frame,
            view_frame,
            resume,
            skip_non_finite,
            variant,
            teacher,
            env_dir,
            seed,
            checkpoint_every,
            preview_every,
            plot_every,
            vgg,
            patch,
            device,
            quiet,
        } => {
            let stop = Arc::new(AtomicBool::new(false));
            let s = stop.clone();
            // Ctrl-C, SIGTERM and SIGHUP (ctrlc's `termination` feature)
            // all stop the fit after the current iteration, with a checkpoint.
            ctrlc::set_handler(move || {
                if s.swap(true, Ordering::SeqCst) {
                    eprintln!("second interrupt: exiting without a checkpoint");
                    std::process::exit(130);
                }
                eprintln!(
                    "interrupt or termination signal: finishing the iteration and writing a checkpoint (Ctrl-C again to abort)"
                );
            })?;
            let patch = match patch {
                Some(p) => p,
                None => travatar_train::train::objective::default_patch_of(
                    &travatar_core::dataset::Dataset::open(&data)?,
                ),
            };
            let opts = FitOptions {
                data,
                preset,
                out: out.clone(),
                iters,
                lr,
                weights,
                warmup,
                lr_schedule,
                lr_decay_iters,
                ambient_fade,
                positivity_lights,
                ray_focus,
                encoder_res,
                encoder_crop,
                base_scale,
                l1_rays,
                views_per_frame,
                view_frame: match view_frame {
                    ViewFrameArg::Head => ViewFrame::Head,
                    ViewFrameArg::World => ViewFrame::World,
                },
                resume,
                variant,
                teacher,
                env_dir,
                seed,
                checkpoint_every,
                preview_every,
                plot_every,
                progress: !quiet,
                vgg,
                patch,
                skip_non_finite,
                stop,
                device,
            };
            let r = fit(&opts)?;
            let done = r.end - r.start;
            eprintln!(
                "{} iterations {}..{} in {:.1} s ({:.3} s/iteration){}; run in {}",
                done,
                r.start,
                r.end,
                r.seconds,
                r.seconds / done.max(1) as f64,
                if r.interrupted {
                    ", interrupted: checkpoint written"
                } else {
                    ""
                },
                out.display()
            );
            if r.skipped > 0 {
                eprintln!(
                    "{} steps skipped: their decoded tensors or loss were not finite",
                    r.skipped
                );
            }
            Ok(if r.interrupted { 130 } else { 0 })
        }
        Command::Bench {
            data,
            presets,
            devices,
            steps,
            warmup,
            views_per_frame,
        } => {
            let mut reports = Vec::new();
            for preset in &presets {
                for device in &devices {
                    eprintln!(
                        "bench: {preset} on {device} ({warmup} untimed, {steps} timed, {steps} profiled steps)"
                    );
                    reports.push(bench(&BenchOptions {
                        data: data.clone(),
                        preset: preset.clone(),
                        device: *device,
                        steps,
                        warmup,
                        views_per_frame,
                    })?);
                }
            }
            print!("{}", table(&reports));
            Ok(0)
        }
        Command::Eval {
            run,
            package,
            as_package,
            data,
            max_frames,
            threads,
            device,
            quiet,
        } => {
            let subject = match (run, package) {
                (Some(run), _) => Subject::Run { run, as_package },
                (None, Some(p)) => Subject::Package(p),
                (None, None) => anyhow::bail!("eval needs --run RUN or --package AVATAR.travatar"),
            };
            let v = evaluate(&EvalOptions {
                subject,
                data,
                max_frames,
                threads,
                progress: !quiet,
                device,
            })?;
            println!("{}", serde_json::to_string_pretty(&v)?);
            Ok(0)
        }
        Command::Sheet {
            data,
            packages,
            camera,
            expressions,
            threads,
            out,
        } => {
            let (w, h) = write_sheet(&SheetOptions {
                data,
                packages,
                camera,
                expressions,
                threads,
                out: out.clone(),
            })?;
            eprintln!("sheet {w}x{h} -> {}", out.display());
            Ok(0)
        }
        Command::Untrained {
            preset,
            rig,
            seed,
            out,
        } => {
            let config = travatar_core::config::AvatarConfig::preset(&preset)?;
            let rig = travatar_core::rig::Rig::load(&rig)?;
            let t0 = std::time::Instant::now();
            let p = travatar_train::export::untrained::export_untrained(&config, &rig, seed, &out)?;
            eprintln!(
                "wrote {} ({} primitives, {} lights, untrained) in {:.1} s",
                out.display(),
                p.manifest.config.n_prim,
                p.manifest.config.n_lights,
                t0.elapsed().as_secs_f64()
            );
            Ok(0)
        }
        Command::Export {
            run,
            out,
            data,
            bank,
            device,
        } => {
            let p = export_run(&ExportOptions {
                run,
                data,
                out: out.clone(),
                bank,
                device,
            })?;
            eprintln!(
                "wrote {} ({} expression codes{})",
                out.display(),
                p.manifest.expression_bank.len(),
                if p.manifest.expression.is_some() {
                    ", expression.onnx"
                } else {
                    ""
                }
            );
            Ok(0)
        }
        Command::Expression {
            run,
            data,
            source,
            camera,
            neutral_frames,
            hidden,
            steps,
            lr,
            seed,
            device,
            quiet,
        } => {
            let r = fit_expression(&ExpressionOptions {
                run,
                data,
                source: if source == "tracker" {
                    ExpressionSource::Tracker
                } else {
                    ExpressionSource::Blendshapes
                },
                camera,
                neutral_frames,
                hidden,
                steps,
                lr,
                seed,
                progress: !quiet,
                device,
            })?;
            println!("{}", serde_json::to_string_pretty(&r)?);
            Ok(0)
        }
    }
}

fn main() {
    // burn puts an optimizer checkpoint's state on its default device (the
    // first GPU backend compiled in) until the next step moves it to the
    // parameters' device; pinned to the host, a CPU run of a GPU build
    // never opens a GPU, nor fails where none exists. Every other tensor
    // names its device.
    if std::env::var_os("BURN_DEVICE").is_none() {
        // SAFETY: the first thing the program does, before any other thread
        // exists or any library reads the environment.
        #[allow(unsafe_code, reason = "set_var before any thread exists")]
        unsafe {
            std::env::set_var("BURN_DEVICE", "flex")
        };
    }
    match run() {
        Ok(code) => std::process::exit(code),
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::exit(2);
        }
    }
}
