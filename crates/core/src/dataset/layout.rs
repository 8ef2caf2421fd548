//! Where each file of a dataset lives, relative to its folder.

use crate::imageio::ImageFormat;
use std::path::{Path, PathBuf};

/// The manifest.
pub const MANIFEST: &str = "dataset.json";
/// The rig.
pub const RIG: &str = "rig.json";
/// The per-frame records.
pub const FRAMES: &str = "frames.jsonl";
/// The test frames' records.
pub const TEST_FRAMES: &str = "test/frames.jsonl";
/// The blendshape weights.
pub const BLENDSHAPES: &str = "blendshapes.csv";
/// The template mesh.
pub const TEMPLATE: &str = "template.glb";
/// Present while a writer is filling the folder; removed by `finish`.
pub const IN_PROGRESS: &str = ".travatar-dataset-writing";

/// Every top-level entry a dataset may have (what an overwrite clears).
pub const ENTRIES: &[&str] = &[
    MANIFEST,
    RIG,
    FRAMES,
    BLENDSHAPES,
    TEMPLATE,
    IN_PROGRESS,
    "images",
    "backgrounds",
    "test",
];

/// The paths of a dataset folder.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Layout {
    dir: PathBuf,
    ext: &'static str,
}

fn frame_file(index: u64, ext: &str) -> String {
    format!("{index:06}.{ext}")
}

impl Layout {
    /// The layout of `dir` with images in `format`.
    pub fn new(dir: &Path, format: ImageFormat) -> Layout {
        Layout {
            dir: dir.to_path_buf(),
            ext: format.extension(),
        }
    }

    /// The dataset folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// A file of the folder by its relative name (e.g. [`FRAMES`]).
    pub fn file(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    /// `images/<camera>/<frame:06>.<ext>`.
    pub fn image(&self, camera: &str, frame: u64) -> PathBuf {
        self.dir
            .join("images")
            .join(camera)
            .join(frame_file(frame, self.ext))
    }

    /// `backgrounds/<camera>/<frame:06>.<ext>`.
    pub fn background(&self, camera: &str, frame: u64) -> PathBuf {
        self.dir
            .join("backgrounds")
            .join(camera)
            .join(frame_file(frame, self.ext))
    }

    /// `backgrounds/<camera>.<ext>`: the static plate.
    pub fn static_background(&self, camera: &str) -> PathBuf {
        self.dir
            .join("backgrounds")
            .join(format!("{camera}.{}", self.ext))
    }

    /// `test/images/<camera>/<index:06>.<ext>`.
    pub fn test_image(&self, camera: &str, index: u64) -> PathBuf {
        self.dir
            .join("test/images")
            .join(camera)
            .join(frame_file(index, self.ext))
    }

    /// `test/masks/<camera>/<index:06>.png`: the subject's coverage in test
    /// frame `index` (8-bit grey, any image format; [`super::mask`]).
    pub fn test_mask(&self, camera: &str, index: u64) -> PathBuf {
        self.dir
            .join("test/masks")
            .join(camera)
            .join(frame_file(index, "png"))
    }

    /// `test/regions/<camera>/<index:06>.png`: which part of the subject
    /// each pixel of test frame `index` shows (8-bit grey labels;
    /// [`super::regions`]).
    pub fn test_regions(&self, camera: &str, index: u64) -> PathBuf {
        self.dir
            .join("test/regions")
            .join(camera)
            .join(frame_file(index, "png"))
    }

    /// `test/backgrounds/<camera>/<index:06>.<ext>`.
    pub fn test_background(&self, camera: &str, index: u64) -> PathBuf {
        self.dir
            .join("test/backgrounds")
            .join(camera)
            .join(frame_file(index, self.ext))
    }
}
