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

    fn validate(&self, i: usize) -> std::result::Result<(), String> {
        let at = format!("cameras[{i}] ({:?})", self.name);
        if self.name.is_empty() {
            return Err(format!("cameras[{i}]: empty name"));
        }
        if self.width == 0 || self.height == 0 {
            return Err(format!("{at}: width and height must be positive, got {}x{}", self.width, self.height));
        }
        let all = self.k.iter().flatten().chain(&self.dist).chain(self.r.iter().flatten()).chain(&self.t);
        if all.clone().any(|v| !v.is_finite()) {
            return Err(format!("{at}: K, dist, R and t must be finite numbers"));
        }
        let k = &self.k;
        if !(k[0][0] > 0.0 && k[1][1] > 0.0) || k[1][0] != 0.0 || k[2] != [0.0, 0.0, 1.0] {
            return Err(format!("{at}: K must be [[fx,s,cx],[0,fy,cy],[0,0,1]] with fx, fy > 0, got {k:?}"));
        }
        let r = self.rotation();
        let err = (r.transpose() * r - glam::DMat3::IDENTITY).to_cols_array().iter().fold(0.0f64, |m, v| m.max(v.abs()));
        if err > 1e-6 || r.determinant() < 0.0 {
            return Err(format!("{at}: R is not a rotation (|R^T R - I| = {err:.2e}, det = {:.6})", r.determinant()));
        }
        Ok(())
    }
}

impl Rig {
    /// Number of lights: the length of every light vector of this rig.
    pub fn n_lights(&self) -> usize {
        self.lights.len()
    }

    /// Unit directions from the stage centre to each light, in rig order.
    pub fn light_directions(&self) -> Vec<DVec3> {
        self.lights.iter().map(|l| DVec3::from(l.position).normalize()).collect()
    }

    /// The camera named `name`.
    pub fn camera(&self, name: &str) -> Option<&Camera> {
        self.cameras.iter().find(|c| c.name == name)
    }

    /// Checks every field; the message names the offending light or camera.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if self.version != RIG_VERSION {
            return Err(format!("version {} is not supported (expected {RIG_VERSION})", self.version));
        }
        if self.units != "mm" {
            return Err(format!("units {:?} are not supported (expected \"mm\")", self.units));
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
                return Err(format!("lights[{i}] (id {}): position must be finite, got {:?}", l.id, l.position));
            }
            if p.length() < 1e-9 {
                return Err(format!("lights[{i}] (id {}): a light at the stage centre has no direction", l.id));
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
        let rig: Rig = serde_json::from_str(text).map_err(|e| Error::format(path, format!("not a valid rig.json: {e}")))?;
        rig.validate().map_err(|m| Error::format(path, m))?;
        Ok(rig)
    }

    /// Loads and validates a rig.json file.
    pub fn load(path: &Path) -> Result<Rig> {
        Rig::from_json(&io::read_to_string(path)?, path)
    }

    /// Validates and writes this rig as pretty JSON, atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        self.validate().map_err(|m| Error::invalid(format!("refusing to write {}: {m}", path.display())))?;
        let mut text = serde_json::to_string_pretty(self).map_err(|e| Error::invalid(e.to_string()))?;
        text.push('\n');
        io::write_atomic(path, text.as_bytes())
    }
}
