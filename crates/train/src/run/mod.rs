//! The run folder: what `travatar-train fit` writes and `eval`, `export` and
//! `expression` read. [`RunInfo`] is `run.json`; [`TwoStage`] its `nl-ts`
//! record ([`two_stage`]); [`open_fitted`] and [`load_checkpoint`] load a
//! run's checkpoint ([`fitted`]); [`lock`] keeps a second fit off a run
//! folder in use.
//!
//! ```text
//! RUN/
//!   run.json         RunInfo: config, variant, seed, dataset and its fingerprint,
//!                    train / held-out cameras, encoder views, template placement
//!   template.glb     the template fitted to the first frame (world millimetres)
//!   checkpoint.bin   the latest checkpoint (crate::checkpoint), written atomically
//!   losses.csv       one row per logged iteration: iteration, total, each weighted term
//!   losses.png       line plots of losses.csv (log scale)
//!   timing.csv       iteration, seconds per iteration, rays per second
//!   preview/iter_NNNNNNN.png   ground truth | render | error, a few views
//!   .lock            while a fit runs: its process id (lock::RunLock)
//! ```

pub mod ambient;
pub mod fitted;
pub mod lock;
pub mod sampling;
pub mod schedule;
pub mod two_stage;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use travatar_core::config::AvatarConfig;

use crate::checkpoint::DatasetFingerprint;
use crate::data::EncoderInput;
use crate::encoder_crop::EncoderCrop;
use crate::model::{BaseScale, ViewFrame};

pub use ambient::AmbientFade;
pub use fitted::{FittedRun, load_checkpoint, open_fitted};
pub use lock::RunLock;
pub use sampling::{L1Rays, RaySampling};
pub use schedule::{LrSchedule, ScheduleKind};
pub use two_stage::TwoStage;

/// File names inside a run folder.
pub mod files {
    /// The run description.
    pub const RUN: &str = "run.json";
    /// The fitted template.
    pub const TEMPLATE: &str = "template.glb";
    /// The latest checkpoint.
    pub const CHECKPOINT: &str = "checkpoint.bin";
    /// Loss log.
    pub const LOSSES: &str = "losses.csv";
    /// Loss plot.
    pub const PLOT: &str = "losses.png";
    /// Timing log.
    pub const TIMING: &str = "timing.csv";
    /// Preview folder.
    pub const PREVIEW: &str = "preview";
    /// The lock of a fit in progress ([`super::lock`]).
    pub const LOCK: &str = ".lock";
}

/// The run file a temporary file of an atomic write
/// ([`travatar_core::io::write_atomic`]: `.<name>.tmp-<pid>`) was for, and
/// the writer's process id; `None` for any other name.
fn temp_file_of(name: &str) -> Option<(&str, u32)> {
    let (base, pid) = name.strip_prefix('.')?.rsplit_once(".tmp-")?;
    let pid: u32 = pid.parse().ok()?;
    let known = [
        files::RUN,
        files::TEMPLATE,
        files::CHECKPOINT,
        files::LOSSES,
        files::PLOT,
        files::TIMING,
    ];
    known.contains(&base).then_some((base, pid))
}

/// True when process `pid` may still be running (and writing its
/// temporary file): this process, or on Linux a process in `/proc`.
fn may_be_writing(pid: u32) -> bool {
    pid == std::process::id()
        || (cfg!(target_os = "linux") && Path::new(&format!("/proc/{pid}")).exists())
}

/// Removes the temporary files that atomic writes of run files
/// (`.checkpoint.bin.tmp-<pid>`, `.run.json.tmp-<pid>`, ...) left in `run`
/// when their process was killed mid-write; files of a process that is still
/// running are kept. Returns the files removed.
pub fn remove_stale_temp_files(run: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut removed = Vec::new();
    let entries = match std::fs::read_dir(run) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(removed),
        Err(e) => anyhow::bail!("{}: cannot list the run folder: {e}", run.display()),
    };
    for e in entries {
        let e = e.map_err(|e| anyhow::anyhow!("{}: {e}", run.display()))?;
        let name = e.file_name();
        let Some((_, pid)) = name.to_str().and_then(temp_file_of) else {
            continue;
        };
        if may_be_writing(pid) || !e.path().is_file() {
            continue;
        }
        std::fs::remove_file(e.path())
            .map_err(|err| anyhow::anyhow!("{}: cannot remove: {err}", e.path().display()))?;
        removed.push(e.path());
    }
    Ok(removed)
}

/// How the template was placed on the subject at initialisation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TemplateFit {
    /// `head_pose` (the first frame's known pose), `visual_hull` (silhouettes
    /// from the background plates) or `camera_convergence` (no plates: the
    /// point nearest every optical axis, native size).
    pub method: String,
    /// Where the template came from: `dataset` (template.glb) or
    /// `procedural` (a head-sized ellipsoid).
    pub source: String,
    /// Uniform scale applied to the template (mm per template mm).
    pub scale: f64,
    /// Rotation template -> world, row major.
    pub rotation: [[f64; 3]; 3],
    /// Translation, world mm.
    pub translation: [f64; 3],
    /// Model-space origin in world mm: `x_world = volradius x_model + origin`
    /// (the placed template's bounding-box centre).
    pub origin: [f64; 3],
}

/// `run.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunInfo {
    /// Format version of run.json (1).
    pub version: u32,
    /// Preset name the run started from.
    pub preset: String,
    /// Paper variant (`ours`, `nl`, `nl-env`, `nl-lcl`, `nl-ts`).
    pub variant: String,
    /// The model's configuration (preset sizes with n_mesh, n_lights and the
    /// image size taken from the dataset).
    pub config: AvatarConfig,
    /// Seed of initialisation, data order, rays and noise.
    pub seed: u64,
    /// The dataset folder at fit time.
    pub dataset: PathBuf,
    /// Its fingerprint (a resume must match it).
    pub fingerprint: DatasetFingerprint,
    /// Cameras trained on.
    pub train_cameras: Vec<String>,
    /// Cameras held out for evaluation (the dataset's split, else chosen at fit time).
    pub held_out_cameras: Vec<String>,
    /// Where the held-out cameras came from: `dataset` or `fit`.
    pub split_source: String,
    /// The motion encoder's front, left and right cameras.
    pub encoder_cameras: [String; 3],
    /// Template placement.
    pub template: TemplateFit,
    /// Program and version.
    pub created_by: String,
    /// The second stage's teacher and environments (`nl-ts` runs only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub two_stage: Option<TwoStage>,
    /// The learning-rate schedule (absent in runs written before schedules:
    /// constant).
    #[serde(default)]
    pub lr_schedule: LrSchedule,
    /// Ray sampling (absent in runs written before it: uniform rays).
    #[serde(default)]
    pub sampling: RaySampling,
    /// The frame of the appearance decoder's view direction (absent in runs
    /// written before it: world axes; new runs: the head's frame).
    #[serde(default)]
    pub view_frame: ViewFrame,
    /// The primitives' base scale the run started from (absent in runs
    /// written before the choice: uniform).
    #[serde(default)]
    pub base_scale: BaseScale,
    /// Training cameras rendered per decoded frame (absent in runs written
    /// before the option: 1). A step decodes `config.batch_size` frames
    /// and renders each from this many cameras (`fit --views-per-frame`).
    #[serde(default = "one_view")]
    pub views_per_frame: usize,
    /// Where the motion encoder's views are cut (absent in runs written
    /// before the choice: each image's centred square).
    #[serde(default)]
    pub encoder_crop: EncoderCrop,
    /// The appearance warm-up's iterations (`fit --warmup`; absent in runs
    /// written before it was recorded: a resume takes `--warmup`'s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub warmup: Option<u64>,
    /// Single lights drawn per step for the light-positivity term
    /// (`crate::loss::positivity`; absent in runs written before the
    /// choice: 2).
    #[serde(default = "two_positivity_lights")]
    pub positivity_lights: usize,
    /// The fade of the appearance decoder's ambient term (absent in runs
    /// written before it: the term stays; [`ambient`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ambient_fade: Option<AmbientFade>,
    /// The devices the run was fitted on, from which iteration each (absent
    /// in runs written before devices: all on the CPU).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub devices: Vec<DeviceUse>,
}

/// One stretch of a run fitted on one device (`fit --device`).
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct DeviceUse {
    /// The iteration the stretch started from.
    pub from_iteration: u64,
    /// The device, as `--device` spells it (`cpu`, `wgpu`, `cuda:0`).
    pub device: String,
}

/// Current version of run.json.
pub const RUN_VERSION: u32 = 1;

fn one_view() -> usize {
    1
}

fn two_positivity_lights() -> usize {
    2
}

/// Whether a run with `n_lights` lights may draw `lights` single lights a
/// step for its positivity term: 1 to `n_lights`.
pub fn valid_positivity_lights(lights: usize, n_lights: usize) -> bool {
    (1..=n_lights).contains(&lights)
}

/// Whether a run may render `views` training cameras per decoded frame
/// with `train_cameras` of them: 1 to `train_cameras`.
pub fn valid_views_per_frame(views: usize, train_cameras: usize) -> bool {
    (1..=train_cameras).contains(&views)
}

impl RunInfo {
    /// Reads `RUN/run.json`.
    pub fn load(run: &Path) -> anyhow::Result<RunInfo> {
        let path = run.join(files::RUN);
        let text = std::fs::read_to_string(&path).map_err(|e| {
            anyhow::anyhow!(
                "{}: cannot read ({e}); is {} a run folder written by `travatar-train fit`?",
                path.display(),
                run.display()
            )
        })?;
        let info: RunInfo = serde_json::from_str(&text)
            .map_err(|e| anyhow::anyhow!("{}: not a valid run description: {e}", path.display()))?;
        if info.version != RUN_VERSION {
            anyhow::bail!(
                "{}: run.json version {}, this program reads {RUN_VERSION}",
                path.display(),
                info.version
            );
        }
        if !valid_views_per_frame(info.views_per_frame, info.train_cameras.len()) {
            anyhow::bail!(
                "{}: views_per_frame {}: expected 1 to {} (the run's training cameras)",
                path.display(),
                info.views_per_frame,
                info.train_cameras.len()
            );
        }
        if !valid_positivity_lights(info.positivity_lights, info.config.n_lights) {
            anyhow::bail!(
                "{}: positivity_lights {}: expected 1 to {} (the run's lights)",
                path.display(),
                info.positivity_lights,
                info.config.n_lights
            );
        }
        Ok(info)
    }

    /// What the run's motion encoder reads: its cameras, view side and crop.
    pub fn encoder_input(&self) -> EncoderInput {
        EncoderInput {
            cameras: self.encoder_cameras.clone(),
            res: self.config.encoder_res,
            crop: self.encoder_crop.clone(),
        }
    }

    /// Images a step renders: `config.batch_size` decoded frames times
    /// `views_per_frame`.
    pub fn images_per_step(&self) -> usize {
        self.config.batch_size * self.views_per_frame
    }

    /// Records that the run continues from `iteration` on `device`; true
    /// when that is a change (run.json then needs saving).
    pub fn note_device(&mut self, iteration: u64, device: &str) -> bool {
        if self.devices.last().is_some_and(|d| d.device == device) {
            return false;
        }
        self.devices.push(DeviceUse {
            from_iteration: iteration,
            device: device.to_string(),
        });
        true
    }

    /// Writes `RUN/run.json` atomically.
    pub fn save(&self, run: &Path) -> anyhow::Result<()> {
        let mut text = serde_json::to_string_pretty(self)?;
        text.push('\n');
        travatar_core::io::write_atomic(&run.join(files::RUN), text.as_bytes())?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn temporary_files_of_run_files_are_recognised() {
        assert_eq!(
            temp_file_of(".checkpoint.bin.tmp-1234"),
            Some(("checkpoint.bin", 1234))
        );
        assert_eq!(temp_file_of(".run.json.tmp-7"), Some(("run.json", 7)));
        assert_eq!(temp_file_of("checkpoint.bin.tmp-7"), None);
        assert_eq!(temp_file_of(".notes.txt.tmp-7"), None);
        assert_eq!(temp_file_of(".checkpoint.bin.tmp-x"), None);
    }
}
