//! The server's [`SceneRepository`] on the sled scene store ([`crate::store::Store`]): the
//! appliance's production storage. Data flows store → server; the store knows nothing of
//! HTTP. The records pass through as they are (one set of types, [`crate::store`]'s).

use crate::camera::Frame;
use crate::results::PoseResults;
use crate::store::{
    note_of, NewScene, Pick, PickFeedback, SceneId, SceneRecord, Store, StoreError,
};

use super::repo::{PickPage, RepoError, ScenePage, SceneRepository, SceneSummary};

/// [`SceneRepository`] over a sled [`Store`].
#[derive(Debug, Clone)]
pub struct SledRepository {
    store: Store,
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
        Self { store }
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
        let id =
            self.store.commit_scene(scene).map_err(RepoError::backend("committing a scene"))?;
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
        Ok(unless_missing(self.store.delete_scene(id), "deleting a scene")?.is_some())
    }

    fn pose_results(&self, id: SceneId) -> Result<Option<PoseResults>, RepoError> {
        Ok(unless_missing(self.store.results(id), "reading results")?.flatten())
    }

    fn latest_id(&self) -> Result<Option<SceneId>, RepoError> {
        Ok(self.store.scene_ids().map_err(RepoError::backend("listing scenes"))?.last().copied())
    }

    fn size_bytes(&self) -> Result<u64, RepoError> {
        Ok(self.store.stats().map_err(RepoError::backend("reading store stats"))?.bytes)
    }

    fn set_pose_results(&self, id: SceneId, results: PoseResults) -> Result<bool, RepoError> {
        Ok(unless_missing(self.store.put_results(id, &results), "writing results")?.is_some())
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
