//! A bank of grey light vectors from a folder of environment maps, each
//! map turned to several yaws: the environments a light stage plays back
//! to simulate environment lighting (the paper's NL + ENV baseline), and
//! the lighting the NL + TS baseline's second stage is trained under.
//!
//! Every entry is the Rec. 709 luminance of the map's per-light cell means
//! ([`super::CellTable::convert`], [`super::CellMode::Sphere`]) normalised
//! to sum 1, so that a caller scales it to the total intensity it wants.
//! A white light stage can only play luminance; colour environments are
//! relit at test time one channel at a time, each channel a grey vector.

use std::path::{Path, PathBuf};

use glam::DVec3;

use super::{CellMode, EnvMap, TableCache};
use crate::{Error, Result};

/// Yaws per map of the banks that the synthetic NL + ENV capture and the
/// NL + TS second stage draw from (every 15 degrees).
pub const YAWS: usize = 24;

/// Rec. 709 luminance weights of linear R, G, B.
pub const LUMINANCE: [f32; 3] = [0.2126, 0.7152, 0.0722];

/// One bank entry.
#[derive(Clone, Debug)]
pub struct BankLight {
    /// The map's file stem.
    pub map: String,
    /// Rotation of the map about +y (degrees).
    pub yaw_deg: f64,
    /// Per light (rig order), sum 1.
    pub light: Vec<f32>,
}

/// Most rotations per map an [`EnvLightBank`] takes (one a degree).
pub const MAX_YAWS: usize = 360;

/// Grey light vectors of every map in a folder at `yaws` evenly spaced
/// rotations; see the module docs.
#[derive(Clone, Debug)]
pub struct EnvLightBank {
    entries: Vec<BankLight>,
}

impl EnvLightBank {
    /// The bank of the `.exr` / `.hdr` maps in `dir` (sorted by name), each
    /// at `yaws` rotations `k 360 / yaws` degrees, for lights at the unit
    /// `directions` (rig order). Refuses an empty folder, an unreadable
    /// map and a map that lights nothing; `yaws` is 1 to [`MAX_YAWS`].
    pub fn load_dir(dir: &Path, directions: &[DVec3], yaws: usize) -> Result<EnvLightBank> {
        if yaws == 0 {
            return Err(Error::invalid("an environment bank needs at least 1 yaw"));
        }
        if yaws > MAX_YAWS {
            return Err(Error::invalid(format!(
                "{yaws} yaws per map: more than the maximum of {MAX_YAWS} (one a degree)"
            )));
        }
        let maps = map_files(dir)?;
        let mut cache = TableCache::new();
        let mut entries = Vec::with_capacity(maps.len() * yaws);
        for path in &maps {
            let (map, _) = EnvMap::load(path)?;
            let stem = path
                .file_stem()
                .and_then(|s| s.to_str())
                .unwrap_or("map")
                .to_string();
            for k in 0..yaws {
                let yaw = 360.0 * k as f64 / yaws as f64;
                let table = cache.get(directions, map.width, map.height, CellMode::Sphere, yaw)?;
                let lv = table.convert(&map, 0.0)?;
                // In f64: the luminances of bright maps may sum past f32::MAX.
                let grey: Vec<f64> = (0..lv.len())
                    .map(|i| {
                        LUMINANCE[0] as f64 * lv.r[i] as f64
                            + LUMINANCE[1] as f64 * lv.g[i] as f64
                            + LUMINANCE[2] as f64 * lv.b[i] as f64
                    })
                    .collect();
                let sum: f64 = grey.iter().sum();
                if !(sum > 0.0 && sum.is_finite()) {
                    return Err(Error::format(
                        path,
                        format!("the map lights none of the rig's lights at yaw {yaw} degrees"),
                    ));
                }
                entries.push(BankLight {
                    map: stem.clone(),
                    yaw_deg: yaw,
                    light: grey.into_iter().map(|v| (v / sum) as f32).collect(),
                });
            }
        }
        Ok(EnvLightBank { entries })
    }

    /// Number of entries (maps x yaws).
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// True without entries (never for a loaded bank).
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// Entry `k` (maps in name order, yaws within a map).
    pub fn entry(&self, k: usize) -> &BankLight {
        &self.entries[k]
    }

    /// Entry `k`'s light scaled to sum `total`.
    pub fn scaled(&self, k: usize, total: f32) -> Vec<f32> {
        self.entries[k].light.iter().map(|v| v * total).collect()
    }

    /// The distinct map names, in bank order.
    pub fn maps(&self) -> Vec<&str> {
        let mut names: Vec<&str> = Vec::new();
        for e in &self.entries {
            if names.last() != Some(&e.map.as_str()) {
                names.push(&e.map);
            }
        }
        names
    }
}

/// The `.exr` and `.hdr` files of `dir`, sorted.
fn map_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let rd = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut maps = Vec::new();
    for entry in rd {
        let p = entry.map_err(|e| Error::io(dir, e))?.path();
        let ext = p
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        if matches!(ext.as_deref(), Some("exr" | "hdr")) {
            maps.push(p);
        }
    }
    maps.sort();
    if maps.is_empty() {
        return Err(Error::format(
            dir,
            "no environment maps (.exr or .hdr) in this folder",
        ));
    }
    Ok(maps)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dirs() -> Vec<DVec3> {
        // Six lights on the axes.
        [
            DVec3::X,
            DVec3::NEG_X,
            DVec3::Y,
            DVec3::NEG_Y,
            DVec3::Z,
            DVec3::NEG_Z,
        ]
        .to_vec()
    }

    /// A 32x16 map that is bright only near +x (phi = pi/2, the map's
    /// three-quarter column).
    fn write_map(dir: &Path, name: &str) {
        let (w, h) = (32usize, 16usize);
        let mut rgb = vec![0.01f32; w * h * 3];
        for j in 6..10 {
            for i in 22..26 {
                for c in 0..3 {
                    rgb[(j * w + i) * 3 + c] = 10.0;
                }
            }
        }
        let (map, _) = EnvMap::from_rgb(w, h, rgb, name).unwrap();
        let path = dir.join(format!("{name}.hdr"));
        write_hdr(&path, &map);
    }

    fn write_hdr(path: &Path, map: &EnvMap) {
        let pixels: Vec<image::Rgb<f32>> = map
            .rgb
            .chunks_exact(3)
            .map(|p| image::Rgb([p[0], p[1], p[2]]))
            .collect();
        let f = std::fs::File::create(path).unwrap();
        image::codecs::hdr::HdrEncoder::new(f)
            .encode(&pixels, map.width, map.height)
            .unwrap();
    }

    /// A fresh scratch folder for test `tag`.
    fn scratch(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("travatar-bank-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn entries_sum_to_one_and_turn_with_yaw() {
        let tmp = scratch("turn");
        write_map(&tmp, "b");
        write_map(&tmp, "a");
        let bank = EnvLightBank::load_dir(&tmp, &dirs(), 4).unwrap();
        assert_eq!(bank.len(), 8);
        assert_eq!(bank.maps(), vec!["a", "b"]);
        for k in 0..bank.len() {
            let s: f32 = bank.entry(k).light.iter().sum();
            assert!((s - 1.0).abs() < 1e-5, "{s}");
        }
        let brightest = |k: usize| {
            let l = &bank.entry(k).light;
            (0..l.len()).max_by(|&a, &b| l[a].total_cmp(&l[b])).unwrap()
        };
        // The bright patch is at +x unturned; turning the map by 90, 180
        // and 270 degrees moves it to three other horizontal lights.
        assert_eq!(brightest(0), 0);
        let turned: Vec<usize> = (1..4).map(brightest).collect();
        for k in &turned {
            assert!([1, 4, 5].contains(k), "{turned:?}");
        }
        assert_ne!(turned[0], turned[2]);
        let total: f32 = bank.scaled(2, 24.5).iter().sum();
        assert!((total - 24.5).abs() < 1e-3);
    }

    #[test]
    fn empty_folder_and_dark_map_are_refused() {
        let tmp = scratch("refuse");
        let e = EnvLightBank::load_dir(&tmp, &dirs(), 1).unwrap_err();
        assert!(e.to_string().contains("no environment maps"), "{e}");
        let (map, _) = EnvMap::from_rgb(8, 4, vec![0.0; 96], "dark").unwrap();
        write_hdr(&tmp.join("dark.hdr"), &map);
        let e = EnvLightBank::load_dir(&tmp, &dirs(), 1).unwrap_err();
        assert!(e.to_string().contains("lights none"), "{e}");
        assert!(e.to_string().contains("dark.hdr"), "{e}");
    }
}
