//! A multilayer perceptron of burn `Linear` layers with LeakyReLU between
//! them (none after the last) as ONNX: `expression.onnx` (blendshape
//! weights -> `z`), and any other small MLP a later part needs.

use burn::nn::Linear;
use travatar_core::config::AvatarConfig;
use travatar_core::package::interface::{
    INPUT_BLENDSHAPES, OUTPUT_Z, expression_inputs, expression_outputs,
};
use travatar_core::{Error, Result};
use travatar_onnx::{Dim, GraphBuilder, Model, Value};

use super::layers::{linear, lrelu};
use super::{onnx_dims, onnx_error};

/// An MLP to export: `layers[0] -> LeakyReLU(slope) -> layers[1] -> ... ->
/// layers[n-1]` (no activation after the last layer).
#[derive(Clone, Copy, Debug)]
pub struct Mlp<'a> {
    /// The layers, input first.
    pub layers: &'a [Linear],
    /// Negative slope of the LeakyReLU between layers (0 is a ReLU).
    pub leaky_slope: f64,
}

impl Mlp<'_> {
    /// `(d_in, d_out)`, checking that consecutive layers chain.
    pub fn dims(&self) -> Result<(usize, usize)> {
        let first = self
            .layers
            .first()
            .ok_or_else(|| Error::invalid("MLP export: no layers"))?;
        let mut width = first.weight.dims()[0];
        let d_in = width;
        for (i, l) in self.layers.iter().enumerate() {
            let [i_dim, o_dim] = l.weight.dims();
            if i_dim != width {
                return Err(Error::invalid(format!(
                    "MLP export: layer {i} takes {i_dim} inputs but the previous layer gives {width}"
                )));
            }
            width = o_dim;
        }
        if !self.leaky_slope.is_finite() {
            return Err(Error::invalid(format!(
                "MLP export: LeakyReLU slope {} is not finite",
                self.leaky_slope
            )));
        }
        Ok((d_in, width))
    }

    /// Adds the MLP to `g` on `x [B, d_in]`, initializers named
    /// `<prefix>.<i>.weight` / `.bias`; returns `[B, d_out]`.
    pub fn add_to(&self, g: &mut GraphBuilder, x: Value, prefix: &str) -> Result<Value> {
        self.dims()?;
        let n = self.layers.len();
        let mut h = x;
        for (i, l) in self.layers.iter().enumerate() {
            h = linear(g, h, l, &format!("{prefix}.{i}"))?;
            if i + 1 < n {
                h = lrelu(g, h, self.leaky_slope);
            }
        }
        Ok(h)
    }

    /// A model of the MLP alone: input `input [B, d_in]`, output
    /// `output [B, d_out]`.
    pub fn model(&self, graph: &str, input: &str, output: &str) -> Result<Model> {
        let (d_in, d_out) = self.dims()?;
        let mut g = GraphBuilder::new(graph);
        let x = g.input(input, &[Dim::sym("B"), Dim::Fixed(d_in)]);
        let y = self.add_to(&mut g, x, graph)?;
        g.output(y, output, &[Dim::sym("B"), Dim::Fixed(d_out)]);
        Ok(super::model_of(g, graph))
    }
}

/// The graph name of `expression.onnx`.
pub const EXPRESSION_GRAPH: &str = "expression";

/// The bytes of `expression.onnx`: `blendshapes [B, n_blendshapes] -> z
/// [B, z_dim]`. The MLP's input width must be `n_blendshapes` and its
/// output width `config.z_dim`.
pub fn expression_onnx(
    mlp: &Mlp<'_>,
    n_blendshapes: usize,
    config: &AvatarConfig,
) -> Result<Vec<u8>> {
    let (d_in, d_out) = mlp.dims()?;
    if d_in != n_blendshapes || d_out != config.z_dim {
        return Err(Error::invalid(format!(
            "expression model: maps {d_in} -> {d_out}, but there are {n_blendshapes} \
             blendshapes and config.z_dim = {}",
            config.z_dim
        )));
    }
    let ins = expression_inputs(n_blendshapes);
    let outs = expression_outputs(config);
    let mut g = GraphBuilder::new(EXPRESSION_GRAPH);
    g.doc("travatar expression model: blendshape weights [B, n] -> expression code z [B, z_dim]");
    let x = g.input(INPUT_BLENDSHAPES, &onnx_dims(&ins[0].shape));
    let y = mlp.add_to(&mut g, x, EXPRESSION_GRAPH)?;
    g.output(y, OUTPUT_Z, &onnx_dims(&outs[0].shape));
    super::model_of(g, EXPRESSION_GRAPH)
        .to_bytes()
        .map_err(|e| onnx_error("expression.onnx", e))
}
