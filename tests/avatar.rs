//! Packages as assets and decoding: the loader refuses broken and
//! mismatched packages with messages that say what is wrong; the tiny
//! fixture (`tests/data/tiny.travatar`) decodes through ONNX Runtime into a
//! frame that renders headless, while a broken package next to it only
//! logs an error.
//!
//! Decoding needs ONNX Runtime (`ORT_DYLIB_PATH`): without it the tests
//! that decode print a note and pass, unless `TRAVATAR_REQUIRE_ORT=1`
//! (set by `cargo xtask test`), where they fail saying what is missing.

mod common;

use bevy::asset::LoadState;
use bevy::prelude::*;
use common::*;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;
use travatar::core::package::{MANIFEST_FILE, Package};
use travatar::{
    Avatar, AvatarAssetPlugin, AvatarPackage, AvatarPrimitives, DecodeBackend, DecodeState,
};

const FIXTURE: &str = "tests/data/tiny.travatar";
const TIMEOUT: Duration = Duration::from_secs(120);

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(FIXTURE)
}

/// A fresh folder for this test's packages.
fn folder(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("travatar-avatar-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The fixture's bytes with `manifest.json` edited by `f`.
fn with_manifest(f: impl Fn(&mut serde_json::Value)) -> Vec<u8> {
    let bytes = std::fs::read(fixture()).unwrap();
    let mut zin = zip::ZipArchive::new(std::io::Cursor::new(bytes)).unwrap();
    let mut w = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    for i in 0..zin.len() {
        let mut entry = zin.by_index(i).unwrap();
        let name = entry.name().to_string();
        let mut data = Vec::new();
        entry.read_to_end(&mut data).unwrap();
        if name == MANIFEST_FILE {
            let mut v: serde_json::Value = serde_json::from_slice(&data).unwrap();
            f(&mut v);
            data = serde_json::to_vec(&v).unwrap();
        }
        w.start_file(name, zip::write::FileOptions::default())
            .unwrap();
        w.write_all(&data).unwrap();
    }
    w.finish().unwrap().into_inner()
}

/// A manifest that agrees with itself (config, lights, tensors) on 355
/// lights, over decoders that take 356: only ONNX Runtime can tell.
fn light_count_unlike_the_decoder(m: &mut serde_json::Value) {
    m["config"]["n_lights"] = 355.into();
    m["lights"]["count"] = 355.into();
    m["lights"]["directions"].as_array_mut().unwrap().pop();
    m["decoders"]["inputs"][1]["shape"][1] = 355.into();
}

/// Writes the broken variants of the fixture into `dir`.
fn write_variants(dir: &Path) {
    let good = std::fs::read(fixture()).unwrap();
    std::fs::write(dir.join("good.travatar"), &good).unwrap();
    std::fs::write(dir.join("truncated.travatar"), &good[..good.len() / 2]).unwrap();
    std::fs::write(dir.join("not-a-zip.travatar"), b"hello").unwrap();
    std::fs::write(
        dir.join("count.travatar"),
        with_manifest(|m| m["lights"]["count"] = 300.into()),
    )
    .unwrap();
    std::fs::write(
        dir.join("decoder.travatar"),
        with_manifest(light_count_unlike_the_decoder),
    )
    .unwrap();
}

fn failure(state: &LoadState) -> String {
    match state {
        LoadState::Failed(e) => {
            let m = e.to_string();
            eprintln!("refused: {m}");
            m
        }
        other => panic!("expected a load failure, got {other:?}"),
    }
}

#[test]
fn the_fixture_is_a_valid_package() {
    let p = Package::read(&fixture()).unwrap();
    assert_eq!(p.manifest.config.n_lights, p.manifest.lights.count);
    assert!(!p.manifest.expression_bank.is_empty());
}

#[test]
fn loader_refuses_broken_and_mismatched_packages() {
    let dir = folder("loader");
    write_variants(&dir);
    let mut app = App::new();
    app.add_plugins((
        MinimalPlugins,
        AssetPlugin {
            file_path: dir.to_string_lossy().into_owned(),
            ..default()
        },
        AvatarAssetPlugin::default(),
    ));
    let names = [
        "good.travatar",
        "truncated.travatar",
        "not-a-zip.travatar",
        "count.travatar",
        "decoder.travatar",
    ];
    let handles: Vec<Handle<AvatarPackage>> = {
        let server = app.world().resource::<AssetServer>();
        names.iter().map(|n| server.load(*n)).collect()
    };
    let states = settle(&mut app, &handles, TIMEOUT);
    assert!(matches!(states[0], LoadState::Loaded), "{:?}", states[0]);
    let models = app.world().resource::<Assets<AvatarPackage>>();
    let good = models.get(&handles[0]).unwrap();
    assert_eq!(good.n_lights(), 356);
    assert_eq!(good.layout.n_prim(), good.manifest.config.n_prim);
    for k in [1, 2] {
        let e = failure(&states[k]);
        assert!(
            e.contains(names[k]) && e.contains("not a readable zip archive"),
            "{e}"
        );
    }
    let e = failure(&states[3]);
    assert!(
        e.contains("count.travatar") && e.contains("lights.count") && e.contains("300"),
        "{e}"
    );
    // The manifest agrees with itself; the decoders do not agree with it
    // (the loader reads the graph's tensors without ONNX Runtime too).
    let e = failure(&states[4]);
    assert!(
        e.contains("decoder.travatar")
            && e.contains("decoders.onnx")
            && e.contains("`light`")
            && e.contains("356")
            && e.contains("355"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The fixture rendered by `backend` next to a broken package (which only
/// logs): the picture, linear RGB.
fn fixture_picture(backend: DecodeBackend) -> Vec<f32> {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = folder(&format!("render-{backend:?}"));
    write_variants(&dir);
    let mut app = app_with_assets(Some(&dir));
    app.insert_resource(backend);
    let (w, h) = (96, 80);
    let bg = [0.1, 0.2, 0.3];
    let sink = spawn_front_camera(&mut app, w, h, bg);
    let (good, broken) = {
        let server = app.world().resource::<AssetServer>();
        (
            server.load::<AvatarPackage>("good.travatar"),
            server.load::<AvatarPackage>("decoder.travatar"),
        )
    };
    let avatar = app.world_mut().spawn(Avatar::new(good)).id();
    let other = app
        .world_mut()
        .spawn((Avatar::new(broken), Transform::from_xyz(0.3, 0.0, 0.0)))
        .id();
    finish_plugins(&mut app);
    let f = frames_when(&mut app, &[sink], TIMEOUT, |f| f.avatar_draws == 1).remove(0);
    let world = app.world_mut();
    let state = world.get::<DecodeState>(avatar).unwrap();
    assert_eq!(state.backend, Some(backend), "{:?}", state.error());
    match backend {
        DecodeBackend::Ort => {
            let frame = world.get::<AvatarPrimitives>(avatar).unwrap().0.clone();
            eprintln!(
                "decoded {} primitives, m = {}, in {:?}; bounds {:?}",
                frame.primitives().len(),
                frame.m(),
                state.last_duration,
                travatar::core::primitives::aabb_of(frame.primitives())
            );
        }
        // Nothing comes back to the main world but the report.
        _ => assert!(world.get::<AvatarPrimitives>(avatar).is_none()),
    }
    assert!(world.get::<AvatarPrimitives>(other).is_none());
    let report = world.get::<DecodeState>(other).unwrap().error();
    assert!(
        report.is_some_and(|r| r.contains("failed to load") && r.contains("355")),
        "the broken package's avatar reports {report:?}"
    );
    let rgb = f.to_linear_rgb().unwrap();
    let covered = rgb
        .chunks_exact(3)
        .filter(|p| (0..3).any(|c| (p[c] - bg[c]).abs() > 1e-3))
        .count();
    eprintln!("{backend:?}: {covered} of {} pixels show the avatar", w * h);
    assert!(
        covered > (w * h / 50) as usize,
        "the avatar covers too little"
    );
    // The app keeps running with the broken package.
    for _ in 0..5 {
        app.update();
    }
    let _ = std::fs::remove_dir_all(&dir);
    rgb
}

/// The fixture decodes and renders through ONNX Runtime and on the GPU,
/// the two pictures within the GPU decoder's bounds (mean < 0.5/255, max
/// < 4/255 on display values), while a broken package only logs.
#[test]
fn the_fixture_decodes_and_renders_on_both_backends_while_a_broken_package_only_logs() {
    if !have_runtime("the_fixture_decodes_and_renders") {
        return;
    }
    let ort = fixture_picture(DecodeBackend::Ort);
    let gpu = fixture_picture(DecodeBackend::Gpu);
    let display = |v: &[f32]| -> Vec<f32> { v.iter().map(|x| 255.0 * x.clamp(0.0, 1.0)).collect() };
    let (mean, max) = diff(&display(&gpu), &display(&ort));
    eprintln!("gpu vs ort: mean {mean:.4}/255, max {max:.3}/255");
    assert!(
        mean < 0.5 && max < 4.0,
        "gpu vs ort: mean {mean}/255, max {max}/255"
    );
}

/// The B=3 colour decode keeps each channel's own light: a red-only light
/// lights only red, a blue-only one only blue (a swap of channels between
/// the light vectors and the voxels fails here), and a decode composes
/// into voxels times the package's display gain.
#[test]
fn a_red_light_lights_only_red_and_the_display_gain_scales_the_voxels() {
    use travatar::decode::compose_frame;
    use travatar::runtime::{DecodeInput, Decoder, LightInput};
    if !have_runtime("a_red_light_lights_only_red") {
        return;
    }
    let p = Package::read(&fixture()).unwrap();
    let m = &p.manifest;
    let (n, zd) = (m.config.n_lights, m.config.z_dim);
    let decoder = Decoder::new(&p.decoders, m, 1).unwrap();
    let decode = |c: usize| {
        let mut ch = vec![vec![0.0f32; n]; 3];
        ch[c] = vec![0.1; n];
        let [r, g, b]: [Vec<f32>; 3] = ch.try_into().unwrap();
        decoder
            .run(&DecodeInput {
                z: vec![0.0; zd],
                light: LightInput::from_channels(r, g, b),
                view_dir: [0.0, 0.0, 1.0],
            })
            .unwrap()
    };
    let size = |v: &[f32], c: usize| v.iter().skip(c).step_by(3).map(|x| x.abs()).sum::<f32>();
    for lit in [0, 2] {
        let out = decode(lit);
        let sums: Vec<f32> = (0..3).map(|c| size(&out.rgb, c)).collect();
        eprintln!("light on channel {lit}: |rgb| per channel {sums:?}");
        assert!(sums[lit] > 0.0, "channel {lit} is lit: {sums:?}");
        for c in (0..3).filter(|c| *c != lit) {
            assert!(
                sums[c] <= 1e-6 * sums[lit],
                "channel {c} is dark under a light on {lit} only: {sums:?}"
            );
        }
    }
    let out = decode(0);
    let layout = &m.layout;
    let frame = |gain: f32| {
        compose_frame(
            layout,
            m.config.m,
            m.config.volradius_mm,
            gain,
            &out,
            bevy::math::Mat3::IDENTITY,
            Vec3::ZERO,
        )
        .unwrap()
    };
    let (one, two) = (frame(1.0), frame(2.0));
    for (a, b) in one
        .voxels()
        .chunks_exact(4)
        .zip(two.voxels().chunks_exact(4))
    {
        assert_eq!(b[3], a[3], "density is not scaled");
        for c in 0..3 {
            assert!((b[c] - 2.0 * a[c]).abs() <= 1e-6 * a[c].abs().max(1.0));
        }
    }
}
