//! `travatar-capture synth` run as a user runs it.

use std::process::Command;

#[test]
fn synth_cli_writes_a_dataset_and_refuses_bad_input() {
    let dir = std::env::temp_dir().join(format!("travatar-synth-cli-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = Command::new(env!("CARGO_BIN_EXE_travatar-capture"))
        .args([
            "synth", "--preset", "tiny", "--frames", "4", "--quiet", "--out",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("4 frames"));
    travatar_core::dataset::Dataset::open(&dir).unwrap();
    let bad = Command::new(env!("CARGO_BIN_EXE_travatar-capture"))
        .args(["synth", "--preset", "huge", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(!bad.status.success());
    let missing = Command::new(env!("CARGO_BIN_EXE_travatar-capture"))
        .args([
            "synth",
            "--preset",
            "tiny",
            "--frames",
            "2",
            "--quiet",
            "--env-dir",
            "/nonexistent",
            "--out",
        ])
        .arg(dir.join("x"))
        .output()
        .unwrap();
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("environment map"));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Every file under `dir`, as (path relative to `dir`, bytes), sorted.
fn files_under(dir: &std::path::Path) -> Vec<(std::path::PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((
                    p.strip_prefix(dir).unwrap().to_path_buf(),
                    std::fs::read(&p).unwrap(),
                ));
            }
        }
    }
    out.sort();
    out
}

/// `--train-light env` lights the training frames with the shipped training
/// environments (grey, at most full power, a group frame's total before
/// clipping), keeps the test frames byte for byte, and refuses a folder
/// without maps.
#[test]
fn synth_env_training_light_keeps_the_test_frames() {
    let root = std::env::temp_dir().join(format!("travatar-synth-env-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let run = |out: &std::path::Path, extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_travatar-capture"))
            .args(["synth", "--preset", "tiny", "--frames", "6", "--quiet"])
            .args(extra)
            .arg("--out")
            .arg(out)
            .output()
            .unwrap()
    };
    let (groups, env) = (root.join("groups"), root.join("env"));
    for (dir, extra) in [(&groups, &[][..]), (&env, &["--train-light", "env"][..])] {
        let o = run(dir, extra);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let g = travatar_core::dataset::Dataset::open(&groups).unwrap();
    let e = travatar_core::dataset::Dataset::open(&env).unwrap();
    let total: f32 = g.frames()[0].light.iter().sum();
    let mut distinct = std::collections::BTreeSet::new();
    for (fg, fe) in g.frames().iter().zip(e.frames()) {
        assert_ne!(fg.light, fe.light);
        assert!(fe.light.iter().all(|&v| (0.0..=1.0).contains(&v)));
        let s: f32 = fe.light.iter().sum();
        assert!(s > 0.0 && s <= total * 1.0001, "{s} vs {total}");
        // Not a group pattern: many levels, not just 1.0 and the base.
        let levels: std::collections::BTreeSet<u32> =
            fe.light.iter().map(|v| v.to_bits()).collect();
        assert!(levels.len() > 20, "{}", levels.len());
        distinct.insert(fe.light.iter().map(|v| v.to_bits()).collect::<Vec<_>>());
    }
    assert!(distinct.len() > 1, "every frame got the same environment");
    let notes = e.manifest().provenance.notes.join("\n");
    assert!(notes.contains("environment maps"), "{notes}");
    assert_eq!(g.manifest().gain, e.manifest().gain);
    let (tg, te) = (
        files_under(&groups.join("test")),
        files_under(&env.join("test")),
    );
    assert!(!tg.is_empty());
    assert!(tg == te, "the test frames differ between the two captures");

    let empty = root.join("no-maps");
    std::fs::create_dir_all(&empty).unwrap();
    let o = run(
        &root.join("x"),
        &[
            "--train-light",
            "env",
            "--train-env-dir",
            empty.to_str().unwrap(),
        ],
    );
    assert!(!o.status.success());
    let msg = String::from_utf8_lossy(&o.stderr);
    assert!(
        msg.contains("no environment maps") && msg.contains("no-maps"),
        "{msg}"
    );
    let o = run(
        &root.join("y"),
        &["--train-env-dir", empty.to_str().unwrap()],
    );
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--train-light env"));
    std::fs::remove_dir_all(&root).unwrap();
}
