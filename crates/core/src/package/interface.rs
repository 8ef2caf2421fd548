//! The tensor interface of the package's ONNX files, as a function of the
//! [`AvatarConfig`]: what the exporter declares and what the reader (and the
//! plugin, against the ONNX Runtime session) checks.
//!
//! `decoders.onnx` (every tensor float32, batch `B` symbolic):
//!
//! | tensor | shape | layout |
//! |---|---|---|
//! | input `z` | `[B, z_dim]` | expression code |
//! | input `light` | `[B, n_lights]` | linear intensities, rig order |
//! | input `view_dir` | `[B, 3]` | unit direction in model space |
//! | output `vertices` | `[B, n_mesh, 3]` | `template + dv`, model units, before the head pose |
//! | output `transforms` | `[B, 9, n_prim]` | dpos, drot, dscale; primitive fastest |
//! | output `opacity` | `[B, n_prim, m^3]` | `[p][z][y][x]` |
//! | output `rgb` | `[B, n_prim, m^3, 3]` | `[p][z][y][x][c]` |
//!
//! `expression.onnx`: input `blendshapes [B, n_blendshapes]`, output
//! `z [B, z_dim]`.

use super::manifest::{DimSpec, TensorSpec};
use crate::config::AvatarConfig;

/// Name of the decoders' expression-code input.
pub const INPUT_Z: &str = "z";
/// Name of the decoders' light-vector input.
pub const INPUT_LIGHT: &str = "light";
/// Name of the decoders' view-direction input.
pub const INPUT_VIEW_DIR: &str = "view_dir";
/// Output: mesh vertices.
pub const OUTPUT_VERTICES: &str = "vertices";
/// Output: primitive transform deltas.
pub const OUTPUT_TRANSFORMS: &str = "transforms";
/// Output: voxel opacity.
pub const OUTPUT_OPACITY: &str = "opacity";
/// Output: voxel colour.
pub const OUTPUT_RGB: &str = "rgb";
/// Input of `expression.onnx`.
pub const INPUT_BLENDSHAPES: &str = "blendshapes";
/// Output of `expression.onnx`.
pub const OUTPUT_Z: &str = "z";
/// Channels of the transform output (dpos, drot, dscale).
pub const TRANSFORM_CHANNELS: usize = 9;

/// The inputs of `decoders.onnx` for `config`.
pub fn decoder_inputs(config: &AvatarConfig) -> Vec<TensorSpec> {
    vec![
        TensorSpec::batched(INPUT_Z, &[config.z_dim]),
        TensorSpec::batched(INPUT_LIGHT, &[config.n_lights]),
        TensorSpec::batched(INPUT_VIEW_DIR, &[3]),
    ]
}

/// The outputs of `decoders.onnx` for `config`.
pub fn decoder_outputs(config: &AvatarConfig) -> Vec<TensorSpec> {
    let v = config.voxels_per_prim();
    vec![
        TensorSpec::batched(OUTPUT_VERTICES, &[config.n_mesh, 3]),
        TensorSpec::batched(OUTPUT_TRANSFORMS, &[TRANSFORM_CHANNELS, config.n_prim]),
        TensorSpec::batched(OUTPUT_OPACITY, &[config.n_prim, v]),
        TensorSpec::batched(OUTPUT_RGB, &[config.n_prim, v, 3]),
    ]
}

/// The inputs of `expression.onnx` for `n_blendshapes` weights.
pub fn expression_inputs(n_blendshapes: usize) -> Vec<TensorSpec> {
    vec![TensorSpec::batched(INPUT_BLENDSHAPES, &[n_blendshapes])]
}

/// The outputs of `expression.onnx` for `config`.
pub fn expression_outputs(config: &AvatarConfig) -> Vec<TensorSpec> {
    vec![TensorSpec::batched(OUTPUT_Z, &[config.z_dim])]
}

/// Compares declared tensors with those an ONNX runtime reports for the
/// file (`actual`, e.g. from an `ort` session; a symbolic or unknown size is
/// any [`DimSpec::Sym`]). The error names the file, the tensor and both
/// shapes.
pub fn check_tensors(
    file: &str,
    kind: &str,
    declared: &[TensorSpec],
    actual: &[TensorSpec],
) -> Result<(), String> {
    let mut problems = Vec::new();
    for d in declared {
        match actual.iter().find(|a| a.name == d.name) {
            None => problems.push(format!(
                "{file}: the model has no {kind} `{}` (it has {})",
                d.name,
                names(actual)
            )),
            Some(a) => {
                let same = a.shape.len() == d.shape.len()
                    && a.shape.iter().zip(&d.shape).all(|(x, y)| match (x, y) {
                        (DimSpec::Fixed(p), DimSpec::Fixed(q)) => p == q,
                        (DimSpec::Sym(_), DimSpec::Sym(_)) => true,
                        _ => false,
                    });
                if !same {
                    problems.push(format!(
                        "{file}: {kind} `{}` has shape {} in the model, the manifest declares {}",
                        d.name,
                        a.shape_string(),
                        d.shape_string()
                    ));
                }
            }
        }
    }
    for a in actual {
        if !declared.iter().any(|d| d.name == a.name) {
            problems.push(format!(
                "{file}: the model has an undeclared {kind} `{}` {}",
                a.name,
                a.shape_string()
            ));
        }
    }
    if problems.is_empty() {
        Ok(())
    } else {
        Err(problems.join("; "))
    }
}

fn names(t: &[TensorSpec]) -> String {
    if t.is_empty() {
        return "none".into();
    }
    t.iter()
        .map(|t| format!("`{}`", t.name))
        .collect::<Vec<_>>()
        .join(", ")
}
