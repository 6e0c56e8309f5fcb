//! [`ReplayCamera`]: serves a BOP split's images in order (scene, then image id) as
//! frames (DESIGN.md §7 `replay`). BOP depth is registered to the RGB image, so depth and
//! colour share intrinsics (per image, from `cam_K`), `color_t_depth` is the identity and
//! `depth_aligned_to_color` is the depth itself.

use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::bop::images::read_depth_png;
use crate::bop::BopDataset;
use crate::camera::intrinsics::{CameraIntrinsics, Extrinsics, StreamIntrinsics};
use crate::camera::{Camera, CameraError, CameraState, DeviceInfo, Frame};
use crate::geometry::models_info::MM_PER_M;
use crate::geometry::pinhole::Intrinsics;

/// Default synthetic frame interval of the replayed clock (30 fps).
pub const DEFAULT_FRAME_INTERVAL: Duration = Duration::from_micros(33_333);
/// Default depth sub-folder.
pub const DEFAULT_DEPTH_KIND: &str = "depth";

/// What to replay.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayConfig {
    /// Split folder (e.g. `test`, `train_pbr`).
    pub split: String,
    /// Scenes to serve (all of the split when `None`), served in ascending order.
    pub scene_ids: Option<Vec<u32>>,
    /// Depth sub-folder: `depth` (camera) or `depth_hc` (glint's dense simulated depth).
    pub depth_kind: String,
    /// Start again at the first image after the last.
    pub looping: bool,
    /// Spacing of the synthetic device timestamps.
    pub frame_interval: Duration,
}

impl ReplayConfig {
    /// Replays all scenes of `split` once, camera depth, 30 fps clock.
    pub fn new(split: impl Into<String>) -> Self {
        Self {
            split: split.into(),
            scene_ids: None,
            depth_kind: DEFAULT_DEPTH_KIND.to_owned(),
            looping: false,
            frame_interval: DEFAULT_FRAME_INTERVAL,
        }
    }
}

/// One replayable image.
#[derive(Debug, Clone, PartialEq)]
struct Item {
    rgb: PathBuf,
    depth: PathBuf,
    cam_k: [f64; 9],
    depth_scale_mm: f64,
}

/// A [`Camera`] over a BOP dataset folder.
pub struct ReplayCamera {
    root: PathBuf,
    config: ReplayConfig,
    state: CameraState,
    items: Vec<Item>,
    cursor: usize,
    served: u64,
    info: Option<DeviceInfo>,
    intrinsics: Option<CameraIntrinsics>,
    depth_scale_m: Option<f32>,
}

/// Errors of the replay source, attached to [`CameraError::Protocol`].
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The dataset could not be read.
    #[error(transparent)]
    Bop(#[from] crate::bop::BopError),
    /// An image could not be read or has the wrong size.
    #[error("{path}: {problem}")]
    Image {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
}

fn replay_err(context: impl Into<String>, e: impl Into<ReplayError>) -> CameraError {
    CameraError::protocol(context, e.into())
}

fn image_err(path: &Path, problem: impl Into<String>) -> CameraError {
    replay_err(
        "reading a replay image",
        ReplayError::Image { path: path.to_path_buf(), problem: problem.into() },
    )
}

impl ReplayCamera {
    /// A replay of the BOP dataset at `root`; nothing is read until `open`.
    pub fn new(root: impl Into<PathBuf>, config: ReplayConfig) -> Self {
        Self {
            root: root.into(),
            config,
            state: CameraState::Idle,
            items: Vec::new(),
            cursor: 0,
            served: 0,
            info: None,
            intrinsics: None,
            depth_scale_m: None,
        }
    }

    /// Number of images in the replay.
    pub fn len(&self) -> usize {
        self.items.len()
    }

    /// `true` before `open` or for an empty split.
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    fn load_frame(&self, item: &Item) -> Result<Frame, CameraError> {
        let rgb =
            image::open(&item.rgb).map_err(|e| image_err(&item.rgb, e.to_string()))?.to_rgb8();
        let (w, h) = rgb.dimensions();
        let depth = read_depth_png(&item.depth, item.depth_scale_mm)
            .map_err(|e| image_err(&item.depth, e.to_string()))?;
        if (depth.width, depth.height) != (w, h) {
            return Err(image_err(
                &item.depth,
                format!("depth is {}x{}, RGB is {w}x{h}", depth.width, depth.height),
            ));
        }
        let pinhole = Intrinsics::from_cam_k(&item.cam_k, w, h)
            .map_err(|e| image_err(&item.rgb, format!("cam_K: {e}")))?;
        let k = StreamIntrinsics::undistorted(pinhole);
        let interval_us = self.config.frame_interval.as_micros() as u64;
        Ok(Frame {
            rgb: rgb.into_raw(),
            depth_aligned_to_color: Some(depth.depth_m.clone()),
            depth_m: depth.depth_m,
            color_intrinsics: k,
            depth_intrinsics: k,
            device_timestamp_us: self.served.saturating_mul(interval_us),
            frame_counter: self.served,
            instance_masks: None,
        })
    }
}

impl Camera for ReplayCamera {
    fn open(&mut self) -> Result<(), CameraError> {
        if self.state != CameraState::Idle {
            return Err(CameraError::InvalidState { operation: "open", state: self.state });
        }
        let ds = BopDataset::open(&self.root).map_err(|e| replay_err("opening the dataset", e))?;
        let split = self.config.split.clone();
        let mut scene_ids = match &self.config.scene_ids {
            Some(ids) => ids.clone(),
            None => ds.scene_ids(&split).map_err(|e| replay_err("listing scenes", e))?,
        };
        scene_ids.sort_unstable();
        let mut items = Vec::new();
        for scene_id in scene_ids {
            let scene =
                ds.load_scene(&split, scene_id).map_err(|e| replay_err("loading a scene", e))?;
            for (&im_id, cam) in &scene.camera {
                let rgb = scene
                    .rgb_path(im_id)
                    .ok_or_else(|| image_err(&scene.dir, format!("no rgb/gray image {im_id}")))?;
                let cam_k: [f64; 9] = cam
                    .cam_k
                    .as_slice()
                    .try_into()
                    .map_err(|_| image_err(&scene.dir, format!("cam_K of image {im_id}")))?;
                items.push(Item {
                    rgb,
                    depth: scene.depth_path(&self.config.depth_kind, im_id),
                    cam_k,
                    depth_scale_mm: cam.depth_scale,
                });
            }
        }
        let Some(first) = items.first() else {
            return Err(CameraError::NotFound(format!(
                "{}: split {split} has no images",
                self.root.display()
            )));
        };
        let frame = self.load_frame(first)?;
        self.intrinsics = Some(CameraIntrinsics {
            color: frame.color_intrinsics,
            depth: frame.depth_intrinsics,
            color_t_depth: Extrinsics::identity(),
        });
        self.depth_scale_m = Some((first.depth_scale_mm / MM_PER_M) as f32);
        let folder = self.root.file_name().map(|n| n.to_string_lossy().into_owned());
        self.info = Some(DeviceInfo {
            name: "BOP replay".to_owned(),
            product_id: 0,
            serial: folder.unwrap_or_default(),
            firmware: String::new(),
            location: self.root.join(&split).display().to_string(),
        });
        self.items = items;
        self.state = CameraState::Opened;
        Ok(())
    }

    fn start(&mut self) -> Result<(), CameraError> {
        if self.state != CameraState::Opened {
            return Err(CameraError::InvalidState { operation: "start", state: self.state });
        }
        self.cursor = 0;
        self.state = CameraState::Streaming;
        Ok(())
    }

    /// Serves the next image immediately; `Ok(None)` once a non-looping replay is over.
    fn next_frame(&mut self, _timeout: Duration) -> Result<Option<Frame>, CameraError> {
        if self.state != CameraState::Streaming {
            return Err(CameraError::InvalidState { operation: "read frames", state: self.state });
        }
        if self.cursor >= self.items.len() {
            if !self.config.looping {
                return Ok(None);
            }
            self.cursor = 0;
        }
        let Some(item) = self.items.get(self.cursor).cloned() else {
            return Ok(None);
        };
        self.cursor += 1;
        let frame = self.load_frame(&item)?;
        self.served += 1;
        Ok(Some(frame))
    }

    crate::camera::camera_state_methods!();

    fn device_info(&self) -> Result<&DeviceInfo, CameraError> {
        self.info
            .as_ref()
            .ok_or(CameraError::InvalidState { operation: "read device info", state: self.state })
    }

    fn intrinsics(&self) -> Result<&CameraIntrinsics, CameraError> {
        self.intrinsics
            .as_ref()
            .ok_or(CameraError::InvalidState { operation: "read intrinsics", state: self.state })
    }

    fn depth_scale(&self) -> Result<f32, CameraError> {
        self.depth_scale_m.ok_or(CameraError::InvalidState {
            operation: "read the depth scale",
            state: self.state,
        })
    }
}
