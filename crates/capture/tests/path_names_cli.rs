//! Camera and segment names that would escape their folder
//! (`../../../victim`) are refused by `ingest`, `rig --from-krt` and
//! `import-multiface`, which then write nothing outside `--out`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use travatar_core::imageio::{LinearImage, write_png16};
use travatar_core::pattern::{Frame, FrameKind, olat, write_schedule};
use travatar_core::rig::{Light, Rig, krt, stage};

const VICTIM: &str = "../../../victim";

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("travatar-names-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn capture(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_travatar-capture"))
        .args(args)
        .output()
        .unwrap()
}

/// Every file under `dir` and its bytes.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(p.clone(), std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

#[test]
fn ingest_with_a_camera_named_like_a_path_writes_nothing_outside_out() {
    let root = temp_dir("ingest");
    // RAW_DIR/../../../victim and OUT/images/../../../victim both exist
    // (with frames and a file to overwrite), so following the name would
    // read and write there.
    let raw = root.join("x/y/z/raw");
    let out = root.join("x/y/w/out");
    let mut cameras = stage::cameras();
    cameras.truncate(2);
    for c in &mut cameras {
        c.width = 4;
        c.height = 3;
    }
    cameras[1].name = VICTIM.into();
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
    let rig_path = root.join("rig.json");
    std::fs::write(&rig_path, serde_json::to_string_pretty(&rig).unwrap()).unwrap();
    let frames: Vec<Frame> = (0..3u64)
        .map(|i| {
            let c = i as usize % 5;
            Frame::new(i, FrameKind::Olat, Some(c), olat(5, c, 0.0).unwrap())
        })
        .collect();
    let schedule = root.join("schedule.jsonl");
    write_schedule(&schedule, &frames).unwrap();
    let img = LinearImage::filled(4, 3, 3, 0.25).unwrap();
    for f in 0..3u64 {
        for c in &rig.cameras {
            write_png16(&raw.join(&c.name).join(format!("{f:06}.png")), &img, 1.0).unwrap();
        }
    }
    // OUT/images/../../../victim is x/y/victim.
    let target = root.join("x/y/victim/000000.png");
    std::fs::create_dir_all(target.parent().unwrap()).unwrap();
    std::fs::write(&target, b"the user's file").unwrap();
    let before = snapshot(&root);

    let o = capture(&[
        "ingest",
        raw.to_str().unwrap(),
        "--rig",
        rig_path.to_str().unwrap(),
        "--schedule",
        schedule.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "ingest accepted the rig: {e}");
    assert!(
        e.contains(&rig_path.display().to_string())
            && e.contains("cameras[1].name")
            && e.contains("\"../../../victim\""),
        "{e}"
    );
    // Nothing was written or changed anywhere, and --out was not made.
    assert_eq!(snapshot(&root), before);
    assert!(!out.exists());
    std::fs::remove_dir_all(&root).unwrap();
}

/// A KRT of two stage cameras, the second named `name`.
fn krt_with(path: &Path, name: &str) {
    let mut cams = stage::cameras();
    cams.truncate(2);
    krt::write(path, &cams).unwrap();
    let text = std::fs::read_to_string(path).unwrap();
    std::fs::write(path, text.replacen(&cams[1].name, name, 1)).unwrap();
}

#[test]
fn rig_from_krt_refuses_a_camera_named_like_a_path() {
    let dir = temp_dir("rig");
    let krt_path = dir.join("KRT");
    krt_with(&krt_path, VICTIM);
    let out = dir.join("rig.json");
    let o = capture(&[
        "rig",
        "--out",
        out.to_str().unwrap(),
        "--from-krt",
        krt_path.to_str().unwrap(),
        "--size",
        "1334x2048",
    ]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{e}");
    assert!(
        e.contains(&krt_path.display().to_string())
            && e.contains("camera name")
            && e.contains("\"../../../victim\""),
        "{e}"
    );
    assert!(!out.exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn import_multiface_refuses_camera_and_segment_names_like_paths() {
    let dir = temp_dir("mf");
    let subject = dir.join("subject");
    std::fs::create_dir_all(&subject).unwrap();
    krt_with(&subject.join("KRT"), VICTIM);
    std::fs::write(subject.join("frame_list.txt"), "E001_neutral 21\n").unwrap();
    let out = dir.join("out");
    let run = || {
        capture(&[
            "import-multiface",
            subject.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
    };
    let o = run();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{e}");
    assert!(
        e.contains("KRT") && e.contains("camera name") && e.contains("\"../../../victim\""),
        "{e}"
    );
    assert!(!out.exists());

    // A segment of frame_list.txt is a folder name too.
    krt_with(&subject.join("KRT"), "400004");
    std::fs::write(subject.join("frame_list.txt"), "../../seg 21\n").unwrap();
    let o = run();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{e}");
    assert!(
        e.contains("frame_list.txt: line 1: segment") && e.contains("\"../../seg\""),
        "{e}"
    );
    assert!(!out.exists());
    std::fs::remove_dir_all(&dir).unwrap();
}
