//! What the server needs from scene storage ([`SceneRepository`]) and from the capture
//! path ([`CaptureTrigger`]), with in-memory implementations for tests and for running
//! without a store. The records are the store's ([`NewScene`], [`Pick`], [`SceneId`]) and
//! the results are [`PoseResults`]; the sled store (DESIGN.md §7) implements
//! [`SceneRepository`] in [`super::sled_repo`].

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, MutexGuard};

use serde::{Deserialize, Serialize};

use crate::camera::Frame;
use crate::results::PoseResults;
use crate::store::{note_of, now_unix_ms, NewScene, Pick, PickFeedback, SceneId, StoreError};

/// Errors of a repository. The server maps every variant to a 500 without details.
#[derive(Debug, thiserror::Error)]
pub enum RepoError {
    /// The backing store failed.
    #[error("scene store failed while {context}")]
    Backend {
        /// What was being done.
        context: &'static str,
        /// The store's error (logged, never sent to clients).
        #[source]
        source: StoreError,
    },
}

impl RepoError {
    /// A `map_err` adapter: the store's error while doing `context`.
    pub fn backend(context: &'static str) -> impl Fn(StoreError) -> Self {
        move |source| Self::Backend { context, source }
    }

    /// The store's error behind this one.
    pub fn store_error(&self) -> Option<&StoreError> {
        match self {
            Self::Backend { source, .. } => Some(source),
        }
    }
}

/// Camera name recorded for scenes captured through the server.
pub const CAPTURE_CAMERA_NAME: &str = "glint-serve";

/// The scene of one capture through the server: `frame` taken now, with the request's note.
pub fn captured_scene(frame: Frame, note: Option<String>) -> NewScene {
    NewScene::capture(frame, now_unix_ms(), CAPTURE_CAMERA_NAME, note)
}

/// What the API lists about a scene.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SceneSummary {
    /// The scene id.
    pub id: SceneId,
    /// Capture wall-clock time, ms since the Unix epoch.
    pub captured_at_unix_ms: u64,
    /// Colour image width, px.
    pub width: u32,
    /// Colour image height, px.
    pub height: u32,
    /// Whether pose results have been stored for this scene.
    pub has_poses: bool,
    /// Bytes the scene occupies in the store (approximate for compressed stores).
    pub stored_bytes: u64,
    /// Free-text note.
    pub note: Option<String>,
}

/// One page of scenes, newest first.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ScenePage {
    /// The scenes of this page.
    pub scenes: Vec<SceneSummary>,
    /// All scenes in the store.
    pub total: usize,
}

/// One page of picks, newest first.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PickPage {
    /// The picks of this page.
    pub picks: Vec<Pick>,
    /// All recorded picks.
    pub total: usize,
}

/// Scene storage as the server uses it. Calls are blocking; the server runs them on
/// tokio's blocking pool.
pub trait SceneRepository: Send + Sync {
    /// Stores a scene and returns its summary (with the new id).
    ///
    /// # Errors
    /// Backend failure; nothing half-written stays visible.
    fn insert(&self, scene: NewScene) -> Result<SceneSummary, RepoError>;
    /// Scenes newest first, skipping `offset`, at most `limit`.
    ///
    /// # Errors
    /// Backend failure.
    fn list(&self, offset: usize, limit: usize) -> Result<ScenePage, RepoError>;
    /// One scene's summary; `None` if unknown.
    ///
    /// # Errors
    /// Backend failure.
    fn get(&self, id: SceneId) -> Result<Option<SceneSummary>, RepoError>;
    /// One scene's frame; `None` if unknown.
    ///
    /// # Errors
    /// Backend failure.
    fn frame(&self, id: SceneId) -> Result<Option<Frame>, RepoError>;
    /// Deletes a scene; `false` if it did not exist.
    ///
    /// # Errors
    /// Backend failure.
    fn delete(&self, id: SceneId) -> Result<bool, RepoError>;
    /// The scene's pose results; `None` when the slot is empty (or the scene unknown).
    ///
    /// # Errors
    /// Backend failure.
    fn pose_results(&self, id: SceneId) -> Result<Option<PoseResults>, RepoError>;
    /// The scene's pose results, shared: a repository that keeps results in memory hands out
    /// the same `Arc` until the next write, so answers computed from them can be reused
    /// ([`super::policy_cache`]). The default wraps [`Self::pose_results`] in a new `Arc`.
    ///
    /// # Errors
    /// Backend failure.
    fn shared_pose_results(
        &self,
        id: SceneId,
    ) -> Result<Option<std::sync::Arc<PoseResults>>, RepoError> {
        Ok(self.pose_results(id)?.map(std::sync::Arc::new))
    }
    /// The newest scene's id, `None` when the store is empty.
    ///
    /// # Errors
    /// Backend failure.
    fn latest_id(&self) -> Result<Option<SceneId>, RepoError>;
    /// Total bytes the store occupies.
    ///
    /// # Errors
    /// Backend failure.
    fn size_bytes(&self) -> Result<u64, RepoError>;
    /// Fills (replaces) a scene's pose-results slot; `false` if the scene is unknown.
    ///
    /// # Errors
    /// Backend failure.
    fn set_pose_results(&self, id: SceneId, results: PoseResults) -> Result<bool, RepoError>;
    /// Records a pick on scene `pick.scene_id`; `false` if that scene is unknown.
    ///
    /// # Errors
    /// Backend failure.
    fn add_pick(&self, pick: Pick) -> Result<bool, RepoError>;
    /// Picks newest first, skipping `offset`, at most `limit`.
    ///
    /// # Errors
    /// Backend failure.
    fn picks(&self, offset: usize, limit: usize) -> Result<PickPage, RepoError>;
    /// The picks of scene `id` in the order they were added (empty for an unknown scene).
    ///
    /// # Errors
    /// Backend failure.
    fn scene_picks(&self, id: SceneId) -> Result<Vec<Pick>, RepoError>;
    /// Stores robot feedback with pick `index` of scene `id`; `None` when there is no such
    /// pick.
    ///
    /// # Errors
    /// Backend failure.
    fn set_pick_feedback(
        &self,
        id: SceneId,
        index: usize,
        feedback: PickFeedback,
    ) -> Result<Option<Pick>, RepoError>;
    /// Refuses up front what [`SceneRepository::insert`] of a scene like the newest one would
    /// refuse for lack of disk space (a pick checks before the camera acts it out).
    ///
    /// # Errors
    /// The store's [`StoreError::InsufficientSpace`].
    fn ensure_room_for_scene(&self) -> Result<(), RepoError> {
        Ok(())
    }
}

/// Errors of a capture trigger.
#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    /// No frame has arrived yet (camera missing, starting or reconnecting): a 503.
    #[error("no camera frame available")]
    NoFrame,
    /// Storing the scene failed: a 500.
    #[error(transparent)]
    Repo(#[from] RepoError),
}

/// A capture request's body (all optional; an empty body is allowed).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CaptureRequest {
    /// Free-text note stored with the scene.
    #[serde(default)]
    pub note: Option<String>,
}

/// The capture path behind `POST /api/v1/capture`: grab the current frame and store it
/// as a new scene. The daemon implements it over its latest-frame slot; tests use fakes.
pub trait CaptureTrigger: Send + Sync {
    /// Captures and stores a scene (blocking).
    ///
    /// # Errors
    /// [`CaptureError::NoFrame`] without a frame, [`CaptureError::Repo`] on store failure.
    fn capture(&self, request: CaptureRequest) -> Result<SceneSummary, CaptureError>;
}

#[derive(Debug, Clone)]
struct StoredScene {
    summary: SceneSummary,
    /// The first frame of the scene (what the API serves), `None` for a scene without one.
    frame: Option<Frame>,
    poses: Option<PoseResults>,
    picks: Vec<Pick>,
}

#[derive(Debug, Default)]
struct MemoryInner {
    /// The last id handed out (ids start at 1).
    next_id: u64,
    scenes: BTreeMap<SceneId, StoredScene>,
}

/// A [`SceneRepository`] in memory (tests, or a daemon run without a store).
#[derive(Debug, Default)]
pub struct MemoryRepository {
    inner: Mutex<MemoryInner>,
}

/// Bytes a frame occupies uncompressed (what [`MemoryRepository`] reports).
pub fn frame_bytes(frame: &Frame) -> u64 {
    let depth = frame.depth_m.len() + frame.depth_aligned_to_color.as_ref().map_or(0, Vec::len);
    (frame.rgb.len() + depth * std::mem::size_of::<f32>()) as u64
}

impl MemoryRepository {
    /// An empty repository; ids start at 1.
    pub fn new() -> Self {
        Self::default()
    }

    fn lock(&self) -> MutexGuard<'_, MemoryInner> {
        // A poisoned lock only means another thread panicked mid-call; the map stays valid.
        self.inner.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

impl SceneRepository for MemoryRepository {
    fn insert(&self, scene: NewScene) -> Result<SceneSummary, RepoError> {
        let mut inner = self.lock();
        inner.next_id += 1;
        let id = SceneId(inner.next_id);
        let (width, height) = scene.frames.first().map_or((0, 0), |f| {
            (f.color_intrinsics.pinhole.width, f.color_intrinsics.pinhole.height)
        });
        let summary = SceneSummary {
            id,
            captured_at_unix_ms: scene.created_unix_ms.unwrap_or_else(now_unix_ms),
            width,
            height,
            has_poses: false,
            stored_bytes: scene.frames.iter().map(frame_bytes).sum(),
            note: note_of(&scene.tags).map(str::to_string),
        };
        let frame = scene.frames.into_iter().next();
        inner.scenes.insert(
            id,
            StoredScene { summary: summary.clone(), frame, poses: None, picks: Vec::new() },
        );
        Ok(summary)
    }

    fn list(&self, offset: usize, limit: usize) -> Result<ScenePage, RepoError> {
        let inner = self.lock();
        let scenes =
            inner.scenes.values().rev().skip(offset).take(limit).map(|s| s.summary.clone());
        Ok(ScenePage { scenes: scenes.collect(), total: inner.scenes.len() })
    }

    fn get(&self, id: SceneId) -> Result<Option<SceneSummary>, RepoError> {
        Ok(self.lock().scenes.get(&id).map(|s| s.summary.clone()))
    }

    fn frame(&self, id: SceneId) -> Result<Option<Frame>, RepoError> {
        Ok(self.lock().scenes.get(&id).and_then(|s| s.frame.clone()))
    }

    fn delete(&self, id: SceneId) -> Result<bool, RepoError> {
        Ok(self.lock().scenes.remove(&id).is_some())
    }

    fn pose_results(&self, id: SceneId) -> Result<Option<PoseResults>, RepoError> {
        Ok(self.lock().scenes.get(&id).and_then(|s| s.poses.clone()))
    }

    fn latest_id(&self) -> Result<Option<SceneId>, RepoError> {
        Ok(self.lock().scenes.keys().next_back().copied())
    }

    fn size_bytes(&self) -> Result<u64, RepoError> {
        Ok(self.lock().scenes.values().map(|s| s.summary.stored_bytes).sum())
    }

    fn set_pose_results(&self, id: SceneId, results: PoseResults) -> Result<bool, RepoError> {
        let mut inner = self.lock();
        Ok(match inner.scenes.get_mut(&id) {
            Some(s) => {
                s.summary.has_poses = true;
                s.poses = Some(results);
                true
            }
            None => false,
        })
    }

    fn add_pick(&self, pick: Pick) -> Result<bool, RepoError> {
        let mut inner = self.lock();
        Ok(match inner.scenes.get_mut(&pick.scene_id) {
            Some(s) => {
                s.picks.push(pick);
                true
            }
            None => false,
        })
    }

    fn scene_picks(&self, id: SceneId) -> Result<Vec<Pick>, RepoError> {
        Ok(self.lock().scenes.get(&id).map(|s| s.picks.clone()).unwrap_or_default())
    }

    fn set_pick_feedback(
        &self,
        id: SceneId,
        index: usize,
        feedback: PickFeedback,
    ) -> Result<Option<Pick>, RepoError> {
        let mut inner = self.lock();
        let pick = inner.scenes.get_mut(&id).and_then(|s| s.picks.get_mut(index));
        Ok(pick.map(|p| {
            p.feedback = Some(feedback);
            p.clone()
        }))
    }

    fn picks(&self, offset: usize, limit: usize) -> Result<PickPage, RepoError> {
        let inner = self.lock();
        let all = inner.scenes.values().rev().flat_map(|s| s.picks.iter().rev());
        let total = inner.scenes.values().map(|s| s.picks.len()).sum();
        Ok(PickPage { picks: all.skip(offset).take(limit).cloned().collect(), total })
    }
}

/// A [`CaptureTrigger`] that stores whatever frame `source` returns (the daemon passes its
/// latest-frame slot; tests pass a fixed frame).
pub struct FrameCapture<F> {
    source: F,
    repo: Arc<dyn SceneRepository>,
}

impl<F> FrameCapture<F>
where
    F: Fn() -> Option<Frame> + Send + Sync,
{
    /// Stores frames from `source` into `repo`.
    pub fn new(source: F, repo: Arc<dyn SceneRepository>) -> Self {
        Self { source, repo }
    }
}

impl<F> CaptureTrigger for FrameCapture<F>
where
    F: Fn() -> Option<Frame> + Send + Sync,
{
    fn capture(&self, request: CaptureRequest) -> Result<SceneSummary, CaptureError> {
        let frame = (self.source)().ok_or(CaptureError::NoFrame)?;
        Ok(self.repo.insert(captured_scene(frame, request.note))?)
    }
}
