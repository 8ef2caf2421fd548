//! The synthetic light stage behaves like a capture: linear in the light,
//! shadows, grey monochrome cameras, blendshapes and head motion that move
//! the subject, determinism, and a dataset the reader accepts.

use glam::Vec3;
use std::path::PathBuf;
use std::sync::OnceLock;
use travatar_capture::synth::blendshapes::{self, NAMES};
use travatar_capture::synth::head::landmarks;
use travatar_capture::synth::performance::{NECK_PIVOT, Pose};
use travatar_capture::synth::preset::default_env_dir;
use travatar_capture::synth::stage::white;
use travatar_capture::synth::{Options, Preset, Stage, SynthConfig, synthesise};
use travatar_core::dataset::Dataset;
use travatar_core::envmap::LightVector;
use travatar_core::imageio::LinearImage;
use travatar_core::pattern::{Neighbours, group, olat};

fn tiny(seed: u64) -> SynthConfig {
    SynthConfig::new(Preset::Tiny, seed, &default_env_dir())
}

fn stage() -> &'static Stage {
    static STAGE: OnceLock<Stage> = OnceLock::new();
    STAGE.get_or_init(|| Stage::new(&tiny(0)).unwrap())
}

fn neutral() -> Vec<f32> {
    vec![0.0; NAMES.len()]
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("travatar-synth-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn max_abs(a: &LinearImage) -> f32 {
    a.data.iter().fold(0.0f32, |m, v| m.max(v.abs()))
}

/// The light of the rig pointing most nearly along `dir` from the centre.
fn light_towards(stage: &Stage, dir: Vec3) -> usize {
    let dirs = stage.rig.light_directions();
    (0..dirs.len())
        .max_by(|&a, &b| {
            let da = dirs[a].as_vec3().dot(dir);
            let db = dirs[b].as_vec3().dot(dir);
            da.total_cmp(&db)
        })
        .unwrap()
}

#[test]
fn images_are_exactly_linear_in_the_light() {
    let s = stage();
    let nb = Neighbours::new(&s.rig).unwrap();
    let a = group(&nb, 10, 7, 0.05).unwrap();
    let b = group(&nb, 200, 7, 0.05).unwrap();
    let ab: Vec<f32> = a.iter().zip(&b).map(|(x, y)| x + y).collect();
    let mut w = neutral();
    w[blendshapes::index("mouthSmileLeft").unwrap()] = 0.7;
    let posed = s.pose(&w, &Pose::about(NECK_PIVOT, 0.2, 0.05, 0.0, Vec3::ZERO));
    let (ia, ib, iab) = (
        s.shoot(&posed, &white(&a)),
        s.shoot(&posed, &white(&b)),
        s.shoot(&posed, &white(&ab)),
    );
    for k in 0..s.rig.cameras.len() {
        for (x, y, z) in [
            (&ia.images[k], &ib.images[k], &iab.images[k]),
            (&ia.backgrounds[k], &ib.backgrounds[k], &iab.backgrounds[k]),
        ] {
            let scale = max_abs(z);
            assert!(scale > 0.0);
            for ((p, q), r) in x.data.iter().zip(&y.data).zip(&z.data) {
                assert!(
                    (p + q - r).abs() <= 2e-6 * scale,
                    "camera {k}: {p} + {q} != {r}"
                );
            }
        }
    }
    // Per-channel light vectors: each channel is its own grey render.
    let rgb = LightVector {
        r: a.clone(),
        g: b.clone(),
        b: ab.clone(),
    };
    let ic = s.shoot(&posed, &rgb);
    let k = 0;
    assert!(!s.rig.cameras[k].mono);
    for (i, p) in ic.images[k].data.chunks(3).enumerate() {
        for (c, grey) in [&ia, &ib, &iab].iter().enumerate() {
            let want = grey.images[k].data[3 * i + c];
            assert!((p[c] - want).abs() <= 2e-6 * max_abs(&grey.images[k]));
        }
    }
}

#[test]
fn monochrome_cameras_are_grey_and_colour_cameras_are_not() {
    let s = stage();
    assert!(s.rig.cameras.iter().any(|c| c.mono));
    let nb = Neighbours::new(&s.rig).unwrap();
    let posed = s.pose(&neutral(), &Pose::IDENTITY);
    let shot = s.shoot(&posed, &white(&group(&nb, 3, 7, 0.05).unwrap()));
    for (cam, (img, bg)) in s
        .rig
        .cameras
        .iter()
        .zip(shot.images.iter().zip(&shot.backgrounds))
    {
        let want = if cam.mono { 1 } else { 3 };
        assert_eq!((img.channels, bg.channels), (want, want), "{}", cam.name);
        assert_eq!((img.width, img.height), (cam.width, cam.height));
        if !cam.mono {
            // Skin is redder than it is blue somewhere in the picture.
            assert!(
                img.data.chunks(3).any(|p| p[0] > 1.3 * p[2] && p[0] > 0.01),
                "{}",
                cam.name
            );
        }
    }
}

#[test]
fn jaw_open_lowers_the_chin_and_leaves_the_forehead() {
    let m = &stage().template;
    let jaw = m.morph_target("jawOpen").unwrap();
    let near = |p: Vec3| {
        (0..m.n_vertices())
            .min_by(|&a, &b| {
                (m.positions[a] - p)
                    .length()
                    .total_cmp(&(m.positions[b] - p).length())
            })
            .unwrap()
    };
    let chin = near(landmarks::CHIN);
    assert!(
        jaw.deltas[chin].y < -10.0,
        "chin moves {:?}",
        jaw.deltas[chin]
    );
    let brow = near(landmarks::BROW_L);
    assert!(jaw.deltas[brow].length() < 0.1);
    // Every named shape moves something, near where it is named for.
    for name in NAMES {
        let d = &m.morph_target(name).unwrap().deltas;
        let (v, moved) = d
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.length().total_cmp(&b.1.length()))
            .unwrap();
        assert!(
            moved.length() > 0.5,
            "{name} moves at most {}",
            moved.length()
        );
        let p = m.positions[v];
        assert!(p.z > 0.0, "{name} moves the back of the head");
        // "Left" is the subject's left, +x: one-sided shapes move that side
        // most; the jaw and mouth shifts move towards it.
        let side = |sign: f32| -> f32 {
            d.iter()
                .zip(&m.positions)
                .filter(|(_, p)| p.x * sign > 2.0)
                .map(|(d, _)| d.length())
                .sum()
        };
        let shift: f32 = d.iter().map(|d| d.x).sum();
        if name.ends_with("Left") {
            if name == "jawLeft" || name == "mouthLeft" {
                assert!(shift > 0.0, "{name} shifts towards -x");
            } else {
                assert!(side(1.0) > 3.0 * side(-1.0), "{name} moves the right side");
            }
        }
        if name.ends_with("Right") {
            if name == "jawRight" || name == "mouthRight" {
                assert!(shift < 0.0, "{name} shifts towards +x");
            } else {
                assert!(side(-1.0) > 3.0 * side(1.0), "{name} moves the left side");
            }
        }
    }
    let smile = blendshapes::index("mouthSmileLeft").unwrap();
    let corner = near(landmarks::MOUTH_CORNER_L);
    assert!(m.morph_targets[smile].deltas[corner].y > 3.0);
}

#[test]
fn head_pose_moves_the_head_and_the_images() {
    let s = stage();
    let w = neutral();
    let rest = s.positions(&w, &Pose::IDENTITY);
    let pose = Pose::about(NECK_PIVOT, 0.3, 0.0, 0.0, Vec3::new(20.0, 0.0, 0.0));
    let moved = s.positions(&w, &pose);
    let nose = |ps: &[Vec3]| {
        ps.iter()
            .copied()
            .max_by(|a, b| a.z.total_cmp(&b.z))
            .unwrap()
    };
    // Yawing towards +x carries the nose to +x.
    assert!(nose(&moved).x > nose(&rest).x + 20.0);
    let light = white(&vec![0.05; s.emitters.len()]);
    let a = s.shoot(&s.pose(&w, &Pose::IDENTITY), &light);
    let b = s.shoot(&s.pose(&w, &pose), &light);
    assert_ne!(a.images[0], b.images[0]);
    // The background plate does not depend on the subject.
    assert_eq!(a.backgrounds[0], b.backgrounds[0]);
}

#[test]
fn a_light_from_behind_leaves_the_face_dark_and_one_in_front_lights_it() {
    let s = stage();
    let posed = s.pose(&neutral(), &Pose::IDENTITY);
    let n = s.emitters.len();
    let front = light_towards(s, Vec3::new(0.0, 0.2, 1.0).normalize());
    let back = light_towards(s, Vec3::new(0.0, 0.2, -1.0).normalize());
    let cam = s
        .rig
        .cameras
        .iter()
        .position(|c| c.name == "400001")
        .unwrap();
    let face = |l: usize| {
        let fg = &s.foregrounds(&posed, &white(&olat(n, l, 0.0).unwrap()))[cam];
        // The middle of the image (the face), premultiplied foreground.
        let (w, h) = (fg.width, fg.height);
        let mut sum = 0.0;
        let mut cov = 0.0;
        for y in h * 3 / 10..h / 2 {
            for x in w * 35 / 100..w * 65 / 100 {
                sum += fg.rgb[y * w + x][1];
                cov += fg.alpha[y * w + x];
            }
        }
        assert!(cov > 10.0, "the face covers the middle of the image");
        sum / cov
    };
    let (lit, dark) = (face(front), face(back));
    assert!(lit > 0.02, "front light: {lit}");
    assert!(dark < 1e-3 * lit, "back light: {dark} vs {lit}");
    // A light from the side shadows part of the face: the transport of some
    // front-facing vertex is blocked (the nose casts a shadow).
    let side = light_towards(s, Vec3::new(0.7, 0.4, 0.6).normalize());
    let open = posed.transport.len();
    assert!(open > 0);
    let m = &s.template;
    let shadowed = (0..m.n_vertices()).filter(|&v| {
        let (e, _) = s
            .emitters
            .irradiance(side, posed.positions[v], posed.normals[v]);
        e > 0.05 && posed.transport.irradiance_of(v, side) < 0.5 * e
    });
    assert!(shadowed.count() > 3, "nothing is in shadow");
}

#[test]
fn images_differ_between_group_patterns() {
    let s = stage();
    let nb = Neighbours::new(&s.rig).unwrap();
    let posed = s.pose(&neutral(), &Pose::IDENTITY);
    let a = s.shoot(&posed, &white(&group(&nb, 0, 7, 0.05).unwrap()));
    let b = s.shoot(&posed, &white(&group(&nb, 180, 7, 0.05).unwrap()));
    for k in 0..s.rig.cameras.len() {
        let d: f32 = a.images[k]
            .data
            .iter()
            .zip(&b.images[k].data)
            .map(|(x, y)| (x - y).abs())
            .sum::<f32>()
            / a.images[k].data.len() as f32;
        assert!(d > 1e-3, "camera {k}: mean difference {d}");
        assert_ne!(a.backgrounds[k], b.backgrounds[k], "the wall changes too");
    }
}

#[test]
fn tiny_preset_writes_a_dataset_the_reader_accepts_and_a_seed_repeats_it() {
    let mut config = tiny(7);
    config.frames = 12;
    let (d1, d2) = (temp_dir("a"), temp_dir("b"));
    let sheet = d1.with_extension("png");
    let s1 = synthesise(
        &config,
        &d1,
        &Options {
            contact_sheet: Some(sheet.clone()),
            ..Options::default()
        },
    )
    .unwrap();
    assert!(sheet.is_file());
    assert_eq!((s1.frames, s1.cameras, s1.test_frames), (12, 8, 3));
    let ds = Dataset::open(&d1).unwrap();
    assert_eq!(ds.frames().len(), 12);
    assert_eq!(ds.test_frames().len(), 3);
    assert_eq!(ds.frames()[0].segment, "neutral");
    assert!(ds.frames().iter().all(|f| f.head_pose.is_some()));
    let envs: Vec<&str> = ds.test_frames().iter().map(|t| t.env.as_str()).collect();
    assert_eq!(envs, ["studio", "sunset", "forest"]);
    let bs = ds.blendshapes().unwrap();
    assert_eq!(bs.names.len(), NAMES.len());
    assert_eq!(bs.rows.len(), 12);
    let template = ds.template().unwrap().unwrap();
    assert_eq!(template.morph_targets.len(), NAMES.len());
    assert!(template.morph_target("jawOpen").is_some());
    for cam in &ds.rig().cameras {
        let img = ds.image(&cam.name, 5).unwrap();
        assert_eq!(img.channels, if cam.mono { 1 } else { 3 });
        assert!(
            max_abs(&img) > 0.0 && max_abs(&img) <= 1.0 / ds.manifest().gain_of(&cam.name) + 1e-6
        );
        ds.background(&cam.name, 5).unwrap();
        ds.test_image(&cam.name, 2).unwrap();
    }
    // Gains keep the brightest sampled pixel below full scale.
    assert!(
        s1.clipped * 1000 < s1.samples,
        "{} of {} clipped",
        s1.clipped,
        s1.samples
    );

    // The same seed gives the same files; another seed another capture.
    synthesise(&config, &d2, &Options::default()).unwrap();
    let file = |d: &PathBuf, rel: &str| std::fs::read(d.join(rel)).unwrap();
    for rel in [
        "frames.jsonl",
        "blendshapes.csv",
        "images/400001/000007.png",
        "test/images/400201/000001.png",
    ] {
        assert_eq!(file(&d1, rel), file(&d2, rel), "{rel}");
    }
    config.seed = 8;
    synthesise(&config, &d2, &Options::default()).unwrap();
    assert_ne!(
        file(&d1, "images/400001/000007.png"),
        file(&d2, "images/400001/000007.png")
    );
    assert_ne!(file(&d1, "frames.jsonl"), file(&d2, "frames.jsonl"));
    std::fs::remove_dir_all(&d1).unwrap();
    std::fs::remove_dir_all(&d2).unwrap();
    std::fs::remove_file(&sheet).unwrap();
}
