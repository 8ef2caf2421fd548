//! Bad packages as assets: random bytes, a zip bomb (a file inflating past
//! its declared size), too many zip entries, random bytes as
//! `decoders.onnx`, NaN or infinite weights, graph tensors that disagree
//! with the manifest. Each fails to load with a message naming the package,
//! the file and the tensor; none needs ONNX Runtime; the good fixture loads
//! next to them and the app keeps updating.

mod common;

use bevy::asset::LoadState;
use bevy::prelude::*;
use std::io::{Cursor, Read, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;
use travatar::{AvatarAssetPlugin, AvatarPackage};

const TIMEOUT: Duration = Duration::from_secs(120);

fn fixture() -> Vec<u8> {
    std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/tiny.travatar")).unwrap()
}

fn folder() -> PathBuf {
    let d = std::env::temp_dir().join(format!("travatar-package-bad-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Reproducible noise.
fn noise(n: usize) -> Vec<u8> {
    let mut x = 0x9e37_79b9_7f4a_7c15u64;
    (0..n)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 24) as u8
        })
        .collect()
}

/// The fixture re-zipped with each file passed through `f` (deflated), and
/// `extra` files added.
fn rezip(f: impl Fn(&str, &mut Vec<u8>), extra: usize) -> Vec<u8> {
    let mut zin = zip::ZipArchive::new(Cursor::new(fixture())).unwrap();
    let mut w = zip::ZipWriter::new(Cursor::new(Vec::new()));
    for i in 0..zin.len() {
        let mut entry = zin.by_index(i).unwrap();
        let name = entry.name().to_string();
        let mut data = Vec::new();
        entry.read_to_end(&mut data).unwrap();
        f(&name, &mut data);
        w.start_file(name, zip::write::FileOptions::default())
            .unwrap();
        w.write_all(&data).unwrap();
    }
    for i in 0..extra {
        w.start_file(format!("extra-{i}"), zip::write::FileOptions::default())
            .unwrap();
    }
    w.finish().unwrap().into_inner()
}

/// Sets the uncompressed size `name`'s central directory entry declares.
fn declare_size(zip: &mut [u8], name: &str, size: u32) {
    let at = (0..zip.len() - 46)
        .find(|&i| {
            zip[i..i + 4] == [0x50, 0x4b, 0x01, 0x02] && {
                let n = u16::from_le_bytes([zip[i + 28], zip[i + 29]]) as usize;
                &zip[i + 46..i + 46 + n] == name.as_bytes()
            }
        })
        .unwrap();
    zip[at + 24..at + 28].copy_from_slice(&size.to_le_bytes());
}

/// `onnx` with the first value of initializer `tensor` set to `v` (the
/// bytes are patched in place: the protobuf keeps its layout).
fn poison(onnx: &mut [u8], tensor: &str, v: f32) {
    let model = travatar_onnx::decode(onnx).unwrap();
    let t = model
        .graph
        .unwrap()
        .initializer
        .into_iter()
        .find(|t| t.name.as_deref() == Some(tensor))
        .unwrap_or_else(|| panic!("no initializer {tensor}"));
    let raw = t.raw_data.unwrap();
    let key = &raw[..64.min(raw.len())];
    let at = onnx.windows(key.len()).position(|w| w == key).unwrap();
    onnx[at..at + 4].copy_from_slice(&v.to_le_bytes());
}

/// The name of the first float initializer of `onnx` with at least 16
/// values.
fn a_weight(onnx: &[u8]) -> String {
    let model = travatar_onnx::decode(onnx).unwrap();
    model
        .graph
        .unwrap()
        .initializer
        .into_iter()
        .find(|t| t.raw_data.as_ref().is_some_and(|r| r.len() >= 64))
        .and_then(|t| t.name)
        .unwrap()
}

#[test]
fn bad_packages_fail_to_load_and_the_app_keeps_running() {
    let dir = folder();
    let good = fixture();
    let zin = |name: &str| {
        let mut z = zip::ZipArchive::new(Cursor::new(fixture())).unwrap();
        let mut d = Vec::new();
        z.by_name(name).unwrap().read_to_end(&mut d).unwrap();
        d
    };
    let dec_weight = a_weight(&zin("decoders.onnx"));
    let expr_weight = a_weight(&zin("expression.onnx"));
    let mut bomb = rezip(
        |n, d| {
            if n == "decoders.onnx" {
                *d = vec![0; 8 << 20];
            }
        },
        0,
    );
    declare_size(&mut bomb, "decoders.onnx", 1000);
    let cases: Vec<(&str, Vec<u8>, Vec<String>)> = vec![
        ("good.travatar", good.clone(), vec![]),
        (
            "noise.travatar",
            noise(200_000),
            vec!["not a readable zip archive".into()],
        ),
        (
            "bomb.travatar",
            bomb,
            vec![
                "decoders.onnx".into(),
                "holds more than the 1000 bytes it declares".into(),
            ],
        ),
        (
            "entries.travatar",
            rezip(|_, _| {}, 61),
            vec!["65 entries".into(), "limit of 64".into()],
        ),
        (
            "onnx-noise.travatar",
            rezip(
                |n, d| {
                    if n == "decoders.onnx" {
                        *d = noise(d.len());
                    }
                },
                0,
            ),
            vec!["decoders.onnx".into(), "not an ONNX model".into()],
        ),
        (
            "nan.travatar",
            rezip(
                |n, d| {
                    if n == "decoders.onnx" {
                        poison(d, &dec_weight, f32::NAN);
                    }
                },
                0,
            ),
            vec![
                "decoders.onnx".into(),
                format!("initializer `{dec_weight}` holds NaN at index 0"),
            ],
        ),
        (
            "inf.travatar",
            rezip(
                |n, d| {
                    if n == "expression.onnx" {
                        poison(d, &expr_weight, f32::NEG_INFINITY);
                    }
                },
                0,
            ),
            vec![
                "expression.onnx".into(),
                format!("initializer `{expr_weight}` holds -inf at index 0"),
            ],
        ),
        (
            // The manifest agrees with itself on 355 lights; the graph
            // takes 356.
            "shapes.travatar",
            rezip(
                |n, d| {
                    if n == "manifest.json" {
                        let mut m: serde_json::Value = serde_json::from_slice(d).unwrap();
                        m["config"]["n_lights"] = 355.into();
                        m["lights"]["count"] = 355.into();
                        m["lights"]["directions"].as_array_mut().unwrap().pop();
                        m["decoders"]["inputs"][1]["shape"][1] = 355.into();
                        *d = serde_json::to_vec(&m).unwrap();
                    }
                },
                0,
            ),
            vec![
                "decoders.onnx".into(),
                "input `light` has shape [B, 356] in the model, the manifest declares [B, 355]"
                    .into(),
            ],
        ),
    ];
    for (name, bytes, _) in &cases {
        std::fs::write(dir.join(name), bytes).unwrap();
    }
    let mut app = App::new();
    app.add_plugins((
        MinimalPlugins,
        AssetPlugin {
            file_path: dir.to_string_lossy().into_owned(),
            ..default()
        },
        AvatarAssetPlugin::default(),
    ));
    common::finish_plugins(&mut app);
    let handles: Vec<Handle<AvatarPackage>> = {
        let server = app.world().resource::<AssetServer>();
        cases.iter().map(|(n, _, _)| server.load(*n)).collect()
    };
    let states = common::settle(&mut app, &handles, TIMEOUT);
    assert!(matches!(states[0], LoadState::Loaded), "{:?}", states[0]);
    for ((name, _, want), state) in cases.iter().zip(&states).skip(1) {
        let LoadState::Failed(e) = state else {
            panic!("{name}: expected a load failure, got {state:?}");
        };
        let e = e.to_string();
        eprintln!("{name}: {e}");
        assert!(e.contains(name), "{e}");
        for w in want {
            assert!(e.contains(w.as_str()), "{name}: expected {w:?} in {e}");
        }
    }
    // The app keeps running, and the good package is still there.
    for _ in 0..5 {
        app.update();
    }
    let models = app.world().resource::<Assets<AvatarPackage>>();
    assert_eq!(models.get(&handles[0]).unwrap().n_lights(), 356);
    let _ = std::fs::remove_dir_all(&dir);
}
