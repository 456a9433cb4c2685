//! The error type of `ptrank-core`.

use std::path::{Path, PathBuf};

/// Everything that can go wrong while reading, validating or writing demonstrations.
///
/// Messages are one line and name the file involved, so the CLI can print them as they are.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The operating system refused a read or write.
    #[error("{}: {cause}", shown(path))]
    Io {
        /// The file or folder involved.
        path: PathBuf,
        /// What the OS said (not a `#[source]`: the message already includes it once).
        cause: std::io::Error,
    },
    /// A file exists but its content is not what the format requires.
    #[error("{}: {}", shown(path), one_line(message))]
    Format {
        /// The file or folder involved.
        path: PathBuf,
        /// What is wrong with it.
        message: String,
    },
    /// In-memory data that breaks an invariant (shapes, finiteness, lengths).
    #[error("{}", one_line(.0))]
    InvalidData(String),
    /// A configuration value out of its allowed range.
    #[error("invalid configuration: {}", one_line(.0))]
    InvalidConfig(String),
    /// A numerical failure (e.g. a matrix that is not positive definite even with jitter).
    #[error("numerical failure: {}", one_line(.0))]
    Numerical(String),
}

impl Error {
    /// An [`Error::Io`] for `path`.
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        Error::Io { path: path.to_path_buf(), cause: source }
    }

    /// An [`Error::Format`] for `path`.
    pub fn format(path: &Path, message: impl Into<String>) -> Self {
        Error::Format { path: path.to_path_buf(), message: message.into() }
    }

    /// Re-labels an [`Error::InvalidData`] as a problem of the file `path`.
    pub fn in_file(self, path: &Path) -> Self {
        match self {
            Error::InvalidData(message) => Error::format(path, message),
            other => other,
        }
    }
}

/// Most characters of an untrusted text (a file name, a CSV cell) an error message repeats.
pub const SHOWN_CHARS: usize = 120;

/// `text` as an error message may repeat it: control characters (newlines, escapes, NUL)
/// escaped, so a message stays one line and cannot drive the terminal, and cut to
/// [`SHOWN_CHARS`] characters (the start kept, `…` marking the cut).
pub fn quote(text: &str) -> String {
    let mut out = String::new();
    for (i, c) in text.chars().enumerate() {
        if i == SHOWN_CHARS {
            out.push('…');
            break;
        }
        if c.is_control() {
            out.extend(c.escape_default());
        } else {
            out.push(c);
        }
    }
    out
}

/// A message as one line: the lines of a multi-line text (another library's parse error with
/// its caret diagram) joined by " | ", blank ones dropped.
pub fn one_line(message: &str) -> String {
    if !message.contains(['\n', '\r']) {
        return message.to_string();
    }
    message.lines().map(str::trim).filter(|l| !l.is_empty()).collect::<Vec<_>>().join(" | ")
}

/// A path as an error message shows it: control characters escaped, and for a very long path
/// its last [`SHOWN_CHARS`] characters (the file name is what identifies it).
pub fn shown(path: &Path) -> String {
    let text = path.display().to_string();
    let n = text.chars().count();
    let tail: String = if n > SHOWN_CHARS { text.chars().skip(n - SHOWN_CHARS).collect() } else { text };
    let body: String = tail
        .chars()
        .flat_map(|c| if c.is_control() { c.escape_default().collect::<Vec<_>>() } else { vec![c] })
        .collect();
    if n > SHOWN_CHARS { format!("…{body}") } else { body }
}

/// Result with [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
