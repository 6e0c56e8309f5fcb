//! The server's [`SceneRepository`] on the sled scene store ([`crate::store::Store`]): the
//! appliance's production storage. Data flows store → server; the store knows nothing of
//! HTTP. The records pass through as they are (one set of types, [`crate::store`]'s).

use std::sync::{Arc, Mutex, MutexGuard, PoisonError};

use crate::camera::Frame;
use crate::results::PoseResults;
use crate::store::{
    note_of, NewScene, Pick, PickFeedback, SceneId, SceneRecord, Store, StoreError,
};

use super::repo::{PickPage, RepoError, ScenePage, SceneRepository, SceneSummary};

/// [`SceneRepository`] over a sled [`Store`], with the most recently read pose results kept
/// in memory: a robot polls `next-pick` and the newest scene's poses many times per second,
/// and reading and parsing the results slot each time costs more than the answer (issue 15
/// item 9). Every write through the repository (a scene, results, a delete; retention runs
/// inside the scene commit) drops the cached entry after it is done, and a read that raced a
/// write does not fill the cache (the generation counter), so it never outlives what it
/// mirrors.
#[derive(Debug, Clone)]
pub struct SledRepository {
    store: Store,
    results_cache: Arc<Mutex<ResultsCache>>,
}

/// The cached results and the count of writes so far.
#[derive(Debug, Default)]
struct ResultsCache {
    generation: u64,
    entry: Option<(SceneId, Arc<PoseResults>)>,
}

/// `Ok(None)` for a scene that does not exist (or vanished meanwhile), the error otherwise.
fn unless_missing<T>(
    r: Result<T, StoreError>,
    context: &'static str,
) -> Result<Option<T>, RepoError> {
    match r {
        Ok(v) => Ok(Some(v)),
        Err(StoreError::SceneNotFound(_)) => Ok(None),
        Err(e) => Err(RepoError::backend(context)(e)),
    }
}

impl SledRepository {
    /// Wraps an open store.
    pub fn new(store: Store) -> Self {
        Self { store, results_cache: Arc::default() }
    }

    fn cache(&self) -> MutexGuard<'_, ResultsCache> {
        self.results_cache.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// After a write: drops the cached results, and any read begun before the write will not
    /// fill the cache.
    fn forget_results(&self) {
        let mut c = self.cache();
        c.generation += 1;
        c.entry = None;
    }

    /// `write`, then [`Self::forget_results`] whatever it returned.
    fn writing<T>(&self, write: impl FnOnce() -> T) -> T {
        let out = write();
        self.forget_results();
        out
    }

    /// The store.
    pub fn store(&self) -> &Store {
        &self.store
    }

    fn summary(&self, rec: &SceneRecord) -> Result<SceneSummary, RepoError> {
        let has_poses =
            self.store.has_results(rec.id).map_err(RepoError::backend("reading results"))?;
        let (width, height) = rec
            .frames
            .first()
            .map(|f| (f.color_intrinsics.pinhole.width, f.color_intrinsics.pinhole.height))
            .unwrap_or((0, 0));
        let stored_bytes = rec
            .frames
            .iter()
            .map(|f| {
                f.rgb_png.bytes
                    + f.depth_png.bytes
                    + f.depth_aligned_png.as_ref().map_or(0, |b| b.bytes)
            })
            .sum();
        Ok(SceneSummary {
            id: rec.id,
            captured_at_unix_ms: rec.created_unix_ms,
            width,
            height,
            has_poses,
            stored_bytes,
            note: note_of(&rec.tags).map(str::to_string),
        })
    }

    fn record(&self, id: SceneId) -> Result<Option<SceneRecord>, RepoError> {
        unless_missing(self.store.scene(id), "reading a scene")
    }
}

impl SceneRepository for SledRepository {
    fn insert(&self, scene: NewScene) -> Result<SceneSummary, RepoError> {
        let id = self
            .writing(|| self.store.commit_scene(scene))
            .map_err(RepoError::backend("committing a scene"))?;
        let rec = self.store.scene(id).map_err(RepoError::backend("reading the new scene"))?;
        self.summary(&rec)
    }

    fn list(&self, offset: usize, limit: usize) -> Result<ScenePage, RepoError> {
        let ids = self.store.scene_ids().map_err(RepoError::backend("listing scenes"))?;
        let total = ids.len();
        let mut scenes = Vec::with_capacity(limit.min(total));
        for id in ids.iter().rev().skip(offset).take(limit) {
            // A scene deleted since the ids were listed is left out, not an error.
            if let Some(rec) = self.record(*id)? {
                scenes.push(self.summary(&rec)?);
            }
        }
        Ok(ScenePage { scenes, total })
    }

    fn get(&self, id: SceneId) -> Result<Option<SceneSummary>, RepoError> {
        self.record(id)?.map(|r| self.summary(&r)).transpose()
    }

    fn frame(&self, id: SceneId) -> Result<Option<Frame>, RepoError> {
        let Some(rec) = self.record(id)? else { return Ok(None) };
        let Some(fr) = rec.frames.first() else { return Ok(None) };
        // Each read may find the scene deleted meanwhile: that is "not found", not a failure.
        let decoding = "reading a frame";
        let Some(rgb) = unless_missing(self.store.frame_rgb(id, 0), decoding)? else {
            return Ok(None);
        };
        let Some(depth) = unless_missing(self.store.frame_depth(id, 0), decoding)? else {
            return Ok(None);
        };
        let Some(aligned) = unless_missing(self.store.frame_depth_aligned(id, 0), decoding)? else {
            return Ok(None);
        };
        Ok(Some(Frame {
            rgb: rgb.into_raw(),
            depth_m: depth.depth_m,
            depth_aligned_to_color: aligned.map(|d| d.depth_m),
            color_intrinsics: fr.color_intrinsics,
            depth_intrinsics: fr.depth_intrinsics,
            device_timestamp_us: fr.device_timestamp_us,
            frame_counter: fr.frame_counter,
            instance_masks: None,
        }))
    }

    fn delete(&self, id: SceneId) -> Result<bool, RepoError> {
        let deleted = self.writing(|| self.store.delete_scene(id));
        Ok(unless_missing(deleted, "deleting a scene")?.is_some())
    }

    fn pose_results(&self, id: SceneId) -> Result<Option<PoseResults>, RepoError> {
        Ok(self.shared_pose_results(id)?.map(|r| PoseResults::clone(&r)))
    }

    fn shared_pose_results(&self, id: SceneId) -> Result<Option<Arc<PoseResults>>, RepoError> {
        let generation = {
            let c = self.cache();
            if let Some((cached, results)) = &c.entry {
                if *cached == id {
                    return Ok(Some(results.clone()));
                }
            }
            c.generation
        };
        let Some(results) = unless_missing(self.store.results(id), "reading results")?.flatten()
        else {
            return Ok(None);
        };
        let results = Arc::new(results);
        let mut c = self.cache();
        if c.generation == generation {
            c.entry = Some((id, results.clone()));
        }
        Ok(Some(results))
    }

    fn latest_id(&self) -> Result<Option<SceneId>, RepoError> {
        self.store.latest_scene_id().map_err(RepoError::backend("reading the newest scene id"))
    }

    fn size_bytes(&self) -> Result<u64, RepoError> {
        Ok(self.store.stats().map_err(RepoError::backend("reading store stats"))?.bytes)
    }

    fn set_pose_results(&self, id: SceneId, results: PoseResults) -> Result<bool, RepoError> {
        let written = self.writing(|| self.store.put_results(id, &results));
        Ok(unless_missing(written, "writing results")?.is_some())
    }

    fn add_pick(&self, pick: Pick) -> Result<bool, RepoError> {
        Ok(unless_missing(self.store.add_pick(&pick), "recording a pick")?.is_some())
    }

    fn scene_picks(&self, id: SceneId) -> Result<Vec<Pick>, RepoError> {
        Ok(unless_missing(self.store.picks(id), "reading picks")?.unwrap_or_default())
    }

    fn set_pick_feedback(
        &self,
        id: SceneId,
        index: usize,
        feedback: PickFeedback,
    ) -> Result<Option<Pick>, RepoError> {
        let stored = self.store.set_pick_feedback(id, index, &feedback);
        Ok(unless_missing(stored, "storing pick feedback")?.flatten())
    }

    fn picks(&self, offset: usize, limit: usize) -> Result<PickPage, RepoError> {
        let (picks, total) =
            self.store.all_picks(offset, limit).map_err(RepoError::backend("listing picks"))?;
        Ok(PickPage { picks, total })
    }

    fn ensure_room_for_scene(&self) -> Result<(), RepoError> {
        let typical =
            self.store.newest_scene_bytes().map_err(RepoError::backend("reading sizes"))?;
        self.store.ensure_room(typical).map_err(RepoError::backend("checking free space"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::synthetic::{synthetic_scene, SyntheticSceneParams};
    use crate::store::StoreConfig;

    /// Results whose one field tells them apart.
    fn results(marker: u32) -> PoseResults {
        let mut r = PoseResults::new(Vec::new());
        r.doubtful = vec![marker];
        r
    }

    #[test]
    fn cached_results_follow_every_write() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path(), &StoreConfig::default()).unwrap();
        let repo = SledRepository::new(store.clone());
        let params = SyntheticSceneParams { width: 8, height: 6, ..Default::default() };
        let a = repo.insert(synthetic_scene(1, &params)).unwrap().id;
        assert_eq!(repo.latest_id().unwrap(), Some(a));
        assert_eq!(repo.pose_results(a).unwrap(), None);
        assert!(repo.set_pose_results(a, results(1)).unwrap());
        assert_eq!(repo.pose_results(a).unwrap(), Some(results(1)));
        // Served from the cache now; a new write replaces what it serves.
        assert_eq!(repo.pose_results(a).unwrap(), Some(results(1)));
        assert!(repo.set_pose_results(a, results(2)).unwrap());
        assert_eq!(repo.pose_results(a).unwrap(), Some(results(2)));
        let b = repo.insert(synthetic_scene(2, &params)).unwrap().id;
        assert_eq!(repo.latest_id().unwrap(), Some(b));
        assert_eq!(repo.pose_results(b).unwrap(), None);
        assert_eq!(repo.pose_results(a).unwrap(), Some(results(2)));
        assert!(repo.delete(a).unwrap());
        assert_eq!(repo.pose_results(a).unwrap(), None);
        // The same shared results until a write.
        assert!(repo.set_pose_results(b, results(3)).unwrap());
        let (x, y) = (repo.shared_pose_results(b).unwrap(), repo.shared_pose_results(b).unwrap());
        assert!(Arc::ptr_eq(x.as_ref().unwrap(), y.as_ref().unwrap()));
        assert!(repo.set_pose_results(b, results(3)).unwrap());
        let z = repo.shared_pose_results(b).unwrap();
        assert!(!Arc::ptr_eq(x.as_ref().unwrap(), z.as_ref().unwrap()));
        // Every write bumps the generation a racing read compares before filling the cache.
        let generation = repo.cache().generation;
        repo.forget_results();
        assert_ne!(repo.cache().generation, generation);
    }
}
