//! A full disk during `export`: on a tmpfs of a few pages mounted for the
//! test (root only, as `cargo xtask test` runs in CI; skipped with a note
//! where `mount` is refused), an export over an existing package fails,
//! naming the file and the OS error, and leaves the previous package
//! byte-identical with no temporary file behind.

mod common;

use common::{make_dataset, ok, run, tmp};
use std::path::{Path, PathBuf};
use std::process::Command;

/// A tmpfs of `bytes` at a fresh folder, unmounted when dropped.
struct SmallDisk(PathBuf);

impl SmallDisk {
    fn mount(dir: &Path, bytes: u64) -> Option<SmallDisk> {
        std::fs::create_dir_all(dir).unwrap();
        let status = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={bytes}"), "tmpfs"])
            .arg(dir)
            .stderr(std::process::Stdio::null())
            .status()
            .ok()?;
        status.success().then(|| SmallDisk(dir.to_path_buf()))
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[test]
fn a_full_disk_during_export_keeps_the_previous_package_and_says_so() {
    let data = make_dataset(&tmp("data-full"), 12, common::N_LIGHTS, false);
    let runp = tmp("run-full");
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
        "2",
        "--preview-every",
        "0",
        "--quiet",
    ]);
    let first = runp.join("first.travatar");
    ok(&["export", "--run", r, "--out", first.to_str().unwrap()]);
    let previous = std::fs::read(&first).unwrap();
    // Room for the previous package and half of a new one.
    let size = previous.len() as u64;
    let Some(disk) = SmallDisk::mount(&tmp("disk-full"), size + size / 2 + 8192) else {
        eprintln!("note: skipping the full-disk export: cannot mount a tmpfs here (not root?)");
        return;
    };
    let pkg = disk.0.join("avatar.travatar");
    std::fs::write(&pkg, &previous).unwrap();
    let out = run(&["export", "--run", r, "--out", pkg.to_str().unwrap()]);
    let msg = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "the export fitted on a full disk");
    assert!(
        msg.contains("avatar.travatar") && msg.contains("No space left on device"),
        "{msg}"
    );
    assert_eq!(msg.matches("No space left on device").count(), 1, "{msg}");
    assert_eq!(
        std::fs::read(&pkg).unwrap(),
        previous,
        "the previous package changed"
    );
    let left: Vec<_> = std::fs::read_dir(&disk.0)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(left, vec![std::ffi::OsString::from("avatar.travatar")]);
    let _ = std::fs::remove_dir_all(&runp);
    let _ = std::fs::remove_dir_all(&data);
}
