//! The store's records (JSON values in sled, and `record.json` in each scene folder) and key
//! layout.
//!
//! Keys are big-endian so sled's lexicographic order is numeric order: scenes iterate oldest
//! first. Layout 1 kept frames in sled under frame key = scene id (8 bytes) ‖ frame index
//! (4 bytes) ‖ [`BlobKind`] (1 byte); layout 2 keeps them as files ([`super::files`]).

use serde::{Deserialize, Serialize};

use crate::camera::intrinsics::StreamIntrinsics;
use crate::camera::Frame;

/// A scene's id: monotonic, never reused (a counter committed with each scene).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(transparent)]
pub struct SceneId(pub u64);

impl std::fmt::Display for SceneId {
    /// As the number, honouring width and fill (`{id:06}` pads like a `u64`).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        std::fmt::Display::fmt(&self.0, f)
    }
}

impl SceneId {
    /// The sled key.
    pub(crate) fn key(self) -> [u8; 8] {
        self.0.to_be_bytes()
    }

    /// Parses a sled key.
    pub(crate) fn from_key(key: &[u8]) -> Option<Self> {
        <[u8; 8]>::try_from(key).ok().map(|b| Self(u64::from_be_bytes(b)))
    }
}

/// Which image of a frame a blob holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum BlobKind {
    /// 8-bit RGB PNG.
    Rgb = 0,
    /// 16-bit depth PNG in the depth camera's image.
    Depth = 1,
    /// 16-bit depth PNG registered to the colour image.
    DepthAligned = 2,
}

/// Frame blob key.
pub(crate) fn frame_key(scene: SceneId, index: u32, kind: BlobKind) -> [u8; 13] {
    let mut k = [0u8; 13];
    k[..8].copy_from_slice(&scene.key());
    k[8..12].copy_from_slice(&index.to_be_bytes());
    k[12] = kind as u8;
    k
}

/// Where a stored PNG is and how to check it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct BlobRef {
    /// PNG size in bytes.
    pub bytes: u64,
    /// FNV-1a 64 of the PNG bytes.
    pub fnv1a64: u64,
}

/// A stored frame's metadata (the images are in the frames tree).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameRef {
    /// Intrinsics of the colour image.
    pub color_intrinsics: StreamIntrinsics,
    /// Intrinsics of the depth image.
    pub depth_intrinsics: StreamIntrinsics,
    /// Device capture time, µs.
    pub device_timestamp_us: u64,
    /// Device frame counter.
    pub frame_counter: u64,
    /// Millimetres per unit of the depth PNGs (BOP `depth_scale`).
    pub depth_scale_mm: f64,
    /// The RGB PNG.
    pub rgb_png: BlobRef,
    /// The depth PNG (depth camera image).
    pub depth_png: BlobRef,
    /// The colour-registered depth PNG, when the frame had one.
    pub depth_aligned_png: Option<BlobRef>,
}

/// A committed scene as readers see it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneRecord {
    /// Its id.
    pub id: SceneId,
    /// Capture time, ms since the Unix epoch.
    pub created_unix_ms: u64,
    /// Camera name (e.g. `"sim"`, `"realsense"`).
    pub camera_name: String,
    /// Camera serial number (empty when the camera has none).
    pub camera_serial: String,
    /// Free-form tags (part name, run name, …).
    pub tags: Vec<String>,
    /// Frames, in capture order; frame `i` is addressed by index `i`.
    pub frames: Vec<FrameRef>,
}

/// Tag prefix that carries a capture's free-text note (`"note:<text>"`).
pub const NOTE_TAG_PREFIX: &str = "note:";

/// The note of a scene's tags (the first `"note:"` tag), if any.
pub fn note_of(tags: &[String]) -> Option<&str> {
    tags.iter().find_map(|t| t.strip_prefix(NOTE_TAG_PREFIX))
}

/// A scene to commit.
#[derive(Debug, Clone, PartialEq)]
pub struct NewScene {
    /// Capture time, ms since the Unix epoch; `None` = the commit time.
    pub created_unix_ms: Option<u64>,
    /// Camera name.
    pub camera_name: String,
    /// Camera serial number.
    pub camera_serial: String,
    /// Free-form tags.
    pub tags: Vec<String>,
    /// The frames (at least one).
    pub frames: Vec<Frame>,
}

impl NewScene {
    /// One captured frame from camera `camera_name`, with an optional note (kept as a
    /// [`NOTE_TAG_PREFIX`] tag).
    pub fn capture(
        frame: Frame,
        captured_at_unix_ms: u64,
        camera_name: &str,
        note: Option<String>,
    ) -> Self {
        Self {
            created_unix_ms: Some(captured_at_unix_ms),
            camera_name: camera_name.to_string(),
            camera_serial: String::new(),
            tags: note.map(|n| vec![format!("{NOTE_TAG_PREFIX}{n}")]).unwrap_or_default(),
            frames: vec![frame],
        }
    }
}

/// The scene id of a pick decoded from a list written before picks carried one; the store
/// replaces it with the list's key on every read.
fn scene_of_key() -> SceneId {
    SceneId(0)
}

/// One pick reported on a scene (robot feedback, DESIGN.md §7 "pick feedback"): the store's
/// record and the API's (`POST picks`, `GET picks`) alike. Fields added after store schema 1
/// shipped default when absent, so older pick lists still decode (`next_scene` is the name
/// the first lists used for `next_scene_id`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Pick {
    /// The scene the pick was planned on (in the store: the key of its list).
    #[serde(default = "scene_of_key")]
    pub scene_id: SceneId,
    /// When it was reported, ms since the Unix epoch.
    pub time_unix_ms: u64,
    /// Whether the grasp succeeded.
    pub success: bool,
    /// Index of the picked instance: into the scene's pose results for a robot pick, into the
    /// simulation's ground truth for an explicit sim pick; `None` when only a position was
    /// reported.
    #[serde(default)]
    pub instance: Option<u32>,
    /// Reported position of the picked object's origin in the camera frame, metres.
    #[serde(default)]
    pub cam_t_obj_m: Option<[f64; 3]>,
    /// The scene captured after the pick (the next step of the incremental loop).
    #[serde(default, alias = "next_scene")]
    pub next_scene_id: Option<SceneId>,
    /// What a simulating camera did (removed instance, re-settle); `None` for a camera that
    /// only observes.
    #[serde(default)]
    pub outcome: Option<crate::camera::PickOutcome>,
    /// The robot's feedback on the grasp (`POST picks/{id}/result`), once given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub feedback: Option<super::PickFeedback>,
}

impl Pick {
    /// Plain robot feedback: instance `instance` of scene `scene_id`'s results, picked or not.
    pub fn feedback(scene_id: SceneId, instance: u32, success: bool, time_unix_ms: u64) -> Self {
        Self {
            scene_id,
            time_unix_ms,
            success,
            instance: Some(instance),
            cam_t_obj_m: None,
            next_scene_id: None,
            outcome: None,
            feedback: None,
        }
    }
}

/// Store size as retention sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct StoreStats {
    /// Committed scenes.
    pub scenes: u64,
    /// Logical bytes of all scenes: keys + values of their records, frames, results and picks
    /// (what retention by bytes limits).
    pub bytes: u64,
    /// Bytes on disk: the scene files plus sled's index (log-structured: the index lags
    /// deletions until segments are reclaimed; scene files are freed at once).
    pub disk_bytes: u64,
}
