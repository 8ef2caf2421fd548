//! Dataset v1: a capture (real, synthetic or imported) on disk, as the
//! trainer reads it. The format is documented field by field in the
//! project's `docs/dataset.md`; in short:
//!
//! ```text
//! DATASET/
//!   dataset.json            manifest (Manifest): version, image format, gains, lighting, ...
//!   rig.json                the rig (lights in light-vector order, cameras)
//!   frames.jsonl            one FrameRecord a line: index, time, segment, light, [head_pose]
//!   images/<camera>/<index:06>.png|exr
//!   backgrounds/<camera>/<index:06>.png|exr    (backgrounds "per_frame")
//!   backgrounds/<camera>.png|exr               (backgrounds "static", fixed lighting)
//!   test/frames.jsonl       ground-truth frames under environment lighting (optional)
//!   test/images/<camera>/<index:06>.png|exr
//!   test/backgrounds/<camera>/<index:06>.png|exr   (backgrounds "per_frame")
//!   test/masks/<camera>/<index:06>.png        the subject's coverage (optional)
//!   blendshapes.csv         frame,<ARKit names>: one row per frame (optional)
//!   template.glb            the template mesh (optional)
//! ```
//!
//! Write one with [`DatasetWriter`]; read one with [`Dataset::open`], which
//! validates everything up front and loads images lazily.

mod blendshapes;
mod cache;
mod grey8;
pub mod layout;
mod manifest;
pub mod mask;
mod reader;
mod records;
pub mod regions;
mod validate;
mod writer;

pub use blendshapes::{Blendshapes, reorder as reorder_blendshapes};
pub use layout::Layout;
pub use manifest::{
    Backgrounds, CameraSplit, DATASET_VERSION, DatasetMeta, Lighting, Manifest, Provenance,
};
pub use reader::{DEFAULT_CACHE_BYTES, Dataset};
pub use records::{FrameRecord, HeadPose, RgbLight, TestFrameRecord};
pub use writer::DatasetWriter;

use crate::rig::Camera;

/// Colour channels of `camera`'s images: 1 for a monochrome camera, else 3.
pub fn expected_channels(camera: &Camera) -> u8 {
    if camera.mono { 1 } else { 3 }
}
