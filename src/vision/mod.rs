//! Image operations (DESIGN.md §2 `vision/`): an interleaved 8/16/32-bit image type, the
//! filters LINE-2D needs with OpenCV's exact integer behaviour (7×7 Gaussian blur, 3×3 Sobel,
//! `pyrDown`, nearest-neighbour resize), gradient magnitude/orientation, morphology,
//! connected components and the instance boundaries O_s / E_s of paper §III-B-1 Case 1.
//!
//! Boundaries live here (not in `linemod`) because they are plain mask geometry, shared by
//! the Case-1 boundary loss and the Case-2 occlusion masks (DESIGN.md §5.1).

pub mod boundary;
pub mod components;
pub mod filter;
pub(crate) mod filter_rows;
pub mod gradient;
pub mod image;
pub mod morphology;

pub use boundary::{
    instance_boundaries, is_boundary_pixel, BoundaryParams, BoundaryWorkspace, InstanceBoundaries,
    NO_INSTANCE,
};
pub use components::{connected_components, Components, Connectivity};
pub use filter::{
    gaussian_blur_7x7, gaussian_blur_7x7_into, pyr_down, pyr_down_into, resize_nearest, sobel_3x3,
    FilterScratch, SobelDirection,
};
pub use gradient::{fast_atan2_deg, gradient_polar, GradientPolar};
pub use image::{Image, Pixel, Roi};
pub use morphology::{dilate, erode, StructuringElement};

/// Errors of the image operations.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum VisionError {
    /// The pixel buffer length does not match `width·height·channels`.
    #[error("image {width}x{height}x{channels} needs {expected} samples, got {actual}")]
    DataLength {
        /// Image width in pixels.
        width: usize,
        /// Image height in pixels.
        height: usize,
        /// Interleaved channels.
        channels: usize,
        /// `width·height·channels`.
        expected: usize,
        /// Length of the buffer given.
        actual: usize,
    },
    /// Zero or absurdly large dimensions.
    #[error("invalid image size {width}x{height}x{channels} (limit {max_samples} samples)")]
    InvalidSize {
        /// Requested width.
        width: usize,
        /// Requested height.
        height: usize,
        /// Requested channels.
        channels: usize,
        /// [`image::MAX_SAMPLES`].
        max_samples: usize,
    },
    /// An operation got an image with the wrong number of channels.
    #[error("{operation}: expected {expected} channel(s), got {actual}")]
    Channels {
        /// Which operation.
        operation: &'static str,
        /// Channels it needs.
        expected: usize,
        /// Channels given.
        actual: usize,
    },
    /// Two images that must have the same size do not.
    #[error("{operation}: size {width}x{height} differs from {other_width}x{other_height}")]
    SizeMismatch {
        /// Which operation.
        operation: &'static str,
        /// First image width.
        width: usize,
        /// First image height.
        height: usize,
        /// Second image width.
        other_width: usize,
        /// Second image height.
        other_height: usize,
    },
    /// A parameter is outside its valid range.
    #[error("{operation}: invalid parameter {name} = {value}")]
    InvalidParameter {
        /// Which operation.
        operation: &'static str,
        /// Parameter name.
        name: &'static str,
        /// Its value, printed.
        value: String,
    },
}
