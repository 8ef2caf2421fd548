//! Environment map -> light vector, on analytic maps, the shipped real maps
//! and broken files.

use glam::DVec3;
use std::f64::consts::PI;
use std::path::{Path, PathBuf};
use travatar_core::envmap::direction::{pixel_direction, row_solid_angle};
use travatar_core::envmap::{CellMode, CellTable, EnvMap, sh};

/// Lights on a golden-angle spiral, a stand-in rig.
fn spiral(n: usize) -> Vec<DVec3> {
    travatar_core::rig::stage::fibonacci_sphere(n)
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("travatar-envmap-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

fn close(a: f32, b: f64, rel: f64) -> bool {
    (a as f64 - b).abs() <= rel * b.abs().max(1e-12)
}

#[test]
fn constant_map_gives_constant_vector() {
    let dirs = spiral(356);
    let map = EnvMap::constant(256, 128, [0.5, 1.0, 2.0]);
    for mode in [CellMode::Sphere, CellMode::Equirect] {
        let t = CellTable::build(&dirs, 256, 128, mode, 0.0).unwrap();
        let l = t.convert(&map, 0.0).unwrap();
        assert_eq!(l.len(), 356);
        for k in 0..356 {
            assert!(
                close(l.r[k], 0.5, 1e-5) && close(l.g[k], 1.0, 1e-5) && close(l.b[k], 2.0, 1e-5),
                "{mode:?} light {k}"
            );
        }
    }
}

/// A map bright only inside a small disc lights exactly the cells the disc
/// touches, each in proportion to the solid angle of the overlap. The
/// expectation is computed here by brute force (nearest light per pixel).
#[test]
fn disc_lights_cells_by_overlap() {
    let dirs = spiral(356);
    let (w, h) = (512, 256);
    let centre = DVec3::new(0.3, 0.5, -0.8).normalize();
    let radius = 12f64.to_radians();
    let mut rgb = vec![0.0f32; 3 * w * h];
    let mut overlap = vec![0.0f64; dirs.len()];
    let mut cell = vec![0.0f64; dirs.len()];
    for j in 0..h {
        for i in 0..w {
            let d = pixel_direction(i, j, w, h);
            let near = (0..dirs.len())
                .max_by(|&a, &b| dirs[a].dot(d).total_cmp(&dirs[b].dot(d)).then(b.cmp(&a)))
                .unwrap();
            let sa = row_solid_angle(j, w, h);
            cell[near] += sa;
            if d.dot(centre) >= radius.cos() {
                rgb[3 * (j * w + i)] = 3.0;
                overlap[near] += sa;
            }
        }
    }
    let (map, _) = EnvMap::from_rgb(w, h, rgb, "disc").unwrap();
    let t = CellTable::build(&dirs, w, h, CellMode::Sphere, 0.0).unwrap();
    let l = t.convert(&map, 0.0).unwrap();
    let mut lit = 0;
    for k in 0..dirs.len() {
        let expect = 3.0 * overlap[k] / cell[k];
        assert!(
            close(l.r[k], expect, 1e-5) || (expect == 0.0 && l.r[k] == 0.0),
            "light {k}: {} vs {expect}",
            l.r[k]
        );
        assert_eq!(l.g[k], 0.0);
        lit += (l.r[k] > 0.0) as usize;
    }
    // A 12-degree disc over cells ~11 degrees apart touches a handful of them.
    assert!((3..=20).contains(&lit), "{lit} lights lit");
    // Energy: sum of intensity x cell solid angle is the disc's radiance x area.
    let energy: f64 = (0..dirs.len())
        .map(|k| l.r[k] as f64 * t.solid_angles()[k])
        .sum();
    let disc = 3.0 * 2.0 * PI * (1.0 - radius.cos());
    assert!((energy - disc).abs() < 0.02 * disc, "{energy} vs {disc}");
}

fn gradient_map(w: usize, h: usize) -> EnvMap {
    let rgb = (0..w * h)
        .flat_map(|p| {
            let (i, j) = ((p % w) as f32, (p / w) as f32);
            [
                1.0 + (i * 0.05).sin(),
                0.5 + j / h as f32,
                (i * j * 0.001).cos().abs(),
            ]
        })
        .collect();
    EnvMap::from_rgb(w, h, rgb, "gradient").unwrap().0
}

#[test]
fn rotate_360_changes_nothing() {
    let dirs = spiral(356);
    let map = gradient_map(256, 128);
    let a = CellTable::build(&dirs, 256, 128, CellMode::Sphere, 0.0)
        .unwrap()
        .convert(&map, 0.0)
        .unwrap();
    let b = CellTable::build(&dirs, 256, 128, CellMode::Sphere, 360.0)
        .unwrap()
        .convert(&map, 0.0)
        .unwrap();
    for k in 0..356 {
        for c in 0..3 {
            assert!(
                close(b.channel(c)[k], a.channel(c)[k] as f64, 1e-6),
                "light {k} channel {c}"
            );
        }
    }
}

/// Turning the map by 90 degrees about +y is the same as shifting its columns
/// by a quarter of the width: the centre (-z) moves to u = 0.25.
#[test]
fn rotate_90_is_a_quarter_shift() {
    let dirs = spiral(200);
    let (w, h) = (256, 128);
    let map = gradient_map(w, h);
    let mut shifted = map.clone();
    for j in 0..h {
        for i in 0..w {
            let src = 3 * (j * w + (i + w / 4) % w);
            let dst = 3 * (j * w + i);
            shifted.rgb[dst..dst + 3].copy_from_slice(&map.rgb[src..src + 3]);
        }
    }
    let a = CellTable::build(&dirs, w, h, CellMode::Sphere, 90.0)
        .unwrap()
        .convert(&map, 0.0)
        .unwrap();
    let b = CellTable::build(&dirs, w, h, CellMode::Sphere, 0.0)
        .unwrap()
        .convert(&shifted, 0.0)
        .unwrap();
    let mut worst = 0.0f64;
    for k in 0..dirs.len() {
        worst = worst.max(((a.r[k] - b.r[k]) / b.r[k]).abs() as f64);
    }
    assert!(worst < 1e-4, "relative difference {worst}");
}

#[test]
fn exposure_one_doubles() {
    let dirs = spiral(356);
    let map = gradient_map(128, 64);
    let t = CellTable::build(&dirs, 128, 64, CellMode::Sphere, 0.0).unwrap();
    let a = t.convert(&map, 0.0).unwrap();
    let b = t.convert(&map, 1.0).unwrap();
    for k in 0..356 {
        assert!(close(b.g[k], 2.0 * a.g[k] as f64, 1e-6));
    }
}

#[test]
fn too_small_map_reports_empty_cells_and_samples_their_pixel() {
    let dirs = spiral(356);
    let (w, h) = (8, 4);
    let map = gradient_map(w, h);
    let t = CellTable::build(&dirs, w, h, CellMode::Sphere, 0.0).unwrap();
    let empty = t.empty_cells();
    assert!(
        empty.len() >= 356 - 32,
        "{} empty cells for 32 pixels",
        empty.len()
    );
    let l = t.convert(&map, 0.0).unwrap();
    for e in empty {
        let (i, j) = e.pixel;
        let d = pixel_direction(i, j, w, h);
        assert!(
            d.dot(dirs[e.light]) > (PI / 4.0).cos(),
            "pixel {i},{j} is not where light {} points",
            e.light
        );
        assert_eq!(l.r[e.light], map.rgb[3 * (j * w + i)]);
    }
}

#[test]
fn cells_png_is_written() {
    let dirs = spiral(356);
    let map = gradient_map(256, 128);
    let t = CellTable::build(&dirs, 256, 128, CellMode::Equirect, 0.0).unwrap();
    let p = tmp("cells.png");
    travatar_core::envmap::cells_png::write_png(&map, &t, &p).unwrap();
    let img = image::open(&p).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (256, 128));
    let red = img.pixels().filter(|p| p.0 == [255, 32, 32]).count();
    assert!(red >= 300, "{red} red light markers");
}

// ---- SH ------------------------------------------------------------------

fn cell_solid_angles(dirs: &[DVec3]) -> Vec<f64> {
    CellTable::build(dirs, 512, 256, CellMode::Sphere, 0.0)
        .unwrap()
        .solid_angles()
        .to_vec()
}

#[test]
fn constant_sh_gives_constant_lights() {
    let dirs = spiral(356);
    let sa = cell_solid_angles(&dirs);
    let mut c = [0.0; 9];
    c[0] = 2.0;
    let l = sh::sh_to_light_vector(&c, &dirs, &sa).unwrap();
    let expect = 2.0 * 0.5 / PI.sqrt();
    for v in &l {
        assert!(close(*v, expect, 2e-3), "{v} vs {expect}");
    }
}

#[test]
fn directional_sh_moments_are_matched_non_negatively() {
    let dirs = spiral(356);
    let sa = cell_solid_angles(&dirs);
    // Strong light from DPR's +x (world +x) with a negative lobe behind it.
    let c = [1.0, 0.1, 0.3, 0.9, 0.05, -0.1, 0.2, 0.1, 0.3];
    let l = sh::sh_to_light_vector(&c, &dirs, &sa).unwrap();
    assert!(l.iter().all(|v| *v >= 0.0));
    let m = sh::light_vector_moments(&l, &dirs, &sa);
    for k in 0..9 {
        assert!(
            (m[k] - c[k]).abs() < 1e-3,
            "moment {k}: {} vs {}",
            m[k],
            c[k]
        );
    }
    // World +x is brighter than world -x.
    let xp = (0..356)
        .max_by(|&a, &b| dirs[a].x.total_cmp(&dirs[b].x))
        .unwrap();
    let xn = (0..356)
        .min_by(|&a, &b| dirs[a].x.total_cmp(&dirs[b].x))
        .unwrap();
    assert!(l[xp] > l[xn] + 0.1);
}

#[test]
fn sh_conversion_rejects_bad_input() {
    let dirs = spiral(10);
    assert!(sh::sh_to_light_vector(&[f64::NAN; 9], &dirs, &[0.1; 10]).is_err());
    assert!(sh::sh_to_light_vector(&[1.0; 9], &dirs, &[0.1; 3]).is_err());
}

// ---- files -----------------------------------------------------------------

fn write_exr(path: &Path, w: usize, h: usize, f: impl Sync + Fn(usize, usize) -> (f32, f32, f32)) {
    exr::prelude::write_rgb_file(path, w, h, f).unwrap();
}

#[test]
fn exr_and_hdr_load_with_negatives_clamped() {
    let p = tmp("neg.exr");
    write_exr(&p, 16, 8, |x, y| (x as f32 - 2.0, y as f32, 1.0));
    let (map, report) = EnvMap::load(&p).unwrap();
    assert_eq!((map.width, map.height), (16, 8));
    assert_eq!(report.clamped_negative, 2 * 8);
    assert_eq!(map.rgb[3 * (16 + 5)], 3.0, "pixel x=5, y=1");
    assert!(map.rgb.iter().all(|v| *v >= 0.0));

    let hdr = tmp("map.hdr");
    let px: Vec<image::Rgb<f32>> = (0..32).map(|k| image::Rgb([k as f32, 0.5, 2.0])).collect();
    let mut bytes = Vec::new();
    image::codecs::hdr::HdrEncoder::new(&mut bytes)
        .encode(&px, 8, 4)
        .unwrap();
    std::fs::write(&hdr, bytes).unwrap();
    let (map, _) = EnvMap::load(&hdr).unwrap();
    assert_eq!((map.width, map.height), (8, 4));
    let p5 = &map.rgb[15..18];
    assert!(
        (p5[0] - 5.0).abs() < 0.05 && (p5[2] - 2.0).abs() < 0.05,
        "{p5:?}"
    );
}

fn load_err(p: &Path) -> String {
    let e = EnvMap::load(p).expect_err("must be refused").to_string();
    assert!(
        e.contains(&p.display().to_string()),
        "error does not name the file: {e}"
    );
    e
}

#[test]
fn broken_files_are_refused_with_the_file_named() {
    let good = tmp("good.exr");
    write_exr(&good, 32, 16, |x, _| (x as f32, 1.0, 1.0));
    let bytes = std::fs::read(&good).unwrap();

    let truncated = tmp("truncated.exr");
    std::fs::write(&truncated, &bytes[..bytes.len() * 2 / 3]).unwrap();
    load_err(&truncated);

    let corrupt = tmp("corrupt.exr");
    std::fs::write(&corrupt, b"this is not an exr").unwrap();
    load_err(&corrupt);

    let corrupt_hdr = tmp("corrupt.hdr");
    std::fs::write(
        &corrupt_hdr,
        b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 4 +X 8\n\x02\x02",
    )
    .unwrap();
    load_err(&corrupt_hdr);

    // An EXR compressed with a codec the reader lacks (HTJ2K): the message
    // names it and says how to convert.
    let key = b"compression\0compression\0\x01\0\0\0";
    let at = bytes.windows(key.len()).position(|w| w == key).unwrap() + key.len();
    let mut htj2k = bytes.clone();
    htj2k[at] = 10;
    let p = tmp("htj2k.exr");
    std::fs::write(&p, &htj2k).unwrap();
    let e = load_err(&p);
    assert!(e.contains("htj2k") && e.contains("convert"), "{e}");

    let nan = tmp("nan.exr");
    write_exr(&nan, 8, 4, |x, y| {
        (
            if x == 3 && y == 2 { f32::NAN } else { 1.0 },
            if x == 5 { f32::INFINITY } else { 0.0 },
            0.0,
        )
    });
    let e = load_err(&nan);
    assert!(
        e.contains("NaN or infinite") && e.contains("x=5, y=0"),
        "{e}"
    );

    let txt = tmp("map.png");
    std::fs::write(&txt, b"x").unwrap();
    load_err(&txt);
    load_err(&tmp("missing.exr"));
}

// ---- the shipped real maps ---------------------------------------------------

fn assets() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/env")
}

/// Each shipped map loads with exactly the data the conversion script decoded
/// from the original DWAB file: size, negative count, per-channel means and
/// sample pixels all as recorded in its stats JSON.
#[test]
fn shipped_maps_match_their_conversion() {
    let train = [
        "apartment",
        "city",
        "dawn",
        "lobby",
        "night",
        "park",
        "warehouse",
        "workshop",
    ];
    let maps = ["studio", "sunset", "forest"]
        .iter()
        .map(|n| n.to_string())
        .chain(train.iter().map(|n| format!("train/{n}")));
    for name in maps {
        let stats: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(assets().join(format!("{name}.stats.json"))).unwrap(),
        )
        .unwrap();
        let (map, report) = EnvMap::load(&assets().join(format!("{name}.exr"))).unwrap();
        assert_eq!(map.width as u64, stats["width"].as_u64().unwrap(), "{name}");
        assert_eq!(
            map.height as u64,
            stats["height"].as_u64().unwrap(),
            "{name}"
        );
        assert_eq!(
            report.clamped_negative as u64,
            stats["negative_total"].as_u64().unwrap(),
            "{name}"
        );
        for (c, ch) in ["R", "G", "B"].iter().enumerate() {
            let mean: f64 = map
                .rgb
                .iter()
                .skip(c)
                .step_by(3)
                .map(|v| *v as f64)
                .sum::<f64>()
                / (map.width * map.height) as f64;
            let expect = stats["channels"][ch]["mean_clamped"].as_f64().unwrap();
            assert!(
                (mean - expect).abs() < 1e-9 * expect.max(1.0),
                "{name} {ch}: {mean} vs {expect}"
            );
        }
        for s in stats["samples"].as_array().unwrap() {
            let (x, y) = (
                s["x"].as_u64().unwrap() as usize,
                s["y"].as_u64().unwrap() as usize,
            );
            for c in 0..3 {
                let expect = s["rgb"][c].as_f64().unwrap().max(0.0) as f32;
                assert_eq!(
                    map.rgb[3 * (y * map.width + x) + c],
                    expect,
                    "{name} pixel {x},{y}"
                );
            }
        }
    }
}
