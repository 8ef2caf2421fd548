//! `travatar-capture import-multiface` on a small folder in Multiface's
//! layout: 2 cameras, 2 segments, 3 frames, a tiny OBJ with UVs, a KRT.

use std::path::{Path, PathBuf};
use std::process::Command;
use travatar_core::dataset::{Backgrounds, Dataset, Lighting};
use travatar_core::imageio::srgb_to_linear;
use travatar_core::rig::{krt, stage};

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("travatar-mf-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

const FRAMES: [(&str, u64); 3] = [
    ("E001_neutral", 21),
    ("E001_neutral", 24),
    ("E002_smile", 105),
];

/// A subject folder; returns the camera names.
fn make_subject(root: &Path) -> Vec<String> {
    let mut cams = stage::cameras();
    cams.truncate(2);
    krt::write(&root.join("KRT"), &cams).unwrap();
    let mut list = String::new();
    for (seg, f) in FRAMES {
        list.push_str(&format!("{seg} {f}\n"));
        for (ci, c) in cams.iter().enumerate() {
            let p = root
                .join("images")
                .join(seg)
                .join(&c.name)
                .join(format!("{f:06}.png"));
            std::fs::create_dir_all(p.parent().unwrap()).unwrap();
            let v = (f as u8).wrapping_mul(3).wrapping_add(ci as u8 * 50);
            image::RgbImage::from_pixel(4, 6, image::Rgb([v, 128, 255]))
                .save(&p)
                .unwrap();
        }
    }
    std::fs::write(root.join("frame_list.txt"), list).unwrap();
    let mesh_dir = root.join("tracked_mesh/E001_neutral");
    std::fs::create_dir_all(&mesh_dir).unwrap();
    // A quad whose vertex 1 has two UVs (a seam): 4 vertices become 5.
    std::fs::write(
        mesh_dir.join("000021.obj"),
        "# tiny\nv 0 0 0\nv 10 0 0\nv 10 10 0\nv 0 10 0\n\
         vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvt 0.5 0.5\n\
         f 1/1 2/2 3/3\nf 1/5/1 3/3/1 4/4/1\n",
    )
    .unwrap();
    std::fs::write(
        mesh_dir.join("000024_transform.txt"),
        "1 0 0 5\n0 1 0 -2\n0 0 1 30\n",
    )
    .unwrap();
    std::fs::write(
        root.join("test_cameras.txt"),
        format!("# held out\n{}\n", cams[1].name),
    )
    .unwrap();
    cams.into_iter().map(|c| c.name).collect()
}

fn import(root: &Path, out: &Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_travatar-capture"))
        .args([
            "import-multiface",
            root.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap()
}

#[test]
fn multiface_subject_becomes_a_fixed_lighting_dataset() {
    let dir = temp_dir("ok");
    let root = dir.join("m--20190529--1004--5067077--GHS");
    let names = make_subject(&root);
    let out = dir.join("dataset");
    let o = import(&root, &out);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("4 vertices split at UV seams into 5"), "{err}");

    let ds = Dataset::open(&out).unwrap();
    let m = ds.manifest();
    assert_eq!(m.lighting, Lighting::Fixed);
    assert_eq!(m.backgrounds, Backgrounds::None);
    assert_eq!(ds.rig().n_lights(), 356);
    assert!(
        m.provenance
            .notes
            .iter()
            .any(|n| n.contains("sRGB") && n.contains("linearised"))
    );
    let split = m.split.as_ref().unwrap();
    assert_eq!(
        (split.train.clone(), split.test.clone()),
        (vec![names[0].clone()], vec![names[1].clone()])
    );
    let idx: Vec<u64> = ds.frames().iter().map(|f| f.index).collect();
    assert_eq!(idx, [21, 24, 105]);
    assert_eq!(ds.frame(105).unwrap().segment, "E002_smile");
    assert!(ds.frames().iter().all(|f| f.light == vec![1.0; 356]));
    let pose = ds.frame(24).unwrap().head_pose.clone().unwrap();
    assert_eq!(pose.t, [5.0, -2.0, 30.0]);
    assert!(ds.frame(21).unwrap().head_pose.is_none());
    let cam = ds.rig().camera(&names[1]).unwrap();
    assert_eq!((cam.width, cam.height), (4, 6));

    // Linearised: sRGB 128 -> 0.2158 within 16-bit steps.
    let img = ds.image(&names[1], 24).unwrap();
    assert!(
        (img.data[1] - srgb_to_linear(128.0 / 255.0)).abs() < 1e-4,
        "{}",
        img.data[1]
    );
    assert_eq!(img.data[2], 1.0);
    let v = ((24u8 * 3) + 50) as f32 / 255.0;
    assert!((img.data[0] - srgb_to_linear(v)).abs() < 1e-4);

    let t = ds.template().unwrap().unwrap();
    assert_eq!((t.n_vertices(), t.n_triangles()), (5, 2));
    // OBJ v flipped to glTF's (u, 1 - v).
    assert_eq!((t.uvs[2].x, t.uvs[2].y), (1.0, 0.0));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_frame_missing_in_one_camera_is_dropped_and_bad_lists_named() {
    let dir = temp_dir("drop");
    let root = dir.join("subject");
    let names = make_subject(&root);
    std::fs::remove_file(root.join(format!("images/E001_neutral/{}/000024.png", names[0])))
        .unwrap();
    let out = dir.join("dataset");
    let o = import(&root, &out);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains(&format!(
            "frame 24 (frame_list.txt line 2): missing in {}",
            names[0]
        )),
        "{err}"
    );
    let ds = Dataset::open(&out).unwrap();
    assert_eq!(ds.frames().len(), 2);

    std::fs::write(root.join("frame_list.txt"), "E001 21\nE001 twenty\n").unwrap();
    let o = import(&root, &dir.join("d2"));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("frame_list.txt: line 2: expected `<segment> <frame>`"),
        "{err}"
    );
    std::fs::write(root.join("frame_list.txt"), "E001 21\nE002 21\n").unwrap();
    let err = String::from_utf8_lossy(&import(&root, &dir.join("d3")).stderr).to_string();
    assert!(
        err.contains("line 2: frame 21 is listed again (first on line 1)"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
