//! The error type of the core: every variant names the file or the input it is
//! about and what was expected.

use std::path::{Path, PathBuf};

/// Result with the core's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// An error of the core. Messages always say which file (or which input) and
/// what is wrong with it.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be read or written.
    ///
    /// The operating system's error is part of the message and is not
    /// chained ([`std::error::Error::source`] is `None`), so both `{}` and a
    /// chain printer such as anyhow's `{:#}` show it exactly once.
    #[error("{}: {error}", path.display())]
    Io {
        /// The file (or folder) the operation was on.
        path: PathBuf,
        /// The operating system's error.
        error: std::io::Error,
    },
    /// A file was read but its content is wrong.
    #[error("{}: {message}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong, with the line, field or pixel where that helps.
        message: String,
    },
    /// An in-memory input (not tied to a file) is wrong.
    #[error("{0}")]
    Invalid(String),
}

impl Error {
    /// An [`Error::Io`] for `path`.
    pub fn io(path: impl AsRef<Path>, error: std::io::Error) -> Self {
        Error::Io {
            path: path.as_ref().to_path_buf(),
            error,
        }
    }

    /// An [`Error::Format`] for `path`.
    pub fn format(path: impl AsRef<Path>, message: impl Into<String>) -> Self {
        Error::Format {
            path: path.as_ref().to_path_buf(),
            message: message.into(),
        }
    }

    /// An [`Error::Invalid`].
    pub fn invalid(message: impl Into<String>) -> Self {
        Error::Invalid(message.into())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The error and its causes joined with ": ", as anyhow's `{:#}` prints them.
    fn chain(e: &dyn std::error::Error) -> String {
        let mut parts = vec![e.to_string()];
        let mut cause = e.source();
        while let Some(c) = cause {
            parts.push(c.to_string());
            cause = c.source();
        }
        parts.join(": ")
    }

    #[test]
    fn io_error_prints_the_os_message_once() {
        let path = std::env::temp_dir().join("travatar-core-no-such-file.exr");
        let os = std::fs::read(&path).unwrap_err();
        let os_message = os.to_string();
        let e = crate::io::read(&path).unwrap_err();
        assert!(matches!(e, Error::Io { .. }), "{e:?}");
        let chained = chain(&e);
        assert_eq!(chained.matches(&os_message).count(), 1, "{chained}");
        assert!(
            chained.contains("travatar-core-no-such-file.exr"),
            "{chained}"
        );
        assert_eq!(e.to_string(), chained, "the message is self-contained");
    }
}
