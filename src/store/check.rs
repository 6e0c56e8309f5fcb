//! `glint store check` and `glint store salvage` (issue #16 item 9): find what is damaged,
//! name it, and keep every readable scene.
//!
//! - [`Store::check`] scans an open store: every frame file against its size and checksum,
//!   the record and mirror files against the index, folders the index does not list.
//! - [`inspect`] is `check` for a store whose index may not open: it then reports what the
//!   scene folders hold instead.
//! - [`salvage`] repairs: with a readable index it moves damaged scenes (and unlisted
//!   folders) to `quarantine/<time>/` and rewrites stale mirrors; with a damaged or missing
//!   index it moves the index files to quarantine and rebuilds the index from every folder
//!   whose record and frames verify. Nothing is deleted.

use std::path::{Path, PathBuf};

use serde::Serialize;

use super::files::{self, FileProblem};
use super::record::{BlobKind, SceneId, SceneRecord};
use super::{
    entry_bytes, now_unix_ms, open_index, Store, StoreConfig, StoreError, Upkeep, MAX_MIRROR_BYTES,
    NEXT_ID_KEY, SCHEMA_KEY, STORE_SCHEMA_VERSION,
};
use crate::results::PoseResults;

/// One damaged scene: the file and what is wrong with it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Damage {
    /// The scene.
    pub scene: SceneId,
    /// The damaged file (or folder).
    pub file: PathBuf,
    /// What is wrong.
    pub problem: String,
}

impl std::fmt::Display for Damage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "scene {}: {}: {}", self.scene, self.file.display(), self.problem)
    }
}

/// Result of [`Store::check`]: a full consistency scan.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct StoreCheck {
    /// Committed scenes.
    pub scenes: u64,
    /// Frame files read and verified.
    pub frame_files: u64,
    /// Scenes with a missing or damaged frame file, or an undecodable record: unreadable.
    pub damaged: Vec<Damage>,
    /// Record or mirror files that are missing or differ from the index (the scene reads
    /// fine; salvage rewrites them).
    pub stale_mirrors: Vec<Damage>,
    /// Folders no committed scene owns (an interrupted commit or delete).
    pub orphan_folders: Vec<SceneId>,
    /// Scenes without a size entry, or size entries without a scene.
    pub bad_size_entries: u64,
}

impl StoreCheck {
    /// Whether nothing at all is wrong.
    pub fn is_clean(&self) -> bool {
        self.damaged.is_empty()
            && self.stale_mirrors.is_empty()
            && self.orphan_folders.is_empty()
            && self.bad_size_entries == 0
    }
}

/// What [`inspect`] found.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(tag = "index", rename_all = "snake_case")]
pub enum Inspection {
    /// The index opened; its full check.
    Readable(StoreCheck),
    /// The index is damaged or missing; what the scene folders hold.
    Unreadable {
        /// Why the index does not open.
        error: String,
        /// Folders whose record and frames verify (salvage keeps them).
        readable: Vec<SceneId>,
        /// Folders that do not.
        damaged: Vec<Damage>,
    },
}

/// What [`salvage`] did.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct SalvageReport {
    /// Whether the index was rebuilt from the folders (it was damaged or missing).
    pub index_rebuilt: bool,
    /// Scenes in the store afterwards.
    pub kept: u64,
    /// Scenes (and unlisted folders) moved to quarantine, with why.
    pub quarantined: Vec<Damage>,
    /// Record and mirror files rewritten from the index.
    pub mirrors_rewritten: u64,
    /// Complete folders the index did not list, verified and taken back.
    pub adopted: u64,
    /// Where damaged files went (`None` when nothing was moved).
    pub quarantine: Option<PathBuf>,
}

/// Chains of an error as one line (for reports).
pub(super) fn chain(e: &(dyn std::error::Error + 'static)) -> String {
    let mut s = e.to_string();
    let mut next = e.source();
    while let Some(c) = next {
        let text = c.to_string();
        if !s.contains(&text) {
            s.push_str(": ");
            s.push_str(&text);
        }
        next = c.source();
    }
    s
}

/// Verifies a record's frame files; the first problem, or how many files were read.
fn verify_frames(root: &Path, rec: &SceneRecord) -> Result<u64, Damage> {
    let mut n = 0;
    for (i, fr) in rec.frames.iter().enumerate() {
        let blobs = [
            (BlobKind::Rgb, Some(fr.rgb_png)),
            (BlobKind::Depth, Some(fr.depth_png)),
            (BlobKind::DepthAligned, fr.depth_aligned_png),
        ];
        for (kind, want) in blobs {
            let Some(want) = want else { continue };
            let file = files::frame_file(root, rec.id, i, kind);
            files::read_verified(&file, want).map_err(|p| Damage {
                scene: rec.id,
                file: file.clone(),
                problem: p.to_string(),
            })?;
            n += 1;
        }
    }
    Ok(n)
}

/// Compares a mirror file with the index's value.
fn mirror_problem(file: &Path, index: Option<&[u8]>) -> Option<String> {
    match (files::read_small(file, MAX_MIRROR_BYTES), index) {
        (Ok(None), None) => None,
        (Ok(Some(f)), Some(i)) if f == i => None,
        (Ok(None), Some(_)) => Some("missing (the index has it)".into()),
        (Ok(Some(_)), None) => Some("present, but the index has none".into()),
        (Ok(Some(_)), Some(_)) => Some("differs from the index".into()),
        (Err(p), _) => Some(p.to_string()),
    }
}

impl Store {
    /// Scans the whole store: every frame file against its size and checksum, the record and
    /// mirror files against the index, folders without a committed scene, size entries.
    /// Reads every image: for maintenance and tests, not the hot path.
    ///
    /// # Errors
    /// sled and I/O failures (damage is reported, not an error).
    pub fn check(&self) -> Result<StoreCheck, StoreError> {
        let mut out = StoreCheck::default();
        let mut listed = std::collections::HashSet::new();
        for kv in self.scenes.iter() {
            let (k, v) = kv.map_err(self.sled_err("list scenes"))?;
            let Some(id) = SceneId::from_key(&k) else {
                out.bad_size_entries += 1;
                continue;
            };
            out.scenes += 1;
            listed.insert(id);
            let dir = files::scene_dir(&self.path, id);
            let rec = match self.decode_record(id, &v) {
                Ok(r) => r,
                Err(e) => {
                    out.damaged.push(Damage {
                        scene: id,
                        file: self.path.join("db"),
                        problem: chain(&e),
                    });
                    continue;
                }
            };
            match verify_frames(&self.path, &rec) {
                Ok(n) => out.frame_files += n,
                Err(d) => out.damaged.push(d),
            }
            let results = self.results.get(&k).map_err(self.sled_err("check results"))?;
            let picks = self.picks.get(&k).map_err(self.sled_err("check picks"))?;
            for (name, index) in [
                (files::RECORD_FILE, Some(v.as_ref())),
                (files::RESULTS_FILE, results.as_deref()),
                (files::PICKS_FILE, picks.as_deref()),
            ] {
                let file = dir.join(name);
                if let Some(problem) = mirror_problem(&file, index) {
                    out.stale_mirrors.push(Damage { scene: id, file, problem });
                }
            }
            if !self.sizes.contains_key(&k).map_err(self.sled_err("check sizes"))? {
                out.bad_size_entries += 1;
            }
        }
        out.bad_size_entries +=
            self.scene_sizes()?.iter().filter(|(id, _)| !listed.contains(id)).count() as u64;
        out.orphan_folders = files::scene_dirs(&self.path)?
            .into_iter()
            .map(|(id, _)| id)
            .filter(|id| !listed.contains(id))
            .collect();
        Ok(out)
    }
}

/// A folder read back on its own (salvage of a lost index, a folder the index lost).
pub(crate) struct Scanned {
    record: SceneRecord,
    record_json: Vec<u8>,
    results: Option<Vec<u8>>,
    picks: Option<Vec<u8>>,
}

fn damage(scene: SceneId, file: PathBuf, problem: impl Into<String>) -> Damage {
    Damage { scene, file, problem: problem.into() }
}

/// Reads and verifies one scene folder without the index.
pub(crate) fn scan_folder(root: &Path, id: SceneId, dir: &Path) -> Result<Scanned, Damage> {
    let record_file = dir.join(files::RECORD_FILE);
    let record_json = match files::read_small(&record_file, MAX_MIRROR_BYTES) {
        Ok(Some(b)) => b,
        Ok(None) => return Err(damage(id, record_file, FileProblem::Missing.to_string())),
        Err(p) => return Err(damage(id, record_file, p.to_string())),
    };
    let record: SceneRecord = serde_json::from_slice(&record_json)
        .map_err(|e| damage(id, record_file.clone(), format!("undecodable record: {e}")))?;
    if record.id != id {
        return Err(damage(id, record_file, format!("holds the record of scene {}", record.id)));
    }
    verify_frames(root, &record)?;
    let mirror = |name: &str| -> Result<Option<Vec<u8>>, Damage> {
        let file = dir.join(name);
        files::read_small(&file, MAX_MIRROR_BYTES).map_err(|p| damage(id, file, p.to_string()))
    };
    let results = mirror(files::RESULTS_FILE)?;
    if let Some(r) = &results {
        let ok = serde_json::from_slice::<serde_json::Value>(r)
            .ok()
            .is_some_and(|v| PoseResults::from_json(&v).is_ok());
        if !ok {
            return Err(damage(id, dir.join(files::RESULTS_FILE), "undecodable results"));
        }
    }
    let picks = mirror(files::PICKS_FILE)?;
    if let Some(p) = &picks {
        if serde_json::from_slice::<Vec<super::record::Pick>>(p).is_err() {
            return Err(damage(id, dir.join(files::PICKS_FILE), "undecodable picks"));
        }
    }
    Ok(Scanned { record, record_json, results, picks })
}

/// Checks the store at `path` without deleting anything (a layout-1 store is migrated first,
/// losslessly). With a damaged or missing index, reports what the folders hold.
///
/// # Errors
/// A locked store, another schema version, I/O.
pub fn inspect(path: &Path, config: &StoreConfig) -> Result<Inspection, StoreError> {
    match Store::open_with(path, config, Upkeep::INSPECT) {
        Ok(store) => Ok(Inspection::Readable(store.check()?)),
        Err(e @ (StoreError::IndexCorrupt { .. } | StoreError::IndexMissing { .. })) => {
            let (mut readable, mut damaged) = (Vec::new(), Vec::new());
            for (id, dir) in files::scene_dirs(path)? {
                match scan_folder(path, id, &dir) {
                    Ok(_) => readable.push(id),
                    Err(d) => damaged.push(d),
                }
            }
            Ok(Inspection::Unreadable { error: chain(&e), readable, damaged })
        }
        Err(e) => Err(e),
    }
}

/// Where this salvage moves things: `quarantine/<unix ms>/`.
fn quarantine_dir(path: &Path) -> PathBuf {
    path.join(files::QUARANTINE_DIR).join(now_unix_ms().to_string())
}

fn move_into(from: &Path, to_dir: &Path, name: &str) -> Result<PathBuf, StoreError> {
    std::fs::create_dir_all(to_dir).map_err(files::io_err(to_dir, "creating quarantine"))?;
    let to = to_dir.join(name);
    std::fs::rename(from, &to).map_err(files::io_err(from, "moving into quarantine"))?;
    Ok(to)
}

/// Repairs the store at `path`, keeping every readable scene (see the module docs). Run it
/// with the daemon stopped.
///
/// # Errors
/// A locked store, another schema version, I/O and sled failures.
pub fn salvage(path: &Path, config: &StoreConfig) -> Result<SalvageReport, StoreError> {
    let quarantine = quarantine_dir(path);
    match Store::open_with(path, config, Upkeep::INSPECT) {
        Ok(store) => salvage_with_index(&store, &quarantine),
        Err(StoreError::IndexCorrupt { .. } | StoreError::IndexMissing { .. }) => {
            rebuild_index(path, config, &quarantine)
        }
        Err(e) => Err(e),
    }
}

fn salvage_with_index(store: &Store, quarantine: &Path) -> Result<SalvageReport, StoreError> {
    let check = store.check()?;
    let mut report = SalvageReport {
        index_rebuilt: false,
        kept: 0,
        quarantined: Vec::new(),
        mirrors_rewritten: 0,
        adopted: 0,
        quarantine: None,
    };
    for d in &check.damaged {
        match store.unindex_scene_for_salvage(d.scene) {
            Ok(()) | Err(StoreError::SceneNotFound(_)) => {}
            Err(e) => return Err(e),
        }
        let dir = files::scene_dir(&store.path, d.scene);
        if dir.exists() {
            move_into(&dir, quarantine, &format!("scene-{}", d.scene))?;
        }
        report.quarantined.push(d.clone());
    }
    for &id in &check.orphan_folders {
        let dir = files::scene_dir(&store.path, id);
        match store.settle_unlisted(id, &dir, quarantine)? {
            Unlisted::Removed => {}
            Unlisted::TakenBack => report.adopted += 1,
            Unlisted::Quarantined(d) => report.quarantined.push(d),
        }
    }
    let damaged: std::collections::HashSet<SceneId> =
        check.damaged.iter().map(|d| d.scene).collect();
    for d in check.stale_mirrors.iter().filter(|d| !damaged.contains(&d.scene)) {
        store.rewrite_mirror(d.scene, &d.file)?;
        report.mirrors_rewritten += 1;
    }
    store.db.flush().map_err(store.sled_err("flush"))?;
    report.kept = store.stats()?.scenes;
    if !report.quarantined.is_empty() {
        report.quarantine = Some(quarantine.to_path_buf());
    }
    Ok(report)
}

/// What became of a scene folder the index does not list.
pub(crate) enum Unlisted {
    /// A finished delete's leftover (marked) or an interrupted commit (no record): removed.
    Removed,
    /// Complete and verified: taken back into the index.
    TakenBack,
    /// It does not verify: moved to quarantine.
    Quarantined(Damage),
}

impl Store {
    /// Settles folder `dir` of scene `id`, which the index does not list (see [`Unlisted`]).
    pub(crate) fn settle_unlisted(
        &self,
        id: SceneId,
        dir: &Path,
        quarantine: &Path,
    ) -> Result<Unlisted, StoreError> {
        if dir.join(files::DELETED_MARKER).exists() || !dir.join(files::RECORD_FILE).exists() {
            files::remove_scene_dir(&self.path, id)?;
            return Ok(Unlisted::Removed);
        }
        match scan_folder(&self.path, id, dir) {
            Ok(s) => {
                self.adopt(&s)?;
                Ok(Unlisted::TakenBack)
            }
            Err(d) => {
                move_into(dir, quarantine, &format!("unlisted-{id}"))?;
                Ok(Unlisted::Quarantined(d))
            }
        }
    }

    /// Puts a verified folder's scene into the index (with its results and picks), and moves
    /// the id counter past it.
    pub(crate) fn adopt(&self, s: &Scanned) -> Result<(), StoreError> {
        let id = s.record.id;
        let k = id.key();
        let frame_bytes: u64 = s
            .record
            .frames
            .iter()
            .flat_map(|f| [Some(f.rgb_png), Some(f.depth_png), f.depth_aligned_png])
            .flatten()
            .map(|b| b.bytes)
            .sum();
        let mut size = frame_bytes + entry_bytes(&k, &s.record_json);
        self.scenes.insert(k, s.record_json.as_slice()).map_err(self.sled_err("adopt scene"))?;
        for (tree, value) in [(&self.results, &s.results), (&self.picks, &s.picks)] {
            if let Some(v) = value {
                size += entry_bytes(&k, v);
                tree.insert(k, v.as_slice()).map_err(self.sled_err("adopt scene"))?;
            }
        }
        self.sizes.insert(k, &size.to_be_bytes()).map_err(self.sled_err("adopt scene"))?;
        self.meta
            .fetch_and_update(NEXT_ID_KEY, |old| {
                let cur = old.and_then(super::read_u64).unwrap_or(1);
                Some(cur.max(id.0 + 1).to_be_bytes().to_vec())
            })
            .map_err(self.sled_err("adopt scene"))?;
        Ok(())
    }

    fn unindex_scene_for_salvage(&self, id: SceneId) -> Result<(), StoreError> {
        for tree in [&self.scenes, &self.results, &self.picks, &self.sizes] {
            tree.remove(id.key()).map_err(self.sled_err("salvage: unindex scene"))?;
        }
        Ok(())
    }

    /// Rewrites a record or mirror file of scene `id` from the index.
    fn rewrite_mirror(&self, id: SceneId, file: &Path) -> Result<(), StoreError> {
        let name = file.file_name().and_then(|n| n.to_str()).unwrap_or_default();
        let tree = match name {
            files::RECORD_FILE => &self.scenes,
            files::RESULTS_FILE => &self.results,
            files::PICKS_FILE => &self.picks,
            _ => return Ok(()),
        };
        let dir = files::scene_dir(&self.path, id);
        std::fs::create_dir_all(&dir).map_err(files::io_err(&dir, "creating scene folder"))?;
        match tree.get(id.key()).map_err(self.sled_err("read scene data"))? {
            Some(v) => files::replace_synced(file, &v),
            None => match std::fs::remove_file(file) {
                Ok(()) => Ok(()),
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
                Err(e) => Err(files::io_err(file, "removing stale mirror")(e)),
            },
        }
    }
}

/// Moves the damaged index aside and builds a new one from the readable folders.
fn rebuild_index(
    path: &Path,
    config: &StoreConfig,
    quarantine: &Path,
) -> Result<SalvageReport, StoreError> {
    let index_dir = quarantine.join("index");
    let keep = [files::SCENES_DIR, files::QUARANTINE_DIR, super::disk::BALLAST_FILE];
    let entries = std::fs::read_dir(path).map_err(files::io_err(path, "listing the store"))?;
    for entry in entries {
        let entry = entry.map_err(files::io_err(path, "listing the store"))?;
        let name = entry.file_name();
        if keep.iter().any(|k| name == *k) {
            continue;
        }
        move_into(&entry.path(), &index_dir, &name.to_string_lossy())?;
    }
    // A fresh index with the schema key, so it opens as a store (and not as a lost index).
    {
        let db = open_index(path, config)?;
        db.insert(SCHEMA_KEY, &STORE_SCHEMA_VERSION.to_be_bytes())
            .map_err(|source| super::error::sled_error(path, "rebuild index", source))?;
        db.flush().map_err(|source| super::error::sled_error(path, "flush", source))?;
    }
    let store = Store::open_with(path, config, Upkeep::INSPECT)?;
    let mut report = SalvageReport {
        index_rebuilt: true,
        kept: 0,
        quarantined: Vec::new(),
        mirrors_rewritten: 0,
        adopted: 0,
        quarantine: Some(quarantine.to_path_buf()),
    };
    for (id, dir) in files::scene_dirs(path)? {
        match store.settle_unlisted(id, &dir, quarantine)? {
            Unlisted::Removed => {}
            Unlisted::TakenBack => report.kept += 1,
            Unlisted::Quarantined(d) => report.quarantined.push(d),
        }
    }
    store.db.flush().map_err(store.sled_err("flush"))?;
    Ok(report)
}
