//! Multiface's KRT camera files (read and write).
//!
//! A KRT file lists cameras one after another. Each camera is
//!
//! ```text
//! 400002                      <- name (one word)
//! fx 0 cx                     <- K, 3 rows of 3
//! 0 fy cy
//! 0 0 1
//! k1 k2 p1 p2 k3              <- distortion (OpenCV; 4 numbers are read with k3 = 0)
//! r00 r01 r02 tx              <- [R|t], 3 rows of 4: world -> camera, OpenCV,
//! r10 r11 r12 ty                 millimetres
//! r20 r21 r22 tz
//!                             <- blank line
//! ```
//!
//! A KRT has no image size: [`to_cameras`] takes it from the caller (Multiface
//! images are 1334 wide and 2048 high). The reader accepts CRLF line ends,
//! surrounding whitespace, a UTF-8 byte-order mark and any number of blank
//! lines between cameras and at the end; every error names the file and the
//! line. The writer prints numbers in Rust's shortest form that reads back to
//! the same `f64`, so [`write`] then [`read`] is exact.

use super::Camera;
use crate::{Error, Result, io};
use glam::DMat3;
use std::collections::HashMap;
use std::path::Path;

/// One camera of a KRT file: everything but the image size.
#[derive(Clone, Debug, PartialEq)]
pub struct KrtCamera {
    /// Name (one word; Multiface uses 6 digits).
    pub name: String,
    /// Intrinsic matrix in pixels.
    pub k: [[f64; 3]; 3],
    /// Distortion `[k1, k2, p1, p2, k3]` (OpenCV).
    pub dist: [f64; 5],
    /// Rotation world -> camera, row major, as read.
    pub r: [[f64; 3]; 3],
    /// Translation world -> camera, millimetres.
    pub t: [f64; 3],
}

impl KrtCamera {
    /// The KRT part of a rig camera (drops size and mono flag).
    pub fn from_camera(c: &Camera) -> KrtCamera {
        KrtCamera {
            name: c.name.clone(),
            k: c.k,
            dist: c.dist,
            r: c.r,
            t: c.t,
        }
    }

    /// A rig camera of the given image size (not validated; `mono` false).
    ///
    /// KRT files print `R` with a limited number of digits. When `R` is off a
    /// rotation by more than 1e-9 but less than 1e-3 (largest entry of
    /// `R^T R - I`), it is replaced by the nearest rotation (polar
    /// decomposition), so that [`super::Rig::validate`] accepts it; an exact
    /// rotation is kept bit for bit, a worse one is kept as it is (and fails
    /// validation).
    pub fn to_camera(&self, width: u32, height: u32) -> Camera {
        Camera {
            name: self.name.clone(),
            width,
            height,
            k: self.k,
            dist: self.dist,
            r: nearest_rotation(self.r),
            t: self.t,
            mono: false,
        }
    }
}

fn rows_to_mat(r: [[f64; 3]; 3]) -> DMat3 {
    DMat3::from_cols_array_2d(&r).transpose()
}

fn orthonormality_error(m: DMat3) -> f64 {
    (m.transpose() * m - DMat3::IDENTITY)
        .to_cols_array()
        .iter()
        .fold(0.0f64, |e, v| e.max(v.abs()))
}

fn nearest_rotation(r: [[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut m = rows_to_mat(r);
    let err = orthonormality_error(m);
    if !(err > 1e-9 && err < 1e-3) || m.determinant() <= 0.0 {
        return r;
    }
    // Newton iteration of the polar decomposition: converges quadratically.
    for _ in 0..8 {
        m = (m + m.inverse().transpose()) * 0.5;
    }
    m.transpose().to_cols_array_2d()
}

/// Reads a KRT file.
pub fn read(path: &Path) -> Result<Vec<KrtCamera>> {
    parse(&io::read_to_string(path)?, path)
}

/// Parses KRT text; `path` is only used in messages. An empty file (no
/// cameras), duplicate names and names that are not one path component
/// ([`crate::names::check_path_component`]) are errors.
pub fn parse(text: &str, path: &Path) -> Result<Vec<KrtCamera>> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let lines: Vec<&str> = text.lines().map(str::trim).collect();
    let err = |line: usize, msg: String| Error::format(path, format!("KRT: line {line}: {msg}"));
    let mut cameras = Vec::new();
    let mut first_seen: HashMap<String, usize> = HashMap::new();
    let mut i = 0;
    loop {
        while i < lines.len() && lines[i].is_empty() {
            i += 1;
        }
        if i == lines.len() {
            break;
        }
        let name_line = i + 1;
        let words: Vec<&str> = lines[i].split_whitespace().collect();
        if words.len() != 1 {
            return Err(err(
                name_line,
                format!(
                    "expected a camera name (one word), got {} words {:?} (is a row missing or extra in the camera above?)",
                    words.len(),
                    lines[i]
                ),
            ));
        }
        let name = words[0].to_string();
        // The name becomes an image folder's name: one path component.
        crate::names::check_path_component("camera name", &name).map_err(|m| err(name_line, m))?;
        if let Some(first) = first_seen.insert(name.clone(), name_line) {
            return Err(err(
                name_line,
                format!("camera {name:?} appears twice (first at line {first})"),
            ));
        }
        i += 1;
        let mut row = |what: &str, expected: &[usize]| -> Result<Vec<f64>> {
            let line = i + 1;
            let want = match expected {
                [n] => format!("{n}"),
                _ => format!("{} or {}", expected[0], expected[expected.len() - 1]),
            };
            let Some(text) = lines.get(i) else {
                return Err(err(
                    line,
                    format!(
                        "camera {name:?}: the file ends where {what} ({want} numbers) was expected"
                    ),
                ));
            };
            if text.is_empty() {
                return Err(err(
                    line,
                    format!("camera {name:?}: expected {what} ({want} numbers), got a blank line"),
                ));
            }
            let mut values = Vec::new();
            for word in text.split_whitespace() {
                match word.parse::<f64>() {
                    Ok(v) if v.is_finite() => values.push(v),
                    Ok(_) => {
                        return Err(err(
                            line,
                            format!("camera {name:?}: {what}: {word:?} is not a finite number"),
                        ));
                    }
                    Err(_) => {
                        return Err(err(
                            line,
                            format!("camera {name:?}: {what}: {word:?} is not a number"),
                        ));
                    }
                }
            }
            if !expected.contains(&values.len()) {
                return Err(err(
                    line,
                    format!(
                        "camera {name:?}: expected {want} numbers in {what}, got {}",
                        values.len()
                    ),
                ));
            }
            i += 1;
            Ok(values)
        };
        let mut k = [[0.0; 3]; 3];
        for (r, out) in k.iter_mut().enumerate() {
            out.copy_from_slice(&row(&format!("row {} of K", r + 1), &[3])?);
        }
        let d = row("the distortion row (k1 k2 p1 p2 k3)", &[4, 5])?;
        let mut dist = [0.0; 5];
        dist[..d.len()].copy_from_slice(&d);
        let mut r = [[0.0; 3]; 3];
        let mut t = [0.0; 3];
        for (j, (rr, tt)) in r.iter_mut().zip(&mut t).enumerate() {
            let v = row(&format!("row {} of [R|t]", j + 1), &[4])?;
            rr.copy_from_slice(&v[..3]);
            *tt = v[3];
        }
        cameras.push(KrtCamera {
            name,
            k,
            dist,
            r,
            t,
        });
    }
    if cameras.is_empty() {
        return Err(Error::format(path, "KRT: the file has no cameras"));
    }
    Ok(cameras)
}

/// Rig cameras from KRT cameras, with the image size `(width, height)` of
/// each from `size(name)`; validated (message names the camera). `mono` is
/// false: set it afterwards where the caller knows better.
pub fn to_cameras(
    krt: &[KrtCamera],
    mut size: impl FnMut(&str) -> Option<(u32, u32)>,
) -> Result<Vec<Camera>> {
    krt.iter()
        .enumerate()
        .map(|(i, kc)| {
            let (w, h) = size(&kc.name).ok_or_else(|| {
                Error::invalid(format!("KRT camera {:?}: no image size given", kc.name))
            })?;
            let c = kc.to_camera(w, h);
            c.validate(i)
                .map_err(|m| Error::invalid(format!("KRT {m}")))?;
            Ok(c)
        })
        .collect()
}

/// KRT text of `cameras`. Fails on a name that is empty or has whitespace,
/// or a value that is not finite: the file could not be read back.
pub fn format(cameras: &[KrtCamera]) -> Result<String> {
    use std::fmt::Write;
    let mut out = String::new();
    let row = |out: &mut String, values: &[f64]| {
        let words: Vec<String> = values.iter().map(|v| format!("{v}")).collect();
        let _ = writeln!(out, "{}", words.join(" "));
    };
    for c in cameras {
        if c.name.is_empty() || c.name.chars().any(char::is_whitespace) {
            return Err(Error::invalid(format!(
                "KRT: camera name {:?} must be one word",
                c.name
            )));
        }
        crate::names::check_path_component("KRT: camera name", &c.name).map_err(Error::invalid)?;
        let all =
            c.k.iter()
                .flatten()
                .chain(&c.dist)
                .chain(c.r.iter().flatten())
                .chain(&c.t);
        if all.clone().any(|v| !v.is_finite()) {
            return Err(Error::invalid(format!(
                "KRT: camera {:?} has a value that is not finite",
                c.name
            )));
        }
        let _ = writeln!(out, "{}", c.name);
        for r in &c.k {
            row(&mut out, r);
        }
        row(&mut out, &c.dist);
        for (r, t) in c.r.iter().zip(&c.t) {
            row(&mut out, &[r[0], r[1], r[2], *t]);
        }
        out.push('\n');
    }
    Ok(out)
}

/// Writes rig cameras as a KRT file, atomically (sizes and mono flags are
/// not part of the format).
pub fn write(path: &Path, cameras: &[Camera]) -> Result<()> {
    let krt: Vec<KrtCamera> = cameras.iter().map(KrtCamera::from_camera).collect();
    let text = format(&krt)
        .map_err(|e| Error::invalid(format!("refusing to write {}: {e}", path.display())))?;
    io::write_atomic(path, text.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rig::stage;
    use std::path::PathBuf;

    fn temp_dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("travatar-krt-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    const SAMPLE: &str = "400002\n\
        7763.5 0 667.25\n\
        0 7763.5 1024.75\n\
        0 0 1\n\
        -0.1 0.05 0 0 0\n\
        0.99936 0.0002685 0.0357706 -21.75\n\
        0 0.9999718 -0.0075048 105.125\n\
        -0.0357716 0.0075 0.9993318 1203.5\n\
        \n\
        400004\n\
        7700 0 660\n\
        0 7700 1020\n\
        0 0 1\n\
        0 0 0 0\n\
        1 0 0 0\n\
        0 1 0 0\n\
        0 0 1 1000\n\
        \n";

    fn message(e: Error) -> String {
        e.to_string()
    }

    #[test]
    fn parses_a_multiface_style_file() {
        let p = Path::new("KRT");
        let cams = parse(SAMPLE, p).unwrap();
        assert_eq!(cams.len(), 2);
        assert_eq!(cams[0].name, "400002");
        assert_eq!(cams[0].k[0], [7763.5, 0.0, 667.25]);
        assert_eq!(cams[0].dist, [-0.1, 0.05, 0.0, 0.0, 0.0]);
        assert_eq!(cams[0].t, [-21.75, 105.125, 1203.5]);
        assert_eq!(cams[1].r[2], [0.0, 0.0, 1.0]);
        // Seven printed digits are not quite a rotation: the conversion fixes it.
        let rig_cams = to_cameras(&cams, |_| Some((1334, 2048))).unwrap();
        let r = rows_to_mat(rig_cams[0].r);
        assert!(orthonormality_error(rows_to_mat(cams[0].r)) > 1e-8);
        assert!(orthonormality_error(r) < 1e-12);
        assert!(
            (rows_to_mat(cams[0].r) - r)
                .to_cols_array()
                .iter()
                .all(|v| v.abs() < 1e-6)
        );
        assert_eq!(rig_cams[1].r, cams[1].r, "an exact rotation is kept");
        assert_eq!((rig_cams[0].width, rig_cams[0].height), (1334, 2048));
    }

    #[test]
    fn tolerates_crlf_whitespace_and_trailing_blank_lines() {
        let p = Path::new("KRT");
        let messy: String = SAMPLE
            .lines()
            .map(|l| format!("  {l} \t\r\n"))
            .collect::<String>()
            + "\r\n\r\n  \n";
        assert_eq!(parse(&messy, p).unwrap(), parse(SAMPLE, p).unwrap());
        let no_final_blank = SAMPLE.trim_end();
        assert_eq!(parse(no_final_blank, p).unwrap().len(), 2);
        let bom = format!("\u{feff}{SAMPLE}");
        assert_eq!(parse(&bom, p).unwrap().len(), 2);
    }

    #[test]
    fn stage_cameras_round_trip_exactly_through_a_file() {
        let rig = stage::lightstage();
        let dir = temp_dir("roundtrip");
        let path = dir.join("KRT");
        write(&path, &rig.cameras).unwrap();
        let krt = read(&path).unwrap();
        let mut back = to_cameras(&krt, |n| rig.camera(n).map(|c| (c.width, c.height))).unwrap();
        for (b, c) in back.iter_mut().zip(&rig.cameras) {
            b.mono = c.mono;
        }
        assert_eq!(back, rig.cameras);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn awkward_numbers_round_trip_exactly() {
        let c = KrtCamera {
            name: "400007".into(),
            k: [
                [1.0 / 3.0, 1e-300, 5e-324],
                [-0.0, 1e22, 123456789.12345679],
                [f64::MAX, f64::MIN_POSITIVE, 1.0],
            ],
            dist: [0.1 + 0.2, -1e-7, 2.5e-17, -0.3, 7.0],
            r: [
                [0.1, 0.2, 0.3],
                [1e15, -1e-15, 0.7],
                [std::f64::consts::PI, std::f64::consts::E, -2.0],
            ],
            t: [-1.5e-10, 1e100, 42.0],
        };
        let text = format(std::slice::from_ref(&c)).unwrap();
        let back = parse(&text, Path::new("KRT")).unwrap();
        assert_eq!(back.len(), 1);
        let bits = |c: &KrtCamera| -> Vec<u64> {
            let mut v: Vec<f64> = c.k.iter().flatten().copied().collect();
            v.extend(c.dist);
            v.extend(c.r.iter().flatten());
            v.extend(c.t);
            v.into_iter().map(f64::to_bits).collect()
        };
        assert_eq!(bits(&back[0]), bits(&c));
    }

    #[test]
    fn a_missing_row_names_the_file_and_line() {
        // Drop row 2 of K of the first camera: the distortion row lands in row 3.
        let text: String = SAMPLE
            .lines()
            .enumerate()
            .filter(|&(i, _)| i != 2)
            .map(|(_, l)| format!("{l}\n"))
            .collect();
        let m = message(parse(&text, Path::new("/data/KRT")).unwrap_err());
        assert_eq!(
            m,
            "/data/KRT: KRT: line 4: camera \"400002\": expected 3 numbers in row 3 of K, got 5"
        );
        // A missing [R|t] row: the blank line comes too early.
        let text: String = SAMPLE
            .lines()
            .enumerate()
            .filter(|&(i, _)| i != 7)
            .map(|(_, l)| format!("{l}\n"))
            .collect();
        let m = message(parse(&text, Path::new("KRT")).unwrap_err());
        assert!(
            m.contains(
                "line 8: camera \"400002\": expected row 3 of [R|t] (4 numbers), got a blank line"
            ),
            "{m}"
        );
    }

    #[test]
    fn bad_files_are_errors_that_say_where() {
        let p = Path::new("some/KRT");
        let check = |text: &str, want: &str| {
            let m = message(parse(text, p).unwrap_err());
            assert!(m.starts_with("some/KRT: KRT: "), "{m}");
            assert!(m.contains(want), "{m:?} should contain {want:?}");
        };
        // Truncated in the middle of a camera.
        let truncated: String = SAMPLE.lines().take(6).map(|l| format!("{l}\n")).collect();
        check(
            &truncated,
            "line 7: camera \"400002\": the file ends where row 2 of [R|t] (4 numbers) was expected",
        );
        check(
            &SAMPLE.replace("0 7763.5 1024.75", "0 7763.5 x"),
            "line 3: camera \"400002\": row 2 of K: \"x\" is not a number",
        );
        check(
            &SAMPLE.replace("0 7763.5 1024.75", "0 7763.5"),
            "line 3: camera \"400002\": expected 3 numbers in row 2 of K, got 2",
        );
        check(
            &SAMPLE.replace("0 7763.5 1024.75", "0 nan 1"),
            "\"nan\" is not a finite number",
        );
        check(
            &SAMPLE.replace("-0.1 0.05 0 0 0", "-0.1 0.05 0"),
            "line 5: camera \"400002\": expected 4 or 5 numbers in the distortion row",
        );
        check(
            &SAMPLE.replace("400004", "400002"),
            "line 10: camera \"400002\" appears twice (first at line 1)",
        );
        check(
            &SAMPLE.replace("400004", "400 004"),
            "line 10: expected a camera name (one word), got 2 words",
        );
        // An extra row: the next "name" is a row of numbers.
        check(
            &SAMPLE.replace("1203.5\n", "1203.5\n0 0 0 1\n"),
            "line 9: expected a camera name (one word), got 4 words",
        );
        check("", "the file has no cameras");
        check("\n \r\n", "the file has no cameras");
        let m = message(read(Path::new("/nonexistent/KRT")).unwrap_err());
        assert!(m.starts_with("/nonexistent/KRT: "), "{m}");
    }

    #[test]
    fn conversion_needs_sizes_and_valid_cameras() {
        let cams = parse(SAMPLE, Path::new("KRT")).unwrap();
        let m =
            message(to_cameras(&cams, |n| (n == "400002").then_some((1334, 2048))).unwrap_err());
        assert_eq!(m, "KRT camera \"400004\": no image size given");
        let bad = parse(
            &SAMPLE.replace("0 0 1 1000", "0 0 2 1000"),
            Path::new("KRT"),
        )
        .unwrap();
        let m = message(to_cameras(&bad, |_| Some((1334, 2048))).unwrap_err());
        assert!(
            m.contains("\"400004\"") && m.contains("not a rotation"),
            "{m}"
        );
    }

    #[test]
    fn writing_refuses_names_the_format_cannot_hold() {
        let mut c = KrtCamera::from_camera(&stage::cameras()[0]);
        c.name = "front left".into();
        assert!(format(&[c.clone()]).is_err());
        c.name = "../../../victim".into();
        let m = message(format(&[c]).unwrap_err());
        assert!(m.contains("\"../../../victim\""), "{m}");
    }

    #[test]
    fn camera_names_that_are_not_one_path_component_are_refused() {
        let p = Path::new("some/KRT");
        for bad in ["../../../victim", "..", "a/b", "/abs", "a\\b"] {
            let m = message(parse(&SAMPLE.replace("400004", bad), p).unwrap_err());
            assert!(
                m.starts_with("some/KRT: KRT: line 10: camera name: ")
                    && m.contains(&format!("{bad:?}"))
                    && m.contains("cannot be used as a file or folder name"),
                "{m}"
            );
        }
    }
}
