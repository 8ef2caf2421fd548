//! The typed graph builder.

use crate::error::{Error, Problem};
use crate::proto::{
    self, AttributeProto, Dimension, GraphProto, NodeProto, TensorProto, TensorShapeProto,
    TypeProto, TypeProtoTensor, ValueInfoProto, attribute_type,
};
use std::borrow::Cow;
use std::collections::HashSet;
use std::sync::atomic::{AtomicU32, Ordering};

static NEXT_GRAPH_ID: AtomicU32 = AtomicU32::new(1);

/// A handle to a tensor of a [`GraphBuilder`]: a graph input, an
/// initializer, a constant or a node's output. Handles only come from the
/// builder's methods, so every value a node reads has been produced before
/// it (graphs are topologically sorted by construction); a handle of another
/// builder is reported as [`Problem::UnknownValue`].
///
/// Values made by the builder's methods are float (f32) tensors, except
/// those of [`GraphBuilder::constant_i64`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Value {
    graph: u32,
    index: u32,
}

/// One dimension of a declared input or output shape.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Dim {
    /// A known size.
    Fixed(usize),
    /// A symbolic size (`dim_param`), e.g. the batch `B`; equal names mean
    /// equal sizes.
    Sym(Cow<'static, str>),
    /// A size nothing is said about.
    Unknown,
}

impl Dim {
    /// A symbolic dimension.
    pub fn sym(name: impl Into<Cow<'static, str>>) -> Dim {
        Dim::Sym(name.into())
    }
}

impl From<usize> for Dim {
    fn from(n: usize) -> Dim {
        Dim::Fixed(n)
    }
}

impl From<&'static str> for Dim {
    fn from(s: &'static str) -> Dim {
        Dim::Sym(Cow::Borrowed(s))
    }
}

/// Attributes of [`GraphBuilder::gemm`]: `Y = alpha * A' * B' + beta * C`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GemmAttrs {
    /// Scale of the product (default 1).
    pub alpha: f32,
    /// Scale of `C` (default 1).
    pub beta: f32,
    /// Use `A` transposed.
    pub trans_a: bool,
    /// Use `B` transposed (PyTorch's `Linear` weight layout `[out, in]`).
    pub trans_b: bool,
}

impl Default for GemmAttrs {
    fn default() -> Self {
        GemmAttrs {
            alpha: 1.0,
            beta: 1.0,
            trans_a: false,
            trans_b: false,
        }
    }
}

/// Attributes of [`GraphBuilder::conv`]. Empty lists are left out of the
/// node (ONNX's defaults: stride 1, no padding, dilation 1); the kernel
/// shape is taken from the weights.
#[derive(Clone, Debug, PartialEq)]
pub struct ConvAttrs {
    /// One stride per spatial axis.
    pub strides: Vec<i64>,
    /// `[x1_begin, x2_begin, ..., x1_end, x2_end, ...]`.
    pub pads: Vec<i64>,
    /// One dilation per spatial axis.
    pub dilations: Vec<i64>,
    /// Number of groups (default 1).
    pub group: i64,
}

impl Default for ConvAttrs {
    fn default() -> Self {
        ConvAttrs {
            strides: vec![],
            pads: vec![],
            dilations: vec![],
            group: 1,
        }
    }
}

impl ConvAttrs {
    /// 2-D: the same stride and padding on both axes and both sides.
    pub fn square(stride: i64, pad: i64) -> Self {
        ConvAttrs {
            strides: vec![stride; 2],
            pads: vec![pad; 4],
            ..Default::default()
        }
    }
}

/// Attributes of [`GraphBuilder::conv_transpose`]. Empty lists are left out
/// of the node (ONNX's defaults).
#[derive(Clone, Debug, PartialEq)]
pub struct ConvTransposeAttrs {
    /// One stride per spatial axis.
    pub strides: Vec<i64>,
    /// `[x1_begin, x2_begin, ..., x1_end, x2_end, ...]`.
    pub pads: Vec<i64>,
    /// One dilation per spatial axis.
    pub dilations: Vec<i64>,
    /// Extra size added to one side of each spatial axis of the output.
    pub output_padding: Vec<i64>,
    /// Number of groups (default 1).
    pub group: i64,
}

impl Default for ConvTransposeAttrs {
    fn default() -> Self {
        ConvTransposeAttrs {
            strides: vec![],
            pads: vec![],
            dilations: vec![],
            output_padding: vec![],
            group: 1,
        }
    }
}

impl ConvTransposeAttrs {
    /// 2-D: the same stride and padding on both axes and both sides. The
    /// decoders' upsampling layer (kernel 4) is `square(2, 1)`: it doubles
    /// the spatial size.
    pub fn square(stride: i64, pad: i64) -> Self {
        ConvTransposeAttrs {
            strides: vec![stride; 2],
            pads: vec![pad; 4],
            ..Default::default()
        }
    }
}

/// An attribute value for [`GraphBuilder::node`].
#[derive(Clone, Debug, PartialEq)]
pub enum Attr {
    /// `FLOAT`
    Float(f32),
    /// `INT`
    Int(i64),
    /// `STRING`
    String(String),
    /// `FLOATS`
    Floats(Vec<f32>),
    /// `INTS`
    Ints(Vec<i64>),
    /// `TENSOR`
    Tensor(TensorProto),
}

impl Attr {
    fn to_proto(&self, name: &str) -> AttributeProto {
        let mut a = AttributeProto {
            name: Some(name.to_string()),
            ..Default::default()
        };
        match self {
            Attr::Float(v) => {
                a.f = Some(*v);
                a.r#type = Some(attribute_type::FLOAT);
            }
            Attr::Int(v) => {
                a.i = Some(*v);
                a.r#type = Some(attribute_type::INT);
            }
            Attr::String(v) => {
                a.s = Some(v.as_bytes().to_vec());
                a.r#type = Some(attribute_type::STRING);
            }
            Attr::Floats(v) => {
                a.floats = v.clone();
                a.r#type = Some(attribute_type::FLOATS);
            }
            Attr::Ints(v) => {
                a.ints = v.clone();
                a.r#type = Some(attribute_type::INTS);
            }
            Attr::Tensor(t) => {
                a.t = Some(t.clone());
                a.r#type = Some(attribute_type::TENSOR);
            }
        }
        a
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum ElemType {
    F32,
    I64,
}

impl ElemType {
    fn data_type(self) -> i32 {
        match self {
            ElemType::F32 => proto::DATA_TYPE_FLOAT,
            ElemType::I64 => proto::DATA_TYPE_INT64,
        }
    }
}

#[derive(Clone, Debug)]
enum Origin {
    Input,
    Initializer,
    Node { node: usize, slot: usize },
}

#[derive(Clone, Debug)]
struct ValueEntry {
    /// The name given by the caller (inputs, initializers, outputs,
    /// [`GraphBuilder::set_name`]); others are named when serialised.
    name: Option<String>,
    origin: Origin,
    elem: ElemType,
    /// The shape, where it is known statically (initializers, constants).
    dims: Option<Vec<usize>>,
}

#[derive(Clone, Debug)]
struct Node {
    op: String,
    domain: Option<String>,
    /// `None` is a skipped optional input (written as "").
    inputs: Vec<Option<Value>>,
    outputs: Vec<Value>,
    attrs: Vec<AttributeProto>,
}

#[derive(Clone, Debug)]
struct Initializer {
    value: Value,
    dims: Vec<usize>,
    raw: Vec<u8>,
    elem: ElemType,
}

/// Builds one ONNX graph from typed [`Value`] handles.
///
/// Methods that add nodes return the new values directly; the structural
/// problems they notice (foreign handles, duplicate names, tensor sizes that
/// do not match their dims, bad attributes) are collected and returned, all
/// together, as [`Error::Invalid`] by [`GraphBuilder::to_proto`] and
/// [`Model::to_bytes`](crate::Model::to_bytes). [`GraphBuilder::problems`]
/// shows them earlier.
#[derive(Clone, Debug)]
pub struct GraphBuilder {
    id: u32,
    name: String,
    doc: Option<String>,
    values: Vec<ValueEntry>,
    inputs: Vec<(Value, Vec<Dim>)>,
    initializers: Vec<Initializer>,
    nodes: Vec<Node>,
    outputs: Vec<(Value, Vec<Dim>)>,
    problems: Vec<Problem>,
}

fn f32_bytes(data: &[f32]) -> Vec<u8> {
    data.iter().flat_map(|v| v.to_le_bytes()).collect()
}

fn i64_bytes(data: &[i64]) -> Vec<u8> {
    data.iter().flat_map(|v| v.to_le_bytes()).collect()
}

fn dims_i64(dims: &[usize]) -> Vec<i64> {
    dims.iter().map(|&d| d as i64).collect()
}

fn value_info(name: String, elem: ElemType, dims: &[Dim]) -> ValueInfoProto {
    let dim = dims
        .iter()
        .map(|d| match d {
            Dim::Fixed(n) => Dimension {
                dim_value: Some(*n as i64),
                ..Default::default()
            },
            Dim::Sym(s) => Dimension {
                dim_param: Some(s.to_string()),
                ..Default::default()
            },
            Dim::Unknown => Dimension::default(),
        })
        .collect();
    ValueInfoProto {
        name: Some(name),
        r#type: Some(TypeProto {
            tensor_type: Some(TypeProtoTensor {
                elem_type: Some(elem.data_type()),
                shape: Some(TensorShapeProto { dim }),
            }),
        }),
        doc_string: None,
    }
}

impl GraphBuilder {
    /// An empty graph called `name`.
    pub fn new(name: impl Into<String>) -> Self {
        GraphBuilder {
            id: NEXT_GRAPH_ID.fetch_add(1, Ordering::Relaxed),
            name: name.into(),
            doc: None,
            values: Vec::new(),
            inputs: Vec::new(),
            initializers: Vec::new(),
            nodes: Vec::new(),
            outputs: Vec::new(),
            problems: Vec::new(),
        }
    }

    /// The graph's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Sets the graph's documentation string.
    pub fn doc(&mut self, doc: impl Into<String>) -> &mut Self {
        self.doc = Some(doc.into());
        self
    }

    /// The problems found so far (the same that [`GraphBuilder::to_proto`]
    /// would report, less those only found when names are resolved).
    pub fn problems(&self) -> &[Problem] {
        &self.problems
    }

    /// Number of nodes so far.
    pub fn node_count(&self) -> usize {
        self.nodes.len()
    }

    fn new_value(
        &mut self,
        name: Option<String>,
        origin: Origin,
        elem: ElemType,
        dims: Option<Vec<usize>>,
    ) -> Value {
        let index = self.values.len() as u32;
        self.values.push(ValueEntry {
            name,
            origin,
            elem,
            dims,
        });
        Value {
            graph: self.id,
            index,
        }
    }

    fn owns(&self, v: Value) -> bool {
        v.graph == self.id && (v.index as usize) < self.values.len()
    }

    fn entry(&self, v: Value) -> Option<&ValueEntry> {
        self.owns(v).then(|| &self.values[v.index as usize])
    }

    /// The statically known shape of `v` (initializers and constants).
    pub fn static_dims(&self, v: Value) -> Option<&[usize]> {
        self.entry(v).and_then(|e| e.dims.as_deref())
    }

    fn check_name(&mut self, name: &str, what: &str) {
        if name.is_empty() {
            self.problems.push(Problem::EmptyName {
                what: what.to_string(),
            });
        }
    }

    fn check_size(&mut self, name: &str, dims: &[usize], got: usize) {
        let expected = dims.iter().product::<usize>();
        if expected != got {
            self.problems.push(Problem::TensorSize {
                name: name.to_string(),
                dims: dims.to_vec(),
                expected,
                got,
            });
        }
    }

    fn next_node_name(&self, op: &str) -> String {
        format!("{op}_{}", self.nodes.len())
    }

    fn op_problem(&mut self, node: &str, message: impl Into<String>) {
        self.problems.push(Problem::Operator {
            node: node.to_string(),
            message: message.into(),
        });
    }

    /// A float graph input of the given shape.
    pub fn input(&mut self, name: &str, dims: &[Dim]) -> Value {
        self.check_name(name, "a graph input");
        let v = self.new_value(Some(name.to_string()), Origin::Input, ElemType::F32, None);
        self.inputs.push((v, dims.to_vec()));
        v
    }

    /// A float initializer (a weight), stored as little-endian `raw_data`.
    pub fn initializer(&mut self, name: &str, dims: &[usize], data: &[f32]) -> Value {
        self.check_name(name, "an initializer");
        self.check_size(name, dims, data.len());
        let bad: Vec<usize> = data
            .iter()
            .enumerate()
            .filter(|(_, v)| !v.is_finite())
            .map(|(i, _)| i)
            .collect();
        if let Some(&first) = bad.first() {
            self.problems.push(Problem::NonFinite {
                name: name.to_string(),
                count: bad.len(),
                first,
            });
        }
        let v = self.new_value(
            Some(name.to_string()),
            Origin::Initializer,
            ElemType::F32,
            Some(dims.to_vec()),
        );
        self.initializers.push(Initializer {
            value: v,
            dims: dims.to_vec(),
            raw: f32_bytes(data),
            elem: ElemType::F32,
        });
        v
    }

    /// Names an intermediate value (otherwise it is named after its node).
    /// Inputs, initializers and outputs already have names.
    pub fn set_name(&mut self, v: Value, name: &str) -> Value {
        self.check_name(name, "a value");
        if !self.owns(v) {
            self.problems.push(Problem::UnknownValue {
                used_by: format!("set_name('{name}')"),
            });
            return v;
        }
        let e = &mut self.values[v.index as usize];
        match &e.name {
            Some(old) => {
                let p = Problem::Rename {
                    name: old.clone(),
                    wanted: name.to_string(),
                };
                self.problems.push(p);
            }
            None => e.name = Some(name.to_string()),
        }
        v
    }

    /// Declares `v` a graph output called `name` with the given shape. A
    /// node output without a name takes the name; anything else (an input,
    /// an initializer, an already named value) is passed through an
    /// `Identity` node.
    pub fn output(&mut self, v: Value, name: &str, dims: &[Dim]) -> Value {
        self.check_name(name, "a graph output");
        let Some(e) = self.entry(v) else {
            self.problems.push(Problem::UnknownValue {
                used_by: format!("graph output '{name}'"),
            });
            return v;
        };
        let (elem, renamable) = (
            e.elem,
            e.name.is_none() && matches!(e.origin, Origin::Node { .. }),
        );
        if elem != ElemType::F32 {
            self.problems.push(Problem::OutputType {
                name: name.to_string(),
            });
        }
        let out = if renamable {
            self.values[v.index as usize].name = Some(name.to_string());
            v
        } else {
            let out = self.add_node("Identity", &[Some(v)], 1, vec![])[0];
            self.values[out.index as usize].name = Some(name.to_string());
            out
        };
        self.outputs.push((out, dims.to_vec()));
        out
    }

    fn add_node(
        &mut self,
        op: &str,
        inputs: &[Option<Value>],
        n_outputs: usize,
        attrs: Vec<AttributeProto>,
    ) -> Vec<Value> {
        let node = self.nodes.len();
        let node_name = self.next_node_name(op);
        for (k, v) in inputs.iter().enumerate() {
            if let Some(v) = v
                && !self.owns(*v)
            {
                self.problems.push(Problem::UnknownValue {
                    used_by: format!("input {k} of {node_name}"),
                });
            }
        }
        let outputs = (0..n_outputs)
            .map(|slot| self.new_value(None, Origin::Node { node, slot }, ElemType::F32, None))
            .collect::<Vec<_>>();
        self.nodes.push(Node {
            op: op.to_string(),
            domain: None,
            inputs: inputs.to_vec(),
            outputs: outputs.clone(),
            attrs,
        });
        outputs
    }

    fn add1(&mut self, op: &str, inputs: &[Value], attrs: Vec<AttributeProto>) -> Value {
        let inputs: Vec<Option<Value>> = inputs.iter().copied().map(Some).collect();
        self.add_node(op, &inputs, 1, attrs)[0]
    }

    /// Any operator of the default domain: `n_outputs` float outputs. For the
    /// ops this builder has no method for; no checks beyond the handles.
    pub fn node(
        &mut self,
        op_type: &str,
        inputs: &[Value],
        n_outputs: usize,
        attrs: &[(&str, Attr)],
    ) -> Vec<Value> {
        let attrs = attrs.iter().map(|(n, a)| a.to_proto(n)).collect();
        let inputs: Vec<Option<Value>> = inputs.iter().copied().map(Some).collect();
        self.add_node(op_type, &inputs, n_outputs, attrs)
    }

    fn constant_node(&mut self, dims: &[usize], raw: Vec<u8>, elem: ElemType) -> Value {
        let tensor = TensorProto {
            dims: dims_i64(dims),
            data_type: Some(elem.data_type()),
            raw_data: Some(raw),
            ..Default::default()
        };
        let v = self.add_node(
            "Constant",
            &[],
            1,
            vec![Attr::Tensor(tensor).to_proto("value")],
        )[0];
        let e = &mut self.values[v.index as usize];
        e.elem = elem;
        e.dims = Some(dims.to_vec());
        v
    }

    /// A float `Constant` node (for small tensors; weights belong in
    /// [`GraphBuilder::initializer`]).
    pub fn constant(&mut self, dims: &[usize], data: &[f32]) -> Value {
        let name = self.next_node_name("Constant");
        self.check_size(&name, dims, data.len());
        self.constant_node(dims, f32_bytes(data), ElemType::F32)
    }

    /// A float scalar (rank 0) constant, e.g. the `+ 1` of `F_nlin + 1`.
    pub fn scalar(&mut self, v: f32) -> Value {
        self.constant_node(&[], f32_bytes(&[v]), ElemType::F32)
    }

    /// A 1-D int64 constant, for [`GraphBuilder::node`] inputs that take
    /// int64 tensors (shapes, axes). The typed methods make their own.
    pub fn constant_i64(&mut self, data: &[i64]) -> Value {
        self.constant_node(&[data.len()], i64_bytes(data), ElemType::I64)
    }

    // ---- linear algebra ----

    /// `Gemm`: `alpha * A' * B' + beta * C` for 2-D `A`, `B`; `C`
    /// broadcasts to the result (a bias `[N]`).
    pub fn gemm(&mut self, a: Value, b: Value, c: Option<Value>, attrs: GemmAttrs) -> Value {
        let node = self.next_node_name("Gemm");
        if let Some(bd) = self.static_dims(b).map(<[usize]>::to_vec) {
            if bd.len() != 2 {
                self.op_problem(&node, format!("B must be 2-D, it has dims {bd:?}"));
            } else if let Some(cd) = c.and_then(|c| self.static_dims(c)).map(<[usize]>::to_vec) {
                let n = if attrs.trans_b { bd[0] } else { bd[1] };
                if cd.len() > 2 || cd.last().is_some_and(|&l| l != n && l != 1) {
                    self.op_problem(
                        &node,
                        format!(
                            "C with dims {cd:?} does not broadcast to the {n} columns of B{} {bd:?}",
                            if attrs.trans_b { "^T" } else { "" }
                        ),
                    );
                }
            }
        }
        let mut a_ = vec![];
        if attrs.alpha != 1.0 {
            a_.push(Attr::Float(attrs.alpha).to_proto("alpha"));
        }
        if attrs.beta != 1.0 {
            a_.push(Attr::Float(attrs.beta).to_proto("beta"));
        }
        if attrs.trans_a {
            a_.push(Attr::Int(1).to_proto("transA"));
        }
        if attrs.trans_b {
            a_.push(Attr::Int(1).to_proto("transB"));
        }
        let mut inputs = vec![Some(a), Some(b)];
        if c.is_some() {
            inputs.push(c);
        }
        self.add_node("Gemm", &inputs, 1, a_)[0]
    }

    /// `MatMul` (numpy `matmul` semantics, batched and broadcasting).
    pub fn matmul(&mut self, a: Value, b: Value) -> Value {
        self.add1("MatMul", &[a, b], vec![])
    }

    // ---- element-wise binary (numpy broadcasting) ----

    /// `Add`, broadcasting.
    pub fn add(&mut self, a: Value, b: Value) -> Value {
        self.add1("Add", &[a, b], vec![])
    }

    /// `Sub`, broadcasting.
    pub fn sub(&mut self, a: Value, b: Value) -> Value {
        self.add1("Sub", &[a, b], vec![])
    }

    /// `Mul`, broadcasting.
    pub fn mul(&mut self, a: Value, b: Value) -> Value {
        self.add1("Mul", &[a, b], vec![])
    }

    /// `Div`, broadcasting.
    pub fn div(&mut self, a: Value, b: Value) -> Value {
        self.add1("Div", &[a, b], vec![])
    }

    /// `Pow`, broadcasting.
    pub fn pow(&mut self, a: Value, b: Value) -> Value {
        self.add1("Pow", &[a, b], vec![])
    }

    // ---- element-wise unary ----

    /// `LeakyRelu`: `x` for `x >= 0`, `alpha x` otherwise.
    pub fn leaky_relu(&mut self, x: Value, alpha: f32) -> Value {
        if !alpha.is_finite() {
            let node = self.next_node_name("LeakyRelu");
            self.op_problem(&node, format!("alpha {alpha} is not finite"));
        }
        self.add1(
            "LeakyRelu",
            &[x],
            vec![Attr::Float(alpha).to_proto("alpha")],
        )
    }

    /// `Relu`.
    pub fn relu(&mut self, x: Value) -> Value {
        self.add1("Relu", &[x], vec![])
    }

    /// `Exp`.
    pub fn exp(&mut self, x: Value) -> Value {
        self.add1("Exp", &[x], vec![])
    }

    /// `Softplus`: `ln(1 + e^x)`.
    pub fn softplus(&mut self, x: Value) -> Value {
        self.add1("Softplus", &[x], vec![])
    }

    /// `Sigmoid`.
    pub fn sigmoid(&mut self, x: Value) -> Value {
        self.add1("Sigmoid", &[x], vec![])
    }

    /// `Tanh`.
    pub fn tanh(&mut self, x: Value) -> Value {
        self.add1("Tanh", &[x], vec![])
    }

    /// `Neg`.
    pub fn neg(&mut self, x: Value) -> Value {
        self.add1("Neg", &[x], vec![])
    }

    /// `Abs`.
    pub fn abs(&mut self, x: Value) -> Value {
        self.add1("Abs", &[x], vec![])
    }

    /// `Sqrt`.
    pub fn sqrt(&mut self, x: Value) -> Value {
        self.add1("Sqrt", &[x], vec![])
    }

    /// `Identity`.
    pub fn identity(&mut self, x: Value) -> Value {
        self.add1("Identity", &[x], vec![])
    }

    // ---- convolutions ----

    fn check_conv_lists(
        &mut self,
        node: &str,
        spatial: usize,
        lists: &[(&str, &[i64], usize)],
        group: i64,
    ) {
        for (name, list, per_axis) in lists {
            if !list.is_empty() && list.len() != spatial * per_axis {
                self.op_problem(
                    node,
                    format!(
                        "{name} has {} entries; {} spatial axes need {}",
                        list.len(),
                        spatial,
                        spatial * per_axis
                    ),
                );
            }
        }
        if group < 1 {
            self.op_problem(node, format!("group {group} must be at least 1"));
        }
    }

    fn conv_attrs(list: &[(&str, &[i64])], group: i64) -> Vec<AttributeProto> {
        let mut a: Vec<AttributeProto> = list
            .iter()
            .filter(|(_, l)| !l.is_empty())
            .map(|(n, l)| Attr::Ints(l.to_vec()).to_proto(n))
            .collect();
        if group != 1 {
            a.push(Attr::Int(group).to_proto("group"));
        }
        a
    }

    /// `Conv`: `x [N, C, spatial...]`, weights `w [M, C/group, k...]`,
    /// optional bias `[M]`.
    pub fn conv(&mut self, x: Value, w: Value, b: Option<Value>, attrs: &ConvAttrs) -> Value {
        let node = self.next_node_name("Conv");
        if let Some(wd) = self.static_dims(w).map(<[usize]>::to_vec) {
            if wd.len() < 3 {
                self.op_problem(&node, format!("weights must have rank >= 3, got {wd:?}"));
            } else {
                self.check_conv_lists(
                    &node,
                    wd.len() - 2,
                    &[
                        ("strides", &attrs.strides, 1),
                        ("pads", &attrs.pads, 2),
                        ("dilations", &attrs.dilations, 1),
                    ],
                    attrs.group,
                );
                if let Some(bd) = b.and_then(|b| self.static_dims(b)).map(<[usize]>::to_vec)
                    && bd != [wd[0]]
                {
                    self.op_problem(
                        &node,
                        format!(
                            "bias dims {bd:?} do not match the {} output channels",
                            wd[0]
                        ),
                    );
                }
            }
        }
        let a = Self::conv_attrs(
            &[
                ("strides", &attrs.strides),
                ("pads", &attrs.pads),
                ("dilations", &attrs.dilations),
            ],
            attrs.group,
        );
        let mut inputs = vec![Some(x), Some(w)];
        if b.is_some() {
            inputs.push(b);
        }
        self.add_node("Conv", &inputs, 1, a)[0]
    }

    /// `ConvTranspose`: `x [N, C, spatial...]`, weights
    /// `w [C, M/group, k...]`, optional bias `[M]`. Output size per axis:
    /// `stride (in - 1) + output_padding + (k - 1) dilation + 1 - pad_begin - pad_end`.
    pub fn conv_transpose(
        &mut self,
        x: Value,
        w: Value,
        b: Option<Value>,
        attrs: &ConvTransposeAttrs,
    ) -> Value {
        let node = self.next_node_name("ConvTranspose");
        if let Some(wd) = self.static_dims(w).map(<[usize]>::to_vec) {
            if wd.len() < 3 {
                self.op_problem(&node, format!("weights must have rank >= 3, got {wd:?}"));
            } else {
                self.check_conv_lists(
                    &node,
                    wd.len() - 2,
                    &[
                        ("strides", &attrs.strides, 1),
                        ("pads", &attrs.pads, 2),
                        ("dilations", &attrs.dilations, 1),
                        ("output_padding", &attrs.output_padding, 1),
                    ],
                    attrs.group,
                );
                let m = wd[1] * attrs.group.max(1) as usize;
                if let Some(bd) = b.and_then(|b| self.static_dims(b)).map(<[usize]>::to_vec)
                    && bd != [m]
                {
                    self.op_problem(
                        &node,
                        format!("bias dims {bd:?} do not match the {m} output channels"),
                    );
                }
            }
        }
        let a = Self::conv_attrs(
            &[
                ("strides", &attrs.strides),
                ("pads", &attrs.pads),
                ("dilations", &attrs.dilations),
                ("output_padding", &attrs.output_padding),
            ],
            attrs.group,
        );
        let mut inputs = vec![Some(x), Some(w)];
        if b.is_some() {
            inputs.push(b);
        }
        self.add_node("ConvTranspose", &inputs, 1, a)[0]
    }

    // ---- shapes ----

    /// `Reshape` to a constant shape: `0` copies the input's size on that
    /// axis (so a symbolic batch survives), `-1` is inferred.
    pub fn reshape(&mut self, x: Value, shape: &[i64]) -> Value {
        let s = self.constant_i64(shape);
        let node = self.next_node_name("Reshape");
        if shape.iter().filter(|&&d| d == -1).count() > 1 || shape.iter().any(|&d| d < -1) {
            self.op_problem(
                &node,
                format!("shape {shape:?}: at most one -1 and no other negative sizes"),
            );
        }
        self.add1("Reshape", &[x, s], vec![])
    }

    /// `Transpose` by a permutation of the axes.
    pub fn transpose(&mut self, x: Value, perm: &[i64]) -> Value {
        let node = self.next_node_name("Transpose");
        let mut seen = perm.to_vec();
        seen.sort_unstable();
        if seen != (0..perm.len() as i64).collect::<Vec<_>>() {
            self.op_problem(&node, format!("perm {perm:?} is not a permutation"));
        }
        self.add1(
            "Transpose",
            &[x],
            vec![Attr::Ints(perm.to_vec()).to_proto("perm")],
        )
    }

    /// `Concat` along `axis` (negative counts from the end).
    pub fn concat(&mut self, xs: &[Value], axis: i64) -> Value {
        if xs.is_empty() {
            let node = self.next_node_name("Concat");
            self.op_problem(&node, "needs at least one input");
        }
        self.add1("Concat", xs, vec![Attr::Int(axis).to_proto("axis")])
    }

    /// `Slice` with constant `starts`, `ends`, `axes` (empty: the first
    /// axes in order) and `steps` (empty: all 1). Ends beyond the size clamp
    /// (use `i64::MAX` for "to the end").
    pub fn slice(
        &mut self,
        x: Value,
        starts: &[i64],
        ends: &[i64],
        axes: &[i64],
        steps: &[i64],
    ) -> Value {
        let n = starts.len();
        let s = self.constant_i64(starts);
        let e = self.constant_i64(ends);
        let mut inputs = vec![Some(x), Some(s), Some(e)];
        if !axes.is_empty() || !steps.is_empty() {
            let a = if axes.is_empty() {
                (0..n as i64).collect::<Vec<_>>()
            } else {
                axes.to_vec()
            };
            inputs.push(Some(self.constant_i64(&a)));
        }
        if !steps.is_empty() {
            inputs.push(Some(self.constant_i64(steps)));
        }
        let node = self.next_node_name("Slice");
        if ends.len() != n
            || (!axes.is_empty() && axes.len() != n)
            || (!steps.is_empty() && steps.len() != n)
        {
            self.op_problem(
                &node,
                format!(
                    "starts, ends, axes, steps have {n}, {}, {}, {} entries (axes and steps may be empty)",
                    ends.len(),
                    axes.len(),
                    steps.len()
                ),
            );
        }
        if steps.contains(&0) {
            self.op_problem(&node, "a step of 0");
        }
        self.add_node("Slice", &inputs, 1, vec![])[0]
    }

    /// `Split` along `axis` into pieces of the given sizes (one value each).
    pub fn split(&mut self, x: Value, axis: i64, sizes: &[i64]) -> Vec<Value> {
        let s = self.constant_i64(sizes);
        if sizes.is_empty() || sizes.iter().any(|&s| s < 0) {
            let node = self.next_node_name("Split");
            self.op_problem(&node, format!("sizes {sizes:?} must be non-empty and >= 0"));
        }
        self.add_node(
            "Split",
            &[Some(x), Some(s)],
            sizes.len().max(1),
            vec![Attr::Int(axis).to_proto("axis")],
        )
    }

    /// `Unsqueeze`: inserts size-1 axes at `axes` (of the output).
    pub fn unsqueeze(&mut self, x: Value, axes: &[i64]) -> Value {
        let a = self.constant_i64(axes);
        self.add1("Unsqueeze", &[x, a], vec![])
    }

    /// `Squeeze`: removes the size-1 axes `axes` (empty: all size-1 axes).
    pub fn squeeze(&mut self, x: Value, axes: &[i64]) -> Value {
        if axes.is_empty() {
            return self.add1("Squeeze", &[x], vec![]);
        }
        let a = self.constant_i64(axes);
        self.add1("Squeeze", &[x, a], vec![])
    }

    // ---- serialisation ----

    /// The `GraphProto`, or every structural problem found.
    pub fn to_proto(&self) -> Result<GraphProto, Error> {
        let mut problems = self.problems.clone();
        if self.outputs.is_empty() {
            problems.push(Problem::NoOutputs);
        }
        // Names: those given first, then node-derived ones that avoid them.
        let mut taken: HashSet<String> = HashSet::new();
        let mut dup = HashSet::new();
        for e in &self.values {
            if let Some(n) = &e.name
                && !n.is_empty()
                && !taken.insert(n.clone())
                && dup.insert(n.clone())
            {
                problems.push(Problem::DuplicateName { name: n.clone() });
            }
        }
        if !problems.is_empty() {
            return Err(Error::Invalid {
                graph: self.name.clone(),
                problems,
            });
        }
        let node_names: Vec<String> = self
            .nodes
            .iter()
            .enumerate()
            .map(|(i, n)| format!("{}_{i}", n.op))
            .collect();
        let mut names: Vec<String> = Vec::with_capacity(self.values.len());
        for e in &self.values {
            let name = match (&e.name, &e.origin) {
                (Some(n), _) => n.clone(),
                (None, Origin::Node { node, slot }) => {
                    let n_out = self.nodes[*node].outputs.len();
                    let mut base = if n_out == 1 {
                        node_names[*node].clone()
                    } else {
                        format!("{}_{slot}", node_names[*node])
                    };
                    while taken.contains(&base) {
                        base.push('_');
                    }
                    taken.insert(base.clone());
                    base
                }
                (None, _) => unreachable!("inputs and initializers are named"),
            };
            names.push(name);
        }
        let name_of = |v: &Value| names[v.index as usize].clone();
        let node = self
            .nodes
            .iter()
            .zip(&node_names)
            .map(|(n, node_name)| NodeProto {
                input: n
                    .inputs
                    .iter()
                    .map(|v| v.as_ref().map(name_of).unwrap_or_default())
                    .collect(),
                output: n.outputs.iter().map(name_of).collect(),
                name: Some(node_name.clone()),
                op_type: Some(n.op.clone()),
                attribute: n.attrs.clone(),
                doc_string: None,
                domain: n.domain.clone(),
            })
            .collect();
        let initializer = self
            .initializers
            .iter()
            .map(|i| TensorProto {
                dims: dims_i64(&i.dims),
                data_type: Some(i.elem.data_type()),
                name: Some(name_of(&i.value)),
                raw_data: Some(i.raw.clone()),
                ..Default::default()
            })
            .collect();
        let info = |(v, dims): &(Value, Vec<Dim>)| {
            value_info(name_of(v), self.values[v.index as usize].elem, dims)
        };
        Ok(GraphProto {
            node,
            name: Some(self.name.clone()),
            initializer,
            doc_string: self.doc.clone(),
            input: self.inputs.iter().map(info).collect(),
            output: self.outputs.iter().map(info).collect(),
            value_info: vec![],
        })
    }
}
