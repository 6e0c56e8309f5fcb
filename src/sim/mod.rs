//! Simulated totes (DESIGN.md §4): the embedded testbed for every accuracy number.
//!
//! A scene is built in stages, each a plain function of seeded inputs so the integrator can
//! wire them to the renderer (`render`) and the part library (`parts`):
//! 1. [`drop`]: physics drop of 8–12 instances of one part into a tote (rapier3d, VHACD convex
//!    decomposition) until at rest → `world_t_obj` poses and the tote geometry;
//!    [`drop::settle_after_pick`] removes one instance and lets the rest re-settle.
//! 2. [`camera`]: a jittered top-down camera 0.5–0.9 m above the tote with D415 colour
//!    intrinsics at 1280×720.
//! 3. [`depth_model`]: from the ideal rendered depth, normals and instance ids, the dense *HC*
//!    depth and the D415-like *LC* depth (specular / grazing holes, stereo shadows, z² axial
//!    noise, flying pixels, clustered dropouts; with [`depth_model::LcModel::Realistic`], the
//!    default, also wrong depth: mirror virtual images, foreground bleeding, smoothing of fine
//!    structure, highlight disparity bias), all parameters in [`depth_model::LcDepthParams`].
//!    [`depth_model::LcModel::Holes`] keeps the older, removal-only model byte for byte;
//!    [`scene::SceneParams::set_lc_model`] switches depth and segmentation together.
//! 4. [`shading`]: metal RGB (GGX + Schlick Fresnel, randomized roughness, point lights and a
//!    hemisphere environment, saturation, sensor noise, blur).
//! 5. [`segmentation`]: a ground-truth instance map degraded like a trained segmenter's output
//!    (the realistic setting merges touching parts of similar depth more often).
//!
//! [`cell`] sets a bin cell up the way an installer would (a pile in a tote sized to the part,
//! the camera framing it; or the datasets' sparse tote).
//! [`scene`] wires the stages into one frame (one part type, or a mixed tote of several);
//! [`sequence`] steps a tote through picks (image after image, each after a re-settle);
//! [`synth`] writes frames and pick sequences as BOP scenes.
//!
//! Per-pixel buffers are row-major, `width × height`, index `v * width + u`. Instance ids index
//! the per-instance arrays; [`NO_INSTANCE`] marks tote, floor and background pixels.
//!
//! Wiring one frame (the integrator's job): [`drop::PartModel::new`] once per part →
//! [`drop::drop_instances`] → [`camera::place_camera`] → render the instances
//! (`cam_t_world * world_t_obj[i]`) and [`drop::Tote::mesh`] to depth / camera-frame normals /
//! instance ids (renderer ids mapped so the tote is [`NO_INSTANCE`]) →
//! [`shading::random_materials`] (one roughness per instance, shared by shading and the LC
//! model) → [`shading::shade`], [`depth_model::lc_depth`], [`depth_model::hc_depth`] and
//! [`segmentation::degrade_segmentation`] of the visible-instance map. Use distinct seeds
//! derived from the scene seed for each stage.

pub mod camera;
pub mod cell;
pub mod depth_model;
pub mod drop;
mod noise;
pub mod scene;
pub mod segmentation;
pub mod sequence;
pub mod shading;
pub mod synth;
#[cfg(test)]
mod test_scene;

pub use crate::geometry::instance::{InstanceId, NO_INSTANCE};

/// Errors shared by the per-pixel stages: buffers that do not match the image size.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BufferError {
    /// A per-pixel buffer has the wrong length.
    #[error("buffer `{name}` has {len} entries, expected {expected} ({width}×{height})")]
    Length {
        /// Buffer name.
        name: &'static str,
        /// Its length.
        len: usize,
        /// `width * height`.
        expected: usize,
        /// Image width.
        width: u32,
        /// Image height.
        height: u32,
    },
    /// The image has zero area or is absurdly large.
    #[error("image size {width}×{height} is empty or exceeds {max_pixels} pixels")]
    Size {
        /// Image width.
        width: u32,
        /// Image height.
        height: u32,
        /// Largest accepted pixel count.
        max_pixels: usize,
    },
    /// An instance id is neither [`NO_INSTANCE`] nor below the number of instances.
    #[error("pixel {pixel} has instance id {id}, but only {instance_count} instances are given")]
    InstanceId {
        /// Pixel index.
        pixel: usize,
        /// The id found.
        id: u32,
        /// Per-instance array length.
        instance_count: usize,
    },
}

/// Largest image (pixels) the per-pixel stages accept: 16 Mpx, well above 1280×720.
pub const MAX_PIXELS: usize = 1 << 24;

/// Checks an image size and returns its pixel count.
pub(crate) fn pixel_count(width: u32, height: u32) -> Result<usize, BufferError> {
    let n = width as usize * height as usize;
    if n == 0 || n > MAX_PIXELS {
        return Err(BufferError::Size { width, height, max_pixels: MAX_PIXELS });
    }
    Ok(n)
}

/// Checks that a per-pixel buffer has `width * height` entries.
pub(crate) fn check_len<T>(
    name: &'static str,
    buf: &[T],
    width: u32,
    height: u32,
) -> Result<(), BufferError> {
    let expected = pixel_count(width, height)?;
    if buf.len() != expected {
        return Err(BufferError::Length { name, len: buf.len(), expected, width, height });
    }
    Ok(())
}

/// Checks that every instance id is [`NO_INSTANCE`] or indexes an array of `instance_count`.
pub(crate) fn check_ids(ids: &[u32], instance_count: usize) -> Result<(), BufferError> {
    match ids.iter().position(|&id| id != NO_INSTANCE && id as usize >= instance_count) {
        Some(pixel) => Err(BufferError::InstanceId { pixel, id: ids[pixel], instance_count }),
        None => Ok(()),
    }
}
