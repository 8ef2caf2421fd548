//! Numerical checks: models written by the builder, run by ONNX Runtime
//! (through ort, loading the library from `ORT_DYLIB_PATH`), against the
//! naive references in `common`: agreement to 1e-5 relative (per element
//! for element-wise ops, relative to the largest reference magnitude for
//! sums of products).
//!
//! Without the library these tests print a note and pass, unless
//! `TRAVATAR_REQUIRE_ORT=1` (set by `cargo xtask test`), where they fail
//! saying what is missing.

mod common;

use common::{Case, Tensor, compare};
use ort::session::Session;
use ort::value::Tensor as OrtTensor;
use travatar_ort_testing::{runtime, session};

/// Runs `inputs` through the model, returning the named outputs.
fn run(session: &mut Session, inputs: &[(String, Tensor)], names: &[&str]) -> Vec<Tensor> {
    let feed: Vec<(String, OrtTensor<f32>)> = inputs
        .iter()
        .map(|(n, t)| {
            let shape: Vec<i64> = t.dims.iter().map(|&d| d as i64).collect();
            (
                n.clone(),
                OrtTensor::from_array((shape, t.data.clone())).expect("input tensor"),
            )
        })
        .collect();
    let feed: Vec<(
        std::borrow::Cow<'_, str>,
        ort::session::SessionInputValue<'_>,
    )> = feed
        .into_iter()
        .map(|(n, t)| (n.into(), t.into()))
        .collect();
    let outputs = session.run(feed).expect("ONNX Runtime runs the model");
    names
        .iter()
        .map(|n| {
            let a = outputs[*n]
                .try_extract_array::<f32>()
                .unwrap_or_else(|e| panic!("output {n}: {e}"));
            Tensor::new(a.shape(), a.iter().copied().collect())
        })
        .collect()
}

fn check(case: Case) {
    let Some(env) = runtime(&case.name) else {
        return;
    };
    let bytes = case.model.to_bytes().expect("the model serialises");
    let mut s = session(env, &bytes);
    let names: Vec<&str> = case.expected.iter().map(|(n, _)| n.as_str()).collect();
    let got = run(&mut s, &case.inputs, &names);
    let mut failures = vec![];
    for ((name, want), got) in case.expected.iter().zip(&got) {
        match compare(got, want, case.tol) {
            Ok(err) => eprintln!("{}: {name}: max relative error {err:.2e}", case.name),
            Err(e) => failures.push(format!("{name}: {e}")),
        }
    }
    assert!(
        failures.is_empty(),
        "{}: ONNX Runtime disagrees with the reference:\n{}",
        case.name,
        failures.join("\n")
    );
}

#[test]
fn gemm_trans_b() {
    check(common::gemm_trans_b());
}

#[test]
fn gemm_alpha_beta() {
    check(common::gemm_alpha_beta());
}

#[test]
fn matmul() {
    check(common::matmul_cases());
}

#[test]
fn leaky_relu() {
    check(common::leaky_relu_case());
}

#[test]
fn relu() {
    check(common::relu_case());
}

#[test]
fn exp() {
    check(common::exp_case());
}

#[test]
fn softplus() {
    check(common::softplus_case());
}

#[test]
fn sigmoid() {
    check(common::sigmoid_case());
}

#[test]
fn conv_transpose_k4s2p1() {
    check(common::conv_transpose_k4s2p1());
}

#[test]
fn conv_transpose_grouped_dilated() {
    check(common::conv_transpose_grouped());
}

#[test]
fn conv() {
    check(common::conv_case());
}

#[test]
fn conv_grouped_dilated() {
    check(common::conv_grouped());
}

#[test]
fn reshape_transpose() {
    check(common::reshape_transpose());
}

#[test]
fn concat() {
    check(common::concat_case());
}

#[test]
fn slice() {
    check(common::slice_case());
}

#[test]
fn split_squeeze_unsqueeze() {
    check(common::split_squeeze());
}

#[test]
fn broadcast_mul_add_sub_div() {
    check(common::broadcast_arith());
}

#[test]
fn decoder_stack_end_to_end() {
    check(common::decoder_stack());
}

/// The light branch of the stack is linear in `light` (the appearance
/// decoder's property): doubling the light doubles `rgb`; a batch of
/// different sizes runs through the symbolic batch dimension.
#[test]
fn decoder_stack_is_linear_in_light_and_batch_free() {
    let Some(env) = runtime("decoder_stack_is_linear_in_light_and_batch_free") else {
        return;
    };
    let case = common::decoder_stack();
    let mut s = session(env, &case.model.to_bytes().unwrap());
    let base = run(&mut s, &case.inputs, &["rgb"]).remove(0);
    let doubled: Vec<(String, Tensor)> = case
        .inputs
        .iter()
        .map(|(n, t)| {
            let t = if n == "light" {
                t.map(|v| 2.0 * v)
            } else {
                t.clone()
            };
            (n.clone(), t)
        })
        .collect();
    let twice = run(&mut s, &doubled, &["rgb"]).remove(0);
    compare(&twice, &base.map(|v| 2.0 * v), common::Tol::Scaled).expect("rgb(2 l) = 2 rgb(l)");
    // First item alone: same as item 0 of the batch.
    let one: Vec<(String, Tensor)> = case
        .inputs
        .iter()
        .map(|(n, t)| {
            let row = t.data.len() / t.dims[0];
            let mut dims = t.dims.clone();
            dims[0] = 1;
            (n.clone(), Tensor::new(&dims, t.data[..row].to_vec()))
        })
        .collect();
    let single = run(&mut s, &one, &["rgb"]).remove(0);
    let row = base.data.len() / base.dims[0];
    let mut dims = base.dims.clone();
    dims[0] = 1;
    compare(
        &single,
        &Tensor::new(&dims, base.data[..row].to_vec()),
        common::Tol::Scaled,
    )
    .expect("batch of one");
}

/// ONNX Runtime reads opset 18 models too.
#[test]
fn opset_18_runs() {
    let Some(env) = runtime("opset_18_runs") else {
        return;
    };
    let case = common::split_squeeze();
    let bytes = case.model.opset(18).to_bytes().unwrap();
    let mut s = session(env, &bytes);
    let got = run(&mut s, &case.inputs, &["s0", "u", "p2"]);
    for ((_, want), got) in case.expected.iter().zip(&got) {
        compare(got, want, case.tol).unwrap();
    }
}
