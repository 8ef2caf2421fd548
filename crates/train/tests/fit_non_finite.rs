//! A fit that diverges (`--lr 1e30`): the first step whose decoded tensors,
//! loss or parameters are not finite stops the fit with a message that says
//! so and how to go on, keeping the last checkpoint loadable; with
//! `--skip-non-finite` such steps are skipped and counted and the fit ends
//! normally. A dataset whose light intensities are 3e38 stops the same way.

mod common;

use common::{make_dataset, run, tmp};
use travatar_train::checkpoint::Checkpoint;

fn fit(data: &str, out: &str, extra: &[&str]) -> std::process::Output {
    fit_with_lr(data, out, "1e30", extra)
}

fn fit_with_lr(data: &str, out: &str, lr: &str, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "fit",
        "--data",
        data,
        "--preset",
        "tiny",
        "--out",
        out,
        "--iters",
        "4",
        "--warmup",
        "0",
        "--lr",
        lr,
        "--checkpoint-every",
        "1",
        "--preview-every",
        "0",
        "--quiet",
    ];
    args.extend_from_slice(extra);
    run(&args)
}

#[test]
fn a_diverging_fit_stops_with_a_message_or_skips_the_steps() {
    let data = make_dataset(&tmp("data-nan"), 12, common::N_LIGHTS, false);
    let d = data.to_str().unwrap();

    let stopped = tmp("run-nan-stop");
    let o = fit(d, stopped.to_str().unwrap(), &[]);
    let msg = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "a diverging fit exited 0: {msg}");
    assert!(
        msg.contains("not finite") && msg.contains("--skip-non-finite"),
        "{msg}"
    );
    assert!(!msg.contains("panicked"), "{msg}");
    let ckpt = stopped.join("checkpoint.bin");
    if ckpt.exists() {
        Checkpoint::load(&ckpt).expect("the last checkpoint loads");
    }

    let skipped = tmp("run-nan-skip");
    let o = fit(d, skipped.to_str().unwrap(), &["--skip-non-finite"]);
    let msg = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{msg}");
    assert!(msg.contains("steps skipped"), "{msg}");
    let c = Checkpoint::load(&skipped.join("checkpoint.bin")).unwrap();
    assert_eq!(c.meta.iteration, 4);
    for d in [&stopped, &skipped, &data] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn light_intensities_of_3e38_stop_the_fit_with_a_message() {
    let data = make_dataset(&tmp("data-3e38"), 12, common::N_LIGHTS, false);
    let frames = data.join("frames.jsonl");
    let text = std::fs::read_to_string(&frames).unwrap();
    let mut out = String::new();
    for line in text.lines() {
        let mut v: serde_json::Value = serde_json::from_str(line).unwrap();
        for l in v["light"].as_array_mut().unwrap() {
            if l.as_f64().unwrap() > 0.0 {
                *l = 3e38.into();
            }
        }
        out.push_str(&v.to_string());
        out.push('\n');
    }
    std::fs::write(&frames, out).unwrap();
    let run = tmp("run-3e38");
    let o = fit_with_lr(data.to_str().unwrap(), run.to_str().unwrap(), "1e-3", &[]);
    let msg = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{msg}");
    assert!(
        msg.contains("not finite") && msg.contains("light") && !msg.contains("panicked"),
        "{msg}"
    );
    for d in [&run, &data] {
        let _ = std::fs::remove_dir_all(d);
    }
}
