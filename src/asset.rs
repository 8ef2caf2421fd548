//! The avatar package as a Bevy asset: [`AvatarModel`], loaded from
//! `.travatar` files by [`AvatarModelLoader`] ([`AvatarAssetPlugin`]).
//!
//! The loader reads the zip from the asset bytes with
//! [`Package::from_zip_bytes`], so every check of the core's reader applies
//! (format and version, light count and directions, tensor shapes against
//! the config, template counts, layout, expression bank). When ONNX Runtime
//! is available it also opens the decoders ([`Decoder::new`]) and the
//! expression model ([`ExpressionModel::new`]) and refuses a model whose
//! tensors are not the manifest's. A refused package is an asset
//! load failure whose message names the file, the field or tensor, and what
//! was expected and found; the app keeps running.

use crate::runtime::{Decoder, ExpressionModel, RuntimeError};
use bevy::asset::io::Reader;
use bevy::asset::{AssetLoader, LoadContext};
use bevy::prelude::*;
use std::path::Path;
use std::sync::Arc;
use travatar_core::mesh::Mesh;
use travatar_core::package::{EXTENSION, Manifest, Package};
use travatar_core::primitives::PrimitiveLayout;

/// A loaded avatar package.
#[derive(Asset, TypePath, Debug)]
pub struct AvatarModel {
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
    pub decoder: Result<Arc<Decoder>, String>,
    /// The session over `expression.onnx` when the package has one (or why
    /// there is none), for blendshape drives.
    pub expression: Option<Result<Arc<ExpressionModel>, String>>,
}

impl AvatarModel {
    /// A model from a validated package; `threads` intra-op threads for its
    /// session. Fails when the template does not parse or the decoders do
    /// not match the manifest; ONNX Runtime being unavailable is not a
    /// failure (it is kept in [`AvatarModel::decoder`]).
    pub fn from_package(package: Package, threads: usize) -> Result<AvatarModel, String> {
        let template = package.template_mesh().map_err(|e| e.to_string())?;
        let decoder = match Decoder::new(&package.decoders, &package.manifest, threads) {
            Ok(d) => Ok(Arc::new(d)),
            Err(RuntimeError::Unavailable(why)) => Err(why),
            Err(e @ RuntimeError::Model(_)) => return Err(e.to_string()),
        };
        let expression = match package
            .expression
            .as_deref()
            .and_then(|b| ExpressionModel::new(b, &package.manifest, 1))
        {
            None => None,
            Some(Ok(e)) => Some(Ok(Arc::new(e))),
            Some(Err(RuntimeError::Unavailable(why))) => Some(Err(why)),
            Some(Err(e @ RuntimeError::Model(_))) => return Err(e.to_string()),
        };
        Ok(AvatarModel {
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

/// Why a `.travatar` asset did not load: the message names the asset, the
/// file in it and what is wrong.
#[derive(Debug, thiserror::Error)]
pub enum AvatarModelError {
    /// The asset's bytes could not be read.
    #[error("{path}: cannot read the package: {source}")]
    Read {
        /// The asset path.
        path: String,
        /// The reader's error.
        source: std::io::Error,
    },
    /// The package is refused.
    #[error("{0}")]
    Package(String),
}

/// Loads `.travatar` zip packages as [`AvatarModel`]s.
#[derive(TypePath, Debug, Clone, Copy)]
pub struct AvatarModelLoader {
    /// Intra-op threads of each model's ONNX Runtime session.
    pub threads: usize,
}

impl Default for AvatarModelLoader {
    fn default() -> Self {
        AvatarModelLoader { threads: 2 }
    }
}

impl AssetLoader for AvatarModelLoader {
    type Asset = AvatarModel;
    type Settings = ();
    type Error = AvatarModelError;

    async fn load(
        &self,
        reader: &mut dyn Reader,
        _settings: &(),
        load_context: &mut LoadContext<'_>,
    ) -> Result<AvatarModel, AvatarModelError> {
        let path = load_context.path().to_string();
        let mut bytes = Vec::new();
        reader
            .read_to_end(&mut bytes)
            .await
            .map_err(|source| AvatarModelError::Read {
                path: path.clone(),
                source,
            })?;
        let package = Package::from_zip_bytes(Path::new(&path), bytes)
            .map_err(|e| AvatarModelError::Package(e.to_string()))?;
        AvatarModel::from_package(package, self.threads)
            .map_err(|e| AvatarModelError::Package(format!("{path}: {e}")))
    }

    fn extensions(&self) -> &[&str] {
        &[EXTENSION]
    }
}

/// Registers [`AvatarModel`] and its loader.
#[derive(Default)]
pub struct AvatarAssetPlugin {
    /// The loader's settings.
    pub loader: AvatarModelLoader,
}

impl Plugin for AvatarAssetPlugin {
    fn build(&self, app: &mut App) {
        app.init_asset::<AvatarModel>()
            .register_asset_loader(self.loader);
    }
}
