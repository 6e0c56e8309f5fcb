//! The frame a [`super::Camera`] delivers: colour, depth in metres, optional depth
//! registered to the colour image, the intrinsics they were taken with and device time.

use super::intrinsics::StreamIntrinsics;

/// Focal length of [`Frame::test_pattern`], pixels.
#[cfg(any(test, feature = "test-support"))]
const TEST_PATTERN_FOCAL_PX: f64 = 500.0;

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
    /// Instance masks of the colour image (row-major ids, [`crate::geometry::NO_INSTANCE`]
    /// = background), when the camera delivers them: the sim camera hands out its simulated
    /// segmenter's output (DESIGN §4 "segmentation input"); a real camera has none until
    /// `segment/` lands, and the reasoning worker then reports the scene as unposed. Shared,
    /// so frames stay cheap to clone; not stored with the scene.
    pub instance_masks: Option<std::sync::Arc<Vec<u32>>>,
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

    /// A `w × h` test pattern (no camera needed: tests and API fixtures; feature
    /// `test-support`): a colour ramp and depth rising 0.5…1.0 m along the rows, the top-left
    /// pixel missing; pinhole intrinsics with 500 px focal length and the principal point at
    /// the centre.
    #[cfg(any(test, feature = "test-support"))]
    pub fn test_pattern(w: u32, h: u32) -> Self {
        let k = crate::geometry::pinhole::Intrinsics {
            fx: TEST_PATTERN_FOCAL_PX,
            fy: TEST_PATTERN_FOCAL_PX,
            cx: f64::from(w) / 2.0,
            cy: f64::from(h) / 2.0,
            width: w,
            height: h,
        };
        let n = (w as usize) * (h as usize);
        let rgb = (0..n).flat_map(|i| [(i % 256) as u8, 128, 255 - (i % 256) as u8]).collect();
        let mut depth_m: Vec<f32> = (0..n).map(|i| 0.5 + 0.5 * i as f32 / n as f32).collect();
        if let Some(d) = depth_m.first_mut() {
            *d = 0.0;
        }
        Self {
            rgb,
            depth_m,
            depth_aligned_to_color: None,
            color_intrinsics: StreamIntrinsics::undistorted(k),
            depth_intrinsics: StreamIntrinsics::undistorted(k),
            device_timestamp_us: 0,
            frame_counter: 0,
            instance_masks: None,
        }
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
