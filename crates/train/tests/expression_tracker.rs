//! `travatar-train expression --source tracker`: the face tracker reads the
//! capture's frontal camera (here a photo of a face, `tests/data/face`, as
//! the captured images), the neutral face is the capture's `neutral`
//! segment, a frame without a face is left out and counted, the MLP is
//! fitted on what the tracker read, and the exported package records that
//! the tracker should drive it. A capture in which no face can be read is
//! refused with the camera named.

mod common;

use std::path::{Path, PathBuf};

use common::{err, fit, make_dataset, ok, tmp};
use glam::DVec3;
use travatar_core::dataset::{Backgrounds, Dataset, DatasetMeta, DatasetWriter, FrameRecord};
use travatar_core::imageio::{LinearImage, read_srgb_png};
use travatar_core::package::{ExpressionSource, Package};
use travatar_train::expression::tracker::{read_capture, rig_region};

/// Side of the test capture's cameras.
const SIDE: u32 = 192;

fn have_runtime() -> bool {
    let ok = std::env::var_os("ORT_DYLIB_PATH").is_some_and(|p| Path::new(&p).is_file());
    if !ok {
        assert!(
            std::env::var("TRAVATAR_REQUIRE_ORT").map_or(true, |v| v != "1"),
            "ONNX Runtime is required (TRAVATAR_REQUIRE_ORT=1) but ORT_DYLIB_PATH is not a file"
        );
        eprintln!("note: skipping: ORT_DYLIB_PATH is not set");
    }
    ok
}

/// A face photo of the fixtures, linear, resampled (nearest) to `SIDE`.
fn photo(name: &str) -> LinearImage {
    photo_at(name, SIDE)
}

/// A face photo of the fixtures, linear, resampled (nearest) to `side`.
fn photo_at(name: &str, side: u32) -> LinearImage {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data/face")
        .join(name);
    let img = read_srgb_png(&p).unwrap();
    let c = img.channels as usize;
    let mut data = Vec::with_capacity((side * side) as usize * 3);
    for y in 0..side {
        for x in 0..side {
            let px = img
                .pixel(x * img.width / side, y * img.height / side)
                .unwrap();
            data.extend((0..3).map(|k| px[k.min(c - 1)]));
        }
    }
    LinearImage::new(side, side, 3, data).unwrap()
}

/// Frames 0-2 the neutral segment (the photo), then the photo turned and
/// not, with frame 7 black: 14 frames at every camera of the trainer's
/// test rig at `SIDE` pixels.
fn face_capture(dir: &Path) -> PathBuf {
    let rig = common::rig(common::N_LIGHTS, SIDE, SIDE);
    let mut meta = DatasetMeta::new("synthetic");
    meta.backgrounds = Backgrounds::PerFrame;
    meta.provenance.origin = Some("face fixtures as captured frames".into());
    let mut w = DatasetWriter::create(dir, &rig, meta).unwrap();
    let (front, turned) = (photo("astronaut.png"), photo("astronaut_turned.png"));
    let black = LinearImage::filled(SIDE, SIDE, 3, 0.0).unwrap();
    let plate = LinearImage::filled(SIDE, SIDE, 3, 0.05).unwrap();
    for f in 0..14u64 {
        let img = match f {
            7 => &black,
            0..=2 => &front,
            _ if f % 2 == 0 => &turned,
            _ => &front,
        };
        w.write_frame(FrameRecord {
            index: f,
            time: f as f64 / 30.0,
            segment: if f < 3 { "neutral" } else { "talk" }.into(),
            light: vec![0.5; common::N_LIGHTS],
            head_pose: None,
        })
        .unwrap();
        for cam in &rig.cameras {
            w.write_image(&cam.name, f, img).unwrap();
            w.write_background(&cam.name, f, &plate).unwrap();
        }
    }
    w.finish().unwrap();
    dir.to_path_buf()
}

#[test]
fn the_tracker_reads_the_capture_and_its_mlp_is_exported_for_the_tracker() {
    if !have_runtime() {
        return;
    }
    let data = face_capture(&tmp("data-face"));
    let ds = Dataset::open(&data).unwrap();
    let front = ds.rig().cameras[2].name.clone();

    // The reading: the neutral segment is the neutral face, so its frames
    // read (nearly) no expression; the black frame is lost as dark.
    let bar = indicatif::ProgressBar::hidden();
    let reading = read_capture(&ds, &front, DVec3::ZERO, 120.0, 30, &bar).unwrap();
    assert_eq!(reading.neutral, vec![0, 1, 2]);
    assert_eq!(reading.rows.len(), 13);
    assert_eq!(reading.lost.len(), 1);
    assert_eq!(reading.lost[0].0, 7);
    assert_eq!(reading.lost[0].1, travatar_face::NoFace::Dark);
    let most = |f: u64| reading.rows[&f].iter().cloned().fold(0.0f32, f32::max);
    // (The regions of the three neutral frames differ: the first comes
    // from the detector, the others from the last landmarks.)
    for f in 0..3 {
        assert!(most(f) < 0.15, "neutral frame {f} reads {}", most(f));
    }
    assert!(
        most(4) > 3.0 * most(0).max(most(1)).max(most(2)),
        "the turned photo reads {} against the neutral frames' {}",
        most(4),
        most(0)
    );

    // The CLI: fit, expression from the tracker, export.
    let run = tmp("run-face");
    fit(&data, &run, 2, &["--warmup", "0", "--preview-every", "0"]);
    let (d, r) = (data.to_str().unwrap(), run.to_str().unwrap());
    let out = ok(&[
        "expression",
        "--run",
        r,
        "--data",
        d,
        "--source",
        "tracker",
        "--camera",
        &front,
        "--steps",
        "30",
        "--hidden",
        "16",
        "--quiet",
    ]);
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["source"], "tracker");
    assert_eq!(report["tracker"]["camera"], front.as_str());
    assert_eq!(report["tracker"]["tracked_frames"], 13);
    assert_eq!(report["tracker"]["neutral_frames"], 3);
    assert_eq!(report["tracker"]["lost_frames"], 1);
    assert_eq!(
        report["train_frames"].as_u64().unwrap() + report["held_out_frames"].as_u64().unwrap(),
        13
    );
    assert!(report["matched_blendshapes"].as_u64().unwrap() >= 1);
    assert!(report["train_mse"].as_f64().unwrap().is_finite());

    let pkg = run.join("avatar.travatar");
    ok(&["export", "--run", r, "--out", pkg.to_str().unwrap()]);
    let p = Package::read(&pkg).unwrap();
    assert_eq!(
        p.manifest.expression.unwrap().source,
        ExpressionSource::Tracker
    );
}

#[test]
fn a_capture_without_a_readable_face_is_refused_with_the_camera_named() {
    if !have_runtime() {
        return;
    }
    let data = make_dataset(&tmp("data-noface"), 3, common::N_LIGHTS, false);
    let run = tmp("run-noface");
    fit(&data, &run, 1, &["--warmup", "0", "--preview-every", "0"]);
    let e = err(&[
        "expression",
        "--run",
        run.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--source",
        "tracker",
        "--quiet",
    ]);
    assert!(e.contains("the tracker read no face in camera"), "{e}");
    assert!(!e.contains("panicked"), "{e}");
    let e = err(&[
        "expression",
        "--run",
        run.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--source",
        "tracker",
        "--camera",
        "nope",
        "--quiet",
    ]);
    assert!(e.contains("--camera \"nope\" is not a camera"), "{e}");
}

#[test]
fn the_rig_region_is_the_heads_projection() {
    let rig = common::rig(common::N_LIGHTS, SIDE, SIDE);
    let cam = &rig.cameras[2];
    let centre = DVec3::ZERO;
    let roi = rig_region(cam, centre, 100.0).unwrap();
    let p = cam.project(centre).unwrap();
    assert!((roi.centre.x as f64 - p.x).abs() < 1e-3);
    assert!((roi.centre.y as f64 - p.y).abs() < 1e-3);
    // 200 mm at the camera's distance (1000 mm) with its focal length.
    let want = 200.0 * cam.k[0][0] / 1000.0;
    assert!(
        (roi.side as f64 - want).abs() < 1e-3 * want,
        "{} {want}",
        roi.side
    );
    // Behind the camera: none.
    let behind = DVec3::new(0.0, 0.0, 5000.0);
    assert!(rig_region(cam, behind, 100.0).is_none());
}

#[test]
fn a_face_too_small_for_the_detector_is_read_in_the_rigs_region() {
    if !have_runtime() {
        return;
    }
    // The 256 px photo in a 768 px frame, its face (47 px, centred at
    // (112.5, 64) of the photo: tests/data/face/reference.json) at the
    // frame's centre: the detector, which sees the frame at 128 px, finds no
    // face; the rig's region around the projected centre, 70 px (a radius
    // of 14.2 mm at 1000 mm with the camera's focal length of 2458 px), gives
    // the landmark model the face.
    const BIG: u32 = 768;
    let rig = common::rig(common::N_LIGHTS, BIG, BIG);
    let dir = tmp("data-smallface");
    let mut w = DatasetWriter::create(&dir, &rig, DatasetMeta::new("synthetic")).unwrap();
    let small = photo_at("astronaut.png", 256);
    let mut img = LinearImage::filled(BIG, BIG, 3, 0.2).unwrap();
    let (ox, oy) = (384 - 112, 384 - 64);
    for y in 0..256 {
        for x in 0..256 {
            let px = small.pixel(x, y).unwrap().to_vec();
            let i = (((y + oy) * BIG + x + ox) * 3) as usize;
            img.data[i..i + 3].copy_from_slice(&px);
        }
    }
    for f in 0..2u64 {
        w.write_frame(FrameRecord {
            index: f,
            time: f as f64 / 30.0,
            segment: "neutral".into(),
            light: vec![0.5; common::N_LIGHTS],
            head_pose: None,
        })
        .unwrap();
        for cam in &rig.cameras {
            w.write_image(&cam.name, f, &img).unwrap();
        }
    }
    w.finish().unwrap();
    let ds = Dataset::open(&dir).unwrap();
    let cam = ds.rig().cameras[2].clone();
    let bar = indicatif::ProgressBar::hidden();
    let radius = 70.0 * 1000.0 / (2.0 * cam.k[0][0]);
    let reading = read_capture(&ds, &cam.name, DVec3::ZERO, radius, 30, &bar).unwrap();
    assert_eq!(reading.rows.len(), 2, "lost: {:?}", reading.lost);
    // The first frame needs the rig; the second follows its landmarks.
    assert_eq!(reading.cropped_from_rig, 1);
}
