//! `travatar-capture ingest` run as a user runs it, on a generated raw
//! capture with one dropped frame.

use std::path::{Path, PathBuf};
use std::process::Command;
use travatar_core::dataset::{Dataset, Lighting};
use travatar_core::imageio::{LinearImage, write_exr, write_png16};
use travatar_core::pattern::{Frame, FrameKind, olat, write_schedule};
use travatar_core::rig::{Light, Rig, stage};

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("travatar-ingest-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A rig of 5 lights and 2 cameras of 4x3 pixels, and a 6-frame OLAT
/// schedule, saved in `dir`.
fn setup(dir: &Path) -> (Rig, PathBuf, PathBuf) {
    let mut cameras = stage::cameras();
    cameras.truncate(2);
    for c in &mut cameras {
        c.width = 4;
        c.height = 3;
    }
    let rig = Rig {
        version: 1,
        units: "mm".into(),
        lights: (0..5)
            .map(|i| Light {
                id: i,
                position: [300.0 * i as f64 - 600.0, 1000.0, -900.0],
            })
            .collect(),
        cameras,
    };
    let rig_path = dir.join("rig.json");
    rig.save(&rig_path).unwrap();
    let frames: Vec<Frame> = (0..6u64)
        .map(|i| {
            let c = i as usize % 5;
            Frame::new(i, FrameKind::Olat, Some(c), olat(5, c, 0.0).unwrap())
        })
        .collect();
    let schedule = dir.join("schedule.jsonl");
    write_schedule(&schedule, &frames).unwrap();
    (rig, rig_path, schedule)
}

fn ingest(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_travatar-capture"))
        .arg("ingest")
        .args(args)
        .output()
        .unwrap()
}

fn frame_image(frame: u64) -> LinearImage {
    LinearImage::filled(4, 3, 3, 0.1 * frame as f32).unwrap()
}

#[test]
fn ingest_drops_a_frame_missing_in_one_camera_for_all() {
    let dir = temp_dir("drop");
    let (rig, rig_path, schedule) = setup(&dir);
    let raw = dir.join("raw");
    let (a, b) = (&rig.cameras[0].name, &rig.cameras[1].name);
    for f in 0..6u64 {
        // Two naming styles; camera b misses frame 3.
        write_png16(
            &raw.join(a).join(format!("{f:06}.png")),
            &frame_image(f),
            1.0,
        )
        .unwrap();
        if f != 3 {
            write_png16(
                &raw.join(b).join(format!("cam{b}_f{f}.png")),
                &frame_image(f),
                1.0,
            )
            .unwrap();
        }
    }
    std::fs::write(raw.join(a).join("notes.txt"), "hello").unwrap();
    std::fs::create_dir_all(raw.join("999999")).unwrap();
    let out = dir.join("dataset");
    let o = ingest(&[
        raw.to_str().unwrap(),
        "--rig",
        rig_path.to_str().unwrap(),
        "--schedule",
        schedule.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains(&format!("dropped frame 3: missing in {b}")),
        "{err}"
    );
    assert!(
        err.contains("notes.txt: not a .png or .exr frame") && err.contains("999999"),
        "{err}"
    );

    let ds = Dataset::open(&out).unwrap();
    let idx: Vec<u64> = ds.frames().iter().map(|f| f.index).collect();
    assert_eq!(idx, [0, 1, 2, 4, 5]);
    assert_eq!(ds.manifest().lighting, Lighting::Varying);
    // Lights stay with their frame numbers across the gap.
    let f4 = ds.frame(4).unwrap();
    assert_eq!(f4.light, olat(5, 4, 0.0).unwrap());
    assert_eq!(f4.time, 0.2);
    for cam in [a, b] {
        let img = ds.image(cam, 5).unwrap();
        assert!((img.data[0] - 0.5).abs() < 1e-4);
    }
    assert!(
        ds.manifest()
            .provenance
            .notes
            .iter()
            .any(|n| n.contains("dropped frames") && n.contains('3'))
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn ingest_refuses_what_it_cannot_align_or_convert() {
    let dir = temp_dir("bad");
    let (rig, rig_path, schedule) = setup(&dir);
    let raw = dir.join("raw");
    let (a, b) = (&rig.cameras[0].name, &rig.cameras[1].name);
    let run = |out: &str| {
        let o = ingest(&[
            raw.to_str().unwrap(),
            "--rig",
            rig_path.to_str().unwrap(),
            "--schedule",
            schedule.to_str().unwrap(),
            "--out",
            dir.join(out).to_str().unwrap(),
        ]);
        assert!(!o.status.success());
        String::from_utf8_lossy(&o.stderr).to_string()
    };
    for f in 0..2u64 {
        write_exr(
            &raw.join(a).join(format!("{f:06}.exr")),
            &frame_image(f),
            false,
        )
        .unwrap();
    }
    let m = run("o1");
    assert!(
        m.contains(&format!("no folder for the rig's camera \"{b}\"")),
        "{m}"
    );

    for f in 0..2u64 {
        write_exr(
            &raw.join(b).join(format!("{f:06}.exr")),
            &frame_image(f),
            false,
        )
        .unwrap();
    }
    write_exr(&raw.join(b).join("000009.exr"), &frame_image(9), false).unwrap();
    let m = run("o2");
    assert!(
        m.contains("000009.exr: frame 9 is past the end of the schedule"),
        "{m}"
    );
    std::fs::remove_file(raw.join(b).join("000009.exr")).unwrap();

    write_exr(&raw.join(b).join("f1-copy.exr"), &frame_image(1), false).unwrap();
    let m = run("o3");
    assert!(m.contains("both are frame 1"), "{m}");
    std::fs::remove_file(raw.join(b).join("f1-copy.exr")).unwrap();

    // Wrong size names the source file.
    write_exr(
        &raw.join(b).join("000001.exr"),
        &LinearImage::filled(5, 3, 3, 0.0).unwrap(),
        false,
    )
    .unwrap();
    let m = run("o4");
    assert!(
        m.contains("image is 5x3") && m.contains("raw/") && m.contains("000001.exr"),
        "{m}"
    );

    // 8-bit PNGs are refused without --srgb.
    std::fs::remove_dir_all(&raw).unwrap();
    for cam in [a, b] {
        std::fs::create_dir_all(raw.join(cam)).unwrap();
        image::RgbImage::new(4, 3)
            .save(raw.join(cam).join("000000.png"))
            .unwrap();
    }
    let m = run("o5");
    assert!(
        m.contains("8-bit PNG is an sRGB preview") && m.contains("--srgb"),
        "{m}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
