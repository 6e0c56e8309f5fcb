//! LINE-2D (Hinterstoisser et al., TPAMI 2012; paper §III-B-1 Case 2, DESIGN.md §5.1),
//! following OpenCV's `cv::linemod::getDefaultLINE()` (one `ColorGradient(10, 63, 55)`
//! modality, pyramid T = {5, 8}); `reference/algorithms.md` §5 lists every step.
//!
//! Pipeline: [`quantize`] (strongest-channel colour gradient, 8 orientation bins, 3×3
//! majority) → [`template`] extraction (scattered features on the mask border) →
//! [`response`] (spreading, response maps, linearized memories) → [`matcher`]
//! (coarse-to-fine similarity, 0–100) → [`occlusion`] (Case 2: matching with the spread
//! gradients of occluded boundary parts removed).

pub mod matcher;
pub mod occlusion;
pub mod quantize;
pub mod quantize_fast;
mod refine;
pub mod response;
pub mod simd;
pub mod simd_match;
pub mod template;
pub mod templates;

pub use matcher::{dedupe_matches, Detector, Match, PreparedImage};
pub use occlusion::{OcclusionMatch, OcclusionParams};
pub use quantize::{quantize_color_gradients, QuantizedGradients};
pub use quantize_fast::{quantize_pyramid_into, quantize_scene_into, QuantizeWorkspace};
pub use template::{extract_template, Feature, Template, TemplateLevel, TemplateMetadata};

use crate::vision::VisionError;

/// Number of quantized orientation bins (one bit each in a byte).
pub const NUM_ORIENTATIONS: usize = 8;
/// Largest per-feature response (orientations equal).
pub const MAX_RESPONSE: u32 = 4;
/// The 8-bit accumulator holds at most 255 / [`MAX_RESPONSE`] = 63 features per level.
pub const MAX_FEATURES_PER_LEVEL: usize = 63;
/// Largest spreading step T accepted (OpenCV's local search is 16 cells wide).
pub const MAX_T: usize = 16;

/// LINE-2D parameters; [`Default`] is OpenCV's `getDefaultLINE()`.
#[derive(Debug, Clone, PartialEq)]
pub struct Line2dParams {
    /// Gradients with norm ≤ this are ignored when quantizing (OpenCV 10).
    pub weak_threshold: f32,
    /// Template features need a gradient norm > this (OpenCV 55).
    pub strong_threshold: f32,
    /// Features per template at level 0, halved at each coarser level (OpenCV 63).
    pub num_features: usize,
    /// Spreading step T per pyramid level, finest first (OpenCV {5, 8}); level l is at
    /// 1/2ˡ resolution.
    pub t_pyramid: Vec<usize>,
}

impl Default for Line2dParams {
    fn default() -> Self {
        Line2dParams {
            weak_threshold: 10.0,
            strong_threshold: 55.0,
            num_features: 63,
            t_pyramid: vec![5, 8],
        }
    }
}

impl Line2dParams {
    /// Checks the ranges the implementation relies on.
    ///
    /// # Errors
    /// [`LinemodError::InvalidParams`] naming the field.
    pub fn validate(&self) -> Result<(), LinemodError> {
        let bad =
            |field: &'static str, value: String| Err(LinemodError::InvalidParams { field, value });
        if !(self.weak_threshold.is_finite() && self.weak_threshold >= 0.0) {
            return bad("weak_threshold", self.weak_threshold.to_string());
        }
        if !(self.strong_threshold.is_finite() && self.strong_threshold >= 0.0) {
            return bad("strong_threshold", self.strong_threshold.to_string());
        }
        if self.num_features == 0 || self.num_features > MAX_FEATURES_PER_LEVEL {
            return bad("num_features", self.num_features.to_string());
        }
        if self.t_pyramid.is_empty()
            || self.t_pyramid.len() > 4
            || self.t_pyramid.iter().any(|&t| t == 0 || t > MAX_T)
            || (self.num_features >> (self.t_pyramid.len() - 1)) == 0
        {
            return bad("t_pyramid", format!("{:?}", self.t_pyramid));
        }
        Ok(())
    }
}

/// Errors of LINE-2D.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum LinemodError {
    /// An image operation failed.
    #[error(transparent)]
    Vision(#[from] VisionError),
    /// A parameter is out of range.
    #[error("invalid LINE-2D parameter {field} = {value}")]
    InvalidParams {
        /// Field name.
        field: &'static str,
        /// Its value, printed.
        value: String,
    },
    /// The image and mask differ in size, or the image is too small for the pyramid.
    #[error("{what}: {detail}")]
    BadInput {
        /// Which input.
        what: &'static str,
        /// What is wrong.
        detail: String,
    },
    /// Too few strong gradients on the mask border to extract a template.
    #[error("pyramid level {level}: {found} feature candidates, {needed} needed")]
    NotEnoughFeatures {
        /// Pyramid level.
        level: usize,
        /// Candidates found.
        found: usize,
        /// Features required at that level.
        needed: usize,
    },
    /// A template does not fit the detector (wrong number of levels, too many features).
    #[error("template {index}: {detail}")]
    BadTemplate {
        /// Index in the template slice.
        index: usize,
        /// What is wrong.
        detail: String,
    },
}
