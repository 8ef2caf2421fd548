//! The avatar package (`*.travatar`, format version 1): what the trainer
//! exports and the Bevy plugin plays. Engine-free: serde types, a zip or
//! folder reader and writer, and the checks. `docs/package.md` documents it
//! field by field.
//!
//! A package is a zip file (or a folder) holding
//!
//! | file | what |
//! |---|---|
//! | `manifest.json` | [`Manifest`]: version, `AvatarConfig`, lights, light scale, units, the ONNX files' tensors, the primitive layout, provenance, an expression bank |
//! | `decoders.onnx` | `z`, `light`, `view_dir` -> `vertices`, `transforms`, `opacity`, `rgb` ([`interface`]) |
//! | `expression.onnx` | optional: `blendshapes` -> `z` |
//! | `template.glb` | the template mesh (millimetres, with UVs) |
//!
//! In the zip, `manifest.json` and `template.glb` are deflated and the ONNX
//! files stored (float weights hardly compress).
//!
//! [`Package::read`] refuses, with a message naming the package, the file
//! and the field or tensor: a zip that cannot be read, a package past its
//! [`ReadLimits`] (a file or the whole inflating past a size limit, or past
//! the size it declares; too many zip entries), a missing file, a
//! manifest that is not JSON, of another format or version, with unknown or
//! missing fields, or inconsistent with its `AvatarConfig` (light count and
//! directions, tensor names and shapes, template vertex count, layout size,
//! expression code lengths), and a template whose vertex or triangle count
//! is not the declared one. The plugin should also compare the tensors an
//! ONNX Runtime session reports with the manifest
//! ([`interface::check_tensors`]).

pub mod archive;
pub mod interface;
pub mod manifest;
mod validate;

pub use archive::{Package, ReadLimits, glb_bytes, parse_manifest};
pub use manifest::{
    BATCH, DimSpec, ExpressionCode, ExpressionFile, ExpressionSource, FORMAT_NAME, FORMAT_VERSION,
    LENGTH_UNIT, LightScale, Lights, Manifest, OnnxFile, Provenance, TemplateFile, TensorSpec,
    Units, utc_now, utc_timestamp,
};

/// The manifest's file name.
pub const MANIFEST_FILE: &str = "manifest.json";
/// Default file name of the decoders.
pub const DECODERS_FILE: &str = "decoders.onnx";
/// Default file name of the expression model.
pub const EXPRESSION_FILE: &str = "expression.onnx";
/// Default file name of the template mesh.
pub const TEMPLATE_FILE: &str = "template.glb";
/// The extension of a zipped package.
pub const EXTENSION: &str = "travatar";

/// How [`Package::write`] lays a package out.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PackageForm {
    /// One zip file (`AVATAR.travatar`).
    Zip,
    /// A folder of the same files.
    Folder,
}

impl PackageForm {
    /// A folder when `path` is an existing folder, else a zip.
    pub fn for_path(path: &std::path::Path) -> PackageForm {
        if path.is_dir() {
            PackageForm::Folder
        } else {
            PackageForm::Zip
        }
    }
}
