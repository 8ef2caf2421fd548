//! Up-front checks of every image file a dataset's records need: present,
//! of the camera's size and channels and of the manifest's sample type.
//! Headers only, in parallel.

use super::layout::{self, Layout};
use super::manifest::{Backgrounds, Manifest};
use super::records::{FrameRecord, TestFrameRecord};
use crate::imageio::{ImageFormat, ImageInfo, SampleKind, probe};
use crate::rig::{Camera, Rig};
use crate::{Error, Result};
use rayon::prelude::*;
use std::path::PathBuf;

/// Which file of a (camera, record) pair.
#[derive(Clone, Copy, Debug)]
enum Kind {
    Image,
    Background,
    StaticBackground,
    TestImage,
    TestBackground,
}

/// One file to check: its kind, camera (rig index) and record (position in
/// its records file).
#[derive(Clone, Copy, Debug)]
struct Item {
    kind: Kind,
    camera: usize,
    record: usize,
}

/// What [`check_images`] checks against.
pub(crate) struct Need<'a> {
    pub(crate) layout: &'a Layout,
    pub(crate) manifest: &'a Manifest,
    pub(crate) rig: &'a Rig,
    pub(crate) frames: &'a [FrameRecord],
    pub(crate) test_frames: &'a [TestFrameRecord],
}

impl Need<'_> {
    fn path(&self, it: Item) -> PathBuf {
        let cam = self.rig.cameras[it.camera].name.as_str();
        let f = |r: usize| self.frames[r].index;
        let t = |r: usize| self.test_frames[r].index;
        match it.kind {
            Kind::Image => self.layout.image(cam, f(it.record)),
            Kind::Background => self.layout.background(cam, f(it.record)),
            Kind::StaticBackground => self.layout.static_background(cam),
            Kind::TestImage => self.layout.test_image(cam, t(it.record)),
            Kind::TestBackground => self.layout.test_background(cam, t(it.record)),
        }
    }

    /// Where the need comes from, for messages.
    fn origin(&self, it: Item) -> String {
        let cam = &self.rig.cameras[it.camera].name;
        let line = it.record + 1;
        match it.kind {
            Kind::Image | Kind::Background => format!(
                "camera {cam:?}, frame {} ({} line {line})",
                self.frames[it.record].index,
                layout::FRAMES
            ),
            Kind::TestImage | Kind::TestBackground => format!(
                "camera {cam:?}, test frame {} ({} line {line})",
                self.test_frames[it.record].index,
                layout::TEST_FRAMES
            ),
            Kind::StaticBackground => {
                format!("camera {cam:?}, static background (dataset.json backgrounds \"static\")")
            }
        }
    }

    fn items(&self) -> Vec<Item> {
        let bg = self.manifest.backgrounds;
        let mut items = Vec::new();
        for camera in 0..self.rig.cameras.len() {
            let mut add = |kind, n: usize| {
                items.extend((0..n).map(|record| Item {
                    kind,
                    camera,
                    record,
                }))
            };
            add(Kind::Image, self.frames.len());
            add(Kind::TestImage, self.test_frames.len());
            match bg {
                Backgrounds::PerFrame => {
                    add(Kind::Background, self.frames.len());
                    add(Kind::TestBackground, self.test_frames.len());
                }
                Backgrounds::Static => add(Kind::StaticBackground, 1),
                Backgrounds::None => {}
            }
        }
        items
    }
}

/// Why an image of this size and channels does not fit the camera, if it
/// does not.
pub(crate) fn shape_misfit(
    (width, height): (u32, u32),
    channels: u8,
    alpha: bool,
    cam: &Camera,
) -> Option<String> {
    if (width, height) != (cam.width, cam.height) {
        return Some(format!(
            "image is {width}x{height}, the rig's camera {:?} is {}x{}",
            cam.name, cam.width, cam.height
        ));
    }
    let want = super::expected_channels(cam);
    if channels != want || alpha {
        return Some(format!(
            "image has {channels} colour channel(s){}, the {} camera {:?} needs {want} without alpha",
            if alpha { " and alpha" } else { "" },
            if cam.mono { "monochrome" } else { "colour" },
            cam.name
        ));
    }
    None
}

/// Why a header does not fit the camera and the dataset's image format, if
/// it does not.
pub(crate) fn misfit(info: &ImageInfo, cam: &Camera, format: ImageFormat) -> Option<String> {
    if let Some(m) = shape_misfit((info.width, info.height), info.channels, info.alpha, cam) {
        return Some(m);
    }
    let ok = match format {
        ImageFormat::Png16 => info.sample == SampleKind::U16,
        ImageFormat::ExrHalf | ImageFormat::ExrFloat => {
            matches!(info.sample, SampleKind::F16 | SampleKind::F32)
        }
    };
    if !ok {
        return Some(format!(
            "samples are {:?}, dataset.json says image_format {:?}",
            info.sample,
            format.name()
        ));
    }
    None
}

/// Checks every image file the records need; the error names the first bad
/// file (in camera, then record order), what needed it and how many other
/// files are bad.
pub(crate) fn check_images(need: &Need<'_>) -> Result<()> {
    let items = need.items();
    let format = need.manifest.image_format;
    let mut bad: Vec<(usize, String)> = items
        .par_iter()
        .enumerate()
        .filter_map(|(i, &it)| {
            let path = need.path(it);
            let cam = &need.rig.cameras[it.camera];
            let why = match probe(&path) {
                Ok(info) => misfit(&info, cam, format)?,
                Err(Error::Io { error, .. }) if error.kind() == std::io::ErrorKind::NotFound => {
                    "missing".to_string()
                }
                Err(Error::Io { error, .. }) => format!("cannot be read: {error}"),
                Err(e) => e.to_string(),
            };
            Some((i, why))
        })
        .collect();
    if bad.is_empty() {
        return Ok(());
    }
    bad.sort_by_key(|(i, _)| *i);
    let (i, why) = &bad[0];
    let it = items[*i];
    let path = need.path(it);
    let why = why
        .strip_prefix(&format!("{}: ", path.display()))
        .unwrap_or(why);
    let more = match bad.len() - 1 {
        0 => String::new(),
        n => format!("; {n} more image file(s) are missing or wrong"),
    };
    Err(Error::format(
        &path,
        format!("{why} (needed by {}){more}", need.origin(it)),
    ))
}
