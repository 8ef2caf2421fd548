//! The decoders' inputs as the drive and lighting sub-plugins resolve them,
//! and why an input could not be resolved.

use crate::runtime::{LightInput, RuntimeError};
use bevy::prelude::*;
use std::sync::Arc;

/// The expression code the decoders get for an avatar, or why there is
/// none (logged once when it appears).
#[derive(Component, Clone, Debug, PartialEq)]
pub struct ExpressionInput(pub Result<Vec<f32>, DriveError>);

/// The light vector an avatar's decodes use, or why there is none (logged
/// once when it appears). Set by the lighting sub-plugin, or by the app
/// itself where that sub-plugin is disabled.
#[derive(Component, Clone, Debug)]
pub struct ResolvedLight(pub Result<LightInput, LightingError>);

/// Why an avatar's drive gives no expression code.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum DriveError {
    /// An explicit code of the wrong length.
    #[error("the expression code has {got} values, the package's z_dim is {z_dim}")]
    CodeLength {
        /// Values given.
        got: usize,
        /// The package's `z_dim`.
        z_dim: usize,
    },
    /// An explicit code with a NaN or an infinity.
    #[error("the expression code is not finite")]
    CodeNotFinite,
    /// A bank index past the bank's end.
    #[error("expression bank entry {index} does not exist (the package has {len})")]
    NoBankIndex {
        /// The index asked for.
        index: usize,
        /// Entries in the bank.
        len: usize,
    },
    /// A bank name the bank does not have.
    #[error("no expression bank entry named {name:?} (the package has {len}: {some})")]
    NoBankName {
        /// The name asked for.
        name: String,
        /// Entries in the bank.
        len: usize,
        /// The first few names, for the message.
        some: String,
    },
    /// A blendshape drive for a package without `expression.onnx`.
    #[error(
        "blendshape drive: the package has no expression model (expression.onnx; \
         `travatar-train expression` adds one to a run before export): drive it with an \
         expression code or a bank entry instead"
    )]
    NoExpressionModel,
    /// Blendshape weights with a NaN or an infinity.
    #[error("blendshape drive: the weights are not finite")]
    WeightsNotFinite,
    /// The expression model could not be opened or run.
    #[error("blendshape drive")]
    Expression(#[source] RuntimeError),
}

/// Why an avatar's lighting gives no light vector.
#[derive(Clone, Debug, thiserror::Error)]
pub enum LightingError {
    /// An explicit vector whose light count is not the package's.
    #[error("the light vector has {r}/{g}/{b} (r/g/b) lights, the package has {n}")]
    VectorLength {
        /// Red entries.
        r: usize,
        /// Green entries.
        g: usize,
        /// Blue entries.
        b: usize,
        /// The package's light count.
        n: usize,
    },
    /// An explicit vector with a negative or non-finite intensity.
    #[error("the light vector has negative or non-finite intensities")]
    VectorValues,
    /// The camera source without a `Skybox` or `EnvironmentMapLight`.
    #[error("the main camera has no Skybox or EnvironmentMapLight image")]
    NoCameraEnvironment,
    /// The source image is not loaded.
    #[error("the environment image is not loaded")]
    ImageNotLoaded,
    /// The source image cannot be read as a lat-long map (format, size).
    #[error("{0}")]
    Image(String),
    /// The exposure overflows the light vector.
    #[error("exposure {0} EV is out of range")]
    Exposure(f32),
    /// The core refused the map, the SH coefficients or the cell table.
    #[error("the light source is refused")]
    Core(#[source] Arc<travatar_core::Error>),
}

impl From<travatar_core::Error> for LightingError {
    fn from(e: travatar_core::Error) -> Self {
        LightingError::Core(Arc::new(e))
    }
}
