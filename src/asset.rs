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
use crate::runtime::{Decoder, ExpressionModel, RuntimeError};
use bevy::asset::io::Reader;
use bevy::asset::{AssetLoader, LoadContext};
use bevy::prelude::*;
use bevy::tasks::futures_lite::AsyncReadExt;
use std::path::Path;
use std::sync::Arc;
use travatar_core::mesh::Mesh;
use travatar_core::package::interface::check_tensors;
use travatar_core::package::{
    DimSpec, EXTENSION, Manifest, OnnxFile, Package, ReadLimits, TensorSpec,
};
use travatar_core::primitives::PrimitiveLayout;
use travatar_onnx::proto::{DATA_TYPE_FLOAT, TensorProto, ValueInfoProto};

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
            .template_mesh()
            .map_err(|source| AvatarPackageError::Package { source })?;
        let m = &package.manifest;
        let files = [
            Some((&m.decoders, package.decoders.as_slice())),
            m.expression
                .as_ref()
                .zip(package.expression.as_deref())
                .map(|(e, b)| (&e.onnx, b)),
        ];
        for (file, bytes) in files.into_iter().flatten() {
            check_model(bytes, file).map_err(|problem| AvatarPackageError::Model {
                path: path.to_string(),
                file: file.file.clone(),
                problem,
            })?;
        }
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
        Ok(AvatarPackage {
            layout: Arc::new(package.manifest.layout.clone()),
            manifest: package.manifest,
            template,
            decoders_onnx: package.decoders.into(),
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

/// Most non-finite weights named in one message.
const NAMED_TENSORS: usize = 5;

/// Checks the ONNX file `file` of a package (`bytes`) without ONNX Runtime:
/// that it decodes as a model with a graph, that the graph's inputs (less
/// its initializers) and outputs are the tensors the manifest declares
/// (names and shapes), and that every float initializer and float
/// `Constant` holds only finite values. The error names the tensors.
fn check_model(bytes: &[u8], file: &OnnxFile) -> Result<(), String> {
    // The error says "not an ONNX model" and what does not decode.
    let model = travatar_onnx::decode(bytes).map_err(|e| e.to_string())?;
    let graph = match model.graph {
        Some(g) if !g.node.is_empty() => g,
        _ => return Err("not an ONNX model: it has no graph or an empty one".into()),
    };
    let weights =
        graph
            .initializer
            .iter()
            .map(|t| (t, "initializer"))
            .chain(graph.node.iter().flat_map(|n| {
                n.attribute
                    .iter()
                    .filter_map(|a| a.t.as_ref())
                    .map(|t| (t, "constant"))
            }));
    let mut bad = Vec::new();
    let mut n_bad = 0;
    for (t, kind) in weights {
        if let Some((i, v)) = first_non_finite(t) {
            n_bad += 1;
            if bad.len() < NAMED_TENSORS {
                bad.push(format!(
                    "{kind} `{}` holds {v} at index {i}",
                    t.name.as_deref().unwrap_or("")
                ));
            }
        }
    }
    if n_bad > 0 {
        let more = n_bad - bad.len();
        return Err(format!(
            "non-finite weights: {}{}",
            bad.join(", "),
            if more > 0 {
                format!(" and {more} more tensors")
            } else {
                String::new()
            }
        ));
    }
    let init: std::collections::HashSet<&str> = graph
        .initializer
        .iter()
        .filter_map(|t| t.name.as_deref())
        .collect();
    let inputs: Vec<TensorSpec> = graph
        .input
        .iter()
        .filter(|v| !init.contains(v.name.as_deref().unwrap_or("")))
        .map(spec)
        .collect();
    let outputs: Vec<TensorSpec> = graph.output.iter().map(spec).collect();
    let mut problems = Vec::new();
    for (kind, declared, actual) in [
        ("input", &file.inputs, &inputs),
        ("output", &file.outputs, &outputs),
    ] {
        if let Err(e) = check_tensors("the graph", kind, declared, actual) {
            problems.push(e);
        }
    }
    if problems.is_empty() {
        Ok(())
    } else {
        Err(problems.join("; "))
    }
}

/// A graph input or output as the manifest writes it (an unknown or
/// symbolic size is symbolic).
fn spec(v: &ValueInfoProto) -> TensorSpec {
    let dims = v
        .r#type
        .as_ref()
        .and_then(|t| t.tensor_type.as_ref())
        .and_then(|t| t.shape.as_ref())
        .map(|s| s.dim.as_slice())
        .unwrap_or_default();
    TensorSpec {
        name: v.name.clone().unwrap_or_default(),
        shape: dims
            .iter()
            .map(|d| match (d.dim_value, &d.dim_param) {
                (Some(n), _) if n >= 0 => DimSpec::Fixed(n as usize),
                (_, Some(p)) => DimSpec::Sym(p.clone()),
                _ => DimSpec::Sym("?".into()),
            })
            .collect(),
    }
}

/// The first NaN or infinity of a float tensor, and its index.
fn first_non_finite(t: &TensorProto) -> Option<(usize, f32)> {
    if t.data_type != Some(DATA_TYPE_FLOAT) {
        return None;
    }
    match &t.raw_data {
        Some(raw) => raw
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .enumerate()
            .find(|(_, v)| !v.is_finite()),
        None => t
            .float_data
            .iter()
            .copied()
            .enumerate()
            .find(|(_, v)| !v.is_finite()),
    }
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

    #[test]
    fn non_finite_values_are_found_in_raw_and_float_data() {
        let mut t = TensorProto {
            data_type: Some(DATA_TYPE_FLOAT),
            float_data: vec![1.0, 2.0, f32::INFINITY],
            ..Default::default()
        };
        assert_eq!(first_non_finite(&t), Some((2, f32::INFINITY)));
        t.float_data = vec![1.0, 2.0];
        assert_eq!(first_non_finite(&t), None);
        t.raw_data = Some(
            [0.5f32, f32::NAN]
                .iter()
                .flat_map(|v| v.to_le_bytes())
                .collect(),
        );
        let (i, v) = first_non_finite(&t).unwrap();
        assert!(i == 1 && v.is_nan());
        // Not a float tensor: not looked at.
        t.data_type = Some(travatar_onnx::proto::DATA_TYPE_INT64);
        assert_eq!(first_non_finite(&t), None);
    }
}
