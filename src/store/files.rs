//! The scene folders (store layout 2): every committed scene owns `scenes/<id>/` with its
//! frames as PNG files, its record, and mirrors of its results and picks. The sled index
//! decides what is committed; the folders hold the bulk data, so a damaged file harms one
//! scene only, a delete frees its space at once, and `glint store salvage` can rebuild the
//! index from the folders alone.
//!
//! ```text
//! <store>/scenes/<id>/record.json        the SceneRecord (written once, before the commit)
//! <store>/scenes/<id>/<frame>.rgb.png    8-bit RGB
//! <store>/scenes/<id>/<frame>.depth.png  16-bit depth (depth camera image)
//! <store>/scenes/<id>/<frame>.depth_aligned.png  16-bit depth registered to colour
//! <store>/scenes/<id>/results.json       mirror of the index's results value
//! <store>/scenes/<id>/picks.json         mirror of the index's pick list
//! ```
//!
//! New files are written and `fsync`ed (and their folder) before the index commit that makes
//! them visible; mirrors are replaced atomically (temporary file, `fsync`, rename).

use std::fs::{self, File, OpenOptions};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use super::error::StoreError;
use super::record::{BlobKind, BlobRef, SceneId};
use crate::hash::fnv1a64;

/// Folder of the scene folders, under the store directory.
pub const SCENES_DIR: &str = "scenes";
/// Folder that `glint store salvage` moves damaged scenes and a damaged index into.
pub const QUARANTINE_DIR: &str = "quarantine";
/// A scene's record file.
pub const RECORD_FILE: &str = "record.json";
/// A scene's results mirror.
pub const RESULTS_FILE: &str = "results.json";
/// A scene's picks mirror.
pub const PICKS_FILE: &str = "picks.json";
/// Marker a delete writes into a scene folder before it unindexes the scene: a folder with it
/// and without an index entry is a delete that did not finish.
pub const DELETED_MARKER: &str = "deleted";
/// Suffix of a mirror being replaced.
const TMP_SUFFIX: &str = ".tmp";

/// `<root>/scenes/<id>`.
pub(crate) fn scene_dir(root: &Path, id: SceneId) -> PathBuf {
    root.join(SCENES_DIR).join(id.0.to_string())
}

/// The file of one image of one frame.
pub(crate) fn frame_file(root: &Path, id: SceneId, index: usize, kind: BlobKind) -> PathBuf {
    let name = match kind {
        BlobKind::Rgb => "rgb",
        BlobKind::Depth => "depth",
        BlobKind::DepthAligned => "depth_aligned",
    };
    scene_dir(root, id).join(format!("{index}.{name}.png"))
}

/// A `map_err` adapter for file errors.
pub(crate) fn io_err(path: &Path, op: &'static str) -> impl FnOnce(std::io::Error) -> StoreError {
    let path = path.to_path_buf();
    move |source| StoreError::Io { path, op, source }
}

/// `fsync`s a folder (so a new or renamed entry in it is durable).
pub(crate) fn sync_dir(dir: &Path) -> Result<(), StoreError> {
    File::open(dir).and_then(|d| d.sync_all()).map_err(io_err(dir, "syncing folder"))
}

/// Writes `bytes` to a new file and `fsync`s it (replacing a leftover of an interrupted
/// commit).
pub(crate) fn write_synced(path: &Path, bytes: &[u8]) -> Result<(), StoreError> {
    let mut f = OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .open(path)
        .map_err(io_err(path, "creating"))?;
    f.write_all(bytes).map_err(io_err(path, "writing"))?;
    f.sync_all().map_err(io_err(path, "syncing"))
}

/// Replaces `path` atomically with `bytes`: a temporary file beside it, `fsync`, rename,
/// `fsync` of the folder. The folder must exist.
pub(crate) fn replace_synced(path: &Path, bytes: &[u8]) -> Result<(), StoreError> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(TMP_SUFFIX);
    let tmp = PathBuf::from(tmp);
    write_synced(&tmp, bytes)?;
    fs::rename(&tmp, path).map_err(io_err(path, "renaming into place"))?;
    match path.parent() {
        Some(dir) => sync_dir(dir),
        None => Ok(()),
    }
}

/// What is wrong with a stored file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum FileProblem {
    /// It does not exist.
    Missing,
    /// Its size or checksum differs from the record's.
    Mismatch(String),
    /// It could not be read.
    Unreadable(String),
}

impl std::fmt::Display for FileProblem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Missing => f.write_str("missing"),
            Self::Mismatch(m) | Self::Unreadable(m) => f.write_str(m),
        }
    }
}

/// Reads a file the record describes as `want`, refusing one of another size before reading
/// it (no allocation beyond what the record promises) and checking its FNV-1a 64.
pub(crate) fn read_verified(path: &Path, want: BlobRef) -> Result<Vec<u8>, FileProblem> {
    let mut f = match File::open(path) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Err(FileProblem::Missing),
        Err(e) => return Err(FileProblem::Unreadable(e.to_string())),
    };
    let len = f.metadata().map_err(|e| FileProblem::Unreadable(e.to_string()))?.len();
    if len != want.bytes {
        return Err(FileProblem::Mismatch(format!(
            "{len} bytes, the record says {} (truncated or replaced)",
            want.bytes
        )));
    }
    let mut buf = Vec::with_capacity(len as usize);
    f.read_to_end(&mut buf).map_err(|e| FileProblem::Unreadable(e.to_string()))?;
    let sum = fnv1a64(&buf);
    if buf.len() as u64 != want.bytes || sum != want.fnv1a64 {
        return Err(FileProblem::Mismatch(format!(
            "checksum {sum:016x}, the record says {:016x} (bit rot or a partial write)",
            want.fnv1a64
        )));
    }
    Ok(buf)
}

/// Reads a small file whole, at most `max_bytes`; `Ok(None)` when it does not exist.
pub(crate) fn read_small(path: &Path, max_bytes: u64) -> Result<Option<Vec<u8>>, FileProblem> {
    let f = match File::open(path) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(FileProblem::Unreadable(e.to_string())),
    };
    let mut buf = Vec::new();
    f.take(max_bytes + 1)
        .read_to_end(&mut buf)
        .map_err(|e| FileProblem::Unreadable(e.to_string()))?;
    if buf.len() as u64 > max_bytes {
        return Err(FileProblem::Mismatch(format!("larger than {max_bytes} bytes")));
    }
    Ok(Some(buf))
}

/// The scene folders under `root`, by id (entries that are not a decimal id are skipped).
pub(crate) fn scene_dirs(root: &Path) -> Result<Vec<(SceneId, PathBuf)>, StoreError> {
    let dir = root.join(SCENES_DIR);
    let entries = match fs::read_dir(&dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(io_err(&dir, "listing scene folders")(e)),
    };
    let mut out = Vec::new();
    for entry in entries {
        let entry = entry.map_err(io_err(&dir, "listing scene folders"))?;
        let name = entry.file_name();
        let Some(id) = name.to_str().and_then(|n| n.parse::<u64>().ok()) else { continue };
        if id.to_string() == name.to_string_lossy() {
            out.push((SceneId(id), entry.path()));
        }
    }
    out.sort();
    Ok(out)
}

/// Removes a scene folder and everything in it (missing is fine).
pub(crate) fn remove_scene_dir(root: &Path, id: SceneId) -> Result<(), StoreError> {
    let dir = scene_dir(root, id);
    match fs::remove_dir_all(&dir) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(io_err(&dir, "removing scene folder")(e)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn verified_reads_name_what_is_wrong() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.png");
        let data = b"0123456789";
        write_synced(&path, data).unwrap();
        let want = BlobRef { bytes: 10, fnv1a64: fnv1a64(data) };
        assert_eq!(read_verified(&path, want).unwrap(), data);
        // One bit flipped: same size, other checksum.
        let mut flipped = data.to_vec();
        flipped[3] ^= 1;
        write_synced(&path, &flipped).unwrap();
        assert!(
            matches!(read_verified(&path, want), Err(FileProblem::Mismatch(m)) if m.contains("checksum"))
        );
        // Truncated, or grown: refused before reading.
        write_synced(&path, &data[..4]).unwrap();
        assert!(
            matches!(read_verified(&path, want), Err(FileProblem::Mismatch(m)) if m.contains("4 bytes"))
        );
        std::fs::remove_file(&path).unwrap();
        assert_eq!(read_verified(&path, want), Err(FileProblem::Missing));
    }

    #[test]
    fn replace_is_atomic_and_scene_dirs_parse_ids_only() {
        let root = tempfile::tempdir().unwrap();
        let d = scene_dir(root.path(), SceneId(7));
        std::fs::create_dir_all(&d).unwrap();
        std::fs::create_dir_all(root.path().join(SCENES_DIR).join("007")).unwrap();
        std::fs::create_dir_all(root.path().join(SCENES_DIR).join("x")).unwrap();
        replace_synced(&d.join(PICKS_FILE), b"[1]").unwrap();
        replace_synced(&d.join(PICKS_FILE), b"[1,2]").unwrap();
        assert_eq!(std::fs::read(d.join(PICKS_FILE)).unwrap(), b"[1,2]");
        assert!(!d.join("picks.json.tmp").exists());
        let ids: Vec<SceneId> =
            scene_dirs(root.path()).unwrap().into_iter().map(|(i, _)| i).collect();
        assert_eq!(ids, [SceneId(7)]);
        assert!(matches!(read_small(&d.join(PICKS_FILE), 3), Err(FileProblem::Mismatch(_))));
        assert_eq!(read_small(&d.join(PICKS_FILE), 10).unwrap(), Some(b"[1,2]".to_vec()));
        assert_eq!(read_small(&d.join("none"), 10).unwrap(), None);
        remove_scene_dir(root.path(), SceneId(7)).unwrap();
        remove_scene_dir(root.path(), SceneId(7)).unwrap();
        assert!(scene_dirs(root.path()).unwrap().is_empty());
    }
}
