//! Viewpoint sampling for model-rendered templates (Hinterstoisser et al., ACCV 2012 §3.1:
//! views on a subdivided icosahedron × in-plane rotations × distances; paper §III-B-1 uses
//! LINE-2D templates rendered from the CAD model).

use nalgebra::{Matrix3, Rotation3, Unit, Vector3};

/// Views with `dir.z` below `−HEMISPHERE_TOLERANCE` are dropped in hemisphere mode (keeps the
/// equator, whose vertices have z = 0 up to rounding).
const HEMISPHERE_TOLERANCE: f64 = 1e-9;

/// When |view · up| exceeds this, the reference "up" vector of the view frame switches from the
/// model z axis to the model y axis (avoids a degenerate cross product at the poles).
const POLE_COS: f64 = 0.99;

/// Unit vertices of an icosahedron subdivided `level` times (10·4ˡ + 2 points, deterministic
/// order: the 12 base vertices first, then midpoints in creation order).
pub fn icosphere(level: u32) -> Vec<Vector3<f64>> {
    crate::geometry::primitives::icosphere_directions(level as usize).0
}

/// The view directions (unit, model frame, from the object origin towards the camera) of a
/// subdivided icosahedron, optionally only the upper hemisphere `z ≥ 0` (a top-down bin
/// camera seeing parts that rest on their base).
pub fn view_directions(level: u32, hemisphere: bool) -> Vec<Unit<Vector3<f64>>> {
    icosphere(level)
        .into_iter()
        .filter(|v| !hemisphere || v.z >= -HEMISPHERE_TOLERANCE)
        .map(Unit::new_unchecked)
        .collect()
}

/// Largest angle from a view direction to its nearest neighbour, radians (the out-of-plane
/// sampling step). π for fewer than two views.
pub fn view_spacing_rad(dirs: &[Unit<Vector3<f64>>]) -> f64 {
    if dirs.len() < 2 {
        return std::f64::consts::PI;
    }
    dirs.iter()
        .enumerate()
        .map(|(i, a)| {
            dirs.iter()
                .enumerate()
                .filter(|&(j, _)| j != i)
                .map(|(_, b)| a.dot(b).clamp(-1.0, 1.0).acos())
                .fold(f64::INFINITY, f64::min)
        })
        .fold(0.0, f64::max)
}

/// `cam_R_obj` of a camera on the ray `dir` (model frame, object → camera) looking at the model
/// origin, rolled by `in_plane_rad` about its optical axis. The camera's +z points at the
/// origin; its +y is "down" (OpenCV), chosen from the model z axis (y axis near the poles).
pub fn view_rotation(dir: &Unit<Vector3<f64>>, in_plane_rad: f64) -> Rotation3<f64> {
    let z_c = -dir.into_inner();
    let up = if dir.z.abs() > POLE_COS { Vector3::y() } else { Vector3::z() };
    let x_c = up.cross(&z_c).normalize();
    let y_c = z_c.cross(&x_c);
    // Columns: camera axes in the model frame (obj_R_cam); cam_R_obj is its transpose.
    let obj_r_cam = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x_c, y_c, z_c]));
    Rotation3::from_axis_angle(&Vector3::z_axis(), in_plane_rad) * obj_r_cam.inverse()
}

/// `n` in-plane angles `0, step, 2·step, …` covering [0, 2π) (`n = ⌈2π / step⌉`, evenly
/// spaced).
pub fn in_plane_angles(step_rad: f64) -> Vec<f64> {
    let n = (std::f64::consts::TAU / step_rad - 1e-9).ceil().max(1.0) as usize;
    (0..n).map(|i| std::f64::consts::TAU * i as f64 / n as f64).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn icosphere_counts_and_spacing() {
        for level in 0..4 {
            let v = icosphere(level);
            assert_eq!(v.len(), 10 * 4usize.pow(level) + 2);
            assert!(v.iter().all(|p| (p.norm() - 1.0).abs() < 1e-12));
        }
        let d0 = view_directions(0, false);
        assert!((view_spacing_rad(&d0) - 1.1071487).abs() < 1e-6); // 63.43°
        let s1 = view_spacing_rad(&view_directions(1, false));
        let s2 = view_spacing_rad(&view_directions(2, false));
        assert!(s1 < 0.65 && s1 > 0.5, "{s1}");
        assert!(s2 < 0.35 && s2 > 0.25, "{s2}");
        let h = view_directions(2, true);
        assert!(h.iter().all(|d| d.z >= -1e-9));
        assert!(h.len() > 162 / 2 && h.len() < 162);
    }

    #[test]
    fn view_rotation_points_the_camera_at_the_origin() {
        for d in view_directions(1, false) {
            for a in in_plane_angles(0.7) {
                let r = view_rotation(&d, a);
                // The camera centre (model frame) is on +dir: R·dir = −z_cam direction.
                let v = r * d.into_inner();
                assert!((v - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
                assert!((r.matrix().determinant() - 1.0).abs() < 1e-12);
            }
        }
        assert_eq!(in_plane_angles(std::f64::consts::FRAC_PI_6).len(), 12);
        assert_eq!(in_plane_angles(0.7).len(), 9);
    }
}
