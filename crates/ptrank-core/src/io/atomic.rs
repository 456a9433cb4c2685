//! Writes that either complete or leave nothing behind.

use std::io::Write;
use std::path::Path;

use crate::{Error, Result};

/// Writes a file through `write` into a temporary file beside `path`, then renames it into
/// place. On any error nothing is left at `path`.
pub fn write_file_atomically(path: &Path, write: impl FnOnce(&mut dyn Write) -> Result<()>) -> Result<()> {
    let parent = parent_dir(path);
    let mut tmp = tempfile::NamedTempFile::new_in(parent).map_err(|e| Error::io(parent, e))?;
    {
        let mut buf = std::io::BufWriter::new(tmp.as_file_mut());
        write(&mut buf)?;
        buf.flush().map_err(|e| Error::io(path, e))?;
    }
    tmp.persist(path).map_err(|e| Error::io(path, e.error))?;
    Ok(())
}

/// Builds a folder through `fill` in a temporary folder beside `path`, then renames it into
/// place (replacing an existing folder only once the new one is complete).
pub fn write_dir_atomically(path: &Path, fill: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let parent = parent_dir(path);
    std::fs::create_dir_all(parent).map_err(|e| Error::io(parent, e))?;
    let tmp = tempfile::Builder::new().prefix(".ptrank-tmp-").tempdir_in(parent).map_err(|e| Error::io(parent, e))?;
    fill(tmp.path())?;
    if path.exists() {
        if !path.is_dir() {
            return Err(Error::format(path, "exists and is not a folder; refusing to replace it"));
        }
        let old =
            tempfile::Builder::new().prefix(".ptrank-old-").tempdir_in(parent).map_err(|e| Error::io(parent, e))?;
        let backup = old.path().join("previous");
        std::fs::rename(path, &backup).map_err(|e| Error::io(path, e))?;
        let fresh = tmp.keep();
        if let Err(e) = std::fs::rename(&fresh, path) {
            // Put the previous folder back rather than lose it with the backup's TempDir.
            let _ = std::fs::rename(&backup, path);
            let _ = std::fs::remove_dir_all(&fresh);
            return Err(Error::io(path, e));
        }
    } else {
        std::fs::rename(tmp.keep(), path).map_err(|e| Error::io(path, e))?;
    }
    Ok(())
}

fn parent_dir(path: &Path) -> &Path {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}
