//! Checks of a package's ONNX files that need no ONNX Runtime: the file
//! decodes as a model with a graph, its inputs and outputs are the ones the
//! manifest declares, and its weights are finite. Every reader of packages
//! runs them ([`check_package`]) before a session is made.

use travatar_core::package::interface::check_tensors;
use travatar_core::package::{DimSpec, OnnxFile, Package, TensorSpec};
use travatar_onnx::proto::{DATA_TYPE_FLOAT, TensorProto, ValueInfoProto};

/// A package's ONNX file that fails [`check_model`]: the file's name and
/// the problem.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{file}: {problem}")]
pub struct ModelProblem {
    /// The file in the package (`decoders.onnx`, `expression.onnx`).
    pub file: String,
    /// What is wrong, naming the tensors.
    pub problem: String,
}

/// [`check_model`] on every ONNX file of `package` (decoders, and the
/// expression model where there is one).
pub fn check_package(package: &Package) -> Result<(), ModelProblem> {
    let m = &package.manifest;
    let files = [
        Some((&m.decoders, package.decoders.as_slice())),
        m.expression
            .as_ref()
            .zip(package.expression.as_deref())
            .map(|(e, b)| (&e.onnx, b)),
    ];
    for (file, bytes) in files.into_iter().flatten() {
        check_model(bytes, file).map_err(|problem| ModelProblem {
            file: file.file.clone(),
            problem,
        })?;
    }
    Ok(())
}

/// Most non-finite weights named in one message.
const NAMED_TENSORS: usize = 5;

/// Checks the ONNX file `file` of a package (`bytes`) without ONNX Runtime:
/// that it decodes as a model with a graph, that the graph's inputs (less
/// its initializers) and outputs are the tensors the manifest declares
/// (names and shapes), and that every float initializer and float
/// `Constant` holds only finite values. The error names the tensors.
pub fn check_model(bytes: &[u8], file: &OnnxFile) -> Result<(), String> {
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

#[cfg(test)]
mod tests {
    use super::*;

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
