//! Sizes and values from files are checked before they are trusted: crafted
//! headers that claim huge images are refused without allocating them,
//! overflowing size products are errors (not panics), and light vectors
//! that overflow `f32` are errors (not infinities).

use glam::DVec3;
use image::ImageEncoder;
use std::path::{Path, PathBuf};
use travatar_core::envmap::{self, CellMode, CellTable, EnvMap};
use travatar_core::pattern::{self, Neighbours, PlanParams, Planner};
use travatar_core::raymarch::try_voxels_len;
use travatar_core::scene::{Scene, demo_camera, demo_head};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("travatar-limits-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

/// A small valid EXR whose `dataWindow` is then patched to claim
/// `width x height` pixels: a few hundred bytes.
fn huge_exr(path: &Path, width: i32, height: i32) {
    exr::prelude::write_rgb_file(path, 2, 2, |_, _| (1.0f32, 1.0f32, 1.0f32)).unwrap();
    let mut bytes = std::fs::read(path).unwrap();
    let key = b"dataWindow\0box2i\0\x10\0\0\0";
    let at = bytes.windows(key.len()).position(|w| w == key).unwrap() + key.len();
    bytes[at + 8..at + 12].copy_from_slice(&(width - 1).to_le_bytes());
    bytes[at + 12..at + 16].copy_from_slice(&(height - 1).to_le_bytes());
    assert!(bytes.len() < 1000, "{} bytes", bytes.len());
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn exr_claiming_a_huge_data_window_is_refused_before_allocating() {
    let p = tmp("huge.exr");
    huge_exr(&p, 100_000, 100_000);
    let e = EnvMap::load(&p).unwrap_err().to_string();
    assert!(e.contains(&p.display().to_string()), "{e}");
    assert!(e.contains("dataWindow") && e.contains("16384x8192"), "{e}");
    let e = travatar_core::imageio::read_exr(&p)
        .unwrap_err()
        .to_string();
    assert!(e.contains("dataWindow") && e.contains("16384"), "{e}");

    // Within the limits but more than the file's bytes can hold.
    let p = tmp("short.exr");
    huge_exr(&p, 16_000, 8_000);
    let e = EnvMap::load(&p).unwrap_err().to_string();
    assert!(e.contains("dataWindow") && e.contains("bytes"), "{e}");
}

#[test]
fn hdr_claiming_a_huge_resolution_is_refused_before_allocating() {
    let p = tmp("huge.hdr");
    let mut bytes = b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 100000 +X 100000\n".to_vec();
    bytes.extend_from_slice(&[0x80; 64]);
    std::fs::write(&p, &bytes).unwrap();
    let e = EnvMap::load(&p).unwrap_err().to_string();
    assert!(e.contains(&p.display().to_string()), "{e}");
    assert!(
        e.contains("resolution line") && e.contains("16384x8192"),
        "{e}"
    );

    // Within the limits, but 64 bytes cannot hold 8000 scanlines.
    let p = tmp("short.hdr");
    let mut bytes = b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 8000 +X 16000\n".to_vec();
    bytes.extend_from_slice(&[0x80; 64]);
    std::fs::write(&p, &bytes).unwrap();
    let e = EnvMap::load(&p).unwrap_err().to_string();
    assert!(e.contains("resolution line") && e.contains("bytes"), "{e}");
}

#[test]
fn png_claiming_a_huge_size_is_refused_before_allocating() {
    let p = tmp("huge.png");
    let mut png = Vec::new();
    image::codecs::png::PngEncoder::new(&mut png)
        .write_image(&[0u8; 2 * 2 * 6], 2, 2, image::ExtendedColorType::Rgb16)
        .unwrap();
    // IHDR width and height (big-endian) at bytes 16..24, then its CRC.
    png[16..20].copy_from_slice(&100_000u32.to_be_bytes());
    png[20..24].copy_from_slice(&100_000u32.to_be_bytes());
    let crc = crc32(&png[12..29]);
    png[29..33].copy_from_slice(&crc.to_be_bytes());
    std::fs::write(&p, &png).unwrap();
    let e = travatar_core::imageio::read_png16(&p, 1.0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("IHDR") && e.contains("16384"), "{e}");
}

fn crc32(bytes: &[u8]) -> u32 {
    let mut c = 0xffff_ffffu32;
    for &b in bytes {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xedb8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
    }
    !c
}

fn ring(n: usize) -> Vec<DVec3> {
    (0..n)
        .map(|k| {
            let t = k as f64 * 2.399_963;
            let y = 1.0 - 2.0 * (k as f64 + 0.5) / n as f64;
            let r = (1.0 - y * y).sqrt();
            DVec3::new(r * t.cos(), y, r * t.sin())
        })
        .collect()
}

#[test]
fn light_vectors_never_overflow_to_infinity() {
    let dirs = ring(20);
    let table = CellTable::build(&dirs, 32, 16, CellMode::Sphere, 0.0).unwrap();
    // Samples near f32::MAX: the sums must not overflow on the way.
    let big = EnvMap::constant(32, 16, [3e38; 3]);
    let v = table.convert(&big, 0.0).unwrap();
    for c in 0..3 {
        assert!(
            v.channel(c)
                .iter()
                .all(|x| x.is_finite() && (*x / 3e38 - 1.0).abs() < 1e-3),
            "{:?}",
            v.channel(c)
        );
    }
    // A result that does not fit f32 is an error naming what overflowed.
    let e = table.convert(&big, 1.0).unwrap_err().to_string();
    assert!(e.contains("overflows") && e.contains("light 0"), "{e}");
    let one = EnvMap::constant(32, 16, [1.0; 3]);
    let e = table.convert(&one, 200.0).unwrap_err().to_string();
    assert!(e.contains("overflows") && e.contains("200"), "{e}");
    assert!(table.convert(&one, 100.0).is_ok());
}

#[test]
fn negative_samples_of_a_lossless_file_are_not_blamed_on_compression() {
    let p = tmp("neg.exr");
    exr::prelude::write_rgb_file(&p, 8, 4, |x, _| (x as f32 - 2.0, 1.0f32, 1.0f32)).unwrap();
    let (_, report) = EnvMap::load(&p).unwrap();
    assert_eq!(report.clamped_negative, 2 * 4);
    assert_eq!(report.lossy_compression, None);
    let w = report.negative_warning("neg.exr").unwrap();
    assert!(w.contains("without lossy compression"), "{w}");
    assert!(!w.contains("left by"), "{w}");
    let lossy = envmap::LoadReport {
        clamped_negative: 3,
        lossy_compression: Some("DWAA"),
    };
    let w = lossy.negative_warning("a.exr").unwrap();
    assert!(w.contains("lossy DWAA compression"), "{w}");
    assert_eq!(envmap::LoadReport::default().negative_warning("x"), None);
}

#[test]
fn rigs_past_the_light_limit_are_refused() {
    let dirs = ring(envmap::MAX_LIGHTS + 1);
    let e = CellTable::build(&dirs, 64, 32, CellMode::Sphere, 0.0)
        .unwrap_err()
        .to_string();
    assert!(e.contains(&envmap::MAX_LIGHTS.to_string()), "{e}");
    let dirs = ring(pattern::MAX_LIGHTS + 1);
    let e = Neighbours::from_directions(&dirs).unwrap_err().to_string();
    assert!(e.contains(&pattern::MAX_LIGHTS.to_string()), "{e}");
}

#[test]
fn schedules_past_the_frame_limit_are_refused() {
    let n = Neighbours::from_directions(&ring(20)).unwrap();
    let e = Planner::new(&n, PlanParams::new(100_000_000))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains(&pattern::MAX_FRAMES.to_string()), "{e}");
    assert!(Planner::new(&n, PlanParams::new(pattern::MAX_FRAMES)).is_ok());
    let wide = Neighbours::from_directions(&ring(2000)).unwrap();
    let e = Planner::new(&wide, PlanParams::new(pattern::MAX_FRAMES))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains(&pattern::MAX_SCHEDULE_VALUES.to_string()), "{e}");
}

#[test]
fn voxel_counts_that_overflow_are_errors() {
    assert!(try_voxels_len(1, 1 << 21).is_err());
    assert!(try_voxels_len(usize::MAX, 1).is_err());
    assert_eq!(try_voxels_len(3, 4).unwrap(), 3 * 64 * 4);

    // A scene file whose header claims m^3 * n_prim past usize.
    let bytes = demo_head(2, 2, 0).unwrap().to_bytes().unwrap();
    let h = u32::from_le_bytes(bytes[8..12].try_into().unwrap()) as usize;
    let mut header: serde_json::Value = serde_json::from_slice(&bytes[12..12 + h]).unwrap();
    for m in [1u64 << 21, 1 << 40, u64::MAX / 2] {
        header["m"] = m.into();
        let json = serde_json::to_vec(&header).unwrap();
        let mut crafted = bytes[..8].to_vec();
        crafted.extend_from_slice(&(json.len() as u32).to_le_bytes());
        crafted.extend_from_slice(&json);
        let e = Scene::from_bytes(&crafted, Path::new("big.scene"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("big.scene") && e.contains("overflows"), "{e}");
    }
}

#[test]
fn cameras_past_the_pixel_limit_are_refused_before_allocating() {
    let scene = demo_head(2, 2, 0).unwrap();
    let e = scene
        .render(&demo_camera(100_000, 100_000))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("100000x100000") && e.contains("limit"), "{e}");
    assert!(scene.render(&demo_camera(8, 6)).is_ok());
}

#[test]
fn env_banks_of_bright_maps_stay_finite_and_yaws_are_bounded() {
    let dir = tmp("bank");
    std::fs::create_dir_all(&dir).unwrap();
    let img = travatar_core::imageio::LinearImage::filled(32, 16, 3, 3e38).unwrap();
    travatar_core::imageio::write_exr(&dir.join("bright.exr"), &img, true).unwrap();
    let dirs = ring(20);
    let bank = envmap::EnvLightBank::load_dir(&dir, &dirs, 2).unwrap();
    let light = &bank.entry(0).light;
    assert!(light.iter().all(|v| v.is_finite() && *v > 0.0), "{light:?}");
    let sum: f32 = light.iter().sum();
    assert!((sum - 1.0).abs() < 1e-4, "{sum}");
    let e = envmap::EnvLightBank::load_dir(&dir, &dirs, 1_000_000)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains(&envmap::bank::MAX_YAWS.to_string()), "{e}");
}

#[test]
fn sh_conversion_refuses_intensities_past_f32() {
    let dirs = ring(10);
    let e = envmap::sh::sh_to_light_vector(&[1e300; 9], &dirs, &[0.1; 10])
        .unwrap_err()
        .to_string();
    assert!(e.contains("overflows"), "{e}");
    let ok = envmap::sh::sh_to_light_vector(&[1.0; 9], &dirs, &[0.1; 10]).unwrap();
    assert!(ok.iter().all(|v| v.is_finite()));
}
