//! `blendshapes.csv`: per-frame blendshape weights. A header `frame,<name>,...`
//! (ARKit names such as `jawOpen`), then one row per frame of `frames.jsonl`,
//! in the same order: the frame index, then one weight per name.

use crate::{Error, Result};
use std::collections::HashSet;
use std::path::Path;

/// Blendshape weights per frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Blendshapes {
    /// The blendshape names, in column order.
    pub names: Vec<String>,
    /// One row per frame: the frame index and one weight per name.
    pub rows: Vec<(u64, Vec<f32>)>,
}

/// `weights` (one per name of `from`) in the order of `to`: each name of
/// `to` takes the weight of the same name in `from` (ASCII case ignored),
/// 0 where `from` has none. Returns the weights and how many names matched.
pub fn reorder<S: AsRef<str>>(from: &[String], weights: &[f32], to: &[S]) -> (Vec<f32>, usize) {
    let mut matched = 0;
    let out = to
        .iter()
        .map(
            |n| match from.iter().position(|f| f.eq_ignore_ascii_case(n.as_ref())) {
                Some(i) => {
                    matched += 1;
                    weights.get(i).copied().unwrap_or(0.0)
                }
                None => 0.0,
            },
        )
        .collect();
    (out, matched)
}

impl Blendshapes {
    /// Checks names (non-empty, unique, no commas or quotes) and row lengths
    /// and values (finite); the message names the row (from 0).
    pub fn validate(&self) -> std::result::Result<(), String> {
        if self.names.is_empty() {
            return Err("no blendshape names".into());
        }
        let mut seen = HashSet::new();
        for n in &self.names {
            if n.is_empty() || n.contains([',', '"', '\n', '\r']) || n == "frame" {
                return Err(format!("blendshape name {n:?} cannot be a CSV column"));
            }
            if !seen.insert(n.as_str()) {
                return Err(format!("blendshape name {n:?} appears twice"));
            }
        }
        for (r, (frame, w)) in self.rows.iter().enumerate() {
            if w.len() != self.names.len() {
                return Err(format!(
                    "row {r} (frame {frame}): {} weights for {} blendshapes",
                    w.len(),
                    self.names.len()
                ));
            }
            if let Some(j) = w.iter().position(|v| !v.is_finite()) {
                return Err(format!(
                    "row {r} (frame {frame}): weight of {:?} is not finite",
                    self.names[j]
                ));
            }
        }
        Ok(())
    }

    /// The CSV text.
    pub fn to_csv(&self) -> String {
        let mut s = String::from("frame");
        for n in &self.names {
            s.push(',');
            s.push_str(n);
        }
        s.push('\n');
        for (frame, w) in &self.rows {
            s.push_str(&frame.to_string());
            for v in w {
                s.push(',');
                s.push_str(&v.to_string());
            }
            s.push('\n');
        }
        s
    }

    /// Parses CSV text; messages name `path` and the line (from 1).
    pub fn parse(text: &str, path: &Path) -> Result<Blendshapes> {
        let mut lines = text.lines().enumerate();
        let header = lines
            .next()
            .map(|(_, l)| l.trim_start_matches('\u{feff}'))
            .ok_or_else(|| {
                Error::format(path, "line 1: empty file, expected a header frame,<names>")
            })?;
        let mut cols = header.split(',').map(str::trim);
        if cols.next() != Some("frame") {
            return Err(Error::format(
                path,
                format!("line 1: header must start with \"frame\", got {header:?}"),
            ));
        }
        let names: Vec<String> = cols.map(String::from).collect();
        let mut rows = Vec::new();
        for (i, line) in lines {
            let at = i + 1;
            let fail = |m: String| Error::format(path, format!("line {at}: {m}"));
            if line.trim().is_empty() {
                return Err(fail("empty line (one row per frame expected)".into()));
            }
            let mut cells = line.split(',').map(str::trim);
            let frame: u64 = cells
                .next()
                .and_then(|c| c.parse().ok())
                .ok_or_else(|| fail(format!("first column must be a frame index, got {line:?}")))?;
            let w = cells
                .enumerate()
                .map(|(j, c)| {
                    c.parse::<f32>()
                        .ok()
                        .filter(|v| v.is_finite())
                        .ok_or_else(|| {
                            fail(format!("column {}: {c:?} is not a finite number", j + 2))
                        })
                })
                .collect::<Result<Vec<f32>>>()?;
            if w.len() != names.len() {
                return Err(fail(format!(
                    "{} weights for {} blendshapes in the header",
                    w.len(),
                    names.len()
                )));
            }
            rows.push((frame, w));
        }
        let b = Blendshapes { names, rows };
        b.validate().map_err(|m| Error::format(path, m))?;
        Ok(b)
    }
}
