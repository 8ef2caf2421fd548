//! The windowed check `cargo xtask test` runs after the suite: the path a
//! desktop user takes, `cargo xtask demo` with a display, exercised under a
//! virtual X server. The `puppet` example is built with the `window`
//! feature (winit, X11), run under `xvfb-run` with the demo avatar and a
//! map until the avatar shows a decoded frame, and its window's screenshot
//! is checked to show the avatar: the middle of the picture, where the
//! framed bust is, must differ from the sky at the sides.
//!
//! As root the set-up installs the X packages ([`setup::WINDOW_PACKAGES`]);
//! elsewhere, without them, the check is skipped with a note saying what
//! to install.

use crate::setup::{self, Setup};
use anyhow::{Context, Result, bail};
use std::process::Command;

/// The longest the windowed example may take, seconds.
const TIMEOUT_S: u32 = 600;

/// Mean 8-bit difference the middle of the screenshot must have from its
/// sides.
const MIN_CONTRAST: f64 = 12.0;

/// Builds and runs the windowed example under Xvfb and checks its picture.
pub fn check(s: &Setup) -> Result<()> {
    if let Some(missing) = setup::install_apt(setup::WINDOW_PACKAGES)? {
        eprintln!(
            "xtask: skipping the windowed check: it needs a virtual X server (`sudo apt-get install -y {}`)",
            missing.join(" ")
        );
        return Ok(());
    }
    let root = setup::root();
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    eprintln!("xtask: windowed check: building the puppet example with --features window");
    let status = Command::new(&cargo)
        .current_dir(&root)
        .args([
            "build",
            "--quiet",
            "--features",
            "window",
            "--example",
            "puppet",
        ])
        .status()
        .context("building the windowed puppet example")?;
    if !status.success() {
        bail!("building the windowed puppet example failed ({status})");
    }
    let shot = setup::target_dir().join("windowed.png");
    std::fs::remove_file(&shot).ok();
    let exe = setup::target_dir().join("debug/examples/puppet");
    let mut run = Command::new("timeout");
    run.current_dir(&root)
        .arg(TIMEOUT_S.to_string())
        .args(["xvfb-run", "-a", "-s", "-screen 0 1280x720x24"])
        .arg(&exe)
        .args([
            "assets/demo/avatar.travatar",
            "--env",
            "assets/env/forest.exr",
            "--screenshot",
        ])
        .arg(&shot);
    setup::configure(&mut run, s)?;
    eprintln!("xtask: windowed check: the puppet example in a window under Xvfb");
    let status = run.status().context("running xvfb-run")?;
    if !status.success() {
        bail!(
            "the windowed puppet example failed under Xvfb ({status}; exit 124 is the {TIMEOUT_S} s timeout)"
        );
    }
    let img = image::open(&shot)
        .with_context(|| format!("reading the screenshot {}", shot.display()))?
        .to_luma8();
    let (w, h) = img.dimensions();
    let mean = |x0: u32, x1: u32| {
        let (mut s, mut n) = (0f64, 0u64);
        for y in h / 4..3 * h / 4 {
            for x in x0..x1 {
                s += f64::from(img.get_pixel(x, y).0[0]);
                n += 1;
            }
        }
        s / n.max(1) as f64
    };
    let middle = mean(w * 9 / 20, w * 11 / 20);
    let sides = (mean(0, w / 10) + mean(w - w / 10, w)) / 2.0;
    eprintln!(
        "xtask: windowed check: {}x{} screenshot {}, middle {middle:.1}, sides {sides:.1} (8-bit grey)",
        w,
        h,
        shot.display()
    );
    if (middle - sides).abs() < MIN_CONTRAST {
        bail!(
            "the window's screenshot {} does not show the avatar: its middle ({middle:.1}) is the sky's brightness ({sides:.1})",
            shot.display()
        );
    }
    Ok(())
}
