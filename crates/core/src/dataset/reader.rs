//! [`Dataset`]: opens a dataset v1 folder, validating everything up front,
//! and loads images on demand through a bounded cache.

use super::blendshapes::Blendshapes;
use super::cache::ImageCache;
use super::layout::{self, Layout};
use super::manifest::{Backgrounds, Lighting, Manifest};
use super::records::{FrameRecord, TestFrameRecord, parse_jsonl};
use super::validate::{Need, check_images, shape_misfit};
use crate::imageio::{LinearImage, read_image};
use crate::mesh::{Mesh, load_gltf};
use crate::rig::Rig;
use crate::{Error, Result, io};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Default budget of the image cache: 1 GiB of samples.
pub const DEFAULT_CACHE_BYTES: usize = 1 << 30;

/// An opened, validated dataset. Records, rig and manifest are in memory;
/// images are read when asked for and kept in a least-recently-used cache.
/// `Dataset` is `Sync`: threads may load images at once.
#[derive(Debug)]
pub struct Dataset {
    layout: Layout,
    manifest: Manifest,
    rig: Rig,
    frames: Vec<FrameRecord>,
    test_frames: Vec<TestFrameRecord>,
    blendshapes: Option<Blendshapes>,
    cache: ImageCache,
}

fn parse_manifest(path: &Path) -> Result<Manifest> {
    let text = io::read_to_string(path)?;
    serde_json::from_str(&text)
        .map_err(|e| Error::format(path, format!("not a valid dataset manifest: {e}")))
}

fn check_test_blendshapes(b: &Blendshapes, tests: &[TestFrameRecord], path: &Path) -> Result<()> {
    for t in tests {
        if let Some(w) = &t.blendshapes
            && w.len() != b.names.len()
        {
            return Err(Error::format(
                path,
                format!(
                    "test frame {}: {} blendshape weights, blendshapes.csv names {}",
                    t.index,
                    w.len(),
                    b.names.len()
                ),
            ));
        }
    }
    Ok(())
}

fn check_blendshapes(b: &Blendshapes, frames: &[FrameRecord], path: &Path) -> Result<()> {
    for (r, ((frame, _), f)) in b.rows.iter().zip(frames).enumerate() {
        if *frame != f.index {
            return Err(Error::format(
                path,
                format!(
                    "line {}: row for frame {frame}, but {} line {} is frame {} (one row per frame, in order)",
                    r + 2,
                    layout::FRAMES,
                    r + 1,
                    f.index
                ),
            ));
        }
    }
    if b.rows.len() != frames.len() {
        return Err(Error::format(
            path,
            format!(
                "{} rows for the {} frames of {} (one row per frame)",
                b.rows.len(),
                frames.len(),
                layout::FRAMES
            ),
        ));
    }
    Ok(())
}

/// Fixed lighting: every light vector equals the first.
fn check_fixed(frames: &[FrameRecord], path: &Path) -> Result<()> {
    if let Some(first) = frames.first()
        && let Some(i) = frames.iter().position(|f| f.light != first.light)
    {
        return Err(Error::format(
            path,
            format!(
                "line {}: light differs from line 1, but dataset.json says lighting \"fixed\"",
                i + 1
            ),
        ));
    }
    Ok(())
}

impl Dataset {
    /// Opens and validates the dataset in `dir` with a cache of
    /// [`DEFAULT_CACHE_BYTES`].
    pub fn open(dir: &Path) -> Result<Dataset> {
        Dataset::open_with_cache(dir, DEFAULT_CACHE_BYTES)
    }

    /// Opens and validates the dataset in `dir`, keeping at most
    /// `cache_bytes` of decoded images in memory.
    ///
    /// Validation reads the manifest, rig, records, blendshapes and the
    /// header of every image the records need (in parallel); the first
    /// problem is returned, naming the file and line.
    pub fn open_with_cache(dir: &Path, cache_bytes: usize) -> Result<Dataset> {
        if dir.join(layout::IN_PROGRESS).exists() {
            return Err(Error::format(
                dir,
                format!(
                    "the dataset was not finished: its writer did not complete ({} is still there); write it again",
                    layout::IN_PROGRESS
                ),
            ));
        }
        let manifest_path = dir.join(layout::MANIFEST);
        if !manifest_path.exists() && dir.is_dir() {
            return Err(Error::format(
                dir,
                format!("not a travatar dataset: no {}", layout::MANIFEST),
            ));
        }
        let manifest = parse_manifest(&manifest_path)?;
        let rig = Rig::load(&dir.join(layout::RIG))?;
        manifest
            .validate(&rig)
            .map_err(|m| Error::format(&manifest_path, m))?;
        let layout = Layout::new(dir, manifest.image_format);
        let n = rig.n_lights();

        let frames_path = layout.file(layout::FRAMES);
        let frames: Vec<FrameRecord> =
            parse_jsonl(&io::read_to_string(&frames_path)?, &frames_path, n)?;
        if frames.is_empty() {
            return Err(Error::format(&frames_path, "no frames"));
        }
        if frames.len() != manifest.frames {
            return Err(Error::format(
                &manifest_path,
                format!(
                    "frames: {}, but {} has {} lines",
                    manifest.frames,
                    layout::FRAMES,
                    frames.len()
                ),
            ));
        }
        if manifest.lighting == Lighting::Fixed {
            check_fixed(&frames, &frames_path)?;
        }

        let test_path = layout.file(layout::TEST_FRAMES);
        let test_frames: Vec<TestFrameRecord> = if manifest.test_frames > 0 {
            parse_jsonl(&io::read_to_string(&test_path)?, &test_path, n)?
        } else if test_path.exists() {
            return Err(Error::format(
                &manifest_path,
                format!("test_frames: 0, but {} exists", layout::TEST_FRAMES),
            ));
        } else {
            Vec::new()
        };
        if test_frames.len() != manifest.test_frames {
            return Err(Error::format(
                &manifest_path,
                format!(
                    "test_frames: {}, but {} has {} lines",
                    manifest.test_frames,
                    layout::TEST_FRAMES,
                    test_frames.len()
                ),
            ));
        }

        let blendshapes = match &manifest.blendshapes {
            Some(name) => {
                let path = layout.file(name);
                let b = Blendshapes::parse(&io::read_to_string(&path)?, &path)?;
                check_blendshapes(&b, &frames, &path)?;
                check_test_blendshapes(&b, &test_frames, &layout.file(layout::TEST_FRAMES))?;
                Some(b)
            }
            None if layout.file(layout::BLENDSHAPES).exists() => {
                return Err(Error::format(
                    &manifest_path,
                    format!(
                        "{} exists but the manifest has no \"blendshapes\" entry",
                        layout::BLENDSHAPES
                    ),
                ));
            }
            None => {
                if let Some(t) = test_frames.iter().find(|t| t.blendshapes.is_some()) {
                    return Err(Error::format(
                        layout.file(layout::TEST_FRAMES),
                        format!(
                            "test frame {} has blendshapes, but the dataset has no blendshapes.csv to name them",
                            t.index
                        ),
                    ));
                }
                None
            }
        };
        if let Some(name) = &manifest.template {
            let path = layout.file(name);
            if !path.is_file() {
                return Err(Error::format(
                    &path,
                    format!("missing (dataset.json names it as the template \"{name}\")"),
                ));
            }
        }

        check_images(&Need {
            layout: &layout,
            manifest: &manifest,
            rig: &rig,
            frames: &frames,
            test_frames: &test_frames,
        })?;
        Ok(Dataset {
            layout,
            manifest,
            rig,
            frames,
            test_frames,
            blendshapes,
            cache: ImageCache::new(cache_bytes),
        })
    }

    /// The dataset folder.
    pub fn dir(&self) -> &Path {
        self.layout.dir()
    }

    /// The paths of the folder's files.
    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// The manifest (`dataset.json`).
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// The rig (`rig.json`).
    pub fn rig(&self) -> &Rig {
        &self.rig
    }

    /// The frame records, in file order (indices increasing).
    pub fn frames(&self) -> &[FrameRecord] {
        &self.frames
    }

    /// The record of frame `index`, if the dataset has it.
    pub fn frame(&self, index: u64) -> Option<&FrameRecord> {
        self.frames
            .binary_search_by_key(&index, |f| f.index)
            .ok()
            .map(|i| &self.frames[i])
    }

    /// The test frame records (empty when the dataset has none).
    pub fn test_frames(&self) -> &[TestFrameRecord] {
        &self.test_frames
    }

    /// The blendshape weights, if the dataset has them.
    pub fn blendshapes(&self) -> Option<&Blendshapes> {
        self.blendshapes.as_ref()
    }

    /// Loads the template mesh, if the dataset has one.
    pub fn template(&self) -> Result<Option<Mesh>> {
        self.manifest
            .template
            .as_ref()
            .map(|name| load_gltf(&self.layout.file(name)))
            .transpose()
    }

    /// Number of images in the cache and their size in bytes.
    pub fn cache_usage(&self) -> (usize, usize) {
        self.cache.usage()
    }

    fn camera_index(&self, camera: &str) -> Result<usize> {
        self.rig
            .cameras
            .iter()
            .position(|c| c.name == camera)
            .ok_or_else(|| {
                Error::invalid(format!(
                    "dataset {}: no camera {camera:?} in the rig",
                    self.dir().display()
                ))
            })
    }

    fn load(&self, camera: usize, path: PathBuf) -> Result<Arc<LinearImage>> {
        if let Some(img) = self.cache.get(&path) {
            return Ok(img);
        }
        let cam = &self.rig.cameras[camera];
        let img = read_image(&path, self.manifest.gain_of(&cam.name))?;
        if let Some(m) = shape_misfit((img.width, img.height), img.channels, false, cam) {
            return Err(Error::format(&path, m));
        }
        let img = Arc::new(img);
        self.cache.insert(&path, img.clone());
        Ok(img)
    }

    fn frame_index(&self, index: u64) -> Result<u64> {
        self.frame(index).map(|f| f.index).ok_or_else(|| {
            Error::invalid(format!(
                "dataset {}: no frame {index} in {}",
                self.dir().display(),
                layout::FRAMES
            ))
        })
    }

    fn test_index(&self, index: u64) -> Result<u64> {
        self.test_frames
            .binary_search_by_key(&index, |f| f.index)
            .map(|_| index)
            .map_err(|_| {
                Error::invalid(format!(
                    "dataset {}: no test frame {index} in {}",
                    self.dir().display(),
                    layout::TEST_FRAMES
                ))
            })
    }

    /// The image of `camera` at frame `frame` (linear radiance; PNG samples
    /// divided by `65535 * gain`).
    pub fn image(&self, camera: &str, frame: u64) -> Result<Arc<LinearImage>> {
        let c = self.camera_index(camera)?;
        let f = self.frame_index(frame)?;
        self.load(c, self.layout.image(camera, f))
    }

    /// The background plate of `camera` for frame `frame`: the per-frame
    /// plate, or the camera's static plate; an error when the dataset has
    /// no backgrounds.
    pub fn background(&self, camera: &str, frame: u64) -> Result<Arc<LinearImage>> {
        let c = self.camera_index(camera)?;
        let f = self.frame_index(frame)?;
        match self.manifest.backgrounds {
            Backgrounds::PerFrame => self.load(c, self.layout.background(camera, f)),
            Backgrounds::Static => self.load(c, self.layout.static_background(camera)),
            Backgrounds::None => Err(self.no_backgrounds()),
        }
    }

    fn no_backgrounds(&self) -> Error {
        Error::invalid(format!(
            "dataset {}: has no background plates (dataset.json: backgrounds \"none\")",
            self.dir().display()
        ))
    }

    /// The ground-truth image of `camera` for test frame `index`.
    pub fn test_image(&self, camera: &str, index: u64) -> Result<Arc<LinearImage>> {
        let c = self.camera_index(camera)?;
        let i = self.test_index(index)?;
        self.load(c, self.layout.test_image(camera, i))
    }

    /// The subject's coverage in test frame `index` as `camera` saw it
    /// (`test/masks/`, values in `[0, 1]`), or `None` when the dataset has
    /// no mask file for it ([`super::mask`] says what stands in).
    pub fn test_mask(&self, camera: &str, index: u64) -> Result<Option<Vec<f32>>> {
        self.test_map(camera, index, Layout::test_mask, super::mask::read_mask)
    }

    /// The region map of test frame `index` as `camera` saw it
    /// (`test/regions/`, labels of [`super::regions::Region`], 0 for none),
    /// or `None` when the dataset has no region map for it.
    pub fn test_regions(&self, camera: &str, index: u64) -> Result<Option<Vec<u8>>> {
        self.test_map(
            camera,
            index,
            Layout::test_regions,
            super::regions::read_regions,
        )
    }

    /// An optional per-pixel map of test frame `index` as `camera` saw it
    /// (its path from `path_of`), read at the camera's size, or `None`
    /// when the dataset has no such file.
    fn test_map<T>(
        &self,
        camera: &str,
        index: u64,
        path_of: fn(&Layout, &str, u64) -> PathBuf,
        read: fn(&Path, u32, u32) -> Result<T>,
    ) -> Result<Option<T>> {
        let c = self.camera_index(camera)?;
        let i = self.test_index(index)?;
        let path = path_of(&self.layout, camera, i);
        if !path.exists() {
            return Ok(None);
        }
        let cam = &self.rig.cameras[c];
        read(&path, cam.width, cam.height).map(Some)
    }

    /// The background plate of `camera` for test frame `index`.
    pub fn test_background(&self, camera: &str, index: u64) -> Result<Arc<LinearImage>> {
        let c = self.camera_index(camera)?;
        let i = self.test_index(index)?;
        match self.manifest.backgrounds {
            Backgrounds::PerFrame => self.load(c, self.layout.test_background(camera, i)),
            Backgrounds::Static => self.load(c, self.layout.static_background(camera)),
            Backgrounds::None => Err(self.no_backgrounds()),
        }
    }
}
