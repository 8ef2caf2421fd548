//! A small typed writer of ONNX models, for the travatar decoders.
//!
//! ```
//! use travatar_onnx::{Dim, GemmAttrs, GraphBuilder, Model};
//!
//! let mut g = GraphBuilder::new("decoders");
//! let z = g.input("z", &[Dim::sym("B"), Dim::Fixed(4)]);
//! let w = g.initializer("fc1.w", &[8, 4], &[0.1; 32]); // [out, in]
//! let b = g.initializer("fc1.b", &[8], &[0.0; 8]);
//! let h = g.gemm(z, w, Some(b), GemmAttrs { trans_b: true, ..Default::default() });
//! let h = g.leaky_relu(h, 0.2);
//! g.output(h, "h", &[Dim::sym("B"), Dim::Fixed(8)]);
//! let bytes = Model::new(g)
//!     .producer("travatar", env!("CARGO_PKG_VERSION"))
//!     .metadata("format", "1")
//!     .to_bytes()?;
//! let back = travatar_onnx::decode(&bytes)?;
//! assert_eq!(back.graph.unwrap().node.len(), 2);
//! # Ok::<(), travatar_onnx::Error>(())
//! ```
//!
//! # Versions
//!
//! Models declare the default domain `ai.onnx` at opset [`DEFAULT_OPSET`]
//! (17, ONNX 1.12) and IR version [`IR_VERSION`] (8, the IR of ONNX 1.12 and
//! 1.13). Opset 18 may be asked for with [`Model::opset`]: every op the
//! builder writes means the same there (`Split` still takes its sizes as an
//! input). ONNX Runtime 1.31 runs both. The typed ops follow opset 13+
//! forms: `Reshape`, `Slice`, `Split`, `Squeeze` and `Unsqueeze` take their
//! int64 operands as `Constant` inputs.
//!
//! # Checks
//!
//! Wiring is typed: nodes take [`Value`] handles, which only the builder
//! makes, so a graph is topologically sorted by construction and shapes,
//! axes and permutations are plain `&[i64]` rather than tensors. What the
//! types cannot rule out is collected while building and returned, all at
//! once, as [`Error::Invalid`] by [`Model::to_bytes`]: handles of another
//! builder, duplicate or empty names, initializers whose data length is not
//! the product of their dims or that hold NaN/inf, no outputs, and attribute
//! lists that do not fit the weights (Conv/ConvTranspose strides, pads,
//! dilations, bias length; Gemm's bias width; Transpose perms; Slice lists).
//! Full shape inference is left to ONNX's checker and the runtime.
//!
//! Weights are `initializer`s: f32, little-endian `raw_data`, all in the
//! one `.onnx` file (ONNX's 2 GiB protobuf limit applies).

#![warn(missing_docs)]

mod error;
mod graph;
mod model;
pub mod proto;

pub use error::{Error, Problem};
pub use graph::{Attr, ConvAttrs, ConvTransposeAttrs, Dim, GemmAttrs, GraphBuilder, Value};
pub use model::{Model, decode};

/// The opset models declare unless [`Model::opset`] says otherwise.
pub const DEFAULT_OPSET: i64 = 17;
/// The lowest opset whose semantics the builder's ops follow.
pub const MIN_OPSET: i64 = 17;
/// The highest opset whose semantics the builder's ops follow.
pub const MAX_OPSET: i64 = 18;
/// The IR version written (ONNX 1.12/1.13's, enough for opsets 17 and 18).
pub const IR_VERSION: i64 = 8;
