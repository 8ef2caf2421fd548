//! The light terms of `fit` that are not the paper's: `--weight
//! positivity=W` logs and weighs the light-positivity term, and
//! `--ambient-fade F` records its fade in run.json, fades the ambient term
//! over the run, and a checkpoint past the fade opens (eval, export) with
//! the term gone; a fraction outside [0, 1] is refused by name.

mod common;

use burn::prelude::Device;
use common::{err, fit, make_dataset, tmp};

#[test]
fn positivity_is_logged_and_the_ambient_term_fades_out() {
    let data = make_dataset(&tmp("data-light"), 4, common::N_LIGHTS, false);
    let out = tmp("run-light");
    let o = fit(
        &data,
        &out,
        6,
        &[
            "--weight",
            "positivity=1",
            "--ambient-fade",
            "0.5",
            "--warmup",
            "1",
        ],
    );
    assert!(o.status.success());
    let csv = std::fs::read_to_string(out.join("losses.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().collect();
    let k = rows[0]
        .split(',')
        .position(|c| c == "positivity")
        .expect("a positivity column");
    for r in &rows[1..] {
        let v: f64 = r.split(',').nth(k).unwrap().parse().unwrap();
        assert!(v.is_finite() && v >= 0.0, "positivity {v} in {r}");
    }
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).unwrap()).unwrap();
    assert_eq!(info["ambient_fade"]["from"], 1);
    assert_eq!(info["ambient_fade"]["to"], 3);
    assert_eq!(info["config"]["loss"]["positivity"], 1.0);
    let fitted = travatar_train::run::open_fitted(&out, None, &Device::flex()).unwrap();
    assert_eq!(fitted.iteration, 6);
    assert_eq!(
        fitted.model.appearance.ambient, 0.0,
        "past the fade the term is gone"
    );

    let bad = tmp("run-light-bad");
    let e = err(&[
        "fit",
        "--data",
        data.to_str().unwrap(),
        "--preset",
        "tiny",
        "--out",
        bad.to_str().unwrap(),
        "--ambient-fade",
        "1.5",
        "--quiet",
    ]);
    assert!(e.contains("--ambient-fade 1.5"), "{e}");
    // A run that cannot start leaves nothing behind: the folder takes a new one.
    assert!(!bad.join("template.glb").exists() && !bad.join("run.json").exists());
    fit(&data, &bad, 1, &["--preview-every", "0"]);
}
