//! The appliance's scene store (DESIGN.md §7 "Store"): a sled 0.34 index and one folder per
//! scene.
//!
//! Layout 2 ([`STORE_SCHEMA_VERSION`]):
//! - sled default tree: [`SCHEMA_KEY`] → the layout version (u32 big-endian);
//! - `meta`: the scene-id counter;
//! - `scenes`: [`SceneId`] → [`SceneRecord`] (JSON);
//! - `results`: scene → [`crate::results::PoseResults`] JSON (its own schema version; every
//!   readable schema is upgraded on read, see [`crate::results`]);
//! - `picks`: scene → JSON list of [`Pick`];
//! - `sizes`: scene → logical bytes of everything the scene owns (retention by bytes);
//! - `scenes/<id>/`: the scene's frames as PNG files, its record and mirrors of its results
//!   and picks ([`files`]).
//!
//! A commit writes and `fsync`s the scene's folder first, then makes it visible in one sled
//! transaction (record and size), so a reader (or a store reopened after a crash) sees either
//! the whole scene or nothing. On open, folders are reconciled with the index: leftovers of
//! interrupted commits and deletes go, a complete and verified folder the index does not list
//! is taken back (sled can drop the tail of a damaged log without an error). With
//! [`FlushPolicy::EveryCommit`] every mutation is flushed before it returns: an acknowledged
//! scene survives a crash. Retention ([`StoreConfig::max_scenes`], [`StoreConfig::max_bytes`])
//! deletes oldest scenes first after each commit and on open; a delete removes the index
//! entries in one transaction, then the folder (its space is free at once).
//!
//! Damage stays local: a bit-flipped or truncated frame file fails its checksum and names
//! itself ([`StoreError::DamagedScene`]) without touching other scenes; a damaged index makes
//! [`Store::open`] fail with [`StoreError::IndexCorrupt`], and [`check::salvage`] rebuilds
//! it from the folders. The disk-space reserve and the ballast ([`disk`]) keep a full disk
//! from locking the operator out. A store of layout 1 (frames inside sled) is migrated on
//! open ([`migrate`]).
//!
//! [`export`] writes the stored scenes as a BOP dataset of pseudo-labels (`glint export`).

pub mod check;
pub mod disk;
mod error;
pub mod export;
mod feedback;
pub mod files;
mod migrate;
mod mutate;
mod read;
mod record;
#[cfg(any(test, feature = "test-support"))]
pub mod synthetic;
mod write;

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use sled::transaction::TransactionError;
use sled::{Db, Tree};

pub use error::{StoreError, SALVAGE_HINT};
pub use feedback::{GraspResult, PickFeedback};
pub use record::{
    note_of, BlobRef, FrameRef, NewScene, Pick, SceneId, SceneRecord, StoreStats, NOTE_TAG_PREFIX,
};

use crate::bop::png::PngCompression;
use crate::hash::fnv1a64;
use disk::DiskGuard;

/// Version of the on-disk layout described in this module. Bump it on any incompatible change
/// of keys, records or files; layout 1 (frames in the sled tree `frames`) is migrated on open,
/// any other version is refused. Records that only gain defaulted fields keep it (picks gained
/// `scene_id`, and `next_scene` became `next_scene_id`, read under both names); the results
/// slot carries its own schema ([`crate::results::POSE_RESULTS_SCHEMA`]), upgraded on read.
pub const STORE_SCHEMA_VERSION: u32 = 2;

/// The layout [`migrate`] upgrades from.
pub const MIGRATED_SCHEMA_VERSION: u32 = 1;

/// Default-tree key holding the schema version.
pub const SCHEMA_KEY: &[u8] = b"glint.store.schema_version";

/// `meta` key of the next scene id.
const NEXT_ID_KEY: &[u8] = b"next_scene_id";

/// Default millimetres per depth PNG unit: 0.1 mm (BOP's common `depth_scale`), range 6.5 m.
pub const DEFAULT_DEPTH_SCALE_MM: f64 = 0.1;

/// How stored frames are compressed. Both are lossless PNG (a scene folder opens in any image
/// viewer and exports as it is); they differ in time against size. Depth beyond the 16-bit
/// range of the depth scale is refused, never clamped (the overflow policy of
/// [`crate::bop::png`]).
///
/// Measured by `cargo bench --bench capture` (a 1280×720 sim frame, colour + depth): `fast`
/// commits several times faster than `balanced` for files about a quarter larger (the README's
/// capture table has the figures); capture sits on the robot's critical path (issue 15 item
/// 8: capture → stored ≤ 100 ms), so `fast` is the default.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FrameCompression {
    /// fdeflate's PNG-tuned DEFLATE (`png::Compression::Fast`): the default.
    #[default]
    Fast,
    /// zlib-level balanced DEFLATE (`png::Compression::Balanced`): smaller, slower.
    Balanced,
}

impl FrameCompression {
    /// The PNG encoder setting.
    pub fn png_level(self) -> PngCompression {
        match self {
            Self::Fast => PngCompression::Fast,
            Self::Balanced => PngCompression::Default,
        }
    }
}

/// Default sled page cache: small, this runs on an edge box next to the reasoning workers.
pub const DEFAULT_CACHE_CAPACITY_BYTES: u64 = 64 * 1024 * 1024;

/// Largest accepted image side in pixels (bogus intrinsics must not cause huge allocations).
pub const MAX_IMAGE_SIDE_PX: u32 = 8192;

/// Most frames in one scene (a scene is one bin state: a few captures, not a video).
pub const MAX_FRAMES_PER_SCENE: usize = 1024;

/// Largest record, results or picks mirror read back by salvage, bytes (a bound on what a
/// damaged file can make it allocate).
pub const MAX_MIRROR_BYTES: u64 = 64 * 1024 * 1024;

pub use disk::{DEFAULT_BALLAST_BYTES, DEFAULT_MIN_FREE_BYTES};

/// When the store makes mutations durable.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FlushPolicy {
    /// `flush()` after every commit, delete, result and pick: once a call returns, its data
    /// survives a crash.
    EveryCommit,
    /// sled's background flush every this many milliseconds: higher throughput, the last
    /// interval may be lost on a crash (still never a half scene).
    Periodic(u64),
}

/// Store configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct StoreConfig {
    /// Durability policy; default [`FlushPolicy::EveryCommit`].
    pub flush: FlushPolicy,
    /// Keep at most this many scenes (oldest deleted first); default `None` = unlimited.
    pub max_scenes: Option<u64>,
    /// Keep at most this many logical bytes ([`StoreStats::bytes`]); default `None`.
    pub max_bytes: Option<u64>,
    /// Free space a commit must leave on the file system, bytes (capped at
    /// [`disk::MAX_RESERVE_FRACTION`] of it); default [`DEFAULT_MIN_FREE_BYTES`].
    pub min_free_bytes: u64,
    /// Size of the ballast file released on a full disk, bytes (capped at
    /// [`disk::MAX_BALLAST_FRACTION`]; 0 = none); default [`DEFAULT_BALLAST_BYTES`].
    pub ballast_bytes: u64,
    /// Millimetres per depth PNG unit for new frames; default [`DEFAULT_DEPTH_SCALE_MM`].
    /// Stored per frame, so changing it never breaks old scenes.
    pub depth_scale_mm: f64,
    /// sled cache capacity; default [`DEFAULT_CACHE_CAPACITY_BYTES`].
    pub cache_capacity_bytes: u64,
    /// Compression of new frames; default [`FrameCompression::Fast`]. Stored frames are read
    /// whatever compression wrote them.
    pub frame_compression: FrameCompression,
}

impl Default for StoreConfig {
    fn default() -> Self {
        Self {
            flush: FlushPolicy::EveryCommit,
            max_scenes: None,
            max_bytes: None,
            min_free_bytes: DEFAULT_MIN_FREE_BYTES,
            ballast_bytes: DEFAULT_BALLAST_BYTES,
            depth_scale_mm: DEFAULT_DEPTH_SCALE_MM,
            cache_capacity_bytes: DEFAULT_CACHE_CAPACITY_BYTES,
            frame_compression: FrameCompression::default(),
        }
    }
}

/// How much upkeep [`Store::open_with`] does besides opening.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Upkeep {
    /// Reconcile the scene folders with the index ([`Store::reconcile_folders`]).
    reconcile: bool,
    /// Apply retention.
    retention: bool,
}

impl Upkeep {
    /// Everything (the daemon).
    const FULL: Self = Self { reconcile: true, retention: true };
    /// Nothing that deletes (`glint store check`).
    const INSPECT: Self = Self { reconcile: false, retention: false };
}

/// The scene store. Cheap to clone (sled handles are reference-counted) and `Send + Sync`.
#[derive(Debug, Clone)]
pub struct Store {
    path: PathBuf,
    config: StoreConfig,
    db: Db,
    meta: Tree,
    scenes: Tree,
    results: Tree,
    picks: Tree,
    sizes: Tree,
    disk: DiskGuard,
    /// Mutations whose flush failed since the last good flush (for [`Store::close`]'s report).
    unflushed: Arc<Mutex<Vec<String>>>,
}

/// Wall-clock now, ms since the Unix epoch (0 if the clock is before 1970).
pub fn now_unix_ms() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_millis() as u64)
}

fn blob_ref(png: &[u8]) -> BlobRef {
    BlobRef { bytes: png.len() as u64, fnv1a64: fnv1a64(png) }
}

fn read_u64(v: &[u8]) -> Option<u64> {
    <[u8; 8]>::try_from(v).ok().map(u64::from_be_bytes)
}

/// Logical size of one key/value entry.
fn entry_bytes(key: &[u8], value: &[u8]) -> u64 {
    (key.len() + value.len()) as u64
}

fn check_config(config: &StoreConfig) -> Result<Option<u64>, StoreError> {
    if !(config.depth_scale_mm.is_finite() && config.depth_scale_mm > 0.0) {
        return Err(StoreError::Config(format!(
            "depth_scale_mm must be positive, got {}",
            config.depth_scale_mm
        )));
    }
    if config.max_scenes == Some(0) {
        return Err(StoreError::Config("max_scenes must be at least 1".into()));
    }
    match config.flush {
        FlushPolicy::EveryCommit => Ok(None),
        FlushPolicy::Periodic(0) => {
            Err(StoreError::Config("Periodic flush interval must be > 0 ms".into()))
        }
        FlushPolicy::Periodic(ms) => Ok(Some(ms)),
    }
}

/// Opens sled at `path`, naming a held lock and a damaged index as such.
pub(crate) fn open_index(path: &Path, config: &StoreConfig) -> Result<Db, StoreError> {
    let flush_every_ms = check_config(config)?;
    sled::Config::new()
        .path(path)
        .cache_capacity(config.cache_capacity_bytes)
        .flush_every_ms(flush_every_ms)
        .open()
        .map_err(|source| {
            if error::is_lock_error(&source) {
                StoreError::Locked {
                    path: path.to_path_buf(),
                    pid: error::lock_holder(&path.join("db")),
                }
            } else {
                error::sled_error(path, "open", source)
            }
        })
}

/// The file sled holds an exclusive lock on while the index is open.
const SLED_LOCK_FILE: &str = "db";
/// How often [`wait_unlocked`] tries the lock.
const UNLOCK_POLL: Duration = Duration::from_millis(10);

/// Waits until nobody holds `lock_file`'s lock (sled's background threads let go of a
/// closed index shortly after it is dropped), at most until `deadline`; whether it is free.
fn wait_unlocked(lock_file: &Path, deadline: std::time::Instant) -> bool {
    use fs2::FileExt;
    loop {
        let free = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open(lock_file)
            .is_ok_and(|f| f.try_lock_exclusive().is_ok_and(|()| f.unlock().is_ok()));
        if free || std::time::Instant::now() >= deadline {
            return free;
        }
        std::thread::sleep(UNLOCK_POLL);
    }
}

/// What the schema key says.
enum Schema {
    /// The current layout.
    Current,
    /// Layout 1: migrate.
    Migrate,
}

impl Store {
    /// Opens (creating if needed) the store at `path`: checks its layout version (migrating
    /// layout 1), removes folders of uncommitted or half-deleted scenes, applies retention.
    /// On a full disk it releases the ballast first, so the store opens.
    ///
    /// # Errors
    /// [`StoreError::Locked`] when another process uses it, [`StoreError::IndexCorrupt`] /
    /// [`StoreError::IndexMissing`] for a damaged index (see [`SALVAGE_HINT`]),
    /// [`StoreError::SchemaMismatch`] for a store of another version,
    /// [`StoreError::Unversioned`] for foreign sled data, invalid config, I/O.
    pub fn open(path: &Path, config: &StoreConfig) -> Result<Store, StoreError> {
        Self::open_with(path, config, Upkeep::FULL)
    }

    pub(crate) fn open_with(
        path: &Path,
        config: &StoreConfig,
        upkeep: Upkeep,
    ) -> Result<Store, StoreError> {
        check_config(config)?;
        std::fs::create_dir_all(path).map_err(files::io_err(path, "creating the store folder"))?;
        let disk = DiskGuard::new(path, config.min_free_bytes, config.ballast_bytes);
        disk.release_if_low();
        let db = open_index(path, config)?;
        let schema = Self::check_schema(path, &db)?;
        let sled_err = |op| {
            let path = path.to_path_buf();
            move |source| error::sled_error(&path, op, source)
        };
        let tree = |name: &str| db.open_tree(name).map_err(sled_err("open tree"));
        let store = Store {
            path: path.to_path_buf(),
            config: config.clone(),
            meta: tree("meta")?,
            scenes: tree("scenes")?,
            results: tree("results")?,
            picks: tree("picks")?,
            sizes: tree("sizes")?,
            db,
            disk,
            unflushed: Arc::new(Mutex::new(Vec::new())),
        };
        match schema {
            Schema::Migrate => migrate::layout_1_to_2(&store)?,
            Schema::Current => migrate::drop_leftover_frames_tree(&store)?,
        }
        if upkeep.reconcile {
            store.reconcile_folders()?;
        }
        if upkeep.retention {
            store.apply_retention()?;
        }
        store.disk.refill();
        Ok(store)
    }

    fn check_schema(path: &Path, db: &Db) -> Result<Schema, StoreError> {
        let sled_err = |op| {
            let path = path.to_path_buf();
            move |source| error::sled_error(&path, op, source)
        };
        match db.get(SCHEMA_KEY).map_err(sled_err("read schema version"))? {
            Some(v) => {
                let found =
                    <[u8; 4]>::try_from(v.as_ref()).map(u32::from_be_bytes).map_err(|_| {
                        StoreError::Corrupt {
                            path: path.to_path_buf(),
                            problem: format!("schema version value has {} bytes, not 4", v.len()),
                        }
                    })?;
                match found {
                    STORE_SCHEMA_VERSION => Ok(Schema::Current),
                    MIGRATED_SCHEMA_VERSION => Ok(Schema::Migrate),
                    _ => Err(StoreError::SchemaMismatch {
                        path: path.to_path_buf(),
                        found,
                        expected: STORE_SCHEMA_VERSION,
                        hint: if found < STORE_SCHEMA_VERSION {
                            "older store: export it with the glint that wrote it, or move it away"
                        } else {
                            "newer store: upgrade glint"
                        },
                    }),
                }
            }
            None => {
                // sled always has the default tree; any other tree or key means foreign data.
                let foreign = db.tree_names().len() > 1 || !db.is_empty();
                if foreign {
                    return Err(StoreError::Unversioned {
                        path: path.to_path_buf(),
                        key: String::from_utf8_lossy(SCHEMA_KEY).into_owned(),
                    });
                }
                // A new index beside scene folders: the old index was lost, not a new store.
                let orphans = files::scene_dirs(path)?.len();
                if orphans > 0 {
                    return Err(StoreError::IndexMissing {
                        path: path.to_path_buf(),
                        scenes: orphans,
                    });
                }
                db.insert(SCHEMA_KEY, &STORE_SCHEMA_VERSION.to_be_bytes())
                    .map_err(sled_err("write schema version"))?;
                db.flush().map_err(sled_err("flush"))?;
                Ok(Schema::Current)
            }
        }
    }

    /// The store directory.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The configuration it was opened with.
    pub fn config(&self) -> &StoreConfig {
        &self.config
    }

    /// The file system's space figures and the reserve in force (`None` when the file system
    /// cannot tell).
    pub fn disk_space(&self) -> Option<disk::DiskSpace> {
        self.disk.space()
    }

    /// Refuses up front what a commit of `bytes` would refuse for lack of space
    /// ([`StoreError::InsufficientSpace`]), so a caller can check before acting (a pick).
    ///
    /// # Errors
    /// [`StoreError::InsufficientSpace`].
    pub fn ensure_room(&self, bytes: u64) -> Result<(), StoreError> {
        self.disk.ensure_room(bytes)
    }

    /// Reports `available` bytes free to the disk-space policy from now on (`None`: the real
    /// figure again): tests of a full disk without a small file system.
    #[cfg(any(test, feature = "test-support"))]
    pub fn simulate_available_bytes(&self, available: Option<u64>) {
        self.disk.simulate_available(available);
    }

    fn sled_err(&self, op: &'static str) -> impl Fn(sled::Error) -> StoreError + '_ {
        move |source| error::sled_error(&self.path, op, source)
    }

    fn tx_err(&self, op: &'static str) -> impl Fn(TransactionError<StoreError>) -> StoreError + '_ {
        move |e| match e {
            TransactionError::Abort(e) => e,
            TransactionError::Storage(source) => error::sled_error(&self.path, op, source),
        }
    }

    fn corrupt(&self, problem: String) -> StoreError {
        StoreError::Corrupt { path: self.path.clone(), problem }
    }

    fn unflushed(&self) -> MutexGuard<'_, Vec<String>> {
        // A poisoned lock only means a panic elsewhere; the list is still valid.
        self.unflushed.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Flushes per the [`FlushPolicy`]; a failed flush is remembered (with `what`) for the
    /// report of [`Store::close`].
    fn flush_if_every_commit(&self, what: impl FnOnce() -> String) -> Result<(), StoreError> {
        if self.config.flush != FlushPolicy::EveryCommit {
            return Ok(());
        }
        match self.db.flush() {
            Ok(_) => {
                self.unflushed().clear();
                Ok(())
            }
            Err(source) => {
                self.unflushed().push(what());
                Err(error::sled_error(&self.path, "flush", source))
            }
        }
    }

    /// Flushes everything and closes, within `timeout`: a flush that does not finish (a full
    /// or failing disk) is abandoned rather than waited for, and the store's handles are
    /// leaked so no destructor flushes again; the process can exit and free the lock.
    ///
    /// # Errors
    /// [`StoreError::FlushTimeout`] naming what may not be on disk, or the flush's error.
    pub fn close(self, timeout: Duration) -> Result<(), StoreError> {
        let started = std::time::Instant::now();
        let db = self.db.clone();
        let (tx, rx) = std::sync::mpsc::sync_channel(1);
        let spawned =
            std::thread::Builder::new().name("glint-store-flush".into()).spawn(move || {
                let _ = tx.send(db.flush());
            });
        let outcome = match spawned {
            Ok(handle) => {
                let got = rx.recv_timeout(timeout).ok();
                if got.is_some() {
                    // Its handle on the index goes before the lock is released.
                    let _ = handle.join();
                }
                got
            }
            Err(_) => None,
        };
        let pending = {
            let list = self.unflushed();
            if list.is_empty() {
                match self.config.flush {
                    FlushPolicy::EveryCommit => {
                        "nothing acknowledged (every acknowledged write was flushed)".to_string()
                    }
                    FlushPolicy::Periodic(ms) => format!("the writes of the last {ms} ms"),
                }
            } else {
                format!("{} (never acknowledged)", list.join(", "))
            }
        };
        match outcome {
            Some(Ok(_)) => {
                let lock_file = self.path.join(SLED_LOCK_FILE);
                drop(self);
                // sled's flusher thread holds the index (and its lock) a moment longer.
                if !wait_unlocked(&lock_file, started + timeout) {
                    tracing::warn!(
                        "{}: flushed and closed, but its lock is still held",
                        lock_file.display()
                    );
                }
                Ok(())
            }
            Some(Err(source)) => {
                let path = self.path.clone();
                // The index is in sled's error state: dropping it would flush again and hang.
                std::mem::forget(self);
                Err(StoreError::FinalFlush { path, pending, source })
            }
            None => {
                let path = self.path.clone();
                std::mem::forget(self);
                Err(StoreError::FlushTimeout { path, timeout, pending })
            }
        }
    }
}

#[cfg(test)]
mod tests;
