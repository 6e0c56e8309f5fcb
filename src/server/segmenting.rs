//! The instance masks of the daemon's frames (issue #17 item 6): before MoPR, each frame's
//! masks come from where `[reason] masks` says ([`MaskMode`]) — the camera's own (the sim
//! camera's degraded masks), the learned segmenter ([`crate::segment::model`], on every
//! RealSense and replay frame by default) or the classical one.
//!
//! The learned model is loaded on the worker thread the first time a frame needs it (with
//! `masks = "model"` at start-up, before the templates): a model that cannot be loaded fails
//! the scenes that need it, with the loading error in `/status`, and is not retried (the
//! config must change), never silently replaced by another segmenter.
//!
//! The masks of the last [`RECENT_MASKS`] reasoned scenes are kept in memory
//! ([`RecentMasks`]) for the dashboard's mask layer (`overlay.png?layer=masks`); the store
//! keeps the frames, not the masks, so an older scene (or one from before a restart) has none.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

use super::error::ErrorChain;
use crate::camera::Frame;
use crate::config::{MaskMode, SegmentConfig};
use crate::geometry::InstanceId;
use crate::segment::classical::{self, ClassicalParams};
use crate::segment::{SegmentFrame, SegmentModel};
use crate::store::SceneId;

/// Scenes whose masks the dashboard can show.
pub const RECENT_MASKS: usize = 16;

/// Where a frame's masks came from (the reasoning log and `/status`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum MaskOrigin {
    /// The camera's own.
    Camera,
    /// The learned segmenter.
    Model,
    /// The classical segmenter.
    Classical,
}

/// Errors of getting a frame's masks.
#[derive(Debug, thiserror::Error)]
pub enum SegmentingError {
    /// `masks = "camera"` and the camera gives none.
    #[error(
        "the camera gives no instance masks and [reason] masks = \"camera\" (set \"auto\" or \
         \"model\" to segment its frames)"
    )]
    NoCameraMasks,
    /// The learned segmenter could not be loaded (kept: the config must change).
    #[error("loading the segmentation model: {0}")]
    Load(String),
    /// Segmenting failed.
    #[error("segmenting the frame")]
    Segment(#[source] Box<dyn std::error::Error + Send + Sync>),
}

/// The worker's segmenter: the config and, once needed, the loaded model.
pub struct Segmenter {
    cfg: SegmentConfig,
    model: Option<Result<SegmentModel, String>>,
}

impl Segmenter {
    /// Nothing loaded yet.
    pub fn new(cfg: &SegmentConfig) -> Self {
        Self { cfg: cfg.clone(), model: None }
    }

    /// Whether every frame needs the learned model (load it at start-up).
    pub fn always_model(&self) -> bool {
        self.cfg.mode == MaskMode::Model
    }

    /// The model, loaded on first use.
    ///
    /// # Errors
    /// [`SegmentingError::Load`] with the loading error (the same on every call).
    pub fn model(&mut self) -> Result<&SegmentModel, SegmentingError> {
        let cfg = &self.cfg;
        let slot = self.model.get_or_insert_with(|| {
            SegmentModel::load(&cfg.model, &cfg.runtime).map_err(|e| ErrorChain(&e).to_string())
        });
        slot.as_ref().map_err(|e| SegmentingError::Load(e.clone()))
    }

    /// The masks of `frame` (colour intrinsics, `depth_m` registered to colour).
    ///
    /// # Errors
    /// [`SegmentingError`].
    pub fn masks(
        &mut self,
        frame: &Frame,
        depth_m: &[f32],
    ) -> Result<(Arc<Vec<InstanceId>>, MaskOrigin), SegmentingError> {
        let sf =
            SegmentFrame { intrinsics: frame.color_intrinsics.pinhole, rgb: &frame.rgb, depth_m };
        let boxed = |e: Box<dyn std::error::Error + Send + Sync>| SegmentingError::Segment(e);
        match (self.cfg.mode, &frame.instance_masks) {
            (MaskMode::Camera | MaskMode::Auto, Some(m)) => Ok((Arc::clone(m), MaskOrigin::Camera)),
            (MaskMode::Camera, None) => Err(SegmentingError::NoCameraMasks),
            (MaskMode::Classical, _) => {
                let seg = classical::run(&sf, &ClassicalParams::default())
                    .map_err(|e| boxed(Box::new(e)))?;
                Ok((Arc::new(seg.masks), MaskOrigin::Classical))
            }
            (MaskMode::Model | MaskMode::Auto, _) => {
                let seg = self.model()?.segment(&sf).map_err(|e| boxed(Box::new(e)))?;
                Ok((Arc::new(seg.masks), MaskOrigin::Model))
            }
        }
    }
}

/// One scene's kept masks.
type KeptMasks = (SceneId, MaskOrigin, Arc<Vec<InstanceId>>);

/// The masks of the last [`RECENT_MASKS`] reasoned scenes.
#[derive(Debug, Default)]
pub struct RecentMasks {
    inner: Mutex<VecDeque<KeptMasks>>,
}

impl RecentMasks {
    /// Remembers scene `id`'s masks (the oldest are forgotten).
    pub fn insert(&self, id: SceneId, origin: MaskOrigin, masks: Arc<Vec<InstanceId>>) {
        let mut q = self.inner.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        q.retain(|(s, _, _)| *s != id);
        q.push_back((id, origin, masks));
        while q.len() > RECENT_MASKS {
            q.pop_front();
        }
    }

    /// Scene `id`'s masks, if still kept.
    pub fn get(&self, id: SceneId) -> Option<(MaskOrigin, Arc<Vec<InstanceId>>)> {
        let q = self.inner.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        q.iter().find(|(s, _, _)| *s == id).map(|(_, o, m)| (*o, Arc::clone(m)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recent_masks_keep_the_newest_scenes() {
        let r = RecentMasks::default();
        for i in 0..(RECENT_MASKS as u64 + 3) {
            r.insert(SceneId(i), MaskOrigin::Model, Arc::new(vec![i as u32]));
        }
        assert!(r.get(SceneId(0)).is_none() && r.get(SceneId(2)).is_none());
        let (origin, m) = r.get(SceneId(RECENT_MASKS as u64 + 2)).unwrap();
        assert_eq!((origin, m[0]), (MaskOrigin::Model, RECENT_MASKS as u32 + 2));
    }

    #[test]
    fn camera_mode_refuses_a_frame_without_masks_and_classical_segments_it() {
        let frame = Frame::test_pattern(64, 48);
        let depth = frame.depth_m.clone();
        let cfg = SegmentConfig { mode: MaskMode::Camera, ..SegmentConfig::default() };
        let e = Segmenter::new(&cfg).masks(&frame, &depth).unwrap_err();
        assert!(e.to_string().contains("masks = \"camera\""), "{e}");
        let cfg = SegmentConfig { mode: MaskMode::Classical, ..SegmentConfig::default() };
        let (m, origin) = Segmenter::new(&cfg).masks(&frame, &depth).unwrap();
        assert_eq!((m.len(), origin), (64 * 48, MaskOrigin::Classical));
    }

    #[test]
    fn a_model_that_cannot_load_names_its_path_every_time() {
        let cfg = SegmentConfig {
            mode: MaskMode::Model,
            model: "/nonexistent/segment.onnx".into(),
            ..SegmentConfig::default()
        };
        let mut s = Segmenter::new(&cfg);
        let frame = Frame::test_pattern(64, 48);
        let depth = frame.depth_m.clone();
        for _ in 0..2 {
            let e = s.masks(&frame, &depth).unwrap_err().to_string();
            assert!(e.contains("/nonexistent/segment.onnx"), "{e}");
        }
    }
}
