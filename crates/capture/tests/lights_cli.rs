//! `travatar-capture lights` end to end, on the shipped rig and maps.

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn lights(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_travatar-capture"))
        .arg("lights")
        .args(args)
        .current_dir(root())
        .output()
        .unwrap()
}

fn vector(args: &[&str]) -> serde_json::Value {
    let out = lights(args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("stdout is the light vector as JSON")
}

const RIG: &str = "assets/rigs/lightstage-356.json";

fn channel(v: &serde_json::Value, c: &str) -> Vec<f64> {
    v[c].as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

#[test]
fn prints_one_value_per_light_and_channel() {
    let v = vector(&["--env", "assets/env/sunset.exr", "--rig", RIG]);
    for c in ["r", "g", "b"] {
        let ch = channel(&v, c);
        assert_eq!(ch.len(), 356, "{c}");
        assert!(ch.iter().all(|x| *x >= 0.0 && x.is_finite()));
    }
    // The sky is brighter than the ground: lights above the horizon get more.
    let rig: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(root().join(RIG)).unwrap()).unwrap();
    let ys: Vec<f64> = rig["lights"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l["position"][1].as_f64().unwrap())
        .collect();
    let g = channel(&v, "g");
    let mean = |up: bool| {
        let sel: Vec<f64> = g
            .iter()
            .zip(&ys)
            .filter(|(_, y)| (**y > 600.0) == up && y.abs() > 600.0)
            .map(|(v, _)| *v)
            .collect();
        sel.iter().sum::<f64>() / sel.len() as f64
    };
    assert!(
        mean(true) > 2.0 * mean(false),
        "sky {} ground {}",
        mean(true),
        mean(false)
    );
}

#[test]
fn rotate_and_exposure_flags() {
    let base = vector(&["--env", "assets/env/studio.exr", "--rig", RIG]);
    let turned = vector(&[
        "--env",
        "assets/env/studio.exr",
        "--rig",
        RIG,
        "--rotate",
        "360",
    ]);
    let brighter = vector(&[
        "--env",
        "assets/env/studio.exr",
        "--rig",
        RIG,
        "--exposure",
        "1",
    ]);
    let darker = vector(&[
        "--env",
        "assets/env/studio.exr",
        "--rig",
        RIG,
        "--exposure",
        "-1",
        "--mode",
        "equirect",
    ]);
    for c in ["r", "g", "b"] {
        let (a, t, b, d) = (
            channel(&base, c),
            channel(&turned, c),
            channel(&brighter, c),
            channel(&darker, c),
        );
        for k in 0..356 {
            assert!(
                (t[k] - a[k]).abs() <= 1e-5 * a[k].max(1e-6),
                "rotate 360, light {k}"
            );
            assert!(
                (b[k] - 2.0 * a[k]).abs() <= 1e-5 * a[k].max(1e-6),
                "exposure 1, light {k}"
            );
        }
        assert!(d.iter().sum::<f64>() < a.iter().sum::<f64>());
    }
}

#[test]
fn cells_png_and_warnings() {
    let dir = std::env::temp_dir().join(format!("travatar-lights-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let png = dir.join("cells.png");
    let out = lights(&[
        "--env",
        "assets/env/forest.exr",
        "--rig",
        RIG,
        "--cells-png",
        png.to_str().unwrap(),
    ]);
    assert!(out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("negative samples") && stderr.contains("clamped"),
        "{stderr}"
    );
    assert_eq!(image::image_dimensions(&png).unwrap(), (512, 256));

    // A map too small for the rig: the lights without a pixel are named.
    let tiny = dir.join("tiny.exr");
    exr::prelude::write_rgb_file(&tiny, 8, 4, |x, _| (x as f32, 1.0f32, 1.0f32)).unwrap();
    let out = lights(&["--env", tiny.to_str().unwrap(), "--rig", RIG]);
    assert!(out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("too small") && stderr.contains("ids "),
        "{stderr}"
    );
}

#[test]
fn bad_input_exits_non_zero_naming_the_file() {
    for (args, name) in [
        (
            vec!["--env", "assets/env/missing.exr", "--rig", RIG],
            "missing.exr",
        ),
        (
            vec!["--env", "assets/env/README.md", "--rig", RIG],
            "README.md",
        ),
        (
            vec![
                "--env",
                "assets/env/studio.exr",
                "--rig",
                "assets/env/studio.stats.json",
            ],
            "studio.stats.json",
        ),
    ] {
        let out = lights(&args);
        assert!(!out.status.success(), "{args:?} succeeded");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(name), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
}

#[test]
#[cfg(unix)] // "No such file or directory" is the Unix wording
fn missing_env_prints_the_os_error_once() {
    let missing = std::env::temp_dir().join("travatar-capture-no-such-map.exr");
    let out = lights(&["--env", missing.to_str().unwrap(), "--rig", RIG]);
    assert!(!out.status.success(), "a missing map succeeded");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("travatar-capture-no-such-map.exr"),
        "{stderr}"
    );
    assert_eq!(
        stderr.matches("No such file or directory").count(),
        1,
        "{stderr}"
    );
}
