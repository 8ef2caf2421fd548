//! `travatar-train sheet`: a contact sheet of held-out test frames at one
//! camera, ground truth beside one render per package (`--package` given
//! more than once: e.g. the old and the new demo avatar), in sRGB. Rows are
//! the test frames' environment maps, columns the first held-out
//! expressions, each expression a group of tiles `ground truth | package 1 |
//! package 2 ...`. The renders are eval's ([`super::package::PackageAvatar`]).

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use travatar_core::dataset::Dataset;
use travatar_core::scene::write_png;

use super::avatar::{FrameRef, Scored};
use super::package::PackageAvatar;
use crate::data::encoder_cameras;
use crate::infer::{ViewLight, plate, target_units};

/// Options of [`write_sheet`].
#[derive(Clone, Debug)]
pub struct SheetOptions {
    /// Dataset folder (with test frames).
    pub data: PathBuf,
    /// The packages, one column each.
    pub packages: Vec<PathBuf>,
    /// The camera (default: the front encoder camera `fit` would choose).
    pub camera: Option<String>,
    /// Held-out expressions shown (the first ones).
    pub expressions: usize,
    /// ONNX Runtime intra-op threads.
    pub threads: usize,
    /// The PNG to write.
    pub out: PathBuf,
}

/// Writes the sheet; returns its size in pixels.
pub fn write_sheet(opts: &SheetOptions) -> Result<(usize, usize)> {
    if opts.packages.is_empty() {
        bail!("sheet: no --package given");
    }
    let ds = Dataset::open(&opts.data)?;
    if ds.test_frames().is_empty() {
        bail!("dataset {} has no test frames", ds.dir().display());
    }
    let avatars = opts
        .packages
        .iter()
        .map(|p| PackageAvatar::open(p, &ds, opts.threads))
        .collect::<Result<Vec<_>>>()?;
    let name = match &opts.camera {
        Some(c) => c.clone(),
        None => {
            let all: Vec<String> = ds.rig().cameras.iter().map(|c| c.name.clone()).collect();
            encoder_cameras(ds.rig(), &all)?[0].clone()
        }
    };
    let ci = ds
        .rig()
        .cameras
        .iter()
        .position(|c| c.name == name)
        .with_context(|| format!("camera {name:?} is not in the dataset's rig"))?;
    let cam = &ds.rig().cameras[ci];
    let mut envs: Vec<&str> = Vec::new();
    let mut segments: Vec<&str> = Vec::new();
    for t in ds.test_frames() {
        if !envs.contains(&t.env.as_str()) {
            envs.push(&t.env);
        }
        if !segments.contains(&t.segment.as_str()) && segments.len() < opts.expressions {
            segments.push(&t.segment);
        }
    }
    let (w, h) = (cam.width as usize, cam.height as usize);
    let per = 1 + avatars.len();
    let (cols, rows) = (segments.len() * per, envs.len());
    let (sw, sh) = (cols * w, rows * h);
    let mut sheet = vec![0f32; 3 * sw * sh];
    let gain = ds.manifest().gain_of(&name);
    for t in ds.test_frames() {
        let (Some(r), Some(s)) = (
            envs.iter().position(|e| *e == t.env),
            segments.iter().position(|s| *s == t.segment),
        ) else {
            continue;
        };
        let f = FrameRef {
            index: t.index,
            test: true,
            head_pose: t.head_pose.as_ref(),
            blendshapes: t.blendshapes.as_deref(),
        };
        let mut tiles = vec![target_units(&*ds.test_image(&name, t.index)?, gain)];
        let bg = plate(&ds, &name, t.index, true)?;
        for a in &avatars {
            let prepared = a.frame(&ds, &f)?;
            let l = &t.light;
            let view = a.render(
                &prepared,
                ViewLight::Rgb(&l.r, &l.g, &l.b),
                cam,
                ci,
                gain,
                bg.as_deref(),
            )?;
            tiles.push(view.image);
        }
        for (k, tile) in tiles.iter().enumerate() {
            let (x0, y0) = ((s * per + k) * w, r * h);
            for y in 0..h {
                let dst = 3 * ((y0 + y) * sw + x0);
                sheet[dst..dst + 3 * w].copy_from_slice(&tile[3 * y * w..3 * (y + 1) * w]);
            }
        }
    }
    write_png(&opts.out, sw, sh, &sheet, true)?;
    Ok((sw, sh))
}
