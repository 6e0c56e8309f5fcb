//! What the server needs from scene storage ([`SceneRepository`]) and from the capture
//! path ([`CaptureTrigger`]), with in-memory implementations for tests and for running
//! without a store. The sled store (DESIGN.md §7) implements [`SceneRepository`] in the
//! integration; the server never sees its types.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, MutexGuard};

use serde::{Deserialize, Serialize};

use crate::camera::Frame;

/// Identifier of a stored scene (monotonic, never reused).
pub type SceneId = u64;

/// Errors of a repository. The server maps every variant to a 500 without details.
#[derive(Debug, thiserror::Error)]
pub enum RepoError {
    /// The backing store failed.
    #[error("scene store failed while {context}: {message}")]
    Backend {
        /// What was being done.
        context: String,
        /// The backend's message (logged, never sent to clients).
        message: String,
    },
}

/// A scene to store: one capture.
#[derive(Debug, Clone)]
pub struct NewScene {
    /// The captured frame.
    pub frame: Frame,
    /// Capture wall-clock time, ms since the Unix epoch.
    pub captured_at_unix_ms: u64,
    /// Free-text note from the capture request.
    pub note: Option<String>,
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

/// Version of the [`PoseResults`] schema written into each results slot.
pub const POSE_RESULTS_SCHEMA: u32 = 1;

/// Who produced a pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PoseSource {
    /// MoPR (the paper's multi-view pose reasoning).
    Mopr,
    /// LINE-2D + ICP, no reasoning (baseline).
    Line2dIcp,
    /// Ground truth of a simulated scene (evaluation only).
    GroundTruth,
    /// Written by another system through the repository.
    External,
}

/// One estimated object pose (filled by MoPR later; the server never invents one).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectPose {
    /// BOP object id.
    pub obj_id: u32,
    /// Rotation model → camera, row-major 3×3.
    pub cam_r_obj: [f64; 9],
    /// Translation model → camera, metres.
    pub cam_t_obj_m: [f64; 3],
    /// Confidence in `[0, 1]` (higher is better).
    pub score: f64,
    /// The part has symmetries: `cam_r_obj` is one representative of its equivalence class
    /// (compare with ADD-S; a grasp must be valid for every representative).
    #[serde(default)]
    pub symmetric: bool,
    /// Estimated visible fraction of the object in `[0, 1]`, when the estimator gives one
    /// (occluded parts are poor picks).
    #[serde(default)]
    pub visib_fract: Option<f64>,
    /// Who produced the pose.
    pub source: PoseSource,
}

/// The pose-results slot of a scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseResults {
    /// [`POSE_RESULTS_SCHEMA`] at write time.
    pub schema_version: u32,
    /// Estimated poses; the index is the instance number picks refer to.
    pub objects: Vec<ObjectPose>,
}

impl PoseResults {
    /// Results of the current schema.
    pub fn new(objects: Vec<ObjectPose>) -> Self {
        Self { schema_version: POSE_RESULTS_SCHEMA, objects }
    }
}

/// A recorded pick (`POST /api/v1/picks`, `GET /api/v1/picks`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PickRecord {
    /// The scene the pick was planned on.
    pub scene_id: SceneId,
    /// When it was reported, ms since the Unix epoch.
    pub time_unix_ms: u64,
    /// Whether the grasp succeeded.
    pub success: bool,
    /// Instance of the scene's pose results (robot pick) or of the sim ground truth.
    pub instance: Option<u32>,
    /// Picked object origin in the camera frame, metres (when reported as a position).
    pub cam_t_obj_m: Option<[f64; 3]>,
    /// The scene captured after the pick.
    pub next_scene_id: Option<SceneId>,
    /// What a simulating camera did; `None` when the camera only observes.
    pub outcome: Option<crate::camera::PickOutcome>,
}

/// One page of picks, newest first.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PickPage {
    /// The picks of this page.
    pub picks: Vec<PickRecord>,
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
    fn add_pick(&self, pick: PickRecord) -> Result<bool, RepoError>;
    /// Picks newest first, skipping `offset`, at most `limit`.
    ///
    /// # Errors
    /// Backend failure.
    fn picks(&self, offset: usize, limit: usize) -> Result<PickPage, RepoError>;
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
    frame: Frame,
    poses: Option<PoseResults>,
    picks: Vec<PickRecord>,
}

#[derive(Debug, Default)]
struct MemoryInner {
    next_id: SceneId,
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
        let id = inner.next_id;
        let k = &scene.frame.color_intrinsics.pinhole;
        let summary = SceneSummary {
            id,
            captured_at_unix_ms: scene.captured_at_unix_ms,
            width: k.width,
            height: k.height,
            has_poses: false,
            stored_bytes: frame_bytes(&scene.frame),
            note: scene.note,
        };
        inner.scenes.insert(
            id,
            StoredScene {
                summary: summary.clone(),
                frame: scene.frame,
                poses: None,
                picks: Vec::new(),
            },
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
        Ok(self.lock().scenes.get(&id).map(|s| s.frame.clone()))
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

    fn add_pick(&self, pick: PickRecord) -> Result<bool, RepoError> {
        let mut inner = self.lock();
        Ok(match inner.scenes.get_mut(&pick.scene_id) {
            Some(s) => {
                s.picks.push(pick);
                true
            }
            None => false,
        })
    }

    fn picks(&self, offset: usize, limit: usize) -> Result<PickPage, RepoError> {
        let inner = self.lock();
        let all = inner.scenes.values().rev().flat_map(|s| s.picks.iter().rev());
        let total = inner.scenes.values().map(|s| s.picks.len()).sum();
        Ok(PickPage { picks: all.skip(offset).take(limit).cloned().collect(), total })
    }
}

/// Wall-clock now, ms since the Unix epoch (0 if the clock is before 1970).
pub fn unix_ms_now() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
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
        Ok(self.repo.insert(NewScene {
            frame,
            captured_at_unix_ms: unix_ms_now(),
            note: request.note,
        })?)
    }
}
