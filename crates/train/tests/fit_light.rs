//! The light terms of `fit` that are not the paper's: `--weight
//! positivity=W` logs and weighs the light-positivity term, and
//! `--ambient-fade F` records its fade in run.json, fades the ambient term
//! over the run, and a checkpoint past the fade opens (eval, export) with
//! the term gone; a fraction outside [0, 1] is refused by name. A run
//! records how many single lights the positivity term draws a step (one
//! for new runs, `--positivity-lights N` another count) and keeps it; a
//! run.json without it (written before the choice) draws two, and a count
//! outside 1 to the run's lights is refused by name, in run.json and on
//! the command line, as is a resume asking for another count.

mod common;

use burn::prelude::Device;
use common::{csv_rows, err, fit, fit_args, make_dataset, run_json, tmp};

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
    let info = run_json(&out);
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

/// Sets `RUN/run.json`'s `positivity_lights` (removes it for `None`).
fn set_positivity_lights(run: &std::path::Path, lights: Option<usize>) {
    common::edit_run_json(run, |v| {
        match lights {
            Some(n) => v.insert("positivity_lights".into(), n.into()),
            None => v.remove("positivity_lights"),
        };
    });
}

#[test]
fn a_run_keeps_the_positivity_lights_it_recorded_and_old_runs_draw_two() {
    let data = make_dataset(&tmp("data-poslights"), 4, common::N_LIGHTS, false);
    // The schedule over the whole 4 iterations, so a run stopped at 2
    // resumes into the same one.
    let args = [
        "--weight",
        "positivity=1",
        "--warmup",
        "1",
        "--lr-decay-iters",
        "4",
        "--preview-every",
        "0",
    ];
    let new = tmp("run-poslights-new");
    fit(&data, &new, 4, &args);
    let info = run_json(&new);
    assert_eq!(
        info["positivity_lights"],
        travatar_train::train::objective::POSITIVITY_LIGHTS
    );
    assert_eq!(info["positivity_lights"], 1);
    // The same run stopped at 2 and resumed to 4 as a run written before the
    // choice (no field), and as one that says 2: alike, and unlike the
    // one-light run from iteration 2 on.
    let resumed = |name: &str, lights: Option<usize>| {
        let run = tmp(name);
        fit(&data, &run, 2, &args);
        set_positivity_lights(&run, lights);
        fit(
            &data,
            &run,
            4,
            &["--resume", "--warmup", "1", "--preview-every", "0"],
        );
        (csv_rows(&run), run)
    };
    let (old, _) = resumed("run-poslights-old", None);
    let (two, _) = resumed("run-poslights-two", Some(2));
    let one = csv_rows(&new);
    assert_eq!(old, two, "a run.json without the field draws two lights");
    assert_eq!(
        old[..2],
        one[..2],
        "the first two iterations are the same run"
    );
    assert_ne!(old[2..], one[2..], "two lights a step train differently");
    let (again, run) = resumed("run-poslights-one", Some(1));
    assert_eq!(again, one, "the recorded one light resumes exactly");
    // `--positivity-lights 2` gives a new run the old runs' draw from its
    // first iteration on, and its resume keeps it.
    let flag = tmp("run-poslights-flag");
    let mut two_args = args.to_vec();
    two_args.extend(["--positivity-lights", "2"]);
    fit(&data, &flag, 4, &two_args);
    assert_eq!(run_json(&flag)["positivity_lights"], 2);
    assert_ne!(csv_rows(&flag)[1], one[1], "two lights from iteration 0");
    let parts = tmp("run-poslights-flag-parts");
    fit(&data, &parts, 2, &two_args);
    fit(
        &data,
        &parts,
        4,
        &["--resume", "--warmup", "1", "--preview-every", "0"],
    );
    assert_eq!(
        csv_rows(&parts),
        csv_rows(&flag),
        "the resume keeps two lights"
    );
    let mut other = fit_args(&data, &flag, "5");
    other.extend(["--resume", "--positivity-lights", "1"]);
    let e = err(&other);
    assert!(e.contains("draws 2 positivity lights a step, not 1"), "{e}");
    for bad in ["0", "17"] {
        common::new_run_refused(
            &data,
            &format!("run-poslights-bad{bad}"),
            "--positivity-lights",
            bad,
            &format!("--positivity-lights {bad}: expected 1 to 16"),
        );
    }
    // A count the run cannot draw is refused by name.
    for bad in [0, common::N_LIGHTS + 1] {
        set_positivity_lights(&run, Some(bad));
        let mut a = fit_args(&data, &run, "5");
        a.push("--resume");
        let e = err(&a);
        assert!(
            e.contains(&format!(
                "run.json: positivity_lights {bad}: expected 1 to {}",
                common::N_LIGHTS
            )),
            "{e}"
        );
    }
}
