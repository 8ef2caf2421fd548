//! `travatar-capture import-multiface SUBJECT_DIR --out DATASET`: a Multiface
//! subject into a dataset v1 (docs/dataset.md) with fixed lighting.
//!
//! Read from `SUBJECT_DIR`:
//! - `KRT`: the cameras (travatar_core::rig::krt); image sizes come from
//!   each camera's first image. A KRT camera without an image folder is
//!   left out of the rig (warning).
//! - `frame_list.txt`: lines `<segment> <frame>`; frame numbers must be
//!   unique and are the dataset's frame indices (sorted increasing); time is
//!   `frame / 30` s (Multiface captures at 30 fps).
//! - `images/<segment>/<camera>/<frame:06>.png`: 8-bit sRGB, linearised on
//!   import and written as 16-bit linear PNG (gain 1). A frame missing in
//!   some camera is dropped for all cameras and listed.
//! - `tracked_mesh/<segment>/<frame:06>_transform.txt` (optional): the head
//!   pose, 3 rows (or 4, the last `0 0 0 1`) of `[R|t]`, head -> world, mm;
//!   stored as each frame's `head_pose`.
//! - `tracked_mesh/<segment>/<frame:06>.obj` of the first listed frame: the
//!   template mesh (with its UVs, seams split), saved as `template.glb`;
//!   without it the dataset has no template (warning).
//! - the camera split: `--test-cameras A,B` or a file `test_cameras.txt`
//!   (one camera name a line, `#` comments) in `SUBJECT_DIR`; the other
//!   cameras train.
//!
//! The rig's lights are the default 356-light stage's (a rig needs lights);
//! every frame's light vector is all 1.0 and `lighting` is `fixed`. There are
//! no background plates (`backgrounds: none`: the trainer learns one).

mod obj;

use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressStyle};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use travatar_core::dataset::{
    Backgrounds, CameraSplit, DatasetMeta, DatasetWriter, FrameRecord, HeadPose, Lighting,
};
use travatar_core::imageio::{ImageFormat, probe, read_srgb_png};
use travatar_core::names::check_path_component;
use travatar_core::rig::{RIG_VERSION, Rig, krt, stage};

/// Multiface's capture rate, frames per second.
pub const MULTIFACE_FPS: f64 = 30.0;

/// Arguments of `travatar-capture import-multiface`.
#[derive(clap::Args, Debug)]
pub struct ImportMultifaceArgs {
    /// The subject folder (`m--YYYYMMDD--HHMM--<ID>--GHS`).
    #[arg(value_name = "SUBJECT_DIR")]
    pub subject_dir: PathBuf,
    /// The dataset folder to write (new, empty, or an earlier dataset).
    #[arg(long, value_name = "DATASET")]
    pub out: PathBuf,
    /// Held-out cameras, comma separated (instead of `test_cameras.txt`).
    #[arg(long, value_name = "NAMES", value_delimiter = ',')]
    pub test_cameras: Vec<String>,
}

/// The `(segment, frame, line)` entries of `frame_list.txt`, sorted by frame.
fn read_frame_list(path: &Path) -> anyhow::Result<Vec<(String, u64, usize)>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}", path.display()))?;
    let mut out: Vec<(String, u64, usize)> = Vec::new();
    let mut seen: BTreeMap<u64, usize> = BTreeMap::new();
    for (i, line) in text.lines().enumerate() {
        let at = i + 1;
        let words: Vec<&str> = line.split_whitespace().collect();
        if words.is_empty() {
            continue;
        }
        let frame = match words.as_slice() {
            [_, f] => f.parse::<u64>().ok(),
            _ => None,
        };
        let Some(frame) = frame else {
            bail!(
                "{}: line {at}: expected `<segment> <frame>`, got {line:?}",
                path.display()
            );
        };
        // The segment is a folder under images/: one path component.
        check_path_component("segment", words[0])
            .map_err(|m| anyhow::anyhow!("{}: line {at}: {m}", path.display()))?;
        if let Some(first) = seen.insert(frame, at) {
            bail!(
                "{}: line {at}: frame {frame} is listed again (first on line {first})",
                path.display()
            );
        }
        out.push((words[0].to_string(), frame, at));
    }
    if out.is_empty() {
        bail!("{}: no frames listed", path.display());
    }
    Ok(out)
}

/// A head pose file: 3 or 4 rows of 4 numbers.
fn read_pose(path: &Path) -> anyhow::Result<HeadPose> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}", path.display()))?;
    let rows: Vec<Vec<f64>> = text
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            l.split_whitespace()
                .map(|w| w.parse::<f64>())
                .collect::<Result<Vec<_>, _>>()
        })
        .collect::<Result<_, _>>()
        .with_context(|| format!("{}: expected rows of numbers", path.display()))?;
    if !(3..=4).contains(&rows.len())
        || rows
            .iter()
            .take(3)
            .any(|r| r.len() != 4 || r.iter().any(|v| !v.is_finite()))
    {
        bail!(
            "{}: expected 3 rows of 4 finite numbers ([R|t], head -> world, mm)",
            path.display()
        );
    }
    let mut pose = HeadPose {
        r: [[0.0; 3]; 3],
        t: [0.0; 3],
    };
    for (j, row) in rows.iter().take(3).enumerate() {
        pose.r[j].copy_from_slice(&row[..3]);
        pose.t[j] = row[3];
    }
    Ok(pose)
}

/// Test camera names from the option or `test_cameras.txt`.
fn test_cameras(args: &ImportMultifaceArgs) -> anyhow::Result<Vec<String>> {
    if !args.test_cameras.is_empty() {
        return Ok(args.test_cameras.clone());
    }
    let path = args.subject_dir.join("test_cameras.txt");
    if !path.exists() {
        return Ok(Vec::new());
    }
    let text = std::fs::read_to_string(&path).with_context(|| format!("{}", path.display()))?;
    Ok(text
        .lines()
        .map(|l| l.split('#').next().unwrap_or("").trim())
        .filter(|l| !l.is_empty())
        .map(String::from)
        .collect())
}

/// Runs `travatar-capture import-multiface`.
pub fn run(args: ImportMultifaceArgs) -> anyhow::Result<()> {
    let root = &args.subject_dir;
    let cams = krt::read(&root.join("KRT"))?;
    let list = read_frame_list(&root.join("frame_list.txt"))?;
    let image = |seg: &str, cam: &str, f: u64| {
        root.join("images")
            .join(seg)
            .join(cam)
            .join(format!("{f:06}.png"))
    };
    let mut warnings = Vec::new();

    // Cameras with images, and their sizes from their first image.
    let mut sizes = BTreeMap::new();
    for c in &cams {
        match list
            .iter()
            .map(|(s, f, _)| image(s, &c.name, *f))
            .find(|p| p.is_file())
        {
            Some(p) => {
                let info = probe(&p)?;
                sizes.insert(c.name.clone(), (info.width, info.height));
            }
            None => warnings.push(format!("KRT camera {:?} has no images, left out", c.name)),
        }
    }
    let used: Vec<_> = cams
        .iter()
        .filter(|c| sizes.contains_key(&c.name))
        .cloned()
        .collect();
    if used.is_empty() {
        bail!(
            "{}: no KRT camera has images under images/<segment>/<camera>/",
            root.display()
        );
    }
    let cameras = krt::to_cameras(&used, |n| sizes.get(n).copied())
        .with_context(|| format!("{}: cannot use the KRT cameras", root.join("KRT").display()))?;
    let rig = Rig {
        version: RIG_VERSION,
        units: "mm".into(),
        lights: stage::lights(),
        cameras,
    };

    let mut frames = list.clone();
    frames.sort_by_key(|(_, f, _)| *f);
    let mut kept = Vec::new();
    let mut dropped = Vec::new();
    for (seg, f, line) in &frames {
        let missing: Vec<&str> = rig
            .cameras
            .iter()
            .filter(|c| !image(seg, &c.name, *f).is_file())
            .map(|c| c.name.as_str())
            .collect();
        if missing.is_empty() {
            kept.push((seg.clone(), *f, *line));
        } else {
            dropped.push(format!(
                "frame {f} (frame_list.txt line {line}): missing in {}",
                missing.join(", ")
            ));
        }
    }
    if kept.is_empty() {
        bail!(
            "{}: no listed frame has images in every camera",
            root.display()
        );
    }

    let mut meta = DatasetMeta::new("multiface");
    meta.image_format = ImageFormat::Png16;
    meta.lighting = Lighting::Fixed;
    meta.backgrounds = Backgrounds::None;
    meta.provenance.created_by = concat!("travatar-capture ", env!("CARGO_PKG_VERSION")).into();
    meta.provenance.origin = Some(root.display().to_string());
    meta.provenance.notes.push(
        "images: 8-bit sRGB PNG linearised (IEC 61966-2-1) and written as 16-bit linear PNG, gain 1".into(),
    );
    meta.provenance.notes.push(format!(
        "lights: the default 356-light stage, all at 1.0 (fixed studio lighting); time = frame / {MULTIFACE_FPS} s"
    ));
    if !dropped.is_empty() {
        meta.provenance
            .notes
            .push(format!("dropped: {}", dropped.join("; ")));
    }
    let test = test_cameras(&args)?;
    if !test.is_empty() {
        meta.split = Some(CameraSplit {
            train: rig
                .cameras
                .iter()
                .map(|c| c.name.clone())
                .filter(|n| !test.contains(n))
                .collect(),
            test,
        });
    }
    let mut writer = DatasetWriter::create(&args.out, &rig, meta)?;

    let (seg0, f0, _) = &list[0];
    let obj_path = root
        .join("tracked_mesh")
        .join(seg0)
        .join(format!("{f0:06}.obj"));
    if obj_path.is_file() {
        let (mesh, n_obj) = obj::read_obj(&obj_path)?;
        writer.write_template(&mesh)?;
        if mesh.n_vertices() != n_obj {
            warnings.push(format!(
                "template {}: {n_obj} vertices split at UV seams into {}",
                obj_path.display(),
                mesh.n_vertices()
            ));
        }
    } else {
        warnings.push(format!(
            "{}: missing, the dataset has no template",
            obj_path.display()
        ));
    }

    let light = vec![1.0f32; rig.n_lights()];
    let bar = ProgressBar::new((kept.len() * rig.cameras.len()) as u64);
    bar.set_style(
        ProgressStyle::with_template("import {bar:40} {pos}/{len} images ({eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    for (seg, f, _) in &kept {
        let pose_path = root
            .join("tracked_mesh")
            .join(seg)
            .join(format!("{f:06}_transform.txt"));
        let head_pose = if pose_path.is_file() {
            Some(read_pose(&pose_path)?)
        } else {
            None
        };
        writer.write_frame(FrameRecord {
            index: *f,
            time: *f as f64 / MULTIFACE_FPS,
            segment: seg.clone(),
            light: light.clone(),
            head_pose,
        })?;
        for c in &rig.cameras {
            let src = image(seg, &c.name, *f);
            let img = read_srgb_png(&src)?;
            writer
                .write_image(&c.name, *f, &img)
                .with_context(|| format!("from {}", src.display()))?;
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    writer.finish()?;
    for w in &warnings {
        eprintln!("warning: {w}");
    }
    for d in &dropped {
        eprintln!("dropped {d}");
    }
    eprintln!(
        "import-multiface: {} frames x {} cameras -> {} ({} dropped; lighting fixed, no backgrounds)",
        kept.len(),
        rig.cameras.len(),
        args.out.display(),
        dropped.len()
    );
    Ok(())
}
