//! glTF 2.0 reading and writing of the template [`Mesh`].
//!
//! Read: `.glb` or `.gltf` (buffers in the GLB's BIN chunk, in `data:` URIs
//! or in files next to the `.gltf`). The **first mesh** of the file is the
//! template; all of its triangle primitives are merged (vertex indices offset)
//! and node transforms are ignored: the vertices are taken as they are stored,
//! in millimetres. Per primitive:
//! - `POSITION` (float VEC3), `TEXCOORD_0` (float or normalised integer VEC2,
//!   required), `indices` (optional: unindexed triangles are allowed);
//! - morph targets' `POSITION` deltas (a target without one is all zeros), named
//!   by `mesh.extras.targetNames` (the convention of Blender and three.js),
//!   else by the first primitive's `extras.targetNames`, else `target_<i>`;
//! - the face weight as the custom attribute `_FACE_WEIGHT` (float SCALAR;
//!   present on all primitives or none).
//!
//! Write: [`save_glb`] (binary, one file) or [`save_gltf`] (JSON with the
//! buffer embedded as a base64 `data:` URI), both atomically; [`save_mesh`]
//! picks by extension.

use super::{Mesh, MorphTarget};
use crate::{Error, Result, io};
use glam::{Vec2, Vec3};
use gltf::mesh::Mode;
use gltf::{Semantic, accessor::DataType, accessor::Dimensions};
use serde_json::{Value, json};
use std::path::Path;

/// Name of the custom vertex attribute holding the face weight (glTF keeps
/// application attributes behind a leading underscore).
pub const FACE_WEIGHT_ATTRIBUTE: &str = "_FACE_WEIGHT";

/// Loads the template mesh from a `.glb` or `.gltf` file (see the module docs
/// for what is read). Every error names the file and the field.
pub fn load_gltf(path: &Path) -> Result<Mesh> {
    let bytes = io::read(path)?;
    super::gltf_check::check(path, &bytes)?;
    let gltf = gltf::Gltf::from_slice(&bytes)
        .map_err(|e| Error::format(path, format!("not a valid glTF file: {e}")))?;
    let buffers = load_buffers(path, &gltf)?;
    let get = |b: gltf::Buffer<'_>| buffers.get(b.index()).map(|v| v.as_slice());

    let gmesh = gltf
        .document
        .meshes()
        .next()
        .ok_or_else(|| Error::format(path, "the file has no mesh"))?;
    let mesh_name = gmesh.name().unwrap_or("0").to_string();
    let fmt = |m: String| Error::format(path, format!("mesh {mesh_name:?}: {m}"));

    let mut mesh = Mesh::default();
    let mut n_targets: Option<usize> = None;
    let mut has_weight: Option<bool> = None;
    let mut weight = Vec::new();
    for prim in gmesh.primitives() {
        let pi = prim.index();
        let at = |field: &str| format!("primitive {pi}: {field}");
        if prim.mode() != Mode::Triangles {
            return Err(fmt(format!(
                "primitive {pi}: mode {:?} (only triangles are supported)",
                prim.mode()
            )));
        }
        let reader = prim.reader(get);
        let base = mesh.positions.len();

        let pos_acc = prim
            .get(&Semantic::Positions)
            .ok_or_else(|| fmt(at("POSITION is missing")))?;
        expect_type(&pos_acc, DataType::F32, Dimensions::Vec3)
            .map_err(|m| fmt(at(&format!("POSITION {m}"))))?;
        let positions: Vec<Vec3> = reader
            .read_positions()
            .ok_or_else(|| fmt(at("POSITION data lies outside its buffer")))?
            .map(Vec3::from)
            .collect();
        let n = positions.len();

        if prim.get(&Semantic::TexCoords(0)).is_none() {
            return Err(fmt(at(
                "TEXCOORD_0 is missing (the template needs a UV chart)",
            )));
        }
        let uvs: Vec<Vec2> = reader
            .read_tex_coords(0)
            .ok_or_else(|| fmt(at("TEXCOORD_0 data lies outside its buffer")))?
            .into_f32()
            .map(Vec2::from)
            .collect();
        if uvs.len() != n {
            return Err(fmt(at(&format!(
                "TEXCOORD_0 has {} UVs for {n} vertices",
                uvs.len()
            ))));
        }

        let local: Vec<u32> = match prim.indices() {
            Some(_) => reader
                .read_indices()
                .ok_or_else(|| fmt(at("indices data lies outside its buffer")))?
                .into_u32()
                .collect(),
            None => (0..n as u32).collect(),
        };
        if !local.len().is_multiple_of(3) {
            return Err(fmt(at(&format!(
                "indices: {} indices is not a multiple of 3",
                local.len()
            ))));
        }
        if let Some(&i) = local.iter().find(|&&i| i as usize >= n) {
            return Err(fmt(at(&format!(
                "indices: index {i} out of range ({n} vertices)"
            ))));
        }
        mesh.triangles.extend(
            local
                .chunks_exact(3)
                .map(|c| [c[0] + base as u32, c[1] + base as u32, c[2] + base as u32]),
        );

        // Morph targets.
        let targets: Vec<gltf::mesh::MorphTarget<'_>> = prim.morph_targets().collect();
        match n_targets {
            None => {
                n_targets = Some(targets.len());
                mesh.morph_targets = (0..targets.len())
                    .map(|_| MorphTarget {
                        name: String::new(),
                        deltas: Vec::new(),
                    })
                    .collect();
            }
            Some(k) if k != targets.len() => {
                return Err(fmt(format!(
                    "primitive {pi} has {} morph targets, primitive 0 has {k}",
                    targets.len()
                )));
            }
            _ => {}
        }
        for (ti, (target, (read_pos, _, _))) in
            targets.iter().zip(reader.read_morph_targets()).enumerate()
        {
            let deltas: Vec<Vec3> = match (target.positions(), read_pos) {
                (None, _) => vec![Vec3::ZERO; n],
                (Some(acc), Some(r)) => {
                    expect_type(&acc, DataType::F32, Dimensions::Vec3)
                        .map_err(|m| fmt(at(&format!("morph target {ti} POSITION {m}"))))?;
                    r.map(Vec3::from).collect()
                }
                (Some(_), None) => {
                    return Err(fmt(at(&format!(
                        "morph target {ti} POSITION data lies outside its buffer"
                    ))));
                }
            };
            if deltas.len() != n {
                return Err(fmt(at(&format!(
                    "morph target {ti} has {} deltas for {n} vertices",
                    deltas.len()
                ))));
            }
            mesh.morph_targets[ti].deltas.extend(deltas);
        }

        // Face weight.
        let w_acc = prim.attributes().find_map(|(s, a)| match s {
            Semantic::Extras(name) if format!("_{name}") == FACE_WEIGHT_ATTRIBUTE => Some(a),
            _ => None,
        });
        if *has_weight.get_or_insert(w_acc.is_some()) != w_acc.is_some() {
            return Err(fmt(format!(
                "{FACE_WEIGHT_ATTRIBUTE} is on some primitives but not on primitive {pi}"
            )));
        }
        if let Some(acc) = w_acc {
            expect_type(&acc, DataType::F32, Dimensions::Scalar)
                .map_err(|m| fmt(at(&format!("{FACE_WEIGHT_ATTRIBUTE} {m}"))))?;
            let w: Vec<f32> = gltf::accessor::Iter::<f32>::new(acc, get)
                .ok_or_else(|| {
                    fmt(at(&format!(
                        "{FACE_WEIGHT_ATTRIBUTE} data lies outside its buffer"
                    )))
                })?
                .collect();
            if w.len() != n {
                return Err(fmt(at(&format!(
                    "{FACE_WEIGHT_ATTRIBUTE} has {} values for {n} vertices",
                    w.len()
                ))));
            }
            weight.extend(w);
        }

        mesh.positions.extend(positions);
        mesh.uvs.extend(uvs);
    }
    if has_weight == Some(true) {
        mesh.face_weight = Some(weight);
    }

    // Target names.
    let k = mesh.morph_targets.len();
    let names = target_names(gmesh.extras())
        .map(|n| (n, "mesh.extras.targetNames"))
        .or_else(|| {
            gmesh
                .primitives()
                .next()
                .and_then(|p| target_names(p.extras()))
                .map(|n| (n, "primitive 0 extras.targetNames"))
        });
    match names {
        Some((names, field)) => {
            let names = names.map_err(|m| fmt(format!("{field}: {m}")))?;
            if names.len() != k {
                return Err(fmt(format!(
                    "{field} has {} names but the mesh has {k} morph targets",
                    names.len()
                )));
            }
            for (mt, name) in mesh.morph_targets.iter_mut().zip(names) {
                mt.name = name;
            }
        }
        None => {
            for (i, mt) in mesh.morph_targets.iter_mut().enumerate() {
                mt.name = format!("target_{i}");
            }
        }
    }

    mesh.validate_for(path).map_err(|e| match e {
        Error::Format { path, message } => Error::Format {
            path,
            message: format!("mesh {mesh_name:?}: {message}"),
        },
        e => e,
    })?;
    Ok(mesh)
}

fn expect_type(
    acc: &gltf::Accessor<'_>,
    dt: DataType,
    dim: Dimensions,
) -> std::result::Result<(), String> {
    if acc.data_type() != dt || acc.dimensions() != dim || acc.normalized() {
        return Err(format!(
            "(accessor {}) is {:?} {:?}{}, expected {dt:?} {dim:?}",
            acc.index(),
            acc.data_type(),
            acc.dimensions(),
            if acc.normalized() { " normalized" } else { "" }
        ));
    }
    Ok(())
}

fn target_names(extras: &gltf::json::Extras) -> Option<std::result::Result<Vec<String>, String>> {
    let raw = extras.as_ref()?;
    let v: Value = serde_json::from_str(raw.get()).ok()?;
    let names = v.get("targetNames")?;
    Some(
        serde_json::from_value::<Vec<String>>(names.clone())
            .map_err(|_| "expected an array of strings".to_string()),
    )
}

fn load_buffers(path: &Path, gltf: &gltf::Gltf) -> Result<Vec<Vec<u8>>> {
    let mut out = Vec::new();
    for buffer in gltf.document.buffers() {
        let bi = buffer.index();
        let data = match buffer.source() {
            gltf::buffer::Source::Bin => gltf.blob.clone().ok_or_else(|| {
                Error::format(
                    path,
                    format!("buffer {bi}: refers to a missing GLB BIN chunk"),
                )
            })?,
            gltf::buffer::Source::Uri(uri) if uri.starts_with("data:") => {
                let (_, payload) = uri.split_once(";base64,").ok_or_else(|| {
                    Error::format(path, format!("buffer {bi}: data URI is not base64"))
                })?;
                base64_decode(payload).ok_or_else(|| {
                    Error::format(path, format!("buffer {bi}: bad base64 in data URI"))
                })?
            }
            gltf::buffer::Source::Uri(uri) => {
                let file = path.parent().unwrap_or(Path::new(".")).join(uri);
                io::read(&file)?
            }
        };
        if data.len() < buffer.length() {
            return Err(Error::format(
                path,
                format!(
                    "buffer {bi}: {} bytes, but the file declares {}",
                    data.len(),
                    buffer.length()
                ),
            ));
        }
        out.push(data);
    }
    Ok(out)
}

/// Saves `mesh` as `.glb` or `.gltf` depending on the extension of `path`.
pub fn save_mesh(mesh: &Mesh, path: &Path) -> Result<()> {
    match path.extension().and_then(|e| e.to_str()) {
        Some(e) if e.eq_ignore_ascii_case("glb") => save_glb(mesh, path),
        Some(e) if e.eq_ignore_ascii_case("gltf") => save_gltf(mesh, path),
        _ => Err(Error::invalid(format!(
            "{}: expected a .glb or .gltf file name",
            path.display()
        ))),
    }
}

/// Writes `mesh` as a binary glTF (`.glb`), atomically.
pub fn save_glb(mesh: &Mesh, path: &Path) -> Result<()> {
    mesh.validate()?;
    let (doc, bin) = build_document(mesh, None);
    let mut json = serde_json::to_vec(&doc).expect("glTF JSON serialises");
    while !json.len().is_multiple_of(4) {
        json.push(b' ');
    }
    let mut bin = bin;
    while !bin.len().is_multiple_of(4) {
        bin.push(0);
    }
    let total = 12 + 8 + json.len() + 8 + bin.len();
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(json.len() as u32).to_le_bytes());
    out.extend_from_slice(&0x4E4F_534Au32.to_le_bytes()); // "JSON"
    out.extend_from_slice(&json);
    out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    out.extend_from_slice(&0x004E_4942u32.to_le_bytes()); // "BIN\0"
    out.extend_from_slice(&bin);
    io::write_atomic(path, &out)
}

/// Writes `mesh` as a JSON glTF (`.gltf`) with its buffer embedded as a
/// base64 data URI (one self-contained file), atomically.
pub fn save_gltf(mesh: &Mesh, path: &Path) -> Result<()> {
    mesh.validate()?;
    let (_, bin) = build_document(mesh, None);
    let uri = format!(
        "data:application/octet-stream;base64,{}",
        base64_encode(&bin)
    );
    let (doc, _) = build_document(mesh, Some(uri));
    let json = serde_json::to_vec_pretty(&doc).expect("glTF JSON serialises");
    io::write_atomic(path, &json)
}

/// The glTF JSON and its single binary buffer. `uri` is the buffer's URI
/// (`None`: the GLB BIN chunk).
fn build_document(mesh: &Mesh, uri: Option<String>) -> (Value, Vec<u8>) {
    const ARRAY_BUFFER: u32 = 34962;
    const ELEMENT_ARRAY_BUFFER: u32 = 34963;
    const FLOAT: u32 = 5126;
    const UNSIGNED_INT: u32 = 5125;

    let mut bin: Vec<u8> = Vec::new();
    let mut views: Vec<Value> = Vec::new();
    let mut accessors: Vec<Value> = Vec::new();
    let n = mesh.n_vertices();

    let mut push = |bytes: &[u8],
                    target: u32,
                    ctype: u32,
                    count: usize,
                    kind: &str,
                    minmax: Option<(Vec3, Vec3)>|
     -> usize {
        while !bin.len().is_multiple_of(4) {
            bin.push(0);
        }
        let view = views.len();
        views.push(json!({
            "buffer": 0, "byteOffset": bin.len(), "byteLength": bytes.len(), "target": target
        }));
        bin.extend_from_slice(bytes);
        let mut acc = json!({
            "bufferView": view, "componentType": ctype, "count": count, "type": kind
        });
        if let Some((lo, hi)) = minmax {
            acc["min"] = json!([lo.x, lo.y, lo.z]);
            acc["max"] = json!([hi.x, hi.y, hi.z]);
        }
        accessors.push(acc);
        accessors.len() - 1
    };
    let f32_bytes =
        |v: &mut dyn Iterator<Item = f32>| -> Vec<u8> { v.flat_map(|x| x.to_le_bytes()).collect() };
    let bounds = |v: &[Vec3]| {
        v.iter().fold(
            (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
            |(lo, hi), p| (lo.min(*p), hi.max(*p)),
        )
    };

    let pos = push(
        &f32_bytes(&mut mesh.positions.iter().flat_map(|p| p.to_array())),
        ARRAY_BUFFER,
        FLOAT,
        n,
        "VEC3",
        Some(bounds(&mesh.positions)),
    );
    let uv = push(
        &f32_bytes(&mut mesh.uvs.iter().flat_map(|p| p.to_array())),
        ARRAY_BUFFER,
        FLOAT,
        n,
        "VEC2",
        None,
    );
    let idx_bytes: Vec<u8> = mesh
        .triangles
        .iter()
        .flatten()
        .flat_map(|i| i.to_le_bytes())
        .collect();
    let idx = push(
        &idx_bytes,
        ELEMENT_ARRAY_BUFFER,
        UNSIGNED_INT,
        mesh.triangles.len() * 3,
        "SCALAR",
        None,
    );
    let mut attributes = json!({ "POSITION": pos, "TEXCOORD_0": uv });
    if let Some(w) = &mesh.face_weight {
        let a = push(
            &f32_bytes(&mut w.iter().copied()),
            ARRAY_BUFFER,
            FLOAT,
            n,
            "SCALAR",
            None,
        );
        attributes[FACE_WEIGHT_ATTRIBUTE] = json!(a);
    }
    let targets: Vec<Value> = mesh
        .morph_targets
        .iter()
        .map(|mt| {
            let a = push(
                &f32_bytes(&mut mt.deltas.iter().flat_map(|p| p.to_array())),
                ARRAY_BUFFER,
                FLOAT,
                n,
                "VEC3",
                Some(bounds(&mt.deltas)),
            );
            json!({ "POSITION": a })
        })
        .collect();

    let mut primitive = json!({ "attributes": attributes, "indices": idx, "mode": 4 });
    let mut gmesh = json!({ "name": "template", "primitives": [] });
    if !targets.is_empty() {
        primitive["targets"] = Value::Array(targets);
        gmesh["weights"] = json!(vec![0.0f32; mesh.morph_targets.len()]);
        gmesh["extras"] = json!({ "targetNames": mesh.morph_target_names() });
    }
    gmesh["primitives"] = json!([primitive]);

    let mut buffer = json!({ "byteLength": bin.len() });
    if let Some(uri) = uri {
        buffer["uri"] = json!(uri);
    }
    let doc = json!({
        "asset": { "version": "2.0", "generator": "travatar-core" },
        "scene": 0,
        "scenes": [ { "nodes": [0] } ],
        "nodes": [ { "mesh": 0, "name": "template" } ],
        "meshes": [ gmesh ],
        "accessors": accessors,
        "bufferViews": views,
        "buffers": [ buffer ],
        "extras": { "units": "mm", "uvOrigin": "top-left" }
    });
    (doc, bin)
}

const B64: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";

fn base64_encode(data: &[u8]) -> String {
    let mut s = String::with_capacity(data.len().div_ceil(3) * 4);
    for c in data.chunks(3) {
        let b = [c[0], *c.get(1).unwrap_or(&0), *c.get(2).unwrap_or(&0)];
        let v = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for k in 0..4 {
            if k <= c.len() {
                s.push(B64[((v >> (18 - 6 * k)) & 63) as usize] as char);
            } else {
                s.push('=');
            }
        }
    }
    s
}

fn base64_decode(s: &str) -> Option<Vec<u8>> {
    let mut out = Vec::with_capacity(s.len() / 4 * 3);
    let (mut acc, mut bits) = (0u32, 0u32);
    for &ch in s.as_bytes() {
        let v = match ch {
            b'A'..=b'Z' => ch - b'A',
            b'a'..=b'z' => ch - b'a' + 26,
            b'0'..=b'9' => ch - b'0' + 52,
            b'+' | b'-' => 62,
            b'/' | b'_' => 63,
            b'=' => break,
            b'\n' | b'\r' | b' ' => continue,
            _ => return None,
        };
        acc = (acc << 6) | u32::from(v);
        bits += 6;
        if bits >= 8 {
            bits -= 8;
            out.push((acc >> bits) as u8);
        }
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::procedural;

    /// A path in a folder of its own (tests run in parallel).
    fn tmp(name: &str) -> std::path::PathBuf {
        std::env::temp_dir()
            .join(format!("travatar-gltf-{}-{name}", std::process::id()))
            .join(name)
    }

    fn cleanup(names: &[&str]) {
        for n in names {
            let _ = std::fs::remove_dir_all(tmp(n).parent().unwrap());
        }
    }

    fn sample() -> Mesh {
        let mut m = procedural::ellipsoid(Vec3::new(80.0, 115.0, 100.0), 6, 8);
        let n = m.n_vertices();
        let d1: Vec<Vec3> = m
            .positions
            .iter()
            .map(|p| Vec3::new(0.0, -0.1 * p.y, 0.0))
            .collect();
        let d2: Vec<Vec3> = (0..n).map(|i| Vec3::splat(i as f32 * 0.01)).collect();
        m.add_morph_target("jawOpen", d1).unwrap();
        m.add_morph_target("eyeBlinkLeft", d2).unwrap();
        m.set_face_weight((0..n).map(|i| (i % 2) as f32).collect())
            .unwrap();
        m
    }

    #[test]
    fn base64_round_trip() {
        for len in 0..10 {
            let d: Vec<u8> = (0..len as u8).map(|x| x.wrapping_mul(37)).collect();
            assert_eq!(base64_decode(&base64_encode(&d)).unwrap(), d);
        }
        assert_eq!(base64_encode(b"Man"), "TWFu");
        assert_eq!(base64_encode(b"Ma"), "TWE=");
    }

    #[test]
    fn glb_and_gltf_round_trip() {
        let m = sample();
        for name in ["a.glb", "a.gltf"] {
            let p = tmp(name);
            save_mesh(&m, &p).unwrap();
            let back = load_gltf(&p).unwrap();
            assert_eq!(back, m, "{name}");
            // The gltf crate's validator accepts what we wrote.
            let bytes = std::fs::read(&p).unwrap();
            gltf::Gltf::from_slice(&bytes).unwrap();
        }
        cleanup(&["a.glb", "a.gltf"]);
    }

    #[test]
    fn no_targets_no_weight_round_trip() {
        let m = procedural::ellipsoid(Vec3::splat(100.0), 4, 5);
        let p = tmp("plain.glb");
        save_glb(&m, &p).unwrap();
        let back = load_gltf(&p).unwrap();
        assert_eq!(back, m);
        assert!(back.face_weight.is_none() && back.morph_targets.is_empty());
        cleanup(&["plain.glb"]);
    }

    /// Edits the JSON of a `.gltf` written by us and loads it back.
    fn load_edited(name: &str, edit: impl Fn(&mut Value)) -> Result<Mesh> {
        let p = tmp(name);
        save_gltf(&sample(), &p).unwrap();
        let mut v: Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
        edit(&mut v);
        std::fs::write(&p, serde_json::to_vec(&v).unwrap()).unwrap();
        load_gltf(&p)
    }

    #[test]
    fn bad_files_name_the_field() {
        let e = load_edited("no_uv.gltf", |v| {
            v["meshes"][0]["primitives"][0]["attributes"]
                .as_object_mut()
                .unwrap()
                .remove("TEXCOORD_0");
        })
        .unwrap_err()
        .to_string();
        assert!(e.contains("no_uv.gltf") && e.contains("TEXCOORD_0"), "{e}");

        let e = load_edited("names.gltf", |v| {
            v["meshes"][0]["extras"]["targetNames"] = json!(["only_one"]);
        })
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("targetNames") && e.contains("2 morph targets"),
            "{e}"
        );

        let e = load_edited("notri.gltf", |v| {
            v["meshes"][0]["primitives"][0]["mode"] = json!(1);
        })
        .unwrap_err()
        .to_string();
        assert!(e.contains("only triangles"), "{e}");

        // Names fall back to target_<i> without extras.
        let m = load_edited("nonames.gltf", |v| {
            v["meshes"][0].as_object_mut().unwrap().remove("extras");
        })
        .unwrap();
        assert_eq!(m.morph_target_names(), ["target_0", "target_1"]);
        cleanup(&["no_uv.gltf", "names.gltf", "notri.gltf", "nonames.gltf"]);
    }

    #[test]
    fn bad_values_name_the_field() {
        // UV out of range and NaN positions, written through a raw document.
        let mut m = sample();
        m.uvs[3] = Vec2::new(1.25, 0.5);
        let (doc, bin) = build_document(&m, None);
        let p = tmp("baduv.gltf");
        let mut doc = doc;
        doc["buffers"][0]["uri"] = json!(format!(
            "data:application/octet-stream;base64,{}",
            base64_encode(&bin)
        ));
        io::write_atomic(&p, &serde_json::to_vec(&doc).unwrap()).unwrap();
        let e = load_gltf(&p).unwrap_err().to_string();
        assert!(
            e.contains("baduv.gltf") && e.contains("TEXCOORD_0") && e.contains("vertex 3"),
            "{e}"
        );

        let mut m = sample();
        m.triangles[0][1] = 100_000;
        let (mut doc, bin) = build_document(&m, None);
        doc["buffers"][0]["uri"] = json!(format!(
            "data:application/octet-stream;base64,{}",
            base64_encode(&bin)
        ));
        let p = tmp("badidx.gltf");
        io::write_atomic(&p, &serde_json::to_vec(&doc).unwrap()).unwrap();
        let e = load_gltf(&p).unwrap_err().to_string();
        assert!(e.contains("indices") && e.contains("100000"), "{e}");

        let e = load_gltf(&tmp("missing.glb")).unwrap_err().to_string();
        assert!(e.contains("missing.glb"), "{e}");
        let p = tmp("garbage.glb");
        io::write_atomic(&p, b"not a gltf").unwrap();
        let e = load_gltf(&p).unwrap_err().to_string();
        assert!(
            e.contains("garbage.glb") && e.contains("not a valid glTF"),
            "{e}"
        );
        cleanup(&["baduv.gltf", "badidx.gltf", "missing.glb", "garbage.glb"]);
    }

    #[test]
    fn primitives_are_merged() {
        let m = sample();
        let n = m.n_vertices() as u32;
        // The same primitive twice: vertices repeated, indices offset.
        let two = load_edited("two.gltf", |v| {
            let p = v["meshes"][0]["primitives"][0].clone();
            v["meshes"][0]["primitives"] = json!([p.clone(), p]);
        })
        .unwrap();
        assert_eq!(two.n_vertices(), 2 * m.n_vertices());
        assert_eq!(
            two.triangles[m.n_triangles()],
            m.triangles[0].map(|i| i + n)
        );
        assert_eq!(two.morph_targets[1].deltas.len(), two.n_vertices());
        assert_eq!(two.face_weight.as_ref().unwrap().len(), two.n_vertices());
        // A second primitive without the face weight is refused.
        let e = load_edited("partial.gltf", |v| {
            let mut p = v["meshes"][0]["primitives"][0].clone();
            p["attributes"]
                .as_object_mut()
                .unwrap()
                .remove("_FACE_WEIGHT");
            v["meshes"][0]["primitives"].as_array_mut().unwrap().push(p);
        })
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("_FACE_WEIGHT") && e.contains("primitive 1"),
            "{e}"
        );
        cleanup(&["two.gltf", "partial.gltf"]);
    }
}
