//! Gradient magnitude and orientation from Sobel derivatives.

use super::image::{require_channels, require_same_size, Image};
use super::VisionError;

/// Coefficients of OpenCV's `fastAtan2` polynomial (`mathfuncs_core`), already in degrees.
pub(crate) const ATAN2_P1: f32 = 0.999_787_84_f32 * (180.0 / std::f32::consts::PI);
pub(crate) const ATAN2_P3: f32 = -0.325_808_4_f32 * (180.0 / std::f32::consts::PI);
pub(crate) const ATAN2_P5: f32 = 0.155_578_65_f32 * (180.0 / std::f32::consts::PI);
pub(crate) const ATAN2_P7: f32 = -0.044_326_556_f32 * (180.0 / std::f32::consts::PI);
/// OpenCV adds `(float)DBL_EPSILON` to the denominator to avoid 0/0.
pub(crate) const ATAN2_EPS: f32 = f64::EPSILON as f32;

/// `cv::fastAtan2(y, x)`: the angle of (x, y) in degrees in [0, 360], with OpenCV's
/// 7th-order polynomial (≈0.01° accuracy). `cv::phase(..., angleInDegrees = true)` uses it,
/// and LINE-2D's quantization depends on it at bin edges, so parity needs the same formula.
pub fn fast_atan2_deg(y: f32, x: f32) -> f32 {
    let ax = x.abs();
    let ay = y.abs();
    let mut a = if ax >= ay {
        let c = ay / (ax + ATAN2_EPS);
        let c2 = c * c;
        (((ATAN2_P7 * c2 + ATAN2_P5) * c2 + ATAN2_P3) * c2 + ATAN2_P1) * c
    } else {
        let c = ax / (ay + ATAN2_EPS);
        let c2 = c * c;
        90.0 - (((ATAN2_P7 * c2 + ATAN2_P5) * c2 + ATAN2_P3) * c2 + ATAN2_P1) * c
    };
    if x < 0.0 {
        a = 180.0 - a;
    }
    if y < 0.0 {
        a = 360.0 - a;
    }
    a
}

/// Gradient in polar form, per pixel.
#[derive(Debug, Clone)]
pub struct GradientPolar {
    /// √(dx² + dy²).
    pub magnitude: Image<f32>,
    /// atan2(dy, dx) in [0, 2π) (image y axis points down), 0 where the gradient is zero.
    pub angle_rad: Image<f32>,
}

/// Magnitude and orientation of one-channel derivative images (e.g. from
/// [`super::sobel_3x3`] after [`super::gaussian_blur_7x7`]: the Θ of DESIGN.md §5.1 Case 1).
///
/// # Errors
/// [`VisionError::Channels`] / [`VisionError::SizeMismatch`] for inconsistent inputs.
pub fn gradient_polar(dx: &Image<i16>, dy: &Image<i16>) -> Result<GradientPolar, VisionError> {
    require_channels(dx, "gradient_polar", 1)?;
    require_channels(dy, "gradient_polar", 1)?;
    require_same_size(dx, dy, "gradient_polar")?;
    let mut magnitude = Image::zeros_like(dx);
    let mut angle_rad = Image::zeros_like(dx);
    let tau = std::f32::consts::TAU;
    for (i, (&gx, &gy)) in dx.data().iter().zip(dy.data()).enumerate() {
        let (fx, fy) = (f32::from(gx), f32::from(gy));
        magnitude.data_mut()[i] = (fx * fx + fy * fy).sqrt();
        let mut a = fy.atan2(fx);
        if a < 0.0 {
            a += tau;
        }
        if a >= tau {
            a -= tau;
        }
        angle_rad.data_mut()[i] = a;
    }
    Ok(GradientPolar { magnitude, angle_rad })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_atan2_is_close_to_atan2() {
        for i in 0..3600 {
            let t = (i as f32 / 10.0).to_radians();
            let (y, x) = (t.sin() * 50.0, t.cos() * 50.0);
            let mut exact = y.atan2(x).to_degrees();
            if exact < 0.0 {
                exact += 360.0;
            }
            let d = (fast_atan2_deg(y, x) - exact).abs();
            assert!(d < 0.02 || (d - 360.0).abs() < 0.02, "angle {t}: {d}");
        }
        assert_eq!(fast_atan2_deg(0.0, 0.0), 0.0);
        assert_eq!(fast_atan2_deg(0.0, -3.0), 180.0);
    }

    #[test]
    fn polar_of_known_vectors() {
        let dx = Image::from_vec(3, 1, 1, vec![3i16, 0, -4]).unwrap();
        let dy = Image::from_vec(3, 1, 1, vec![4i16, -2, 0]).unwrap();
        let g = gradient_polar(&dx, &dy).unwrap();
        assert_eq!(g.magnitude.data(), &[5.0, 2.0, 4.0]);
        let a = g.angle_rad.data();
        assert!((a[0] - 4f32.atan2(3.0)).abs() < 1e-6);
        assert!((a[1] - 1.5 * std::f32::consts::PI).abs() < 1e-6);
        assert!((a[2] - std::f32::consts::PI).abs() < 1e-6);
        let bad = Image::<i16>::zeros(2, 1, 1).unwrap();
        assert!(gradient_polar(&dx, &bad).is_err());
    }
}
