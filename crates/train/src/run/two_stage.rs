//! The `nl-ts` second stage's record in run.json: which first-stage run
//! (the teacher) and which environment maps it learns from.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use travatar_core::envmap::bank::YAWS;

use super::files;
use crate::checkpoint::Checkpoint;

/// What an `nl-ts` run's second stage learns from (in run.json).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TwoStage {
    /// The first-stage run (variant `ours`).
    pub teacher: PathBuf,
    /// Its checkpoint's iteration when the second stage started (a resume
    /// refuses a teacher that trained on since).
    pub teacher_iteration: u64,
    /// Folder of the environment maps the targets are synthesised under.
    pub env_dir: PathBuf,
    /// Yaws per map.
    pub yaws: usize,
}

impl TwoStage {
    /// The second stage of a new run from the teacher run `teacher`
    /// (paths made absolute, so a resume from elsewhere finds them).
    pub fn new(teacher: &Path, env_dir: &Path) -> Result<TwoStage> {
        let what = format!("the nl-ts teacher run {}", teacher.display());
        let ckpt =
            Checkpoint::load(&teacher.join(files::CHECKPOINT)).with_context(|| what.clone())?;
        let absolute = |p: &Path, what: &str| {
            std::fs::canonicalize(p).with_context(|| format!("{what} {}", p.display()))
        };
        Ok(TwoStage {
            teacher: absolute(teacher, "the nl-ts teacher run")?,
            teacher_iteration: ckpt.meta.iteration,
            env_dir: absolute(env_dir, "the nl-ts environment folder")?,
            yaws: YAWS,
        })
    }
}
