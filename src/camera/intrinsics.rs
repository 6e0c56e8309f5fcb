//! Stream intrinsics with lens distortion, and rigid extrinsics between streams, following
//! librealsense's projection model (`src/rs.cpp`, reference/realsense.md §5 "Math").
//!
//! Pixel convention is the OpenCV / BOP one of [`Intrinsics`]: integer pixel coordinates
//! are pixel centres (librealsense `doc/projection.md` uses the same).

use nalgebra::{Matrix3, Point2, Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::geometry::pinhole::Intrinsics;

/// Fixed-point iterations librealsense runs to invert the distortion in `deproject`
/// ("10 iterations determined empirically", `rs2_deproject_pixel_to_point`).
pub const UNDISTORT_ITERATIONS: usize = 10;

/// Lens distortion model (librealsense `rs2_distortion`, the subset D4xx uses).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum DistortionModel {
    /// Rectilinear: no distortion.
    None,
    /// Brown-Conrady, forward: `project` applies radial then tangential distortion on the
    /// undistorted normalised coordinates; `deproject` inverts it iteratively. (D4xx depth
    /// streams report this with all coefficients zero.)
    BrownConrady,
    /// librealsense's inverse Brown-Conrady (colour camera, model 2): `project` scales by
    /// the radial factor first and evaluates the tangential term on the scaled point;
    /// `deproject` inverts it with [`UNDISTORT_ITERATIONS`] fixed-point steps.
    InverseBrownConrady,
}

/// Intrinsics of one stream: pinhole part plus distortion coefficients
/// `[k1, k2, p1, p2, k3]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StreamIntrinsics {
    /// Focal lengths, principal point and size.
    pub pinhole: Intrinsics,
    /// Distortion model.
    pub model: DistortionModel,
    /// `[k1, k2, p1, p2, k3]` (librealsense `coeffs[0..5]`).
    pub coeffs: [f64; 5],
}

impl StreamIntrinsics {
    /// Distortion-free intrinsics.
    pub fn undistorted(pinhole: Intrinsics) -> Self {
        Self { pinhole, model: DistortionModel::None, coeffs: [0.0; 5] }
    }

    fn has_distortion(&self) -> bool {
        self.model != DistortionModel::None && self.coeffs.iter().any(|&c| c != 0.0)
    }

    /// Projects a point of this stream's frame (metres, +Z forward) to pixel coordinates
    /// (librealsense `rs2_project_point_to_pixel`). `None` for points with `z ≤ 0`.
    pub fn project(&self, p: &Point3<f64>) -> Option<Point2<f64>> {
        if p.z <= 0.0 || !p.z.is_finite() {
            return None;
        }
        let (mut x, mut y) = (p.x / p.z, p.y / p.z);
        if self.has_distortion() {
            let [k1, k2, p1, p2, k3] = self.coeffs;
            let r2 = x * x + y * y;
            let f = 1.0 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2;
            match self.model {
                DistortionModel::InverseBrownConrady => {
                    x *= f;
                    y *= f;
                    let dx = x + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
                    let dy = y + 2.0 * p2 * x * y + p1 * (r2 + 2.0 * y * y);
                    (x, y) = (dx, dy);
                }
                DistortionModel::BrownConrady => {
                    let dx = x * f + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
                    let dy = y * f + 2.0 * p2 * x * y + p1 * (r2 + 2.0 * y * y);
                    (x, y) = (dx, dy);
                }
                DistortionModel::None => {}
            }
        }
        let k = &self.pinhole;
        Some(Point2::new(x * k.fx + k.cx, y * k.fy + k.cy))
    }

    /// Back-projects pixel `(u, v)` at depth `depth_m` along +Z (librealsense
    /// `rs2_deproject_pixel_to_point`): `P = depth·(x, y, 1)` with `(x, y)` undistorted.
    pub fn deproject(&self, u: f64, v: f64, depth_m: f64) -> Point3<f64> {
        let k = &self.pinhole;
        let (xo, yo) = ((u - k.cx) / k.fx, (v - k.cy) / k.fy);
        let (mut x, mut y) = (xo, yo);
        if self.has_distortion() {
            let [k1, k2, p1, p2, k3] = self.coeffs;
            for _ in 0..UNDISTORT_ITERATIONS {
                let r2 = x * x + y * y;
                let icdist = 1.0 / (1.0 + ((k3 * r2 + k2) * r2 + k1) * r2);
                // Inverse BC evaluates the tangential term on the radially distorted point.
                let (xq, yq) = match self.model {
                    DistortionModel::InverseBrownConrady => (x / icdist, y / icdist),
                    _ => (x, y),
                };
                let delta_x = 2.0 * p1 * xq * yq + p2 * (r2 + 2.0 * xq * xq);
                let delta_y = 2.0 * p2 * xq * yq + p1 * (r2 + 2.0 * yq * yq);
                x = (xo - delta_x) * icdist;
                y = (yo - delta_y) * icdist;
            }
        }
        Point3::new(depth_m * x, depth_m * y, depth_m)
    }
}

/// A rigid transform `dst_t_src` between two sensors: `p_dst = rotation · p_src +
/// translation_m`. The rotation is kept as the calibration stores it (not re-orthonormalised),
/// as librealsense does.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Extrinsics {
    /// Rotation matrix.
    pub rotation: Matrix3<f64>,
    /// Translation in metres.
    pub translation_m: Vector3<f64>,
}

impl Extrinsics {
    /// The identity transform.
    pub fn identity() -> Self {
        Self { rotation: Matrix3::identity(), translation_m: Vector3::zeros() }
    }

    /// Maps a point of the source frame into the destination frame
    /// (librealsense `rs2_transform_point_to_point`).
    pub fn transform_point(&self, p: &Point3<f64>) -> Point3<f64> {
        Point3::from(self.rotation * p.coords + self.translation_m)
    }

    /// The inverse `(Rᵀ, −Rᵀt)` (librealsense `inverse(pose)`, `src/pose.h`).
    pub fn inverse(&self) -> Self {
        let rt = self.rotation.transpose();
        Self { rotation: rt, translation_m: -(rt * self.translation_m) }
    }
}

/// All intrinsics of an RGB-D camera's configured streams.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CameraIntrinsics {
    /// Colour stream.
    pub color: StreamIntrinsics,
    /// Depth stream.
    pub depth: StreamIntrinsics,
    /// Depth frame → colour frame (`color_t_depth`).
    pub color_t_depth: Extrinsics,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bc(model: DistortionModel) -> StreamIntrinsics {
        StreamIntrinsics {
            pinhole: Intrinsics {
                fx: 600.0,
                fy: 610.0,
                cx: 320.0,
                cy: 240.0,
                width: 640,
                height: 480,
            },
            model,
            coeffs: [0.1, -0.05, 0.001, -0.002, 0.01],
        }
    }

    #[test]
    fn roundtrip_both_models() {
        for model in [DistortionModel::BrownConrady, DistortionModel::InverseBrownConrady] {
            let k = bc(model);
            for (u, v) in [(10.0, 20.0), (320.0, 240.0), (600.0, 450.0)] {
                let p = k.deproject(u, v, 1.5);
                let uv = k.project(&p).unwrap();
                assert!((uv.x - u).abs() < 1e-3 && (uv.y - v).abs() < 1e-3, "{model:?} {uv}");
            }
        }
    }

    #[test]
    fn none_model_matches_pinhole() {
        let k = StreamIntrinsics::undistorted(bc(DistortionModel::None).pinhole);
        let p = Point3::new(0.1, -0.2, 0.9);
        let (a, b) = (k.project(&p).unwrap(), k.pinhole.project(&p).unwrap());
        assert!((a - b).norm() < 1e-12);
        assert!(k.project(&Point3::new(0.0, 0.0, 0.0)).is_none());
    }

    #[test]
    fn extrinsics_inverse() {
        let r = nalgebra::Rotation3::from_euler_angles(0.01, -0.02, 0.03).into_inner();
        let e = Extrinsics { rotation: r, translation_m: Vector3::new(0.015, 0.0, -0.001) };
        let p = Point3::new(0.3, 0.1, 1.0);
        let back = e.inverse().transform_point(&e.transform_point(&p));
        assert!((back - p).norm() < 1e-12);
    }
}
