//! The frame a [`super::Camera`] delivers: colour, depth in metres, optional depth
//! registered to the colour image, the intrinsics they were taken with and device time.

use super::intrinsics::StreamIntrinsics;

/// One RGB-D capture.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Colour image, 8-bit RGB, row-major, `color.width × color.height × 3` bytes.
    pub rgb: Vec<u8>,
    /// Depth along +Z in metres, row-major, `depth.width × depth.height`; `0.0` = missing.
    pub depth_m: Vec<f32>,
    /// Depth registered into the colour image (colour size), `0.0` = missing; `None` when
    /// alignment is off. Values are the depth camera's Z, as librealsense's `align` keeps
    /// them (see [`super::align`]).
    pub depth_aligned_to_color: Option<Vec<f32>>,
    /// Intrinsics of the colour image.
    pub color_intrinsics: StreamIntrinsics,
    /// Intrinsics of the depth image.
    pub depth_intrinsics: StreamIntrinsics,
    /// Device capture time in microseconds (monotonic, wrap-free).
    pub device_timestamp_us: u64,
    /// Device frame counter of the depth stream.
    pub frame_counter: u64,
}

impl Frame {
    /// Depth at pixel `(u, v)` in metres (`None` outside the image; `Some(0.0)` = missing).
    pub fn depth_at(&self, u: u32, v: u32) -> Option<f32> {
        let k = &self.depth_intrinsics.pinhole;
        if u >= k.width || v >= k.height {
            return None;
        }
        self.depth_m.get(v as usize * k.width as usize + u as usize).copied()
    }

    /// RGB at pixel `(u, v)` (`None` outside the image).
    pub fn rgb_at(&self, u: u32, v: u32) -> Option<[u8; 3]> {
        let k = &self.color_intrinsics.pinhole;
        if u >= k.width || v >= k.height {
            return None;
        }
        let i = 3 * (v as usize * k.width as usize + u as usize);
        self.rgb.get(i..i + 3).map(|p| [p[0], p[1], p[2]])
    }
}
