//! Store mutations after commit: deletion, retention, results and picks, statistics, and the
//! removal of folders no committed scene owns.

use sled::transaction::{abort, TransactionError, Transactional};

use super::check::Unlisted;
use super::files;
use super::record::{Pick, SceneId, StoreStats};
use super::{entry_bytes, read_u64, Store, StoreError};
use crate::results::PoseResults;

/// Why an update transaction gave up (besides a store error).
enum UpdateAbort {
    /// The value changed since it was read: read, mirror and try again.
    Raced,
    /// A store error.
    Store(StoreError),
}

impl Store {
    /// Deletes scene `id` with its frames, results and picks: the index entries in one
    /// transaction, flushed, then the folder (its space is free at once).
    ///
    /// # Errors
    /// [`StoreError::SceneNotFound`], corruption, sled failures.
    pub fn delete_scene(&self, id: SceneId) -> Result<(), StoreError> {
        self.disk.release_if_low();
        if !self.contains(id)? {
            return Err(StoreError::SceneNotFound(id));
        }
        self.mark_deleted(&[id])?;
        self.unindex_scene(id)?;
        self.flush_if_every_commit(|| format!("delete of scene {id}"))?;
        self.remove_folders(&[id]);
        Ok(())
    }

    /// Marks folders as being deleted (durably), so a crash between the index delete and the
    /// folder's removal is not mistaken for a scene the index lost.
    fn mark_deleted(&self, ids: &[SceneId]) -> Result<(), StoreError> {
        for &id in ids {
            let dir = files::scene_dir(&self.path, id);
            if dir.exists() {
                files::write_synced(&dir.join(files::DELETED_MARKER), b"")?;
                files::sync_dir(&dir)?;
            }
        }
        Ok(())
    }

    /// Removes the index entries of scene `id` (not flushed, folder kept).
    fn unindex_scene(&self, id: SceneId) -> Result<(), StoreError> {
        let trees = (&self.scenes, &self.results, &self.picks, &self.sizes);
        trees
            .transaction(|(scenes, results, picks, sizes)| {
                if scenes.remove(&id.key())?.is_none() {
                    return abort(StoreError::SceneNotFound(id));
                }
                results.remove(&id.key())?;
                picks.remove(&id.key())?;
                sizes.remove(&id.key())?;
                Ok(())
            })
            .map_err(self.tx_err("delete scene"))
    }

    /// Removes the folders of unindexed scenes; a failure is logged (the next open removes
    /// what is left), the ballast is re-allocated when there is room again.
    fn remove_folders(&self, ids: &[SceneId]) {
        for &id in ids {
            if let Err(e) = files::remove_scene_dir(&self.path, id) {
                tracing::warn!("scene {id} deleted, its folder stays until the next start: {e}");
            }
        }
        self.disk.refill();
    }

    /// Reconciles the scene folders with the index (on open): a folder the index lists loses
    /// a leftover delete marker; one it does not list is a finished delete's leftover (marked:
    /// removed), an interrupted commit (no record: removed), or a complete scene the index
    /// does not know (an interrupted commit's last step, or an index that lost entries): it is
    /// verified and taken back, or moved to `quarantine/` when it does not verify. Returns how
    /// many folders changed.
    pub(crate) fn reconcile_folders(&self) -> Result<usize, StoreError> {
        let mut changed = 0;
        let quarantine =
            self.path.join(files::QUARANTINE_DIR).join(super::now_unix_ms().to_string());
        for (id, dir) in files::scene_dirs(&self.path)? {
            let marker = dir.join(files::DELETED_MARKER);
            if self.contains(id)? {
                if marker.exists() {
                    std::fs::remove_file(&marker).map_err(files::io_err(&marker, "removing"))?;
                    changed += 1;
                }
                continue;
            }
            changed += 1;
            match self.settle_unlisted(id, &dir, &quarantine)? {
                Unlisted::Removed => {}
                Unlisted::TakenBack => tracing::warn!(
                    "{}: scene {id} was complete on disk but not in the index (an interrupted \
                     commit, or an index that lost it): taken back",
                    self.path.display()
                ),
                Unlisted::Quarantined(damage) => tracing::warn!(
                    "{damage}: not in the index either; moved to {}",
                    quarantine.display()
                ),
            }
        }
        if changed > 0 {
            self.db.flush().map_err(self.sled_err("flush"))?;
        }
        Ok(changed)
    }

    /// Scene count and logical bytes (and an estimate of the bytes on disk).
    ///
    /// # Errors
    /// Corrupt size entries, sled failures.
    pub fn stats(&self) -> Result<StoreStats, StoreError> {
        let sizes = self.scene_sizes()?;
        let bytes = sizes.iter().map(|&(_, b)| b).sum();
        let index = self.db.size_on_disk().map_err(self.sled_err("size on disk"))?;
        Ok(StoreStats { scenes: sizes.len() as u64, bytes, disk_bytes: index + bytes })
    }

    /// Logical bytes of the newest scene (0 for an empty store): what a new scene like it needs.
    ///
    /// # Errors
    /// Corrupt size entries, sled failures.
    pub fn newest_scene_bytes(&self) -> Result<u64, StoreError> {
        match self.sizes.last().map_err(self.sled_err("read sizes"))? {
            Some((_, v)) => read_u64(&v).ok_or_else(|| self.corrupt("size entry".into())),
            None => Ok(0),
        }
    }

    pub(crate) fn scene_sizes(&self) -> Result<Vec<(SceneId, u64)>, StoreError> {
        self.sizes
            .iter()
            .map(|kv| {
                let (k, v) = kv.map_err(self.sled_err("read sizes"))?;
                match (SceneId::from_key(&k), read_u64(&v)) {
                    (Some(id), Some(b)) => Ok((id, b)),
                    _ => Err(self.corrupt(format!(
                        "size entry with {}-byte key and {}-byte value",
                        k.len(),
                        v.len()
                    ))),
                }
            })
            .collect()
    }

    /// Deletes oldest scenes until [`super::StoreConfig::max_scenes`] and
    /// [`super::StoreConfig::max_bytes`] hold. Runs after every commit and on open; returns
    /// the deleted ids, oldest first.
    ///
    /// # Errors
    /// Corruption, sled failures.
    pub fn apply_retention(&self) -> Result<Vec<SceneId>, StoreError> {
        let (max_scenes, max_bytes) = (self.config.max_scenes, self.config.max_bytes);
        if max_scenes.is_none() && max_bytes.is_none() {
            return Ok(Vec::new());
        }
        let sizes = self.scene_sizes()?;
        let mut count = sizes.len() as u64;
        let mut bytes: u64 = sizes.iter().map(|&(_, b)| b).sum();
        let mut deleted = Vec::new();
        for (id, b) in sizes {
            let over_count = max_scenes.is_some_and(|m| count > m);
            let over_bytes = max_bytes.is_some_and(|m| bytes > m);
            if !over_count && !over_bytes {
                break;
            }
            self.mark_deleted(&[id])?;
            match self.unindex_scene(id) {
                // A concurrent delete got there first: same outcome.
                Ok(()) | Err(StoreError::SceneNotFound(_)) => {}
                Err(e) => return Err(e),
            }
            count -= 1;
            bytes = bytes.saturating_sub(b);
            deleted.push(id);
        }
        if !deleted.is_empty() {
            self.flush_if_every_commit(|| format!("retention delete of {} scenes", deleted.len()))?;
            self.remove_folders(&deleted);
        }
        Ok(deleted)
    }

    /// Replaces the value of `tree[id]` (scene `id` must exist) and its mirror file `mirror`
    /// in the scene folder, and adjusts the scene's size. `update` maps the old value to the
    /// new one. The mirror is written first, so it is never older than the index.
    pub(super) fn update_scene_blob<F>(
        &self,
        id: SceneId,
        tree: &sled::Tree,
        mirror: &str,
        update: F,
    ) -> Result<(), StoreError>
    where
        F: Fn(Option<&[u8]>) -> Result<Vec<u8>, StoreError>,
    {
        let dir = files::scene_dir(&self.path, id);
        loop {
            if !self.contains(id)? {
                return Err(StoreError::SceneNotFound(id));
            }
            let old = tree.get(id.key()).map_err(self.sled_err("read scene data"))?;
            let new = update(old.as_deref())?;
            if let Err(e) = files::replace_synced(&dir.join(mirror), &new) {
                // A folder deleted meanwhile means the scene is gone.
                return Err(if self.contains(id)? { e } else { StoreError::SceneNotFound(id) });
            }
            let outcome = (&self.sizes, tree).transaction(|(sizes, tree)| {
                let Some(size) = sizes.get(id.key())? else {
                    return abort(UpdateAbort::Store(StoreError::SceneNotFound(id)));
                };
                let Some(size) = read_u64(&size) else {
                    return abort(UpdateAbort::Store(
                        self.corrupt(format!("scene {id} size entry")),
                    ));
                };
                let cur = tree.get(id.key())?;
                if cur.as_deref() != old.as_deref() {
                    return abort(UpdateAbort::Raced);
                }
                let old_bytes = cur.as_deref().map_or(0, |o| entry_bytes(&id.key(), o));
                let size = size.saturating_sub(old_bytes) + entry_bytes(&id.key(), &new);
                tree.insert(&id.key(), new.as_slice())?;
                sizes.insert(&id.key(), &size.to_be_bytes())?;
                Ok(())
            });
            match outcome {
                Ok(()) => break,
                Err(TransactionError::Abort(UpdateAbort::Raced)) => continue,
                Err(TransactionError::Abort(UpdateAbort::Store(e))) => return Err(e),
                Err(TransactionError::Storage(source)) => {
                    return Err(super::error::sled_error(&self.path, "update scene", source))
                }
            }
        }
        self.flush_if_every_commit(|| format!("update of scene {id} {mirror}"))?;
        self.apply_retention()?;
        Ok(())
    }

    /// Stores (replacing) the pose results of scene `id`, in the current results schema
    /// ([`PoseResults::to_json`]).
    ///
    /// # Errors
    /// [`StoreError::SceneNotFound`], [`StoreError::Results`] for non-finite numbers, sled
    /// failures.
    pub fn put_results(&self, id: SceneId, results: &PoseResults) -> Result<(), StoreError> {
        let value =
            results.to_json().map_err(|source| StoreError::Results { scene: id, source })?;
        let json = serde_json::to_vec(&value)
            .map_err(|source| StoreError::Json { what: "results", source })?;
        self.update_scene_blob(id, &self.results, files::RESULTS_FILE, |_| Ok(json.clone()))
    }

    /// The pose results of scene `id` in the current schema (older schemas are upgraded on
    /// read, [`PoseResults::from_json`]), `None` if none were stored.
    ///
    /// # Errors
    /// [`StoreError::SceneNotFound`], [`StoreError::Results`] for a record of no readable
    /// schema, corruption, sled failures.
    pub fn results(&self, id: SceneId) -> Result<Option<PoseResults>, StoreError> {
        let v = self.results.get(id.key()).map_err(self.sled_err("read results"))?;
        match v {
            Some(v) => {
                let value: serde_json::Value = serde_json::from_slice(&v)
                    .map_err(|e| self.corrupt(format!("scene {id} results: {e}")))?;
                PoseResults::from_json(&value)
                    .map(Some)
                    .map_err(|source| StoreError::Results { scene: id, source })
            }
            None => {
                self.scene(id)?;
                Ok(None)
            }
        }
    }

    /// Whether scene `id`'s results slot is filled (without decoding it).
    ///
    /// # Errors
    /// sled failures.
    pub fn has_results(&self, id: SceneId) -> Result<bool, StoreError> {
        self.results.contains_key(id.key()).map_err(self.sled_err("read results"))
    }

    pub(crate) fn decode_picks(&self, id: SceneId, v: &[u8]) -> Result<Vec<Pick>, StoreError> {
        let mut list: Vec<Pick> = serde_json::from_slice(v)
            .map_err(|e| self.corrupt(format!("scene {id} picks: {e}")))?;
        // The key is authoritative (lists of store schema 1 carry no scene id).
        for p in &mut list {
            p.scene_id = id;
        }
        Ok(list)
    }

    /// Appends a pick outcome to scene `pick.scene_id`.
    ///
    /// # Errors
    /// [`StoreError::SceneNotFound`], corruption, sled failures.
    pub fn add_pick(&self, pick: &Pick) -> Result<(), StoreError> {
        let id = pick.scene_id;
        self.update_scene_blob(id, &self.picks, files::PICKS_FILE, |old| {
            let mut list = match old {
                Some(o) => self.decode_picks(id, o)?,
                None => Vec::new(),
            };
            list.push(pick.clone());
            serde_json::to_vec(&list).map_err(|source| StoreError::Json { what: "picks", source })
        })
    }

    /// The picks of scene `id`, in the order they were added.
    ///
    /// # Errors
    /// [`StoreError::SceneNotFound`], corruption, sled failures.
    pub fn picks(&self, id: SceneId) -> Result<Vec<Pick>, StoreError> {
        match self.picks.get(id.key()).map_err(self.sled_err("read picks"))? {
            Some(v) => self.decode_picks(id, &v),
            None => {
                self.scene(id)?;
                Ok(Vec::new())
            }
        }
    }

    /// Picks of every scene, newest first (scenes newest first, a scene's picks newest first),
    /// after skipping `offset`, at most `limit`; also the total count.
    ///
    /// # Errors
    /// Corruption, sled failures.
    pub fn all_picks(&self, offset: usize, limit: usize) -> Result<(Vec<Pick>, usize), StoreError> {
        let mut all = Vec::new();
        for kv in self.picks.iter().rev() {
            let (k, v) = kv.map_err(self.sled_err("read picks"))?;
            let id = SceneId::from_key(&k)
                .ok_or_else(|| self.corrupt(format!("picks key of {} bytes", k.len())))?;
            all.extend(self.decode_picks(id, &v)?.into_iter().rev());
        }
        let total = all.len();
        Ok((all.into_iter().skip(offset).take(limit).collect(), total))
    }
}
