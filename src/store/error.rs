//! The store's error type. Messages carry their own context only; the cause is the
//! `#[source]`, so a printer that walks the `source()` chain (anyhow's `{:#}`, the server's
//! `ErrorChain`) shows every cause once.

use std::path::PathBuf;
use std::time::Duration;

use super::record::SceneId;
use crate::bop::png::PngError;
use crate::results::ResultsError;

/// How to get a damaged store going again (quoted in the errors that need it).
pub const SALVAGE_HINT: &str = "stop glint, run `glint store check --store DIR` to see what is \
damaged and `glint store salvage --store DIR` to keep every readable scene (damaged files are \
moved to DIR/quarantine, never deleted)";

/// Errors of the store.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// sled (the index) failed.
    #[error("{path}: store {op}")]
    Sled {
        /// The store directory.
        path: PathBuf,
        /// What was being done.
        op: &'static str,
        /// sled's error.
        #[source]
        source: sled::Error,
    },
    /// A file of the store could not be read or written.
    #[error("{path}: {op}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// What was being done.
        op: &'static str,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// Another process holds the store's lock.
    #[error(
        "{path}: another glint uses this store{}; stop it first (a store has one user at a time)",
        pid.map(|p| format!(" (pid {p})")).unwrap_or_default()
    )]
    Locked {
        /// The store directory.
        path: PathBuf,
        /// The lock holder, when `/proc/locks` names it.
        pid: Option<u32>,
    },
    /// sled refuses to open its index: a file of it is damaged.
    #[error("{path}: the store index is damaged ({SALVAGE_HINT})")]
    IndexCorrupt {
        /// The store directory.
        path: PathBuf,
        /// sled's report.
        #[source]
        source: sled::Error,
    },
    /// The index is gone but scene folders remain (the index files were deleted or lost).
    #[error(
        "{path}: the store index is missing but {scenes} scene folders remain; run `glint \
         store salvage --store {path}` to rebuild the index from them"
    )]
    IndexMissing {
        /// The store directory.
        path: PathBuf,
        /// Scene folders found.
        scenes: usize,
    },
    /// The store was written with another schema version.
    #[error(
        "{path}: store schema version {found}, but this glint reads version {expected} \
         ({hint})"
    )]
    SchemaMismatch {
        /// The store directory.
        path: PathBuf,
        /// Version found on disk.
        found: u32,
        /// [`super::STORE_SCHEMA_VERSION`].
        expected: u32,
        /// What to do.
        hint: &'static str,
    },
    /// The directory holds a sled database without a glint schema key.
    #[error("{path}: not a glint store (sled data without key {key:?})")]
    Unversioned {
        /// The store directory.
        path: PathBuf,
        /// The missing key.
        key: String,
    },
    /// Invalid configuration.
    #[error("store config: {0}")]
    Config(String),
    /// The scene to commit is invalid.
    #[error("scene to commit, frame {frame}: {problem}")]
    InvalidScene {
        /// Frame index.
        frame: usize,
        /// What is wrong.
        problem: String,
    },
    /// The scene alone exceeds [`super::StoreConfig::max_bytes`].
    #[error("scene of {bytes} bytes exceeds the store's max_bytes {max_bytes}")]
    SceneTooLarge {
        /// Logical size of the scene.
        bytes: u64,
        /// The limit.
        max_bytes: u64,
    },
    /// Storing the scene would eat into the disk-space reserve
    /// ([`super::StoreConfig::min_free_bytes`]).
    #[error(
        "{path}: {available} bytes free; a scene of {needed} bytes would leave less than the \
         {reserve}-byte reserve (store.min_free_bytes): delete scenes or set store.max_bytes"
    )]
    InsufficientSpace {
        /// The store directory.
        path: PathBuf,
        /// Bytes available to the store's user.
        available: u64,
        /// Bytes the scene needs.
        needed: u64,
        /// The reserve in force.
        reserve: u64,
    },
    /// No such scene.
    #[error("scene {0} not found")]
    SceneNotFound(SceneId),
    /// No such frame.
    #[error("scene {scene}: frame {index} not found ({frames} frames)")]
    FrameNotFound {
        /// Scene.
        scene: SceneId,
        /// Requested index.
        index: usize,
        /// Frames in the scene.
        frames: usize,
    },
    /// Encoding or decoding a frame failed.
    #[error("scene {scene}, frame {index}, {what}")]
    Codec {
        /// Scene (0 while committing: the id is not assigned yet).
        scene: SceneId,
        /// Frame.
        index: usize,
        /// Which image.
        what: &'static str,
        /// The codec error.
        #[source]
        source: PngError,
    },
    /// Index data is damaged or inconsistent.
    #[error("{path}: corrupt store: {problem}")]
    Corrupt {
        /// The store directory.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// A file of one committed scene is missing or fails its size/checksum: that scene is
    /// damaged, the rest of the store is not.
    #[error("scene {scene} is damaged: {file}: {problem} ({SALVAGE_HINT})")]
    DamagedScene {
        /// The scene.
        scene: SceneId,
        /// The damaged file.
        file: PathBuf,
        /// What is wrong with it.
        problem: String,
    },
    /// A scene's pose results could not be encoded, or the stored record is of no schema
    /// this build reads.
    #[error("scene {scene} pose results")]
    Results {
        /// The scene.
        scene: SceneId,
        /// What the results module found.
        #[source]
        source: ResultsError,
    },
    /// A record failed to serialize.
    #[error("serializing {what}")]
    Json {
        /// What.
        what: &'static str,
        /// serde_json's error.
        #[source]
        source: serde_json::Error,
    },
    /// Closing the store: the final flush failed.
    #[error("{path}: the final flush failed; not flushed: {pending}")]
    FinalFlush {
        /// The store directory.
        path: PathBuf,
        /// What may be lost.
        pending: String,
        /// sled's error.
        #[source]
        source: sled::Error,
    },
    /// Closing the store: the final flush did not finish in time (a full or failing disk).
    #[error("{path}: the final flush did not finish within {timeout:?}; not flushed: {pending}")]
    FlushTimeout {
        /// The store directory.
        path: PathBuf,
        /// The bound.
        timeout: Duration,
        /// What may be lost (the writes whose flush failed, or "nothing acknowledged").
        pending: String,
    },
}

impl StoreError {
    /// Whether this is the store's fault on disk (its data is damaged), as opposed to a
    /// failing call: the daemon stops with a salvage hint rather than retrying.
    pub fn is_damage(&self) -> bool {
        matches!(
            self,
            Self::IndexCorrupt { .. }
                | Self::IndexMissing { .. }
                | Self::Corrupt { .. }
                | Self::DamagedScene { .. }
        )
    }
}

/// A sled failure during `op` on the store at `path`: [`StoreError::IndexCorrupt`] when sled
/// found damaged data (at open or when a page is read later), [`StoreError::Sled`] otherwise.
pub(crate) fn sled_error(
    path: &std::path::Path,
    op: &'static str,
    source: sled::Error,
) -> StoreError {
    if matches!(source, sled::Error::Corruption { .. }) {
        StoreError::IndexCorrupt { path: path.to_path_buf(), source }
    } else {
        StoreError::Sled { path: path.to_path_buf(), op, source }
    }
}

/// The pid holding a `flock` on the file with inode `inode` (device `dev`), from the kernel's
/// table of locks (`/proc/locks`, Linux). `None` when unknown.
pub(crate) fn lock_holder(file: &std::path::Path) -> Option<u32> {
    #[cfg(target_os = "linux")]
    {
        use std::os::unix::fs::MetadataExt;
        let meta = std::fs::metadata(file).ok()?;
        let table = std::fs::read_to_string("/proc/locks").ok()?;
        lock_holder_in(&table, meta.ino())
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = file;
        None
    }
}

/// The pid of the first lock in a `/proc/locks` table on inode `inode`. A line reads
/// `1: FLOCK  ADVISORY  WRITE 4242 fd:01:1311 0 EOF` (id, kind, mode, access, pid,
/// major:minor:inode, range).
pub(crate) fn lock_holder_in(table: &str, inode: u64) -> Option<u32> {
    table.lines().find_map(|line| {
        let mut f = line.split_whitespace().skip(1);
        let kind = f.next()?;
        if kind == "->" {
            return None; // a waiter, not the holder
        }
        let pid = f.nth(2)?.parse().ok()?;
        let ino: u64 = f.next()?.rsplit(':').next()?.parse().ok()?;
        (ino == inode).then_some(pid)
    })
}

/// Whether a sled open failed on the lock of its data file (held by another process).
pub(crate) fn is_lock_error(e: &sled::Error) -> bool {
    match e {
        sled::Error::Io(io) => {
            io.kind() == std::io::ErrorKind::WouldBlock
                || io.to_string().contains("could not acquire lock")
        }
        _ => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lock_table_names_the_holder_of_an_inode() {
        let table = "1: POSIX  ADVISORY  WRITE 77 00:19:999 0 EOF\n\
                     2: FLOCK  ADVISORY  WRITE 4242 fd:01:1311 0 EOF\n\
                     2: -> FLOCK  ADVISORY  WRITE 5000 fd:01:1311 0 EOF\n";
        assert_eq!(lock_holder_in(table, 1311), Some(4242));
        assert_eq!(lock_holder_in(table, 999), Some(77));
        assert_eq!(lock_holder_in(table, 5), None);
        assert_eq!(lock_holder_in("garbage\n", 5), None);
    }

    #[test]
    fn the_lock_error_names_the_pid_once() {
        let e = StoreError::Locked { path: "/s".into(), pid: Some(12) };
        assert_eq!(
            e.to_string(),
            "/s: another glint uses this store (pid 12); stop it first (a store has one user \
             at a time)"
        );
        let io = std::io::Error::other("No space left on device");
        let e = StoreError::Io { path: "/s/x".into(), op: "writing", source: io };
        // The cause is the source, not part of the message: printed once by a chain printer.
        assert_eq!(e.to_string(), "/s/x: writing");
        assert!(std::error::Error::source(&e).is_some());
    }
}
