//! `travatar-train expression` and `export` end to end on a tiny dataset
//! with blendshapes: the expression MLP beats a zero-z baseline on held-out
//! frames, and the exported package reads back with its decoders,
//! expression model, bank and light scale.

mod common;

use common::{make_dataset_with, ok, run, tmp};
use travatar_core::package::Package;

#[test]
fn expression_and_export_make_a_package_that_reads_back() {
    let data = make_dataset_with(&tmp("data-x"), 40, common::N_LIGHTS, false, true);
    let plain = make_dataset_with(&tmp("data-x0"), 12, common::N_LIGHTS, false, false);
    let runp = tmp("run-x");
    let (d, r) = (data.to_str().unwrap(), runp.to_str().unwrap());
    ok(&[
        "fit",
        "--data",
        d,
        "--preset",
        "tiny",
        "--out",
        r,
        "--iters",
        "30",
        "--warmup",
        "10",
        "--lr",
        "1e-3",
        "--preview-every",
        "0",
        "--quiet",
    ]);
    // A dataset without blendshapes is refused by name.
    let e = run(&[
        "expression",
        "--run",
        r,
        "--data",
        plain.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(!e.status.success());
    let msg = String::from_utf8_lossy(&e.stderr);
    assert!(
        msg.contains("blendshapes.csv")
            || msg.contains("not the one")
            || msg.contains("does not match"),
        "{msg}"
    );

    let o = ok(&[
        "expression",
        "--run",
        r,
        "--data",
        d,
        "--steps",
        "800",
        "--quiet",
    ]);
    let rep: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(rep["matched_blendshapes"], 3, "{rep}");
    assert_eq!(rep["held_out_frames"], 4, "{rep}");
    let (mlp, zero) = (
        rep["held_out_mse"].as_f64().unwrap(),
        rep["zero_z_mse"].as_f64().unwrap(),
    );
    assert!(mlp < zero, "held-out MSE {mlp} vs zero-z {zero}");
    assert!(runp.join("expression.safetensors").is_file());

    let pkg = tmp("x.travatar");
    ok(&[
        "export",
        "--run",
        r,
        "--out",
        pkg.to_str().unwrap(),
        "--bank",
        "8",
    ]);
    let p = Package::read(&pkg).unwrap();
    assert_eq!(p.manifest.config.n_lights, common::N_LIGHTS);
    assert_eq!(p.manifest.expression_bank.len(), 8);
    assert!(
        p.manifest
            .expression_bank
            .iter()
            .all(|c| c.z.len() == p.manifest.config.z_dim)
    );
    let ex = p
        .manifest
        .expression
        .as_ref()
        .expect("expression.onnx in the manifest");
    assert_eq!(ex.blendshapes.len(), 52);
    assert!(p.expression.is_some());
    assert!(p.manifest.light_scale.mean_sum > 0.0);
    assert!(p.manifest.config.radiance_per_light > 0.0);
    assert!(p.manifest.provenance.iterations == 30);

    // Bad input: no run.
    let e = run(&[
        "export",
        "--run",
        "/nonexistent/run",
        "--out",
        pkg.to_str().unwrap(),
    ]);
    assert!(!e.status.success());
    assert!(String::from_utf8_lossy(&e.stderr).contains("run.json"));
    // A malformed weight override is refused by name.
    let e = run(&[
        "fit",
        "--data",
        d,
        "--preset",
        "tiny",
        "--out",
        tmp("run-w").to_str().unwrap(),
        "--weight",
        "lapl=1",
        "--quiet",
    ]);
    assert!(String::from_utf8_lossy(&e.stderr).contains("unknown loss \"lapl\""));
}
