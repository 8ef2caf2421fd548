//! `travatar-train expression` refuses zero or absurd sizes and non-finite
//! learning rates up front, and a fit that diverges writes nothing: the
//! run's earlier expression model stays in place.

mod common;

use common::{err, make_dataset_with, ok, run, tmp};

#[test]
fn bad_sizes_and_learning_rates_are_refused_up_front() {
    let runp = tmp("run-none");
    let data = tmp("data-none");
    let (r, d) = (runp.to_str().unwrap(), data.to_str().unwrap());
    for (flag, value, words) in [
        ("--hidden", "0", &["--hidden 0", "4096"][..]),
        ("--hidden", "1000000", &["--hidden 1000000", "4096"][..]),
        ("--steps", "0", &["--steps 0"][..]),
        ("--lr", "nan", &["--lr NaN", "finite"][..]),
        ("--lr", "inf", &["--lr inf", "finite"][..]),
        ("--lr", "0", &["--lr 0", "> 0"][..]),
        ("--lr", "-1e-3", &["--lr -0.001", "> 0"][..]),
    ] {
        let arg = format!("{flag}={value}");
        let e = err(&["expression", "--run", r, "--data", d, &arg, "--quiet"]);
        for w in words {
            assert!(e.contains(w), "{flag} {value}: {w:?} not in {e}");
        }
        assert!(!e.contains("panicked"), "{e}");
    }
}

#[test]
fn a_diverging_fit_fails_and_keeps_the_earlier_model() {
    let data = make_dataset_with(&tmp("data-div"), 40, common::N_LIGHTS, false, true);
    let runp = tmp("run-div");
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
        "4",
        "--warmup",
        "2",
        "--preview-every",
        "0",
        "--quiet",
    ]);
    let expr = |lr: &str| {
        run(&[
            "expression",
            "--run",
            r,
            "--data",
            d,
            "--steps",
            "20",
            "--hidden",
            "16",
            "--lr",
            lr,
            "--quiet",
        ])
    };
    let o = expr("1e-3");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let weights = runp.join("expression.safetensors");
    let report = runp.join("expression.json");
    let (w0, r0) = (
        std::fs::read(&weights).unwrap(),
        std::fs::read(&report).unwrap(),
    );
    // Adam steps of 1e30 overflow f32 within a few steps.
    let o = expr("1e30");
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "diverged fit succeeded: {e}");
    assert!(e.contains("nothing written"), "{e}");
    assert!(!e.contains("panicked"), "{e}");
    assert!(o.stdout.is_empty());
    assert_eq!(std::fs::read(&weights).unwrap(), w0, "weights replaced");
    assert_eq!(std::fs::read(&report).unwrap(), r0, "report replaced");
}
