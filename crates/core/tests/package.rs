//! The avatar package: round trips (zip and folder), and every refusal of
//! the reader with a message naming what is wrong. The ONNX bytes here are
//! placeholders (the reader does not parse them); `travatar-train`'s export
//! tests run real ones.

use std::io::Write;
use std::path::{Path, PathBuf};
use travatar_core::config::AvatarConfig;
use travatar_core::mesh::procedural;
use travatar_core::package::interface::{decoder_inputs, decoder_outputs, expression_inputs};
use travatar_core::package::*;
use travatar_core::primitives::PrimitiveLayout;
use travatar_core::rig::stage::fibonacci_sphere;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("travatar-package-test-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    let p = d.join(name);
    let _ = std::fs::remove_dir_all(&p);
    let _ = std::fs::remove_file(&p);
    p
}

fn package(with_expression: bool) -> Package {
    let mesh = procedural::head(6, 8);
    let mut config = AvatarConfig::tiny();
    config.n_mesh = mesh.n_vertices();
    let layout = PrimitiveLayout::new(&mesh, config.prim_grid()).unwrap();
    let dirs: Vec<glam::Vec3> = fibonacci_sphere(config.n_lights)
        .iter()
        .map(|d| d.as_vec3())
        .collect();
    let frames = [vec![1.0f32; config.n_lights], vec![0.05; config.n_lights]];
    let light_scale = LightScale::from_light_vectors(frames.iter().map(|f| f.as_slice())).unwrap();
    let blendshapes = vec!["jawOpen".to_string(), "smile".to_string()];
    let manifest = Manifest {
        format: FORMAT_NAME.into(),
        version: FORMAT_VERSION,
        units: Units::of(&config),
        lights: Lights::from_directions(&dirs),
        light_scale,
        decoders: OnnxFile {
            file: DECODERS_FILE.into(),
            inputs: decoder_inputs(&config),
            outputs: decoder_outputs(&config),
        },
        expression: with_expression.then(|| ExpressionFile {
            onnx: OnnxFile {
                file: EXPRESSION_FILE.into(),
                inputs: expression_inputs(blendshapes.len()),
                outputs: interface::expression_outputs(&config),
            },
            blendshapes,
            source: Default::default(),
        }),
        template: TemplateFile {
            file: TEMPLATE_FILE.into(),
            n_vertices: mesh.n_vertices(),
            n_triangles: mesh.n_triangles(),
        },
        layout,
        provenance: Provenance {
            dataset: "synthetic tiny".into(),
            iterations: 12,
            train_seconds: 3.5,
            exported_at: utc_now(),
            exporter: "test".into(),
            notes: "made by crates/core/tests/package.rs".into(),
        },
        expression_bank: vec![
            ExpressionCode::new("neutral", 0, vec![0.0; config.z_dim]),
            ExpressionCode::new("smile", 7, vec![0.5; config.z_dim]),
        ],
        config,
    };
    Package {
        manifest,
        decoders: b"\x08\x08 placeholder decoders".to_vec(),
        expression: with_expression.then(|| b"\x08\x08 placeholder expression".to_vec()),
        template: glb_bytes(&mesh).unwrap(),
    }
}

fn read_err(path: &Path) -> String {
    let e = Package::read(path).unwrap_err().to_string();
    eprintln!("refused: {e}");
    e
}

/// Rewrites one entry of a zip package (all others copied as they are).
fn rewrite_zip(path: &Path, entry: &str, new: Option<Vec<u8>>) {
    let bytes = std::fs::read(path).unwrap();
    let mut zin = zip::ZipArchive::new(std::io::Cursor::new(bytes)).unwrap();
    let mut w = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    for i in 0..zin.len() {
        let mut f = zin.by_index(i).unwrap();
        let name = f.name().to_string();
        let mut data = Vec::new();
        std::io::Read::read_to_end(&mut f, &mut data).unwrap();
        let data = if name == entry {
            match &new {
                Some(n) => n.clone(),
                None => continue,
            }
        } else {
            data
        };
        w.start_file(name, zip::write::FileOptions::default())
            .unwrap();
        w.write_all(&data).unwrap();
    }
    std::fs::write(path, w.finish().unwrap().into_inner()).unwrap();
}

fn edit_manifest(path: &Path, f: impl FnOnce(&mut serde_json::Value)) {
    let bytes = std::fs::read(path).unwrap();
    let mut zin = zip::ZipArchive::new(std::io::Cursor::new(bytes)).unwrap();
    let mut m = String::new();
    std::io::Read::read_to_string(&mut zin.by_name(MANIFEST_FILE).unwrap(), &mut m).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&m).unwrap();
    f(&mut v);
    rewrite_zip(path, MANIFEST_FILE, Some(serde_json::to_vec(&v).unwrap()));
}

#[test]
fn zip_round_trip() {
    for with_expression in [false, true] {
        let p = package(with_expression);
        let path = tmp(&format!("round-{with_expression}.travatar"));
        p.write(&path, PackageForm::Zip).unwrap();
        let back = Package::read(&path).unwrap();
        assert_eq!(back, p);
        let mesh = back.template_mesh(&path).unwrap();
        assert_eq!(mesh.n_vertices(), p.manifest.config.n_mesh);
        // Overwriting is atomic and leaves no temporary file of its own (the
        // folder is shared with tests running in parallel, so only this
        // package's temporary name counts).
        p.write(&path, PackageForm::Zip).unwrap();
        let dir = path.parent().unwrap();
        let own = format!(".{}.tmp-", path.file_name().unwrap().to_string_lossy());
        let stray: Vec<_> = std::fs::read_dir(dir)
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().starts_with(&own))
            .collect();
        assert!(stray.is_empty(), "{stray:?}");
        // The ONNX files are stored, the manifest deflated.
        let zin = std::fs::read(&path).unwrap();
        let mut zin = zip::ZipArchive::new(std::io::Cursor::new(zin)).unwrap();
        assert_eq!(
            zin.by_name(DECODERS_FILE).unwrap().compression(),
            zip::CompressionMethod::Stored
        );
        assert_eq!(
            zin.by_name(MANIFEST_FILE).unwrap().compression(),
            zip::CompressionMethod::Deflated
        );
    }
}

#[test]
fn folder_round_trip_and_replace() {
    let p = package(true);
    let path = tmp("folder.travatar");
    p.write(&path, PackageForm::Folder).unwrap();
    assert!(path.join(MANIFEST_FILE).is_file());
    assert!(path.join(EXPRESSION_FILE).is_file());
    assert_eq!(PackageForm::for_path(&path), PackageForm::Folder);
    assert_eq!(Package::read(&path).unwrap(), p);
    // A second write replaces it (without the expression model now).
    let q = package(false);
    q.write(&path, PackageForm::Folder).unwrap();
    assert!(!path.join(EXPRESSION_FILE).exists());
    assert_eq!(Package::read(&path).unwrap(), q);
    // A folder that is not a package is not overwritten.
    let other = tmp("not-a-package");
    std::fs::create_dir_all(&other).unwrap();
    std::fs::write(other.join("precious.txt"), b"x").unwrap();
    let e = p
        .write(&other, PackageForm::Folder)
        .unwrap_err()
        .to_string();
    assert!(e.contains("not a package"), "{e}");
    assert!(other.join("precious.txt").is_file());
    // Missing file in a folder package.
    std::fs::remove_file(path.join(DECODERS_FILE)).unwrap();
    let e = read_err(&path);
    assert!(e.contains("decoders.onnx is missing"), "{e}");
}

#[test]
fn refuses_light_count_mismatch() {
    let path = tmp("lights.travatar");
    package(false).write(&path, PackageForm::Zip).unwrap();
    edit_manifest(&path, |v| v["lights"]["count"] = 12.into());
    let e = read_err(&path);
    assert!(
        e.contains("lights.count = 12 but config.n_lights = 16"),
        "{e}"
    );
    assert!(e.contains("lights.directions has 16 entries"), "{e}");
    assert!(e.contains("lights.travatar"), "names the package: {e}");

    // The config says 12 lights, the tensors and directions still 16.
    package(false).write(&path, PackageForm::Zip).unwrap();
    edit_manifest(&path, |v| v["config"]["n_lights"] = 12.into());
    let e = read_err(&path);
    assert!(
        e.contains("lights.count = 16 but config.n_lights = 12"),
        "{e}"
    );
    assert!(
        e.contains("decoders.inputs[1] `light` has shape [B, 16], but the config"),
        "{e}"
    );
    assert!(e.contains("needs [B, 12]"), "{e}");

    // A direction that is not a unit vector.
    package(false).write(&path, PackageForm::Zip).unwrap();
    edit_manifest(&path, |v| {
        v["lights"]["directions"][3] = serde_json::json!([0.0, 2.0, 0.0])
    });
    let e = read_err(&path);
    assert!(e.contains("lights.directions[3]"), "{e}");
}

#[test]
fn refuses_shape_mismatches() {
    let path = tmp("shapes.travatar");
    let write = || package(true).write(&path, PackageForm::Zip).unwrap();
    write();
    edit_manifest(&path, |v| {
        v["decoders"]["outputs"][3]["shape"] = serde_json::json!(["B", 16, 64, 4])
    });
    let e = read_err(&path);
    assert!(
        e.contains("decoders.outputs[3] `rgb` has shape [B, 16, 64, 4]")
            && e.contains("needs [B, 16, 64, 3]"),
        "{e}"
    );
    write();
    edit_manifest(&path, |v| {
        v["decoders"]["inputs"][0]["name"] = "code".into()
    });
    let e = read_err(&path);
    assert!(
        e.contains(r#"decoders.inputs[0] is named "code", expected "z""#),
        "{e}"
    );
    write();
    edit_manifest(&path, |v| {
        v["expression"]["outputs"][0]["shape"] = serde_json::json!(["B", 17])
    });
    let e = read_err(&path);
    assert!(
        e.contains("expression.outputs[0] `z` has shape [B, 17]"),
        "{e}"
    );
    write();
    edit_manifest(&path, |v| v["config"]["m"] = 8.into());
    let e = read_err(&path);
    assert!(e.contains("decoders.outputs[2] `opacity`"), "{e}");
    write();
    edit_manifest(&path, |v| v["template"]["n_vertices"] = 7.into());
    let e = read_err(&path);
    assert!(
        e.contains("template.n_vertices = 7 but config.n_mesh"),
        "{e}"
    );
    write();
    edit_manifest(&path, |v| {
        v["expression_bank"][1]["z"] = serde_json::json!([1.0, 2.0])
    });
    let e = read_err(&path);
    assert!(
        e.contains(r#"expression_bank[1] ("smile/000007"): z has 2 values but config.z_dim = 16"#),
        "{e}"
    );
    write();
    edit_manifest(&path, |v| v["units"]["length"] = "m".into());
    let e = read_err(&path);
    assert!(e.contains(r#"units.length is "m""#), "{e}");
}

#[test]
fn refuses_other_versions_and_bad_json() {
    let path = tmp("version.travatar");
    package(false).write(&path, PackageForm::Zip).unwrap();
    edit_manifest(&path, |v| v["version"] = 2.into());
    let e = read_err(&path);
    assert!(
        e.contains("version 2 is not supported: this reader reads version 1"),
        "{e}"
    );
    package(false).write(&path, PackageForm::Zip).unwrap();
    edit_manifest(&path, |v| v["format"] = "something-else".into());
    assert!(read_err(&path).contains(r#"format is "something-else""#));
    package(false).write(&path, PackageForm::Zip).unwrap();
    edit_manifest(&path, |v| v["surprise"] = 1.into());
    let e = read_err(&path);
    assert!(e.contains("unknown field `surprise`"), "{e}");
    package(false).write(&path, PackageForm::Zip).unwrap();
    edit_manifest(&path, |v| {
        v.as_object_mut().unwrap().remove("light_scale");
    });
    let e = read_err(&path);
    assert!(e.contains("missing field `light_scale`"), "{e}");
    package(false).write(&path, PackageForm::Zip).unwrap();
    rewrite_zip(&path, MANIFEST_FILE, Some(b"{ not json".to_vec()));
    let e = read_err(&path);
    assert!(e.contains("manifest.json is not valid JSON"), "{e}");
}

#[test]
fn refuses_missing_files() {
    let path = tmp("missing.travatar");
    for (entry, what) in [
        (DECODERS_FILE, "decoders.onnx is missing from the package"),
        (
            EXPRESSION_FILE,
            "expression.onnx is missing from the package",
        ),
        (TEMPLATE_FILE, "template.glb is missing from the package"),
        (MANIFEST_FILE, "manifest.json is missing from the package"),
    ] {
        package(true).write(&path, PackageForm::Zip).unwrap();
        rewrite_zip(&path, entry, None);
        let e = read_err(&path);
        assert!(e.contains(what), "{entry}: {e}");
    }
    package(true).write(&path, PackageForm::Zip).unwrap();
    rewrite_zip(&path, DECODERS_FILE, Some(vec![]));
    assert!(read_err(&path).contains("decoders.onnx is empty"));
    // A template that does not match the manifest.
    package(true).write(&path, PackageForm::Zip).unwrap();
    let other = glb_bytes(&procedural::head(5, 8)).unwrap();
    rewrite_zip(&path, TEMPLATE_FILE, Some(other));
    let e = read_err(&path);
    assert!(
        e.contains("template.glb has") && e.contains("vertices but template.n_vertices"),
        "{e}"
    );
    rewrite_zip(&path, TEMPLATE_FILE, Some(b"glTF garbage".to_vec()));
    assert!(read_err(&path).contains("template.glb: not a valid glTF file"));
    let e = read_err(&tmp("nowhere.travatar"));
    assert!(e.contains("nowhere.travatar"), "{e}");
}

#[test]
fn refuses_corrupt_zip() {
    let path = tmp("corrupt.travatar");
    std::fs::write(&path, b"this is not a zip archive at all").unwrap();
    let e = read_err(&path);
    assert!(
        e.contains("corrupt.travatar") && e.contains("not a readable zip archive"),
        "{e}"
    );
    // Truncated: the central directory is gone.
    package(false).write(&path, PackageForm::Zip).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let e = read_err(&path);
    assert!(e.contains("not a readable zip archive"), "{e}");
    // A flipped byte inside the deflated manifest: the CRC fails.
    package(false).write(&path, PackageForm::Zip).unwrap();
    let mut bytes = std::fs::read(&path).unwrap();
    bytes[60] ^= 0xff;
    std::fs::write(&path, &bytes).unwrap();
    let e = read_err(&path);
    assert!(e.contains("manifest.json"), "{e}");
}

#[test]
fn writer_refuses_an_inconsistent_package() {
    let mut p = package(false);
    p.manifest.lights.count = 3;
    let e = p
        .write(&tmp("never.travatar"), PackageForm::Zip)
        .unwrap_err()
        .to_string();
    assert!(e.contains("package not written: lights.count = 3"), "{e}");
    assert!(!tmp("never.travatar").exists());
    let mut p = package(false);
    p.expression = Some(vec![1]);
    let e = p
        .write(&tmp("never.travatar"), PackageForm::Zip)
        .unwrap_err()
        .to_string();
    assert!(e.contains("no `expression` entry"), "{e}");
}

#[test]
fn check_tensors_names_the_mismatch() {
    let c = AvatarConfig::tiny();
    let declared = decoder_inputs(&c);
    let mut actual = declared.clone();
    assert!(interface::check_tensors("decoders.onnx", "input", &declared, &actual).is_ok());
    actual[1].shape[1] = DimSpec::Fixed(12);
    actual.push(TensorSpec::batched("extra", &[1]));
    let e = interface::check_tensors("decoders.onnx", "input", &declared, &actual).unwrap_err();
    assert!(
        e.contains("input `light` has shape [B, 12] in the model, the manifest declares [B, 16]"),
        "{e}"
    );
    assert!(e.contains("undeclared input `extra`"), "{e}");
    actual.remove(0);
    let e = interface::check_tensors("decoders.onnx", "input", &declared, &actual).unwrap_err();
    assert!(e.contains("the model has no input `z`"), "{e}");
}

#[test]
fn reads_a_zip_from_memory() {
    let p = package(true);
    let path = tmp("memory.travatar");
    p.write(&path, PackageForm::Zip).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let name = Path::new("avatars/memory.travatar");
    assert_eq!(Package::from_zip_bytes(name, bytes.clone()).unwrap(), p);
    // The same refusals as from a file, naming the given name.
    let e = Package::from_zip_bytes(name, bytes[..bytes.len() / 2].to_vec())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("avatars/memory.travatar") && e.contains("not a readable zip archive"),
        "{e}"
    );
    edit_manifest(&path, |m| m["lights"]["count"] = serde_json::json!(3));
    let e = Package::from_zip_bytes(name, std::fs::read(&path).unwrap())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("avatars/memory.travatar") && e.contains("lights.count"),
        "{e}"
    );
}

#[test]
fn an_expression_models_source_is_kept_and_an_older_package_without_it_means_blendshapes() {
    let mut p = package(true);
    p.manifest.expression.as_mut().unwrap().source = ExpressionSource::Tracker;
    let path = tmp("source.travatar");
    p.write(&path, PackageForm::Zip).unwrap();
    let back = Package::read(&path).unwrap();
    assert_eq!(
        back.manifest.expression.as_ref().unwrap().source,
        ExpressionSource::Tracker
    );
    edit_manifest(&path, |v| {
        let e = v["expression"].as_object_mut().unwrap();
        assert_eq!(e.remove("source"), Some(serde_json::json!("tracker")));
    });
    let back = Package::read(&path).unwrap();
    assert_eq!(
        back.manifest.expression.as_ref().unwrap().source,
        ExpressionSource::Blendshapes
    );
    edit_manifest(&path, |v| {
        v["expression"]["source"] = serde_json::json!("webcam")
    });
    let e = read_err(&path);
    assert!(e.contains("webcam") && e.contains("tracker"), "{e}");
}
