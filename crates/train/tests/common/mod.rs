//! A tiny synthetic dataset for the trainer's tests: the core's demo head
//! (primitives on the procedural head mesh) rendered by the reference marcher
//! from six 32 x 24 cameras, lit linearly by a 16-light rig (each frame's
//! colour is the head's albedo times `w . l`), per-frame background plates,
//! and two environment-lit test frames.

#![allow(
    dead_code,
    reason = "each test binary uses only part of the shared harness"
)]

use std::path::{Path, PathBuf};

use glam::DVec3;
use travatar_core::dataset::{
    Backgrounds, DatasetMeta, DatasetWriter, FrameRecord, HeadPose, RgbLight, TestFrameRecord,
};
use travatar_core::imageio::LinearImage;
use travatar_core::raymarch::{self, Background, look_at};
use travatar_core::rig::stage::fibonacci_sphere;
use travatar_core::rig::{Light, Rig};
use travatar_core::scene::demo_head;

pub const N_LIGHTS: usize = 16;

pub fn rig(n_lights: usize, width: u32, height: u32) -> Rig {
    let lights = fibonacci_sphere(n_lights)
        .into_iter()
        .enumerate()
        .map(|(i, d)| Light {
            id: i as u32,
            position: (d * 1800.0).to_array(),
        })
        .collect();
    let focal = 3.2 * width.min(height) as f64;
    let mut cameras = Vec::new();
    for (i, az) in [-60.0f64, -30.0, 0.0, 30.0, 60.0].iter().enumerate() {
        let a = az.to_radians();
        let eye = DVec3::new(1000.0 * a.sin(), 0.0, 1000.0 * a.cos());
        cameras.push(look_at(
            &format!("cam{i}"),
            width,
            height,
            focal,
            eye,
            DVec3::ZERO,
            DVec3::Y,
        ));
    }
    cameras.push(look_at(
        "cam5",
        width,
        height,
        focal,
        DVec3::new(0.0, 600.0, 800.0),
        DVec3::ZERO,
        DVec3::Y,
    ));
    Rig {
        version: 1,
        units: "mm".into(),
        lights,
        cameras,
    }
}

fn weights(n: usize) -> Vec<f32> {
    (0..n)
        .map(|j| 0.2 + 0.8 * ((j * 7 % n) as f32 / n as f32))
        .collect()
}

fn light(f: usize, n: usize) -> Vec<f32> {
    (0..n)
        .map(|j| if (j + f).is_multiple_of(3) { 1.0 } else { 0.15 })
        .collect()
}

/// Writes the dataset: `frames` frames, optional test frames.
pub fn make_dataset(dir: &Path, frames: usize, n_lights: usize, test: bool) -> PathBuf {
    make_dataset_with(dir, frames, n_lights, test, false)
}

/// [`make_dataset`], with a `blendshapes.csv` when `blendshapes` (three
/// ARKit columns, `jawOpen`, `eyeBlinkLeft`, `mouthSmileRight`, varying with
/// the frame, and one non-ARKit column).
pub fn make_dataset_with(
    dir: &Path,
    frames: usize,
    n_lights: usize,
    test: bool,
    blendshapes: bool,
) -> PathBuf {
    make_dataset_full(dir, frames, n_lights, test, blendshapes, false)
}

/// The head pose of frame `f` of a posed dataset: a turn of `f` degrees
/// about +y and `f` mm along +x.
pub fn pose_of_frame(f: usize) -> HeadPose {
    let a = (f as f64).to_radians();
    HeadPose {
        r: [
            [a.cos(), 0.0, a.sin()],
            [0.0, 1.0, 0.0],
            [-a.sin(), 0.0, a.cos()],
        ],
        t: [f as f64, 0.0, 0.0],
    }
}

/// [`make_dataset_with`]; when `posed`, also a `template.glb` (the
/// procedural head) and a head pose on every frame and test frame
/// ([`pose_of_frame`]; the images do not move with it).
pub fn make_dataset_full(
    dir: &Path,
    frames: usize,
    n_lights: usize,
    test: bool,
    blendshapes: bool,
    posed: bool,
) -> PathBuf {
    let rig = rig(n_lights, 32, 24);
    let mut meta = DatasetMeta::new("synthetic");
    meta.backgrounds = Backgrounds::PerFrame;
    meta.provenance.origin = Some("trainer test head".into());
    let mut w = DatasetWriter::create(dir, &rig, meta).unwrap();
    if posed {
        w.write_template(&travatar_core::mesh::procedural::head(12, 17))
            .unwrap();
    }
    let scene = demo_head(8, 4, 0).unwrap();
    let wt = weights(n_lights);
    let render = |scale: [f32; 3], bg: f32, cam: &travatar_core::rig::Camera| {
        let mut vox = scene.voxels.clone();
        for v in vox.chunks_mut(4) {
            for c in 0..3 {
                v[c] *= scale[c];
            }
        }
        let vol = raymarch::Volume {
            primitives: &scene.primitives,
            voxels: &vox,
            m: scene.m,
        };
        let r = raymarch::render(
            cam,
            &scene.head_pose,
            &vol,
            &Background::Color([bg; 3]),
            &scene.options(),
        )
        .unwrap();
        let img = LinearImage::new(
            cam.width,
            cam.height,
            3,
            r.image.iter().map(|v| v.min(1.0)).collect(),
        )
        .unwrap();
        let plate = LinearImage::filled(cam.width, cam.height, 3, bg).unwrap();
        (img, plate, r.alpha)
    };
    let dot =
        |l: &[f32]| l.iter().zip(&wt).map(|(a, b)| a * b).sum::<f32>() / n_lights as f32 * 2.5;
    for f in 0..frames {
        let l = light(f, n_lights);
        let s = dot(&l);
        let bg = 0.05 + 0.05 * (f % 2) as f32;
        w.write_frame(FrameRecord {
            index: f as u64,
            time: f as f64 / 30.0,
            segment: "s".into(),
            light: l,
            head_pose: posed.then(|| pose_of_frame(f)),
        })
        .unwrap();
        for cam in &rig.cameras {
            let (img, plate, _) = render([s; 3], bg, cam);
            w.write_image(&cam.name, f as u64, &img).unwrap();
            w.write_background(&cam.name, f as u64, &plate).unwrap();
        }
    }
    if blendshapes {
        let names = [
            "JawOpen",
            "eyeBlinkLeft",
            "mouthSmileRight",
            "notAnArkitName",
        ];
        w.set_blendshapes(travatar_core::dataset::Blendshapes {
            names: names.iter().map(|s| s.to_string()).collect(),
            rows: (0..frames as u64)
                .map(|f| {
                    let t = f as f32 / frames as f32;
                    (f, vec![t, 1.0 - t, (t * 6.0).sin().abs(), 0.5])
                })
                .collect(),
        })
        .unwrap();
    }
    if test {
        for t in 0..2u64 {
            let lr = light(t as usize, n_lights);
            let lg = light(t as usize + 1, n_lights);
            let lb = light(t as usize + 2, n_lights);
            let scale = [dot(&lr), dot(&lg), dot(&lb)];
            w.write_test_frame(TestFrameRecord {
                index: t,
                segment: "s".into(),
                env: if t == 0 {
                    "studio".into()
                } else {
                    "forest".into()
                },
                light: RgbLight {
                    r: lr,
                    g: lg,
                    b: lb,
                },
                head_pose: posed.then(|| pose_of_frame(3 + t as usize)),
                blendshapes: blendshapes.then(|| vec![0.25 + 0.5 * t as f32, 0.5, 0.3, 0.5]),
            })
            .unwrap();
            for cam in &rig.cameras {
                let (img, plate, alpha) = render(scale, 0.05, cam);
                w.write_test_image(&cam.name, t, &img).unwrap();
                w.write_test_background(&cam.name, t, &plate).unwrap();
                w.write_test_mask(&cam.name, t, &alpha).unwrap();
            }
        }
    }
    w.finish().unwrap();
    dir.to_path_buf()
}

pub fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("travatar-fit-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

pub fn bin() -> std::process::Command {
    std::process::Command::new(env!("CARGO_BIN_EXE_travatar-train"))
}

/// Runs `travatar-train` with `args` on one thread.
pub fn run(args: &[&str]) -> std::process::Output {
    // One thread: flex's multi-threaded kernels may sum in a different order
    // from run to run (the logged Laplacian value then differs in its last
    // bits between any two runs, resumed or not); the resume guarantee is
    // about the trainer's state and draws, which this isolates.
    bin()
        .env("RAYON_NUM_THREADS", "1")
        .args(args)
        .output()
        .unwrap()
}

/// [`run`], asserting success.
pub fn ok(args: &[&str]) -> std::process::Output {
    let out = run(args);
    assert!(
        out.status.success(),
        "travatar-train {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// [`run`], asserting failure; returns stderr.
pub fn err(args: &[&str]) -> String {
    let out = run(args);
    assert!(!out.status.success(), "travatar-train {args:?} succeeded");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// `travatar-train fit --preset tiny --quiet` on `data` into `out` for
/// `iters` iterations with `extra` arguments, asserting success.
pub fn fit(data: &Path, out: &Path, iters: u64, extra: &[&str]) -> std::process::Output {
    let it = iters.to_string();
    let mut a = vec![
        "fit",
        "--data",
        data.to_str().unwrap(),
        "--preset",
        "tiny",
        "--out",
        out.to_str().unwrap(),
        "--iters",
        &it,
        "--quiet",
    ];
    a.extend_from_slice(extra);
    ok(&a)
}

/// The arguments of a quiet tiny-preset `fit` of `data` into `out` up to
/// `iters` iterations, without previews.
pub fn fit_args<'a>(data: &'a Path, out: &'a Path, iters: &'a str) -> Vec<&'a str> {
    vec![
        "fit",
        "--data",
        data.to_str().unwrap(),
        "--preset",
        "tiny",
        "--out",
        out.to_str().unwrap(),
        "--iters",
        iters,
        "--quiet",
        "--preview-every",
        "0",
    ]
}

/// A new tiny-preset run of `data` given `flag value` is refused with an
/// error containing `want`, and leaves no run.json behind.
pub fn new_run_refused(data: &Path, name: &str, flag: &str, value: &str, want: &str) {
    let out = tmp(name);
    let mut a = fit_args(data, &out, "1");
    a.extend([flag, value]);
    let e = err(&a);
    assert!(e.contains(want), "{e}");
    assert!(!out.join("run.json").exists());
}

/// The lines of `RUN/losses.csv`, its header first.
pub fn csv_rows(run: &Path) -> Vec<String> {
    std::fs::read_to_string(run.join("losses.csv"))
        .unwrap()
        .lines()
        .map(str::to_string)
        .collect()
}

/// The run.json of the run in `run`.
pub fn run_json(run: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(run.join("run.json")).unwrap()).unwrap()
}

/// Rewrites the run.json of the run in `run` through `edit` (as a hand
/// edit, or a run written before a field existed, would leave it).
pub fn edit_run_json(
    run: &Path,
    edit: impl FnOnce(&mut serde_json::Map<String, serde_json::Value>),
) {
    let mut v = run_json(run);
    edit(v.as_object_mut().unwrap());
    std::fs::write(run.join("run.json"), serde_json::to_string(&v).unwrap()).unwrap();
}
