//! `cargo xtask demo [--headless] [--out DIR] [--frames N]`: the main job on
//! the shipped default. The demo avatar (`assets/demo/avatar.travatar`,
//! trained by the project's own trainer on the synthetic subject) is lit by
//! each shipped environment map (`assets/env/`) and animated by the shipped
//! Live Link Face clip (`assets/clips/synthetic.csv`) in the `puppet`
//! example: in a window where there is a display (one map; keys switch),
//! otherwise (or with `--headless`) as PNG frames per map under
//! `target/demo/<map>/` and one contact sheet `target/demo/contact.png`
//! (a row per map). The lighting pictures of the stage (the `lighting`
//! example) go to the same folder.

use crate::setup;
use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};
use std::process::Command;

/// The shipped package.
const PACKAGE: &str = "assets/demo/avatar.travatar";
/// The shipped clip.
const CLIP: &str = "assets/clips/synthetic.csv";
/// The shipped environment maps, in contact-sheet order.
const MAPS: &[&str] = &["studio", "sunset", "forest"];

struct Options {
    out: PathBuf,
    headless: bool,
    frames: u32,
}

fn parse(args: &[String]) -> Result<Options> {
    let mut o = Options {
        out: setup::target_dir().join("demo"),
        headless: std::env::var_os("DISPLAY").is_none()
            && std::env::var_os("WAYLAND_DISPLAY").is_none(),
        frames: 6,
    };
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--out" => o.out = it.next().context("--out needs a folder")?.into(),
            "--headless" => o.headless = true,
            "--frames" => {
                o.frames = it
                    .next()
                    .context("--frames needs a number")?
                    .parse()
                    .context("--frames needs a number")?
            }
            other => {
                bail!("unknown demo option {other} (expected --out DIR, --headless, --frames N)")
            }
        }
    }
    Ok(o)
}

fn cargo() -> Command {
    let mut c = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
    c.current_dir(setup::root());
    c
}

/// Runs the demo with `args`.
pub fn run(args: &[String]) -> Result<()> {
    let o = parse(args)?;
    let root = setup::root();
    if !root.join(PACKAGE).is_file() {
        bail!(
            "the demo avatar {PACKAGE} is missing from this checkout (assets/demo/README.md says how it is made)"
        );
    }
    let s = setup::install()?;
    std::fs::create_dir_all(&o.out).with_context(|| format!("creating {}", o.out.display()))?;
    let mut c = cargo();
    c.args(["run", "--quiet", "--example", "lighting", "--", "--out"])
        .arg(&o.out);
    let status = c.status().context("running the lighting example")?;
    if !status.success() {
        bail!("the lighting example failed ({status})");
    }
    if !o.headless {
        let mut c = cargo();
        c.args([
            "run",
            "--quiet",
            "--features",
            "window",
            "--example",
            "puppet",
            "--",
        ])
        .args([PACKAGE, "--csv", CLIP, "--env"])
        .arg(format!("assets/env/{}.exr", MAPS[0]));
        setup::configure(&mut c, &s)?;
        let status = c.status().context("running the puppet example")?;
        if !status.success() {
            bail!(
                "the puppet example failed ({status}); `cargo xtask demo --headless` renders to PNG instead"
            );
        }
        return Ok(());
    }
    let mut rows = Vec::new();
    for map in MAPS {
        let dir = o.out.join(map);
        let mut c = cargo();
        c.args(["run", "--quiet", "--example", "puppet", "--"])
            .args([PACKAGE, "--csv", CLIP, "--env"])
            .arg(format!("assets/env/{map}.exr"))
            .args(["--headless", "--frames"])
            .arg(o.frames.to_string())
            .arg("--out")
            .arg(&dir);
        setup::configure(&mut c, &s)?;
        eprintln!("xtask: demo under {map} -> {}", dir.display());
        let status = c.status().context("running the puppet example")?;
        if !status.success() {
            bail!("the puppet example failed under {map} ({status})");
        }
        rows.push(frames_in(&dir)?);
    }
    let sheet = o.out.join("contact.png");
    contact_sheet(&rows, &sheet)?;
    eprintln!(
        "xtask: demo pictures in {} (contact sheet {})",
        o.out.display(),
        sheet.display()
    );
    Ok(())
}

/// The PNG frames the example wrote in `dir`, in name order.
fn frames_in(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "png"))
        .collect();
    v.sort();
    if v.is_empty() {
        bail!(
            "the puppet example wrote no PNG frames in {}",
            dir.display()
        );
    }
    Ok(v)
}

/// One row per map, one column per frame, each frame at its own size
/// (the rows' cells are the largest frame's size), written atomically.
fn contact_sheet(rows: &[Vec<PathBuf>], out: &Path) -> Result<()> {
    let images: Vec<Vec<image::RgbaImage>> = rows
        .iter()
        .map(|r| {
            r.iter()
                .map(|p| {
                    image::open(p)
                        .with_context(|| format!("reading {}", p.display()))
                        .map(|i| i.to_rgba8())
                })
                .collect::<Result<Vec<_>>>()
        })
        .collect::<Result<_>>()?;
    let cw = images
        .iter()
        .flatten()
        .map(|i| i.width())
        .max()
        .unwrap_or(1);
    let ch = images
        .iter()
        .flatten()
        .map(|i| i.height())
        .max()
        .unwrap_or(1);
    let cols = images.iter().map(Vec::len).max().unwrap_or(1) as u32;
    let mut sheet = image::RgbaImage::from_pixel(
        cw * cols,
        ch * images.len() as u32,
        image::Rgba([0, 0, 0, 255]),
    );
    for (r, row) in images.iter().enumerate() {
        for (c, img) in row.iter().enumerate() {
            image::imageops::overlay(
                &mut sheet,
                img,
                (c as u32 * cw) as i64,
                (r as u32 * ch) as i64,
            );
        }
    }
    let tmp = out.with_extension("png.tmp");
    sheet
        .save_with_format(&tmp, image::ImageFormat::Png)
        .with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, out).with_context(|| format!("writing {}", out.display()))?;
    Ok(())
}
