//! `travatar-capture plan` run as a user runs it.

use std::path::{Path, PathBuf};
use std::process::Command;
use travatar_core::pattern::{FrameKind, Neighbours, read_schedule};
use travatar_core::rig::{Light, Rig};

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("travatar-plan-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `n` lights on a Fibonacci sphere of radius 1800 mm, saved as rig.json.
fn write_rig(dir: &Path, n: usize) -> (PathBuf, Rig) {
    let lights = travatar_core::rig::stage::fibonacci_sphere(n)
        .into_iter()
        .enumerate()
        .map(|(i, d)| Light {
            id: 100 + i as u32,
            position: (d * 1800.0).to_array(),
        })
        .collect();
    let rig = Rig {
        version: 1,
        units: "mm".into(),
        lights,
        cameras: vec![],
    };
    let path = dir.join("rig.json");
    rig.save(&path).unwrap();
    (path, rig)
}

fn plan(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_travatar-capture"))
        .arg("plan")
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn plan_writes_a_valid_schedule() {
    let dir = temp_dir("ok");
    let (rig_path, rig) = write_rig(&dir, 64);
    let out = dir.join("sub/schedule.jsonl");
    let run = |seed: &str| {
        let o = plan(&[
            "--rig",
            rig_path.to_str().unwrap(),
            "--frames",
            "150",
            "--group",
            "5",
            "--base",
            "0.1",
            "--seed",
            seed,
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(
            o.status.success(),
            "stderr: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        (
            String::from_utf8(o.stderr).unwrap(),
            std::fs::read_to_string(&out).unwrap(),
        )
    };
    let (stderr, text) = run("9");
    assert_eq!(stderr.lines().count(), 1, "one-line summary: {stderr}");
    assert!(
        stderr.contains("150 frames")
            && stderr.contains("7.50 s")
            && stderr.contains("5 of 64 lights"),
        "{stderr}"
    );
    let frames = read_schedule(&out, 64).unwrap();
    assert_eq!(frames.len(), 150);
    let nb = Neighbours::new(&rig).unwrap();
    for f in &frames {
        assert_eq!(f.kind, FrameKind::Group);
        let c = f.centre.unwrap();
        let mut on: Vec<usize> = (0..64).filter(|&j| f.light[j] == 1.0).collect();
        let mut want = nb.group_members(c, 5).unwrap();
        on.sort();
        want.sort();
        assert_eq!(on, want);
        assert!(f.light.iter().all(|&v| v == 1.0 || v == 0.1));
    }
    let first: std::collections::HashSet<_> = frames[..64].iter().map(|f| f.centre).collect();
    assert_eq!(first.len(), 64);
    // Same seed, same file; another seed, another file.
    assert_eq!(run("9").1, text);
    assert_ne!(run("10").1, text);
    // Defaults: k = 7, base 0.05, seed 0.
    let o = plan(&[
        "--rig",
        rig_path.to_str().unwrap(),
        "--frames",
        "3",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    let frames = read_schedule(&out, 64).unwrap();
    assert!(
        frames
            .iter()
            .all(|f| f.light.iter().filter(|&&v| v == 1.0).count() == 7)
    );
    assert!(
        frames
            .iter()
            .all(|f| f.light.iter().filter(|&&v| v == 0.05).count() == 57)
    );
    let names: Vec<_> = std::fs::read_dir(dir.join("sub"))
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names.len(), 1, "atomic write left a temp file: {names:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn plan_bad_input_exits_non_zero_naming_the_problem() {
    let dir = temp_dir("bad");
    let missing = dir.join("no-such-rig.json");
    let out = dir.join("s.jsonl");
    let o = plan(&[
        "--rig",
        missing.to_str().unwrap(),
        "--frames",
        "10",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains(missing.to_str().unwrap()), "{err}");
    assert!(!out.exists());

    let (rig_path, _) = write_rig(&dir, 6);
    let o = plan(&[
        "--rig",
        rig_path.to_str().unwrap(),
        "--frames",
        "10",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("group size 7 is larger than the rig's 6 lights"),
        "{err}"
    );
    for (flag, val, want) in [
        ("--base", "2", "base level"),
        ("--frames", "0", "at least 1 frame"),
    ] {
        let mut args = vec![
            "--rig",
            rig_path.to_str().unwrap(),
            "--group",
            "3",
            "--out",
            out.to_str().unwrap(),
        ];
        if flag != "--frames" {
            args.extend(["--frames", "5"]);
        }
        args.extend([flag, val]);
        let o = plan(&args);
        assert!(!o.status.success());
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(want), "{err}");
    }
    assert!(!out.exists());
    std::fs::remove_dir_all(&dir).unwrap();
}
