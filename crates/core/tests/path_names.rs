//! Names that become paths (camera names, manifest file names) are refused by
//! every reader when they are not one path component, so no file outside the
//! dataset is read or written because of a name.

mod dataset_support;

use dataset_support::*;
use travatar_core::dataset::{Dataset, DatasetMeta, DatasetWriter};
use travatar_core::rig::{Rig, krt};

const VICTIM: &str = "../../../victim";

fn assert_has(m: &str, parts: &[&str]) {
    for p in parts {
        assert!(m.contains(p), "{p:?} not in: {m}");
    }
}

#[test]
fn the_rig_reader_refuses_a_camera_named_like_a_path() {
    let dir = temp_dir("names-rig");
    let mut rig = small_rig();
    rig.cameras[1].name = VICTIM.into();
    let path = dir.join("rig.json");
    std::fs::write(&path, serde_json::to_string_pretty(&rig).unwrap()).unwrap();
    let m = Rig::load(&path).unwrap_err().to_string();
    assert_has(
        &m,
        &[
            &path.display().to_string(),
            "cameras[1].name",
            "\"../../../victim\"",
            "cannot be used as a file or folder name",
        ],
    );
    // The writer refuses such a rig before touching its folder.
    let out = dir.join("out");
    let Err(e) = DatasetWriter::create(&out, &rig, DatasetMeta::new("test")) else {
        panic!("the writer accepted the rig");
    };
    assert_has(&e.to_string(), &["cameras[1].name", "\"../../../victim\""]);
    assert!(!out.exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_rig_that_is_a_json_array_says_what_the_top_level_must_be() {
    let dir = temp_dir("names-array");
    let path = dir.join("rig.json");
    std::fs::write(&path, "[{\"name\": \"400002\"}]").unwrap();
    let m = Rig::load(&path).unwrap_err().to_string();
    assert_has(
        &m,
        &[
            &path.display().to_string(),
            "expected an object with \"version\", \"units\", \"lights\" and \"cameras\"",
            "got an array",
        ],
    );
    assert!(!m.contains("expected a string"), "{m}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_dataset_reader_refuses_path_names_in_the_rig_and_manifest() {
    let dir = temp_dir("names-dataset");
    let rig = write_small(&dir);
    let good = rig.cameras[0].name.clone();
    let rig_path = dir.join("rig.json");
    let original_rig = std::fs::read_to_string(&rig_path).unwrap();
    std::fs::write(
        &rig_path,
        original_rig.replace(&format!("\"{good}\""), &format!("\"{VICTIM}\"")),
    )
    .unwrap();
    let m = Dataset::open(&dir).unwrap_err().to_string();
    assert_has(
        &m,
        &[
            &rig_path.display().to_string(),
            "cameras[0].name",
            "\"../../../victim\"",
        ],
    );
    std::fs::write(&rig_path, &original_rig).unwrap();
    Dataset::open(&dir).unwrap();

    // File names the manifest gives are path components too.
    let manifest = dir.join("dataset.json");
    let original = std::fs::read_to_string(&manifest).unwrap();
    for field in ["template", "blendshapes"] {
        let mut v: serde_json::Value = serde_json::from_str(&original).unwrap();
        v[field] = serde_json::Value::from("../../../etc/passwd");
        std::fs::write(&manifest, serde_json::to_string_pretty(&v).unwrap()).unwrap();
        let m = Dataset::open(&dir).unwrap_err().to_string();
        assert_has(
            &m,
            &[
                &manifest.display().to_string(),
                &format!("{field}: \"../../../etc/passwd\""),
            ],
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_krt_camera_named_like_a_path_is_refused() {
    let dir = temp_dir("names-krt");
    let path = dir.join("KRT");
    krt::write(&path, &small_rig().cameras).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    let first = small_rig().cameras[0].name.clone();
    std::fs::write(&path, text.replacen(&first, VICTIM, 1)).unwrap();
    let m = krt::read(&path).unwrap_err().to_string();
    assert_has(
        &m,
        &[
            &path.display().to_string(),
            "line 1: camera name",
            "\"../../../victim\"",
        ],
    );
    // And a KRT with such a name cannot be written.
    let mut cams = small_rig().cameras;
    cams[0].name = VICTIM.into();
    let out = dir.join("KRT2");
    assert!(krt::write(&out, &cams).is_err());
    assert!(!out.exists());
    std::fs::remove_dir_all(&dir).unwrap();
}
