//! The model around a graph, and its bytes.

use crate::error::Error;
use crate::graph::GraphBuilder;
use crate::proto::{ModelProto, OperatorSetIdProto, StringStringEntryProto};
use crate::{DEFAULT_OPSET, IR_VERSION, MAX_OPSET, MIN_OPSET};
use prost::Message;

/// A model: one graph, the opset it is written against, producer and
/// metadata. [`Model::to_bytes`] gives the `.onnx` file's contents (the
/// caller writes them, atomically).
#[derive(Clone, Debug)]
pub struct Model {
    graph: GraphBuilder,
    opset: i64,
    producer: Option<(String, String)>,
    doc: Option<String>,
    model_version: Option<i64>,
    metadata: Vec<(String, String)>,
}

impl Model {
    /// A model of `graph`, at opset [`DEFAULT_OPSET`].
    pub fn new(graph: GraphBuilder) -> Self {
        Model {
            graph,
            opset: DEFAULT_OPSET,
            producer: None,
            doc: None,
            model_version: None,
            metadata: Vec::new(),
        }
    }

    /// The `ai.onnx` opset to declare: [`MIN_OPSET`] to [`MAX_OPSET`], the
    /// range whose semantics the builder's ops follow.
    pub fn opset(mut self, version: i64) -> Self {
        self.opset = version;
        self
    }

    /// `producer_name` and `producer_version`.
    pub fn producer(mut self, name: impl Into<String>, version: impl Into<String>) -> Self {
        self.producer = Some((name.into(), version.into()));
        self
    }

    /// The model's documentation string.
    pub fn doc(mut self, doc: impl Into<String>) -> Self {
        self.doc = Some(doc.into());
        self
    }

    /// `model_version`.
    pub fn model_version(mut self, version: i64) -> Self {
        self.model_version = Some(version);
        self
    }

    /// Adds a `metadata_props` entry (keys must be distinct).
    pub fn metadata(mut self, key: impl Into<String>, value: impl Into<String>) -> Self {
        self.metadata.push((key.into(), value.into()));
        self
    }

    /// The graph.
    pub fn graph(&self) -> &GraphBuilder {
        &self.graph
    }

    /// The `ModelProto`, or what is wrong with the graph or the settings.
    pub fn to_proto(&self) -> Result<ModelProto, Error> {
        if !(MIN_OPSET..=MAX_OPSET).contains(&self.opset) {
            return Err(Error::UnsupportedOpset(self.opset));
        }
        for (i, (k, _)) in self.metadata.iter().enumerate() {
            if self.metadata[..i].iter().any(|(k2, _)| k2 == k) {
                return Err(Error::DuplicateMetadata(k.clone()));
            }
        }
        let graph = self.graph.to_proto()?;
        Ok(ModelProto {
            ir_version: Some(IR_VERSION),
            producer_name: self.producer.as_ref().map(|p| p.0.clone()),
            producer_version: self.producer.as_ref().map(|p| p.1.clone()),
            domain: None,
            model_version: self.model_version,
            doc_string: self.doc.clone(),
            graph: Some(graph),
            opset_import: vec![OperatorSetIdProto {
                domain: Some(String::new()),
                version: Some(self.opset),
            }],
            metadata_props: self
                .metadata
                .iter()
                .map(|(k, v)| StringStringEntryProto {
                    key: Some(k.clone()),
                    value: Some(v.clone()),
                })
                .collect(),
        })
    }

    /// The serialised model: the bytes of a `.onnx` file.
    pub fn to_bytes(&self) -> Result<Vec<u8>, Error> {
        Ok(self.to_proto()?.encode_to_vec())
    }
}

/// Decodes `.onnx` bytes (the subset of fields in [`crate::proto`]).
pub fn decode(bytes: &[u8]) -> Result<ModelProto, Error> {
    Ok(ModelProto::decode(bytes)?)
}
