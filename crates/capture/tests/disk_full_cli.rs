//! A full disk during `synth`: on a 64 KiB tmpfs mounted for the test (root
//! only, as `cargo xtask test` runs in CI; skipped with a note where `mount`
//! is refused), the capture fails with a message naming the file it could
//! not write and the OS error, once, and leaves no temporary file behind.

use std::path::{Path, PathBuf};
use std::process::Command;

/// A tmpfs of `bytes` at a fresh folder, unmounted when dropped.
struct SmallDisk(PathBuf);

impl SmallDisk {
    fn mount(dir: &Path, bytes: u64) -> Option<SmallDisk> {
        let _ = std::fs::remove_dir_all(dir);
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

/// Every file under `dir`.
fn files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            out.extend(files(&p));
        } else {
            out.push(p);
        }
    }
    out
}

#[test]
fn a_full_disk_during_synth_names_the_file_and_leaves_no_temporary_file() {
    let dir = std::env::temp_dir().join(format!("travatar-synth-full-{}", std::process::id()));
    let Some(disk) = SmallDisk::mount(&dir, 64 * 1024) else {
        eprintln!("note: skipping the full-disk synth: cannot mount a tmpfs here (not root?)");
        return;
    };
    let out = disk.0.join("data");
    let o = Command::new(env!("CARGO_BIN_EXE_travatar-capture"))
        .args(["synth", "--preset", "tiny", "--out"])
        .arg(&out)
        .arg("--quiet")
        .output()
        .unwrap();
    let msg = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "synth fitted on 64 KiB");
    assert!(msg.contains("No space left on device"), "{msg}");
    assert_eq!(msg.matches("No space left on device").count(), 1, "{msg}");
    assert!(msg.contains(&disk.0.display().to_string()), "{msg}");
    let temps: Vec<PathBuf> = files(&disk.0)
        .into_iter()
        .filter(|p| p.to_string_lossy().contains(".tmp-"))
        .collect();
    assert!(temps.is_empty(), "temporary files left: {temps:?}");
}
