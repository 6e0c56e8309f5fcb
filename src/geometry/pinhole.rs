//! Pinhole camera intrinsics, OpenCV / BOP convention.
//!
//! Pixel-centre convention: integer pixel coordinates `(u, v)` are pixel *centres*; pixel
//! `(0, 0)` covers `[-0.5, 0.5]²`. A camera-frame point `(x, y, z)` (+Z forward, +Y down)
//! projects to `u = fx·x/z + cx`, `v = fy·y/z + cy`, exactly as `cv::projectPoints` without
//! distortion and BOP's `cam_K`. The renderer samples each pixel at its centre.

use nalgebra::{Matrix3, Point2, Point3};
use serde::{Deserialize, Serialize};

/// Errors validating intrinsics.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PinholeError {
    /// A focal length or principal point is not finite, or a focal length is not positive.
    #[error("intrinsics: {0}")]
    Invalid(String),
}

/// Pinhole intrinsics in pixels, with the image size.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Focal length x, px.
    pub fx: f64,
    /// Focal length y, px.
    pub fy: f64,
    /// Principal point x, px (pixel-centre convention).
    pub cx: f64,
    /// Principal point y, px.
    pub cy: f64,
    /// Image width, px.
    pub width: u32,
    /// Image height, px.
    pub height: u32,
}

impl Intrinsics {
    /// Validated constructor.
    ///
    /// # Errors
    /// Non-positive or non-finite focal lengths, non-finite principal point, or a zero size.
    pub fn new(
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
        width: u32,
        height: u32,
    ) -> Result<Self, PinholeError> {
        if !(fx.is_finite() && fy.is_finite() && fx > 0.0 && fy > 0.0) {
            return Err(PinholeError::Invalid(format!(
                "focal lengths ({fx}, {fy}) must be positive"
            )));
        }
        if !(cx.is_finite() && cy.is_finite()) {
            return Err(PinholeError::Invalid(format!(
                "principal point ({cx}, {cy}) must be finite"
            )));
        }
        if width == 0 || height == 0 {
            return Err(PinholeError::Invalid(format!("image size {width}x{height} is empty")));
        }
        Ok(Self { fx, fy, cx, cy, width, height })
    }

    /// The 3×3 camera matrix `K`.
    pub fn k(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// From a row-major `K` (BOP `cam_K`).
    ///
    /// # Errors
    /// As [`Intrinsics::new`].
    pub fn from_cam_k(k: &[f64; 9], width: u32, height: u32) -> Result<Self, PinholeError> {
        Self::new(k[0], k[4], k[2], k[5], width, height)
    }

    /// Row-major `K` (BOP `cam_K`).
    pub fn cam_k(&self) -> [f64; 9] {
        [self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0]
    }

    /// Projects a camera-frame point; `None` behind or on the camera plane.
    #[inline]
    pub fn project(&self, p_cam: &Point3<f64>) -> Option<Point2<f64>> {
        if p_cam.z <= 0.0 {
            return None;
        }
        Some(Point2::new(
            self.fx * p_cam.x / p_cam.z + self.cx,
            self.fy * p_cam.y / p_cam.z + self.cy,
        ))
    }

    /// Back-projects pixel `(u, v)` at depth `depth_m` (along +Z) to a camera-frame point.
    #[inline]
    pub fn deproject(&self, u: f64, v: f64, depth_m: f64) -> Point3<f64> {
        Point3::new((u - self.cx) / self.fx * depth_m, (v - self.cy) / self.fy * depth_m, depth_m)
    }

    /// Intrinsics of the sub-window with top-left pixel `(x0, y0)` and the given size.
    pub fn cropped(&self, x0: u32, y0: u32, width: u32, height: u32) -> Self {
        Self { cx: self.cx - x0 as f64, cy: self.cy - y0 as f64, width, height, ..*self }
    }

    /// Intrinsics after resizing the image by `scale` (pixel-centre aware:
    /// `c' = (c + 0.5)·s − 0.5`).
    pub fn scaled(&self, scale: f64) -> Self {
        Self {
            fx: self.fx * scale,
            fy: self.fy * scale,
            cx: (self.cx + 0.5) * scale - 0.5,
            cy: (self.cy + 0.5) * scale - 0.5,
            width: ((self.width as f64) * scale).round().max(1.0) as u32,
            height: ((self.height as f64) * scale).round().max(1.0) as u32,
        }
    }

    /// The D415 colour camera at 1280×720 (nominal: fx ≈ fy ≈ 910, centre principal point).
    pub fn d415_color_1280x720() -> Self {
        Self { fx: 910.0, fy: 910.0, cx: 639.5, cy: 359.5, width: 1280, height: 720 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn project_deproject_roundtrip() {
        let k = Intrinsics::d415_color_1280x720();
        let p = Point3::new(0.05, -0.03, 0.7);
        let uv = k.project(&p).unwrap();
        let back = k.deproject(uv.x, uv.y, p.z);
        assert!((back - p).norm() < 1e-12);
        assert!(k.project(&Point3::new(0.0, 0.0, -1.0)).is_none());
    }

    #[test]
    fn principal_point_projects_to_centre_pixel() {
        let k = Intrinsics::new(500.0, 500.0, 319.5, 239.5, 640, 480).unwrap();
        let uv = k.project(&Point3::new(0.0, 0.0, 1.0)).unwrap();
        assert_eq!((uv.x, uv.y), (319.5, 239.5));
        let c = k.cropped(100, 50, 64, 64);
        let uv2 = c.project(&Point3::new(0.0, 0.0, 1.0)).unwrap();
        assert_eq!((uv2.x, uv2.y), (219.5, 189.5));
        assert!(Intrinsics::new(0.0, 1.0, 0.0, 0.0, 1, 1).is_err());
    }
}
