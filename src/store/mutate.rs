//! Store mutations after commit: deletion, retention, results and picks, statistics.

use sled::transaction::{abort, ConflictableTransactionError, Transactional};

use std::collections::HashSet;

use super::record::{frame_key, BlobKind, Pick, SceneId, SceneRecord, StoreCheck, StoreStats};
use super::{blob_ref, entry_bytes, read_u64, Store, StoreError};
use crate::results::PoseResults;

impl Store {
    /// Deletes scene `id` with its frames, results and picks, atomically.
    ///
    /// # Errors
    /// [`StoreError::SceneNotFound`], corruption, sled failures.
    pub fn delete_scene(&self, id: SceneId) -> Result<(), StoreError> {
        self.delete_scene_no_flush(id)?;
        self.flush_if_every_commit()
    }

    fn delete_scene_no_flush(&self, id: SceneId) -> Result<(), StoreError> {
        let trees = (&self.scenes, &self.frames, &self.results, &self.picks, &self.sizes);
        trees
            .transaction(|(scenes, frames, results, picks, sizes)| {
                let Some(v) = scenes.remove(&id.key())? else {
                    return abort(StoreError::SceneNotFound(id));
                };
                let rec: SceneRecord = serde_json::from_slice(&v).map_err(|e| {
                    ConflictableTransactionError::Abort(
                        self.corrupt(format!("scene {id} record: {e}")),
                    )
                })?;
                for (i, fr) in rec.frames.iter().enumerate() {
                    let i = i as u32;
                    frames.remove(&frame_key(id, i, BlobKind::Rgb))?;
                    frames.remove(&frame_key(id, i, BlobKind::Depth))?;
                    if fr.depth_aligned_png.is_some() {
                        frames.remove(&frame_key(id, i, BlobKind::DepthAligned))?;
                    }
                }
                results.remove(&id.key())?;
                picks.remove(&id.key())?;
                sizes.remove(&id.key())?;
                Ok(())
            })
            .map_err(self.tx_err("delete scene"))
    }

    /// Scene count and logical bytes (and sled's disk size).
    ///
    /// # Errors
    /// Corrupt size entries, sled failures.
    pub fn stats(&self) -> Result<StoreStats, StoreError> {
        let sizes = self.scene_sizes()?;
        Ok(StoreStats {
            scenes: sizes.len() as u64,
            bytes: sizes.iter().map(|&(_, b)| b).sum(),
            disk_bytes: self.db.size_on_disk().map_err(self.sled_err("size on disk"))?,
        })
    }

    fn scene_sizes(&self) -> Result<Vec<(SceneId, u64)>, StoreError> {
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
            match self.delete_scene_no_flush(id) {
                // A concurrent delete got there first: same outcome.
                Ok(()) | Err(StoreError::SceneNotFound(_)) => {}
                Err(e) => return Err(e),
            }
            count -= 1;
            bytes = bytes.saturating_sub(b);
            deleted.push(id);
        }
        if !deleted.is_empty() {
            self.flush_if_every_commit()?;
        }
        Ok(deleted)
    }

    /// Transactionally replaces the value of `tree[id]` (which must belong to an existing
    /// scene) and adjusts the scene's size. `update` maps the old value to the new one.
    fn update_scene_blob<F>(
        &self,
        id: SceneId,
        tree: &sled::Tree,
        update: F,
    ) -> Result<(), StoreError>
    where
        F: Fn(Option<&[u8]>) -> Result<Vec<u8>, StoreError>,
    {
        (&self.sizes, tree)
            .transaction(|(sizes, tree)| {
                let Some(size) = sizes.get(id.key())? else {
                    return abort(StoreError::SceneNotFound(id));
                };
                let Some(size) = read_u64(&size) else {
                    return abort(self.corrupt(format!("scene {id} size entry")));
                };
                let old = tree.get(id.key())?;
                let new = update(old.as_deref()).map_err(ConflictableTransactionError::Abort)?;
                let old_bytes = old.as_deref().map_or(0, |o| entry_bytes(&id.key(), o));
                let size = size.saturating_sub(old_bytes) + entry_bytes(&id.key(), &new);
                tree.insert(&id.key(), new)?;
                sizes.insert(&id.key(), &size.to_be_bytes())?;
                Ok(())
            })
            .map_err(self.tx_err("update scene"))?;
        self.flush_if_every_commit()?;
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
        self.update_scene_blob(id, &self.results, |_| Ok(json.clone()))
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

    fn decode_picks(&self, id: SceneId, v: &[u8]) -> Result<Vec<Pick>, StoreError> {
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
        self.update_scene_blob(id, &self.picks, |old| {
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

    /// Scans the whole store: every committed scene's blobs present with matching checksums,
    /// no blob without a scene, sizes and scenes in one-to-one correspondence. Reads every
    /// image: for tests and maintenance, not the hot path.
    ///
    /// # Errors
    /// Undecodable records, sled failures.
    pub fn check(&self) -> Result<StoreCheck, StoreError> {
        let mut referenced = HashSet::new();
        let mut scene_ids = HashSet::new();
        let mut out = StoreCheck::default();
        for rec in self.list_scenes(0, usize::MAX)? {
            out.scenes += 1;
            scene_ids.insert(rec.id);
            for (i, fr) in rec.frames.iter().enumerate() {
                let i = i as u32;
                let blobs = [
                    (BlobKind::Rgb, Some(fr.rgb_png)),
                    (BlobKind::Depth, Some(fr.depth_png)),
                    (BlobKind::DepthAligned, fr.depth_aligned_png),
                ];
                for (kind, want) in blobs {
                    let Some(want) = want else { continue };
                    let key = frame_key(rec.id, i, kind);
                    let got = self.frames.get(key).map_err(self.sled_err("check frames"))?;
                    if got.as_deref().map(blob_ref) != Some(want) {
                        out.bad_blobs += 1;
                    }
                    referenced.insert(key);
                }
            }
            if self.sizes.get(rec.id.key()).map_err(self.sled_err("check sizes"))?.is_none() {
                out.bad_size_entries += 1;
            }
        }
        for k in self.frames.iter().keys() {
            let k = k.map_err(self.sled_err("check frames"))?;
            out.blobs += 1;
            if !<[u8; 13]>::try_from(k.as_ref()).is_ok_and(|k| referenced.contains(&k)) {
                out.orphan_blobs += 1;
            }
        }
        out.bad_size_entries +=
            self.scene_sizes()?.iter().filter(|(id, _)| !scene_ids.contains(id)).count() as u64;
        Ok(out)
    }
}
