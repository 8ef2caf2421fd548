//! One fit at a time on a run folder (`RUN/.lock`, crate::run::lock): a
//! second `fit --resume` on a folder whose lock names a running process is
//! refused, naming the folder and the process, and changes nothing; a lock
//! whose process is gone is taken over with a warning; the lock is removed
//! when a fit ends, also when it is stopped by SIGTERM.

mod common;

use std::path::Path;
use std::time::{Duration, Instant};

use common::{bin, fit, fit_args, make_dataset, run, tmp};

/// [`fit_args`] of a resume.
fn resume_args<'a>(data: &'a Path, out: &'a Path, iters: &'a str) -> Vec<&'a str> {
    let mut a = fit_args(data, out, iters);
    a.push("--resume");
    a
}

#[test]
fn a_live_lock_refuses_a_second_fit_and_a_stale_one_is_taken_over() {
    let data = make_dataset(&tmp("data-l"), 2, common::N_LIGHTS, false);
    let out = tmp("run-l");
    fit(&data, &out, 2, &["--preview-every", "0"]);
    let lock = out.join(".lock");
    assert!(!lock.exists(), "the lock outlived the fit");
    let checkpoint = std::fs::read(out.join("checkpoint.bin")).unwrap();

    // A lock naming a running process (a child that sleeps).
    let mut holder = std::process::Command::new("sleep")
        .arg("60")
        .spawn()
        .unwrap();
    let pid = holder.id();
    std::fs::write(&lock, format!("{pid}\n")).unwrap();
    let refused = run(&resume_args(&data, &out, "3"));
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success(), "{stderr}");
    assert!(stderr.contains(&out.display().to_string()), "{stderr}");
    assert!(stderr.contains(&format!("process {pid}")), "{stderr}");
    assert_eq!(
        std::fs::read(out.join("checkpoint.bin")).unwrap(),
        checkpoint
    );
    assert_eq!(
        std::fs::read_to_string(&lock).unwrap().trim(),
        pid.to_string()
    );

    // Its process gone, the lock is stale: taken over with a warning.
    holder.kill().unwrap();
    holder.wait().unwrap();
    let resumed = run(&resume_args(&data, &out, "3"));
    let stderr = String::from_utf8_lossy(&resumed.stderr);
    assert!(resumed.status.success(), "{stderr}");
    assert!(stderr.contains("taking over the run lock"), "{stderr}");
    assert!(stderr.contains(&format!("process {pid}")), "{stderr}");
    assert!(stderr.contains("1 iterations 2..3"), "{stderr}");
    assert!(!lock.exists(), "the lock outlived the resumed fit");
    std::fs::remove_dir_all(&out).unwrap();
}

#[cfg(unix)]
#[test]
fn a_running_fit_holds_its_folder_until_sigterm_stops_it() {
    let data = make_dataset(&tmp("data-r"), 2, common::N_LIGHTS, false);
    let out = tmp("run-r");
    let mut child = bin()
        .env("RAYON_NUM_THREADS", "1")
        .args(fit_args(&data, &out, "100000"))
        .args(["--checkpoint-every", "0"])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let lock = out.join(".lock");
    let t = Instant::now();
    while !(out.join("run.json").is_file() && lock.is_file()) {
        assert!(
            t.elapsed() < Duration::from_secs(300),
            "the fit did not start"
        );
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the fit ended early: {status}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    assert_eq!(
        std::fs::read_to_string(&lock).unwrap().trim(),
        child.id().to_string()
    );
    let second = run(&resume_args(&data, &out, "100000"));
    let stderr = String::from_utf8_lossy(&second.stderr);
    assert!(!second.status.success(), "{stderr}");
    assert!(
        stderr.contains(&format!("process {}", child.id())),
        "{stderr}"
    );

    let kill = std::process::Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let done = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&done.stderr);
    assert_eq!(done.status.code(), Some(130), "{stderr}");
    assert!(!lock.exists(), "SIGTERM left the lock: {stderr}");
    std::fs::remove_dir_all(&out).unwrap();
}
