//! Template mesh: positions in millimetres, a UV chart, triangles, named
//! blendshapes (morph targets) and an optional per-vertex face weight.
//!
//! Conventions:
//! - positions are millimetres in the world frame of the data (y up);
//! - UVs follow glTF: origin at the **top-left** of the texture image, `u` to
//!   the right, `v` down, both in `[0, 1]`. Importers of OBJ-style UVs (origin
//!   bottom-left) must store `(u, 1 - v)`;
//! - triangles are counter-clockwise when seen from outside (glTF's front face);
//! - a morph target holds per-vertex position deltas in millimetres, so the
//!   shape for weights `w` is `positions + sum_i w_i * deltas_i`;
//! - the face weight is 1 on the face and 0 elsewhere (any value in `[0, 1]`
//!   is allowed); the regularisers use it as a per-vertex mask.
//!
//! The parts: [`gltf_io`] (load and save `.glb` / `.gltf`), [`face_weight`]
//! (the weight as a text file), [`sparse`] (a small CSR matrix), [`laplacian`]
//! (uniform and cotangent Laplacians), [`projection`] (the paper's blendshape
//! projection) and [`procedural`] (test meshes).

pub mod face_weight;
mod gltf_check;
pub mod gltf_io;
pub mod laplacian;
pub mod procedural;
pub mod projection;
pub mod sparse;

pub use face_weight::{load_face_weight, save_face_weight};
pub use gltf_io::{load_gltf, save_glb, save_gltf, save_mesh};
pub use laplacian::{cotangent_laplacian, uniform_laplacian};
pub use projection::BlendshapeProjector;
pub use sparse::CsrMatrix;

use crate::{Error, Result};
use glam::{Vec2, Vec3};

/// Slack allowed on the `[0, 1]` UV range (rounding of exporters).
pub const UV_TOLERANCE: f32 = 1e-5;

/// One blendshape: a name (ARKit's `jawOpen`, ...) and a position delta per
/// vertex, in millimetres.
#[derive(Clone, Debug, PartialEq)]
pub struct MorphTarget {
    /// The blendshape's name as stored in the file.
    pub name: String,
    /// Per-vertex position deltas (mm), one per vertex of the mesh.
    pub deltas: Vec<Vec3>,
}

/// A triangle mesh with a UV chart and blendshapes. See the module docs for
/// units and conventions. Build it with [`Mesh::new`] (which validates) or fill
/// the fields and call [`Mesh::validate`].
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Mesh {
    /// Vertex positions, millimetres.
    pub positions: Vec<Vec3>,
    /// One UV per vertex in `[0, 1]^2`, glTF orientation (origin top-left).
    /// Empty when the mesh has no UV chart (then it cannot carry a
    /// primitive layout and [`Mesh::validate`] refuses it).
    pub uvs: Vec<Vec2>,
    /// Triangles as vertex indices, counter-clockwise from outside.
    pub triangles: Vec<[u32; 3]>,
    /// Blendshapes, in file order.
    pub morph_targets: Vec<MorphTarget>,
    /// Optional per-vertex weight (1 = face, 0 = the rest).
    pub face_weight: Option<Vec<f32>>,
}

impl Mesh {
    /// A mesh without blendshapes or face weight, validated.
    pub fn new(positions: Vec<Vec3>, uvs: Vec<Vec2>, triangles: Vec<[u32; 3]>) -> Result<Self> {
        let mesh = Mesh {
            positions,
            uvs,
            triangles,
            morph_targets: Vec::new(),
            face_weight: None,
        };
        mesh.validate()?;
        Ok(mesh)
    }

    /// Number of vertices.
    pub fn n_vertices(&self) -> usize {
        self.positions.len()
    }

    /// Number of triangles.
    pub fn n_triangles(&self) -> usize {
        self.triangles.len()
    }

    /// Checks every invariant: finite positions, one UV per vertex inside
    /// `[0, 1]`, indices in range, morph targets and face weight of the right
    /// length and finite. The error names the field and the first bad element.
    pub fn validate(&self) -> Result<()> {
        self.check()
            .map_err(|m| Error::invalid(format!("mesh: {m}")))
    }

    /// [`Mesh::validate`] with errors tied to a file (used by the readers).
    pub(crate) fn validate_for(&self, path: &std::path::Path) -> Result<()> {
        self.check().map_err(|m| Error::format(path, m))
    }

    fn check(&self) -> std::result::Result<(), String> {
        let n = self.positions.len();
        if n == 0 {
            return Err("POSITION: the mesh has no vertices".into());
        }
        if let Some(i) = self.positions.iter().position(|p| !p.is_finite()) {
            return Err(format!(
                "POSITION: vertex {i} is not finite ({:?})",
                self.positions[i]
            ));
        }
        if self.uvs.is_empty() {
            return Err("TEXCOORD_0: the mesh has no UVs (a UV chart is required)".into());
        }
        if self.uvs.len() != n {
            return Err(format!(
                "TEXCOORD_0: {} UVs for {n} vertices",
                self.uvs.len()
            ));
        }
        check_uvs(&self.uvs)?;
        if self.triangles.is_empty() {
            return Err("indices: the mesh has no triangles".into());
        }
        for (t, tri) in self.triangles.iter().enumerate() {
            if let Some(&i) = tri.iter().find(|&&i| i as usize >= n) {
                return Err(format!(
                    "indices: triangle {t} uses vertex {i}, but there are only {n} vertices"
                ));
            }
        }
        for (k, mt) in self.morph_targets.iter().enumerate() {
            if mt.deltas.len() != n {
                return Err(format!(
                    "morph target {k} ({:?}): {} deltas for {n} vertices",
                    mt.name,
                    mt.deltas.len()
                ));
            }
            if let Some(i) = mt.deltas.iter().position(|d| !d.is_finite()) {
                return Err(format!(
                    "morph target {k} ({:?}): delta of vertex {i} is not finite",
                    mt.name
                ));
            }
        }
        if let Some(w) = &self.face_weight {
            check_face_weight(w, n)?;
        }
        Ok(())
    }

    /// Sets the face weight after checking its length and values.
    pub fn set_face_weight(&mut self, weight: Vec<f32>) -> Result<()> {
        check_face_weight(&weight, self.n_vertices())
            .map_err(|m| Error::invalid(format!("mesh: {m}")))?;
        self.face_weight = Some(weight);
        Ok(())
    }

    /// Adds a blendshape after checking its length.
    pub fn add_morph_target(&mut self, name: impl Into<String>, deltas: Vec<Vec3>) -> Result<()> {
        let name = name.into();
        if deltas.len() != self.n_vertices() {
            return Err(Error::invalid(format!(
                "mesh: morph target {name:?}: {} deltas for {} vertices",
                deltas.len(),
                self.n_vertices()
            )));
        }
        self.morph_targets.push(MorphTarget { name, deltas });
        Ok(())
    }

    /// The blendshape called `name`.
    pub fn morph_target(&self, name: &str) -> Option<&MorphTarget> {
        self.morph_targets.iter().find(|m| m.name == name)
    }

    /// The names of the blendshapes, in order.
    pub fn morph_target_names(&self) -> Vec<&str> {
        self.morph_targets.iter().map(|m| m.name.as_str()).collect()
    }

    /// Positions for blendshape weights `w` (one per morph target):
    /// `positions + sum_i w_i * deltas_i`, millimetres.
    pub fn blend(&self, weights: &[f32]) -> Result<Vec<Vec3>> {
        if weights.len() != self.morph_targets.len() {
            return Err(Error::invalid(format!(
                "mesh: {} blendshape weights for {} morph targets",
                weights.len(),
                self.morph_targets.len()
            )));
        }
        let mut out = self.positions.clone();
        for (w, mt) in weights.iter().zip(&self.morph_targets) {
            if *w != 0.0 {
                for (p, d) in out.iter_mut().zip(&mt.deltas) {
                    *p += *w * *d;
                }
            }
        }
        Ok(out)
    }
}

/// Checks that every UV is finite and inside `[0, 1]` (with [`UV_TOLERANCE`]).
pub(crate) fn check_uvs(uvs: &[Vec2]) -> std::result::Result<(), String> {
    let lo = -UV_TOLERANCE;
    let hi = 1.0 + UV_TOLERANCE;
    for (i, uv) in uvs.iter().enumerate() {
        if !uv.is_finite() || uv.x < lo || uv.x > hi || uv.y < lo || uv.y > hi {
            return Err(format!(
                "TEXCOORD_0: vertex {i} has UV ({}, {}) outside [0, 1]",
                uv.x, uv.y
            ));
        }
    }
    Ok(())
}

fn check_face_weight(w: &[f32], n: usize) -> std::result::Result<(), String> {
    if w.len() != n {
        return Err(format!(
            "_FACE_WEIGHT: {} weights for {n} vertices",
            w.len()
        ));
    }
    if let Some(i) = w.iter().position(|x| !x.is_finite()) {
        return Err(format!("_FACE_WEIGHT: weight of vertex {i} is not finite"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quad() -> Mesh {
        Mesh::new(
            vec![Vec3::ZERO, Vec3::X, Vec3::new(1.0, 1.0, 0.0), Vec3::Y],
            vec![
                Vec2::new(0.0, 1.0),
                Vec2::new(1.0, 1.0),
                Vec2::new(1.0, 0.0),
                Vec2::new(0.0, 0.0),
            ],
            vec![[0, 1, 2], [0, 2, 3]],
        )
        .unwrap()
    }

    #[test]
    fn validate_names_the_field() {
        let mut m = quad();
        m.positions[2].y = f32::NAN;
        let e = m.validate().unwrap_err().to_string();
        assert!(e.contains("POSITION") && e.contains("vertex 2"), "{e}");

        let mut m = quad();
        m.uvs[1] = Vec2::new(1.5, 0.0);
        let e = m.validate().unwrap_err().to_string();
        assert!(e.contains("TEXCOORD_0") && e.contains("vertex 1"), "{e}");

        let mut m = quad();
        m.uvs.clear();
        let e = m.validate().unwrap_err().to_string();
        assert!(e.contains("no UVs"), "{e}");

        let mut m = quad();
        m.triangles[1] = [0, 2, 7];
        let e = m.validate().unwrap_err().to_string();
        assert!(e.contains("triangle 1") && e.contains("vertex 7"), "{e}");

        let mut m = quad();
        let e = m
            .add_morph_target("jawOpen", vec![Vec3::ZERO; 3])
            .unwrap_err();
        assert!(e.to_string().contains("jawOpen"), "{e}");
        let e = m.set_face_weight(vec![1.0; 5]).unwrap_err().to_string();
        assert!(e.contains("_FACE_WEIGHT"), "{e}");
    }

    #[test]
    fn blend_adds_weighted_deltas() {
        let mut m = quad();
        m.add_morph_target("a", vec![Vec3::Z; 4]).unwrap();
        m.add_morph_target("b", vec![Vec3::X; 4]).unwrap();
        let p = m.blend(&[0.5, 2.0]).unwrap();
        assert_eq!(p[0], Vec3::new(2.0, 0.0, 0.5));
        assert!(m.blend(&[1.0]).is_err());
        assert_eq!(m.morph_target_names(), ["a", "b"]);
        assert!(m.morph_target("b").is_some());
    }
}
