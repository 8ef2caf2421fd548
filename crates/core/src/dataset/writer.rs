//! [`DatasetWriter`]: writes a dataset v1 folder, every file atomically.

use super::blendshapes::Blendshapes;
use super::layout::{self, Layout};
use super::manifest::{
    Backgrounds, DATASET_VERSION, DatasetMeta, Lighting, Manifest, check_gains, check_split,
};
use super::records::{FrameRecord, TestFrameRecord, check_order, to_jsonl};
use super::validate::misfit;
use crate::imageio::{LinearImage, lower_extension, probe, read_image, write_image};
use crate::mesh::{Mesh, save_mesh};
use crate::rig::{Camera, Rig};
use crate::{Error, Result, io};
use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// The kinds of per-camera image files.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
enum Kind {
    Image,
    Background,
    StaticBackground,
    TestImage,
    TestBackground,
}

/// Writes a dataset folder. Create it with [`DatasetWriter::create`], add
/// frame records, images and the optional parts in any order (image writes
/// take `&self`, so threads may write images at once), then call
/// [`DatasetWriter::finish`], which checks that every image the records
/// need was written and writes `frames.jsonl` and `dataset.json`.
///
/// Until `finish` succeeds, the folder holds a marker file
/// (`.travatar-dataset-writing`) and [`super::Dataset::open`] refuses it.
#[derive(Debug)]
pub struct DatasetWriter {
    layout: Layout,
    rig: Rig,
    meta: DatasetMeta,
    frames: Vec<FrameRecord>,
    test_frames: Vec<TestFrameRecord>,
    blendshapes: Option<Blendshapes>,
    template: bool,
    written: Mutex<HashSet<(Kind, usize, u64)>>,
}

/// Makes `dir` ready for a new dataset: creates it, or clears the entries of
/// an earlier dataset in it; refuses a non-empty folder that is not one.
fn prepare_folder(dir: &Path) -> Result<()> {
    if dir.exists() {
        let entries: Vec<_> = std::fs::read_dir(dir)
            .map_err(|e| Error::io(dir, e))?
            .collect::<std::io::Result<_>>()
            .map_err(|e| Error::io(dir, e))?;
        let is_dataset =
            dir.join(layout::MANIFEST).is_file() || dir.join(layout::IN_PROGRESS).is_file();
        if !entries.is_empty() && !is_dataset {
            return Err(Error::invalid(format!(
                "refusing to write a dataset into {}: the folder is not empty and is not a dataset (it has no {}); choose a new or empty folder",
                dir.display(),
                layout::MANIFEST
            )));
        }
        for name in layout::ENTRIES {
            let p = dir.join(name);
            let r = if p.is_dir() {
                std::fs::remove_dir_all(&p)
            } else if p.exists() {
                std::fs::remove_file(&p)
            } else {
                Ok(())
            };
            r.map_err(|e| Error::io(&p, e))?;
        }
    }
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))
}

impl DatasetWriter {
    /// Starts a dataset in `dir` for `rig`: checks the metadata against the
    /// rig, prepares the folder (new, empty, or an earlier dataset, whose
    /// files are removed; any other non-empty folder is refused) and writes
    /// `rig.json`.
    pub fn create(dir: &Path, rig: &Rig, meta: DatasetMeta) -> Result<DatasetWriter> {
        let refuse = |m: String| {
            Error::invalid(format!(
                "cannot write a dataset into {}: {m}",
                dir.display()
            ))
        };
        rig.validate().map_err(|m| refuse(format!("rig: {m}")))?;
        check_gains(&meta.gain, rig).map_err(refuse)?;
        if let Some(s) = &meta.split {
            check_split(s, rig).map_err(refuse)?;
        }
        if meta.backgrounds == Backgrounds::Static && meta.lighting == Lighting::Varying {
            return Err(refuse(
                "static background plates need fixed lighting (under varying lighting the background changes with every pattern)".into(),
            ));
        }
        prepare_folder(dir)?;
        let layout = Layout::new(dir, meta.image_format);
        io::write_atomic(
            &layout.file(layout::IN_PROGRESS),
            b"a travatar dataset is being written here\n",
        )?;
        rig.save(&layout.file(layout::RIG))?;
        Ok(DatasetWriter {
            layout,
            rig: rig.clone(),
            meta,
            frames: Vec::new(),
            test_frames: Vec::new(),
            blendshapes: None,
            template: false,
            written: Mutex::new(HashSet::new()),
        })
    }

    /// The dataset folder's paths.
    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// The rig being written.
    pub fn rig(&self) -> &Rig {
        &self.rig
    }

    /// The frame records added so far.
    pub fn frames(&self) -> &[FrameRecord] {
        &self.frames
    }

    /// Adds a frame record: its light vector must have one value per rig
    /// light, and its index must be larger than the previous record's.
    pub fn write_frame(&mut self, record: FrameRecord) -> Result<()> {
        let at = format!("frame {}", record.index);
        record
            .validate(self.rig.n_lights())
            .map_err(|m| Error::invalid(format!("{at}: {m}")))?;
        check_order(self.frames.last().map(|f| f.index), record.index)
            .map_err(|m| Error::invalid(format!("{at}: {m}")))?;
        if self.meta.lighting == Lighting::Fixed
            && let Some(first) = self.frames.first()
            && first.light != record.light
        {
            return Err(Error::invalid(format!(
                "{at}: the lighting is fixed but the light vector differs from frame {}'s",
                first.index
            )));
        }
        self.frames.push(record);
        Ok(())
    }

    /// Adds a test frame record (indices increase, lights per channel of
    /// the rig's length).
    pub fn write_test_frame(&mut self, record: TestFrameRecord) -> Result<()> {
        let at = format!("test frame {}", record.index);
        record
            .validate(self.rig.n_lights())
            .map_err(|m| Error::invalid(format!("{at}: {m}")))?;
        check_order(self.test_frames.last().map(|f| f.index), record.index)
            .map_err(|m| Error::invalid(format!("{at}: {m}")))?;
        self.test_frames.push(record);
        Ok(())
    }

    fn put(&self, kind: Kind, camera: &str, index: u64, image: &LinearImage) -> Result<PathBuf> {
        let path = match kind {
            Kind::Image => self.layout.image(camera, index),
            Kind::Background => self.layout.background(camera, index),
            Kind::StaticBackground => self.layout.static_background(camera),
            Kind::TestImage => self.layout.test_image(camera, index),
            Kind::TestBackground => self.layout.test_background(camera, index),
        };
        let refuse =
            |m: String| Error::invalid(format!("refusing to write {}: {m}", path.display()));
        let (ci, cam) = self.camera(camera, &path)?;
        image.validate().map_err(refuse)?;
        if (image.width, image.height) != (cam.width, cam.height) {
            return Err(refuse(format!(
                "image is {}x{}, camera {camera:?} is {}x{} in the rig",
                image.width, image.height, cam.width, cam.height
            )));
        }
        let want = super::expected_channels(cam);
        if image.channels != want {
            return Err(refuse(format!(
                "image has {} channels, camera {camera:?} needs {want} ({})",
                image.channels,
                if cam.mono { "monochrome" } else { "colour" }
            )));
        }
        let gain = self.meta.gain.get(camera).copied().unwrap_or(1.0);
        write_image(&path, image, self.meta.image_format, gain)?;
        self.record(kind, ci, index)?;
        Ok(path)
    }

    /// The rig camera `name` and its index; `path` names the file in the
    /// error.
    fn camera(&self, name: &str, path: &Path) -> Result<(usize, &Camera)> {
        self.rig
            .cameras
            .iter()
            .enumerate()
            .find(|(_, c)| c.name == name)
            .ok_or_else(|| {
                Error::invalid(format!(
                    "refusing to write {}: the rig has no camera {name:?}",
                    path.display()
                ))
            })
    }

    fn record(&self, kind: Kind, camera: usize, index: u64) -> Result<()> {
        self.written
            .lock()
            .map_err(|_| Error::invalid("dataset writer: a writing thread panicked"))?
            .insert((kind, camera, index));
        Ok(())
    }

    fn needs_backgrounds(&self, want: Backgrounds, what: &str) -> Result<()> {
        if self.meta.backgrounds != want {
            return Err(Error::invalid(format!(
                "{}: cannot write {what}: the dataset was created with backgrounds {:?}",
                self.layout.dir().display(),
                self.meta.backgrounds
            )));
        }
        Ok(())
    }

    /// Writes the image of `camera` at frame `frame`
    /// (`images/<camera>/<frame:06>.<ext>`); its size and channels must be
    /// the camera's (1 for monochrome cameras, 3 otherwise). Returns the path.
    pub fn write_image(&self, camera: &str, frame: u64, image: &LinearImage) -> Result<PathBuf> {
        self.put(Kind::Image, camera, frame, image)
    }

    /// Writes the image of `camera` at frame `frame` from an image file:
    /// copied byte for byte when it already is in the dataset's format (a
    /// 16-bit grey or RGB PNG for `png16`, whose samples then keep their
    /// meaning under the camera's gain; a half or float EXR for `exr-*`),
    /// otherwise decoded as linear data (16-bit PNG divided by the camera's
    /// gain, or EXR) and written in the dataset's format. 8-bit PNGs are
    /// refused: decode them with [`crate::imageio::read_srgb_png`] and use
    /// [`DatasetWriter::write_image`].
    pub fn write_image_file(&self, camera: &str, frame: u64, source: &Path) -> Result<PathBuf> {
        let (ci, cam) = self.camera(camera, source)?;
        let format = self.meta.image_format;
        let info = probe(source)?;
        let same_type = lower_extension(source).as_deref() == Some(format.extension());
        if same_type && misfit(&info, cam, format).is_none() {
            let path = self.layout.image(camera, frame);
            io::write_atomic(&path, &io::read(source)?)?;
            self.record(Kind::Image, ci, frame)?;
            return Ok(path);
        }
        let gain = self.meta.gain.get(camera).copied().unwrap_or(1.0);
        self.put(Kind::Image, camera, frame, &read_image(source, gain)?)
    }

    /// Writes the background plate of `camera` at frame `frame` (datasets
    /// with per-frame backgrounds).
    pub fn write_background(
        &self,
        camera: &str,
        frame: u64,
        image: &LinearImage,
    ) -> Result<PathBuf> {
        self.needs_backgrounds(Backgrounds::PerFrame, "a per-frame background")?;
        self.put(Kind::Background, camera, frame, image)
    }

    /// Writes the one background plate of `camera` (datasets with static
    /// backgrounds, fixed lighting only).
    pub fn write_static_background(&self, camera: &str, image: &LinearImage) -> Result<PathBuf> {
        self.needs_backgrounds(Backgrounds::Static, "a static background")?;
        self.put(Kind::StaticBackground, camera, 0, image)
    }

    /// Writes the ground-truth image of `camera` for test frame `index`.
    pub fn write_test_image(
        &self,
        camera: &str,
        index: u64,
        image: &LinearImage,
    ) -> Result<PathBuf> {
        self.put(Kind::TestImage, camera, index, image)
    }

    /// Writes the background plate of `camera` for test frame `index`
    /// (datasets with per-frame backgrounds).
    pub fn write_test_background(
        &self,
        camera: &str,
        index: u64,
        image: &LinearImage,
    ) -> Result<PathBuf> {
        self.needs_backgrounds(Backgrounds::PerFrame, "a per-frame test background")?;
        self.put(Kind::TestBackground, camera, index, image)
    }

    /// Writes the subject's coverage of test frame `index` as `camera` saw
    /// it (`test/masks/<camera>/<index:06>.png`; `width * height` values in
    /// `[0, 1]`). Masks are optional; eval uses them where present.
    pub fn write_test_mask(&self, camera: &str, index: u64, coverage: &[f32]) -> Result<PathBuf> {
        let path = self.layout.test_mask(camera, index);
        let (_, cam) = self.camera(camera, &path)?;
        super::mask::write_mask(&path, cam.width, cam.height, coverage)?;
        Ok(path)
    }

    /// Writes the region map of test frame `index` as `camera` saw it
    /// (`test/regions/<camera>/<index:06>.png`; `width * height` labels,
    /// [`super::regions::Region`] or 0). Region maps are optional; eval
    /// measures colour fidelity where present.
    pub fn write_test_regions(&self, camera: &str, index: u64, labels: &[u8]) -> Result<PathBuf> {
        let path = self.layout.test_regions(camera, index);
        let (_, cam) = self.camera(camera, &path)?;
        super::regions::write_regions(&path, cam.width, cam.height, labels)?;
        Ok(path)
    }

    /// Sets the blendshape weights (written by `finish`, which checks that
    /// there is one row per frame record, in order).
    pub fn set_blendshapes(&mut self, blendshapes: Blendshapes) -> Result<()> {
        blendshapes
            .validate()
            .map_err(|m| Error::invalid(format!("blendshapes: {m}")))?;
        self.blendshapes = Some(blendshapes);
        Ok(())
    }

    /// Writes the template mesh as `template.glb`.
    pub fn write_template(&mut self, mesh: &Mesh) -> Result<()> {
        save_mesh(mesh, &self.layout.file(layout::TEMPLATE))?;
        self.template = true;
        Ok(())
    }

    /// The first image a record needs that was not written, and how many
    /// are missing in all.
    fn missing(&self) -> Result<Option<(PathBuf, usize)>> {
        let written = self
            .written
            .lock()
            .map_err(|_| Error::invalid("dataset writer: a writing thread panicked"))?;
        let mut first = None;
        let mut count = 0;
        let mut need = |kind: Kind, ci: usize, index: u64, path: PathBuf| {
            if !written.contains(&(kind, ci, index)) {
                count += 1;
                first.get_or_insert(path);
            }
        };
        let per_frame = self.meta.backgrounds == Backgrounds::PerFrame;
        for (ci, cam) in self.rig.cameras.iter().enumerate() {
            let name = cam.name.as_str();
            for f in &self.frames {
                need(Kind::Image, ci, f.index, self.layout.image(name, f.index));
                if per_frame {
                    need(
                        Kind::Background,
                        ci,
                        f.index,
                        self.layout.background(name, f.index),
                    );
                }
            }
            for f in &self.test_frames {
                need(
                    Kind::TestImage,
                    ci,
                    f.index,
                    self.layout.test_image(name, f.index),
                );
                if per_frame {
                    need(
                        Kind::TestBackground,
                        ci,
                        f.index,
                        self.layout.test_background(name, f.index),
                    );
                }
            }
            if self.meta.backgrounds == Backgrounds::Static {
                need(
                    Kind::StaticBackground,
                    ci,
                    0,
                    self.layout.static_background(name),
                );
            }
        }
        Ok(first.map(|p| (p, count)))
    }

    /// Checks that every image the records need was written and the
    /// blendshape rows match the frames, then writes `frames.jsonl`,
    /// `test/frames.jsonl` (when there are test frames), `blendshapes.csv`
    /// and `dataset.json`, and removes the in-progress marker.
    pub fn finish(self) -> Result<()> {
        let dir = self.layout.dir().display().to_string();
        let fail = |m: String| Error::invalid(format!("cannot finish the dataset {dir}: {m}"));
        if self.frames.is_empty() {
            return Err(fail("no frame records were written".into()));
        }
        if let Some((path, n)) = self.missing()? {
            return Err(fail(format!(
                "{} was not written ({n} image file(s) the frame records need are missing)",
                path.display()
            )));
        }
        if let Some(b) = &self.blendshapes {
            if b.rows.len() != self.frames.len() {
                return Err(fail(format!(
                    "blendshapes: {} rows for {} frames",
                    b.rows.len(),
                    self.frames.len()
                )));
            }
            if let Some((r, f)) = b
                .rows
                .iter()
                .zip(&self.frames)
                .enumerate()
                .find_map(|(r, ((i, _), f))| (*i != f.index).then_some((r, f.index)))
            {
                return Err(fail(format!(
                    "blendshapes: row {r} is frame {}, the frame record is {f}",
                    b.rows[r].0
                )));
            }
            io::write_atomic(
                &self.layout.file(layout::BLENDSHAPES),
                b.to_csv().as_bytes(),
            )?;
        }
        io::write_atomic(
            &self.layout.file(layout::FRAMES),
            to_jsonl(&self.frames)?.as_bytes(),
        )?;
        if !self.test_frames.is_empty() {
            io::write_atomic(
                &self.layout.file(layout::TEST_FRAMES),
                to_jsonl(&self.test_frames)?.as_bytes(),
            )?;
        }
        let manifest = Manifest {
            version: DATASET_VERSION,
            image_format: self.meta.image_format,
            gain: self
                .rig
                .cameras
                .iter()
                .map(|c| {
                    (
                        c.name.clone(),
                        self.meta.gain.get(&c.name).copied().unwrap_or(1.0),
                    )
                })
                .collect(),
            lighting: self.meta.lighting,
            backgrounds: self.meta.backgrounds,
            frames: self.frames.len(),
            test_frames: self.test_frames.len(),
            template: self.template.then(|| layout::TEMPLATE.to_string()),
            blendshapes: self
                .blendshapes
                .is_some()
                .then(|| layout::BLENDSHAPES.to_string()),
            split: self.meta.split.clone(),
            provenance: self.meta.provenance.clone(),
        };
        let mut text = serde_json::to_string_pretty(&manifest)
            .map_err(|e| fail(format!("dataset.json: {e}")))?;
        text.push('\n');
        io::write_atomic(&self.layout.file(layout::MANIFEST), text.as_bytes())?;
        let marker = self.layout.file(layout::IN_PROGRESS);
        std::fs::remove_file(&marker).map_err(|e| Error::io(&marker, e))
    }
}
