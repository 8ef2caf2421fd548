//! The builder's structure, errors and bytes, read back with the decoder.

use travatar_onnx::proto::{self, attribute_type};
use travatar_onnx::{
    ConvAttrs, ConvTransposeAttrs, Dim, Error, GemmAttrs, GraphBuilder, IR_VERSION, Model, Problem,
    decode,
};

fn small() -> GraphBuilder {
    let mut g = GraphBuilder::new("small");
    let z = g.input("z", &[Dim::sym("B"), Dim::Fixed(3)]);
    let w = g.initializer("fc.w", &[2, 3], &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    let b = g.initializer("fc.b", &[2], &[0.5, -0.5]);
    let h = g.gemm(
        z,
        w,
        Some(b),
        GemmAttrs {
            trans_b: true,
            ..Default::default()
        },
    );
    let h = g.leaky_relu(h, 0.2);
    g.output(h, "y", &[Dim::sym("B"), Dim::Fixed(2)]);
    g
}

#[test]
fn round_trip_keeps_everything() {
    let bytes = Model::new(small())
        .producer("travatar", "0.1.0")
        .metadata("format", "1")
        .metadata("units", "mm")
        .doc("a test")
        .to_bytes()
        .unwrap();
    let m = decode(&bytes).unwrap();
    assert_eq!(m.ir_version, Some(IR_VERSION));
    assert_eq!(m.ir_version, Some(8));
    assert_eq!(m.opset_import.len(), 1);
    assert_eq!(m.opset_import[0].domain.as_deref(), Some(""));
    assert_eq!(m.opset_import[0].version, Some(17));
    assert_eq!(m.producer_name.as_deref(), Some("travatar"));
    assert_eq!(m.producer_version.as_deref(), Some("0.1.0"));
    assert_eq!(m.doc_string.as_deref(), Some("a test"));
    let meta: Vec<(String, String)> = m
        .metadata_props
        .iter()
        .map(|e| (e.key.clone().unwrap(), e.value.clone().unwrap()))
        .collect();
    assert_eq!(
        meta,
        [("format".into(), "1".into()), ("units".into(), "mm".into())]
    );

    let g = m.graph.unwrap();
    assert_eq!(g.name.as_deref(), Some("small"));
    let ops: Vec<&str> = g
        .node
        .iter()
        .map(|n| n.op_type.as_deref().unwrap())
        .collect();
    assert_eq!(ops, ["Gemm", "LeakyRelu"]);
    assert_eq!(g.node[0].input, ["z", "fc.w", "fc.b"]);
    assert_eq!(g.node[1].input, g.node[0].output);
    assert_eq!(g.node[1].output, ["y"]);
    let trans_b = &g.node[0].attribute[0];
    assert_eq!(trans_b.name.as_deref(), Some("transB"));
    assert_eq!(trans_b.i, Some(1));
    assert_eq!(trans_b.r#type, Some(attribute_type::INT));
    let alpha = &g.node[1].attribute[0];
    assert_eq!(
        (alpha.f, alpha.r#type),
        (Some(0.2), Some(attribute_type::FLOAT))
    );

    // Initializers: f32 little-endian raw_data.
    assert_eq!(g.initializer.len(), 2);
    let w = &g.initializer[0];
    assert_eq!(w.name.as_deref(), Some("fc.w"));
    assert_eq!(w.dims, [2, 3]);
    assert_eq!(w.data_type, Some(proto::DATA_TYPE_FLOAT));
    assert_eq!(&w.raw_data.as_ref().unwrap()[..4], &1.0f32.to_le_bytes());
    assert_eq!(w.f32_values().unwrap(), [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    assert!(w.float_data.is_empty());

    // Shapes: symbolic batch, fixed features.
    let shape = |v: &proto::ValueInfoProto| {
        v.r#type
            .as_ref()
            .unwrap()
            .tensor_type
            .as_ref()
            .unwrap()
            .shape
            .as_ref()
            .unwrap()
            .dim
            .iter()
            .map(|d| match (&d.dim_value, &d.dim_param) {
                (Some(v), None) => v.to_string(),
                (None, Some(p)) => p.clone(),
                _ => "?".into(),
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(g.input.len(), 1);
    assert_eq!(g.input[0].name.as_deref(), Some("z"));
    assert_eq!(shape(&g.input[0]), ["B", "3"]);
    assert_eq!(g.output[0].name.as_deref(), Some("y"));
    assert_eq!(shape(&g.output[0]), ["B", "2"]);
    let elem = g.output[0]
        .r#type
        .as_ref()
        .unwrap()
        .tensor_type
        .as_ref()
        .unwrap()
        .elem_type;
    assert_eq!(elem, Some(proto::DATA_TYPE_FLOAT));
}

#[test]
fn wire_format_starts_with_ir_version_field() {
    let bytes = Model::new(small()).to_bytes().unwrap();
    // Field 1 (ir_version), varint: tag byte 0x08, then 8.
    assert_eq!(&bytes[..2], &[0x08, 0x08]);
}

#[test]
fn shape_operands_are_int64_constants() {
    let mut g = GraphBuilder::new("reshape");
    let x = g.input("x", &[Dim::sym("B"), Dim::Fixed(6)]);
    let r = g.reshape(x, &[0, 2, 3]);
    g.output(r, "y", &[Dim::sym("B"), Dim::Fixed(2), Dim::Fixed(3)]);
    let m = decode(&Model::new(g).to_bytes().unwrap()).unwrap();
    let g = m.graph.unwrap();
    assert_eq!(g.node[0].op_type.as_deref(), Some("Constant"));
    let t = g.node[0].attribute[0].t.as_ref().unwrap();
    assert_eq!(g.node[0].attribute[0].name.as_deref(), Some("value"));
    assert_eq!(t.dims, [3]);
    assert_eq!(t.i64_values().unwrap(), [0, 2, 3]);
    assert_eq!(g.node[1].input[1], g.node[0].output[0]);
}

#[test]
fn outputs_of_inputs_and_repeated_outputs_go_through_identity() {
    let mut g = GraphBuilder::new("pass");
    let x = g.input("x", &[Dim::Fixed(2)]);
    let w = g.initializer("w", &[2], &[1.0, 2.0]);
    let s = g.add(x, w);
    g.output(x, "x_out", &[Dim::Fixed(2)]);
    g.output(w, "w_out", &[Dim::Fixed(2)]);
    g.output(s, "s", &[Dim::Fixed(2)]);
    g.output(s, "s_again", &[Dim::Unknown]);
    let m = decode(&Model::new(g).to_bytes().unwrap()).unwrap();
    let g = m.graph.unwrap();
    let ops: Vec<&str> = g
        .node
        .iter()
        .map(|n| n.op_type.as_deref().unwrap())
        .collect();
    assert_eq!(ops, ["Add", "Identity", "Identity", "Identity"]);
    let outs: Vec<&str> = g
        .output
        .iter()
        .map(|o| o.name.as_deref().unwrap())
        .collect();
    assert_eq!(outs, ["x_out", "w_out", "s", "s_again"]);
    assert_eq!(g.node[0].output, ["s"]);
    assert_eq!(g.node[3].input, ["s"]);
}

#[test]
fn generated_names_avoid_given_ones() {
    let mut g = GraphBuilder::new("names");
    // An input named like the name the Relu node's output would get.
    let x = g.input("Relu_0", &[Dim::Fixed(2)]);
    let r = g.relu(x);
    let e = g.exp(r);
    g.output(e, "y", &[Dim::Fixed(2)]);
    let m = decode(&Model::new(g).to_bytes().unwrap()).unwrap();
    let g = m.graph.unwrap();
    assert_eq!(g.node[0].input, ["Relu_0"]);
    assert_ne!(g.node[0].output[0], "Relu_0");
    assert_eq!(g.node[1].input, g.node[0].output);
}

fn problems(g: GraphBuilder) -> Vec<Problem> {
    match Model::new(g).to_bytes() {
        Err(Error::Invalid { problems, .. }) => problems,
        other => panic!("expected Error::Invalid, got {other:?}"),
    }
}

#[test]
fn initializer_size_mismatch_is_reported() {
    let mut g = small();
    let x = g.initializer("bad", &[2, 3], &[0.0; 5]);
    g.output(x, "bad_out", &[Dim::Fixed(2), Dim::Fixed(3)]);
    let p = problems(g);
    assert_eq!(
        p,
        [Problem::TensorSize {
            name: "bad".into(),
            dims: vec![2, 3],
            expected: 6,
            got: 5
        }]
    );
    assert!(
        p[0].to_string()
            .contains("'bad' has dims [2, 3] (6 elements) but 5 values")
    );
}

#[test]
fn non_finite_weights_are_reported() {
    let mut g = small();
    let x = g.initializer("nan", &[3], &[0.0, f32::NAN, f32::INFINITY]);
    g.output(x, "o", &[Dim::Fixed(3)]);
    assert_eq!(
        problems(g),
        [Problem::NonFinite {
            name: "nan".into(),
            count: 2,
            first: 1
        }]
    );
}

#[test]
fn duplicate_names_are_reported_once_each() {
    let mut g = small();
    g.input("z", &[Dim::Fixed(1)]);
    g.initializer("fc.w", &[1], &[0.0]);
    g.initializer("fc.w", &[1], &[0.0]);
    let x = g.input("q", &[Dim::Fixed(1)]);
    let r = g.relu(x);
    g.output(r, "y", &[Dim::Fixed(1)]);
    let p = problems(g);
    assert_eq!(
        p,
        [
            Problem::DuplicateName { name: "z".into() },
            Problem::DuplicateName {
                name: "fc.w".into()
            },
            Problem::DuplicateName { name: "y".into() },
        ]
    );
}

#[test]
fn values_of_another_graph_are_unknown() {
    let mut other = GraphBuilder::new("other");
    let foreign = other.input("f", &[Dim::Fixed(2)]);
    let mut g = GraphBuilder::new("g");
    let x = g.input("x", &[Dim::Fixed(2)]);
    let s = g.add(x, foreign);
    g.output(s, "s", &[Dim::Fixed(2)]);
    g.output(foreign, "f_out", &[Dim::Fixed(2)]);
    let p = problems(g);
    assert_eq!(
        p,
        [
            Problem::UnknownValue {
                used_by: "input 1 of Add_0".into()
            },
            Problem::UnknownValue {
                used_by: "graph output 'f_out'".into()
            },
        ]
    );
    let msg = Model::new(other).to_bytes().unwrap_err().to_string();
    assert!(msg.contains("the graph has no outputs"), "{msg}");
}

#[test]
fn errors_list_every_problem_with_the_graph_name() {
    let mut g = GraphBuilder::new("decoders");
    let x = g.input("", &[Dim::Fixed(1)]);
    let w = g.initializer("w", &[4, 3, 4], &[0.0; 48]);
    let c = g.conv(x, w, None, &ConvAttrs::square(2, 1));
    g.output(c, "y", &[]);
    let err = Model::new(g).to_bytes().unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.starts_with("ONNX graph 'decoders' is invalid:"),
        "{msg}"
    );
    assert!(msg.contains("a graph input has an empty name"), "{msg}");
    assert!(
        msg.contains("Conv_0: strides has 2 entries; 1 spatial axes need 1"),
        "{msg}"
    );
    assert!(
        msg.contains("Conv_0: pads has 4 entries; 1 spatial axes need 2"),
        "{msg}"
    );
    assert_eq!(err.problems().len(), 3);
}

#[test]
fn operator_checks() {
    let mut g = GraphBuilder::new("ops");
    let x = g.input(
        "x",
        &[Dim::sym("B"), Dim::Fixed(8), Dim::Fixed(4), Dim::Fixed(4)],
    );
    let w = g.initializer("up.w", &[8, 3, 4, 4], &[0.0; 384]);
    let b = g.initializer("up.b", &[4], &[0.0; 4]);
    let y = g.conv_transpose(x, w, Some(b), &ConvTransposeAttrs::square(2, 1));
    let t = g.transpose(y, &[0, 2, 2, 1]);
    let s = g.slice(t, &[0, 1], &[1], &[], &[0]);
    let fw = g.initializer("fc.w", &[5, 6], &[0.0; 30]);
    let fb = g.initializer("fc.b", &[6], &[0.0; 6]);
    let z = g.input("z", &[Dim::sym("B"), Dim::Fixed(6)]);
    let h = g.gemm(
        z,
        fw,
        Some(fb),
        GemmAttrs {
            trans_b: true,
            ..Default::default()
        },
    );
    let r = g.reshape(h, &[-1, -1]);
    g.output(s, "s", &[]);
    g.output(r, "r", &[]);
    let msgs: Vec<String> = problems(g).iter().map(|p| p.to_string()).collect();
    let want = [
        "ConvTranspose_0: bias dims [4] do not match the 3 output channels",
        "Transpose_1: perm [0, 2, 2, 1] is not a permutation",
        "Slice_6: starts, ends, axes, steps have 2, 1, 0, 1 entries",
        "Slice_6: a step of 0",
        "Gemm_7: C with dims [6] does not broadcast to the 5 columns of B^T [5, 6]",
        "Reshape_9: shape [-1, -1]",
    ];
    assert_eq!(msgs.len(), want.len(), "{msgs:#?}");
    for (m, w) in msgs.iter().zip(want) {
        assert!(m.starts_with(w), "{m:?} should start with {w:?}");
    }
}

#[test]
fn opset_and_metadata_are_validated() {
    let e = Model::new(small()).opset(16).to_bytes().unwrap_err();
    assert!(matches!(e, Error::UnsupportedOpset(16)));
    assert!(e.to_string().contains("opset 17 to 18"), "{e}");
    let m = decode(&Model::new(small()).opset(18).to_bytes().unwrap()).unwrap();
    assert_eq!(m.opset_import[0].version, Some(18));
    let e = Model::new(small())
        .metadata("k", "1")
        .metadata("k", "2")
        .to_bytes()
        .unwrap_err();
    assert!(matches!(e, Error::DuplicateMetadata(ref k) if k == "k"));
}

#[test]
fn rename_rules() {
    let mut g = GraphBuilder::new("rename");
    let x = g.input("x", &[Dim::Fixed(1)]);
    let r = g.relu(x);
    let r = g.set_name(r, "hidden");
    g.set_name(r, "again");
    g.set_name(x, "x2");
    g.output(r, "y", &[Dim::Fixed(1)]);
    let p = problems(g);
    assert_eq!(
        p,
        [
            Problem::Rename {
                name: "hidden".into(),
                wanted: "again".into()
            },
            Problem::Rename {
                name: "x".into(),
                wanted: "x2".into()
            },
        ]
    );
}

#[test]
fn decode_rejects_garbage() {
    let e = decode(&[0x0a, 0xff, 0xff]).unwrap_err();
    assert!(e.to_string().starts_with("not an ONNX model"), "{e}");
    // The decoder's reason is in the message and not chained again.
    assert!(e.to_string().len() > "not an ONNX model: ".len(), "{e}");
    assert!(std::error::Error::source(&e).is_none(), "{e:?}");
}

#[test]
fn int64_constants_cannot_be_outputs() {
    let mut g = GraphBuilder::new("i64");
    let c = g.constant_i64(&[1, 2]);
    g.output(c, "c", &[Dim::Fixed(2)]);
    assert_eq!(problems(g), [Problem::OutputType { name: "c".into() }]);
}

#[test]
fn generic_node_and_split_outputs() {
    use travatar_onnx::Attr;
    let mut g = GraphBuilder::new("generic");
    let x = g.input("x", &[Dim::Fixed(4), Dim::Fixed(6)]);
    let parts = g.split(x, 1, &[2, 4]);
    assert_eq!(parts.len(), 2);
    let t = g.node("Clip", &[parts[0]], 1, &[])[0];
    let e = g.node("Elu", &[parts[1]], 1, &[("alpha", Attr::Float(0.5))])[0];
    g.output(t, "a", &[Dim::Fixed(4), Dim::Fixed(2)]);
    g.output(e, "b", &[Dim::Fixed(4), Dim::Fixed(4)]);
    let m = decode(&Model::new(g).to_bytes().unwrap()).unwrap();
    let gp = m.graph.unwrap();
    let split = gp
        .node
        .iter()
        .find(|n| n.op_type.as_deref() == Some("Split"))
        .unwrap();
    assert_eq!(split.output.len(), 2);
    assert_ne!(split.output[0], split.output[1]);
    let elu = gp
        .node
        .iter()
        .find(|n| n.op_type.as_deref() == Some("Elu"))
        .unwrap();
    assert_eq!(elu.attribute[0].f, Some(0.5));
}
