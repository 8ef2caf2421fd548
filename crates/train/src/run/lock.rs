//! `RUN/.lock`: one fit at a time on a run folder.
//!
//! A fit takes the lock when it opens its run ([`crate::train::new_run`],
//! [`crate::train::resume_run`]): it creates `.lock` with `create_new` and
//! writes its process id into it. A second fit on the same folder finds the
//! file and is refused, naming the folder and the process. The [`RunLock`]
//! guard removes the file when it is dropped: when the fit ends, fails or
//! stops on Ctrl-C / SIGTERM (the fit returns and its state is dropped).
//! A fit that exits without unwinding (a second Ctrl-C, `kill -9`, a crash)
//! leaves the file behind; its process is then no longer running
//! (`/proc/<pid>` is absent), and the next fit takes the lock over with a
//! warning.
//!
//! Two fits that find the same stale lock at the same instant may both take
//! it over (remove, then create): the window is the few microseconds between
//! the two calls.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Result, bail};

use super::files;

/// A lock file that names no process (its writer stopped between creating
/// it and writing its id) is taken over once it is this old.
const UNNAMED_STALE_AFTER: Duration = Duration::from_secs(10);

/// The lock of a run folder, held while it lives (module docs).
#[derive(Debug)]
pub struct RunLock {
    path: PathBuf,
}

/// Who holds an existing lock file.
enum Holder {
    /// A running process (or, where that cannot be told, one that may be).
    Live(u32),
    /// Being written by a fit that started this instant (no id yet).
    Starting,
    /// Nobody: the description of the dead holder, for the warning.
    Stale(String),
    /// The file went away meanwhile.
    Gone,
}

/// Whether process `pid` is running: this process, or on Linux a process in
/// `/proc`; elsewhere it cannot be told and counts as running.
fn alive(pid: u32) -> bool {
    pid == std::process::id()
        || !cfg!(target_os = "linux")
        || Path::new(&format!("/proc/{pid}")).exists()
}

fn holder(path: &Path) -> Result<Holder> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Holder::Gone),
        Err(e) => bail!("{}: cannot read the run lock: {e}", path.display()),
    };
    if let Ok(pid) = text.trim().parse::<u32>() {
        return Ok(if alive(pid) {
            Holder::Live(pid)
        } else {
            Holder::Stale(format!("process {pid}, which is no longer running"))
        });
    }
    let age = std::fs::metadata(path)
        .and_then(|m| m.modified())
        .ok()
        .and_then(|t| t.elapsed().ok());
    Ok(match age {
        Some(a) if a >= UNNAMED_STALE_AFTER => {
            Holder::Stale("no process (the file names none)".to_string())
        }
        _ => Holder::Starting,
    })
}

impl RunLock {
    /// Takes the lock of the run folder `run` (which must exist), taking
    /// over a stale one with a warning on stderr; refuses a folder another
    /// running fit holds, naming the folder and that fit's process id.
    pub fn acquire(run: &Path) -> Result<RunLock> {
        let path = run.join(files::LOCK);
        // The second round follows a takeover or a lock that went away.
        for _ in 0..2 {
            match std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&path)
            {
                Ok(mut f) => {
                    // From here the file is ours: a failed write removes it.
                    let lock = RunLock { path };
                    writeln!(f, "{}", std::process::id())
                        .and_then(|()| f.sync_all())
                        .map_err(|e| {
                            anyhow::anyhow!(
                                "{}: cannot write the run lock: {e}",
                                lock.path.display()
                            )
                        })?;
                    return Ok(lock);
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => match holder(&path)? {
                    Holder::Live(pid) => bail!(
                        "{} is in use by another fit (process {pid}, which holds {}): wait for it to end or stop it; a lock whose process is no longer running is taken over",
                        run.display(),
                        path.display()
                    ),
                    Holder::Starting => bail!(
                        "{} is in use: another fit is taking its lock {} right now",
                        run.display(),
                        path.display()
                    ),
                    Holder::Stale(who) => {
                        eprintln!(
                            "warning: {}: taking over the run lock left by {who}",
                            path.display()
                        );
                        match std::fs::remove_file(&path) {
                            Ok(()) => {}
                            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                            Err(e) => {
                                bail!("{}: cannot remove the stale run lock: {e}", path.display())
                            }
                        }
                    }
                    Holder::Gone => {}
                },
                Err(e) => bail!("{}: cannot create the run lock: {e}", path.display()),
            }
        }
        bail!(
            "{} is in use: another fit took its lock {} at the same time",
            run.display(),
            path.display()
        )
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for RunLock {
    fn drop(&mut self) {
        // Remove only our own lock (not one a later fit took over).
        let ours = std::fs::read_to_string(&self.path)
            .is_ok_and(|t| t.trim() == std::process::id().to_string());
        if ours {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("travatar-lock-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_held_lock_refuses_and_goes_when_dropped() {
        let d = dir("held");
        let lock = RunLock::acquire(&d).unwrap();
        let text = std::fs::read_to_string(lock.path()).unwrap();
        assert_eq!(text.trim(), std::process::id().to_string());
        let e = RunLock::acquire(&d).unwrap_err().to_string();
        assert!(e.contains(&d.display().to_string()), "{e}");
        assert!(
            e.contains(&format!("process {}", std::process::id())),
            "{e}"
        );
        drop(lock);
        assert!(!d.join(files::LOCK).exists());
        drop(RunLock::acquire(&d).unwrap());
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn a_stale_lock_is_taken_over() {
        let d = dir("stale");
        // u32::MAX is above any Linux pid_max.
        std::fs::write(d.join(files::LOCK), format!("{}\n", u32::MAX)).unwrap();
        let lock = RunLock::acquire(&d).unwrap();
        let text = std::fs::read_to_string(lock.path()).unwrap();
        assert_eq!(text.trim(), std::process::id().to_string());
        drop(lock);
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_fresh_lock_naming_no_process_refuses() {
        let d = dir("unnamed");
        std::fs::write(d.join(files::LOCK), "").unwrap();
        let e = RunLock::acquire(&d).unwrap_err().to_string();
        assert!(e.contains("right now"), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }
}
