//! burn layers written as ONNX nodes, weights as initializers taken from
//! the burn tensors (`into_data()`): `Linear` as `Gemm` (burn's weight is
//! `[d_in, d_out]`, so no transpose), `ConvTranspose2d` as `ConvTranspose`
//! (same weight layout `[C_in, C_out / groups, kh, kw]` as ONNX), the
//! decoders' [`UpConv`] with its tied or untied bias, [`GridDecoder`], and
//! MVP's slab to the voxel-major layout the plugin reads.

use burn::nn::Linear;
use burn::nn::conv::ConvTranspose2d;
use burn::prelude::*;
use travatar_core::{Error, Result};
use travatar_onnx::{ConvTransposeAttrs, GemmAttrs, GraphBuilder, Value};

use crate::model::layers::{GridDecoder, UpConv};

/// The values of a burn tensor as f32, with its dims.
pub fn tensor_values<const D: usize>(t: Tensor<D>) -> Result<(Vec<usize>, Vec<f32>)> {
    let dims = t.dims().to_vec();
    let v = t
        .into_data()
        .try_into_vec_as::<f32>()
        .map_err(|e| Error::invalid(format!("reading a weight tensor {dims:?}: {e:?}")))?;
    Ok((dims, v))
}

/// An initializer named `name` holding `t`. Non-finite weights are
/// refused (by the builder, reported at serialisation).
pub fn weight<const D: usize>(g: &mut GraphBuilder, name: &str, t: Tensor<D>) -> Result<Value> {
    let (dims, v) = tensor_values(t)?;
    Ok(g.initializer(name, &dims, &v))
}

/// `Linear`: `x [B, d_in] -> x W + b`, as one `Gemm`.
pub fn linear(g: &mut GraphBuilder, x: Value, lin: &Linear, name: &str) -> Result<Value> {
    let w = weight(g, &format!("{name}.weight"), lin.weight.val())?;
    let b = match &lin.bias {
        Some(b) => Some(weight(g, &format!("{name}.bias"), b.val())?),
        None => None,
    };
    Ok(g.gemm(x, w, b, GemmAttrs::default()))
}

/// `ConvTranspose2d` with its own stride, padding (symmetric), output
/// padding, dilation, groups and optional bias.
pub fn conv_transpose(
    g: &mut GraphBuilder,
    x: Value,
    conv: &ConvTranspose2d,
    name: &str,
) -> Result<Value> {
    let w = weight(g, &format!("{name}.weight"), conv.weight.val())?;
    let b = match &conv.bias {
        Some(b) => Some(weight(g, &format!("{name}.bias"), b.val())?),
        None => None,
    };
    let i = |a: [usize; 2]| a.iter().map(|&v| v as i64).collect::<Vec<_>>();
    let [ph, pw] = conv.padding.map(|p| p as i64);
    let attrs = ConvTransposeAttrs {
        strides: i(conv.stride),
        pads: vec![ph, pw, ph, pw],
        dilations: i(conv.dilation),
        output_padding: if conv.padding_out == [0, 0] {
            vec![]
        } else {
            i(conv.padding_out)
        },
        group: conv.groups as i64,
    };
    Ok(g.conv_transpose(x, w, b, &attrs))
}

/// [`UpConv`]: the transposed convolution, then the untied bias
/// `[C, s, s]` (broadcast over the batch) where it has one.
pub fn up_conv(g: &mut GraphBuilder, x: Value, up: &UpConv, name: &str) -> Result<Value> {
    let y = conv_transpose(g, x, &up.conv, name)?;
    match &up.untied_bias {
        Some(b) => {
            let b = weight(g, &format!("{name}.untied_bias"), b.val())?;
            Ok(g.add(y, b))
        }
        None => Ok(y),
    }
}

/// LeakyReLU with the slope of the burn model.
pub fn lrelu(g: &mut GraphBuilder, x: Value, slope: f64) -> Value {
    g.leaky_relu(x, slope as f32)
}

/// [`GridDecoder`]: `[B, d_in] -> [B, C, S, S]`, as its `forward`.
pub fn grid_decoder(
    g: &mut GraphBuilder,
    x: Value,
    net: &GridDecoder,
    name: &str,
) -> Result<Value> {
    let slope = crate::model::layers::LEAKY_SLOPE;
    let h = linear(g, x, &net.fc, &format!("{name}.fc"))?;
    let h = g.reshape(h, &[0, net.c0 as i64, 4, 4]);
    let n = net.ups.len();
    if n == 0 {
        return Ok(h);
    }
    let mut h = lrelu(g, h, slope);
    for (i, up) in net.ups.iter().enumerate() {
        h = up_conv(g, h, up, &format!("{name}.ups.{i}"))?;
        if i + 1 < n {
            h = lrelu(g, h, slope);
        }
    }
    Ok(h)
}

/// MVP's slab `[B, c m, k m, k m]` (see [`crate::model::layers`]) to the
/// voxel-major layout: `[B, k^2, m^3]` for `c = 1`, `[B, k^2, m^3, c]`
/// otherwise, voxel `(z m + y) m + x` of primitive `row k + col`.
///
/// `Reshape [B, c, z, row, m-1-y, col, x]`, a reversing `Slice` of the
/// `m-1-y` axis, `Transpose` to `[B, row, col, z, y, x, c]`, `Reshape`.
pub fn slab_to_voxels(g: &mut GraphBuilder, slab: Value, c: usize, m: usize, k: usize) -> Value {
    let (c, m, k) = (c as i64, m as i64, k as i64);
    let t = g.reshape(slab, &[0, c, m, k, m, k, m]);
    let t = g.slice(t, &[-1], &[i64::MIN], &[4], &[-1]);
    let t = g.transpose(t, &[0, 3, 5, 2, 4, 6, 1]);
    if c == 1 {
        g.reshape(t, &[0, k * k, m * m * m])
    } else {
        g.reshape(t, &[0, k * k, m * m * m, c])
    }
}
