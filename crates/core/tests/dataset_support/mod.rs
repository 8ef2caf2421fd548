//! A small generated dataset for the dataset tests.

#![allow(dead_code, reason = "each test file uses part of it")]

use std::path::{Path, PathBuf};
use travatar_core::dataset::{
    Backgrounds, Blendshapes, DatasetMeta, DatasetWriter, FrameRecord, HeadPose, Lighting,
    RgbLight, TestFrameRecord,
};
use travatar_core::imageio::LinearImage;
use travatar_core::rig::{Light, Rig, stage};

/// A fresh, empty temporary folder.
pub fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("travatar-ds-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The stage with 5 lights and 3 small cameras (the last monochrome).
pub fn small_rig() -> Rig {
    let lights = (0..5)
        .map(|i| Light {
            id: i,
            position: [1800.0 * (i as f64 - 2.0) / 3.0, 1000.0, -800.0],
        })
        .collect();
    let mut rig = Rig {
        version: 1,
        units: "mm".into(),
        lights,
        cameras: stage::cameras(),
    };
    rig.cameras.truncate(3);
    for (i, c) in rig.cameras.iter_mut().enumerate() {
        c.width = 6 + i as u32;
        c.height = 4;
        c.mono = i == 2;
    }
    rig
}

/// A deterministic test image for `camera` at `frame` (values in [0, 0.9]).
pub fn image_for(rig: &Rig, camera: usize, frame: u64) -> LinearImage {
    let c = &rig.cameras[camera];
    let ch = if c.mono { 1 } else { 3 };
    let n = (c.width * c.height) as usize * ch;
    let data = (0..n)
        .map(|i| ((i as u64 * 7 + frame * 13 + camera as u64 * 3) % 10) as f32 * 0.1)
        .collect();
    LinearImage::new(c.width, c.height, ch as u8, data).unwrap()
}

/// Frame indices of the generated dataset (with a gap: frame 3 dropped).
pub const FRAMES: [u64; 4] = [0, 1, 2, 4];

/// Light vector of frame `index` for `n` lights.
pub fn light_for(index: u64, n: usize) -> Vec<f32> {
    (0..n)
        .map(|j| {
            if j as u64 == index % n as u64 {
                1.0
            } else {
                0.05
            }
        })
        .collect()
}

/// Writes a complete dataset into `dir`: 4 frames, per-frame backgrounds,
/// 2 test frames, blendshapes and a template, 16-bit PNG with gains.
pub fn write_small(dir: &Path) -> Rig {
    let rig = small_rig();
    let mut meta = DatasetMeta::new("test");
    meta.backgrounds = Backgrounds::PerFrame;
    meta.gain.insert(rig.cameras[0].name.clone(), 0.5);
    meta.gain.insert(rig.cameras[1].name.clone(), 1.0);
    meta.gain.insert(rig.cameras[2].name.clone(), 1.0);
    let mut w = DatasetWriter::create(dir, &rig, meta).unwrap();
    let n = rig.n_lights();
    for &f in &FRAMES {
        w.write_frame(FrameRecord {
            index: f,
            time: f as f64 / 20.0,
            segment: if f < 2 {
                "neutral".into()
            } else {
                "smile".into()
            },
            light: light_for(f, n),
            head_pose: Some(HeadPose {
                r: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
                t: [0.0, 10.0 * f as f64, 0.0],
            }),
        })
        .unwrap();
        for ci in 0..rig.cameras.len() {
            let name = &rig.cameras[ci].name;
            w.write_image(name, f, &image_for(&rig, ci, f)).unwrap();
            w.write_background(name, f, &image_for(&rig, ci, 100 + f))
                .unwrap();
        }
    }
    for t in 0..2u64 {
        w.write_test_frame(TestFrameRecord {
            index: t,
            segment: "neutral".into(),
            env: "forest".into(),
            light: RgbLight {
                r: vec![0.1; n],
                g: vec![0.2; n],
                b: vec![0.3; n],
            },
            head_pose: None,
            blendshapes: None,
        })
        .unwrap();
        for ci in 0..rig.cameras.len() {
            let name = &rig.cameras[ci].name;
            w.write_test_image(name, t, &image_for(&rig, ci, 200 + t))
                .unwrap();
            w.write_test_background(name, t, &image_for(&rig, ci, 300 + t))
                .unwrap();
        }
    }
    w.set_blendshapes(Blendshapes {
        names: vec!["jawOpen".into(), "eyeBlinkLeft".into()],
        rows: FRAMES
            .iter()
            .map(|&f| (f, vec![f as f32 * 0.25, 0.5]))
            .collect(),
    })
    .unwrap();
    w.write_template(&travatar_core::mesh::procedural::head(6, 8))
        .unwrap();
    w.finish().unwrap();
    rig
}

/// A dataset with fixed lighting and no backgrounds, in EXR.
pub fn write_fixed_exr(dir: &Path) -> Rig {
    let rig = small_rig();
    let mut meta = DatasetMeta::new("test");
    meta.lighting = Lighting::Fixed;
    meta.image_format = travatar_core::imageio::ImageFormat::ExrHalf;
    let mut w = DatasetWriter::create(dir, &rig, meta).unwrap();
    for f in 0..3u64 {
        w.write_frame(FrameRecord {
            index: f,
            time: f as f64,
            segment: "s".into(),
            light: vec![1.0; rig.n_lights()],
            head_pose: None,
        })
        .unwrap();
        for ci in 0..rig.cameras.len() {
            w.write_image(&rig.cameras[ci].name, f, &image_for(&rig, ci, f))
                .unwrap();
        }
    }
    w.finish().unwrap();
    rig
}
