//! `cargo xtask demo`: the main job on the shipped default. For now, the
//! lighting of the default light stage from the shipped HDR maps, written as
//! PNG pictures under `target/demo/` (or `--out DIR`).

use crate::setup;
use anyhow::{Context, Result, bail};
use std::process::Command;

/// Runs the demo with `args` (`--out DIR`).
pub fn run(args: &[String]) -> Result<()> {
    let out = match args.iter().position(|a| a == "--out") {
        Some(k) => args.get(k + 1).context("--out needs a folder")?.into(),
        None => setup::target_dir().join("demo"),
    };
    let status = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
        .current_dir(setup::root())
        .args(["run", "--quiet", "--example", "lighting", "--", "--out"])
        .arg(&out)
        .status()
        .context("running the lighting example")?;
    if !status.success() {
        bail!("the demo failed ({status})");
    }
    Ok(())
}
