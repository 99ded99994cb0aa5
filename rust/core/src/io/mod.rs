//! Files in and out: BVH (parse, write, stream), the graph file, length units.

pub mod bvh;
pub mod graph_file;
pub mod units;

use crate::error::CoreError;

/// Write `bytes` to `path` atomically: a temporary file beside it, flushed, then a rename, so
/// an interrupted save never leaves a truncated file in place of a good one.
///
/// # Errors
/// [`CoreError::Io`] if the file cannot be written.
pub fn write_atomic(path: &std::path::Path, bytes: &[u8]) -> Result<(), CoreError> {
    use std::io::Write;
    write_atomic_with(path, |f| f.write_all(bytes))
}

/// [`write_atomic`] for a file that `write` streams out (and may seek in), so a large one is
/// never held in memory whole.
///
/// # Errors
/// [`CoreError::Io`] if the file cannot be written.
pub fn write_atomic_with(
    path: &std::path::Path,
    write: impl FnOnce(&mut std::fs::File) -> std::io::Result<()>,
) -> Result<(), CoreError> {
    let io = |e: std::io::Error| CoreError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    };
    let file_name = path.file_name().ok_or_else(|| CoreError::Io {
        path: path.display().to_string(),
        message: "not a file path".to_string(),
    })?;
    let mut tmp_name = std::ffi::OsString::from(".");
    tmp_name.push(file_name);
    tmp_name.push(format!(".{}.tmp", std::process::id()));
    let tmp = path.with_file_name(tmp_name);
    let result = std::fs::File::create(&tmp)
        .and_then(|mut f| write(&mut f).and_then(|()| f.sync_all()))
        .and_then(|()| std::fs::rename(&tmp, path));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.map_err(io)
}
