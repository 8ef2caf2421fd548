//! Named f32 tensors in a file: the weight format of the perceptual network
//! (VGG-16) and of the expression MLP (`expression.safetensors`). It is the
//! **safetensors** layout, restricted to `F32`:
//!
//! ```text
//! [8 bytes]  N, the header length, unsigned 64-bit little endian
//! [N bytes]  a UTF-8 JSON object (may end in spaces):
//!            { "<name>": { "dtype": "F32", "shape": [d0, d1, ...],
//!                          "data_offsets": [begin, end] }, ...,
//!              "__metadata__": { "<key>": "<string>", ... } }   (optional)
//! [rest]     the data: each tensor row-major (C order), little-endian f32,
//!            at bytes [begin, end) counted from the end of the header
//! ```
//!
//! Files written by Python's `safetensors.torch.save_file` (with float32
//! tensors) read as they are; `scripts/convert_vgg16.py` writes one from
//! torchvision's VGG-16 without needing that package. Readers check that
//! every tensor's byte range matches its shape, lies in the file and that
//! ranges do not overlap; errors name the file and the tensor.

use std::collections::BTreeMap;
use std::path::Path;

use serde_json::{Map, Value, json};
use travatar_core::{Error, Result, io};

/// One tensor of a file: its shape and row-major values.
#[derive(Debug, Clone, PartialEq)]
pub struct TensorEntry {
    /// Dimensions.
    pub shape: Vec<usize>,
    /// Values, row-major, `shape.iter().product()` of them.
    pub data: Vec<f32>,
}

/// Reads every tensor of a tensor file (see the module docs), by name.
pub fn read_tensor_file(path: &Path) -> Result<BTreeMap<String, TensorEntry>> {
    Ok(read_tensor_file_with_metadata(path)?.0)
}

/// Reads every tensor of a tensor file, by name, and its `__metadata__`
/// (empty when the file has none).
pub fn read_tensor_file_with_metadata(path: &Path) -> Result<(Tensors, BTreeMap<String, String>)> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse(&bytes).map_err(|m| Error::format(path, m))
}

/// The tensors of a file, by name.
pub type Tensors = BTreeMap<String, TensorEntry>;

/// Writes `tensors` (and optional string metadata) as a tensor file,
/// atomically. Errors when a tensor's data does not match its shape.
pub fn write_tensor_file(
    path: &Path,
    tensors: &BTreeMap<String, TensorEntry>,
    metadata: &BTreeMap<String, String>,
) -> Result<()> {
    let mut header = Map::new();
    if !metadata.is_empty() {
        header.insert("__metadata__".into(), json!(metadata));
    }
    let mut offset = 0usize;
    for (name, t) in tensors {
        let n: usize = t.shape.iter().product();
        if n != t.data.len() {
            return Err(Error::invalid(format!(
                "tensor file {}: tensor {name} has {} values for shape {:?}",
                path.display(),
                t.data.len(),
                t.shape
            )));
        }
        header.insert(
            name.clone(),
            json!({ "dtype": "F32", "shape": t.shape, "data_offsets": [offset, offset + 4 * n] }),
        );
        offset += 4 * n;
    }
    let mut head = serde_json::to_vec(&Value::Object(header)).expect("JSON of plain values");
    // safetensors pads the header with spaces to a multiple of 8.
    while !head.len().is_multiple_of(8) {
        head.push(b' ');
    }
    let mut out = Vec::with_capacity(8 + head.len() + offset);
    out.extend_from_slice(&(head.len() as u64).to_le_bytes());
    out.extend_from_slice(&head);
    for t in tensors.values() {
        for v in &t.data {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    io::write_atomic(path, &out)
}

fn parse(bytes: &[u8]) -> std::result::Result<(Tensors, BTreeMap<String, String>), String> {
    if bytes.len() < 8 {
        return Err("not a tensor file: shorter than its 8-byte header length".into());
    }
    let n = u64::from_le_bytes(bytes[..8].try_into().expect("8 bytes")) as usize;
    let body = &bytes[8..];
    if n > body.len() {
        return Err(format!(
            "not a tensor file: header length {n} exceeds the file ({} bytes)",
            bytes.len()
        ));
    }
    let header: Value = serde_json::from_slice(&body[..n])
        .map_err(|e| format!("tensor file header is not JSON: {e}"))?;
    let Value::Object(header) = header else {
        return Err("tensor file header is not a JSON object".into());
    };
    let data = &body[n..];
    let mut out = BTreeMap::new();
    let mut ranges = Vec::new();
    let mut metadata = BTreeMap::new();
    for (name, info) in header {
        if name == "__metadata__" {
            let Value::Object(m) = info else {
                return Err("__metadata__ is not a JSON object".into());
            };
            for (k, v) in m {
                let Value::String(v) = v else {
                    return Err(format!("__metadata__ {k:?} is not a string"));
                };
                metadata.insert(k, v);
            }
            continue;
        }
        let field = |k: &str| {
            info.get(k)
                .ok_or_else(|| format!("tensor {name}: the header has no {k:?}"))
        };
        let dtype = field("dtype")?.as_str().unwrap_or("?");
        if dtype != "F32" {
            return Err(format!(
                "tensor {name}: dtype {dtype} is not supported (F32 only; convert with .float())"
            ));
        }
        let shape = usizes(field("shape")?).ok_or_else(|| format!("tensor {name}: bad shape"))?;
        let off = usizes(field("data_offsets")?)
            .filter(|o| o.len() == 2 && o[0] <= o[1])
            .ok_or_else(|| format!("tensor {name}: bad data_offsets"))?;
        let numel: usize = shape.iter().product();
        if off[1] - off[0] != 4 * numel {
            return Err(format!(
                "tensor {name}: {} bytes for shape {shape:?} ({numel} f32 values)",
                off[1] - off[0]
            ));
        }
        if off[1] > data.len() {
            return Err(format!(
                "tensor {name}: data [{}, {}) runs past the end of the file (truncated?)",
                off[0], off[1]
            ));
        }
        let values = data[off[0]..off[1]]
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
            .collect();
        ranges.push((off[0], off[1], name.clone()));
        out.insert(
            name,
            TensorEntry {
                shape,
                data: values,
            },
        );
    }
    ranges.sort();
    for w in ranges.windows(2) {
        if w[1].0 < w[0].1 {
            return Err(format!(
                "tensors {} and {} overlap in the data",
                w[0].2, w[1].2
            ));
        }
    }
    Ok((out, metadata))
}

fn usizes(v: &Value) -> Option<Vec<usize>> {
    v.as_array()?
        .iter()
        .map(|x| x.as_u64().map(|u| u as usize))
        .collect()
}
