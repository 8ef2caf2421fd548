//! The avatar package as a Bevy asset: [`AvatarPackage`], loaded from
//! `.travatar` files by [`AvatarPackageLoader`] ([`AvatarAssetPlugin`]).
//!
//! The loader reads the zip from the asset bytes with
//! [`Package::from_zip_bytes_limited`] (within the loader's
//! [`ReadLimits`]: a zip bomb is refused before it inflates), so every
//! check of the core's reader applies (format and version, light count and
//! directions, tensor shapes against the config, template counts, layout,
//! expression bank). It then decodes each ONNX file's protobuf, without ONNX
//! Runtime, and refuses one that is not an ONNX model, whose graph inputs
//! or outputs are not the manifest's, or whose weights (initializers and
//! float constants) hold a NaN or an infinity, naming the tensor. When ONNX
//! Runtime is available it also opens the decoders ([`Decoder::new`]) and
//! the expression model ([`ExpressionModel::new`]) and refuses a model whose
//! tensors are not the manifest's. A refused package is an asset
//! load failure whose message names the file, the field or tensor, and what
//! was expected and found; the app keeps running.

use crate::error::report;
use crate::gpu_decode::{GpuPackage, PlanSizes};
use crate::runtime::{Decoder, ExpressionModel, RuntimeError, check_package};
use bevy::asset::io::Reader;
use bevy::asset::{AssetLoader, LoadContext};
use bevy::prelude::*;
use bevy::tasks::futures_lite::AsyncReadExt;
use std::path::Path;
use std::sync::Arc;
use travatar_core::mesh::Mesh;
use travatar_core::package::{EXTENSION, Manifest, Package, ReadLimits};
use travatar_core::primitives::PrimitiveLayout;

/// A loaded avatar package.
#[derive(Asset, TypePath, Debug)]
pub struct AvatarPackage {
    /// `manifest.json`, validated.
    pub manifest: Manifest,
    /// The template mesh (millimetres).
    pub template: Mesh,
    /// Where each primitive sits on the template.
    pub layout: Arc<PrimitiveLayout>,
    /// The bytes of `decoders.onnx`.
    pub decoders_onnx: Arc<[u8]>,
    /// The bytes of `expression.onnx`, when the package has one.
    pub expression_onnx: Option<Arc<[u8]>>,
    /// The ONNX Runtime session over the decoders, or why there is none
    /// (ONNX Runtime unavailable): the decoding plugin reports it once.
    pub decoder: Result<Arc<Decoder>, RuntimeError>,
    /// The session over `expression.onnx` when the package has one (or why
    /// there is none), for blendshape drives.
    pub expression: Option<Result<Arc<ExpressionModel>, RuntimeError>>,
    /// What the GPU decoder needs of the package (no ONNX Runtime needed).
    pub gpu: Arc<GpuPackage>,
}

impl AvatarPackage {
    /// A package asset from a validated package read from `path`; `threads`
    /// intra-op threads for its sessions. Fails when the template does not
    /// parse, an ONNX file is not a model with the manifest's tensors and
    /// finite weights ([`AvatarPackageError::Model`]), or ONNX Runtime
    /// refuses the decoders; ONNX Runtime being
    /// unavailable is not a failure (it is kept in
    /// [`AvatarPackage::decoder`]).
    pub fn from_package(
        package: Package,
        path: &str,
        threads: usize,
    ) -> Result<AvatarPackage, AvatarPackageError> {
        let template = package
            .template_mesh(Path::new(path))
            .map_err(|source| AvatarPackageError::Package { source })?;
        check_package(&package).map_err(|p| AvatarPackageError::Model {
            path: path.to_string(),
            file: p.file,
            problem: p.problem,
        })?;
        let refused = |error| AvatarPackageError::Runtime {
            path: path.to_string(),
            error,
        };
        let decoder = match Decoder::new(&package.decoders, &package.manifest, threads) {
            Ok(d) => Ok(Arc::new(d)),
            Err(e @ RuntimeError::Unavailable(_)) => Err(e),
            Err(e) => return Err(refused(e)),
        };
        let expression = match package
            .expression
            .as_deref()
            .and_then(|b| ExpressionModel::new(b, &package.manifest, 1))
        {
            None => None,
            Some(Ok(e)) => Some(Ok(Arc::new(e))),
            Some(Err(e @ RuntimeError::Unavailable(_))) => Some(Err(e)),
            Some(Err(e)) => return Err(refused(e)),
        };
        let layout = Arc::new(package.manifest.layout.clone());
        let decoders_onnx: Arc<[u8]> = package.decoders.into();
        let volradius_mm = package.manifest.config.volradius_mm;
        let centre = match template.positions.first() {
            Some(&first) => {
                let (lo, hi) = template
                    .positions
                    .iter()
                    .fold((first, first), |(lo, hi), &v| (lo.min(v), hi.max(v)));
                (0.5 * (lo + hi) / volradius_mm).to_array()
            }
            None => [0.0; 3],
        };
        let gpu = Arc::new(GpuPackage {
            decoders: decoders_onnx.clone(),
            layout: layout.clone(),
            sizes: PlanSizes::of(&package.manifest, 1),
            display_gain: package.manifest.light_scale.display_gain_or_one(),
            volradius_mm,
            centre,
        });
        Ok(AvatarPackage {
            layout,
            manifest: package.manifest,
            template,
            decoders_onnx,
            gpu,
            expression_onnx: package.expression.map(Into::into),
            decoder,
            expression,
        })
    }

    /// The number of lights of the light input.
    pub fn n_lights(&self) -> usize {
        self.manifest.config.n_lights
    }

    /// Millimetres per model unit.
    pub fn volradius_mm(&self) -> f32 {
        self.manifest.config.volradius_mm
    }

    /// The template's box `(min, max)` in metres relative to the avatar
    /// entity (the package's template is centred on the model's origin),
    /// for framing a camera on the avatar; `None` for an empty template.
    pub fn template_bounds_m(&self) -> Option<(Vec3, Vec3)> {
        let p = &self.template.positions;
        let first = *p.first()?;
        let (lo, hi) = p
            .iter()
            .fold((first, first), |(lo, hi), &v| (lo.min(v), hi.max(v)));
        Some((lo * crate::coords::MM_TO_M, hi * crate::coords::MM_TO_M))
    }

    /// The rig's light directions (unit, world frame of the data, rig order).
    pub fn light_directions(&self) -> Vec<bevy::math::DVec3> {
        self.manifest
            .lights
            .directions
            .iter()
            .map(|d| bevy::math::DVec3::new(d[0] as f64, d[1] as f64, d[2] as f64))
            .collect()
    }
}

/// Why a `.travatar` asset did not load. Each variant chains its cause
/// ([`std::error::Error::source`]); [`crate::error::report`] prints the
/// whole chain.
#[derive(Debug, thiserror::Error)]
pub enum AvatarPackageError {
    /// The asset's bytes could not be read.
    #[error("{path}: cannot read the package")]
    Read {
        /// The asset path.
        path: String,
        /// The reader's error.
        #[source]
        error: std::io::Error,
    },
    /// The core's reader refuses the package (its message names the file
    /// in the package, the field or tensor, and what was expected).
    #[error("the package is refused")]
    Package {
        /// The core's error.
        source: travatar_core::Error,
    },
    /// An ONNX file of the package is refused before ONNX Runtime sees it:
    /// it does not decode as an ONNX model, its graph's inputs or outputs
    /// are not the manifest's, or a weight is NaN or infinite (the problem
    /// names the tensor).
    #[error("{path}: {file}: {problem}")]
    Model {
        /// The asset path.
        path: String,
        /// The file in the package (`decoders.onnx`, `expression.onnx`).
        file: String,
        /// What is wrong, naming the tensor.
        problem: String,
    },
    /// ONNX Runtime refuses one of the package's models (it does not load,
    /// or its tensors are not the manifest's).
    #[error("{path}: a model of the package is refused")]
    Runtime {
        /// The asset path.
        path: String,
        /// ONNX Runtime's error.
        #[source]
        error: RuntimeError,
    },
}

/// The loader's error: an [`AvatarPackageError`] with its whole chain in
/// one message, because Bevy's asset server shows only the top level of a
/// loader's error. The typed error is `.0` (`BevyError::downcast_ref`).
#[derive(Debug)]
pub struct AvatarPackageLoadError(pub AvatarPackageError);

impl std::fmt::Display for AvatarPackageLoadError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&report(&self.0))
    }
}

impl std::error::Error for AvatarPackageLoadError {}

/// Loads `.travatar` zip packages as [`AvatarPackage`]s.
#[derive(TypePath, Debug, Clone, Copy)]
pub struct AvatarPackageLoader {
    /// Intra-op threads of each model's ONNX Runtime session.
    pub threads: usize,
    /// How much a package may inflate to ([`ReadLimits::DEFAULT`]: 1 GiB
    /// per file, 2 GiB in all, 64 zip entries).
    pub limits: ReadLimits,
}

impl Default for AvatarPackageLoader {
    fn default() -> Self {
        AvatarPackageLoader {
            threads: 2,
            limits: ReadLimits::DEFAULT,
        }
    }
}

impl AssetLoader for AvatarPackageLoader {
    type Asset = AvatarPackage;
    type Settings = ();
    type Error = AvatarPackageLoadError;

    async fn load(
        &self,
        reader: &mut dyn Reader,
        _settings: &(),
        load_context: &mut LoadContext<'_>,
    ) -> Result<AvatarPackage, AvatarPackageLoadError> {
        let path = load_context.path().to_string();
        let mut bytes = Vec::new();
        let load = async {
            // One byte past the limit is enough to refuse a file too big.
            reader
                .take(self.limits.total_bytes.saturating_add(1))
                .read_to_end(&mut bytes)
                .await
                .map_err(|error| AvatarPackageError::Read {
                    path: path.clone(),
                    error,
                })?;
            let package = Package::from_zip_bytes_limited(Path::new(&path), bytes, &self.limits)
                .map_err(|source| AvatarPackageError::Package { source })?;
            AvatarPackage::from_package(package, &path, self.threads)
        };
        load.await.map_err(AvatarPackageLoadError)
    }

    fn extensions(&self) -> &[&str] {
        &[EXTENSION]
    }
}

/// Registers [`AvatarPackage`] and its loader.
#[derive(Default)]
pub struct AvatarAssetPlugin {
    /// The loader's settings.
    pub loader: AvatarPackageLoader,
}

impl Plugin for AvatarAssetPlugin {
    fn build(&self, app: &mut App) {
        app.init_asset::<AvatarPackage>()
            .register_asset_loader(self.loader);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cause_is_printed_once() {
        let e = AvatarPackageError::Read {
            path: "a.travatar".into(),
            error: std::io::Error::new(std::io::ErrorKind::NotFound, "the disk is gone"),
        };
        let shown = AvatarPackageLoadError(e).to_string();
        assert_eq!(
            shown,
            "a.travatar: cannot read the package: the disk is gone"
        );
        assert_eq!(shown.matches("the disk is gone").count(), 1);
        let refused = AvatarPackageError::Package {
            source: travatar_core::Error::format("a.travatar", "manifest.json: no version"),
        };
        let chain = report(&refused);
        assert_eq!(chain.matches("no version").count(), 1, "{chain}");
    }
}
