//! A checkpoint that cannot be written: the fit fails with a message naming
//! the file, the previous checkpoint stays intact (atomic write: temporary
//! file, then rename) and no temporary file of the write is left behind.
//! The failure is made in ways that hold for root too (the temporary file's
//! name taken by a folder; a target that is a folder; a parent that is a
//! file); a read-only run folder is tested with permission bits, which
//! root ignores: as root (CI) the fit runs as `nobody` through `setpriv`.

mod common;

use std::path::Path;
use std::time::{Duration, Instant};

use common::{bin, make_dataset, run, tmp};
use travatar_train::checkpoint::Checkpoint;

/// [`fit_args`] with plots off and a checkpoint every iteration.
fn fit_args<'a>(data: &'a Path, out: &'a Path, iters: &'a str) -> Vec<&'a str> {
    let mut a = common::fit_args(data, out, iters);
    a.extend(["--plot-every", "0", "--checkpoint-every", "1"]);
    a
}

/// Temporary files of atomic writes in `dir` (`.<name>.tmp-<pid>` files).
fn temp_files(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap())
        .filter(|e| e.path().is_file())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.') && n.contains(".tmp-"))
        .collect()
}

/// Starts a long fit checkpointing every iteration, waits for its first
/// checkpoint, calls `break_it(pid)` and returns the fit's stderr once it
/// has failed.
fn fit_broken_after_first_checkpoint(
    data: &Path,
    out: &Path,
    break_it: impl FnOnce(u32),
) -> String {
    fit_broken_with(None, data, out, break_it)
}

/// [`fit_broken_after_first_checkpoint`] through `command` (`None`: the
/// test's binary as is).
fn fit_broken_with(
    command: Option<std::process::Command>,
    data: &Path,
    out: &Path,
    break_it: impl FnOnce(u32),
) -> String {
    let mut child = command
        .unwrap_or_else(bin)
        .env("RAYON_NUM_THREADS", "1")
        .args(fit_args(data, out, "100000"))
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let t = Instant::now();
    while !out.join("checkpoint.bin").is_file() {
        assert!(
            t.elapsed() < Duration::from_secs(300),
            "no checkpoint written"
        );
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the fit ended early: {status}");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    break_it(child.id());
    let t = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t.elapsed() > Duration::from_secs(300) {
            let _ = child.kill();
            panic!("the fit went on although its checkpoint cannot be written");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let done = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&done.stderr).into_owned();
    assert_eq!(done.status.code(), Some(2), "{stderr}");
    stderr
}

#[test]
fn a_checkpoint_that_cannot_be_written_fails_the_fit_and_keeps_the_previous_one() {
    let data = make_dataset(&tmp("data-d"), 2, common::N_LIGHTS, false);
    let out = tmp("run-d");
    // The fit's temporary checkpoint name taken by a folder: creating the
    // temporary file fails (root included).
    let blocker = std::cell::RefCell::new(None);
    let stderr = fit_broken_after_first_checkpoint(&data, &out, |pid| {
        let d = out.join(format!(".checkpoint.bin.tmp-{pid}"));
        std::fs::create_dir(&d).unwrap();
        std::fs::write(d.join("keep"), b"x").unwrap();
        *blocker.borrow_mut() = Some(d);
    });
    let path = out.join("checkpoint.bin");
    assert!(stderr.contains(&path.display().to_string()), "{stderr}");
    let ck = Checkpoint::load(&path).expect("the previous checkpoint is intact");
    assert!(ck.meta.iteration >= 1);
    assert_eq!(temp_files(&out), Vec::<String>::new());
    assert!(!out.join(".lock").exists(), "the failed fit left its lock");

    // With the blocker gone the run resumes from that checkpoint.
    std::fs::remove_dir_all(blocker.borrow().as_ref().unwrap()).unwrap();
    let to = (ck.meta.iteration + 1).to_string();
    let mut args = fit_args(&data, &out, &to);
    args.push("--resume");
    let again = run(&args);
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert!(again.status.success(), "{stderr}");
    assert_eq!(
        Checkpoint::load(&path).unwrap().meta.iteration,
        ck.meta.iteration + 1
    );
    std::fs::remove_dir_all(&out).unwrap();
}

/// `travatar-train` run as the unprivileged user `nobody` (where this test
/// is root, as CI is, and permission bits do not hold for it): a copy of the
/// binary in a world-readable folder, started through `setpriv`. `None`
/// when not root, or when `setpriv` is missing.
fn as_nobody() -> Option<Option<std::process::Command>> {
    use std::os::unix::fs::PermissionsExt;
    let probe = tmp("probe-ro");
    std::fs::create_dir_all(&probe).unwrap();
    std::fs::set_permissions(&probe, std::fs::Permissions::from_mode(0o555)).unwrap();
    let root = std::fs::write(probe.join("x"), b"x").is_ok();
    std::fs::set_permissions(&probe, std::fs::Permissions::from_mode(0o755)).unwrap();
    std::fs::remove_dir_all(&probe).unwrap();
    if !root {
        return Some(None);
    }
    let dir = tmp("bin-nobody");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o755)).unwrap();
    let exe = dir.join("travatar-train");
    std::fs::copy(env!("CARGO_BIN_EXE_travatar-train"), &exe).unwrap();
    std::fs::set_permissions(&exe, std::fs::Permissions::from_mode(0o755)).unwrap();
    let ok = std::process::Command::new("setpriv")
        .args(["--reuid=65534", "--regid=65534", "--clear-groups"])
        .arg(&exe)
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        return None;
    }
    let mut c = std::process::Command::new("setpriv");
    c.args(["--reuid=65534", "--regid=65534", "--clear-groups"])
        .arg(exe);
    Some(Some(c))
}

#[cfg(unix)]
#[test]
fn a_read_only_run_folder_fails_the_fit_and_keeps_the_previous_checkpoint() {
    use std::os::unix::fs::PermissionsExt;
    let mode = |p: &Path, m: u32| std::fs::set_permissions(p, std::fs::Permissions::from_mode(m));
    // Permission bits do not hold for root: as root the fit runs as nobody.
    let Some(command) = as_nobody() else {
        eprintln!("note: skipped: root, and `setpriv` cannot run the fit as nobody here");
        return;
    };
    let data = make_dataset(&tmp("data-ro"), 2, common::N_LIGHTS, false);
    let out = tmp("run-ro");
    std::fs::create_dir_all(&out).unwrap();
    mode(&out, 0o777).unwrap();
    let stderr = fit_broken_with(command, &data, &out, |_| mode(&out, 0o555).unwrap());
    mode(&out, 0o755).unwrap();
    let path = out.join("checkpoint.bin");
    assert!(stderr.contains(&path.display().to_string()), "{stderr}");
    let ck = Checkpoint::load(&path).expect("the previous checkpoint is intact");
    assert!(ck.meta.iteration >= 1);
    assert_eq!(temp_files(&out), Vec::<String>::new());
    // The lock could not be removed from the read-only folder; its process
    // is gone, so the resume takes it over.
    let to = (ck.meta.iteration + 1).to_string();
    let mut args = fit_args(&data, &out, &to);
    args.push("--resume");
    let again = run(&args);
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert!(again.status.success(), "{stderr}");
    std::fs::remove_dir_all(&out).unwrap();
}

/// `write_atomic` itself, where the write fails for root too: the error
/// names the path, what was there is intact and no temporary file is left.
#[test]
fn write_atomic_failures_name_the_path_and_leave_no_temporary_file() {
    use travatar_core::io::write_atomic;
    let dir = tmp("atomic");
    std::fs::create_dir_all(&dir).unwrap();

    // The temporary file's name taken by a folder: the previous file stays.
    let file = dir.join("checkpoint.bin");
    write_atomic(&file, b"previous").unwrap();
    let block = dir.join(format!(".checkpoint.bin.tmp-{}", std::process::id()));
    std::fs::create_dir(&block).unwrap();
    let e = write_atomic(&file, b"next").unwrap_err().to_string();
    assert!(e.contains(&file.display().to_string()), "{e}");
    assert_eq!(std::fs::read(&file).unwrap(), b"previous");
    std::fs::remove_dir(&block).unwrap();

    // The target is a folder (with a file in it): the rename fails, the
    // folder is intact and the temporary file is removed.
    let folder = dir.join("folder");
    std::fs::create_dir(&folder).unwrap();
    std::fs::write(folder.join("inside"), b"kept").unwrap();
    let e = write_atomic(&folder, b"next").unwrap_err().to_string();
    assert!(e.contains(&folder.display().to_string()), "{e}");
    assert_eq!(std::fs::read(folder.join("inside")).unwrap(), b"kept");

    // The parent is a file: nothing can be created under it.
    let under = file.join("checkpoint.bin");
    let e = write_atomic(&under, b"next").unwrap_err().to_string();
    assert!(e.contains(&file.display().to_string()), "{e}");
    assert_eq!(std::fs::read(&file).unwrap(), b"previous");

    assert_eq!(temp_files(&dir), Vec::<String>::new());
    std::fs::remove_dir_all(&dir).unwrap();
}
