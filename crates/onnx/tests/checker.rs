//! ONNX's own checker on the models the builder writes.
//!
//! Set `TRAVATAR_ONNX_PYTHON` to a Python that has the `onnx` package
//! (e.g. `python3 -m venv /work/venv-onnx && /work/venv-onnx/bin/pip install
//! onnx`, then `TRAVATAR_ONNX_PYTHON=/work/venv-onnx/bin/python`): the test
//! then writes every test case's model (at opsets 17 and 18) and runs
//! `onnx.checker.check_model(path, full_check=True)` on each (full_check
//! includes strict shape inference), and fails on any complaint. Without the
//! variable it prints a note and passes: CI has no onnx package.

mod common;

use std::path::PathBuf;
use std::process::Command;

const SCRIPT: &str = r#"
import sys, onnx
bad = 0
for path in sys.argv[1:]:
    try:
        onnx.checker.check_model(path, full_check=True)
        m = onnx.load(path)
        inferred = onnx.shape_inference.infer_shapes(m, check_type=True, strict_mode=True)
        print("ok", path, "ir", m.ir_version, "opset", m.opset_import[0].version)
    except Exception as e:
        bad += 1
        print("FAIL", path, type(e).__name__, e)
print("onnx", onnx.__version__, "checked", len(sys.argv) - 1, "models,", bad, "failed")
sys.exit(1 if bad else 0)
"#;

#[test]
fn models_pass_the_onnx_checker() {
    let Some(python) = std::env::var_os("TRAVATAR_ONNX_PYTHON") else {
        eprintln!(
            "note: skipping the ONNX checker test: set TRAVATAR_ONNX_PYTHON to a python with \
             the `onnx` package to run it"
        );
        return;
    };
    let dir = std::env::temp_dir().join(format!("travatar-onnx-checker-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut paths: Vec<PathBuf> = vec![];
    for case in common::all_cases() {
        let name = case.name.clone();
        let m17 = case.model.clone();
        for (opset, model) in [(17, m17), (18, case.model.opset(18))] {
            let path = dir.join(format!("{name}-opset{opset}.onnx"));
            std::fs::write(&path, model.to_bytes().unwrap()).unwrap();
            paths.push(path);
        }
    }
    let out = Command::new(&python)
        .arg("-c")
        .arg(SCRIPT)
        .args(&paths)
        .output()
        .unwrap_or_else(|e| panic!("running {}: {e}", PathBuf::from(&python).display()));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    eprintln!("{stdout}{stderr}");
    assert!(
        out.status.success(),
        "the ONNX checker rejected models:\n{stdout}{stderr}"
    );
    assert!(stdout.contains(&format!("checked {} models, 0 failed", paths.len())));
    std::fs::remove_dir_all(&dir).ok();
}
