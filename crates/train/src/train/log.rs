//! The loss log (`losses.csv`), its plot (`losses.png`, drawn here with the
//! image crate: one line plot per column, log scale where every value is
//! positive) and the timing log.
//!
//! `losses.csv` has a header `iteration,<name>,...` and one row per logged
//! iteration; numbers are written with Rust's shortest round-trip form, so a
//! row read back is the bits that were written, and the rows of a resumed
//! run can be compared with an uninterrupted one's byte for byte.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

/// An append-only CSV log.
#[derive(Debug)]
pub struct CsvLog {
    path: PathBuf,
    file: std::fs::File,
}

impl CsvLog {
    /// Opens `path` for a run whose next iteration is `next`: a new file
    /// with `header`, or (resuming) the existing file with its rows of
    /// iterations `>= next` removed (they were logged after the checkpoint
    /// and will be logged again). A header that differs is refused.
    pub fn open(path: &Path, header: &[&str], next: u64) -> Result<CsvLog> {
        let head = header.join(",");
        let keep = if path.exists() && next > 0 {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            let mut lines = text.lines();
            if lines.next() != Some(head.as_str()) {
                bail!(
                    "{}: its header is not `{head}`; it belongs to another kind of run",
                    path.display()
                );
            }
            let mut keep = head.clone();
            keep.push('\n');
            for l in lines {
                let it: u64 = l
                    .split(',')
                    .next()
                    .and_then(|s| s.parse().ok())
                    .with_context(|| format!("{}: bad row {l:?}", path.display()))?;
                if it < next {
                    keep.push_str(l);
                    keep.push('\n');
                }
            }
            keep
        } else {
            format!("{head}\n")
        };
        travatar_core::io::write_atomic(path, keep.as_bytes())?;
        let file = std::fs::OpenOptions::new()
            .append(true)
            .open(path)
            .with_context(|| format!("opening {}", path.display()))?;
        Ok(CsvLog {
            path: path.to_path_buf(),
            file,
        })
    }

    /// Appends a row.
    pub fn row(&mut self, iteration: u64, values: &[f64]) -> Result<()> {
        let mut s = iteration.to_string();
        for v in values {
            s.push(',');
            s.push_str(&v.to_string());
        }
        s.push('\n');
        self.file
            .write_all(s.as_bytes())
            .with_context(|| format!("writing {}", self.path.display()))
    }

    /// Flushes to the file system.
    pub fn flush(&mut self) -> Result<()> {
        self.file.flush()?;
        Ok(())
    }
}

/// Rows of a log: (iteration, values).
pub type Rows = Vec<(u64, Vec<f64>)>;

/// Reads a CSV log: the header names and the rows.
pub fn read_csv(path: &Path) -> Result<(Vec<String>, Rows)> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .unwrap_or("")
        .split(',')
        .map(str::to_string)
        .collect();
    let mut rows = Vec::new();
    for l in lines {
        let mut f = l.split(',');
        let it = f.next().and_then(|s| s.parse().ok());
        let vals: Option<Vec<f64>> = f.map(|s| s.parse().ok()).collect();
        match (it, vals) {
            (Some(i), Some(v)) => rows.push((i, v)),
            _ => bail!("{}: bad row {l:?}", path.display()),
        }
    }
    Ok((header, rows))
}

// 3 x 5 bitmap font: each glyph is 5 rows of 3 bits (MSB left).
fn glyph(c: char) -> [u8; 5] {
    match c.to_ascii_lowercase() {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 2, 2, 2],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        '.' => [0, 0, 0, 0, 2],
        '-' => [0, 0, 7, 0, 0],
        '+' => [0, 2, 7, 2, 0],
        '_' => [0, 0, 0, 0, 7],
        ':' => [0, 2, 0, 2, 0],
        'a' => [2, 5, 7, 5, 5],
        'b' => [6, 5, 6, 5, 6],
        'c' => [7, 4, 4, 4, 7],
        'd' => [6, 5, 5, 5, 6],
        'e' => [7, 4, 6, 4, 7],
        'f' => [7, 4, 6, 4, 4],
        'g' => [7, 4, 5, 5, 7],
        'h' => [5, 5, 7, 5, 5],
        'i' => [7, 2, 2, 2, 7],
        'j' => [1, 1, 1, 5, 7],
        'k' => [5, 5, 6, 5, 5],
        'l' => [4, 4, 4, 4, 7],
        'm' => [5, 7, 7, 5, 5],
        'n' => [6, 5, 5, 5, 5],
        'o' => [7, 5, 5, 5, 7],
        'p' => [7, 5, 7, 4, 4],
        'q' => [7, 5, 5, 7, 1],
        'r' => [6, 5, 6, 5, 5],
        's' => [7, 4, 7, 1, 7],
        't' => [7, 2, 2, 2, 2],
        'u' => [5, 5, 5, 5, 7],
        'v' => [5, 5, 5, 5, 2],
        'w' => [5, 5, 7, 7, 5],
        'x' => [5, 5, 2, 5, 5],
        'y' => [5, 5, 2, 2, 2],
        'z' => [7, 1, 2, 4, 7],
        _ => [0; 5],
    }
}

/// Draws `text` at `(x, y)` with `scale`-pixel dots.
pub fn draw_text(img: &mut image::RgbImage, x: i64, y: i64, text: &str, scale: i64, c: [u8; 3]) {
    for (k, ch) in text.chars().enumerate() {
        let g = glyph(ch);
        for (row, bits) in g.iter().enumerate() {
            for col in 0..3 {
                if bits & (4 >> col) != 0 {
                    for dy in 0..scale {
                        for dx in 0..scale {
                            put(
                                img,
                                x + (k as i64 * 4 + col) * scale + dx,
                                y + row as i64 * scale + dy,
                                c,
                            );
                        }
                    }
                }
            }
        }
    }
}

fn put(img: &mut image::RgbImage, x: i64, y: i64, c: [u8; 3]) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, image::Rgb(c));
    }
}

fn line(img: &mut image::RgbImage, a: (f64, f64), b: (f64, f64), c: [u8; 3]) {
    let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).max(1);
    for k in 0..=n {
        let t = k as f64 / n as f64;
        put(
            img,
            (a.0 + (b.0 - a.0) * t).round() as i64,
            (a.1 + (b.1 - a.1) * t).round() as i64,
            c,
        );
    }
}

fn fmt_num(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if v.abs() >= 0.01 && v.abs() < 1000.0 {
        format!("{v:.3}")
    } else {
        format!("{v:.2e}")
    }
}

/// Plots every column of a loss log: one panel per column (two columns of
/// panels), the name and the min / max / last values written in it.
pub fn plot(names: &[String], rows: &[(u64, Vec<f64>)], path: &Path) -> Result<()> {
    const PW: u32 = 360;
    const PH: u32 = 170;
    let n = names.len().max(1);
    let cols = 2u32;
    let prow = (n as u32).div_ceil(cols);
    let mut img = image::RgbImage::from_pixel(cols * PW, prow * PH, image::Rgb([255, 255, 255]));
    let colours = [
        [31, 119, 180],
        [214, 39, 40],
        [44, 160, 44],
        [148, 103, 189],
        [255, 127, 14],
        [23, 190, 207],
        [140, 86, 75],
        [227, 119, 194],
    ];
    for (k, name) in names.iter().enumerate() {
        let (px, py) = ((k as u32 % cols * PW) as f64, (k as u32 / cols * PH) as f64);
        let (l, t, w, h) = (px + 8.0, py + 22.0, PW as f64 - 16.0, PH as f64 - 32.0);
        let pts: Vec<(f64, f64)> = rows
            .iter()
            .filter_map(|(i, v)| v.get(k).map(|y| (*i as f64, *y)))
            .filter(|(_, y)| y.is_finite())
            .collect();
        let grey = [200, 200, 200];
        line(&mut img, (l, t), (l + w, t), grey);
        line(&mut img, (l, t + h), (l + w, t + h), grey);
        line(&mut img, (l, t), (l, t + h), grey);
        line(&mut img, (l + w, t), (l + w, t + h), grey);
        let log = !pts.is_empty() && pts.iter().all(|p| p.1 > 0.0);
        let f = |y: f64| if log { y.log10() } else { y };
        let title = match pts.last() {
            Some(last) => {
                let lo = pts.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
                let hi = pts.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
                format!(
                    "{name}{} last {} min {} max {}",
                    if log { " log" } else { "" },
                    fmt_num(last.1),
                    fmt_num(lo),
                    fmt_num(hi)
                )
            }
            None => format!("{name}: no data"),
        };
        draw_text(&mut img, px as i64 + 8, py as i64 + 6, &title, 2, [0, 0, 0]);
        if pts.len() < 2 {
            continue;
        }
        let (x0, x1) = (pts[0].0, pts.last().unwrap().0.max(pts[0].0 + 1.0));
        let y0 = pts.iter().map(|p| f(p.1)).fold(f64::INFINITY, f64::min);
        let mut y1 = pts.iter().map(|p| f(p.1)).fold(f64::NEG_INFINITY, f64::max);
        if y1 - y0 < 1e-12 {
            y1 = y0 + 1.0;
        }
        let map = |p: &(f64, f64)| {
            (
                l + (p.0 - x0) / (x1 - x0) * w,
                t + h - (f(p.1) - y0) / (y1 - y0) * h,
            )
        };
        let c = colours[k % colours.len()];
        for pair in pts.windows(2) {
            line(&mut img, map(&pair[0]), map(&pair[1]), c);
        }
        let lx = format!("{}", pts.last().unwrap().0);
        draw_text(
            &mut img,
            (l + w) as i64 - 8 * lx.len() as i64,
            (t + h) as i64 - 12,
            &lx,
            2,
            [120, 120, 120],
        );
    }
    let mut bytes = std::io::Cursor::new(Vec::new());
    image::DynamicImage::ImageRgb8(img)
        .write_to(&mut bytes, image::ImageFormat::Png)
        .context("encoding the loss plot")?;
    travatar_core::io::write_atomic(path, &bytes.into_inner())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_resume_truncates_and_round_trips() {
        let dir = std::env::temp_dir().join(format!("travatar-log-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("l.csv");
        let mut log = CsvLog::open(&p, &["iteration", "a"], 0).unwrap();
        for i in 0..5 {
            log.row(i, &[0.1 + i as f64 / 3.0]).unwrap();
        }
        drop(log);
        let mut log = CsvLog::open(&p, &["iteration", "a"], 3).unwrap();
        log.row(3, &[7.0]).unwrap();
        drop(log);
        let (h, rows) = read_csv(&p).unwrap();
        assert_eq!(h, ["iteration", "a"]);
        assert_eq!(rows.len(), 4);
        assert_eq!(rows[1].1[0], 0.1 + 1.0 / 3.0);
        assert_eq!(rows[3], (3, vec![7.0]));
        assert!(CsvLog::open(&p, &["iteration", "b"], 3).is_err());
        plot(&h[1..], &rows, &dir.join("p.png")).unwrap();
        assert!(image::open(dir.join("p.png")).is_ok());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
