//! Dataset v1: the reader's errors on broken datasets name the file and the
//! line; the writer refuses what it cannot write.

mod dataset_support;

use dataset_support::*;
use std::path::Path;
use travatar_core::dataset::{Dataset, DatasetMeta, DatasetWriter, FrameRecord};
use travatar_core::imageio::{LinearImage, write_png16};

/// A fresh complete dataset in a folder named by `tag`.
fn fresh(tag: &str) -> (std::path::PathBuf, travatar_core::rig::Rig) {
    let dir = temp_dir(tag);
    let rig = write_small(&dir);
    (dir, rig)
}

fn open_err(dir: &Path) -> String {
    Dataset::open(dir).unwrap_err().to_string()
}

/// Rewrites line `n` (from 1) of `file` with `f`.
fn edit_line(file: &Path, n: usize, f: impl Fn(&str) -> String) {
    let text = std::fs::read_to_string(file).unwrap();
    let lines: Vec<String> = text
        .lines()
        .enumerate()
        .map(|(i, l)| if i + 1 == n { f(l) } else { l.to_string() })
        .collect();
    std::fs::write(file, lines.join("\n") + "\n").unwrap();
}

fn assert_has(m: &str, parts: &[&str]) {
    for p in parts {
        assert!(m.contains(p), "{p:?} not in: {m}");
    }
}

#[test]
fn missing_and_wrong_images() {
    let (dir, rig) = fresh("missing");
    let cam = &rig.cameras[1].name;
    let path = dir.join(format!("images/{cam}/000002.png"));
    std::fs::remove_file(&path).unwrap();
    let m = open_err(&dir);
    assert_has(
        &m,
        &[
            &path.display().to_string(),
            "missing",
            "frame 2",
            "frames.jsonl line 3",
        ],
    );

    // Wrong size.
    write_png16(&path, &LinearImage::filled(3, 3, 3, 0.5).unwrap(), 1.0).unwrap();
    let m = open_err(&dir);
    assert_has(&m, &[&path.display().to_string(), "image is 3x3", "is 7x4"]);

    // Wrong channels: grey where the camera is colour.
    write_png16(&path, &LinearImage::filled(7, 4, 1, 0.5).unwrap(), 1.0).unwrap();
    assert_has(&open_err(&dir), &["1 colour channel(s)", "needs 3"]);

    // 8-bit PNG where 16-bit linear is declared.
    image::RgbImage::new(7, 4).save(&path).unwrap();
    assert_has(&open_err(&dir), &["samples are U8", "png16"]);

    // Two problems: the first is named, the other counted.
    write_png16(&path, &LinearImage::filled(7, 4, 3, 0.5).unwrap(), 1.0).unwrap();
    std::fs::remove_file(dir.join(format!("images/{cam}/000004.png"))).unwrap();
    std::fs::remove_file(dir.join(format!("images/{}/000001.png", rig.cameras[2].name))).unwrap();
    let m = open_err(&dir);
    assert_has(&m, &["000004.png", "1 more image file(s)"]);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn missing_background_and_test_image() {
    let (dir, rig) = fresh("bg");
    let cam = &rig.cameras[0].name;
    let bg = dir.join(format!("backgrounds/{cam}/000001.png"));
    std::fs::remove_file(&bg).unwrap();
    assert_has(
        &open_err(&dir),
        &[&bg.display().to_string(), "missing", "frames.jsonl line 2"],
    );
    std::fs::remove_dir_all(&dir).unwrap();

    let (dir, rig) = fresh("test-img");
    let cam = &rig.cameras[2].name;
    let t = dir.join(format!("test/images/{cam}/000001.png"));
    std::fs::remove_file(&t).unwrap();
    assert_has(
        &open_err(&dir),
        &["missing", "test frame 1", "test/frames.jsonl line 2"],
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn broken_frame_records_name_the_line() {
    let (dir, _) = fresh("frames");
    let frames = dir.join("frames.jsonl");
    let original = std::fs::read_to_string(&frames).unwrap();

    edit_line(&frames, 2, |l| {
        let mut r: FrameRecord = serde_json::from_str(l).unwrap();
        r.light.pop();
        serde_json::to_string(&r).unwrap()
    });
    let m = open_err(&dir);
    assert!(
        m.ends_with("frames.jsonl: line 2: light has 4 values, the rig has 5 lights"),
        "{m}"
    );

    std::fs::write(&frames, &original).unwrap();
    edit_line(&frames, 3, |l| l.replace("\"index\":2", "\"index\":1"));
    assert_has(
        &open_err(&dir),
        &["frames.jsonl: line 3: index 1 is a duplicate"],
    );

    std::fs::write(&frames, &original).unwrap();
    edit_line(&frames, 3, |l| l.replace("\"index\":2", "\"index\":0"));
    assert_has(
        &open_err(&dir),
        &["frames.jsonl: line 3: index 0 comes after 1"],
    );

    std::fs::write(&frames, &original).unwrap();
    edit_line(&frames, 2, |l| l[..l.len() - 3].to_string());
    assert_has(
        &open_err(&dir),
        &["frames.jsonl: line 2: column", "not a valid record"],
    );

    std::fs::write(&frames, &original).unwrap();
    edit_line(&frames, 4, |l| l.replace("\"light\":[", "\"light\":[-1,"));
    assert_has(
        &open_err(&dir),
        &["frames.jsonl: line 4: light has 6 values"],
    );

    std::fs::write(&frames, &original).unwrap();
    edit_line(&frames, 1, |l| {
        l.replace("\"light\":[1.0", "\"light\":[-1.0")
    });
    assert_has(
        &open_err(&dir),
        &["frames.jsonl: line 1: light 0 has intensity -1"],
    );

    // One line fewer than the manifest says.
    let short: String = original.lines().take(3).map(|l| format!("{l}\n")).collect();
    std::fs::write(&frames, short).unwrap();
    assert_has(
        &open_err(&dir),
        &["dataset.json: frames: 4, but frames.jsonl has 3 lines"],
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn blendshape_rows_must_match_frames() {
    let (dir, _) = fresh("blend");
    let csv = dir.join("blendshapes.csv");
    let original = std::fs::read_to_string(&csv).unwrap();
    let short: String = original.lines().take(4).map(|l| format!("{l}\n")).collect();
    std::fs::write(&csv, short).unwrap();
    assert_has(
        &open_err(&dir),
        &["blendshapes.csv: 3 rows for the 4 frames"],
    );

    std::fs::write(&csv, &original).unwrap();
    edit_line(&csv, 3, |l| l.replacen('1', "9", 1));
    assert_has(
        &open_err(&dir),
        &[
            "blendshapes.csv: line 3: row for frame 9",
            "frames.jsonl line 2 is frame 1",
        ],
    );

    std::fs::write(&csv, &original).unwrap();
    edit_line(&csv, 5, |l| format!("{l},0.1"));
    assert_has(
        &open_err(&dir),
        &["blendshapes.csv: line 5: 3 weights for 2 blendshapes"],
    );

    std::fs::write(&csv, &original).unwrap();
    edit_line(&csv, 2, |l| l.replace("0.5", "x"));
    assert_has(
        &open_err(&dir),
        &["blendshapes.csv: line 2: column 3: \"x\" is not a finite number"],
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn manifest_rig_and_unfinished_datasets() {
    let (dir, _) = fresh("manifest");
    let manifest = dir.join("dataset.json");
    let original = std::fs::read_to_string(&manifest).unwrap();
    std::fs::write(
        &manifest,
        original.replace("\"version\": 1", "\"version\": 7"),
    )
    .unwrap();
    assert_has(
        &open_err(&dir),
        &["dataset.json: version 7 is not supported"],
    );
    std::fs::write(
        &manifest,
        original.replace("\"lighting\": \"varying\"", "\"lighting\": \"dim\""),
    )
    .unwrap();
    assert_has(
        &open_err(&dir),
        &["dataset.json: not a valid dataset manifest", "dim"],
    );
    std::fs::write(&manifest, &original).unwrap();
    std::fs::write(dir.join("rig.json"), "{").unwrap();
    assert_has(&open_err(&dir), &["rig.json: not a valid rig.json"]);
    std::fs::remove_dir_all(&dir).unwrap();

    // A writer that never finished leaves a folder the reader refuses.
    let dir = temp_dir("unfinished");
    let rig = small_rig();
    let w = DatasetWriter::create(&dir, &rig, DatasetMeta::new("test")).unwrap();
    drop(w);
    assert_has(&open_err(&dir), &["was not finished"]);
    let e = Dataset::open(&temp_dir("empty")).unwrap_err().to_string();
    assert_has(&e, &["not a travatar dataset: no dataset.json"]);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn writer_refuses_bad_input_and_foreign_folders() {
    let dir = temp_dir("writer");
    std::fs::write(dir.join("thesis.tex"), "precious").unwrap();
    let rig = small_rig();
    let e = DatasetWriter::create(&dir, &rig, DatasetMeta::new("t")).unwrap_err();
    assert_has(&e.to_string(), &["not empty and is not a dataset"]);
    assert_eq!(
        std::fs::read_to_string(dir.join("thesis.tex")).unwrap(),
        "precious"
    );
    std::fs::remove_dir_all(&dir).unwrap();

    // Over an earlier dataset: allowed, and its old files go.
    let dir = temp_dir("rewrite");
    write_small(&dir);
    write_fixed_exr(&dir);
    assert!(
        !dir.join("images")
            .join(&rig.cameras[0].name)
            .join("000000.png")
            .exists()
    );
    assert!(!dir.join("blendshapes.csv").exists() && !dir.join("test").exists());
    Dataset::open(&dir).unwrap();

    let mut w = DatasetWriter::create(&dir, &rig, DatasetMeta::new("t")).unwrap();
    let cam = &rig.cameras[0].name;
    let rec = |index: u64, n: usize| FrameRecord {
        index,
        time: 0.0,
        segment: "s".into(),
        light: vec![0.5; n],
        head_pose: None,
    };
    let e = w.write_frame(rec(0, 4)).unwrap_err().to_string();
    assert_has(&e, &["frame 0: light has 4 values, the rig has 5 lights"]);
    w.write_frame(rec(5, 5)).unwrap();
    assert_has(
        &w.write_frame(rec(5, 5)).unwrap_err().to_string(),
        &["duplicate"],
    );
    let e = w
        .write_image(cam, 5, &LinearImage::filled(2, 2, 3, 0.0).unwrap())
        .unwrap_err()
        .to_string();
    assert_has(&e, &["000005.png", "image is 2x2", "is 6x4 in the rig"]);
    let e = w
        .write_image("zz", 5, &LinearImage::filled(2, 2, 3, 0.0).unwrap())
        .unwrap_err()
        .to_string();
    assert_has(&e, &["no camera \"zz\""]);
    let e = w
        .write_background(cam, 5, &image_for(&rig, 0, 0))
        .unwrap_err()
        .to_string();
    assert_has(&e, &["cannot write a per-frame background"]);
    w.write_image(cam, 5, &image_for(&rig, 0, 5)).unwrap();
    let e = w.finish().unwrap_err().to_string();
    assert_has(
        &e,
        &[
            "cannot finish",
            "000005.png was not written",
            "2 image file(s)",
        ],
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn writes_are_atomic_and_leave_no_temporary_files() {
    let dir = temp_dir("atomic");
    write_small(&dir);
    write_small(&dir);
    let mut stack = vec![dir.clone()];
    let mut files = 0;
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                files += 1;
                let name = p.file_name().unwrap().to_string_lossy().to_string();
                assert!(!name.starts_with('.'), "left behind: {}", p.display());
            }
        }
    }
    // 4 frames x 3 cameras x (image + background) + 2 test x 3 x 2 + 6 others.
    assert_eq!(files, 24 + 12 + 6);
    std::fs::remove_dir_all(&dir).unwrap();
}
