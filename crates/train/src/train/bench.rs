//! `travatar-train bench`: a training step's speed and memory on a device,
//! and where its time goes.
//!
//! The bench runs the trainer itself ([`fit`]) in a temporary run folder on a
//! given dataset: `warmup` untimed steps (a GPU compiles its kernels there),
//! then `steps` timed steps resumed from that checkpoint (steps/s and rays/s
//! from the run's own `timing.csv`), then `steps` more with
//! [`crate::profile`] recording, which waits for the device around every
//! phase so that asynchronous work is charged to the phase that queued it
//! (these steps run a little slower than the timed ones; their split is what
//! they are for). Peak memory is the device allocator's reserved bytes on a
//! cubecl device (its pools keep what they reached), the process's peak
//! resident set (`VmHWM`) on the CPU.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::{Context, Result, bail};

use super::objective::default_patch_of;
use super::{FitOptions, Variant, fit};
use crate::device::TrainDevice;
use crate::model::ViewFrame;
use crate::profile::Recording;
use crate::run::{L1Rays, ScheduleKind, files, sampling};

/// `travatar-train bench` options.
#[derive(Clone, Debug)]
pub struct BenchOptions {
    /// Dataset v1 folder the steps train on.
    pub data: PathBuf,
    /// Model size: tiny, small or paper.
    pub preset: String,
    /// The device.
    pub device: TrainDevice,
    /// Timed steps (and as many profiled ones).
    pub steps: u64,
    /// Untimed steps first.
    pub warmup: u64,
    /// Training cameras rendered per decoded frame (`fit --views-per-frame`).
    pub views_per_frame: usize,
}

/// One bench's figures.
#[derive(Clone, Debug, serde::Serialize)]
pub struct BenchReport {
    /// `--device`.
    pub device: String,
    /// The adapter or card, where the backend names it.
    pub adapter: Option<String>,
    /// The preset.
    pub preset: String,
    /// Training cameras rendered per decoded frame.
    pub views_per_frame: usize,
    /// Timed steps.
    pub steps: u64,
    /// Timed steps per second.
    pub steps_per_s: f64,
    /// Rays marched per second in the timed steps.
    pub rays_per_s: f64,
    /// Peak memory in bytes and what it measures.
    pub peak_memory: Option<(u64, &'static str)>,
    /// Milliseconds per profiled step, by phase.
    pub phases_ms: BTreeMap<String, f64>,
}

/// The phases of the table, in a step's order.
pub const PHASES: [&str; 8] = [
    "data",
    "decoders forward",
    "march forward",
    "loss terms",
    "march backward",
    "decoders backward",
    "optimizer",
    "discriminator",
];

/// Runs the bench (see the module docs).
pub fn bench(opts: &BenchOptions) -> Result<BenchReport> {
    if opts.steps == 0 {
        bail!("--steps must be at least 1");
    }
    let ds = travatar_core::dataset::Dataset::open(&opts.data)
        .with_context(|| format!("opening the dataset {}", opts.data.display()))?;
    let patch = default_patch_of(&ds);
    let out = std::env::temp_dir().join(format!(
        "travatar-bench-{}-{}-{}",
        std::process::id(),
        opts.preset,
        opts.device.to_string().replace(':', "")
    ));
    let _ = std::fs::remove_dir_all(&out);
    let run = |iters: u64, resume: bool| {
        fit(&FitOptions {
            data: opts.data.clone(),
            preset: opts.preset.clone(),
            out: out.clone(),
            iters,
            lr: None,
            weights: Vec::new(),
            warmup: Some(0),
            lr_schedule: ScheduleKind::Constant,
            lr_decay_iters: None,
            ambient_fade: 0.0,
            ray_focus: sampling::DEFAULT_FOCUS_FRACTION,
            encoder_res: None,
            encoder_crop: None,
            base_scale: None,
            l1_rays: L1Rays::All,
            views_per_frame: Some(opts.views_per_frame),
            positivity_lights: None,
            view_frame: ViewFrame::Head,
            resume,
            teacher: None,
            env_dir: None,
            variant: Variant::Ours,
            seed: 0,
            checkpoint_every: 0,
            preview_every: 0,
            plot_every: 0,
            progress: false,
            vgg: None,
            patch,
            skip_non_finite: false,
            stop: Arc::new(AtomicBool::new(false)),
            device: opts.device,
        })
    };
    let result = (|| {
        let w = opts.warmup.max(1);
        run(w, false)?;
        run(w + opts.steps, true)?;
        let secs = step_seconds(&out, w, w + opts.steps)?;
        let recording = Recording::start();
        run(w + 2 * opts.steps, true)?;
        let phases = recording.seconds();
        drop(recording);
        let info = crate::run::RunInfo::load(&out)?;
        let rays = (info.images_per_step() * info.config.rays_per_image) as f64;
        let per_step = |name: &str| phases.get(name).copied().unwrap_or(0.0);
        let n = opts.steps as f64;
        let mut ms = BTreeMap::new();
        let forward_rest = per_step("step forward")
            - per_step("data")
            - per_step("decoders forward")
            - per_step("march forward");
        for (name, s) in [
            ("data", per_step("data")),
            ("decoders forward", per_step("decoders forward")),
            ("march forward", per_step("march forward")),
            ("loss terms", forward_rest),
            ("march backward", per_step("march backward")),
            (
                "decoders backward",
                per_step("backward") - per_step("march backward"),
            ),
            ("optimizer", per_step("optimizer")),
            ("discriminator", per_step("discriminator")),
        ] {
            ms.insert(name.to_string(), 1e3 * s.max(0.0) / n);
        }
        let device = opts.device.open()?;
        Ok(BenchReport {
            device: opts.device.to_string(),
            adapter: adapter_name(&device),
            preset: opts.preset.clone(),
            views_per_frame: info.views_per_frame,
            steps: opts.steps,
            steps_per_s: n / secs,
            rays_per_s: rays * n / secs,
            peak_memory: peak_memory(&device),
            phases_ms: ms,
        })
    })();
    let _ = std::fs::remove_dir_all(&out);
    result
}

/// The seconds of iterations `from..to` in the run's `timing.csv`.
fn step_seconds(run: &Path, from: u64, to: u64) -> Result<f64> {
    let path = run.join(files::TIMING);
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let secs: f64 = text
        .lines()
        .skip(1)
        .filter_map(|l| {
            let mut f = l.split(',');
            let it: u64 = f.next()?.parse().ok()?;
            let s: f64 = f.next()?.parse().ok()?;
            (from..to).contains(&it).then_some(s)
        })
        .sum();
    if secs <= 0.0 {
        bail!("{}: no timed iterations {from}..{to}", path.display());
    }
    Ok(secs)
}

#[cfg(any(feature = "wgpu", feature = "cuda"))]
fn adapter_name(device: &burn::prelude::Device) -> Option<String> {
    device.identity().map(|i| i.name)
}

#[cfg(not(any(feature = "wgpu", feature = "cuda")))]
fn adapter_name(_: &burn::prelude::Device) -> Option<String> {
    None
}

fn peak_memory(device: &burn::prelude::Device) -> Option<(u64, &'static str)> {
    if let Some(u) = device.memory_pool_usage() {
        return Some((u.bytes_reserved, "device, reserved"));
    }
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let kb: u64 = status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))?
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()?;
    Some((kb * 1024, "host, peak RSS"))
}

/// The reports as a Markdown table, one row each.
pub fn table(reports: &[BenchReport]) -> String {
    let mut s = String::from(
        "| device | adapter | preset | views per frame | steps/s | rays/s | peak memory |",
    );
    for p in PHASES {
        s.push_str(&format!(" {p} (ms) |"));
    }
    s.push_str("\n|---|---|---|---|---|---|---|");
    s.push_str(&"---|".repeat(PHASES.len()));
    s.push('\n');
    for r in reports {
        let mem = match r.peak_memory {
            Some((b, what)) => format!("{:.1} MiB ({what})", b as f64 / (1 << 20) as f64),
            None => "n/a".into(),
        };
        s.push_str(&format!(
            "| {} | {} | {} | {} | {:.3} | {:.0} | {mem} |",
            r.device,
            r.adapter.as_deref().unwrap_or("-"),
            r.preset,
            r.views_per_frame,
            r.steps_per_s,
            r.rays_per_s
        ));
        for p in PHASES {
            s.push_str(&format!(
                " {:.1} |",
                r.phases_ms.get(p).copied().unwrap_or(0.0)
            ));
        }
        s.push('\n');
    }
    s
}
