//! The light-stage rig: lights and cameras, as stored in `rig.json`.
//!
//! Units are millimetres, the stage centre is the world origin, y is up, and
//! cameras are OpenCV cameras: `x_cam = R x_world + t`, x right, y down,
//! z forward. The order of [`Rig::lights`] is the order of every light vector.

pub mod krt;
pub mod stage;

use crate::{Error, Result, io};
use glam::DVec3;
use serde::{Deserialize, Serialize};
use std::collections::HashSet;
use std::path::Path;

/// The rig.json format version this code reads and writes.
pub const RIG_VERSION: u32 = 1;

/// One light unit of the stage.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Light {
    /// Identifier, unique within the rig.
    pub id: u32,
    /// Position in world millimetres.
    pub position: [f64; 3],
}

/// Largest camera width or height a rig may declare, pixels (a camera's
/// images are allocated from its size).
pub const MAX_CAMERA_SIDE: u32 = 16384;

/// One camera: OpenCV intrinsics, distortion and world-to-camera pose.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    /// Name, unique within the rig (also the image folder's name).
    pub name: String,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Intrinsic matrix `[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]` in pixels.
    #[serde(rename = "K")]
    pub k: [[f64; 3]; 3],
    /// Distortion `[k1, k2, p1, p2, k3]` (OpenCV).
    pub dist: [f64; 5],
    /// Rotation world -> camera, row major.
    #[serde(rename = "R")]
    pub r: [[f64; 3]; 3],
    /// Translation world -> camera, millimetres.
    pub t: [f64; 3],
    /// True for a monochrome camera (compared in grey).
    #[serde(default)]
    pub mono: bool,
}

/// A light stage: lights in light-vector order and cameras.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Rig {
    /// Format version ([`RIG_VERSION`]).
    pub version: u32,
    /// Length unit of positions and translations; always `"mm"`.
    pub units: String,
    /// Lights, in rig order (= light-vector order).
    pub lights: Vec<Light>,
    /// Cameras.
    pub cameras: Vec<Camera>,
}

impl Camera {
    /// The camera centre in world millimetres: `-R^T t`.
    pub fn centre(&self) -> DVec3 {
        let r = self.rotation();
        -(r.transpose() * DVec3::from(self.t))
    }

    /// The rotation world -> camera as a matrix.
    pub fn rotation(&self) -> glam::DMat3 {
        let r = &self.r;
        glam::DMat3::from_cols(
            DVec3::new(r[0][0], r[1][0], r[2][0]),
            DVec3::new(r[0][1], r[1][1], r[2][1]),
            DVec3::new(r[0][2], r[1][2], r[2][2]),
        )
    }

    /// The viewing direction (camera +z) in world coordinates.
    pub fn forward(&self) -> DVec3 {
        DVec3::from(self.r[2])
    }

    /// Projects a world point (mm) to pixel coordinates with `K` and the
    /// OpenCV distortion `[k1, k2, p1, p2, k3]`; `None` when the point is not
    /// in front of the camera. Pixel centres are at integer coordinates
    /// (OpenCV), so the image spans `[-0.5, w - 0.5] x [-0.5, h - 0.5]`.
    pub fn project(&self, x_world: DVec3) -> Option<glam::DVec2> {
        let p = self.rotation() * x_world + DVec3::from(self.t);
        if p.z <= 0.0 {
            return None;
        }
        let (x, y) = (p.x / p.z, p.y / p.z);
        let [k1, k2, p1, p2, k3] = self.dist;
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
        let k = &self.k;
        Some(glam::DVec2::new(
            k[0][0] * xd + k[0][1] * yd + k[0][2],
            k[1][1] * yd + k[1][2],
        ))
    }

    fn validate(&self, i: usize) -> std::result::Result<(), String> {
        let at = format!("cameras[{i}] ({:?})", self.name);
        if self.name.is_empty() {
            return Err(format!("cameras[{i}]: empty name"));
        }
        // The name is the image folder's name: it must stay one component.
        crate::names::check_path_component(&format!("cameras[{i}].name"), &self.name)?;
        if self.width == 0 || self.height == 0 {
            return Err(format!(
                "{at}: width and height must be positive, got {}x{}",
                self.width, self.height
            ));
        }
        if self.width > MAX_CAMERA_SIDE || self.height > MAX_CAMERA_SIDE {
            return Err(format!(
                "{at}: {}x{} pixels, past the limit of {MAX_CAMERA_SIDE} a side",
                self.width, self.height
            ));
        }
        let all = self
            .k
            .iter()
            .flatten()
            .chain(&self.dist)
            .chain(self.r.iter().flatten())
            .chain(&self.t);
        if all.clone().any(|v| !v.is_finite()) {
            return Err(format!("{at}: K, dist, R and t must be finite numbers"));
        }
        let k = &self.k;
        if !(k[0][0] > 0.0 && k[1][1] > 0.0) || k[1][0] != 0.0 || k[2] != [0.0, 0.0, 1.0] {
            return Err(format!(
                "{at}: K must be [[fx,s,cx],[0,fy,cy],[0,0,1]] with fx, fy > 0, got {k:?}"
            ));
        }
        let r = self.rotation();
        let err = (r.transpose() * r - glam::DMat3::IDENTITY)
            .to_cols_array()
            .iter()
            .fold(0.0f64, |m, v| m.max(v.abs()));
        if err > 1e-6 || r.determinant() < 0.0 {
            return Err(format!(
                "{at}: R is not a rotation (|R^T R - I| = {err:.2e}, det = {:.6})",
                r.determinant()
            ));
        }
        Ok(())
    }
}

/// What kind of JSON value `v` is, for messages ("an array", ...).
fn json_kind(v: &serde_json::Value) -> &'static str {
    match v {
        serde_json::Value::Null => "null",
        serde_json::Value::Bool(_) => "a boolean",
        serde_json::Value::Number(_) => "a number",
        serde_json::Value::String(_) => "a string",
        serde_json::Value::Array(_) => "an array",
        serde_json::Value::Object(_) => "an object",
    }
}

impl Rig {
    /// Number of lights: the length of every light vector of this rig.
    pub fn n_lights(&self) -> usize {
        self.lights.len()
    }

    /// Unit directions from the stage centre to each light, in rig order.
    pub fn light_directions(&self) -> Vec<DVec3> {
        self.lights
            .iter()
            .map(|l| DVec3::from(l.position).normalize())
            .collect()
    }

    /// The camera named `name`.
    pub fn camera(&self, name: &str) -> Option<&Camera> {
        self.cameras.iter().find(|c| c.name == name)
    }

    /// Checks every field; the message names the offending light or camera.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if self.version != RIG_VERSION {
            return Err(format!(
                "version {} is not supported (expected {RIG_VERSION})",
                self.version
            ));
        }
        if self.units != "mm" {
            return Err(format!(
                "units {:?} are not supported (expected \"mm\")",
                self.units
            ));
        }
        if self.lights.is_empty() {
            return Err("the rig has no lights".into());
        }
        let mut ids = HashSet::new();
        for (i, l) in self.lights.iter().enumerate() {
            if !ids.insert(l.id) {
                return Err(format!("lights[{i}]: duplicate light id {}", l.id));
            }
            let p = DVec3::from(l.position);
            if !p.is_finite() {
                return Err(format!(
                    "lights[{i}] (id {}): position must be finite, got {:?}",
                    l.id, l.position
                ));
            }
            if p.length() < 1e-9 {
                return Err(format!(
                    "lights[{i}] (id {}): a light at the stage centre has no direction",
                    l.id
                ));
            }
        }
        let mut names = HashSet::new();
        for (i, c) in self.cameras.iter().enumerate() {
            if !names.insert(c.name.as_str()) {
                return Err(format!("cameras[{i}]: duplicate camera name {:?}", c.name));
            }
            c.validate(i)?;
        }
        Ok(())
    }

    /// Parses and validates rig.json text; `path` is only used in messages.
    pub fn from_json(text: &str, path: &Path) -> Result<Rig> {
        let rig: Rig = serde_json::from_str(text).map_err(|e| {
            // A well-formed file of the wrong shape (an array, a string...)
            // gets a message about the top level, not about the first value.
            let top = serde_json::from_str::<serde_json::Value>(text)
                .ok()
                .filter(|v| !v.is_object());
            let message = match top {
                Some(v) => format!(
                    "not a valid rig.json: expected an object with \"version\", \"units\", \"lights\" and \"cameras\" at the top level, got {}",
                    json_kind(&v)
                ),
                None => format!("not a valid rig.json: {e}"),
            };
            Error::format(path, message)
        })?;
        rig.validate().map_err(|m| Error::format(path, m))?;
        Ok(rig)
    }

    /// Loads and validates a rig.json file.
    pub fn load(path: &Path) -> Result<Rig> {
        Rig::from_json(&io::read_to_string(path)?, path)
    }

    /// Validates and writes this rig as pretty JSON, atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        self.validate()
            .map_err(|m| Error::invalid(format!("refusing to write {}: {m}", path.display())))?;
        let mut text =
            serde_json::to_string_pretty(self).map_err(|e| Error::invalid(e.to_string()))?;
        text.push('\n');
        io::write_atomic(path, text.as_bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn temp_dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("travatar-rig-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn small_rig() -> Rig {
        let mut rig = stage::lightstage();
        rig.lights.truncate(3);
        rig.cameras.truncate(2);
        rig
    }

    fn error_of(rig: &Rig) -> String {
        let text = serde_json::to_string(rig).unwrap();
        Rig::from_json(&text, Path::new("x/rig.json"))
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn save_and_load_round_trip_exactly() {
        let dir = temp_dir("roundtrip");
        let path = dir.join("sub/rig.json");
        let mut rig = stage::lightstage();
        // Values whose shortest decimal form has 17 digits.
        rig.lights[0].position = [
            0.1 + 0.2,
            1.0 / 3.0,
            1800.0 * std::f64::consts::FRAC_1_SQRT_2,
        ];
        rig.cameras[0].dist = [1e-7, -2.5e-17, 0.1 + 0.7, 0.0, 1.0 / 7.0];
        rig.save(&path).unwrap();
        assert_eq!(Rig::load(&path).unwrap(), rig);
        // Saving again over the file gives the same bytes.
        let first = std::fs::read(&path).unwrap();
        Rig::load(&path).unwrap().save(&path).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), first);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn projection_follows_opencv() {
        let c = stage::cameras().remove(0);
        let o = c.project(DVec3::ZERO).unwrap();
        assert_eq!(o, glam::DVec2::new(c.k[0][2], c.k[1][2]));
        assert!(
            c.project(c.centre() - c.forward()).is_none(),
            "behind the camera"
        );
        let mut d = c.clone();
        d.dist = [0.1, 0.0, 0.0, 0.0, 0.0];
        let p = DVec3::new(50.0, 30.0, 0.0);
        let (a, b) = (c.project(p).unwrap(), d.project(p).unwrap());
        // Barrel/pincushion moves points radially from the principal point.
        let (ra, rb) = (a - o, b - o);
        assert!(
            rb.length() > ra.length() && ra.perp_dot(rb).abs() < 1e-6 * ra.length() * rb.length()
        );
    }

    #[test]
    fn bad_rigs_are_rejected_with_a_reason() {
        let mut rig = small_rig();
        rig.lights[2].id = rig.lights[0].id;
        assert_eq!(
            error_of(&rig),
            "x/rig.json: lights[2]: duplicate light id 0"
        );

        let mut rig = small_rig();
        rig.lights.clear();
        assert_eq!(error_of(&rig), "x/rig.json: the rig has no lights");

        let mut rig = small_rig();
        rig.cameras[1].r[0] = [2.0, 0.0, 0.0];
        let m = error_of(&rig);
        assert!(
            m.contains(&format!(
                "cameras[1] ({:?}): R is not a rotation",
                rig.cameras[1].name
            )),
            "{m}"
        );

        let mut rig = small_rig();
        let r = rig.cameras[0].r;
        rig.cameras[0].r = [r[1], r[0], r[2]];
        assert!(
            error_of(&rig).contains("R is not a rotation"),
            "a reflection is not a rotation"
        );

        let mut rig = small_rig();
        rig.cameras[1].name = rig.cameras[0].name.clone();
        assert!(error_of(&rig).contains("cameras[1]: duplicate camera name"));

        let mut rig = small_rig();
        rig.version = 2;
        assert!(error_of(&rig).contains("version 2 is not supported"));

        // Saving an invalid rig writes nothing.
        let dir = temp_dir("bad");
        let path = dir.join("rig.json");
        assert!(
            rig.save(&path)
                .unwrap_err()
                .to_string()
                .contains("refusing to write")
        );
        assert!(!path.exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn camera_names_that_are_not_one_path_component_are_refused() {
        for bad in ["../../../victim", "a/b", "..", "/abs", "x\\y", "nul\0"] {
            let mut rig = small_rig();
            rig.cameras[1].name = bad.into();
            let m = error_of(&rig);
            assert!(
                m.starts_with("x/rig.json: cameras[1].name: ")
                    && m.contains(&format!("{bad:?}"))
                    && m.contains("cannot be used as a file or folder name"),
                "{m}"
            );
            // Nor is such a rig written.
            let dir = temp_dir("badname");
            let path = dir.join("rig.json");
            assert!(rig.save(&path).is_err());
            assert!(!path.exists());
            std::fs::remove_dir_all(&dir).unwrap();
        }
    }

    #[test]
    fn cameras_past_the_size_limit_are_refused_by_name() {
        for (w, h) in [
            (100_000, 100_000),
            (u32::MAX, u32::MAX),
            (MAX_CAMERA_SIDE + 1, 1),
        ] {
            let mut rig = small_rig();
            rig.cameras[1].width = w;
            rig.cameras[1].height = h;
            let m = error_of(&rig);
            assert!(
                m.contains("cameras[1]") && m.contains(&format!("{w}x{h}")) && m.contains("16384"),
                "{m}"
            );
        }
    }

    #[test]
    fn a_top_level_that_is_not_an_object_says_what_was_expected() {
        for (text, got) in [
            ("[1, 2]", "an array"),
            ("\"rig\"", "a string"),
            ("3", "a number"),
        ] {
            let m = Rig::from_json(text, Path::new("x/rig.json"))
                .unwrap_err()
                .to_string();
            assert!(
                m.starts_with("x/rig.json: ")
                    && m.contains(
                        "expected an object with \"version\", \"units\", \"lights\" and \"cameras\""
                    )
                    && m.contains(got),
                "{m}"
            );
            assert!(!m.contains("expected a string"), "{m}");
        }
    }

    #[test]
    fn malformed_json_names_the_file() {
        let dir = temp_dir("malformed");
        let path = dir.join("rig.json");
        std::fs::write(
            &path,
            "{ \"version\": 1, \"units\": \"mm\", \"lights\": [ {\"id\": 0 ",
        )
        .unwrap();
        let m = Rig::load(&path).unwrap_err().to_string();
        assert!(
            m.starts_with(&path.display().to_string()) && m.contains("not a valid rig.json"),
            "{m}"
        );
        std::fs::write(
            &path,
            "{ \"version\": 1, \"units\": \"mm\", \"lights\": [], \"cameras\": [], \"x\": ",
        )
        .unwrap();
        assert!(
            Rig::load(&path)
                .unwrap_err()
                .to_string()
                .contains("rig.json")
        );
        let m = Rig::load(&dir.join("missing.json"))
            .unwrap_err()
            .to_string();
        assert!(m.contains("missing.json"), "{m}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
