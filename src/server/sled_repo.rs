//! The server's [`SceneRepository`] on the sled scene store ([`crate::store::Store`]): the
//! appliance's production storage. Data flows store → server; the store knows nothing of
//! HTTP.

use crate::camera::Frame;
use crate::store::{self, SceneRecord, Store, StoreError};

use super::repo::{
    NewScene, PickPage, PickRecord, PoseResults, RepoError, SceneId, ScenePage, SceneRepository,
    SceneSummary,
};

/// Camera name recorded for scenes captured through the server.
const CAPTURE_CAMERA_NAME: &str = "glint-serve";
/// Tag prefix that carries the capture note.
const NOTE_TAG_PREFIX: &str = "note:";

fn backend(context: &str, e: StoreError) -> RepoError {
    RepoError::Backend { context: context.to_string(), message: e.to_string() }
}

/// [`SceneRepository`] over a sled [`Store`].
#[derive(Debug, Clone)]
pub struct SledRepository {
    store: Store,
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
            self.store.results(rec.id).map_err(|e| backend("reading results", e))?.is_some();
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
        let note =
            rec.tags.iter().find_map(|t| t.strip_prefix(NOTE_TAG_PREFIX)).map(str::to_string);
        Ok(SceneSummary {
            id: rec.id.0,
            captured_at_unix_ms: rec.created_unix_ms,
            width,
            height,
            has_poses,
            stored_bytes,
            note,
        })
    }

    fn record(&self, id: SceneId) -> Result<Option<SceneRecord>, RepoError> {
        match self.store.scene(store::SceneId(id)) {
            Ok(r) => Ok(Some(r)),
            Err(StoreError::SceneNotFound { .. }) => Ok(None),
            Err(e) => Err(backend("reading a scene", e)),
        }
    }
}

impl SceneRepository for SledRepository {
    fn insert(&self, scene: NewScene) -> Result<SceneSummary, RepoError> {
        let tags = scene.note.map(|n| vec![format!("{NOTE_TAG_PREFIX}{n}")]).unwrap_or_default();
        let id = self
            .store
            .commit_scene(store::NewScene {
                created_unix_ms: Some(scene.captured_at_unix_ms),
                camera_name: CAPTURE_CAMERA_NAME.to_string(),
                camera_serial: String::new(),
                tags,
                frames: vec![scene.frame],
            })
            .map_err(|e| backend("committing a scene", e))?;
        let rec = self.store.scene(id).map_err(|e| backend("reading the new scene", e))?;
        self.summary(&rec)
    }

    fn list(&self, offset: usize, limit: usize) -> Result<ScenePage, RepoError> {
        let ids = self.store.scene_ids().map_err(|e| backend("listing scenes", e))?;
        let total = ids.len();
        let mut scenes = Vec::with_capacity(limit.min(total));
        for id in ids.iter().rev().skip(offset).take(limit) {
            let rec = self.store.scene(*id).map_err(|e| backend("reading a scene", e))?;
            scenes.push(self.summary(&rec)?);
        }
        Ok(ScenePage { scenes, total })
    }

    fn get(&self, id: SceneId) -> Result<Option<SceneSummary>, RepoError> {
        self.record(id)?.map(|r| self.summary(&r)).transpose()
    }

    fn frame(&self, id: SceneId) -> Result<Option<Frame>, RepoError> {
        let Some(rec) = self.record(id)? else { return Ok(None) };
        let Some(fr) = rec.frames.first() else { return Ok(None) };
        let sid = store::SceneId(id);
        let rgb = self.store.frame_rgb(sid, 0).map_err(|e| backend("decoding a frame", e))?;
        let depth = self.store.frame_depth(sid, 0).map_err(|e| backend("decoding a frame", e))?;
        let aligned =
            self.store.frame_depth_aligned(sid, 0).map_err(|e| backend("decoding a frame", e))?;
        Ok(Some(Frame {
            rgb: rgb.into_raw(),
            depth_m: depth.depth_m,
            depth_aligned_to_color: aligned.map(|d| d.depth_m),
            color_intrinsics: fr.color_intrinsics,
            depth_intrinsics: fr.depth_intrinsics,
            device_timestamp_us: fr.device_timestamp_us,
            frame_counter: fr.frame_counter,
        }))
    }

    fn delete(&self, id: SceneId) -> Result<bool, RepoError> {
        if self.record(id)?.is_none() {
            return Ok(false);
        }
        self.store.delete_scene(store::SceneId(id)).map_err(|e| backend("deleting a scene", e))?;
        Ok(true)
    }

    fn pose_results(&self, id: SceneId) -> Result<Option<PoseResults>, RepoError> {
        match self.store.results(store::SceneId(id)) {
            Ok(Some(v)) => serde_json::from_value(v).map(Some).map_err(|e| RepoError::Backend {
                context: "decoding pose results".into(),
                message: e.to_string(),
            }),
            Ok(None) | Err(StoreError::SceneNotFound { .. }) => Ok(None),
            Err(e) => Err(backend("reading results", e)),
        }
    }

    fn latest_id(&self) -> Result<Option<SceneId>, RepoError> {
        Ok(self.store.scene_ids().map_err(|e| backend("listing scenes", e))?.last().map(|i| i.0))
    }

    fn size_bytes(&self) -> Result<u64, RepoError> {
        Ok(self.store.stats().map_err(|e| backend("reading store stats", e))?.bytes)
    }

    fn set_pose_results(&self, id: SceneId, results: PoseResults) -> Result<bool, RepoError> {
        let value = serde_json::to_value(&results).map_err(|e| RepoError::Backend {
            context: "encoding pose results".into(),
            message: e.to_string(),
        })?;
        match self.store.put_results(store::SceneId(id), &value) {
            Ok(()) => Ok(true),
            Err(StoreError::SceneNotFound(_)) => Ok(false),
            Err(e) => Err(backend("writing results", e)),
        }
    }

    fn add_pick(&self, pick: PickRecord) -> Result<bool, RepoError> {
        let record = store::Pick {
            instance: pick.instance,
            cam_t_obj_m: pick.cam_t_obj_m,
            success: pick.success,
            time_unix_ms: pick.time_unix_ms,
            next_scene: pick.next_scene_id,
            outcome: pick.outcome,
        };
        match self.store.add_pick(store::SceneId(pick.scene_id), record) {
            Ok(()) => Ok(true),
            Err(StoreError::SceneNotFound(_)) => Ok(false),
            Err(e) => Err(backend("recording a pick", e)),
        }
    }

    fn picks(&self, offset: usize, limit: usize) -> Result<PickPage, RepoError> {
        let (page, total) =
            self.store.all_picks(offset, limit).map_err(|e| backend("listing picks", e))?;
        let picks = page
            .into_iter()
            .map(|(id, p)| PickRecord {
                scene_id: id.0,
                time_unix_ms: p.time_unix_ms,
                success: p.success,
                instance: p.instance,
                cam_t_obj_m: p.cam_t_obj_m,
                next_scene_id: p.next_scene,
                outcome: p.outcome,
            })
            .collect();
        Ok(PickPage { picks, total })
    }
}
