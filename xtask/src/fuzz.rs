//! `cargo xtask fuzz [--seconds N] [--seed S]`: the fuzz-style
//! parser tests (`crates/core/tests/fuzz.rs`) in release, for N seconds per
//! parser (default 10), printing their table.

use anyhow::{Context, Result, bail};
use std::process::Command;

/// Runs `cargo test --release -p travatar-core --test fuzz` with
/// `TRAVATAR_FUZZ_SECONDS=N` (and `TRAVATAR_FUZZ_SEED`).
pub fn run(args: &[String]) -> Result<()> {
    let mut seconds: u64 = 10;
    let mut seed: Option<u64> = None;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--seconds" => {
                let v = it.next().context("--seconds needs a value")?;
                seconds = v
                    .parse()
                    .with_context(|| format!("--seconds {v:?}: expected whole seconds"))?;
                if seconds == 0 {
                    bail!("--seconds must be at least 1");
                }
            }
            "--seed" => {
                let v = it.next().context("--seed needs a value")?;
                seed = Some(
                    v.parse()
                        .with_context(|| format!("--seed {v:?}: expected a whole number"))?,
                );
            }
            other => bail!(
                "unknown argument {other:?} (usage: cargo xtask fuzz [--seconds N] [--seed S])"
            ),
        }
    }
    let mut cmd = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
    cmd.current_dir(super::setup::root())
        .args([
            "test",
            "--release",
            "-p",
            "travatar-core",
            "--test",
            "fuzz",
            "--",
            "--nocapture",
        ])
        .env("TRAVATAR_FUZZ_SECONDS", seconds.to_string())
        .env_remove("TRAVATAR_FUZZ_CASES");
    if let Some(s) = seed {
        cmd.env("TRAVATAR_FUZZ_SEED", s.to_string());
    }
    eprintln!(
        "xtask: fuzzing each parser for {seconds} s (cargo test --release -p travatar-core --test fuzz)"
    );
    let status = cmd.status().context("running cargo test")?;
    if !status.success() {
        bail!("the fuzz tests failed ({status})");
    }
    Ok(())
}
