//! `eval --package` end to end: a tiny posed dataset with blendshapes, a
//! short fit, its expression model and export; the package scored through
//! ONNX Runtime agrees with `eval --run --as-package` of the run it came
//! from, split by split, on the whole image and on the head; the foreground
//! metrics use the test frames' coverage masks; `sheet` lays out ground
//! truth beside packages' renders; a package scored on a dataset it was not
//! trained on is refused by name.

mod common;

use common::{err, make_dataset_full, ok, tmp};

fn splits(v: &serde_json::Value) -> &serde_json::Map<String, serde_json::Value> {
    v["splits"].as_object().unwrap()
}

#[test]
fn a_package_scores_as_its_run_does() {
    if travatar_ort_testing::runtime("a_package_scores_as_its_run_does").is_none() {
        return;
    }
    let data = make_dataset_full(&tmp("data-pk"), 24, common::N_LIGHTS, true, true, true);
    let other = make_dataset_full(&tmp("data-pk0"), 6, common::N_LIGHTS, true, true, false);
    let runp = tmp("run-pk");
    let pkg = tmp("pk.travatar");
    let (d, r, p) = (
        data.to_str().unwrap(),
        runp.to_str().unwrap(),
        pkg.to_str().unwrap(),
    );
    ok(&common::fit_args(&data, &runp, "20"));
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(runp.join("run.json")).unwrap()).unwrap();
    assert_eq!(info["template"]["method"], "head_pose");
    ok(&[
        "expression",
        "--run",
        r,
        "--data",
        d,
        "--steps",
        "100",
        "--quiet",
    ]);
    ok(&["export", "--run", r, "--out", p]);

    let eval = |extra: &[&str]| -> serde_json::Value {
        let mut a = vec!["eval", "--data", d, "--max-frames", "2", "--quiet"];
        a.extend_from_slice(extra);
        serde_json::from_slice(&ok(&a).stdout).unwrap()
    };
    let run = eval(&["--run", r, "--as-package"]);
    let package = eval(&["--package", p]);
    assert_eq!(run["drive"], "as_package");
    assert_eq!(package["drive"], "package");
    let (a, b) = (splits(&run), splits(&package));
    assert_eq!(
        a.keys().collect::<Vec<_>>(),
        b.keys().collect::<Vec<_>>(),
        "the same splits"
    );
    for (name, m) in a {
        let n = &b[name];
        assert_eq!(m["images"], n["images"], "{name}");
        assert_eq!(m["cameras"], n["cameras"], "{name}");
        for (k, tol) in [("mae", 0.02), ("ssim", 1e-3), ("psnr", 0.05)] {
            let (x, y) = (m[k].as_f64().unwrap(), n[k].as_f64().unwrap());
            assert!((x - y).abs() <= tol, "{name}.{k}: run {x}, package {y}");
            let (x, y) = (
                m["foreground"][k].as_f64().unwrap(),
                n["foreground"][k].as_f64().unwrap(),
            );
            assert!(
                (x - y).abs() <= tol * 4.0,
                "{name}.foreground.{k}: run {x}, package {y}"
            );
        }
        let f = m["foreground_fraction"].as_f64().unwrap();
        assert!(f > 0.0 && f < 1.0, "{name}: foreground fraction {f}");
    }
    // Test frames score on the capture's coverage, training frames on the
    // plate difference.
    assert_eq!(
        a["relight"]["mask_sources"]["coverage"],
        a["relight"]["images"]
    );
    assert_eq!(
        a["train_view"]["mask_sources"]["plate_difference"],
        a["train_view"]["images"]
    );
    // The head is where the error is: the foreground's MAE is above the
    // whole image's, which the exact plates dilute.
    let fg = a["relight"]["foreground"]["mae"].as_f64().unwrap();
    let whole = a["relight"]["mae"].as_f64().unwrap();
    assert!(fg > whole, "foreground MAE {fg} vs whole {whole}");

    // The encoder-driven score of the same run is another drive.
    let enc = eval(&["--run", r]);
    assert_eq!(enc["drive"], "encoder");
    assert!(splits(&enc)["relight"]["head_crop_ssim"].as_f64().unwrap() > 0.0);

    // The contact sheet: one expression ("s") under two maps, ground truth
    // and the package twice: 3 tiles of 32 x 24 a row, 2 rows.
    let sheet = tmp("pk-sheet.png");
    ok(&[
        "sheet",
        "--data",
        d,
        "--package",
        p,
        "--package",
        p,
        "--out",
        sheet.to_str().unwrap(),
    ]);
    let img = image::open(&sheet).unwrap();
    assert_eq!((img.width(), img.height()), (96, 48));

    // Another dataset (no poses, no template) is refused by name.
    let e = err(&[
        "eval",
        "--package",
        p,
        "--data",
        other.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(e.contains("head_pose") && e.contains("pk.travatar"), "{e}");
}
