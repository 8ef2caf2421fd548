//! `travatar-capture` refuses inputs past its documented limits quickly and
//! by name, never prints non-finite light vectors, and parses the documented
//! `--background R,G,B`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};
use travatar_core::imageio::{LinearImage, write_exr};
use travatar_core::rig::{Light, Rig};
use travatar_core::scene::{demo_camera, demo_head};

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("travatar-limits-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn capture(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_travatar-capture"))
        .args(args)
        .output()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Fails with a message containing every one of `words`, printing nothing.
fn refused(o: &Output, words: &[&str]) {
    let e = stderr(o);
    assert!(!o.status.success(), "succeeded: {e}");
    assert!(
        o.stdout.is_empty(),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    for w in words {
        assert!(e.contains(w), "{w:?} not in: {e}");
    }
}

/// A rig of `n` lights on a Fibonacci sphere and the demo camera.
fn write_rig(dir: &Path, n: usize) -> PathBuf {
    let lights = travatar_core::rig::stage::fibonacci_sphere(n)
        .into_iter()
        .enumerate()
        .map(|(i, d)| Light {
            id: i as u32,
            position: (d * 1800.0).to_array(),
        })
        .collect();
    let rig = Rig {
        version: 1,
        units: "mm".into(),
        lights,
        cameras: vec![demo_camera(24, 16)],
    };
    let path = dir.join(format!("rig-{n}.json"));
    rig.save(&path).unwrap();
    path
}

fn write_map(dir: &Path, name: &str, value: f32) -> PathBuf {
    let p = dir.join(name);
    write_exr(&p, &LinearImage::filled(32, 16, 3, value).unwrap(), true).unwrap();
    p
}

/// Runs `lights` and returns its light vector, every value checked finite.
fn finite_vector(args: &[&str]) -> Vec<f64> {
    let o = capture(args);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8(o.stdout).unwrap();
    assert!(!text.contains("null"), "{text}");
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let mut all = vec![];
    for c in ["r", "g", "b"] {
        for x in v[c].as_array().unwrap() {
            let x = x.as_f64().expect("a number");
            assert!(x.is_finite(), "{text}");
            all.push(x);
        }
    }
    all
}

#[test]
fn lights_never_prints_non_finite_intensities() {
    let dir = temp_dir("finite");
    let rig = write_rig(&dir, 20);
    let r = rig.to_str().unwrap();
    // A map of samples near f32::MAX: the mean is finite, so it is printed.
    let big = write_map(&dir, "big.exr", 3e38);
    let v = finite_vector(&["lights", "--env", big.to_str().unwrap(), "--rig", r]);
    assert!(v.iter().all(|x| (x / 3e38 - 1.0).abs() < 1e-3), "{v:?}");
    // RGBE ff ff ff ff, the largest Radiance pixel (about 1.7e38).
    let hdr = dir.join("max.hdr");
    let mut bytes = b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 4 +X 8\n".to_vec();
    bytes.extend_from_slice(&[0xff; 4 * 32]);
    std::fs::write(&hdr, bytes).unwrap();
    finite_vector(&["lights", "--env", hdr.to_str().unwrap(), "--rig", r]);
    // 2^1.5 times it overflows f32: refused, naming what overflowed.
    let o = capture(&[
        "lights",
        "--env",
        hdr.to_str().unwrap(),
        "--rig",
        r,
        "--exposure",
        "1.5",
    ]);
    refused(&o, &["max.hdr", "overflows", "channel"]);
    let one = write_map(&dir, "one.exr", 1.0);
    let o = capture(&[
        "lights",
        "--env",
        one.to_str().unwrap(),
        "--rig",
        r,
        "--exposure",
        "200",
    ]);
    refused(&o, &["one.exr", "200 EV", "overflows"]);
}

#[test]
fn negative_samples_of_a_lossless_map_are_called_what_they_are() {
    let dir = temp_dir("negative");
    let rig = write_rig(&dir, 20);
    let p = dir.join("neg.exr");
    let data = (0..32 * 16 * 3)
        .map(|k| if k % 7 == 0 { -0.5 } else { 1.0 })
        .collect();
    write_exr(&p, &LinearImage::new(32, 16, 3, data).unwrap(), true).unwrap();
    let o = capture(&[
        "lights",
        "--env",
        p.to_str().unwrap(),
        "--rig",
        rig.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(
        e.contains("negative samples in a file without lossy compression"),
        "{e}"
    );
    assert!(!e.contains("(lossy compression)"), "{e}");
}

#[test]
fn huge_map_headers_are_refused_by_name() {
    let dir = temp_dir("huge");
    let rig = write_rig(&dir, 20);
    let p = dir.join("huge.hdr");
    let mut bytes = b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 100000 +X 100000\n".to_vec();
    bytes.extend_from_slice(&[0x80; 64]);
    std::fs::write(&p, bytes).unwrap();
    let o = capture(&[
        "lights",
        "--env",
        p.to_str().unwrap(),
        "--rig",
        rig.to_str().unwrap(),
    ]);
    refused(&o, &["huge.hdr", "resolution line", "16384x8192"]);
}

#[test]
fn rigs_past_the_light_limit_are_refused_quickly() {
    let dir = temp_dir("rig");
    let map = write_map(&dir, "one.exr", 1.0);
    let out = dir.join("s.jsonl");
    for n in [4097, 1_000_000] {
        let rig = write_rig(&dir, n);
        let r = rig.to_str().unwrap();
        let start = Instant::now();
        let o = capture(&["lights", "--env", map.to_str().unwrap(), "--rig", r]);
        refused(&o, &["4096", "lights"]);
        let o = capture(&[
            "plan",
            "--rig",
            r,
            "--frames",
            "100",
            "--out",
            out.to_str().unwrap(),
        ]);
        refused(&o, &["4096", "lights"]);
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "{n} lights: {:?}",
            start.elapsed()
        );
        assert!(!out.exists());
    }
}

#[test]
fn plans_past_the_frame_limit_are_refused_quickly() {
    let dir = temp_dir("frames");
    let rig = write_rig(&dir, 64);
    let out = dir.join("s.jsonl");
    let start = Instant::now();
    let o = capture(&[
        "plan",
        "--rig",
        rig.to_str().unwrap(),
        "--frames",
        "100000000",
        "--out",
        out.to_str().unwrap(),
    ]);
    refused(&o, &["100000000 frames", "100000"]);
    assert!(start.elapsed() < Duration::from_secs(10));
    assert!(!out.exists());
}

#[test]
fn synth_past_the_frame_limit_is_refused_quickly() {
    let dir = temp_dir("synth");
    let out = dir.join("data");
    let o = capture(&[
        "synth",
        "--preset",
        "tiny",
        "--frames",
        "100000000",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    refused(&o, &["--frames 100000000", "100000"]);
    assert!(!out.exists());
}

#[test]
fn render_scene_takes_the_documented_background_form() {
    let dir = temp_dir("background");
    let rig = write_rig(&dir, 1);
    let scene = dir.join("head.scene");
    demo_head(4, 2, 0).unwrap().save(&scene).unwrap();
    let out = dir.join("head.png");
    let run = |bg: &str| {
        capture(&[
            "render-scene",
            scene.to_str().unwrap(),
            "--rig",
            rig.to_str().unwrap(),
            "--camera",
            "demo",
            "--out",
            out.to_str().unwrap(),
            "--background",
            bg,
        ])
    };
    let o = run("0,0.5,1");
    assert!(o.status.success(), "{}", stderr(&o));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(report["background"], serde_json::json!([0.0, 0.5, 1.0]));
    for bad in ["0,0.5", "0,x,1", "0,-1,1"] {
        let o = run(bad);
        refused(&o, &["--background"]);
    }
}

#[test]
fn render_scene_refuses_a_scene_whose_voxel_count_overflows() {
    let dir = temp_dir("overflow");
    let rig = write_rig(&dir, 1);
    let bytes = demo_head(2, 2, 0).unwrap().to_bytes().unwrap();
    let h = u32::from_le_bytes(bytes[8..12].try_into().unwrap()) as usize;
    let mut header: serde_json::Value = serde_json::from_slice(&bytes[12..12 + h]).unwrap();
    header["m"] = (1u64 << 21).into();
    let json = serde_json::to_vec(&header).unwrap();
    let mut crafted = bytes[..8].to_vec();
    crafted.extend_from_slice(&(json.len() as u32).to_le_bytes());
    crafted.extend_from_slice(&json);
    let scene = dir.join("big.scene");
    std::fs::write(&scene, crafted).unwrap();
    let o = capture(&[
        "render-scene",
        scene.to_str().unwrap(),
        "--rig",
        rig.to_str().unwrap(),
        "--camera",
        "demo",
        "--out",
        dir.join("o.png").to_str().unwrap(),
    ]);
    refused(&o, &["big.scene", "overflows"]);
    assert!(o.status.code().is_some(), "killed by a signal: {o:?}");
    assert_ne!(o.status.code(), Some(101), "panicked: {}", stderr(&o));
}
