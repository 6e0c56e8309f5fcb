//! The appliance's scene store on sled 0.34 (DESIGN.md §7 "Store").
//!
//! Trees:
//! - default tree: [`SCHEMA_KEY`] → [`STORE_SCHEMA_VERSION`] (u32 big-endian);
//! - `meta`: the scene-id counter;
//! - `scenes`: [`SceneId`] → [`SceneRecord`] (JSON);
//! - `frames`: (scene, frame, kind) → PNG (RGB 8-bit, depth 16-bit, optional aligned depth);
//! - `results`: scene → [`crate::results::PoseResults`] JSON (its own schema version; every
//!   readable schema is upgraded on read, see [`crate::results`]);
//! - `picks`: scene → JSON list of [`Pick`];
//! - `sizes`: scene → logical bytes of everything the scene owns (retention by bytes).
//!
//! A scene is committed in one multi-tree sled transaction together with its frames, its id
//! counter and its size, so a reader (or a store reopened after a crash) sees either the whole
//! scene or nothing. With [`FlushPolicy::EveryCommit`] every mutation is flushed before it
//! returns: an acknowledged scene survives a crash. Retention ([`StoreConfig::max_scenes`],
//! [`StoreConfig::max_bytes`]) deletes oldest scenes first after each commit and on open;
//! deleting a scene removes its frames, results and picks in one transaction.

mod mutate;
mod record;
#[cfg(any(test, feature = "test-support"))]
pub mod synthetic;

use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use image::RgbImage;
use sled::transaction::{abort, ConflictableTransactionError, TransactionError, Transactional};
use sled::{Db, Tree};

pub use record::{
    note_of, BlobRef, FrameRef, NewScene, Pick, SceneId, SceneRecord, StoreCheck, StoreStats,
    NOTE_TAG_PREFIX,
};

use crate::bop::png::{self, DepthImage, PngCompression, PngError};
use crate::hash::fnv1a64;
use crate::results::ResultsError;
use record::{frame_key, BlobKind};

/// Version of the on-disk layout described in this module. Bump it on any incompatible change
/// of keys or records; a store written with another version is refused on open. Records that
/// only gain defaulted fields keep it (picks gained `scene_id`, and `next_scene` became
/// `next_scene_id`, read under both names); the results slot carries its own schema
/// ([`crate::results::POSE_RESULTS_SCHEMA`]), upgraded on read, so typed results kept it too.
pub const STORE_SCHEMA_VERSION: u32 = 1;

/// Default-tree key holding the schema version.
pub const SCHEMA_KEY: &[u8] = b"glint.store.schema_version";

/// `meta` key of the next scene id.
const NEXT_ID_KEY: &[u8] = b"next_scene_id";

/// Default millimetres per depth PNG unit: 0.1 mm (BOP's common `depth_scale`), range 6.5 m.
pub const DEFAULT_DEPTH_SCALE_MM: f64 = 0.1;

/// PNG compression of stored frames: balanced, not fast (a frame is written once and kept, so
/// smaller blobs win over encoding time). Depth beyond the 16-bit range of the depth scale is
/// refused, never clamped (the overflow policy of [`crate::bop::png`]).
const FRAME_PNG_COMPRESSION: PngCompression = PngCompression::Default;

/// Default sled page cache: small, this runs on an edge box next to the reasoning workers.
pub const DEFAULT_CACHE_CAPACITY_BYTES: u64 = 64 * 1024 * 1024;

/// Largest accepted image side in pixels (bogus intrinsics must not cause huge allocations).
pub const MAX_IMAGE_SIDE_PX: u32 = 8192;

/// Most frames in one scene (a scene is one bin state: a few captures, not a video).
pub const MAX_FRAMES_PER_SCENE: usize = 1024;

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
    /// Millimetres per depth PNG unit for new frames; default [`DEFAULT_DEPTH_SCALE_MM`].
    /// Stored per frame, so changing it never breaks old scenes.
    pub depth_scale_mm: f64,
    /// sled cache capacity; default [`DEFAULT_CACHE_CAPACITY_BYTES`].
    pub cache_capacity_bytes: u64,
}

impl Default for StoreConfig {
    fn default() -> Self {
        Self {
            flush: FlushPolicy::EveryCommit,
            max_scenes: None,
            max_bytes: None,
            depth_scale_mm: DEFAULT_DEPTH_SCALE_MM,
            cache_capacity_bytes: DEFAULT_CACHE_CAPACITY_BYTES,
        }
    }
}

/// Errors of the store.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// sled failed.
    #[error("{path}: store {op}: {source}")]
    Sled {
        /// The store directory.
        path: PathBuf,
        /// What was being done.
        op: &'static str,
        /// sled's error.
        source: sled::Error,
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
        /// [`STORE_SCHEMA_VERSION`].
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
    /// The scene alone exceeds [`StoreConfig::max_bytes`].
    #[error("scene of {bytes} bytes exceeds the store's max_bytes {max_bytes}")]
    SceneTooLarge {
        /// Logical size of the scene.
        bytes: u64,
        /// The limit.
        max_bytes: u64,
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
    #[error("scene {scene}, frame {index}, {what}: {source}")]
    Codec {
        /// Scene (0 while committing: the id is not assigned yet).
        scene: SceneId,
        /// Frame.
        index: usize,
        /// Which image.
        what: &'static str,
        /// The codec error.
        source: PngError,
    },
    /// Stored data is damaged or inconsistent.
    #[error("{path}: corrupt store: {problem}")]
    Corrupt {
        /// The store directory.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// A scene's pose results could not be encoded, or the stored record is of no schema
    /// this build reads.
    #[error("scene {scene} pose results: {source}")]
    Results {
        /// The scene.
        scene: SceneId,
        /// What the results module found.
        #[source]
        source: ResultsError,
    },
    /// A record failed to serialize.
    #[error("serializing {what}: {source}")]
    Json {
        /// What.
        what: &'static str,
        /// serde_json's error.
        source: serde_json::Error,
    },
}

/// The scene store. Cheap to clone (sled handles are reference-counted) and `Send + Sync`.
#[derive(Debug, Clone)]
pub struct Store {
    path: PathBuf,
    config: StoreConfig,
    db: Db,
    meta: Tree,
    scenes: Tree,
    frames: Tree,
    results: Tree,
    picks: Tree,
    sizes: Tree,
}

/// Encoded frames of a scene, ready for the transaction.
struct EncodedFrame {
    reference: FrameRef,
    rgb: Vec<u8>,
    depth: Vec<u8>,
    depth_aligned: Option<Vec<u8>>,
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

impl Store {
    /// Opens (creating if needed) the store at `path`, checks its schema version and applies
    /// retention.
    ///
    /// # Errors
    /// sled failures, [`StoreError::SchemaMismatch`] for a store of another version,
    /// [`StoreError::Unversioned`] for foreign sled data, invalid config.
    pub fn open(path: &Path, config: &StoreConfig) -> Result<Store, StoreError> {
        if !(config.depth_scale_mm.is_finite() && config.depth_scale_mm > 0.0) {
            return Err(StoreError::Config(format!(
                "depth_scale_mm must be positive, got {}",
                config.depth_scale_mm
            )));
        }
        if config.max_scenes == Some(0) {
            return Err(StoreError::Config("max_scenes must be at least 1".into()));
        }
        let flush_every_ms = match config.flush {
            FlushPolicy::EveryCommit => None,
            FlushPolicy::Periodic(0) => {
                return Err(StoreError::Config("Periodic flush interval must be > 0 ms".into()))
            }
            FlushPolicy::Periodic(ms) => Some(ms),
        };
        let sled_err = |op| {
            let path = path.to_path_buf();
            move |source| StoreError::Sled { path, op, source }
        };
        let db = sled::Config::new()
            .path(path)
            .cache_capacity(config.cache_capacity_bytes)
            .flush_every_ms(flush_every_ms)
            .open()
            .map_err(sled_err("open"))?;
        Self::check_schema(path, &db)?;
        let tree = |name: &str| db.open_tree(name).map_err(sled_err("open tree"));
        let store = Store {
            path: path.to_path_buf(),
            config: config.clone(),
            meta: tree("meta")?,
            scenes: tree("scenes")?,
            frames: tree("frames")?,
            results: tree("results")?,
            picks: tree("picks")?,
            sizes: tree("sizes")?,
            db,
        };
        store.apply_retention()?;
        Ok(store)
    }

    fn check_schema(path: &Path, db: &Db) -> Result<(), StoreError> {
        let sled_err = |op| {
            let path = path.to_path_buf();
            move |source| StoreError::Sled { path, op, source }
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
                if found != STORE_SCHEMA_VERSION {
                    return Err(StoreError::SchemaMismatch {
                        path: path.to_path_buf(),
                        found,
                        expected: STORE_SCHEMA_VERSION,
                        hint: if found < STORE_SCHEMA_VERSION {
                            "older store: export it with the glint that wrote it, or move it away"
                        } else {
                            "newer store: upgrade glint"
                        },
                    });
                }
                Ok(())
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
                db.insert(SCHEMA_KEY, &STORE_SCHEMA_VERSION.to_be_bytes())
                    .map_err(sled_err("write schema version"))?;
                db.flush().map_err(sled_err("flush"))?;
                Ok(())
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

    fn sled_err(&self, op: &'static str) -> impl Fn(sled::Error) -> StoreError + '_ {
        move |source| StoreError::Sled { path: self.path.clone(), op, source }
    }

    fn tx_err(&self, op: &'static str) -> impl Fn(TransactionError<StoreError>) -> StoreError + '_ {
        move |e| match e {
            TransactionError::Abort(e) => e,
            TransactionError::Storage(source) => {
                StoreError::Sled { path: self.path.clone(), op, source }
            }
        }
    }

    fn corrupt(&self, problem: String) -> StoreError {
        StoreError::Corrupt { path: self.path.clone(), problem }
    }

    fn flush_if_every_commit(&self) -> Result<(), StoreError> {
        if self.config.flush == FlushPolicy::EveryCommit {
            self.db.flush().map_err(self.sled_err("flush"))?;
        }
        Ok(())
    }

    fn encode_frames(&self, scene: &NewScene) -> Result<Vec<EncodedFrame>, StoreError> {
        if scene.frames.is_empty() {
            return Err(StoreError::InvalidScene { frame: 0, problem: "no frames".into() });
        }
        if scene.frames.len() > MAX_FRAMES_PER_SCENE {
            return Err(StoreError::InvalidScene {
                frame: MAX_FRAMES_PER_SCENE,
                problem: format!(
                    "{} frames, at most {MAX_FRAMES_PER_SCENE} per scene",
                    scene.frames.len()
                ),
            });
        }
        let scale = self.config.depth_scale_mm;
        let codec = |index, what| {
            move |source| StoreError::Codec { scene: SceneId(0), index, what, source }
        };
        scene
            .frames
            .iter()
            .enumerate()
            .map(|(i, f)| {
                let c = &f.color_intrinsics.pinhole;
                let d = &f.depth_intrinsics.pinhole;
                for (name, w, h) in [("colour", c.width, c.height), ("depth", d.width, d.height)] {
                    if w == 0 || h == 0 || w > MAX_IMAGE_SIDE_PX || h > MAX_IMAGE_SIDE_PX {
                        return Err(StoreError::InvalidScene {
                            frame: i,
                            problem: format!(
                                "{name} image {w}x{h} outside 1..={MAX_IMAGE_SIDE_PX} px"
                            ),
                        });
                    }
                }
                let rgb = png::encode_rgb_png(c.width, c.height, &f.rgb, FRAME_PNG_COMPRESSION)
                    .map_err(codec(i, "rgb"))?;
                let depth = png::encode_depth_png(
                    d.width,
                    d.height,
                    &f.depth_m,
                    scale,
                    FRAME_PNG_COMPRESSION,
                )
                .map_err(codec(i, "depth"))?;
                let depth_aligned = match &f.depth_aligned_to_color {
                    Some(a) => Some(
                        png::encode_depth_png(c.width, c.height, a, scale, FRAME_PNG_COMPRESSION)
                            .map_err(codec(i, "aligned depth"))?,
                    ),
                    None => None,
                };
                Ok(EncodedFrame {
                    reference: FrameRef {
                        color_intrinsics: f.color_intrinsics,
                        depth_intrinsics: f.depth_intrinsics,
                        device_timestamp_us: f.device_timestamp_us,
                        frame_counter: f.frame_counter,
                        depth_scale_mm: scale,
                        rgb_png: blob_ref(&rgb),
                        depth_png: blob_ref(&depth),
                        depth_aligned_png: depth_aligned.as_deref().map(blob_ref),
                    },
                    rgb,
                    depth,
                    depth_aligned,
                })
            })
            .collect()
    }

    /// Commits a scene and its frames atomically, flushes per the [`FlushPolicy`], then applies
    /// retention. Returns the new id (greater than every earlier id).
    ///
    /// # Errors
    /// Invalid frames (sizes, depth out of the 16-bit range), [`StoreError::SceneTooLarge`],
    /// sled failures. On error nothing of the scene is visible.
    pub fn commit_scene(&self, scene: NewScene) -> Result<SceneId, StoreError> {
        let encoded = self.encode_frames(&scene)?;
        let created_unix_ms = scene.created_unix_ms.unwrap_or_else(now_unix_ms);
        let frame_bytes: u64 = encoded
            .iter()
            .map(|e| {
                let key = frame_key(SceneId(0), 0, BlobKind::Rgb).len() as u64;
                let a = e.depth_aligned.as_ref().map_or(0, |a| key + a.len() as u64);
                2 * key + (e.rgb.len() + e.depth.len()) as u64 + a
            })
            .sum();
        let mut record = SceneRecord {
            id: SceneId(0),
            created_unix_ms,
            camera_name: scene.camera_name,
            camera_serial: scene.camera_serial,
            tags: scene.tags,
            frames: encoded.iter().map(|e| e.reference.clone()).collect(),
        };
        // Upper bound of the record size (the id is not known yet): check max_bytes up front.
        record.id = SceneId(u64::MAX);
        let json_max = serde_json::to_vec(&record)
            .map_err(|source| StoreError::Json { what: "scene record", source })?;
        let bound = frame_bytes + entry_bytes(&record.id.key(), &json_max);
        if let Some(max_bytes) = self.config.max_bytes {
            if bound > max_bytes {
                return Err(StoreError::SceneTooLarge { bytes: bound, max_bytes });
            }
        }
        let trees = (&self.meta, &self.scenes, &self.frames, &self.sizes);
        let id = trees
            .transaction(|(meta, scenes, frames, sizes)| {
                let next = match meta.get(NEXT_ID_KEY)? {
                    Some(v) => match read_u64(&v) {
                        Some(n) => n,
                        None => {
                            return abort(self.corrupt("scene-id counter is not 8 bytes".into()))
                        }
                    },
                    None => 1,
                };
                let id = SceneId(next);
                meta.insert(NEXT_ID_KEY, &(next + 1).to_be_bytes())?;
                let mut rec = record.clone();
                rec.id = id;
                let json = serde_json::to_vec(&rec).map_err(|source| {
                    ConflictableTransactionError::Abort(StoreError::Json {
                        what: "scene record",
                        source,
                    })
                })?;
                for (i, e) in encoded.iter().enumerate() {
                    let i = i as u32;
                    frames.insert(&frame_key(id, i, BlobKind::Rgb), e.rgb.as_slice())?;
                    frames.insert(&frame_key(id, i, BlobKind::Depth), e.depth.as_slice())?;
                    if let Some(a) = &e.depth_aligned {
                        frames.insert(&frame_key(id, i, BlobKind::DepthAligned), a.as_slice())?;
                    }
                }
                let size = frame_bytes + entry_bytes(&id.key(), &json);
                scenes.insert(&id.key(), json)?;
                sizes.insert(&id.key(), &size.to_be_bytes())?;
                Ok(id)
            })
            .map_err(self.tx_err("commit scene"))?;
        self.flush_if_every_commit()?;
        self.apply_retention()?;
        Ok(id)
    }

    /// The committed scene `id`.
    ///
    /// # Errors
    /// [`StoreError::SceneNotFound`], sled failures, an undecodable record.
    pub fn scene(&self, id: SceneId) -> Result<SceneRecord, StoreError> {
        let v = self.scenes.get(id.key()).map_err(self.sled_err("read scene"))?;
        let v = v.ok_or(StoreError::SceneNotFound(id))?;
        self.decode_record(id, &v)
    }

    fn decode_record(&self, id: SceneId, v: &[u8]) -> Result<SceneRecord, StoreError> {
        let rec: SceneRecord = serde_json::from_slice(v)
            .map_err(|e| self.corrupt(format!("scene {id} record: {e}")))?;
        if rec.id != id {
            return Err(self.corrupt(format!("scene key {id} holds record of scene {}", rec.id)));
        }
        Ok(rec)
    }

    /// Up to `limit` committed scenes, oldest first, skipping the first `offset`.
    ///
    /// # Errors
    /// sled failures, undecodable records.
    pub fn list_scenes(&self, offset: usize, limit: usize) -> Result<Vec<SceneRecord>, StoreError> {
        self.scenes
            .iter()
            .skip(offset)
            .take(limit)
            .map(|kv| {
                let (k, v) = kv.map_err(self.sled_err("list scenes"))?;
                let id = SceneId::from_key(&k)
                    .ok_or_else(|| self.corrupt(format!("scene key of {} bytes", k.len())))?;
                self.decode_record(id, &v)
            })
            .collect()
    }

    /// Ids of all committed scenes, oldest first.
    ///
    /// # Errors
    /// sled failures.
    pub fn scene_ids(&self) -> Result<Vec<SceneId>, StoreError> {
        self.sizes
            .iter()
            .keys()
            .map(|k| {
                let k = k.map_err(self.sled_err("list scene ids"))?;
                SceneId::from_key(&k)
                    .ok_or_else(|| self.corrupt(format!("size key of {} bytes", k.len())))
            })
            .collect()
    }

    fn blob(
        &self,
        id: SceneId,
        index: usize,
        kind: BlobKind,
    ) -> Result<Option<(FrameRef, Vec<u8>)>, StoreError> {
        let rec = self.scene(id)?;
        let frames = rec.frames.len();
        let fr = rec.frames.into_iter().nth(index).ok_or(StoreError::FrameNotFound {
            scene: id,
            index,
            frames,
        })?;
        let want = match kind {
            BlobKind::Rgb => fr.rgb_png,
            BlobKind::Depth => fr.depth_png,
            BlobKind::DepthAligned => match fr.depth_aligned_png {
                Some(b) => b,
                None => return Ok(None),
            },
        };
        let key = frame_key(id, index as u32, kind);
        let v = self.frames.get(key).map_err(self.sled_err("read frame"))?.ok_or_else(|| {
            self.corrupt(format!("scene {id} frame {index} {kind:?}: image missing"))
        })?;
        if blob_ref(&v) != want {
            return Err(self.corrupt(format!(
                "scene {id} frame {index} {kind:?}: checksum/size mismatch ({} bytes)",
                v.len()
            )));
        }
        Ok(Some((fr, v.to_vec())))
    }

    /// The RGB PNG of frame `index` of scene `id`, as stored (checksum verified).
    ///
    /// # Errors
    /// Unknown scene or frame, corruption, sled failures.
    pub fn frame_rgb_png(&self, id: SceneId, index: usize) -> Result<Vec<u8>, StoreError> {
        let (_, png) = self
            .blob(id, index, BlobKind::Rgb)?
            .ok_or_else(|| self.corrupt(format!("scene {id} frame {index}: no RGB reference")))?;
        Ok(png)
    }

    /// The decoded RGB image of frame `index`.
    ///
    /// # Errors
    /// As [`Store::frame_rgb_png`], plus PNG decoding.
    pub fn frame_rgb(&self, id: SceneId, index: usize) -> Result<RgbImage, StoreError> {
        let png = self.frame_rgb_png(id, index)?;
        png::decode_rgb_png(&png).map_err(|source| StoreError::Codec {
            scene: id,
            index,
            what: "rgb",
            source,
        })
    }

    /// The depth image (depth camera's image, metres) of frame `index`.
    ///
    /// # Errors
    /// Unknown scene or frame, corruption, decoding, sled failures.
    pub fn frame_depth(&self, id: SceneId, index: usize) -> Result<DepthImage, StoreError> {
        let (fr, png) = self
            .blob(id, index, BlobKind::Depth)?
            .ok_or_else(|| self.corrupt(format!("scene {id} frame {index}: no depth reference")))?;
        self.decode_depth(id, index, &fr, &png, "depth")
    }

    /// The colour-registered depth of frame `index` (metres), `None` if it was not stored.
    ///
    /// # Errors
    /// As [`Store::frame_depth`].
    pub fn frame_depth_aligned(
        &self,
        id: SceneId,
        index: usize,
    ) -> Result<Option<DepthImage>, StoreError> {
        match self.blob(id, index, BlobKind::DepthAligned)? {
            Some((fr, png)) => self.decode_depth(id, index, &fr, &png, "aligned depth").map(Some),
            None => Ok(None),
        }
    }

    fn decode_depth(
        &self,
        id: SceneId,
        index: usize,
        fr: &FrameRef,
        png: &[u8],
        what: &'static str,
    ) -> Result<DepthImage, StoreError> {
        png::decode_depth_png(png, fr.depth_scale_mm).map_err(|source| StoreError::Codec {
            scene: id,
            index,
            what,
            source,
        })
    }
}

#[cfg(test)]
mod tests;
