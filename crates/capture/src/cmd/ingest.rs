//! `travatar-capture ingest RAW_DIR --rig RIG.json --schedule SCHEDULE.jsonl
//! --out DATASET`: a real capture's per-camera image sequences, plus the rig
//! and the schedule the stage played, into a dataset v1 (docs/dataset.md).
//!
//! `RAW_DIR` holds one folder per rig camera, named as in the rig. In each,
//! every `.png` / `.exr` file is a frame; its number is the **last run of
//! digits in the file stem** (`000123.png`, `cam400002_f123.exr`,
//! `img-0123.png` are all frame 123) and is the schedule's frame number.
//! Hidden files and other extensions are skipped (with a warning). Two files
//! with one number in a folder, a file without digits, or a number past the
//! schedule's end are errors.
//!
//! A frame missing in some camera is **dropped for every camera** (so no
//! camera's images are ever paired with another frame's lights) and listed,
//! on stderr and in the dataset's provenance. A rig camera without a folder
//! is an error; a folder that is no rig camera is a warning.
//!
//! Images: 16-bit PNGs are taken as linear camera codes and copied as they
//! are (the dataset records each camera's `--gain`); EXRs are linear
//! radiance. 8-bit PNGs are sRGB previews, not data: refused, unless
//! `--srgb` asks to linearise them (then written as 16-bit linear PNG). The
//! dataset's format is `--format`, or that of the first camera's first file.

use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressStyle};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use travatar_core::dataset::{DatasetMeta, DatasetWriter, FrameRecord, Lighting};
use travatar_core::imageio::{ImageFormat, SampleKind, probe, read_srgb_png};
use travatar_core::names::check_path_component;
use travatar_core::pattern::read_schedule;
use travatar_core::rig::Rig;

/// Arguments of `travatar-capture ingest`.
#[derive(clap::Args, Debug)]
pub struct IngestArgs {
    /// Folder with one sub-folder of frames per rig camera.
    #[arg(value_name = "RAW_DIR")]
    pub raw_dir: PathBuf,
    /// The rig the capture was made with.
    #[arg(long, value_name = "RIG.json")]
    pub rig: PathBuf,
    /// The schedule the stage played (frame numbers, times, light vectors).
    #[arg(long, value_name = "SCHEDULE.jsonl")]
    pub schedule: PathBuf,
    /// The dataset folder to write (new, empty, or an earlier dataset).
    #[arg(long, value_name = "DATASET")]
    pub out: PathBuf,
    /// Segment name of every frame.
    #[arg(long, default_value = "capture")]
    pub segment: String,
    /// Camera gain of 16-bit PNGs: `G` for every camera, or `CAMERA=G`
    /// (repeatable; the later wins). Default 1.
    #[arg(long, value_name = "G|CAMERA=G")]
    pub gain: Vec<String>,
    /// Linearise 8-bit sRGB PNGs instead of refusing them.
    #[arg(long)]
    pub srgb: bool,
    /// Image format of the dataset: png16, exr-half or exr-float (default:
    /// that of the input).
    #[arg(long, value_parser = parse_format)]
    pub format: Option<ImageFormat>,
}

fn parse_format(s: &str) -> Result<ImageFormat, String> {
    match s {
        "png16" => Ok(ImageFormat::Png16),
        "exr-half" => Ok(ImageFormat::ExrHalf),
        "exr-float" => Ok(ImageFormat::ExrFloat),
        _ => Err(format!("expected png16, exr-half or exr-float, got {s:?}")),
    }
}

/// The frame number of a file stem: its last run of ASCII digits.
pub fn frame_number(stem: &str) -> Option<u64> {
    let end = stem.rfind(|c: char| c.is_ascii_digit())? + 1;
    let start = stem[..end]
        .rfind(|c: char| !c.is_ascii_digit())
        .map_or(0, |i| i + 1);
    stem[start..end].parse().ok()
}

/// The frames of one camera folder by number; warnings for skipped files.
fn scan_camera(dir: &Path, warnings: &mut Vec<String>) -> anyhow::Result<BTreeMap<u64, PathBuf>> {
    let mut frames = BTreeMap::new();
    let entries = std::fs::read_dir(dir).with_context(|| format!("{}", dir.display()))?;
    for e in entries {
        let path = e.with_context(|| format!("{}", dir.display()))?.path();
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_default();
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        if name.starts_with('.') {
            continue;
        }
        if !path.is_file() || !matches!(ext.as_deref(), Some("png" | "exr")) {
            warnings.push(format!(
                "{}: not a .png or .exr frame, skipped",
                path.display()
            ));
            continue;
        }
        let stem = path
            .file_stem()
            .map(|s| s.to_string_lossy().to_string())
            .unwrap_or_default();
        let Some(n) = frame_number(&stem) else {
            bail!(
                "{}: no frame number in the file name (expected digits, e.g. 000123.png)",
                path.display()
            );
        };
        if let Some(other) = frames.insert(n, path.clone()) {
            bail!(
                "{} and {}: both are frame {n}",
                other.display(),
                path.display()
            );
        }
    }
    Ok(frames)
}

/// Gains per camera from `--gain` values.
fn gains(values: &[String], rig: &Rig) -> anyhow::Result<BTreeMap<String, f32>> {
    let mut out: BTreeMap<String, f32> =
        rig.cameras.iter().map(|c| (c.name.clone(), 1.0)).collect();
    for v in values {
        let (cams, g): (Vec<String>, &str) = match v.split_once('=') {
            Some((c, g)) => (vec![c.to_string()], g),
            None => (out.keys().cloned().collect(), v.as_str()),
        };
        let g: f32 = g
            .parse()
            .ok()
            .filter(|g: &f32| g.is_finite() && *g > 0.0)
            .with_context(|| format!("--gain {v:?}: expected a finite number > 0"))?;
        for c in cams {
            if !out.contains_key(&c) {
                bail!("--gain {v:?}: the rig has no camera {c:?}");
            }
            out.insert(c, g);
        }
    }
    Ok(out)
}

/// The dataset format for a first input file.
fn format_of(path: &Path) -> anyhow::Result<ImageFormat> {
    Ok(match probe(path)?.sample {
        SampleKind::F16 => ImageFormat::ExrHalf,
        SampleKind::F32 | SampleKind::U32 => ImageFormat::ExrFloat,
        _ => ImageFormat::Png16,
    })
}

/// Runs `travatar-capture ingest`.
pub fn run(args: IngestArgs) -> anyhow::Result<()> {
    let rig = Rig::load(&args.rig).context("cannot read the rig")?;
    let schedule =
        read_schedule(&args.schedule, rig.n_lights()).context("cannot read the schedule")?;
    let mut warnings = Vec::new();
    let mut per_camera = Vec::new();
    // Camera names become folders under RAW_DIR and --out: one component
    // each (the rig reader checks this too; ingest never writes otherwise).
    for (i, cam) in rig.cameras.iter().enumerate() {
        check_path_component(&format!("cameras[{i}].name"), &cam.name)
            .map_err(|m| anyhow::anyhow!("{}: {m}", args.rig.display()))?;
    }
    for cam in &rig.cameras {
        let dir = args.raw_dir.join(&cam.name);
        if !dir.is_dir() {
            bail!(
                "{}: no folder for the rig's camera {:?} (RAW_DIR needs one folder per camera, named as in the rig)",
                dir.display(),
                cam.name
            );
        }
        let frames = scan_camera(&dir, &mut warnings)?;
        if let Some((&n, path)) = frames
            .iter()
            .next_back()
            .filter(|(n, _)| **n as usize >= schedule.len())
        {
            bail!(
                "{}: frame {n} is past the end of the schedule {} ({} frames, 0..={})",
                path.display(),
                args.schedule.display(),
                schedule.len(),
                schedule.len().saturating_sub(1)
            );
        }
        per_camera.push(frames);
    }
    let known: BTreeSet<&str> = rig.cameras.iter().map(|c| c.name.as_str()).collect();
    for e in
        std::fs::read_dir(&args.raw_dir).with_context(|| format!("{}", args.raw_dir.display()))?
    {
        let p = e?.path();
        let name = p
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_default();
        if p.is_dir() && !name.starts_with('.') && !known.contains(name.as_str()) {
            warnings.push(format!("{}: not a camera of the rig, ignored", p.display()));
        }
    }

    // A frame is kept when every camera has it.
    let mut kept = Vec::new();
    let mut dropped: Vec<(u64, Vec<&str>)> = Vec::new();
    for f in &schedule {
        let missing: Vec<&str> = rig
            .cameras
            .iter()
            .zip(&per_camera)
            .filter(|(_, frames)| !frames.contains_key(&f.frame))
            .map(|(c, _)| c.name.as_str())
            .collect();
        if missing.is_empty() {
            kept.push(f);
        } else if missing.len() < rig.cameras.len() {
            dropped.push((f.frame, missing));
        } else {
            dropped.push((f.frame, vec!["all cameras"]));
        }
    }
    if kept.is_empty() {
        bail!(
            "{}: no frame is present in every camera folder",
            args.raw_dir.display()
        );
    }
    let format = match args.format {
        Some(f) => f,
        None => format_of(&per_camera[0][&kept[0].frame])?,
    };

    let mut meta = DatasetMeta::new("ingest");
    meta.image_format = format;
    meta.gain = gains(&args.gain, &rig)?;
    meta.lighting = Lighting::Varying;
    meta.provenance.created_by = concat!("travatar-capture ", env!("CARGO_PKG_VERSION")).into();
    meta.provenance.origin = Some(format!(
        "{} with schedule {}",
        args.raw_dir.display(),
        args.schedule.display()
    ));
    if !dropped.is_empty() {
        let list: Vec<String> = dropped.iter().map(|(f, _)| f.to_string()).collect();
        meta.provenance.notes.push(format!(
            "dropped frames (missing in some camera): {}",
            list.join(", ")
        ));
    }
    if args.srgb {
        meta.provenance
            .notes
            .push("8-bit sRGB PNGs were linearised (IEC 61966-2-1)".into());
    }
    let mut writer = DatasetWriter::create(&args.out, &rig, meta)?;
    let bar = ProgressBar::new((kept.len() * rig.cameras.len()) as u64);
    bar.set_style(
        ProgressStyle::with_template("ingest {bar:40} {pos}/{len} images ({eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    for f in &kept {
        writer.write_frame(FrameRecord {
            index: f.frame,
            time: f.time,
            segment: args.segment.clone(),
            light: f.light.clone(),
            head_pose: None,
        })?;
        for (cam, frames) in rig.cameras.iter().zip(&per_camera) {
            let src = &frames[&f.frame];
            let info = probe(src)?;
            if info.sample == SampleKind::U8 {
                if !args.srgb {
                    bail!(
                        "{}: an 8-bit PNG is an sRGB preview, not linear data; give 16-bit linear PNG or EXR, or pass --srgb to linearise it",
                        src.display()
                    );
                }
                writer
                    .write_image(&cam.name, f.frame, &read_srgb_png(src)?)
                    .with_context(|| format!("from {}", src.display()))?;
            } else {
                writer
                    .write_image_file(&cam.name, f.frame, src)
                    .with_context(|| format!("from {}", src.display()))?;
            }
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    writer.finish()?;
    for w in &warnings {
        eprintln!("warning: {w}");
    }
    for (f, missing) in &dropped {
        eprintln!("dropped frame {f}: missing in {}", missing.join(", "));
    }
    eprintln!(
        "ingest: {} frames x {} cameras -> {} ({} of {} scheduled frames dropped, format {})",
        kept.len(),
        rig.cameras.len(),
        args.out.display(),
        dropped.len(),
        schedule.len(),
        format.name()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_numbers_are_the_last_digits_of_the_stem() {
        assert_eq!(frame_number("000123"), Some(123));
        assert_eq!(frame_number("cam400002_f123"), Some(123));
        assert_eq!(frame_number("img-0123-final"), Some(123));
        assert_eq!(frame_number("frame"), None);
    }
}
