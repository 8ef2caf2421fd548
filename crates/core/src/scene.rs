//! One frame of an avatar on disk: posed primitives, their voxels, the head
//! pose and an optional background colour, in one file (`docs/scene.md`).
//!
//! ```text
//! bytes 0..8         magic "TRVSCENE"
//! bytes 8..12        u32 little-endian: length H of the JSON header in bytes
//! bytes 12..12+H     UTF-8 JSON header, padded with spaces so 12 + H is a multiple of 16
//! bytes 12+H..       n_prim * m^3 * 4 f32 little-endian voxels, [n_prim][z][y][x][rgba]
//! ```
//!
//! The header:
//! `{"version": 1, "units": "mm", "volradius": 256.0, "m": 8, "n_prim": N,
//!   "head_pose": {"R": [[..],[..],[..]], "t": [x, y, z]},
//!   "background": [r, g, b],                       // optional, linear RGB
//!   "primitives": [{"position": [..], "rotation": [[..],[..],[..]], "scale": [..]}, ..],
//!   "voxels": {"dtype": "f32le", "layout": "prim,z,y,x,rgba", "count": N*m^3*4}}`.
//! Primitive positions are model units (mm / volradius); rotations are rows of
//! the matrix whose columns are the local axes; `R`, `t` map model to world:
//! `x_world = R (volradius x_model) + t`, t in millimetres.

use crate::primitives::Primitive;
use crate::raymarch::{
    self, Background, HeadPose, MarchOptions, Rendered, Volume, look_at, try_voxels_len, voxels_len,
};
use crate::rig::Camera;
use crate::{Error, Result, io};
use glam::{DVec3, Mat3, Vec3};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The scene format version this code reads and writes.
pub const SCENE_VERSION: u32 = 1;

/// The first 8 bytes of a scene file.
pub const MAGIC: &[u8; 8] = b"TRVSCENE";

/// One frame: primitives, voxels, head pose, optional background.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// Millimetres per model unit.
    pub volradius: f32,
    /// Voxels per side.
    pub m: usize,
    /// Model -> world.
    pub head_pose: HeadPose,
    /// Linear RGB behind the avatar; `None` for black.
    pub background: Option<[f32; 3]>,
    /// Posed primitives in model space.
    pub primitives: Vec<Primitive>,
    /// `n_prim * m^3 * 4` floats, `[n_prim][z][y][x][rgba]`.
    pub voxels: Vec<f32>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct PoseJson {
    #[serde(rename = "R")]
    r: [[f32; 3]; 3],
    t: [f32; 3],
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct PrimJson {
    position: [f32; 3],
    rotation: [[f32; 3]; 3],
    scale: [f32; 3],
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct VoxelsJson {
    dtype: String,
    layout: String,
    count: usize,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Header {
    version: u32,
    units: String,
    volradius: f32,
    m: usize,
    n_prim: usize,
    head_pose: PoseJson,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    background: Option<[f32; 3]>,
    primitives: Vec<PrimJson>,
    voxels: VoxelsJson,
}

const DTYPE: &str = "f32le";
const LAYOUT: &str = "prim,z,y,x,rgba";

fn rows(m: Mat3) -> [[f32; 3]; 3] {
    let t = m.transpose();
    [
        t.x_axis.to_array(),
        t.y_axis.to_array(),
        t.z_axis.to_array(),
    ]
}

fn from_rows(r: &[[f32; 3]; 3]) -> Mat3 {
    Mat3::from_cols(Vec3::from(r[0]), Vec3::from(r[1]), Vec3::from(r[2])).transpose()
}

impl Scene {
    /// The primitives and voxels as the marcher takes them.
    pub fn volume(&self) -> Volume<'_> {
        Volume {
            primitives: &self.primitives,
            voxels: &self.voxels,
            m: self.m,
        }
    }

    /// Default marching options with this scene's volradius.
    pub fn options(&self) -> MarchOptions {
        MarchOptions {
            volradius: self.volradius,
            ..MarchOptions::default()
        }
    }

    /// The background as the marcher takes it.
    pub fn background(&self) -> Background<'static> {
        self.background.map_or(Background::Black, Background::Color)
    }

    /// Checks every field (what the marcher checks, plus the background).
    pub fn validate(&self) -> Result<()> {
        raymarch::validate(&self.head_pose, &self.volume(), &self.options())?;
        if let Some(bg) = self.background
            && !bg.iter().all(|v| v.is_finite() && *v >= 0.0)
        {
            return Err(Error::invalid(format!(
                "background: must be finite and non-negative, got {bg:?}"
            )));
        }
        Ok(())
    }

    /// Renders the scene from `camera` with the reference marcher.
    pub fn render(&self, camera: &Camera) -> Result<Rendered> {
        raymarch::render(
            camera,
            &self.head_pose,
            &self.volume(),
            &self.background(),
            &self.options(),
        )
    }

    /// The file's bytes; refuses an invalid scene.
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        self.validate()?;
        let header = Header {
            version: SCENE_VERSION,
            units: "mm".into(),
            volradius: self.volradius,
            m: self.m,
            n_prim: self.primitives.len(),
            head_pose: PoseJson {
                r: rows(self.head_pose.rotation),
                t: self.head_pose.translation.to_array(),
            },
            background: self.background,
            primitives: self
                .primitives
                .iter()
                .map(|p| PrimJson {
                    position: p.position.to_array(),
                    rotation: rows(p.rotation),
                    scale: p.scale.to_array(),
                })
                .collect(),
            voxels: VoxelsJson {
                dtype: DTYPE.into(),
                layout: LAYOUT.into(),
                count: self.voxels.len(),
            },
        };
        let mut json = serde_json::to_vec(&header).map_err(|e| Error::invalid(e.to_string()))?;
        while (12 + json.len()) % 16 != 0 {
            json.push(b' ');
        }
        let mut out = Vec::with_capacity(12 + json.len() + 4 * self.voxels.len());
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&(json.len() as u32).to_le_bytes());
        out.extend_from_slice(&json);
        for v in &self.voxels {
            out.extend_from_slice(&v.to_le_bytes());
        }
        Ok(out)
    }

    /// Parses and validates a scene file's bytes; `path` names it in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Scene> {
        let bad = |m: String| Error::format(path, m);
        if bytes.len() < 12 || &bytes[..8] != MAGIC {
            return Err(bad(
                "not a travatar scene file (no \"TRVSCENE\" magic)".into()
            ));
        }
        let h = u32::from_le_bytes(bytes[8..12].try_into().unwrap()) as usize;
        if bytes.len() - 12 < h {
            return Err(bad(format!(
                "header length {h} runs past the end of the file ({} bytes)",
                bytes.len()
            )));
        }
        let header: Header =
            serde_json::from_slice(&bytes[12..12 + h]).map_err(|e| bad(format!("header: {e}")))?;
        if header.version != SCENE_VERSION {
            return Err(bad(format!(
                "version: {} is not supported (expected {SCENE_VERSION})",
                header.version
            )));
        }
        if header.units != "mm" {
            return Err(bad(format!("units: {:?} (expected \"mm\")", header.units)));
        }
        if header.primitives.len() != header.n_prim {
            return Err(bad(format!(
                "primitives: {} entries but n_prim is {}",
                header.primitives.len(),
                header.n_prim
            )));
        }
        if header.voxels.dtype != DTYPE || header.voxels.layout != LAYOUT {
            return Err(bad(format!(
                "voxels: dtype {:?} layout {:?} (expected {DTYPE:?}, {LAYOUT:?})",
                header.voxels.dtype, header.voxels.layout
            )));
        }
        let want = try_voxels_len(header.n_prim, header.m).map_err(|e| bad(e.to_string()))?;
        if header.voxels.count != want {
            return Err(bad(format!(
                "voxels.count: {} but n_prim * m^3 * 4 = {want}",
                header.voxels.count
            )));
        }
        let data = &bytes[12 + h..];
        // `try_voxels_len` checked that the byte count `4 * want` fits.
        if data.len() != 4 * want {
            return Err(bad(format!(
                "voxel data: {} bytes after the header, expected 4 * {want} = {}",
                data.len(),
                4 * want
            )));
        }
        let voxels = data
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
            .collect();
        for (i, p) in header.primitives.iter().enumerate() {
            if p.scale.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
                return Err(bad(format!(
                    "primitives[{i}].scale: must be finite and positive, got {:?}",
                    p.scale
                )));
            }
        }
        let scene = Scene {
            volradius: header.volradius,
            m: header.m,
            head_pose: HeadPose {
                rotation: from_rows(&header.head_pose.r),
                translation: Vec3::from(header.head_pose.t),
            },
            background: header.background,
            primitives: header
                .primitives
                .iter()
                .map(|p| Primitive {
                    position: Vec3::from(p.position),
                    rotation: from_rows(&p.rotation),
                    scale: Vec3::from(p.scale),
                })
                .collect(),
            voxels,
        };
        scene.validate().map_err(|e| bad(e.to_string()))?;
        Ok(scene)
    }

    /// Loads and validates a scene file.
    pub fn load(path: &Path) -> Result<Scene> {
        Scene::from_bytes(&io::read(path)?, path)
    }

    /// Validates and writes the scene atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        let bytes = self
            .to_bytes()
            .map_err(|e| Error::invalid(format!("refusing to write {}: {e}", path.display())))?;
        io::write_atomic(path, &bytes)
    }
}

/// A head-sized test scene laid out on a mesh as the avatar's primitives are:
/// `k x k` primitives of `m^3` voxels on MVP's UV grid over the procedural
/// head mesh ([`crate::mesh::procedural::head`], 160 x 230 x 200 mm), posed by
/// [`crate::primitives::compose`] with zero deltas (MVP's scale
/// `2 floor(cbrt(k^2))`), a shell of density peaking at the surface and a
/// smooth colour pattern. Identity head pose, volradius 256 mm, grey
/// background. Deterministic in `seed` (which shifts the pattern).
pub fn demo_head(k: usize, m: usize, seed: u64) -> Result<Scene> {
    use crate::primitives::{
        DEFAULT_VOLRADIUS_MM, DposFrame, PrimitiveLayout, compose, to_model_units,
    };
    let mesh = crate::mesh::procedural::head(48, 64);
    let layout = PrimitiveLayout::new(&mesh, k)?;
    let frames = layout.mesh_frames(&to_model_units(&mesh.positions, DEFAULT_VOLRADIUS_MM))?;
    let zero = vec![Vec3::ZERO; frames.len()];
    let primitives = compose(&frames, &zero, &zero, &zero, DposFrame::Model)?;
    let phase = (seed % 1000) as f32 * 0.37;
    let mut voxels = Vec::with_capacity(voxels_len(primitives.len(), m));
    for prim in &primitives {
        let (pos, s) = (prim.position, prim.scale);
        let (t, b, n) = (
            prim.rotation.x_axis,
            prim.rotation.y_axis,
            prim.rotation.z_axis,
        );
        for zi in 0..m {
            let lz = ((zi as f32 + 0.5) / m as f32) * 2.0 - 1.0;
            let density = 40.0 * (-(lz / 0.5).powi(2)).exp();
            for yi in 0..m {
                for xi in 0..m {
                    let ly = ((yi as f32 + 0.5) / m as f32) * 2.0 - 1.0;
                    let lx = ((xi as f32 + 0.5) / m as f32) * 2.0 - 1.0;
                    let p = pos + t * (lx / s.x) + b * (ly / s.y) + n * (lz / s.z);
                    let w = 0.5 + 0.5 * (14.0 * p.x + phase).sin() * (11.0 * p.y).cos();
                    voxels.extend_from_slice(&[
                        0.55 + 0.3 * w,
                        0.35 + 0.15 * w,
                        0.25 + 0.1 * (1.0 - w),
                        density,
                    ]);
                }
            }
        }
    }
    Ok(Scene {
        volradius: DEFAULT_VOLRADIUS_MM,
        m,
        head_pose: HeadPose::IDENTITY,
        background: Some([0.1, 0.1, 0.1]),
        primitives,
        voxels,
    })
}

/// A camera 1 m in front of the demo head (on +z, looking at the origin, y up)
/// whose image holds the whole head.
pub fn demo_camera(width: u32, height: u32) -> Camera {
    let focal = 3.2 * width.min(height) as f64;
    look_at(
        "demo",
        width,
        height,
        focal,
        DVec3::new(0.0, 0.0, 1000.0),
        DVec3::ZERO,
        DVec3::Y,
    )
}

/// The sRGB transfer function of a linear value in `[0, 1]`.
pub fn linear_to_srgb(v: f32) -> f32 {
    let v = v.clamp(0.0, 1.0);
    if v <= 0.003_130_8 {
        12.92 * v
    } else {
        1.055 * v.powf(1.0 / 2.4) - 0.055
    }
}

/// Writes a linear RGB image (3 floats per pixel, row-major) as PNG,
/// atomically: 16-bit linear (values clamped to `[0, 1]`), or with `srgb`
/// an 8-bit sRGB preview.
pub fn write_png(path: &Path, width: usize, height: usize, rgb: &[f32], srgb: bool) -> Result<()> {
    if rgb.len() != 3 * width * height {
        return Err(Error::invalid(format!(
            "{}: {} floats for a {width}x{height} RGB image",
            path.display(),
            rgb.len()
        )));
    }
    let (w, h) = (width as u32, height as u32);
    let img = if srgb {
        let px = rgb
            .iter()
            .map(|&v| (linear_to_srgb(v) * 255.0).round() as u8)
            .collect();
        image::DynamicImage::ImageRgb8(image::RgbImage::from_raw(w, h, px).unwrap())
    } else {
        let px = rgb
            .iter()
            .map(|&v| (v.clamp(0.0, 1.0) * 65535.0).round() as u16)
            .collect();
        image::DynamicImage::ImageRgb16(image::ImageBuffer::from_raw(w, h, px).unwrap())
    };
    let mut bytes = std::io::Cursor::new(Vec::new());
    img.write_to(&mut bytes, image::ImageFormat::Png)
        .map_err(|e| Error::invalid(format!("{}: PNG encoding failed: {e}", path.display())))?;
    io::write_atomic(path, &bytes.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> std::path::PathBuf {
        std::env::temp_dir().join(format!("travatar-scene-{}-{name}", std::process::id()))
    }

    #[test]
    fn round_trips_and_renders_the_demo_head() {
        let mut scene = demo_head(16, 4, 3).unwrap();
        scene.head_pose = HeadPose {
            rotation: Mat3::from_rotation_y(0.3),
            translation: Vec3::new(5.0, -10.0, 20.0),
        };
        let path = tmp("a.scene");
        scene.save(&path).unwrap();
        let back = Scene::load(&path).unwrap();
        assert_eq!(back.m, 4);
        assert_eq!(back.voxels, scene.voxels);
        assert_eq!(back.background, scene.background);
        for (a, b) in back.primitives.iter().zip(&scene.primitives) {
            assert_eq!(a, b);
        }
        assert_eq!(back.head_pose, scene.head_pose);
        let img = back.render(&demo_camera(48, 48)).unwrap();
        let centre = 24 * 48 + 24;
        assert_eq!(img.alpha[centre], 1.0, "the head is opaque in the middle");
        assert_eq!(img.alpha[0], 0.0, "the corner is background");
        assert_eq!(&img.image[..3], &[0.1, 0.1, 0.1]);
        let out = tmp("a.png");
        write_png(&out, 48, 48, &img.image, false).unwrap();
        let png = image::open(&out).unwrap();
        assert!(matches!(png, image::DynamicImage::ImageRgb16(_)));
        std::fs::remove_file(&path).unwrap();
        std::fs::remove_file(&out).unwrap();
    }

    #[test]
    fn bad_files_name_the_file_and_field() {
        let scene = demo_head(4, 2, 0).unwrap();
        let bytes = scene.to_bytes().unwrap();
        let path = Path::new("frame.scene");
        let err = |b: &[u8]| Scene::from_bytes(b, path).unwrap_err().to_string();
        assert!(err(&bytes[..bytes.len() - 4]).contains("frame.scene: voxel data"));
        assert!(err(b"PNG.....").contains("magic"));
        let h = u32::from_le_bytes(bytes[8..12].try_into().unwrap()) as usize;
        let text = String::from_utf8(bytes[12..12 + h].to_vec()).unwrap();
        let with = |t: String| {
            let mut b = bytes[..8].to_vec();
            b.extend_from_slice(&(t.len() as u32).to_le_bytes());
            b.extend_from_slice(t.as_bytes());
            b.extend_from_slice(&bytes[12 + h..]);
            b
        };
        let e = err(&with(text.replacen("\"scale\":[4.0", "\"scale\":[0.0", 1)));
        assert!(e.contains("primitives[0].scale"), "{e}");
        let e = err(&with(text.replacen("\"n_prim\":16", "\"n_prim\":15", 1)));
        assert!(e.contains("n_prim"), "{e}");
        let e = err(&with(text.replacen("\"m\":2", "\"mm\":2", 1)));
        assert!(e.contains("frame.scene: header"), "{e}");
        let e = err(&with(text.replacen("\"t\":[0.0", "\"t\":[1e39", 1)));
        assert!(e.contains("frame.scene"), "{e}");
    }
}
