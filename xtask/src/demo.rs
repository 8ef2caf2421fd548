//! `cargo xtask demo [--headless] [--out DIR] [--frames N]`: the main job on
//! the shipped default. The demo avatar (`assets/demo/avatar.travatar`,
//! trained by the project's own trainer on the synthetic subject) is lit by
//! each shipped environment map (`assets/env/`) and animated by the shipped
//! Live Link Face clip (`assets/clips/synthetic.csv`) in the `puppet`
//! example: in a window where there is a display (one map; keys switch),
//! otherwise (or with `--headless`) as PNG frames per map under
//! `target/demo/<map>/` and one contact sheet `target/demo/contact.png`
//! (a row per map). When the package comes from the synthetic subject (the
//! shipped one does), each row ends with the ground truth beside it: a
//! one-frame synthetic capture of the subject (`travatar-capture synth
//! --preset small --frames 1`, its held-out test frames under each map) is
//! written to `target/demo/reference/`, and the `picture` example renders
//! the map's first test frame at the front camera as ground truth | `eval
//! --package` | the plugin (`<map>/reference.png`). A package of another
//! subject is refused by `picture` and its rows have no reference. The
//! lighting pictures of the stage (the `lighting` example) go to the same
//! folder.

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
    let reference = match reference_capture(&o.out) {
        Ok(d) => Some(d),
        Err(e) => {
            eprintln!("xtask: the demo goes on without ground-truth references: {e:#}");
            None
        }
    };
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
        let mut row = frames_in(&dir)?;
        if let Some(r) = &reference {
            match reference_picture(r, map, &dir, &s) {
                Ok(p) => row.push(p),
                Err(e) => eprintln!("xtask: no reference under {map}: {e:#}"),
            }
        }
        rows.push(row);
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

/// The camera the references are rendered at (the front camera).
const REFERENCE_CAMERA: &str = "400001";

/// The one-frame synthetic capture of the subject the references come from
/// (`OUT/reference`, made once).
fn reference_capture(out: &Path) -> Result<PathBuf> {
    let dir = out.join("reference");
    if dir.join("test/frames.jsonl").is_file() && dir.join("dataset.json").is_file() {
        return Ok(dir);
    }
    eprintln!(
        "xtask: demo: a one-frame synthetic capture for the references -> {}",
        dir.display()
    );
    let status = cargo()
        .args(["run", "--quiet", "-p", "travatar-capture", "--", "synth"])
        .args(["--preset", "small", "--frames", "1", "--quiet", "--out"])
        .arg(&dir)
        .status()
        .context("running travatar-capture synth")?;
    if !status.success() {
        bail!("travatar-capture synth failed ({status})");
    }
    Ok(dir)
}

/// `picture`'s ground truth | eval | plugin of `map`'s first test frame of
/// the reference capture, written to `dir/reference.png`.
fn reference_picture(data: &Path, map: &str, dir: &Path, s: &setup::Setup) -> Result<PathBuf> {
    let frames = std::fs::read_to_string(data.join("test/frames.jsonl"))
        .with_context(|| format!("reading {}", data.join("test/frames.jsonl").display()))?;
    let k = frames
        .lines()
        .position(|l| {
            serde_json::from_str::<serde_json::Value>(l)
                .is_ok_and(|v| v["env"].as_str() == Some(map))
        })
        .with_context(|| format!("the reference capture has no test frame under {map}"))?;
    let out = dir.join("reference.png");
    let mut c = cargo();
    c.args([
        "run",
        "--quiet",
        "--example",
        "picture",
        "--",
        "--package",
        PACKAGE,
    ])
    .arg("--data")
    .arg(data)
    .args([
        "--test",
        &k.to_string(),
        "--camera",
        REFERENCE_CAMERA,
        "--out",
    ])
    .arg(&out);
    setup::configure(&mut c, s)?;
    let status = c.status().context("running the picture example")?;
    if !status.success() {
        bail!("the picture example failed ({status})");
    }
    Ok(out)
}

/// The PNG frames the example wrote in `dir`, in name order.
fn frames_in(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "png"))
        .filter(|p| p.file_name().is_some_and(|n| n != "reference.png"))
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

/// One row per map, the row's pictures side by side, each scaled to the
/// tallest frame's height (a reference triple is smaller than the
/// frames), written atomically.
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
    let ch = images
        .iter()
        .flatten()
        .map(|i| i.height())
        .max()
        .unwrap_or(1);
    let images: Vec<Vec<image::RgbaImage>> = images
        .into_iter()
        .map(|r| {
            r.into_iter()
                .map(|i| {
                    if i.height() == ch {
                        i
                    } else {
                        let w = (i.width() as u64 * ch as u64 / i.height().max(1) as u64) as u32;
                        image::imageops::resize(
                            &i,
                            w.max(1),
                            ch,
                            image::imageops::FilterType::Triangle,
                        )
                    }
                })
                .collect()
        })
        .collect();
    let width = images
        .iter()
        .map(|r| r.iter().map(|i| i.width()).sum::<u32>())
        .max()
        .unwrap_or(1);
    let mut sheet = image::RgbaImage::from_pixel(
        width.max(1),
        ch * images.len() as u32,
        image::Rgba([0, 0, 0, 255]),
    );
    for (r, row) in images.iter().enumerate() {
        let mut x = 0i64;
        for img in row {
            image::imageops::overlay(&mut sheet, img, x, (r as u32 * ch) as i64);
            x += img.width() as i64;
        }
    }
    let tmp = out.with_extension("png.tmp");
    sheet
        .save_with_format(&tmp, image::ImageFormat::Png)
        .with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, out).with_context(|| format!("writing {}", out.display()))?;
    Ok(())
}
