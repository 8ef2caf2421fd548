//! The subset of `onnx.proto` (proto2) that this crate writes and reads, as
//! hand-written [`prost`] messages: no build script and no `protoc`.
//!
//! Field numbers were checked against `onnx/onnx.proto` of onnx/onnx
//! (main, December 2026, IR version 14 in development). Fields not listed
//! here are skipped when decoding. Repeated scalars follow the proto2 rules
//! of the original: `[packed = true]` where onnx.proto says so
//! (`TensorProto.float_data`, `int64_data`), unpacked otherwise; protobuf
//! parsers accept either encoding.

/// `TensorProto.DataType.FLOAT`.
pub const DATA_TYPE_FLOAT: i32 = 1;
/// `TensorProto.DataType.INT64`.
pub const DATA_TYPE_INT64: i32 = 7;

/// `AttributeProto.AttributeType`.
pub mod attribute_type {
    /// `FLOAT`
    pub const FLOAT: i32 = 1;
    /// `INT`
    pub const INT: i32 = 2;
    /// `STRING`
    pub const STRING: i32 = 3;
    /// `TENSOR`
    pub const TENSOR: i32 = 4;
    /// `FLOATS`
    pub const FLOATS: i32 = 6;
    /// `INTS`
    pub const INTS: i32 = 7;
}

/// `ModelProto`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct ModelProto {
    /// ONNX IR version of the file's format (this crate writes 8).
    #[prost(int64, optional, tag = "1")]
    pub ir_version: Option<i64>,
    /// Name of the tool that wrote the model.
    #[prost(string, optional, tag = "2")]
    pub producer_name: Option<String>,
    /// Version of the tool that wrote the model.
    #[prost(string, optional, tag = "3")]
    pub producer_version: Option<String>,
    /// Reverse-DNS namespace of the model, e.g. `org.example`.
    #[prost(string, optional, tag = "4")]
    pub domain: Option<String>,
    /// Version of the model itself, chosen by its producer.
    #[prost(int64, optional, tag = "5")]
    pub model_version: Option<i64>,
    /// Free-form description of the model.
    #[prost(string, optional, tag = "6")]
    pub doc_string: Option<String>,
    /// The computation graph.
    #[prost(message, optional, tag = "7")]
    pub graph: Option<GraphProto>,
    /// The operator sets (domain and version) the graph's nodes are taken from.
    #[prost(message, repeated, tag = "8")]
    pub opset_import: Vec<OperatorSetIdProto>,
    /// Key-value metadata of the model; keys are unique.
    #[prost(message, repeated, tag = "14")]
    pub metadata_props: Vec<StringStringEntryProto>,
}

/// `OperatorSetIdProto`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct OperatorSetIdProto {
    /// Empty (or absent) means the default `ai.onnx` domain.
    #[prost(string, optional, tag = "1")]
    pub domain: Option<String>,
    /// Version of the operator set, e.g. 17 for `ai.onnx` opset 17.
    #[prost(int64, optional, tag = "2")]
    pub version: Option<i64>,
}

/// `StringStringEntryProto`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct StringStringEntryProto {
    /// The metadata key.
    #[prost(string, optional, tag = "1")]
    pub key: Option<String>,
    /// The value stored under `key`.
    #[prost(string, optional, tag = "2")]
    pub value: Option<String>,
}

/// `GraphProto`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct GraphProto {
    /// The nodes, in a topological order (every input is produced before its use).
    #[prost(message, repeated, tag = "1")]
    pub node: Vec<NodeProto>,
    /// Name of the graph.
    #[prost(string, optional, tag = "2")]
    pub name: Option<String>,
    /// Constant tensors (the weights), each named as the value it provides.
    #[prost(message, repeated, tag = "5")]
    pub initializer: Vec<TensorProto>,
    /// Free-form description of the graph.
    #[prost(string, optional, tag = "10")]
    pub doc_string: Option<String>,
    /// The graph inputs: names, element types and shapes.
    #[prost(message, repeated, tag = "11")]
    pub input: Vec<ValueInfoProto>,
    /// The graph outputs: names, element types and shapes.
    #[prost(message, repeated, tag = "12")]
    pub output: Vec<ValueInfoProto>,
    /// Types and shapes of intermediate values, where known.
    #[prost(message, repeated, tag = "13")]
    pub value_info: Vec<ValueInfoProto>,
}

/// `NodeProto`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct NodeProto {
    /// Names of the values the node reads, in the operator's input order
    /// (an empty name for an omitted optional input).
    #[prost(string, repeated, tag = "1")]
    pub input: Vec<String>,
    /// Names of the values the node produces, in the operator's output order.
    #[prost(string, repeated, tag = "2")]
    pub output: Vec<String>,
    /// Name of the node, unique in the graph.
    #[prost(string, optional, tag = "3")]
    pub name: Option<String>,
    /// Operator name within `domain`, e.g. `Gemm`.
    #[prost(string, optional, tag = "4")]
    pub op_type: Option<String>,
    /// The operator's attributes.
    #[prost(message, repeated, tag = "5")]
    pub attribute: Vec<AttributeProto>,
    /// Free-form description of the node.
    #[prost(string, optional, tag = "6")]
    pub doc_string: Option<String>,
    /// Operator set domain; empty (or absent) means `ai.onnx`.
    #[prost(string, optional, tag = "7")]
    pub domain: Option<String>,
}

/// `AttributeProto` (the scalar, list and tensor kinds; no graphs).
#[derive(Clone, PartialEq, prost::Message)]
pub struct AttributeProto {
    /// Attribute name, as the operator specifies it.
    #[prost(string, optional, tag = "1")]
    pub name: Option<String>,
    /// Value of a `FLOAT` attribute.
    #[prost(float, optional, tag = "2")]
    pub f: Option<f32>,
    /// Value of an `INT` attribute.
    #[prost(int64, optional, tag = "3")]
    pub i: Option<i64>,
    /// Value of a `STRING` attribute (bytes, UTF-8 by convention).
    #[prost(bytes = "vec", optional, tag = "4")]
    pub s: Option<Vec<u8>>,
    /// Value of a `TENSOR` attribute.
    #[prost(message, optional, tag = "5")]
    pub t: Option<TensorProto>,
    /// Values of a `FLOATS` attribute.
    #[prost(float, repeated, packed = "false", tag = "7")]
    pub floats: Vec<f32>,
    /// Values of an `INTS` attribute.
    #[prost(int64, repeated, packed = "false", tag = "8")]
    pub ints: Vec<i64>,
    /// Free-form description of the attribute.
    #[prost(string, optional, tag = "13")]
    pub doc_string: Option<String>,
    /// One of [`attribute_type`].
    #[prost(int32, optional, tag = "20")]
    pub r#type: Option<i32>,
}

/// `TensorProto` (dense, in-model data only).
#[derive(Clone, PartialEq, prost::Message)]
pub struct TensorProto {
    /// Shape, outermost dimension first; empty for a scalar.
    #[prost(int64, repeated, packed = "false", tag = "1")]
    pub dims: Vec<i64>,
    /// Element type, a `TensorProto.DataType` code ([`DATA_TYPE_FLOAT`], [`DATA_TYPE_INT64`]).
    #[prost(int32, optional, tag = "2")]
    pub data_type: Option<i32>,
    /// FLOAT values, row-major, when `raw_data` is absent.
    #[prost(float, repeated, packed = "true", tag = "4")]
    pub float_data: Vec<f32>,
    /// INT64 values, row-major, when `raw_data` is absent.
    #[prost(int64, repeated, packed = "true", tag = "7")]
    pub int64_data: Vec<i64>,
    /// Name of the tensor (for an initializer, the value it provides).
    #[prost(string, optional, tag = "8")]
    pub name: Option<String>,
    /// All values as little-endian bytes, row-major; takes precedence over the typed fields.
    #[prost(bytes = "vec", optional, tag = "9")]
    pub raw_data: Option<Vec<u8>>,
    /// Free-form description of the tensor.
    #[prost(string, optional, tag = "12")]
    pub doc_string: Option<String>,
}

/// `ValueInfoProto`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct ValueInfoProto {
    /// Name of the value.
    #[prost(string, optional, tag = "1")]
    pub name: Option<String>,
    /// Element type and shape of the value.
    #[prost(message, optional, tag = "2")]
    pub r#type: Option<TypeProto>,
    /// Free-form description of the value.
    #[prost(string, optional, tag = "3")]
    pub doc_string: Option<String>,
}

/// `TypeProto` (tensor types only: the `value` oneof's `tensor_type`).
#[derive(Clone, PartialEq, prost::Message)]
pub struct TypeProto {
    /// The tensor type (element type and shape).
    #[prost(message, optional, tag = "1")]
    pub tensor_type: Option<TypeProtoTensor>,
}

/// `TypeProto.Tensor`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct TypeProtoTensor {
    /// Element type, a `TensorProto.DataType` code.
    #[prost(int32, optional, tag = "1")]
    pub elem_type: Option<i32>,
    /// The shape; absent when the rank is unknown.
    #[prost(message, optional, tag = "2")]
    pub shape: Option<TensorShapeProto>,
}

/// `TensorShapeProto`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct TensorShapeProto {
    /// The dimensions, outermost first.
    #[prost(message, repeated, tag = "1")]
    pub dim: Vec<Dimension>,
}

/// `TensorShapeProto.Dimension`. onnx.proto has `dim_value` and `dim_param`
/// in a oneof; two optional fields encode the same bytes when at most one
/// is set, which the writer guarantees.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Dimension {
    /// A fixed size.
    #[prost(int64, optional, tag = "1")]
    pub dim_value: Option<i64>,
    /// A symbolic size, e.g. `batch`, the same wherever the name appears.
    #[prost(string, optional, tag = "2")]
    pub dim_param: Option<String>,
    /// Standard meaning of the dimension (e.g. `DATA_BATCH`), if given.
    #[prost(string, optional, tag = "3")]
    pub denotation: Option<String>,
}

impl TensorProto {
    /// The tensor's values as f32, from `raw_data` (little-endian) or
    /// `float_data`. `None` when it is not a FLOAT tensor or the byte count
    /// is not a multiple of 4.
    pub fn f32_values(&self) -> Option<Vec<f32>> {
        if self.data_type != Some(DATA_TYPE_FLOAT) {
            return None;
        }
        match &self.raw_data {
            Some(raw) if raw.len() % 4 == 0 => Some(
                raw.chunks_exact(4)
                    .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                    .collect(),
            ),
            Some(_) => None,
            None => Some(self.float_data.clone()),
        }
    }

    /// The tensor's values as i64, from `raw_data` (little-endian) or
    /// `int64_data`. `None` when it is not an INT64 tensor or the byte count
    /// is not a multiple of 8.
    pub fn i64_values(&self) -> Option<Vec<i64>> {
        if self.data_type != Some(DATA_TYPE_INT64) {
            return None;
        }
        match &self.raw_data {
            Some(raw) if raw.len() % 8 == 0 => Some(
                raw.chunks_exact(8)
                    .map(|c| i64::from_le_bytes(c.try_into().expect("8 bytes")))
                    .collect(),
            ),
            Some(_) => None,
            None => Some(self.int64_data.clone()),
        }
    }
}
