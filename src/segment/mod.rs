//! Instance segmentation of the camera's own frames (DESIGN.md §2 `segment/`, issue #17):
//! one RGB-D frame in, the instance-mask map MoPR starts from out (the same
//! [`InstanceId`] map as [`crate::mopr::MoprFrame::masks`] — written out here as a doc path
//! only, `segment` sits beside `mopr` and imports nothing of it).
//!
//! - The learned segmenter: [`io`] (the pinned contract `training/segment_io.json`, shared
//!   with the Python training in `training/glint_segment/`), [`prepare`] (frame → network
//!   input), [`model`] (the ONNX session through [`crate::onnx`]), [`decode`] (centre peaks
//!   and offset voting → instance masks). A network of class-agnostic centre + offset heads is
//!   trained on simulated totes of the library parts only, so it must separate parts it has
//!   never seen; MoPR decides what they are.
//! - [`classical`]: a baseline with no learning (background planes by RANSAC, depth / normal /
//!   colour discontinuities, region growing), the reference the learned segmenter is measured
//!   against.
//!
//! The module knows nothing of HTTP, storage or devices: its input is a [`SegmentFrame`]
//! (borrowed buffers), its output a [`Segmentation`].

pub mod classical;
pub mod decode;
mod edges;
pub mod io;
pub mod model;
mod planes;
pub mod prepare;
mod regions;

pub use classical::ClassicalParams;
pub use io::{SegmentIo, SegmentIoError};
pub use model::{SegmentModel, SegmentModelError, SegmentRuntime};
pub use planes::BackgroundPlane;

use crate::geometry::{InstanceId, Intrinsics};
use crate::vision::VisionError;

/// Errors of segmentation.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SegmentError {
    /// A buffer does not match the frame's size.
    #[error("segment: `{buffer}` has {len} entries, expected {expected} for {width}x{height}")]
    BufferSize {
        /// Which buffer (`rgb`, `depth_m`).
        buffer: &'static str,
        /// Its length.
        len: usize,
        /// The length the intrinsics ask for.
        expected: usize,
        /// Image width, px.
        width: u32,
        /// Image height, px.
        height: u32,
    },
    /// The frame is smaller than the learned segmenter's input.
    #[error(
        "segment: a {width}x{height} frame is smaller than the segmenter's input \
         {min_width}x{min_height}"
    )]
    FrameTooSmall {
        /// Frame width, px.
        width: u32,
        /// Frame height, px.
        height: u32,
        /// Input width, px.
        min_width: u32,
        /// Input height, px.
        min_height: u32,
    },
    /// A parameter is out of range.
    #[error("segment parameter `{field}` = {value} is invalid: {reason}")]
    Param {
        /// Field name.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What is expected.
        reason: &'static str,
    },
    /// An image operation failed.
    #[error(transparent)]
    Vision(#[from] VisionError),
}

/// One RGB-D frame as the segmenters read it (depth registered to colour).
#[derive(Debug, Clone, Copy)]
pub struct SegmentFrame<'a> {
    /// The colour camera.
    pub intrinsics: Intrinsics,
    /// Interleaved RGB, `3 × width × height`.
    pub rgb: &'a [u8],
    /// z-depth, metres, 0 = missing, `width × height`.
    pub depth_m: &'a [f32],
}

impl SegmentFrame<'_> {
    /// `(width, height)` after checking every buffer against the intrinsics.
    ///
    /// # Errors
    /// [`SegmentError::BufferSize`] naming the first buffer of the wrong length.
    pub fn checked_size(&self) -> Result<(usize, usize), SegmentError> {
        let (width, height) = (self.intrinsics.width, self.intrinsics.height);
        let n = width as usize * height as usize;
        for (buffer, len, expected) in
            [("rgb", self.rgb.len(), 3 * n), ("depth_m", self.depth_m.len(), n)]
        {
            if len != expected {
                return Err(SegmentError::BufferSize { buffer, len, expected, width, height });
            }
        }
        Ok((width as usize, height as usize))
    }
}

/// One segmented instance.
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentInstance {
    /// Its id in [`Segmentation::masks`].
    pub id: InstanceId,
    /// Mask pixels.
    pub pixel_count: usize,
    /// Confidence used to rank instances (COCO-style AP): the segmenter documents what it is.
    pub score: f64,
}

/// The output of a segmenter.
#[derive(Debug, Clone, PartialEq)]
pub struct Segmentation {
    /// Instance-mask map, `width × height`, [`crate::geometry::NO_INSTANCE`] = background;
    /// ids are consecutive from 0 in raster order of each instance's first pixel.
    pub masks: Vec<InstanceId>,
    /// The instances, by id.
    pub instances: Vec<SegmentInstance>,
    /// Background planes found (the classical segmenter's tote floor, ground and walls).
    pub planes: Vec<BackgroundPlane>,
    /// Seconds per stage.
    pub timings: StageTimes,
}

/// Seconds a segmenter spent, in all and per stage (the classical: planes, edges, regions;
/// the learned: prepare, network, decode).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StageTimes {
    /// All of it.
    pub total_s: f64,
    /// `(stage, seconds)` in the order run.
    pub stages: Vec<(&'static str, f64)>,
}
