//! The run folder's life cycle: `fit --out` refuses a non-empty folder that
//! is not a run (its files would be overwritten), a run stopped before its
//! first checkpoint resumes from iteration 0, stale temporary files of
//! atomic writes are removed, and (unix) a fit sent SIGTERM writes a
//! checkpoint that `--resume` continues.

mod common;

use std::path::Path;

use common::{bin, err, fit, fit_args, make_dataset, run, tmp};

fn lines(path: &Path) -> Vec<String> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(str::to_string)
        .collect()
}

#[test]
fn a_non_empty_folder_that_is_not_a_run_is_refused_and_left_alone() {
    let data = make_dataset(&tmp("data-n"), 2, common::N_LIGHTS, false);
    let out = tmp("user-folder");
    std::fs::create_dir_all(&out).unwrap();
    let mine = [
        ("losses.csv", "my,own\n1,2\n"),
        ("losses.png", "not a plot"),
        ("timing.csv", "mine\n"),
    ];
    for (name, text) in mine {
        std::fs::write(out.join(name), text).unwrap();
    }
    let e = err(&fit_args(&data, &out, "2"));
    assert!(
        e.contains(&out.display().to_string())
            && e.contains("not empty")
            && e.contains("empty or new folder")
            && e.contains("--resume"),
        "{e}"
    );
    for (name, text) in mine {
        assert_eq!(std::fs::read_to_string(out.join(name)).unwrap(), text);
    }
    let names: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names.len(), 3, "fit added files: {names:?}");

    // An existing empty folder is fine.
    let empty = tmp("empty-folder");
    std::fs::create_dir_all(&empty).unwrap();
    fit(&data, &empty, 1, &["--preview-every", "0"]);
    assert!(empty.join("checkpoint.bin").is_file());
    std::fs::remove_dir_all(&out).unwrap();
    std::fs::remove_dir_all(&empty).unwrap();
}

#[test]
fn a_run_without_a_checkpoint_resumes_from_zero_and_stale_temp_files_go() {
    let data = make_dataset(&tmp("data-z"), 2, common::N_LIGHTS, false);
    let whole = tmp("run-z-whole");
    let dead = tmp("run-z-dead");
    fit(&data, &whole, 2, &["--preview-every", "0"]);
    fit(&data, &dead, 2, &["--preview-every", "0"]);
    // What a fit killed before its first checkpoint leaves: run.json and
    // template.glb, and the temporary file of a checkpoint write.
    for f in ["checkpoint.bin", "losses.csv", "losses.png", "timing.csv"] {
        let _ = std::fs::remove_file(dead.join(f));
    }
    let stale = dead.join(".checkpoint.bin.tmp-999999999");
    std::fs::write(&stale, b"half a checkpoint").unwrap();
    let other = dead.join(".notes.txt.tmp-999999999");
    std::fs::write(&other, b"not a run file").unwrap();

    // A new fit still refuses the run; --resume starts it from 0.
    let e = err(&fit_args(&data, &dead, "2"));
    assert!(e.contains("already holds a run"), "{e}");
    let mut args = fit_args(&data, &dead, "2");
    args.push("--resume");
    let out = run(&args);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("2 iterations 0..2"), "{stderr}");
    assert!(!stale.exists(), "the stale temporary file is still there");
    assert!(
        other.exists(),
        "a file that is no run file's temporary was removed"
    );
    assert!(dead.join("checkpoint.bin").is_file());
    assert_eq!(
        lines(&dead.join("losses.csv")),
        lines(&whole.join("losses.csv")),
        "a run restarted from 0 differs from a new one"
    );
    std::fs::remove_dir_all(&whole).unwrap();
    std::fs::remove_dir_all(&dead).unwrap();
}

#[cfg(unix)]
#[test]
fn a_fit_sent_sigterm_writes_a_checkpoint_that_resume_continues() {
    use std::time::{Duration, Instant};
    let data = make_dataset(&tmp("data-t"), 2, common::N_LIGHTS, false);
    let out = tmp("run-t");
    let mut child = bin()
        .env("RAYON_NUM_THREADS", "1")
        .args(fit_args(&data, &out, "100000"))
        .args(["--checkpoint-every", "0"])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until it has logged two iterations.
    let t = Instant::now();
    let losses = out.join("losses.csv");
    while !(losses.is_file() && lines(&losses).len() >= 3) {
        assert!(
            t.elapsed() < Duration::from_secs(300),
            "the fit did not start"
        );
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the fit ended early: {status}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let kill = std::process::Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let done = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&done.stderr);
    assert_eq!(done.status.code(), Some(130), "{stderr}");
    assert!(
        stderr.contains("interrupted: checkpoint written"),
        "{stderr}"
    );
    assert!(out.join("checkpoint.bin").is_file(), "{stderr}");
    let k = lines(&losses).len() - 1;
    assert!(k >= 2, "{k} iterations logged");

    // --resume continues from the checkpoint.
    let to = (k + 2).to_string();
    let mut args = fit_args(&data, &out, &to);
    args.push("--resume");
    let again = run(&args);
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert!(again.status.success(), "{stderr}");
    assert!(
        stderr.contains(&format!("2 iterations {k}..{}", k + 2)),
        "{stderr}"
    );
    assert_eq!(lines(&losses).len(), k + 3);
    std::fs::remove_dir_all(&out).unwrap();
}

/// A dataset of `frames` frames whose every image (and plate) is black.
fn black_dataset(dir: &Path, frames: u64, plates: bool) -> std::path::PathBuf {
    use travatar_core::dataset::{Backgrounds, DatasetMeta, DatasetWriter, FrameRecord};
    use travatar_core::imageio::LinearImage;
    let rig = common::rig(common::N_LIGHTS, 32, 24);
    let mut meta = DatasetMeta::new("synthetic");
    meta.backgrounds = if plates {
        Backgrounds::PerFrame
    } else {
        Backgrounds::None
    };
    let mut w = DatasetWriter::create(dir, &rig, meta).unwrap();
    for f in 0..frames {
        w.write_frame(FrameRecord {
            index: f,
            time: f as f64 / 30.0,
            segment: "s".into(),
            light: vec![1.0; common::N_LIGHTS],
            head_pose: None,
        })
        .unwrap();
        for cam in &rig.cameras {
            let black = LinearImage::filled(cam.width, cam.height, 3, 0.0).unwrap();
            w.write_image(&cam.name, f, &black).unwrap();
            if plates {
                w.write_background(&cam.name, f, &black).unwrap();
            }
        }
    }
    w.finish().unwrap();
    dir.to_path_buf()
}

#[test]
fn an_all_black_capture_is_refused_naming_the_data() {
    for plates in [false, true] {
        let data = black_dataset(&tmp(&format!("data-black-{plates}")), 2, plates);
        let out = tmp(&format!("run-black-{plates}"));
        let e = err(&fit_args(&data, &out, "2"));
        assert!(
            e.contains(&data.display().to_string())
                && e.contains("images are black")
                && e.contains("frames 0, 1"),
            "{e}"
        );
        assert!(!e.contains("radiance_per_light = 0"), "{e}");
        std::fs::remove_dir_all(&data).unwrap();
        let _ = std::fs::remove_dir_all(&out);
    }
}
