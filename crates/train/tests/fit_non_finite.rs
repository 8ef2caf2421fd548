//! A fit that diverges (`--lr 1e30`): the first step whose decoded tensors,
//! loss or parameters are not finite stops the fit with a message that says
//! so and how to go on, keeping the last checkpoint loadable; with
//! `--skip-non-finite` such steps are skipped and counted and the fit ends
//! normally.

mod common;

use common::{make_dataset, run, tmp};
use travatar_train::checkpoint::Checkpoint;

fn fit(data: &str, out: &str, extra: &[&str]) -> std::process::Output {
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
        "1e30",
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
