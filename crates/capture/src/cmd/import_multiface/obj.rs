//! A Wavefront OBJ reader for Multiface's tracked meshes: `v`, `vt` and `f`
//! lines (other lines are ignored), into a [`Mesh`] with one UV per vertex.
//!
//! OBJ gives each face corner its own texture coordinate; glTF (and
//! [`Mesh`]) need one per vertex, so a vertex used with several UVs (a UV
//! seam) is split into one vertex per distinct `(v, vt)` pair. UVs are
//! flipped to glTF's orientation, `(u, 1 - v)`. Polygons are triangulated
//! as fans. Indices may be negative (relative to the end, as OBJ allows).

use anyhow::{Context, bail};
use glam::{Vec2, Vec3};
use std::collections::HashMap;
use std::path::Path;
use travatar_core::mesh::Mesh;

/// An OBJ file as a [`Mesh`] (see the module docs), with the number of
/// vertices the file had before seams were split.
pub fn read_obj(path: &Path) -> anyhow::Result<(Mesh, usize)> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}", path.display()))?;
    let mut v: Vec<Vec3> = Vec::new();
    let mut vt: Vec<Vec2> = Vec::new();
    let mut corners: HashMap<(usize, usize), u32> = HashMap::new();
    let mut positions = Vec::new();
    let mut uvs = Vec::new();
    let mut triangles = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let at = i + 1;
        let mut words = line.split_whitespace();
        let fail = |m: String| anyhow::anyhow!("{}: line {at}: {m}", path.display());
        let nums = |words: std::str::SplitWhitespace<'_>, n: usize| -> anyhow::Result<Vec<f32>> {
            let vals: Vec<f32> = words
                .take(n)
                .map(|w| w.parse::<f32>().ok().filter(|x| x.is_finite()))
                .collect::<Option<_>>()
                .ok_or_else(|| fail(format!("expected {n} finite numbers: {line:?}")))?;
            if vals.len() < n {
                return Err(fail(format!("expected {n} numbers: {line:?}")));
            }
            Ok(vals)
        };
        match words.next() {
            Some("v") => {
                let p = nums(words, 3)?;
                v.push(Vec3::new(p[0], p[1], p[2]));
            }
            Some("vt") => {
                let t = nums(words, 2)?;
                vt.push(Vec2::new(t[0], 1.0 - t[1]));
            }
            Some("f") => {
                let mut face = Vec::new();
                for w in words {
                    let mut parts = w.split('/');
                    let resolve =
                        |s: Option<&str>, len: usize, what: &str| -> anyhow::Result<usize> {
                            let s = s.filter(|s| !s.is_empty()).ok_or_else(|| {
                                fail(format!(
                                    "face corner {w:?} has no {what} index (the template needs UVs)"
                                ))
                            })?;
                            let k: i64 = s.parse().map_err(|_| fail(format!("bad index {s:?}")))?;
                            let idx = if k > 0 { k - 1 } else { len as i64 + k };
                            if k == 0 || idx < 0 || idx as usize >= len {
                                return Err(fail(format!(
                                    "{what} index {k} is out of range (1..={len})"
                                )));
                            }
                            Ok(idx as usize)
                        };
                    let vi = resolve(parts.next(), v.len(), "vertex")?;
                    let ti = resolve(parts.next(), vt.len(), "texture")?;
                    let next = positions.len() as u32;
                    let id = *corners.entry((vi, ti)).or_insert_with(|| {
                        positions.push(v[vi]);
                        uvs.push(vt[ti]);
                        next
                    });
                    face.push(id);
                }
                if face.len() < 3 {
                    bail!(
                        "{}: line {at}: a face needs 3 corners: {line:?}",
                        path.display()
                    );
                }
                for k in 1..face.len() - 1 {
                    triangles.push([face[0], face[k], face[k + 1]]);
                }
            }
            _ => {}
        }
    }
    let mesh = Mesh::new(positions, uvs, triangles)
        .with_context(|| format!("{}: not a usable template mesh", path.display()))?;
    Ok((mesh, v.len()))
}
