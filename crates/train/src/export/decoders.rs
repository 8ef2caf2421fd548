//! `decoders.onnx`: the mesh, transform, opacity and appearance decoders of
//! an [`AvatarModel`] as one ONNX graph (the encoder is not exported: at
//! inference `z` is driven directly).
//!
//! ```text
//! inputs   z [B, z_dim]   light [B, n_lights]   view_dir [B, 3]
//!
//! mesh        Gemm-LeakyRelu-Gemm-LeakyRelu-Gemm (z), x 0.01, Reshape [B, n_mesh, 3],
//!             Add template                               -> vertices [B, n_mesh, 3]
//! transform   Gemm (z), Reshape [B, C0, 4, 4], (LeakyRelu, ConvTranspose
//!             [+ untied bias Add])* , Reshape [B, 9, k^2] -> transforms [B, 9, n_prim]
//! opacity     the same structure to the slab [B, m, km, km], Relu,
//!             slab -> voxels                             -> opacity [B, n_prim, m^3]
//! appearance  ours: F_nlin^0 = LeakyRelu(Gemm(Concat(z, view_dir)))
//!                   F_lin^0  = Gemm_nobias(light)
//!                   F_lin^{i+1} = ConvT_nobias(F_lin^i * (F_nlin^i + 1))
//!                   F_nlin^{i+1} = LeakyRelu(UpConv(F_nlin^i))
//!             nl:   the opacity structure on Concat(z, view_dir, light)
//!             both: radiance * (slab + base * MatMul(light, 1/n_lights)),
//!                   the ours slab times 0.25 first
//!             slab -> voxels                             -> rgb [B, n_prim, m^3, 3]
//! ```
//!
//! "slab -> voxels" is [`super::layers::slab_to_voxels`]: Reshape, a
//! reversing Slice (the voxel `y` axis runs up a slab tile), Transpose,
//! Reshape. Voxel `v = (z m + y) m + x` of primitive `p = row k + col`, so
//! the marcher's `[n_prim][z][y][x][rgba]` buffer is
//! `rgba[4 (p m^3 + v) + c] = rgb[p, v, c]` and `... + 3] = opacity[p, v]`.
//!
//! `vertices` is `template + dv` in normalised model units (millimetres /
//! `volradius_mm`), **before** the head pose: the caller applies
//! `v = R_head v + t_head`. `transforms` are the raw deltas (dpos, drot,
//! dscale, primitive fastest) that `travatar_core::primitives::compose_channels`
//! reads, before MVP's 0.01 factors. `rgb` is linear radiance with no
//! activation, linear in `light` for the `ours` variant.

use travatar_core::config::{AppearanceVariant, AvatarConfig};
use travatar_core::package::interface::{
    INPUT_LIGHT, INPUT_VIEW_DIR, INPUT_Z, OUTPUT_OPACITY, OUTPUT_RGB, OUTPUT_TRANSFORMS,
    OUTPUT_VERTICES, decoder_inputs, decoder_outputs,
};
use travatar_core::{Error, Result};
use travatar_onnx::{GraphBuilder, Model, Value};

use super::layers::{conv_transpose, grid_decoder, linear, lrelu, slab_to_voxels, up_conv, weight};
use super::{onnx_dims, onnx_error};
use crate::model::AvatarModel;
use crate::model::appearance::LINEAR_BRANCH_SCALE;
use crate::model::layers::LEAKY_SLOPE;
use crate::model::mesh::DV_SCALE;

/// The graph's name and the ONNX model's `travatar.graph` metadata.
pub const DECODERS_GRAPH: &str = "travatar_decoders";

/// Checks that `model` has the sizes of `config`.
pub fn check_model(model: &AvatarModel, config: &AvatarConfig) -> Result<()> {
    config.validate()?;
    let mut p = Vec::new();
    let mut eq = |what: &str, got: usize, want: usize, field: &str| {
        if got != want {
            p.push(format!(
                "the model's {what} is {got} but config.{field} = {want}"
            ));
        }
    };
    eq(
        "mesh decoder's n_mesh",
        model.mesh.n_mesh,
        config.n_mesh,
        "n_mesh",
    );
    let [tn, tc] = model.template.dims();
    eq("template vertex count", tn, config.n_mesh, "n_mesh");
    eq("template width", tc, 3, "(3)");
    eq("opacity decoder's m", model.opacity.m, config.m, "m");
    eq("appearance decoder's m", model.appearance.m, config.m, "m");
    eq(
        "appearance decoder's light count",
        model.appearance.n_lights,
        config.n_lights,
        "n_lights",
    );
    let z_in = model.mesh.fc1.weight.dims()[0];
    eq("mesh decoder's input width", z_in, config.z_dim, "z_dim");
    let z_in = model.transform.net.fc.weight.dims()[0];
    eq(
        "transform decoder's input width",
        z_in,
        config.z_dim,
        "z_dim",
    );
    let k = config.prim_grid();
    eq(
        "transform decoder's stages",
        model.transform.net.ups.len(),
        crate::model::layers::stages_to(k),
        "n_prim",
    );
    eq(
        "opacity decoder's stages",
        model.opacity.net.ups.len(),
        crate::model::layers::stages_to(k * config.m),
        "n_prim and m",
    );
    let linear_model = model.appearance.is_linear_in_light();
    let linear_config = config.appearance == AppearanceVariant::Ours;
    if linear_model != linear_config {
        p.push(format!(
            "the model's appearance decoder is {} but config.appearance = {:?}",
            if linear_model { "ours" } else { "nl" },
            config.appearance
        ));
    }
    if p.is_empty() {
        Ok(())
    } else {
        Err(Error::invalid(format!("export: {}", p.join("; "))))
    }
}

/// The decoders' ONNX model (see the module docs). Checks the model against
/// `config` first.
pub fn decoders_model(model: &AvatarModel, config: &AvatarConfig) -> Result<Model> {
    check_model(model, config)?;
    let k = config.prim_grid();
    let m = config.m;
    let slope = LEAKY_SLOPE;
    let mut g = GraphBuilder::new(DECODERS_GRAPH);
    g.doc(
        "travatar decoders: z [B, z_dim], light [B, n_lights], view_dir [B, 3] -> \
         vertices [B, n_mesh, 3] (template + dv, model units, before the head pose), \
         transforms [B, 9, n_prim] (dpos, drot, dscale), opacity [B, n_prim, m^3] and \
         rgb [B, n_prim, m^3, 3] (voxel (z m + y) m + x)",
    );
    let ins = decoder_inputs(config);
    let z = g.input(INPUT_Z, &onnx_dims(&ins[0].shape));
    let light = g.input(INPUT_LIGHT, &onnx_dims(&ins[1].shape));
    let view = g.input(INPUT_VIEW_DIR, &onnx_dims(&ins[2].shape));

    // Mesh decoder + template.
    let mesh = &model.mesh;
    let h = linear(&mut g, z, &mesh.fc1, "mesh.fc1")?;
    let h = lrelu(&mut g, h, slope);
    let h = linear(&mut g, h, &mesh.fc2, "mesh.fc2")?;
    let h = lrelu(&mut g, h, slope);
    let h = linear(&mut g, h, &mesh.fc3, "mesh.fc3")?;
    let scale = g.scalar(DV_SCALE);
    let h = g.mul(h, scale);
    let dv = g.reshape(h, &[0, config.n_mesh as i64, 3]);
    let template = weight(&mut g, "mesh.template", model.template.clone())?;
    let vertices = g.add(dv, template);

    // Transform decoder.
    let t = grid_decoder(&mut g, z, &model.transform.net, "transform")?;
    let transforms = g.reshape(t, &[0, 9, (k * k) as i64]);

    // Opacity decoder.
    let o = grid_decoder(&mut g, z, &model.opacity.net, "opacity")?;
    let o = g.relu(o);
    let opacity = slab_to_voxels(&mut g, o, 1, m, k);

    // Appearance decoder.
    let slab = appearance(&mut g, model, z, light, view)?;
    let rgb = slab_to_voxels(&mut g, slab, 3, m, k);

    let outs = decoder_outputs(config);
    for (v, name) in [
        (vertices, OUTPUT_VERTICES),
        (transforms, OUTPUT_TRANSFORMS),
        (opacity, OUTPUT_OPACITY),
        (rgb, OUTPUT_RGB),
    ] {
        let spec = outs
            .iter()
            .find(|s| s.name == name)
            .expect("the interface lists every output");
        g.output(v, name, &onnx_dims(&spec.shape));
    }
    Ok(super::model_of(g, "decoders").metadata(
        "travatar.appearance",
        match config.appearance {
            AppearanceVariant::Ours => "ours",
            AppearanceVariant::Nl => "nl",
        },
    ))
}

/// The RGB slab `[B, 3 m, k m, k m]`, as `AppearanceDecoder::forward_slab`.
fn appearance(
    g: &mut GraphBuilder,
    model: &AvatarModel,
    z: Value,
    light: Value,
    view: Value,
) -> Result<Value> {
    let a = &model.appearance;
    let slope = LEAKY_SLOPE;
    let c0 = a.c0 as i64;
    // w A * mean(l): the mean as a MatMul with a constant column (linear in
    // l), the ambient weight of the checkpoint's iteration baked into A.
    let n = a.n_lights;
    let column = g.constant(&[n, 1], &vec![1.0 / n as f32; n]);
    let mean = g.matmul(light, column);
    let mean = g.reshape(mean, &[0, 1, 1, 1]);
    let albedo = weight(g, "appearance.base", a.base.val().mul_scalar(a.ambient))?;
    let base = g.mul(albedo, mean);
    let slab = match &a.light_fc {
        Some(light_fc) => {
            let x = g.concat(&[z, view], 1);
            let h = linear(g, x, &a.fc, "appearance.fc")?;
            let h = g.reshape(h, &[0, c0, 4, 4]);
            let mut nlin = lrelu(g, h, slope);
            let l = linear(g, light, light_fc, "appearance.light_fc")?;
            let mut lin = g.reshape(l, &[0, c0, 4, 4]);
            let one = g.scalar(1.0);
            let n = a.light_ups.len();
            for (i, conv) in a.light_ups.iter().enumerate() {
                let gate = g.add(nlin, one);
                let t = g.mul(lin, gate);
                lin = conv_transpose(g, t, conv, &format!("appearance.light_ups.{i}"))?;
                if i + 1 < n {
                    let u = up_conv(g, nlin, &a.ups[i], &format!("appearance.ups.{i}"))?;
                    nlin = lrelu(g, u, slope);
                }
            }
            let k = g.scalar(LINEAR_BRANCH_SCALE);
            g.mul(lin, k)
        }
        None => {
            let x = g.concat(&[z, view, light], 1);
            let h = linear(g, x, &a.fc, "appearance.fc")?;
            let h = g.reshape(h, &[0, c0, 4, 4]);
            let mut h = lrelu(g, h, slope);
            let n = a.ups.len();
            for (i, up) in a.ups.iter().enumerate() {
                h = up_conv(g, h, up, &format!("appearance.ups.{i}"))?;
                if i + 1 < n {
                    h = lrelu(g, h, slope);
                }
            }
            h
        }
    };
    let sum = g.add(slab, base);
    let scale = g.scalar(a.radiance);
    Ok(g.mul(sum, scale))
}

/// The bytes of `decoders.onnx`.
pub fn decoders_onnx(model: &AvatarModel, config: &AvatarConfig) -> Result<Vec<u8>> {
    decoders_model(model, config)?
        .to_bytes()
        .map_err(|e| onnx_error("decoders.onnx", e))
}
