//! Errors of the writer and reader.

use std::fmt;

/// One structural problem of a graph, found while it was built or when it
/// was serialised. [`Error::Invalid`] lists all of them, in the order found.
#[derive(Clone, Debug, PartialEq)]
pub enum Problem {
    /// A [`Value`](crate::Value) handle that this builder did not make (it
    /// came from another `GraphBuilder`), so nothing in this graph
    /// produces it.
    UnknownValue {
        /// Where it was used, e.g. `input 1 of Gemm_3` or `graph output 'rgb'`.
        used_by: String,
    },
    /// Two inputs, initializers, outputs or named values share a name.
    DuplicateName {
        /// The name.
        name: String,
    },
    /// An input, initializer, output or value was given an empty name.
    EmptyName {
        /// What was being named.
        what: String,
    },
    /// An initializer's or constant's element count differs from the product
    /// of its dimensions.
    TensorSize {
        /// The tensor's name (or the constant node's).
        name: String,
        /// The declared dimensions.
        dims: Vec<usize>,
        /// Their product.
        expected: usize,
        /// The number of elements given.
        got: usize,
    },
    /// An initializer holds NaN or infinite values.
    NonFinite {
        /// The initializer's name.
        name: String,
        /// How many values are not finite.
        count: usize,
        /// The flat index of the first.
        first: usize,
    },
    /// A value was renamed after it already had a name.
    Rename {
        /// The name it has.
        name: String,
        /// The name asked for.
        wanted: String,
    },
    /// A graph output is not a float tensor.
    OutputType {
        /// The output's name.
        name: String,
    },
    /// The graph has no outputs.
    NoOutputs,
    /// An operator's attributes or constant operands do not fit each other
    /// or its weights (for example Conv pads of the wrong length).
    Operator {
        /// The node, e.g. `Conv_4`.
        node: String,
        /// What is wrong.
        message: String,
    },
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Problem::UnknownValue { used_by } => write!(
                f,
                "{used_by} is a value this graph does not produce (a handle from another GraphBuilder)"
            ),
            Problem::DuplicateName { name } => write!(f, "the name '{name}' is used twice"),
            Problem::EmptyName { what } => write!(f, "{what} has an empty name"),
            Problem::TensorSize {
                name,
                dims,
                expected,
                got,
            } => write!(
                f,
                "tensor '{name}' has dims {dims:?} ({expected} elements) but {got} values"
            ),
            Problem::NonFinite { name, count, first } => write!(
                f,
                "initializer '{name}' has {count} non-finite value(s), the first at flat index {first}"
            ),
            Problem::Rename { name, wanted } => {
                write!(
                    f,
                    "value '{name}' already has a name; cannot rename it to '{wanted}'"
                )
            }
            Problem::OutputType { name } => {
                write!(f, "graph output '{name}' is not a float tensor")
            }
            Problem::NoOutputs => write!(f, "the graph has no outputs"),
            Problem::Operator { node, message } => write!(f, "{node}: {message}"),
        }
    }
}

/// What can go wrong writing or reading a model.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The graph is malformed; every problem found is listed.
    #[error("ONNX graph '{graph}' is invalid:{}", list(.problems))]
    Invalid {
        /// The graph's name.
        graph: String,
        /// The problems, in the order found.
        problems: Vec<Problem>,
    },
    /// The requested opset is outside what this writer's op semantics follow.
    #[error(
        "opset {0} is not supported: this writer emits ai.onnx opset {min} to {max}",
        min = crate::MIN_OPSET,
        max = crate::MAX_OPSET
    )]
    UnsupportedOpset(i64),
    /// A model metadata key was given twice.
    #[error("model metadata key '{0}' is given twice")]
    DuplicateMetadata(String),
    /// Bytes that do not decode as an ONNX `ModelProto`. The protobuf
    /// decoder's error is part of the message and is not chained
    /// ([`std::error::Error::source`] is `None`), so a chain printer such as
    /// anyhow's `{:#}` shows it once.
    #[error("not an ONNX model: {0}")]
    Decode(prost::DecodeError),
}

impl From<prost::DecodeError> for Error {
    fn from(e: prost::DecodeError) -> Self {
        Error::Decode(e)
    }
}

fn list(problems: &[Problem]) -> String {
    problems.iter().map(|p| format!("\n  - {p}")).collect()
}

impl Error {
    /// The structural problems, if this is [`Error::Invalid`].
    pub fn problems(&self) -> &[Problem] {
        match self {
            Error::Invalid { problems, .. } => problems,
            _ => &[],
        }
    }
}
