//! File output shared by every job: atomic JSON files, appended JSON lines, plain text files.
//! It depends on nothing of the crate but [`crate::error`], so any module may use it.

use std::io::Write;
use std::path::Path;

use serde::Serialize;

use crate::error::{Error, Result};

/// Writes `value` as pretty JSON through a temporary file and a rename, so a reader never
/// sees a half-written file.
pub fn write_json_atomic<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    write_atomic(path, |f| {
        serde_json::to_writer_pretty(&mut *f, value)?;
        f.write_all(b"\n")?;
        Ok(())
    })
}

/// Appends one JSON object per line to `path` in a single write, then syncs.
pub fn append_jsonl<T: Serialize>(path: &Path, values: &[T]) -> Result<()> {
    let werr = |e| Error::Write {
        path: path.to_path_buf(),
        source: e,
    };
    let mut buf = Vec::new();
    for v in values {
        serde_json::to_writer(&mut buf, v).map_err(|e| Error::Other(e.to_string()))?;
        buf.push(b'\n');
    }
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(werr)?;
    f.write_all(&buf).map_err(werr)?;
    f.sync_all().map_err(werr)
}

/// Writes one JSON object per line through a temporary file and a rename.
pub fn write_jsonl_atomic<T: Serialize>(path: &Path, values: &[T]) -> Result<()> {
    write_atomic(path, |f| {
        for v in values {
            serde_json::to_writer(&mut *f, v)?;
            f.write_all(b"\n")?;
        }
        Ok(())
    })
}

/// Writes a file through `PATH.tmp`, a sync and a rename.
fn write_atomic(
    path: &Path,
    body: impl FnOnce(&mut std::io::BufWriter<std::fs::File>) -> std::io::Result<()>,
) -> Result<()> {
    let werr = |e| Error::Write {
        path: path.to_path_buf(),
        source: e,
    };
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(werr)?;
    }
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp);
    {
        let mut f = std::io::BufWriter::new(std::fs::File::create(&tmp).map_err(werr)?);
        body(&mut f).map_err(werr)?;
        let f = f.into_inner().map_err(|e| werr(e.into_error()))?;
        f.sync_all().map_err(werr)?;
    }
    std::fs::rename(&tmp, path).map_err(werr)
}

/// Writes `text` to `path` (a plain `std::fs::write`), with the path in the error.
pub fn write_text(path: &Path, text: impl AsRef<[u8]>) -> Result<()> {
    std::fs::write(path, text).map_err(|e| Error::Write {
        path: path.to_path_buf(),
        source: e,
    })
}

/// Creates the parent directory of `path` if it has one.
pub fn create_parent(path: &Path) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| Error::Write {
            path: path.to_path_buf(),
            source: e,
        })?;
    }
    Ok(())
}
