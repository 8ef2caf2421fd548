//! The per-vertex face weight as a text file: one float per line, in vertex
//! order. Blank lines and lines starting with `#` are skipped.

use crate::{Error, Result, io};
use std::fmt::Write as _;
use std::path::Path;

/// Reads a face-weight file and checks that it has `n_vertices` finite values.
/// Errors name the file and the line.
pub fn load_face_weight(path: &Path, n_vertices: usize) -> Result<Vec<f32>> {
    let text = io::read_to_string(path)?;
    let mut out = Vec::with_capacity(n_vertices);
    for (lineno, line) in text.lines().enumerate() {
        let s = line.trim();
        if s.is_empty() || s.starts_with('#') {
            continue;
        }
        let v: f32 = s.parse().map_err(|_| {
            Error::format(path, format!("line {}: {s:?} is not a number", lineno + 1))
        })?;
        if !v.is_finite() {
            return Err(Error::format(
                path,
                format!("line {}: weight {s} is not finite", lineno + 1),
            ));
        }
        out.push(v);
    }
    if out.len() != n_vertices {
        return Err(Error::format(
            path,
            format!(
                "{} face weights, but the mesh has {n_vertices} vertices",
                out.len()
            ),
        ));
    }
    Ok(out)
}

/// Writes a face-weight file (one value a line), atomically.
pub fn save_face_weight(path: &Path, weight: &[f32]) -> Result<()> {
    let mut s = String::with_capacity(weight.len() * 4);
    for w in weight {
        let _ = writeln!(s, "{w}");
    }
    io::write_atomic(path, s.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_errors() {
        let dir = std::env::temp_dir().join(format!("travatar-fw-{}", std::process::id()));
        let p = dir.join("w.txt");
        save_face_weight(&p, &[1.0, 0.0, 0.25]).unwrap();
        assert_eq!(load_face_weight(&p, 3).unwrap(), vec![1.0, 0.0, 0.25]);
        let e = load_face_weight(&p, 4).unwrap_err().to_string();
        assert!(e.contains("w.txt") && e.contains("3 face weights"), "{e}");
        std::fs::write(&p, "1\n# c\n\nx\n").unwrap();
        let e = load_face_weight(&p, 2).unwrap_err().to_string();
        assert!(e.contains("line 4"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
