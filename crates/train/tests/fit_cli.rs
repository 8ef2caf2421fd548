//! `travatar-train fit` and `eval` end to end on a tiny synthetic dataset
//! (CPU, tiny preset): the loss falls, a resume equals the uninterrupted
//! run row for row, corrupt checkpoints and mismatched datasets are refused,
//! and eval prints the metrics of every split as JSON.

mod common;

use std::path::Path;

use common::{csv_rows, err, fit, make_dataset, ok, run, run_json, tmp};

fn column(rows: &[String], name: &str) -> Vec<f64> {
    let h: Vec<&str> = rows[0].split(',').collect();
    let k = h.iter().position(|c| *c == name).unwrap();
    rows[1..]
        .iter()
        .map(|r| r.split(',').nth(k).unwrap().parse().unwrap())
        .collect()
}

#[test]
fn a_short_fit_lowers_the_loss_and_eval_reports_every_split() {
    let data = make_dataset(&tmp("data-a"), 4, common::N_LIGHTS, true);
    let out = tmp("run-a");
    let t = std::time::Instant::now();
    // The paper's lr (1e-4) needs thousands of iterations; 5e-4 shows the
    // fall in 150.
    fit(
        &data,
        &out,
        150,
        &[
            "--lr",
            "5e-4",
            "--preview-every",
            "150",
            "--checkpoint-every",
            "50",
            "--warmup",
            "20",
        ],
    );
    eprintln!("150 tiny iterations: {:.1} s", t.elapsed().as_secs_f64());
    for f in [
        "run.json",
        "template.glb",
        "checkpoint.bin",
        "losses.csv",
        "losses.png",
        "timing.csv",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    assert!(out.join("preview/iter_0000150.png").is_file());
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).unwrap()).unwrap();
    assert_eq!(info["template"]["method"], "visual_hull");
    assert_eq!(info["config"]["n_lights"], 16);
    assert!(!info["held_out_cameras"].as_array().unwrap().is_empty());
    let rows = csv_rows(&out);
    assert_eq!(rows.len(), 151);
    let l1 = column(&rows, "l1");
    let first: f64 = l1[..10].iter().sum::<f64>() / 10.0;
    let last: f64 = l1[l1.len() - 10..].iter().sum::<f64>() / 10.0;
    // Four rays in five are on the head, where the error is, and the rate
    // decays to a tenth over the 150 iterations: L1 falls by about 30 %
    // (0.703 measured), where uniform rays at a constant rate fell further.
    assert!(last < 0.75 * first, "L1 {first} -> {last}");
    let total = column(&rows, "total");
    assert!(total.iter().all(|v| v.is_finite()));

    let o = ok(&[
        "eval",
        "--run",
        out.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--quiet",
    ]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let splits = v["splits"].as_object().unwrap();
    for s in [
        "novel_view",
        "train_view",
        "relight",
        "relight:studio",
        "relight:forest",
    ] {
        let m = &splits[s];
        for k in ["mae", "psnr", "ssim"] {
            assert!(m[k].as_f64().unwrap().is_finite(), "{s}.{k}: {m}");
        }
        assert!(m["frames"].as_u64().unwrap() >= 1, "{s}");
    }
    assert_eq!(splits["relight"]["frames"], 2);
    assert_eq!(v["iteration"], 150);
}

#[test]
fn a_resumed_run_equals_the_uninterrupted_one() {
    let data = make_dataset(&tmp("data-r"), 3, common::N_LIGHTS, false);
    let whole = tmp("run-whole");
    let parts = tmp("run-parts");
    // Patches of 8 px switch the GAN term and its discriminator on; both
    // runs' learning rates decay over the same 16 iterations.
    let common_args = [
        "--patch",
        "8",
        "--preview-every",
        "0",
        "--lr-decay-iters",
        "16",
    ];
    fit(&data, &whole, 16, &common_args);
    fit(&data, &parts, 7, &common_args);
    let mut args = common_args.to_vec();
    args.push("--resume");
    fit(&data, &parts, 16, &args);
    let a = csv_rows(&whole);
    let b = csv_rows(&parts);
    assert!(
        a[0].contains("gan") && a[0].contains("discriminator"),
        "{}",
        a[0]
    );
    assert_eq!(a.len(), 17);
    assert_eq!(
        a, b,
        "the loss rows of a resumed run differ from the uninterrupted run's"
    );
    // Resuming a finished run does nothing and keeps the rows.
    fit(&data, &parts, 16, &args);
    assert_eq!(csv_rows(&parts), a);
    // A new run into an existing one is refused.
    let e = err(&[
        "fit",
        "--data",
        data.to_str().unwrap(),
        "--preset",
        "tiny",
        "--out",
        parts.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(
        e.contains("already holds a run") && e.contains("--resume"),
        "{e}"
    );

    // A corrupt checkpoint is refused, by fit --resume and by eval.
    let ck = parts.join("checkpoint.bin");
    let mut bytes = std::fs::read(&ck).unwrap();
    let n = bytes.len();
    bytes[n / 2] ^= 0x10;
    std::fs::write(&ck, &bytes).unwrap();
    let mut a2 = vec![
        "fit",
        "--data",
        data.to_str().unwrap(),
        "--preset",
        "tiny",
        "--out",
        parts.to_str().unwrap(),
        "--iters",
        "20",
        "--quiet",
    ];
    a2.extend_from_slice(&args);
    let e = err(&a2);
    assert!(
        e.contains("checkpoint.bin") && e.contains("not a usable checkpoint"),
        "{e}"
    );
    let e = err(&[
        "eval",
        "--run",
        parts.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(e.contains("not a usable checkpoint"), "{e}");
    std::fs::write(&ck, &bytes[..n / 3]).unwrap();
    let e = err(&a2);
    assert!(
        e.contains("truncated or corrupt") || e.contains("not a usable checkpoint"),
        "{e}"
    );
}

#[test]
fn mismatched_datasets_and_bad_input_are_refused() {
    let data = make_dataset(&tmp("data-m"), 2, common::N_LIGHTS, false);
    let out = tmp("run-m");
    fit(&data, &out, 2, &["--preview-every", "0"]);
    let o = out.to_str().unwrap();
    // Another light count.
    let other = make_dataset(&tmp("data-m8"), 2, 8, false);
    let e = err(&[
        "fit",
        "--data",
        other.to_str().unwrap(),
        "--preset",
        "tiny",
        "--out",
        o,
        "--iters",
        "4",
        "--resume",
        "--quiet",
    ]);
    assert!(e.contains("8 lights") && e.contains("16"), "{e}");
    let e = err(&[
        "eval",
        "--run",
        o,
        "--data",
        other.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(e.contains("8 lights"), "{e}");
    // The same rig with other frames: an exact resume needs the same data.
    let more = make_dataset(&tmp("data-m3"), 3, common::N_LIGHTS, false);
    let e = err(&[
        "fit",
        "--data",
        more.to_str().unwrap(),
        "--preset",
        "tiny",
        "--out",
        o,
        "--iters",
        "4",
        "--resume",
        "--quiet",
    ]);
    assert!(
        e.contains("not the one the run") && e.contains("3 frames"),
        "{e}"
    );
    // Other image sizes.
    let big = tmp("data-big");
    {
        let rig = common::rig(common::N_LIGHTS, 40, 30);
        let mut w = travatar_core::dataset::DatasetWriter::create(
            &big,
            &rig,
            travatar_core::dataset::DatasetMeta::new("synthetic"),
        )
        .unwrap();
        w.write_frame(travatar_core::dataset::FrameRecord {
            index: 0,
            time: 0.0,
            segment: "s".into(),
            light: vec![1.0; common::N_LIGHTS],
            head_pose: None,
        })
        .unwrap();
        for c in &rig.cameras {
            let img = travatar_core::imageio::LinearImage::filled(40, 30, 3, 0.2).unwrap();
            w.write_image(&c.name, 0, &img).unwrap();
        }
        w.finish().unwrap();
    }
    let e = err(&[
        "eval",
        "--run",
        o,
        "--data",
        big.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(e.contains("40x30") && e.contains("32x24"), "{e}");
    // Bad input: no dataset, no run, unknown preset, --help.
    let e = err(&[
        "fit",
        "--data",
        "/nonexistent/ds",
        "--preset",
        "tiny",
        "--out",
        o,
        "--quiet",
    ]);
    assert!(e.contains("/nonexistent/ds"), "{e}");
    let e = err(&[
        "eval",
        "--run",
        "/nonexistent/run",
        "--data",
        data.to_str().unwrap(),
    ]);
    assert!(e.contains("run.json"), "{e}");
    let e = err(&[
        "fit",
        "--data",
        data.to_str().unwrap(),
        "--preset",
        "huge",
        "--out",
        o,
    ]);
    assert!(e.contains("huge"), "{e}");
    for sub in ["fit", "eval"] {
        let h = ok(&[sub, "--help"]);
        assert!(String::from_utf8_lossy(&h.stdout).contains("--data"));
    }
}

#[test]
fn a_new_run_takes_the_encoder_view_side_it_is_given() {
    let data = make_dataset(&tmp("data-enc"), 2, common::N_LIGHTS, false);
    let out = tmp("run-enc");
    fit(
        &data,
        &out,
        2,
        &["--preview-every", "0", "--encoder-res", "32"],
    );
    assert_eq!(
        run_json(&out)["config"]["encoder_res"],
        32,
        "the tiny preset's is 16"
    );
    // Eval encodes at the run's side.
    let o = out.to_str().unwrap();
    ok(&[
        "eval",
        "--run",
        o,
        "--data",
        data.to_str().unwrap(),
        "--quiet",
    ]);
    // A resume keeps the run's side.
    let mut resume = common::fit_args(&data, &out, "4");
    resume.extend(["--resume", "--encoder-res", "64"]);
    let e = err(&resume);
    assert!(e.contains("encodes 32-pixel views, not 64"), "{e}");
    // Not a power of two: refused, naming the field, and no run is written.
    let bad = tmp("run-enc-bad");
    let mut args = common::fit_args(&data, &bad, "1");
    args.extend(["--encoder-res", "48"]);
    let e = err(&args);
    assert!(e.contains("encoder_res = 48"), "{e}");
    assert!(!bad.join("run.json").exists());
}

#[test]
fn a_new_run_cuts_its_encoder_views_around_the_head_unless_asked_not_to() {
    let data = make_dataset(&tmp("data-crop"), 2, common::N_LIGHTS, false);
    let centre = tmp("run-crop-centre");
    fit(
        &data,
        &centre,
        2,
        &["--preview-every", "0", "--encoder-crop", "centre"],
    );
    assert_eq!(run_json(&centre)["encoder_crop"]["kind"], "centre");
    // The head's squares are the default.
    let out = tmp("run-crop-head");
    fit(&data, &out, 2, &["--preview-every", "0"]);
    let info = run_json(&out);
    assert_eq!(info["encoder_crop"]["kind"], "head");
    let ds = travatar_core::dataset::Dataset::open(&data).unwrap();
    let crop: travatar_train::encoder_crop::EncoderCrop =
        serde_json::from_value(info["encoder_crop"].clone()).unwrap();
    for i in 0..3 {
        let name = info["encoder_cameras"][i].as_str().unwrap();
        let cam = ds.rig().camera(name).unwrap();
        let b = crop.box_of(i, cam.width, cam.height);
        assert!(b.fits(cam.width, cam.height), "{b:?} in {name}");
    }
    // The encoder reads other pixels: the same seed trains differently.
    assert_ne!(
        column(&csv_rows(&out), "l1"),
        column(&csv_rows(&centre), "l1")
    );
    let o = out.to_str().unwrap();
    let d = data.to_str().unwrap();
    ok(&["eval", "--run", o, "--data", d, "--quiet"]);
    // A resume keeps the run's crop.
    let mut resume = common::fit_args(&data, &out, "4");
    resume.extend(["--resume", "--encoder-crop", "centre"]);
    let e = err(&resume);
    assert!(
        e.contains("cuts its encoder views as `head`, not `centre`"),
        "{e}"
    );
    // A box outside its camera's image (a hand-edited run.json) is refused
    // by name, not a panic.
    let mut bad = info.clone();
    bad["encoder_crop"]["boxes"][1]["x0"] = 100000.into();
    std::fs::write(out.join("run.json"), bad.to_string()).unwrap();
    let e = err(&["eval", "--run", o, "--data", d, "--quiet"]);
    let cam = info["encoder_cameras"][1].as_str().unwrap();
    assert!(e.contains("encoder_crop box 1") && e.contains(cam), "{e}");
}

/// The transform decoder's `dscale` channels of the run in `run` at `z = 0`,
/// and the spacing factors of its template's anchors (primitive order).
fn dscale_and_factors(run: &Path) -> (Vec<glam::Vec3>, Vec<glam::Vec3>) {
    use burn::prelude::*;
    let device = Device::flex();
    let fitted = travatar_train::run::fitted::open_fitted(run, None, &device).unwrap();
    let mesh = travatar_core::mesh::load_gltf(&run.join("template.glb")).unwrap();
    let layout =
        travatar_core::primitives::PrimitiveLayout::new(&mesh, fitted.info.config.prim_grid())
            .unwrap();
    let factors = travatar_core::primitives::spacing_factors(&layout, &mesh.positions).unwrap();
    let z = Tensor::<2>::zeros([1, fitted.info.config.z_dim], &device);
    let out: Vec<f32> = fitted
        .model
        .transform
        .forward(z)
        .into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .unwrap();
    let n = factors.len();
    assert_eq!(out.len(), 9 * n);
    let dscale = (0..n)
        .map(|p| glam::Vec3::new(out[6 * n + p], out[7 * n + p], out[8 * n + p]))
        .collect();
    (dscale, factors)
}

#[test]
fn a_new_run_shares_the_base_scale_out_by_the_anchors_spacing_when_asked() {
    let data = make_dataset(&tmp("data-bs"), 2, common::N_LIGHTS, false);
    // One iteration inside the warmup: the geometry is as initialised.
    let spaced = tmp("run-bs-spacing");
    fit(
        &data,
        &spaced,
        1,
        &["--preview-every", "0", "--base-scale", "spacing"],
    );
    assert_eq!(run_json(&spaced)["base_scale"], "spacing");
    let (dscale, factors) = dscale_and_factors(&spaced);
    // The primitives' scale is base_scale(N) x the factor: dscale = ln f / 0.01.
    for (d, f) in dscale.iter().zip(&factors) {
        let want = glam::Vec3::new(f.x.ln(), f.y.ln(), f.z.ln()) * 100.0;
        assert!(d.abs_diff_eq(want, 1e-3), "{d} vs {want}");
    }
    assert!(
        factors.iter().any(|f| (f.x - 1.0).abs() > 0.05),
        "the test template's texels differ in size: {factors:?}"
    );
    // The default is one scale for all.
    let uniform = tmp("run-bs-uniform");
    fit(&data, &uniform, 1, &["--preview-every", "0"]);
    assert_eq!(run_json(&uniform)["base_scale"], "uniform");
    assert!(
        dscale_and_factors(&uniform)
            .0
            .iter()
            .all(|d| *d == glam::Vec3::ZERO)
    );
    // A resume keeps the run's choice.
    let mut resume = common::fit_args(&data, &spaced, "2");
    resume.extend(["--resume", "--base-scale", "uniform"]);
    let e = err(&resume);
    assert!(
        e.contains("started from the spacing base scale, not uniform"),
        "{e}"
    );
}

#[test]
fn a_run_with_several_views_per_frame_resumes_exactly_and_keeps_its_choice() {
    let data = make_dataset(&tmp("data-vpf"), 3, common::N_LIGHTS, false);
    let whole = tmp("run-vpf-whole");
    let parts = tmp("run-vpf-parts");
    // Past the warm-up, so the shared decoders learn from every view; the
    // patches switch the GAN term on.
    let args = [
        "--views-per-frame",
        "3",
        "--warmup",
        "2",
        "--patch",
        "8",
        "--preview-every",
        "0",
        "--lr-decay-iters",
        "8",
    ];
    fit(&data, &whole, 8, &args);
    assert_eq!(run_json(&whole)["views_per_frame"], 3);
    fit(&data, &parts, 5, &args);
    let mut resume = args.to_vec();
    resume.push("--resume");
    fit(&data, &parts, 8, &resume);
    let a = csv_rows(&whole);
    assert_eq!(a.len(), 9);
    assert_eq!(a, csv_rows(&parts), "the resumed run's losses differ");
    // Three views of each of the tiny preset's two frames: six images.
    let timing = std::fs::read_to_string(whole.join("timing.csv")).unwrap();
    let row: Vec<f64> = timing
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .map(|v| v.parse().unwrap())
        .collect();
    let rays = row[2] * row[1];
    let want = 6.0 * 64.0;
    assert!(
        (rays - want).abs() < 1e-6 * want,
        "{rays} rays a step, expected {want}"
    );
    // Not the one-view run.
    let one = tmp("run-vpf-one");
    let mut single = args.to_vec();
    single[1] = "1";
    fit(&data, &one, 8, &single);
    assert_ne!(csv_rows(&one), a);
    // The run evaluates.
    ok(&[
        "eval",
        "--run",
        whole.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--quiet",
    ]);
    // A resume keeps the run's views; more views than training cameras, or
    // none, are refused before a run is written.
    let mut other = common::fit_args(&data, &parts, "9");
    other.extend(["--resume", "--views-per-frame", "2"]);
    let e = err(&other);
    assert!(
        e.contains("renders 3 views per decoded frame, not 2"),
        "{e}"
    );
    // A run.json whose views the rig cannot give is refused, naming the field.
    let json = parts.join("run.json");
    let good = std::fs::read_to_string(&json).unwrap();
    let mut v = run_json(&parts);
    v["views_per_frame"] = 9.into();
    std::fs::write(&json, serde_json::to_string(&v).unwrap()).unwrap();
    let mut again = common::fit_args(&data, &parts, "9");
    again.push("--resume");
    let e = err(&again);
    assert!(
        e.contains("run.json: views_per_frame 9: expected 1 to 5"),
        "{e}"
    );
    std::fs::write(&json, good).unwrap();
    for n in ["6", "0"] {
        common::new_run_refused(
            &data,
            &format!("run-vpf-bad{n}"),
            "--views-per-frame",
            n,
            &format!("--views-per-frame {n}: expected 1 to 5"),
        );
    }
}

#[test]
fn bench_prints_a_row_per_preset_and_device_with_its_views() {
    let data = make_dataset(&tmp("data-bench"), 2, common::N_LIGHTS, false);
    let d = data.to_str().unwrap();
    let table = |views: &str| {
        let out = ok(&[
            "bench",
            "--data",
            d,
            "--preset",
            "tiny",
            "--device",
            "cpu",
            "--steps",
            "2",
            "--warmup",
            "1",
            "--views-per-frame",
            views,
        ]);
        String::from_utf8(out.stdout).unwrap()
    };
    let t = table("2");
    let lines: Vec<&str> = t.lines().collect();
    assert!(
        lines[0].starts_with("| device | adapter | preset | views per frame | steps/s | rays/s |"),
        "{t}"
    );
    let row: Vec<&str> = lines[2].split('|').map(str::trim).collect();
    assert_eq!(&row[1..5], &["cpu", "-", "tiny", "2"], "{t}");
    let steps: f64 = row[5].parse().unwrap();
    let rays: f64 = row[6].parse().unwrap();
    // Two frames of the tiny preset, two views each, 64 rays an image.
    assert!(steps > 0.0 && (rays / steps - 256.0).abs() < 1.0, "{t}");
    let phases: Vec<f64> = row[8..16].iter().map(|v| v.parse().unwrap()).collect();
    assert!(
        phases[1] > 0.0 && phases[5] > 0.0,
        "decoders forward and backward: {t}"
    );
    // More views than training cameras: refused, naming the option.
    let e = err(&[
        "bench",
        "--data",
        d,
        "--preset",
        "tiny",
        "--steps",
        "1",
        "--views-per-frame",
        "9",
    ]);
    assert!(e.contains("--views-per-frame 9"), "{e}");
}

#[test]
fn the_nl_lcl_variant_logs_its_consistency_term_and_nl_env_warns_on_patterns() {
    let data = make_dataset(&tmp("data-lcl"), 2, common::N_LIGHTS, false);
    let out = tmp("run-lcl");
    fit(
        &data,
        &out,
        3,
        &["--variant", "nl-lcl", "--preview-every", "0"],
    );
    let rows = csv_rows(&out);
    let lcl = column(&rows, "lcl");
    assert_eq!(lcl.len(), 3);
    assert!(lcl.iter().all(|v| v.is_finite() && *v > 0.0), "{lcl:?}");
    // nl-env on pattern-lit data trains (it is nl) but says what it needs.
    let o = fit(
        &data,
        &tmp("run-env-on-groups"),
        1,
        &["--variant", "nl-env", "--preview-every", "0"],
    );
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("--train-light env"), "{e}");
}

/// nl-ts learns from a finished `ours` run: the teacher is recorded in
/// run.json, its targets differ from the captured pixels (the l1 of the
/// same nl model and draws differs from plain nl's), a resume equals the
/// uninterrupted run, and a missing, wrong or moved-on teacher is refused.
#[test]
fn the_nl_ts_variant_trains_from_its_teacher_and_resumes_exactly() {
    let data = make_dataset(&tmp("data-ts"), 3, common::N_LIGHTS, false);
    let d = data.to_str().unwrap();
    let teacher = tmp("run-ts-teacher");
    fit(&data, &teacher, 2, &["--preview-every", "0"]);
    let t = teacher.to_str().unwrap();
    let base = |out: &Path| {
        vec![
            "fit".to_string(),
            "--data".into(),
            d.into(),
            "--preset".into(),
            "tiny".into(),
            "--out".into(),
            out.to_str().unwrap().into(),
            "--preview-every".into(),
            "0".into(),
            "--quiet".into(),
        ]
    };
    let call = |out: &Path, extra: &[&str]| {
        let mut a = base(out);
        a.extend(extra.iter().map(|s| s.to_string()));
        run(&a.iter().map(String::as_str).collect::<Vec<_>>())
    };
    let must = |o: std::process::Output| {
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    let full = tmp("run-ts-full");
    must(call(
        &full,
        &["--variant", "nl-ts", "--teacher", t, "--iters", "4"],
    ));
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(full.join("run.json")).unwrap()).unwrap();
    assert_eq!(info["variant"], "nl-ts");
    assert_eq!(info["two_stage"]["teacher_iteration"], 2);
    assert!(
        info["two_stage"]["teacher"]
            .as_str()
            .unwrap()
            .ends_with("run-ts-teacher")
    );
    let ts_rows = csv_rows(&full);
    let l1 = column(&ts_rows, "l1");
    assert!(l1.iter().all(|v| v.is_finite() && *v > 0.0), "{l1:?}");

    let plain = tmp("run-ts-plain-nl");
    must(call(&plain, &["--variant", "nl", "--iters", "4"]));
    assert_ne!(column(&csv_rows(&plain), "l1"), l1);

    let part = tmp("run-ts-part");
    // The part run's learning rate decays over the whole run's 4
    // iterations, as the uninterrupted run's does.
    must(call(
        &part,
        &[
            "--variant",
            "nl-ts",
            "--teacher",
            t,
            "--iters",
            "2",
            "--lr-decay-iters",
            "4",
        ],
    ));
    let e = call(
        &part,
        &[
            "--variant",
            "nl-ts",
            "--teacher",
            t,
            "--iters",
            "4",
            "--resume",
        ],
    );
    assert!(!e.status.success());
    assert!(String::from_utf8_lossy(&e.stderr).contains("leave them out"));
    must(call(
        &part,
        &["--variant", "nl-ts", "--iters", "4", "--resume"],
    ));
    assert_eq!(
        csv_rows(&part),
        ts_rows,
        "the loss rows of a resumed nl-ts run differ from the uninterrupted run's"
    );

    // Refusals: no teacher, a teacher for another variant, a teacher that
    // is not an ours run, a teacher that trained on since.
    let e = String::from_utf8_lossy(&call(&tmp("run-ts-x1"), &["--variant", "nl-ts"]).stderr)
        .into_owned();
    assert!(e.contains("--teacher RUN"), "{e}");
    assert!(!tmp("run-ts-x1").join("run.json").exists());
    let e = String::from_utf8_lossy(
        &call(&tmp("run-ts-x2"), &["--variant", "nl", "--teacher", t]).stderr,
    )
    .into_owned();
    assert!(e.contains("nl-ts only"), "{e}");
    let e = String::from_utf8_lossy(
        &call(
            &tmp("run-ts-x3"),
            &["--variant", "nl-ts", "--teacher", plain.to_str().unwrap()],
        )
        .stderr,
    )
    .into_owned();
    assert!(
        e.contains("variant nl") && e.contains("--variant ours"),
        "{e}"
    );
    assert!(!tmp("run-ts-x3").join("run.json").exists());
    fit(&data, &teacher, 3, &["--preview-every", "0", "--resume"]);
    let e = call(&part, &["--variant", "nl-ts", "--iters", "5", "--resume"]);
    assert!(!e.status.success());
    let e = String::from_utf8_lossy(&e.stderr).into_owned();
    assert!(
        e.contains("iteration 3") && e.contains("iteration 2"),
        "{e}"
    );
}

#[test]
fn a_device_that_cannot_start_is_refused_before_a_run_is_written() {
    let data = make_dataset(&tmp("dev-data"), 12, 4, false);
    let out = tmp("dev-run");
    let args = |device: &'static str| {
        vec![
            "fit".to_string(),
            "--data".into(),
            data.to_str().unwrap().into(),
            "--preset".into(),
            "tiny".into(),
            "--out".into(),
            out.to_str().unwrap().into(),
            "--device".into(),
            device.into(),
        ]
    };
    let run = |device| {
        let a = args(device);
        err(&a.iter().map(String::as_str).collect::<Vec<_>>())
    };
    let e = run("tpu");
    assert!(e.contains("unknown device \"tpu\""), "{e}");
    if !cfg!(feature = "cuda") {
        let e = run("cuda:1");
        assert!(e.contains("cuda:1") && e.contains("--features cuda"), "{e}");
    }
    assert!(!out.exists(), "a run folder was made for a refused device");
}

#[test]
fn a_resume_keeps_the_warm_up_its_run_recorded() {
    let data = make_dataset(&tmp("data-warm"), 3, common::N_LIGHTS, false);
    // The warm-up ends inside the resumed part, so a resume that took the
    // default (300) would keep the geometry frozen.
    let args = [
        "--warmup",
        "3",
        "--lr-decay-iters",
        "5",
        "--preview-every",
        "0",
    ];
    let whole = tmp("run-warm-whole");
    fit(&data, &whole, 5, &args);
    assert_eq!(run_json(&whole)["warmup"], 3);
    let parts = tmp("run-warm-parts");
    fit(&data, &parts, 2, &args);
    fit(&data, &parts, 5, &["--resume", "--preview-every", "0"]);
    assert_eq!(
        csv_rows(&whole),
        csv_rows(&parts),
        "a resume without --warmup differs"
    );
    let mut again = common::fit_args(&data, &parts, "6");
    again.extend(["--resume", "--warmup", "4"]);
    let e = err(&again);
    assert!(e.contains("warms up for 3 iterations, not 4"), "{e}");
    // A run.json written before the warm-up was recorded takes --warmup's,
    // as such runs did.
    let old = tmp("run-warm-old");
    fit(&data, &old, 2, &args);
    common::edit_run_json(&old, |v| {
        v.remove("warmup");
    });
    fit(
        &data,
        &old,
        5,
        &["--resume", "--warmup", "3", "--preview-every", "0"],
    );
    assert_eq!(csv_rows(&whole), csv_rows(&old));
}
