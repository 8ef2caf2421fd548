//! Structure checks of a glTF file before the `gltf` crate reads it: the
//! crate panics (index out of bounds, `unreachable!`, integer overflow) on
//! some malformed files instead of returning an error, so the GLB header,
//! every index between meshes, accessors, buffer views and buffers, and
//! every accessor's extent are checked here first, with checked arithmetic.

use crate::{Error, Result};
use serde_json::Value;
use std::path::Path;

/// Bytes per component of a glTF `componentType`.
fn component_bytes(t: u64) -> Option<u64> {
    match t {
        5120 | 5121 => Some(1),
        5122 | 5123 => Some(2),
        5125 | 5126 => Some(4),
        _ => None,
    }
}

/// Components of an accessor `type`.
fn type_components(t: &str) -> Option<u64> {
    Some(match t {
        "SCALAR" => 1,
        "VEC2" => 2,
        "VEC3" => 3,
        "VEC4" | "MAT2" => 4,
        "MAT3" => 9,
        "MAT4" => 16,
        _ => return None,
    })
}

/// The JSON of a `.glb` (its first chunk) or a `.gltf` (the whole file).
fn json_part<'a>(path: &Path, bytes: &'a [u8]) -> Result<&'a [u8]> {
    if !bytes.starts_with(b"glTF") {
        return Ok(bytes);
    }
    let word = |at: usize| -> Option<u64> {
        let b = bytes.get(at..at + 4)?;
        Some(u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as u64)
    };
    let bad = |m: String| Error::format(path, format!("GLB header: {m}"));
    let length = word(8).ok_or_else(|| bad("shorter than 12 bytes".into()))?;
    if length < 20 || length > bytes.len() as u64 {
        return Err(bad(format!(
            "length {length}, expected 20 to {} (the file's size)",
            bytes.len()
        )));
    }
    let json_len = word(12).ok_or_else(|| bad("no JSON chunk".into()))?;
    if word(16) != Some(0x4E4F_534A) || 20 + json_len > length {
        return Err(bad(format!(
            "the first chunk is not a JSON chunk of at most {} bytes",
            length - 20
        )));
    }
    Ok(&bytes[20..20 + json_len as usize])
}

/// A non-negative integer field of `v`, or an error naming `at`.
fn index(path: &Path, v: &Value, at: &str) -> Result<u64> {
    v.as_u64()
        .ok_or_else(|| Error::format(path, format!("{at}: {v} is not a non-negative integer")))
}

/// The array `root[key]` (empty when absent).
fn array<'a>(root: &'a Value, key: &str) -> &'a [Value] {
    root.get(key)
        .and_then(Value::as_array)
        .map_or(&[], Vec::as_slice)
}

/// Checks what the `gltf` crate would panic on; leaves everything else
/// (JSON syntax, unsupported features) to its own errors.
pub(crate) fn check(path: &Path, bytes: &[u8]) -> Result<()> {
    let json = json_part(path, bytes)?;
    let Ok(root) = serde_json::from_slice::<Value>(json) else {
        return Ok(());
    };
    let fail = |m: String| Error::format(path, m);
    let (accessors, views, buffers) = (
        array(&root, "accessors"),
        array(&root, "bufferViews"),
        array(&root, "buffers"),
    );
    let accessor = |v: &Value, at: &str| -> Result<u64> {
        let i = index(path, v, at)?;
        if i >= accessors.len() as u64 {
            return Err(fail(format!(
                "{at}: accessor {i} does not exist (the file has {})",
                accessors.len()
            )));
        }
        Ok(i)
    };
    for (mi, mesh) in array(&root, "meshes").iter().enumerate() {
        for (pi, prim) in array(mesh, "primitives").iter().enumerate() {
            let at = format!("meshes[{mi}].primitives[{pi}]");
            let attrs = prim.get("attributes").and_then(Value::as_object);
            for (name, v) in attrs.into_iter().flatten() {
                accessor(v, &format!("{at}.attributes.{name}"))?;
            }
            for (ti, t) in array(prim, "targets").iter().enumerate() {
                for (name, v) in t.as_object().into_iter().flatten() {
                    accessor(v, &format!("{at}.targets[{ti}].{name}"))?;
                }
            }
            if let Some(v) = prim.get("indices") {
                let i = accessor(v, &format!("{at}.indices"))? as usize;
                let t = accessors[i].get("componentType").and_then(Value::as_u64);
                if !matches!(t, Some(5121 | 5123 | 5125)) {
                    return Err(fail(format!(
                        "{at}.indices: accessor {i} has componentType {t:?}, expected an \
                         unsigned integer type (5121, 5123 or 5125)"
                    )));
                }
            }
        }
    }
    let mut view_len = Vec::with_capacity(views.len());
    for (vi, view) in views.iter().enumerate() {
        let at = format!("bufferViews[{vi}]");
        let b = index(
            path,
            view.get("buffer").unwrap_or(&Value::Null),
            &format!("{at}.buffer"),
        )?;
        let Some(buffer) = buffers.get(b as usize) else {
            return Err(fail(format!("{at}.buffer: buffer {b} does not exist")));
        };
        let size = index(
            path,
            buffer.get("byteLength").unwrap_or(&Value::Null),
            &format!("buffers[{b}].byteLength"),
        )?;
        let offset = view
            .get("byteOffset")
            .map_or(Ok(0), |v| index(path, v, &format!("{at}.byteOffset")))?;
        let len = index(
            path,
            view.get("byteLength").unwrap_or(&Value::Null),
            &format!("{at}.byteLength"),
        )?;
        if offset.checked_add(len).is_none_or(|end| end > size) {
            return Err(fail(format!(
                "{at}: bytes {offset} + {len} run past buffer {b}'s {size}"
            )));
        }
        let stride = view
            .get("byteStride")
            .map_or(Ok(0), |v| index(path, v, &format!("{at}.byteStride")))?;
        view_len.push((len, stride));
    }
    for (ai, acc) in accessors.iter().enumerate() {
        let at = format!("accessors[{ai}]");
        if acc.get("sparse").is_some() {
            return Err(fail(format!("{at}: sparse accessors are not supported")));
        }
        let count = index(
            path,
            acc.get("count").unwrap_or(&Value::Null),
            &format!("{at}.count"),
        )?;
        if count == 0 {
            return Err(fail(format!("{at}.count: 0, expected at least 1")));
        }
        let comp = acc
            .get("componentType")
            .and_then(Value::as_u64)
            .and_then(component_bytes);
        let dims = acc
            .get("type")
            .and_then(Value::as_str)
            .and_then(type_components);
        let (Some(comp), Some(dims)) = (comp, dims) else {
            return Err(fail(format!(
                "{at}: componentType or type is not a glTF one"
            )));
        };
        let Some(v) = acc.get("bufferView") else {
            continue;
        };
        let vi = index(path, v, &format!("{at}.bufferView"))?;
        let Some(&(len, stride)) = view_len.get(vi as usize) else {
            return Err(fail(format!(
                "{at}.bufferView: buffer view {vi} does not exist"
            )));
        };
        let element = comp * dims;
        let offset = acc
            .get("byteOffset")
            .map_or(Ok(0), |v| index(path, v, &format!("{at}.byteOffset")))?;
        let end = (count - 1)
            .checked_mul(stride.max(element))
            .and_then(|x| x.checked_add(element))
            .and_then(|x| x.checked_add(offset));
        if end.is_none_or(|end| end > len) {
            return Err(fail(format!(
                "{at}: {count} elements of {element} bytes from byte {offset} run past buffer \
                 view {vi}'s {len} bytes"
            )));
        }
    }
    Ok(())
}
