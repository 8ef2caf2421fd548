//! File helpers shared by every reader and writer of the core.

use crate::{Error, Result};
use std::io::Write;
use std::path::Path;

/// Writes `bytes` to `path` atomically: into a temporary file in the same
/// folder, flushed to disk, then renamed over `path`. A reader never sees a
/// half-written file and an interrupted write loses nothing that was there.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut w = AtomicWriter::create(path)?;
    w.write(bytes)?;
    w.commit()
}

/// A file written in pieces and put in place atomically: the bytes go to a
/// temporary file in the target's folder ([`AtomicWriter::create`]), and
/// [`AtomicWriter::commit`] flushes it to disk and renames it over the
/// target. Dropped without a commit (an error on the way), it removes the
/// temporary file and the target keeps what it had. For outputs too large to
/// build in memory first; [`write_atomic`] is the one-piece form.
#[derive(Debug)]
pub struct AtomicWriter {
    path: std::path::PathBuf,
    tmp: std::path::PathBuf,
    file: Option<std::io::BufWriter<std::fs::File>>,
}

impl AtomicWriter {
    /// Starts writing `path` (its folder is created).
    pub fn create(path: &Path) -> Result<AtomicWriter> {
        let dir = match path.parent() {
            Some(d) if !d.as_os_str().is_empty() => d,
            _ => Path::new("."),
        };
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let name = path
            .file_name()
            .ok_or_else(|| Error::invalid(format!("{}: not a file path", path.display())))?;
        let tmp = dir.join(format!(
            ".{}.tmp-{}",
            name.to_string_lossy(),
            std::process::id()
        ));
        // Errors name the target: the temporary file is this writer's detail.
        let file = std::fs::File::create(&tmp).map_err(|e| Error::io(path, e))?;
        Ok(AtomicWriter {
            path: path.to_path_buf(),
            tmp,
            file: Some(std::io::BufWriter::new(file)),
        })
    }

    /// Appends `bytes`; the error names the target.
    pub fn write(&mut self, bytes: &[u8]) -> Result<()> {
        let f = self
            .file
            .as_mut()
            .expect("an uncommitted writer has its file");
        f.write_all(bytes).map_err(|e| Error::io(&self.path, e))
    }

    /// Flushes the file to disk and renames it over the target.
    pub fn commit(mut self) -> Result<()> {
        let f = self
            .file
            .take()
            .expect("an uncommitted writer has its file");
        let result = f
            .into_inner()
            .map_err(|e| e.into_error())
            .and_then(|f| f.sync_all())
            .and_then(|()| std::fs::rename(&self.tmp, &self.path));
        if let Err(e) = result {
            let _ = std::fs::remove_file(&self.tmp);
            return Err(Error::io(&self.path, e));
        }
        Ok(())
    }
}

impl Drop for AtomicWriter {
    fn drop(&mut self) {
        if self.file.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Reads a whole file, naming it in the error.
pub fn read(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| Error::io(path, e))
}

/// Reads a whole UTF-8 text file, naming it in the error.
pub fn read_to_string(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| Error::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_streamed_write_lands_whole_on_commit_and_not_at_all_without() {
        let dir = std::env::temp_dir().join(format!("travatar-io-stream-{}", std::process::id()));
        let p = dir.join("s.jsonl");
        write_atomic(&p, b"old").unwrap();
        let mut w = AtomicWriter::create(&p).unwrap();
        w.write(b"one\n").unwrap();
        w.write(b"two\n").unwrap();
        assert_eq!(
            std::fs::read(&p).unwrap(),
            b"old",
            "visible before the commit"
        );
        drop(w);
        assert_eq!(std::fs::read(&p).unwrap(), b"old");
        let mut w = AtomicWriter::create(&p).unwrap();
        w.write(b"new\n").unwrap();
        w.commit().unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"new\n");
        let left: Vec<_> = std::fs::read_dir(&dir).unwrap().collect();
        assert_eq!(left.len(), 1, "a temporary file is left");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn atomic_write_replaces_and_leaves_no_temp() {
        let dir = std::env::temp_dir().join(format!("travatar-io-{}", std::process::id()));
        let p = dir.join("a.txt");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        let names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names.len(), 1, "temp file left behind: {names:?}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
