//! Consistency of a [`Manifest`] with itself and with its `AvatarConfig`:
//! every problem is collected and named by its field path.

use super::interface;
use super::manifest::{FORMAT_NAME, FORMAT_VERSION, LENGTH_UNIT, Manifest, OnnxFile, TensorSpec};
use std::collections::HashSet;

/// Slack on the length of a light direction.
const UNIT_TOLERANCE: f32 = 1e-3;

impl Manifest {
    /// Every problem of the manifest, each naming its field: the format and
    /// version, the config, units, light count and directions, the light
    /// scale, the ONNX files' declared tensors against the shapes the config
    /// implies, the template, the layout and the expression bank.
    pub fn problems(&self) -> Vec<String> {
        let mut p = Vec::new();
        if self.format != FORMAT_NAME {
            p.push(format!(
                "format is {:?}, expected {FORMAT_NAME:?}",
                self.format
            ));
        }
        if self.version != FORMAT_VERSION {
            p.push(version_message(self.version as u64));
        }
        if let Err(e) = self.config.validate() {
            p.push(format!("config: {e}"));
            // Shapes derived from a broken config would only add noise.
            return p;
        }
        let c = &self.config;

        if self.units.length != LENGTH_UNIT {
            p.push(format!(
                "units.length is {:?}, expected {LENGTH_UNIT:?}",
                self.units.length
            ));
        }
        if self.units.volradius_mm != c.volradius_mm {
            p.push(format!(
                "units.volradius_mm = {} but config.volradius_mm = {}",
                self.units.volradius_mm, c.volradius_mm
            ));
        }

        let l = &self.lights;
        if l.count != c.n_lights {
            p.push(format!(
                "lights.count = {} but config.n_lights = {}",
                l.count, c.n_lights
            ));
        }
        if l.directions.len() != l.count {
            p.push(format!(
                "lights.directions has {} entries but lights.count = {}",
                l.directions.len(),
                l.count
            ));
        }
        if let Some((i, d)) = l.directions.iter().enumerate().find(|(_, d)| {
            let n = glam::Vec3::from(**d).length();
            !(n.is_finite() && (n - 1.0).abs() <= UNIT_TOLERANCE)
        }) {
            p.push(format!(
                "lights.directions[{i}] = {d:?} is not a unit vector"
            ));
        }

        let s = &self.light_scale;
        for (name, v) in [
            ("mean_sum", s.mean_sum),
            ("mean_norm", s.mean_norm),
            ("max", s.max),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                p.push(format!("light_scale.{name} = {v}: must be finite and >= 0"));
            }
        }
        if let Some(g) = s.display_gain
            && !(g.is_finite() && g > 0.0)
        {
            p.push(format!(
                "light_scale.display_gain = {g}: must be finite and > 0"
            ));
        }
        if s.n_frames == 0 {
            p.push("light_scale.n_frames is 0: the statistics need at least one frame".into());
        }

        check_file_name(&mut p, "decoders.file", &self.decoders.file);
        check_onnx(
            &mut p,
            "decoders",
            &self.decoders,
            &interface::decoder_inputs(c),
            &interface::decoder_outputs(c),
            &format!(
                "z_dim {}, n_lights {}, n_mesh {}, n_prim {}, m {}",
                c.z_dim, c.n_lights, c.n_mesh, c.n_prim, c.m
            ),
        );
        if let Some(e) = &self.expression {
            check_file_name(&mut p, "expression.file", &e.onnx.file);
            if e.onnx.file == self.decoders.file {
                p.push(format!(
                    "expression.file and decoders.file are both {:?}",
                    e.onnx.file
                ));
            }
            check_unique(&mut p, "expression.blendshapes", e.blendshapes.iter());
            check_onnx(
                &mut p,
                "expression",
                &e.onnx,
                &interface::expression_inputs(e.blendshapes.len()),
                &interface::expression_outputs(c),
                &format!("{} blendshapes, z_dim {}", e.blendshapes.len(), c.z_dim),
            );
        }

        check_file_name(&mut p, "template.file", &self.template.file);
        if self.template.n_vertices != c.n_mesh {
            p.push(format!(
                "template.n_vertices = {} but config.n_mesh = {}",
                self.template.n_vertices, c.n_mesh
            ));
        }

        let lay = &self.layout;
        if lay.k() != c.prim_grid() {
            p.push(format!(
                "layout.k = {} but config.n_prim = {} needs k = {}",
                lay.k(),
                c.n_prim,
                c.prim_grid()
            ));
        }
        if lay.anchors().len() != lay.n_prim() {
            p.push(format!(
                "layout.anchors has {} entries, k = {} needs {}",
                lay.anchors().len(),
                lay.k(),
                lay.n_prim()
            ));
        }
        if lay.n_vertices() != c.n_mesh {
            p.push(format!(
                "layout.n_vertices = {} but config.n_mesh = {}",
                lay.n_vertices(),
                c.n_mesh
            ));
        }
        if let Some((i, a)) = lay
            .anchors()
            .iter()
            .enumerate()
            .find(|(_, a)| a.vertices.iter().any(|&v| v as usize >= c.n_mesh))
        {
            p.push(format!(
                "layout.anchors[{i}] uses vertices {:?}, beyond the {} of the template",
                a.vertices, c.n_mesh
            ));
        }

        check_unique(
            &mut p,
            "expression_bank names",
            self.expression_bank.iter().map(|e| &e.name),
        );
        for (i, e) in self.expression_bank.iter().enumerate() {
            if e.z.len() != c.z_dim {
                p.push(format!(
                    "expression_bank[{i}] ({:?}): z has {} values but config.z_dim = {}",
                    e.name,
                    e.z.len(),
                    c.z_dim
                ));
            } else if let Some(j) = e.z.iter().position(|v| !v.is_finite()) {
                p.push(format!(
                    "expression_bank[{i}] ({:?}): z[{j}] is not finite",
                    e.name
                ));
            }
        }
        p
    }

    /// `Ok` or every problem of [`Manifest::problems`], joined by `"; "`.
    pub fn validate(&self) -> Result<(), String> {
        let p = self.problems();
        if p.is_empty() {
            Ok(())
        } else {
            Err(p.join("; "))
        }
    }
}

pub(crate) fn version_message(version: u64) -> String {
    format!(
        "version {version} is not supported: this reader reads version {FORMAT_VERSION} \
         (re-export the avatar with a matching travatar-train, or update the reader)"
    )
}

/// A plain file name: no folders, nothing hidden behind `..`.
fn check_file_name(p: &mut Vec<String>, field: &str, name: &str) {
    if name.is_empty()
        || name.contains(['/', '\\'])
        || name == "."
        || name == ".."
        || name == super::MANIFEST_FILE
    {
        p.push(format!(
            "{field} = {name:?}: must be a plain file name other than {:?}",
            super::MANIFEST_FILE
        ));
    }
}

fn check_unique<'a>(p: &mut Vec<String>, what: &str, names: impl Iterator<Item = &'a String>) {
    let mut seen = HashSet::new();
    for n in names {
        if n.is_empty() {
            p.push(format!("{what}: an empty name"));
        } else if !seen.insert(n) {
            p.push(format!("{what}: {n:?} appears twice"));
        }
    }
}

fn check_onnx(
    p: &mut Vec<String>,
    field: &str,
    file: &OnnxFile,
    inputs: &[TensorSpec],
    outputs: &[TensorSpec],
    sizes: &str,
) {
    for (kind, got, want) in [
        ("inputs", &file.inputs, inputs),
        ("outputs", &file.outputs, outputs),
    ] {
        if got.len() != want.len() {
            p.push(format!(
                "{field}.{kind} lists {} tensors ({}), expected {} ({})",
                got.len(),
                list(got),
                want.len(),
                list(want)
            ));
            continue;
        }
        for (i, (g, w)) in got.iter().zip(want).enumerate() {
            if g.name != w.name {
                p.push(format!(
                    "{field}.{kind}[{i}] is named {:?}, expected {:?}",
                    g.name, w.name
                ));
            } else if g.shape != w.shape {
                p.push(format!(
                    "{field}.{kind}[{i}] `{}` has shape {}, but the config ({sizes}) needs {}",
                    g.name,
                    g.shape_string(),
                    w.shape_string()
                ));
            }
        }
    }
}

fn list(t: &[TensorSpec]) -> String {
    t.iter()
        .map(|t| format!("{} {}", t.name, t.shape_string()))
        .collect::<Vec<_>>()
        .join(", ")
}
