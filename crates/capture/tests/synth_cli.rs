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
