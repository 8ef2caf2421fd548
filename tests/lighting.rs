//! Lighting sources to light vectors, against the package's rig (the tiny
//! fixture): constant maps in every form give uniform vectors, automatic
//! exposure hits the capture's `light_scale`, cubemaps read back as the
//! maps they were made from, and the lighting system recomputes only when
//! its inputs change. ONNX Runtime is not needed.

use bevy::math::DVec3;
use bevy::prelude::*;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use travatar::core::envmap::direction::pixel_direction;
use travatar::core::envmap::{EnvMap, LightVector};
use travatar::core::package::Package;
use travatar::error::report;
use travatar::lighting::convert::*;
use travatar::lighting::{LightingCache, SourceMap, light_vector};
use travatar::runtime::LightInput;
use travatar::{
    Avatar, AvatarAssetPlugin, AvatarDrivePlugin, AvatarLighting, AvatarLightingPlugin,
    AvatarPackage, LightSource, ResolvedLight,
};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn model() -> AvatarPackage {
    let p = Package::read(&root().join("tests/data/tiny.travatar")).unwrap();
    AvatarPackage::from_package(p, "tiny.travatar", 1).unwrap()
}

fn total(l: &LightVector) -> f64 {
    (0..3)
        .map(|c| l.channel(c).iter().map(|&v| v as f64).sum::<f64>())
        .sum::<f64>()
        / 3.0
}

fn assert_uniform(l: &LightVector, rgb: [f32; 3], tol: f32, what: &str) {
    for (c, want) in rgb.iter().enumerate() {
        for (k, v) in l.channel(c).iter().enumerate() {
            assert!(
                (v - want).abs() <= tol * want,
                "{what}: light {k} channel {c} = {v}, expected {want}"
            );
        }
    }
}

/// A lat-long Bevy image of `map` (`Rgba32Float`, on the CPU).
fn latlong_image(map: &EnvMap) -> Image {
    let data: Vec<f32> = map
        .rgb
        .chunks_exact(3)
        .flat_map(|p| [p[0], p[1], p[2], 1.0])
        .collect();
    Image::new(
        bevy::render::render_resource::Extent3d {
            width: map.width as u32,
            height: map.height as u32,
            depth_or_array_layers: 1,
        },
        bevy::render::render_resource::TextureDimension::D2,
        bytemuck::cast_slice(&data).to_vec(),
        bevy::render::render_resource::TextureFormat::Rgba32Float,
        bevy::asset::RenderAssetUsages::default(),
    )
}

#[test]
fn cube_texels_and_directions_round_trip() {
    let size = 8;
    for face in 0..CUBE_FACES {
        for j in 0..size {
            for i in 0..size {
                let d = cube_texel_direction(face, i, j, size);
                assert!((d.length() - 1.0).abs() < 1e-12);
                assert_eq!(cube_texel_of(d, size), (face, i, j));
            }
        }
    }
    // Bevy looks cubemaps up with z negated: the "+z" face shows world -z.
    let c = cube_texel_direction(4, 3, 3, 8) + cube_texel_direction(4, 4, 4, 8);
    assert!((c.normalize() - DVec3::NEG_Z).length() < 1e-12);
    let c = cube_texel_direction(2, 3, 3, 8) + cube_texel_direction(2, 4, 4, 8);
    assert!((c.normalize() - DVec3::Y).length() < 1e-12);
}

#[test]
fn a_cubemap_reads_back_as_its_map() {
    // A smooth map: radiance depends on the direction.
    let (w, h) = (64, 32);
    let rgb: Vec<f32> = (0..w * h)
        .flat_map(|p| {
            let d = pixel_direction(p % w, p / w, w, h);
            [1.0 + d.x as f32, 1.0 + d.y as f32, 1.0 + 0.5 * d.z as f32]
        })
        .collect();
    let (map, _) = EnvMap::from_rgb(w, h, rgb, "smooth").unwrap();
    let cube = equirect_to_cube(&map, 32);
    let back = image_to_envmap(&cube, "cube").unwrap();
    assert_eq!((back.width, back.height), (128, 64));
    let mut worst = 0.0f32;
    for j in 0..back.height {
        for i in 0..back.width {
            let d = pixel_direction(i, j, back.width, back.height);
            let want = [1.0 + d.x as f32, 1.0 + d.y as f32, 1.0 + 0.5 * d.z as f32];
            let p = 3 * (j * back.width + i);
            for (c, w) in want.iter().enumerate() {
                worst = worst.max((back.rgb[p + c] - w).abs());
            }
        }
    }
    // Half floats, a 32-texel face and nearest-texel read back.
    assert!(worst < 0.08, "worst difference {worst}");
}

#[test]
fn constant_sources_give_uniform_vectors() {
    let model = model();
    let mut cache = LightingCache::default();
    let rgb = [0.5f32, 0.25, 2.0];
    let (map, _) = EnvMap::from_rgb(64, 32, EnvMap::constant(64, 32, rgb).rgb, "c").unwrap();
    let plain = |source| AvatarLighting {
        auto_exposure: false,
        ..AvatarLighting::new(source)
    };
    let l = light_vector(&plain(LightSource::Uniform(rgb)), &model, None, &mut cache).unwrap();
    assert_eq!(l.len(), model.n_lights());
    assert_uniform(&l, rgb, 0.0, "uniform");
    let img = latlong_image(&map);
    let l = light_vector(
        &plain(LightSource::Equirect(Handle::default())),
        &model,
        Some(SourceMap {
            map: &image_to_envmap(&img, "lat-long image").unwrap(),
            rotation_deg: 0.0,
        }),
        &mut cache,
    )
    .unwrap();
    assert_uniform(&l, rgb, 1e-5, "lat-long image");
    let cube = equirect_to_cube(&map, 16);
    let mut rotated = plain(LightSource::CameraEnvironment);
    rotated.rotation_deg = 37.0;
    let l = light_vector(
        &rotated,
        &model,
        Some(SourceMap {
            map: &image_to_envmap(&cube, "cubemap").unwrap(),
            rotation_deg: 20.0,
        }),
        &mut cache,
    )
    .unwrap();
    assert_uniform(&l, rgb, 1e-3, "cubemap");
    // DPR SH of a constant radiance L: c0 = 2 sqrt(pi) L.
    let c0 = |v: f32| {
        let mut c = [0.0f64; 9];
        c[0] = 2.0 * std::f64::consts::PI.sqrt() * v as f64;
        c
    };
    let sh = plain(LightSource::Sh([c0(rgb[0]), c0(rgb[1]), c0(rgb[2])]));
    let l = light_vector(&sh, &model, None, &mut cache).unwrap();
    assert_uniform(&l, rgb, 1e-2, "SH");
    // Exposure: +1 EV doubles.
    let mut brighter = plain(LightSource::Uniform(rgb));
    brighter.exposure_ev = 1.0;
    let l = light_vector(&brighter, &model, None, &mut cache).unwrap();
    assert_uniform(&l, rgb.map(|v| 2.0 * v), 1e-6, "+1 EV");
    // The camera source without an image says so.
    let e = report(&light_vector(&rotated, &model, None, &mut cache).unwrap_err());
    assert!(e.contains("no Skybox"), "{e}");
    // A vector of the wrong length is refused, naming both counts.
    let short = AvatarLighting::vector(LightVector {
        r: vec![1.0; 3],
        g: vec![1.0; 3],
        b: vec![1.0; 3],
    });
    let e = report(&light_vector(&short, &model, None, &mut cache).unwrap_err());
    assert!(e.contains('3') && e.contains("356"), "{e}");
}

#[test]
fn auto_exposure_hits_the_capture_scale() {
    let model = model();
    let scale = model.manifest.light_scale;
    let mut cache = LightingCache::default();
    for name in ["studio", "sunset", "forest"] {
        let path: PathBuf = root().join(format!("assets/env/{name}.exr"));
        let mut lighting = AvatarLighting::new(LightSource::EquirectFile(path));
        let raw = light_vector(
            &AvatarLighting {
                auto_exposure: false,
                ..lighting.clone()
            },
            &model,
            None,
            &mut cache,
        )
        .unwrap();
        let auto = light_vector(&lighting, &model, None, &mut cache).unwrap();
        eprintln!(
            "{name}: raw total {:.2}, auto total {:.3} (mean_sum {})",
            total(&raw),
            total(&auto),
            scale.mean_sum
        );
        assert!((total(&auto) / scale.mean_sum as f64 - 1.0).abs() < 1e-4);
        // The factor is the same for every light and channel.
        let k = auto_exposure_gain(&raw, scale.mean_sum);
        for c in 0..3 {
            for (a, r) in auto.channel(c).iter().zip(raw.channel(c)) {
                assert!((a - k * r).abs() <= 1e-5 * a.abs().max(1e-6));
            }
        }
        // EV on top of it; a turned map keeps its total.
        lighting.exposure_ev = -2.0;
        lighting.rotation_deg = 90.0;
        let dim = light_vector(&lighting, &model, None, &mut cache).unwrap();
        assert!((total(&dim) / (scale.mean_sum as f64 / 4.0) - 1.0).abs() < 1e-4);
        assert_ne!(
            dim.r,
            scaled(&auto, 0.25).r,
            "{name}: rotation changed nothing"
        );
    }
    // A uniform environment under auto exposure is LightScale::uniform_radiance.
    let l = light_vector(
        &AvatarLighting::default(),
        &model,
        None,
        &mut LightingCache::default(),
    )
    .unwrap();
    assert_uniform(
        &l,
        [scale.uniform_radiance(model.n_lights()); 3],
        1e-5,
        "uniform, auto",
    );
}

/// The system: a light vector appears once the package loads, and is
/// recomputed when the component changes, not every frame.
#[test]
fn lighting_is_recomputed_only_when_its_inputs_change() {
    let mut app = App::new();
    app.add_plugins((
        MinimalPlugins,
        AssetPlugin {
            file_path: root().join("tests/data").to_string_lossy().into_owned(),
            ..default()
        },
        AvatarAssetPlugin::default(),
        AvatarDrivePlugin,
        AvatarLightingPlugin,
    ))
    .init_asset::<Image>();
    let handle: Handle<AvatarPackage> = app.world().resource::<AssetServer>().load("tiny.travatar");
    let e = app.world_mut().spawn(Avatar::new(handle)).id();
    let t0 = Instant::now();
    while app.world().get::<ResolvedLight>(e).is_none() {
        app.update();
        assert!(t0.elapsed() < Duration::from_secs(60), "no light vector");
        std::thread::sleep(Duration::from_millis(5));
    }
    let changed = |app: &App| {
        app.world()
            .entity(e)
            .get_ref::<ResolvedLight>()
            .unwrap()
            .last_changed()
    };
    let first = changed(&app);
    for _ in 0..5 {
        app.update();
    }
    assert_eq!(changed(&app), first, "recomputed without a change");
    let grey = |app: &App| match &app.world().get::<ResolvedLight>(e).unwrap().0 {
        Ok(LightInput::Grey(l)) => l[0],
        other => panic!("{other:?}"),
    };
    let before = grey(&app);
    app.world_mut()
        .get_mut::<AvatarLighting>(e)
        .unwrap()
        .exposure_ev = 1.0;
    app.update();
    assert_ne!(changed(&app), first);
    assert!((grey(&app) / before - 2.0).abs() < 1e-5);
}

/// A skybox made from a map lights like the map, and its rotation turns
/// the light as the lighting's own rotation does.
#[test]
fn a_skybox_lights_like_its_map_and_turns_with_it() {
    let model = model();
    let mut cache = LightingCache::default();
    let path = root().join("assets/env/sunset.exr");
    let (map, _) = EnvMap::load(&path).unwrap();
    let cube = equirect_to_cube(&map, 96);
    let plain = |source, rotation_deg| AvatarLighting {
        auto_exposure: false,
        rotation_deg,
        ..AvatarLighting::new(source)
    };
    let diff = |a: &LightVector, b: &LightVector| {
        let (mut d, mut s) = (0.0f64, 0.0f64);
        for c in 0..3 {
            for (x, y) in a.channel(c).iter().zip(b.channel(c)) {
                d += (x - y).abs() as f64;
                s += y.abs() as f64;
            }
        }
        d / s
    };
    let from_file = light_vector(
        &plain(LightSource::EquirectFile(path.clone()), 30.0),
        &model,
        None,
        &mut cache,
    )
    .unwrap();
    let sky = |rotation_deg| {
        light_vector(
            &plain(LightSource::CameraEnvironment, 0.0),
            &model,
            Some(SourceMap {
                map: &image_to_envmap(&cube, "sunset cubemap").unwrap(),
                rotation_deg,
            }),
            &mut LightingCache::default(),
        )
        .unwrap()
    };
    let turned = diff(&sky(30.0), &from_file);
    let unturned = diff(&sky(0.0), &from_file);
    eprintln!("relative L1 difference: turned {turned:.4}, not turned {unturned:.4}");
    assert!(turned < 0.1, "{turned}");
    assert!(unturned > 2.0 * turned, "{unturned} vs {turned}");
}

/// A turned avatar gets the environment turned the other way: the light
/// stays where the world has it.
#[test]
fn a_turned_avatar_sees_the_map_turned_back() {
    let mut app = App::new();
    app.add_plugins((
        MinimalPlugins,
        AssetPlugin {
            file_path: root().join("tests/data").to_string_lossy().into_owned(),
            ..default()
        },
        TransformPlugin,
        AvatarAssetPlugin::default(),
        AvatarDrivePlugin,
        AvatarLightingPlugin,
    ))
    .init_asset::<Image>();
    let path = root().join("assets/env/forest.exr");
    let handle: Handle<AvatarPackage> = app.world().resource::<AssetServer>().load("tiny.travatar");
    let spawn = |app: &mut App, yaw: f32, head: f32| {
        let mut avatar = Avatar::new(handle.clone());
        avatar.head_pose.rotation = Quat::from_rotation_y(head.to_radians());
        app.world_mut()
            .spawn((
                avatar,
                AvatarLighting::new(LightSource::EquirectFile(path.clone())),
                Transform::from_rotation(Quat::from_rotation_y(yaw.to_radians())),
            ))
            .id()
    };
    let turned = spawn(&mut app, 50.0, 10.0);
    let straight = spawn(&mut app, 0.0, 0.0);
    let t0 = Instant::now();
    while app.world().get::<ResolvedLight>(turned).is_none() {
        app.update();
        assert!(t0.elapsed() < Duration::from_secs(60), "no light vector");
        std::thread::sleep(Duration::from_millis(5));
    }
    let light = |app: &App, e: Entity| match &app.world().get::<ResolvedLight>(e).unwrap().0 {
        Ok(LightInput::Rgb(l)) => l.clone(),
        other => panic!("{other:?}"),
    };
    let (want_turned, want_straight) = {
        let h = &app.world().get::<Avatar>(turned).unwrap().package;
        let m = app
            .world()
            .resource::<Assets<AvatarPackage>>()
            .get(h)
            .unwrap();
        let mut cache = LightingCache::default();
        let mut at = |rotation_deg| {
            let l = AvatarLighting {
                rotation_deg,
                ..AvatarLighting::new(LightSource::EquirectFile(path.clone()))
            };
            light_vector(&l, m, None, &mut cache).unwrap().r
        };
        (at(-60.0), at(0.0))
    };
    assert_eq!(
        light(&app, turned)[0],
        want_turned,
        "60 degrees of yaw, turned back"
    );
    assert_eq!(light(&app, straight)[0], want_straight);
    assert_ne!(want_turned, want_straight);
}
